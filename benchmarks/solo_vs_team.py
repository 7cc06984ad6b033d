"""The main job: watch once, learn the reward, learn the interactions, team up; solo against team.

End to end, in the discrete world:

1. the expert sorts the table once in ``BallSort-v0`` while the learner records it;
2. MaxEnt IRL recovers reward weights and the expert's policy from that one demonstration;
3. the learner learns the interaction model from horizon-3 episodes at the table (Fig. 3),
   by random play (the paper's protocol) and, for comparison, by active exploration;
4. the BA-Dec-MDP best response to the expert's learned policy;
5. ``--trials`` runs each of: the expert alone, the team (true expert + best response), the
   naive teammate (the learner runs the expert's learned solo policy), and the oracle (the
   centrally optimal joint policy under the true model);
6. reports next to the paper's figures: balls sorted correctly per run (Fig. 4), task time
   solo against team with a significance test (Fig. 6), collisions per 100 runs, the
   L-infinity curve, the team's time against the oracle's.

Writes ``results.json``, ``summary.md`` and PNG plots into ``--out``.  Finished trials are
appended to ``trials.jsonl`` as they end and the plan to ``plan.npz``, so an interrupted run
resumes where it stopped (same settings; ``--fresh`` starts over).

    python -m benchmarks.solo_vs_team                 # defaults: 12 balls, 100 trials
    python -m benchmarks.solo_vs_team --quick         # a few seconds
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

from benchmarks._common import jsonable, parse_settings, table, versions, write_json_atomic

PAPER = {
    "ile": "1.55 +- 1.59",
    "policy_divergence": "1.71 % +- 0.99 %",
    "linf_after_1000_episodes": "about 0.02",
    "runs_sorting_10_to_12_of_12": "86 %",
    "major_collisions_per_100_runs": 6,
    "minor_collisions_per_100_runs": 12,
    "time_reduction": "56.25 %",
}
AGENTS = ("solo", "team", "naive", "oracle")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Solo expert against the spontaneous team (IRL + BA-Dec-MDP best response)."""

    trials: int = 100
    """Evaluation runs of each agent (the expert alone, the team, the naive teammate, the oracle)."""
    balls: int = 12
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
    replan_every: int = 0
    """Re-plan the best response every N interacting transitions while deployed (0: never)."""
    out: str = "results/solo_vs_team"
    """Output folder (results.json, summary.md, plots, trials.jsonl, plan.npz)."""
    fresh: bool = False
    """Discard finished trials and the plan in --out and start over."""
    progress: bool = True
    """Show a progress bar."""
    quick: bool = False
    """Tiny settings (4 balls, 10 trials, 100 learning episodes) for a smoke run."""

    def __post_init__(self):
        if self.trials < 1:
            raise ValueError(f"--trials={self.trials} is invalid: expected at least 1")
        if self.exploration not in ("random", "active"):
            raise ValueError(f"--exploration={self.exploration!r} is invalid: allowed 'random' or 'active'")
        if not 0 <= self.demo_noise < 1:
            raise ValueError(f"--demo-noise={self.demo_noise} is invalid: a probability in [0, 1)")
        if self.learning_episodes < 0 or self.replan_every < 0:
            raise ValueError("--learning-episodes and --replan-every must be >= 0")


def task_config(cfg: Settings):
    from sortenv.task import TaskConfig

    return TaskConfig(n_balls=cfg.balls, colors=tuple(cfg.colors), success_prob=cfg.success_prob,
                      interaction_penalty=cfg.interaction_penalty)


def settings_key(cfg: Settings) -> str:
    """Hash of everything that changes results (not --out, --fresh, --progress, --trials)."""
    d = dataclasses.asdict(cfg)
    for k in ("out", "fresh", "progress", "trials"):
        d.pop(k)
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=list).encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- planning
def plan(cfg: Settings, log=print) -> dict:
    """Phases 1-4: demonstration, IRL, interaction learning, best response, oracle."""
    from solvers import ba_dec_mdp as bdm
    from solvers.agents import ExpertAgent
    from solvers.demos import NoiseModel, record_demonstration
    from solvers.irl import maxent_irl
    from solvers.metrics import inverse_learning_error, policy_divergence
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.discrete_team_v0 import parallel_env
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel

    tc = task_config(cfg)
    ss = np.random.SeedSequence(cfg.seed)
    seeds = {k: int(s.generate_state(1)[0]) for k, s in zip(("demo", "noise", "learn", "active", "target"),
                                                            ss.spawn(5))}
    timings = {}
    t0 = time.perf_counter()
    solo = SoloModel(tc)
    team = TeamModel(tc)
    timings["models"] = time.perf_counter() - t0
    expert = ExpertAgent(solo)
    # 1. the expert sorts the table once; the learner watches
    noise = NoiseModel(p_state=cfg.demo_noise, p_action=cfg.demo_noise) if cfg.demo_noise else None
    demo = record_demonstration(BallSortEnv(tc, model=solo), expert, seed=seeds["demo"], n_episodes=1, noise=noise,
                                rng=np.random.default_rng(seeds["noise"]))
    # 2. MaxEnt IRL
    t0 = time.perf_counter()
    irl = maxent_irl(solo, demo)
    timings["irl"] = time.perf_counter() - t0
    ile = inverse_learning_error(solo, irl.policy)
    div = policy_divergence(solo, irl.policy)
    log(f"IRL: weights {np.round(irl.weights, 3).tolist()} (true {list(tc.weights)}), ILE {ile['ile']:.4g}, "
        f"divergence {100 * div:.2f} %, {timings['irl']:.2f} s")
    # 3. interaction learning (the truth is read only to draw the curves)
    env = parallel_env(tc, model=team)
    curves = {}
    learned = {}
    for strategy, key in (("random", "learn"), ("active", "active")):
        counts = bdm.InteractionCounts.empty(team.n_contexts)
        t0 = time.perf_counter()
        out = bdm.learn_interactions(env, counts, episodes=cfg.learning_episodes, strategy=strategy,
                                     rng=np.random.default_rng(seeds[key]), true_prob=team.outcome_prob)
        timings[f"learning_{strategy}"] = time.perf_counter() - t0
        curves[strategy] = out["linf"]
        learned[strategy] = (counts, out)
        log(f"interaction learning ({strategy}): {cfg.learning_episodes} episodes, {out['interacting']} interacting "
            f"transitions, L-inf {curves[strategy][-1] if curves[strategy] else float('nan'):.4f}")
    target_counts = bdm.InteractionCounts.empty(team.n_contexts)
    rng_t = np.random.default_rng(seeds["target"])
    needed = None
    done_eps = 0
    while done_eps < cfg.max_active_episodes:
        batch = min(500, cfg.max_active_episodes - done_eps)
        out = bdm.learn_interactions(env, target_counts, episodes=batch, strategy="active", rng=rng_t,
                                     true_prob=team.outcome_prob)
        hit = np.flatnonzero(np.asarray(out["linf"]) <= cfg.linf_target)
        if hit.size:
            needed = done_eps + int(hit[0]) + 1
            break
        done_eps += batch
    log(f"active exploration reaches L-inf <= {cfg.linf_target} after "
        f"{needed if needed is not None else f'more than {cfg.max_active_episodes}'} episodes")
    counts = learned[cfg.exploration][0]
    # 4. best response to the expert's learned policy, the oracle, the naive teammate
    cc = None if cfg.collision_cost < 0 else cfg.collision_cost
    expert_learned = bdm.expert_joint_policy(team, irl.policy)
    jm = bdm.JointModel(team, irl.weights, collision_cost=cc)
    br = bdm.best_response(jm, expert_learned, counts)
    log(f"best response: {br.summary()}")
    orc = bdm.oracle(team, collision_cost=cc)
    log(f"oracle: {orc.summary()}")
    return {
        "weights": irl.weights, "irl_policy": irl.policy, "ile": ile, "divergence": div,
        "irl_history": getattr(irl, "history", None), "demo_steps": int(sum(len(a) for _, a in demo.episodes())),
        "counts": counts.counts, "counts_prior": counts.prior, "curves": curves,
        "learning_steps": {k: v[1]["steps"] for k, v in learned.items()},
        "interacting": {k: v[1]["interacting"] for k, v in learned.items()},
        "active_episodes_to_target": needed,
        "br_policy": br.policy, "br_V": br.V, "br_stats": dataclasses.asdict(br) | {"policy": None, "V": None, "Q": None},
        "oracle_policy": orc.policy, "oracle_stats": dataclasses.asdict(orc) | {"policy": None, "V": None, "Q": None},
        "expert_learned": expert_learned, "timings": timings,
    }


# ----------------------------------------------------------------------------- persistence
_PLAN_ARRAYS = ("weights", "irl_policy", "counts", "br_policy", "br_V", "oracle_policy", "expert_learned")


def save_plan(path: Path, key: str, p: dict) -> None:
    meta = {k: v for k, v in p.items() if k not in _PLAN_ARRAYS}
    tmp = path.with_suffix(".npz.tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, key=np.array(key), format=np.array("ballsort.solo_vs_team.plan/1"),
                 meta=np.array(json.dumps(meta, default=jsonable)), **{k: np.asarray(p[k]) for k in _PLAN_ARRAYS})
    os.replace(tmp, path)


def load_plan(path: Path, key: str) -> dict | None:
    """The saved plan if it was made with the same settings, else None (validated, no pickle)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"]) != "ballsort.solo_vs_team.plan/1" or str(z["key"]) != key:
                return None
            p = json.loads(str(z["meta"]))
            for k in _PLAN_ARRAYS:
                p[k] = z[k]
    except (OSError, KeyError, ValueError):
        return None
    return p


def read_trials(path: Path, key: str) -> dict[tuple[str, int], dict]:
    """Finished trials in ``trials.jsonl`` made with the same settings (a torn last line is dropped)."""
    done = {}
    if not path.exists():
        return done
    with open(path) as fh:
        for line in fh:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                continue  # an interrupted write
            if rec.get("key") != key or rec.get("agent") not in AGENTS or not isinstance(rec.get("trial"), int):
                continue
            done[(rec["agent"], rec["trial"])] = rec
    return done


# ----------------------------------------------------------------------------- evaluation
def evaluate(cfg: Settings, p: dict, out: Path, key: str, log=print) -> dict[str, list[dict]]:
    from solvers import ba_dec_mdp as bdm
    from solvers.agents import ExpertAgent
    from solvers.evaluate import run_solo, run_team
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.discrete_team_v0 import parallel_env
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel

    tc = task_config(cfg)
    solo = SoloModel(tc)
    team = TeamModel(tc)
    expert = ExpertAgent(solo)  # the true expert, in every run
    naive = ExpertAgent(solo, weights=p["weights"])  # the learner running the learned solo policy
    if cfg.replan_every:
        cc = None if cfg.collision_cost < 0 else cfg.collision_cost
        jm = bdm.JointModel(team, p["weights"], collision_cost=cc)
        counts = bdm.InteractionCounts(np.asarray(p["counts"], float), float(p["counts_prior"]))
        initial = bdm.BestResponse(policy=p["br_policy"], V=p["br_V"], Q=np.empty((0, 0)), states=team.n_states,
                                   nonzeros=0, build_seconds=0.0, solve_seconds=0.0, iterations=0)
        learner = bdm.ReplanningLearner(jm, p["expert_learned"], counts, initial, replan_every=cfg.replan_every)
    else:
        learner = bdm.JointPolicyAgent(team, p["br_policy"], role="learner")
    runners = {
        "solo": lambda s: run_solo(solo_env, expert, seed=s),
        "team": lambda s: run_team(team_env, expert, learner, seed=s),
        "naive": lambda s: run_team(team_env, expert, naive, seed=s),
        "oracle": lambda s: run_team(team_env, bdm.JointPolicyAgent(team, p["oracle_policy"], role="expert",
                                                                    joint_actions=True),
                                     bdm.JointPolicyAgent(team, p["oracle_policy"], role="learner", joint_actions=True),
                                     seed=s),
    }
    solo_env = BallSortEnv(tc, model=solo)
    team_env = parallel_env(tc, model=team)
    trials_path = out / "trials.jsonl"
    done = read_trials(trials_path, key)
    todo = [(a, i) for i in range(cfg.trials) for a in AGENTS if (a, i) not in done]
    if done:
        log(f"resuming: {len(done)} finished runs kept, {len(todo)} to go")
    bar = _progress(len(todo), cfg.progress)
    trial_seeds = np.random.SeedSequence([cfg.seed, 1]).generate_state(cfg.trials)
    with open(trials_path, "a") as fh:
        for agent, i in todo:
            rec = runners[agent](int(trial_seeds[i])) | {"agent": agent, "trial": i, "key": key}
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
            done[(agent, i)] = rec
            bar.update(1)
    bar.close()
    return {a: [done[(a, i)] for i in range(cfg.trials)] for a in AGENTS}


def _progress(total: int, enabled: bool):
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        enabled = False
    if enabled and total:
        return tqdm(total=total, desc="runs", unit="run", file=sys.stderr)

    class _Null:
        def update(self, n):
            pass

        def close(self):
            pass

    return _Null()


# ----------------------------------------------------------------------------- report
def summarise(cfg: Settings, p: dict, runs: dict[str, list[dict]]) -> dict:
    from scipy import stats

    n = cfg.trials
    N = cfg.balls
    per = {}
    for a, rs in runs.items():
        t = np.array([r["time"] for r in rs])
        c = np.array([r["sorted_correctly"] for r in rs])
        per[a] = {
            "time_mean": float(t.mean()), "time_std": float(t.std(ddof=1)) if n > 1 else 0.0,
            "all_sorted_correctly": int((c == N).sum()),
            "runs_sorting_most": int((c >= N - 2).sum()),
            "correct_mean": float(c.mean()), "wrong_total": int(sum(r["sorted_wrongly"] for r in rs)),
            "minor_collisions": int(sum(r["collisions_minor"] for r in rs)),
            "major_collisions": int(sum(r["collisions_major"] for r in rs)),
            "balls_on_floor": int(sum(r["floor"] for r in rs)),
            "unfinished": int(sum(not r["finished"] for r in rs)),
            "histogram": np.bincount(c, minlength=N + 1).tolist(),
        }
    ts, tt = np.array([r["time"] for r in runs["solo"]]), np.array([r["time"] for r in runs["team"]])
    welch = stats.ttest_ind(ts, tt, equal_var=False) if n > 1 else None
    mw = stats.mannwhitneyu(ts, tt, alternative="greater") if n > 1 else None
    reduction = 1.0 - per["team"]["time_mean"] / per["solo"]["time_mean"]
    ratio_oracle = per["team"]["time_mean"] / per["oracle"]["time_mean"]
    linf_random = p["curves"]["random"][-1] if p["curves"]["random"] else float("nan")
    per100 = 100.0 / n
    goals = {
        "team sorts all balls correctly in >= 99 % of runs": (per["team"]["all_sorted_correctly"] >= 0.99 * n,
                                                              f"{per['team']['all_sorted_correctly']}/{n}"),
        "zero major collisions": (per["team"]["major_collisions"] == 0, f"{per['team']['major_collisions']}"),
        "team time within 5 % of the oracle's": (ratio_oracle <= 1.05, f"{ratio_oracle:.3f}x"),
        f"L-inf <= {cfg.linf_target} after {cfg.learning_episodes} random episodes": (
            linf_random <= cfg.linf_target, f"{linf_random:.4f}"),
    }
    return {
        "agents": per,
        "time_reduction": reduction,
        "time_ratio_team_to_oracle": ratio_oracle,
        "welch_t": None if welch is None else {"statistic": float(welch.statistic), "p_value": float(welch.pvalue)},
        "mann_whitney_solo_slower": None if mw is None else {"statistic": float(mw.statistic), "p_value": float(mw.pvalue)},
        "collisions_per_100_runs": {a: {"minor": per[a]["minor_collisions"] * per100,
                                        "major": per[a]["major_collisions"] * per100} for a in AGENTS},
        "linf_after_learning": {k: (v[-1] if v else None) for k, v in p["curves"].items()},
        "active_episodes_to_target": p["active_episodes_to_target"],
        "goals": {k: {"met": bool(v[0]), "value": v[1]} for k, v in goals.items()},
    }


def plots(out: Path, cfg: Settings, p: dict, runs: dict, summ: dict) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    N = cfg.balls
    fig, ax = plt.subplots(figsize=(7, 3.6))
    width = 0.2
    for k, a in enumerate(("team", "naive", "oracle", "solo")):
        h = summ["agents"][a]["histogram"]
        ax.bar(np.arange(N + 1) + (k - 1.5) * width, h, width=width, label=a)
    ax.set_xlabel("balls sorted correctly in a run")
    ax.set_ylabel("runs")
    ax.set_title(f"Balls sorted correctly per run ({cfg.trials} runs; paper Fig. 4: 86 % sort 10-12)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "balls_sorted.png", dpi=110)
    files.append("balls_sorted.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    data = [[r["time"] for r in runs[a]] for a in AGENTS]
    ax.boxplot(data, tick_labels=list(AGENTS))
    ax.set_ylabel("task time (s)")
    pv = summ["welch_t"]["p_value"] if summ["welch_t"] else float("nan")
    ax.set_title(f"Time to sort: team {100 * summ['time_reduction']:.1f} % faster than solo (p = {pv:.2g})")
    fig.tight_layout()
    fig.savefig(out / "task_time.png", dpi=110)
    files.append("task_time.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for k, v in p["curves"].items():
        ax.plot(np.arange(1, len(v) + 1), v, label=f"{k} exploration")
    ax.axhline(cfg.linf_target, color="k", ls=":", lw=1, label=f"{cfg.linf_target}")
    ax.set_xlabel("episodes")
    ax.set_ylabel("L-inf(learned, true)")
    ax.set_yscale("log")
    ax.set_title("Interaction model learned from counts (paper Fig. 3)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "linf.png", dpi=110)
    files.append("linf.png")
    plt.close(fig)
    return files


def markdown(cfg: Settings, p: dict, summ: dict) -> str:
    A = summ["agents"]
    n = cfg.trials
    rows = [[a, f"{A[a]['time_mean']:.1f} +- {A[a]['time_std']:.1f}", f"{A[a]['all_sorted_correctly']}/{n}",
             f"{A[a]['runs_sorting_most']}/{n}", A[a]["minor_collisions"], A[a]["major_collisions"], A[a]["unfinished"]]
            for a in AGENTS]
    lines = [f"# Solo against team: {cfg.balls} balls, {n} runs each", "",
             f"Command: `python -m benchmarks.solo_vs_team {' '.join(sys.argv[1:])}`".rstrip(), "",
             table(rows, ["agent", "time (s)", f"all {cfg.balls} correct", f"{cfg.balls - 2}-{cfg.balls} correct",
                          "minor coll.", "major coll.", "unfinished"]), ""]
    pv = summ["welch_t"]["p_value"] if summ["welch_t"] else float("nan")
    needed = summ["active_episodes_to_target"] or f"more than {cfg.max_active_episodes}"
    lines += [
        f"- Time: the team takes {100 * summ['time_reduction']:.1f} % less time than the expert alone "
        f"(Welch t-test p = {pv:.3g}; paper: 56.25 % less, p < 0.05); team/oracle time ratio "
        f"{summ['time_ratio_team_to_oracle']:.3f}.",
        f"- IRL from one demonstration ({p['demo_steps']} steps): ILE {p['ile']['ile']:.4g} "
        f"(normalised {100 * p['ile']['ile_normalised']:.3f} %), policy divergence {100 * p['divergence']:.2f} % "
        f"(paper: ILE 1.55 +- 1.59, divergence 1.71 % +- 0.99 %).",
        f"- Interaction model: L-inf {summ['linf_after_learning']['random']:.4f} after {cfg.learning_episodes} random "
        f"episodes, {summ['linf_after_learning']['active']:.4f} after as many active ones (paper: about 0.02); "
        f"active exploration reaches {cfg.linf_target} after "
        f"{needed} episodes.",
        f"- Best response: {p['br_stats']['states']:,} joint states, {p['br_stats']['nonzeros']:,} non-zeros, "
        f"built in {p['br_stats']['build_seconds']:.2f} s, solved in {p['br_stats']['solve_seconds']:.2f} s.",
        "", "## Goals", ""]
    for k, v in summ["goals"].items():
        lines.append(f"- {'met' if v['met'] else 'MISSED'}: {k} ({v['value']})")
    missed = [k for k, v in summ["goals"].items() if not v["met"]]
    if any(k.startswith("L-inf") for k in missed):
        ctx = p["interacting"]["random"]
        lines += ["", f"L-inf after random play is limited by statistics: {ctx} interacting transitions over "
                  f"{len(np.asarray(p['counts']))} contexts leave about {ctx / max(len(np.asarray(p['counts'])), 1):.0f} "
                  "samples per context, and a posterior mean over n samples of an outcome with probability q errs by "
                  "about sqrt(q(1-q)/n); random joint actions rarely make both robots reach at once. Active exploration "
                  "makes every step an informative one."]
    for k in missed:
        if not k.startswith("L-inf"):
            lines.append(f"- missed: {k}; see results.json for the per-run records")
    lines += ["", "Plots: `balls_sorted.png`, `task_time.png`, `linf.png`."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv)
    if cfg.quick:
        cfg = dataclasses.replace(cfg, balls=4, trials=min(cfg.trials, 10), learning_episodes=100,
                                  max_active_episodes=20_000)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    key = settings_key(cfg)
    if cfg.fresh:
        for f in ("trials.jsonl", "plan.npz"):
            (out / f).unlink(missing_ok=True)
    t_all = time.perf_counter()
    p = load_plan(out / "plan.npz", key)
    if p is None:
        p = plan(cfg)
        save_plan(out / "plan.npz", key, p)
    else:
        print("resuming: the plan (IRL, counts, best response, oracle) is read back from plan.npz")
    runs = evaluate(cfg, p, out, key)
    summ = summarise(cfg, p, runs)
    files = plots(out, cfg, p, runs, summ)
    res = {"settings": dataclasses.asdict(cfg), "task_config": task_config(cfg).to_dict(),
           "versions": versions("matplotlib"), "paper": PAPER,
           "summary": summ, "plan": {k: v for k, v in p.items() if k not in _PLAN_ARRAYS},
           "learned_weights": np.asarray(p["weights"]).tolist(), "runs": runs, "plots": files,
           "wall_seconds": time.perf_counter() - t_all}
    write_json_atomic(out / "results.json", res)
    md = markdown(cfg, p, summ)
    tmp = out / "summary.md.tmp"
    tmp.write_text(md)
    os.replace(tmp, out / "summary.md")
    print(md)
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'} and {', '.join(files)} in {res['wall_seconds']:.1f} s")
    return res


if __name__ == "__main__":
    main()
