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
    from solvers.demos import record_episodes
    from sortenv.tabular import SoloModel

    base = env.unwrapped
    if getattr(base, "action_mode", None) != "skills":
        raise ValueError("record_physics_demonstration needs BallSortMujoco-v0 with action_mode='skills'")
    model = SoloModel(base.config)
    enc = model.codec.encode
    # the bare env class has no TimeLimit (gym.make adds one): stop at the configured step limit
    return record_episodes(env, lambda obs: agent.act(obs["task"]), lambda obs, info: enc(*obs["task"].tolist()), model,
                           seed=seed, n_episodes=n_episodes, noise=noise, rng=rng, max_steps=base.config.max_steps)
