"""Demonstrations recorded in physics, in the discrete layer's format.

:func:`record_physics_demonstration` runs an agent in ``BallSortMujoco-v0`` (skills mode) and
records, per high-level step, the observer's discrete state (encoded by the same
:class:`~sortenv.tabular.SoloModel` codec ``BallSort-v0`` uses) and the action chosen -- a
:class:`solvers.demos.Demonstrations`, so the same MaxEnt IRL reads demonstrations from either
world.  Observation noise is the discrete layer's :class:`solvers.demos.NoiseModel` (one noise
model for demonstrations from both worlds).
"""

from __future__ import annotations

import numpy as np

__all__ = ["record_physics_demonstration"]


def record_physics_demonstration(env, agent, *, seed: int, n_episodes: int = 1, noise=None,
                                 rng: np.random.Generator | None = None):
    """Record ``n_episodes`` of ``agent`` (``agent.act(fields) -> action`` on the ``BallSort-v0``
    observation, i.e. ``obs["task"]``) acting in ``env`` (a skills-mode ``BallSortMujoco-v0``)."""
    from solvers.demos import Demonstrations, NoiseModel
    from sortenv.tabular import SoloModel

    base = env.unwrapped
    if getattr(base, "action_mode", None) != "skills":
        raise ValueError("record_physics_demonstration needs BallSortMujoco-v0 with action_mode='skills'")
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} is invalid: expected a positive integer")
    model = SoloModel(base.config)
    enc = model.codec.encode
    states, actions, rewards, starts, finals, terms = [], [], [], [0], [], []
    for e in range(n_episodes):
        obs, _ = env.reset(seed=int(seed) if e == 0 else None)
        for _ in range(base.config.max_steps):  # the bare env class has no TimeLimit; gym.make adds one
            s = enc(*obs["task"].tolist())
            a = int(agent.act(obs["task"]))
            obs, r, terminated, truncated, _ = env.step(a)
            states.append(s)
            actions.append(a)
            rewards.append(float(r))
            if terminated or truncated:
                break
        else:
            truncated = True
        starts.append(len(states))
        finals.append(enc(*obs["task"].tolist()))
        terms.append(bool(terminated))
    true_s = np.asarray(states, dtype=np.int64)
    true_a = np.asarray(actions, dtype=np.int64)
    obs_s, obs_a = true_s.copy(), true_a.copy()
    noise = noise if noise is not None else NoiseModel()
    if noise.p_state > 0 or noise.p_action > 0:
        rng = rng if rng is not None else np.random.default_rng([int(seed), 1])
        obs_s, obs_a = noise.apply(model, true_s, true_a, rng)
    return Demonstrations(states=obs_s, actions=obs_a, true_states=true_s, true_actions=true_a,
                          rewards=np.asarray(rewards, dtype=float), episode_starts=np.asarray(starts, dtype=np.int64),
                          final_states=np.asarray(finals, dtype=np.int64), terminated=np.asarray(terms, dtype=bool),
                          n_states=int(model.n_states), n_actions=int(model.n_actions),
                          config=base.config.to_dict(), noise=noise.to_dict(), seed=int(seed))
