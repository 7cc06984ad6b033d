"""Gymnasium ids of the suite, registered by string entry points (nothing heavy is imported).

``import sortenv`` calls :func:`register_envs`; ``gymnasium.make("sortenv:BallSort-v0")``
works with no import at all, since Gymnasium imports the module named before the colon
(as ``ale_py`` and ``gymnasium_robotics`` do it since Gymnasium 1.0 removed plugins).

No id carries a ``max_episode_steps``: every env truncates itself after its configuration's
``TaskConfig.max_steps`` steps, so one limit holds through ``gymnasium.make`` and without it
(a registration's fixed limit would wrap the env in a ``TimeLimit`` that ignores the config).
"""

from __future__ import annotations

__all__ = ["ENV_IDS", "VECTOR_ENTRY_POINTS", "register_envs"]

#: id -> entry point (``module:attribute``); importing this module imports none of them
ENV_IDS = {
    "BallSort-v0": "sortenv.discrete_solo:BallSortEnv",
    "BallSortMujoco-v0": "sortenv.mujoco_solo:BallSortMujocoEnv",
    # the learner's role with the true expert inside: a reference agent acts in it, so it lives in the solver layer
    "BallSortTeam-v0": "solvers.envs:LearnerRoleEnv",
}

#: id -> batched entry point (a ``gymnasium.vector.VectorEnv``): ``gymnasium.make_vec(id, num_envs=n,
#: vectorization_mode="vector_entry_point")`` builds it (``make_vec`` picks it by default too)
VECTOR_ENTRY_POINTS = {
    "BallSort-v0": "sortenv.vector:BallSortVectorEnv",
    "BallSortTeam-v0": "solvers.vector_envs:LearnerRoleVectorEnv",
}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` that is not registered yet (idempotent)."""
    from gymnasium.envs.registration import register, registry

    for env_id, entry_point in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, vector_entry_point=VECTOR_ENTRY_POINTS.get(env_id))
