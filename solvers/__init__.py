"""Reference solvers: a tabular MDP toolkit, the expert agent, demonstrations, MaxEnt IRL, metrics.

* :mod:`solvers.mdp` -- value/policy iteration, policy evaluation, soft value iteration,
  visitation, over sparse action-major transitions ``P`` ``(A*S, S)`` and rewards ``R`` ``(S, A)``.
* :mod:`solvers.agents` -- :class:`ExpertAgent`, the optimal single-robot policy as an agent.
* :mod:`solvers.demos` -- recording, noise, saving and loading demonstrations.
* :mod:`solvers.irl` -- maximum causal entropy IRL (:func:`maxent_irl`).
* :mod:`solvers.metrics` -- inverse learning error and policy divergence.
"""

from solvers.agents import ExpertAgent
from solvers.demos import Demonstrations, NoiseModel, record_demonstration
from solvers.irl import IRLResult, maxent_irl
from solvers.mdp import (
    SoftVIResult,
    VIResult,
    finite_horizon_value_iteration,
    greedy_policy,
    policy_evaluation,
    policy_iteration,
    policy_reward,
    policy_transition,
    q_values,
    soft_value_iteration,
    state_visitation,
    value_iteration,
)
from solvers.metrics import inverse_learning_error, policy_divergence, reachable_states

__all__ = [
    "Demonstrations",
    "ExpertAgent",
    "IRLResult",
    "NoiseModel",
    "SoftVIResult",
    "VIResult",
    "finite_horizon_value_iteration",
    "greedy_policy",
    "inverse_learning_error",
    "maxent_irl",
    "policy_divergence",
    "policy_evaluation",
    "policy_iteration",
    "policy_reward",
    "policy_transition",
    "q_values",
    "reachable_states",
    "record_demonstration",
    "soft_value_iteration",
    "state_visitation",
    "value_iteration",
]
