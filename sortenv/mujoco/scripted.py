"""Scripted high-level policies on the discrete task state (for tests, demos and benchmarks)."""

from __future__ import annotations

import numpy as np

from sortenv.task import EXTENDED, Task

__all__ = ["sort_policy", "team_sort_policy"]


def sort_policy(task: Task, local_state) -> int:
    """The obvious sorter on ``[location, arm, held, left_<color>...]``: fetch a ball, carry it
    to the bin of its color, drop it; retry a close that came up empty."""
    loc, arm, held = (int(v) for v in local_state[:3])
    left = int(np.sum(local_state[3:3 + task.n_colors]))
    if held != task.NOTHING:
        if arm == EXTENDED:
            return task.PICKUP
        b = held - 1
        return task.DROP if loc == task.bin_location(b) else task.goto_bin(b)
    if arm == EXTENDED:
        return task.CLOSE if loc == task.TABLE and left > 0 else task.PICKUP
    if left == 0:
        return task.NOOP
    return task.EXTEND if loc == task.TABLE else task.GOTO_TABLE


def team_sort_policy(task: Task, team_obs, *, yield_to_other: bool) -> int:
    """:func:`sort_policy` on the own fields of a team observation ``[own loc, arm, held, other
    loc, arm, held, left..., lock, transits]``; a robot that yields waits (noop) instead of reaching into
    the table while the other robot's arm is out over it, or for the last ball while the other
    robot is at the table with an empty hand."""
    C = task.n_colors
    own = np.r_[team_obs[:3], team_obs[6:6 + C]]
    a = sort_policy(task, own)
    if not yield_to_other or a not in (task.EXTEND, task.CLOSE):
        return a
    o_loc, o_arm, o_held = (int(v) for v in team_obs[3:6])
    if o_loc == task.TABLE and (o_arm == EXTENDED or (int(np.sum(own[3:])) <= 1 and o_held == task.NOTHING)):
        return task.NOOP
    return a
