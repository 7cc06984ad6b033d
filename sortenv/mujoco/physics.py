"""Named questions about the MuJoCo world (dm_control's ``Physics`` idea), read from contacts.

:class:`Physics` wraps one ``MjModel``/``MjData`` pair and its :class:`~sortenv.mujoco.world.Layout`.
:meth:`Physics.contacts` summarises ``data.contact`` once per control step into a
:class:`ContactSummary`; every event the envs report (a ball resting in a bin, a ball on the
floor, a gripper holding a ball, the two robots touching) is read from that summary, never
from what a script intended.
"""

from __future__ import annotations

import dataclasses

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
        self.qadr = {r: np.array([m.joint(f"{r}/{j}").qposadr[0] for j in BASE_JOINTS + ARM_JOINTS + FINGER_JOINTS])
                     for r in self.roles}
        self.vadr = {r: np.array([m.joint(f"{r}/{j}").dofadr[0] for j in BASE_JOINTS + ARM_JOINTS + FINGER_JOINTS])
                     for r in self.roles}
        self.act = {r: np.array([m.actuator(f"{r}/{a}").id for a in ACTUATORS]) for r in self.roles}
        self.grasp_site = {r: m.site(f"{r}/grasp").id for r in self.roles}
        self.bin_center = np.asarray(layout.bin_center, dtype=float)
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
        d = self.data
        n, R = self.n_balls, len(self.roles)
        held_by = np.full(n, -1, dtype=np.int64)
        bin_contact = np.full(n, -1, dtype=np.int64)
        floor_contact = np.zeros(n, dtype=bool)
        table_contact = np.zeros(n, dtype=bool)
        robots_touch = False
        if d.ncon:
            g = d.contact.geom[: d.ncon]
            g1, g2 = g[:, 0], g[:, 1]
            r1, r2 = self.geom_robot[g1], self.geom_robot[g2]
            robots_touch = bool(np.any((r1 >= 0) & (r2 >= 0) & (r1 != r2)))
            b1, b2 = self.geom_ball[g1], self.geom_ball[g2]
            for ball, other in ((b1, g2), (b2, g1)):
                sel = ball >= 0
                if not sel.any():
                    continue
                bi, og = ball[sel], other[sel]
                floor_contact[bi[og == self.floor_geom]] = True
                table_contact[bi[og == self.table_geom]] = True
                ob = self.geom_bin[og]
                bin_contact[bi[ob >= 0]] = ob[ob >= 0]
                of = self.geom_finger[og]
                if (of >= 0).any():
                    touch = np.zeros((n, 2 * R), dtype=bool)
                    touch[bi[of >= 0], of[of >= 0]] = True
                    for k in range(R):
                        both = touch[:, 2 * k] & touch[:, 2 * k + 1]
                        held_by[both] = k
        return ContactSummary(held_by, bin_contact, floor_contact, table_contact, robots_touch)

    def inside_bin(self, pos: np.ndarray | None = None) -> np.ndarray:
        """Index of the bin whose footprint (inside its walls, below the rim + 0.6 m) holds each ball, or -1."""
        p = self.ball_pos() if pos is None else pos
        out = np.full(len(p), -1, dtype=np.int64)
        for b, (cx, cy) in enumerate(self.bin_center):
            ok = (np.abs(p[:, 0] - cx) < self.bin_half[0]) & (np.abs(p[:, 1] - cy) < self.bin_half[1]) & (p[:, 2] < 0.75)
            out[ok] = b
        return out

    def on_table(self, pos: np.ndarray | None = None) -> np.ndarray:
        """Ball centre over the table top and not below it (resting or rolling on it)."""
        p = self.ball_pos() if pos is None else pos
        lay = self.layout
        return ((np.abs(p[:, 0]) < lay.table_half[0] + 0.005) & (np.abs(p[:, 1]) < lay.table_half[1] + 0.005)
                & (p[:, 2] > lay.table_top + 0.5 * lay.ball_radius))

    def ball_places(self, summary: ContactSummary | None = None) -> np.ndarray:
        """One :data:`BALL_PLACES` code per ball: held (both fingers touch it) before bin before
        table; anything else inside the arena is on (or falling to) the floor; outside, lost."""
        s = self.contacts() if summary is None else summary
        p = self.ball_pos()
        lay = self.layout
        place = np.full(self.n_balls, FLOOR, dtype=np.int64)
        place[self.on_table(p)] = TABLE
        place[self.inside_bin(p) >= 0] = BIN
        place[s.held_by >= 0] = GRIPPER
        lost = (~np.all(np.isfinite(p), axis=1) | (np.abs(p[:, 0]) > lay.arena) | (np.abs(p[:, 1]) > lay.arena)
                | (p[:, 2] < 0.0) | (p[:, 2] > 2.0))
        place[lost] = LOST
        return place

    def ball_in_bin(self, summary: ContactSummary | None = None) -> np.ndarray:
        """Bin index of each ball *resting* in a bin (touching that bin's geoms or, stacked, inside
        its footprint and touching nothing but other balls, slowly), else -1."""
        s = self.contacts() if summary is None else summary
        inside = self.inside_bin()
        speed = np.linalg.norm(self.data.qvel[self.ball_vadr[:, None] + np.arange(3)[None, :]], axis=1)
        resting = (s.bin_contact >= 0) & (s.bin_contact == inside) & (speed < 0.3)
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

    def finite(self) -> bool:
        d = self.data
        return bool(np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all() and np.isfinite(d.qacc).all())
