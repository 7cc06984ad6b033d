"""Multi-agent PPO with RLlib on the two-robot team env: the learner alone learning, and both robots.

RLlib's PPO (new API stack) trains on :func:`sortenv.discrete_team_v0.parallel_env` through
RLlib's ``ParallelPettingZooEnv`` wrapper, with RLlib's action-masking module (the env's
``info[agent]["action_mask"]`` goes into a dict observation; see ``benchmarks/_rllib_worker.py``):

* ``--mode learner``: the true expert (:class:`solvers.agents.ExpertAgent`) acts as a fixed,
  untrained RLModule; only the learner's module is trained on the team reward;
* ``--mode both``: each robot has its own PPO module, both trained on the team reward;
* ``--mode all`` (default): both modes.

ray[rllib] 2.61 pins gymnasium 1.2.2 and BallSort needs gymnasium >= 1.4, so RLlib lives in its own
venv (``bash scripts/rllib_venv.sh [VENV_DIR]``) and each run (one mode, one seed) is a subprocess,
``benchmarks/_rllib_worker.py`` under ``--rllib-python``, with this checkout on ``PYTHONPATH``
(one Ray CPU, no remote env runners or learners, one PyTorch thread).  Without that interpreter the
benchmark stops and says how to build it; nothing stands in for the measurement.

Every ``budget / curve_points`` env steps (joint steps of the team env) the worker evaluates the
greedy policies (argmax of the masked logits) for ``--eval-episodes`` episodes on fixed seeds with
:func:`solvers.evaluate.run_team`; at the end it saves the algorithm, restores the trained modules
from the checkpoint and evaluates them on ``--final-episodes`` seeds: team time (``info
["elapsed_time"]``; an unfinished episode counts its time at truncation), balls sorted correctly,
minor and major collisions.  The reference agents are run here, in the suite's own environment, on
the same seeds, from the library as ``benchmarks.rl_baselines`` gets them: the expert alone (an idle
learner), the best response (:func:`solvers.method.plan`: one demonstration, IRL, interaction
learning, BA-Dec-MDP) and the oracle; the worker also runs the expert alone, and the two must agree
run for run (the env under gymnasium 1.2.2 is the env under 1.4).

A run *reaches* a reference at the first curve point where every episode finished, its mean time
is at most the reference's on the same seeds and its mean correct sorts at least the reference's.

Writes ``results.json`` (versions of both environments), ``summary.md`` and ``learning_curves.png``
into ``--out``; every finished run keeps its record (``runs/*.json``, validated when read back)
and checkpoint (``checkpoints/``), so an interrupted benchmark resumes with the runs still to do.

    bash scripts/rllib_venv.sh /tmp/rllib-venv
    python -m benchmarks.rllib_team --rllib-python /tmp/rllib-venv/bin/python
    python -m benchmarks.rllib_team --rllib-python /tmp/rllib-venv/bin/python --quick   # about a minute
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from benchmarks._common import atomic_write, parse_settings, save_png_atomic, table, versions, write_json_atomic
from benchmarks._common import cached_references as _cached_references
from solvers.agents import IdleAgent
from solvers.evaluate import summarise_team_runs

ROOT = Path(__file__).resolve().parents[1]
WORKER = Path(__file__).resolve().with_name("_rllib_worker.py")
VENV_SCRIPT = "scripts/rllib_venv.sh"
FORMAT = "ballsort-rllib-run"  # the worker's spec and result format (benchmarks/_rllib_worker.py)
MODES = ("learner", "both")
#: PPO settings of every run (RLlib's PPOConfig.training names, and the policy's and value net's hidden layers)
PPO = {"train_batch_size_per_learner": 2000, "minibatch_size": 250, "num_epochs": 6, "lr": 3e-4, "gamma": 0.99,
       "lambda_": 0.95, "entropy_coeff": 0.01, "clip_param": 0.2, "vf_clip_param": 1e4, "vf_loss_coeff": 0.5,
       "fcnet_hiddens": [64, 64]}
RUN_KEYS = ("sorted_correctly", "sorted_wrongly", "time", "steps", "collisions_minor", "collisions_major", "floor",
            "finished")
#: the references every run is compared with
EXPERT_ALONE, BEST_RESPONSE, ORACLE = "expert alone (idle learner)", "best response (IRL + BA-Dec-MDP)", "oracle (true model)"


class RLlibUnavailable(RuntimeError):
    """No usable interpreter with RLlib: the message says how to build one."""


@dataclasses.dataclass(frozen=True)
class Settings:
    """RLlib's multi-agent PPO on the two-robot team env, against the reference agents."""

    rllib_python: str = ""
    """Python of a venv with ray[rllib] 2.61 (make it with: bash scripts/rllib_venv.sh /tmp/rllib-venv); required."""
    mode: str = "all"
    """Which robots learn: learner (the true expert acts as a fixed policy), both, or all (both modes)."""
    budget: int = 80_000
    """Env steps (joint steps of the team env) of training per run (one mode, one seed)."""
    seeds: tuple = (0, 1, 2)
    """Training seeds (RLlib's debugging seed: modules and env runners)."""
    n_balls: int = 12
    """Balls on the table."""
    curve_points: int = 10
    """Evaluations along each learning curve (plus one before training)."""
    eval_episodes: int = 10
    """Episodes per learning-curve point (the first of the final seeds; greedy actions)."""
    final_episodes: int = 50
    """Episodes of the final evaluation of the restored modules and of every reference agent."""
    learning_episodes: int = 1000
    """Interaction-learning episodes of the reference best response (as in benchmarks.solo_vs_team)."""
    seed: int = 0
    """Master seed: the reference plan and the evaluation seeds derive from it."""
    timeout_seconds: float = 3600.0
    """A run's worker process is stopped after this many seconds (the run then fails)."""
    out: str = "results/rllib_team"
    """Output folder (results.json, summary.md, learning_curves.png, runs/, checkpoints/)."""
    fresh: bool = False
    """Discard finished runs in --out and start over."""
    quick: bool = False
    """Tiny settings (4 balls, 4,000 steps, one seed, few episodes) for a smoke run of about a minute."""

    def __post_init__(self):
        if self.mode not in MODES + ("all",):
            raise ValueError(f"--mode={self.mode!r} is invalid: allowed learner, both or all")
        if self.budget < 1:
            raise ValueError(f"--budget={self.budget} is invalid: expected at least 1 env step per run")
        if not self.seeds:
            raise ValueError("--seeds is empty: give at least one training seed")
        if len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise ValueError(f"--seeds={','.join(map(str, self.seeds))} is invalid: expected distinct seeds >= 0")
        if self.n_balls < 1:
            raise ValueError(f"--n-balls={self.n_balls} is invalid: expected at least 1")
        if min(self.curve_points, self.eval_episodes, self.final_episodes, self.learning_episodes) < 1:
            raise ValueError("--curve-points, --eval-episodes, --final-episodes and --learning-episodes must be >= 1")
        if self.eval_episodes > self.final_episodes:
            raise ValueError(f"--eval-episodes={self.eval_episodes} exceeds --final-episodes={self.final_episodes}: "
                             "the curve seeds are the first of the final seeds")
        if self.timeout_seconds <= 0:
            raise ValueError(f"--timeout-seconds={self.timeout_seconds} is invalid: expected > 0")

    @property
    def modes(self) -> tuple[str, ...]:
        return MODES if self.mode == "all" else (self.mode,)


def quick(cfg: Settings) -> Settings:
    return dataclasses.replace(cfg, n_balls=4, budget=min(cfg.budget, 4_000), seeds=cfg.seeds[:1], curve_points=2,
                               eval_episodes=4, final_episodes=8, learning_episodes=100)


def task_config(cfg: Settings):
    from sortenv.task import TaskConfig

    return TaskConfig(n_balls=cfg.n_balls)


def eval_seeds(cfg: Settings) -> list[int]:
    return [int(s) for s in np.random.SeedSequence([cfg.seed, 16]).generate_state(cfg.final_episodes)]


def run_name(mode: str, seed: int) -> str:
    return f"{mode}__seed{seed}"


# ----------------------------------------------------------------------------- the venv
def _build_hint(python: str) -> str:
    return (f"build the venv with `bash {VENV_SCRIPT} /tmp/rllib-venv` (ray[rllib] 2.61 pins gymnasium 1.2.2, which "
            "this environment's gymnasium >= 1.4 cannot share), then pass --rllib-python /tmp/rllib-venv/bin/python"
            + (f" (got --rllib-python={python!r})" if python else ""))


def probe_rllib(python: str) -> dict:
    """Versions of ray, torch, gymnasium and pettingzoo in the interpreter ``python``, or
    :class:`RLlibUnavailable` saying what is wrong and how to build the venv."""
    if not python:
        raise RLlibUnavailable("RLlib is not available: --rllib-python is not set; " + _build_hint(python))
    if not (os.path.isfile(python) and os.access(python, os.X_OK)):
        raise RLlibUnavailable(f"RLlib is not available: {python} is not an executable file; " + _build_hint(python))
    code = ("import json, importlib.metadata as md; import ray.rllib, torch, gymnasium, pettingzoo; "
            "print(json.dumps({k: md.version(k) for k in ('ray', 'torch', 'gymnasium', 'pettingzoo')}))")
    try:
        proc = subprocess.run([python, "-c", code], capture_output=True, text=True, timeout=300, env=_worker_env())
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise RLlibUnavailable(f"RLlib is not available: running {python} failed ({exc}); " + _build_hint(python)) from None
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RLlibUnavailable(f"RLlib is not available in {python}: importing ray.rllib, torch, gymnasium and "
                               f"pettingzoo failed ({last}); " + _build_hint(python))
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _worker_env() -> dict:
    """The worker's environment: this checkout first on the path, one thread per library."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", RAY_DEDUP_LOGS="0",
               RAY_USAGE_STATS_ENABLED="0", PYTHONUNBUFFERED="1")
    return env


# ----------------------------------------------------------------------------- runs
def run_spec(cfg: Settings, mode: str, seed: int, out: Path) -> dict:
    """The worker's spec of one run; ``key`` hashes everything that changes its results."""
    d = {"format": FORMAT, "version": 1, "mode": mode, "seed": int(seed), "budget": int(cfg.budget),
         "task": task_config(cfg).to_dict(), "eval_seeds": eval_seeds(cfg), "curve_episodes": int(cfg.eval_episodes),
         "curve_every": max(1, cfg.budget // cfg.curve_points), "ppo": dict(PPO)}
    key = hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return d | {"key": key, "checkpoint": str((out / "checkpoints" / run_name(mode, seed)).resolve())}


def check_result(res, spec: dict) -> dict:
    """``res`` if it is a complete result of the run ``spec``, else ``ValueError`` saying what is wrong."""
    if not isinstance(res, dict):
        raise ValueError(f"a run result is a {type(res).__name__}: expected a JSON object")
    if res.get("format") != FORMAT or res.get("version") != 1:
        raise ValueError(f"a run result has format {res.get('format')!r} version {res.get('version')!r}: "
                         f"expected {FORMAT!r} version 1")
    for k in ("key", "mode", "seed"):
        if res.get(k) != spec[k]:
            raise ValueError(f"the run result's {k} is {res.get(k)!r}, its spec's {spec[k]!r} (made with other settings)")
    for k in ("curve", "final_runs", "expert_alone_runs", "versions", "train_seconds", "env_steps", "trained"):
        if k not in res:
            raise ValueError(f"the run result has no {k!r}")
    n = len(spec["eval_seeds"])
    for name in ("final_runs", "expert_alone_runs"):
        runs = res[name]
        if not isinstance(runs, list) or len(runs) != n:
            got = len(runs) if isinstance(runs, list) else type(runs).__name__
            raise ValueError(f"the run result's {name} has {got} runs: expected {n} (one per evaluation seed)")
        for r in runs:
            missing = [k for k in RUN_KEYS if not isinstance(r, dict) or k not in r]
            if missing:
                raise ValueError(f"a run of the result's {name} lacks {missing}")
    curve = res["curve"]
    if not isinstance(curve, list) or not curve or curve[0].get("steps") != 0:
        raise ValueError("the run result's curve must start with the point before training (steps 0)")
    steps = [p.get("steps") for p in curve]
    if steps != sorted(steps) or any(p.get("episodes") != spec["curve_episodes"] for p in curve):
        raise ValueError(f"the run result's curve is not a learning curve of {spec['curve_episodes']} episodes a point "
                         f"at increasing steps: steps {steps}")
    if not isinstance(res["env_steps"], int) or res["env_steps"] < spec["budget"] or steps[-1] != res["env_steps"]:
        raise ValueError(f"the run result's env_steps={res['env_steps']!r} (last curve point {steps[-1]}) does not "
                         f"cover the budget {spec['budget']}: the run did not finish")
    want = ["learner"] if spec["mode"] == "learner" else ["expert", "learner"]
    if res["trained"] != want:
        raise ValueError(f"the run result trained {res['trained']}: mode {spec['mode']!r} trains {want}")
    missing = [k for k in ("ray", "torch", "gymnasium") if k not in res["versions"]]
    if missing:
        raise ValueError(f"the run result's versions lack {missing}")
    return res


def read_run(out: Path, spec: dict) -> dict | None:
    """The finished record of ``spec`` in ``out/runs``, or ``None`` (absent, unreadable, of other settings)."""
    path = out / "runs" / f"{run_name(spec['mode'], spec['seed'])}.json"
    try:
        return check_result(json.loads(path.read_text()), spec)
    except (OSError, json.JSONDecodeError, ValueError):
        return None


def run_worker(cfg: Settings, spec: dict, out: Path, log=print) -> dict:
    """One run in the RLlib venv; its record (checked) is written to ``runs/``."""
    name = run_name(spec["mode"], spec["seed"])
    (out / "runs").mkdir(parents=True, exist_ok=True)
    spec_path, res_path, log_path = (out / "runs" / f"{name}{s}" for s in (".spec.json", ".json", ".log"))
    write_json_atomic(spec_path, spec)
    with open(log_path, "w") as err:
        proc = subprocess.Popen([cfg.rllib_python, str(WORKER), str(spec_path), str(res_path)], stdout=subprocess.PIPE,
                                stderr=err, text=True, env=_worker_env(), cwd=str(ROOT))
        watchdog = threading.Timer(cfg.timeout_seconds, proc.kill)
        watchdog.start()
        try:
            for line in proc.stdout:  # the worker's curve points, as they come
                log(line.rstrip())
                err.write(line)
            proc.wait()
        finally:
            watchdog.cancel()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    if proc.returncode != 0:
        tail = "".join(log_path.read_text().splitlines(keepends=True)[-25:])
        raise RuntimeError(f"the RLlib worker for {name} failed (exit {proc.returncode}; full log {log_path}):\n{tail}")
    return check_result(json.loads(res_path.read_text()), spec)


# ----------------------------------------------------------------------------- references
def references(cfg: Settings, log=print) -> dict:
    """The expert alone, the best response and the oracle, from the library, on the evaluation seeds."""
    from solvers.evaluate import run_team
    from solvers.method import plan
    from solvers.worlds import DiscreteWorld, build_agents
    from sortenv.discrete_team_v0 import parallel_env
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel

    tc = task_config(cfg)
    p = plan(DiscreteWorld(tc), seed=cfg.seed, episodes=cfg.learning_episodes, log=log)
    solo, team = SoloModel(tc), TeamModel(tc)
    ref = build_agents(p, team, solo, names=("solo", "team", "oracle"))
    expert = ref["solo"][0]
    pairs = {EXPERT_ALONE: (expert, IdleAgent(solo.task.NOOP), 0),
             BEST_RESPONSE: (*ref["team"], int(p.info["demo_steps"]) + int(p.info["learning_steps"]["random"])),
             ORACLE: (*ref["oracle"], 0)}
    env = parallel_env(tc, model=team)
    seeds = eval_seeds(cfg)
    out = {}
    for name, (e, learner, steps) in pairs.items():
        runs = [run_team(env, e, learner, seed=s) for s in seeds]
        out[name] = {"env_steps": steps, "runs": runs, "final": summarise_team_runs(runs),
                     "curve_subset": summarise_team_runs(runs[:cfg.eval_episodes])}
    return out


def cached_references(cfg: Settings, out: Path, log=print) -> dict:
    """:func:`references`, read back from ``references.json`` if made with the same settings."""
    d = {"balls": cfg.n_balls, "seed": cfg.seed, "learning_episodes": cfg.learning_episodes,
         "final_episodes": cfg.final_episodes, "eval_episodes": cfg.eval_episodes, "format": 1}
    key = hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]
    return _cached_references(out / "references.json", key, lambda: references(cfg, log=log), log=log)


# ----------------------------------------------------------------------------- report
def reached(curve: list[dict], ref: dict) -> int | None:
    """Env steps of the first curve point that reaches ``ref`` (its curve-seed summary), or None."""
    for p in curve:
        if p["finished"] == p["episodes"] and p["time_mean"] <= ref["time_mean"] and p["correct_mean"] >= ref["correct_mean"]:
            return int(p["steps"])
    return None


def summarise(cfg: Settings, refs: dict, runs: dict) -> dict:
    per = {}
    for mode in cfg.modes:
        recs = [runs[(mode, s)] for s in cfg.seeds]
        finals = [summarise_team_runs(r["final_runs"]) for r in recs]
        per[mode] = {
            "final_time_mean": float(np.mean([f["time_mean"] for f in finals])),
            "final_time_seed_std": float(np.std([f["time_mean"] for f in finals])),
            "final_time_per_seed": [f["time_mean"] for f in finals],
            "final_correct_mean": float(np.mean([f["correct_mean"] for f in finals])),
            "final_minor_mean": float(np.mean([f["minor_mean"] for f in finals])),
            "final_major_mean": float(np.mean([f["major_mean"] for f in finals])),
            "final_finished": int(sum(f["finished"] for f in finals)),
            "final_episodes": int(sum(f["episodes"] for f in finals)),
            "best_curve_time": float(min(p["time_mean"] for r in recs for p in r["curve"])),
            "steps_to_expert_alone": [reached(r["curve"], refs[EXPERT_ALONE]["curve_subset"]) for r in recs],
            "steps_to_best_response": [reached(r["curve"], refs[BEST_RESPONSE]["curve_subset"]) for r in recs],
            "train_seconds_mean": float(np.mean([r["train_seconds"] for r in recs])),
            "env_steps_per_train_second": float(np.mean([r["env_steps"] / r["train_seconds"] for r in recs])),
        }
    return per


def _steps_text(steps: list, budget: int) -> str:
    hit = [s for s in steps if s is not None]
    if not hit:
        return f"never within {budget:,}"
    txt = ", ".join(f"{s:,}" if s is not None else "never" for s in steps)
    return txt if len(hit) == len(steps) else f"{txt} ({len(hit)}/{len(steps)} seeds)"


def markdown(cfg: Settings, refs: dict, summ: dict, vers: dict, wall: float, kept: int) -> str:
    n = cfg.final_episodes
    rows = []
    for name, r in refs.items():
        f = r["final"]
        rows.append([name, f"{r['env_steps']:,}", f"{f['time_mean']:.1f} +- {f['time_std']:.1f}",
                     f"{f['correct_mean']:.2f}", f"{f['minor_mean']:.2f} / {f['major_mean']:.2f}",
                     f"{f['finished']}/{f['episodes']}", "", ""])
    for mode in cfg.modes:
        s = summ[mode]
        who = "learner learns, true expert fixed" if mode == "learner" else "both robots learn"
        rows.append([f"RLlib PPO, {who}", f"{cfg.budget:,} x {len(cfg.seeds)} seeds",
                     f"{s['final_time_mean']:.1f} (seeds +- {s['final_time_seed_std']:.1f})", f"{s['final_correct_mean']:.2f}",
                     f"{s['final_minor_mean']:.2f} / {s['final_major_mean']:.2f}", f"{s['final_finished']}/{s['final_episodes']}",
                     _steps_text(s["steps_to_expert_alone"], cfg.budget), _steps_text(s["steps_to_best_response"], cfg.budget)])
    w = vers["worker"]
    lines = [f"# RLlib multi-agent PPO on the two-robot team env: {cfg.n_balls} balls", "",
             f"Command: `python -m benchmarks.rllib_team {' '.join(sys.argv[1:])}`".rstrip(), "",
             f"{len(cfg.seeds)} seeds x {cfg.budget:,} env steps (joint steps) per run; final evaluation: the modules "
             f"restored from the checkpoint, greedy, {n} episodes on the seeds the reference agents ran on. RLlib "
             f"{w['ray']}, torch {w['torch']}, gymnasium {w['gymnasium']} (the worker's venv); one Ray CPU, one PyTorch "
             f"thread. Wall time of this invocation {wall / 60:.1f} min"
             f"{f' ({kept} runs kept from an earlier one)' if kept else ''}.", "",
             table(rows, ["agent", "env steps used", "team time (s)", f"correct (of {cfg.n_balls})",
                          "collisions minor / major (per episode)", "finished", "steps to the expert alone's time",
                          "steps to the best response's time"]), "",
             "A run reaches a reference at the first curve point (every "
             f"{max(1, cfg.budget // cfg.curve_points):,} env steps, {cfg.eval_episodes} episodes) where every episode "
             "finished, its mean time is at most the reference's and its mean correct sorts at least the reference's. "
             f"An unfinished episode counts the time at truncation ({task_config(cfg).max_steps} steps). Training speed: "
             + ", ".join(f"{m} {summ[m]['env_steps_per_train_second']:.0f} env steps per second of training" for m in cfg.modes)
             + ".", "", "Plot: `learning_curves.png`."]
    return "\n".join(lines) + "\n"


def plot(out: Path, cfg: Settings, refs: dict, runs: dict) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = (("time_mean", "team time (s)"), ("correct_mean", "balls sorted correctly"),
               ("major_mean", "major collisions per episode"))
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6))
    colors = {"learner": "tab:blue", "both": "tab:orange"}
    ref_style = {EXPERT_ALONE: ("k", ":"), BEST_RESPONSE: ("k", "-"), ORACLE: ("tab:green", "--")}
    for ax, (key, label) in zip(axes, metrics):
        for mode in cfg.modes:
            for i, s in enumerate(cfg.seeds):
                c = runs[(mode, s)]["curve"]
                ax.plot([p["steps"] for p in c], [p[key] for p in c], ".-", color=colors[mode], alpha=0.8,
                        label=(f"PPO, {'learner learns' if mode == 'learner' else 'both learn'} "
                               f"({len(cfg.seeds)} seeds)") if i == 0 else None)
        for name, r in refs.items():
            col, ls = ref_style[name]
            ax.axhline(r["curve_subset"][key], color=col, ls=ls, lw=1.2, label=f"{name}: {r['env_steps']:,} steps")
        ax.set_xlabel("env steps (joint steps of the team env)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"RLlib multi-agent PPO on the two-robot team env ({cfg.n_balls} balls): greedy policies, "
                 f"{cfg.eval_episodes} episodes per point; lines: the reference agents on the same seeds", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    save_png_atomic(fig, out / "learning_curves.png")
    plt.close(fig)
    return "learning_curves.png"


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv)
    if cfg.quick:
        cfg = quick(cfg)
    worker_versions = probe_rllib(cfg.rllib_python)  # before anything else: no venv, no benchmark
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.fresh:
        (out / "references.json").unlink(missing_ok=True)
        shutil.rmtree(out / "runs", ignore_errors=True)
        shutil.rmtree(out / "checkpoints", ignore_errors=True)
    t_all = time.perf_counter()
    refs = cached_references(cfg, out)
    for name, r in refs.items():
        f = r["final"]
        print(f"reference {name}: {f['time_mean']:.1f} s, {f['correct_mean']:.2f} correct, {r['env_steps']:,} env steps")
    jobs = [(m, s) for m in cfg.modes for s in cfg.seeds]
    specs = {j: run_spec(cfg, *j, out) for j in jobs}
    runs = {j: rec for j in jobs if (rec := read_run(out, specs[j])) is not None}
    kept = len(runs)
    if kept:
        print(f"resuming: {kept} finished runs kept, {len(jobs) - kept} to go")
    for j in jobs:
        if j not in runs:
            print(f"training {j[0]} seed {j[1]} ({cfg.budget:,} env steps)", flush=True)
            runs[j] = run_worker(cfg, specs[j], out)
            f = summarise_team_runs(runs[j]["final_runs"])
            print(f"  done: {f['time_mean']:.1f} s, {f['correct_mean']:.2f} correct, {f['finished']}/{f['episodes']} "
                  f"finished ({runs[j]['train_seconds']:.0f} s of training)", flush=True)
    alone = refs[EXPERT_ALONE]["runs"]
    for j, rec in runs.items():  # the venv's env (gymnasium 1.2.2) replays this one's runs exactly
        if rec["expert_alone_runs"] != alone:
            raise AssertionError(f"run {run_name(*j)}: the expert alone in the RLlib venv differs from the reference runs "
                                 "here: the two environments do not step the same env")
    summ = summarise(cfg, refs, runs)
    png = plot(out, cfg, refs, runs)
    wall = time.perf_counter() - t_all
    vers = {"main": versions("torch"), "worker": runs[jobs[0]]["versions"], "worker_probe": worker_versions}
    res = {"settings": dataclasses.asdict(cfg), "ppo": PPO, "versions": vers, "references": refs, "summary": summ,
           "runs": {run_name(*k): v for k, v in runs.items()}, "plots": [png], "wall_seconds": wall}
    write_json_atomic(out / "results.json", res)
    md = markdown(cfg, refs, summ, vers, wall, kept)
    atomic_write(out / "summary.md", lambda fh: fh.write(md))
    print(md)
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'} and {out / png} in {wall:.1f} s")
    return res


if __name__ == "__main__":
    try:
        main()
    except RLlibUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
