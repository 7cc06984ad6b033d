"""One robot alone in the MuJoCo world (the solo expert): ``gymnasium.make("BallSortMujoco-v0")``.

The same world, skills, observer and events as :mod:`sortenv.mujoco_team_v0`, with only the
``"expert"`` robot.  ``action_mode="skills"`` (default): ``Discrete(8)`` high-level actions,
observation ``Dict(observation=Box, task=MultiDiscrete([location, arm, held, left_<color>..., transit]),
action_mask=Box(int8))`` -- ``task`` is exactly ``BallSort-v0``'s observation; ``info`` has
``action_mask`` as there.  ``action_mode="low_level"``: ``Box(7)`` ``[wheel_left, wheel_right,
shoulder_yaw, shoulder_pitch, elbow, wrist, gripper]`` (clipped to its bounds, non-finite
rejected) and the ``Box`` observation vector; one step is one control step (``dt`` seconds).
Reward ``phi @ weights`` from physics events; ``info["reward_terms"]`` sums to it.  The episode
truncates after ``config.max_steps`` steps (the env itself counts them: the registration sets no
``max_episode_steps``), or at once on simulation instability.  An invalid action is a
``ValueError`` raised before anything changes; ``step`` before ``reset`` a ``RuntimeError``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from sortenv.mujoco.base import BallSortSim
from sortenv.mujoco.observer import SensorNoise
from sortenv.mujoco.scene import SceneConfig
from sortenv.task import TaskConfig

__all__ = ["BallSortMujocoEnv"]


class BallSortMujocoEnv(gym.Env):
    """See the module docstring."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, config: TaskConfig | None = None, *, action_mode: str = "skills", render_mode: str | None = None,
                 noise: SensorNoise | None = None, frame_skip: int | None = None, width: int = 640, height: int = 480,
                 camera: str = "perspective", scene: SceneConfig | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is invalid: one of {self.metadata['render_modes']} or None")
        self.sim = BallSortSim(config, roles=("expert",), mode=action_mode, frame_skip=frame_skip, noise=noise,
                               render_mode=render_mode, width=width, height=height, camera=camera, scene=scene)
        self.task, self.config = self.sim.task, self.sim.config
        self.action_mode, self.render_mode = action_mode, render_mode
        self.observation_space = self.sim.observation_space
        self.action_space = self.sim.action_space
        self.dt = self.sim.dt
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.dt)))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.sim.reset(self.np_random)
        import numpy as np

        zero = np.zeros((1, self.task.n_features))
        return self.sim.observation("expert", self.np_random), self.sim.info("expert", 0, zero, "none")

    def step(self, action):
        sim = self.sim
        checked = sim.check_actions({"expert": action}, ("expert",))
        clipped = {}
        if self.action_mode == "low_level":
            phi, label, clipped, _ = sim.step_low_level(checked)
        else:
            phi, label, _, _ = sim.step_skills(checked)
        obs = sim.observation("expert", self.np_random)
        reward, terms = sim.reward(phi[0])
        terminated = sim.done() and sim.unstable is None
        truncated = (sim.unstable is not None or sim.steps >= self.config.max_steps) and not terminated
        info = sim.info("expert", 0, phi, label)
        info["reward_terms"] = terms
        if clipped:
            info["action_clipped"] = clipped["expert"]
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def render(self):
        return self.sim.render()

    def close(self) -> None:
        self.sim.close()
