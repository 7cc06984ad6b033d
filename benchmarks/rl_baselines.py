"""RL baselines against the reference agents: how many env steps does watching once save?

The reference agents learn the teammate role from *one demonstration* (MaxEnt IRL) plus
short *interaction-learning* episodes (the BA-Dec-MDP's Dirichlet counts), then plan
(:func:`solvers.method.plan`).  The baselines learn it from reward alone, by trial and
error: PPO, DQN and MaskablePPO from stable-baselines3 / sb3-contrib (:mod:`solvers.baselines`)
on ``BallSort-v0`` (one robot, true reward) and ``BallSortTeam-v0`` (the learner's role, the
true expert inside, team reward), several seeds each.

Every ``budget / curve_points`` env steps a run's policy is evaluated deterministically for
``--eval-episodes`` episodes on fixed seeds: balls sorted correctly, task time, return; at
the end the saved model is loaded back (``Algo.load``) and evaluated for ``--final-episodes``
episodes on the seeds the reference agents are evaluated on.  The reference agents are drawn
as lines, each with a marker at the env steps it consumed (demonstration steps + interaction
learning steps; the oracle and the solo expert plan on the true model and consume none).

A run *reaches* a reference at the first curve point where its mean task time is at most
``(1 + tolerance)`` times the reference's, its mean correct sorts at least the reference's
minus ``tolerance * balls``, and every episode finished (both measured on the same seeds).

Writes ``results.json``, ``summary.md`` and ``learning_curves.png`` into ``--out``; every
finished training run keeps its model (``models/*.zip``) and record (``runs/*.json``) and the
reference agents theirs (``references.json``), so an interrupted benchmark resumes with the runs
still to do (same settings; ``--fresh`` starts over).

    python -m benchmarks.rl_baselines             # defaults: about 20 minutes on 2 cores
    python -m benchmarks.rl_baselines --quick     # about a minute
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks._common import atomic_write, parse_settings, table, versions, write_json_atomic
from benchmarks._common import cached_references as _cached_references

SOLO, TEAM = "BallSort-v0", "BallSortTeam-v0"


@dataclasses.dataclass(frozen=True)
class Settings:
    """PPO, DQN and MaskablePPO against watching once (IRL + BA-Dec-MDP)."""

    budget: int = 80_000
    """Env steps of training per run (one algorithm, one env, one seed)."""
    algos: tuple = ("PPO", "MaskablePPO", "DQN")
    """Baselines to train (keys of solvers.baselines.ALGOS)."""
    envs: tuple = (SOLO, TEAM)
    """Envs to train on."""
    seeds: tuple = (0, 1, 2)
    """Training seeds (each run also seeds its envs)."""
    n_balls: int = 12
    """Balls on the table."""
    curve_points: int = 15
    """Evaluations along each learning curve (plus one before training)."""
    eval_episodes: int = 10
    """Episodes per learning-curve point (fixed seeds, deterministic actions)."""
    final_episodes: int = 50
    """Episodes of the final evaluation of every reloaded model and of every reference agent."""
    tolerance: float = 0.0
    """Slack of 'reaching' a reference: time within (1 + tolerance) x its time, correct sorts within tolerance x balls."""
    learning_episodes: int = 1000
    """Interaction-learning episodes of the reference best response (as in benchmarks.solo_vs_team)."""
    seed: int = 0
    """Master seed: the reference plan and the evaluation seeds derive from it."""
    workers: int = 2
    """Training runs in parallel (processes, one PyTorch thread each; with --ray, Ray workers)."""
    ray: bool = False
    """Train the runs on Ray workers (solvers.parallel.Executor): a Ray started here, or the cluster of
    --ray-address (whose nodes must all see --out: each run writes its model and record there)."""
    ray_address: str = ""
    """--ray: the cluster to connect to ('auto', 'ray://HEAD:10001'; default RAY_ADDRESS, else a Ray started here)."""
    out: str = "results/rl_baselines"
    """Output folder (results.json, summary.md, learning_curves.png, models/, runs/)."""
    fresh: bool = False
    """Discard finished runs in --out and start over."""
    progress: bool = True
    """Show a progress bar over all training steps."""
    quick: bool = False
    """Tiny settings (4 balls, 6000 steps, one seed, few episodes) for a smoke run of about a minute."""

    def __post_init__(self):
        from solvers.baselines import ALGOS, ENV_IDS

        if self.budget < 1:
            raise ValueError(f"--budget={self.budget} is invalid: expected at least 1 env step per run")
        bad = [a for a in self.algos if a not in ALGOS]
        if bad or not self.algos:
            raise ValueError(f"--algos={','.join(self.algos)} is invalid: choose among {','.join(ALGOS)}")
        bad = [e for e in self.envs if e not in ENV_IDS]
        if bad or not self.envs:
            raise ValueError(f"--envs={','.join(self.envs)} is invalid: choose among {','.join(ENV_IDS)}")
        if not self.seeds:
            raise ValueError("--seeds is empty: give at least one training seed")
        if min(self.curve_points, self.eval_episodes, self.final_episodes, self.workers) < 1:
            raise ValueError("--curve-points, --eval-episodes, --final-episodes and --workers must be >= 1")
        if self.eval_episodes > self.final_episodes:
            raise ValueError(f"--eval-episodes={self.eval_episodes} exceeds --final-episodes={self.final_episodes}: "
                             "the curve seeds are the first of the final seeds")
        if self.tolerance < 0:
            raise ValueError(f"--tolerance={self.tolerance} is invalid: expected >= 0")
        from solvers.parallel import check_ray_flags

        check_ray_flags(self.ray, self.ray_address)


def quick(cfg: Settings) -> Settings:
    return dataclasses.replace(cfg, n_balls=4, budget=min(cfg.budget, 6_000), seeds=cfg.seeds[:1], curve_points=4,
                               eval_episodes=4, final_episodes=10, learning_episodes=100)


def task_config(cfg: Settings):
    from sortenv.task import TaskConfig

    return TaskConfig(n_balls=cfg.n_balls)


def eval_seeds(cfg: Settings) -> list[int]:
    return [int(s) for s in np.random.SeedSequence([cfg.seed, 6]).generate_state(cfg.final_episodes)]


def run_name(env_id: str, algo: str, seed: int) -> str:
    return f"{env_id.replace('-', '_')}__{algo}__seed{seed}"


def run_key(cfg: Settings, env_id: str, algo: str, seed: int) -> str:
    """Hash of everything that changes one run's results (hyperparameters included)."""
    from solvers.baselines import ALGOS

    spec = dataclasses.asdict(ALGOS[algo])
    # "balls": the key of the hash before the setting was renamed n_balls (finished runs stay valid)
    d = {"env": env_id, "algo": algo, "seed": seed, "spec": spec, "budget": cfg.budget, "balls": cfg.n_balls,
         "curve_points": cfg.curve_points, "eval_episodes": cfg.eval_episodes,
         "final_episodes": cfg.final_episodes, "master": cfg.seed, "format": 1}
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- reference agents
def references_key(cfg: Settings) -> str:
    d = {"balls": cfg.n_balls, "seed": cfg.seed, "learning_episodes": cfg.learning_episodes,
         "final_episodes": cfg.final_episodes, "eval_episodes": cfg.eval_episodes, "format": 1}
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def cached_references(cfg: Settings, out: Path, log=print) -> dict:
    """:func:`references`, read back from ``references.json`` if made with the same settings."""
    return _cached_references(out / "references.json", references_key(cfg), lambda: references(cfg, log=log), log=log,
                              what="the reference agents' plan and runs are")


def references(cfg: Settings, log=print) -> dict:
    """The reference agents, evaluated in the same single-agent envs and on the same seeds
    as the baselines (and checked against :func:`solvers.evaluate.run_team` / ``run_solo``)."""
    from solvers.agents import IdleAgent
    from solvers.baselines import evaluate_agent_runs, summarise_runs
    from solvers.envs import LearnerRoleEnv
    from solvers.evaluate import run_solo, run_team
    from solvers.method import plan
    from solvers.worlds import DiscreteWorld, build_agents
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.discrete_team_v0 import parallel_env
    from sortenv.single_agent import SingleAgentView
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel

    tc = task_config(cfg)
    p = plan(DiscreteWorld(tc), seed=cfg.seed, episodes=cfg.learning_episodes, log=log)  # as the main job plans
    demo = int(p.info["demo_steps"])
    learn = int(p.info["learning_steps"]["random"])
    solo, team = SoloModel(tc), TeamModel(tc)
    ref = build_agents(p, team, solo)
    expert, br, naive = ref["solo"][0], ref["team"][1], ref["naive"][1]
    orc_E, orc_L = ref["oracle"]

    seeds = eval_seeds(cfg)
    team_env = LearnerRoleEnv(tc, model=team, expert=expert)
    agents = {
        SOLO: {
            "expert (true reward)": (expert, 0, "plans on the true model and reward"),
            "IRL policy (one demonstration)": (naive, demo, "demonstration"),
        },
        TEAM: {
            "best response (IRL + BA-Dec-MDP)": (br, demo + learn, "demonstration + interaction learning"),
            "naive teammate (IRL solo policy)": (naive, demo, "demonstration"),
            "oracle (true model)": (orc_L, 0, "plans jointly on the true model"),
            "idle learner (expert alone)": (IdleAgent(solo.task.NOOP), 0, "does nothing"),
        },
    }
    out: dict = {SOLO: {}, TEAM: {}}
    for env_id, group in agents.items():
        for name, (agent, steps, how) in group.items():
            if env_id == SOLO:
                env = BallSortEnv(tc, model=solo)
                recs = evaluate_agent_runs(env, agent, seeds)
                check = [run_solo(env, agent, seed=s) for s in seeds]
            else:
                if name.startswith("oracle"):
                    env = SingleAgentView(parallel_env(tc, model=team), "learner", {"expert": orc_E})
                    check = [run_team(env.parallel_env, orc_E, orc_L, seed=s) for s in seeds]
                else:
                    env = team_env
                    check = [run_team(env.parallel_env, expert, agent, seed=s) for s in seeds]
                recs = evaluate_agent_runs(env, agent, seeds)
            for r, c in zip(recs, check):  # the single-agent view replays the reference runner exactly
                if (r["sorted_correctly"], r["time"], r["steps"]) != (c["sorted_correctly"], c["time"], c["steps"]):
                    raise AssertionError(f"{name}: the single-agent env and the reference runner disagree: {r} vs {c}")
            out[env_id][name] = {"env_steps": steps, "steps_from": how, "runs": recs,
                                 "final": summarise_runs(recs), "curve_subset": summarise_runs(recs[:cfg.eval_episodes])}
    out["plan"] = {"demo_steps": demo, "learning_steps": learn, "ile": p.info["ile"], "divergence": p.info["divergence"],
                   "weights": np.asarray(p.weights).tolist()}
    return out


#: the reference each env's baselines must reach
TARGET = {SOLO: "expert (true reward)", TEAM: "best response (IRL + BA-Dec-MDP)"}


# ----------------------------------------------------------------------------- training runs
def _job(args, report=None) -> dict:
    """One training run in a worker: train, save, reload, evaluate; record written atomically."""
    cfg, env_id, algo, seed, out, queue = args
    import torch

    torch.set_num_threads(1)
    from solvers.baselines import ALGOS, evaluate_policy_runs, load, summarise_runs, train

    spec = ALGOS[algo]
    tc = task_config(cfg)
    seeds = eval_seeds(cfg)
    name = run_name(env_id, algo, seed)
    if queue is not None:
        report = queue.put
    res = train(algo, env_id, timesteps=cfg.budget, seed=seed, path=out / "models" / f"{name}.zip", config=tc,
                eval_seeds=seeds[:cfg.eval_episodes], eval_every=max(1, cfg.budget // cfg.curve_points),
                progress=report or False)
    model = load(algo, res["path"])  # evaluate the saved file, not the object in memory
    t0 = time.perf_counter()
    final = evaluate_policy_runs(model, res["eval_envs"], seeds, masked=spec.masked)
    rec = {"key": run_key(cfg, env_id, algo, seed), "env": env_id, "algo": algo, "seed": seed,
           "model": str(res["path"].relative_to(out)), "train_seconds": res["seconds"],
           "eval_seconds": time.perf_counter() - t0, "timesteps": int(model.num_timesteps),
           "curve": res["curve"], "final_runs": final, "final": summarise_runs(final)}
    write_json_atomic(out / "runs" / f"{name}.json", rec)
    return rec


def read_run(out: Path, cfg: Settings, env_id: str, algo: str, seed: int) -> dict | None:
    path = out / "runs" / f"{run_name(env_id, algo, seed)}.json"
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if rec.get("key") != run_key(cfg, env_id, algo, seed) or not (out / rec.get("model", "-")).exists():
        return None
    return rec


def train_all(cfg: Settings, out: Path, log=print) -> dict[tuple, dict]:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    jobs = [(e, a, s) for e in sorted(cfg.envs, key=lambda e: e != TEAM) for a in cfg.algos for s in cfg.seeds]
    done = {}
    for j in jobs:
        rec = read_run(out, cfg, *j)
        if rec is not None:
            done[j] = rec
    todo = [j for j in jobs if j not in done]
    if done:
        log(f"resuming: {len(done)} finished training runs kept (models and curves), {len(todo)} to go")
    if not todo:
        return done
    bar = _progress(len(todo) * cfg.budget, cfg.progress)

    def finish(rec):
        done[(rec["env"], rec["algo"], rec["seed"])] = rec
        bar.write(f"  {rec['env']} {rec['algo']} seed {rec['seed']}: {rec['final']['time_mean']:.1f} s, "
                  f"{rec['final']['correct_mean']:.2f} correct, return {rec['final']['return_mean']:.1f} "
                  f"({rec['train_seconds']:.0f} s)")

    if cfg.ray:
        return _train_on_ray(cfg, out, todo, done, finish, bar, log)
    if cfg.workers == 1 or len(todo) == 1:  # in this process: no start-up cost of worker processes
        for j in todo:
            finish(_job((cfg, *j, out, None), bar.update))
        bar.close()
        return done
    ctx = mp.get_context("spawn")
    with ctx.Manager() as manager, ProcessPoolExecutor(max_workers=min(cfg.workers, len(todo)), mp_context=ctx) as pool:
        queue = manager.Queue()
        futures = {pool.submit(_job, (cfg, *j, out, queue)): j for j in todo}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            while not queue.empty():
                bar.update(queue.get())
            for f in finished:
                finish(f.result())
        while not queue.empty():
            bar.update(queue.get())
    bar.close()
    return done


def _train_on_ray(cfg: Settings, out: Path, todo: list, done: dict, finish, bar, log) -> dict[tuple, dict]:
    """The runs on Ray workers (the same runs, seeds and records as in local processes); the bar
    moves by a run's budget as each run ends."""
    from solvers.parallel import Executor

    ex = Executor.from_flags(workers=cfg.workers, ray=True, ray_address=cfg.ray_address)
    log(f"--ray: {len(todo)} training runs on {ex.describe()}")
    with ex.session(), ex.pool(ex.n_workers(len(todo))) as pool:
        for rec in pool.imap_unordered(_job, [(cfg, *j, out.resolve(), None) for j in todo]):
            bar.update(cfg.budget)
            finish(rec)
    bar.close()
    return done


def _progress(total: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc="training", unit="step", unit_scale=True, file=sys.stderr, disable=not enabled,
                dynamic_ncols=True)


# ----------------------------------------------------------------------------- report
def reached(curve: list[dict], ref: dict, cfg: Settings) -> int | None:
    """Env steps of the first curve point that reaches ``ref`` (its curve-seed summary), or None."""
    t, c = ref["time_mean"], ref["correct_mean"]
    for p in curve:
        if p["finished"] == p["episodes"] and p["time_mean"] <= (1 + cfg.tolerance) * t \
                and p["correct_mean"] >= c - cfg.tolerance * cfg.n_balls:
            return int(p["steps"])
    return None


def summarise(cfg: Settings, refs: dict, runs: dict[tuple, dict]) -> dict:
    per: dict = {}
    for env_id in cfg.envs:
        target = refs[env_id][TARGET[env_id]]
        for algo in cfg.algos:
            recs = [runs[(env_id, algo, s)] for s in cfg.seeds]
            steps = [reached(r["curve"], target["curve_subset"], cfg) for r in recs]
            finals = [r["final"] for r in recs]
            best = [min(p["time_mean"] for p in r["curve"]) for r in recs]
            per[f"{env_id}/{algo}"] = {
                "env": env_id, "algo": algo, "target": TARGET[env_id], "steps_to_target": steps,
                "seeds_reaching": sum(s is not None for s in steps),
                "final_time_mean": float(np.mean([f["time_mean"] for f in finals])),
                "final_time_seed_std": float(np.std([f["time_mean"] for f in finals])),
                "final_correct_mean": float(np.mean([f["correct_mean"] for f in finals])),
                "final_return_mean": float(np.mean([f["return_mean"] for f in finals])),
                "final_finished": int(sum(f["finished"] for f in finals)),
                "final_episodes": int(sum(f["episodes"] for f in finals)),
                "best_curve_time": float(min(best)),
                "train_seconds": float(np.mean([r["train_seconds"] for r in recs])),
            }
    return per


def _steps_text(steps: list, budget: int) -> str:
    hit = [s for s in steps if s is not None]
    if not hit:
        return f"never within {budget:,}"
    txt = ", ".join(f"{s:,}" if s is not None else "never" for s in steps)
    return txt if len(hit) == len(steps) else f"{txt} ({len(hit)}/{len(steps)} seeds)"


def markdown(cfg: Settings, refs: dict, summ: dict, wall: float, kept: int = 0) -> str:
    n = cfg.final_episodes
    lines = [f"# RL baselines against watching once: {cfg.n_balls} balls", "",
             f"Command: `python -m benchmarks.rl_baselines {' '.join(sys.argv[1:])}`".rstrip(), "",
             f"{len(cfg.seeds)} seeds x {cfg.budget:,} env steps per run; final evaluation: the reloaded model, "
             f"{n} episodes (deterministic actions) on the seeds the reference agents ran on. "
             f"Wall time of this invocation {wall / 60:.1f} min"
             f"{f' ({kept} runs kept from an earlier one)' if kept else ''}; training time per run in results.json.", ""]
    for env_id in cfg.envs:
        target = TARGET[env_id]
        rows = []
        for name, r in refs[env_id].items():
            f = r["final"]
            rows.append([name, f"{r['env_steps']:,} ({r['steps_from']})", "(reference)" if name == target else "",
                         f"{f['time_mean']:.1f} +- {f['time_std']:.1f}", f"{f['correct_mean']:.2f}",
                         f"{f['return_mean']:.1f}", f"{f['finished']}/{f['episodes']}"])
        for algo in cfg.algos:
            s = summ[f"{env_id}/{algo}"]
            rows.append([algo, f"{cfg.budget:,} x {len(cfg.seeds)} seeds", _steps_text(s["steps_to_target"], cfg.budget),
                         f"{s['final_time_mean']:.1f} (seeds +- {s['final_time_seed_std']:.1f})",
                         f"{s['final_correct_mean']:.2f}", f"{s['final_return_mean']:.1f}",
                         f"{s['final_finished']}/{s['final_episodes']}"])
        ret = "team return" if env_id == TEAM else "return"
        lines += [f"## {env_id}", "", table(rows, ["agent", "env steps used", f"steps to reach the {target}'s time",
                                                   "task time (s)", f"correct (of {cfg.n_balls})", ret, "finished"]), ""]
    plan = refs["plan"]
    lines += [f"The reference agents' env steps: the demonstration ({plan['demo_steps']} steps of BallSort-v0) and, "
              f"for the best response, {plan['learning_steps']:,} steps of interaction learning "
              f"({cfg.learning_episodes} episodes of horizon 3); the oracle and the solo expert plan on the true model.",
              "A baseline reaches a reference at the first curve point (every "
              f"{max(1, cfg.budget // cfg.curve_points):,} steps, {cfg.eval_episodes} episodes) where its mean time is at "
              f"most {1 + cfg.tolerance:g} x the reference's, its mean correct sorts at least the reference's"
              f"{f' minus {cfg.tolerance * cfg.n_balls:g}' if cfg.tolerance else ''} and every episode finished. "
              "An unfinished episode counts the time at truncation (500 steps).", "",
              "Plot: `learning_curves.png`."]
    return "\n".join(lines) + "\n"


def plot(out: Path, cfg: Settings, refs: dict, runs: dict) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = (("correct_mean", "balls sorted correctly"), ("time_mean", "task time (s)"), ("return_mean", "return"))
    fig, axes = plt.subplots(len(cfg.envs), 3, figsize=(15, 4.2 * len(cfg.envs)), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    ref_style = {"best response": ("k", "-"), "oracle": ("tab:green", "--"), "naive": ("tab:red", "--"),
                 "expert": ("k", "-"), "IRL": ("tab:purple", ":"), "idle": ("0.6", ":")}
    for i, env_id in enumerate(cfg.envs):
        for j, (key, label) in enumerate(metrics):
            ax = axes[i, j]
            for k, algo in enumerate(cfg.algos):
                curves = [runs[(env_id, algo, s)]["curve"] for s in cfg.seeds]
                n = min(len(c) for c in curves)
                x = np.array([c[m]["steps"] for m in range(n) for c in curves[:1]])
                y = np.array([[c[m][key] for m in range(n)] for c in curves])
                ax.plot(x, y.mean(axis=0), ".-", color=colors[k], label=f"{algo} ({len(cfg.seeds)} seeds)")
                if len(curves) > 1:
                    ax.fill_between(x, y.min(axis=0), y.max(axis=0), color=colors[k], alpha=0.2)
            for name, r in refs[env_id].items():
                col, ls = next(v for kk, v in ref_style.items() if name.startswith(kk))
                v = r["curve_subset"][key]
                ax.axhline(v, color=col, ls=ls, lw=1.2, label=f"{name}: {r['env_steps']:,} steps")
                ax.plot([r["env_steps"]], [v], marker="o", color=col, ms=7)
            ax.set_xscale("symlog", linthresh=100)
            ax.set_xlim(left=0, right=max(cfg.budget * 1.05, 200))
            ax.set_xlabel("env steps (log above 100)")
            ax.set_ylabel(label)
            ax.set_title(f"{env_id}: {label}")
            ax.grid(alpha=0.3)
        axes[i, 0].legend(fontsize=7, loc="best")
    fig.suptitle(f"Learning from reward against watching once ({cfg.n_balls} balls).\nCurves: mean over seeds, band "
                 f"min-max, {cfg.eval_episodes} episodes per point; lines: the reference agents on the same "
                 f"{cfg.eval_episodes} seeds, markers at the env steps each consumed", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(out / "learning_curves.png", dpi=100)
    plt.close(fig)
    return "learning_curves.png"


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv)
    if cfg.quick:
        cfg = quick(cfg)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.fresh:
        (out / "references.json").unlink(missing_ok=True)
        for sub in ("runs", "models"):
            for f in (out / sub).glob("*"):
                f.unlink()
    t_all = time.perf_counter()
    refs = cached_references(cfg, out)
    for env_id in cfg.envs:
        for name, r in refs[env_id].items():
            f = r["final"]
            print(f"reference {env_id} {name}: {f['time_mean']:.1f} s, {f['correct_mean']:.2f} correct, "
                  f"return {f['return_mean']:.1f}, {r['env_steps']} env steps")
    n_jobs = len(cfg.envs) * len(cfg.algos) * len(cfg.seeds)
    kept = sum(read_run(out, cfg, e, a, s) is not None for e in cfg.envs for a in cfg.algos for s in cfg.seeds)
    runs = train_all(cfg, out)
    assert len(runs) == n_jobs
    summ = summarise(cfg, refs, runs)
    png = plot(out, cfg, refs, runs)
    wall = time.perf_counter() - t_all
    res = {"settings": dataclasses.asdict(cfg), "versions": versions("torch", "stable_baselines3", "sb3_contrib", "ray"),
           "references": refs, "summary": summ, "targets": TARGET,
           "runs": {run_name(*k): v for k, v in runs.items()}, "plots": [png], "wall_seconds": wall}
    write_json_atomic(out / "results.json", res)
    md = markdown(cfg, refs, summ, wall, kept)
    atomic_write(out / "summary.md", lambda fh: fh.write(md))
    print(md)
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'} and {out / png} in {wall:.1f} s")
    return res


if __name__ == "__main__":
    main()
