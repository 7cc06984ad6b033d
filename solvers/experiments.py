"""The main job: solo expert against the spontaneous team, in either world, resumable.

``ballsort solo-vs-team`` (and ``python -m benchmarks.solo_vs_team`` in a checkout) runs
:func:`run` with :class:`Settings` from the command line:

1. the expert sorts the table once while the learner records it;
2. MaxEnt IRL recovers reward weights and the expert's policy from that one demonstration;
3. the learner learns the interaction model from horizon-3 episodes at the table (Fig. 3),
   by random play (the paper's protocol) and, in the discrete world, by active exploration;
4. the BA-Dec-MDP best response to the expert's learned policy (:func:`solvers.method.plan`);
5. ``--trials`` runs each of: the expert alone, the team (true expert + best response), the
   naive teammate (the learner runs the expert's learned solo policy), the oracle (the centrally
   optimal joint policy under the true model; in MuJoCo under the calibrated one), and a learner
   of the user's own (``--learner module:factory``, as ``custom``);
6. reports next to the paper's figures (:mod:`solvers.report`).

Writes ``results.json``, ``summary.md`` and PNG plots into ``--out``.  Finished trials are
appended to ``trials.jsonl`` as they end and the plan to ``plan.npz``, so an interrupted run
resumes where it stopped (same settings; ``--fresh`` starts over); a resumed run says so in its
first line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from solvers import method, report
from solvers.method import Plan
from solvers.parallel import Executor, check_ray_flags
from solvers.settings import versions
from solvers.worlds import CUSTOM, DiscreteWorld, MujocoWorld
from sortenv._io import ArtifactError, atomic_write, read_records, write_json_atomic
from sortenv.task import TaskConfig

__all__ = ["PAPER", "Settings", "make_world", "read_trials", "run", "settings_key", "task_config"]

PAPER = {
    "ile": "1.55 +- 1.59",
    "policy_divergence": "1.71 % +- 0.99 %",
    "linf_after_1000_episodes": "about 0.02",
    "runs_sorting_10_to_12_of_12": "86 %",
    "major_collisions_per_100_runs": 6,
    "minor_collisions_per_100_runs": 12,
    "time_reduction": "56.25 %",
}


@dataclasses.dataclass(frozen=True)
class Settings:
    """Solo expert against the spontaneous team (IRL + BA-Dec-MDP best response)."""

    trials: int = 100
    """Evaluation runs of each agent (the expert alone, the team, the naive teammate, the oracle, --learner)."""
    n_balls: int = 12
    """Balls on the table."""
    colors: tuple = ("red", "green")
    """Ball colors, one bin each."""
    success_prob: float = 0.9
    """Probability that an action is executed as intended (the rest slips uniformly)."""
    seed: int = 0
    """Master seed; every phase and trial derives its own seed from it."""
    demo_noise: float = 0.0
    """Probability that the learner misreads a demonstrated state or action."""
    learning_episodes: int = 1000
    """Interaction-learning episodes (horizon 3, random start in an interaction state)."""
    exploration: str = "random"
    """How the learner's interaction counts are gathered: 'random' (the paper) or 'active'."""
    linf_target: float = 0.02
    """L-infinity target; the benchmark reports the active-exploration episodes needed to reach it."""
    max_active_episodes: int = 100_000
    """Cap on active-exploration episodes when measuring the episodes needed to reach the target."""
    interaction_penalty: float = -1.0
    """Flat team reward in interaction states (the paper's -1)."""
    collision_cost: float = -1.0
    """Expected cost of a collision in the learner's planning reward; negative means the largest learned weight."""
    preset: str = "ours"
    """The method's choices: 'ours' (the fields below as given) or 'paper' (feature-matching IRL, weights as
    IRL found them, no collision cost, random interaction learning: solvers.method.PRESETS; overrides them)."""
    beside: str = "auto"
    """Also run the other preset (the paper's beside ours, or ours beside the paper's) on the same seeds, into
    --out/<preset>/, and report the two side by side against the paper's figures: 'on', 'off', or 'auto' (on in
    the discrete world; off in MuJoCo, where it would double the physics)."""
    irl_objective: str = "likelihood"
    """MaxEnt IRL's objective: 'likelihood' (ours) or 'dual' (feature matching, the paper's)."""
    normalise: bool = True
    """Plan with the IRL weights in units of the learned ActionPenalty weight (ours; the paper: as learned)."""
    noise_aware: bool = False
    """With --demo-noise: learn the reward by noise-aware IRL (EM over the true steps; solvers.noisy_irl)."""
    replan_every: int = 0
    """Re-plan the best response every N interacting transitions while deployed (0: never)."""
    learner: str = ""
    """A learner of your own, 'module:factory': factory(team, plan) returns an agent with act(observation)
    (solvers.agents.TeamAgent), evaluated with the true expert beside the reference agents as 'custom'
    (the module is looked up on sys.path and in the current folder)."""
    out: str = ""
    """Output folder (results.json, summary.md, plots, trials.jsonl, plan.npz); default results/solo_vs_team,
    results/solo_vs_team_mujoco with --sim mujoco."""
    fresh: bool = False
    """Discard finished trials and the plan in --out and start over."""
    progress: bool = True
    """Show a progress bar."""
    quick: bool = False
    """Tiny settings (4 balls, 10 trials, 100 learning episodes; in MuJoCo 40 episodes) for a smoke run."""
    sim: str = "discrete"
    """World: 'discrete' (the tabular envs) or 'mujoco' (physics, planned over the calibrated abstraction)."""
    sensor_noise: float = 0.0
    """MuJoCo: probability that the observer misreads each field of the other robot's state, and its action."""
    physics_interaction_penalty: float = -2.0
    """MuJoCo: the flat team reward per step in interaction states (replaces --interaction-penalty
    there); -2, not the discrete -1: in physics -1 left the best response lingering at the table
    (about 41 % saved), -2 and -3 about 50 % (README, "The whole method in physics")."""
    async_interaction_penalty: float = -1.0
    """MuJoCo with --timing async: the flat team reward per decision epoch in interaction states (replaces
    --physics-interaction-penalty there): an epoch ends whenever either robot's action does, so it comes about
    twice as often as a joint step; -2 left the best response waiting at the table (45.2 % saved in physics),
    -1 saves 50.3 % (README, "Asynchronous timing in physics")."""
    physics_episodes: int = 1000
    """MuJoCo: interaction-learning episodes at the table, the paper's 1,000 (replaces --learning-episodes there)."""
    calibration: str = ""
    """MuJoCo: physics calibration JSON (default: the package's, sortenv/data/physics_calibration.json; made under
    --out if missing)."""
    workers: int = 0
    """MuJoCo: worker processes for the physics runs (0: os.cpu_count()); with --ray, the Ray workers of the runs."""
    ray: bool = False
    """Run the trials (and MuJoCo's interaction-learning chunks) on Ray workers (solvers.parallel.Executor): a Ray
    started here for the run, or the cluster of --ray-address; the figures are those of the local run."""
    ray_address: str = ""
    """--ray: the Ray cluster to connect to ('auto' on one of its nodes, 'ray://HEAD:10001' from outside; default:
    the RAY_ADDRESS environment variable, else a Ray started here)."""
    video: bool = True
    """MuJoCo: render one team run to team_run.gif (or .mp4 with imageio-ffmpeg)."""
    observer: str = "physics"
    """MuJoCo: how the learner reads the expert and the table in the demonstration and the team runs: 'physics'
    (the observer) or 'camera' (its mast cameras, sortenv.mujoco.camera.CameraObserver: color segmentation and
    depth, with the errors it makes; the interaction-learning episodes at the table still read the physics)."""
    timing: str = "sync"
    """'sync' (the paper's joint steps: both robots decide at once, a step lasts as long as the slower action) or
    'async' (each robot's action lasts its own duration and only a robot whose action ended decides: the
    semi-Markov model of sortenv.async_team; drives are one action; the best response and the oracle are planned
    on it, solvers.async_plan.plan_async, and the summary puts the model's predicted saving beside the measured)."""
    tick: float = 0.25
    """--timing async: seconds of the model's time grid."""

    def __post_init__(self):
        if self.trials < 1:
            raise ValueError(f"--trials={self.trials} is invalid: expected at least 1")
        if self.exploration not in ("random", "active"):
            raise ValueError(f"--exploration={self.exploration!r} is invalid: allowed 'random' or 'active'")
        if not 0 <= self.demo_noise < 1:
            raise ValueError(f"--demo-noise={self.demo_noise} is invalid: a probability in [0, 1)")
        if self.learning_episodes < 0 or self.replan_every < 0 or self.physics_episodes < 0:
            raise ValueError("--learning-episodes, --physics-episodes and --replan-every must be >= 0")
        if self.sim not in ("discrete", "mujoco"):
            raise ValueError(f"--sim={self.sim!r} is invalid: allowed 'discrete' or 'mujoco'")
        if not 0 <= self.sensor_noise <= 1:
            raise ValueError(f"--sensor-noise={self.sensor_noise} is invalid: a probability in [0, 1]")
        if self.sensor_noise and self.sim != "mujoco":
            raise ValueError("--sensor-noise is a setting of the MuJoCo observer: use it with --sim mujoco")
        if self.preset not in ("ours", "paper"):
            raise ValueError(f"--preset={self.preset!r} is invalid: allowed 'ours' or 'paper'")
        if self.beside not in ("auto", "on", "off"):
            raise ValueError(f"--beside={self.beside!r} is invalid: allowed 'auto', 'on' or 'off'")
        if self.irl_objective not in ("likelihood", "dual"):
            raise ValueError(f"--irl-objective={self.irl_objective!r} is invalid: allowed 'likelihood' or 'dual'")
        if self.observer not in ("physics", "camera"):
            raise ValueError(f"--observer={self.observer!r} is invalid: allowed 'physics' or 'camera'")
        if self.observer == "camera" and (self.sim != "mujoco" or self.sensor_noise or self.demo_noise
                                          or self.timing != "sync"):
            raise ValueError("--observer camera is a setting of the MuJoCo world (--sim mujoco) with synchronous "
                             "timing, and the camera makes its own errors: use it without --sensor-noise, "
                             "--demo-noise and --timing async")
        if self.timing not in ("sync", "async"):
            raise ValueError(f"--timing={self.timing!r} is invalid: allowed 'sync' or 'async'")
        if not self.tick > 0:
            raise ValueError(f"--tick={self.tick} is invalid: a positive number of seconds")
        if self.timing == "async" and self.replan_every:
            raise ValueError("--replan-every is not available with --timing async (the deployed learner does not "
                             "re-plan on the async model): use --replan-every 0")
        check_ray_flags(self.ray, self.ray_address)
        if self.learner and ":" not in self.learner:
            raise ValueError(f"--learner={self.learner!r} is invalid: expected 'module:factory'")

    def resolved(self) -> Settings:
        """``--quick`` applied and the default ``--out`` filled in."""
        cfg = self
        if cfg.preset == "paper":
            cfg = dataclasses.replace(cfg, **preset_fields("paper"))
        if cfg.quick:
            cfg = dataclasses.replace(cfg, n_balls=4, trials=min(cfg.trials, 10), learning_episodes=100,
                                      max_active_episodes=20_000, physics_episodes=min(cfg.physics_episodes, 40))
        if not cfg.out:
            cfg = dataclasses.replace(cfg, out="results/solo_vs_team" + ("_mujoco" if cfg.sim == "mujoco" else ""))
        return cfg


def preset_fields(name: str) -> dict:
    """The :class:`Settings` fields of :data:`solvers.method.PRESETS` ``name`` (a collision cost of ``None``,
    the largest learned weight, is the settings' -1)."""
    p = method.PRESETS[name]
    cc = p["collision_cost"]
    return {"irl_objective": p["irl_objective"], "normalise": p["normalise"], "exploration": p["exploration"],
            "collision_cost": -1.0 if cc is None else cc}


_PHYSICS_ONLY = ("sim", "sensor_noise", "physics_episodes", "physics_interaction_penalty", "async_interaction_penalty",
                 "calibration", "workers", "video", "observer")
_NOT_RESULTS = ("out", "fresh", "progress", "trials", "workers", "video", "learner", "beside", "ray", "ray_address")


def task_config(cfg: Settings) -> TaskConfig:
    """The task the settings describe (the discrete world plans with it; MuJoCo takes its ball count
    and colors, the rest from the calibration)."""
    return TaskConfig(n_balls=cfg.n_balls, colors=tuple(cfg.colors), success_prob=cfg.success_prob,
                      interaction_penalty=cfg.interaction_penalty)


def executor(cfg: Settings) -> Executor | None:
    """Where the runs go: ``--ray`` (and ``--ray-address``), else local processes (the discrete
    world's runs: this process)."""
    if cfg.ray:
        return Executor.from_flags(workers=cfg.workers, ray=True, ray_address=cfg.ray_address)
    return None if cfg.sim == "discrete" else Executor(workers=cfg.workers)


def make_world(cfg: Settings, out: Path, log=print):
    """The world of ``--sim`` (MuJoCo: calibrated now under ``out`` if no calibration is found)."""
    if cfg.sim == "discrete":
        return DiscreteWorld(task_config(cfg), executor=executor(cfg))
    return MujocoWorld(TaskConfig(n_balls=cfg.n_balls, colors=tuple(cfg.colors)), calibration=cfg.calibration or None,
                       interaction_penalty=cfg.async_interaction_penalty if cfg.timing == "async"
                       else cfg.physics_interaction_penalty, sensor_noise=cfg.sensor_noise,
                       workers=cfg.workers, calibrate_into=out / "physics_calibration.json", seed=cfg.seed,
                       quick=cfg.quick, drive_steps=1 if cfg.timing == "async" else None,
                       stagger=cfg.timing == "async", observer=cfg.observer, executor=executor(cfg), log=log)


def settings_key(cfg: Settings, world=None) -> str:
    """Hash of everything that changes the plan and the reference runs (not --out, --fresh, --progress,
    --trials, --workers, --video, --learner); MuJoCo adds the calibrated config it plans with."""
    d = dataclasses.asdict(cfg)
    for k in _NOT_RESULTS:
        d.pop(k)
    if cfg.observer == "physics":  # the default's keys are those of before the camera observer
        d.pop("observer")
    if cfg.timing == "sync":  # the synchronous default's keys are those of before timing existed
        d.pop("timing")
        d.pop("tick")
        d.pop("async_interaction_penalty")
    if cfg.sim == "discrete":
        for k in _PHYSICS_ONLY:
            d.pop(k, None)
    else:
        d.pop("learning_episodes")
        d.pop("success_prob")
    key = hashlib.sha256(json.dumps(d, sort_keys=True, default=list).encode()).hexdigest()[:16]
    if world is not None and world.calibration is not None:  # the plan depends on the calibration
        key = hashlib.sha256((key + json.dumps(world.task_config().to_dict(), sort_keys=True)).encode()).hexdigest()[:16]
    return key


def read_trials(path: Path, key: str, agents, learner: str = "") -> dict[tuple[str, int], dict]:
    """Finished trials in ``trials.jsonl`` made with the same settings (a torn last line is dropped;
    ``custom`` runs only of the same ``learner``)."""
    done = {}
    for rec in read_records(path, key):
        if rec.get("agent") not in agents or not isinstance(rec.get("trial"), int):
            continue
        if rec["agent"] == CUSTOM and rec.get("learner") != learner:
            continue
        done[(rec["agent"], rec["trial"])] = rec
    return done


def _load_plan(path: Path, key: str, log) -> Plan | None:
    try:
        p = Plan.load(path)
    except FileNotFoundError:
        return None
    except ArtifactError as exc:
        log(f"planning again: {exc}")
        return None
    return p if p.key == key else None


def _make_plan(cfg: Settings, world, key: str, log) -> Plan:
    cc = None if cfg.collision_cost < 0 else cfg.collision_cost
    p = method.plan(world, seed=cfg.seed, episodes=cfg.physics_episodes if world.name == "mujoco" else cfg.learning_episodes,
                    exploration=cfg.exploration, demo_noise=cfg.demo_noise, collision_cost=cc, linf_target=cfg.linf_target,
                    max_active_episodes=cfg.max_active_episodes, irl_objective=cfg.irl_objective,
                    normalise=cfg.normalise, noise_aware=cfg.noise_aware, log=log)
    if world.name == "mujoco" and cfg.timing == "sync":  # async: plan_async predicts, in run()
        t0 = time.perf_counter()
        d = world.discrete_prediction(p, cfg.trials, cfg.seed)
        p = p.with_info(discrete_prediction=d, timings=p.info["timings"] | {"discrete_prediction": time.perf_counter() - t0})
        log(f"discrete prediction (calibrated config): oracle {100 * d['oracle_reduction']:.1f} % and best response "
            f"{100 * d['team_reduction']:.1f} % less time than the expert alone")
    return dataclasses.replace(p, key=key)


class _TrialLog:
    """Appends each finished run to ``trials.jsonl`` (flushed and synced) and ticks the progress bar."""

    def __init__(self, path: Path, key: str, learner: str, total: int, progress: bool):
        self.fh, self.key, self.learner = open(path, "a"), key, learner
        self.bar = None
        if progress and total:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, desc="runs", unit="run", file=sys.stderr)
            except ImportError:  # pragma: no cover
                pass

    def __call__(self, agent: str, i: int, rec: dict) -> None:
        rec.update({"agent": agent, "trial": i, "key": self.key} | ({"learner": self.learner} if agent == CUSTOM else {}))
        self.fh.write(json.dumps(rec) + "\n")
        self.fh.flush()
        os.fsync(self.fh.fileno())
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        self.fh.close()
        if self.bar is not None:
            self.bar.close()


def _start(cfg: Settings, log):
    """World, settings key, a plan read back (or None) and the finished runs; says so if resuming."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    world = make_world(cfg, out, log)
    world.task_config()
    key = settings_key(cfg, world)
    if cfg.fresh:
        for f in ("trials.jsonl", "plan.npz"):
            (out / f).unlink(missing_ok=True)
    p = _load_plan(out / "plan.npz", key, log)
    agents = world.agents(cfg.learner or None)
    done = read_trials(out / "trials.jsonl", key, agents, cfg.learner)
    kept = sum(1 for a, i in done if i < cfg.trials)
    todo = cfg.trials * len(agents) - kept
    if p is not None or kept:
        what = ("the plan (IRL, counts, best response, oracle) is read back from plan.npz" if p is not None
                else "the plan is made again")
        log(f"resuming in {out}: {what}; {kept} finished runs kept, {todo} to go")
    return out, world, key, p, done, todo


def run(cfg: Settings, *, command: str = "ballsort solo-vs-team", log=print) -> dict:
    """The whole main job with ``cfg`` (see the module docstring); returns ``results.json``'s record."""
    cfg = cfg.resolved()
    if cfg.sim == "mujoco":  # headless, as every physics job: the camera observer and the videos render offscreen
        os.environ.setdefault("MUJOCO_GL", "egl")
    if cfg.learner and os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # as `python -m` does: a learner module in the current folder is found
    t_all = time.perf_counter()
    ex = executor(cfg)
    if ex is not None and ex.ray:
        log(f"--ray: the runs go to {ex.describe()}")
        with ex.session():  # one Ray for every pool of the job
            return _run(cfg, command, log, t_all)
    return _run(cfg, command, log, t_all)


def _run(cfg: Settings, command: str, log, t_all: float) -> dict:
    out, world, key, p, done, todo = _start(cfg, log)
    if p is None:
        p = _make_plan(cfg, world, key, log)
        p.save(out / "plan.npz")
    ap = None
    if cfg.timing == "async":
        from solvers.async_plan import plan_async

        ap = plan_async(p, tick=cfg.tick, ablate_durations=world.name == "mujoco", log=log)
    trial_log = _TrialLog(out / "trials.jsonl", key, cfg.learner, todo, cfg.progress)
    t_eval = time.perf_counter()
    try:
        runs = world.run_trials(p, cfg.trials, seed=cfg.seed, learner=cfg.learner or None, replan_every=cfg.replan_every,
                                done=done, on_done=trial_log, async_plan=ap)
    finally:
        trial_log.close()
    eval_seconds = time.perf_counter() - t_eval
    other = _beside(cfg, out, command, log)
    pj = p.summary() | {"contexts": int(np.asarray(p.counts).shape[0])}
    if ap is not None:
        pj["async"] = ap.info
    if world.calibration is not None:
        pj["calibration"] = {"path": world.calibration["path"], "success_prob": p.config.to_dict()["success_prob"],
                             "created": world.calibration.get("created")}
    res = _finish(cfg, world, p, pj, runs, out, command, log, eval_seconds, t_all, resumed=len(done), other=other,
                  async_plan=ap)
    return res


_PRESET_NAMES = {"ours": "ours (--preset ours)", "paper": "the paper's configuration (--preset paper)"}


def _beside(cfg: Settings, out: Path, command: str, log) -> dict | None:
    """The other preset's whole job on the same seeds (``--beside``), in ``out/<preset>``; its results."""
    if cfg.beside == "off" or (cfg.beside == "auto" and cfg.sim == "mujoco"):
        return None
    name = "paper" if cfg.preset == "ours" else "ours"
    sub = dataclasses.replace(cfg, preset=name, beside="off", out=str(out / name), learner="", video=False,
                              **preset_fields(name))
    log(f"--beside: the {name} preset on the same seeds, into {sub.out}")
    return {"preset": name, "results": run(sub, command=f"{command} --preset {name}", log=lambda *a: None)}


def _finish(cfg, world, p: Plan, pj: dict, runs: dict, out: Path, command: str, log, eval_seconds: float,
            t_all: float, resumed: int, other: dict | None = None, async_plan=None) -> dict:
    summ = report.summarise(cfg, pj, runs)
    if other is not None:
        figs = {cfg.preset: report.configuration_figures(runs, pj, cfg.n_balls, cfg.exploration),
                other["preset"]: report.configuration_figures(other["results"]["runs"], other["results"]["plan"],
                                                              cfg.n_balls, other["results"]["settings"]["exploration"])}
        summ["presets"] = {_PRESET_NAMES[k]: v for k, v in sorted(figs.items(), key=lambda kv: kv[0] != "ours")}
    files = report.plots(out, cfg, pj, runs, summ)
    if world.name == "mujoco" and cfg.video:
        v = world.video(p, int(np.random.SeedSequence([cfg.seed, 1]).generate_state(1)[0]), out / "team_run",
                        replan_every=cfg.replan_every, async_plan=async_plan)
        if v:
            files.append(v)
    wall = time.perf_counter() - t_all
    if world.name == "mujoco":
        summ["goals"]["whole run under 15 minutes"] = {
            "met": wall < 900, "value": f"{wall:.0f} s" + (f" in this invocation, which resumed {resumed} finished runs"
                                                          if resumed else "")}
    res = {"settings": dataclasses.asdict(cfg), "task_config": p.config.to_dict(),
           "versions": versions("matplotlib", "mujoco", "ray"), "paper": PAPER, "summary": summ, "plan": pj,
           "learned_weights": np.asarray(p.weights).tolist(), "runs": runs, "plots": files,
           "evaluation_seconds": eval_seconds, "wall_seconds": wall}
    write_json_atomic(out / "results.json", res)
    md = report.markdown(cfg, pj, summ, command=command, files=files)
    if "presets" in summ:
        md += ("\n## The paper's configuration beside ours\n\nThe same seeds, both presets (`--beside`; "
               f"the other's full report: `{other['preset']}/summary.md`):\n\n"
               + report.configurations_table(summ["presets"]) + "\n")
    atomic_write(out / "summary.md", lambda fh: fh.write(md))
    log(md)
    log(f"wrote {out / 'results.json'}, {out / 'summary.md'} and {', '.join(files)} in {wall:.1f} s")
    return res
