"""The asynchronous (semi-Markov) two-robot model: each robot's action runs for its own duration.

In the synchronous model (:mod:`sortenv.team`) both robots decide at once and a joint step lasts
as long as the slower action.  Here each robot's action runs for its duration
(:class:`sortenv.task.ActionDurations`) on a time grid of ``tick`` seconds (an action of ``d``
seconds lasts ``floor(d / tick)`` ticks or one more, drawn when it starts, at the exact mean ``d``),
the model advances to the next moment an action ends, and only the robots whose action ended
choose a new one (a *decision epoch*; the semi-Markov decision
process of macro-actions, Amato et al.'s MacDec-POMDP setting).

An **async state** is a base joint state of the synchronous model (``base``; the configuration's
``drive_steps`` must be 1, the drive is one action that lasts its duration) and what is still
running at the decision epoch: at most one robot is busy (``busy``: -1 none, 0 the expert, 1 the
learner) with its running action ``run`` and ``rem`` ticks still to go (``1 ..`` the most ticks of
``run`` from where the robot started it, ``- 1``: a duration may depend on the action's origin,
:attr:`sortenv.task.ActionDurations.by_origin`).
A running action's effect happens when it ends (the individual dynamics of
:attr:`sortenv.team.TeamModel.E_step` / ``L_step`` on the state at that moment, slips included; a
precondition that no longer holds, such as closing on a table the other robot just emptied,
changes nothing).  Only a busy robot's own fields decide which actions can be running (the other
robot changes the table, not them), so the busy states are every base state that is neither locked
nor terminal, each action whose precondition holds on the busy robot's own fields (a ball left
assumed), and each remaining time.

**A decision epoch** at state ``x`` with the expert's action ``aE`` (``tE`` ticks to go: its full
duration if it starts now) and the learner's ``aL`` (``tL``) lasts ``dt = min(tE, tL)`` ticks:

* the actions overlap in time from this epoch to the next, so where both are at the table
  (:attr:`sortenv.team.TeamModel.interaction`) and the pair is interacting (their kinds,
  :attr:`sortenv.team.TeamModel.kind`: what each robot is doing during the overlap, a reaching
  action or an arm held out), the interaction model draws ``none``, ``minor`` (both actions are
  cut short at ``dt``: nothing changes, both free) or ``major`` (arms locked, held balls to the
  floor, both free);
* a free robot's action outside its action mask (:attr:`sortenv.team.TeamModel.action_masks`:
  its precondition fails) is a wait (``noop``) instead;
* otherwise the actions that end at ``dt`` take effect (the expert's first if both end), a robot
  still running stays busy with ``t - dt`` ticks to go;
* a locked state counts down by one wait (``lock_ticks``) per epoch, as in the synchronous model;
  a terminal base state (table and hands empty) ends the task whatever is still running.

With every duration equal (the paper's abstraction, the default :class:`ActionDurations`) both
robots always end together, no state is busy and the model is the synchronous one (a test checks
it).  Arrays: ``base[x]``, ``busy[x]``, ``run[x]`` (-1 when free), ``rem[x]`` (0 when free), over
``n_states`` async states numbered in increasing ``key`` order; :meth:`index` finds states.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from sortenv.codec import Fields
from sortenv.task import TaskConfig
from sortenv.team import MAJOR, MINOR, NONE, TeamModel

__all__ = ["AsyncTeamModel", "DEFAULT_TICK", "Epochs", "TimeGrid"]

#: seconds of the default time grid (rounding the measured durations to it changes predicted task
#: times by well under 1 %, :mod:`benchmarks.async_timing` measures it)
DEFAULT_TICK = 0.25


class TimeGrid:
    """Action durations on a time grid of ``tick`` seconds, the one rounding both worlds use (the
    async model draws an action's ticks from it; the MuJoCo env reads a running skill's remaining
    ticks on it, :meth:`remaining`).

    Args:
        durations: seconds per action, ``(A,)`` (``Task.durations``), or per action and the
            location it starts at, ``(A, L)`` (``Task.durations_from``).
        tick: seconds per grid step (> 0).
        rounding: ``"draw"``: an action of ``d`` seconds lasts ``floor(d / tick)`` ticks or one more,
            drawn when it starts, so that its mean is ``d`` exactly; ``"nearest"``: ``round(d / tick)``.
        noop: the wait's action index (a wait while the arms are locked lasts :attr:`lock_ticks`).

    ``short``, ``p_long`` and ``seconds`` have the shape of ``durations`` (index ``[a]`` or
    ``[a, location]``); ``ticks[a]`` is the most grid steps action ``a`` lasts from any location.
    """

    def __init__(self, durations, tick: float, rounding: str = "draw", *, noop: int):
        if isinstance(tick, bool) or not isinstance(tick, (int, float)) or not np.isfinite(tick) or tick <= 0:
            raise ValueError(f"tick={tick!r} is invalid: expected a positive number of seconds")
        if rounding not in ("draw", "nearest"):
            raise ValueError(f"rounding={rounding!r} is invalid: allowed 'draw' (a duration is one of its two grid "
                             "neighbours, at its exact mean) or 'nearest'")
        d = np.asarray(durations, dtype=float)
        if d.ndim not in (1, 2) or not d.size or not np.isfinite(d).all() or (d <= 0).any():
            raise ValueError(f"durations of shape {d.shape} are invalid: expected positive seconds per action (A,) or "
                             "per action and origin (A, L)")
        self.tick, self.rounding = float(tick), rounding
        exact = d / self.tick
        self.short = np.maximum(1, np.floor(exact) if rounding == "draw" else np.rint(exact)).astype(np.int64)
        self.p_long = np.where(exact > self.short, exact - self.short, 0.0) if rounding == "draw" else np.zeros(d.shape)
        #: most: the most grid steps each action lasts (shaped as ``durations``); ticks[a] the most from
        #: any location; seconds the mean on the grid
        self.most = self.short + (self.p_long > 0)
        self.ticks = self.most.reshape(d.shape[0], -1).max(axis=1)
        self.seconds = (self.short + self.p_long) * self.tick
        #: grid steps of one wait while the arms are locked
        self.lock_ticks = max(1, int(np.rint(float(d.reshape(d.shape[0], -1)[noop].mean()) / self.tick)))

    def remaining(self, action: int, elapsed: float, origin: int | None = None) -> int:
        """Ticks still to go on ``action`` (started at location ``origin``, needed when the durations
        are per origin) after ``elapsed`` seconds of it, read from its mean on the grid:
        ``round((seconds - elapsed) / tick)`` kept within ``1 ..`` its most ticks ``- 1`` (an action that
        has run longer than its mean is one tick from its end)."""
        if self.seconds.ndim == 2 and origin is None:
            raise ValueError("origin is needed: this grid's durations depend on where an action starts")
        at = action if self.seconds.ndim == 1 else (action, origin)
        left = (self.seconds[at] - elapsed) / self.tick
        return int(min(self.most[at] - 1, max(1, round(left))))


class Epochs:
    """The decision epochs of a batch of ``n`` async states under given joint actions.

    Each outcome ``k`` of source ``row[k]`` leads to async state ``col[k]`` with probability
    ``prob[k]`` after ``ticks[k]`` grid steps (the durations drawn make an epoch's length random);
    ``P`` is their CSR ``(n, n_states)`` distribution, ``dt`` each source's mean ticks, ``ctx`` its
    interaction context (-1: none)."""

    def __init__(self, row, col, prob, ticks, n: int, n_states: int, ctx: np.ndarray):
        self.row, self.col, self.prob, self.ticks, self.ctx = row, col, prob, ticks, ctx
        self.dt = np.bincount(row, weights=prob * ticks, minlength=n)
        self.shape = (n, n_states)

    @property
    def P(self) -> sp.csr_matrix:
        """The CSR ``(n, n_states)`` distribution of the next async state."""
        return self.matrices()[0]

    def matrices(self, g: float = 1.0) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """CSR ``(n, n_states)`` of ``prob`` and of ``prob * g ** (ticks - 1)`` (the discount folded in),
        the outcomes that lead to the same state summed (one sort for both)."""
        n, N = self.shape
        key = self.row * N + self.col
        order = np.argsort(key, kind="stable")
        k = key[order]
        starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]]) if k.size else np.zeros(0, dtype=np.int64)
        p = np.add.reduceat(self.prob[order], starts) if k.size else np.zeros(0)
        pg = np.add.reduceat((self.prob * g ** (self.ticks - 1.0))[order], starts) if k.size else np.zeros(0)
        keep = p > 0
        rows, cols = (k[starts] // N)[keep], (k[starts] % N)[keep]
        indptr = np.r_[0, np.cumsum(np.bincount(rows, minlength=n))]
        return (sp.csr_matrix((p[keep], cols, indptr), shape=self.shape),
                sp.csr_matrix((pg[keep], cols, indptr), shape=self.shape))


class AsyncTeamModel:
    """The async state space and its decision epochs over a :class:`sortenv.team.TeamModel`.

    Args:
        config: the task (``drive_steps`` must be 1).
        tick: seconds per grid step (> 0).
        team: an already built synchronous model of ``config`` (built if omitted).
        rounding: ``"draw"`` (default): an action of ``d`` seconds lasts ``floor(d / tick)`` ticks or
            one more, drawn when it starts, so that its mean is ``d`` exactly; ``"nearest"``: always
            ``round(d / tick)`` ticks.
    """

    def __init__(self, config: TaskConfig | None = None, *, tick: float = DEFAULT_TICK, team: TeamModel | None = None,
                 rounding: str = "draw"):
        team = team if team is not None else TeamModel(config)
        if config is not None and team.config != config:
            raise ValueError("team was built for another configuration than config")
        if team.config.drive_steps != 1:
            raise ValueError(f"TaskConfig.drive_steps={team.config.drive_steps} is invalid for async timing: a drive "
                             "is one action that lasts its duration (use drive_steps=1)")
        g = TimeGrid(team.task.team_durations_from, tick, rounding, noop=team.task.NOOP)
        self.team, self.task, self.config = team, team.task, team.config
        #: the time grid (:class:`TimeGrid`): action a started at location l lasts ``short[a, l]`` ticks,
        #: or one more with probability ``p_long[a, l]``; ``ticks[a]`` the most, ``seconds[a, l]`` its
        #: mean on the grid
        self.grid = g
        #: (``most[a, l]``: the most ticks action a started at location l lasts)
        self.tick, self.rounding, self.short, self.p_long, self.most, self.ticks, self.seconds, self.lock_ticks = (
            g.tick, g.rounding, g.short, g.p_long, g.most, g.ticks, g.seconds, g.lock_ticks)
        self.n_actions = team.n_actions
        self._enumerate()
        F = self.task.team_fields
        #: the async joint state's named fields: the synchronous ones, then each robot's running action
        #: (``run``: 0 free, ``1 + a`` busy with action a) and ticks still to go on it (``rem``)
        self.fields = Fields(list(F.names) + ["run_E", "rem_E", "run_L", "rem_L"],
                             list(F.radices) + [self.n_actions + 1, self._kmax] * 2)
        n = len(F)
        #: field order of each robot's observation over :attr:`fields` (own fields first)
        self.views = (np.arange(len(self.fields)), np.r_[team.swap_roles, n + 2, n + 3, n, n + 1])

    # ------------------------------------------------------------------ the states
    def _enumerate(self) -> None:
        team, t, A = self.team, self.task, self.n_actions
        S = team.n_states
        F = t.team_fields
        active = ~team.locked & ~team.terminal
        parts = [(np.arange(S), np.full(S, -1), np.full(S, -1), np.zeros(S, np.int64))]
        #: _loc[r][b]: robot r's location in base state b (where an action it starts there starts)
        self._loc = tuple(team.fields[:, F[f"location_{R}"]] for R in "EL")
        for r, R in enumerate("EL"):
            loc, arm, held = (team.fields[:, F[f"{n}_{R}"]] for n in ("location", "arm", "held"))
            most = self.most
            for a in range(A):
                ok = t.valid(a, loc, arm, held, np.ones_like(loc), 0) & active
                for where in range(t.n_locations):
                    b = np.flatnonzero(ok & (loc == where))
                    k = np.arange(1, most[a, where])
                    if b.size and k.size:
                        parts.append((np.repeat(b, k.size), np.full(b.size * k.size, r),
                                      np.full(b.size * k.size, a), np.tile(k, b.size)))
        base, busy, run, rem = (np.concatenate([p[i] for p in parts]).astype(np.int64) for i in range(4))
        self._kmax = int(self.ticks.max())
        key = self._key(base, busy, run, rem)
        order = np.argsort(key, kind="stable")
        self.key = key[order]
        self.base, self.busy, self.run, self.rem = base[order], busy[order], run[order], rem[order]
        self.n_states = int(self.key.size)
        #: free[b]: the async state of base state b with both robots free
        self.free = np.searchsorted(self.key, self._key(np.arange(S), -1, -1, 0))
        busy_at = np.flatnonzero((self.busy >= 0) & (self.rem == 1))  # a (base, robot, action)'s first state
        self._first = np.full(S * 2 * A, -1, dtype=np.int64)
        self._first[(self.base[busy_at] * 2 + self.busy[busy_at]) * A + self.run[busy_at]] = busy_at
        self.start = int(self.free[team.start])
        self.terminal = team.terminal[self.base]
        self.locked = team.locked[self.base]

    def _key(self, base, busy, run, rem):
        return ((base * 3 + busy + 1) * (self.n_actions + 1) + run + 1) * self._kmax + rem

    def index(self, base, busy=-1, run=-1, rem=0, *, check: bool = True):
        """Async state index of ``(base, busy, run, rem)`` (arrays broadcast); ``ValueError`` for a
        tuple that is not a state (``check=False``: -1 there)."""
        base, busy, run, rem = np.broadcast_arrays(*(np.asarray(v, dtype=np.int64) for v in (base, busy, run, rem)))
        key = self._key(base, busy, run, rem)
        A, S = self.n_actions, self.free.size
        inside = (base >= 0) & (base < S) & (run >= -1) & (run < A) & (busy >= -1) & (busy <= 1)
        b, r, a = np.where(inside, base, 0), np.where(inside, busy, -1), np.where(inside, run, 0)
        i = np.where(r < 0, self.free[b], self._first[(b * 2 + np.maximum(r, 0)) * A + a] + rem - 1)
        i = np.clip(i, 0, self.n_states - 1)  # (a direct look-up; the key check below catches what it cannot)
        ok = inside & (self.key[i] == key)
        if check and not ok.all():
            bad = np.flatnonzero(~ok.ravel())[0]
            raise ValueError(f"(base={base.ravel()[bad]}, busy={busy.ravel()[bad]}, run={run.ravel()[bad]}, "
                             f"rem={rem.ravel()[bad]}) is not an async state of this model")
        out = np.where(ok, i, -1)
        return out if out.ndim else int(out)

    def state_fields(self, x: int) -> np.ndarray:
        """The values of :attr:`fields` of async state ``x``, in the expert's order."""
        x = int(x)
        runs = [0, 0, 0, 0]
        if self.busy[x] >= 0:
            runs[2 * self.busy[x]: 2 * self.busy[x] + 2] = [self.run[x] + 1, self.rem[x]]
        return np.r_[self.team.fields[self.base[x]], runs].astype(np.int64)

    def observation(self, x: int, r: int) -> np.ndarray:
        """Robot ``r``'s observation of async state ``x``: :attr:`fields` with its own first."""
        return self.state_fields(x)[self.views[r]]

    def state_of_observation(self, observation, r: int) -> int:
        """The async state robot ``r`` observes (the inverse of :meth:`observation`); ``ValueError``
        for an observation that is not one."""
        obs = np.asarray(observation, dtype=np.int64).ravel()
        if obs.size != len(self.fields):
            raise ValueError(f"observation {obs.tolist()} has {obs.size} fields, expected {len(self.fields)}: "
                             f"{list(self.fields.names)} (own fields first)")
        f = np.empty_like(obs)
        f[self.views[r]] = obs
        n = len(self.task.team_fields)
        base = self.team.codec.encode(*f[:n])
        runE, remE, runL, remL = f[n:]
        if runE and runL:
            raise ValueError(f"observation {obs.tolist()} has both robots busy: at a decision epoch one is free")
        busy, run, rem = (0, runE - 1, remE) if runE else ((1, runL - 1, remL) if runL else (-1, -1, 0))
        return self.index(base, busy, run, rem)

    def location(self, r: int) -> np.ndarray:
        """``(n_states,)`` robot ``r``'s location (where a running action of it started)."""
        return self._loc[r][self.base]

    def remaining(self, r: int) -> np.ndarray:
        """``(n_states,)`` ticks robot ``r`` still has to go on its running action (0: free)."""
        return np.where(self.busy == r, self.rem, 0)

    # ------------------------------------------------------------------ the decision epochs
    def epochs(self, x: np.ndarray, aE: np.ndarray, aL: np.ndarray, outcome_prob: np.ndarray) -> Epochs:
        """The decision epochs of async states ``x`` where the expert does ``aE`` and the learner
        ``aL`` (a busy robot's entry is ignored: its running action goes on), under the
        interaction model ``outcome_prob[context, outcome]``."""
        team = self.team
        x = np.asarray(x, dtype=np.int64)
        b, busy = self.base[x], self.busy[x]
        noop, masks = self.task.NOOP, team.action_masks
        aE, aL = np.asarray(aE, dtype=np.int64), np.asarray(aL, dtype=np.int64)
        aE = np.where(busy == 0, self.run[x], np.where(masks[0, b, aE], aE, noop))
        aL = np.where(busy == 1, self.run[x], np.where(masks[1, b, aL], aL, noop))
        special = self.locked[x] | self.terminal[x]
        ctx = np.where(special, -1, team.contexts(b, aE, aL))
        # every pair of durations the two actions can have (a busy robot's: its remaining ticks)
        rows, tE, tL, w = self._durations(x, b, busy, aE, aL)
        dt = np.minimum(tE, tL)
        dt = np.where(self.locked[x][rows], self.lock_ticks, np.where(self.terminal[x][rows], 1, dt))
        i, col, val = self._effects(x[rows], b[rows], aE[rows], aL[rows], tE, tL, special[rows])
        p = outcome_prob[np.maximum(ctx, 0)][rows]
        hit = np.flatnonzero(ctx[rows] >= 0)
        val = val * np.where(ctx[rows] >= 0, p[:, NONE], 1.0)[i]
        i = np.concatenate([i, hit, hit])
        col = np.concatenate([col, self.free[b[rows[hit]]], self.free[team.major_next[b[rows[hit]]]]])
        val = np.concatenate([val, p[hit, MINOR], p[hit, MAJOR]]) * w[i]
        return Epochs(rows[i], col, val, dt[i], x.size, self.n_states, ctx)

    def _durations(self, x, b, busy, aE, aL):
        """``(row, tE, tL, probability)`` of each pair of durations of the rows' two actions (each
        started where its robot stands in base state ``b``)."""
        out = []
        locE, locL = self._loc[0][b], self._loc[1][b]
        sE, sL, pE, pL = self.short[aE, locE], self.short[aL, locL], self.p_long[aE, locE], self.p_long[aL, locL]
        for longE in (0, 1):
            for longL in (0, 1):
                tE = np.where(busy == 0, self.rem[x], sE + longE)
                tL = np.where(busy == 1, self.rem[x], sL + longL)
                wE = np.where(busy == 0, 1.0 - longE, np.where(longE, pE, 1.0 - pE))
                wL = np.where(busy == 1, 1.0 - longL, np.where(longL, pL, 1.0 - pL))
                keep = np.flatnonzero(wE * wL > 0)
                out.append((keep, tE[keep], tL[keep], (wE * wL)[keep]))
        return tuple(np.concatenate([o[k] for o in out]) for k in range(4))

    def _effects(self, x, b, aE, aL, tE, tL, special):
        """``(row, next async state, probability)`` triples: where no collision happens, the actions
        that end take effect (the expert's first)."""
        team, S = self.team, self.team.n_states
        endE, endL = (tE <= tL) & ~special, (tL <= tE) & ~special
        i, mid, p = _rows(team.E_step, aE * S + b, b, endE)
        j, b2, q = _rows(team.L_step, aL[i] * S + mid, mid, endL[i])
        i, p = i[j], p[j] * q
        busy2 = np.where(endE[i] & endL[i], -1, np.where(endE[i], 1, 0))
        run2 = np.where(busy2 == 1, aL[i], np.where(busy2 == 0, aE[i], -1))
        rem2 = np.where(busy2 == 1, tL[i] - tE[i], np.where(busy2 == 0, tE[i] - tL[i], 0))
        done = team.terminal[b2] | special[i]
        busy2, run2, rem2 = np.where(done, -1, busy2), np.where(done, -1, run2), np.where(done, 0, rem2)
        b2 = np.where(self.locked[x][i], team.lock_next[b[i]], np.where(special[i], b[i], b2))
        col = self.free[b2]
        busy = busy2 >= 0
        col[busy] = self.index(b2[busy], busy2[busy], run2[busy], rem2[busy])
        return i, col, p

    def describe(self, x: int) -> str:
        """Human-readable async state: the base state and what is still running."""
        x = int(x)
        s = self.team.describe(int(self.base[x]))
        if self.busy[x] < 0:
            return s
        who = ("expert", "learner")[self.busy[x]]
        return f"{s}; {who} busy with {self.task.actions[self.run[x]]} for {self.rem[x] * self.tick:g} s more"


def _rows(M: sp.csr_matrix, rows: np.ndarray, same: np.ndarray, take: np.ndarray):
    """``(source, column, probability)`` triples of the rows ``M[rows]`` where ``take``, else of the
    identity row of state ``same`` (nothing happens): the sources are the positions in ``rows``."""
    r = np.where(take, rows, 0)
    lo, n = M.indptr[r], np.where(take, M.indptr[r + 1] - M.indptr[r], 1)
    src = np.repeat(np.arange(rows.size), n)
    at = np.arange(src.size) - np.repeat(np.cumsum(n) - n, n) + lo[src]
    t = take[src]
    return src, np.where(t, M.indices[np.where(t, at, 0)], same[src]), np.where(t, M.data[np.where(t, at, 0)], 1.0)
