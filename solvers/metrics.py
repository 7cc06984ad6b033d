"""How well a learned policy matches the expert: inverse learning error and policy divergence.

Both are measured in the expert's true MDP (the model's dynamics under the true weights):

* **Inverse learning error** (Choi & Kim 2011; the paper's Sec. IV-B):
  ``ILE = || V*_E - V^{pi_L}_E ||_2``, the optimal values of the expert's MDP minus the values
  of the learned policy evaluated under the *true* reward, as an L2 norm over all states of
  the model (the paper's definition), also normalised by ``|| V*_E ||_2``; the same over the
  reachable states (below) and at the start state are reported alongside.
* **Policy divergence**: the share of *reachable* states in which the learned action is not
  optimal for the expert.  Reachable states are the non-terminal states reachable from
  ``model.start`` under the expert's optimal policy, slips included (the dynamics ``P`` hold
  the slips, so every state the expert can find itself in while sorting counts).  An action
  counts as optimal when its true ``Q*`` is within ``tol`` of the best, so a tie between
  equally good actions is not a divergence.

True values come from exact policy iteration (:func:`solvers.mdp.policy_iteration`), so
``tol`` can be tight.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.csgraph as csgraph

from solvers import mdp

__all__ = ["expert_solution", "inverse_learning_error", "policy_divergence", "reachable_states"]


def _true_reward(model, weights):
    return model.reward(weights) if weights is not None else model.reward()


def expert_solution(model, *, weights=None) -> mdp.VIResult:
    """Exact optimal solution of the model under ``weights`` (default: the configured true weights)."""
    return mdp.policy_iteration(model.P, _true_reward(model, weights), discount=model.config.discount)


def reachable_states(model, policy, *, start=None, include_terminal: bool = False) -> np.ndarray:
    """Sorted state indices reachable from ``start`` (default ``model.start``) under ``policy``.

    Reachability follows every non-zero transition of the policy's ``P_pi`` (slips included)."""
    P_pi = mdp.policy_transition(model.P, policy)
    s0 = model.start if start is None else int(start)
    order = csgraph.breadth_first_order(P_pi, s0, directed=True, return_predecessors=False)
    states = np.sort(order)
    if not include_terminal:
        states = states[~model.terminal[states]]
    return states


def _check_policy(model, policy) -> np.ndarray:
    pi = np.asarray(policy)
    S, A = model.n_states, model.n_actions
    if pi.shape not in ((S,), (S, A)):
        raise ValueError(f"learned policy has shape {pi.shape}: expected ({S},) actions or ({S}, {A}) probabilities")
    return pi


def inverse_learning_error(model, learned_policy, *, weights=None, expert=None) -> dict:
    """ILE of ``learned_policy`` ((S,) actions or (S, A) probabilities) in the expert's MDP.

    Returns a dict: ``ile`` (L2 over all states), ``ile_normalised`` (divided by
    ``||V*||_2``), ``ile_reachable`` and ``ile_reachable_normalised`` (over the reachable
    states, see the module docstring), ``start_gap`` (``V*[start] - V^{pi_L}[start]``),
    ``v_star_norm``, ``n_states``, ``n_reachable``.  ``expert`` may pass a precomputed
    :func:`expert_solution`."""
    pi = _check_policy(model, learned_policy)
    R = _true_reward(model, weights)
    sol = expert if expert is not None else expert_solution(model, weights=weights)
    V_L = mdp.policy_evaluation(model.P, R, pi, discount=model.config.discount)
    diff = sol.V - V_L
    reach = reachable_states(model, sol.policy)
    norm = float(np.linalg.norm(sol.V))
    norm_r = float(np.linalg.norm(sol.V[reach]))
    ile = float(np.linalg.norm(diff))
    ile_r = float(np.linalg.norm(diff[reach]))
    return {
        "ile": ile,
        "ile_normalised": ile / norm if norm > 0 else float("nan"),
        "ile_reachable": ile_r,
        "ile_reachable_normalised": ile_r / norm_r if norm_r > 0 else float("nan"),
        "start_gap": float(diff[model.start]),
        "v_star_norm": norm,
        "n_states": int(model.n_states),
        "n_reachable": int(reach.size),
    }


def policy_divergence(model, learned_policy, *, weights=None, tol: float = 1e-6, expert=None,
                      return_states: bool = False):
    """Share of reachable non-terminal states where ``learned_policy`` ((S,) actions) picks an
    action whose true ``Q*`` is more than ``tol`` below the best (see the module docstring).

    With ``return_states=True`` returns ``(share, divergent state indices)``."""
    pi = _check_policy(model, learned_policy)
    if pi.ndim != 1:
        raise ValueError("policy divergence compares deterministic policies: pass (S,) actions")
    sol = expert if expert is not None else expert_solution(model, weights=weights)
    reach = reachable_states(model, sol.policy)
    Q = sol.Q[reach]
    bad = Q[np.arange(reach.size), pi[reach]] < Q.max(axis=1) - tol
    share = float(bad.mean()) if reach.size else 0.0
    return (share, reach[bad]) if return_states else share
