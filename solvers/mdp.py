"""Tabular MDP toolkit over sparse transition matrices (pure functions, no hidden state).

Conventions, shared by every function here and by the rest of the project:

* ``P`` is a ``scipy.sparse`` CSR matrix of shape ``(A * S, S)``, **action-major**: row
  ``a * S + s`` is the distribution of the next state after action ``a`` in state ``s``
  (this is :attr:`sortenv.tabular.SoloModel.P`).
* ``R`` is a dense ``(S, A)`` array of rewards ``R[s, a]``.
* A deterministic policy is an ``(S,)`` integer array ``policy[s]``; a stochastic policy is an
  ``(S, A)`` row-stochastic array ``policy[s, a]``.  Functions that take a policy accept both.
* ``V[s]`` are state values, ``Q[s, a]`` action values; finite-horizon results are indexed
  ``V[t, s]`` (``t`` = time step, ``V[horizon]`` the terminal value) and ``policy[t, s]``.

Everything is vectorised over the sparse matrices: a Bellman backup is one CSR mat-vec
``P @ V`` reshaped to ``(A, S)``; there is no Python loop over states.

**Tie-breaking** (everywhere a deterministic policy is extracted): the lowest action index
among the actions whose value is within ``tol`` of the best (:func:`greedy_policy`).

**Stopping rule of value iteration** (Puterman 1994, Sec. 6.6.3, span seminorm): with the
Bellman residual ``r = TV - V``, iteration stops when ``sp(r) = max r - min r <
epsilon * (1 - discount) / discount``.  Then (MacQueen's bounds)

    TV + discount/(1-discount) * min r  <=  V*  <=  TV + discount/(1-discount) * max r,

so the returned ``V = TV + discount/(1-discount) * (max r + min r)/2`` is within
``epsilon / 2`` of ``V*`` in sup-norm, and the policy greedy with respect to ``V`` (the one
returned, with ``Q = q_values(P, R, V)``) is ``epsilon``-optimal:
``||V^pi - V*||_inf <= epsilon``.  Internally the solver is *modified policy iteration*
(Puterman 6.5): between backups it applies ``m`` cheap partial evaluation steps of the
current greedy policy (an ``(S, S)`` mat-vec, ``A`` times cheaper than a backup).  Partial
evaluation steps never invalidate the bound above, which is checked at every backup.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

__all__ = [
    "FiniteHorizonResult",
    "SoftVIResult",
    "VIResult",
    "bellman_backup",
    "check_mdp",
    "evaluate_iterative",
    "finite_horizon_value_iteration",
    "greedy_policy",
    "random_mdp",
    "policy_evaluation",
    "policy_iteration",
    "policy_reward",
    "policy_transition",
    "q_values",
    "soft_sweeps",
    "soft_value_iteration",
    "state_visitation",
    "value_iteration",
    "value_iteration_levels",
    "value_iteration_ragged",
    "visitation_iterative",
]


# ---------------------------------------------------------------------------- results
@dataclasses.dataclass(frozen=True)
class VIResult:
    """Result of :func:`value_iteration` / :func:`policy_iteration`."""

    V: np.ndarray
    """``(S,)`` estimate of the optimal values, within ``epsilon / 2`` of ``V*`` in sup-norm."""
    Q: np.ndarray
    """``(S, A)`` action values ``q_values(P, R, V)``."""
    policy: np.ndarray
    """``(S,)`` int64 greedy policy of ``Q`` (lowest index among ties): ``epsilon``-optimal."""
    iterations: int
    """Bellman backups (value iteration) or improvement steps (policy iteration) performed."""
    residual: float
    """Span of the last Bellman residual ``sp(TV - V)`` (0 for exact policy iteration)."""
    sweeps: int = 0
    """Total mat-vec passes, backups plus partial evaluation steps (a cost measure)."""


@dataclasses.dataclass(frozen=True)
class SoftVIResult:
    """Result of :func:`soft_value_iteration`."""

    V: np.ndarray
    """``(S,)`` soft values ``V[s] = temperature * log sum_a exp(Q[s, a] / temperature)``."""
    Q: np.ndarray
    """``(S, A)`` soft action values ``R + discount * P V``."""
    policy: np.ndarray
    """``(S, A)`` stochastic soft-max policy ``exp((Q - V) / temperature)``."""
    iterations: int
    """Newton (soft policy iteration) steps or soft sweeps performed."""
    residual: float = 0.0
    """Sup-norm of the last soft Bellman residual."""


@dataclasses.dataclass(frozen=True)
class FiniteHorizonResult:
    """Result of :func:`finite_horizon_value_iteration`."""

    V: np.ndarray
    """``(horizon + 1, S)``: ``V[t, s]`` optimal expected return from ``s`` at time ``t``."""
    Q: np.ndarray
    """``(horizon, S, A)``: ``Q[t, s, a]``."""
    policy: np.ndarray
    """``(horizon, S)`` int64: ``policy[t, s]``, lowest index among ties."""


# ---------------------------------------------------------------------------- checks
def check_mdp(P, R=None) -> tuple[int, int]:
    """Validate ``P`` (CSR ``(A*S, S)``) and ``R`` (``(S, A)``); return ``(S, A)``.

    Raises ``ValueError`` naming both shapes when they disagree."""
    if not sp.issparse(P):
        raise ValueError(f"P must be a scipy.sparse matrix of shape (A*S, S), got {type(P).__name__}")
    n_rows, S = P.shape
    if S == 0 or n_rows % S:
        raise ValueError(f"P has shape {P.shape}: expected (A*S, S), the row count a multiple of the columns")
    A = n_rows // S
    if R is not None:
        R = np.asarray(R)
        if R.shape != (S, A):
            raise ValueError(f"R has shape {R.shape} but P of shape {P.shape} implies (S, A) = ({S}, {A})")
    return S, A


def _csr(P) -> sp.csr_matrix:
    return P if sp.isspmatrix_csr(P) or isinstance(P, sp.csr_array) else sp.csr_matrix(P)


def _check_discount(discount: float, *, allow_one: bool = False) -> float:
    d = float(discount)
    ok = 0.0 < d <= 1.0 if allow_one else 0.0 < d < 1.0
    if not ok:
        raise ValueError(f"discount={discount!r} is invalid: expected a number in (0, 1{']' if allow_one else ')'}")
    return d


def _policy_array(policy, S: int, A: int) -> np.ndarray:
    pi = np.asarray(policy)
    if pi.shape == (S,):
        if pi.dtype.kind not in "iu":
            raise ValueError(f"a deterministic policy must hold integers, got dtype {pi.dtype}")
        if np.any((pi < 0) | (pi >= A)):
            raise ValueError(f"policy actions must be in 0..{A - 1}")
        return pi.astype(np.int64, copy=False)
    if pi.shape == (S, A):
        pi = pi.astype(float, copy=False)
        if np.any(pi < -1e-12) or not np.allclose(pi.sum(axis=1), 1.0, atol=1e-8):
            raise ValueError("a stochastic policy (S, A) must have non-negative rows summing to one")
        return pi
    raise ValueError(f"policy has shape {pi.shape}: expected ({S},) actions or ({S}, {A}) probabilities")


# ---------------------------------------------------------------------------- basics
def q_values(P, R, V, *, discount: float) -> np.ndarray:
    """``Q[s, a] = R[s, a] + discount * sum_s' P[a*S + s, s'] V[s']`` as an ``(S, A)`` array."""
    S, A = check_mdp(P, R)
    PV = (P @ np.asarray(V, dtype=float)).reshape(A, S)
    return np.asarray(R, dtype=float) + discount * PV.T


def greedy_policy(Q, *, tol: float = 1e-9) -> np.ndarray:
    """``(S,)`` int64 greedy policy of ``Q`` ``(S, A)``.

    Tie-breaking: the **lowest action index** among the actions with
    ``Q[s, a] >= max_a Q[s, a] - tol``."""
    Q = np.asarray(Q, dtype=float)
    if Q.ndim != 2:
        raise ValueError(f"Q must be (S, A), got shape {Q.shape}")
    best = Q.max(axis=1, keepdims=True)
    return np.argmax(Q >= best - tol, axis=1).astype(np.int64)


def policy_transition(P, policy) -> sp.csr_matrix:
    """``(S, S)`` CSR transition matrix of ``policy`` (``(S,)`` actions or ``(S, A)`` probabilities)."""
    S, A = check_mdp(P)
    P = _csr(P)
    pi = _policy_array(policy, S, A)
    if pi.ndim == 1:
        return sp.csr_matrix(P[pi * S + np.arange(S)])
    # stochastic: weight each row a*S+s by pi[s, a], then fold the A blocks onto S rows
    coo = P.tocoo()
    s = coo.row % S
    a = coo.row // S
    out = sp.csr_matrix((coo.data * pi[s, a], (s, coo.col)), shape=(S, S))
    out.sum_duplicates()
    return out


def policy_reward(R, policy) -> np.ndarray:
    """``(S,)`` expected one-step reward of ``policy`` under ``R`` ``(S, A)``."""
    R = np.asarray(R, dtype=float)
    S, A = R.shape
    pi = _policy_array(policy, S, A)
    if pi.ndim == 1:
        return R[np.arange(S), pi]
    return np.einsum("sa,sa->s", R, pi)


def bellman_backup(P, R, V, *, discount: float) -> tuple[np.ndarray, np.ndarray]:
    """One Bellman optimality backup: ``(TV, greedy policy)`` (exact ties: lowest index)."""
    Q = q_values(P, R, V, discount=discount)
    a = np.argmax(Q, axis=1)
    return Q[np.arange(Q.shape[0]), a], a.astype(np.int64)


def policy_evaluation(P, R, policy, *, discount: float, method: str = "direct",
                      epsilon: float = 1e-10, max_iter: int = 1_000_000, V0=None) -> np.ndarray:
    """Values ``V^pi`` ``(S,)`` of ``policy`` under rewards ``R``.

    ``method="direct"`` solves ``(I - discount * P_pi) V = R_pi`` by sparse LU (exact up to
    rounding); ``method="iterative"`` applies ``V <- R_pi + discount * P_pi V`` until the
    sup-norm change is below ``epsilon * (1 - discount) / discount`` (then ``||V - V^pi|| <
    epsilon``)."""
    S, A = check_mdp(P, R)
    discount = _check_discount(discount)
    P_pi = policy_transition(P, policy)
    r_pi = policy_reward(R, policy)
    if method == "direct":
        M = (sp.identity(S, format="csc") - discount * P_pi).tocsc()
        return spla.splu(M).solve(r_pi)
    if method == "iterative":
        V = np.zeros(S) if V0 is None else np.asarray(V0, dtype=float).copy()
        thresh = epsilon * (1.0 - discount) / discount
        for _ in range(max_iter):
            V_new = r_pi + discount * (P_pi @ V)
            if np.max(np.abs(V_new - V)) < thresh:
                return V_new
            V = V_new
        return V
    raise ValueError(f"method={method!r} is invalid: expected 'direct' or 'iterative'")


# ---------------------------------------------------------------------------- optimal control
def value_iteration(P, R, *, discount: float, epsilon: float = 1e-6, max_iter: int = 100_000,
                    V0=None, partial_steps: int | None = None) -> VIResult:
    """An ``epsilon``-optimal policy and values by (modified) value iteration.

    Stopping rule: span of the Bellman residual below ``epsilon * (1-discount) / discount``
    (see the module docstring); the returned ``V`` is within ``epsilon / 2`` of ``V*`` and the
    returned ``policy`` (greedy in ``Q = q_values(P, R, V)``, lowest index among ties within
    ``1e-9``) has ``||V^policy - V*||_inf <= epsilon``.

    Args:
        P, R: the MDP (module conventions).
        discount: in (0, 1).
        epsilon: target sup-norm sub-optimality of the returned policy.
        max_iter: limit on Bellman backups (the result then carries the residual reached).
        V0: initial values (warm start), default zeros.
        partial_steps: partial policy-evaluation steps between backups (modified policy
            iteration); ``0`` is plain value iteration; ``None`` picks ``A`` (a partial step
            costs ``1/A`` of a backup, so each backup is followed by about one backup's worth
            of cheap evaluation).
    """
    S, A = check_mdp(P, R)
    discount = _check_discount(discount)
    if not epsilon > 0:
        raise ValueError(f"epsilon={epsilon!r} is invalid: expected a positive number")
    P = _csr(P)
    Rt = np.ascontiguousarray(np.asarray(R, dtype=float).T)  # (A, S)
    V = np.zeros(S) if V0 is None else np.asarray(V0, dtype=float).copy()
    if V.shape != (S,):
        raise ValueError(f"V0 has shape {V.shape}, expected ({S},)")
    m = A if partial_steps is None else int(partial_steps)
    thresh = epsilon * (1.0 - discount) / discount
    ar = np.arange(S)
    it = sweeps = 0
    res = np.inf
    TV = V
    while it < max_iter:
        Qt = (P @ V).reshape(A, S)
        Qt *= discount
        Qt += Rt
        pi = np.argmax(Qt, axis=0)
        TV = Qt[pi, ar]
        r = TV - V
        it += 1
        sweeps += 1
        hi, lo = float(r.max()), float(r.min())
        res = hi - lo
        if res < thresh:
            TV = TV + discount / (1.0 - discount) * 0.5 * (hi + lo)
            break
        V = TV
        if m > 0:
            P_pi = P[pi * S + ar]
            r_pi = Rt[pi, ar]
            for _ in range(m):
                V = r_pi + discount * (P_pi @ V)
            sweeps += m
    V = TV
    Q = q_values(P, R, V, discount=discount)
    return VIResult(V=V, Q=Q, policy=greedy_policy(Q), iterations=it, residual=res, sweeps=sweeps)


def policy_iteration(P, R, *, discount: float, policy0=None, max_iter: int = 1000, tol: float = 1e-9) -> VIResult:
    """Exact optimal values and policy by Howard's policy iteration with sparse LU solves.

    Improvement switches an action only when it beats the current one by more than ``tol``
    (so the iteration terminates despite rounding); the final policy is then re-extracted
    with :func:`greedy_policy` (lowest index within ``tol``).  Best for models up to ~10^5
    states where one sparse factorisation is cheap; ``V`` is exact up to rounding."""
    S, A = check_mdp(P, R)
    discount = _check_discount(discount)
    P = _csr(P)
    R = np.asarray(R, dtype=float)
    pi = np.zeros(S, dtype=np.int64) if policy0 is None else _policy_array(policy0, S, A).copy()
    if pi.ndim != 1:
        raise ValueError("policy0 must be a deterministic (S,) policy")
    ar = np.arange(S)
    folder = _PolicyFolder(P, S, A)  # one fill-reducing ordering for every policy's system
    Rt = np.ascontiguousarray(R.T)
    it = 0
    while it < max_iter:
        it += 1
        onehot = np.zeros((A, S))
        onehot[pi, ar] = 1.0
        V = folder.factor(onehot, discount).solve(Rt[pi, ar])
        Q = q_values(P, R, V, discount=discount)
        cur = Q[ar, pi]
        best = np.argmax(Q, axis=1)
        better = Q[ar, best] > cur + tol
        if not better.any():
            break
        pi = np.where(better, best, pi)
    return VIResult(V=V, Q=Q, policy=greedy_policy(Q, tol=tol), iterations=it, residual=0.0, sweeps=it)


def finite_horizon_value_iteration(P, R, *, horizon: int, discount: float = 1.0,
                                   terminal_value=None) -> FiniteHorizonResult:
    """Backward induction over ``horizon`` steps.

    ``V[horizon] = terminal_value`` (default zeros); for ``t = horizon-1 .. 0``:
    ``Q[t] = R + discount * P V[t+1]``, ``V[t] = max_a Q[t]``, ``policy[t]`` greedy (lowest
    index within ``1e-9``)."""
    S, A = check_mdp(P, R)
    discount = _check_discount(discount, allow_one=True)
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon={horizon!r} is invalid: expected a positive integer")
    P = _csr(P)
    V = np.zeros((horizon + 1, S))
    if terminal_value is not None:
        V[horizon] = np.asarray(terminal_value, dtype=float)
    Q = np.empty((horizon, S, A))
    pol = np.empty((horizon, S), dtype=np.int64)
    for t in range(horizon - 1, -1, -1):
        Q[t] = q_values(P, R, V[t + 1], discount=discount)
        pol[t] = greedy_policy(Q[t])
        V[t] = Q[t].max(axis=1)
    return FiniteHorizonResult(V=V, Q=Q, policy=pol)


# ---------------------------------------------------------------------------- soft (MaxEnt) control
def _logsumexp_rows(Qt: np.ndarray, temperature: float, policy: bool = True):
    """Soft max over axis 0 of ``Qt`` ``(A, S)``: returns ``(V (S,), policy (A, S) or None)``."""
    m = Qt.max(axis=0)
    E = Qt - m
    if temperature != 1.0:
        E /= temperature
    np.exp(E, out=E)
    Z = E.sum(axis=0)
    V = np.log(Z)
    if temperature != 1.0:
        V *= temperature
    V += m
    if not policy:
        return V, None
    E /= Z
    return V, E


def soft_value_iteration(P, R, *, discount: float, temperature: float = 1.0, epsilon: float = 1e-8,
                         max_iter: int = 100_000, method: str = "newton", V0=None,
                         terminal=None) -> SoftVIResult:
    """Soft (maximum-entropy) optimal values and policy (Ziebart 2010; Haarnoja et al. 2017).

    Soft Bellman equation: ``Q = R + discount * P V``, ``V[s] = temperature * log sum_a
    exp(Q[s, a] / temperature)``, policy ``pi[s, a] = exp((Q[s, a] - V[s]) / temperature)``.
    As ``temperature -> 0`` it tends to the hard optimum (``0 <= V_soft - V* <= temperature *
    log A / (1 - discount)``).

    ``terminal``: optional ``(S,)`` bool mask of states where the episode ends.  They are
    treated as absorbing with a single zero-reward action, so their soft value is 0 (a plain
    absorbing state with ``A`` equivalent actions would collect ``temperature * log A`` of
    entropy per step for ever, a spurious bonus for finishing); their policy row is uniform.

    Methods:
        ``"newton"`` (default): soft policy iteration, i.e. Newton's method on the soft
        Bellman equation: evaluate the current soft policy exactly (sparse LU of
        ``I - discount P_pi``, entropy included), then take the soft-max.  Converges
        quadratically near the fixed point: a handful of factorisations.  Stops when the
        sup-norm soft Bellman residual is below ``epsilon * (1 - discount)``.
        ``"sweep"``: soft value iteration with the span stopping rule and MacQueen's
        extrapolation, exactly as :func:`value_iteration` (the soft operator is monotone and
        ``T(V + c) = TV + discount * c``): stops when ``sp(TV - V) < 2 * epsilon * (1 -
        discount) / discount``.  No factorisation; best for well-mixing dynamics.
    In both cases ``||V - V_soft*||_inf <= epsilon``.
    """
    S, A = check_mdp(P, R)
    discount = _check_discount(discount)
    if not temperature > 0:
        raise ValueError(f"temperature={temperature!r} is invalid: expected a positive number")
    if method not in ("newton", "sweep"):
        raise ValueError(f"method={method!r} is invalid: expected 'newton' or 'sweep'")
    P = _csr(P)
    Rt = np.ascontiguousarray(np.asarray(R, dtype=float).T)
    term = None if terminal is None else np.asarray(terminal, dtype=bool)
    if term is not None and term.shape != (S,):
        raise ValueError(f"terminal has shape {term.shape}, expected ({S},)")
    V = np.zeros(S) if V0 is None else np.asarray(V0, dtype=float).copy()
    if method == "sweep":
        V, it, res = soft_sweeps(P, Rt, V, discount=discount, temperature=temperature, epsilon=epsilon,
                                 max_iter=max_iter, terminal=term)
    else:
        V, it, res = _soft_newton(P, Rt, V, discount=discount, temperature=temperature, epsilon=epsilon,
                                  max_iter=max_iter, terminal=term)
    Qt = (P @ V).reshape(A, S) * discount + Rt
    V_fin, pi_t = _logsumexp_rows(Qt, temperature)
    if term is not None:
        V_fin[term] = discount * V[term]
        pi_t[:, term] = 1.0 / A
    return SoftVIResult(V=V_fin, Q=np.ascontiguousarray(Qt.T), policy=np.ascontiguousarray(pi_t.T),
                        iterations=it, residual=res)


def _soft_newton(P, Rt, V, *, discount: float, temperature: float, epsilon: float, max_iter: int, terminal):
    """Soft policy iteration (Newton on the soft Bellman equation) from ``V``: ``(V, iterations, residual)``."""
    S, A = P.shape[1], Rt.shape[0]
    folder = _PolicyFolder(P, S, A)
    thresh = epsilon * (1.0 - discount)
    res, it = np.inf, 0
    while it < max_iter:
        it += 1
        V_new, pi_t = _soft_backup(P, Rt, V, discount, temperature, terminal)
        res = float(np.max(np.abs(V_new - V)))
        if res < max(thresh, 1e-14 * (1.0 + float(np.max(np.abs(V))))):  # or rounding level
            return V_new, it, res
        V = folder.evaluate_soft(pi_t, Rt, discount, temperature, terminal)
    return V, it, res


def _soft_backup(P, Rt, V, discount, temperature, term, policy: bool = True):
    """Soft Bellman backup in the ``(A, S)`` layout: ``(TV (S,), policy (A, S) or None)``."""
    A, S = Rt.shape
    Qt = (P @ V).reshape(A, S)
    Qt *= discount
    Qt += Rt
    V_new, pi_t = _logsumexp_rows(Qt, temperature, policy)
    if term is not None:
        V_new[term] = discount * V[term]
    return V_new, pi_t


def soft_sweeps(P, Rt, V, *, discount, temperature, epsilon, max_iter, terminal=None):
    """Soft value iteration from ``V`` with the span rule; returns ``(V, sweeps, span)``.

    ``Rt`` is the ``(A, S)`` reward layout.  See :func:`soft_value_iteration` (``"sweep"``)."""
    thresh = 2.0 * epsilon * (1.0 - discount) / discount
    k = discount / (1.0 - discount)
    res = np.inf
    for it in range(1, max_iter + 1):
        TV, _ = _soft_backup(P, Rt, V, discount, temperature, terminal, policy=False)
        r = TV - V
        hi, lo = float(r.max()), float(r.min())
        res = hi - lo
        if res < thresh:
            return TV + k * 0.5 * (hi + lo), it, res
        V = TV
    return V, max_iter, res


class _PermutedLU:
    """Sparse LU of ``M[perm][:, perm]``, solving systems in ``M`` (or ``M^T``)."""

    def __init__(self, lu, perm):
        self.lu, self.perm = lu, perm

    def solve(self, b, trans: str = "N"):
        y = self.lu.solve(np.ascontiguousarray(b[self.perm]), trans=trans)
        x = np.empty_like(y)
        x[self.perm] = y
        return x


class _PolicyFolder:
    """Folds the ``A`` action blocks of ``P`` into ``P_pi`` for many stochastic policies fast.

    Built once per ``P``: the union sparsity pattern of the blocks and, for every non-zero of
    ``P``, its slot in that pattern; ``P_pi.data`` is then one ``bincount``.  For the
    factorisation of ``I - discount * P_pi`` it also keeps a fill-reducing ordering
    (reverse Cuthill-McKee of the pattern, computed once) and the slots of the permuted CSC
    matrix, so each factorisation is one ``bincount`` plus SuperLU with the natural order and
    no pivoting (``I - discount * P_pi`` is strictly diagonally dominant, so elimination
    without pivoting is stable).
    """

    def __init__(self, P: sp.csr_matrix, S: int, A: int):
        coo = P.tocoo()
        self.S, self.A = S, A
        s_of = (coo.row % S).astype(np.int64)
        col = coo.col.astype(np.int64)
        self.flat_sa = coo.row.astype(np.int64)  # a*S + s, index into pi_t.ravel()
        self.data = coo.data
        uniq, self.slot = np.unique(s_of * S + col, return_inverse=True)
        self.slot = self.slot.ravel()
        self.n = uniq.size
        rows, cols = uniq // S, uniq % S
        # csr construction keeps np.unique's (row, col) order, so the slots line up
        self.pattern = sp.csr_matrix((np.ones(uniq.size), (rows, cols)), shape=(S, S))
        self.eye = sp.identity(S, format="csc")
        # factorisation structure: permuted CSC of pattern + identity
        ar = np.arange(S, dtype=np.int64)
        pat = sp.csr_matrix((np.ones(uniq.size + S), (np.r_[rows, ar], np.r_[cols, ar])), shape=(S, S))
        self.perm = csgraph.reverse_cuthill_mckee(pat, symmetric_mode=False).astype(np.int64)
        inv = np.empty(S, dtype=np.int64)
        inv[self.perm] = ar
        keys = np.unique(np.r_[inv[cols] * S + inv[rows], inv * S + inv])
        self.m_indices = (keys % S).astype(np.int32)
        self.m_indptr = np.r_[0, np.cumsum(np.bincount(keys // S, minlength=S))].astype(np.int32)
        self.m_slot = np.searchsorted(keys, inv[col] * S + inv[s_of])
        self.m_diag = np.searchsorted(keys, inv * S + inv)
        self.m_n = keys.size

    def fold(self, pi_t: np.ndarray) -> sp.csr_matrix:
        """``P_pi`` for the policy given as ``(A, S)`` probabilities."""
        w = self.data * pi_t.ravel()[self.flat_sa]
        M = self.pattern.copy()
        M.data = np.bincount(self.slot, weights=w, minlength=self.n)
        return M

    def factor(self, pi_t: np.ndarray, discount: float) -> _PermutedLU:
        """Sparse LU of ``I - discount * P_pi`` (``solve(b, trans)`` in original state order)."""
        w = self.data * pi_t.ravel()[self.flat_sa]
        vals = np.bincount(self.m_slot, weights=w, minlength=self.m_n)
        vals *= -discount
        vals[self.m_diag] += 1.0
        M = sp.csc_matrix((vals, self.m_indices, self.m_indptr), shape=(self.S, self.S))
        lu = spla.splu(M, permc_spec="NATURAL", diag_pivot_thresh=0.0)
        return _PermutedLU(lu, self.perm)

    def evaluate_soft(self, pi_t, Rt, discount, temperature, term, return_lu: bool = False):
        """Soft values of the stochastic policy: reward plus ``temperature`` times entropy."""
        with np.errstate(divide="ignore", invalid="ignore"):
            logp = np.where(pi_t > 0, np.log(np.where(pi_t > 0, pi_t, 1.0)), 0.0)
        r = np.einsum("as,as->s", pi_t, Rt - temperature * logp)
        pt = pi_t
        if term is not None and term.any():
            r = r.copy()
            r[term] = 0.0
            pt = pi_t.copy()
            # terminal rows: no outflow and zero reward, so V[term] = 0
            pt[:, term] = 0.0
        lu = self.factor(pt, discount)
        V = lu.solve(r)
        return (V, lu) if return_lu else V


def evaluate_iterative(P_pi, r, *, discount: float, epsilon: float = 1e-10, max_iter: int = 100_000, X0=None):
    """Solve ``X = r + discount * P_pi X`` by iteration with the span rule and extrapolation.

    ``r`` is ``(S,)`` or ``(S, K)`` (each column is its own evaluation).  Stops when every
    column's residual span is below ``2 * epsilon * (1 - discount) / discount`` and returns
    ``(X, iterations)`` with ``||X - X*||_inf <= epsilon`` per column (MacQueen's bounds for the
    affine operator)."""
    X = np.zeros_like(r, dtype=float) if X0 is None else np.array(X0, dtype=float)
    thresh = 2.0 * epsilon * (1.0 - discount) / discount
    k = discount / (1.0 - discount)
    for it in range(1, max_iter + 1):
        TX = P_pi @ X
        TX *= discount
        TX += r
        D = TX - X
        hi, lo = D.max(axis=0), D.min(axis=0)
        if np.all(hi - lo < thresh):
            return TX + k * 0.5 * (hi + lo), it
        X = TX
    return X, max_iter


def visitation_iterative(PT, start, *, discount: float, epsilon: float = 1e-10, max_iter: int = 100_000):
    """Discounted visitation ``d = sum_t discount^t (P_pi^T)^t start`` by forward propagation.

    ``PT`` is ``P_pi^T`` (CSR; rows may sum to less than one where mass leaves).  After ``k``
    steps the tail ``sum_{t>k} discount^t x_t`` is replaced by ``x_k discount^{k+1} / (1 -
    discount)`` (the chain has mixed); iteration stops when the bound on that replacement,
    ``discount^k / (1 - discount) * ||x_k - x_{k-1}||_1 / (1 - c)`` with ``c`` the observed
    contraction of successive differences, is below ``epsilon``.  Returns ``(d, steps)``."""
    x = np.asarray(start, dtype=float).copy()
    d = x.copy()
    w = 1.0
    prev = None
    tail = discount / (1.0 - discount)
    for k in range(1, max_iter + 1):
        x_new = PT @ x
        w *= discount
        d += w * x_new
        delta = float(np.abs(x_new - x).sum())
        c = min(delta / prev, 0.999) if prev else 0.999
        if w / (1.0 - discount) * delta / (1.0 - c) < epsilon:
            d += w * tail * x_new
            return d, k
        x, prev = x_new, max(delta, 1e-300)
    return d, max_iter


def state_visitation(P, policy, start, *, discount: float | None = None, horizon: int | None = None) -> np.ndarray:
    """Expected (discounted) visits ``d[s]`` of each state under ``policy`` from ``start``.

    * ``discount`` only: ``d = sum_{t>=0} discount^t Pr(s_t = s)``, solved exactly as
      ``(I - discount * P_pi^T) d = start`` (sums to ``1 / (1 - discount)``).
    * ``horizon`` (optionally with ``discount``): ``d = sum_{t<horizon} discount^t Pr(s_t = s)``
      by forward propagation (sums to ``horizon`` undiscounted).

    ``start`` is an ``(S,)`` distribution or a single state index."""
    S, A = check_mdp(P)
    if np.ndim(start) == 0:
        st = np.zeros(S)
        st[int(start)] = 1.0
    else:
        st = np.asarray(start, dtype=float)
        if st.shape != (S,):
            raise ValueError(f"start has shape {st.shape}, expected ({S},) or a state index")
    if discount is None and horizon is None:
        raise ValueError("state_visitation needs a discount, a horizon or both")
    P_pi = policy_transition(P, policy)
    if horizon is None:
        discount = _check_discount(discount)
        M = (sp.identity(S, format="csc") - discount * P_pi.T).tocsc()
        return spla.splu(M).solve(st)
    g = 1.0 if discount is None else _check_discount(discount, allow_one=True)
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon={horizon!r} is invalid: expected a positive integer")
    PT = P_pi.T.tocsr()
    d = np.zeros(S)
    x = st.copy()
    w = 1.0
    for _ in range(horizon):
        d += w * x
        x = PT @ x
        w *= g
    return d


def random_mdp(rng: np.random.Generator, n_states: int, n_actions: int, successors: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """A random sparse MDP for benchmarks: ``(P, R)`` with ``P`` CSR ``(A*S, S)`` (action-major),
    ``successors`` distinct successors per row with exponential-distributed probabilities, and
    standard normal rewards ``R`` ``(S, A)``; every draw from ``rng``."""
    S, A, k = int(n_states), int(n_actions), int(successors)
    if S < 1 or A < 1 or not 1 <= k <= S:
        raise ValueError(f"random_mdp needs n_states >= 1, n_actions >= 1 and 1 <= successors <= n_states; got {S}, {A}, {k}")
    n = A * S
    first = rng.integers(S, size=n)
    gaps = rng.integers(1, max(2, S // k), size=(n, k - 1))
    cols = (first[:, None] + np.concatenate([np.zeros((n, 1), dtype=np.int64), np.cumsum(gaps, axis=1)], axis=1)) % S
    cols.sort(axis=1)
    probs = rng.exponential(size=(n, k))
    probs /= probs.sum(axis=1, keepdims=True)
    P = sp.csr_matrix((probs.ravel(), cols.ravel().astype(np.int32), np.arange(0, n * k + 1, k, dtype=np.int32)),
                      shape=(n, S))
    return P, rng.normal(size=(S, A))


def value_iteration_ragged(P, R, state, *, discount: float, epsilon: float = 1e-6, max_iter: int = 100_000,
                           partial_steps: int = 8, V0=None) -> VIResult:
    """:func:`value_iteration` for an MDP whose states have different action sets.

    Row ``k`` of ``P`` (CSR ``(K, S)``) and ``R[k]`` (``(K,)``) are the transition and reward of
    the ``k``-th (state, action) pair, whose state is ``state[k]``; the pairs are sorted by state
    and every state has at least one.  The stopping rule and its guarantee are those of
    :func:`value_iteration` (the MacQueen bounds hold for any action sets).  Returns a
    :class:`VIResult` whose ``policy[s]`` is the *pair index* ``k`` of the greedy choice (lowest
    ``k`` among ties within 1e-9) and whose ``Q`` is the ``(K,)`` pair values."""
    P = _csr(P)
    R = np.asarray(R, dtype=float)
    state = np.asarray(state, dtype=np.int64)
    K, S = P.shape
    if R.shape != (K,) or state.shape != (K,):
        raise ValueError(f"R has shape {R.shape} and state {state.shape}, P of shape {P.shape} implies ({K},) each")
    starts = np.flatnonzero(np.r_[True, state[1:] != state[:-1]])
    if np.any(np.diff(state) < 0) or starts.size != S or state[0] != 0 or state[-1] != S - 1:
        raise ValueError("state must be sorted and give every state 0..S-1 at least one (state, action) pair")
    discount = _check_discount(discount)
    best = _RaggedMax(state, starts)
    V = np.zeros(S) if V0 is None else np.asarray(V0, dtype=float).copy()
    thresh = epsilon * (1.0 - discount) / discount
    it, res, TV, pick = 0, np.inf, V, None
    while it < max_iter:
        Q = R + discount * (P @ V)
        TV, new_pick = best(Q, 0.0)
        r = TV - V
        it += 1
        hi, lo = float(r.max()), float(r.min())
        res = hi - lo
        if res < thresh:
            TV = TV + discount / (1.0 - discount) * 0.5 * (hi + lo)
            break
        V = TV
        if pick is None or not np.array_equal(new_pick, pick):  # the same policy: the same rows
            pick = new_pick
            P_pi, r_pi = P[pick], R[pick]
        for _ in range(partial_steps):
            V = r_pi + discount * (P_pi @ V)
    Q = R + discount * (P @ TV)
    return VIResult(V=TV, Q=Q, policy=best(Q, 1e-9)[1], iterations=it, residual=res, sweeps=it * (1 + partial_steps))


class _RaggedMax:
    """Per state, the best value of its pairs and the lowest pair index within ``tol`` of it: on a
    dense ``(S, most pairs)`` table when that is small, else by ``reduceat`` over the sorted pairs."""

    def __init__(self, state: np.ndarray, starts: np.ndarray):
        self.state, self.starts = state, starts
        counts = np.diff(np.r_[starts, state.size])
        self.width = int(counts.max())
        self.dense = starts.size * self.width <= 4 * state.size
        if self.dense:
            self.pos = state * self.width + (np.arange(state.size) - np.repeat(starts, counts))
            self.pair = np.full(starts.size * self.width, -1, dtype=np.int64)
            self.pair[self.pos] = np.arange(state.size)
            self.table = np.full(starts.size * self.width, -np.inf)

    def __call__(self, Q: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
        if self.dense:
            self.table[self.pos] = Q
            T = self.table.reshape(-1, self.width)
            if tol == 0.0:
                j = np.argmax(T, axis=1)
            else:
                j = np.argmax(T >= T.max(axis=1, keepdims=True) - tol, axis=1)
            rows = np.arange(T.shape[0])
            return T[rows, np.argmax(T, axis=1)] if tol else T[rows, j], self.pair[rows * self.width + j]
        top = np.maximum.reduceat(Q, self.starts)
        ok = Q >= top[self.state] - tol
        return top, np.minimum.reduceat(np.where(ok, np.arange(Q.size), Q.size), self.starts)


def value_iteration_levels(P, R, state, level, *, discount: float, epsilon: float = 1e-6,
                           partial_steps: int = 4) -> VIResult:
    """:func:`value_iteration_ragged` for a problem whose states fall into levels that transitions
    never climb (``level[s']`` <= ``level[s]`` for every successor; a ``ValueError`` says where that
    fails), such as the balls still to sort: the levels are solved in increasing order, each one a
    small problem whose exits to lower levels are already known, and each to ``epsilon`` divided by
    the number of levels so that the whole is ``epsilon``-optimal.  ``level`` is ``(S,)`` integers;
    the result is indexed as :func:`value_iteration_ragged`'s."""
    P = _csr(P)
    R, state, level = np.asarray(R, dtype=float), np.asarray(state, dtype=np.int64), np.asarray(level, dtype=np.int64)
    K, S = P.shape
    if level.shape != (S,):
        raise ValueError(f"level has shape {level.shape}, expected ({S},) for P of shape {P.shape}")
    rows_of = np.repeat(np.arange(K), np.diff(P.indptr))
    up = level[P.indices] > level[state[rows_of]]
    if up.any():
        k = int(rows_of[np.argmax(up)])
        raise ValueError(f"pair {k} of state {state[k]} (level {level[state[k]]}) moves up to state "
                         f"{P.indices[np.argmax(up)]} (level {level[P.indices[np.argmax(up)]]}): levels must never climb")
    levels = np.unique(level)
    V, policy, Q, it = np.zeros(S), np.zeros(S, dtype=np.int64), np.zeros(K), 0
    for lv in levels:
        st = np.flatnonzero(level == lv)
        rows = np.flatnonzero(level[state] == lv)
        sub = P[rows]
        below = sub @ np.where(level < lv, V, 0.0)
        local = np.full(S, -1, dtype=np.int64)
        local[st] = np.arange(st.size)
        res = value_iteration_ragged(sub[:, st], R[rows] + discount * below, local[state[rows]], discount=discount,
                                     epsilon=epsilon / levels.size, partial_steps=partial_steps)
        V[st], policy[st], Q[rows] = res.V, rows[res.policy], res.Q
        it += res.iterations
    return VIResult(V=V, Q=Q, policy=policy, iterations=it, residual=0.0, sweeps=it * (1 + partial_steps))
