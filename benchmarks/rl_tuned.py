"""Tuned RL baselines on the batched envs, run to convergence or to their budget, against watching once.

For each baseline (MaskablePPO, PPO, DQN) and env (``BallSort-v0``: the target is the solo expert's
task time; the learner's role ``BallSortTeam-v0``: the best response's team time), a small Optuna
search (:func:`solvers.tuning.tune`: ``--trials`` trials of ``--trial-steps`` env steps, TPE seeded
by ``--seed``, median pruning, objective = mean task time + ``--miss-seconds`` per ball not sorted
correctly on ``--search-episodes`` seeds of their own), then ``--seeds`` runs of the best configuration
for ``--budget`` env steps each (:func:`solvers.tuning.train_curve`), the deterministic policy
evaluated every ``budget / curve_points`` steps on the ``--eval-episodes`` seeds the targets were
measured on.  A run stops early once ``--patience`` points in a row reach the target.

A run *reaches* the target at the first curve point whose mean time is at most ``(1 + tolerance)``
times the target's, whose mean correct sorts are at least the target's (minus ``tolerance * balls``)
and where every episode finished (:func:`solvers.tabular_rl.steps_to_reach`, the rule of
``benchmarks.rl_baselines``).  Reported: each seed's steps to the target or "not reached within N",
the learning curves' IQM over seeds with 95% stratified-bootstrap intervals (rliable; a run stopped
early carries its last point forward), and the headline: those steps against the best response's
env steps (2,889 at 12 balls).

Resumable: the searches live in an Optuna journal (``search.journal``), every finished seed is a line
of ``runs.jsonl``, the targets a line of ``references.jsonl``; run subsets with ``--algos``/``--envs``
into one ``--out`` and a last invocation with all of them only reports.

    python -m benchmarks.rl_tuned                 # see the README for the budgets measured
    python -m benchmarks.rl_tuned --quick         # smoke run, under a minute
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from benchmarks._common import atomic_write, parse_settings, save_png_atomic, settings_key, table, versions, write_json_atomic

SOLO, TEAM = "BallSort-v0", "BallSortTeam-v0"
ALGOS = ("MaskablePPO", "PPO", "DQN")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Tuned PPO, MaskablePPO and DQN on the batched envs against watching once."""

    algos: tuple = ALGOS
    """Baselines (keys of solvers.tuning.SPACES)."""
    envs: tuple = (SOLO, TEAM)
    """Envs to train on."""
    n_balls: int = 12
    """Balls on the table."""
    max_steps: int = 0
    """Steps before an episode is truncated (0: the task's default, 500)."""
    num_envs: int = 64
    """Batched sub-envs every run trains on."""
    trials: int = 6
    """Trials of each search (finished or pruned)."""
    trial_steps: int = 100_000
    """Env steps of each trial (unless pruned)."""
    trial_budgets: tuple = ("DQN=40000",)
    """Per-algorithm overrides of --trial-steps, as ALGO=STEPS (e.g. DQN=100000)."""
    trial_points: int = 4
    """Evaluations along a trial (where the pruner may stop it); the last one is its value."""
    search_episodes: int = 50
    """Episodes of each search evaluation (seeds of their own, not the targets')."""
    startup_trials: int = 4
    """Random trials before TPE models the results, and trials before pruning starts."""
    warmup_fraction: float = 0.4
    """Fraction of a trial's steps before it may be pruned."""
    miss_seconds: float = 20.0
    """Search objective: seconds added per ball not sorted correctly (mean task time is the rest)."""
    search_seed: int = 1000
    """Training seed of every trial (trials differ by hyperparameters only; the seed runs use --seeds)."""
    seeds: tuple = (0, 1, 2, 3, 4)
    """Training seeds of the best configuration."""
    budget: int = 500_000
    """Env steps per seed run."""
    budgets: tuple = ("DQN=100000",)
    """Per-algorithm overrides of --budget, as ALGO=STEPS (e.g. DQN=500000)."""
    curve_points: int = 25
    """Evaluations along a seed run, every budget / curve_points env steps (plus one before training)."""
    eval_episodes: int = 100
    """Episodes per curve point, on the seeds the targets were measured on."""
    tolerance: float = 0.01
    """Slack of reaching the target: time within (1 + tolerance) x its time, correct within tolerance x balls."""
    patience: int = 3
    """A seed run stops once this many curve points in a row reach the target; 0: every run takes its budget."""
    learning_episodes: int = 1000
    """Interaction-learning episodes of the reference best response (as benchmarks.solo_vs_team)."""
    bootstrap_reps: int = 2000
    """Bootstrap resamples of rliable's interval estimates."""
    seed: int = 0
    """Master seed: the reference plan, the evaluation seeds and the search sampler derive from it."""
    out: str = "results/rl_tuned"
    """Output folder (results.json, summary.md, rl_tuned.png, search.journal, runs.jsonl, references.jsonl)."""
    fresh: bool = False
    """Discard the searches and runs in --out and start over."""
    quick: bool = False
    """Tiny settings (3 balls, 2 trials, 2 seeds, a few thousand steps) for a smoke run."""

    def __post_init__(self):
        from solvers.tuning import SPACES

        bad = [a for a in self.algos if a not in SPACES]
        if bad or not self.algos:
            raise ValueError(f"--algos={','.join(self.algos)} is invalid: choose among {','.join(SPACES)}")
        bad = [e for e in self.envs if e not in (SOLO, TEAM)]
        if bad or not self.envs:
            raise ValueError(f"--envs={','.join(self.envs)} is invalid: choose among {SOLO},{TEAM}")
        if not self.seeds:
            raise ValueError("--seeds is empty: give at least one training seed")
        if min(self.num_envs, self.trials, self.trial_steps, self.trial_points, self.search_episodes, self.budget,
               self.curve_points, self.eval_episodes) < 1:
            raise ValueError("--num-envs, --trials, --trial-steps, --trial-points, --search-episodes, --budget, "
                             "--curve-points and --eval-episodes must be >= 1")
        if self.max_steps < 0:
            raise ValueError(f"--max-steps={self.max_steps} is invalid: expected >= 1, or 0 for the task's default")
        for name in ("budgets", "trial_budgets"):
            overrides(getattr(self, name), name)


def overrides(items: tuple, name: str) -> dict[str, int]:
    """``("DQN=500000", ...)`` as ``{"DQN": 500000}`` (a ValueError naming what is allowed otherwise)."""
    out = {}
    for item in items:
        algo, _, steps = str(item).partition("=")
        if algo not in ALGOS or not steps.isdigit() or int(steps) < 1:
            raise ValueError(f"--{name.replace('_', '-')}={item!r} is invalid: expected ALGO=STEPS with ALGO "
                             f"among {','.join(ALGOS)} and STEPS >= 1")
        out[algo] = int(steps)
    return out


def quick(cfg: Settings) -> Settings:
    return dataclasses.replace(cfg, n_balls=3, max_steps=60, num_envs=16, trials=min(cfg.trials, 2),
                               trial_steps=min(cfg.trial_steps, 2048), trial_budgets=(), trial_points=2,
                               search_episodes=4, startup_trials=1, seeds=cfg.seeds[:2], budget=min(cfg.budget, 4096),
                               budgets=(), curve_points=2, eval_episodes=6, learning_episodes=30, bootstrap_reps=50)


def budget(cfg: Settings, algo: str) -> int:
    return overrides(cfg.budgets, "budgets").get(algo, cfg.budget)


def trial_steps(cfg: Settings, algo: str) -> int:
    return overrides(cfg.trial_budgets, "trial_budgets").get(algo, cfg.trial_steps)


def eval_seeds(cfg: Settings) -> list[int]:
    return [int(s) for s in np.random.SeedSequence([cfg.seed, 16]).generate_state(cfg.eval_episodes)]


def search_seeds(cfg: Settings) -> list[int]:
    return [int(s) for s in np.random.SeedSequence([cfg.seed, 21]).generate_state(cfg.search_episodes)]


# what a search's trials depend on (the algorithm's and env's names go into the study name; not the count of
# trials: a longer search continues a shorter one, whose trials are its first ones)
_SEARCH = ("n_balls", "num_envs", "trial_points", "search_episodes", "startup_trials", "warmup_fraction",
           "miss_seconds", "search_seed", "seed")


def search(cfg: Settings, env_id: str, algo: str, out: Path, task, log=print) -> dict:
    from solvers.tuning import SPACES, tune

    keep = {k: getattr(cfg, k) for k in _SEARCH} | {"trial_steps": trial_steps(cfg, algo), "space": SPACES[algo]} | _steps(cfg)
    key = settings_key(_Frozen(keep))
    log(f"search {env_id} {algo}: {cfg.trials} trials x {trial_steps(cfg, algo):,} steps (study {key})")
    storage = out / "search.journal"
    res = tune(algo, env_id, storage=storage, n_trials=cfg.trials, timesteps=trial_steps(cfg, algo),
               search_seeds=search_seeds(cfg), seed=cfg.seed, train_seed=cfg.search_seed, task=task,
               num_envs=cfg.num_envs, eval_points=cfg.trial_points, miss_seconds=cfg.miss_seconds,
               startup_trials=cfg.startup_trials, warmup_fraction=cfg.warmup_fraction, study_name=f"{env_id}/{algo}/{key}",
               log=log)
    if res["best"] is None:
        raise RuntimeError(f"the search of {algo} on {env_id} finished no trial: every one was pruned; "
                           "raise --startup-trials or --warmup-fraction")
    return res


@dataclasses.dataclass(frozen=True)
class _Frozen:
    """A dict as a dataclass, for :func:`benchmarks._common.settings_key`."""

    d: dict


def seed_runs(cfg: Settings, env_id: str, algo: str, config: dict, out: Path, task, target: dict, done: list,
              log=print) -> list[dict]:
    """The seeds of the best ``config`` (those in ``done`` kept), each a line of ``runs.jsonl``."""
    from solvers.tabular_rl import converged
    from solvers.tuning import train_curve
    from sortenv._io import append_record

    key = run_key(cfg, env_id, algo, config)
    have = {r["seed"]: r for r in done if r["key"] == key and r["env"] == env_id and r["algo"] == algo}
    n = budget(cfg, algo)
    runs = []
    for seed in cfg.seeds:
        if seed in have:
            runs.append(have[seed])
            continue
        t0 = time.perf_counter()

        def show(p, seed=seed, t0=t0):
            log(f"  {env_id} {algo} seed {seed}: {p['steps']:>10,} steps  time {p['time_mean']:7.1f} s  correct "
                f"{p['correct_mean']:5.2f}  finished {p['finished']}/{p['episodes']}  ({time.perf_counter() - t0:.0f} s)")

        res = train_curve(algo, env_id, config=config, timesteps=n, seed=seed, eval_seeds=eval_seeds(cfg),
                          eval_every=max(1, n // cfg.curve_points), task=task, num_envs=cfg.num_envs, on_point=show,
                          stop=lambda c: converged(c, target, patience=cfg.patience, tolerance=cfg.tolerance,
                                                   n_balls=cfg.n_balls))
        rec = {"key": key, "env": env_id, "algo": algo, "seed": seed, "config": config, "budget": n,
               **{k: res[k] for k in ("curve", "steps", "seconds", "steps_per_second")}}
        append_record(out / "runs.jsonl", rec)
        runs.append(rec)
    return runs


def run_key(cfg: Settings, env_id: str, algo: str, config: dict) -> str:
    keep = {k: getattr(cfg, k) for k in ("n_balls", "num_envs", "curve_points", "eval_episodes", "tolerance",
                                         "patience", "seed")}
    return settings_key(_Frozen(keep | {"env": env_id, "algo": algo, "config": config, "budget": budget(cfg, algo)}
                                | _steps(cfg)))


def _steps(cfg: Settings) -> dict:
    """``max_steps`` in the records' keys only when set (the keys made before the setting existed stay valid)."""
    return {"max_steps": cfg.max_steps} if cfg.max_steps else {}


# ----------------------------------------------------------------------------- report
def summarise(cfg: Settings, refs: dict, searches: dict, runs: dict) -> dict:
    from solvers.tabular_rl import iqm_interval, steps_to_reach

    br_steps = refs[TEAM]["env_steps"]
    out = {}
    for (env_id, algo), recs in runs.items():
        target = refs[env_id]
        reach = [steps_to_reach(r["curve"], target, tolerance=cfg.tolerance, n_balls=cfg.n_balls) for r in recs]
        longest = max(recs, key=lambda r: len(r["curve"]))["curve"]
        pad = [r["curve"] + [r["curve"][-1]] * (len(longest) - len(r["curve"])) for r in recs]
        times = np.array([[p["time_mean"] for p in c] for c in pad])
        correct = np.array([[p["correct_mean"] for p in c] for c in pad])
        s = searches[(env_id, algo)]
        row = {"env": env_id, "algo": algo, "target": target["name"], "target_time": target["time_mean"],
               "target_correct": target["correct_mean"], "target_env_steps": target["env_steps"],
               "best_config": s["best"]["config"], "best_trial": s["best"]["number"], "search_value": s["best"]["value"],
               "search_steps": s["search_steps"], "search_seconds": s["search_seconds"], "n_pruned": s["n_pruned"],
               "trials": len(s["trials"]), "budget": budget(cfg, algo), "seeds": [r["seed"] for r in recs],
               "steps_to_target": reach, "reached": sum(x is not None for x in reach),
               "trained_steps": [r["steps"] for r in recs], "curve_steps": [p["steps"] for p in longest],
               "time_curve": iqm_interval(times, reps=cfg.bootstrap_reps, seed=cfg.seed),
               "correct_curve": iqm_interval(correct, reps=cfg.bootstrap_reps, seed=cfg.seed),
               "final_time": [r["curve"][-1]["time_mean"] for r in recs],
               "final_finished": [f"{r['curve'][-1]['finished']}/{r['curve'][-1]['episodes']}" for r in recs],
               "steps_per_second": float(np.mean([r["steps_per_second"] for r in recs]))}
        if row["reached"] == len(recs):
            st = iqm_interval(np.array(reach, dtype=float), reps=cfg.bootstrap_reps, seed=cfg.seed)
            row["steps_to_target_iqm"] = {k: v[0] for k, v in st.items()}
            row["ratio_to_best_response_steps"] = {k: v[0] / br_steps for k, v in st.items()}
        out[f"{env_id}/{algo}"] = row
    return out


def _reach_text(s: dict) -> str:
    per = "; ".join("not reached" if x is None else f"{x:,}" for x in s["steps_to_target"])
    if not s["reached"]:
        return f"not reached within {s['budget']:,} by any of the {len(s['steps_to_target'])}"
    return per if s["reached"] == len(s["steps_to_target"]) else f"{per} (budget {s['budget']:,})"


def markdown(cfg: Settings, refs: dict, summ: dict, wall: float, argv: str) -> str:
    br = refs[TEAM]["env_steps"]
    lines = [f"# Tuned RL baselines on the batched envs: {cfg.n_balls} balls", "",
             f"Command: `{('python -m benchmarks.rl_tuned ' + argv).strip()}`", "",
             f"Search per (algo, env): {cfg.trials} trials or more (the table; TPE seed {cfg.seed}, {cfg.startup_trials} "
             f"random first, median pruning after {cfg.warmup_fraction:g} of a trial), {cfg.trial_points} evaluations of "
             f"{cfg.search_episodes} "
             f"episodes per trial, objective = mean task time + {cfg.miss_seconds:g} s per ball missed; {cfg.num_envs} "
             f"batched sub-envs. Seed runs: {len(cfg.seeds)} seeds of the best configuration, a curve point every "
             f"budget/{cfg.curve_points} steps on the targets' {cfg.eval_episodes} seeds; stopped after {cfg.patience} "
             f"points in a row at the target. Wall time of this invocation {wall / 60:.1f} min.", ""]
    for env_id, r in refs.items():
        lines.append(f"Target on {env_id}: {r['name']}, {r['time_mean']:.1f} s, {r['correct_mean']:.2f} correct, "
                     f"{r['env_steps']:,} env steps.")
    rows = []
    for s in summ.values():
        iqm = s.get("steps_to_target_iqm")
        ratio = s.get("ratio_to_best_response_steps")
        c = s["time_curve"]
        rows.append([s["env"], s["algo"], f"{s['trials']} ({s['n_pruned']} pruned), {s['search_steps']:,} steps, "
                     f"{s['search_seconds'] / 60:.1f} min", _fmt_config(s["best_config"]), _reach_text(s),
                     f"{iqm['iqm']:,.0f} [{iqm['low']:,.0f}, {iqm['high']:,.0f}]" if iqm else "-",
                     f"{ratio['iqm']:,.0f}x" if ratio else "-",
                     f"{c['iqm'][-1]:.1f} [{c['low'][-1]:.1f}, {c['high'][-1]:.1f}]", f"{s['steps_per_second']:,.0f}"])
    lines += ["", table(rows, ["env", "algo", "search: trials, env steps, time", "best configuration",
                               "env steps to the target, per seed", "IQM [95% CI]", f"/ best response's {br:,}",
                               "final time (s), IQM [95% CI]", "env-steps/s (training + curve)"]), "",
              "Plot: `rl_tuned.png`."]
    return "\n".join(lines) + "\n"


def _fmt_config(c: dict) -> str:
    return ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in c.items())


def plot(out: Path, cfg: Settings, refs: dict, summ: dict) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    envs = [e for e in cfg.envs if any(s["env"] == e for s in summ.values())]
    fig, axes = plt.subplots(1, len(envs) + 1, figsize=(6 * (len(envs) + 1), 4.2), squeeze=False)
    br = refs[TEAM]["env_steps"]
    for ax, env_id in zip(axes[0], envs):
        for s in (s for s in summ.values() if s["env"] == env_id):
            c = s["time_curve"]
            line, = ax.plot(s["curve_steps"], c["iqm"], label=f"{s['algo']}, IQM of {len(s['seeds'])} seeds")
            ax.fill_between(s["curve_steps"], c["low"], c["high"], alpha=0.25, color=line.get_color())
        ax.axhline(refs[env_id]["time_mean"], color="k", ls="--", label=f"target: {refs[env_id]['name']}")
        ax.axvline(br, color="k", ls=":", label=f"best response's env steps ({br:,})")
        top = max([2 * refs[env_id]["time_mean"]] + [max(s["time_curve"]["high"]) for s in summ.values() if s["env"] == env_id])
        ax.set_xscale("symlog", linthresh=1_000)
        ax.set(xlim=(0, 1.1 * max(s["curve_steps"][-1] for s in summ.values() if s["env"] == env_id)), ylim=(0, 1.05 * top),
               xlabel="env steps (log above 1,000)", ylabel="task time (s), deterministic policy", title=env_id)
        ax.legend(fontsize=7)
    ax = axes[0][-1]
    labels = list(summ)
    for k, s in enumerate(summ.values()):
        for x in s["steps_to_target"]:
            hit = x is not None
            ax.plot(max(x, 1) if hit else s["budget"], k, "o" if hit else ">", color="C0" if hit else "C3",
                    mfc="C0" if hit else "none")
    ax.axvline(br, color="k", ls=":", label=f"best response: {br:,}")
    ax.set(xscale="log", yticks=range(len(labels)), yticklabels=labels, xlabel="env steps to the target "
           "(open >: not reached within the budget)", title="steps to reach the target, per seed")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return str(save_png_atomic(fig, out / "rl_tuned.png"))


# ----------------------------------------------------------------------------- main
def references(cfg: Settings, task, out: Path, log=print) -> dict:
    from solvers.baselines import reference_targets
    from sortenv._io import append_record, resume_records

    key = settings_key(_Frozen({k: getattr(cfg, k) for k in ("n_balls", "learning_episodes", "eval_episodes", "seed")}
                               | _steps(cfg)))
    saved = resume_records(out / "references.jsonl", key, fresh=cfg.fresh)
    if saved:
        return saved[-1]["references"]
    refs = reference_targets(task, eval_seeds(cfg), (SOLO, TEAM), plan_seed=cfg.seed,
                             learning_episodes=cfg.learning_episodes, log=log)
    append_record(out / "references.jsonl", {"key": key, "references": refs})
    return refs


def main(argv=None, log=print) -> dict:
    import sys

    import torch

    from sortenv.task import TaskConfig

    torch.set_num_threads(1)
    cfg = parse_settings(Settings, argv)
    cfg = quick(cfg) if cfg.quick else cfg
    out, t0 = Path(cfg.out), time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    if cfg.fresh:
        for name in ("search.journal", "runs.jsonl", "references.jsonl"):
            (out / name).unlink(missing_ok=True)
    task = TaskConfig(n_balls=cfg.n_balls, **({"max_steps": cfg.max_steps} if cfg.max_steps else {}))
    refs = references(cfg, task, out, log=log)
    done = _all_records(out / "runs.jsonl")  # each (env, algo) keeps the records of its own key
    searches, runs = {}, {}
    for env_id in cfg.envs:
        for algo in cfg.algos:
            s = searches[(env_id, algo)] = search(cfg, env_id, algo, out, task, log=log)
            log(f"best {env_id} {algo}: trial {s['best']['number']}, objective {s['best']['value']:.1f}, {s['best']['config']}")
            runs[(env_id, algo)] = seed_runs(cfg, env_id, algo, s["best"]["config"], out, task, refs[env_id], done, log=log)
    summ = summarise(cfg, refs, searches, runs)
    wall = time.perf_counter() - t0
    res = {"settings": dataclasses.asdict(cfg), "versions": versions("torch", "stable_baselines3", "sb3_contrib", "optuna",
                                                                     "rliable", "gymnasium"),
           "references": refs, "searches": {f"{e}/{a}": s for (e, a), s in searches.items()}, "summary": summ,
           "runs": {f"{e}/{a}": r for (e, a), r in runs.items()}, "wall_seconds": wall}
    res["plot"] = plot(out, cfg, refs, summ)
    write_json_atomic(out / "results.json", res)
    md = markdown(cfg, refs, summ, wall, " ".join(sys.argv[1:] if argv is None else argv))
    atomic_write(out / "summary.md", lambda fh: fh.write(md))
    log(md)
    log(f"wrote {out / 'results.json'}, {out / 'summary.md'} and {res['plot']}")
    return res


def _all_records(path: Path) -> list[dict]:
    import json

    if not path.exists():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # a torn last line (an interrupted append)
            continue
    return out


if __name__ == "__main__":
    main()
