"""``BallSortTeam-v0``: the learner's role in the two-robot discrete env, the true expert inside.

:class:`LearnerRoleEnv` is :class:`sortenv.single_agent.SingleAgentView` over the two-robot
discrete env (:func:`sortenv.discrete_team_v0.parallel_env`) with the learner's role trained and
the true expert (:class:`solvers.agents.ExpertAgent`: the optimal solo policy under the true
weights) acting inside.  It is a single-agent view of the team task, not the team env itself,
and it lives in the solver layer because the expert inside is a solver.

Observation: the learner's per-agent ``MultiDiscrete`` observation ``[own location, own arm, own
held, other location, other arm, other held, left_<color>..., lock, own transit, other transit]``;
action ``Discrete(A)``; reward: the team reward; ``info``: the learner's info of the two-robot
env (``action_mask``, ``collision``, ``sorted_correctly``, ``elapsed_time``, ``balls`` ...).

Registered as ``BallSortTeam-v0`` by the string entry point ``"solvers.envs:LearnerRoleEnv"``
(``sortenv.registration`` registers the id with that entry point, as a string: nothing is imported).
"""

from __future__ import annotations

import numpy as np

from solvers.agents import ExpertAgent
from sortenv.single_agent import SingleAgentView

__all__ = ["ENTRY_POINT", "LearnerRoleEnv", "true_expert"]

#: the Gymnasium entry point of ``BallSortTeam-v0``
ENTRY_POINT = "solvers.envs:LearnerRoleEnv"


def true_expert(expert, config) -> ExpertAgent:
    """``expert`` if it is the true expert of ``config`` (:class:`solvers.agents.ExpertAgent` with the
    configuration's true weights), built if ``None``; anything else raises ``ValueError``."""
    if expert is None:
        return ExpertAgent(config)
    if not (type(expert) is ExpertAgent and expert.model.config == config
            and np.array_equal(expert.weights, expert.model.task.weights)):
        raise ValueError("expert must be the true expert of this configuration, "
                         "solvers.agents.ExpertAgent(config) with the configuration's true weights; "
                         f"got {type(expert).__name__}. Leave expert=None to build it")
    return expert


class LearnerRoleEnv(SingleAgentView):
    """``BallSortTeam-v0``: the learner's role in the two-robot discrete env, the true expert inside.

    Args:
        config: the task (:class:`sortenv.task.TaskConfig`); default configuration if ``None``.
        render_mode: ``"ansi"``, ``"rgb_array"`` or ``None``, as in the two-robot env.
        model: an already built :class:`sortenv.team.TeamModel` of ``config`` (saves building it
            again for every copy of the env in a vectorised env).
        expert: an already built true expert, :class:`solvers.agents.ExpertAgent` of the same
            configuration with its true weights (saves solving its MDP again for every copy);
            anything else raises ``ValueError``.  Default: built here.
    """

    metadata = {"render_modes": ["ansi", "rgb_array"], "render_fps": 4}

    def __init__(self, config=None, *, render_mode: str | None = None, model=None, expert=None):
        from sortenv.discrete_team_v0 import parallel_env

        penv = parallel_env(config, render_mode=render_mode, model=model)
        super().__init__(penv, agent="learner", others={"expert": true_expert(expert, penv.config)})
        self.config = penv.config

    @property
    def expert(self):
        """The expert acting inside the env (the true :class:`solvers.agents.ExpertAgent`)."""
        return self.others["expert"]
