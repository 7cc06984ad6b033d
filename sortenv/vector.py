"""Batched discrete envs: ``BallSort-v0`` and the two-robot team as native Gymnasium ``VectorEnv``s.

A batch of ``num_envs`` states is stepped at once with numpy, sampled from the same CSR tables
of :class:`sortenv.tabular.SoloModel` / :class:`sortenv.team.TeamModel` that the single envs
sample from, so no rule is restated.  Every sub-env is the single env run under the same seed:
sub-env ``i`` draws its uniforms from its own ``np.random.Generator`` (seeded as the single env's
``reset(seed=...)`` seeds it: ``reset(seed=n)`` gives sub-env ``i`` the seed ``n + i``, as
Gymnasium's ``SyncVectorEnv``), one uniform where the single env draws one, in the same order,
so its trajectory, rewards and info are bit for bit the single env's (tested step by step).
The uniforms are drawn ahead in blocks (``Generator.random(n)`` gives the same numbers as ``n``
calls of ``random()``), which is what makes the batch fast.  A step has no per-sub-env branch: every
sub-env is stepped by the same few numpy calls (gathers from per-row and per-entry tables built once,
the uniforms a sub-env may need read ahead and consumed by count), so a batch of 64 costs about 35
numpy calls, most of them building the info's arrays.  ``BallSortVectorEnv(backend="numba")`` (the
default when numba is installed: ``pip install 'ballsort[fast]'``) does the sampling, counters and reward of
a step in one compiled loop over the sub-envs instead (the same tables, uniforms and float operations in
the same order, so bit for bit the numpy backend); numba is imported only when such an env is built.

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

import functools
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


_max = np.maximum.reduce  # the ufunc's own reduction, without ndarray.max's Python wrapper


def _word(n_bytes: int) -> np.dtype:
    """The unsigned integer type whose bytes are ``n_bytes`` booleans (1, 2, 4 or 8), or ``uint64`` for more."""
    return np.dtype(f"u{min(n_bytes, 8)}")


def _padded_bytes(n: int) -> int:
    """Booleans per row of a comparison that :func:`_count_at_most` reads as machine words: ``n`` rounded up
    to 1, 2, 4 or a multiple of 8."""
    return next((b for b in (1, 2, 4) if n <= b), 8 * -(-n // 8))


def _count_at_most(rows: np.ndarray, u: np.ndarray, word: np.dtype) -> np.ndarray:
    """``(rows[i] <= u[i]).sum()`` for each row (``rows``: ``(n, k)``, ``k`` a multiple of ``word``'s
    size; ``u``: ``(n,)``, or ``(n, >= k)`` with ``u[i]`` in every column, as :class:`UniformStreams`
    gives it, which spares numpy a broadcast): the booleans of a row are read as machine words and
    their set bits counted, which is one numpy call where a sum along the rows is a slow reduction."""
    k = rows.shape[1]
    count = np.bitwise_count((rows <= (u[:, None] if u.ndim == 1 else u[:, :k] if u.shape[1] > k else u)).view(word))
    return count[:, 0] if count.shape[1] == 1 else count.sum(axis=1)


class CsrSampler:
    """Row sampler over a CSR transition matrix for a batch of rows.

    ``sample(rows, u)`` returns, for each ``rows[i]``, the column of the first entry whose
    within-row cumulative probability exceeds ``u[i]`` (the last entry if none does): what
    :class:`sortenv.discrete_solo.SamplingTable` returns for one row (``bisect_right`` over the
    row but its last entry).  The rows are padded to the longest one, ``width`` entries, so a batch
    is one gather of the rows' cumulative probabilities, one comparison and a count of the entries
    at or below ``u`` (the position ``bisect_right`` finds).  ``entry(rows, u)`` is the drawn entry's
    flat index ``rows * width + position`` into ``columns.ravel()`` (and into any per-entry table of
    that layout, such as the batched envs' sorting events).
    """

    #: tables with more entries than this keep their columns as int32
    INT32_ABOVE = 2**24

    def __init__(self, P):
        indptr, indices, cum = row_cumulative(P)
        lengths = np.diff(indptr)
        n, width = len(lengths), int(lengths.max(initial=1))
        self.width = width
        col = np.arange(indptr[-1]) - np.repeat(indptr[:-1], lengths)
        row = np.repeat(np.arange(n), lengths)
        keep = col < np.repeat(lengths, lengths) - 1
        self._word = _word(_padded_bytes(width - 1))
        #: cum[k, j]: within-row cumulative probability of row k's entry j, for the entries but the last
        #: (inf: the padding, never at or below a uniform), padded to whole machine words of booleans
        self.cum = np.full((n, _padded_bytes(width - 1)), np.inf)
        self.cum[row[keep], col[keep]] = cum[keep]
        #: columns[k, j]: the column of row k's entry j (padding repeats the row's last column); int64,
        #: or int32 for a big table (over INT32_ABOVE entries: the team's at many balls) to halve its memory
        big = n * width > self.INT32_ABOVE and P.shape[1] < 2**31
        self.columns = np.empty((n, width), dtype=np.int32 if big else np.int64)
        self.columns[:] = (indices[np.maximum(indptr[1:] - 1, 0)] if len(indices) else np.zeros(n, np.int64))[:, None]
        self.columns[row, col] = indices
        self._flat = self.columns.reshape(-1)
        self._width = np.array(width)  # a 0-d array: numpy multiplies by it faster than by a Python int

    def entry(self, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Flat index ``rows[i] * width + j`` of the entry ``j`` that ``u[i]`` draws from each row (``u``
        as :func:`_count_at_most` takes it)."""
        base = rows * self._width
        if self.width == 1:
            return base
        return base + _count_at_most(self.cum.take(rows, axis=0), u, self._word)

    def draw(self, rows: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(entry(rows, u), the entries' columns)``."""
        k = self.entry(rows, u)
        return k, self._flat.take(k)

    def column(self, entries: np.ndarray) -> np.ndarray:
        """The columns of flat entry indices (:meth:`entry`)."""
        return self._flat.take(entries)

    def sample(self, rows: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self._flat.take(self.entry(rows, u)).astype(np.int64, copy=False)


def _drop_codes(sampler: CsrSampler, n_states: int, held: np.ndarray, loc: np.ndarray, n_colors: int) -> np.ndarray:
    """Per entry of ``sampler`` (flat index ``row * width + j``, the row of a robot's move from state
    ``row % n_states``): 0, or ``1 + color * n_colors + bin`` where that move drops the ball it holds
    into a bin (held before > 0, nothing after, its location ``loc >= 2`` a bin), as the single envs
    count a sorted ball.  Small integer types keep it one byte per entry for the big tables."""
    cols = sampler.columns
    held8 = held.astype(np.int8)
    s = np.arange(cols.shape[0]) % n_states
    before, where = held8[s].astype(np.int16), loc[s].astype(np.int16)
    dropped = ((before > 0) & (where >= 2))[:, None] & (held8[cols] == 0)
    code = (1 + (before - 1) * n_colors + (where - 2))[:, None]
    return np.where(dropped, code, 0).astype(np.min_scalar_type(n_colors * n_colors)).ravel()


def _sort_increments(n_colors: int) -> tuple[np.ndarray, dict[str, int]]:
    """``(inc, col)``: ``inc[code]`` is what a drop code (:func:`_drop_codes`) adds to a sub-env's
    counters, one per column of ``inc``: ``sorted_into`` flattened (``color * n_colors + bin``), then
    the columns named in ``col`` (``correct``, ``wrong``, ``dropped``: balls dropped into any bin)."""
    C = n_colors
    col = {"correct": C * C, "wrong": C * C + 1, "dropped": C * C + 2}
    inc = np.zeros((C * C + 1, C * C + 3), dtype=np.int64)
    b = np.arange(C * C)
    inc[1 + b, b] = 1
    inc[1 + b, np.where(b // C == b % C, col["correct"], col["wrong"])] = 1
    inc[1:, col["dropped"]] = 1
    return inc, col


def _counter_views(counts: np.ndarray, columns: dict[str, int], n_colors: int) -> dict[str, np.ndarray]:
    """Standing views of the counters in ``counts`` (``(num_envs, n)``, one column per counter):
    ``columns``' names, and ``sorted_into`` as ``(num_envs, C, C)``; the info copies each once."""
    C = n_colors
    views = {name: counts[:, j] for name, j in columns.items()}
    views["sorted_into"] = counts[:, :C * C].reshape(len(counts), C, C)
    return views


class UniformStreams:
    """One uniform stream per sub-env, each its own ``np.random.Generator``, drawn ahead in blocks.

    The numbers of every stream wait in one buffer, each number in ``copies`` columns of its row
    (the batched comparisons of the samplers then need no broadcast); ``pos[i]`` is the row of
    stream ``i``'s next number.  :meth:`ensure` makes every stream hold at least ``k`` numbers ahead, so
    :meth:`peek` reads the next (or the ``j``-th next) number of all streams with one gather and
    consumes nothing; :meth:`consume` then moves each stream on by the numbers it used.  A stream
    running low is refilled with its generator's next block after the numbers it still holds, so
    every stream is its generator's numbers in order whatever was peeked (``Generator.random(n)``
    gives the numbers of ``n`` calls of ``random()``).  ``draw(idx)`` draws one number of each
    sub-env in ``idx`` (distinct indices), the number the single env's ``np_random.random()`` would
    return next.  ``ahead``: the most numbers a caller reads ahead at once.  :meth:`next` and
    :meth:`peek` give ``(n, copies)`` arrays, :meth:`draw` one number per sub-env.

    ``lockstep=True`` (for a batch whose sub-envs mostly draw one number each per step): a refill
    moves every stream's numbers to the start of its rows, so that all streams stand at the same
    offset, and while each :meth:`next` consumes one number of every stream they stay there: the
    next numbers are then a view of the buffer (valid until the next :meth:`next`), with no gather
    and no per-stream position to move.  Any other use falls back to the positions.
    """

    def __init__(self, n: int, block: int = 256, ahead: int = 1, copies: int = 1, lockstep: bool = False):
        if block < 1:
            raise ValueError(f"block={block} is invalid: the streams draw at least one number at a time")
        self.block, self.ahead, self.lockstep = int(block), int(ahead), bool(lockstep)
        self.generators: list[np.random.Generator | None] = [None] * n
        self._fill = max(self.block, self.ahead)  # numbers drawn per refill (one block, or enough to read ahead)
        self._low = max(self.ahead, self._fill // 2)  # a stream holding fewer is refilled at the next check
        self._width = self._fill + self._low - 1  # buffer room per stream: its leftover numbers and a refill
        self._buf = np.zeros((n * self._width, int(copies)))
        self._rows = self._buf.reshape(n, self._width, int(copies))  # the same buffer, stream by stream
        self._start = np.arange(n, dtype=np.int64) * self._width
        self._pos = self._start.copy()
        self._end = self._start.copy()  # one past each stream's last number held
        self._ones = np.ones(n, dtype=np.int64)
        self._safe = 0  # every stream holds at least this many numbers (a lower bound)
        self._lock = None  # in lockstep: the offset of every stream's next number in its rows (_pos is stale)

    def __setstate__(self, state: dict) -> None:
        """After a copy (pickle, ``copy.deepcopy``): ``_rows`` is a view of ``_buf`` again, not a copy of it."""
        self.__dict__.update(state)
        self._rows = self._buf.reshape(len(self.generators), self._width, self._buf.shape[1])

    @property
    def pos(self) -> np.ndarray:
        if self._lock is not None:
            self._pos, self._lock = self._start + self._lock, None
        return self._pos

    def seed(self, i: int, seed: int | None) -> None:
        """Seed stream ``i`` as ``gymnasium.Env.reset(seed=seed)`` seeds an env (``None``: a random seed)."""
        self.generators[i], _ = seeding.np_random(seed)
        self.pos[i] = self._end[i] = self._start[i]
        self._safe = 0

    def seeded(self, i: int) -> bool:
        return self.generators[i] is not None

    def ensure(self, k: int) -> None:
        """Make every stream hold at least ``k`` (at most ``ahead``) numbers ahead."""
        if self._safe >= k:
            return
        if k > self.ahead:
            raise ValueError(f"ensure({k}) reads further ahead than these streams allow (ahead={self.ahead})")
        if self.lockstep:
            self._align()
        for i in np.flatnonzero(self._end - self.pos < self._low):
            self._refill(int(i))
        self._safe = int((self._end - self.pos).min())
        if self.lockstep:
            self._lock = 0

    def next(self, counts: np.ndarray | None = None) -> np.ndarray:
        """The next number of every stream, then ``consume(counts, 1)`` (``None``: one each)."""
        if self._safe < 1:
            self.ensure(1)
        self._safe -= 1
        if self._lock is not None and counts is None:
            self._lock += 1
            return self._rows[:, self._lock - 1]
        pos = self.pos
        u = self._buf.take(pos, axis=0)
        pos += self._ones if counts is None else counts  # an array: faster than adding a Python int
        return u

    def peek(self, at: np.ndarray | None = None) -> np.ndarray:
        """The number at flat index ``at`` of each stream (default ``pos``: its next number); nothing is consumed."""
        return self._buf.take(self.pos if at is None else at, axis=0)

    def consume(self, counts, most: int) -> None:
        """Move each stream on by ``counts`` (an int or one per stream, each at most ``most``)."""
        pos = self.pos
        pos += counts
        self._safe -= most

    def draw(self, idx) -> np.ndarray:
        """``idx``: an index array of distinct sub-envs, or ``slice(None)`` for all of them."""
        self.ensure(1)
        pos = self.pos[idx]
        self.pos[idx] = pos + 1
        self._safe -= 1
        return self._buf[:, 0].take(pos)

    def _align(self) -> None:
        """Move every stream's numbers to the start of its rows (lockstep)."""
        held = self._end - self.pos
        if (self._pos == self._pos[0] - self._start[0] + self._start).all():  # all at one offset: one copy
            p = int(self._pos[0] - self._start[0])
            self._rows[:, :self._width - p] = self._rows[:, p:]
        else:
            for i in range(len(held)):
                p = int(self._pos[i])
                self._buf[self._start[i]:self._start[i] + held[i]] = self._buf[p:p + held[i]]
        self._pos, self._end = self._start.copy(), self._start + held

    def _refill(self, i: int) -> None:
        start, p, e = int(self._start[i]), int(self._pos[i]), int(self._end[i])
        held = e - p
        self._buf[start:start + held] = self._buf[p:e]
        self._buf[start + held:start + held + self._fill] = self.generators[i].random(self._fill)[:, None]
        self._pos[i], self._end[i] = start, start + held + self._fill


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


#: the backends of BallSortVectorEnv ("auto": numba if it can be imported, else numpy)
BACKENDS = ("numpy", "numba", "auto")


def _solo_step_loop(a, s, S, cum, width, columns, entries, counts, u):
    """BallSort-v0's sampling, counters and reward for every sub-env ``i`` in one loop (compiled by
    numba, :func:`_compiled_solo_step`): the entry ``k`` that ``u[i, 0]`` draws from row ``a[i] * S + s[i]``
    (the count of the row's ``cum`` at or below it, as :meth:`CsrSampler.entry`), then ``counts[i] +=
    entries[k, :-1]`` in place; returns the new states (``columns[k]``) and the rewards (``entries[k, -1]``)."""
    n, n_counts, n_cum = len(a), counts.shape[1], cum.shape[1]
    states = np.empty(n, np.int64)
    rewards = np.empty(n, np.float64)
    for i in range(n):
        row = a[i] * S + s[i]
        j = 0
        for c in range(n_cum):
            if cum[row, c] <= u[i, 0]:
                j += 1
        k = row * width + j
        states[i] = columns[k]
        for c in range(n_counts):
            counts[i, c] += entries[k, c]
        rewards[i] = entries[k, n_counts]
    return states, rewards


@functools.cache  # one compiled kernel per process (numba's own cache=True keeps it on disk between processes)
def _compiled_solo_step():
    """:func:`_solo_step_loop` compiled by numba (imported here, not with this module); floats as numpy
    computes them (no fastmath)."""
    import numba

    return numba.njit(cache=True, nogil=True, fastmath=False)(_solo_step_loop)


def _solo_backend(backend) -> tuple[str, Any]:
    """``(name, kernel)`` of a :class:`BallSortVectorEnv` backend (``kernel``: ``None`` for numpy)."""
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(f"backend={backend!r} is invalid: allowed {', '.join(map(repr, BACKENDS))} "
                         "('auto': numba if it is installed, else numpy)")
    if backend == "numpy":
        return "numpy", None
    try:
        return "numba", _compiled_solo_step()
    except ImportError as err:
        if backend == "auto":
            return "numpy", None
        raise ImportError(f"backend='numba' needs numba, which cannot be imported ({err}): install it with "
                          "pip install 'ballsort[fast]' (or pass backend='numpy' or 'auto')") from err


class TabularVectorEnv(VectorEnv):
    """Seeding, resets and autoreset of a batch of tabular sub-envs (the subclasses step them).

    A copy (pickle, ``copy.deepcopy``) steps as the original: the counters' standing views are made
    again over the copy's counters, and a compiled kernel is compiled (or read from numba's cache)
    where the copy is made, never pickled.

    A subclass sets the spaces and calls :meth:`_setup`, and defines ``_advance(actions, go)``
    (step every sub-env from ``self._s``, set ``self._s`` to the new states, update the counters,
    consume each sub-env's uniforms, only those of ``go`` when it is not ``None``, and return the
    rewards and the step's extra info array; the sub-envs outside ``go`` are reset right after, so
    their new state, counters and reward are discarded), ``_observe()``, ``_info(extra, stepped)``
    and ``_reset_counters(mask)``.  A step of a batch with no sub-env to reset has no per-sub-env
    branch: every sub-env is stepped by the same numpy calls.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def _setup(self, num_envs: int, *, start: int, n_states: int, terminal: np.ndarray, max_steps: int,
               autoreset_mode, block: int, draws: int = 1, copies: int = 1, lockstep: bool = False) -> None:
        """``draws``: the most uniforms a sub-env draws in one step; ``copies``: columns per uniform
        (the widest comparison of a sampler, :class:`UniformStreams`)."""
        self.num_envs = _check_num_envs(num_envs)
        self.autoreset_mode = _check_mode(autoreset_mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._start, self._n_states, self._terminal, self._max_steps = start, n_states, terminal, max_steps
        self._streams = UniformStreams(self.num_envs, block, ahead=draws, copies=copies, lockstep=lockstep)
        self._draws = draws
        self._s = np.full(self.num_envs, start, dtype=np.int64)
        # a sub-env has taken _clock - _t0[i] steps in its episode (the clock counts batch steps)
        self._clock, self._t0, self._t0_min = 0, np.zeros(self.num_envs, dtype=np.int64), 0
        self._done = self._none_done = np.zeros(self.num_envs, dtype=bool)  # _none_done is never changed
        self._any_done = False
        self._was_reset = False
        self._all = np.ones(self.num_envs, dtype=bool)
        space = self.single_action_space
        self._n_actions = np.asarray(space.nvec if isinstance(space, spaces.MultiDiscrete) else space.n)
        self._n_actions_max = int(self._n_actions.max())
        self._uniform_actions = bool((self._n_actions == self._n_actions_max).all())
        self._action_shape = self.action_space.shape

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
        self._any_done = bool(np.count_nonzero(self._done))
        self._was_reset = True
        return self._observe(), self._info(None)

    def step(self, actions):
        if not self._was_reset:
            raise RuntimeError("step() called before reset(); call reset() first")
        actions = self._check_actions(actions)
        mode, resetting = self.autoreset_mode, None
        if self._any_done:
            if mode is AutoresetMode.DISABLED:
                raise RuntimeError(f"sub-envs {np.flatnonzero(self._done).tolist()} have ended and autoreset is "
                                   "disabled: reset them with reset(options={'reset_mask': mask}) before stepping")
            if mode is AutoresetMode.NEXT_STEP:
                resetting = self._done.copy()
        self._clock += 1
        go = self._all if resetting is None else ~resetting
        rewards, extra = self._advance(actions, None if resetting is None else go)
        term = self._terminal.take(self._s)
        if self._clock - self._t0_min < self._max_steps:  # no sub-env's episode is that long yet
            trunc, self._any_done = np.zeros(self.num_envs, dtype=bool), False
        else:
            trunc = go & ~term & (self._clock - self._t0 >= self._max_steps)
            self._any_done = bool(np.count_nonzero(trunc))
        if resetting is not None:
            rewards[resetting] = 0.0
            term[resetting] = False
            self._restart(resetting, None)
        info = self._info(extra, go)
        self._any_done = self._any_done or bool(np.count_nonzero(term))
        done = term | trunc if self._any_done else self._none_done
        if mode is AutoresetMode.SAME_STEP and self._any_done:
            info = self._reset_same_step(done, extra, info)
        self._done = done
        return self._observe(), rewards, term, trunc, info

    def action_masks(self) -> np.ndarray:
        """``(num_envs, A)`` boolean mask of each sub-env's legal actions now."""
        return self._action_mask().astype(bool)

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_count", None)  # views of _counts: made again by __setstate__
        state.pop("_kernel", None)  # a compiled kernel: compiled again where the copy is made
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._count = _counter_views(self._counts, self._cols, self.task.n_colors)
        if "backend" in state:
            self._kernel = _solo_backend(self.backend)[1]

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
        self._t0[mask] = self._clock
        self._t0_min = int(self._t0.min())
        self._done = self._done.copy()  # (it may be _none_done)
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
        if a.shape != self._action_shape or a.dtype.kind not in "iu":
            raise ValueError(f"actions must be integers of shape {self._action_shape} (num_envs={self.num_envs}), "
                             f"got {a.dtype} {a.shape}")
        if a.dtype == np.int64 and self._uniform_actions:  # one reduction: a negative action is a huge uint64
            if _max(a.view(np.uint64), axis=None if a.ndim > 1 else 0) < self._n_actions_max:
                return a
        elif a.min() >= 0 and not (a >= self._n_actions).any():
            return a.astype(np.int64)
        bad = (a < 0) | (a >= self._n_actions)
        raise ValueError(f"actions {a[bad].tolist()} are out of range: allowed 0..{self.task.n_actions - 1}")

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
        backend: ``"numpy"``, ``"numba"`` (a step's sampling, counters and reward in one compiled loop;
            needs ``pip install 'ballsort[fast]'``) or ``"auto"`` (default: numba if it can be imported,
            else numpy); speed only, the steps are bit for bit the same.  The one used is ``backend``.
    """

    def __init__(self, num_envs: int = 1, config: TaskConfig | None = None, *, observation: str = "fields",
                 model: SoloModel | None = None, autoreset_mode=AutoresetMode.NEXT_STEP, block: int = 256,
                 backend: str = "auto"):
        #: the backend stepping the batch: "numpy" or "numba"
        self.backend, self._kernel = _solo_backend(backend)
        m = self.model = solo_model(config, model, observation)
        self.config, self.task, self.observation_mode = m.config, m.task, observation
        S, A, C = m.n_states, m.n_actions, m.task.n_colors
        self.single_action_space = spaces.Discrete(A)
        if observation == "fields":
            self.single_observation_space = spaces.MultiDiscrete(m.codec.radices)
            self._obs = m.codec.table.astype(np.int64)
        else:
            self.single_observation_space = spaces.Discrete(S)
            self._obs = np.arange(S, dtype=np.int64)
        self._sampler = CsrSampler(m.P)
        self._mask = m.valid.astype(np.int8)
        self._S = np.array(S)  # a 0-d array: numpy multiplies by it faster than by a Python int
        self._setup(num_envs, start=m.start, n_states=S, terminal=m.terminal, max_steps=m.config.max_steps,
                    autoreset_mode=autoreset_mode, block=block, copies=self._sampler.cum.shape[1], lockstep=True)
        self._entry_table(m)
        # a row's comparison is one machine word and the uniforms come in as many columns
        self._one_word = self._sampler.width > 1 and self._sampler.cum.shape[1] <= 8
        #: _counts[i]: sub-env i's counters and elapsed time (the columns of _entries but the reward), as
        #: floats (the counts are small integers, exact), read through _count
        self._counts = np.zeros((self.num_envs, self._n_counts))
        self._count = _counter_views(self._counts, self._cols, C)

    def _entry_table(self, m: SoloModel) -> None:
        """``_entries[k]``, per entry ``k`` of ``P`` (:meth:`CsrSampler.entry`: row ``a * S + s``, the
        intended action ``a`` in state ``s``, and the state it leads to): what the step adds to the
        counters (the ball it drops into a bin, :func:`_sort_increments`; its seconds), then its reward,
        so that a step's counters, time and reward are one gather and one addition."""
        S, C, w = m.n_states, m.task.n_colors, self._sampler.width
        inc, self._cols = _sort_increments(C)
        T = self._cols["time"] = inc.shape[1]
        self._n_counts = T + 1
        code = _drop_codes(self._sampler, S, m.held, m.loc, C)
        row = np.repeat(np.arange(S * m.n_actions), w)
        self._entries = np.empty((len(code), T + 2))
        self._entries[:, :T] = inc[code]
        self._entries[:, T] = m.step_seconds.T.ravel()[row]
        self._entries[:, T + 1] = m.reward().T.ravel()[row]

    @property
    def state_index(self) -> np.ndarray:
        """``(num_envs,)`` flat state index of each sub-env (for tabular learners)."""
        return self._s.copy()

    def _advance(self, a: np.ndarray, go):
        sm, u = self._sampler, self._streams.next(go)
        if self._kernel is not None:  # numba: the same gathers and additions as below, in one loop
            self._s, rewards = self._kernel(a, self._s, self._n_states, sm.cum, sm.width, sm._flat, self._entries,
                                            self._counts, u)
            return rewards, None
        row = a * self._S + self._s  # the row a * S + s of P
        if self._one_word:  # CsrSampler.entry written out (the step's hot path)
            k = row * sm._width + np.bitwise_count((sm.cum.take(row, axis=0) <= u).view(sm._word))[:, 0]
        else:
            k = sm.entry(row, u)
        self._s = sm.column(k).astype(np.int64, copy=False)
        e = self._entries.take(k, axis=0)
        self._counts += e[:, :-1]
        return e[:, -1], None  # a view of this step's own gather

    def _reset_counters(self, mask: np.ndarray) -> None:
        self._counts[mask] = 0.0

    def _observe(self) -> np.ndarray:
        return self._obs.take(self._s, axis=0)

    def _action_mask(self) -> np.ndarray:
        return self._mask.take(self._s, axis=0)

    def _info(self, extra, stepped=None) -> dict[str, Any]:
        c, m, i64 = self._count, self._all.copy, np.int64
        return {"action_mask": self._mask.take(self._s, axis=0), "_action_mask": m(),
                "sorted_correctly": c["correct"].astype(i64), "_sorted_correctly": m(),
                "sorted_wrongly": c["wrong"].astype(i64), "_sorted_wrongly": m(),
                "sorted_into": c["sorted_into"].astype(i64), "_sorted_into": m(),
                "elapsed_time": c["time"].copy(), "_elapsed_time": m(), "state": self._s.copy(), "_state": m()}


#: a team step's case, the count of the outcome table's entries at or below its uniform (NONE,
#: MINOR and MAJOR are the drawn outcome; LOCKED: the arms were locked, nothing is drawn)
LOCKED = 3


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
        #: _views_both[s] = [expert's view, learner's view] of joint state s (the observation)
        self._views_both = np.stack(self._views, axis=1)
        self._views = (self._views_both[:, 0], self._views_both[:, 1])
        self._masks_both = np.ascontiguousarray(m.action_masks.transpose(1, 0, 2)).astype(np.int8)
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
        F, S, C = self.task.team_fields, m.n_states, self.task.n_colors
        self._E, self._L = CsrSampler(m.E_step), CsrSampler(m.L_step)
        # the counters (_events' columns: the sorting counts, then minor, major, floor) and what each event adds
        inc, self._cols = _sort_increments(C)
        K = len(inc)
        codes = _drop_codes(self._E, S, tab[:, F["held_E"]], tab[:, F["location_E"]], C)
        self._codeE = codes.astype(np.min_scalar_type(K * K)) * K  # an expert's move and a learner's: event eE * K + eL
        self._codeL = _drop_codes(self._L, S, tab[:, F["held_L"]], tab[:, F["location_L"]], C)
        hands = (tab[:, F["held_E"]] > 0).astype(np.int64) + (tab[:, F["held_L"]] > 0)
        self._events = self._event_table(inc, hands)
        self._row_tables(m)
        self._outcome_tables(m, K * K, hands)
        #: per joint state: balls left on the table, balls in the robots' hands (info["balls"])
        self._balls = np.stack([m.left.sum(axis=1), hands], axis=1).astype(np.int64)
        self._outcome_names = np.array([*OUTCOMES, OUTCOMES[0]], dtype=object)  # by case; LOCKED is "none"
        return m

    def _event_table(self, inc: np.ndarray, hands: np.ndarray) -> np.ndarray:
        """``events[e]``: what event ``e`` adds to the counters: ``eE * K + eL`` both robots' moves
        (their drop codes), then a minor collision, then a major one with 0, 1 or 2 balls in hand."""
        K, n_sort = inc.shape
        self._cols.update(minor=n_sort, major=n_sort + 1, floor=n_sort + 2)
        ev_major = K * K + 1
        events = np.zeros((ev_major + int(hands.max(initial=0)) + 1, n_sort + 3), dtype=np.int64)
        events[:K * K, :n_sort] = (inc[:, None, :] + inc[None, :, :]).reshape(K * K, n_sort)
        events[K * K, self._cols["minor"]] = 1
        h = np.arange(len(events) - ev_major)
        events[ev_major + h, self._cols["major"]] = 1
        events[ev_major + h, self._cols["floor"]] = h
        return events

    def _row_tables(self, m: TeamModel) -> None:
        """Per robot and row ``a * S + s`` (the row of its step matrix): its interaction kind, its
        seconds (``noop``'s in a locked state, so that the step's maximum is the lock's), its reward
        (the flat penalty in an interaction state, the expert's row carrying it and the learner's -0.0,
        so that their sum is the penalty bit for bit)."""
        kinds = np.where(m.kind < 0, m.ctx_of_kinds.shape[0] - 1, m.kind.astype(np.int64))  # -1, "no kind", is the last row
        n_kinds = m.ctx_of_kinds.shape[0]
        small = np.min_scalar_type(n_kinds * n_kinds)
        self._kindE = (kinds[0].T * n_kinds).astype(small).ravel()
        self._kindL = kinds[1].T.astype(small).ravel()
        lock, inter = m.locked, m.interaction
        durE, durL = m.step_seconds[0].copy(), m.step_seconds[1].copy()
        durE[lock], durL[lock] = self.config.durations.noop, self.config.durations.noop
        RE, RL = m.R_local[0].copy(), m.R_local[1].copy()
        RE[inter], RL[inter] = float(self.config.interaction_penalty), -0.0
        self._durE, self._durL = durE.T.ravel(), durL.T.ravel()
        self._RE, self._RL = RE.T.ravel(), RL.T.ravel()

    def _outcome_tables(self, m: TeamModel, ev_minor: int, hands: np.ndarray) -> None:
        """The outcome draw as one gather: row ``_offset[s] + _ctx_of[pair]`` of ``_ocum`` is the
        context's cumulative outcome probabilities (the single env's), an always-0 row where the pair
        does not interact and an always-``LOCKED`` row in a locked state; ``_alt[s * 4 + case]`` is the
        next state and event of a step that does not move (a collision or a locked step)."""
        L, S = m.n_contexts, m.n_states
        ctx = m.ctx_of_kinds.ravel()
        self._ctx_of = np.where(ctx >= 0, ctx, L)
        if (m.ctx_offset[~m.locked] + m.ctx_of_kinds.max() >= L).any():  # pragma: no cover - the model's own rule
            raise AssertionError("an interaction context is out of the model's range")
        self._offset = np.where(m.locked, 2 * L + 1, m.ctx_offset)
        self._n_contexts = L
        self._ocum = np.full((3 * L + 2, 4), np.inf)
        self._ocum[:L, :2] = np.cumsum(m.outcome_prob, axis=1)[:, :2]
        self._ocum[2 * L + 1:, :3] = -np.inf
        alt = np.empty((S, 4, 2), dtype=np.int32)
        alt[:, :, 0] = np.arange(S)[:, None]  # a minor collision keeps the state (case 0 is never read)
        alt[:, MAJOR, 0], alt[:, LOCKED, 0] = m.major_next, m.lock_next
        alt[:, :, 1] = 0
        alt[:, MINOR, 1], alt[:, MAJOR, 1] = ev_minor, ev_minor + 1 + hands
        self._alt = alt.reshape(S * 4, 2)

    def _setup_team(self, num_envs, autoreset_mode, block) -> None:
        m = self.model
        self._setup(num_envs, start=m.start, n_states=m.n_states, terminal=m.terminal, max_steps=m.config.max_steps,
                    autoreset_mode=autoreset_mode, block=block, draws=3,
                    copies=max(self._ocum.shape[1], self._E.cum.shape[1], self._L.cum.shape[1]))
        self._time = np.zeros(self.num_envs)
        #: _counts[i]: sub-env i's counters (the columns of _events), read through _count
        self._counts = np.zeros((self.num_envs, self._events.shape[1]), dtype=np.int64)
        self._count = _counter_views(self._counts, self._cols, self.task.n_colors)
        self._no_outcome = np.zeros(self.num_envs, dtype=np.int64)
        self._S = np.array(self.model.n_states)  # a 0-d array: numpy multiplies by it faster than by a Python int

    # ------------------------------------------------------------------ stepping
    def _advance(self, a: np.ndarray, go):
        return self._joint_step(a[:, 0], a[:, 1], go)

    def _joint_step(self, aE: np.ndarray, aL: np.ndarray, go):
        """Step every sub-env with the joint actions ``(aE, aL)``: the team env's step, batched (the
        outcome draw of an interacting step, then the expert's and the learner's moves).  All
        sub-envs are stepped alike; a sub-env that does not move (collision, locked arms) takes its
        next state from ``_alt``, and each consumes the uniforms the single env draws (1 for the
        outcome if the step interacts, 2 for the moves if it moves)."""
        S, st, s = self._S, self._streams, self._s
        rE, rL = aE * S + s, aL * S + s
        st.ensure(3)
        o = self._offset.take(s) + self._ctx_of.take(self._kindE.take(rE) + self._kindL.take(rL))
        case = _count_at_most(self._ocum.take(o, axis=0), st.peek(), _word(4))
        drew = o < self._n_contexts  # the outcome uniform was drawn
        at = st.pos + drew
        kE = self._E.entry(rE, st.peek(at))
        kL = self._L.entry(aL * S + self._E.column(kE), st.peek(at + 1))
        moved = case == 0
        alt = self._alt.take(s * 4 + case, axis=0)
        self._s = np.where(moved, self._L.column(kL), alt[:, 0]).astype(np.int64, copy=False)
        self._counts += self._events.take(np.where(moved, self._codeE.take(kE) + self._codeL.take(kL), alt[:, 1]),
                                          axis=0)
        self._time += np.maximum(self._durE.take(rE), self._durL.take(rL))
        used = drew + 2 * moved
        if go is not None:
            used *= go
        st.consume(used, 3)
        return self._RE.take(rE) + self._RL.take(rL), case

    def _reset_counters(self, mask: np.ndarray) -> None:
        self._time[mask] = 0.0
        self._counts[mask] = 0

    # ------------------------------------------------------------------ views
    @property
    def state_index(self) -> np.ndarray:
        """``(num_envs,)`` joint state index of each sub-env."""
        return self._s.copy()

    def _observe(self) -> np.ndarray:
        return self._views_both.take(self._s, axis=0)

    def _action_mask(self) -> np.ndarray:
        return self._masks_both.take(self._s, axis=0)

    def _common_info(self, case) -> dict[str, Any]:
        """The info keys the team env gives both agents, batched (``case``: each sub-env's step case),
        each with its ``"_<key>"`` mask (all True)."""
        s, c, m = self._s, self._count, self._all.copy
        balls = self._balls.take(s, axis=0)
        return {
            "collision": self._outcome_names.take(case), "_collision": m(),
            "collisions_minor": c["minor"].copy(), "_collisions_minor": m(),
            "collisions_major": c["major"].copy(), "_collisions_major": m(),
            "sorted_correctly": c["correct"].copy(), "_sorted_correctly": m(),
            "sorted_wrongly": c["wrong"].copy(), "_sorted_wrongly": m(),
            "balls": {"table": balls[:, 0], "_table": m(), "hands": balls[:, 1], "_hands": m(),
                      "bins": c["dropped"].copy(), "_bins": m(), "floor": c["floor"].copy(), "_floor": m()},
            "_balls": m(),
            "sorted_into": c["sorted_into"].copy(), "_sorted_into": m(),
            "elapsed_time": self._time.copy(), "_elapsed_time": m(),
            "interaction": self.model.interaction.take(s), "_interaction": m(), "state": s.copy(), "_state": m(),
        }

    def _info(self, extra, stepped=None) -> dict[str, Any]:
        if extra is None:
            extra = self._no_outcome
        elif stepped is not None and stepped is not self._all:
            extra = np.where(stepped, extra, 0)
        return {"action_mask": self._action_mask(), "_action_mask": self._all.copy(), **self._common_info(extra)}
