"""The ball-sorting task, defined once for the discrete and the physics layers.

Everything that says what the task *is* lives here: the ball colors and their bins, the
robot's locations and arm positions, what the hand can hold, the high-level actions with
their preconditions and effects, the reward features, and the validated configuration
(:class:`TaskConfig`).  The tabular model (:mod:`sortenv.tabular`), the discrete envs and
the MuJoCo envs all read these definitions; none of them restates a rule.

Semantics of one robot (the paper this suite reproduces, Sec. III-A: "IRL for collaborative planning",
made Markov): a local state is ``(location, arm, held, balls left on the table per color, transit)``.

Time: every action takes one step, except a drive (``goto_table``, ``goto_bin``), which takes
``drive_steps`` steps: the robot sets off (``location`` becomes the destination, ``transit`` the
steps still to go) and is *en route* until ``transit`` reaches 0; en route it takes no action
(whatever it is told, the drive goes on; only ``noop`` is in its action mask) and it is not at
its destination.  With ``drive_steps = 1`` (the default) ``transit`` is always 0 and every
action is one step, the paper's abstraction.  A step's length in seconds is the action's
duration (:class:`ActionDurations`), a drive's split evenly over its steps; in the two-robot
env both robots step at once and a joint step lasts as long as the longer of the two, so
splitting the long drives into steps of about an arm action's length is what lets the
discrete model time two robots working in parallel as the asynchronous physics does.

The rules of each action are in :data:`ACTION_RULES` (precondition -> effect, when executed).

An action whose precondition fails changes nothing (it still takes its time and counts as
an action).  An action other than ``noop`` is executed as intended with probability
``success_prob`` (one for every action, or one per action kind); otherwise one of the other
actions is executed instead, uniformly (the
paper's slip model).  ``noop`` never slips: a robot that does nothing stays put.
The task is done when the table and the hand are both empty.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sortenv.codec import Fields

__all__ = [
    "ARM_POSITIONS",
    "ActionDurations",
    "Task",
    "TaskConfig",
    "location_names",
    "long_table_task",
]

#: Arm positions, by index.
ARM_POSITIONS: tuple[str, ...] = ("retracted", "extended")
RETRACTED, EXTENDED = 0, 1

#: precondition -> effect of each action kind, when executed (the README's table is made from it)
ACTION_RULES: dict[str, tuple[str, str]] = {
    "goto_table": ("arm retracted, not at the table, not en route", "location = table (after drive_steps steps en route)"),
    "goto_bin": ("arm retracted, not at that bin, not en route", "location = that bin (after drive_steps steps en route)"),
    "extend": ("arm retracted, not en route", "arm extended (over the balls at the table, or over a bin)"),
    "close": ("at the table, arm extended, hand empty, a ball left",
              "the gripper closes on a ball whose color is drawn in proportion to the balls left; it leaves the table"),
    "pickup": ("arm extended", "arm retracted, lifting whatever is held"),
    "drop": ("holding a ball, not en route", "hand empty; at a bin the ball lands in it (fires <Color>In<Bin>), "
             "at the table it goes back on it"),
    "noop": ("always", "nothing changes (never slips); en route, the drive goes on"),
}

#: Action kinds (the durations are given per kind; ``goto_bin`` covers every bin).
ACTION_KINDS: tuple[str, ...] = ("goto_table", "goto_bin", "extend", "close", "pickup", "drop", "noop")


def location_names(colors: Sequence[str]) -> tuple[str, ...]:
    """The robots' locations: home, the pick-up table, then one bin per color (``bin_<color>``)."""
    return ("home", "table") + tuple(f"bin_{col}" for col in colors)


def _is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _fail(field: str, value: Any, allowed: str) -> ValueError:
    return ValueError(f"TaskConfig.{field}={value!r} is invalid: {allowed}")


@dataclasses.dataclass(frozen=True)
class ActionDurations:
    """How long each high-level action takes, in seconds of task time.

    The same figures give "time to sort" in the discrete envs and in the MuJoCo world; the
    physics layer measures its skills' durations and writes them in this form.  In the
    two-robot discrete env both robots decide at once and a joint step lasts as long as the
    slower action, so the default gives every action one 2-second step (the paper's
    abstraction: one high-level action per decision).  A drive of ``TaskConfig.drive_steps``
    steps lasts its duration in all, each step an even share.
    """

    goto_table: float = 2.0
    """Drive from anywhere to the pick-up table."""
    goto_bin: float = 2.0
    """Drive from anywhere to one of the bins."""
    extend: float = 2.0
    """Extend the arm over the table (or a bin)."""
    close: float = 2.0
    """Close the gripper on a ball."""
    pickup: float = 2.0
    """Lift the arm back to its carrying pose."""
    drop: float = 2.0
    """Open the gripper."""
    noop: float = 2.0
    """Wait one step."""
    by_origin: tuple[tuple[str, str, float], ...] = ()
    """Durations that depend on where the action starts: ``(kind, location, seconds)`` entries,
    e.g. ``("goto_table", "home", 2.3)`` (in physics the first drive to the table, from home, is
    half as long as one from a bin).  Read by the asynchronous model and its envs
    (:attr:`Task.durations_from`); the synchronous model keeps one duration per kind, the field
    above (the mean over every start, as the paper's abstraction has it).  Locations are checked
    against the colors by :class:`TaskConfig`."""

    def __post_init__(self) -> None:
        for kind in ACTION_KINDS:
            v = getattr(self, kind)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(
                    f"ActionDurations.{kind}={v!r} is invalid: a duration is a finite number of seconds > 0"
                )
        kinds = list(ACTION_KINDS)
        entries, seen = [], set()
        if isinstance(self.by_origin, (str, bytes)) or not isinstance(self.by_origin, Sequence):
            raise ValueError(f"ActionDurations.by_origin={self.by_origin!r} is invalid: expected a sequence of "
                             "(kind, location, seconds) entries")
        for e in self.by_origin:
            ok = isinstance(e, Sequence) and not isinstance(e, str) and len(e) == 3
            kind, loc, sec = e if ok else (None, None, None)
            if not ok or kind not in kinds or not isinstance(loc, str) or isinstance(sec, bool) \
                    or not isinstance(sec, (int, float)) or not math.isfinite(sec) or sec <= 0:
                raise ValueError(f"ActionDurations.by_origin entry {e!r} is invalid: expected (kind, location, "
                                 f"seconds) with kind one of {kinds}, a location name and seconds > 0")
            if (kind, loc) in seen:
                raise ValueError(f"ActionDurations.by_origin gives ({kind!r}, {loc!r}) twice")
            seen.add((kind, loc))
            entries.append((str(kind), str(loc), float(sec)))
        object.__setattr__(self, "by_origin", tuple(sorted(entries)))

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {kind: float(getattr(self, kind)) for kind in ACTION_KINDS}
        if self.by_origin:
            d["by_origin"] = [list(e) for e in self.by_origin]
        return d


def _default_collision_prob() -> tuple[tuple[float, ...], ...]:
    # Rows: what the expert does, columns: the learner; order INTERACTION_KINDS.
    #            extend close pickup hold
    return ((0.10, 0.50, 0.50, 0.30),  # extend
            (0.50, 0.95, 0.30, 0.30),  # close: both reaching for a ball at once collide 95 % of the time
            (0.50, 0.30, 0.05, 0.05),  # pickup
            (0.30, 0.30, 0.05, 0.00))  # hold: an arm left out over the table is in the other's way


#: The most robots a team configuration may have (:attr:`TaskConfig.n_robots`).
MAX_ROBOTS = 6
#: how the MuJoCo skills put a held ball back on the table (:attr:`TaskConfig.put_back`), the default first
PUT_BACK = ("in_place", "free_slot")

#: The arm actions that can collide when both robots perform them at the table at once.
REACH_KINDS: tuple[str, ...] = ("extend", "close", "pickup")
#: What a robot at the table does in an interaction: one of the reaching actions, or ``hold``
#: (any other action with its arm extended: the arm stays out over the table, an obstacle to the
#: other robot's reach).  Two holding robots do not interact.
INTERACTION_KINDS: tuple[str, ...] = REACH_KINDS + ("hold",)
HOLD = len(REACH_KINDS)


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """A validated configuration of the sorting task (immutable; use :meth:`replace`).

    Every invalid value raises ``ValueError`` naming the field, the value and what is allowed.
    """

    n_balls: int = 12
    """Balls on the table at the start."""
    n_robots: int = 2
    """Robots sharing the table in the team envs: 2 (an expert and a learner, the paper's team) or
    more (:mod:`sortenv.crowd`: interactions between every pair at the table).  The solo envs
    have one robot whatever this says."""
    colors: tuple[str, ...] = ("red", "green")
    """Ball colors; there is one bin per color, in the same order."""
    mix: tuple[float, ...] | None = None
    """Share of each color (same order as ``colors``); ``None`` means equal shares.
    Counts are split by largest remainder, so 12 balls at equal shares are 6 red, 6 green."""
    success_prob: float | Mapping[str, float] = 0.9
    """Probability that an action other than noop is executed as intended: one for every action,
    or a mapping from each action kind but noop (``goto_table``, ``goto_bin``, ``extend``,
    ``close``, ``pickup``, ``drop``) to its own (kept as a tuple of ``(kind, probability)``
    pairs; :meth:`success_of` reads either form)."""
    extra_slip: float = 0.0
    """Probability that an action other than noop is replaced, before it is executed, by another
    drawn as the slip draws (uniformly among the other actions); the replacement is then executed
    with its own ``success_prob``.  It is a clumsiness on top of the table's own rates: in the MuJoCo
    world ``success_prob`` is what physics measures (the calibration's), and the env acts this
    slip out (``solvers.teammates``: a clumsy teammate in physics); the models fold it in
    (:attr:`Task.slip` is the product of the two draws).  0: none, the default."""
    put_back: str = "in_place"
    """MuJoCo world: how a robot's skills put a ball it holds back on the table (a ``drop`` at the table).
    ``"in_place"``: the fingers open where the hand is, and the next reach takes the nearest free ball,
    the one just put back (the original skills, kept as the default so that the published physics
    figures stay reproducible: random learning play drops balls at the table too).  ``"free_slot"``: the
    ball is set down on the nearest free ball slot, the robot's next reaches pass over the balls it has put
    back since it last dropped one elsewhere (and over those it failed to lift), and its fingers open
    before a close that follows a failed lift: a policy that draws a ball and puts back one it does not
    want then draws another, as the discrete model's ``close`` draws afresh (with ``"in_place"`` it takes
    the same ball to the step limit).  The discrete models have no such choice."""
    weights: tuple[float, ...] | Mapping[str, float] | None = None
    """The expert's true reward weights, one per feature (see :attr:`Task.features`), or a
    mapping from feature name to weight; ``None`` gives +10 for each correct sort, -10 for
    each wrong one and -1 for each action."""
    discount: float = 0.99
    """The expert's planning discount, in (0, 1)."""
    durations: ActionDurations = ActionDurations()
    """Seconds per action kind."""
    team_durations: ActionDurations | None = None
    """Seconds per action kind when two robots share the table, where that differs from a robot
    alone (``None``: as :attr:`durations`).  In physics each robot reaches for the balls nearest
    it, so two robots clear the table from its two sides and each one's reaches are shorter than
    one robot's alone: the calibration measures both.  Read by the asynchronous team model and the
    MuJoCo team env's asynchronous clock (:attr:`Task.team_durations_from`); the solo envs and the
    synchronous team model (the paper's abstraction) use :attr:`durations`."""
    max_steps: int = 500
    """Step limit of an episode (the env truncates there)."""
    collision_prob: tuple[tuple[float, ...], ...] = dataclasses.field(default_factory=_default_collision_prob)
    """Team env only, hidden truth: probability that the robots' arms collide when both are at
    the table and one performs a reaching action while the other reaches too or holds its arm
    out; ``collision_prob[e][l]`` for the expert doing ``INTERACTION_KINDS[e]`` against the
    learner's ``INTERACTION_KINDS[l]`` (the hold row and column are used only with
    ``hold_interactions``; hold against hold never interacts).  A 3x3 table over
    ``REACH_KINDS`` is accepted too: the holds then take their defaults."""
    major_fraction: float = 0.2
    """Team env only, hidden truth: share of collisions that are major (arms locked, held
    balls lost to the floor); the rest are minor (both robots lose the step)."""
    lock_steps: int = 5
    """Team env: steps for which the arms stay locked after a major collision."""
    interaction_penalty: float = -1.0
    """Team reward in interaction states (both robots at the table), for any joint action."""
    hold_interactions: bool = False
    """Team env: whether an arm left extended over the table (``hold``) is in the way of the other
    robot's reach.  ``False``: only reaching pairs interact, the paper's model (9 contexts);
    ``True``: reaching against a held arm interacts too (15 contexts; the physics calibration
    turns it on: in MuJoCo a held arm is an obstacle)."""
    drive_steps: int = 1
    """Steps a drive (``goto_table``, ``goto_bin``) takes; between them the robot is en route
    (see the module docstring).  1: a drive is one step like every other action."""
    long_table: bool = False
    """Team env: ``False`` is the paper's compact table, where a reaching pair collides with its
    ``collision_prob`` however many balls are left.  ``True`` is a long table with the balls at
    random places along it, a new layout every task (every episode): each robot reaches for the
    ball nearest its own end, and two arms reaching at once get in each other's way only when
    those two balls lie within ``reach_clearance`` of each other (the same ball, when one is
    left).  With ``n`` balls left at uniform places that happens with probability
    ``near(n) = n c^(n-1) - (n-1) c^n`` (``c`` the clearance, ``near(0) = 0``), so a pair
    collides with ``collision_prob[e][l] * near(n)``: rarely while the table is full, nearly
    always for the last ball.  The interaction contexts then carry how many balls are left
    (``spread_levels``); the learner cannot know in advance which are safe."""
    reach_clearance: float = 0.3
    """Long table: the share of the table's length within which two reaching arms interfere, in (0, 1]."""
    spread_levels: int = 5
    """Long table: contexts for 0, 1, ..., ``spread_levels - 2`` balls left and one for more (its
    collision probability is that of its fewest balls, the most crowded of the pooled layouts)."""
    level_collision: tuple[tuple[tuple[float, ...], ...], ...] | None = None
    """Long table: each interaction context's collision probability at each spread level,
    ``level_collision[level][e][l]`` (``spread_levels`` tables over ``INTERACTION_KINDS``, expert x
    learner), in place of ``collision_prob[e][l] * near(level)``.  Physics measures it
    (:func:`sortenv.mujoco.calibration.calibrate` of a long-table config, ``ballsort calibrate --table
    long``): there the rate fades with the distance
    between the two balls instead of stopping at the clearance, and mid-sort the balls left lie in
    the table's middle, so it does not follow ``near(n)``.  ``None``: ``near(n)``."""

    def __post_init__(self) -> None:
        colors = tuple(self.colors) if isinstance(self.colors, Sequence) and not isinstance(self.colors, str) else None
        if colors is None or len(colors) < 2 or not all(isinstance(c, str) and c.isidentifier() for c in colors):
            raise _fail("colors", self.colors, "a sequence of at least two distinct identifier-like names")
        if len(set(colors)) != len(colors):
            raise _fail("colors", self.colors, "color names must be distinct")
        object.__setattr__(self, "colors", colors)
        if not _is_int(self.n_balls) or not 1 <= self.n_balls <= 1000:
            raise _fail("n_balls", self.n_balls, "an integer from 1 to 1000")
        object.__setattr__(self, "n_balls", int(self.n_balls))
        if not _is_int(self.n_robots) or not 2 <= self.n_robots <= MAX_ROBOTS:
            raise _fail("n_robots", self.n_robots, f"an integer from 2 to {MAX_ROBOTS} (robots sharing the table)")
        object.__setattr__(self, "n_robots", int(self.n_robots))
        if self.mix is not None:
            mix = tuple(float(m) for m in self.mix) if isinstance(self.mix, Sequence) else None
            if mix is None or len(mix) != len(colors) or not all(math.isfinite(m) and m >= 0 for m in mix) or sum(mix) <= 0:
                raise _fail("mix", self.mix, f"{len(colors)} non-negative shares (one per color) with a positive sum")
            object.__setattr__(self, "mix", mix)
        object.__setattr__(self, "success_prob", _resolve_success(self.success_prob))
        self._check_clumsiness()
        if not isinstance(self.discount, (int, float)) or not 0.0 < self.discount < 1.0:
            raise _fail("discount", self.discount, "a number in the open interval (0, 1)")
        if not _is_int(self.max_steps) or self.max_steps < 1:
            raise _fail("max_steps", self.max_steps, "a positive integer")
        self._check_durations(colors)
        names = feature_names(colors)
        object.__setattr__(self, "weights", _resolve_weights(self.weights, names, len(colors)))
        n = len(INTERACTION_KINDS)
        try:
            cp = np.asarray(self.collision_prob, dtype=float)
        except (TypeError, ValueError):
            cp = None
        if cp is not None and cp.shape == (HOLD, HOLD):  # reaching pairs only: holds take the defaults
            full = np.asarray(_default_collision_prob())
            full[:HOLD, :HOLD] = cp
            cp = full
        if cp is None or cp.shape != (n, n) or not np.all((cp >= 0) & (cp <= 1)):
            raise _fail("collision_prob", self.collision_prob,
                        f"a {n}x{n} table of probabilities in [0, 1] over {INTERACTION_KINDS} (expert x learner), "
                        f"or {HOLD}x{HOLD} over {REACH_KINDS} (the holds then take their defaults)")
        object.__setattr__(self, "collision_prob", tuple(tuple(float(x) for x in row) for row in cp))
        if not isinstance(self.major_fraction, (int, float)) or not 0.0 <= self.major_fraction <= 1.0:
            raise _fail("major_fraction", self.major_fraction, "a probability in [0, 1]")
        if not _is_int(self.lock_steps) or not 1 <= self.lock_steps <= 100:
            raise _fail("lock_steps", self.lock_steps, "an integer from 1 to 100")
        if not isinstance(self.interaction_penalty, (int, float)) or not math.isfinite(self.interaction_penalty):
            raise _fail("interaction_penalty", self.interaction_penalty, "a finite number")
        if not isinstance(self.hold_interactions, (bool, np.bool_)):
            raise _fail("hold_interactions", self.hold_interactions, "True or False")
        object.__setattr__(self, "hold_interactions", bool(self.hold_interactions))
        if not _is_int(self.drive_steps) or not 1 <= self.drive_steps <= 50:
            raise _fail("drive_steps", self.drive_steps, "an integer from 1 to 50")
        object.__setattr__(self, "drive_steps", int(self.drive_steps))
        self._check_table()
        if len(self.counts) != len(colors):  # pragma: no cover - guarded above
            raise AssertionError

    def _check_clumsiness(self) -> None:
        x = self.extra_slip
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not 0.0 <= x < 1.0:
            raise _fail("extra_slip", x, "a probability in [0, 1): the share of actions replaced by another before "
                                         "they are executed")
        object.__setattr__(self, "extra_slip", float(x))
        if self.put_back not in PUT_BACK:
            raise _fail("put_back", self.put_back, f"one of {PUT_BACK}")

    def _check_table(self) -> None:
        if not isinstance(self.long_table, (bool, np.bool_)):
            raise _fail("long_table", self.long_table, "True or False")
        object.__setattr__(self, "long_table", bool(self.long_table))
        c = self.reach_clearance
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not 0.0 < c <= 1.0:
            raise _fail("reach_clearance", c, "a share of the table's length in (0, 1]")
        object.__setattr__(self, "reach_clearance", float(c))
        if not _is_int(self.spread_levels) or not 2 <= self.spread_levels <= 1001:
            raise _fail("spread_levels", self.spread_levels, "an integer from 2 to 1001")
        object.__setattr__(self, "spread_levels", int(self.spread_levels))
        lc = self.level_collision
        if lc is not None:
            n = len(INTERACTION_KINDS)
            try:
                a = np.asarray(lc, dtype=float)
            except (TypeError, ValueError):
                a = None
            if not self.long_table or a is None or a.shape != (self.spread_levels, n, n) or not np.all((a >= 0) & (a <= 1)):
                raise _fail("level_collision", lc, f"None, or with long_table=True {self.spread_levels} (spread_levels) "
                                                   f"{n}x{n} tables of probabilities in [0, 1] over {INTERACTION_KINDS} "
                                                   "(expert x learner), one per spread level")
            object.__setattr__(self, "level_collision", tuple(tuple(tuple(float(x) for x in r) for r in t) for t in a))

    def success_of(self, kind: str) -> float:
        """Success probability of action kind ``kind`` (noop: 1, it never slips)."""
        if kind == "noop":
            return 1.0
        if kind not in ACTION_KINDS:
            raise ValueError(f"unknown action kind {kind!r}; allowed: {list(ACTION_KINDS)}")
        p = self.success_prob
        return float(p) if isinstance(p, float) else dict(p)[kind]

    @property
    def counts(self) -> tuple[int, ...]:
        """Balls of each color at the start (largest-remainder split of ``n_balls`` by ``mix``)."""
        mix = np.ones(len(self.colors)) if self.mix is None else np.asarray(self.mix, dtype=float)
        exact = self.n_balls * mix / mix.sum()
        base = np.floor(exact).astype(int)
        rest = self.n_balls - base.sum()
        order = np.argsort(-(exact - base), kind="stable")
        base[order[:rest]] += 1
        return tuple(int(b) for b in base)

    def replace(self, **changes: Any) -> TaskConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def _check_durations(self, colors: tuple[str, ...]) -> None:
        if not isinstance(self.durations, ActionDurations):
            raise _fail("durations", self.durations, "an ActionDurations instance")
        if self.team_durations is not None and not isinstance(self.team_durations, ActionDurations):
            raise _fail("team_durations", self.team_durations, "None or an ActionDurations instance")
        where = location_names(colors)
        for name in ("durations", "team_durations"):
            d = getattr(self, name)
            for kind, loc, _ in (d.by_origin if d is not None else ()):
                if loc not in where:
                    raise _fail(name, d, f"by_origin location {loc!r} (of {kind!r}) is not one of {list(where)}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict; :meth:`from_dict` reads it back with validation."""
        d = dataclasses.asdict(self)
        d["durations"] = self.durations.as_dict()
        d["team_durations"] = self.team_durations.as_dict() if self.team_durations is not None else None
        d["weights"] = dict(zip(feature_names(self.colors), self.weights))
        d["collision_prob"] = [list(r) for r in self.collision_prob]
        if not isinstance(self.success_prob, float):
            d["success_prob"] = dict(self.success_prob)
        if self.n_robots == 2:  # the two-robot default's dict (and the keys made from it) as before robots were counted
            d.pop("n_robots")
        if self.extra_slip == 0.0:  # likewise: the dicts (and keys) of before a clumsy table was acted out in physics
            d.pop("extra_slip")
        if self.put_back == PUT_BACK[0]:  # and of before the skills could put a ball back on a free slot
            d.pop("put_back")
        if self.level_collision is None:  # likewise: the dicts (and keys) of before physics measured the long table
            d.pop("level_collision")
        else:
            d["level_collision"] = [[list(r) for r in t] for t in self.level_collision]
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TaskConfig:
        if not isinstance(data, Mapping):
            raise ValueError(f"a TaskConfig is read from a mapping, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown TaskConfig fields {sorted(unknown)}; allowed: {sorted(known)}")
        kw = dict(data)
        for name in ("durations", "team_durations"):
            if name in kw and isinstance(kw[name], Mapping):
                dk = {f.name for f in dataclasses.fields(ActionDurations)}
                bad = set(kw[name]) - dk
                if bad:
                    raise ValueError(f"unknown ActionDurations fields {sorted(bad)} in {name}; allowed: {sorted(dk)}")
                kw[name] = ActionDurations(**kw[name])
        for k in ("colors", "mix"):
            if k in kw and isinstance(kw[k], list):
                kw[k] = tuple(kw[k])
        if "collision_prob" in kw and isinstance(kw["collision_prob"], list):
            kw["collision_prob"] = tuple(tuple(r) for r in kw["collision_prob"])
        if isinstance(kw.get("level_collision"), list):
            kw["level_collision"] = tuple(tuple(tuple(r) for r in t) for t in kw["level_collision"])
        return cls(**kw)


def long_table_task(**changes: Any) -> TaskConfig:
    """The long-table variant (a processing line): balls at random places along a long table
    (:attr:`TaskConfig.long_table`, reach clearance 0.15 of its length, contexts for 0-4 and 5+
    balls left), bins at the line's ends so that drives and drops take 1 s against the arm's 2 s at
    the table.  Working at the table beside the other robot then pays where it is safe, and only a
    learner that has learned which interactions are safe can do it.  ``changes`` override fields."""
    base = {"long_table": True, "reach_clearance": 0.15, "spread_levels": 6,
            "durations": ActionDurations(goto_table=1.0, goto_bin=1.0, drop=1.0, noop=1.0)}
    return TaskConfig(**(base | changes))


_SLIP_KINDS = tuple(k for k in ACTION_KINDS if k != "noop")


def _resolve_success(p: Any) -> float | tuple[tuple[str, float], ...]:
    def ok(x) -> bool:
        return isinstance(x, (int, float, np.floating)) and not isinstance(x, bool) and 0.0 < x <= 1.0

    pairs = isinstance(p, (tuple, list)) and all(isinstance(x, (tuple, list)) and len(x) == 2 for x in p)
    if isinstance(p, Mapping) or (pairs and p):
        m = dict(p)
        if set(m) != set(_SLIP_KINDS) or not all(ok(v) for v in m.values()):
            raise _fail("success_prob", p, f"a probability in (0, 1], or one for each action kind {list(_SLIP_KINDS)}")
        return tuple((k, float(m[k])) for k in _SLIP_KINDS)
    if not ok(p):
        raise _fail("success_prob", p, f"a probability in (0, 1], or one for each action kind {list(_SLIP_KINDS)}")
    return float(p)


def feature_names(colors: Sequence[str]) -> tuple[str, ...]:
    """Reward feature names: each color in its own bin first, then each wrong pairing, then
    ``ActionPenalty``.  For red and green: RedInRed, GreenInGreen, RedInGreen, GreenInRed,
    ActionPenalty (the paper's five)."""
    cap = [c[:1].upper() + c[1:] for c in colors]
    matched = [f"{c}In{c}" for c in cap]
    wrong = [f"{cap[i]}In{cap[j]}" for i in range(len(cap)) for j in range(len(cap)) if i != j]
    return tuple(matched + wrong + ["ActionPenalty"])


def _resolve_weights(weights: Any, names: tuple[str, ...], n_colors: int) -> tuple[float, ...]:
    if weights is None:
        return tuple([10.0] * n_colors + [-10.0] * (n_colors * (n_colors - 1)) + [-1.0])
    if isinstance(weights, Mapping):
        unknown = set(weights) - set(names)
        missing = set(names) - set(weights)
        if unknown or missing:
            raise _fail("weights", dict(weights), f"a weight for each feature {list(names)} "
                        f"(unknown: {sorted(unknown)}, missing: {sorted(missing)})")
        weights = [weights[n] for n in names]
    try:
        w = np.asarray(weights, dtype=float)
    except (TypeError, ValueError):
        raise _fail("weights", weights, f"{len(names)} finite numbers, one per feature {list(names)}") from None
    if w.shape != (len(names),) or not np.all(np.isfinite(w)):
        raise _fail("weights", weights, f"{len(names)} finite numbers, one per feature {list(names)}")
    return tuple(float(x) for x in w)


class Task:
    """Index-level view of a :class:`TaskConfig`: names and indices of locations, arm
    positions, held items, actions and features, and the rules as lookup arrays.

    Locations: ``0`` home (start), ``1`` table, ``2 + b`` the bin of color ``b``.
    Held: ``0`` nothing, ``1 + c`` a ball of color ``c``.
    Actions: ``0`` goto_table, ``1 + b`` goto_bin_<color b>, then extend, close, pickup, drop,
    noop (eight actions for two colors, in the paper's order).
    """

    HOME, TABLE = 0, 1
    NOTHING = 0

    def __init__(self, config: TaskConfig | None = None):
        self.config = config if config is not None else TaskConfig()
        c = self.config
        C = len(c.colors)
        self.n_colors = C
        self.colors = c.colors
        self.counts = c.counts
        self.locations: tuple[str, ...] = location_names(c.colors)
        self.arm_positions = ARM_POSITIONS
        self.held_items: tuple[str, ...] = ("nothing",) + c.colors
        self.actions: tuple[str, ...] = ("goto_table",) + tuple(f"goto_bin_{col}" for col in c.colors) + (
            "extend", "close", "pickup", "drop", "noop")
        self.GOTO_TABLE = 0
        self.EXTEND = 1 + C
        self.CLOSE = 2 + C
        self.PICKUP = 3 + C
        self.DROP = 4 + C
        self.NOOP = 5 + C
        self.n_actions = 6 + C
        self.n_locations = 2 + C
        self.n_held = 1 + C
        self.features = feature_names(c.colors)
        self.n_features = len(self.features)
        self.ACTION_PENALTY = self.n_features - 1
        self.weights = np.asarray(c.weights, dtype=float)
        #: sort_feature[held_color, bin] -> feature index of dropping that color into that bin
        self.sort_feature = np.empty((C, C), dtype=np.int64)
        for i in range(C):
            for j in range(C):
                self.sort_feature[i, j] = self.features.index(
                    f"{c.colors[i][:1].upper() + c.colors[i][1:]}In{c.colors[j][:1].upper() + c.colors[j][1:]}")
        self._rules()
        self._fields()

    def _by_origin(self, d: ActionDurations) -> np.ndarray:
        """``(A, L)`` seconds of each action by the location it starts at."""
        out = np.repeat(np.array([getattr(d, k) for k in self.action_kinds], dtype=float)[:, None],
                        self.n_locations, axis=1)
        for kind, loc, sec in d.by_origin:
            out[np.asarray(self.action_kinds) == kind, self.locations.index(loc)] = sec
        return out

    def _rules(self) -> None:
        """The action kinds, durations, reaching kinds, collision table and slip matrix, as arrays."""
        c, C = self.config, self.n_colors
        #: kind of each action, for durations and for the physics skills
        self.action_kinds: tuple[str, ...] = ("goto_table",) + ("goto_bin",) * C + (
            "extend", "close", "pickup", "drop", "noop")
        self.durations = np.array([getattr(c.durations, k) for k in self.action_kinds], dtype=float)
        #: durations_from[a, location]: seconds of action a started at that location (the asynchronous
        #: model's; ``durations[a]`` unless :attr:`ActionDurations.by_origin` says otherwise)
        self.durations_from = self._by_origin(c.durations)
        #: team_durations_from[a, location]: the same with two robots at one table
        #: (:attr:`TaskConfig.team_durations`; the asynchronous team model's)
        self.team_durations_from = self._by_origin(c.team_durations or c.durations)
        self.drive_steps = c.drive_steps
        drive = np.array([k in ("goto_table", "goto_bin") for k in self.action_kinds])
        #: seconds of the first step of each action from a robot not en route (a drive's share)
        self.step_durations = np.where(drive, self.durations / self.drive_steps, self.durations)
        #: seconds of one step en route to each location (``nan`` for home: nobody drives there)
        self.transit_durations = np.array([np.nan, c.durations.goto_table / self.drive_steps]
                                          + [c.durations.goto_bin / self.drive_steps] * C)
        #: reach_index[a] -> row in collision_prob of a reaching action, or -1 (see INTERACTION_KINDS)
        self.reach_index = np.full(self.n_actions, -1, dtype=np.int64)
        for r, k in enumerate(REACH_KINDS):
            self.reach_index[self.actions.index(k)] = r
        self.collision_prob = np.asarray(c.collision_prob, dtype=float)
        #: success probability of each action (noop: 1)
        self.success = np.array([c.success_of(k) for k in self.action_kinds])
        #: intended -> replacing action probabilities of :attr:`TaskConfig.extra_slip` (the identity at 0),
        #: ``extra_slip[a, j]``: what the MuJoCo env draws before it executes a skill
        self.extra_slip = self._slip_matrix(np.where(np.arange(self.n_actions) == self.NOOP, 1.0, 1.0 - c.extra_slip))
        #: intended -> executed action probabilities, ``slip[a, e]``: the extra slip's replacement, then its
        #: own success or slip
        self.slip = self._slip_matrix(self.success)
        if c.extra_slip:
            self.slip = self.extra_slip @ self.slip

    def _slip_matrix(self, success: np.ndarray) -> np.ndarray:
        """``(A, A)``: action ``a`` as intended with ``success[a]``, otherwise one of the others uniformly; noop never slips."""
        A = self.n_actions
        slip = np.broadcast_to((1.0 - success[:, None]) / (A - 1), (A, A)).copy()
        np.fill_diagonal(slip, success)
        slip[self.NOOP] = 0.0
        slip[self.NOOP, self.NOOP] = 1.0
        return slip

    def spread_level(self, n_left):
        """Interaction-context level of a table with ``n_left`` balls (array or int): always 0 on
        the compact table; on the long table ``min(n_left, spread_levels - 1)``."""
        if not self.config.long_table:
            return np.zeros_like(np.asarray(n_left))
        return np.minimum(n_left, self.config.spread_levels - 1)

    @property
    def n_spread_levels(self) -> int:
        return self.config.spread_levels if self.config.long_table else 1

    def near(self, level) -> np.ndarray:
        """Probability that two arms reaching at once on a table at ``level`` go for balls within
        the reach clearance (1 on the compact table; ``near(n)`` of :attr:`TaskConfig.long_table`)."""
        n = np.asarray(level, dtype=float)
        if not self.config.long_table:
            return np.ones_like(n)
        c = self.config.reach_clearance
        with np.errstate(divide="ignore", invalid="ignore"):
            p = n * c ** (n - 1) - (n - 1) * c ** n
        return np.where(n <= 0, 0.0, np.clip(p, 0.0, 1.0))

    def level_collision(self) -> np.ndarray:
        """``(n_spread_levels, K, K)``: each pair of interaction kinds' collision probability at each
        spread level, ``[level, e, l]``: :attr:`TaskConfig.level_collision` where given (physics measured
        it), else ``collision_prob[e, l] * near(level)``."""
        if self.config.level_collision is not None:
            return np.asarray(self.config.level_collision, dtype=float)
        return self.near(np.arange(self.n_spread_levels))[:, None, None] * self.collision_prob[None]

    def _fields(self) -> None:
        """The named fields of one robot's state and of the joint state."""
        c = self.config
        left = [f"left_{col}" for col in c.colors]
        left_radices = [n + 1 for n in self.counts]
        #: one robot's state ``[location, arm, held, left_<color>..., transit]`` (``BallSort-v0``'s observation)
        self.solo_fields = Fields(["location", "arm", "held", *left, "transit"],
                                  [self.n_locations, 2, self.n_held, *left_radices, self.drive_steps])
        #: the two robots' joint state (``_E`` the expert's fields, ``_L`` the learner's); each robot's team
        #: observation has these fields with its own first (:meth:`team_view`)
        self.team_fields = Fields(
            ["location_E", "arm_E", "held_E", "location_L", "arm_L", "held_L", *left, "lock", "transit_E", "transit_L"],
            [self.n_locations, 2, self.n_held] * 2 + left_radices + [c.lock_steps + 1, self.drive_steps, self.drive_steps])

    def crowd_fields(self, n_robots: int) -> Fields:
        """The joint state of ``n_robots`` robots at one table (:mod:`sortenv.crowd`): each robot's
        ``location_<i>, arm_<i>, held_<i>``, the balls left, ``lock`` (steps the locked arms stay locked)
        and ``locked`` (which robots' arms are locked, bit ``i`` for robot ``i``), each robot's ``transit_<i>``."""
        c, n = self.config, int(n_robots)
        left = [f"left_{col}" for col in c.colors]
        names = [f"{f}_{i}" for i in range(n) for f in ("location", "arm", "held")] + left + ["lock", "locked"] + [
            f"transit_{i}" for i in range(n)]
        radices = [self.n_locations, 2, self.n_held] * n + [k + 1 for k in self.counts] + [c.lock_steps + 1, 2 ** n] + [
            self.drive_steps] * n
        return Fields(names, radices)

    def team_view(self, role: int) -> np.ndarray:
        """Field order of robot ``role``'s team observation (0 expert, 1 learner) over the joint state's
        fields: its own fields take the ``_E`` places (an involution: the learner's view swaps roles)."""
        F = self.team_fields
        if role == 0:
            return np.arange(len(F))
        swap = {"_E": "_L", "_L": "_E"}
        return np.array([F[n[:-2] + swap[n[-2:]]] if n[-2:] in swap else F[n] for n in F.names])

    def goto_bin(self, b: int) -> int:
        """Action index of driving to the bin of color ``b``."""
        return 1 + b

    def bin_location(self, b: int) -> int:
        return 2 + b

    # --- the rules, vectorised over arrays of local-state fields -------------------------
    def valid(self, action: int, loc, arm, held, left_total, transit=0):
        """Whether ``action``'s precondition holds (boolean array over the given fields).
        En route (``transit > 0``) only ``noop`` does."""
        loc, arm, held, left_total, transit = map(np.asarray, (loc, arm, held, left_total, transit))
        a = action
        if a != self.NOOP and 0 <= a < self.n_actions:
            return self._valid(a, loc, arm, held, left_total) & (transit == 0)
        return self._valid(a, loc, arm, held, left_total)

    def _valid(self, a: int, loc, arm, held, left_total):
        if a == self.GOTO_TABLE:
            return (arm == RETRACTED) & (loc != self.TABLE)
        if 1 <= a <= self.n_colors:
            return (arm == RETRACTED) & (loc != self.bin_location(a - 1))
        if a == self.EXTEND:
            return arm == RETRACTED
        if a == self.CLOSE:
            return (loc == self.TABLE) & (arm == EXTENDED) & (held == self.NOTHING) & (left_total > 0)
        if a == self.PICKUP:
            return arm == EXTENDED
        if a == self.DROP:
            return held != self.NOTHING
        if a == self.NOOP:
            return np.ones(np.broadcast(loc, arm, held, left_total).shape, dtype=bool)
        raise ValueError(f"action {a!r} is not one of 0..{self.n_actions - 1} ({', '.join(self.actions)})")

    def describe_action(self, a: int) -> str:
        return self.actions[a]

    def check_action(self, action: Any, who: str = "the robot") -> int:
        """Return ``action`` as an int, or raise a ``ValueError`` that names ``who`` and the allowed actions."""
        allowed = ", ".join(f"{i}={n}" for i, n in enumerate(self.actions))
        if isinstance(action, (bool, np.bool_)):
            raise ValueError(f"invalid action {action!r} for {who}: a bool is not an action; allowed: {allowed}")
        if isinstance(action, np.ndarray):
            if action.shape != () or action.dtype.kind not in "iu":
                raise ValueError(f"invalid action {action!r} for {who}: expected one integer; allowed: {allowed}")
            action = action.item()
        if not isinstance(action, (int, np.integer)):
            raise ValueError(f"invalid action {action!r} ({type(action).__name__}) for {who}: "
                             f"expected an integer; allowed: {allowed}")
        a = int(action)
        if not 0 <= a < self.n_actions:
            raise ValueError(f"invalid action {a} for {who}: out of range; allowed: {allowed}")
        return a
