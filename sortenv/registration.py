"""Gymnasium ids of the suite, registered by string entry points (nothing heavy is imported).

Called by ``import sortenv`` and, through the ``gymnasium.envs`` entry point, when
Gymnasium is imported, so ``gymnasium.make("BallSort-v0")`` works in a fresh interpreter.
"""

from __future__ import annotations

from sortenv.task import TaskConfig

#: id -> entry point; every id truncates at the default configuration's step limit
ENV_IDS = {
    "BallSort-v0": "sortenv.discrete_solo:BallSortEnv",
    "BallSortMujoco-v0": "sortenv.mujoco_solo:BallSortMujocoEnv",
    "BallSortTeam-v0": "sortenv.single_agent:BallSortTeamEnv",
}


def register_envs() -> None:
    from gymnasium.envs.registration import register, registry

    max_steps = TaskConfig.__dataclass_fields__["max_steps"].default
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps)
