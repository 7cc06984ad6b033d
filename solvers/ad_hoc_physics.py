"""The ad hoc benchmark in physics (``--sim mujoco``): the teammates of the population in the MuJoCo world.

:mod:`solvers.ad_hoc` meets each teammate in the discrete world; this module is what changes in physics,
so that the discrete benchmark stays as it was.  Per teammate:

* the world is :class:`~solvers.worlds.MujocoWorld` over the teammate's config: the learner plans over
  the physics calibration of the teammate's table (the long table's for ``one_end``; durations, skill
  success rates, the interaction frequencies measured at the table, ``hold_interactions`` on: a held arm
  is in the other's way) with the teammate's weights; the
  teammate's demonstration is physics, read by the observer, and the teammate there acts by the optimal
  policy of its own weights (:func:`solvers.method.watch`), as the main job's expert does;
* the interaction learning runs at the physics table as the main job's does (its episodes in
  :data:`solvers.worlds.LEARNING_CHUNKS` chunks, as every plan), the chunks one after the other in this process;
* in every run the teammate is :func:`solvers.ad_hoc.teammate_agent` over the calibrated model: the
  optimal policy of its weights, with its habit (``arm_out``, :func:`solvers.teammates.habit_policy`)
  acted out in physics;
* a run ends when every ball of a color the teammate wants sorted rests in a bin or on the floor
  (:meth:`sortenv.mujoco.base.BallSortSim.done` with those colors; for a teammate that wants every ball
  sorted, when the env terminates, as in the main job), or at the step limit;
* ``oracle`` and ``informed`` are planned under the calibrated interaction model (the physics-measured
  frequencies: the abstraction's truth; physics itself has no transition table to plan with).

A clumsy teammate's slip is acted out on top of physics' own skill rates (:func:`solvers.teammates.physics_config`:
``TaskConfig.extra_slip``).  Teammates the physics world cannot express faithfully
(:func:`solvers.teammates.physics_gap`) are refused by name, never run under another teammate's physics.
``--calibration`` replaces the compact table's calibration; a long-table teammate plans over the package's
long-table one.
"""

from __future__ import annotations

import hashlib
import json
import time

import numpy as np

from solvers.agents import ExpertAgent
from solvers.evaluate import run_physics_solo, run_physics_team
from solvers.parallel import Executor
from solvers.teammates import Teammate, physics_config, physics_gap, teammate, wanted_bins
from solvers.worlds import MujocoWorld, trial_seeds
from sortenv._io import jsonable
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig
from sortenv.team import TeamModel

__all__ = ["PhysicsRunner", "calibration_key", "physics_trials", "physics_world"]

def physics_world(mate: Teammate, cfg, log=print) -> MujocoWorld:
    """The MuJoCo world of ``mate`` (``cfg``: :class:`solvers.ad_hoc.Settings`); a ``ValueError`` names the
    teammate and why when physics cannot express it (:func:`solvers.teammates.physics_gap`)."""
    gap = physics_gap(mate)
    if gap is not None:
        raise ValueError(f"--sim mujoco: {gap}")
    cal_path = None if mate.long_table else cfg.calibration or None  # --calibration is the compact table's
    world = MujocoWorld(physics_config(mate, TaskConfig(n_balls=cfg.n_balls)), calibration=cal_path,
                        interaction_penalty=cfg.physics_interaction_penalty, seed=cfg.seed,
                        executor=Executor(workers=1), log=log)
    if mate.config().hold_interactions and not world.task_config().hold_interactions:
        raise ValueError(f"--sim mujoco: teammate {mate.name!r} holds its arm out in the other's way, and the physics "
                         f"calibration {world.calibration['path']} models no hold interactions (recalibrate)")
    return world


def calibration_key(cfg) -> str:
    """A hash of the calibrations the plans are made over (each one's config and measured interaction
    frequencies: ``--calibration``'s or the package's compact table, and the package's long table, which
    ``one_end`` plans over): a new calibration makes new plans and runs."""
    from sortenv.mujoco import calibration as cal

    parts = []
    for path in (cfg.calibration or cal.CALIBRATION_PATH, cal.LONG_TABLE_CALIBRATION_PATH):
        tc, rec = cal.load_calibration(path, n_balls=cfg.n_balls)
        parts.append([tc.to_dict(), rec["interactions"]["freq"]])
    blob = json.dumps(parts, sort_keys=True, default=jsonable)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


class PhysicsRunner:
    """One process's MuJoCo envs and agent pairs for one teammate's runs (:func:`solvers.ad_hoc._pairs`
    over the calibrated model: the teammate by its own policy, habit included)."""

    def __init__(self, spec: dict):
        from solvers.ad_hoc import _pairs, informed_response, teammate_policy
        from sortenv.mujoco_solo import BallSortMujocoEnv
        from sortenv.mujoco_team_v0 import parallel_env

        mate, p = teammate(spec["mate"]), spec["plan"]
        tc = p.config
        solo, self.team = SoloModel(tc), TeamModel(tc)
        informed = informed_response(self.team, teammate_policy(mate, self.team, ExpertAgent(solo)))
        self.pairs = _pairs(mate, p, self.team, solo, informed)
        self.wanted = np.flatnonzero(wanted_bins(self.team.task) >= 0)
        self.envs = {"solo": BallSortMujocoEnv(tc), "team": parallel_env(config=tc)}

    def run(self, agent: str, seed: int) -> dict:
        """One run of ``agent`` to the teammate's goal: the ad hoc record (:func:`solvers.ad_hoc.run_to_goal`'s
        fields), with the balls on the floor and the wall time beside them."""
        t0 = time.perf_counter()
        e, l = self.pairs[agent]
        env = self.envs["solo" if l is None else "team"]

        def reached() -> bool:
            return env.sim.done(self.wanted)

        rec = run_physics_solo(env, e, seed=seed, until=reached) if l is None else \
            run_physics_team(env, self.team, e, l, seed=seed, until=reached)
        return _record(env.sim, self.team.task, rec, reached()) | {"wall_seconds": time.perf_counter() - t0}


def _record(sim, task, rec: dict, reached: bool) -> dict:
    from solvers.ad_hoc import score

    into = np.zeros((task.n_colors, task.n_colors), dtype=np.int64)
    in_bin = sim.events.in_bin
    rest = in_bin >= 0
    np.add.at(into, (sim.phys.ball_color[rest], in_bin[rest]), 1)
    good, wanted, bad = score(task, into)
    return {"time": float(rec["time"]), "steps": int(rec["steps"]), "reached": bool(reached), "as_wanted": good,
            "wanted": wanted, "unwanted": bad, "ok": bool(reached and good == wanted and bad == 0),
            "collisions_minor": int(rec["collisions_minor"]), "collisions_major": int(rec["collisions_major"]),
            "floor": int(rec["floor"])}


_WORKER: dict = {}


def _init_worker(spec: dict) -> None:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    _WORKER["w"] = PhysicsRunner(spec)


def _trial(task) -> tuple[str, int, dict]:
    agent, i, seed = task
    return agent, i, _WORKER["w"].run(agent, seed)


def physics_trials(mate: Teammate, p, cfg, done: dict, on_done, agents) -> None:
    """Every physics run of one teammate not in ``done`` (``{(agent, trial): record}``), ``on_done`` after
    each; in this process with ``cfg.workers`` 1, else in a pool of that many (the same records)."""
    todo = [(a, i, int(s)) for i, s in enumerate(trial_seeds(cfg.seed, cfg.trials)) for a in agents
            if (a, i) not in done]
    if not todo:
        return
    spec = {"mate": mate.name, "plan": p}
    ex = Executor(workers=cfg.workers)
    n = ex.n_workers(len(todo))
    if n == 1:
        _init_worker(spec)
        for t in todo:
            on_done(*_trial(t))
        return
    with ex.pool(n, _init_worker, (spec,)) as pool:
        for agent, i, rec in pool.imap_unordered(_trial, todo):
            on_done(agent, i, rec)
