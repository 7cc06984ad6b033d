"""The camera observer: the other robot and the table read from the watcher's head camera, in pixels.

In the paper the learner watches the expert through a camera and segments colors (CMVision).  Here
the watching robot's ``head`` camera (``assets/robot.xml``, on a mast, wide: a TurtleBot 2's Kinect)
renders one RGB-D frame per reading (:class:`RGBDCamera`: color and depth from one draw), and
:class:`CameraObserver` reads from that frame alone, plus the watcher's own joints (its camera's
pose and where its own hand is):

* **color classes** as CMVision's: a pixel's chromaticity ``rgb / (r + g + b)`` (shading scales a
  color, it keeps its chromaticity) is matched to the nearest reference color if it is saturated
  enough and near enough; the references are the balls' colors and the other robot's two markers
  (:mod:`sortenv.mujoco.scene`), and every other colored surface of the scene as a reject class
  (the table, the decks, the watcher's own markers), all read from the model's colors;
* **geometry**: each pixel's depth gives its 3-D point (the camera's pose and field of view);
* the other's **location**: the centroid of its base-marker points, the nearest parking place;
* its **arm**: extended when its hand-marker points' centroid lies more than
  :data:`~sortenv.mujoco.observer.EXTENDED_TOL` from where a retracted hand would be (its distance from
  the base's vertical axis and its height: the watcher's own hand at home, the robots being one model;
  a robot turning in place turns its hand with it), else retracted;
  a robot away from every parking place drives, and drives with its arm retracted;
* what it **holds**: the color with the most ball points within :data:`HOLD_RADIUS` of its grasp
  point (its hand markers' centroid plus the hand's length, down the arm when extended);
* **balls left** per color: ball points on the table top (inside its rectangle, below one ball
  diameter above it) away from both hands, counted by area: a sphere of radius ``r`` seen from
  distance ``z`` covers ``pi (f r / z)^2`` pixels whatever the direction, so each pixel counts
  ``(z / f)^2 / (pi r^2)`` balls;
* its **last action**: the action whose intended effect (:class:`~sortenv.task.Task`) turns its
  previous reading into this one; with no change, the last one still (it is busy with its next skill,
  whose effect has not shown yet; a wait or a failed skill is misread so).

What the camera does not see, the reading keeps from the frame before (a hidden marker, a table
hidden behind an arm).  The other robot's steps to go en route and the arms' lock are not seen
(as with :class:`~sortenv.mujoco.observer.SensorNoise` they come from the drive and the events).
``benchmarks/camera_observer.py`` calibrates it: each field's confusion against the physics truth.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from sortenv.mujoco.observer import EXTENDED_TOL
from sortenv.mujoco.scene import MARKER_RGB, ball_rgb
from sortenv.mujoco.skills import to_base, to_world
from sortenv.task import EXTENDED, RETRACTED

__all__ = ["FIELDS", "HOLD_RADIUS", "CameraObserver", "CameraReading", "Palette", "RGBDCamera", "confusion", "explain",
           "noise_rates", "watch_episode"]

#: metres from the grasp point within which a ball point counts as held
HOLD_RADIUS = 0.05
#: chromaticity distance within which a pixel takes a reference color's class
MAX_CHROMA_DIST = 0.1
#: least saturation ``(max - min) / max`` of a pixel that gets a class (the floor, the sky, white, black have less)
MIN_SATURATION = 0.45
#: least brightness (0-255 max channel) of a pixel that gets a class
MIN_VALUE = 40
#: metres a parked robot may stand from its parking place
PARKED_TOL = 0.15


class RGBDCamera:
    """Color and depth of one named camera, from one draw (``MUJOCO_GL`` as for every renderer)."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int):
        if not (isinstance(width, int) and isinstance(height, int) and 0 < width <= model.vis.global_.offwidth
                and 0 < height <= model.vis.global_.offheight):
            raise ValueError(f"camera frame {width}x{height} is invalid: positive, at most the model's offscreen "
                             f"buffer {model.vis.global_.offwidth}x{model.vis.global_.offheight}")
        self.model, self.width, self.height = model, width, height
        self.cam = mujoco.MjvCamera()
        self.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.cam.fixedcamid = model.camera(camera).id
        self.opt, self.pert = mujoco.MjvOption(), mujoco.MjvPerturb()
        self.scene = mujoco.MjvScene(model, maxgeom=1000)
        self.gl = mujoco.GLContext(width, height)
        self.gl.make_current()
        self.ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.ctx)
        self.ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)
        extent = model.stat.extent
        near, far = np.float32(model.vis.map.znear * extent), np.float32(model.vis.map.zfar * extent)
        c = -(far + near) / (far - near)
        self._c, self._d = np.float32(-0.5) * c - np.float32(0.5), np.float32(-0.5) * (-(2 * far * near) / (far - near))

    def frame(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """``(rgb (H, W, 3) uint8, depth (H, W) metres along the optical axis)``, top row first."""
        self.gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self.opt, self.pert, self.cam, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        mujoco.mjr_render(self.rect, self.scene, self.ctx)
        mujoco.mjr_readPixels(self._rgb, self._depth, self.rect, self.ctx)
        depth = self._d / (self._depth.astype(np.float64) + self._c)  # reversed-Z depth buffer to metres
        return self._rgb[::-1].copy(), depth[::-1]

    def close(self) -> None:
        if self.ctx is not None:
            self.gl.make_current()
            self.ctx.free()
            self.ctx = None
            self.gl.free()


def _chroma(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1.0)


def _saturation(rgb: np.ndarray) -> np.ndarray:
    rgb = np.asarray(rgb, dtype=np.float64)
    mx = rgb.max(axis=-1)
    return (mx - rgb.min(axis=-1)) / np.maximum(mx, 1.0)


@dataclasses.dataclass(frozen=True)
class Palette:
    """Reference colors (0-255 RGB): ``targets`` get class ids ``0..len(targets)-1``, ``rejects`` none (-1)."""

    targets: tuple[tuple[int, int, int], ...]
    rejects: tuple[tuple[int, int, int], ...]

    def classify(self, rgb: np.ndarray) -> np.ndarray:
        """Class id of every pixel of ``rgb`` (..., 3): the nearest reference by chromaticity, -1 for a reject,
        an unsaturated or dark pixel, or one farther than :data:`MAX_CHROMA_DIST` from every reference."""
        refs = np.array(self.targets + self.rejects, dtype=np.float64)
        flat = rgb.reshape(-1, 3)
        out = np.full(len(flat), -1, dtype=np.int64)
        keep = np.flatnonzero((_saturation(flat) >= MIN_SATURATION) & (flat.max(axis=1) >= MIN_VALUE))
        if len(keep):
            ch = _chroma(flat[keep])
            d = ((ch[:, None, :] - _chroma(refs)[None, :, :]) ** 2).sum(axis=2)
            k = d.argmin(axis=1)
            ok = (d[np.arange(len(k)), k] <= MAX_CHROMA_DIST ** 2) & (k < len(self.targets))
            out[keep[ok]] = k[ok]
        return out.reshape(rgb.shape[:-1])


@dataclasses.dataclass(frozen=True)
class CameraReading:
    """One camera reading of the other robot and the table."""

    location: int
    arm: int
    held: int
    left: np.ndarray
    """Balls left on the table per color."""
    last_action: int | None
    seen: dict
    """Per part (``base``, ``hand``, ``table``): whether this frame showed it (else the value is the last seen)."""
    counted: np.ndarray
    """Balls on the table per color as this frame's pixels count them (``left`` tracks them through the
    takes and returns the camera sees, from the first frame's count)."""


def scene_palette(model: mujoco.MjModel, other: int, ball_colors: list[tuple[int, int, int]], markers) -> Palette:
    """Targets: the ball colors, then the other robot's base and hand marker; rejects: every other saturated color
    of the model's geoms and materials (the watcher's own markers among them)."""
    targets = [tuple(c) for c in ball_colors] + [tuple(markers[other][0]), tuple(markers[other][1])]
    seen = set(targets)
    rejects = []
    rgbas = [model.geom_rgba[g] if model.geom_matid[g] < 0 else model.mat_rgba[model.geom_matid[g]]
             for g in range(model.ngeom)]
    for c in rgbas:
        rgb = tuple(int(round(255 * v)) for v in c[:3])
        if rgb not in seen and _saturation(np.array(rgb)) >= 0.25:
            near_target = min(np.sum((_chroma(np.array(rgb)) - _chroma(np.array(t))) ** 2) for t in targets)
            if near_target > 1e-4:  # a darker shade of a target (a bin's wall) is that target's chromaticity
                rejects.append(rgb)
                seen.add(rgb)
    return Palette(targets=tuple(targets), rejects=tuple(rejects))


def explain(task, before: tuple[int, int, int], after: tuple[int, int, int]) -> int:
    """The action whose intended effect turns the robot reading ``before`` = ``(location, arm, held)`` into
    ``after``; noop when nothing changed (a wait, or a skill that failed by doing nothing)."""
    (l0, a0, h0), (l1, a1, h1) = before, after
    if h0 != task.NOTHING and h1 == task.NOTHING:
        return task.DROP
    if h0 == task.NOTHING and h1 != task.NOTHING:
        return task.CLOSE
    if a0 == EXTENDED and a1 == RETRACTED:
        return task.PICKUP
    if a0 == RETRACTED and a1 == EXTENDED:
        return task.EXTEND
    if l1 != l0:
        return task.GOTO_TABLE if l1 == task.TABLE else next(
            1 + b for b in range(task.n_colors) if task.bin_location(b) == l1) if l1 != task.HOME else task.NOOP
    return task.NOOP


class CameraObserver:
    """Reads the other robot's ``(location, arm, held)``, the balls left per color and its last action
    from the ``watcher``'s head camera (see the module docstring); ``sim`` is a two-robot
    :class:`~sortenv.mujoco.base.BallSortSim`.  Call :meth:`reset` after each env reset, :meth:`read` once
    per reading (one frame)."""

    def __init__(self, sim, watcher: str = "learner", *, width: int = 320, height: int = 240, camera: str = "head"):
        if len(sim.roles) != 2 or watcher not in sim.roles:
            raise ValueError(f"watcher={watcher!r} is invalid: one of the two robots {sim.roles} (the camera "
                             "observer needs a robot that watches another)")
        self.sim, self.phys, self.task, self.watcher = sim, sim.phys, sim.task, watcher
        self.other = sim.roles[1 - sim.roles.index(watcher)]
        self.camera_name = f"{watcher}/{camera}"
        self.cam = RGBDCamera(sim.model, self.camera_name, width, height)
        scene = sim.scene
        markers = scene.marker_rgb if scene is not None and scene.marker_rgb is not None else MARKER_RGB
        C = self.task.n_colors
        self.palette = scene_palette(sim.model, sim.roles.index(self.other), ball_rgb(scene, self.task.colors), markers)
        self.BASE, self.HAND = C, C + 1
        lay = self.phys.layout
        self.anchors = np.asarray(lay.anchors[self.other], dtype=float)
        self.table_top, self.table_half, self.r = lay.table_top, np.asarray(lay.table_half), lay.ball_radius
        self.reading: CameraReading | None = None

    # ----------------------------------------------------------------- the robot's own model
    def _hand_model(self) -> None:
        """The retracted hand-marker centroid and grasp point in the base frame, and the hand's length: the
        watcher's own, at home (the two robots are one model), read once per episode."""
        p, w = self.phys, self.watcher
        pose = p.base_pose(w).tolist()
        hand = np.mean([p.geom_pos(f"{w}/{g}") for g in ("wrist_visual", "palm_visual")], axis=0)
        self.retract_hand = to_base(pose, hand)
        self.retract_grasp = to_base(pose, p.grasp_pos(w))
        self.hand_len = float(np.linalg.norm(p.grasp_pos(w) - hand))

    def reset(self) -> CameraReading:
        """Start an episode: the first frame's reading (what it does not show: home, retracted, nothing held,
        the configured balls on the table)."""
        self._hand_model()
        t = self.task
        counts = np.asarray(self.sim.config.counts, dtype=np.int64)
        self.reading = CameraReading(t.HOME, RETRACTED, t.NOTHING, counts, None, {}, counts)
        own = self.sim._states[self.watcher]
        self._own_prev = (int(own[0]), int(own[2]))
        return self.read(first=True)

    # ----------------------------------------------------------------- one frame
    def points(self):
        """``(class id, world xyz, depth, (row, column))`` of every classified pixel of a new frame, and the
        focal length (px)."""
        rgb, depth = self.cam.frame(self.sim.data)
        pos, R, fovy = self.phys.camera_pose(self.camera_name)
        H, W = depth.shape
        f = (H / 2) / math.tan(math.radians(fovy) / 2)
        labels = self.palette.classify(rgb)
        v, u = np.nonzero(labels >= 0)
        z = depth[v, u]
        local = np.stack([(u + 0.5 - W / 2) / f * z, -(v + 0.5 - H / 2) / f * z, -z], axis=1)
        self.shape = (H, W)
        return labels[v, u], pos + local @ R.T, z, (v, u), f

    def read(self, first: bool = False) -> CameraReading:
        """A new reading from a new frame (the previous reading fills in what this frame does not show)."""
        prev = self.reading
        if prev is None:
            raise RuntimeError("CameraObserver.read() before reset(): call reset() after the env's reset")
        lab, xyz, z, vu, f = self.points()
        seen = {}
        loc, pose, seen["base"] = self._locate(xyz[lab == self.BASE], prev.location)
        arm, grasp, seen["hand"] = self._arm(xyz[lab == self.HAND], pose, prev.arm)
        held = self._held(lab, xyz, grasp) if seen["hand"] and grasp is not None else prev.held
        seen["table"] = self._table_in_view()
        counted = self._left(lab, xyz, z, vu, f, grasp) if seen["table"] else prev.counted
        before = (prev.location, prev.arm, prev.held)
        now = (loc, arm, held)
        # a change is the action that made it; no change: the last action still (the other is busy with its next
        # skill, whose effect has not shown yet)
        action = None if first else explain(self.task, before, now) if now != before else prev.last_action
        # an episode starts with every ball on the table (the task says how many): from there, tracked
        left = prev.left.copy() if first else self._track_left(prev, loc, held)
        self.reading = CameraReading(loc, arm, held, left, action, seen, counted)
        return self.reading

    def _track_left(self, prev: CameraReading, loc: int, held: int) -> np.ndarray:
        """Balls left: the last reading's, less a ball either robot was seen to take at the table (its hand
        empty before, holding now, at the table then or now), plus one it put back there (the rules of
        :class:`~sortenv.task.Task`); the watcher's own hand it reads from its own state."""
        t = self.task
        left = prev.left.copy()
        own = self.sim._states[self.watcher]
        own_now = (int(own[0]), int(own[2]))
        for (l0, h0), (l1, h1) in (((prev.location, prev.held), (loc, held)), (self._own_prev, own_now)):
            if t.TABLE in (l0, l1) and h0 == t.NOTHING and h1 != t.NOTHING:  # taken at the table, or seen as it left
                left[h1 - 1] -= 1
            elif l1 == t.TABLE and h0 != t.NOTHING and h1 == t.NOTHING:
                left[h0 - 1] += 1
        self._own_prev = own_now
        return np.clip(left, 0, np.asarray(self.sim.config.counts))

    def _locate(self, pts: np.ndarray, prev_loc: int):
        """Location and, parked, the parking pose; ``(loc, pose or None, seen)``."""
        if len(pts) < 4:
            return prev_loc, tuple(self.anchors[prev_loc]), False
        xy = pts[:, :2].mean(axis=0)
        d = np.hypot(*(self.anchors[:, :2] - xy).T)
        k = int(d.argmin())
        return k, (tuple(self.anchors[k]) if d[k] <= PARKED_TOL else None), True

    def _arm(self, pts: np.ndarray, pose, prev_arm: int):
        """``(arm, grasp point estimate or None, seen)``."""
        if pose is None:  # away from every parking place: driving, arm retracted
            return RETRACTED, None, len(pts) >= 3
        retracted_grasp = to_world(pose, self.retract_grasp)
        if len(pts) < 3:
            return prev_arm, (retracted_grasp if prev_arm == RETRACTED else None), False
        hand = pts.mean(axis=0)
        # yaw-free: the hand's distance from the base's vertical axis and its height (a robot turning in place
        # turns its retracted hand with it)
        rh = self.retract_hand
        off = math.hypot(math.hypot(hand[0] - pose[0], hand[1] - pose[1]) - math.hypot(rh[0], rh[1]), hand[2] - rh[2])
        if off > EXTENDED_TOL:  # reaching: the hand points down (skills.arm_ik)
            return EXTENDED, hand - np.array([0.0, 0.0, self.hand_len]), True
        yaw = math.atan2(hand[1] - pose[1], hand[0] - pose[0]) - math.atan2(rh[1], rh[0])  # the way it faces now
        return RETRACTED, to_world((pose[0], pose[1], yaw), self.retract_grasp), True

    def _held(self, lab, xyz, grasp) -> int:
        t = self.task
        near = (lab < t.n_colors) & (np.linalg.norm(xyz - grasp, axis=1) <= HOLD_RADIUS)
        if near.sum() < 3:
            return t.NOTHING
        return 1 + int(np.bincount(lab[near], minlength=t.n_colors).argmax())

    def _table_in_view(self) -> bool:
        """Whether every corner of the table top projects into the frame."""
        pos, R, fovy = self.phys.camera_pose(self.camera_name)
        H, W = self.shape
        f = (H / 2) / math.tan(math.radians(fovy) / 2)
        hx, hy = self.table_half
        corners = np.array([[sx * hx, sy * hy, self.table_top] for sx in (-1, 1) for sy in (-1, 1)])
        local = (corners - pos) @ R
        if np.any(local[:, 2] >= -0.05):
            return False
        u = W / 2 + f * local[:, 0] / -local[:, 2]
        v = H / 2 - f * local[:, 1] / -local[:, 2]
        return bool(np.all((u >= 0) & (u < W) & (v >= 0) & (v < H)))

    def _left(self, lab, xyz, z, vu, f, grasp) -> np.ndarray:
        """Balls on the table per color: the connected regions of each color's table pixels, each counting
        the balls its area makes (at least one)."""
        from scipy import ndimage

        C, r = self.task.n_colors, self.r
        on = ((lab < C) & (np.abs(xyz[:, 0]) <= self.table_half[0] + r) & (np.abs(xyz[:, 1]) <= self.table_half[1] + r)
              & (xyz[:, 2] >= self.table_top - 0.01) & (xyz[:, 2] <= self.table_top + 2 * r + 0.01))
        for g in (grasp, self.phys.grasp_pos(self.watcher)):
            if g is not None:
                on &= np.linalg.norm(xyz - g, axis=1) > HOLD_RADIUS
        w = (z[on] / f) ** 2 / (math.pi * r * r)
        out = np.zeros(C, dtype=np.int64)
        v, u = vu[0][on], vu[1][on]
        for c in range(C):
            k = lab[on] == c
            if not k.any():
                continue
            mask = np.zeros(self.shape, dtype=bool)
            mask[v[k], u[k]] = True
            regions, n = ndimage.label(mask)
            per = np.bincount(regions[v[k], u[k]], weights=w[k], minlength=n + 1)[1:]
            out[c] = int(np.maximum(1, np.rint(per)).sum())
        return out

    def close(self) -> None:
        self.cam.close()


#: the fields a camera reading is compared on with the physics truth, in order
FIELDS = ("location", "arm", "held", "left", "last_action")


def _truth(sim, other: str) -> dict:
    st, n = sim._states[other], sim.task.n_colors
    return {"location": int(st[0]), "arm": int(st[1]), "held": int(st[2]), "left": [int(v) for v in st[3:3 + n]],
            "last_action": sim.last_action[other]}


def _reading(r: CameraReading) -> dict:
    return {"location": r.location, "arm": r.arm, "held": r.held, "left": r.left.tolist(),
            "last_action": r.last_action, "counted": r.counted.tolist()}


def watch_episode(env, observer: CameraObserver, *, seed: int, policy, max_steps: int = 400) -> list[dict]:
    """One episode of the two-robot skills env ``env`` (whose sim ``observer`` watches) played by
    ``policy(agent, obs) -> action``; per step after the first, ``{"truth": ..., "read": ...}`` with the
    physics truth (the noise-free observer's reading of the other robot, its last finished skill) and
    the camera's reading of each of :data:`FIELDS`."""
    obs, _ = env.reset(seed=seed)
    observer.reset()
    out = []
    for _ in range(max_steps):
        obs, _, _, _, _ = env.step({a: policy(a, obs[a]) for a in env.agents})
        if not env.agents:
            break
        r = observer.read()
        out.append({"truth": _truth(env.sim, observer.other), "read": _reading(r)})
    return out


def confusion(frames: list[dict], field: str, radix: int) -> np.ndarray:
    """``M[truth, read]`` counts of ``field`` over ``frames`` of :func:`watch_episode` (``left``: every color's
    count; ``last_action``: frames where the truth has one; ``counted``: the per-frame pixel count)."""
    M = np.zeros((radix, radix), dtype=np.int64)
    for fr in frames:
        t, r = fr["truth"]["left" if field == "counted" else field], fr["read"][field]
        if t is None or r is None:
            continue
        for a, b in (zip(t, r) if isinstance(t, list) else [(t, r)]):
            M[a, min(b, radix - 1)] += 1
    return M


def noise_rates(frames: list[dict]) -> dict:
    """The demonstration noise model of these readings (:class:`solvers.demos.DemoNoise`'s fields): the share of
    frames whose robot state (location, arm, held, balls left) is misread, and whose last action is."""
    state = [any(f["truth"][k] != f["read"][k] for k in ("location", "arm", "held", "left")) for f in frames]
    acts = [f["truth"]["last_action"] != f["read"]["last_action"] for f in frames
            if f["truth"]["last_action"] is not None and f["read"]["last_action"] is not None]
    return {"p_state": float(np.mean(state)) if state else 0.0, "p_action": float(np.mean(acts)) if acts else 0.0}
