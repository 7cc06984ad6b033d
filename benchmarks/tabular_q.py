"""Tabular Q-learning run to convergence on the batched envs, against the reference agents.

On ``BallSort-v0`` (the target: the solo expert's task time, the optimal policy under the true
reward) and on the learner's role ``BallSortTeam-v0`` (the target: the best response's team
time, IRL from one demonstration + BA-Dec-MDP, which consumed ``demo + interaction-learning``
env steps), :func:`solvers.tabular_rl.q_learning` learns from reward alone over ``--num-envs``
batched sub-envs for ``--budget`` env steps, ``--seeds`` seeds.  Along a geometric grid of env
steps the greedy policy is evaluated on the same ``--eval-episodes`` seeds as the references
(same seeds: the same random streams, so a policy that acts as the reference scores as it).  A
run stops early once ``--patience`` curve points in a row reach the target (it has converged
there); a run that never reaches it takes the whole budget.

Reported: each seed's steps to reach the target (``solvers.tabular_rl.steps_to_reach``, the
criterion of ``benchmarks.rl_baselines``) or "not reached within N"; the learning curves' IQM
over seeds with 95% stratified-bootstrap intervals (rliable); and the headline figure, the IQM
of the steps to the target over the best response's env steps (the sample-efficiency ratio of
learning by watching).  Resumable: every finished seed is a record of ``runs.jsonl``.

    python -m benchmarks.tabular_q            # 10M steps x 5 seeds x 2 envs
    python -m benchmarks.tabular_q --quick    # smoke run
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from benchmarks._common import parse_settings, save_png_atomic, settings_key, table, versions, write_json_atomic

SOLO, TEAM = "BallSort-v0", "BallSortTeam-v0"
TARGET = {SOLO: "expert (true reward)", TEAM: "best response (IRL + BA-Dec-MDP)"}


@dataclasses.dataclass(frozen=True)
class Settings:
    """Tabular Q-learning to convergence against watching once."""

    budget: int = 10_000_000
    """Env steps of training per run (one env, one seed)."""
    envs: tuple = (SOLO, TEAM)
    """Envs to train on."""
    seeds: tuple = (0, 1, 2, 3, 4)
    """Training seeds."""
    num_envs: int = 256
    """Batched sub-envs the learner steps at once."""
    curve_points: int = 40
    """Evaluations along each curve, at env steps spaced geometrically from --first-point to --budget."""
    first_point: int = 10_000
    """Env steps of the first evaluation."""
    eval_episodes: int = 100
    """Episodes per evaluation (the same seeds for the references and every curve point)."""
    epsilon_steps: int = 500_000
    """Env steps over which the exploration rate falls from 1 to 0.05."""
    alpha_power: float = 0.6
    """Step size n(s, a) ** -alpha_power."""
    initial_q: float = 0.0
    """Initial value of every Q[s, a] (solvers.tabular_rl.QLearning.initial_q: optimistic values against greedy noops)."""
    tolerance: float = 0.01
    """Slack of reaching the target: time within (1 + tolerance) x its time, correct sorts within tolerance x balls
    (1%: about two standard errors of a 100-episode mean time; a policy as good as the target's that breaks
    ties otherwise scores a little above or below it on the same seeds)."""
    patience: int = 4
    """A run stops once this many curve points in a row have reached the target (it has converged there);
    0: every run takes its whole budget."""
    n_balls: int = 12
    """Balls on the table."""
    learning_episodes: int = 1000
    """Interaction-learning episodes of the reference best response (as benchmarks.solo_vs_team)."""
    bootstrap_reps: int = 2000
    """Bootstrap resamples of rliable's interval estimates."""
    seed: int = 0
    """Master seed: the reference plan and the evaluation seeds derive from it."""
    workers: int = 1
    """Runs (env, seed) trained at once, in worker processes (1: one after another in this process)."""
    ray: bool = False
    """Train the runs on Ray workers (solvers.parallel.Executor): a Ray started here, or --ray-address's cluster."""
    ray_address: str = ""
    """--ray: the cluster to connect to ('auto', 'ray://HEAD:10001'; default RAY_ADDRESS, else a Ray started here)."""
    out: str = "results/tabular_q"
    """Output folder (results.json, runs.jsonl, references.jsonl, learning_curves.png)."""
    fresh: bool = False
    """Discard finished runs in --out and start over."""
    quick: bool = False
    """Tiny settings for a smoke run."""

    def __post_init__(self):
        bad = [e for e in self.envs if e not in TARGET]
        if bad or not self.envs:
            raise ValueError(f"--envs={','.join(self.envs)} is invalid: choose among {','.join(TARGET)}")
        if not self.seeds:
            raise ValueError("--seeds is empty: give at least one training seed")
        if min(self.budget, self.num_envs, self.curve_points, self.eval_episodes, self.first_point) < 1:
            raise ValueError("--budget, --num-envs, --curve-points, --eval-episodes and --first-point must be >= 1")
        if self.workers < 1:
            raise ValueError(f"--workers={self.workers} is invalid: expected at least 1")
        from solvers.parallel import check_ray_flags

        check_ray_flags(self.ray, self.ray_address)


def quick(cfg: Settings) -> Settings:
    return dataclasses.replace(cfg, n_balls=3, budget=20_000, seeds=cfg.seeds[:2], num_envs=32, curve_points=4,
                               first_point=2_000, eval_episodes=8, epsilon_steps=5_000, learning_episodes=30,
                               bootstrap_reps=50)


def eval_seeds(cfg: Settings) -> list[int]:
    return [int(s) for s in np.random.SeedSequence([cfg.seed, 16]).generate_state(cfg.eval_episodes)]


def eval_at(cfg: Settings) -> list[int]:
    return sorted(set(np.geomspace(cfg.first_point, cfg.budget, cfg.curve_points).astype(int).tolist()))


def make_env(cfg: Settings, env_id: str, n: int, shared: dict):
    from solvers.vector_envs import LearnerRoleVectorEnv
    from sortenv.vector import BallSortVectorEnv

    if env_id == SOLO:
        return BallSortVectorEnv(n, shared["config"], model=shared["solo"])
    return LearnerRoleVectorEnv(n, shared["config"], model=shared["team"], expert=shared["expert"])


def references(cfg: Settings, shared: dict, log=print) -> dict:
    """The targets on the evaluation seeds (:func:`solvers.baselines.reference_targets`): the expert
    alone on ``BallSort-v0``; on the learner's role the best response (planned as the main job plans)
    and, for scale, an idle learner."""
    from solvers.baselines import reference_targets, summarise_runs
    from solvers.tabular_rl import batched_runs

    seeds, noop = eval_seeds(cfg), shared["solo"].task.NOOP
    targets = reference_targets(shared["config"], seeds, (SOLO,) + ((TEAM,) if TEAM in cfg.envs else ()),
                                plan_seed=cfg.seed, learning_episodes=cfg.learning_episodes, log=log)
    out = {env_id: {t.pop("name"): t} for env_id, t in targets.items()}
    if TEAM in cfg.envs:
        idle = batched_runs(make_env(cfg, TEAM, len(seeds), shared), lambda o, s, m: np.full(len(o), noop), seeds)
        out[TEAM]["idle learner (expert alone)"] = {"env_steps": 0, **summarise_runs(idle)}
    return out


def train(cfg: Settings, env_id: str, seed: int, shared: dict, log=print) -> dict:
    """One run: Q-learning for the budget, the greedy policy evaluated along the grid."""
    from solvers.baselines import summarise_runs
    from solvers.tabular_rl import QLearning, batched_runs, converged, greedy_actions, q_learning

    seeds = eval_seeds(cfg)
    ev = make_env(cfg, env_id, len(seeds), shared)

    def evaluate(Q):
        return summarise_runs(batched_runs(ev, lambda o, s, m: greedy_actions(Q, s, m), seeds))

    def show(p):
        log(f"  {env_id} seed {seed}: {p['steps']:>10,} steps  time {p['time_mean']:7.1f} s  "
            f"correct {p['correct_mean']:5.2f}  finished {p['finished']}/{p['episodes']}")

    def stop(curve):
        return converged(curve, target, patience=cfg.patience, tolerance=cfg.tolerance, n_balls=cfg.n_balls)

    target = shared["references"][env_id][TARGET[env_id]]
    hyper = QLearning(alpha_power=cfg.alpha_power, epsilon_steps=cfg.epsilon_steps, initial_q=cfg.initial_q)
    res = q_learning(make_env(cfg, env_id, cfg.num_envs, shared), steps=cfg.budget,
                     rng=np.random.default_rng([cfg.seed, seed]), hyper=hyper, evaluate=evaluate,
                     eval_at=eval_at(cfg), on_point=show, stop=stop)
    return {"env": env_id, "seed": seed, "curve": res.curve, "steps": res.steps, "seconds": res.seconds,
            "steps_per_second": res.steps / res.seconds, "visited_pairs": int((res.visits > 0).sum())}


def summarise(cfg: Settings, refs: dict, runs: list[dict]) -> dict:
    from solvers.tabular_rl import iqm_interval, steps_to_reach

    out = {}
    for env_id in cfg.envs:
        recs = sorted((r for r in runs if r["env"] == env_id), key=lambda r: r["seed"])
        target = refs[env_id][TARGET[env_id]]
        reach = [steps_to_reach(r["curve"], target, tolerance=cfg.tolerance, n_balls=cfg.n_balls) for r in recs]
        # a run stopped early (converged on the target) carries its last point forward to the longest run's length
        longest = max(recs, key=lambda r: len(r["curve"]))["curve"]
        times = np.array([[p["time_mean"] for p in r["curve"]] + [r["curve"][-1]["time_mean"]] *
                          (len(longest) - len(r["curve"])) for r in recs])
        steps = [p["steps"] for p in longest]
        s = {"target": TARGET[env_id], "target_time": target["time_mean"], "target_env_steps": target["env_steps"],
             "steps_to_target": reach, "reached": sum(x is not None for x in reach), "runs": len(recs),
             "budget": cfg.budget, "curve_steps": steps,
             "time_curve": iqm_interval(times, reps=cfg.bootstrap_reps, seed=cfg.seed),
             "final_time": [r["curve"][-1]["time_mean"] for r in recs], "trained_steps": [r["steps"] for r in recs],
             "steps_per_second": float(np.mean([r["steps_per_second"] for r in recs]))}
        if s["reached"] == len(recs):
            st = iqm_interval(np.array(reach, dtype=float), reps=cfg.bootstrap_reps, seed=cfg.seed)
            s["steps_to_target_iqm"] = {k: v[0] for k, v in st.items()}
            if target["env_steps"]:
                s["ratio_to_target_steps"] = {k: v[0] / target["env_steps"] for k, v in st.items()}
        out[env_id] = s
    return out


def plot(out: Path, cfg: Settings, summ: dict) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(summ), figsize=(6 * len(summ), 4), squeeze=False)
    for ax, (env_id, s) in zip(axes[0], summ.items()):
        c = s["time_curve"]
        ax.plot(s["curve_steps"], c["iqm"], label=f"Q-learning, IQM of {s['runs']} seeds")
        ax.fill_between(s["curve_steps"], c["low"], c["high"], alpha=0.3, label="95% bootstrap CI")
        ax.axhline(s["target_time"], color="k", ls="--", label=s["target"])
        if s["target_env_steps"]:
            ax.axvline(s["target_env_steps"], color="k", ls=":", label=f"its env steps ({s['target_env_steps']:,})")
        ax.set(xscale="log", xlabel="env steps", ylabel="task time (s), greedy policy", title=env_id,
               ylim=(0, 2.2 * s["target_time"]))
        ax.legend(fontsize=8)
    return str(save_png_atomic(fig, out / "learning_curves.png"))


def _train_runs(cfg: Settings, todo: list[tuple[str, int]], shared: dict, log):
    """The runs ``todo`` as they end: one after another here, or on ``--workers`` processes / Ray
    workers (each builds the task once, :func:`_init_worker`; the same records either way)."""
    if cfg.workers == 1 and not cfg.ray:
        for env_id, seed in todo:
            yield train(cfg, env_id, seed, shared, log=log)
        return
    if not todo:
        return
    from solvers.parallel import Executor

    ex = Executor.from_flags(workers=cfg.workers, ray=cfg.ray, ray_address=cfg.ray_address)
    log(f"training {len(todo)} runs on {ex.describe()}")
    refs = shared["references"]
    with ex.session(), ex.pool(ex.n_workers(len(todo))) as pool:
        yield from pool.imap_unordered(_train_job, [(cfg, refs, e, s) for e, s in todo])


def _train_job(job) -> dict:
    """One run in a worker, the task built once per worker (:func:`solvers.parallel.worker_cached`)."""
    from solvers.parallel import worker_cached

    cfg, refs, env_id, seed = job
    shared = worker_cached(("tabular_q", cfg), lambda: _shared(cfg) | {"references": refs})
    return train(cfg, env_id, seed, shared, log=lambda *a: None)


def _shared(cfg: Settings) -> dict:
    from solvers.agents import ExpertAgent
    from sortenv.tabular import SoloModel
    from sortenv.task import TaskConfig
    from sortenv.team import TeamModel

    tc = TaskConfig(n_balls=cfg.n_balls)
    solo = SoloModel(tc)
    return {"config": tc, "solo": solo, "expert": ExpertAgent(solo), "team": TeamModel(tc) if TEAM in cfg.envs else None}


def main(argv=None, log=print) -> dict:
    from sortenv._io import append_record, resume_records

    cfg = parse_settings(Settings, argv)
    cfg = quick(cfg) if cfg.quick else cfg
    out, t0 = Path(cfg.out), time.perf_counter()
    shared = _shared(cfg)
    # initial_q at its default leaves the key of the records made before the setting existed
    key = settings_key(cfg, ignore=("out", "fresh", "seeds", "envs", "workers", "ray", "ray_address")
                       + (("initial_q",) if cfg.initial_q == 0.0 else ()))
    # the references depend on the task, the plan and the evaluation seeds only
    ref_key = settings_key(cfg, ignore=tuple(f.name for f in dataclasses.fields(cfg) if f.name not in
                                             ("n_balls", "learning_episodes", "eval_episodes", "seed")))
    saved = resume_records(out / "references.jsonl", ref_key, fresh=cfg.fresh)
    if saved and all(e in saved[-1]["references"] for e in cfg.envs):
        refs = saved[-1]["references"]
    else:
        refs = references(cfg, shared, log=log)
        append_record(out / "references.jsonl", {"key": ref_key, "references": refs})
    shared["references"] = refs
    runs = resume_records(out / "runs.jsonl", key, fresh=cfg.fresh)
    have = {(r["env"], r["seed"]) for r in runs}
    todo = [(e, s) for e in cfg.envs for s in cfg.seeds if (e, s) not in have]
    for rec in _train_runs(cfg, todo, shared, log):
        rec = {"key": key, **rec}
        append_record(out / "runs.jsonl", rec)  # as each ends: an interrupted benchmark keeps it
        runs.append(rec)
    runs = sorted((r for r in runs if r["env"] in cfg.envs and r["seed"] in cfg.seeds),  # in seed order, however
                  key=lambda r: (cfg.envs.index(r["env"]), cfg.seeds.index(r["seed"])))       # the runs ended
    summ = summarise(cfg, refs, runs)
    res = {"settings": dataclasses.asdict(cfg), "versions": versions("rliable", "arch", "ray"), "references": refs,
           "summary": summ, "seconds": time.perf_counter() - t0}
    report(res, log)
    res["plot"] = plot(out, cfg, summ)
    write_json_atomic(out / "results.json", res)
    log(f"wrote {out / 'results.json'} and {res['plot']}")
    return res


def report(res: dict, log=print) -> None:
    rows = []
    for env_id, s in res["summary"].items():
        reach = ", ".join("not reached" if x is None else f"{x:,}" for x in s["steps_to_target"])
        iqm = s.get("steps_to_target_iqm")
        head = (f"{iqm['iqm']:,.0f} [{iqm['low']:,.0f}, {iqm['high']:,.0f}]" if iqm
                else f"{s['reached']}/{s['runs']} reached within {s['budget']:,}")
        ratio = s.get("ratio_to_target_steps")
        rows.append([env_id, f"{s['target']} {s['target_time']:.1f} s ({s['target_env_steps']:,} steps)", reach, head,
                     f"{ratio['iqm']:,.0f}x" if ratio else "-", f"{s['time_curve']['iqm'][-1]:.1f} s",
                     f"{s['steps_per_second']:,.0f}"])
    log(table(rows, ["env", "target", "steps to target per seed", "IQM [95% CI]", "/ target's steps",
                     "final time (IQM)", "env-steps/s"]))


if __name__ == "__main__":
    main()
