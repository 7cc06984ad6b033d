"""Reference solvers and the method: a tabular MDP toolkit, the expert agent, demonstrations,
MaxEnt IRL, metrics, the BA-Dec-MDP best response, the two worlds and the main job.

* :mod:`solvers.mdp` -- value/policy iteration, policy evaluation, soft value iteration,
  visitation, over sparse action-major transitions ``P`` ``(A*S, S)`` and rewards ``R`` ``(S, A)``.
* :mod:`solvers.agents` -- :class:`ExpertAgent`, the optimal single-robot policy as an agent.
* :mod:`solvers.demos` -- recording, noise, saving and loading demonstrations.
* :mod:`solvers.irl` -- maximum causal entropy IRL (:func:`maxent_irl`).
* :mod:`solvers.metrics` -- inverse learning error and policy divergence.
* :mod:`solvers.ba_dec_mdp` -- the learner's joint model, interaction learning, best response, oracle.
* :mod:`solvers.method` -- the method's phases as functions, :func:`solvers.method.plan` and its
  :class:`solvers.method.Plan`; :mod:`solvers.worlds` -- the discrete and the MuJoCo world behind
  one protocol; :mod:`solvers.evaluate` -- the run loops; :mod:`solvers.agents` -- the agent protocol.
* :mod:`solvers.envs` -- ``BallSortTeam-v0`` (:class:`solvers.envs.LearnerRoleEnv`).
* :mod:`solvers.experiments`, :mod:`solvers.physics_jobs`, :mod:`solvers.cli` -- the ``ballsort`` command.
"""

from solvers.agents import ExpertAgent
from solvers.demos import DemoNoise, Demonstrations, record_demonstration, record_physics_demonstration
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
    "DemoNoise",
    "Demonstrations",
    "ExpertAgent",
    "IRLResult",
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
    "record_physics_demonstration",
    "soft_value_iteration",
    "state_visitation",
    "value_iteration",
]
