"""Three or more robots, one table: the discrete team env of a crowd (PettingZoo Parallel API).

``discrete_team_v0.parallel_env(TaskConfig(n_robots=3))`` builds it.  Agents
``"expert_0"``, ..., ``"expert_<N-2>"``, ``"learner"`` (:func:`sortenv.crowd.robot_names`, or
``agents=`` names of your own, one per robot in robot order).  Each step every robot acts at once;
the joint transition is sampled from :class:`sortenv.crowd.CrowdModel`'s tables: each interacting
pair of robots at the table draws its outcome from the hidden interaction model (a minor collision
costs the team the step, a major one locks the pair's arms for ``lock_steps`` steps and drops what
they held), otherwise the robots' individual dynamics compose in robot order.

Per-agent observation (``observation="fields"``): ``MultiDiscrete``, the joint state seen from the
agent (:class:`sortenv.crowd.CrowdViews`, the MuJoCo crowd env's ``task`` too): ``[own location, own arm,
own held, then each other robot's in robot order, left_<color>..., lock, locked (bit 0 its own arm, then
the others'), own transit, each other's transit]`` (``env.views.names``); ``observation="index"``: the
joint state index.  ``state()`` is the joint state's fields in the model's order.  Every agent
receives the team reward (the flat penalty for the robots at an interaction's table, every other
robot's own reward: :attr:`sortenv.crowd.CrowdModel.own_reward`).  ``info[agent]`` has what the
two-robot env's has: ``action_mask``, ``collision`` (the worst outcome this step), counts
``collisions_minor`` and ``collisions_major`` of colliding pairs, ``collisions_by_pair``
(``{"<agent>/<agent>": {"minor": n, "major": n}}`` for every pair), ``sorted_correctly``,
``sorted_wrongly``, ``balls``, ``sorted_into``, ``elapsed_time`` (a joint step lasts as long as the
slowest robot's step), ``interaction``, ``state``.
"""

from __future__ import annotations

from bisect import bisect_right
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from sortenv.crowd import CrowdModel, CrowdViews, robot_names
from sortenv.discrete_solo import LazyRows, SamplingTable, start_state
from sortenv.discrete_team_v0 import Tally, checked_actions
from sortenv.render import draw_scene, text_scene
from sortenv.task import TaskConfig
from sortenv.team import MAJOR, MINOR, OUTCOMES

__all__ = ["CrowdEnv"]


class CrowdEnv(ParallelEnv, Tally):
    """The discrete sorting env of ``config.n_robots`` robots (see the module docstring)."""

    metadata = {"name": "ballsort_discrete_team_v0", "render_modes": ["human", "ansi", "rgb_array"],
                "render_fps": 4, "is_parallelizable": True}

    def __init__(self, config: TaskConfig | None = None, *, observation: str = "fields",
                 render_mode: str | None = None, model: CrowdModel | None = None, agents=None):
        self._check_arguments(config, model, observation, render_mode)
        self.model = m = model if model is not None else CrowdModel(config)
        self.task, self.config, N = m.task, m.config, m.n_robots
        names = robot_names(N) if agents is None else tuple(agents)
        if len(names) != N or len(set(names)) != N or not all(isinstance(a, str) and a for a in names):
            raise ValueError(f"agents={agents!r} is invalid: {N} distinct non-empty names, one per robot in robot order")
        self.names = names
        self.possible_agents = list(names)
        self.agents: list[str] = []
        self.render_mode, self.observation_mode = render_mode, observation
        S, A = m.n_states, m.n_actions
        self._S, self._A, self._N = S, A, N
        #: each robot's view of the joint state, the MuJoCo crowd env's ``task`` observation too
        self.views = CrowdViews(m.fields_layout, N)
        if observation == "fields":
            self.observation_spaces = {a: spaces.MultiDiscrete(self.views.radices) for a in names}
        else:
            self.observation_spaces = {a: spaces.Discrete(S) for a in names}
        self.action_spaces = {a: spaces.Discrete(A) for a in names}
        self.state_space = spaces.MultiDiscrete(m.codec.radices)
        self._steps_tables = [SamplingTable(P) for P in m.steps]
        self._kind = [LazyRows(m.kind[r]) for r in range(N)]
        self._ctx_of = m.ctx_of_kinds.tolist()
        self._ctx_offset = m.ctx_offset.tolist()
        self._outcome_cum = np.cumsum(m.outcome_prob, axis=1).tolist()
        self._pairs = m.pairs
        self._interaction = m.interaction.tolist()
        self._countdown = m.countdown.tolist()
        self._terminal = m.terminal.tolist()
        self._R = [LazyRows(m.R_local[r]) for r in range(N)]
        self._own = m.own_reward.tolist()
        self._dur = [LazyRows(m.step_seconds[r]) for r in range(N)]
        self._loc = m.location.tolist()
        self._held = m.held.tolist()
        self._left_total = m.left.sum(axis=1).tolist()
        self._masks = m.action_masks.astype(np.int8)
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
        self._s = start_state(options, self.model.start, self._S)
        self.agents = list(self.names)
        self._was_reset = True
        self._reset_counters()
        if self.render_mode == "human":
            self.render()
        return self._observe(self._s), self._infos(self._s, "none")

    def step(self, actions: dict[str, Any]):
        self._check_live()
        acts = self._check_actions(actions)
        s, rand, N = self._s, self.np_random.random, self._N
        kinds = [self._kind[r][s][acts[r]] for r in range(N)]
        majors, minors = 0, 0
        for i, j in self._pairs:
            ctx = self._ctx_of[kinds[i]][kinds[j]]
            if ctx >= 0:
                drawn = bisect_right(self._outcome_cum[ctx + self._ctx_offset[s]], rand(), 0, 2)
                if drawn == MAJOR:
                    majors |= (1 << i) | (1 << j)
                    self._major += 1
                    self._by_pair[(i, j)][1] += 1
                elif drawn == MINOR:
                    minors += 1
                    self._minor += 1
                    self._by_pair[(i, j)][0] += 1
        if majors:
            outcome = "major"
            s2 = int(self.model.major_next(majors)[s])
            for r in range(N):
                held = self._held[r][s]
                if (majors >> r) & 1 and held:
                    self._floor[held - 1] += 1
        elif minors:
            outcome, s2 = "minor", self._countdown[s]
        else:
            outcome, mid = "none", s
            for r in range(N):
                nxt = self._steps_tables[r].sample(acts[r] * self._S + mid, rand())
                self._sorted(self._held[r][mid], self._held[r][nxt], self._loc[r][mid])
                mid = nxt
            s2 = self._countdown[mid]
        r_team = (self._penalty if self._interaction[s] else 0.0) + sum(
            self._R[r][s][acts[r]] for r in range(N) if self._own[r][s])
        self._time += max(self._dur[r][s][acts[r]] for r in range(N))
        self._s = s2
        self._steps += 1
        term = self._terminal[s2]
        trunc = (not term) and self._steps >= self.config.max_steps
        obs, infos = self._observe(s2), self._infos(s2, outcome)
        names = self.names
        rewards = dict.fromkeys(names, r_team)
        terminations, truncations = dict.fromkeys(names, term), dict.fromkeys(names, trunc)
        if term or trunc:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The joint state fields (``model.codec.names``), the same for every agent."""
        return self.model.fields[self._s].astype(np.int64)

    def render(self):
        if self.render_mode is None:
            return None
        f = self.model.codec.decode(self._s)
        robots = [(f[f"location_{r}"], f[f"arm_{r}"], f[f"held_{r}"]) for r in range(self._N)]
        locked = [bool((f["locked"] >> r) & 1) for r in range(self._N)]
        left, bins = self.model.left[self._s], np.asarray(self._bins)
        if self.render_mode in ("ansi", "human"):
            text = text_scene(self.task, robots, left, bins, self._floor, locked, names=self.names)
            if self.render_mode == "human":
                print(text)
                return None
            return text
        return draw_scene(self.task, robots, left, bins, self._floor, locked)

    def close(self):
        pass

    # ------------------------------------------------------------------ helpers
    @property
    def state_index(self) -> int:
        return self._s

    def check_action(self, agent: str, action) -> int:
        """``action`` of ``agent`` as an int, or ``ValueError`` naming the agent and the allowed actions."""
        if agent not in self.names:
            raise ValueError(f"unknown agent {agent!r}; the agents are {list(self.names)}")
        if type(action) is int and 0 <= action < self._A:
            return action
        return self.task.check_action(action, f"agent {agent!r}")

    def _check_actions(self, actions) -> list[int]:
        return checked_actions(actions, self.names, self.agents, self.check_action, self.task)

    def _reset_counters(self) -> None:
        super()._reset_counters()
        self._by_pair = {p: [0, 0] for p in self._pairs}

    def _observe(self, s: int):
        if self.observation_mode == "index":
            return {a: np.int64(s) for a in self.names}
        row = self.model.fields[s]
        return {a: self.views.view(row, r) for r, a in enumerate(self.names)}

    def _infos(self, s: int, outcome: str) -> dict[str, dict[str, Any]]:
        if outcome not in OUTCOMES:  # pragma: no cover - set above
            raise AssertionError(outcome)
        common = {
            "collision": outcome, "collisions_minor": self._minor, "collisions_major": self._major,
            "sorted_correctly": self._correct, "sorted_wrongly": self._wrong,
            "balls": {"table": self._left_total[s], "hands": sum(self._held[r][s] > 0 for r in range(self._N)),
                      "bins": self._correct + self._wrong, "floor": sum(self._floor)},
            "sorted_into": [row[:] for row in self._bins], "elapsed_time": self._time,
            "interaction": self._interaction[s], "state": s,
            "collisions_by_pair": {f"{self.names[i]}/{self.names[j]}": {"minor": n[0], "major": n[1]}
                                   for (i, j), n in self._by_pair.items()},
        }
        return {a: {"action_mask": self._masks[r, s].copy(), **common} for r, a in enumerate(self.names)}
