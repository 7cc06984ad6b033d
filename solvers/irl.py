"""Maximum (causal) entropy inverse reinforcement learning on a tabular model.

Ziebart, Bagnell & Dey, "Modeling interaction via the principle of maximum causal entropy"
(ICML 2010), the stochastic-dynamics form of Ziebart et al., "Maximum entropy inverse
reinforcement learning" (AAAI 2008); discounted as in Gleave & Toyer, "A primer on maximum
causal entropy inverse reinforcement learning" (2022), Sec. 4.

Model: reward ``R_theta[s, a] = phi[s, a] @ theta`` with features ``phi`` ``(S, A, K)``; the
expert is modelled as soft-optimal at ``temperature`` (default 1; the scale of ``theta`` is
learned): ``pi_theta[s, a] = exp((Q_theta[s, a] - V_theta[s]) / temperature)`` with the soft
values of :func:`solvers.mdp.soft_value_iteration`.  Two objectives of the same model, both
maximised by L-BFGS-B (``scipy.optimize.minimize``) from ``init`` (default zeros):

``objective="dual"`` (discounted feature matching, Gleave & Toyer Sec. 4; concave)
    ``g(theta) = theta @ mu_demo - rho0 @ V_theta``, with ``mu_demo`` the mean over
    demonstrated episodes of ``sum_t discount^t phi(s_t, a_t)`` and ``rho0`` the empirical
    distribution of the episodes' first states.  Gradient: exactly the feature-expectation
    gap ``mu_demo - mu_theta``, ``mu_theta = rho0 @ psi`` the soft policy's discounted
    feature expectations.

``objective="likelihood"`` (the default; the causal log-likelihood of the demonstrated
actions, Ziebart 2010; smooth, not concave in general)
    ``L(theta) = (1/n_episodes) sum_t log pi_theta(a_t | s_t)``.  Gradient:
    ``sum_t [phi(s_t, a_t) + discount * E[psi(s') | s_t, a_t] - psi(s_t)]`` per episode: the
    demonstrated features minus the soft policy's expected features attributed to each
    visited state.  In expectation over the dynamics it equals the dual's gradient (the sum
    telescopes); on one finite demonstration it does not, and that matters here: the dual
    weighs the decision at step ``t`` by ``discount^t``, so the random order in which colors
    come off the table (drawn by the dynamics, not chosen by the expert) shifts the learned
    weight of each sort, while the likelihood counts every demonstrated decision once.  On
    the default sorting task with one demonstration (``l2 = 1e-2``, 20 seeds) the dual gave
    zero policy divergence in 12 seeds, the likelihood in all 20;
    ``benchmarks/irl_accuracy.py`` reports both at the defaults.

The likelihood uses ``psi = (I - discount P_pi)^{-1} phi_pi`` ``(S, K)``, ``psi[s] =
dV_theta[s]/dtheta``: one sparse solve with ``K`` right-hand sides reusing the factorisation
of the last Newton step of the soft solve (or a fixed-point evaluation, for dense-ish
dynamics).  The dual needs only ``mu_theta = rho0 @ psi``, obtained from the discounted
visitation ``d = (I - discount P_pi^T)^{-1} rho0`` (one right-hand side).

Regularisation: features that are never demonstrated (the wrong sorts, for a correct
expert) have ``mu_demo[k] = 0`` while ``mu_theta[k] > 0`` for every finite ``theta``, so
without a penalty their weights can run to ``-inf`` (in practice their gradient vanishes
once the soft policy stops reaching them, leaving the weight wherever it then is).  The
default ``l2 = 1e-3`` (a Gaussian prior, ``l2 / 2 * ||theta||^2`` subtracted from the
objective) keeps every weight finite (and makes the dual strictly concave); ``bounds`` can box the weights
instead.  With ``l2 = 0`` and no bounds the search stops once the weights' norm passes ``1e6``, and
the dual's result says why it found no optimum (:func:`dual_unbounded_directions`, a
:class:`DualUnboundedWarning` and ``history["unbounded"]``): on one demonstration of a correct
expert it has none, since the wrong sorts are at the least any policy achieves and one stochastic
run can beat every policy's expectation along a sort (4 balls, discount 0.9: GreenInGreen
demonstrated 0.90 against at most 0.67 expected).  The penalty is kept small on purpose: a near-deterministic
expert only bounds the sort weights from below (relative to the well-determined action penalty), and a strong
penalty pulls a rarely-seen color's weight under the cost of the actions that sort it
(``l2 = 1e-2`` made the learner stop sorting the last balls of one color in 2 of 10 seeds
at 12 balls and three colors, ``1e-3`` in none).

Terminal states (``terminal`` mask, default ``model.terminal`` for a ``SoloModel``) end the
episode: their soft value is 0, their features are ignored and demonstrated steps in them
(possible only through observation noise) are dropped.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.optimize as opt
import scipy.sparse as sp

from solvers import mdp

__all__ = ["DualUnboundedWarning", "IRLProblem", "IRLResult", "demo_feature_expectations", "dual_unbounded_directions",
           "maxent_irl"]


class DualUnboundedWarning(RuntimeWarning):
    """The unregularised feature-matching dual has no finite maximiser for these demonstrations."""


@dataclasses.dataclass(frozen=True)
class IRLResult:
    """Result of :func:`maxent_irl`."""

    weights: np.ndarray
    """``(K,)`` learned feature weights ``theta``."""
    reward: np.ndarray
    """``(S, A)`` learned reward ``phi @ theta``."""
    policy: np.ndarray
    """``(S,)`` int64 optimal (greedy, lowest index among ties) policy for the learned reward."""
    soft_policy: np.ndarray
    """``(S, A)`` soft-optimal policy for the learned reward (the MaxEnt model of the expert)."""
    history: dict
    """Per L-BFGS iteration: ``objective`` (negative regularised dual), ``grad_norm``
    (Euclidean norm of its gradient), ``feature_gap`` (``||mu_demo - mu_theta||``, no
    regulariser), ``weights``; plus ``converged``, ``message``, ``n_evaluations``,
    ``newton_steps``, ``sweeps``, ``seconds`` (whole call), ``seconds_setup`` (building the
    problem: demo features, sparsity structures), ``seconds_optimiser`` (L-BFGS-B, all
    objective evaluations)."""
    demo_features: np.ndarray
    """``(K,)`` demonstrated discounted feature expectations ``mu_demo``."""
    expected_features: np.ndarray
    """``(K,)`` discounted feature expectations of ``soft_policy`` from the demos' start."""


def _as_episodes(demos) -> list[tuple[np.ndarray, np.ndarray]]:
    """Episodes as (states, actions) pairs from a Demonstrations object or a sequence of pairs."""
    if hasattr(demos, "episodes"):
        return list(demos.episodes())
    if isinstance(demos, Sequence) and len(demos) and not isinstance(demos[0], (int, np.integer)):
        out = []
        for i, ep in enumerate(demos):
            if len(ep) != 2:
                raise ValueError(f"demonstration episode {i} must be a (states, actions) pair")
            s, a = (np.asarray(x, dtype=np.int64) for x in ep)
            if s.shape != a.shape or s.ndim != 1 or s.size == 0:
                raise ValueError(f"episode {i}: states {s.shape} and actions {a.shape} must be equal-length 1-D, non-empty")
            out.append((s, a))
        return out
    raise ValueError("demos must be a solvers.demos.Demonstrations or a non-empty sequence of (states, actions) pairs")


def demo_feature_expectations(phi: np.ndarray, episodes, discount: float) -> tuple[np.ndarray, np.ndarray]:
    """``(mu_demo (K,), rho0 (S,))``: mean discounted feature counts and start distribution."""
    S, A, K = phi.shape
    mu = np.zeros(K)
    rho0 = np.zeros(S)
    for s, a in episodes:
        if np.any((s < 0) | (s >= S)) or np.any((a < 0) | (a >= A)):
            raise ValueError(f"demonstration holds states outside 0..{S - 1} or actions outside 0..{A - 1}")
        w = discount ** np.arange(s.size)
        mu += w @ phi[s, a]
        rho0[s[0]] += 1.0
    n = len(episodes)
    return mu / n, rho0 / n


class IRLProblem:
    """The MCE IRL objective on fixed dynamics, features and demonstrations.

    Every evaluation solves the soft Bellman equation for ``theta`` (warm-started from the
    previous evaluation) and the soft policy's *successor features*
    ``psi = (I - discount P_pi)^{-1} phi_pi`` ``(S, K)`` (``psi[s] = dV_theta[s] / dtheta``,
    the discounted feature expectations from ``s``), from which both objectives and their
    exact gradients follow (see :func:`maxent_irl`).

    Args:
        P: CSR ``(A*S, S)`` dynamics (action-major).
        phi: ``(S, A, K)`` features.
        episodes: list of ``(states, actions)`` integer arrays.
        discount: in (0, 1).
        terminal: optional ``(S,)`` bool mask of episode-ending states (value 0, features ignored,
            demonstrated steps in them dropped).
        temperature: soft-max temperature of the expert model.
        l2: ridge penalty ``l2 / 2 * ||theta||^2``.
        objective: ``"likelihood"`` or ``"dual"`` (see :func:`maxent_irl`).
        linear: ``"direct"`` (sparse LU: Newton soft policy iteration), ``"iterative"`` (soft
            value iteration and fixed-point evaluation with the span rule), or ``"auto"``
            (direct when the folded policy matrix has at most 12 non-zeros per row, i.e. the
            factorisation stays sparse, as for the sorting models).
        epsilon: sup-norm accuracy of the soft values and successor features per evaluation
            (default ``1e-10`` direct, ``1e-8`` iterative).
    """

    def __init__(self, P, phi, episodes, *, discount: float, terminal=None, temperature: float = 1.0,
                 l2: float = 0.0, objective: str = "likelihood", linear: str = "auto",
                 epsilon: float | None = None):
        S, A = mdp.check_mdp(P)
        phi = np.asarray(phi, dtype=float)
        if phi.ndim != 3 or phi.shape[:2] != (S, A):
            raise ValueError(f"phi has shape {phi.shape} but P of shape {P.shape} implies ({S}, {A}, K)")
        if not 0.0 < discount < 1.0:
            raise ValueError(f"discount={discount!r} is invalid: expected a number in (0, 1)")
        if not l2 >= 0:
            raise ValueError(f"l2={l2!r} is invalid: expected a non-negative number")
        if not temperature > 0:
            raise ValueError(f"temperature={temperature!r} is invalid: expected a positive number")
        if objective not in ("likelihood", "dual"):
            raise ValueError(f"objective={objective!r} is invalid: expected 'likelihood' or 'dual'")
        if linear not in ("auto", "direct", "iterative"):
            raise ValueError(f"linear={linear!r} is invalid: expected 'auto', 'direct' or 'iterative'")
        self.S, self.A, self.K = S, A, phi.shape[2]
        self.P = P.tocsr()
        self.terminal = None if terminal is None else np.asarray(terminal, dtype=bool)
        if self.terminal is not None:
            if self.terminal.shape != (S,):
                raise ValueError(f"terminal has shape {self.terminal.shape}, expected ({S},)")
            if not self.terminal.any():
                self.terminal = None
            else:
                phi = phi.copy()
                phi[self.terminal] = 0.0
        self.phi = phi
        #: features as (A, S, K) for the (A, S) internal layout
        self.phi_t = np.ascontiguousarray(phi.transpose(1, 0, 2))
        self.discount = float(discount)
        self.temperature = float(temperature)
        self.l2 = float(l2)
        self.objective_kind = objective
        self.epsilon = float(epsilon) if epsilon is not None else None
        self.episodes = episodes
        self.n_episodes = len(episodes)
        self.mu_demo, self.rho0 = demo_feature_expectations(phi, episodes, self.discount)
        st = np.concatenate([e[0] for e in episodes])
        ac = np.concatenate([e[1] for e in episodes])
        if self.terminal is not None:
            keep = ~self.terminal[st]
            st, ac = st[keep], ac[keep]
        self.demo_states, self.demo_actions = st, ac
        #: rows of P for the demonstrated (s, a) pairs, and their features
        self.P_demo = self.P[ac * S + st]
        self.phi_demo = phi[st, ac]
        self.folder = mdp._PolicyFolder(self.P, S, A)
        if linear == "auto":
            linear = "direct" if self.folder.n <= 12 * S else "iterative"
        self.linear = linear
        if self.epsilon is None:  # sup-norm accuracy of V and psi per evaluation
            self.epsilon = 1e-10 if linear == "direct" else 1e-8
        self._V = np.zeros(S)
        self._psi = None
        self.n_evaluations = 0
        self.newton_steps = 0
        self.sweeps = 0

    def soft_solve(self, theta, *, max_iter: int = 200):
        """Soft-optimal ``(V (S,), pi_t (A, S), lu or None)`` for ``theta``, warm-started."""
        Rt = self.phi_t @ np.asarray(theta, dtype=float)
        g, tau, term = self.discount, self.temperature, self.terminal
        V = self._V
        if self.linear == "iterative":
            V, n, _ = mdp.soft_sweeps(self.P, Rt, V, discount=g, temperature=tau, epsilon=self.epsilon,
                                      max_iter=100_000, terminal=term)
            self.sweeps += n
            _, pi_t = mdp._soft_backup(self.P, Rt, V, g, tau, term)
            self._V = V
            return V, pi_t, None
        thresh = self.epsilon * (1.0 - g)
        lu = pi_lu = None
        for _ in range(max_iter):
            V_new, pi_t = mdp._soft_backup(self.P, Rt, V, g, tau, term)
            # stop at the tolerance, or at rounding level (Newton cannot go below it)
            if lu is not None and np.max(np.abs(V_new - V)) < max(thresh, 1e-14 * (1.0 + np.max(np.abs(V)))):
                # return the policy the factorisation is of (V is its exact value), not the newer backup's:
                # successor features and visitations solved with lu must belong to the same policy
                pi_t = pi_lu
                break
            V, lu = self.folder.evaluate_soft(pi_t, Rt, g, tau, term, return_lu=True)
            pi_lu = pi_t
            self.newton_steps += 1
        else:  # pragma: no cover - Newton on a contraction converges in a few steps
            raise RuntimeError("soft policy iteration did not converge in "
                               f"{max_iter} steps; the weights may be too large for float64 soft-max")
        self._V = V
        return V, pi_t, lu

    def successor_features(self, pi_t, lu) -> np.ndarray:
        """``psi (S, K)``: discounted feature expectations of the soft policy from each state."""
        pt = pi_t
        if self.terminal is not None:
            pt = pi_t.copy()
            pt[:, self.terminal] = 0.0
        phi_pi = np.einsum("as,ask->sk", pt, self.phi_t)
        if lu is not None:
            psi = lu.solve(phi_pi)
        else:
            psi, n = mdp.evaluate_iterative(self.folder.fold(pt), phi_pi, discount=self.discount,
                                            epsilon=self.epsilon, X0=self._psi)
            self.sweeps += n
        self._psi = psi
        return psi

    def expected_features(self, pi_t, lu) -> np.ndarray:
        """``mu_theta = rho0 @ psi`` (K,) through the discounted visitation ``d`` (one solve,
        not ``K``): ``(I - discount P_pi^T) d = rho0``, ``mu = sum_{s,a} d[s] pi[s, a] phi[s, a]``."""
        pt = pi_t
        if self.terminal is not None:
            pt = pi_t.copy()
            pt[:, self.terminal] = 0.0
        if lu is not None:
            d = lu.solve(self.rho0, trans="T")
        else:
            PT = self.folder.fold(pt).T.tocsr()
            d, n = mdp.visitation_iterative(PT, self.rho0, discount=self.discount, epsilon=self.epsilon)
            self.sweeps += n
        return np.einsum("s,as,ask->k", d, pt, self.phi_t)

    def objective(self, theta) -> tuple[float, np.ndarray, np.ndarray]:
        """``(f, grad f, mu_theta)``: the minimised objective, its gradient and the soft
        policy's discounted feature expectations from the demos' start distribution."""
        theta = np.asarray(theta, dtype=float)
        self.n_evaluations += 1
        V, pi_t, lu = self.soft_solve(theta)
        if self.objective_kind == "dual":
            mu = self.expected_features(pi_t, lu)
            val = theta @ self.mu_demo - self.rho0 @ V
            grad = self.mu_demo - mu
        else:
            psi = self.successor_features(pi_t, lu)
            mu = self.rho0 @ psi
            g, tau = self.discount, self.temperature
            q = self.phi_demo @ theta + g * (self.P_demo @ V)
            val = np.sum(q - V[self.demo_states]) / (tau * self.n_episodes)
            dq = self.phi_demo + g * (self.P_demo @ psi)
            grad = (dq - psi[self.demo_states]).sum(axis=0) / (tau * self.n_episodes)
        val = val - 0.5 * self.l2 * theta @ theta
        grad = grad - self.l2 * theta
        return -float(val), -grad, mu


def dual_unbounded_directions(prob: IRLProblem, theta=None, *, tol: float = 1e-6) -> list[dict]:
    """Directions along which the unregularised dual ``g(theta) = theta @ mu_demo - rho0 @ V_theta``
    has no finite maximiser.

    Along ``theta = t d`` the soft values grow like ``t V*_d`` (``V*_d = max_pi d @ mu_pi``, the best
    expected discounted value of the reward ``phi @ d`` from the demos' start), so ``g(t d)`` keeps
    rising for ever whenever ``d @ mu_demo >= V*_d``: the demonstration is as good in direction
    ``d`` as any policy can be in expectation (or, by the luck of one stochastic run, better).  A
    correct expert never mis-sorts, so its wrong-sort counts are the least any policy achieves
    (zero): their weights run to ``-inf``.  The directions tried are each feature's ``+e_k`` and
    ``-e_k`` and, if given, ``theta``'s own.  Returns one record per unbounded direction:
    ``{"direction", "name", "demo", "best"}`` (``d @ mu_demo`` and ``V*_d``)."""
    K = prob.K
    dirs = [(f"+feature {k}", np.eye(K)[k]) for k in range(K)] + [(f"-feature {k}", -np.eye(K)[k]) for k in range(K)]
    if theta is not None and np.linalg.norm(theta) > 0:
        dirs.append(("the weights' direction", np.asarray(theta, float) / np.linalg.norm(theta)))
    out = []
    for name, d in dirs:
        best = float(prob.rho0 @ mdp.value_iteration(prob.P, prob.phi @ d, discount=prob.discount, epsilon=1e-10).V)
        demo = float(d @ prob.mu_demo)
        if demo >= best - tol * (1.0 + abs(best)):
            out.append({"direction": d.tolist(), "name": name, "demo": demo, "best": best})
    return out


def _unbounded_message(found: list[dict], feature_names) -> str:
    def label(rec):
        name = rec["name"]
        if name.startswith(("+feature", "-feature")):
            k = int(name.split()[-1])
            fname = feature_names[k] if feature_names is not None else f"feature {k}"
            return f"{'more' if name[0] == '+' else 'less'} {fname}"
        return name
    parts = [f"{label(r)} (demonstrated {r['demo']:.4g}, the best any policy expects {r['best']:.4g})" for r in found]
    return ("the unregularised feature-matching dual has no finite maximiser: the demonstration's discounted "
            "feature counts lie on or beyond the edge of what any policy achieves in expectation, along "
            + "; ".join(parts) + ". The weights run to infinity in those directions (a feature never "
            "demonstrated is at its least; one lucky stochastic run can beat every policy's expectation). "
            "Use l2 > 0 (the default 1e-3), bounds, or objective='likelihood'.")


def _unpack_model(model_or_arrays):
    """(P, phi, start, terminal, discount) from a SoloModel-like object or a mapping."""
    if isinstance(model_or_arrays, Mapping):
        d = model_or_arrays
        P = d["P"]
        if isinstance(P, (list, tuple)):
            P = sp.vstack(P, format="csr")
        return P, d["phi"], d.get("start"), d.get("terminal"), d.get("discount")
    m = model_or_arrays
    for attr in ("P", "phi"):
        if not hasattr(m, attr):
            raise ValueError(f"maxent_irl needs a model with .P and .phi (e.g. sortenv.tabular.SoloModel) "
                             f"or a mapping of arrays; {type(m).__name__} has no .{attr}")
    discount = getattr(getattr(m, "config", None), "discount", None)
    return m.P, m.phi, getattr(m, "start", None), getattr(m, "terminal", None), discount


def maxent_irl(model_or_arrays, demos, *, discount: float | None = None, l2: float = 1e-3,
               objective: str = "likelihood", temperature: float = 1.0, init=None, bounds=None,
               max_iter: int = 500, gtol: float = 1e-6, terminal=None, use_terminal: bool = True,
               linear: str = "auto") -> IRLResult:
    """Learn reward weights from demonstrations by maximum causal entropy IRL.

    Args:
        model_or_arrays: a :class:`sortenv.tabular.SoloModel` (uses ``.P``, ``.phi``,
            ``.terminal``, ``.config.discount``) or a mapping with ``P`` (CSR ``(A*S, S)`` or a
            list of ``A`` blocks ``(S, S)``), ``phi`` ``(S, A, K)`` and optionally
            ``terminal``, ``discount``.
        demos: a :class:`solvers.demos.Demonstrations` or a sequence of ``(states, actions)``
            pairs (one per episode).  One episode or many.
        discount: the learner's discount (default: the model's).
        l2: ridge penalty on the weights (see the module docstring for why it is on by default).
        objective: ``"likelihood"`` (default) or ``"dual"`` (see the module docstring).
        temperature: soft-max temperature of the MaxEnt expert model.
        init: initial weights (default zeros).
        bounds: optional per-weight ``(low, high)`` pairs for L-BFGS-B.
        max_iter, gtol: L-BFGS-B iteration limit and projected-gradient tolerance.
        terminal: episode-ending mask overriding the model's; ``use_terminal=False`` ignores both.
        linear: inner solver, see :class:`IRLProblem`.

    Returns:
        :class:`IRLResult` with the weights, reward, greedy and soft policies, and the
        per-iteration convergence history.
    """
    t0 = time.perf_counter()
    P, phi, _start, term_m, disc_m = _unpack_model(model_or_arrays)
    discount = disc_m if discount is None else discount
    if discount is None:
        raise ValueError("maxent_irl needs a discount: pass discount= or a model with config.discount")
    term = (terminal if terminal is not None else term_m) if use_terminal else None
    episodes = _as_episodes(demos)
    if not episodes:
        raise ValueError("maxent_irl needs at least one demonstrated episode")
    prob = IRLProblem(P, phi, episodes, discount=discount, terminal=term, temperature=temperature, l2=l2,
                      objective=objective, linear=linear)
    t_setup = time.perf_counter() - t0
    theta0 = np.zeros(prob.K) if init is None else np.asarray(init, dtype=float)
    if theta0.shape != (prob.K,):
        raise ValueError(f"init has shape {theta0.shape}, expected ({prob.K},)")
    t1 = time.perf_counter()
    theta, res, hist, last = _optimise(prob, theta0, bounds=bounds, max_iter=max_iter, gtol=gtol, t0=t0)
    t_opt = time.perf_counter() - t1
    hist.update(converged=bool(res.success), message=str(res.message), iterations=int(res.nit),
                seconds_setup=t_setup, seconds_optimiser=t_opt, objective_kind=objective, unbounded=[])
    if objective == "dual" and l2 == 0 and bounds is None and not res.success:
        hist["unbounded"] = dual_unbounded_directions(prob, theta)
        if hist["unbounded"]:
            hist["message"] = _unbounded_message(hist["unbounded"], getattr(getattr(model_or_arrays, "task", None),
                                                                            "features", None))
            warnings.warn(hist["message"], DualUnboundedWarning, stacklevel=2)
    return _result(prob, phi, theta, last, hist, discount, t0)


#: unregularised weights past this norm have run away (the soft-max saturates far sooner)
_RUNAWAY = 1e6


def _optimise(prob: IRLProblem, theta0: np.ndarray, *, bounds, max_iter: int, gtol: float, t0: float):
    """L-BFGS-B on the problem's objective from ``theta0``, recording every iteration:
    ``(theta, scipy result, history, the last evaluation)``."""
    hist = {"objective": [], "grad_norm": [], "feature_gap": [], "weights": [], "seconds_at": []}
    last = {}

    def fun(theta):
        f, g, mu = prob.objective(theta)
        last.update(theta=np.array(theta), f=f, g=g, mu=mu)
        return f, g

    def record(theta):
        if not np.array_equal(last.get("theta"), theta):
            fun(theta)
        hist["objective"].append(float(last["f"]))
        hist["grad_norm"].append(float(np.linalg.norm(last["g"])))
        hist["feature_gap"].append(float(np.linalg.norm(prob.mu_demo - last["mu"])))
        hist["weights"].append([float(x) for x in theta])
        hist["seconds_at"].append(time.perf_counter() - t0)
        if prob.l2 == 0 and np.linalg.norm(theta) > _RUNAWAY:
            raise StopIteration  # scipy ends the search here (success False): see dual_unbounded_directions

    record(theta0)
    res = opt.minimize(fun, theta0, jac=True, method="L-BFGS-B", bounds=bounds, callback=record,
                       options={"maxiter": max_iter, "gtol": gtol, "ftol": 1e-13, "maxcor": 20})
    theta = np.asarray(res.x, dtype=float)
    if not np.array_equal(last.get("theta"), theta):
        fun(theta)
    return theta, res, hist, last


def _result(prob: IRLProblem, phi, theta: np.ndarray, last: dict, hist: dict, discount: float, t0: float) -> IRLResult:
    """The :class:`IRLResult` of the learned ``theta``: reward, greedy and soft policies, statistics."""
    g, mu = last["g"], last["mu"]
    _, pi_t, _ = prob.soft_solve(theta)
    reward = np.asarray(phi, dtype=float) @ theta
    if prob.linear == "direct":
        hard = mdp.policy_iteration(prob.P, reward, discount=discount)
    else:
        hard = mdp.value_iteration(prob.P, reward, discount=discount, epsilon=1e-8)
    soft_policy = np.ascontiguousarray(pi_t.T)
    if prob.terminal is not None:
        soft_policy[prob.terminal] = 1.0 / prob.A
    hist.update(n_evaluations=prob.n_evaluations, newton_steps=prob.newton_steps, sweeps=prob.sweeps,
                seconds=time.perf_counter() - t0, linear=prob.linear, final_grad_norm=float(np.linalg.norm(g)),
                final_feature_gap=float(np.linalg.norm(prob.mu_demo - mu)))
    return IRLResult(weights=theta, reward=reward, policy=hard.policy, soft_policy=soft_policy, history=hist,
                     demo_features=prob.mu_demo.copy(), expected_features=np.asarray(mu))
