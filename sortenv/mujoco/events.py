"""Events read from the physics, tick by tick: balls coming to rest in bins (the reward features),
balls falling to the floor, and the robot-robot contact state machine (minor and major collisions).

:class:`Events` is fed, after every control step, the contact summary of that instant
(:class:`~sortenv.mujoco.physics.ContactSummary`) and the balls that were reclassified
(``(ball, bin footprint, bin it rests in)``, from :meth:`Physics.classify`); it never reads
MuJoCo itself, so it can be driven by synthetic summaries (``tests/test_mujoco_events.py``).

* A ball that comes to rest in a bin for the first time fires ``<Color>In<Bin>`` for the robot
  that last held it (none if no robot ever did) and counts as sorted correctly or wrongly.
* A ball touching the floor outside every bin footprint counts as fallen, once.
* Robot-robot contact, per pair of robots (with two robots the one pair): a contact that ends within
  :data:`LOCK_TIME` seconds with no held ball lost is a **minor** collision (labelled when it ends);
  one lasting longer (the arms are locked), or during which a ball one of the pair held when it began
  is let go (and not into a bin), is **major** (labelled at once).  A tick's label is the worst of its
  pairs'.  The severity order is :data:`sortenv.team.OUTCOMES`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sortenv.mujoco.physics import ContactSummary
from sortenv.team import SEVERITY

__all__ = ["COUNTS", "LOCK_TIME", "Events"]

LOCK_TIME = 1.0
"""Seconds of continuous robot-robot contact after which the arms count as locked (a major collision)."""
COUNTS = ("collisions_minor", "collisions_major", "sorted_correctly", "sorted_wrongly", "balls_fell", "robot_contacts")
"""The event counters (reported in ``info``)."""


@dataclasses.dataclass
class Contact:
    """The robot-robot contact under way (``on``), how long it has lasted, whether it is major yet,
    and the balls held when it began."""

    on: bool = False
    duration: float = 0.0
    major: bool = False
    held0: tuple = ()


class Events:
    """One episode's events.  ``ball_color[i]`` is ball ``i``'s color, ``sort_feature[color, bin]``
    the reward feature of that color resting in that bin (:attr:`sortenv.task.Task.sort_feature`)."""

    def __init__(self, ball_color: np.ndarray, sort_feature: np.ndarray, dt: float):
        self.ball_color = np.asarray(ball_color, dtype=np.int64)
        self.sort_feature = np.asarray(sort_feature)
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        n = len(self.ball_color)
        #: bin each ball came to rest in (-1: not yet), whether it fell, the robot that last held it
        self.in_bin = np.full(n, -1, dtype=np.int64)
        self.fell = np.zeros(n, dtype=bool)
        self.last_holder = np.full(n, -1, dtype=np.int64)
        #: the contact under way between each pair ``(i, j)``, ``i < j``, of robots that touch
        self.pair_contacts: dict[tuple[int, int], Contact] = {}
        #: the pairs whose contact became major on the latest tick
        self.major_pairs: tuple[tuple[int, int], ...] = ()
        self.counts = dict.fromkeys(COUNTS, 0)
        #: ``by_pair[(i, j)] = [minor, major]``: the collisions of each pair of robots that collided
        self.by_pair: dict[tuple[int, int], list[int]] = {}

    @property
    def contact(self) -> Contact:
        """The contact under way between the first two robots (with two robots, the robot-robot contact)."""
        c = self.pair_contacts.get((0, 1))
        return c if c is not None else Contact()

    @property
    def locked(self) -> bool:
        """A major contact is under way (the discrete model's locked arms)."""
        return any(c.major for c in self.pair_contacts.values())

    def locked_robots(self) -> tuple[int, ...]:
        """The robots (indices) of every pair whose major contact is under way, sorted."""
        return tuple(sorted({k for pair, c in self.pair_contacts.items() if c.major for k in pair}))

    def update(self, s: ContactSummary, reclassified, phi: np.ndarray) -> str:
        """Read one tick: ``reclassified`` yields ``(ball, footprint, rest)`` for the balls whose place
        was read again; reward features are added to ``phi[robot, feature]``.  Returns the tick's
        collision label (``"none"``, ``"minor"`` or ``"major"``)."""
        if s.n_held:
            held = s.held_by >= 0
            self.last_holder[held] = s.held_by[held]
        else:
            held = None
        for i, inside, rest in reclassified:
            self._ball(i, inside, rest, s, phi)
        return self._contact(s, held)

    def _ball(self, i: int, inside: int, rest: int, s: ContactSummary, phi: np.ndarray) -> None:
        if rest >= 0 and self.in_bin[i] < 0:  # a ball comes to rest in a bin: the reward features
            self.in_bin[i] = rest
            c = int(self.ball_color[i])
            k = int(self.last_holder[i])
            if k >= 0:
                phi[k, self.sort_feature[c, rest]] += 1.0
            self.counts["sorted_correctly" if c == rest else "sorted_wrongly"] += 1
        if s.floor_contact[i] and not self.fell[i] and inside < 0:
            self.fell[i] = True
            self.counts["balls_fell"] += 1

    def _contact(self, s: ContactSummary, held) -> str:
        """The contact state machine of every pair of robots; the tick's label is the worst of theirs."""
        touching = s.pairs()
        label, majors = "none", []
        pairs = touching if not self.pair_contacts else sorted(set(touching) | set(self.pair_contacts))
        for pair in pairs:
            lab = self._pair(pair, pair in touching, s, held)
            if lab == "major":
                majors.append(pair)
            if SEVERITY[lab] > SEVERITY[label]:
                label = lab
        self.major_pairs = tuple(majors)
        return label

    def _pair(self, pair: tuple[int, int], on: bool, s: ContactSummary, held) -> str:
        """One pair's contact: minor when it ends in time with nothing lost, major when locked or a ball is lost."""
        c = self.pair_contacts.get(pair)
        if on:
            if c is None:
                mine = None if held is None else held & ((s.held_by == pair[0]) | (s.held_by == pair[1]))
                c = self.pair_contacts[pair] = Contact(on=True, held0=tuple(np.flatnonzero(mine)) if mine is not None else ())
                self.counts["robot_contacts"] += 1
            c.duration += self.dt
            if not c.major and (c.duration > LOCK_TIME or self._lost(c, s)):
                return self._major(c, pair)
            return "none"
        del self.pair_contacts[pair]
        if not c.major and self._lost(c, s):
            return self._major(c, pair)
        if not c.major:
            self.counts["collisions_minor"] += 1
            self.by_pair.setdefault(pair, [0, 0])[0] += 1
            return "minor"
        return "none"

    def _lost(self, c: Contact, s: ContactSummary) -> bool:
        return any(s.held_by[i] < 0 and self.in_bin[i] < 0 for i in c.held0)

    def _major(self, c: Contact, pair: tuple[int, int]) -> str:
        c.major = True
        self.counts["collisions_major"] += 1
        self.by_pair.setdefault(pair, [0, 0])[1] += 1
        return "major"

