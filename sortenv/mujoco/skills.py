"""Closed-loop skill controllers: the task's high-level actions executed over many physics steps.

Each robot has one :class:`SkillRunner`.  A skill is a Python generator that writes this
robot's actuator controls once per control step (``frame_skip`` physics steps) from the
current physics state and yields; the skill ends when the generator returns.  The skills:

* ``goto_table`` / ``goto_bin_<color>``: unicycle path following (turn, drive, align) to the
  robot's parking pose at that location (:class:`~sortenv.mujoco.world.Layout`); a robot with a lane
  (:attr:`~sortenv.mujoco.world.Layout.lanes`: the third robot) turns and drives through the lane's points
  between its location and the destination first (:meth:`~sortenv.mujoco.world.Layout.via`);
* ``extend``: Cartesian move of the fingertips (analytic inverse kinematics, hand pointing
  down) to just above the nearest free ball on the table (on the long table: the free ball
  nearest the robot's own end of it; either way preferring one the other robot has not
  claimed, then, with ``TaskConfig.put_back="free_slot"``, one this robot has not put back since it
  last dropped a ball elsewhere), or over the bin / in front of the robot elsewhere;
* ``close``: descend around the ball under the hand, close the fingers until they stall on it;
* ``pickup``: lift straight up, then back to the retracted carrying pose;
* ``drop``: with the arm retracted at a bin (or the table), swing out over it, open, come back;
  with the arm extended, open in place; with ``TaskConfig.put_back="free_slot"`` a ball held at the
  table is set down on the nearest free slot instead (:meth:`SkillRunner._put_back`);
* ``noop``: wait ``durations.noop`` seconds.

After a major collision the env makes both robots release (:meth:`SkillRunner.release`): the
skill running is abandoned, the gripper opens and the arm retracts, the physical counterpart of
the discrete model's locked arms that come free retracted.

A skill whose precondition fails (:meth:`sortenv.task.Task.valid` on the observer's state)
ends after one control step as a no-op.  Physics decides the outcome: a closing gripper that
misses holds nothing, two arms reaching for the same ball collide.
"""

from __future__ import annotations

import math

import numpy as np

from sortenv.mujoco.physics import GRIPPER, TABLE, Physics
from sortenv.mujoco.world import MIN_BALL_GAP
from sortenv.task import Task

#: where an ``extend`` (or a drop's swing) away from the table puts the grasp point: metres ahead of the
#: shoulder axis, and height (the camera observer reads an arm there as extended)
REACH_AWAY = (0.3, 0.40)

__all__ = ["SkillRunner", "arm_fk", "arm_ik", "unicycle_to_ctrl"]

SHOULDER = (0.08, 0.37)  # shoulder-yaw axis: forward offset in the base frame, pitch-axis height
L1, L2, L3 = 0.25, 0.25, 0.10
V_MAX, W_MAX = 0.5, 2.0  # TurtleBot 2-like limits (m/s, rad/s)
ARM_SPEED = 0.4  # fingertip speed of Cartesian moves, m/s
PRE_GRASP = 0.08  # fingertips this far above the ball centre before closing
#: the observer reads an arm as extended when its fingertips are farther than this from the carrying pose
EXTENDED_TOL = 0.04
MOVE_TOL = 0.012  # an arm move ends within this of its target


def _clip(x: float, lim: float) -> float:
    return -lim if x < -lim else (lim if x > lim else x)


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def arm_fk(q) -> np.ndarray:
    """Fingertip point in the base frame from the 4 arm joints."""
    ys, p, e, w = q
    a1, a2, a3 = p, p + e, p + e + w
    r = L1 * math.sin(a1) + L2 * math.sin(a2) + L3 * math.sin(a3)
    h = L1 * math.cos(a1) + L2 * math.cos(a2) + L3 * math.cos(a3)
    return np.array([SHOULDER[0] + r * math.cos(ys), r * math.sin(ys), SHOULDER[1] + h])


def arm_ik(p_base, low, high) -> np.ndarray:
    """Arm joints putting the fingertips at ``p_base`` (base frame) with the hand pointing down
    (elbow up); targets out of reach give the nearest reachable pose, clipped to the joint limits
    ``low``/``high`` (sequences of 4 floats: :attr:`Physics.arm_low`, :attr:`Physics.arm_high`)."""
    dx, dy = p_base[0] - SHOULDER[0], p_base[1]
    ys = math.atan2(dy, dx)
    r = math.hypot(dx, dy)
    rw, hw = r, p_base[2] - SHOULDER[1] + L3
    d2 = rw * rw + hw * hw
    c2 = max(-1.0, min(1.0, (d2 - L1 * L1 - L2 * L2) / (2 * L1 * L2)))
    q2 = math.acos(c2)
    a1 = math.atan2(rw, hw) - math.atan2(L2 * math.sin(q2), L1 + L2 * math.cos(q2))
    q = (ys, a1, q2, math.pi - a1 - q2)
    return np.array([lo if v < lo else (hi if v > hi else v) for v, lo, hi in zip(q, low, high)])


def to_base(pose, p_world) -> np.ndarray:
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = p_world[0] - x, p_world[1] - y
    return np.array([c * dx + s * dy, -s * dx + c * dy, p_world[2]])


def to_world(pose, p_base) -> np.ndarray:
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x + c * p_base[0] - s * p_base[1], y + s * p_base[0] + c * p_base[1], p_base[2]])


def unicycle_to_ctrl(v: float, w: float, yaw: float) -> tuple[float, float, float]:
    """World-frame slide and yaw velocity targets of a base moving at speed ``v`` along its heading, turning at ``w``."""
    return v * math.cos(yaw), v * math.sin(yaw), w


class SkillRunner:
    """Runs one robot's skills.  ``claims`` is shared by the robots of one world: the ball each
    robot is reaching for, so that an ``extend`` prefers a ball nobody else is after."""

    def __init__(self, physics: Physics, role: str, task: Task, dt: float, claims: dict[str, int], places=None):
        self.phys, self.role, self.task, self.dt = physics, role, task, dt
        self.claims = claims
        #: callable giving the current place code of every ball (the env passes its up-to-date array)
        self.places = places if places is not None else physics.ball_places
        self.k = physics.roles.index(role)
        #: the retracted carrying pose (the MJCF home keyframe), its fingertip point, the arm's limits
        self.arm_home = physics.arm_home
        self.retract_tip = arm_fk(self.arm_home)
        self._low, self._high = tuple(physics.arm_low.tolist()), tuple(physics.arm_high.tolist())
        self._open, self._closed = physics.grip_open, physics.grip_closed
        self.anchors = physics.layout.anchors[role]
        self.action: int | None = None
        self.elapsed = 0.0
        self._gen = None
        self.ticked = False
        self._holding = False
        self.finished_action: int | None = None
        #: the ball this robot last closed on, and (``TaskConfig.put_back="free_slot"``) the balls it has put
        #: back on the table since it last dropped one elsewhere (and, once it has put one back, those it
        #: failed to lift): an ``extend`` passes over them while another ball is free, so a robot that puts
        #: back a ball it did not want takes another (the discrete model draws the next color afresh)
        self.grasped = -1
        #: TaskConfig.put_back: with "in_place" (the default) none of this is used and the skills are as they were
        self.free_slot = task.config.put_back == "free_slot"
        self.put_back: set[int] = set()
        #: whether this robot has put a ball back on a free slot in this episode: such a robot grasps many more
        #: times than one that sorts what it takes, so it also passes over a ball it failed to lift and opens
        #: its fingers before a close that follows a failed lift
        self.draws = False
        self.arm_target = self.arm_home.copy()
        self.grip = self._open

    # --- control outputs ------------------------------------------------------------------
    def _set_base(self, v: float, w: float) -> None:
        yaw = self.phys.base_yaw(self.role)
        self.phys.set_base_ctrl(self.role, v * math.cos(yaw), v * math.sin(yaw), w)

    def _set_arm(self, q) -> None:
        self.arm_target = q
        self.phys.set_arm_ctrl(self.role, q)

    def _set_grip(self, g: float) -> None:
        self.grip = g
        self.phys.set_grip_ctrl(self.role, g)

    def hold(self) -> None:
        """Stand still, keep the arm and gripper where they are commanded."""
        self._set_base(0.0, 0.0)
        self._set_arm(self.arm_target)
        self._set_grip(self.grip)

    # --- lifecycle ------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        return self._gen is not None

    def start(self, action: int, valid: bool, location: int, arm_extended: bool) -> None:
        t = self.task
        self.action, self.elapsed = action, 0.0
        self.ticked = False
        self.finished_action = None
        if valid and action not in (self.task.CLOSE, self.task.PICKUP):
            self.claims.pop(self.role, None)
        if not valid:
            gen = self._wait(self.dt)
        elif action == t.GOTO_TABLE:
            gen = self._goto(location, t.TABLE)
        elif 1 <= action <= t.n_colors:
            gen = self._goto(location, t.bin_location(action - 1))
        elif action == t.EXTEND:
            gen = self._extend(location)
        elif action == t.CLOSE:
            gen = self._close()
        elif action == t.PICKUP:
            gen = self._pickup()
        elif action == t.DROP:
            gen = self._drop(location, arm_extended)
        else:
            gen = self._wait(t.durations[t.NOOP])
        self._gen = gen

    def release(self) -> None:
        """Protective stop after a major collision: whatever skill runs is abandoned; the gripper
        opens (a held ball is let go) and the arm moves back to its retracted pose.  The robot is
        busy until it is retracted; the release counts as a ``pickup`` (the arm retracts)."""
        self.claims.pop(self.role, None)
        self.action, self.elapsed = self.task.PICKUP, 0.0
        self.finished_action = None
        self._gen = self._release()

    def _release(self):
        yield from self._grip_to(self._open, min_time=0.2, max_time=0.5)
        yield from self._move_joints(self.arm_home, tol=0.02)

    def tick(self) -> bool:
        """Advance the skill by one control step (at most once until :attr:`ticked` is cleared,
        after the physics has stepped); ``True`` when the skill has just ended, in which case
        nothing more is commanded for this control step and the robot holds still."""
        if self.ticked:
            return False
        self.ticked = True
        if self._gen is None:
            if not self._holding:
                self.hold()
                self._holding = True
            return False
        self._holding = False
        try:
            next(self._gen)
        except StopIteration:
            self._gen = None
            self.finished_action = self.action
            self.hold()
            return True
        self.elapsed += self.dt
        return False

    # --- skills ---------------------------------------------------------------------------
    def _wait(self, seconds: float):
        t = 0.0
        self.hold()
        while t < seconds - 1e-9:
            t += self.dt
            yield

    def _goto(self, origin: int, dest: int):
        """Drive from location ``origin`` to ``dest``'s parking pose, through the lane points between them."""
        via = self.phys.layout.via(self.role, origin, dest)
        if not via:
            return self._drive(self.anchors[dest])
        return self._route(via, self.anchors[dest])

    def _route(self, via, goal):
        for x, y in via:
            yield from self._drive((x, y, None))
        yield from self._drive(goal)

    def _drive(self, goal, timeout: float = 30.0):
        """Turn towards ``goal`` ``(x, y, yaw)``, drive there, turn to its yaw; a yaw of None: a lane point,
        passed through without stopping to turn."""
        gx, gy, gyaw = goal
        phys, role = self.phys, self.role
        t, phase = 0.0, "turn"
        while t < timeout:
            x, y, yaw = phys.base_pose(role)
            dx, dy = gx - x, gy - y
            dist = math.hypot(dx, dy)
            v = w = 0.0
            if phase == "turn":
                if dist < 0.02:
                    phase = "align"
                else:
                    err = wrap(math.atan2(dy, dx) - yaw)
                    w = _clip(5.0 * err, W_MAX)
                    if abs(err) < 0.03:
                        phase = "go"
            if phase == "go":
                heading = math.atan2(dy, dx)
                err = wrap(heading - yaw)
                along = dist * math.cos(err)
                if along < 0.004 or dist < 0.004:
                    phase = "align"
                else:
                    v = min(2.5 * along, V_MAX)
                    w = _clip(4.0 * err, W_MAX) if dist > 0.03 else 0.0
            if phase == "align":
                if gyaw is None:
                    return
                err = wrap(gyaw - yaw)
                if abs(err) < 0.01:
                    self._set_base(0.0, 0.0)
                    yield
                    return
                w = _clip(5.0 * err, W_MAX)
            self._set_base(v, w)
            t += self.dt
            yield
        self._set_base(0.0, 0.0)

    def _move(self, waypoints_world, speed: float = ARM_SPEED, tol: float = MOVE_TOL, extra: float = 1.0):
        """Straight-line fingertip moves through ``waypoints_world`` (smoothstep timing), IK each step."""
        phys = self.phys
        pose = phys.base_pose(self.role).copy()
        pts = [to_base(pose, phys.grasp_pos(self.role))] + [to_base(pose, p) for p in waypoints_world]
        seg = [float(np.linalg.norm(b - a)) for a, b in zip(pts[:-1], pts[1:])]
        total = sum(seg)
        T = max(total / speed, self.dt)
        t = 0.0
        self._set_base(0.0, 0.0)
        while True:
            t += self.dt
            u = min(t / T, 1.0)
            s = total * (3 * u * u - 2 * u * u * u)
            k, acc = 0, 0.0
            while k < len(seg) - 1 and acc + seg[k] < s:
                acc += seg[k]
                k += 1
            f = 0.0 if seg[k] <= 0 else min(1.0, (s - acc) / seg[k])
            self._set_arm(arm_ik(pts[k] + f * (pts[k + 1] - pts[k]), self._low, self._high))
            yield
            if t >= T:
                err = np.linalg.norm(to_base(pose, phys.grasp_pos(self.role)) - pts[-1])
                if err < tol or t > T + extra:
                    return

    def _grip_to(self, g: float, min_time: float = 0.25, max_time: float = 1.0):
        self._set_grip(g)
        t = 0.0
        while True:
            t += self.dt
            yield
            if t >= max_time or (t >= min_time and np.abs(self.phys.finger_qvel(self.role)).max() < 0.005):
                return

    def _move_joints(self, q_goal, speed: float = 1.5, tol: float = 0.03, extra: float = 1.0):
        q0 = self.phys.arm_q(self.role).copy()
        T = max(float(np.abs(np.asarray(q_goal) - q0).max()) / speed, self.dt)
        t = 0.0
        while True:
            t += self.dt
            u = min(t / T, 1.0)
            self._set_arm(q0 + (3 * u * u - 2 * u * u * u) * (q_goal - q0))
            yield
            if t >= T and (np.abs(self.phys.arm_q(self.role) - q_goal).max() < tol or t > T + extra):
                return

    def _free_ball(self) -> int:
        """Nearest ball on the table to this robot's shoulder (long table: to this robot's own end of the
        table, :attr:`~sortenv.mujoco.world.Layout.ends`), preferring unclaimed ones; -1 if none."""
        phys = self.phys
        places = self.places()
        free = np.flatnonzero(places == TABLE)
        if not len(free):
            return -1
        p = phys.ball_pos()[free]
        lay = phys.layout
        if lay.long_table:  # the ball nearest this robot's own end of the table
            d = -lay.ends[self.k] * p[:, 1]
        else:
            pose = phys.base_pose(self.role)
            sh = to_world(pose, (SHOULDER[0], 0.0, 0.0))
            d = np.hypot(p[:, 0] - sh[0], p[:, 1] - sh[1])
        claimed = np.array([i in {v for r, v in self.claims.items() if r != self.role} for i in free])
        back = np.array([i in self.put_back for i in free])
        d = d + 10.0 * claimed + 5.0 * back
        return int(free[np.argmin(d)])

    def _over_pose(self, r: float, z: float) -> np.ndarray:
        return to_world(self.phys.base_pose(self.role), (SHOULDER[0] + r, 0.0, z))

    def _extend(self, location: int):
        t, phys = self.task, self.phys
        if location == t.TABLE:
            i = self._free_ball()
            if i >= 0:
                self.claims[self.role] = i
                p = phys.ball_pos()[i]
                over = p + (0.0, 0.0, PRE_GRASP)
                tip = to_world(phys.base_pose(self.role), self.retract_tip)
                if np.linalg.norm(over - tip) < EXTENDED_TOL:  # a ball right under the carrying pose:
                    over = p + (0.0, 0.0, PRE_GRASP / 2)  # reach lower (still above it), so the arm is seen extended
                yield from self._move([over])
                return
            target = self._over_pose(0.2, phys.layout.table_top + 0.1)
        else:
            target = self._over_pose(*REACH_AWAY)
        yield from self._move([target])

    def _close(self):
        phys = self.phys
        i = self.claims.get(self.role, -1)
        places = self.places()
        if i < 0 or places[i] != TABLE:
            i = self._free_ball()
        self.grasped = i
        if self.draws and self.grip != self._open:  # after a lift that failed the fingers are still closed:
            yield from self._grip_to(self._open, min_time=0.2, max_time=0.5)  # open before going down round a ball
        if i >= 0:
            self.claims[self.role] = i
            p = phys.ball_pos()[i].copy()
            above = p + (0.0, 0.0, PRE_GRASP)
            g = phys.grasp_pos(self.role)
            path = [above] if np.hypot(*(g[:2] - p[:2])) > 0.01 else []
            yield from self._move(path + [p + (0.0, 0.0, 0.002)], speed=0.25, tol=0.01, extra=0.5)
        yield from self._grip_to(self._closed, min_time=0.3, max_time=1.0)

    def _pickup(self):
        phys = self.phys
        g = phys.grasp_pos(self.role).copy()
        lift = g.copy()
        lift[2] = max(g[2], phys.layout.table_top + 0.14)
        pose = phys.base_pose(self.role)
        yield from self._move([lift, to_world(pose, self.retract_tip)], speed=0.3)
        yield from self._move_joints(self.arm_home, tol=0.02)
        self.claims.pop(self.role, None)
        i = self.grasped
        if self.draws and i >= 0 and self.places()[i] == TABLE:  # a robot that draws and puts back: the ball
            self.put_back.add(i)  # it could not lift is passed over too, so a ball jammed against another is not retried forever

    def _drop(self, location: int, arm_extended: bool):
        i, self.grasped = self.grasped, -1
        if not self.free_slot:
            yield from self._let_go(location, arm_extended)
            return
        if location == self.task.TABLE and i >= 0 and self.places()[i] == GRIPPER:
            yield from self._put_back(i, arm_extended)
            self.draws = True
            if self.places()[i] == TABLE:
                self.put_back.add(i)
            return
        yield from self._let_go(location, arm_extended)
        if location != self.task.TABLE:
            self.put_back.clear()

    def _put_back(self, i: int, arm_extended: bool):
        """Put held ball ``i`` back on the table: set it down on the free slot nearest to it (a slot of
        :attr:`~sortenv.mujoco.world.Layout.slots` no ball lies within :data:`~sortenv.mujoco.world.MIN_BALL_GAP`
        of), open, and come up to just above it, arm extended, as after an ``extend`` (with the arm retracted,
        back to the carrying pose).  Released where it was taken, a ball drifts a little with every grasp, and
        a ball put back again and again ends up jammed against the others."""
        phys, lay = self.phys, self.phys.layout
        p = phys.ball_pos()
        on = np.flatnonzero(self.places() == TABLE)
        slots = np.asarray(lay.slots, dtype=float)
        gap = np.hypot(slots[:, None, 0] - p[on, 0], slots[:, None, 1] - p[on, 1])  # (slots, balls on the table)
        clear = np.flatnonzero(gap.min(axis=1, initial=np.inf) >= MIN_BALL_GAP)
        g = phys.grasp_pos(self.role)
        if not len(clear):
            yield from self._let_go(self.task.TABLE, arm_extended)
            return
        k = clear[np.argmin(np.hypot(slots[clear, 0] - p[i, 0], slots[clear, 1] - p[i, 1]))]
        down = np.array([slots[k, 0], slots[k, 1], lay.table_top + lay.ball_radius + 0.004])
        up = down + (0.0, 0.0, PRE_GRASP)
        yield from self._move([g + (0.0, 0.0, max(0.0, up[2] - g[2])), up, down], speed=0.3, tol=0.01, extra=0.5)
        yield from self._grip_to(self._open, min_time=0.4, max_time=0.8)
        if arm_extended:
            yield from self._move([up], speed=0.3)
        else:
            yield from self._move([to_world(self.phys.base_pose(self.role), self.retract_tip)], speed=0.35)
            yield from self._move_joints(self.arm_home, tol=0.02)

    def _let_go(self, location: int, arm_extended: bool):
        t = self.task
        if arm_extended:
            yield from self._grip_to(self._open, min_time=0.4, max_time=0.8)
            return
        if location == t.HOME:
            yield from self._grip_to(self._open, min_time=0.5, max_time=0.8)
            return
        if location == t.TABLE:
            target = self._over_pose(0.14, self.phys.layout.table_top + self.phys.layout.ball_radius + 0.01)
        else:
            target = self._over_pose(*REACH_AWAY)
        yield from self._move([target], speed=0.35)
        yield from self._grip_to(self._open, min_time=0.4, max_time=0.8)
        yield from self._move([to_world(self.phys.base_pose(self.role), self.retract_tip)], speed=0.35)
        yield from self._move_joints(self.arm_home, tol=0.02)
