"""The single-robot tabular MDP of the sorting task, built once from :mod:`sortenv.task`.

States are ``(location, arm, held, left_<color>..., transit)`` (see :class:`sortenv.task.Task`),
numbered by a :class:`~sortenv.codec.StateCodec`; only tuples with
``left_c + [held == c] <= balls of color c`` exist, and en route (``transit > 0``, only with
``drive_steps > 1``) the arm is retracted and the location (the destination) is not home.

Arrays, and how they are indexed:

* ``P``: ``scipy.sparse.csr_matrix`` of shape ``(A * S, S)``; row ``a * S + s`` is the
  distribution of the next state after *intending* action ``a`` in state ``s`` (slips included).
  ``P_action(a)`` is the ``(S, S)`` block of one action (a cheap row slice).
* ``phi``: ``(S, A, K)`` binary features of (state, intended action).
* ``reward(w)``: ``(S, A)`` array ``phi @ w``.
* ``terminal``: ``(S,)`` bool, the table and the hand are empty.
* ``start``: the start state index (home, arm retracted, hand empty, full table).

With ``absorbing=True`` (the default, the MDP a planner solves) terminal states loop to
themselves with zero features; with ``absorbing=False`` they keep the robot's physical
dynamics, as the two-robot model needs when the other robot may still put a ball back.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from sortenv.codec import StateCodec
from sortenv.task import EXTENDED, RETRACTED, Task, TaskConfig

__all__ = ["SoloModel", "local_codec"]


def local_codec(task: Task) -> StateCodec:
    """Codec of one robot's local state."""
    def valid(location, arm, held, transit, **left):
        ok = np.ones(np.shape(location), dtype=bool)
        for c, col in enumerate(task.colors):
            ok &= left[f"left_{col}"] + (held == 1 + c) <= task.counts[c]
        return ok & ((transit == 0) | ((arm == RETRACTED) & (location != task.HOME)))

    return StateCodec(task.solo_fields, valid)


def execute(task: Task, action: int, loc, arm, held, left, transit=None):
    """Outcomes of *executing* ``action`` from arrays of local-state fields.

    ``left`` is an ``(n, C)`` array of balls left per color, ``transit`` the steps still to go
    en route (default none).  Returns a list of branches ``(prob, loc', arm', held', left',
    transit')``, each array of length ``n``; the probabilities of the branches sum to one for
    every state.  This is the one place where the rules of :mod:`sortenv.task` act on states.
    En route every action lets the drive go on (``transit - 1``), nothing else changes.
    """
    n = loc.shape[0]
    transit = np.zeros(n, dtype=np.int64) if transit is None else np.asarray(transit)
    return [(p, lo, ar, he, le, np.where(transit > 0, transit - 1, tr))
            for p, lo, ar, he, le, tr in _execute(task, action, loc, arm, held, left, transit)]


def _execute(task: Task, action: int, loc, arm, held, left, transit):
    n = loc.shape[0]
    ones = np.ones(n)
    total = left.sum(axis=1)
    ok = task.valid(action, loc, arm, held, total, transit)
    go = np.where(ok, task.drive_steps - 1, transit)
    if action == task.GOTO_TABLE:
        return [(ones, np.where(ok, task.TABLE, loc), arm, held, left, go)]
    if 1 <= action <= task.n_colors:
        return [(ones, np.where(ok, task.bin_location(action - 1), loc), arm, held, left, go)]
    if action == task.EXTEND:
        return [(ones, loc, np.where(ok, EXTENDED, arm), held, left, transit)]
    if action == task.PICKUP:
        return [(ones, loc, np.where(ok, RETRACTED, arm), held, left, transit)]
    if action == task.NOOP:
        return [(ones, loc, arm, held, left, transit)]
    if action == task.DROP:
        # into a bin, or back on the table, or (holding away from both) onto the floor
        back = ok & (loc == task.TABLE)
        new_left = left.copy()
        rows = np.flatnonzero(back)
        new_left[rows, held[rows] - 1] += 1
        return [(ones, loc, arm, np.where(ok, task.NOTHING, held), new_left, transit)]
    if action == task.CLOSE:
        branches = []
        safe_total = np.where(total > 0, total, 1)
        for c in range(task.n_colors):
            p = np.where(ok, left[:, c] / safe_total, 1.0 if c == 0 else 0.0)
            new_left = left.copy()
            new_left[ok, c] -= 1
            new_left = np.maximum(new_left, 0)
            branches.append((p, loc, arm, np.where(ok, 1 + c, held), np.where(ok[:, None], new_left, left), transit))
        return branches
    raise ValueError(f"action {action!r} is not one of 0..{task.n_actions - 1}")


class SoloModel:
    """The single-robot MDP: sparse transitions, features, rewards and the state codec.

    Args:
        config: the task configuration (default :class:`~sortenv.task.TaskConfig`).
        absorbing: make terminal states absorbing with zero features (see module docstring).
    """

    def __init__(self, config: TaskConfig | None = None, *, absorbing: bool = True):
        self.task = Task(config)
        self.config = self.task.config
        self.absorbing = absorbing
        t = self.task
        self.codec = local_codec(t)
        S, A = self.codec.n_states, t.n_actions
        self.n_states, self.n_actions = S, A
        tab, F = self.codec.table, t.solo_fields
        self.loc, self.arm, self.held = (tab[:, i] for i in F.index("location", "arm", "held"))
        self.left = np.ascontiguousarray(tab[:, F.span("left_")])
        self.transit = tab[:, F["transit"]]
        total = self.left.sum(axis=1)
        self.terminal = (total == 0) & (self.held == t.NOTHING)
        self.start = self.codec.encode(t.HOME, RETRACTED, t.NOTHING, *t.counts, 0)
        #: valid[s, a]: the precondition of action a holds in state s
        self.valid = np.stack([t.valid(a, self.loc, self.arm, self.held, total, self.transit) for a in range(A)], axis=1)
        #: seconds of one step of intended action a in state s (en route: a share of the drive)
        self.step_seconds = np.where((self.transit > 0)[:, None], np.nan_to_num(t.transit_durations[self.loc])[:, None],
                                     t.step_durations[None, :])
        self.P = self._build_transitions()
        self.phi = self._build_features()

    # ------------------------------------------------------------------ building
    def _build_transitions(self) -> sp.csr_matrix:
        t = self.task
        S, A = self.n_states, self.n_actions
        outcomes = []  # per executed action: list of (prob, next state index)
        for e in range(A):
            br = []
            for p, loc, arm, held, left, tr in execute(t, e, self.loc, self.arm, self.held, self.left, self.transit):
                fields = {"location": loc, "arm": arm, "held": held, "transit": tr}
                fields.update({f"left_{c}": left[:, i] for i, c in enumerate(t.colors)})
                nxt = self.codec.encode_fields(fields)
                if np.any(nxt[p > 0] < 0):  # pragma: no cover - a rule left the state space
                    raise AssertionError(f"executing {t.actions[e]} leaves the state space")
                br.append((p, np.maximum(nxt, 0)))
            outcomes.append(br)
        rows, cols, vals = [], [], []
        states = np.arange(S, dtype=np.int64)
        keep_rows = ~self.terminal if self.absorbing else np.ones(S, dtype=bool)
        for a in range(A):
            for e in range(A):
                q = t.slip[a, e]
                if q == 0.0:
                    continue
                for p, nxt in outcomes[e]:
                    m = (p > 0) & keep_rows
                    rows.append(a * S + states[m])
                    cols.append(nxt[m])
                    vals.append(q * p[m])
            if self.absorbing:
                term = states[self.terminal]
                rows.append(a * S + term)
                cols.append(term)
                vals.append(np.ones(term.size))
        P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(A * S, S))
        P.sum_duplicates()
        P.sort_indices()
        return P

    def _build_features(self) -> np.ndarray:
        t = self.task
        S, A, K = self.n_states, self.n_actions, t.n_features
        phi = np.zeros((S, A, K), dtype=np.float64)
        active = ~self.terminal if self.absorbing else np.ones(S, dtype=bool)
        act = np.ones(A, dtype=bool)
        act[t.NOOP] = False
        active &= self.transit == 0  # en route nothing is decided: no features
        phi[:, :, t.ACTION_PENALTY] = active[:, None] & act[None, :]
        at_bin = self.loc >= 2
        holding = self.held != t.NOTHING
        rows = np.flatnonzero(at_bin & holding & active)
        feat = t.sort_feature[self.held[rows] - 1, self.loc[rows] - 2]
        phi[rows, t.DROP, feat] = 1.0
        return phi

    # ------------------------------------------------------------------ queries
    def P_action(self, a: int) -> sp.csr_matrix:
        """The ``(S, S)`` transition block of intended action ``a``."""
        S = self.n_states
        return self.P[a * S:(a + 1) * S]

    def reward(self, weights=None) -> np.ndarray:
        """``(S, A)`` rewards ``phi @ w`` for ``weights`` (default: the configured true weights)."""
        w = self.task.weights if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (self.task.n_features,):
            raise ValueError(f"weights have shape {w.shape}, expected ({self.task.n_features},) "
                             f"for features {list(self.task.features)}")
        return self.phi @ w

    def start_distribution(self) -> np.ndarray:
        d = np.zeros(self.n_states)
        d[self.start] = 1.0
        return d

    def as_arrays(self, *, dense: bool = False) -> dict:
        """Plain arrays for other libraries' tabular solvers.

        Returns ``P`` as ``(A, S, S)`` (a dense ndarray with ``dense=True``, else a list of
        CSR matrices), ``R`` ``(S, A)`` under the true weights, ``phi`` ``(S, A, K)``,
        ``start`` ``(S,)``, ``terminal`` ``(S,)`` and ``discount``."""
        blocks = [self.P_action(a) for a in range(self.n_actions)]
        return {
            "P": np.stack([b.toarray() for b in blocks]) if dense else blocks,
            "R": self.reward(),
            "phi": self.phi,
            "start": self.start_distribution(),
            "terminal": self.terminal.copy(),
            "discount": self.config.discount,
        }

    def describe(self, s: int) -> str:
        """Human-readable state, e.g. ``table, extended, holding red, left red=3 green=5``."""
        t = self.task
        f = self.codec.decode(int(s))
        left = " ".join(f"{c}={f[f'left_{c}']}" for c in t.colors)
        where = t.locations[f["location"]]
        if f["transit"]:
            where = f"en route to {where} ({f['transit']} steps to go)"
        return f"{where}, {t.arm_positions[f['arm']]}, holding {t.held_items[f['held']]}, left {left}"
