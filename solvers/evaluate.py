"""Run agents through the discrete envs and collect the same per-run record for every agent.

An *agent* here is anything with ``act(observation) -> int``; the two-robot runner also
accepts a ``learner`` with ``observe(obs, actions, infos)`` (called after every step, so a
learner can update its model online, as :class:`solvers.ba_dec_mdp.ReplanningLearner` does).
"""

from __future__ import annotations

from typing import Any

__all__ = ["RUN_FIELDS", "run_solo", "run_team"]

#: keys of every run record
RUN_FIELDS = ("sorted_correctly", "sorted_wrongly", "time", "steps", "collisions_minor", "collisions_major",
              "floor", "finished")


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


def run_team(env, expert, learner, *, seed: int) -> dict[str, Any]:
    """One episode of the two-robot env with ``expert`` and ``learner`` acting."""
    obs, infos = env.reset(seed=seed)
    steps = 0
    observe = getattr(learner, "observe", None)
    if hasattr(learner, "reset"):
        learner.reset()
    term = False
    while env.agents:
        actions = {"expert": expert.act(obs["expert"]), "learner": learner.act(obs["learner"])}
        prev = infos
        obs, _, terms, _, infos = env.step(actions)
        steps += 1
        term = terms["expert"]
        if observe is not None:
            observe(prev, actions, infos)
    i = infos["expert"]
    return {"sorted_correctly": i["sorted_correctly"], "sorted_wrongly": i["sorted_wrongly"], "time": i["elapsed_time"],
            "steps": steps, "collisions_minor": i["collisions_minor"], "collisions_major": i["collisions_major"],
            "floor": i["balls"]["floor"], "finished": bool(term)}
