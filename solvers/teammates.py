"""A population of teammates for ad hoc teamwork: named, documented, split into training and held out.

Ad hoc teamwork means teaming up with a robot you did not design.  Each :class:`Teammate` of
:data:`TEAMMATES` is one such robot, defined where the suite already defines robots:

* its **preferences** are its true reward weights (``TaskConfig.weights``, over the task's features):
  the learner must recover them from one demonstration by IRL, as for the paper's expert;
* its **competence** is a property of the task (``TaskConfig.success_prob``: how often an action
  slips).  The discrete model has one slip model for both robots, so a clumsier teammate works
  at a clumsier table: the learner slips as often (said in the README); in physics the same slip is
  acted out on top of the skills' measured rates (``TaskConfig.extra_slip``, :func:`physics_config`);
* its **habits** are what it does beyond its preferences: ``"one_end"`` works from one end of a
  long table (:func:`sortenv.task.long_table_task`: each robot reaches for the ball nearest its end),
  ``"arm_out"`` leaves its arm out over the table while it waits for the other robot (a policy
  habit, :func:`habit_policy`, with ``TaskConfig.hold_interactions`` on: a held arm is in the
  other's way).  The arm-out habit shows only when the other robot is at the table, so a solo
  demonstration cannot show it; the learner meets it at the table.

``Teammate.config(base)`` is the task the teammate works in (``base`` with its changes), so the
same definition drives :class:`solvers.worlds.DiscreteWorld` (the expert of every run is
:class:`solvers.agents.ExpertAgent` of that config) and, for the weights, ``MujocoWorld``; what
physics expresses it as :func:`physics_config` says (a clumsy table's slip acted out on top of physics' own
rates); what it cannot express :func:`physics_gap` says, and :func:`physics_teammates` are the others.
``split`` is ``"train"`` or ``"held_out"``: the method's defaults (penalties, collision cost,
learning episodes) were chosen on the paper's expert, and no reference agent is tuned on a
held-out teammate.

What the teammate wants of a table is read from its weights (:func:`wanted_bins`): each color
goes to the bin of its largest sort weight if that weight is positive, and is left alone
otherwise; :func:`goal_states` marks the states where nothing it wants is left undone.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from sortenv.task import EXTENDED, Task, TaskConfig, feature_names, long_table_task

__all__ = ["SPLITS", "TEAMMATES", "Teammate", "goal_states", "habit_policy", "physics_config", "physics_gap", "physics_teammates",
           "puts_balls_back", "sort_weights", "teammate", "teammates", "wanted_bins"]

SPLITS = ("train", "held_out")
HABITS = (None, "arm_out")


def sort_weights(colors, into: Callable[[int, int, int], float], action_penalty: float = -1.0) -> dict[str, float]:
    """Weights by feature name for ``colors``: ``into(color, bin, n_colors)`` for dropping a ball of that
    color into that bin, ``action_penalty`` for every action (feature order of :func:`sortenv.task.feature_names`)."""
    names = feature_names(colors)
    cap = [c[:1].upper() + c[1:] for c in colors]
    w = {f"{cap[i]}In{cap[j]}": float(into(i, j, len(colors))) for i in range(len(colors)) for j in range(len(colors))}
    w["ActionPenalty"] = float(action_penalty)
    return {n: w[n] for n in names}


@dataclasses.dataclass(frozen=True)
class Teammate:
    """One teammate of the population.

    ``into(color, bin, n_colors)`` gives its sort weights (``None``: the configuration's default, the paper's
    +10/-10), ``changes`` other ``TaskConfig`` fields it brings (slip, the table), ``long_table`` builds
    its task on :func:`sortenv.task.long_table_task`, ``habit`` a policy habit (:data:`HABITS`)."""

    name: str
    split: str
    doc: str
    into: Callable[[int, int, int], float] | None = None
    changes: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    long_table: bool = False
    habit: str | None = None

    def __post_init__(self):
        if self.split not in SPLITS:
            raise ValueError(f"Teammate {self.name!r}: split={self.split!r} is invalid: allowed {SPLITS}")
        if self.habit not in HABITS:
            raise ValueError(f"Teammate {self.name!r}: habit={self.habit!r} is invalid: allowed {HABITS}")

    def config(self, base: TaskConfig | None = None) -> TaskConfig:
        """The task this teammate works in: ``base`` (default ``TaskConfig()``) with its changes."""
        base = base if base is not None else TaskConfig()
        changes = dict(self.changes)
        if self.into is not None:
            changes["weights"] = sort_weights(base.colors, self.into)
        if self.habit == "arm_out":
            changes["hold_interactions"] = True
        if self.long_table:
            keep = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)
                    if f.name in ("n_balls", "colors", "mix", "discount", "max_steps", "weights")}
            return long_table_task(**(keep | changes))
        return base.replace(**changes)


def _paper(i, j, n):
    return 10.0 if i == j else -10.0


def _shift(i, j, n):
    """Each color into the next color's bin (cyclic: red into green, green into red)."""
    return 10.0 if j == (i + 1) % n else -10.0


def _first_only(i, j, n):
    if i == 0:
        return 50.0 if j == 0 else -10.0
    return 0.0 if i == j else -10.0


def _first_first(i, j, n):
    if i != j:
        return -10.0
    return 300.0 if i == 0 else 10.0


#: the population, by name (module docstring); ``teammates(split)`` lists one split
TEAMMATES: dict[str, Teammate] = {t.name: t for t in (
    Teammate("paper", "train", "The paper's expert: each color into its own bin (+10), a wrong sort -10, -1 per action.",
             into=_paper),
    Teammate("mis_sorter", "train", "Sorts every ball into the other color's bin (+10 for a wrong sort by the paper's "
             "standard, -10 for a right one): the learner must follow it, not correct it.", into=_shift),
    Teammate("red_first", "train", "Wants the first color (red) sorted before any other (+300 against +10): a ball "
             "of another color drawn while red is left goes back on the table.", into=_first_first),
    Teammate("clumsy", "train", "The paper's preferences at a clumsy table: an action succeeds 75 % of the time "
             "(the paper's 90 %); slip is a task property, so the learner slips as often.",
             into=_paper, changes={"success_prob": 0.75}),
    Teammate("red_only", "held_out", "Sorts only the first color (red, +50 into its bin; -10 into another); the "
             "others it leaves where they are (0 into their own bin): done when no red ball is left to sort.",
             into=_first_only),
    Teammate("arm_out", "held_out", "The paper's preferences, with a habit: at the table with its hand empty, it "
             "leaves its arm out over the table while the other robot works there (arm extended), and an arm held "
             "out is in the other's way (hold interactions on).", into=_paper, habit="arm_out"),
    Teammate("one_end", "held_out", "The paper's preferences on a long table (a processing line), working from its "
             "end: it reaches for the ball nearest its own end, so two arms interfere only when the two balls "
             "nearest their ends lie close together.", into=_paper, long_table=True),
)}


def puts_balls_back(mate: Teammate, base: TaskConfig | None = None) -> int:
    """How many states of ``mate``'s optimal solo policy (its weights, at ``base``'s table, default 12 balls)
    drop a held ball at the table, putting it back (0: it never does; ``red_first`` and ``red_only`` do)."""
    from solvers.agents import ExpertAgent
    from sortenv.tabular import SoloModel

    solo = SoloModel(mate.config(base))
    t = solo.task
    drop = t.actions.index("drop")
    return int(((solo.loc == t.TABLE) & (solo.held != t.NOTHING) & (ExpertAgent(solo).policy == drop)).sum())


def physics_config(mate: Teammate, base: TaskConfig | None = None) -> TaskConfig:
    """The task ``mate`` works in as the MuJoCo world expresses it: :meth:`Teammate.config`, with

    * a clumsy table's ``success_prob`` acted out as :attr:`sortenv.task.TaskConfig.extra_slip` ``= 1 -
      success_prob`` (in physics ``success_prob`` is the calibration's measured skill rates, near 1, and the env
      replaces that share of the actions by others, as the discrete slip does), both robots, as in the
      discrete world;
    * for a teammate whose policy puts drawn balls back (:func:`puts_balls_back`), the skills that put a ball
      back on a free slot and draw another (``TaskConfig.put_back="free_slot"``: physics' ``close`` takes the
      nearest free ball, where the discrete model draws a color afresh)."""
    cfg = mate.config(base)
    if "success_prob" in mate.changes:
        p = float(mate.changes["success_prob"])
        base_p = (base if base is not None else TaskConfig()).success_prob
        cfg = cfg.replace(success_prob=base_p, extra_slip=1.0 - p)
    if puts_balls_back(mate, base):
        cfg = cfg.replace(put_back="free_slot")
    return cfg


def physics_gap(mate: Teammate) -> str | None:
    """Why the MuJoCo world cannot express ``mate`` faithfully (``None``: it can).

    ``MujocoWorld`` takes a teammate's weights (its preferences) and plans over the physics calibration,
    where a held arm is in the other's way (``hold_interactions`` on; the long table's calibration for a
    teammate on the long table), and the teammate acts by its own policy there, habit included; a clumsy
    table's slip is acted out on top of physics' own rates (:func:`physics_config`); every other
    ``TaskConfig`` change is a discrete-model setting with no physics counterpart: running it anyway would
    run another teammate under its name.  A policy that puts balls back (:func:`puts_balls_back`) is
    expressed by the skills that set a ball down on a free slot and pass over it at the next reach
    (:func:`physics_config`)."""
    other = sorted(set(mate.changes) - {"weights", "hold_interactions", "success_prob"})
    if other:
        return (f"teammate {mate.name!r} changes TaskConfig fields {other}, which the MuJoCo world takes from the "
                "physics calibration, not from the teammate")
    return None


@functools.cache
def physics_teammates() -> tuple[str, ...]:
    """The teammates the MuJoCo world expresses faithfully (:func:`physics_gap`), the ``--sim mujoco`` default."""
    return tuple(n for n, t in TEAMMATES.items() if physics_gap(t) is None)


def teammate(name: str) -> Teammate:
    """The teammate called ``name`` (a ``ValueError`` lists the population otherwise)."""
    try:
        return TEAMMATES[name]
    except KeyError:
        raise ValueError(f"unknown teammate {name!r}; the population is {sorted(TEAMMATES)}") from None


def teammates(split: str | None = None) -> tuple[Teammate, ...]:
    """The teammates of one split (``"train"``, ``"held_out"``) or, with ``None``, all of them."""
    if split is not None and split not in SPLITS:
        raise ValueError(f"split={split!r} is invalid: allowed {SPLITS} or None")
    return tuple(t for t in TEAMMATES.values() if split is None or t.split == split)


def wanted_bins(task: Task) -> np.ndarray:
    """``(C,)`` the bin each color should go to by ``task``'s weights (its largest sort weight, when
    positive), ``-1`` for a color the teammate wants left alone."""
    w = task.weights[task.sort_feature]  # w[color, bin]
    best = w.argmax(axis=1)
    return np.where(w.max(axis=1) > 0, best, -1)


def goal_states(task: Task, left: np.ndarray, held: np.ndarray) -> np.ndarray:
    """Which states leave nothing the teammate wants undone: no ball of a wanted color (:func:`wanted_bins`)
    on the table or in a hand.  ``left`` is ``(S, C)`` balls left per color, ``held`` ``(S, H)`` what each
    robot holds (0 nothing, ``1 + c`` color ``c``)."""
    want = wanted_bins(task) >= 0
    undone = (left[:, want] > 0).any(axis=1)
    for c in np.flatnonzero(want):
        undone |= (held == 1 + c).any(axis=1)
    return ~undone


def habit_policy(team, habit: str | None, expert_policy: np.ndarray) -> np.ndarray:
    """The teammate's joint policy ``(S,)``: ``expert_policy`` (its preferences' optimal policy over
    joint states, :func:`solvers.ba_dec_mdp.expert_joint_policy`) with its ``habit`` applied.

    ``"arm_out"``: where it is at the table with its hand empty and the other robot is at the table
    with its arm extended (working there), it holds its arm out over the table and waits: ``extend``
    if its arm is in, ``noop`` once it is out; it goes on as before when the other's arm is in."""
    pi = np.asarray(expert_policy, dtype=np.int64).copy()
    if habit is None:
        return pi
    if habit != "arm_out":
        raise ValueError(f"habit={habit!r} is invalid: allowed {HABITS}")
    t, F = team.task, team.fields
    names = team.codec.names
    col = {n: F[:, names.index(n)] for n in ("arm_E", "held_E", "arm_L")}
    waits = (team.interaction & ~team.locked & ~team.terminal & (col["held_E"] == t.NOTHING)
             & (col["arm_L"] == EXTENDED) & (team.left.sum(axis=1) > 0))
    pi[waits] = np.where(col["arm_E"][waits] == EXTENDED, t.NOOP, t.EXTEND)
    return pi
