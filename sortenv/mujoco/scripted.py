"""Scripted high-level policies on the discrete task state (for tests, demos and benchmarks).

Fields are read by name (the solo codec's names, :func:`sortenv.tabular.local_codec`; the team
observation's, :func:`sortenv.mujoco.observation.task_fields`), never by offset."""

from __future__ import annotations

import functools

import numpy as np

from sortenv.task import EXTENDED, Task, TaskConfig


@functools.lru_cache(maxsize=16)
def _fields(config: TaskConfig) -> tuple[dict[str, int], dict[str, int], list[int], list[int]]:
    """Index by name of the solo state's and the team observation's fields, and where the
    ``left_<color>`` fields sit in each (a pure function of the configuration, cached)."""
    from sortenv.mujoco.observation import task_fields
    from sortenv.tabular import local_codec

    solo = local_codec(Task(config)).names
    team = task_fields(solo, 2)
    s, t = {f: k for k, f in enumerate(solo)}, {f: k for k, f in enumerate(team)}
    left = [f for f in solo if f.startswith("left_")]
    return s, t, [s[f] for f in left], [t[f] for f in left]

__all__ = ["crowd_sort_policy", "sort_policy", "team_sort_policy"]


def sort_policy(task: Task, local_state) -> int:
    """The obvious sorter on ``[location, arm, held, left_<color>...]``: fetch a ball, carry it
    to the bin of its color, drop it; retry a close that came up empty."""
    f, _, left_at, _ = _fields(task.config)
    loc, arm, held = (int(local_state[f[n]]) for n in ("location", "arm", "held"))
    left = int(np.sum(np.asarray(local_state)[left_at]))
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
    sf, tf, _, team_left = _fields(task.config)
    obs = np.asarray(team_obs)
    own = np.zeros(len(sf), dtype=np.int64)  # the robot's own local state ([location, arm, held, left..., transit])
    for name, k in sf.items():
        own[k] = obs[tf[name]]
    a = sort_policy(task, own)
    if not yield_to_other or a not in (task.EXTEND, task.CLOSE):
        return a
    o_loc, o_arm, o_held = (int(obs[tf[f"other_{n}"]]) for n in ("location", "arm", "held"))
    left = int(np.sum(obs[team_left]))
    if o_loc == task.TABLE and (o_arm == EXTENDED or (left <= 1 and o_held == task.NOTHING)):
        return task.NOOP
    return a


def crowd_sort_policy(task: Task, fields, obs, *, yield_to_others: bool = False) -> int:
    """:func:`sort_policy` on the own fields of a robot's task vector in a team of any size, read by
    name from ``fields`` (the env's ``sim.task_fields``: its own ``location``, ``arm``, ``held``, the
    ``left_<color>`` and ``transit`` fields, the others' prefixed ``other_``); a robot that yields waits
    (noop) instead of reaching out over the table (``extend``) while another robot at the table has its arm
    out (only the reach waits: robots whose arms are out all carry on, so none waits for ever)."""
    sf, _, _, _ = _fields(task.config)
    at = {f: k for k, f in enumerate(fields)}
    v = np.asarray(obs)
    own = np.array([v[at[name]] for name in sorted(sf, key=sf.get)], dtype=np.int64)
    a = sort_policy(task, own)
    if not yield_to_others or a != task.EXTEND or own[sf["location"]] != task.TABLE:
        return a
    for f, k in at.items():
        if f.startswith("other_") and f.endswith("_location") and v[k] == task.TABLE:
            if v[at[f[: -len("location")] + "arm"]] == EXTENDED:
                return task.NOOP
    return a
