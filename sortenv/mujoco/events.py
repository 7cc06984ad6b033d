"""Events read from the physics, tick by tick: balls coming to rest in bins (the reward features),
balls falling to the floor, and the robot-robot contact state machine (minor and major collisions).

:class:`Events` is fed, after every control step, the contact summary of that instant
(:class:`~sortenv.mujoco.physics.ContactSummary`) and the balls that were reclassified
(``(ball, bin footprint, bin it rests in)``, from :meth:`Physics.classify`); it never reads
MuJoCo itself, so it can be driven by synthetic summaries (``tests/test_mujoco_events.py``).

* A ball that comes to rest in a bin for the first time fires ``<Color>In<Bin>`` for the robot
  that last held it (none if no robot ever did) and counts as sorted correctly or wrongly.
* A ball touching the floor outside every bin footprint counts as fallen, once.
* Robot-robot contact: a contact that ends within :data:`LOCK_TIME` seconds with no held ball
  lost is a **minor** collision (labelled when it ends); one lasting longer (the arms are locked),
  or during which a ball held when it began is let go (and not into a bin), is **major**
  (labelled at once).  The severity order is :data:`sortenv.team.OUTCOMES`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sortenv.mujoco.physics import ContactSummary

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
        self.contact = Contact()
        self.counts = dict.fromkeys(COUNTS, 0)

    @property
    def locked(self) -> bool:
        """A major contact is under way (the discrete model's locked arms)."""
        return self.contact.on and self.contact.major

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
        """The contact state machine: minor when it ends in time with nothing lost, major when locked or a ball is lost."""
        c = self.contact
        label = "none"
        if s.robots_touch:
            if not c.on:
                self.contact = c = Contact(on=True, held0=tuple(np.flatnonzero(held)) if held is not None else ())
                self.counts["robot_contacts"] += 1
            c.duration += self.dt
            if not c.major and (c.duration > LOCK_TIME or self._lost(c, s)):
                label = self._major(c)
        elif c.on:
            if not c.major and self._lost(c, s):
                label = self._major(c)
            elif not c.major:
                self.counts["collisions_minor"] += 1
                label = "minor"
            self.contact = Contact()
        return label

    def _lost(self, c: Contact, s: ContactSummary) -> bool:
        return any(s.held_by[i] < 0 and self.in_bin[i] < 0 for i in c.held0)

    def _major(self, c: Contact) -> str:
        c.major = True
        self.counts["collisions_major"] += 1
        return "major"

