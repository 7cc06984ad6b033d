"""How the MuJoCo world looks: lights, cameras, colors and render quality (:class:`SceneConfig`).

Nothing here changes the physics: a :class:`SceneConfig` only edits lights, cameras, materials,
geom colors and the ``<visual>`` block of the composed MjSpec (``tests/test_mujoco_fingerprint.py``
pins the trajectories, ``tests/test_mujoco_render.py`` checks a scene config leaves them alone).
Every field left ``None`` keeps what the MJCF (``assets/scene.xml``, ``assets/robot.xml``) says,
so the MJCF is the one place the defaults are written.

The shipped MJCF renders fast (``benchmarks/render_speed.py`` measures it against Gymnasium's
Pusher-v5 in the same process): software OpenGL (llvmpipe behind EGL or OSMesa) pays for every
pixel, and the frame time went to the 2048x2048 shadow map and its per-pixel lookups, 4x
multisampling, and the floor's reflection, which draws the scene a second time.  The MJCF turns
them off; :data:`PRETTY` turns them back on (for stills).

Colors are RGB triples of 0-255 integers.  Ball colors default to :func:`sortenv.render.color_rgb`
of each of the task's color names (the bins take their balls' colors); each robot wears two
markers, a base marker (the top deck) and a hand marker (the servos and the palm), colored per
role, as the colored patches CMVision tracked (:mod:`sortenv.mujoco.camera` segments them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import mujoco
import numpy as np

__all__ = ["MARKER_RGB", "PRETTY", "SceneConfig", "apply_robot", "apply_scene", "ball_rgb", "rgba"]

#: per robot (in role order: expert, learner, then a third robot) the (base marker, hand marker) colors
MARKER_RGB = (((50, 90, 220), (210, 50, 160)), ((245, 140, 20), (40, 200, 210)), ((130, 60, 190), (230, 210, 40)))
#: the robot's materials each marker colors (``assets/robot.xml``)
MARKER_MATERIALS = ("marker_base", "marker_hand")


def rgba(rgb: Sequence[int]) -> list[float]:
    """``[r, g, b, 1]`` in 0..1 from 0-255 integers."""
    return [v / 255 for v in rgb] + [1.0]


def _rgb_ok(v) -> bool:
    return (isinstance(v, Sequence) and len(v) == 3
            and all(isinstance(c, (int, np.integer)) and not isinstance(c, bool) and 0 <= c <= 255 for c in v))


def _vec3(v) -> bool:
    return (isinstance(v, Sequence) and len(v) == 3
            and all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v))


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """The look of the MuJoCo world; ``None`` keeps the MJCF's value."""

    ball_rgb: tuple[tuple[int, int, int], ...] | None = None
    """RGB of each ball color, in the order of ``TaskConfig.colors`` (the bins take the same colors)."""
    marker_rgb: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...] | None = None
    """Per robot, in role order, its (base marker, hand marker) RGB; default :data:`MARKER_RGB`."""
    light_dir: tuple[float, float, float] | None = None
    """Direction of the scene's directional light ``sun``."""
    light_diffuse: float | None = None
    """Diffuse intensity of ``sun`` (0..1, grey)."""
    headlight: float | None = None
    """Diffuse intensity of the headlight (0..1, grey)."""
    ambient: float | None = None
    """Ambient intensity of the headlight (0..1, grey)."""
    shadows: bool | None = None
    """Whether ``sun`` casts shadows (a shadow map of ``shadow_size`` pixels squared is drawn per frame)."""
    shadow_size: int | None = None
    """Shadow map size in pixels."""
    reflection: float | None = None
    """Floor reflectance (above 0 the scene is drawn twice per frame)."""
    multisample: int | None = None
    """Multisamples of the offscreen buffer (0: none)."""
    overview_pos: tuple[float, float, float] | None = None
    """World position of the ``overview`` camera (it keeps looking at the table)."""
    head_pos: tuple[float, float, float] | None = None
    """Position of each robot's ``head`` camera in its base frame (the two beside it on the mast, ``head_left`` and
    ``head_right``, turned 120 degrees, take the same position, tilt and field of view)."""
    head_pitch: float | None = None
    """Downward tilt of the ``head`` camera from the horizontal, in radians."""
    head_fovy: float | None = None
    """Vertical field of view of the ``head`` camera, in degrees."""

    def __post_init__(self) -> None:
        for f in ("ball_rgb",):
            v = getattr(self, f)
            if v is not None:
                if not isinstance(v, Sequence) or not v or not all(_rgb_ok(c) for c in v):
                    raise ValueError(f"SceneConfig.{f}={v!r} is invalid: one (r, g, b) triple of 0-255 ints per color")
                object.__setattr__(self, f, tuple(tuple(int(x) for x in c) for c in v))
        m = self.marker_rgb
        if m is not None:
            if not isinstance(m, Sequence) or not m or not all(
                    isinstance(p, Sequence) and len(p) == 2 and all(_rgb_ok(c) for c in p) for p in m):
                raise ValueError(f"SceneConfig.marker_rgb={m!r} is invalid: per robot a pair of (r, g, b) triples "
                                 "of 0-255 ints (base marker, hand marker)")
            object.__setattr__(self, "marker_rgb", tuple(tuple(tuple(int(x) for x in c) for c in p) for p in m))
        for f in ("light_dir", "overview_pos", "head_pos"):
            v = getattr(self, f)
            if v is not None and not _vec3(v):
                raise ValueError(f"SceneConfig.{f}={v!r} is invalid: three finite numbers")
        if self.light_dir is not None and not any(self.light_dir):
            raise ValueError("SceneConfig.light_dir=(0, 0, 0) is invalid: a direction needs a non-zero vector")
        for f in ("light_diffuse", "headlight", "ambient", "reflection"):
            v = getattr(self, f)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0):
                raise ValueError(f"SceneConfig.{f}={v!r} is invalid: a number in [0, 1]")
        for f, lo in (("shadow_size", 1), ("multisample", 0)):
            v = getattr(self, f)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < lo):
                raise ValueError(f"SceneConfig.{f}={v!r} is invalid: an integer >= {lo}")
        if self.shadows is not None and not isinstance(self.shadows, bool):
            raise ValueError(f"SceneConfig.shadows={self.shadows!r} is invalid: True, False or None")
        if self.head_pitch is not None and not (isinstance(self.head_pitch, (int, float)) and -1.5 <= self.head_pitch <= 1.5):
            raise ValueError(f"SceneConfig.head_pitch={self.head_pitch!r} is invalid: radians in [-1.5, 1.5]")
        if self.head_fovy is not None and not (isinstance(self.head_fovy, (int, float)) and 1.0 <= self.head_fovy <= 170.0):
            raise ValueError(f"SceneConfig.head_fovy={self.head_fovy!r} is invalid: degrees in [1, 170]")


#: shadows, 4x multisampling and a faint floor reflection: the look of the README's still
PRETTY = SceneConfig(shadows=True, multisample=4, reflection=0.05)


#: the mast's cameras and how far each is turned from the base's +x (radians, counter-clockwise)
HEAD_CAMERAS = (("head", 0.0), ("head_left", 2 * math.pi / 3), ("head_right", -2 * math.pi / 3))


def head_xyaxes(pitch: float, yaw: float = 0.0) -> list[float]:
    """``xyaxes`` of a camera looking along the base's +x turned by ``yaw``, tilted down by ``pitch`` (unturned,
    image right is the base's -y)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return [s, -c, 0.0, math.sin(pitch) * c, math.sin(pitch) * s, math.cos(pitch)]


def apply_robot(robot: mujoco.MjSpec, scene: SceneConfig, k: int) -> None:
    """The per-robot parts of ``scene`` on one robot spec before it is attached (role index ``k``)."""
    markers = (scene.marker_rgb or MARKER_RGB)
    if k < len(markers):
        for name, rgb in zip(MARKER_MATERIALS, markers[k]):
            robot.material(name).rgba = rgba(rgb)
    for name, yaw in HEAD_CAMERAS:
        cam = robot.camera(name)
        if scene.head_pos is not None:
            cam.pos = list(scene.head_pos)
        if scene.head_pitch is not None:
            cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
            cam.alt.xyaxes = head_xyaxes(scene.head_pitch, yaw)
        if scene.head_fovy is not None:
            cam.fovy = float(scene.head_fovy)


def apply_scene(spec: mujoco.MjSpec, scene: SceneConfig) -> None:
    """The world-wide parts of ``scene`` on the scene spec (lights, overview camera, quality)."""
    sun = spec.light("sun")
    if scene.light_dir is not None:
        sun.dir = list(scene.light_dir)
    if scene.light_diffuse is not None:
        sun.diffuse = [scene.light_diffuse] * 3
    if scene.shadows is not None:
        sun.castshadow = scene.shadows
    vis = spec.visual
    if scene.headlight is not None:
        vis.headlight.diffuse = [scene.headlight] * 3
    if scene.ambient is not None:
        vis.headlight.ambient = [scene.ambient] * 3
    if scene.shadow_size is not None:
        vis.quality.shadowsize = scene.shadow_size
    if scene.multisample is not None:
        vis.quality.offsamples = scene.multisample
    if scene.reflection is not None:
        spec.material("floor").reflectance = scene.reflection
    if scene.overview_pos is not None:
        spec.camera("overview").pos = list(scene.overview_pos)  # it tracks the table body (mode targetbody)


def ball_rgb(scene: SceneConfig | None, colors: Sequence[str]) -> list[tuple[int, int, int]]:
    """RGB of each ball color: ``scene.ball_rgb``, else :func:`sortenv.render.color_rgb` of each name."""
    from sortenv.render import color_rgb

    if scene is None or scene.ball_rgb is None:
        return [color_rgb(c) for c in colors]
    if len(scene.ball_rgb) != len(colors):
        raise ValueError(f"SceneConfig.ball_rgb has {len(scene.ball_rgb)} colors, TaskConfig.colors has "
                         f"{len(colors)} ({', '.join(colors)}): give one (r, g, b) per color")
    return list(scene.ball_rgb)
