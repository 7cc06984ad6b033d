"""One agent of a PettingZoo parallel env as a Gymnasium env, and wrappers for SB3.

:class:`SingleAgentView` turns any PettingZoo ``ParallelEnv`` into a single-agent
``gymnasium.Env``: the caller controls one agent, every other agent acts by a fixed policy
given by the user (an object with ``act(observation) -> action``, or a plain callable).
Nothing of the env's logic is restated: ``reset``, ``step``, the spaces and ``render`` are
forwarded, the reward, termination and truncation are the trained agent's, ``info`` is the
trained agent's ``info`` (plus ``info["joint_action"]``, the actions sent to the parallel
env this step), and :meth:`SingleAgentView.action_masks` returns ``info["action_mask"]`` as
booleans, the method sb3-contrib's ``MaskablePPO`` looks for.  So stable-baselines3 trains
one agent of any env of the suite::

    from sortenv import discrete_team_v0
    from sortenv.single_agent import SingleAgentView

    env = SingleAgentView(discrete_team_v0.parallel_env(), agent="learner",
                          others={"expert": my_expert})       # my_expert.act(obs) -> int

``BallSortTeam-v0`` is that view over the two-robot discrete env with the learner's role
trained and the true expert acting inside: :class:`solvers.envs.LearnerRoleEnv` (it needs the
reference expert, a solver, so it lives in the solver layer; this module imports none).

:class:`OneHotObservation` encodes a ``Discrete``/``MultiDiscrete`` observation as a float32
one-hot ``Box`` (each field's value one-hot, concatenated; Gymnasium's ``spaces.flatten``),
for algorithms or networks that want a flat vector; the RL baselines use it for DQN.
:class:`ActionMaskFromInfo` gives ``action_masks()`` to an env that has only
``info["action_mask"]`` (``BallSort-v0``), for MaskablePPO.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["ActionMaskFromInfo", "OneHotObservation", "SingleAgentView"]


def _as_policy(name: str, policy: Any) -> Callable[[Any], Any]:
    act = getattr(policy, "act", None)
    if callable(act):
        return act
    if callable(policy):
        return policy
    raise ValueError(f"the policy of agent {name!r} is a {type(policy).__name__}: expected an object with "
                     "act(observation) -> action, or a callable observation -> action")


class SingleAgentView(gym.Env):
    """One agent of a PettingZoo parallel env, the others driven by fixed policies.

    Args:
        parallel_env: a PettingZoo ``ParallelEnv`` (not reset yet, or reset: ``reset`` restarts it).
        agent: the agent the caller controls (one of ``parallel_env.possible_agents``).
        others: a policy for every other agent, ``{name: policy}``; a policy has
            ``act(observation) -> action`` (it may also have ``reset()``, called on every reset)
            or is a callable ``observation -> action``.

    The observation and action spaces are the trained agent's, as the parallel env returns
    them.  An episode ends when the trained agent terminates or is truncated.  Agents that
    have left the parallel env before it are not asked for actions.
    """

    def __init__(self, parallel_env, agent: str, others: Mapping[str, Any]):
        possible = list(getattr(parallel_env, "possible_agents", []))
        if agent not in possible:
            raise ValueError(f"agent={agent!r} is not an agent of this env: its agents are {possible}")
        if not isinstance(others, Mapping):
            raise ValueError(f"others must map each other agent to its policy, got {type(others).__name__}")
        expected = set(possible) - {agent}
        if set(others) != expected:
            raise ValueError(f"others must give a policy for exactly the agents {sorted(expected)} "
                             f"(missing: {sorted(expected - set(others))}, unknown: {sorted(set(others) - expected)})")
        self.parallel_env = parallel_env
        self.agent = agent
        self.others = dict(others)
        self._act = {name: _as_policy(name, p) for name, p in self.others.items()}
        self.observation_space = parallel_env.observation_space(agent)
        self.action_space = parallel_env.action_space(agent)
        meta = getattr(parallel_env, "metadata", {}) or {}
        self.metadata = {"render_modes": list(meta.get("render_modes", [])), "render_fps": meta.get("render_fps", 4)}
        self.render_mode = getattr(parallel_env, "render_mode", None)
        self._obs: dict[str, Any] | None = None
        self._infos: dict[str, dict] | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs, infos = self.parallel_env.reset(seed=seed, options=options)
        for p in self.others.values():
            if callable(getattr(p, "reset", None)):
                p.reset()
        self._obs, self._infos = obs, infos
        return obs[self.agent], dict(infos[self.agent])

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("step() called before reset(); call reset() first")
        if self.agent not in self.parallel_env.agents:
            raise RuntimeError(f"step() called after agent {self.agent!r}'s episode ended; call reset() first")
        live = self.parallel_env.agents
        if isinstance(action, np.ndarray) and action.shape == () or isinstance(action, np.integer):
            action = action.item()
        actions = {self.agent: action}
        for name, act in self._act.items():
            if name in live:
                actions[name] = act(self._obs[name])
        obs, rewards, terms, truncs, infos = self.parallel_env.step(actions)
        self._obs, self._infos = obs, infos
        info = dict(infos[self.agent])
        info["joint_action"] = actions
        return obs[self.agent], rewards[self.agent], bool(terms[self.agent]), bool(truncs[self.agent]), info

    def action_masks(self) -> np.ndarray:
        """Boolean mask of the trained agent's legal actions now (from ``info["action_mask"]``)."""
        if self._infos is None:
            raise RuntimeError("action_masks() called before reset(); call reset() first")
        mask = self._infos[self.agent].get("action_mask")
        if mask is None:
            raise RuntimeError(f"agent {self.agent!r}'s info has no 'action_mask': this parallel env does not publish "
                               "action masks, so MaskablePPO cannot be used with it; use PPO or DQN")
        return np.asarray(mask, dtype=bool)

    def render(self):
        return self.parallel_env.render()

    def close(self):
        self.parallel_env.close()


class ActionMaskFromInfo(gym.Wrapper):
    """Adds ``action_masks()`` (what MaskablePPO calls) to an env that publishes its legal
    actions only as ``info["action_mask"]``, such as ``BallSort-v0``: the mask of the last
    ``reset``/``step`` info, as booleans."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._mask: np.ndarray | None = None

    def _keep(self, info: dict) -> None:
        if "action_mask" not in info:
            raise RuntimeError("the wrapped env's info has no 'action_mask', so ActionMaskFromInfo has no mask "
                               "to give; use an env that publishes info['action_mask'] or train without masks")
        self._mask = np.asarray(info["action_mask"], dtype=bool)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._keep(info)
        return obs, info

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self._keep(info)
        return obs, r, term, trunc, info

    def action_masks(self) -> np.ndarray:
        if self._mask is None:
            raise RuntimeError("action_masks() called before reset(); call reset() first")
        return self._mask.copy()


class OneHotObservation(gym.ObservationWrapper):
    """A ``Discrete`` or ``MultiDiscrete`` observation as a float32 one-hot ``Box``.

    A ``MultiDiscrete(nvec)`` observation becomes ``sum(nvec)`` zeros and ones: each field's
    value one-hot over its range, fields concatenated in order (``gymnasium.spaces.flatten``).
    This is the encoding stable-baselines3 applies to ``MultiDiscrete`` inputs internally; the
    wrapper makes it explicit for DQN and for any code that wants a flat vector.  The action
    mask and ``info`` are untouched (``action_masks()`` is reached through the wrapper).
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        inner = env.observation_space
        if not isinstance(inner, (spaces.Discrete, spaces.MultiDiscrete)):
            raise ValueError(f"OneHotObservation encodes Discrete or MultiDiscrete observations, got {inner}; "
                             "a Box observation needs no one-hot encoding")
        self._inner = inner
        n = int(spaces.flatdim(inner))
        self.observation_space = spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)

    def observation(self, observation):
        return spaces.flatten(self._inner, observation).astype(np.float32)


def __getattr__(name: str):
    if name == "BallSortTeamEnv":
        raise AttributeError("sortenv.single_agent.BallSortTeamEnv moved to the solver layer and was renamed: "
                             "use solvers.envs.LearnerRoleEnv (gymnasium id BallSortTeam-v0, entry point "
                             "'solvers.envs:LearnerRoleEnv')")
    raise AttributeError(f"module 'sortenv.single_agent' has no attribute {name!r}")
