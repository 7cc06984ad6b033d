"""The MuJoCo world read as the discrete abstraction: joint states and synchronous joint steps.

The team env in skills mode is asynchronous (a step returns when either robot's skill ends);
the discrete model of :mod:`sortenv.team` is synchronous (both robots start an action at
once).  This module is the one bridge between them, built on the env's public surface only
(``obs[a]["task"]``, ``obs[a]["action_mask"]``, ``infos[a]["busy"]``,
``infos[a]["collision"]``, ``infos[a]["robots_in_contact"]``):

* :func:`blink` -- an action whose precondition fails for a robot (it ends after one control
  step), so a robot that is done early can wait for the other without starting anything;
* :func:`joint_step` -- start one action per robot at once and step until both skills ended
  and the robots are apart: the discrete model's joint step, with the worst collision label
  the physics reported meanwhile;
* :class:`TableEnvs` / :func:`drive_to_table` -- two-robot episodes that start with both robots
  at the table and a random number of balls on it (interaction trials and learning episodes);
* :func:`project_team_vector` / :func:`joint_state` -- the (nearest valid) joint state index
  of :class:`sortenv.team.TeamModel` from a robot's team task vector read by the observer;
  :func:`project_async_vector` the same for the async observation (``timing="async"``) and
  :class:`sortenv.async_team.AsyncTeamModel`.
"""

from __future__ import annotations

import numpy as np

from sortenv.task import RETRACTED, Task, TaskConfig
from sortenv.team import worse

__all__ = ["TableEnvs", "blink", "drive_to_table", "joint_state", "joint_step", "project_async_vector", "project_crowd_state",
           "project_team_vector"]


def blink(task: Task, mask) -> int:
    """An action whose precondition fails for this robot (ends after one control step), else noop."""
    bad = np.flatnonzero(np.asarray(mask) == 0)
    return int(bad[0]) if bad.size else int(task.NOOP)


def joint_step(env, obs, infos, actions: dict[str, int], *, settle: float = 1.5, delay: dict[str, float] | None = None):
    """Start ``actions`` (a dict with an action for each free robot) and step until no robot is busy
    and the robots are out of contact (at most ``settle`` extra simulated seconds); a robot that is
    done early blinks (:func:`blink`).  ``delay`` ``{robot: seconds}``: that robot blinks until so
    many simulated seconds have passed and starts its action then (the two skills overlap with a
    phase offset, as robots on their own clocks do).  Returns ``(obs, infos, worst collision label,
    steps)``."""
    task = env.task
    worst = "none"
    first = True
    n = 0
    t_end = None
    pending = dict(delay or {})
    t0 = infos["expert"]["elapsed_time"]
    while env.agents:
        if first:
            act = {a: (blink(task, obs[a]["action_mask"]) if a in pending else x) for a, x in actions.items()}
            first = False
        elif pending:
            now = infos["expert"]["elapsed_time"] - t0
            act = {}
            for a in env.agents:
                if infos[a]["busy"]:
                    act[a] = task.NOOP
                elif a in pending and now >= pending[a]:
                    act[a] = actions[a]
                    del pending[a]
                else:
                    act[a] = blink(task, obs[a]["action_mask"])
        else:
            busy = {a: infos[a]["busy"] for a in env.agents}
            if not any(busy.values()):
                if not infos["expert"]["robots_in_contact"]:
                    break
                t_end = infos["expert"]["elapsed_time"] if t_end is None else t_end
                if infos["expert"]["elapsed_time"] - t_end > settle:
                    break
            act = {a: (task.NOOP if busy[a] else blink(task, obs[a]["action_mask"])) for a in env.agents}
        obs, _, _, _, infos = env.step(act)
        n += 1
        worst = worse(infos["expert"]["collision"], worst)
    return obs, infos, worst, n


def project_team_vector(team, task_vector) -> np.ndarray:
    """The nearest valid joint state of ``team`` to a per-agent team task vector read from physics.

    The observer reads each field on its own, so a reading can be one the discrete model has no
    state for: ``lock`` set while a major contact lasts although the arms are not both extended
    with empty hands (the discrete locked configuration), or, with sensor noise, the other robot
    read as holding a ball the table count already has, or a robot read driving with its arm out
    (knocked while it drives off).  In that order: ``lock`` is cleared, a driving robot's arm is
    read retracted, balls left are lowered to what the hands leave, the other robot's hand is read
    empty."""
    v = np.asarray(task_vector, dtype=np.int64).copy()
    if _valid(team, v):
        return v
    t = team.task
    C = t.n_colors
    v[6 + C] = 0
    for loc, arm, tr in ((0, 1, 7 + C), (3, 4, 8 + C)):
        if v[tr] > 0:
            if v[loc] == t.HOME:
                v[tr] = 0
            v[arm] = RETRACTED
    for c in range(C):
        v[6 + c] = max(0, min(v[6 + c], t.counts[c] - int(v[2] == 1 + c) - int(v[5] == 1 + c)))
    for fix in (None, 5, 2):
        if fix is not None:
            v[fix] = t.NOTHING
        if _valid(team, v):
            return v
    raise ValueError(f"task vector {np.asarray(task_vector).tolist()} has no valid joint state near it")


def project_crowd_state(crowd, fields) -> int:
    """The joint state index of ``crowd`` (:class:`sortenv.crowd.CrowdModel`) nearest to a joint state read
    from physics (``MujocoTeamEnv.state()`` with three robots), by :func:`project_team_vector`'s rules for
    every robot: a robot read locked but not in the locked configuration (at the table, arm extended, hand
    empty) is read free, and the lock cleared when fewer than two stay; a driving robot's arm is read
    retracted; the balls left are lowered to what the hands leave; then hands are read empty, the last
    robot's first."""
    v = np.asarray(fields, dtype=np.int64).copy()
    s = crowd.codec.state_of_full[crowd.codec.full_index(*v.tolist())]
    if s >= 0:
        return int(s)
    t, F, N = crowd.task, crowd.fields_layout, crowd.n_robots
    at = {n: F[n] for n in F.names}
    mask = int(v[at["locked"]])
    for r in range(N):
        cfg_ok = v[at[f"location_{r}"]] == t.TABLE and v[at[f"arm_{r}"]] != RETRACTED and v[at[f"held_{r}"]] == t.NOTHING
        if not cfg_ok or v[at[f"transit_{r}"]] > 0:
            mask &= ~(1 << r)
    if bin(mask).count("1") < 2:
        mask, v[at["lock"]] = 0, 0
    v[at["locked"]] = mask
    if mask == 0:
        v[at["lock"]] = 0
    for r in range(N):
        if v[at[f"transit_{r}"]] > 0:
            if v[at[f"location_{r}"]] == t.HOME:
                v[at[f"transit_{r}"]] = 0
            v[at[f"arm_{r}"]] = RETRACTED
    for c, col in enumerate(t.colors):
        held = sum(int(v[at[f"held_{r}"]] == 1 + c) for r in range(N))
        v[at[f"left_{col}"]] = max(0, min(v[at[f"left_{col}"]], t.counts[c] - held))
    for fix in [None] + [at[f"held_{r}"] for r in reversed(range(N))]:
        if fix is not None:
            v[fix] = t.NOTHING
        s = crowd.codec.state_of_full[crowd.codec.full_index(*v.tolist())]
        if s >= 0:
            return int(s)
    raise ValueError(f"joint state {np.asarray(fields).tolist()} has no valid crowd state near it")


def project_async_vector(model, task_vector, role: int) -> np.ndarray:
    """The nearest async observation of ``model`` (:class:`sortenv.async_team.AsyncTeamModel`) to
    robot ``role``'s (0 expert, 1 learner) async task vector read from physics: the synchronous
    fields projected by :func:`project_team_vector`; a running skill the model has no state for (its
    remaining time read as 0, the busy robot's fields not allowing it, or both robots read busy) is
    read as ended."""
    v = np.asarray(task_vector, dtype=np.int64).copy()
    n = len(model.task.team_fields)
    v[:n] = project_team_vector(model.team, v[:n])
    try:
        model.state_of_observation(v, role)
    except ValueError:
        v[n:] = 0
    return v


def _valid(team, v: np.ndarray) -> bool:
    try:
        team.codec.encode(*v.tolist())
    except ValueError:
        return False
    return True


def joint_state(team, task_vector) -> int:
    """Joint state index of ``team`` for the *expert's* team task vector (projected if needed)."""
    return int(team.codec.encode(*project_team_vector(team, task_vector).tolist()))


class TableEnvs:
    """Skills-mode team envs by ball count: an episode at the table starts with ``k`` balls, ``k``
    uniform in ``1..n_balls``, so the interaction states met in a sort (many balls left, down to the
    last one, which both robots reach for) are all sampled; the joint state is encoded in the full
    config's codec (fewer balls of each color fit its radices).  On the long table the ``k`` balls
    are those a sort leaves (:meth:`drive_in`)."""

    def __init__(self, config: TaskConfig, noise=None):
        self.config, self.noise = config, noise
        self.envs: dict = {}

    def env(self, rng: np.random.Generator, k: int | None = None):
        """The env of ``k`` balls (default: drawn from ``rng``)."""
        from sortenv.mujoco_team_v0 import parallel_env

        k = int(rng.integers(1, self.config.n_balls + 1)) if k is None else int(k)
        if k not in self.envs:
            self.envs[k] = parallel_env(config=self.config.replace(n_balls=k), noise=self.noise)
        return self.envs[k]

    def drive_in(self, env, seed: int):
        """:func:`drive_to_table` for an env of :meth:`env`.  On the long table its balls are those left
        mid-sort (:meth:`sortenv.mujoco.world.Layout.cleared_from_ends` of a full table of ``n_balls``,
        drawn from ``seed``): the layouts the interactions of a sort meet, not fresh ones of as few balls."""
        xy = None
        if self.config.long_table:
            xy = env.sim.layout.cleared_from_ends(np.random.default_rng([seed, 1]), self.config.n_balls)
        return drive_to_table(env, seed, ball_xy=xy)


def drive_to_table(env, seed: int, ball_xy=None):
    """Reset ``env`` with ``seed`` (the balls at ``ball_xy`` if given) and drive both robots to the
    table (one :func:`joint_step`)."""
    t = env.task
    obs, infos = env.reset(seed=seed, options=None if ball_xy is None else {"ball_xy": ball_xy})
    return joint_step(env, obs, infos, {"expert": t.GOTO_TABLE, "learner": t.GOTO_TABLE})
