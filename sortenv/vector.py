"""Batched discrete envs: ``BallSort-v0`` and the two-robot team as native Gymnasium ``VectorEnv``s.

A batch of ``num_envs`` states is stepped at once with numpy, sampled from the same CSR tables
of :class:`sortenv.tabular.SoloModel` / :class:`sortenv.team.TeamModel` that the single envs
sample from, so no rule is restated.  Every sub-env is the single env run under the same seed:
sub-env ``i`` draws its uniforms from its own ``np.random.Generator`` (seeded as the single env's
``reset(seed=...)`` seeds it: ``reset(seed=n)`` gives sub-env ``i`` the seed ``n + i``, as
Gymnasium's ``SyncVectorEnv``), one uniform where the single env draws one, in the same order,
so its trajectory, rewards and info are bit for bit the single env's (tested step by step).
The uniforms are drawn ahead in blocks (``Generator.random(n)`` gives the same numbers as ``n``
calls of ``random()``), which is what makes the batch fast.

Autoreset follows Gymnasium 1.x's vector API (``metadata["autoreset_mode"]``,
https://farama.org/Vector-Autoreset-Mode): ``NEXT_STEP`` (default; the step after an episode
ends resets that sub-env and returns its first observation with reward 0), ``SAME_STEP`` (the
ending step resets at once; the last observation and info are in ``info["final_obs"]`` and
``info["final_info"]``) or ``DISABLED`` (the caller resets with
``reset(options={"reset_mask": mask})``).  ``info`` is a dict of arrays with a boolean mask
``"_<key>"`` per key, as ``SyncVectorEnv`` builds it; ``info["action_mask"]`` is ``(num_envs, A)``
and :meth:`TabularVectorEnv.action_masks` returns it as booleans.

* :class:`BallSortVectorEnv`: ``gymnasium.make_vec("BallSort-v0", num_envs=n,
  vectorization_mode="vector_entry_point")``.
* :class:`TeamVectorEnv`: the two-robot discrete env (:mod:`sortenv.discrete_team_v0`) with both
  robots controlled: action ``(num_envs, 2)`` ``[expert, learner]``, observation ``(num_envs, 2,
  F)`` (each agent's own view), the team reward; for multi-agent training with shared batches.
  The learner's role alone (the true expert inside) is ``solvers.vector_envs``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import logger, spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from sortenv.discrete_solo import row_cumulative, solo_model
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig
from sortenv.team import MAJOR, MINOR, OUTCOMES, TeamModel

__all__ = ["BallSortVectorEnv", "CsrSampler", "TabularVectorEnv", "TeamVectorEnv", "UniformStreams"]


class CsrSampler:
    """Row sampler over a CSR transition matrix for a batch of rows.

    ``sample(rows, u)`` returns, for each ``rows[i]``, the column of the first entry whose
    within-row cumulative probability exceeds ``u[i]`` (the last entry if none does): what
    :class:`sortenv.discrete_solo.SamplingTable` returns for one row (``bisect_right`` over the
    row but its last entry).  The rows are padded to the longest one (the last entry and the
    padding compare as ``inf``), so a batch is one gather, one comparison and one count.
    """

    def __init__(self, P):
        indptr, indices, cum = row_cumulative(P)
        lengths = np.diff(indptr)
        width = int(lengths.max(initial=1))
        n = len(lengths)
        col = np.arange(indptr[-1]) - np.repeat(indptr[:-1], lengths)
        row = np.repeat(np.arange(n), lengths)
        #: cum[k, j]: within-row cumulative probability of row k's entry j (inf: the last entry and beyond)
        self.cum = np.full((n, width), np.inf)
        keep = col < np.repeat(lengths, lengths) - 1
        self.cum[row[keep], col[keep]] = cum[keep]
        #: columns[k, j]: the column of row k's entry j (padding repeats the row's last column)
        self.columns = np.zeros((n, width), dtype=np.int64)
        self.columns[row, col] = indices
        last = np.maximum(indptr[1:] - 1, 0)
        for j in range(width):
            pad = j >= lengths
            self.columns[pad, j] = indices[last[pad]] if len(indices) else 0

    def sample(self, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        pos = (self.cum[rows] <= u[:, None]).sum(axis=1)
        return self.columns[rows, pos]


class UniformStreams:
    """One uniform stream per sub-env, each its own ``np.random.Generator``, drawn ahead in blocks.

    ``draw(idx)`` returns the next uniform of each sub-env in ``idx`` (distinct indices), the
    number the single env's ``np_random.random()`` would return next.
    """

    def __init__(self, n: int, block: int = 256):
        if block < 1:
            raise ValueError(f"block={block} is invalid: the streams draw at least one number at a time")
        self.block = int(block)
        self.generators: list[np.random.Generator | None] = [None] * n
        self._buf = np.zeros((n, self.block))
        self._pos = np.full(n, self.block, dtype=np.int64)
        self._rows = np.arange(n)

    def seed(self, i: int, seed: int | None) -> None:
        """Seed stream ``i`` as ``gymnasium.Env.reset(seed=seed)`` seeds an env (``None``: a random seed)."""
        self.generators[i], _ = seeding.np_random(seed)
        self._pos[i] = self.block

    def seeded(self, i: int) -> bool:
        return self.generators[i] is not None

    def draw(self, idx) -> np.ndarray:
        """``idx``: an index array of distinct sub-envs, or ``slice(None)`` for all of them."""
        pos = self._pos[idx].copy()  # a view when idx is a slice
        empty = pos >= self.block
        rows = self._rows[idx]
        if empty.any():
            for i in rows[empty]:
                self._buf[i] = self.generators[i].random(self.block)
            pos = np.where(empty, 0, pos)
        self._pos[idx] = pos + 1
        return self._buf[rows, pos]


def _check_num_envs(num_envs) -> int:
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs={num_envs!r} is invalid: expected a positive integer")
    return int(num_envs)


def _check_mode(mode) -> AutoresetMode:
    try:
        return mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
    except ValueError:
        raise ValueError(f"autoreset_mode={mode!r} is invalid: allowed {[m.value for m in AutoresetMode]} "
                         "(or a gymnasium.vector.AutoresetMode)") from None


def _masked(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``info`` with every ``"_<key>"`` mask restricted to ``mask`` (nested dicts too)."""
    out = {}
    for k, v in info.items():
        if k.startswith("_"):
            continue
        out[k] = _masked(v, mask) if isinstance(v, dict) else v
        out["_" + k] = info["_" + k] & mask
    return out


class TabularVectorEnv(VectorEnv):
    """Seeding, resets and autoreset of a batch of tabular sub-envs (the subclasses step them).

    A subclass sets the spaces and calls :meth:`_setup`, and defines ``_advance(idx, actions)``
    (step the sub-envs ``idx`` from ``self._s``, update their counters, return their rewards and
    the step's extra info arrays), ``_observe()``, ``_info(extra)`` and ``_reset_counters(mask)``.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def _setup(self, num_envs: int, *, start: int, n_states: int, terminal: np.ndarray, max_steps: int,
               autoreset_mode, block: int) -> None:
        self.num_envs = _check_num_envs(num_envs)
        self.autoreset_mode = _check_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._start, self._n_states, self._terminal, self._max_steps = start, n_states, terminal, max_steps
        self._streams = UniformStreams(self.num_envs, block)
        self._s = np.full(self.num_envs, start, dtype=np.int64)
        self._steps = np.zeros(self.num_envs, dtype=np.int64)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._was_reset = False
        self._all = np.ones(self.num_envs, dtype=bool)
        self._index = np.arange(self.num_envs)
        space = self.single_action_space
        self._n_actions = np.asarray(space.nvec if isinstance(space, spaces.MultiDiscrete) else space.n)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        """Reset the sub-envs (all, or those of ``options["reset_mask"]``); ``seed``: ``None``, an
        int ``n`` (sub-env ``i`` gets ``n + i``) or a list of one seed (or ``None``) per sub-env;
        ``options["state"]``: a state index, or one per sub-env, to start from."""
        seeds = self._seed_list(seed)
        options = dict(options or {})
        mask = self._reset_mask(options.pop("reset_mask", None))
        unknown = set(options) - {"state"}
        if unknown:
            logger.warn(f"ignoring unknown reset options {sorted(unknown)}; this env reads only 'state' and 'reset_mask'")
        states = self._start_states(options.get("state"))
        for i in np.flatnonzero(mask):
            if seeds[i] is not None or not self._streams.seeded(i):
                self._streams.seed(i, seeds[i])
        self._restart(mask, states)
        self._was_reset = True
        return self._observe(), self._info(None)

    def step(self, actions):
        if not self._was_reset:
            raise RuntimeError("step() called before reset(); call reset() first")
        actions = self._check_actions(actions)
        mode, n = self.autoreset_mode, self.num_envs
        if mode is AutoresetMode.DISABLED and self._done.any():
            raise RuntimeError(f"sub-envs {np.flatnonzero(self._done).tolist()} have ended and autoreset is disabled: "
                               "reset them with reset(options={'reset_mask': mask}) before stepping")
        resetting = self._done.copy() if mode is AutoresetMode.NEXT_STEP else np.zeros(n, dtype=bool)
        go = ~resetting
        any_reset = resetting.any()
        idx = np.flatnonzero(go) if any_reset else slice(None)
        rewards = np.zeros(n)
        r, extra = self._advance(idx, actions[idx])
        rewards[idx] = r
        self._steps[idx] += 1
        term = np.zeros(n, dtype=bool)
        term[idx] = self._terminal[self._s[idx]]
        trunc = go & ~term & (self._steps >= self._max_steps)
        if any_reset:
            self._restart(resetting, None)
        done = term | trunc
        info = self._info(extra, stepped=go)
        if mode is AutoresetMode.SAME_STEP and done.any():
            info = self._reset_same_step(done, extra, info)
        self._done = done
        return self._observe(), rewards, term, trunc, info

    def action_masks(self) -> np.ndarray:
        """``(num_envs, A)`` boolean mask of each sub-env's legal actions now."""
        return self._action_mask().astype(bool)

    def close_extras(self, **kwargs):
        pass

    # ------------------------------------------------------------------ helpers
    def _reset_same_step(self, done: np.ndarray, extra, info: dict) -> dict:
        final_obs = np.full(self.num_envs, None, dtype=object)
        obs = self._observe()
        for i in np.flatnonzero(done):
            final_obs[i] = obs[i]
        final_info = _masked(info, done)
        self._restart(done, None)
        info = self._info(extra, stepped=~done)
        info.update(final_obs=final_obs, _final_obs=done.copy(), final_info=final_info, _final_info=done.copy())
        return info

    def _restart(self, mask: np.ndarray, states: np.ndarray | None) -> None:
        mask = mask.copy()
        self._s[mask] = self._start if states is None else states[mask]
        self._steps[mask] = 0
        self._done[mask] = False
        self._reset_counters(mask)

    def _seed_list(self, seed) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(n)]
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"seed is a list of {len(seeds)} seeds: expected one per sub-env, num_envs={n}")
        return seeds

    def _reset_mask(self, mask) -> np.ndarray:
        if mask is None:
            return self._all.copy()
        if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({self.num_envs},), got {mask!r}")
        if not mask.any():
            raise ValueError("options['reset_mask'] resets no sub-env: set at least one entry True")
        return mask.copy()

    def _start_states(self, state) -> np.ndarray:
        if state is None:
            return np.full(self.num_envs, self._start, dtype=np.int64)
        s = np.asarray(state)
        if s.dtype.kind not in "iu" or s.shape not in ((), (self.num_envs,)):
            raise ValueError(f"options['state']={state!r} is invalid: expected a state index or {self.num_envs} of them")
        s = np.broadcast_to(s, (self.num_envs,)).astype(np.int64)
        if ((s < 0) | (s >= self._n_states)).any():
            raise ValueError(f"options['state'] has {s[(s < 0) | (s >= self._n_states)].tolist()}: out of range "
                             f"0..{self._n_states - 1}")
        return s

    def _check_actions(self, actions) -> np.ndarray:
        a = np.asarray(actions)
        shape = self.action_space.shape
        if a.shape != shape or a.dtype.kind not in "iu":
            raise ValueError(f"actions must be integers of shape {shape} (num_envs={self.num_envs}), got {a.dtype} {a.shape}")
        if a.min() < 0 or (a >= self._n_actions).any():
            bad = (a < 0) | (a >= self._n_actions)
            raise ValueError(f"actions {a[bad].tolist()} are out of range: allowed 0..{self.task.n_actions - 1}")
        return a.astype(np.int64, copy=False)

    @staticmethod
    def _with_masks(values: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
        out = {}
        for k, v in values.items():
            out[k] = TabularVectorEnv._with_masks(v, mask) if isinstance(v, dict) else v
            out["_" + k] = mask.copy()
        return out


class BallSortVectorEnv(TabularVectorEnv):
    """``BallSort-v0`` batched: ``num_envs`` sub-envs, each :class:`sortenv.discrete_solo.BallSortEnv`.

    Args:
        num_envs: how many sub-envs.
        config, observation, model: as :class:`~sortenv.discrete_solo.BallSortEnv` (``model``: the
            absorbing :class:`~sortenv.tabular.SoloModel` of ``config``, built if omitted).
        autoreset_mode: a :class:`gymnasium.vector.AutoresetMode` or its value (default next step).
        block: uniforms drawn ahead per sub-env at a time (speed only; the numbers are the same).
    """

    def __init__(self, num_envs: int = 1, config: TaskConfig | None = None, *, observation: str = "fields",
                 model: SoloModel | None = None, autoreset_mode=AutoresetMode.NEXT_STEP, block: int = 256):
        m = self.model = solo_model(config, model, observation)
        self.config, self.task, self.observation_mode = m.config, m.task, observation
        S, A = m.n_states, m.n_actions
        self.single_action_space = spaces.Discrete(A)
        if observation == "fields":
            self.single_observation_space = spaces.MultiDiscrete(m.codec.radices)
            self._obs = m.codec.table.astype(np.int64)
        else:
            self.single_observation_space = spaces.Discrete(S)
            self._obs = np.arange(S, dtype=np.int64)
        self._sampler = CsrSampler(m.P)
        #: reward and seconds of intended action a in state s, at a * S + s (the row of P)
        self._R_flat, self._dur_flat = m.reward().T.ravel(), m.step_seconds.T.ravel()
        self._mask = m.valid.astype(np.int8)
        self._loc, self._held = m.loc.astype(np.int64), m.held.astype(np.int64)
        self._setup(num_envs, start=m.start, n_states=S, terminal=m.terminal, max_steps=m.config.max_steps,
                    autoreset_mode=autoreset_mode, block=block)
        self._time = np.zeros(self.num_envs)
        self._correct = np.zeros(self.num_envs, dtype=np.int64)
        self._wrong = np.zeros(self.num_envs, dtype=np.int64)
        C = self.task.n_colors
        self._bins = np.zeros((self.num_envs, C, C), dtype=np.int64)

    @property
    def state_index(self) -> np.ndarray:
        """``(num_envs,)`` flat state index of each sub-env (for tabular learners)."""
        return self._s.copy()

    def _advance(self, idx, a: np.ndarray):
        s = self._s[idx].copy()  # a view when idx is a slice
        row = a * self._n_states + s  # the row a * S + s of P; R, the durations and the mask read the same row
        s2 = self._sampler.sample(row, self._streams.draw(idx))
        held, loc = self._held[s], self._loc[s]
        dropped = (held > 0) & (self._held[s2] == 0) & (loc >= 2)
        if dropped.any():
            right = dropped & (held - 1 == loc - 2)
            self._bins[self._index[idx][dropped], held[dropped] - 1, loc[dropped] - 2] += 1
            self._correct[idx] += right
            self._wrong[idx] += dropped & ~right
        self._time[idx] += self._dur_flat[row]
        self._s[idx] = s2
        return self._R_flat[row], None

    def _reset_counters(self, mask: np.ndarray) -> None:
        self._time[mask] = 0.0
        self._correct[mask] = 0
        self._wrong[mask] = 0
        self._bins[mask] = 0

    def _observe(self) -> np.ndarray:
        return self._obs[self._s]

    def _action_mask(self) -> np.ndarray:
        return self._mask[self._s]

    def _info(self, extra, stepped=None) -> dict[str, Any]:
        return self._with_masks({"action_mask": self._mask[self._s], "sorted_correctly": self._correct.copy(),
                                 "sorted_wrongly": self._wrong.copy(), "sorted_into": self._bins.copy(),
                                 "elapsed_time": self._time.copy(),
                                 "state": self._s.copy()}, self._all)


class TeamVectorEnv(TabularVectorEnv):
    """The two-robot discrete env batched, both robots controlled (see the module docstring).

    Sub-env ``i`` is :class:`sortenv.discrete_team_v0.TeamEnv` stepped with
    ``{"expert": actions[i, 0], "learner": actions[i, 1]}``: the same joint states, team rewards,
    terminations and truncations under the same seed.  Observation ``[expert's view, learner's
    view]`` (each the per-agent fields of the team env); ``info["action_mask"]`` is
    ``(num_envs, 2, A)``; the other info keys are the team env's (the same for both agents).

    Args:
        num_envs: how many sub-envs.
        config, model: as the team env (``model``: the :class:`~sortenv.team.TeamModel` of ``config``).
        autoreset_mode, block: as :class:`BallSortVectorEnv`.
    """

    def __init__(self, num_envs: int = 1, config: TaskConfig | None = None, *, model: TeamModel | None = None,
                 autoreset_mode=AutoresetMode.NEXT_STEP, block: int = 256):
        m = self._team_tables(config, model)
        A, radices = m.n_actions, m.codec.radices
        self.single_action_space = spaces.MultiDiscrete([A, A])
        self.single_observation_space = spaces.MultiDiscrete(np.stack([radices, radices]))
        self._setup_team(num_envs, autoreset_mode, block)

    # ------------------------------------------------------------------ construction
    def _team_tables(self, config, model) -> TeamModel:
        if config is not None and not isinstance(config, TaskConfig):
            raise ValueError(f"config must be a TaskConfig, got {type(config).__name__}")
        if model is not None and config is not None and model.config != config:
            raise ValueError("model was built for another configuration than config")
        m = self.model = model if model is not None else TeamModel(config)
        self.config, self.task = m.config, m.task
        tab = m.codec.table.astype(np.int64)
        self._views = (tab, np.ascontiguousarray(tab[:, m.swap_roles]))
        self._E, self._L = CsrSampler(m.E_step), CsrSampler(m.L_step)
        self._kind = m.kind.astype(np.int64)
        self._ctx_of, self._ctx_offset = m.ctx_of_kinds, m.ctx_offset
        self._outcome_cum = np.cumsum(m.outcome_prob, axis=1)
        F = self.task.team_fields
        self._locE, self._heldE = tab[:, F["location_E"]], tab[:, F["held_E"]]
        self._locL, self._heldL = tab[:, F["location_L"]], tab[:, F["held_L"]]
        self._left_total = m.left.sum(axis=1).astype(np.int64)
        self._masks = m.action_masks.astype(np.int8)
        self._lock_dur = float(self.config.durations.noop)
        self._outcome_names = np.array(OUTCOMES, dtype=object)
        return m

    def _setup_team(self, num_envs, autoreset_mode, block) -> None:
        m = self.model
        self._setup(num_envs, start=m.start, n_states=m.n_states, terminal=m.terminal, max_steps=m.config.max_steps,
                    autoreset_mode=autoreset_mode, block=block)
        n = self.num_envs
        self._time = np.zeros(n)
        self._minor, self._major, self._correct, self._wrong, self._floor = (np.zeros(n, dtype=np.int64)
                                                                             for _ in range(5))
        C = self.task.n_colors
        self._bins = np.zeros((n, C, C), dtype=np.int64)

    # ------------------------------------------------------------------ stepping
    def _advance(self, idx: np.ndarray, a: np.ndarray):
        return self._joint_step(idx, a[:, 0], a[:, 1])

    def _joint_step(self, idx: np.ndarray, aE: np.ndarray, aL: np.ndarray):
        """Step sub-envs ``idx`` with the joint actions ``(aE, aL)``: the team env's step, batched
        (the outcome draw of an interacting step, then the expert's and the learner's moves)."""
        m, S = self.model, self.model.n_states
        idx = self._index[idx]  # an array (idx may be a slice)
        s = self._s[idx]
        locked = m.locked[s]
        drawn = self._outcomes(idx, s, aE, aL, locked)
        s2 = s.copy()
        s2[locked] = m.lock_next[s[locked]]
        major = drawn == MAJOR
        s2[major] = m.major_next[s[major]]
        self._floor[idx[major]] += (self._heldE[s[major]] > 0).astype(np.int64) + (self._heldL[s[major]] > 0)
        self._minor[idx] += drawn == MINOR
        self._major[idx] += major
        go = np.flatnonzero(~locked & (drawn == 0))
        if go.size:
            j, sg = idx[go], s[go]
            mid = self._E.sample(aE[go] * S + sg, self._streams.draw(j))
            self._count_sorted(j, self._heldE[sg], self._heldE[mid], self._locE[sg])
            s2[go] = self._L.sample(aL[go] * S + mid, self._streams.draw(j))
            self._count_sorted(j, self._heldL[mid], self._heldL[s2[go]], self._locL[mid])
        dur = m.step_seconds
        self._time[idx] += np.where(locked, self._lock_dur, np.maximum(dur[0, s, aE], dur[1, s, aL]))
        r = np.where(m.interaction[s], float(self.config.interaction_penalty), m.R_local[0, s, aE] + m.R_local[1, s, aL])
        self._s[idx] = s2
        outcome = np.zeros(self.num_envs, dtype=np.int64)
        outcome[idx] = drawn
        return r, outcome

    def _outcomes(self, idx, s, aE, aL, locked) -> np.ndarray:
        """Outcome of each step (``NONE``/``MINOR``/``MAJOR``), drawn where the joint action interacts."""
        ctx = self._ctx_of[self._kind[0, s, aE], self._kind[1, s, aL]]
        drawn = np.zeros(s.shape, dtype=np.int64)
        inter = np.flatnonzero((ctx >= 0) & ~locked)
        if inter.size:
            u = self._streams.draw(idx[inter])
            cum = self._outcome_cum[ctx[inter] + self._ctx_offset[s[inter]]]
            drawn[inter] = (cum[:, 0] <= u).astype(np.int64) + (cum[:, 1] <= u)
        return drawn

    def _count_sorted(self, j, held_before, held_after, loc) -> None:
        dropped = (held_before > 0) & (held_after == 0) & (loc >= 2)
        right = dropped & (held_before - 1 == loc - 2)
        self._bins[j[dropped], held_before[dropped] - 1, loc[dropped] - 2] += 1
        self._correct[j] += right
        self._wrong[j] += dropped & ~right

    def _reset_counters(self, mask: np.ndarray) -> None:
        self._time[mask] = 0.0
        for c in (self._minor, self._major, self._correct, self._wrong, self._floor, self._bins):
            c[mask] = 0

    # ------------------------------------------------------------------ views
    @property
    def state_index(self) -> np.ndarray:
        """``(num_envs,)`` joint state index of each sub-env."""
        return self._s.copy()

    def _observe(self) -> np.ndarray:
        return np.stack([self._views[0][self._s], self._views[1][self._s]], axis=1)

    def _action_mask(self) -> np.ndarray:
        return self._masks[:, self._s].transpose(1, 0, 2)

    def _common_info(self, outcome) -> dict[str, Any]:
        """The info keys the team env gives both agents, batched (``outcome``: each sub-env's step outcome)."""
        s = self._s
        outcome = np.zeros(self.num_envs, dtype=np.int64) if outcome is None else outcome
        return {
            "collision": self._outcome_names[outcome],
            "collisions_minor": self._minor.copy(), "collisions_major": self._major.copy(),
            "sorted_correctly": self._correct.copy(), "sorted_wrongly": self._wrong.copy(),
            "balls": {"table": self._left_total[s], "hands": (self._heldE[s] > 0).astype(np.int64) + (self._heldL[s] > 0),
                      "bins": self._correct + self._wrong, "floor": self._floor.copy()},
            "sorted_into": self._bins.copy(),
            "elapsed_time": self._time.copy(), "interaction": self.model.interaction[s], "state": s.copy(),
        }

    def _info(self, extra, stepped=None) -> dict[str, Any]:
        if stepped is not None:
            extra = np.where(stepped, extra, 0)
        return self._with_masks({"action_mask": self._action_mask(), **self._common_info(extra)}, self._all)
