"""Named questions about the MuJoCo world (dm_control's ``Physics`` idea), read from contacts.

:class:`Physics` wraps one ``MjModel``/``MjData`` pair and its :class:`~sortenv.mujoco.world.Layout`.
:meth:`Physics.contacts` summarises ``data.contact`` once per control step into a
:class:`ContactSummary`; every event the envs report (a ball resting in a bin, a ball on the
floor, a gripper holding a ball, the two robots touching) is read from that summary, never
from what a script intended.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from sortenv.mujoco.world import ARM_JOINTS, BASE_JOINTS, FINGER_JOINTS, ROBOT_JOINTS, Layout

__all__ = ["BALL_PLACES", "ContactSummary", "Physics", "place_rule"]

ACTUATORS = ROBOT_JOINTS  # one actuator per joint, named after it
#: where each part's joints (and actuators) sit in a robot's block of ROBOT_JOINTS
_BASE = slice(0, len(BASE_JOINTS))
_ARM = slice(_BASE.stop, _BASE.stop + len(ARM_JOINTS))
_FINGERS = slice(_ARM.stop, _ARM.stop + len(FINGER_JOINTS))
_YAW = BASE_JOINTS.index("base_yaw")

#: where a ball can be; ``ball_places`` returns one code per ball.  ``lost`` (outside the
#: arena, under the floor or not finite) must never happen: ball conservation.
BALL_PLACES = ("table", "gripper", "bin", "floor", "lost")
TABLE, GRIPPER, BIN, FLOOR, LOST = range(5)


REST_SPEED2 = 0.09
"""A ball in a bin is at rest below this squared speed (0.3 m/s)."""
BIN_REACH = 0.75
"""A ball centre above a bin's footprint counts as in that bin below this height (m)."""


@dataclasses.dataclass(frozen=True)
class PlaceGeometry:
    """The numbers :func:`place_rule` compares ball centres with (from the :class:`Layout`)."""

    arena: float
    bin_center: tuple[tuple[float, float], ...]
    bin_half: tuple[float, float]
    table_half: tuple[float, float]
    """Half extents of the table top plus 5 mm."""
    table_z: float
    """A ball centre over the table and above this height (table top + half a radius) is on it."""
    rim: float
    """A ball centre inside a bin's walls below the rim is held up by that bin (or by balls resting in it)."""


def _where_scalar(cond, a, b):
    return a if cond else b


def place_rule(x, y, z, speed2, held_by, bin_contact, geo: PlaceGeometry, where=np.where):
    """``(place, bin footprint or -1, bin it rests in or -1)`` of balls at ``(x, y, z)``: the one
    definition of where a ball is.  Written with elementwise operators only, so it runs on arrays
    (``where=np.where``: :meth:`Physics.ball_places`) and on plain floats (``where=_where_scalar``:
    the per-ball fast path of :meth:`Physics.classify`), giving the same answers.

    Held (both fingers touch it) comes before bin before table; anything else inside the arena is
    on (or falling to) the floor; outside it (or not finite: NaN compares false), lost.  A ball
    *rests* in a bin when it is in its footprint, not held, touches that bin's geoms or lies below
    its rim (stacked on balls resting in it), and is slower than 0.3 m/s."""
    in_arena = (abs(x) <= geo.arena) & (abs(y) <= geo.arena) & (z >= 0.0) & (z <= 2.0)
    inside = -1
    (hx, hy) = geo.bin_half
    for b in range(len(geo.bin_center) - 1, -1, -1):  # the first bin whose footprint holds the ball
        cx, cy = geo.bin_center[b]
        inside = where((abs(x - cx) < hx) & (abs(y - cy) < hy) & (z < BIN_REACH), b, inside)
    inside = where(in_arena, inside, -1)
    held, free, in_bin = held_by >= 0, held_by < 0, inside >= 0
    on_table = (abs(x) < geo.table_half[0]) & (abs(y) < geo.table_half[1]) & (z > geo.table_z)
    place = where(held, GRIPPER, where(in_bin, BIN, where(on_table, TABLE, FLOOR)))
    place = where(in_arena, place, LOST)
    rest = where(in_bin & free & ((bin_contact == inside) | (z < geo.rim)) & (speed2 < REST_SPEED2), inside, -1)
    return place, inside, rest


@dataclasses.dataclass
class ContactSummary:
    """What touches what, at one instant (arrays indexed by ball)."""

    held_by: np.ndarray
    """``held_by[i]``: index of the robot whose two fingers both touch ball ``i``, or -1."""
    bin_contact: np.ndarray
    """``bin_contact[i]``: index of the bin (color) whose floor or walls ball ``i`` touches, or -1."""
    floor_contact: np.ndarray
    """``floor_contact[i]``: ball ``i`` touches the floor."""
    table_contact: np.ndarray
    """``table_contact[i]``: ball ``i`` touches the table top."""
    robots_touch: bool
    """A geom of one robot touches a geom of another."""
    n_held: int = 0
    """How many balls are held."""
    touch_pairs: tuple[tuple[int, int], ...] = ()
    """Which pairs of robots touch, ``(i, j)`` with ``i < j`` in robot order, sorted (empty when none do; a
    summary made by hand with ``robots_touch`` and no pairs means the first two robots)."""

    def pairs(self) -> tuple[tuple[int, int], ...]:
        """:attr:`touch_pairs`, or ``((0, 1),)`` for a summary that says only that robots touch."""
        if self.touch_pairs or not self.robots_touch:
            return self.touch_pairs
        return ((0, 1),)


class Physics:
    """One world's model and data with named queries; ``roles`` index robots in the order given."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, layout: Layout):
        self.model, self.data, self.layout = model, data, layout
        m = model
        self.roles = layout.roles
        self.n_balls = layout.n_balls
        self.ball_color = np.asarray(layout.ball_color, dtype=np.int64)
        self.ball_qadr = np.array([m.joint(f"ball_{i}").qposadr[0] for i in range(self.n_balls)], dtype=np.int64)
        self.ball_vadr = np.array([m.joint(f"ball_{i}").dofadr[0] for i in range(self.n_balls)], dtype=np.int64)
        self.ball_body = np.array([m.body(f"ball_{i}").id for i in range(self.n_balls)], dtype=np.int64)
        self._ball_q_idx = (self.ball_qadr[:, None] + np.arange(3)[None, :]).ravel()
        self._ball_v_idx = (self.ball_vadr[:, None] + np.arange(3)[None, :]).ravel()
        self._index_geoms()
        n = self.n_balls
        self._no_contacts = ContactSummary(np.full(n, -1), np.full(n, -1), np.zeros(n, bool), np.zeros(n, bool), False, 0)
        for a in (self._no_contacts.held_by, self._no_contacts.bin_contact, self._no_contacts.floor_contact,
                  self._no_contacts.table_contact):
            a.flags.writeable = False
        self._index_robots()
        self.bin_center = np.asarray(layout.bin_center, dtype=float)
        self.bin_half = np.asarray(layout.bin_half, dtype=float)
        th = np.asarray(layout.table_half) + 0.005
        self.geometry = PlaceGeometry(arena=float(layout.arena), bin_center=tuple(tuple(c) for c in layout.bin_center),
                                      bin_half=tuple(layout.bin_half), table_half=(float(th[0]), float(th[1])),
                                      table_z=layout.table_top + 0.5 * layout.ball_radius, rim=layout.bin_wall_height)

    def _index_geoms(self) -> None:
        """Per-geom lookup tables: which ball, bin, robot or finger a geom belongs to (-1: none)."""
        m, layout = self.model, self.layout
        G = m.ngeom
        self.geom_ball = np.full(G, -1, dtype=np.int64)
        self.geom_bin = np.full(G, -1, dtype=np.int64)
        self.geom_robot = np.full(G, -1, dtype=np.int64)
        self.geom_finger = np.full(G, -1, dtype=np.int64)  # 2 * robot + (0 left, 1 right)
        for i in range(self.n_balls):
            first = m.body_geomadr[self.ball_body[i]]
            self.geom_ball[first:first + m.body_geomnum[self.ball_body[i]]] = i
        for b, color in enumerate(layout.colors):
            bid = m.body(f"bin_{color}").id
            for g in range(m.body_geomadr[bid], m.body_geomadr[bid] + m.body_geomnum[bid]):
                self.geom_bin[g] = b
        self.floor_geom = m.geom("floor").id
        self.table_geom = m.geom("table_top").id
        for k, role in enumerate(self.roles):
            root = m.body(f"{role}/base").id
            for g in range(G):
                body = m.geom_bodyid[g]
                if m.body_rootid[body] == root and (m.geom_contype[g] or m.geom_conaffinity[g]):
                    self.geom_robot[g] = k
            for s, side in enumerate(FINGER_JOINTS):
                self.geom_finger[m.geom(f"{role}/{side}_collision").id] = 2 * k + s
        self._gball, self._grobot = self.geom_ball.tolist(), self.geom_robot.tolist()
        self._gbin, self._gfinger = self.geom_bin.tolist(), self.geom_finger.tolist()

    def _index_robots(self) -> None:
        """Each robot's joint and actuator addresses; the arm's home pose and limits, the gripper's range."""
        m = self.model
        self.qadr = {r: np.array([m.joint(f"{r}/{j}").qposadr[0] for j in ROBOT_JOINTS]) for r in self.roles}
        self.vadr = {r: np.array([m.joint(f"{r}/{j}").dofadr[0] for j in ROBOT_JOINTS]) for r in self.roles}
        self.act = {r: np.array([m.actuator(f"{r}/{a}").id for a in ACTUATORS]) for r in self.roles}
        self.grasp_site = {r: m.site(f"{r}/grasp").id for r in self.roles}
        # each robot's 9 joints are contiguous in qpos/qvel and its 9 actuators in ctrl (ROBOT_JOINTS order)
        for r in self.roles:
            for adr in (self.qadr[r], self.vadr[r], self.act[r]):
                if not np.array_equal(adr, adr[0] + np.arange(len(ROBOT_JOINTS))):  # pragma: no cover
                    raise AssertionError(f"joints or actuators of {r!r} are not contiguous: {adr}")
        self._q = {r: int(self.qadr[r][0]) for r in self.roles}
        self._v = {r: int(self.vadr[r][0]) for r in self.roles}
        self._a = {r: int(self.act[r][0]) for r in self.roles}
        key = m.key("home")
        r0 = self.roles[0]
        #: the retracted carrying pose of the arm (the MJCF ``home`` keyframe), and the arm's joint limits
        self.arm_home = np.array(key.qpos[self.qadr[r0][_ARM]], dtype=float)
        self.arm_low = np.array(m.jnt_range[[m.joint(f"{r0}/{j}").id for j in ARM_JOINTS], 0], dtype=float)
        self.arm_high = np.array(m.jnt_range[[m.joint(f"{r0}/{j}").id for j in ARM_JOINTS], 1], dtype=float)
        finger = self.act[r0][_FINGERS.start]
        self.grip_closed = float(m.actuator_ctrlrange[finger, 0])
        self.grip_open = float(m.actuator_ctrlrange[finger, 1])
        self._home_key = key.id
        self._warning_counts = self.data.warning.number  # a view into MjData: stays current

    # --- robots ----------------------------------------------------------------------
    def base_pose(self, role: str) -> np.ndarray:
        """``(x, y, yaw)`` of the robot's base."""
        q = self._q[role]
        return self.data.qpos[q + _BASE.start:q + _BASE.stop]

    def base_yaw(self, role: str) -> float:
        return float(self.data.qpos[self._q[role] + _YAW])

    def base_vel(self, role: str) -> np.ndarray:
        """``(vx, vy, yaw rate)`` of the robot's base."""
        v = self._v[role]
        return self.data.qvel[v + _BASE.start:v + _BASE.stop]

    def arm_q(self, role: str) -> np.ndarray:
        """The 4 arm joint angles (:data:`ARM_JOINTS` order)."""
        q = self._q[role]
        return self.data.qpos[q + _ARM.start:q + _ARM.stop]

    def arm_qvel(self, role: str) -> np.ndarray:
        v = self._v[role]
        return self.data.qvel[v + _ARM.start:v + _ARM.stop]

    def finger_q(self, role: str) -> np.ndarray:
        q = self._q[role]
        return self.data.qpos[q + _FINGERS.start:q + _FINGERS.stop]

    def finger_qvel(self, role: str) -> np.ndarray:
        v = self._v[role]
        return self.data.qvel[v + _FINGERS.start:v + _FINGERS.stop]

    def set_base_ctrl(self, role: str, vx: float, vy: float, w: float) -> None:
        """World-frame slide velocities and yaw rate set points of the base."""
        a, ctrl = self._a[role] + _BASE.start, self.data.ctrl
        ctrl[a] = vx
        ctrl[a + 1] = vy
        ctrl[a + 2] = w

    def arm_ctrl(self, role: str) -> np.ndarray:
        """The arm servos' set points (a view: writing to it commands them)."""
        a = self._a[role]
        return self.data.ctrl[a + _ARM.start:a + _ARM.stop]

    def set_arm_ctrl(self, role: str, q) -> None:
        a = self._a[role]
        self.data.ctrl[a + _ARM.start:a + _ARM.stop] = q

    def set_grip_ctrl(self, role: str, g) -> None:
        """Both finger set points (``grip_open`` .. ``grip_closed``)."""
        a = self._a[role]
        self.data.ctrl[a + _FINGERS.start:a + _FINGERS.stop] = g

    def grasp_pos(self, role: str) -> np.ndarray:
        """World position of the point between the fingertips."""
        return self.data.site_xpos[self.grasp_site[role]]

    # --- balls -----------------------------------------------------------------------
    def camera_pose(self, name: str) -> tuple[np.ndarray, np.ndarray, float]:
        """World position, orientation (3x3, columns: the camera's right, up and backward axes) and vertical
        field of view (degrees) of the named camera (a robot's own camera follows from its own joints)."""
        c = self.model.camera(name).id
        return self.data.cam_xpos[c].copy(), self.data.cam_xmat[c].reshape(3, 3).copy(), float(self.model.cam_fovy[c])

    def geom_pos(self, name: str) -> np.ndarray:
        """World position of the named geom's centre."""
        return self.data.geom_xpos[self.model.geom(name).id].copy()

    def ball_pos(self) -> np.ndarray:
        """``(n_balls, 3)`` ball centres."""
        return self.data.qpos[self._ball_q_idx].reshape(self.n_balls, 3)

    def contacts(self) -> ContactSummary:
        """One pass over ``data.contact`` (a few contacts: resting balls sleep and have none)."""
        d = self.data
        if not d.ncon:
            return self._no_contacts
        n = self.n_balls
        held_by = [-1] * n
        bin_contact = [-1] * n
        floor_contact = [False] * n
        table_contact = [False] * n
        robots_touch = False
        pairs = None
        if d.ncon:
            gball, grobot, gbin, gfinger = self._gball, self._grobot, self._gbin, self._gfinger
            floor, table = self.floor_geom, self.table_geom
            touch = None
            for g1, g2 in d.contact.geom.tolist():
                b = gball[g1]
                if b >= 0:
                    other = g2
                    if gball[g2] >= 0:
                        continue
                else:
                    b = gball[g2]
                    other = g1
                    if b < 0:
                        r1, r2 = grobot[g1], grobot[g2]
                        if r1 >= 0 and r2 >= 0 and r1 != r2:
                            robots_touch = True
                            if pairs is None:
                                pairs = set()
                            pairs.add((r1, r2) if r1 < r2 else (r2, r1))
                        continue
                if other == floor:
                    floor_contact[b] = True
                elif other == table:
                    table_contact[b] = True
                elif gbin[other] >= 0:
                    bin_contact[b] = gbin[other]
                elif gfinger[other] >= 0:
                    if touch is None:
                        touch = set()
                    touch.add((b, gfinger[other]))
            n_held = 0
            if touch:
                for b, f in touch:
                    if f % 2 == 0 and (b, f + 1) in touch:
                        held_by[b] = f // 2
                        n_held += 1
            return ContactSummary(np.array(held_by), np.array(bin_contact), np.array(floor_contact),
                                  np.array(table_contact), robots_touch, n_held, tuple(sorted(pairs)) if pairs else ())
        return ContactSummary(np.array(held_by), np.array(bin_contact), np.array(floor_contact),
                              np.array(table_contact), robots_touch, 0)

    def ball_speed2(self) -> np.ndarray:
        """Squared speed of every ball."""
        v = self.data.qvel[self._ball_v_idx].reshape(self.n_balls, 3)
        return v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2]

    def ball_speed(self) -> np.ndarray:
        return np.sqrt(self.ball_speed2())

    def classify_all(self, summary: ContactSummary | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`place_rule` for every ball: ``(place, bin footprint or -1, bin it rests in or -1)``."""
        s = self.contacts() if summary is None else summary
        p = self.ball_pos()
        return place_rule(p[:, 0], p[:, 1], p[:, 2], self.ball_speed2(), s.held_by, s.bin_contact, self.geometry)

    def classify(self, i: int, summary: ContactSummary) -> tuple[int, int, int]:
        """:func:`place_rule` for ball ``i`` alone, on plain floats (the per-tick fast path for the
        few balls that may have moved)."""
        q, v = self.data.qpos, self.data.qvel
        a, d = int(self.ball_qadr[i]), int(self.ball_vadr[i])
        speed2 = float(v[d]) ** 2 + float(v[d + 1]) ** 2 + float(v[d + 2]) ** 2
        place, inside, rest = place_rule(float(q[a]), float(q[a + 1]), float(q[a + 2]), speed2, int(summary.held_by[i]),
                                         int(summary.bin_contact[i]), self.geometry, _where_scalar)
        return int(place), int(inside), int(rest)

    def inside_bin(self) -> np.ndarray:
        """Index of the bin whose footprint (inside its walls, below 0.75 m) holds each ball, or -1."""
        return self.classify_all(self._no_contacts)[1]

    def ball_places(self, summary: ContactSummary | None = None) -> np.ndarray:
        """One :data:`BALL_PLACES` code per ball, from scratch (:func:`place_rule`)."""
        return self.classify_all(summary)[0]

    def ball_in_bin(self, summary: ContactSummary | None = None) -> np.ndarray:
        """Bin index of each ball *resting* in a bin (:func:`place_rule`), else -1."""
        return self.classify_all(summary)[2]

    def balls_awake(self) -> np.ndarray:
        """Which balls MuJoCo's sleeping has not put to rest (asleep: resting, untouched)."""
        return self.data.body_awake[self.ball_body] != 0

    def reset_home(self) -> None:
        """Data reset to the ``home`` keyframe."""
        mujoco.mj_resetDataKeyframe(self.model, self.data, self._home_key)

    def place_ball(self, i: int, xyz) -> None:
        """Put ball ``i`` at ``xyz``, upright (call ``mj_forward`` after placing)."""
        a = int(self.ball_qadr[i])
        self.data.qpos[a:a + 3] = xyz
        self.data.qpos[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)

    def ball_on_floor(self, summary: ContactSummary | None = None) -> np.ndarray:
        s = self.contacts() if summary is None else summary
        return s.floor_contact

    def gripper_holds(self, role: str, summary: ContactSummary | None = None) -> int:
        """Index of the ball both fingers of ``role`` touch, or -1."""
        s = self.contacts() if summary is None else summary
        if not s.n_held:
            return -1
        k = self.roles.index(role)
        idx = np.flatnonzero(s.held_by == k)
        return int(idx[0]) if len(idx) else -1

    def robots_in_contact(self, summary: ContactSummary | None = None) -> bool:
        s = self.contacts() if summary is None else summary
        return s.robots_touch

    def robot_pairs_in_contact(self, summary: ContactSummary | None = None) -> tuple[tuple[int, int], ...]:
        """The pairs ``(i, j)``, ``i < j``, of robots (by index in :attr:`roles`) whose geoms touch."""
        s = self.contacts() if summary is None else summary
        return s.pairs()

    def warned(self) -> bool:
        """Whether MuJoCo raised any warning since the last reset (cheap: one view of the counters, kept)."""
        return bool(self._warning_counts.any())

    def warnings(self) -> list[str]:
        """Names of MuJoCo warnings raised since the last reset (``data.warning`` counters)."""
        n = self.data.warning.number
        if not n.any():
            return []
        return [f"{mujoco.mjtWarning(i).name} (x{int(k)})" for i, k in enumerate(n) if k]

    def finite_fast(self) -> bool:
        """Whether position and velocity are finite (one sum each: any NaN or inf poisons it)."""
        d = self.data
        return math.isfinite(float(d.qpos.sum()) + float(d.qvel.sum()))

    def finite(self) -> bool:
        d = self.data
        return bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all() and np.isfinite(d.qacc).all())
