"""The two worlds the solo-vs-team benchmark runs in: the discrete envs and the MuJoCo world.

:mod:`benchmarks.solo_vs_team` runs the same phases in either; a world answers

* ``task_config()``: the configuration the learner plans with (discrete: from the settings;
  MuJoCo: the physics calibration, :mod:`sortenv.mujoco_calibration`);
* ``demonstration(expert, seed, noise, rng)``: the expert sorts the table once while the
  learner's observer records it (a :class:`solvers.demos.Demonstrations` over solo states);
* ``learn_interactions(team, strategy, episodes, seed)``: interaction counts from episodes at
  the table, and the L-infinity curve against the world's reference frequencies (discrete: the
  hidden truth, for the curve only; MuJoCo: the physics-measured frequencies of the calibration);
* ``agents``: the evaluated agents (MuJoCo's oracle run is the oracle's joint policy, planned on
  the calibrated abstraction, driving both robots in physics; its discrete prediction is
  computed in the plan);
* ``run_trials(todo, seeds, plan, on_done)``: evaluation runs, each calling ``on_done(agent,
  trial, record)`` as it ends (MuJoCo: a process pool, one task per trial, each worker building
  its own envs from the settings).
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DiscreteWorld", "MujocoWorld", "make_world"]


def make_world(cfg, out: Path, log=print):
    if cfg.sim == "discrete":
        return DiscreteWorld(cfg, log)
    if cfg.sim == "mujoco":
        return MujocoWorld(cfg, out, log)
    raise ValueError(f"--sim={cfg.sim!r} is invalid: allowed 'discrete' or 'mujoco'")


# ============================================================================ discrete
class DiscreteWorld:
    name = "discrete"
    agents = ("solo", "team", "naive", "oracle")
    strategies = ("random", "active")

    def __init__(self, cfg, log=print):
        self.cfg, self.log = cfg, log
        self.calibration = None

    def task_config(self):
        from sortenv.task import TaskConfig

        c = self.cfg
        return TaskConfig(n_balls=c.balls, colors=tuple(c.colors), success_prob=c.success_prob,
                          interaction_penalty=c.interaction_penalty)

    def demonstration(self, solo, expert, *, seed: int, noise, rng):
        from solvers.demos import record_demonstration
        from sortenv.discrete_solo import BallSortEnv

        return record_demonstration(BallSortEnv(solo.config, model=solo), expert, seed=seed, n_episodes=1, noise=noise,
                                    rng=rng)

    def reference_prob(self, team):
        return team.outcome_prob  # the hidden truth, read only to draw the curves

    def learn_interactions(self, team, counts, *, strategy: str, episodes: int, seed: int) -> dict:
        from solvers import ba_dec_mdp as bdm
        from sortenv.discrete_team_v0 import parallel_env

        env = parallel_env(team.config, model=team)
        return bdm.learn_interactions(env, counts, episodes=episodes, strategy=strategy,
                                      rng=np.random.default_rng(seed), true_prob=team.outcome_prob)

    def learner(self, team, p):
        return build_learner(self.cfg, team, p)

    def run_trials(self, todo, trial_seeds, p, on_done) -> None:
        from solvers import ba_dec_mdp as bdm
        from solvers.agents import ExpertAgent
        from solvers.evaluate import run_solo, run_team
        from sortenv.discrete_solo import BallSortEnv
        from sortenv.discrete_team_v0 import parallel_env
        from sortenv.tabular import SoloModel
        from sortenv.team import TeamModel

        tc = self.task_config()
        solo = SoloModel(tc)
        team = TeamModel(tc)
        expert = ExpertAgent(solo)  # the true expert, in every run
        naive = ExpertAgent(solo, weights=p["weights"])  # the learner running the learned solo policy
        learner = self.learner(team, p)
        solo_env = BallSortEnv(tc, model=solo)
        team_env = parallel_env(tc, model=team)
        runners = {
            "solo": lambda s: run_solo(solo_env, expert, seed=s),
            "team": lambda s: run_team(team_env, expert, learner, seed=s),
            "naive": lambda s: run_team(team_env, expert, naive, seed=s),
            "oracle": lambda s: run_team(team_env, bdm.JointPolicyAgent(team, p["oracle_policy"], role="expert",
                                                                        joint_actions=True),
                                         bdm.JointPolicyAgent(team, p["oracle_policy"], role="learner",
                                                              joint_actions=True), seed=s),
        }
        for agent, i in todo:
            on_done(agent, i, runners[agent](int(trial_seeds[i])))


def build_learner(cfg, team, p):
    """The deployed learner: the best response, re-planning while deployed if ``--replan-every``."""
    from solvers import ba_dec_mdp as bdm

    if cfg.replan_every:
        cc = None if cfg.collision_cost < 0 else cfg.collision_cost
        jm = bdm.JointModel(team, p["weights"], collision_cost=cc)
        counts = bdm.InteractionCounts(np.asarray(p["counts"], float), float(p["counts_prior"]))
        initial = bdm.BestResponse(policy=p["br_policy"], V=p["br_V"], Q=np.empty((0, 0)), states=team.n_states,
                                   nonzeros=0, build_seconds=0.0, solve_seconds=0.0, iterations=0)
        return bdm.ReplanningLearner(jm, p["expert_learned"], counts, initial, replan_every=cfg.replan_every)
    return bdm.JointPolicyAgent(team, p["br_policy"], role="learner")


# ============================================================================ MuJoCo
class MujocoWorld:
    name = "mujoco"
    agents = ("solo", "team", "naive", "oracle")
    strategies = ("random",)

    def __init__(self, cfg, out: Path, log=print):
        self.cfg, self.out, self.log = cfg, out, log
        self._tc = None
        self.calibration: dict | None = None

    # ----------------------------------------------------------------- calibration
    def task_config(self):
        if self._tc is None:
            from sortenv import mujoco_calibration as mc

            path = Path(self.cfg.calibration) if self.cfg.calibration else mc.CALIBRATION_PATH
            if not path.is_file():
                path = self.out / "physics_calibration.json"
                if not path.is_file():
                    self.log(f"no physics calibration found: calibrating now into {path}")
                    from sortenv.task import TaskConfig

                    base = TaskConfig(n_balls=self.cfg.balls, colors=tuple(self.cfg.colors),
                                      interaction_penalty=self.cfg.physics_interaction_penalty)
                    q = self.cfg.quick
                    rec = mc.calibrate(base, episodes=2 if q else 8, trials_per_context=4 if q else 20,
                                       discrete_episodes=50 if q else 200, seed=self.cfg.seed, log=self.log)
                    mc.save_calibration(rec, path)
            tc, rec = mc.load_calibration(path, n_balls=self.cfg.balls)
            self._tc = tc.replace(interaction_penalty=self.cfg.physics_interaction_penalty)
            self.calibration = rec | {"path": str(path)}
        return self._tc

    def noise(self):
        from sortenv.mujoco.observer import NoiseModel

        s = self.cfg.sensor_noise
        return NoiseModel(state_error=s, action_error=s) if s > 0 else None

    # ----------------------------------------------------------------- phases
    def demonstration(self, solo, expert, *, seed: int, noise, rng):
        from gymnasium.wrappers import TimeLimit

        from sortenv.mujoco.demos import record_physics_demonstration
        from sortenv.mujoco_solo import BallSortMujocoEnv

        # the solo MuJoCo env truncates only on instability: a skill that keeps failing would record forever
        env = TimeLimit(BallSortMujocoEnv(solo.config), max_episode_steps=solo.config.max_steps)
        return record_physics_demonstration(env, expert, seed=seed, n_episodes=1, noise=noise, rng=rng)

    def reference_prob(self, team):
        """Physics-measured outcome frequencies of the calibration (contexts never tried: NaN)."""
        self.task_config()
        return np.asarray(self.calibration["interactions"]["freq"], dtype=float)

    def learn_interactions(self, team, counts, *, strategy: str, episodes: int, seed: int) -> dict:
        if strategy != "random":
            raise ValueError("the MuJoCo world learns interactions by random play only (the paper's protocol)")
        ref = self.reference_prob(team)
        ok = ~np.isnan(ref).any(axis=1)
        workers = max(1, min(self.workers(), episodes))
        chunks = [len(c) for c in np.array_split(np.arange(episodes), workers) if len(c)]
        seeds = np.random.SeedSequence([self.cfg.seed, 7]).generate_state(len(chunks))
        tc = self.task_config()
        t0 = time.perf_counter()
        args = [(tc.to_dict(), int(n), int(s)) for n, s in zip(chunks, seeds)]
        if len(args) == 1:
            results = [_learning_chunk(args[0])]
        else:
            with _pool(len(args)) as pool:
                results = pool.map(_learning_chunk, args)
        curve, steps, inter, unmod = [], 0, 0, 0
        for r in results:
            by_ep: dict[int, list] = {}
            for ep, ctx, o in r["events"]:
                by_ep.setdefault(ep, []).append((ctx, o))
            for ep in range(r["episodes"]):
                for ctx, o in by_ep.get(ep, []):
                    counts.update(ctx, o)
                curve.append(float(np.abs(counts.mean() - ref)[ok].max()) if ok.any() else float("nan"))
            steps += r["steps"]
            inter += r["interacting"]
            unmod += r["unmodelled"]
        return {"linf": curve, "steps": steps, "interacting": inter, "unmodelled": unmod,
                "wall_seconds": time.perf_counter() - t0}

    def workers(self) -> int:
        return self.cfg.workers or os.cpu_count() or 1

    def run_trials(self, todo, trial_seeds, p, on_done) -> None:
        from tqdm import tqdm  # noqa: F401 - progress is shown by the caller's bar

        if not todo:
            return
        spec = _spec(self.cfg, self.task_config(), p)
        tasks = [(agent, i, int(trial_seeds[i])) for agent, i in todo]
        n = max(1, min(self.workers(), len(tasks)))
        if n == 1:
            _init_worker(spec)
            for t in tasks:
                on_done(*_physics_trial(t))
            return
        with _pool(n, spec) as pool:
            for agent, i, rec in pool.imap_unordered(_physics_trial, tasks):
                on_done(agent, i, rec)

    def video(self, p, seed: int, path: Path) -> str | None:
        """One team run rendered headless, written as MP4 (imageio-ffmpeg) or GIF."""
        import imageio.v2 as imageio

        spec = _spec(self.cfg, self.task_config(), p)
        frames: list[np.ndarray] = []
        w = _Worker(spec, render=True)
        sim = w.team_env.sim
        every = max(1, int(round(0.5 / sim.dt)))
        ticks = [0]

        def grab():
            ticks[0] += 1
            if ticks[0] % every == 0:
                frames.append(sim.render())

        sim.tick_callback = grab
        rec = w.run("team", seed)
        frames.append(sim.render())
        try:
            import imageio_ffmpeg  # noqa: F401

            out = path.with_suffix(".mp4")
            imageio.mimsave(out, frames, fps=10)
        except ImportError:
            out = path.with_suffix(".gif")
            imageio.mimsave(out, frames, duration=0.1, loop=0)
        self.log(f"video of one team run ({rec['time']:.1f} simulated s, {rec['sorted_correctly']} sorted correctly): {out}")
        return out.name

    # ----------------------------------------------------------------- discrete prediction
    def discrete_prediction(self, solo, team, p, orc_policy) -> dict:
        """The discrete env configured by the calibration: the expert alone, the team (same best
        response) and the oracle, ``--trials`` runs each: the abstraction's prediction.

        The calibrated config splits each drive into ``drive_steps`` steps about as long as an arm
        action (:func:`sortenv.mujoco_calibration.calibrated_config`), so the synchronous joint
        steps time two robots working at once as the asynchronous physics skills do."""
        from solvers import ba_dec_mdp as bdm
        from solvers.agents import ExpertAgent
        from solvers.evaluate import run_solo, run_team
        from sortenv.discrete_solo import BallSortEnv
        from sortenv.discrete_team_v0 import parallel_env

        tc = solo.config
        expert = ExpertAgent(solo)
        senv, tenv = BallSortEnv(tc, model=solo), parallel_env(tc, model=team)
        seeds = np.random.SeedSequence([self.cfg.seed, 3]).generate_state(self.cfg.trials)
        learner = bdm.JointPolicyAgent(team, p["br_policy"], role="learner")
        oE = bdm.JointPolicyAgent(team, orc_policy, role="expert", joint_actions=True)
        oL = bdm.JointPolicyAgent(team, orc_policy, role="learner", joint_actions=True)
        runs = {"solo": [run_solo(senv, expert, seed=int(s)) for s in seeds],
                "team": [run_team(tenv, expert, learner, seed=int(s)) for s in seeds],
                "oracle": [run_team(tenv, oE, oL, seed=int(s)) for s in seeds]}
        out = {a: {"time_mean": float(np.mean([r["time"] for r in rs])),
                   "all_sorted_correctly": int(sum(r["sorted_correctly"] == tc.n_balls for r in rs)),
                   "major_collisions": int(sum(r["collisions_major"] for r in rs)),
                   "minor_collisions": int(sum(r["collisions_minor"] for r in rs))} for a, rs in runs.items()}
        solo_t = out["solo"]["time_mean"]
        out["oracle_reduction"] = 1.0 - out["oracle"]["time_mean"] / solo_t
        out["team_reduction"] = 1.0 - out["team"]["time_mean"] / solo_t
        out["drive_steps"] = tc.drive_steps
        return out


# ---------------------------------------------------------------------------- process pool
def _pool(n: int, spec: dict | None = None):
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    if spec is None:
        return ctx.Pool(n)
    return ctx.Pool(n, initializer=_init_worker, initargs=(spec,))


def _learning_chunk(args) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sortenv import mujoco_calibration as mc
    from sortenv.task import TaskConfig

    cfg_d, n, seed = args
    return mc.physics_learning_episodes(TaskConfig.from_dict(cfg_d), episodes=n, seed=seed)


def _spec(cfg, tc, p) -> dict:
    """What a worker needs to rebuild the agents: plain settings and arrays, never envs."""
    return {"settings": dataclasses.asdict(cfg), "config": tc.to_dict(),
            "plan": {k: p[k] for k in ("weights", "br_policy", "br_V", "counts", "counts_prior", "expert_learned",
                                       "oracle_policy")}}


_WORKER: dict[str, Any] = {}


def _init_worker(spec: dict) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    _WORKER["w"] = _Worker(spec)


def _physics_trial(task) -> tuple[str, int, dict]:
    agent, i, seed = task
    return agent, i, _WORKER["w"].run(agent, seed)


class _Worker:
    """One process's envs and agents for physics evaluation runs (after a major collision the
    MuJoCo env itself makes both robots let go and retract, as the discrete model releases its
    locked arms)."""

    def __init__(self, spec: dict, render: bool = False):
        from types import SimpleNamespace

        from solvers.agents import ExpertAgent
        from sortenv.mujoco.observer import NoiseModel
        from sortenv.mujoco_solo import BallSortMujocoEnv
        from sortenv.mujoco_team_v0 import parallel_env
        from sortenv.tabular import SoloModel
        from sortenv.task import TaskConfig
        from sortenv.team import TeamModel

        s = SimpleNamespace(**spec["settings"])
        tc = TaskConfig.from_dict(spec["config"])
        p = {k: (np.asarray(v) if k != "counts_prior" else v) for k, v in spec["plan"].items()}
        solo = SoloModel(tc)
        self.team = TeamModel(tc)
        self.task = self.team.task
        self.expert = ExpertAgent(solo)
        self.naive = ExpertAgent(solo, weights=p["weights"])
        self.learner = build_learner(s, self.team, p)
        from solvers.ba_dec_mdp import JointPolicyAgent

        orc = p["oracle_policy"]
        self.oracle = (JointPolicyAgent(self.team, orc, role="expert", joint_actions=True),
                       JointPolicyAgent(self.team, orc, role="learner", joint_actions=True))
        noise = NoiseModel(state_error=s.sensor_noise, action_error=s.sensor_noise) if s.sensor_noise > 0 else None
        kw = {"render_mode": "rgb_array", "width": 320, "height": 240} if render else {}
        self.team_env = parallel_env(config=tc, noise=noise, **kw)
        self.solo_env = None if render else BallSortMujocoEnv(tc)

    def run(self, agent: str, seed: int) -> dict:
        t0 = time.perf_counter()
        if agent == "solo":
            rec = self._solo(seed)
        elif agent == "oracle":
            rec = self._team(self.oracle[1], seed, expert=self.oracle[0])
        else:
            rec = self._team(self.learner if agent == "team" else self.naive, seed)
        rec["wall_seconds"] = time.perf_counter() - t0
        return rec

    def _solo(self, seed: int) -> dict:
        env = self.solo_env
        obs, info = env.reset(seed=seed)
        term = trunc = False
        steps = 0
        while not (term or trunc) and steps < env.config.max_steps:
            obs, _, term, trunc, info = env.step(self.expert.act(obs["task"]))
            steps += 1
        return {"sorted_correctly": info["sorted_correctly"], "sorted_wrongly": info["sorted_wrongly"],
                "time": info["elapsed_time"], "steps": steps, "collisions_minor": 0, "collisions_major": 0,
                "floor": info["balls"]["floor"], "finished": bool(term), "robot_contacts": 0, "replans": 0}

    def _team(self, learner, seed: int, expert=None) -> dict:
        """Asynchronous skills: each robot acts whenever it is free (a busy robot's action is
        ignored).  A re-planning learner counts an interacting transition where both robots start
        reaching actions at once (its own reading of the joint state, with the sensor noise), with
        the worst collision label the physics reports until both skills end."""
        from sortenv.mujoco_calibration import project_team_vector
        from sortenv.task import EXTENDED

        expert = self.expert if expert is None else expert
        env, t, team = self.team_env, self.task, self.team
        started = {"expert": "-", "learner": "-"}  # last skill each robot started (for the collision record)
        contact_at, collisions = None, []
        obs, infos = env.reset(seed=seed)
        observe = getattr(learner, "observe", None)
        if hasattr(learner, "reset"):
            learner.reset()
        order = {"none": 0, "minor": 1, "major": 2}
        replans0 = int(getattr(learner, "replans", 0))
        pending = None
        steps = 0
        terms = {"expert": False}
        while env.agents:
            free = {a: not infos[a]["busy"] for a in env.agents}
            seen = {a: project_team_vector(team, obs[a]["task"]) for a in env.agents}
            acts = {"expert": expert.act(seen["expert"]) if free["expert"] else t.NOOP,
                    "learner": learner.act(seen["learner"]) if free["learner"] else t.NOOP}
            if observe is not None and pending is None and free["expert"] and free["learner"]:
                s = learner.joint_state(seen["learner"])
                if team.interacting(s, acts["expert"], acts["learner"]):
                    pending = [s, dict(acts), "none"]
            for a in env.agents:
                if free[a]:
                    started[a] = f"{t.actions[acts[a]]}{'(arm out)' if seen[a][1] == EXTENDED else ''}"
            obs, _, terms, _, infos = env.step(acts)
            steps += 1
            if infos["expert"]["robots_in_contact"] and contact_at is None:
                contact_at = f"expert {started['expert']} / learner {started['learner']}"
            lab = infos["expert"]["collision"]
            if lab != "none":
                collisions.append(f"{lab}: {contact_at or 'expert ' + started['expert'] + ' / learner ' + started['learner']}")
            if not infos["expert"]["robots_in_contact"]:
                contact_at = None
            if pending is not None:
                lab = infos["expert"]["collision"]
                pending[2] = lab if order[lab] > order[pending[2]] else pending[2]
                if not infos["expert"]["busy"] and not infos["learner"]["busy"] or not env.agents:
                    observe({"expert": {"state": pending[0]}}, pending[1], {"expert": {"collision": pending[2]}})
                    pending = None
        i = infos["expert"]
        return {"sorted_correctly": i["sorted_correctly"], "sorted_wrongly": i["sorted_wrongly"], "time": i["elapsed_time"],
                "steps": steps, "collisions_minor": i["collisions_minor"], "collisions_major": i["collisions_major"],
                "floor": i["balls"]["floor"], "finished": bool(terms["expert"]), "robot_contacts": i["robot_contacts"],
                "replans": int(getattr(learner, "replans", 0)) - replans0,
                "collision_contexts": collisions}
