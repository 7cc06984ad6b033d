"""The run loops: one evaluated episode of an agent, or of a pair, in either world, as one record.

Every loop returns the same record (:data:`RUN_FIELDS`, plus a few world-specific fields), so the
tables and plots of the main job read runs from both worlds alike.

* :func:`run_solo` / :func:`run_team` -- the discrete envs (``BallSort-v0``, the two-robot
  parallel env): each robot acts every step;
* :func:`run_physics_solo` / :func:`run_physics_team` -- the MuJoCo envs in skills mode, where the
  skills are asynchronous: a robot acts whenever it is free (a busy robot's action is ignored).

Agents follow :class:`solvers.agents.TeamAgent`: ``act(observation) -> int``; ``reset()`` is
called at the start of each run when present; ``observe(prev_infos, actions, infos)`` after every
discrete joint step (so a learner can update its model online, as
:class:`solvers.ba_dec_mdp.ReplanningLearner` does), in physics once per interacting joint step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["RUN_FIELDS", "reset_agent", "run_physics_solo", "run_physics_team", "run_solo", "run_team", "summarise_team_runs",
           "team_step"]

#: each robot's index in the joint observations (the expert's fields first)
AGENT_INDEX = {"expert": 0, "learner": 1}
#: keys of every run record
RUN_FIELDS = ("sorted_correctly", "sorted_wrongly", "time", "steps", "collisions_minor", "collisions_major",
              "floor", "finished")


def reset_agent(agent) -> None:
    """Call ``agent.reset()`` when it has one (at the start of every evaluated run)."""
    if callable(getattr(agent, "reset", None)):
        agent.reset()


def team_step(env, obs, infos, expert, learner):
    """One joint step of the two-robot discrete env: both robots act on their observations, and a
    learner with ``observe(prev_infos, actions, infos)`` is told of the step.  Returns ``(obs,
    terminations, infos)``."""
    actions = {"expert": expert.act(obs["expert"]), "learner": learner.act(obs["learner"])}
    obs, _, terms, _, after = env.step(actions)
    observe = getattr(learner, "observe", None)
    if observe is not None:
        observe(infos, actions, after)
    return obs, terms, after


def run_solo(env, agent, *, seed: int) -> dict[str, Any]:
    """One episode of ``BallSort-v0`` (or any env with its ``info``) driven by ``agent``."""
    obs, info = env.reset(seed=seed)
    term = trunc = False
    steps = 0
    while not (term or trunc):
        obs, _, term, trunc, info = env.step(agent.act(obs))
        steps += 1
    return {"sorted_correctly": info["sorted_correctly"], "sorted_wrongly": info["sorted_wrongly"],
            "time": info["elapsed_time"], "steps": steps, "collisions_minor": 0, "collisions_major": 0,
            "floor": 0, "finished": bool(term)}


def _team_record(i: dict, steps: int, finished: bool) -> dict[str, Any]:
    return {"sorted_correctly": i["sorted_correctly"], "sorted_wrongly": i["sorted_wrongly"], "time": i["elapsed_time"],
            "steps": steps, "collisions_minor": i["collisions_minor"], "collisions_major": i["collisions_major"],
            "floor": i["balls"]["floor"], "finished": bool(finished)}


def run_team(env, expert, learner, *, seed: int) -> dict[str, Any]:
    """One episode of the two-robot discrete env with ``expert`` and ``learner`` acting."""
    obs, infos = env.reset(seed=seed)
    steps = 0
    reset_agent(learner)
    term = False
    while env.agents:
        obs, terms, infos = team_step(env, obs, infos, expert, learner)
        steps += 1
        term = terms["expert"]
    return _team_record(infos["expert"], steps, term)


def summarise_team_runs(runs) -> dict[str, Any]:
    """Means over :func:`run_team` records (the time's standard deviation too), the finished count."""
    t = np.array([r["time"] for r in runs], dtype=float)
    return {"time_mean": float(t.mean()), "time_std": float(t.std(ddof=1)) if len(t) > 1 else 0.0,
            "correct_mean": float(np.mean([r["sorted_correctly"] for r in runs])),
            "wrong_mean": float(np.mean([r["sorted_wrongly"] for r in runs])),
            "minor_mean": float(np.mean([r["collisions_minor"] for r in runs])),
            "major_mean": float(np.mean([r["collisions_major"] for r in runs])),
            "finished": int(sum(bool(r["finished"]) for r in runs)), "episodes": len(runs)}


def run_physics_solo(env, expert, *, seed: int, until: Callable[[], bool] | None = None) -> dict[str, Any]:
    """One episode of the solo MuJoCo env (skills mode), ``expert`` acting on ``obs["task"]``,
    at most the configuration's ``max_steps`` steps; with ``until``, it stops as soon as ``until()``
    holds after a step (a goal short of an empty table: the ad hoc benchmark's teammate goals)."""
    obs, info = env.reset(seed=seed)
    term = trunc = False
    steps = 0
    while not (term or trunc) and steps < env.config.max_steps:
        obs, _, term, trunc, info = env.step(expert.act(obs["task"]))
        steps += 1
        if until is not None and until():
            break
    return {"sorted_correctly": info["sorted_correctly"], "sorted_wrongly": info["sorted_wrongly"],
            "time": info["elapsed_time"], "steps": steps, "collisions_minor": 0, "collisions_major": 0,
            "floor": info["balls"]["floor"], "finished": bool(term), "robot_contacts": 0, "replans": 0}


class _CollisionLog:
    """What each robot had started when the arms touched, for every collision of a physics run."""

    def __init__(self, task):
        self.task, self.started, self.contact_at, self.entries = task, {"expert": "-", "learner": "-"}, None, []

    def start(self, agent: str, action: int, seen) -> None:
        from sortenv.task import EXTENDED

        self.started[agent] = f"{self.task.actions[action]}{'(arm out)' if seen[1] == EXTENDED else ''}"

    def after(self, info: dict) -> None:
        now = f"expert {self.started['expert']} / learner {self.started['learner']}"
        if info["robots_in_contact"] and self.contact_at is None:
            self.contact_at = now
        if info["collision"] != "none":
            self.entries.append(f"{info['collision']}: {self.contact_at or now}")
        if not info["robots_in_contact"]:
            self.contact_at = None


def run_physics_team(env, team, expert, learner, *, seed: int, until: Callable[[], bool] | None = None) -> dict[str, Any]:
    """One episode of the MuJoCo team env (skills mode): each robot acts whenever it is free, on its
    reading of the team state (:func:`sortenv.mujoco.abstraction.project_team_vector`; with
    ``team`` an :class:`sortenv.async_team.AsyncTeamModel`, the env's async observation,
    :func:`~sortenv.mujoco.abstraction.project_async_vector`).  A learner
    with ``observe`` is told of every interacting transition where both robots start reaching actions
    at once, with the worst collision label the physics reports until both skills end.  With ``until``,
    the run stops as soon as ``until()`` holds after a step (as :func:`run_physics_solo`)."""
    from sortenv.async_team import AsyncTeamModel
    from sortenv.mujoco.abstraction import project_async_vector, project_team_vector
    from sortenv.team import worse

    t = team.task
    log = _CollisionLog(t)
    obs, infos = env.reset(seed=seed)
    observe = getattr(learner, "observe", None)
    reset_agent(learner)
    if isinstance(team, AsyncTeamModel):  # timing="async": the async observation, no deployed learning
        model = team

        def project(a, v):
            return project_async_vector(model, v, AGENT_INDEX[a])
        observe, team = None, model.team
    else:
        def project(a, v):
            return project_team_vector(team, v)
    replans0, pending, steps, terms = int(getattr(learner, "replans", 0)), None, 0, {"expert": False}
    while env.agents:
        free = {a: not infos[a]["busy"] for a in env.agents}
        seen = {a: project(a, obs[a]["task"]) for a in env.agents}
        acts = {"expert": expert.act(seen["expert"]) if free["expert"] else t.NOOP,
                "learner": learner.act(seen["learner"]) if free["learner"] else t.NOOP}
        if observe is not None and pending is None and free["expert"] and free["learner"]:
            s = _joint_state_seen(team, learner, seen)
            if team.interacting(s, acts["expert"], acts["learner"]):
                pending = [s, dict(acts), "none"]
        for a in env.agents:
            if free[a]:
                log.start(a, acts[a], seen[a])
        obs, _, terms, _, infos = env.step(acts)
        steps += 1
        log.after(infos["expert"])
        if pending is not None:
            pending[2] = worse(infos["expert"]["collision"], pending[2])
            if not infos["expert"]["busy"] and not infos["learner"]["busy"] or not env.agents:
                observe({"expert": {"state": pending[0]}}, pending[1], {"expert": {"collision": pending[2]}})
                pending = None
        if until is not None and env.agents and until():
            break
    return _team_record(infos["expert"], steps, terms["expert"]) | {
        "robot_contacts": infos["expert"]["robot_contacts"],
        "replans": int(getattr(learner, "replans", 0)) - replans0, "collision_contexts": log.entries}


def _joint_state_seen(team, learner, seen) -> int:
    """The joint state as the learner reads it (its own projection if it has one)."""
    if callable(getattr(learner, "joint_state", None)):
        return int(learner.joint_state(seen["learner"]))
    return int(team.codec.encode(*np.asarray(seen["learner"])[team.swap_roles].tolist()))
