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

from sortenv.mujoco.world import Layout

__all__ = ["BALL_PLACES", "ContactSummary", "Physics"]

ARM_JOINTS = ("shoulder_yaw", "shoulder_pitch", "elbow", "wrist")
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
FINGER_JOINTS = ("finger_left", "finger_right")
ACTUATORS = BASE_JOINTS + ARM_JOINTS + FINGER_JOINTS

#: where a ball can be; ``ball_places`` returns one code per ball.  ``lost`` (outside the
#: arena, under the floor or not finite) must never happen: ball conservation.
BALL_PLACES = ("table", "gripper", "bin", "floor", "lost")
TABLE, GRIPPER, BIN, FLOOR, LOST = range(5)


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
    """A geom of one robot touches a geom of the other."""
    n_held: int = 0
    """How many balls are held."""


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
        # per-geom lookup tables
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
        self._ball_v_idx = (self.ball_vadr[:, None] + np.arange(3)[None, :]).ravel()
        n = self.n_balls
        self._no_contacts = ContactSummary(np.full(n, -1), np.full(n, -1), np.zeros(n, bool), np.zeros(n, bool), False, 0)
        for a in (self._no_contacts.held_by, self._no_contacts.bin_contact, self._no_contacts.floor_contact,
                  self._no_contacts.table_contact):
            a.flags.writeable = False
        self.qadr = {r: np.array([m.joint(f"{r}/{j}").qposadr[0] for j in BASE_JOINTS + ARM_JOINTS + FINGER_JOINTS])
                     for r in self.roles}
        self.vadr = {r: np.array([m.joint(f"{r}/{j}").dofadr[0] for j in BASE_JOINTS + ARM_JOINTS + FINGER_JOINTS])
                     for r in self.roles}
        self.act = {r: np.array([m.actuator(f"{r}/{a}").id for a in ACTUATORS]) for r in self.roles}
        self.grasp_site = {r: m.site(f"{r}/grasp").id for r in self.roles}
        self.bin_center = np.asarray(layout.bin_center, dtype=float)
        self._table_half = np.asarray(layout.table_half) + 0.005
        self._bin_center_t = [tuple(c) for c in layout.bin_center]
        self._bin_half_t = tuple(layout.bin_half)
        #: a ball centre below the rim inside a bin's walls is held up by that bin (or by balls resting in it)
        self._rim = layout.bin_wall_height
        self._table_z = layout.table_top + 0.5 * layout.ball_radius
        self.bin_half = np.asarray(layout.bin_half, dtype=float)

    # --- robots ----------------------------------------------------------------------
    def base_pose(self, role: str) -> np.ndarray:
        """``(x, y, yaw)`` of the robot's base."""
        return self.data.qpos[self.qadr[role][:3]]

    def arm_q(self, role: str) -> np.ndarray:
        return self.data.qpos[self.qadr[role][3:7]]

    def finger_q(self, role: str) -> np.ndarray:
        return self.data.qpos[self.qadr[role][7:9]]

    def grasp_pos(self, role: str) -> np.ndarray:
        """World position of the point between the fingertips."""
        return self.data.site_xpos[self.grasp_site[role]]

    # --- balls -----------------------------------------------------------------------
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
                                  np.array(table_contact), robots_touch, n_held)
        return ContactSummary(np.array(held_by), np.array(bin_contact), np.array(floor_contact),
                              np.array(table_contact), robots_touch, 0)

    def inside_bin(self, pos: np.ndarray | None = None) -> np.ndarray:
        """Index of the bin whose footprint (inside its walls, below the rim + 0.6 m) holds each ball, or -1."""
        p = self.ball_pos() if pos is None else pos
        ok = (np.abs(p[:, None, :2] - self.bin_center[None]) < self.bin_half).all(axis=2) & (p[:, 2:3] < 0.75)
        return np.where(ok.any(axis=1), ok.argmax(axis=1), -1)

    def on_table(self, pos: np.ndarray | None = None) -> np.ndarray:
        """Ball centre over the table top and not below it (resting or rolling on it)."""
        p = self.ball_pos() if pos is None else pos
        return (np.abs(p[:, :2]) < self._table_half).all(axis=1) & (p[:, 2] > self._table_z)

    def ball_places(self, summary: ContactSummary | None = None, pos: np.ndarray | None = None,
                    inside: np.ndarray | None = None) -> np.ndarray:
        """One :data:`BALL_PLACES` code per ball: held (both fingers touch it) before bin before
        table; anything else inside the arena is on (or falling to) the floor; outside, lost."""
        s = self.contacts() if summary is None else summary
        p = self.ball_pos() if pos is None else pos
        inside = self.inside_bin(p) if inside is None else inside
        place = np.where(inside >= 0, BIN, np.where(self.on_table(p), TABLE, FLOOR))
        place[s.held_by >= 0] = GRIPPER
        # NaN compares False, so a non-finite ball fails the "inside the arena" test too
        ok = (np.abs(p[:, :2]) <= self.layout.arena).all(axis=1) & (p[:, 2] >= 0.0) & (p[:, 2] <= 2.0)
        place[~ok] = LOST
        return place

    def classify_ball(self, i: int, summary: ContactSummary) -> tuple[int, int, int]:
        """``(place, bin footprint or -1, bin it rests in or -1)`` of ball ``i`` -- the scalar path
        of :meth:`ball_places`, :meth:`inside_bin` and :meth:`ball_in_bin` for the few awake balls."""
        q, v = self.data.qpos, self.data.qvel
        a = int(self.ball_qadr[i])
        x, y, z = float(q[a]), float(q[a + 1]), float(q[a + 2])
        lay = self.layout
        if not (abs(x) <= lay.arena and abs(y) <= lay.arena and 0.0 <= z <= 2.0):
            return LOST, -1, -1
        inside = -1
        hx, hy = self._bin_half_t
        for b, (cx, cy) in enumerate(self._bin_center_t):
            if abs(x - cx) < hx and abs(y - cy) < hy and z < 0.75:
                inside = b
                break
        held = summary.held_by[i] >= 0
        if held:
            place = GRIPPER
        elif inside >= 0:
            place = BIN
        elif abs(x) < self._table_half[0] and abs(y) < self._table_half[1] and z > self._table_z:
            place = TABLE
        else:
            place = FLOOR
        rest = -1
        if inside >= 0 and not held and (summary.bin_contact[i] == inside or z < self._rim):
            d = int(self.ball_vadr[i])
            if float(v[d]) ** 2 + float(v[d + 1]) ** 2 + float(v[d + 2]) ** 2 < 0.09:
                rest = inside
        return place, inside, rest

    def ball_speed(self) -> np.ndarray:
        v = self.data.qvel[self._ball_v_idx].reshape(self.n_balls, 3)
        return np.sqrt(np.einsum("ij,ij->i", v, v))

    def ball_in_bin(self, summary: ContactSummary | None = None, inside: np.ndarray | None = None) -> np.ndarray:
        """Bin index of each ball *resting* in a bin: slow, not held, inside the bin's walls and either
        touching that bin's geoms or below its rim (stacked on balls resting in it), else -1."""
        s = self.contacts() if summary is None else summary
        inside = self.inside_bin() if inside is None else inside
        low = self.ball_pos()[:, 2] < self._rim
        resting = (inside >= 0) & ((s.bin_contact == inside) | low) & (self.ball_speed() < 0.3)
        return np.where(resting & (s.held_by < 0), inside, -1)

    def ball_on_floor(self, summary: ContactSummary | None = None) -> np.ndarray:
        s = self.contacts() if summary is None else summary
        return s.floor_contact

    def gripper_holds(self, role: str, summary: ContactSummary | None = None) -> int:
        """Index of the ball both fingers of ``role`` touch, or -1."""
        s = self.contacts() if summary is None else summary
        k = self.roles.index(role)
        idx = np.flatnonzero(s.held_by == k)
        return int(idx[0]) if len(idx) else -1

    def robots_in_contact(self, summary: ContactSummary | None = None) -> bool:
        s = self.contacts() if summary is None else summary
        return s.robots_touch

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
