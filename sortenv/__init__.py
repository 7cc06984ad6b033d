"""BallSort environments: the sorting task, its discrete envs and its MuJoCo world.

``import sortenv`` registers the Gymnasium ids (``BallSort-v0`` ...).  The task is defined
once in :mod:`sortenv.task`; :mod:`sortenv.tabular` and :mod:`sortenv.team` build the
single-robot and two-robot tabular models from it.
"""

from sortenv.registration import register_envs
from sortenv.task import ActionDurations, Task, TaskConfig

__all__ = ["ActionDurations", "Task", "TaskConfig", "register_envs"]
__version__ = "0.1.0"

register_envs()
