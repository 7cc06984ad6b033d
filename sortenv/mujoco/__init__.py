"""The MuJoCo world of the sorting task (``BallSortMujoco-v0``, ``sortenv.mujoco_team_v0``).

* :mod:`~sortenv.mujoco.world` -- MjSpec composition from a :class:`~sortenv.task.TaskConfig`
  (``assets/robot.xml`` attached as ``expert/`` and ``learner/``, balls and bins) and the layout;
* :mod:`~sortenv.mujoco.physics` -- named questions read from contacts (``gripper_holds``,
  ``ball_in_bin``, ``ball_on_floor``, ``robots_in_contact``, ball places);
* :mod:`~sortenv.mujoco.skills` -- the closed-loop skill controllers and the arm kinematics;
* :mod:`~sortenv.mujoco.observer` -- physics -> discrete task state, with a noise model;
* :mod:`~sortenv.mujoco.base` -- loading, frame skip, events, observation, reward, rendering,
  shared by the two envs;
* :mod:`~sortenv.mujoco.calibration` -- measured skill durations; :mod:`~sortenv.mujoco.demos` --
  demonstrations recorded in physics in the discrete format; :mod:`~sortenv.mujoco.scripted` --
  scripted sorters.

Importing this package does not import MuJoCo; the submodules do.
"""
