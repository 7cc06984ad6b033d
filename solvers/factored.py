"""The oracle's and the best response's MDPs solved without their joint-action matrices.

:meth:`solvers.ba_dec_mdp.JointModel.joint_mdp` builds one ``(S, S)`` block per joint action
``(aE, aL)``: ``A^2`` blocks, 81 with three colors, 185 M non-zeros at 12 balls of three colors.
But a joint step is the expert's individual step, then the learner's on the table the expert
left (:mod:`sortenv.team`), so where the two do not interact

    E[V'] (s, aE, aL) = sum_m E_step[aE](s, m) * (L_step[aL] V)(m),

and the learner's part ``LV[m, aL] = (L_step V)`` is one sparse product for every ``aL`` at once;
each expert action then needs one product ``E_step[aE] @ LV`` (``(S, S)`` by ``(S, A)``).  In
interacting transitions the outcome mixture adds ``P(minor) V(s) + P(major) V(major_next[s])``
and scales the composed part by ``P(none)``; locked states step to ``lock_next``, terminal states
stay (what :meth:`~solvers.ba_dec_mdp.JointModel._joint_block` writes into a matrix row).  The
model's memory is then the two individual step matrices the team model holds anyway.

:func:`solve` runs the same modified policy iteration as :func:`solvers.mdp.value_iteration` (the
same stopping rule, ``A`` partial evaluation sweeps per backup for ``A`` actions, ties to the
lowest index within ``1e-9``) on these backups; the policy's own transition matrix, ``(S, S)``, is
the only one it builds.  The expert side is a list of *blocks*: every expert action (the
oracle, joint actions ``aE * A + aL``) or the expert's fixed policy (the best response).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from sortenv.team import MAJOR, MINOR, NONE

__all__ = ["BlockBackups", "FactoredJoint", "row_view", "solve"]


def row_view(M: sp.csr_matrix, r0: int, r1: int) -> sp.csr_matrix:
    """Rows ``r0:r1`` of a CSR matrix sharing its data and indices (no copy of the non-zeros)."""
    a, b = M.indptr[r0], M.indptr[r1]
    view = sp.csr_matrix((r1 - r0, M.shape[1]), dtype=M.dtype)  # the constructor would copy the slices: set them
    view.data, view.indices, view.indptr = M.data[a:b], M.indices[a:b], M.indptr[r0:r1 + 1] - a
    view.has_sorted_indices = M.has_sorted_indices
    return view


class BlockBackups:
    """The greedy backups over *blocks* that :func:`solve` runs: a subclass has ``S``, ``A``, ``ar``,
    ``blocks``, ``learner_values(V)`` and ``q_block(k, V, LV)`` (``(S, A)`` values of block ``k``) and
    ``policy_mdp(pi)``; the joint index is ``block * A + a``."""

    def backup(self, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(max Q, first argmax)`` over the joint index ``block * A + aL``."""
        LV = self.learner_values(V)
        best, arg = np.full(self.S, -np.inf), np.zeros(self.S, dtype=np.int64)
        for k in range(len(self.blocks)):
            Q = self.q_block(k, V, LV)
            a = np.argmax(Q, axis=1)
            v = Q[self.ar, a]
            better = v > best  # masked copies: no gathered temporaries per block
            np.copyto(best, v, where=better)
            np.copyto(arg, a + k * self.A, where=better)
        return best, arg

    def greedy(self, V: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """The lowest joint index within ``tol`` of the best (:func:`solvers.mdp.greedy_policy`'s rule)."""
        best, _ = self.backup(V)
        LV = self.learner_values(V)
        pick = np.full(self.S, -1, dtype=np.int64)
        for k in range(len(self.blocks)):
            ok = self.q_block(k, V, LV) >= best[:, None] - tol
            new = (pick < 0) & ok.any(axis=1)
            pick[new] = k * self.A + np.argmax(ok[new], axis=1)
        return pick


class FactoredJoint(BlockBackups):
    """Bellman backups of the joint model ``jm`` (a :class:`~solvers.ba_dec_mdp.JointModel`: weights,
    penalty, collision cost, discount) under ``outcome_prob``, over expert blocks: ``expert_policy``
    ``(S,)`` fixed (the best response) or ``None`` (every expert action: the oracle)."""

    def __init__(self, jm, outcome_prob: np.ndarray, expert_policy: np.ndarray | None = None):
        jm._check_outcomes(outcome_prob)
        self.jm, self.team, self.p = jm, jm.team, np.asarray(outcome_prob, dtype=float)
        team = self.team
        S, A = team.n_states, team.n_actions
        self.S, self.A, self.ar = S, A, np.arange(S)
        if expert_policy is None:
            self.blocks = [(np.full(S, a, dtype=np.int64), row_view(team.E_step, a * S, (a + 1) * S)) for a in range(A)]
        else:
            aE = np.asarray(expert_policy, dtype=np.int64)
            if aE.shape != (S,):
                raise ValueError(f"expert_policy has shape {aE.shape}, expected ({S},) over joint states")
            self.blocks = [(aE, team.E_step[aE * S + self.ar])]
        self.L = [row_view(team.L_step, a * S, (a + 1) * S) for a in range(A)]
        self.locked, self.terminal = np.flatnonzero(team.locked), np.flatnonzero(team.terminal)
        self.major_next = np.maximum(team.major_next, 0)
        #: the free interaction states, where pairs of actions can interact (locked and terminal ones cannot)
        self.I = np.flatnonzero(team.interaction & ~team.locked & ~team.terminal)
        self._mixes: dict[int, tuple] = {}
        self._expert_rewards: dict[int, np.ndarray] = {}
        #: the learner's share of the team reward, (S, A): 0 in interaction states (the flat penalty is the
        #: expert block's share there) and in terminal states, so a block's reward is one broadcast sum
        self._learner_reward = np.where(team.interaction[:, None], 0.0, jm.R_local[1])
        self._learner_reward[self.terminal] = 0.0
        self._buffer = np.empty((S, A))  # a block's reward, written afresh by every backup (no new pages each time)
        self.nonzeros = int(team.L_step.nnz) + sum(int(E.nnz) for _, E in self.blocks)

    def _mix(self, k: int):
        """Block ``k``'s interacting rows: ``(P(none), P(minor), P(major))``, each ``(len(I), A)``, over the
        free interaction states ``I`` (1 / 0 / 0 where the pair does not interact); cached."""
        if k not in self._mixes:
            aE = self.blocks[k][0]
            ctx = self.team.contexts(self.I[:, None], aE[self.I][:, None], np.arange(self.A)[None, :])
            hit = ctx >= 0
            p = self.p[np.maximum(ctx, 0)]
            self._mixes[k] = (np.where(hit, p[..., NONE], 1.0), np.where(hit, p[..., MINOR], 0.0),
                              np.where(hit, p[..., MAJOR], 0.0))
        return self._mixes[k]

    def _reward(self, k: int, out: np.ndarray | None = None) -> np.ndarray:
        """``(S, A)`` team reward of block ``k``'s expert action and each learner action
        (:meth:`~solvers.ba_dec_mdp.JointModel._reward`: the flat penalty in interaction states, the
        expected collision cost on interacting pairs, 0 in terminal states), into ``out`` if given.

        The same numbers as ``where(interaction, penalty, R_E + R_L)``: the expert's share (the penalty in
        interaction states, cached per block) plus the learner's (0 there), one pass instead of a masked
        select over a fresh array."""
        jm = self.jm
        if k not in self._expert_rewards:
            aE = self.blocks[k][0]
            rE = np.where(self.team.interaction, jm.penalty, jm.R_local[0, self.ar, aE])
            rE[self.terminal] = 0.0
            self._expert_rewards[k] = rE
        R = np.add(self._expert_rewards[k][:, None], self._learner_reward, out=out)
        if jm.collision_cost:
            R[self.I] -= jm.collision_cost * (1.0 - self._mix(k)[0])
        return R

    def q_block(self, k: int, V: np.ndarray, LV: np.ndarray) -> np.ndarray:
        """``(S, A)`` values of block ``k``'s expert action and every learner action under ``V``
        (``LV = learner_values(V)``)."""
        pn, pm, pM = self._mix(k)
        cont = self.blocks[k][1] @ LV
        I = self.I
        cont[I] = pn * cont[I] + pm * V[I][:, None] + pM * V[self.major_next[I]][:, None]
        cont[self.locked] = V[self.team.lock_next[self.locked]][:, None]
        cont[self.terminal] = V[self.terminal][:, None]
        cont *= self.jm.discount
        cont += self._reward(k, out=self._buffer)
        return cont

    def learner_values(self, V: np.ndarray) -> np.ndarray:
        """``LV[m, aL] = (L_step[aL] V)(m)``, C-contiguous: each block's product ``E @ LV`` would
        otherwise copy the transposed view first."""
        return np.ascontiguousarray((self.team.L_step @ V).reshape(self.A, self.S).T)

    def policy_mdp(self, pi: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(P_pi, r_pi)``: the ``(S, S)`` transitions and the rewards of joint-index policy ``pi``.

        The composition is one sparse product: row ``s`` of the expert's step under its action,
        with each column ``m`` moved to ``aL[s] * S + m``, times ``L_step``: the learner's step from
        ``m`` under the action chosen at ``s``."""
        S, A, team, jm, I = self.S, self.A, self.team, self.jm, self.I
        k, aL = np.divmod(np.asarray(pi, dtype=np.int64), A)
        if len(self.blocks) == 1:
            aE, E = self.blocks[0]
        else:
            aE, E = k, team.E_step[k * S + self.ar]
        src = np.repeat(self.ar, np.diff(E.indptr))
        ctx = team.contexts(I, aE[I], aL[I])
        hit = ctx >= 0
        p = self.p[np.maximum(ctx, 0)]
        pn = np.ones(S)
        pn[I] = np.where(hit, p[:, NONE], 1.0)
        scale = pn.copy()
        special = np.r_[self.locked, self.terminal]
        scale[special] = 0.0  # locked states step to lock_next, terminal ones stay (below)
        Ep = sp.csr_matrix((E.data * scale[src], (src, E.indices.astype(np.int64) + aL[src] * S)), shape=(S, A * S))
        extra = sp.csr_matrix((np.r_[np.where(hit, p[:, MINOR], 0.0), np.where(hit, p[:, MAJOR], 0.0), np.ones(special.size)],
                               (np.r_[I, I, special], np.r_[I, self.major_next[I], team.lock_next[self.locked], self.terminal])),
                              shape=(S, S))
        P = (Ep @ team.L_step + extra).tocsr()
        P.eliminate_zeros()
        r = np.where(team.interaction, jm.penalty, jm.R_local[0, self.ar, aE] + jm.R_local[1, self.ar, aL])
        if jm.collision_cost:
            r = r - jm.collision_cost * (1.0 - pn)
        r[self.terminal] = 0.0
        return P, r

def solve(fj: FactoredJoint, *, epsilon: float = 1e-4, max_iter: int = 100_000, V0=None, partial_steps: int | None = None):
    """Modified policy iteration on ``fj``'s backups (:func:`solvers.mdp.value_iteration`'s rule).

    Returns ``(policy over the joint index, V, backups, seconds)``."""
    t0 = time.perf_counter()
    g = fj.jm.discount
    S = fj.S
    V = np.zeros(S) if V0 is None else np.asarray(V0, dtype=float).copy()
    m = fj.A * len(fj.blocks) if partial_steps is None else int(partial_steps)
    thresh = epsilon * (1.0 - g) / g
    it, TV, last = 0, V, None
    while it < max_iter:
        TV, pi = fj.backup(V)
        r = TV - V
        it += 1
        hi, lo = float(r.max()), float(r.min())
        if hi - lo < thresh:
            TV = TV + g / (1.0 - g) * 0.5 * (hi + lo)
            break
        V = TV
        if m > 0:
            if last is None or not np.array_equal(pi, last):  # the policy's matrix, built again only when it changed
                (P_pi, r_pi), last = fj.policy_mdp(pi), pi
            for _ in range(m):
                V = r_pi + g * (P_pi @ V)
    return fj.greedy(TV), TV, it, time.perf_counter() - t0
