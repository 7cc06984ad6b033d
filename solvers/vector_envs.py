"""``BallSortTeam-v0`` batched: the learner's role with the true expert inside, as a ``VectorEnv``.

:class:`LearnerRoleVectorEnv` is :class:`sortenv.vector.TeamVectorEnv` with the expert's action
read from a table of the true expert's policy (:class:`solvers.agents.ExpertAgent`, a memoryless
deterministic agent: its ``act_many`` of the expert's view of every joint state, asked once), and the
learner's view as the observation.  Sub-env ``i`` is :class:`solvers.envs.LearnerRoleEnv` under
the same seed (``reset(seed=n)``: sub-env ``i`` gets ``n + i``): the same observations, team
rewards, terminations, truncations and info (the learner's info of the two-robot env plus
``joint_action``), step by step.  ``gymnasium.make_vec("BallSortTeam-v0", num_envs=n,
vectorization_mode="vector_entry_point")`` builds it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode

from solvers.agents import ExpertAgent
from solvers.envs import true_expert
from sortenv.task import TaskConfig
from sortenv.team import TeamModel
from sortenv.vector import TeamVectorEnv

__all__ = ["LearnerRoleVectorEnv", "VECTOR_ENTRY_POINT"]

#: the Gymnasium vector entry point of ``BallSortTeam-v0``
VECTOR_ENTRY_POINT = "solvers.vector_envs:LearnerRoleVectorEnv"


class LearnerRoleVectorEnv(TeamVectorEnv):
    """The learner's role batched (see the module docstring).

    Args:
        num_envs: how many sub-envs.
        config, model: as :class:`solvers.envs.LearnerRoleEnv`.
        expert: the true expert of the configuration (built if ``None``), as in ``LearnerRoleEnv``.
        autoreset_mode, block: as :class:`sortenv.vector.BallSortVectorEnv`.
    """

    def __init__(self, num_envs: int = 1, config: TaskConfig | None = None, *, model: TeamModel | None = None,
                 expert: ExpertAgent | None = None, autoreset_mode=AutoresetMode.NEXT_STEP, block: int = 256):
        m = self._team_tables(config, model)
        self.expert = expert = true_expert(expert, m.config)
        #: expert_action[s]: the expert's action in joint state s (its act() of its own view)
        self.expert_action = expert.act_many(self._views[0]).astype(np.int64)
        self.single_action_space = spaces.Discrete(m.n_actions)
        self.single_observation_space = spaces.MultiDiscrete(m.codec.radices)
        self._learner_mask = m.action_masks[1].astype(np.int8)
        self._setup_team(num_envs, autoreset_mode, block)
        self._last_actions = np.zeros((2, self.num_envs), dtype=np.int64)  # [expert's, learner's] of the last step

    def _advance(self, a: np.ndarray, go):
        aE = self.expert_action.take(self._s)
        if go is None:
            self._last_actions[0], self._last_actions[1] = aE, a
        else:
            self._last_actions[0, go], self._last_actions[1, go] = aE[go], a[go]
        return self._joint_step(aE, a, go)

    def _observe(self) -> np.ndarray:
        return self._views[1].take(self._s, axis=0)

    def _action_mask(self) -> np.ndarray:
        return self._learner_mask.take(self._s, axis=0)

    def _info(self, extra, stepped=None) -> dict[str, Any]:
        info = super()._info(extra, stepped)
        if stepped is not None:
            last = self._last_actions.copy()
            info["joint_action"] = self._with_masks({"learner": last[1], "expert": last[0]}, stepped)
            info["_joint_action"] = stepped.copy()
        return info
