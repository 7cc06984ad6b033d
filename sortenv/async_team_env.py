"""The two-robot discrete env with asynchronous timing (``discrete_team_v0.parallel_env(timing="async")``).

Each robot's action runs for its own duration on the time grid of
:class:`sortenv.async_team.AsyncTeamModel` (drawn when it starts, as the model draws it); a ``step``
advances to the next moment an action ends
(a decision epoch) and samples it from the model's rules: the actions that end take effect, two
actions that overlap at the table interact (their kinds: what each robot is doing meanwhile), a
robot still running keeps its remaining time.  The PettingZoo parallel API stays as it is: every
live agent sends an action each step, but only the robots whose action ended are asked for a new
one.  **Busy or free**: a busy robot has ``info[agent]["busy"]`` true, an action mask with the one
action ``noop`` ("continue"; whatever it sends is checked, then ignored) and a non-zero ``run``
field in its observation; a free robot has ``busy`` false and the mask of the actions whose
precondition holds (an action outside it is taken as a wait, ``noop``).

Observation (``"fields"``): the synchronous env's per-agent fields, then ``own run, own rem, other
run, other rem`` (``run``: 0 free, ``1 + a`` running action ``a``; ``rem``: grid ticks still to go
on it), :attr:`AsyncTeamModel.fields` with the robot's own first; ``"index"``: the async state.
``info[agent]`` has the synchronous env's keys (``elapsed_time`` is the real time of the task,
the sum of the epochs' lengths) and ``busy``, ``remaining_time`` (seconds still to go on its own
action, 0 when free), ``epoch_time`` (this step's seconds) and ``base_state`` (the synchronous
model's joint state); ``state`` is the async state index.
"""

from __future__ import annotations

from bisect import bisect_right
from typing import Any

import numpy as np
from gymnasium import spaces

from sortenv.async_team import DEFAULT_TICK, AsyncTeamModel
from sortenv.discrete_solo import start_state
from sortenv.discrete_team_v0 import AGENTS, TeamEnv
from sortenv.task import TaskConfig
from sortenv.team import MAJOR, MINOR

__all__ = ["AsyncTeamEnv"]


class AsyncTeamEnv(TeamEnv):
    """The two-robot discrete env, each robot's action lasting its own duration (module docstring).

    Args:
        config: the task (``drive_steps`` 1).
        observation: ``"fields"`` or ``"index"``.
        render_mode: as the synchronous env.
        tick: seconds of the time grid.
        model: an already built :class:`AsyncTeamModel` (its configuration and tick are used).
    """

    def __init__(self, config: TaskConfig | None = None, *, observation: str = "fields",
                 render_mode: str | None = None, tick: float = DEFAULT_TICK, model: AsyncTeamModel | None = None):
        if model is not None and not isinstance(model, AsyncTeamModel):
            raise ValueError(f"model must be an AsyncTeamModel for timing='async', got {type(model).__name__}")
        if model is not None and config is not None and model.config != config:
            raise ValueError("model was built for another configuration than config")
        am = model if model is not None else AsyncTeamModel(config, tick=tick)
        super().__init__(am.config, observation=observation, render_mode=render_mode, model=am.team)
        self.async_model = am
        self.timing = "async"
        radices = am.fields.radices
        if observation == "fields":
            self.observation_spaces = {a: spaces.MultiDiscrete(radices[am.views[r]]) for r, a in enumerate(AGENTS)}
        else:
            self.observation_spaces = {a: spaces.Discrete(am.n_states) for a in AGENTS}
        self.state_space = spaces.MultiDiscrete(radices)
        self._short, self._p_long, self._lock_ticks = am.short.tolist(), am.p_long.tolist(), am.lock_ticks
        self._tick = am.tick
        self._noop = self.task.NOOP
        self._valid = (self._masks[0].astype(bool).tolist(), self._masks[1].astype(bool).tolist())
        self._busy_mask = np.zeros(self._A, dtype=np.int8)
        self._busy_mask[self._noop] = 1
        self._keys, self._kmax = am.key, am._kmax
        self._base, self._busy, self._runs, self._rems = (v.tolist() for v in (am.base, am.busy, am.run, am.rem))
        self._x = am.start
        self._run = [-1, -1]
        self._rem = [0, 0]
        self._dt = 0.0

    # ------------------------------------------------------------------ PettingZoo API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, infos = super().reset(seed=seed, options=None)
        am = self.async_model
        self._set(start_state(options, am.start, am.n_states))
        self._dt = 0.0
        return self._observe(self._s), self._infos(self._s, "none")

    def step(self, actions: dict[str, Any]):
        self._check_live()
        a = list(self._check_actions(actions))
        b, rand = self._s, self.np_random.random
        r = self._reward(b, a)
        outcome = "none"
        if self._locked[b]:
            dt, b2, run, rem = self._lock_ticks, self._lock_next[b], [-1, -1], [0, 0]
        else:
            dt, b2, run, rem, outcome = self._epoch(b, a, rand)
        self._set(self._index(b2, *_busy_of(run, rem)) if not self._terminal[b2] else self._index(b2, -1, -1, 0))
        self._steps += 1
        self._dt = dt * self._tick
        self._time += self._dt
        term = self._terminal[b2]
        trunc = (not term) and self._steps >= self.config.max_steps
        rewards = {"expert": r, "learner": r}
        obs, infos = self._observe(self._s), self._infos(self._s, outcome)
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, {g: term for g in AGENTS}, {g: trunc for g in AGENTS}, infos

    def state(self) -> np.ndarray:
        """The async state's fields (:attr:`AsyncTeamModel.fields`, the expert's first)."""
        return self.async_model.state_fields(self._x)

    @property
    def state_index(self) -> int:
        """Async state index of the current state."""
        return self._x

    # ------------------------------------------------------------------ the decision epoch
    def _actions(self, b: int, a: list[int]) -> list[int]:
        """Each robot's action this epoch: its running one if busy, a wait for one outside its mask."""
        return [self._run[r] if self._run[r] >= 0 else (a[r] if self._valid[r][b][a[r]] else self._noop)
                for r in (0, 1)]

    def _reward(self, b: int, a: list[int]) -> float:
        if self._interaction[b]:
            return self._penalty
        act = self._actions(b, a)
        return ((self._RE[b][act[0]] if self._run[0] < 0 else 0.0)
                + (self._RL[b][act[1]] if self._run[1] < 0 else 0.0))

    def _epoch(self, b: int, a: list[int], rand):
        """One decision epoch from base state ``b``: ``(ticks, next base, runs, remaining, outcome)``."""
        aE, aL = self._actions(b, a)
        t = [self._rem[0] if self._run[0] >= 0 else self._duration(aE, self._locE[b], rand),
             self._rem[1] if self._run[1] >= 0 else self._duration(aL, self._locL[b], rand)]
        dt = min(t)
        k = b * self._A
        ctx = self._ctx_of[self._kindE[k + aE]][self._kindL[k + aL]]
        drawn = 0
        if ctx >= 0:
            drawn = bisect_right(self._outcome_cum[ctx + self._ctx_offset[b]], rand(), 0, 2)
        if drawn == MINOR:
            self._minor += 1
            return dt, b, [-1, -1], [0, 0], "minor"
        if drawn == MAJOR:
            self._major += 1
            for held in (self._heldE[b], self._heldL[b]):
                if held:
                    self._floor[held - 1] += 1
            return dt, self._major_next[b], [-1, -1], [0, 0], "major"
        mid = b
        if t[0] == dt:
            mid = self._E.sample(aE * self._S + b, rand())
            self._sorted(self._heldE[b], self._heldE[mid], self._locE[b])
        b2 = mid
        if t[1] == dt:
            b2 = self._L.sample(aL * self._S + mid, rand())
            self._sorted(self._heldL[mid], self._heldL[b2], self._locL[mid])
        run = [aE if t[0] > dt else -1, aL if t[1] > dt else -1]
        return dt, b2, run, [t[0] - dt, t[1] - dt], "none"

    def _duration(self, a: int, loc: int, rand) -> int:
        """Ticks of an action starting now at location ``loc``: its short duration, or one more with
        its probability."""
        p = self._p_long[a][loc]
        return self._short[a][loc] + (1 if p > 0.0 and rand() < p else 0)

    def _index(self, b: int, busy: int, run: int, rem: int) -> int:
        """:meth:`AsyncTeamModel.index` of one state, on the scalar path."""
        return int(self._keys.searchsorted(((b * 3 + busy + 1) * (self._A + 1) + run + 1) * self._kmax + rem))

    def _set(self, x: int) -> None:
        self._x, self._s = x, self._base[x]
        busy = self._busy[x]
        self._run = [self._runs[x] if busy == r else -1 for r in (0, 1)]
        self._rem = [self._rems[x] if busy == r else 0 for r in (0, 1)]

    # ------------------------------------------------------------------ observations and infos
    def _observe(self, s: int):
        if self.observation_mode == "index":
            return {"expert": np.int64(self._x), "learner": np.int64(self._x)}
        runs = [self._run[0] + 1, self._rem[0], self._run[1] + 1, self._rem[1]]
        own = np.array(runs, dtype=np.int64)
        return {"expert": np.concatenate([self._obs_tables[0][s], own]),
                "learner": np.concatenate([self._obs_tables[1][s], own[[2, 3, 0, 1]]])}

    def _infos(self, s: int, outcome: str) -> dict[str, dict[str, Any]]:
        infos = super()._infos(s, outcome)
        for r, agent in enumerate(AGENTS):
            busy = self._run[r] >= 0
            infos[agent].update(busy=busy, remaining_time=self._rem[r] * self._tick, epoch_time=self._dt,
                                base_state=s, state=self._x)
            if busy:
                infos[agent]["action_mask"] = self._busy_mask.copy()
        return infos


def _busy_of(run: list[int], rem: list[int]) -> tuple[int, int, int]:
    """``(busy, run, rem)`` of the async state from both robots' running actions (at most one)."""
    for r in (0, 1):
        if run[r] >= 0:
            return r, run[r], rem[r]
    return -1, -1, 0
