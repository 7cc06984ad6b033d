"""Compose the MuJoCo world from a :class:`~sortenv.task.TaskConfig` with MjSpec.

``assets/scene.xml`` holds the floor, the table, lights and the overhead camera;
``assets/robot.xml`` holds one mobile manipulator.  :func:`build_spec` attaches the robot once
per role with the prefix ``"<role>/"`` (``"expert/"``, ``"learner/"``), gives each robot its own
collision bit so the two robots touch each other but no robot touches itself, adds one open
bin per color and the configured balls (colors from ``config.counts``), and a ``home``
keyframe.  Where things stand is described by a :class:`Layout`, the one place the geometry
of the world (table, bins, parking poses) is written down for the controllers and the observer.

More robots (``TaskConfig.n_robots``, up to :data:`MAX_WORLD_ROBOTS`): the third robot stands at the
table's -y end facing it (:func:`make_layout`); every robot has its own collision bit
(:data:`ROBOT_BITS`), so every pair of robots touches.  It reaches each bin from the bin's outer side
(:data:`BIN_Y` is along y, so its bins lie straight ahead of or behind the table's ends) and drives
between them along its own lane (:attr:`Layout.lanes`) around the -x robot's parking poses; with
three robots the compact table's balls lie on a 4 x 3 grid (:func:`_crowd_slots`) that every arm
reaches.  A two-robot world is built exactly as before.

With ``TaskConfig.long_table`` the scene's table is lengthened in the spec (:func:`lengthen_table`:
its top :data:`LONG_TABLE_HALF`, the legs moved with its corners) and the balls lie at random places
along it, a new layout every episode (:meth:`Layout.draw_balls`): the table's length runs along
world y, the robots stand on either side of it (x), each parked off its middle towards the end it
works from (:attr:`Layout.ends`: the expert the -y end, the learner the +y end, :data:`LONG_PARK_OFFSET`),
reaching for the ball nearest that end, as the discrete long table's robots do.  Positions along the
table are shares ``u`` of the length the ball centres span (:attr:`Layout.length`), drawn uniformly
(but for :data:`MIN_BALL_GAP` between balls) as the discrete model's ``near(n)`` assumes; the reach
clearance ``TaskConfig.reach_clearance`` is a share of that length.  The compact table (the default)
is ``scene.xml``'s as written.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
from pathlib import Path

import mujoco
import numpy as np

from sortenv.mujoco.scene import SceneConfig, apply_robot, apply_scene, ball_rgb, rgba
from sortenv.task import TaskConfig

__all__ = ["ARM_JOINTS", "BASE_JOINTS", "FINGER_JOINTS", "LONG_TABLE_HALF", "MAX_WORLD_ROBOTS", "ROBOT_JOINTS", "ROLES",
           "Layout", "asset_dir", "ball_conaffinity", "build_model", "build_spec", "check_roles", "lengthen_table",
           "robot_home"]

ROLES = ("expert", "learner")
#: the most robots the MuJoCo scene has room for: two beside the table (-x, +x), one at its -y end
MAX_WORLD_ROBOTS = 3

BALL_RADIUS = 0.025
BALL_MASS = 0.05
BALL_SPACING = 0.09
#: compact table: each ball lies up to this far (each way, in x and y) from its slot (:meth:`Layout.draw_balls`)
SLOT_JITTER = 0.01
BIN_HALF = (0.30, 0.10)
BIN_WALL_HEIGHT = 0.12
BIN_WALL = 0.01
BIN_Y = (-0.8, 0.8, -1.3, 1.3)
ARENA = 2.85
#: the side robots' home (``x = -+HOME_X, y = 0``) and bin parking poses (``x = -+BIN_PARK_X`` beside each bin)
HOME_X = 1.0
BIN_PARK_X = 0.55
#: three robots: the end robot's lane keeps this much clearance from everywhere the -x robot parks (its home
#: at :data:`HOME_X`, plus both bases' radii)
LANE_GAP = 0.06
#: clearance between the table's edge and a robot's base parked at it (the parking pose's x is the
#: table's half width plus the base's radius, ``robot.xml``'s ``base_collision``, plus this)
PARK_GAP = 0.01
#: the long table (``TaskConfig.long_table``): half extents of its top, across (x, between the two
#: robots) and along its length (y): both arms reach every ball place (:data:`TABLE_MARGIN` inside the
#: edge) from their parking poses with the hand pointing down, with a few cm of reach to spare at the
#: far end (a test checks both by the arm's inverse kinematics)
LONG_TABLE_HALF = (0.12, 0.33)
#: long table: each robot parks beside it this far from its middle towards its own end (:attr:`Layout.ends`),
#: so that the two arms, which reach all of the table from there, come together only where the two balls
#: they go for lie close together (parked face to face, both carrying poses hang over the table's middle
#: and two arms reaching the same way collide however far apart their balls are)
LONG_PARK_OFFSET = 0.06
#: long table: a ball's centre lies at least this far inside the table's edge
TABLE_MARGIN = 0.05
#: long table: no two ball centres closer than this (the compact table's grid of 0.09 m, jittered by up to
#: 1 cm each way, lets neighbours come as close as 0.07 m; the open fingers clear a neighbour from about 0.08 m)
MIN_BALL_GAP = 0.075
#: long table: the most balls a layout holds (random places at :data:`MIN_BALL_GAP` fill up near there)
LONG_TABLE_MAX_BALLS = 12
#: robot collision bits, one per robot (contype of the robot's links; conaffinity is every other robot's bit)
ROBOT_BITS = tuple(8 << k for k in range(MAX_WORLD_ROBOTS))
FINGER_BIT = 4
BALL_CONTYPE = 2
#: balls touch the world, each other, the fingers and the first two robots' links (every robot's: :func:`ball_conaffinity`)
BALL_CONAFFINITY = 1 | 2 | 4 | 8 | 16
#: the robot's joints by part, as ``assets/robot.xml`` names them (prefixed ``"<role>/"`` once attached)
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
ARM_JOINTS = ("shoulder_yaw", "shoulder_pitch", "elbow", "wrist")
FINGER_JOINTS = ("finger_left", "finger_right")
ROBOT_JOINTS = BASE_JOINTS + ARM_JOINTS + FINGER_JOINTS


def asset_dir() -> Path:
    """The MJCF directory: ``sortenv/assets`` in an installed wheel, else the checkout's ``assets/``."""
    try:
        p = importlib.resources.files("sortenv") / "assets"
        if p.is_dir() and (p / "robot.xml").is_file():
            return Path(str(p))
    except (ModuleNotFoundError, TypeError):  # pragma: no cover
        pass
    p = Path(__file__).resolve().parents[2] / "assets"
    if not (p / "robot.xml").is_file():
        raise FileNotFoundError(f"BallSort MJCF assets not found in {p}: reinstall the package or run from the checkout")
    return p


@dataclasses.dataclass(frozen=True)
class Layout:
    """Where everything is.  Poses are ``(x, y, yaw)`` in the world frame.

    ``anchors[role][loc]`` is the parking pose of ``role`` at task location ``loc`` (home,
    table, bin of each color); ``slots`` are the ball positions on the table before jitter.
    """

    roles: tuple[str, ...]
    colors: tuple[str, ...]
    ball_color: tuple[int, ...]
    anchors: dict[str, tuple[tuple[float, float, float], ...]]
    bin_center: tuple[tuple[float, float], ...]
    slots: tuple[tuple[float, float], ...]
    table_top: float
    """Height of the table's top face (``scene.xml``'s ``table_top`` geom: centre plus half height)."""
    table_half: tuple[float, float]
    """Half extents of the table top in x and y (the geom's size)."""
    ball_radius: float = BALL_RADIUS
    bin_half: tuple[float, float] = BIN_HALF
    bin_wall_height: float = BIN_WALL_HEIGHT
    arena: float = ARENA
    long_table: bool = False
    """Whether this is the long table (``TaskConfig.long_table``): balls at random places, see the module docstring."""
    ball_region: tuple[float, float] = (0.0, 0.0)
    """Long table: half extents (x, y) of where ball centres lie (the top less :data:`TABLE_MARGIN`)."""
    ends: tuple[float, ...] = ()
    """Long table: per role, the end of the table it works from (-1: the -y end, +1: the +y end)."""
    lanes: dict[str, tuple[tuple[float, float], ...]] = dataclasses.field(default_factory=dict)
    """Per role that has one (three robots: the end robot), the points ``(x, y)`` of the lane it drives along
    between its parking poses; a role without one drives straight to each pose."""
    lane_stops: dict[str, tuple[int, ...]] = dataclasses.field(default_factory=dict)
    """Per role with a lane, the index on its lane of each task location's parking pose."""

    def via(self, role: str, origin: int, dest: int) -> tuple[tuple[float, float], ...]:
        """The lane points ``role`` drives through from location ``origin`` to location ``dest``, before the
        destination's parking pose itself (none for a role without a lane)."""
        lane = self.lanes.get(role)
        if not lane:
            return ()
        a, b = self.lane_stops[role][origin], self.lane_stops[role][dest]
        step = 1 if b >= a else -1
        return tuple(lane[k] for k in range(a + step, b, step))

    @property
    def n_balls(self) -> int:
        return len(self.ball_color)

    @property
    def length(self) -> float:
        """Long table: the length the ball centres span along the table (y), of which positions are shares."""
        return 2.0 * self.ball_region[1]

    def along(self, y):
        """Long table: the position along the table, as a share of :attr:`length` (0 the -y end, 1 the +y end)."""
        return (np.asarray(y, dtype=float) + self.ball_region[1]) / self.length

    def draw_balls(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Ball centres ``(n, 2)`` (x, y; default ``n_balls``) for one episode, drawn from ``rng``.

        Compact table: the :attr:`slots` in a random order, each jittered by up to 1 cm.  Long table:
        each ball in turn at a uniform share of the length and a uniform place across the ball region,
        no closer than :data:`MIN_BALL_GAP` to a ball already placed (another place across first, then
        a new share along); a layout that jams is drawn again."""
        n = self.n_balls if n is None else int(n)
        if not self.long_table:
            slots = np.asarray(self.slots, dtype=float)
            order = rng.permutation(n)
            return slots[order] + rng.uniform(-SLOT_JITTER, SLOT_JITTER, size=(n, 2))
        bx, by = self.ball_region
        gap2 = MIN_BALL_GAP * MIN_BALL_GAP
        for _ in range(100):
            xy = np.empty((n, 2))
            k = draws = 0
            while k < n and draws < 20000:
                y = -by + self.length * rng.random()
                for _ in range(20):
                    x, draws = rng.uniform(-bx, bx), draws + 1
                    if k == 0 or np.min((xy[:k, 0] - x) ** 2 + (xy[:k, 1] - y) ** 2) >= gap2:
                        xy[k] = x, y
                        k += 1
                        break
            if k == n:
                return xy
        raise RuntimeError(f"no layout of {n} balls at least {MIN_BALL_GAP} m apart found on the long table")  # pragma: no cover

    def cleared_from_ends(self, rng: np.random.Generator, n_full: int) -> np.ndarray:
        """Long table: the centres ``(n_balls, 2)`` of the balls left mid-sort, when two robots working
        from the table's two ends have cleared a fresh layout of ``n_full`` balls down to ``n_balls``:
        a layout of ``n_full`` drawn as :meth:`draw_balls` does, then the ball nearest one end taken,
        then the one nearest the other, and so on (the first end drawn at random), the balls left in a
        random order.  What is left lies in the table's middle, closer together than a fresh layout of
        as many balls (the interaction trials and the learning episodes at the table start from it)."""
        if not self.long_table:
            raise ValueError("cleared_from_ends is a layout of the long table (TaskConfig.long_table=True)")
        if not self.n_balls <= n_full <= LONG_TABLE_MAX_BALLS:
            raise ValueError(f"n_full={n_full} is invalid: from n_balls={self.n_balls} to {LONG_TABLE_MAX_BALLS}")
        xy = self.draw_balls(rng, n_full)
        order = list(np.argsort(xy[:, 1], kind="stable"))  # along the table, the -y end first
        end = int(rng.integers(2))
        while len(order) > self.n_balls:
            order.pop(-1 if end else 0)
            end = 1 - end
        return xy[rng.permutation(order)]


def _slots(n: int) -> list[tuple[float, float]]:
    xs = (-BALL_SPACING, 0.0, BALL_SPACING)
    ys = [BALL_SPACING * (k - 1.5) for k in range(4)] + [-2 * BALL_SPACING, 2 * BALL_SPACING]
    slots = [(x, y) for y in ys for x in xs]
    if n > len(slots):
        raise ValueError(f"the MuJoCo table holds at most {len(slots)} balls, TaskConfig.n_balls={n}; "
                         f"use a smaller n_balls for the physics envs")
    return slots


def _crowd_slots(n: int, shift: float) -> list[tuple[float, float]]:
    """Three robots, compact table: a 4 x 3 grid (4 across x, between the side robots; 3 along y, towards
    the end robot) at :data:`BALL_SPACING`, moved ``shift`` along y towards the end robot."""
    xs = [BALL_SPACING * (k - 1.5) for k in range(4)]
    ys = [BALL_SPACING * (k - 1) + shift for k in range(3)]
    slots = [(x, y) for y in ys for x in xs]
    if n > len(slots):
        raise ValueError(f"with three robots the MuJoCo table holds at most {len(slots)} balls, TaskConfig.n_balls={n}; "
                         f"use a smaller n_balls (or two robots) for the physics envs")
    return slots


def check_roles(roles) -> tuple[str, ...]:
    """``roles`` as a tuple of distinct robot names, at most :data:`MAX_WORLD_ROBOTS` of them."""
    roles = tuple(roles)
    if not 1 <= len(roles) <= MAX_WORLD_ROBOTS or len(set(roles)) != len(roles):
        raise ValueError(f"roles={roles!r}: one to {MAX_WORLD_ROBOTS} distinct robot names (the MuJoCo scene has "
                         f"room for {MAX_WORLD_ROBOTS} robots at its table: two beside it, one at its -y end)")
    return roles


def ball_conaffinity(n_robots: int) -> int:
    """The balls' conaffinity: the world, balls, fingers and every robot's links (:data:`BALL_CONAFFINITY` for up
    to two robots)."""
    out = BALL_CONAFFINITY
    for bit in ROBOT_BITS[:n_robots]:
        out |= bit
    return out


def table_of(scene: mujoco.MjSpec) -> tuple[float, tuple[float, float]]:
    """``(top height, (half x, half y))`` of the scene's ``table_top`` geom."""
    g = scene.geom("table_top")
    if g is None:  # pragma: no cover - the shipped scene has it
        raise ValueError("scene.xml has no geom named 'table_top': the table the balls start on")
    return float(g.pos[2] + g.size[2]), (float(g.size[0]), float(g.size[1]))


def _long_slots(n: int, region: tuple[float, float]) -> list[tuple[float, float]]:
    """The long table's balls as the model is built (each episode draws its own, :meth:`Layout.draw_balls`):
    evenly along the ball region, alternately on either side of its middle line."""
    if n > LONG_TABLE_MAX_BALLS:
        raise ValueError(f"the long MuJoCo table holds at most {LONG_TABLE_MAX_BALLS} balls at random places, "
                         f"TaskConfig.n_balls={n}; use a smaller n_balls for the physics envs on the long table")
    bx, by = region
    ys = np.linspace(-by, by, n) if n > 1 else np.zeros(1)
    return [(float(bx * (-1) ** i), float(y)) for i, y in enumerate(ys)]


@functools.lru_cache(maxsize=1)
def base_radius() -> float:
    """Radius of the robot's base (``robot.xml``'s ``base_collision`` cylinder)."""
    return float(mujoco.MjSpec.from_file(str(asset_dir() / "robot.xml")).geom("base_collision").size[0])


def lengthen_table(scene: mujoco.MjSpec) -> None:
    """Make ``scene``'s table the long table: its top :data:`LONG_TABLE_HALF` (thickness and height
    as ``scene.xml`` has them), each leg kept as far inside its corner as ``scene.xml`` puts it."""
    top = scene.geom("table_top")
    old = (float(top.size[0]), float(top.size[1]))
    for g in scene.body("table").geoms:
        if g.name.startswith("table_leg"):
            g.pos = [float(np.sign(g.pos[i])) * (LONG_TABLE_HALF[i] - (old[i] - abs(float(g.pos[i])))) for i in (0, 1)] \
                + [float(g.pos[2])]
    top.size = [LONG_TABLE_HALF[0], LONG_TABLE_HALF[1], float(top.size[2])]


def make_layout(config: TaskConfig, roles: tuple[str, ...] = ROLES, scene: mujoco.MjSpec | None = None) -> Layout:
    """Where everything stands for ``config``; the table as ``scene`` has it (default ``assets/scene.xml``,
    lengthened by :func:`lengthen_table` on the long table)."""
    roles = check_roles(roles)
    if scene is None:
        scene = mujoco.MjSpec.from_file(str(asset_dir() / "scene.xml"))
        if config.long_table:
            lengthen_table(scene)
    top, half = table_of(scene)
    C = len(config.colors)
    if C > len(BIN_Y):
        raise ValueError(f"the MuJoCo world has room for {len(BIN_Y)} bins, TaskConfig.colors has {C}")
    crowd = len(roles) > 2
    if crowd and config.long_table:
        raise ValueError(f"the long MuJoCo table has room for two robots (one beside it on each side), got "
                         f"{len(roles)}; use the compact table (long_table=False) for three robots")
    if crowd and C > 2:
        raise ValueError(f"with three robots the MuJoCo world has room for 2 bins (the end robot parks beyond each "
                         f"bin at y = -+0.8, where the bins of a third and fourth color would stand); "
                         f"TaskConfig.colors has {C}")
    ball_color = tuple(c for c, n in enumerate(config.counts) for _ in range(n))
    park = half[0] + base_radius() + PARK_GAP
    along = LONG_PARK_OFFSET if config.long_table else 0.0
    anchors = {}
    for k, role in enumerate(roles[:2]):
        side = -1.0 if k == 0 else 1.0
        yaw = 0.0 if k == 0 else float(np.pi)
        anchors[role] = ((side * HOME_X, 0.0, yaw), (side * park, side * along, yaw)) + tuple(
            (side * BIN_PARK_X, BIN_Y[b], yaw) for b in range(C))
    lanes, stops = {}, {}
    if crowd:
        anchors[roles[2]], lanes[roles[2]], stops[roles[2]] = _end_robot(half, C)
    common = dict(roles=tuple(roles), colors=config.colors, ball_color=ball_color, anchors=anchors,
                  bin_center=tuple((0.0, BIN_Y[b]) for b in range(C)), table_top=top, table_half=half,
                  lanes=lanes, lane_stops=stops)
    if not config.long_table:
        n = len(ball_color)
        if crowd:  # the grid moved towards the end robot by half the extra distance it stands from the middle
            end_park = -anchors[roles[2]][1][1]
            slots = _crowd_slots(n, -0.5 * (end_park - park))
        else:
            slots = _slots(n)
        return Layout(slots=tuple(slots[:n]), **common)
    region = (half[0] - TABLE_MARGIN, half[1] - TABLE_MARGIN)
    return Layout(slots=tuple(_long_slots(len(ball_color), region)), long_table=True, ball_region=region,
                  ends=tuple(-1.0 if k == 0 else 1.0 for k in range(len(roles))), **common)


def _end_robot(half: tuple[float, float], n_bins: int):
    """The third robot's parking poses (home, table, each bin), its lane and where each pose sits on it.

    At the table it stands at the -y end facing +y (as far out as the side robots stand beside it); at each
    bin beyond the bin's outer side facing it, its fingertips' drop point (``skills.REACH_AWAY`` ahead of the
    shoulder) over the bin's centre.  Its lane runs from the table out through the -y bin's footprint
    (a base clears the balls lying in a bin, as it clears balls on the floor) to the -y bin's pose, then
    around the -x robot's parking poses (beyond its home, :data:`HOME_X`, by both bases and :data:`LANE_GAP`)
    to the +y bin's pose; home is the lane's corner beyond the -y bin."""
    from sortenv.mujoco.skills import REACH_AWAY, SHOULDER  # skills import this module

    reach = SHOULDER[0] + REACH_AWAY[0]
    park = half[1] + base_radius() + PARK_GAP
    up = float(np.pi / 2)
    table = (0.0, -park, up)
    bins = tuple((0.0, BIN_Y[b] + float(np.sign(BIN_Y[b])) * reach, -float(np.sign(BIN_Y[b])) * up)
                 for b in range(n_bins))
    out = -(HOME_X + 2 * base_radius() + LANE_GAP)
    lane = [table[:2], bins[0][:2], (out, bins[0][1])]
    if n_bins > 1:
        lane += [(out, bins[1][1]), bins[1][:2]]
    anchors = ((out, bins[0][1], 0.0), table) + bins
    return anchors, tuple(lane), tuple(lane.index(a[:2]) for a in anchors)


def _add_bin(spec: mujoco.MjSpec, b: int, color: str, rgb: tuple[int, int, int]) -> None:
    cx, cy = 0.0, BIN_Y[b]
    hx, hy = BIN_HALF
    body = spec.worldbody.add_body(name=f"bin_{color}", pos=[cx, cy, 0])
    floor_rgba = rgba(rgb)
    rgba_wall = [0.6 * v for v in floor_rgba[:3]] + [1.0]
    h, t = BIN_WALL_HEIGHT / 2, BIN_WALL / 2
    body.add_geom(name=f"bin_{color}_floor", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, 0.005],
                  pos=[0, 0, 0.005], rgba=floor_rgba, contype=1, conaffinity=0,
                  condim=6, friction=[0.8, 0.01, 0.003])  # rolling resistance: balls settle and sleep
    walls = {"n": ([0, hy + t, h], [hx + 2 * t, t, h]), "s": ([0, -hy - t, h], [hx + 2 * t, t, h]),
             "e": ([hx + t, 0, h], [t, hy, h]), "w": ([-hx - t, 0, h], [t, hy, h])}
    for k, (pos, size) in walls.items():
        body.add_geom(name=f"bin_{color}_wall_{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=size, pos=pos,
                      rgba=rgba_wall, contype=1, conaffinity=0)


def _prepare_robot(role_index: int, scene: SceneConfig, n_robots: int = 2) -> mujoco.MjSpec:
    """One robot to attach: ``robot.xml``'s links (contype :data:`ROBOT_BITS` ``[0]``, conaffinity ``[1]``) get
    this robot's own bit as contype and every other robot's bits as conaffinity (for two robots: swapped for
    the second, as written for the first)."""
    robot = mujoco.MjSpec.from_file(str(asset_dir() / "robot.xml"))
    for key in list(robot.keys):
        robot.delete(key)
    apply_robot(robot, scene, role_index)
    bits = ROBOT_BITS[:max(n_robots, 2)]
    own = bits[role_index]
    others = 0
    for b in bits:
        if b != own:
            others |= b
    if own != ROBOT_BITS[0] or others != ROBOT_BITS[1]:
        for g in robot.geoms:
            if g.contype & ROBOT_BITS[0]:
                g.contype = (g.contype & ~ROBOT_BITS[0]) | own
            if g.conaffinity & ROBOT_BITS[1]:
                g.conaffinity = (g.conaffinity & ~ROBOT_BITS[1]) | others
    return robot


def build_spec(config: TaskConfig, roles: tuple[str, ...] = ROLES,
               scene: SceneConfig | None = None) -> tuple[mujoco.MjSpec, Layout]:
    """The composed world as an (uncompiled) MjSpec, and its :class:`Layout`; ``scene`` sets its look
    (:class:`~sortenv.mujoco.scene.SceneConfig`: lights, cameras, colors, render quality; never the physics)."""
    roles = check_roles(roles)
    if scene is not None and not isinstance(scene, SceneConfig):
        raise ValueError(f"scene={scene!r} is invalid: a sortenv.mujoco.scene.SceneConfig or None")
    scene = scene if scene is not None else SceneConfig()
    spec = mujoco.MjSpec.from_file(str(asset_dir() / "scene.xml"))
    if config.long_table:
        lengthen_table(spec)
    apply_scene(spec, scene)
    layout = make_layout(config, roles, spec)
    rgbs = ball_rgb(scene, config.colors)
    for b, color in enumerate(config.colors):
        _add_bin(spec, b, color, rgbs[b])
    for k, role in enumerate(roles):
        frame = spec.worldbody.add_frame()
        spec.attach(_prepare_robot(k, scene, len(roles)), prefix=f"{role}/", frame=frame)
    for i, c in enumerate(layout.ball_color):
        color = config.colors[c]
        x, y = layout.slots[i]
        body = spec.worldbody.add_body(name=f"ball_{i}", pos=[x, y, layout.table_top + BALL_RADIUS])
        body.add_freejoint(name=f"ball_{i}")
        body.add_geom(name=f"ball_{i}_{color}", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[BALL_RADIUS, 0, 0],
                      mass=BALL_MASS, rgba=rgba(rgbs[c]), contype=BALL_CONTYPE, conaffinity=ball_conaffinity(len(roles)),
                      condim=3, friction=[1.0, 0.005, 0.0001])
    return spec, layout


def robot_home() -> tuple[dict[str, float], dict[str, float]]:
    """The robot's ``home`` keyframe in ``assets/robot.xml`` (arm retracted, gripper open) as
    ``({joint: qpos}, {actuator: ctrl})`` -- the one place the retracted carrying pose is written."""
    robot = mujoco.MjSpec.from_file(str(asset_dir() / "robot.xml")).compile()
    key = robot.key("home")
    qpos = {robot.joint(j).name: float(key.qpos[robot.joint(j).qposadr[0]]) for j in range(robot.njnt)}
    ctrl = {robot.actuator(a).name: float(key.ctrl[a]) for a in range(robot.nu)}
    return qpos, ctrl


def home_qpos(model: mujoco.MjModel, layout: Layout) -> np.ndarray:
    """Robots parked at home in their ``home`` keyframe pose (arm retracted, gripper open); balls on their slots."""
    q = model.qpos0.copy()
    home, _ = robot_home()
    for role in layout.roles:
        pose = dict(home, **dict(zip(BASE_JOINTS, layout.anchors[role][0])))
        for name, v in pose.items():
            q[model.joint(f"{role}/{name}").qposadr[0]] = v
    return q


def build_model(config: TaskConfig, roles: tuple[str, ...] = ROLES,
                scene: SceneConfig | None = None) -> tuple[mujoco.MjModel, Layout]:
    """Compile the world (its look set by ``scene``); the model has a ``home`` keyframe (qpos and matching ctrl)."""
    spec, layout = build_spec(config, roles, scene)
    model = spec.compile()
    q = home_qpos(model, layout)
    ctrl = np.zeros(model.nu)
    _, home_ctrl = robot_home()
    for role in layout.roles:
        for name, v in home_ctrl.items():
            ctrl[model.actuator(f"{role}/{name}").id] = v
    spec.add_key(name="home", qpos=q.tolist(), ctrl=ctrl.tolist())
    model = spec.compile()
    return model, layout
