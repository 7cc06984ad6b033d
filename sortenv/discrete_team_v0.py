"""Two robots, one table: the discrete team env, PettingZoo Parallel API.

Agents ``"expert"`` and ``"learner"``.  Each step both act at once; the joint transition is
sampled from :class:`sortenv.team.TeamModel`'s tables: the expert's individual dynamics,
then the learner's on the table the expert left, except in interacting transitions (both at
the table attempting reaching actions) where the hidden true interaction model first draws
no interference, a minor collision (both lose the step) or a major one (arms locked for
``lock_steps`` steps, held balls lost to the floor).  An arm left extended over the table
(``hold``) is in the way of the other robot's reach too (:mod:`sortenv.team`).

Per-agent observation (``observation="fields"``): ``MultiDiscrete``
``[own location, own arm, own held, other location, other arm, other held, left_<color>..., lock,
own transit, other transit]`` (``transit``: steps still to go en route, see :mod:`sortenv.task`);
``observation="index"``: the joint state index, ``Discrete(S)``.  ``state()`` returns the
joint state fields in the model's order.  Both agents receive the team reward: the sum of
their individual rewards outside interaction states, the configured flat penalty inside.
``info[agent]`` has ``action_mask`` (only noop while the arms are locked), ``collision``
(``"none"``, ``"minor"``, ``"major"`` this step), counts ``collisions_minor``,
``collisions_major``, ``sorted_correctly``, ``sorted_wrongly``, ``balls`` (how many are on
the table, in hands, in bins, on the floor: always summing to the number of balls),
``sorted_into`` (``sorted_into[color][bin]``: balls of each color dropped into each bin),
``elapsed_time`` (a joint step lasts as long as the slower robot's step) and ``state``.
"""

from __future__ import annotations

from bisect import bisect_right
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from sortenv.discrete_solo import LazyRows, SamplingTable, start_state
from sortenv.render import draw_scene, text_scene
from sortenv.task import TaskConfig
from sortenv.team import MAJOR, MINOR, TeamModel

__all__ = ["env", "parallel_env", "raw_env", "TeamEnv", "Tally", "checked_actions"]

AGENTS = ("expert", "learner")


def checked_actions(actions, names, live, check, task) -> list[int]:
    """The actions of ``step(actions)`` in ``names`` order, each checked by ``check(agent, action)``; a
    ``ValueError`` for a non-dict, an unknown agent or a missing one (``live``: the agents still acting)."""
    if not isinstance(actions, dict):
        raise ValueError(f"step() takes a dict {{agent: action}} for agents {live}, got {type(actions).__name__}")
    extra = sorted(set(actions) - set(names), key=str)
    if extra:
        raise ValueError(f"unknown agents {extra} in step(); the agents are {list(names)}")
    missing = [a for a in names if a not in actions]
    if missing:
        raise ValueError(f"no action for agent {missing[0]!r}: step() needs one action for each of {live}; allowed "
                         "actions: " + ", ".join(f"{i}={n}" for i, n in enumerate(task.actions)))
    return [check(a, actions[a]) for a in names]


class Tally:
    """What a discrete team env counts in an episode (steps, time, collisions, balls sorted into each bin) and
    the checks every one of them makes (its constructor's arguments, a step on a live episode)."""

    def _sorted(self, held_before: int, held_after: int, loc: int) -> None:
        """A robot that held ``held_before`` holds ``held_after`` at ``loc``: a ball dropped into a bin counts."""
        if held_before and not held_after and loc >= 2:
            self._bins[held_before - 1][loc - 2] += 1
            if held_before - 1 == loc - 2:
                self._correct += 1
            else:
                self._wrong += 1

    def _reset_counters(self) -> None:
        C = self.task.n_colors
        self._steps = 0
        self._time = 0.0
        self._minor = self._major = 0
        self._correct = self._wrong = 0
        self._bins = [[0] * C for _ in range(C)]
        self._floor = [0] * C

    def _check_arguments(self, config, model, observation: str, render_mode: str | None) -> None:
        """The constructor's arguments: a ``ValueError`` naming what is wrong and what is allowed."""
        if config is not None and not isinstance(config, TaskConfig):
            raise ValueError(f"config must be a TaskConfig, got {type(config).__name__}")
        if model is not None and config is not None and model.config != config:
            raise ValueError("model was built for another configuration than config")
        if observation not in ("fields", "index"):
            raise ValueError(f"observation={observation!r} is invalid: allowed 'fields' or 'index'")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is invalid: allowed {self.metadata['render_modes']} or None")

    def _check_live(self) -> None:
        """``step()`` before ``reset()`` or after the episode ended is a ``RuntimeError``."""
        if not self._was_reset:
            raise RuntimeError("step() called before reset(); call reset() first")
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")


class TeamEnv(ParallelEnv, Tally):
    """The two-robot discrete sorting env (see module docstring)."""

    metadata = {"name": "ballsort_discrete_team_v0", "render_modes": ["human", "ansi", "rgb_array"],
                "render_fps": 4, "is_parallelizable": True}

    def __init__(self, config: TaskConfig | None = None, *, observation: str = "fields",
                 render_mode: str | None = None, model: TeamModel | None = None):
        self._check_arguments(config, model, observation, render_mode)
        self.model = model if model is not None else TeamModel(config)
        m = self.model
        self.task = m.task
        self.config = m.config
        self.render_mode = render_mode
        self.observation_mode = observation
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        S, A = m.n_states, m.n_actions
        self._S, self._A = S, A
        tab = m.codec.table.astype(np.int64)
        self._obs_tables = (tab, np.ascontiguousarray(tab[:, m.swap_roles]))
        if observation == "fields":
            radices = m.codec.radices
            self.observation_spaces = {a: spaces.MultiDiscrete(radices) for a in AGENTS}
        else:
            self.observation_spaces = {a: spaces.Discrete(S) for a in AGENTS}
        self.action_spaces = {a: spaces.Discrete(A) for a in AGENTS}
        self.state_space = spaces.MultiDiscrete(m.codec.radices)
        # sampling tables and per-state lookups (Python objects: the scalar step path)
        self._E = SamplingTable(m.E_step)
        self._L = SamplingTable(m.L_step)
        # interaction kind of each robot's (state, action) and the context of a pair of kinds (-1: none)
        self._kindE = m.kind[0].astype(np.int64).ravel().tolist()
        self._kindL = m.kind[1].astype(np.int64).ravel().tolist()
        self._ctx_of = m.ctx_of_kinds.tolist()
        self._ctx_offset = m.ctx_offset.tolist()
        self._outcome_cum = np.cumsum(m.outcome_prob, axis=1).tolist()
        self._interaction = m.interaction.tolist()
        self._locked = m.locked.tolist()
        self._lock_next = m.lock_next.tolist()
        self._major_next = m.major_next.tolist()
        self._terminal = m.terminal.tolist()
        self._RE = LazyRows(m.R_local[0])
        self._RL = LazyRows(m.R_local[1])
        F = self.task.team_fields
        self._locE, self._heldE = tab[:, F["location_E"]].tolist(), tab[:, F["held_E"]].tolist()
        self._locL, self._heldL = tab[:, F["location_L"]].tolist(), tab[:, F["held_L"]].tolist()
        self._left_total = m.left.sum(axis=1).tolist()
        valid = m.action_masks.astype(np.int8)
        self._masks = (valid[0], valid[1])
        self._durE = LazyRows(m.step_seconds[0])
        self._durL = LazyRows(m.step_seconds[1])
        self._lock_dur = float(self.config.durations.noop)
        self._penalty = float(self.config.interaction_penalty)
        self.np_random, _ = seeding.np_random(None)
        self._s = m.start
        self._was_reset = False
        self._reset_counters()

    # ------------------------------------------------------------------ PettingZoo API
    def observation_space(self, agent: str):
        return self.observation_spaces[agent]

    def action_space(self, agent: str):
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.np_random, _ = seeding.np_random(seed)
        s = start_state(options, self.model.start, self._S)
        self._s = s
        self.agents = list(AGENTS)
        self._was_reset = True
        self._reset_counters()
        if self.render_mode == "human":
            self.render()
        return self._observe(s), self._infos(s, "none")

    def step(self, actions: dict[str, Any]):
        self._check_live()
        aE, aL = self._check_actions(actions)
        s = self._s
        rand = self.np_random.random
        outcome = "none"
        if self._locked[s]:
            s2 = self._lock_next[s]
            dt = self._lock_dur
        else:
            dt = max(self._durE[s][aE], self._durL[s][aL])
            k = s * self._A
            ctx = self._ctx_of[self._kindE[k + aE]][self._kindL[k + aL]]
            drawn = 0
            if ctx >= 0:
                ctx += self._ctx_offset[s]
                drawn = bisect_right(self._outcome_cum[ctx], rand(), 0, 2)
            if drawn == MINOR:
                s2 = s
                outcome = "minor"
                self._minor += 1
            elif drawn == MAJOR:
                s2 = self._major_next[s]
                outcome = "major"
                self._major += 1
                for held in (self._heldE[s], self._heldL[s]):
                    if held:
                        self._floor[held - 1] += 1
            else:
                mid = self._E.sample(aE * self._S + s, rand())
                self._sorted(self._heldE[s], self._heldE[mid], self._locE[s])
                s2 = self._L.sample(aL * self._S + mid, rand())
                self._sorted(self._heldL[mid], self._heldL[s2], self._locL[mid])
        r = self._penalty if self._interaction[s] else self._RE[s][aE] + self._RL[s][aL]
        self._s = s2
        self._steps += 1
        self._time += dt
        term = self._terminal[s2]
        trunc = (not term) and self._steps >= self.config.max_steps
        obs = self._observe(s2)
        infos = self._infos(s2, outcome)
        rewards = {"expert": r, "learner": r}
        terminations = {"expert": term, "learner": term}
        truncations = {"expert": trunc, "learner": trunc}
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The joint state fields (``model.codec.names``), the same for every agent."""
        return self._obs_tables[0][self._s].copy()

    def render(self):
        if self.render_mode is None:
            return None
        f = self.model.codec.decode(self._s)
        robots = [(f["location_E"], f["arm_E"], f["held_E"]), (f["location_L"], f["arm_L"], f["held_L"])]
        left = self.model.left[self._s]
        bins = np.asarray(self._bins)
        if self.render_mode in ("ansi", "human"):
            text = text_scene(self.task, robots, left, bins, self._floor, bool(f["lock"]), names=AGENTS)
            if self.render_mode == "human":  # as PettingZoo's text envs do: print it, return None
                print(text)
                return None
            return text
        return draw_scene(self.task, robots, left, bins, self._floor, bool(f["lock"]))

    def close(self):
        pass

    # ------------------------------------------------------------------ helpers
    @property
    def state_index(self) -> int:
        """Joint state index of the current state."""
        return self._s

    def check_action(self, agent: str, action) -> int:
        """``action`` of ``agent`` as an int, or ``ValueError`` naming the agent and the allowed actions."""
        if agent not in AGENTS:
            raise ValueError(f"unknown agent {agent!r}; the agents are {list(AGENTS)}")
        if type(action) is int and 0 <= action < self._A:
            return action
        return self.task.check_action(action, f"agent {agent!r}")

    def _check_actions(self, actions) -> tuple[int, int]:
        aE, aL = checked_actions(actions, AGENTS, self.agents, self.check_action, self.task)
        return aE, aL

    def _observe(self, s: int):
        if self.observation_mode == "index":
            return {"expert": np.int64(s), "learner": np.int64(s)}
        return {"expert": self._obs_tables[0][s].copy(), "learner": self._obs_tables[1][s].copy()}

    def _infos(self, s: int, outcome: str) -> dict[str, dict[str, Any]]:
        in_hands = (self._heldE[s] > 0) + (self._heldL[s] > 0)
        floor = sum(self._floor)
        common = {
            "collision": outcome,
            "collisions_minor": self._minor,
            "collisions_major": self._major,
            "sorted_correctly": self._correct,
            "sorted_wrongly": self._wrong,
            "balls": {"table": self._left_total[s], "hands": in_hands,
                      "bins": self._correct + self._wrong, "floor": floor},
            "sorted_into": [row[:] for row in self._bins],
            "elapsed_time": self._time,
            "interaction": self._interaction[s],
            "state": s,
        }
        return {"expert": {"action_mask": self._masks[0][s].copy(), **common},
                "learner": {"action_mask": self._masks[1][s].copy(), **common}}


def parallel_env(config: TaskConfig | None = None, *, timing: str = "sync", **kwargs) -> TeamEnv:
    """The discrete team env (PettingZoo Parallel API); ``TaskConfig(n_robots=3)`` or more gives the env of a
    crowd at the table (:class:`sortenv.crowd_env.CrowdEnv`, agents ``expert_0, ..., learner``, ``agents=``
    to name them).  ``timing="sync"`` (the default, the
    paper's abstraction): both robots step at once; ``"async"``: each robot's action lasts its own
    duration and only the robots whose action ended choose again
    (:class:`sortenv.async_team_env.AsyncTeamEnv`, which takes ``tick=`` and an ``AsyncTeamModel`` as ``model=``)."""
    model = kwargs.get("model")
    source = config if config is not None else getattr(model, "config", None)
    n_robots = source.n_robots if isinstance(source, TaskConfig) else 2  # a bad config: the env says what is wrong
    if n_robots > 2:
        if timing != "sync":
            raise ValueError(f"timing={timing!r} is for two robots; TaskConfig.n_robots={n_robots} steps all robots at "
                             "once (timing='sync')")
        from sortenv.crowd_env import CrowdEnv

        return CrowdEnv(config, **kwargs)
    if timing == "sync":
        return TeamEnv(config, **kwargs)
    if timing == "async":
        from sortenv.async_team_env import AsyncTeamEnv

        return AsyncTeamEnv(config, **kwargs)
    raise ValueError(f"timing={timing!r} is invalid: allowed 'sync' (both robots step at once) or 'async' "
                     "(each action lasts its own duration)")


def raw_env(config: TaskConfig | None = None, **kwargs):
    """The AEC version of the same env (PettingZoo's parallel-to-AEC conversion; an invalid
    action raises in the ``step()`` that gives it); ``timing=`` as :func:`parallel_env`."""
    from sortenv._aec import CheckedAEC

    return CheckedAEC(parallel_env(config, **kwargs))


env = raw_env
