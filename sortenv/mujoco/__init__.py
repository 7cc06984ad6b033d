"""The MuJoCo world of the sorting task (``BallSortMujoco-v0``, ``sortenv.mujoco_team_v0``).

* :mod:`~sortenv.mujoco.world` -- MjSpec composition from a :class:`~sortenv.task.TaskConfig`
  (``assets/robot.xml`` attached as ``expert/`` and ``learner/``, balls and bins) and the layout;
* :mod:`~sortenv.mujoco.physics` -- named questions about the simulation (``gripper_holds``,
  ``ball_in_bin``, ``robots_in_contact``, ball places by one ``place_rule``, poses, actuator set
  points); nothing else reads MuJoCo's raw arrays;
* :mod:`~sortenv.mujoco.skills` -- the closed-loop skill controllers and the arm kinematics;
* :mod:`~sortenv.mujoco.events` -- reward events, falls, the collision state machine (``LOCK_TIME``);
* :mod:`~sortenv.mujoco.observer` -- physics -> discrete task state, with a noise model;
* :mod:`~sortenv.mujoco.observation` -- the observation vectors by name, the task vector's fields;
* :mod:`~sortenv.mujoco.base` -- loading, frame skip, the step loop, reward, info, rendering: the
  thin orchestrator the two envs share;
* :mod:`~sortenv.mujoco.calibration` -- the physics calibration and measured skill durations;
  :mod:`~sortenv.mujoco.abstraction` -- the joint step and team-vector projection;
  :mod:`~sortenv.mujoco.scripted` -- scripted sorters.

Importing this package does not import MuJoCo; the submodules do.
"""
