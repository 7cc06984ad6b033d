"""``BallSort-v0``: one robot sorts the table alone, sampled from the tabular model.

Observation (``observation="fields"``, the default) is ``MultiDiscrete`` over the state
fields ``[location, arm, held, left_<color>..., transit]`` (see :mod:`sortenv.task` for the
value names; ``transit`` is the steps still to go en route); ``observation="index"`` gives
the flat state index as ``Discrete(S)``.
Actions are ``Discrete(A)`` (eight for two colors).  The reward is ``phi(s, a) @ weights``
from the configuration.  The episode terminates when the table and the hand are empty and
truncates after ``config.max_steps`` steps.  ``info`` has ``action_mask`` (int8, 1 where the
action's precondition holds), ``sorted_correctly``, ``sorted_wrongly``, ``sorted_into``
(``sorted_into[color][bin]``: balls of each color dropped into each bin), ``elapsed_time``
(seconds of task time) and ``state`` (the flat state index).

``reset(options={"state": s})`` starts from state index ``s`` instead of the start state.
"""

from __future__ import annotations

from bisect import bisect_right
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import logger, spaces

from sortenv.render import draw_scene, text_scene
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig

__all__ = ["BallSortEnv", "LazyRows", "SamplingTable", "start_state"]


def start_state(options: dict[str, Any] | None, start: int, n_states: int) -> int:
    """The state a reset starts from: ``options["state"]`` if given (checked), else ``start``.
    Unknown options are ignored with a warning (PettingZoo's API test passes some)."""
    if not options:
        return start
    unknown = set(options) - {"state"}
    if unknown:
        logger.warn(f"ignoring unknown reset options {sorted(unknown)}; this env reads only 'state'")
    s = int(options.get("state", start))
    if not 0 <= s < n_states:
        raise ValueError(f"options['state']={s} is out of range 0..{n_states - 1}")
    return s


class LazyRows:
    """``rows[s]`` is ``array[s].tolist()``, made the first time it is asked for and kept: a per-state
    table of Python lists for the scalar step path whose memory grows with the states an env visits,
    not with the state space."""

    __slots__ = ("_array", "_rows")

    def __init__(self, array: np.ndarray):
        self._array, self._rows = array, {}

    def __getitem__(self, s: int) -> list:
        r = self._rows.get(s)
        if r is None:
            r = self._rows[s] = self._array[s].tolist()
        return r


def row_cumulative(P) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(indptr, indices, cum)`` of a CSR matrix, ``cum`` the within-row cumulative probabilities
    (what :class:`SamplingTable` and the batched envs' :class:`sortenv.vector.CsrSampler` sample from)."""
    P = P.tocsr()
    cum = np.cumsum(P.data)
    start = np.concatenate([[0.0], cum])[P.indptr[:-1]]
    within = cum - np.repeat(start, np.diff(P.indptr))
    return P.indptr.astype(np.int64), P.indices.astype(np.int64), within


def solo_model(config, model, observation: str) -> SoloModel:
    """The absorbing :class:`~sortenv.tabular.SoloModel` an env of ``config`` samples from (``model`` if
    given and right, else built), the arguments checked as ``BallSort-v0`` checks them."""
    if config is not None and not isinstance(config, TaskConfig):
        raise ValueError(f"config must be a TaskConfig, got {type(config).__name__}")
    if model is not None and (not model.absorbing or (config is not None and model.config != config)):
        raise ValueError("model must be the absorbing SoloModel of the same configuration")
    if observation not in ("fields", "index"):
        raise ValueError(f"observation={observation!r} is invalid: allowed 'fields' or 'index'")
    return model if model is not None else SoloModel(config)


class SamplingTable:
    """Row sampler over a CSR transition matrix: ``sample(k, u)`` returns the column drawn from row
    ``k`` by the uniform number ``u``: the first entry whose within-row cumulative probability
    exceeds ``u``.

    The matrix stays in numpy arrays (12 bytes per non-zero); a row is turned into the Python
    lists of the fast scalar path the first time it is sampled, so the memory grows with the rows
    an env visits, not with the state space (a Python list per non-zero costs about 60 bytes: 1 GB
    of the two-robot env at 12 balls of three colors)."""

    def __init__(self, P):
        self._indptr, self._indices, self._cum = row_cumulative(P)
        self._rows: dict[int, tuple[list, list]] = {}

    def row(self, k: int) -> tuple[list, list]:
        """Row ``k`` as ``(columns, within-row cumulative probabilities)`` (lists, kept)."""
        r = self._rows.get(k)
        if r is None:
            lo, hi = int(self._indptr[k]), int(self._indptr[k + 1])
            r = self._rows[k] = (self._indices[lo:hi].tolist(), self._cum[lo:hi].tolist())
        return r

    def sample(self, k: int, u: float) -> int:
        cols, cum = self._rows.get(k) or self.row(k)
        return cols[bisect_right(cum, u, 0, len(cum) - 1)]


class BallSortEnv(gym.Env):
    """One robot sorting balls into bins (see module docstring)."""

    metadata = {"render_modes": ["human", "ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, config: TaskConfig | None = None, *, observation: str = "fields",
                 render_mode: str | None = None, model: SoloModel | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is invalid: allowed {self.metadata['render_modes']} or None")
        self.model = solo_model(config, model, observation)
        self.task = self.model.task
        self.config = self.model.config
        self.render_mode = render_mode
        self.observation_mode = observation
        m = self.model
        S, A = m.n_states, m.n_actions
        self.action_space = spaces.Discrete(A)
        if observation == "fields":
            self.observation_space = spaces.MultiDiscrete(m.codec.radices)
            self._obs = m.codec.table.astype(np.int64)
        else:
            self.observation_space = spaces.Discrete(S)
            self._obs = None
        self._table = SamplingTable(m.P)
        self._R = m.reward().tolist()
        self._mask = m.valid.astype(np.int8)
        self._loc = m.loc.tolist()
        self._held = m.held.tolist()
        self._terminal = m.terminal.tolist()
        self._dur = m.step_seconds.tolist()
        self._S, self._A = S, A
        self._s = m.start
        self._was_reset = False
        self._steps = 0
        self._time = 0.0
        self._bins = np.zeros((self.task.n_colors, self.task.n_colors), dtype=np.int64)
        self._correct = self._wrong = 0

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        s = start_state(options, self.model.start, self._S)
        self._s = s
        self._steps = 0
        self._time = 0.0
        self._bins[:] = 0
        self._correct = self._wrong = 0
        self._was_reset = True
        if self.render_mode == "human":
            self.render()
        return self._observe(s), self._info(s)

    def step(self, action):
        if not self._was_reset:
            raise RuntimeError("step() called before reset(); call reset() first")
        if type(action) is not int or not 0 <= action < self._A:
            action = self.task.check_action(action)
        s = self._s
        s2 = self._table.sample(action * self._S + s, self.np_random.random())
        held = self._held[s]
        if held and not self._held[s2]:
            loc = self._loc[s]
            if loc >= 2:
                self._bins[held - 1, loc - 2] += 1
                if held - 1 == loc - 2:
                    self._correct += 1
                else:
                    self._wrong += 1
        self._s = s2
        self._steps += 1
        self._time += self._dur[s][action]
        terminated = self._terminal[s2]
        truncated = (not terminated) and self._steps >= self.config.max_steps
        if self.render_mode == "human":
            self.render()
        return self._observe(s2), self._R[s][action], terminated, truncated, self._info(s2)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='human', 'ansi' or 'rgb_array'")
            return None
        f = self.model.codec.decode(self._s)
        robot = [(f["location"], f["arm"], f["held"])]
        left = self.model.left[self._s]
        floor = np.zeros(self.task.n_colors, dtype=int)
        if self.render_mode in ("ansi", "human"):
            text = text_scene(self.task, robot, left, self._bins, floor)
            if self.render_mode == "human":  # a text env's human mode prints the scene
                print(text)
                return None
            return text
        return draw_scene(self.task, robot, left, self._bins, floor)

    def action_masks(self) -> np.ndarray:
        """Boolean mask of the actions whose precondition holds now (sb3-contrib's MaskablePPO
        calls this; it is ``info["action_mask"]`` as bools)."""
        return self._mask[self._s].astype(bool)

    # ------------------------------------------------------------------ helpers
    @property
    def state_index(self) -> int:
        """Flat index of the current state (for tabular solvers)."""
        return self._s

    def _observe(self, s: int):
        return self._obs[s].copy() if self._obs is not None else np.int64(s)

    def _info(self, s: int) -> dict[str, Any]:
        return {
            "action_mask": self._mask[s].copy(),
            "sorted_correctly": self._correct,
            "sorted_wrongly": self._wrong,
            "sorted_into": self._bins.tolist(),
            "elapsed_time": self._time,
            "state": s,
        }
