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

from benchmarks._common import atomic_write, jsonable, parse_settings, table, versions, write_json_atomic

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
    physics_episodes: int = 1000
    """MuJoCo: interaction-learning episodes at the table, the paper's 1,000 (replaces --learning-episodes there)."""
    calibration: str = ""
    """MuJoCo: physics calibration JSON (default: sortenv/data/physics_calibration.json; made if missing)."""
    workers: int = 0
    """MuJoCo: worker processes for the physics runs (0: os.cpu_count())."""
    video: bool = True
    """MuJoCo: render one team run to team_run.gif (or .mp4 with imageio-ffmpeg)."""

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


_PHYSICS_ONLY = ("sim", "sensor_noise", "physics_episodes", "physics_interaction_penalty", "calibration", "workers",
                 "video")


def task_config(cfg: Settings, world=None):
    """The configuration the learner plans with: the world's (MuJoCo: the physics calibration)."""
    from benchmarks._worlds import DiscreteWorld

    return (world or DiscreteWorld(cfg)).task_config()


def settings_key(cfg: Settings) -> str:
    """Hash of everything that changes results (not --out, --fresh, --progress, --trials, --workers, --video);
    a discrete run hashes as before the MuJoCo settings existed."""
    d = dataclasses.asdict(cfg)
    for k in ("out", "fresh", "progress", "trials", "workers", "video"):
        d.pop(k)
    if cfg.sim == "discrete":
        for k in _PHYSICS_ONLY:
            d.pop(k, None)
    else:
        d.pop("learning_episodes")
        d.pop("success_prob")
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=list).encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- planning
def plan(cfg: Settings, log=print, world=None) -> dict:
    """Phases 1-4 in ``world``: demonstration, IRL, interaction learning, best response, oracle."""
    from benchmarks._worlds import DiscreteWorld
    from solvers import ba_dec_mdp as bdm
    from solvers.agents import ExpertAgent
    from solvers.demos import NoiseModel
    from solvers.irl import maxent_irl
    from solvers.metrics import inverse_learning_error, policy_divergence
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel

    world = world or DiscreteWorld(cfg, log)
    tc = task_config(cfg, world)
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
    t0 = time.perf_counter()
    demo = world.demonstration(solo, expert, seed=seeds["demo"], noise=noise, rng=np.random.default_rng(seeds["noise"]))
    timings["demonstration"] = time.perf_counter() - t0
    # 2. MaxEnt IRL
    t0 = time.perf_counter()
    irl = maxent_irl(solo, demo)
    timings["irl"] = time.perf_counter() - t0
    ile = inverse_learning_error(solo, irl.policy)
    div = policy_divergence(solo, irl.policy)
    log(f"IRL: weights {np.round(irl.weights, 3).tolist()} (true {list(tc.weights)}), ILE {ile['ile']:.4g}, "
        f"divergence {100 * div:.2f} %, {timings['irl']:.2f} s")
    # 3. interaction learning (the reference is read only to draw the curves)
    episodes = cfg.physics_episodes if world.name == "mujoco" else cfg.learning_episodes
    ref = world.reference_prob(team)
    curves = {}
    learned = {}
    for strategy, key in (("random", "learn"), ("active", "active")):
        if strategy not in world.strategies:
            continue
        counts = bdm.InteractionCounts.empty(team.n_contexts)
        t0 = time.perf_counter()
        out = world.learn_interactions(team, counts, strategy=strategy, episodes=episodes, seed=seeds[key])
        timings[f"learning_{strategy}"] = time.perf_counter() - t0
        curves[strategy] = out["linf"]
        learned[strategy] = (counts, out)
        log(f"interaction learning ({strategy}): {episodes} episodes, {out['interacting']} interacting "
            f"transitions, L-inf {curves[strategy][-1] if curves[strategy] else float('nan'):.4f}"
            + (f", {out['unmodelled']} collisions outside the modelled contexts" if "unmodelled" in out else ""))
    needed = None
    if "active" in world.strategies:
        from sortenv.discrete_team_v0 import parallel_env

        env = parallel_env(tc, model=team)
        target_counts = bdm.InteractionCounts.empty(team.n_contexts)
        rng_t = np.random.default_rng(seeds["target"])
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
    counts = learned[cfg.exploration if cfg.exploration in learned else "random"][0]
    # 4. best response to the expert's learned policy, the oracle, the naive teammate
    cc = None if cfg.collision_cost < 0 else cfg.collision_cost
    expert_learned = bdm.expert_joint_policy(team, irl.policy)
    jm = bdm.JointModel(team, irl.weights, collision_cost=cc)
    br = bdm.best_response(jm, expert_learned, counts)
    log(f"best response: {br.summary()}")
    orc = bdm.oracle(team, collision_cost=cc)  # MuJoCo: under the calibrated (physics-measured) interaction model
    log(f"oracle: {orc.summary()}")
    p = {
        "weights": irl.weights, "irl_policy": irl.policy, "ile": ile, "divergence": div,
        "irl_history": getattr(irl, "history", None), "demo_steps": int(sum(len(a) for _, a in demo.episodes())),
        "counts": counts.counts, "counts_prior": counts.prior, "curves": curves,
        "learning_steps": {k: v[1]["steps"] for k, v in learned.items()},
        "interacting": {k: v[1]["interacting"] for k, v in learned.items()},
        "active_episodes_to_target": needed,
        "br_policy": br.policy, "br_V": br.V, "br_stats": dataclasses.asdict(br) | {"policy": None, "V": None, "Q": None},
        "oracle_policy": orc.policy, "oracle_stats": dataclasses.asdict(orc) | {"policy": None, "V": None, "Q": None},
        "expert_learned": expert_learned, "timings": timings, "world": world.name, "learning_episodes": episodes,
        "reference_prob": np.asarray(ref).tolist(),
    }
    if world.name == "mujoco":
        p["unmodelled_collisions"] = learned["random"][1]["unmodelled"]
        p["demo_true_states_match"] = float(np.mean(demo.states == demo.true_states))
        t0 = time.perf_counter()
        p["discrete_prediction"] = world.discrete_prediction(solo, team, p, orc.policy)
        timings["discrete_prediction"] = time.perf_counter() - t0
        d = p["discrete_prediction"]
        log(f"discrete prediction (calibrated config): oracle {100 * d['oracle_reduction']:.1f} % and best response "
            f"{100 * d['team_reduction']:.1f} % less time than the expert alone")
    return p


# ----------------------------------------------------------------------------- persistence
_PLAN_ARRAYS = ("weights", "irl_policy", "counts", "br_policy", "br_V", "oracle_policy", "expert_learned")


def save_plan(path: Path, key: str, p: dict) -> None:
    meta = {k: v for k, v in p.items() if k not in _PLAN_ARRAYS}
    atomic_write(path, lambda fh: np.savez(fh, key=np.array(key), format=np.array("ballsort.solo_vs_team.plan/1"),
                                           meta=np.array(json.dumps(meta, default=jsonable)),
                                           **{k: np.asarray(p[k]) for k in _PLAN_ARRAYS}), binary=True, suffix=".npz.tmp")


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


def read_trials(path: Path, key: str, agents=AGENTS) -> dict[tuple[str, int], dict]:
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
            if rec.get("key") != key or rec.get("agent") not in agents or not isinstance(rec.get("trial"), int):
                continue
            done[(rec["agent"], rec["trial"])] = rec
    return done


# ----------------------------------------------------------------------------- evaluation
def evaluate(cfg: Settings, p: dict, out: Path, key: str, log=print, world=None) -> dict[str, list[dict]]:
    """``--trials`` runs of each of the world's agents; finished runs are appended to ``trials.jsonl``."""
    from benchmarks._worlds import DiscreteWorld

    world = world or DiscreteWorld(cfg, log)
    agents = world.agents
    trials_path = out / "trials.jsonl"
    done = read_trials(trials_path, key, agents)
    todo = [(a, i) for i in range(cfg.trials) for a in agents if (a, i) not in done]
    if done:
        log(f"resuming: {len(done)} finished runs kept, {len(todo)} to go")
    bar = _progress(len(todo), cfg.progress)
    trial_seeds = np.random.SeedSequence([cfg.seed, 1]).generate_state(cfg.trials)
    with open(trials_path, "a") as fh:
        def on_done(agent, i, rec):
            rec = rec | {"agent": agent, "trial": i, "key": key}
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
            done[(agent, i)] = rec
            bar.update(1)

        world.run_trials(todo, trial_seeds, p, on_done)
    bar.close()
    return {a: [done[(a, i)] for i in range(cfg.trials)] for a in agents}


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
        if any("collision_contexts" in r for r in rs):  # MuJoCo: what each robot had started when they touched
            from collections import Counter

            per[a]["collision_contexts"] = dict(Counter(x for r in rs for x in r.get("collision_contexts", [])).most_common())
    ts, tt = np.array([r["time"] for r in runs["solo"]]), np.array([r["time"] for r in runs["team"]])
    welch = stats.ttest_ind(ts, tt, equal_var=False) if n > 1 else None
    mw = stats.mannwhitneyu(ts, tt, alternative="greater") if n > 1 else None
    reduction = 1.0 - per["team"]["time_mean"] / per["solo"]["time_mean"]
    ratio_oracle = per["team"]["time_mean"] / per["oracle"]["time_mean"] if "oracle" in per else None
    linf_random = p["curves"]["random"][-1] if p["curves"]["random"] else float("nan")
    per100 = 100.0 / n
    if p.get("world") == "mujoco":
        pred = p["discrete_prediction"]["oracle_reduction"]
        rel = abs(reduction - pred) / abs(pred) if pred else float("inf")
        goals = {
            "team sorts all balls correctly in >= 95 % of runs": (per["team"]["all_sorted_correctly"] >= 0.95 * n,
                                                                  f"{per['team']['all_sorted_correctly']}/{n}"),
            "zero major collisions": (per["team"]["major_collisions"] == 0, f"{per['team']['major_collisions']}"),
            "team time reduction >= 45 %": (reduction >= 0.45, f"{100 * reduction:.1f} %"),
            "time reduction within 10 % of the discrete oracle's prediction": (
                rel <= 0.10, f"{100 * reduction:.1f} % vs {100 * pred:.1f} % predicted, {100 * rel:.1f} % apart"),
        }
    else:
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
                                        "major": per[a]["major_collisions"] * per100} for a in per},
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
    shown = [a for a in ("team", "naive", "oracle", "solo") if a in summ["agents"]]
    width = 0.8 / len(shown)
    for k, a in enumerate(shown):
        h = summ["agents"][a]["histogram"]
        ax.bar(np.arange(N + 1) + (k - (len(shown) - 1) / 2) * width, h, width=width, label=a)
    ax.set_xlabel("balls sorted correctly in a run")
    ax.set_ylabel("runs")
    ax.set_title(f"Balls sorted correctly per run ({cfg.trials} runs; paper Fig. 4: 86 % sort 10-12)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "balls_sorted.png", dpi=110)
    files.append("balls_sorted.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    data = [[r["time"] for r in runs[a]] for a in runs]
    ax.boxplot(data, tick_labels=list(runs))
    ax.set_ylabel("task time (simulated s)" if p.get("world") == "mujoco" else "task time (s)")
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
    ax.set_ylabel("L-inf(learned, physics-measured)" if p.get("world") == "mujoco" else "L-inf(learned, true)")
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
            for a in A]
    world = p.get("world", "discrete")
    unit = "simulated s" if world == "mujoco" else "s"
    title = "in MuJoCo physics" if world == "mujoco" else "discrete"
    lines = [f"# Solo against team ({title}): {cfg.balls} balls, {n} runs each", "",
             f"Command: `python -m benchmarks.solo_vs_team {' '.join(sys.argv[1:])}`".rstrip(), "",
             table(rows, ["agent", f"time ({unit})", f"all {cfg.balls} correct", f"{cfg.balls - 2}-{cfg.balls} correct",
                          "minor coll.", "major coll.", "unfinished"]), ""]
    pv = summ["welch_t"]["p_value"] if summ["welch_t"] else float("nan")
    needed = summ["active_episodes_to_target"] or f"more than {cfg.max_active_episodes}"
    ratio = summ["time_ratio_team_to_oracle"]
    lines += [
        f"- Time: the team takes {100 * summ['time_reduction']:.1f} % less time than the expert alone "
        f"(Welch t-test p = {pv:.3g}; paper: 56.25 % less, p < 0.05)"
        + (f"; team/oracle time ratio {ratio:.3f}." if ratio is not None else "."),
        f"- IRL from one demonstration ({p['demo_steps']} steps): ILE {p['ile']['ile']:.4g} "
        f"(normalised {100 * p['ile']['ile_normalised']:.3f} %), policy divergence {100 * p['divergence']:.2f} % "
        f"(paper: ILE 1.55 +- 1.59, divergence 1.71 % +- 0.99 %).",
        _linf_line(cfg, p, summ, needed),
        f"- Best response: {p['br_stats']['states']:,} joint states, {p['br_stats']['nonzeros']:,} non-zeros, "
        f"built in {p['br_stats']['build_seconds']:.2f} s, solved in {p['br_stats']['solve_seconds']:.2f} s.",
        ]
    if world == "mujoco":
        lines += _physics_lines(cfg, p, summ)
    lines += ["", "## Goals", ""]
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
    plots_ = "`balls_sorted.png`, `task_time.png`, `linf.png`" + (", `team_run.gif`" if world == "mujoco" else "")
    lines += ["", f"Plots: {plots_}."]
    return "\n".join(lines) + "\n"


def _linf_line(cfg: Settings, p: dict, summ: dict, needed) -> str:
    L = summ["linf_after_learning"]
    if p.get("world") == "mujoco":
        return (f"- Interaction model: L-inf {L['random']:.4f} against the physics-measured outcome frequencies after "
                f"{p['learning_episodes']} random physics episodes at the table ({p['interacting']['random']} interacting "
                f"transitions; paper: about 0.02 after 1000 episodes against its truth).")
    return (f"- Interaction model: L-inf {L['random']:.4f} after {cfg.learning_episodes} random "
            f"episodes, {L['active']:.4f} after as many active ones (paper: about 0.02); "
            f"active exploration reaches {cfg.linf_target} after {needed} episodes.")


def _oracle_in_physics(d: dict, summ: dict) -> list[str]:
    o = summ["agents"].get("oracle")
    if o is None:
        return []
    red = 1.0 - o["time_mean"] / summ["agents"]["solo"]["time_mean"]
    return [f"- The oracle's joint policy driving both robots in physics: {o['time_mean']:.1f} s ({100 * red:.1f} % less; "
            f"its discrete prediction {100 * d['oracle_reduction']:.1f} %), {o['all_sorted_correctly']} all correct, "
            f"{o['major_collisions']} major collisions: where physics and the prediction differ it is the abstraction's "
            "timing, not the policy."]


def _success_text(p) -> str:
    if isinstance(p, (int, float)):
        return f"{p:.4f}"
    if isinstance(p, dict):
        return "per action kind " + ", ".join(f"{k} {float(v):.3f}" for k, v in p.items())
    return "?"


def _physics_lines(cfg: Settings, p: dict, summ: dict) -> list[str]:
    d = p["discrete_prediction"]
    cal = p.get("calibration", {})
    out = [
        f"- Discrete prediction for the calibrated config ({cfg.trials} runs each; drives of "
        f"{d.get('drive_steps', 1)} steps, so joint steps time parallel work): solo "
        f"{d['solo']['time_mean']:.1f} s, best response {d['team']['time_mean']:.1f} s "
        f"({100 * d['team_reduction']:.1f} % less), oracle {d['oracle']['time_mean']:.1f} s "
        f"({100 * d['oracle_reduction']:.1f} % less); physics team {100 * summ['time_reduction']:.1f} % less.",
        *_oracle_in_physics(d, summ),
        f"- Calibration: success_prob {_success_text(cal.get('success_prob'))}, "
        f"collision_prob from physics trials at the table; file `{cal.get('path', '?')}`.",
        f"- Collisions in physics interaction learning outside the modelled interaction contexts: "
        f"{p.get('unmodelled_collisions', 0)}.",
    ]
    ctx = summ["agents"]["team"].get("collision_contexts")
    if ctx:
        top = "; ".join(f"{k} ({v})" for k, v in list(ctx.items())[:4])
        out.append(f"- Team collisions by what each robot had started when the arms touched: {top}.")
    if cfg.sensor_noise:
        out.append(f"- Sensor noise {cfg.sensor_noise}: the observer misreads each field of the other robot's state "
                   f"and its action with this probability; re-planning every {cfg.replan_every} interacting "
                   f"transitions ({'on' if cfg.replan_every else 'off'}).")
    return out


def main(argv=None) -> dict:
    from benchmarks._worlds import make_world

    cfg = parse_settings(Settings, argv)
    if cfg.quick:
        cfg = dataclasses.replace(cfg, balls=4, trials=min(cfg.trials, 10), learning_episodes=100,
                                  max_active_episodes=20_000, physics_episodes=min(cfg.physics_episodes, 40))
    if not cfg.out:
        cfg = dataclasses.replace(cfg, out="results/solo_vs_team" + ("_mujoco" if cfg.sim == "mujoco" else ""))
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    world = make_world(cfg, out)
    key = settings_key(cfg)
    if cfg.fresh:
        for f in ("trials.jsonl", "plan.npz"):
            (out / f).unlink(missing_ok=True)
    t_all = time.perf_counter()
    tc = task_config(cfg, world)
    if world.calibration is not None:  # the plan depends on the calibration: it is part of the key
        key = hashlib.sha256((key + json.dumps(tc.to_dict(), sort_keys=True)).encode()).hexdigest()[:16]
    p = load_plan(out / "plan.npz", key)
    if p is None:
        p = plan(cfg, world=world)
        save_plan(out / "plan.npz", key, p)
    else:
        print("resuming: the plan (IRL, counts, best response, oracle) is read back from plan.npz")
        p["_loaded"] = True
    if world.calibration is not None:
        p["calibration"] = {"path": world.calibration["path"], "success_prob": tc.to_dict()["success_prob"],
                            "created": world.calibration.get("created")}
    kept = len(read_trials(out / "trials.jsonl", key, world.agents))
    loaded = p.pop("_loaded", False)
    resumed = kept > 0 or loaded
    t_eval = time.perf_counter()
    runs = evaluate(cfg, p, out, key, world=world)
    eval_seconds = time.perf_counter() - t_eval
    summ = summarise(cfg, p, runs)
    files = plots(out, cfg, p, runs, summ)
    if world.name == "mujoco" and cfg.video:
        v = world.video(p, int(np.random.SeedSequence([cfg.seed, 1]).generate_state(1)[0]), out / "team_run")
        if v:
            files.append(v)
    wall = time.perf_counter() - t_all
    if world.name == "mujoco":
        summ["goals"]["whole run under 15 minutes"] = {
            "met": wall < 900, "value": f"{wall:.0f} s" + (f" in this invocation, which resumed {kept} finished runs"
                                                          if resumed else "")}
    res = {"settings": dataclasses.asdict(cfg), "task_config": tc.to_dict(),
           "versions": versions("matplotlib", "mujoco"), "paper": PAPER,
           "summary": summ, "plan": {k: v for k, v in p.items() if k not in _PLAN_ARRAYS},
           "learned_weights": np.asarray(p["weights"]).tolist(), "runs": runs, "plots": files,
           "evaluation_seconds": eval_seconds, "wall_seconds": wall}
    write_json_atomic(out / "results.json", res)
    md = markdown(cfg, p, summ)
    atomic_write(out / "summary.md", lambda fh: fh.write(md))
    print(md)
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'} and {', '.join(files)} in {res['wall_seconds']:.1f} s")
    return res


if __name__ == "__main__":
    main()
