"""The observer: physics state -> each robot's discrete task state, with an optional noise model.

This is the one abstraction from MuJoCo to :mod:`sortenv.task`: demonstrations recorded in
physics become the same ``(state, action)`` sequences the discrete envs produce, so the same
IRL reads them; and misreading a state field or an action with a given probability reproduces
the paper's sensory-noise failure mode.

* location: the task location whose parking pose (:class:`~sortenv.mujoco.world.Layout`) is
  nearest to the base;
* arm: ``extended`` when the fingertips are more than :data:`EXTENDED_TOL` from the retracted
  carrying pose (in the base frame), else ``retracted``;
* held: the color of the ball both fingers touch (contacts), else nothing;
* left per color: balls resting or rolling on the table top and not held;
* transit (with ``drive_steps > 1``): while the robot drives (its drive skill has started and
  not ended: a watching robot sees it set off and arrive), the location is the destination and
  ``transit`` the steps of the drive still to go, from the share of the drive's duration gone
  (``drive_steps - floor(share * drive_steps)``, between 1 and ``drive_steps - 1``); else 0.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sortenv.mujoco.physics import TABLE, ContactSummary, Physics
from sortenv.mujoco.skills import EXTENDED_TOL, arm_fk, to_base
from sortenv.tabular import local_codec
from sortenv.task import EXTENDED, RETRACTED, Task

__all__ = ["EXTENDED_TOL", "SensorNoise", "Observer"]



@dataclasses.dataclass(frozen=True)
class SensorNoise:
    """Sensor noise of the observer (the paper's noisy perception of the other robot)."""

    state_error: float = 0.0
    """Probability that each discrete state field is misread (replaced by another value of that field, uniformly)."""
    action_error: float = 0.0
    """Probability that an observed action is misread (replaced by another action, uniformly)."""

    def __post_init__(self) -> None:
        for f in ("state_error", "action_error"):
            v = getattr(self, f)
            if not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                raise ValueError(f"SensorNoise.{f}={v!r} is invalid: a probability in [0, 1]")


def _misread(value: int, radix: int, p: float, rng: np.random.Generator) -> int:
    if radix < 2 or p <= 0.0 or rng.random() >= p:
        return int(value)
    other = int(rng.integers(radix - 1))
    return other + (other >= value)


class Observer:
    """Reads :class:`~sortenv.task.Task` states from a :class:`Physics`."""

    def __init__(self, physics: Physics, task: Task):
        self.phys, self.task = physics, task
        self.anchor_xy = {r: np.asarray(physics.layout.anchors[r], dtype=float)[:, :2] for r in physics.roles}
        self._anchors = {r: [tuple(a) for a in self.anchor_xy[r].tolist()] for r in physics.roles}
        self._retract = tuple(arm_fk(physics.arm_home).tolist())
        codec = local_codec(task)
        #: the fields of a robot's local state and their radices (the solo discrete model's codec)
        self.fields, self.radices = codec.names, codec.radices.copy()
        self._top = self.radices - 1
        lefts = [k for k, f in enumerate(self.fields) if f.startswith("left_")]
        self.left_slice = slice(lefts[0], lefts[-1] + 1)

    def left_total(self, state: np.ndarray) -> int:
        """Balls left on the table in all, from a local state (its ``left_<color>`` fields)."""
        return state[self.left_slice].sum()

    def location(self, role: str) -> int:
        x, y = self.phys.base_pose(role)[:2].tolist()
        d = [(ax - x) ** 2 + (ay - y) ** 2 for ax, ay in self._anchors[role]]
        return d.index(min(d))

    def arm(self, role: str) -> int:
        pose = self.phys.base_pose(role).tolist()
        p = to_base(pose, self.phys.grasp_pos(role).tolist())
        r = self._retract
        err = math.sqrt((p[0] - r[0]) ** 2 + (p[1] - r[1]) ** 2 + (p[2] - r[2]) ** 2)
        return EXTENDED if err > EXTENDED_TOL else RETRACTED

    def held(self, role: str, summary: ContactSummary) -> int:
        i = self.phys.gripper_holds(role, summary)
        return self.task.NOTHING if i < 0 else 1 + int(self.phys.ball_color[i])

    def left(self, summary: ContactSummary, places: np.ndarray | None = None) -> np.ndarray:
        places = self.phys.ball_places(summary) if places is None else places
        on = places == TABLE
        return np.bincount(self.phys.ball_color[on], minlength=self.task.n_colors).astype(np.int64)

    def transit(self, drive: tuple[int, float] | None) -> int:
        """Steps still to go of a drive to ``drive[0]`` of which the share ``drive[1]`` of its duration is gone."""
        ds = self.task.drive_steps
        if drive is None or ds == 1:
            return 0
        return int(min(ds - 1, max(1, ds - math.floor(drive[1] * ds))))

    def local_state(self, role: str, summary: ContactSummary | None = None, places: np.ndarray | None = None,
                    drive: tuple[int, float] | None = None, left: np.ndarray | None = None) -> np.ndarray:
        """``[location, arm, held, left_<color>..., transit]`` of ``role``, noise-free (clipped to the
        task's radices); ``places`` (:meth:`Physics.ball_places`) and ``left`` (:meth:`left`) may be
        passed when already known;
        ``drive``: ``(destination, share of the drive's duration gone)`` while ``role`` drives."""
        s = self.phys.contacts() if summary is None else summary
        tr = self.transit(drive)
        loc = drive[0] if tr else self.location(role)
        left = self.left(s, places) if left is None else left
        out = np.array([loc, self.arm(role), self.held(role, s), *left.tolist(), tr])
        return np.minimum(out, self._top)

    def misread_state(self, state: np.ndarray, radices: np.ndarray, noise: SensorNoise | None,
                      rng: np.random.Generator) -> np.ndarray:
        if noise is None or noise.state_error <= 0.0:
            return state
        return np.array([_misread(v, r, noise.state_error, rng) for v, r in zip(state, radices)], dtype=np.int64)

    def misread_action(self, action: int | None, noise: SensorNoise | None, rng: np.random.Generator) -> int | None:
        if action is None or noise is None:
            return action
        return _misread(action, self.task.n_actions, noise.action_error, rng)

    def observe(self, role: str, last_action: int | None, *, rng: np.random.Generator,
                noise: SensorNoise | None = None, summary: ContactSummary | None = None):
        """``(local_state, last_action)`` of ``role`` as a watching robot would read them, with noise."""
        s = self.local_state(role, summary)
        return self.misread_state(s, self.radices, noise, rng), self.misread_action(last_action, noise, rng)
