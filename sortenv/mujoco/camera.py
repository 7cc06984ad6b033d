"""The camera observer: the other robot and the table read from the watcher's mast cameras, in pixels.

In the paper the learner watches the expert through a camera and segments colors (CMVision).  Here
the watching robot's cameras on its mast (``assets/robot.xml``: ``head``, wide, a TurtleBot 2's Kinect,
and ``head_left`` / ``head_right`` beside it, turned 120 degrees, so that the three see all around)
render one RGB-D frame each per reading (:class:`RGBDCamera`: color and depth from one draw), and
:class:`CameraObserver` reads from those frames alone, plus the watcher's own joints (its cameras' poses,
where its own hand is, what it holds itself) and its own clock:

* **color classes** as CMVision's: a pixel's chromaticity ``rgb / (r + g + b)`` (shading scales a
  color, it keeps its chromaticity) is matched to the nearest reference color if it is saturated
  enough and near enough; the references are the balls' colors and the other robot's two markers
  (:mod:`sortenv.mujoco.scene`), and every other colored surface of the scene as a reject class
  (the table, the decks, the watcher's own markers), all read from the model's colors;
* **geometry**: each pixel's depth gives its 3-D point (the camera's pose and field of view); the
  cameras' points make one cloud, so a part one camera does not see another may;
* the other's **location**: the centre of its round base marker (the smallest circle around the points of
  its top face: a centroid leans towards the camera), the nearest parking place;
* its **arm**: extended when its hand marker's centroid lies more than :data:`ARM_TOL` from where a
  retracted hand would be, yaw-free (its distance from the base's vertical axis and its height, the
  watcher's own hand at home, the robots being one model: a robot turning in place turns its hand with
  it), or, lowered a little (:data:`ARM_TOL_TURN`), in the parking place's frame (a reach turned
  sideways); a robot away from every parking place drives, and drives with its arm retracted;
* what it **holds**: the color of the ball points around its grasp point (the hand points down: its
  marker's centroid less the hand's length), their centroid at it (:data:`HELD_TOL`) and its two light-grey
  fingers closed on it (:meth:`CameraObserver._finger_width`: a ball let go on the table stays between the
  open fingers); the task's rules decide what may change: a ball is taken only where a ``close`` can take
  one, and a robot that drives does not drop what it holds (one at a parking place but turned away from its
  heading, its arm retracted, drives: it turns in place as a drive starts and ends);
* **balls left** per color: tracked from the start through the takes and returns it sees (and the
  watcher's own); ``counted`` is one frame's count, the ball points on the table top by area (a sphere
  of radius ``r`` seen from distance ``z`` covers ``pi (f r / z)^2`` pixels whatever the direction);
* its **last action**, as the physics reports it (the last skill it *finished*): the action whose intended
  effect (:func:`explain`, the rules of :class:`~sortenv.task.Task`) turns its reading at its last seen
  finish into this one, once this frame shows the skill's end (a drive parked at its destination and
  turned as it parks, an extend at a reach's end, a pickup or a drop's return settled in the carrying
  pose, a close or a drop-in-place at once; an extend holding a ball away from the table, which a drop
  from the carrying pose passes through, a reading later, when that reading tells which it was);
  ``noop`` once it has stood still for a noop's duration since (its own clock and
  :attr:`~sortenv.task.Task.durations`).  The camera sees a skill end only as a frame shows it, one
  frame per step: a frame in a skill's last settling (a drive's final turn into its heading, a
  pickup's joints converging on the carrying pose with the hand already there) looks like its end, and
  the benchmark measures what that costs.

What no camera sees, the reading keeps from the frame before (``seen`` says which parts were seen).
The other robot's steps to go en route and the arms' lock are not seen (as with
:class:`~sortenv.mujoco.observer.SensorNoise` they come from the drive and the events).
``benchmarks/camera_observer.py`` calibrates it: each field's confusion against the physics truth.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from sortenv.mujoco.observer import EXTENDED_TOL
from sortenv.mujoco.scene import HEAD_CAMERAS, MARKER_RGB, ball_rgb
from sortenv.mujoco.skills import PRE_GRASP, REACH_AWAY, SHOULDER, to_base, wrap
from sortenv.task import EXTENDED, RETRACTED

__all__ = ["CAMERAS", "FIELDS", "HOLD_RADIUS", "CameraObserver", "CameraReading", "Palette", "RGBDCamera", "confusion",
           "enclosing_center", "explain", "noise_rates", "watch_episode"]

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
#: metres from the grasp point within which the centroid of the ball points near it lies when the hand holds the ball
HELD_TOL = 0.03
#: metres above or below the base marker's top face within which its points count for the base's centre
DECK_BAND = 0.003
#: metres from its destination's parking place within which a driving robot has arrived (its drive is over)
ARRIVED_TOL = 0.025
#: radians from its parking place's heading within which an arrived robot is parked (its drive is over)
YAW_TOL = 0.04
#: radians from its parking place's heading beyond which a robot at a parking place, its arm retracted, is turning in
#: place, driving (a drive turns towards its destination first and ends turning into its heading): it keeps its ball
TURNING_TOL = 0.25
#: metres the base centre (the hand: twice that) may move between two readings of a robot at rest
REST_TOL = 0.02
#: metres from the retracted pose beyond which the hand marker's centroid reads as extended: the grasp point's
#: :data:`EXTENDED_TOL` less the 6 mm by which the centroid of the hand faces the camera sees stays nearer
#: (measured on the default scene's short reaches, where the two part)
ARM_TOL = EXTENDED_TOL - 0.006
#: metres of yaw-free offset from which a hand also reads extended when its offset in the parking place's frame
#: exceeds :data:`ARM_TOL` (a retracted hand, the base turning in place, stays within 1.2 cm yaw-free)
ARM_TOL_TURN = 0.022
#: metres below and above an extend's end height within which the hand's grasp point has reached it
REACH_TOL = (0.01, 0.015)
#: metres from the retracted pose within which the hand marker's centroid has settled (a pickup, or a drop's
#: return, is over; the arm reads retracted from :data:`ARM_TOL` in)
SETTLED_TOL = 0.017
#: metres across the other robot's fingers (outer faces) at most when closed on a ball: closed they measure
#: 6-7.5 cm, open 9-10.5 cm (the default scene's frames)
FINGER_CLOSED = 0.083
#: metres across the fingers below which one finger hid the other (closed on a ball they measure 6 cm and more)
FINGER_SEEN = 0.05
#: metres from the grasp point within which light-grey points are the fingers
FINGER_RADIUS = 0.07
#: most saturation of a finger pixel (the fingers are light grey)
FINGER_SATURATION = 0.15
#: least brightness (0-255 max channel) of a finger pixel
FINGER_VALUE = 120
#: the watcher's cameras read by default: its head and the two beside it on the mast, turned 120 degrees
CAMERAS = tuple(name for name, _ in HEAD_CAMERAS)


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


def enclosing_center(xy: np.ndarray, iterations: int = 200) -> np.ndarray:
    """Centre of the smallest circle around the points ``xy`` (N, 2) (Badoiu and Clarkson's iteration: step
    towards the farthest point by ``1 / (i + 2)``; within a few millimetres of it on a deck's pixels)."""
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or not len(xy):
        raise ValueError(f"xy of shape {xy.shape} is invalid: (N, 2) points, N >= 1")
    c = xy.mean(axis=0)
    for i in range(iterations):
        far = xy[np.argmax(((xy - c) ** 2).sum(axis=1))]
        c = c + (far - c) / (i + 2)
    return c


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



def _project(point: np.ndarray, pos: np.ndarray, R: np.ndarray, f: float, shape: tuple[int, int]):
    """``(u, v, depth)`` of world ``point`` in the image of a camera at ``pos`` with axes ``R`` (columns) and
    focal length ``f`` pixels, ``shape`` ``(H, W)``; None when it lies less than 5 cm in front of the camera."""
    loc = (point - pos) @ R
    if loc[2] >= -0.05:
        return None
    zc = -loc[2]
    H, W = shape
    return W / 2 + f * loc[0] / zc, H / 2 - f * loc[1] / zc, zc

class CameraObserver:
    """Reads the other robot's ``(location, arm, held)``, the balls left per color and its last action
    from the ``watcher``'s mast cameras (see the module docstring); ``sim`` is a two-robot
    :class:`~sortenv.mujoco.base.BallSortSim`.  ``cameras``: the watcher's cameras read at every reading (its
    own named cameras, ``<watcher>/<name>``), the first also counting the balls on the table.  Call
    :meth:`reset` after each env reset, :meth:`read` once per reading (one frame per camera)."""

    def __init__(self, sim, watcher: str = "learner", *, width: int = 320, height: int = 240,
                 cameras: tuple[str, ...] = CAMERAS):
        if len(sim.roles) != 2 or watcher not in sim.roles:
            raise ValueError(f"watcher={watcher!r} is invalid: one of the two robots {sim.roles} (the camera "
                             "observer needs a robot that watches another)")
        names = [sim.model.camera(i).name for i in range(sim.model.ncam)]
        if (isinstance(cameras, str) or not isinstance(cameras, (tuple, list)) or not cameras
                or any(f"{watcher}/{c}" not in names for c in cameras) or len(set(cameras)) != len(cameras)):
            own = sorted(n.split("/", 1)[1] for n in names if n.startswith(f"{watcher}/"))
            raise ValueError(f"cameras={cameras!r} is invalid: a non-empty tuple of distinct cameras of the "
                             f"watcher {watcher!r}: {own}")
        self.sim, self.phys, self.task, self.watcher = sim, sim.phys, sim.task, watcher
        self.other = sim.roles[1 - sim.roles.index(watcher)]
        self.camera_names = tuple(f"{watcher}/{c}" for c in cameras)
        self.camera_name = self.camera_names[0]
        self.cams: list[RGBDCamera] = []
        try:
            for name in self.camera_names:
                self.cams.append(RGBDCamera(sim.model, name, width, height))
        except Exception:
            self.close()
            raise
        self.cam = self.cams[0]
        self._frames: dict[int, tuple] = {}
        scene = sim.scene
        markers = scene.marker_rgb if scene is not None and scene.marker_rgb is not None else MARKER_RGB
        C = self.task.n_colors
        self.palette = scene_palette(sim.model, sim.roles.index(self.other), ball_rgb(scene, self.task.colors), markers)
        self.BASE, self.HAND = C, C + 1
        lay = self.phys.layout
        self.anchors = np.asarray(lay.anchors[self.other], dtype=float)
        self.table_top, self.table_half, self.r = lay.table_top, np.asarray(lay.table_half), lay.ball_radius
        deck = sim.model.geom(f"{watcher}/deck_high")
        self.deck_top = float(self.phys.geom_pos(f"{watcher}/deck_high")[2] + deck.size[1])
        self.noop_time = float(self.task.durations[self.task.NOOP])
        self.reading: CameraReading | None = None

    # ----------------------------------------------------------------- the robot's own model
    def _hand_model(self) -> None:
        """The retracted hand-marker centroid in the base frame, and the hand's length (its marker centroid to its
        grasp point, straight down: the hand points down retracted and in every reach, :func:`~.skills.arm_ik`):
        the watcher's own, at home (the two robots are one model), read once per episode."""
        p, w = self.phys, self.watcher
        pose = p.base_pose(w).tolist()
        hand = np.mean([p.geom_pos(f"{w}/{g}") for g in ("wrist_visual", "palm_visual")], axis=0)
        self.retract_hand = to_base(pose, hand)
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
        self._rest = None  # (reading, time, base centre, hand centroid) when its last skill was seen to end
        self._deferred = None  # (reading, time, centre, hand) of an extend held back a reading
        self._center, self._hand = None, None
        return self.read(first=True)

    # ----------------------------------------------------------------- one frame
    def _camera_points(self, k: int):
        """``(class id, world xyz, depth, (row, column))`` of every classified pixel of camera ``k``'s new frame, and
        its focal length (px)."""
        rgb, depth = self.cams[k].frame(self.sim.data)
        pos, R, fovy = self.phys.camera_pose(self.camera_names[k])
        H, W = depth.shape
        f = (H / 2) / math.tan(math.radians(fovy) / 2)
        labels = self.palette.classify(rgb)
        v, u = np.nonzero(labels >= 0)
        z = depth[v, u]
        local = np.stack([(u + 0.5 - W / 2) / f * z, -(v + 0.5 - H / 2) / f * z, -z], axis=1)
        self.shape = (H, W)
        self._frames[k] = (rgb, depth, pos, R, f)
        return labels[v, u], pos + local @ R.T, z, (v, u), f

    def _in_sight(self, point: np.ndarray) -> bool:
        """Whether some camera sees ``point`` with nothing in front of it (its pixel's depth, the nearest of the
        3x3 around it, no nearer than ``point`` less one and a half ball radii: a ball held there would show)."""
        for _rgb, depth, pos, R, f in self._frames.values():
            H, W = depth.shape
            seen = _project(point, pos, R, f, depth.shape)
            if seen is None:
                continue
            u, v, zc = int(seen[0]), int(seen[1]), seen[2]
            if 1 <= u < W - 1 and 1 <= v < H - 1 and depth[v - 1:v + 2, u - 1:u + 2].min() >= zc - 1.5 * self.r:
                return True
        return False

    def _finger_width(self, grasp: np.ndarray, center: np.ndarray) -> float | None:
        """Metres between the outer faces of the other robot's two fingers, across its hand (horizontal, square to
        the arm): the widest any camera sees of the light-grey, unsaturated points (:data:`FINGER_SATURATION`,
        :data:`FINGER_VALUE`) within :data:`FINGER_RADIUS` of the grasp point and above the table top (a finger
        hidden in one view only narrows it there); None when no camera sees three such points."""
        radial = grasp[:2] - center[:2]
        n = float(np.hypot(*radial))
        if n < 1e-6:
            return None
        side = np.array([-radial[1], radial[0]]) / n
        best = None
        for rgb, depth, pos, R, f in self._frames.values():
            H, W = depth.shape
            seen = _project(grasp, pos, R, f, depth.shape)
            if seen is None:
                continue
            uc, vc, zc = seen
            half = int(math.ceil(f * FINGER_RADIUS / max(zc - FINGER_RADIUS, 0.05))) + 1
            u0, u1 = max(0, int(uc) - half), min(W, int(uc) + half + 1)
            v0, v1 = max(0, int(vc) - half), min(H, int(vc) + half + 1)
            if u0 >= u1 or v0 >= v1:
                continue
            v, u = np.mgrid[v0:v1, u0:u1]
            z = depth[v0:v1, u0:u1]
            local = np.stack([(u + 0.5 - W / 2) / f * z, -(v + 0.5 - H / 2) / f * z, -z], axis=-1).reshape(-1, 3)
            xyz = pos + local @ R.T
            c = rgb[v0:v1, u0:u1].reshape(-1, 3)
            pick = ((_saturation(c) < FINGER_SATURATION) & (c.max(axis=1) >= FINGER_VALUE)
                    & (np.linalg.norm(xyz - grasp, axis=1) <= FINGER_RADIUS) & (xyz[:, 2] > self.table_top + 0.004))
            if pick.sum() >= 3:
                across = (xyz[pick, :2] - grasp[:2]) @ side
                w = float(across.max() - across.min())
                best = w if best is None else max(best, w)
        return best

    def points(self):
        """The classified pixels of camera 0's new frame as :meth:`_camera_points` gives them (for the table
        count), and ``(class id, world xyz)`` of every camera's classified pixels, merged (one cloud of points)."""
        per = [self._camera_points(k) for k in range(len(self.cams))]
        lab = np.concatenate([p[0] for p in per])
        xyz = np.concatenate([p[1] for p in per]) if per else np.zeros((0, 3))
        return per, lab, xyz

    def read(self, first: bool = False) -> CameraReading:
        """A new reading from a new frame of each camera (what none of them shows is kept from the reading
        before, the task's rules deciding what may change; see the module docstring)."""
        prev = self.reading
        if prev is None:
            raise RuntimeError("CameraObserver.read() before reset(): call reset() after the env's reset")
        per, lab, xyz = self.points()
        seen = {}
        loc, center, parked, seen["base"] = self._locate(xyz[lab == self.BASE], prev.location)
        arm, grasp, seen["hand"] = self._arm(xyz[lab == self.HAND], center, parked, prev.arm)
        # one skill at a time (the task's rules): a robot that drives holds on to what it holds, and one turned away
        # from its parking place's heading, its arm retracted, drives (turning in place as a drive starts or ends)
        driving = parked is False or (arm == RETRACTED and seen["base"] and seen["hand"]
                                      and not self._turned(loc, center, TURNING_TOL))
        held = self._held(lab, xyz, grasp, loc, arm, prev) if seen["hand"] and not driving else prev.held
        k_table = next((k for k in range(len(self.cams)) if self._table_in_view(k)), None)
        seen["table"] = k_table is not None
        counted = self._left(*per[k_table], grasp) if seen["table"] else prev.counted
        now = (loc, arm, held)
        # an episode starts with every ball on the table (the task says how many): from there, tracked
        left = prev.left.copy() if first else self._track_left(prev, loc, arm, held)
        action = self._last_action(now, center, first, prev.last_action)
        self.reading = CameraReading(loc, arm, held, left, action, seen, counted)
        return self.reading

    def _last_action(self, now, center, first: bool, last):
        """The skill the other robot was last seen to *finish* (what the physics' ``last_action`` is): the action
        whose intended effect turns the reading at its previous finish into this one, once this frame shows the
        skill's end (a drive: parked and turned at the destination; a drop: the hand empty and the arm back as it
        was, at a parking place it is turned to; an extend while holding away from the table, which a drop passes
        through, is held back a reading: :meth:`_deferred_extend`); ``noop`` when it has not moved for a noop's
        duration since; else the one before."""
        t, time = self.task, float(self.sim.time)
        hand = self._hand
        if first or self._rest is None:
            self._rest = (now, time, center, hand)
            return None
        rest, t0, c0, h0 = self._rest
        if self._deferred is not None:
            kept = self._deferred_extend(now, center, time)
            if kept is not None:
                return kept
            rest, t0, c0, h0 = self._rest
        if now == rest:
            if self._moved(center, c0, hand, h0):  # busy with a skill whose effect has not shown yet: no end
                self._rest = (rest, t0, c0 if c0 is not None else center, h0 if h0 is not None else hand)
                return last
            if self._waited_a_noop(t0, time):
                self._rest = (now, time, center, hand)
                return t.NOOP
            return last
        a = explain(t, rest, now)
        if a == t.CLOSE and rest[1] == EXTENDED and now[1] == RETRACTED:
            a = t.PICKUP  # a close, then a pickup, the close's end unseen (its fingers not yet seen shut)
        if not self._shows_end(a, rest, now, center):
            return last
        if a == t.EXTEND and now[2] != t.NOTHING and now[0] != t.TABLE:
            self._deferred = (now, time, center, hand)  # an extend, or a drop swinging out: the next reading tells
            return last
        self._rest = (now, time, center, hand)
        return a

    def _waited_a_noop(self, t0: float, time: float) -> bool:
        """Whether a noop's duration has passed from ``t0`` to ``time`` (to half a control step)."""
        return time - t0 >= self.noop_time - 0.5 * self.sim.dt

    def _moved(self, center, c0, hand, h0) -> bool:
        """Whether the base (the hand: twice :data:`REST_TOL`) moved since the reading at rest."""
        return bool((center is not None and c0 is not None and np.hypot(*(center[:2] - c0[:2])) > REST_TOL) or (
            hand is not None and h0 is not None and np.linalg.norm(hand - h0) > 2 * REST_TOL))

    def _deferred_extend(self, now, center, time: float):
        """The reading after an extend held back (:meth:`_last_action`): the hand still holding out there, it was an
        extend (ended then; ``noop`` if it has stood still a noop's duration since), back in the carrying pose still
        holding, an extend then a pickup (``extend`` until the pickup has settled); let go with the arm still out,
        an extend then a drop in place; what a drop from the carrying pose does, its own reading (``None``: read
        on)."""
        t = self.task
        seen, ts, cs, hs = self._deferred
        hand = self._hand
        if now == seen:
            self._deferred = None
            self._rest = (seen, ts, cs, hs)
            if not self._moved(center, cs, hand, hs) and self._waited_a_noop(ts, time):
                self._rest = (now, time, center, hand)
                return t.NOOP
            return t.EXTEND
        if now == (seen[0], RETRACTED, seen[2]):
            self._deferred = None
            self._rest = (seen, ts, cs, hs)
            if self._off is not None and self._off <= SETTLED_TOL:
                self._rest = (now, time, center, hand)
                return t.PICKUP
            return t.EXTEND
        self._deferred = None
        if now == (seen[0], EXTENDED, t.NOTHING):  # let go with the arm out: that was an extend, this a drop in place
            self._rest = (seen, ts, cs, hs)
        return None

    def _shows_end(self, a: int, rest, now, center) -> bool:
        """Whether this frame shows the end of ``a``, the skill that turns ``rest`` into ``now``."""
        t = self.task
        (_, a0, _), (l1, a1, _) = rest, now
        if a == t.GOTO_TABLE or 1 <= a <= t.n_colors:
            dest = t.TABLE if a == t.GOTO_TABLE else t.bin_location(a - 1)
            return (l1 == dest and center is not None
                    and np.hypot(*(center[:2] - self.anchors[dest][:2])) <= ARRIVED_TOL
                    and a1 == RETRACTED and self._turned(l1, center))
        if a == t.DROP:  # done when the arm is back as it was (from the carrying pose: settled there), turned
            return (a1 == a0 and (a1 == EXTENDED or self._off is not None and self._off <= SETTLED_TOL)
                    and (a1 == EXTENDED or l1 == t.HOME or self._turned(l1, center)))
        if a == t.PICKUP:
            return self._off is not None and self._off <= SETTLED_TOL
        if a == t.EXTEND:  # done at a reach's end (:meth:`_reached`)
            return self._reached(l1)
        return a != t.NOOP  # no action has a noop's effect (home is no destination): a misreading, not an end

    def _turned(self, loc: int, center, tol: float = YAW_TOL) -> bool:
        """Whether the other robot, at parking place ``loc``, is turned as it parks, within ``tol`` radians (its
        retracted hand ahead)."""
        return (center is not None and self._hand is not None
                and abs(wrap(math.atan2(*(self._hand_xy - center[:2])[::-1]) - self.anchors[loc][2])) <= tol)

    def _reached(self, loc: int) -> bool:
        """Whether the other's hand is where an ``extend`` from ``loc`` ends (:mod:`~sortenv.mujoco.skills`): over a
        ball at the table (its grasp point :data:`~sortenv.mujoco.skills.PRE_GRASP` above one, or half that), or
        in front of it elsewhere; its centroid's height within :data:`REACH_TOL` (the centroid of the faces seen
        sits up to a centimetre high)."""
        hand, c = self._hand, self._center
        if hand is None or c is None:
            return False
        z = hand[2] - self.hand_len  # the grasp point's height
        if loc == self.task.TABLE:
            ball = self.table_top + self.r
            heights = (ball + PRE_GRASP, ball + PRE_GRASP / 2, self.table_top + 0.1)
            return any(-REACH_TOL[0] <= z - h <= REACH_TOL[1] for h in heights)
        rho = math.hypot(hand[0] - c[0], hand[1] - c[1])
        # farther off (home), the faces seen lean higher still: half a tolerance more, the reach's length pins it
        return (-REACH_TOL[0] <= z - REACH_AWAY[1] <= 1.5 * REACH_TOL[1]
                and abs(rho - (SHOULDER[0] + REACH_AWAY[0])) <= REACH_TOL[1])

    def _track_left(self, prev: CameraReading, loc: int, arm: int, held: int) -> np.ndarray:
        """Balls left: the last reading's, less a ball either robot was seen to take at the table (its hand
        empty before, holding now, at the table then or now), plus one it put back there (the rules of
        :class:`~sortenv.task.Task`); the watcher's own hand it reads from its own state."""
        t = self.task
        left = prev.left.copy()
        own = self.sim._states[self.watcher]
        own_now = (int(own[0]), int(own[2]))
        out = EXTENDED in (prev.arm, arm)
        for k, ((l0, h0), (l1, h1)) in enumerate((((prev.location, prev.held), (loc, held)), (self._own_prev, own_now))):
            # taken at the table, or seen as it left; the other's take as a close can take one (its arm out then or
            # now: a ball it is seen to hold again after a misreading elsewhere is no new take)
            if t.TABLE in (l0, l1) and h0 == t.NOTHING and h1 != t.NOTHING and (k == 1 or out):
                left[h1 - 1] -= 1
            elif l1 == t.TABLE and h0 != t.NOTHING and h1 == t.NOTHING:
                left[h0 - 1] += 1
        self._own_prev = own_now
        return np.clip(left, 0, np.asarray(self.sim.config.counts))

    def _locate(self, pts: np.ndarray, prev_loc: int):
        """``(location, base centre or None, parked, seen)``: the centre is that of the smallest circle around the
        base marker's top-face points (within :data:`DECK_BAND` of the deck's height; the centroid of every base
        point if too few: a centroid leans to the side the camera sees, a round deck's enclosing circle does not),
        the location the nearest parking place, parked within :data:`PARKED_TOL` of it."""
        if len(pts) < 4:
            self._center = None
            return prev_loc, None, None, False
        top = pts[np.abs(pts[:, 2] - self.deck_top) <= DECK_BAND]
        c = np.r_[enclosing_center(top[:, :2]), self.deck_top] if len(top) >= 4 else pts.mean(axis=0)
        d = np.hypot(*(self.anchors[:, :2] - c[:2]).T)
        k = int(d.argmin())
        self._center = c
        return k, c, bool(d[k] <= PARKED_TOL), True

    def _arm(self, pts: np.ndarray, center, parked, prev_arm: int):
        """``(arm, grasp point estimate or None, seen)``: extended when the hand-marker centroid lies more than
        :data:`ARM_TOL` from where a retracted hand would be, yaw-free (its distance from the base's vertical axis
        through the seen centre, and its height); a robot away from every parking place drives, retracted."""
        if len(pts) < 3:
            self._hand, self._off = None, None
            return (RETRACTED if parked is False else prev_arm), None, False
        hand = pts.mean(axis=0)
        self._hand, self._off = hand, None
        self._hand_xy = enclosing_center(pts[:, :2])  # the hand's middle seen from above (its faces lean the centroid)
        grasp = hand - np.array([0.0, 0.0, self.hand_len])  # the hand points down (skills.arm_ik; home too)
        if center is None:  # the base hidden: the arm as it was
            return prev_arm, grasp, True
        if not parked:
            return RETRACTED, grasp, True
        rh = self.retract_hand
        off = math.hypot(math.hypot(hand[0] - center[0], hand[1] - center[1]) - math.hypot(rh[0], rh[1]),
                         hand[2] - rh[2])
        self._off = off
        if off > ARM_TOL:
            return EXTENDED, grasp, True
        if off > ARM_TOL_TURN:  # lowered a little: a reach turned sideways, which the yaw-free offset misses; in
            # the base frame of the parking place (a robot turning in place keeps its hand's height and distance)
            k = int(np.argmin(np.hypot(*(self.anchors[:, :2] - center[:2]).T)))
            full = np.linalg.norm(to_base((center[0], center[1], self.anchors[k][2]), hand) - rh)
            if full > ARM_TOL:
                return EXTENDED, grasp, True
        return RETRACTED, grasp, True

    def _held(self, lab, xyz, grasp, loc: int, arm: int, prev: CameraReading) -> int:
        """The color of the ball at the grasp point: ball points within :data:`HOLD_RADIUS` of it whose centroid
        lies within :data:`HELD_TOL` (a ball under a hovering hand is farther), the fingers closed on it (at most
        :data:`FINGER_CLOSED` across, :meth:`_finger_width`; a ball let go on the table stays between them).
        What may change follows the task's rules and what is seen: a ball is let go only when the fingers are
        seen open, or, their spread unseen (:data:`FINGER_SEEN`), the grasp point is in sight (:meth:`_in_sight`;
        a ball the hand hides is still held), and
        taken when the fingers are seen closed on it, or, the fingers unseen, where :class:`~sortenv.task.Task`
        allows a ``close`` (at the table with the arm out, now or at the reading before); else the hand is as
        it was."""
        t = self.task
        near = (lab < t.n_colors) & (np.linalg.norm(xyz - grasp, axis=1) <= HOLD_RADIUS)
        width = self._finger_width(grasp, self._center) if self._center is not None else None
        if width is not None and width < FINGER_SEEN:  # one finger hides the other: their spread is not seen
            width = None
        held = t.NOTHING
        if near.sum() >= 3 and np.linalg.norm(xyz[near].mean(axis=0) - grasp) <= HELD_TOL and (
                width is None or width <= FINGER_CLOSED):  # a ball between open fingers is not held
            held = 1 + int(np.bincount(lab[near], minlength=t.n_colors).argmax())
        if prev.held != t.NOTHING and held == t.NOTHING and not (
                width > FINGER_CLOSED if width is not None else self._in_sight(grasp)):
            return prev.held  # the fingers closed on a ball the hand hides, or unseen with the grasp point hidden
        if prev.held == t.NOTHING and held != t.NOTHING and width is None:
            total = int(prev.left.sum())
            if not any(bool(t.valid(t.CLOSE, lo, EXTENDED if EXTENDED in (arm, prev.arm) else RETRACTED, t.NOTHING,
                                    total)) for lo in {loc, prev.location}):
                return prev.held
        return held

    def _table_in_view(self, k: int) -> bool:
        """Whether every corner of the table top projects into camera ``k``'s frame."""
        pos, R, fovy = self.phys.camera_pose(self.camera_names[k])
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
        for c in getattr(self, "cams", []):
            c.close()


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
