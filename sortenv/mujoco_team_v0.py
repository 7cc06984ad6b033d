"""Two mobile manipulators, one table of balls, two bins: the MuJoCo team env (PettingZoo Parallel).

Agents ``"expert"`` and ``"learner"`` (robots attached from ``assets/robot.xml`` with those
prefixes); with ``config.n_robots`` of 3 (the most the MuJoCo scene has room for,
:data:`sortenv.mujoco.world.MAX_WORLD_ROBOTS`) ``"expert_0"``, ``"expert_1"``, ``"learner"``
(:func:`sortenv.crowd.robot_names`: the last robot is the learner), see "More robots" below.
``action_mode`` is chosen at construction:

* ``"low_level"``: ``Box(7)`` per agent, ``[wheel_left, wheel_right, shoulder_yaw,
  shoulder_pitch, elbow, wrist, gripper]`` (rad/s, rad, 0 open .. 1 closed); one env step is
  one control step of ``dt`` seconds.  Out-of-range values are clipped (``info["action_clipped"]``),
  non-finite ones raise ``ValueError``.  Observation: the ``Box`` vector below.
* ``"skills"``: ``Discrete(8)``, the task's high-level actions (:class:`sortenv.task.Task`),
  each a closed-loop controller over many physics steps (:mod:`sortenv.mujoco.skills`).  Both
  robots' skills run at once; ``step`` advances until at least one robot's skill ends.  A robot
  still busy has ``info[agent]["busy"]`` true and its ``action_mask`` allows only noop; its action
  for that step must still be a valid action of its space (it is checked, then ignored).
  Observation: ``Dict(observation=Box, task=MultiDiscrete, action_mask=Box(int8))`` where
  ``task`` is the discrete team env's observation
  ``[own location, own arm, own held, other location, other arm, other held, left_<color>..., lock, own transit, other transit]``
  read by the observer (:mod:`sortenv.mujoco.observer`), so the same agents act in both worlds.

``timing="async"`` (with ``config.drive_steps == 1``, the skills mode and the physics observer):
``task`` is instead the discrete async team env's observation (:mod:`sortenv.async_team_env`,
``discrete_team_v0.parallel_env(timing="async")``) on a grid of ``tick`` seconds: the fields
above, where a robot running a skill keeps its own location, arm and held as they were when the
skill started (its action takes effect when it ends, as in the semi-Markov model), then
``own run, own rem, other run, other rem`` (``run``: 0 free, ``1 + a`` running skill ``a``;
``rem``: grid ticks still to go on it, from the skill's elapsed time against its mean duration on
the grid, :meth:`sortenv.async_team.TimeGrid.remaining`), and ``info[agent]["remaining_time"]``
is ``rem * tick`` seconds.  The physics is the same in both timings (skills always end at their
own times); so the agents and planner of :mod:`solvers.async_plan` act in both worlds.

Actions: ``step`` takes a dict with exactly one action for every live agent, in both modes (as
PettingZoo's parallel API expects; a missing agent is a ``ValueError``, not a silent noop).
Every action is validated before anything changes: a non-dict is a ``TypeError``, an unknown
agent, a missing one, an out-of-range, non-integer or non-finite action a ``ValueError`` naming
the agent and what is allowed, and the world is left exactly as it was.  ``step`` before
``reset`` is a ``RuntimeError``.  ``state()`` is the joint discrete state (the expert's
noise-free task vector) in ``state_space``, a ``MultiDiscrete`` over the discrete team model's
fields.

More robots (``config.n_robots > 2``): every robot's skills run at once and every pair of robots can
collide at the table (each pair's contact is minor or major as for two; a major one stops that pair).
``task`` is the crowd model's joint state (:meth:`sortenv.task.Task.crowd_fields`) seen from the agent:
its own ``location, arm, held``, then each other robot's (``other_<k>_location``..., robot order
skipping itself), the balls left, the lock fields (a bit set of robots renumbered from its view), its
own ``transit`` then the others'; ``state()`` is the joint state itself, in the crowd model's order.
Sensor noise misreads the other robots' location, arm and held.  The Box vector ends with each other
robot's pose (``other_<k>_x``...).  Two-robot only (a ``ValueError`` otherwise): ``timing="async"``,
``observer="camera"``, ``info["other_last_action"]``.

The observation vector is, per agent: own base pose and velocity, arm joint positions and
velocities, finger positions, each ball's position and color (one-hot), and the other robot's
pose (:func:`sortenv.mujoco.observation.observation_names` names every entry; the ``task`` fields are
``env.sim.task_fields``).

Reward of each agent: ``phi @ weights`` with the task's features read from physics events
(a ball coming to rest in a bin fires ``<Color>In<Bin>`` for the robot that last held it;
``ActionPenalty`` per non-noop skill started).  ``info[agent]`` also has ``reward_terms``,
``elapsed_time`` (simulated seconds), ``collision`` this step, counts ``collisions_minor``,
``collisions_major``, ``robot_contacts``, ``sorted_correctly``, ``sorted_wrongly``,
``balls_fell``, ``balls`` (per place: table, gripper, bin, floor, lost -- always summing to the
number of balls, ``lost`` always 0), ``task_state``, ``last_action``, ``other_last_action``
(through the observer's noise model).  The episode terminates when every ball rests in a bin
or on the floor and truncates after ``config.max_steps`` steps, or at once on simulation
instability (``info["truncated_reason"]``).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from sortenv.async_team import DEFAULT_TICK
from sortenv.mujoco.base import BallSortSim
from sortenv.mujoco.observer import SensorNoise
from sortenv.mujoco.scene import SceneConfig
from sortenv.task import TaskConfig

__all__ = ["MujocoTeamEnv", "env", "parallel_env", "raw_env"]

AGENTS = ("expert", "learner")
"""The two-robot team's agents (``config.n_robots == 2``; :attr:`MujocoTeamEnv.possible_agents` in general)."""


class MujocoTeamEnv(ParallelEnv):
    """See the module docstring."""

    metadata = {"name": "ballsort_mujoco_team_v0", "render_modes": ["human", "rgb_array"], "render_fps": 20,
                "is_parallelizable": True}

    def __init__(self, config: TaskConfig | None = None, *, action_mode: str = "skills", render_mode: str | None = None,
                 noise: SensorNoise | None = None, frame_skip: int | None = None, width: int = 640, height: int = 480,
                 camera: str = "perspective", scene: SceneConfig | None = None, observer: str = "physics",
                 timing: str = "sync", tick: float = DEFAULT_TICK):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is invalid: one of {self.metadata['render_modes']} or None")
        from sortenv.crowd import robot_names

        agents = robot_names((config or TaskConfig()).n_robots)
        self.sim = BallSortSim(config, roles=agents, mode=action_mode, frame_skip=frame_skip, noise=noise,
                               render_mode=render_mode, width=width, height=height, camera=camera, scene=scene,
                               observer=observer, timing=timing, tick=tick)
        self.timing = timing
        self.task, self.config = self.sim.task, self.sim.config
        self.action_mode, self.render_mode = action_mode, render_mode
        self.possible_agents = list(agents)
        self.agents: list[str] = []
        # one space object per agent, built once (returned as the same objects)
        self.observation_spaces = {a: copy.deepcopy(self.sim.observation_space) for a in agents}
        self.action_spaces = {a: copy.deepcopy(self.sim.action_space) for a in agents}
        self.dt = self.sim.dt
        crowd = self.sim.obs.crowd
        self._state_space = spaces.MultiDiscrete(self.sim.task_radices if crowd is None else crowd.joint_radices)
        self.np_random, _ = seeding.np_random(None)
        self._noise_rng = np.random.default_rng(0)

    def observation_space(self, agent: str):
        return self.observation_spaces[agent]

    def action_space(self, agent: str):
        return self.action_spaces[agent]

    @property
    def unwrapped(self):
        return self

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None or not hasattr(self, "_seeded"):
            self.np_random, s = seeding.np_random(seed)
            self._noise_rng = np.random.default_rng(self.np_random.integers(2**63))
            self._seeded = True
        # options: "ball_xy", the (n_balls, 2) ball centres (checked); other keys are ignored, as Gymnasium's envs do
        self.sim.reset(self.np_random, ball_xy=(options or {}).get("ball_xy"))
        self.agents = list(self.possible_agents)
        zero = np.zeros((len(self.possible_agents), self.task.n_features))
        obs = {a: self.sim.observation(a, self._noise_rng) for a in self.agents}
        infos = {a: self.sim.info(a, k, zero, "none", self._noise_rng) for k, a in enumerate(self.possible_agents)}
        return obs, infos

    def step(self, actions: dict[str, Any]):
        sim = self.sim
        if sim.ready and not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        checked = sim.check_actions(actions, self.agents)  # everything is validated before anything changes
        clipped = {}
        if self.action_mode == "low_level":
            phi, label, clipped, _ = sim.step_low_level(checked)
        else:
            phi, label, _, _ = sim.step_skills(checked)
        truncated_all = sim.unstable is not None or sim.steps >= self.config.max_steps
        terminated_all = sim.done() and sim.unstable is None
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        for k, a in enumerate(self.possible_agents):
            obs[a] = sim.observation(a, self._noise_rng)
            rew[a], terms = sim.reward(phi[k])
            term[a] = terminated_all
            trunc[a] = truncated_all and not terminated_all
            infos[a] = sim.info(a, k, phi, label, self._noise_rng)
            infos[a]["reward_terms"] = terms
            if a in clipped:
                infos[a]["action_clipped"] = clipped[a]
        if terminated_all or truncated_all:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rew, term, trunc, infos

    def check_action(self, agent: str, action):
        """``action`` of ``agent`` checked as :meth:`step` checks it (the AEC version asks at once);
        ``ValueError`` names the agent and what is allowed."""
        if agent not in self.possible_agents:
            raise ValueError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")
        if self.action_mode == "skills":
            return self.task.check_action(action, who=f"robot {agent!r}")
        return self.sim.check_low_level(agent, action)[0]

    @property
    def state_space(self) -> spaces.MultiDiscrete:
        """The joint discrete state's space (the discrete team model's radices), one object."""
        return self._state_space

    def state(self) -> np.ndarray:
        """Joint discrete state as the discrete team env orders it (the expert's noise-free task vector);
        more than two robots: the crowd model's joint state (:meth:`sortenv.task.Task.crowd_fields`)."""
        if self.sim.obs.crowd is not None:
            return self.sim.joint_state()
        return self.sim.task_vector("expert")

    def render(self):
        return self.sim.render()

    def close(self) -> None:
        self.sim.close()


def raw_env(**kwargs) -> MujocoTeamEnv:
    return MujocoTeamEnv(**kwargs)


def parallel_env(**kwargs) -> MujocoTeamEnv:
    """The PettingZoo parallel env (keyword arguments of :class:`MujocoTeamEnv`)."""
    return MujocoTeamEnv(**kwargs)


def env(**kwargs):
    """The AEC version (PettingZoo's parallel-to-AEC conversion of :func:`parallel_env`; an invalid
    action raises in the ``step()`` that gives it), as versioned modules export."""
    from sortenv._aec import CheckedAEC

    return CheckedAEC(MujocoTeamEnv(**kwargs))
