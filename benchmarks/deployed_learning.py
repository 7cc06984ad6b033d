"""Learning while deployed on the long table: certainty equivalence against exploring planners.

No separate learning phase: the learner watches the expert once (IRL), then is deployed task
after task from a uniform Dirichlet prior (``--priors``: pseudo-counts per outcome), counting the outcome
of every interacting transition it lives through (:class:`solvers.bayes_adaptive.DeployedLearner`).  Before each task it plans
with the posterior mean (``ce``, certainty equivalence), a posterior draw (``psrl``, posterior
sampling) or the posterior mean plus a Bayesian exploration bonus (``beb``).  Reported per planner,
over ``--sequences`` independent sequences of ``--tasks`` tasks: cumulative team time (mean and
its 95 % interval), the time of the last five tasks, collisions, and the counted transitions.
Goal (issue 13): an exploring planner beats certainty equivalence on cumulative team time over
the first 20 deployments.

Run: ``python -m benchmarks.deployed_learning`` (``--quick``, ``--help``).  Finished sequences are
appended to ``sequences.jsonl`` in ``--out`` (an interrupted run resumes; ``--fresh`` starts over).
"""

from __future__ import annotations

import dataclasses
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from benchmarks._common import (
    goal,
    goal_lines,
    parse_settings,
    save_png_atomic,
    settings_key,
    table,
    versions,
    write_json_atomic,
)
from sortenv._io import append_record, atomic_write, resume_records


@dataclasses.dataclass(frozen=True)
class Settings:
    """Certainty equivalence against posterior sampling and BEB, learning while deployed."""

    planners: tuple[str, ...] = ("ce", "psrl", "beb")
    """Planners to compare (ce, psrl, beb)."""
    tasks: int = 20
    """Tasks (team runs) per sequence."""
    sequences: int = 6
    """Independent sequences per planner (seeds seed .. seed + sequences - 1)."""
    bonus: float = 4.0
    """BEB's exploration bonus, in units of one action."""
    priors: tuple[float, ...] = (1.0, 0.1)
    """Dirichlet pseudo-counts of each outcome in every context before any learning, one set of sequences each
    (1: the paper's uniform counts; smaller trusts experience sooner)."""
    n_balls: int = 12
    """Balls on the table."""
    seed: int = 0
    """Master seed."""
    workers: int = 0
    """Worker processes (0: os.cpu_count())."""
    out: str = "results/deployed_learning"
    """Output folder."""
    fresh: bool = False
    """Discard finished sequences in --out and start over."""
    quick: bool = False
    """Tiny settings for a smoke run (4 balls, 3 tasks, 1 sequence)."""

    def __post_init__(self):
        from solvers.bayes_adaptive import PLANNERS

        bad = set(self.planners) - set(PLANNERS)
        if bad or not self.planners:
            raise ValueError(f"--planners={list(self.planners)} is invalid: choose among {list(PLANNERS)}")
        if not self.priors or not all(q > 0 for q in self.priors):
            raise ValueError(f"--priors={list(self.priors)} is invalid: one or more positive pseudo-counts")
        if self.tasks < 1 or self.sequences < 1:
            raise ValueError(f"--tasks={self.tasks} and --sequences={self.sequences} must be at least 1")


def _key(cfg: Settings) -> str:
    return settings_key(cfg, ignore=("planners", "priors", "sequences", "workers", "out", "fresh", "quick"))


def sequence(args: tuple[dict, float, str, int]) -> dict:
    """One sequence of deployments of one planner (the learner watched the expert once first)."""
    from solvers import ba_dec_mdp as bdm
    from solvers.agents import ExpertAgent
    from solvers.bayes_adaptive import DeployedLearner, deploy
    from solvers.method import best_respond, plan
    from solvers.worlds import DiscreteWorld
    from sortenv.discrete_team_v0 import parallel_env
    from sortenv.task import long_table_task
    from sortenv.team import TeamModel

    d, q, planner, seq = args
    tc = long_table_task(n_balls=d["n_balls"])
    p = plan(DiscreteWorld(tc), seed=d["seed"] + seq, episodes=0, log=lambda *a: None)  # watch once: IRL only
    team = TeamModel(tc)
    _, expert_learned = best_respond(team, p.weights, p.irl_policy, bdm.InteractionCounts.empty(team.n_contexts))
    prior = bdm.InteractionCounts.empty(team.n_contexts, q)
    learner = DeployedLearner(bdm.JointModel(team, p.weights), expert_learned, prior,
                              planner=planner, rng=np.random.default_rng([d["seed"], seq, 3]), bonus=d["bonus"])
    t0 = time.perf_counter()
    recs = deploy(parallel_env(tc, model=team), ExpertAgent(tc), learner, tasks=d["tasks"], seed=10_000 * (seq + 1))
    return {"planner": planner, "prior": q, "sequence": seq, "times": [r["time"] for r in recs],
            "major": [r["collisions_major"] for r in recs], "minor": [r["collisions_minor"] for r in recs],
            "correct": [r["sorted_correctly"] for r in recs], "counted": recs[-1]["interacting_counted"],
            "seconds": time.perf_counter() - t0}


def run(cfg: Settings, out: Path, log=print) -> list[dict]:
    key, path = _key(cfg), out / "sequences.jsonl"
    done = {}
    for rec in resume_records(path, key, fresh=cfg.fresh):
        rec.setdefault("prior", 1.0)  # records written before --priors were all of the unit prior
        done[(rec["prior"], rec["planner"], rec["sequence"])] = rec
    want = [(q, pl, s) for q in cfg.priors for pl in cfg.planners for s in range(cfg.sequences)]
    todo = [k for k in want if k not in done]
    if done:
        log(f"resuming: {len(done)} finished sequences read back from {path}, {len(todo)} to run")
    args = [(dataclasses.asdict(cfg), *k) for k in todo]
    with ProcessPoolExecutor(max_workers=cfg.workers or os.cpu_count() or 1) as pool:
        for rec in pool.map(sequence, args):
            rec["key"] = key
            append_record(path, rec)
            done[(rec["prior"], rec["planner"], rec["sequence"])] = rec
            log(f"  {rec['planner']} (prior {rec['prior']:g}) sequence {rec['sequence']}: cumulative {sum(rec['times']):.0f} s, "
                f"{sum(rec['major'])} major ({rec['seconds']:.0f} s)")
    return [done[k] for k in want]


def _label(planner: str, prior: float) -> str:
    return f"{planner}, prior {prior:g}"


def summarise(cfg: Settings, recs: list[dict]) -> dict:
    per = {}
    for q in cfg.priors:
        for pl in cfg.planners:
            r = [x for x in recs if x["planner"] == pl and x["prior"] == q]
            cum = np.array([sum(x["times"]) for x in r])
            half = 1.96 * cum.std(ddof=1) / np.sqrt(len(cum)) if len(cum) > 1 else float("nan")
            per[_label(pl, q)] = {
                "planner": pl, "prior": q, "cumulative_mean": float(cum.mean()), "cumulative_ci95": float(half),
                "last5_mean": float(np.mean([np.mean(x["times"][-5:]) for x in r])),
                "first5_mean": float(np.mean([np.mean(x["times"][:5]) for x in r])),
                "major": int(sum(sum(x["major"]) for x in r)), "minor": int(sum(sum(x["minor"]) for x in r)),
                "counted": float(np.mean([x["counted"] for x in r])),
                "curve": np.mean([np.cumsum(x["times"]) for x in r], axis=0).tolist()}
    goals = []
    for q in cfg.priors if "ce" in cfg.planners else ():
        ce = per[_label("ce", q)]["cumulative_mean"]
        for pl in (p for p in cfg.planners if p != "ce"):
            goals.append(goal(f"prior {q:g}: {pl} cumulative team time / certainty equivalence's, over {cfg.tasks} "
                              "deployments (below 1: it beats certainty equivalence)",
                              per[_label(pl, q)]["cumulative_mean"] / ce, 0.999, higher_is_better=False))
    return {"planners": per, "goals": goals}


def markdown(cfg: Settings, summ: dict) -> str:
    rows = [[pl, f"{v['cumulative_mean']:.0f} +- {v['cumulative_ci95']:.0f}", f"{v['first5_mean']:.1f}",
             f"{v['last5_mean']:.1f}", v["minor"], v["major"], f"{v['counted']:.0f}"] for pl, v in summ["planners"].items()]
    head = ["planner", f"cumulative time over {cfg.tasks} tasks (s, 95 % CI)", "first 5 tasks (s)", "last 5 tasks (s)",
            "minor", "major", "transitions counted"]
    return (f"# Learning while deployed on the long table ({cfg.n_balls} balls, {cfg.sequences} sequences of "
            f"{cfg.tasks} tasks, BEB bonus {cfg.bonus:g})\n\n" + table(rows, head) + "\n\n" + goal_lines(summ["goals"]) + "\n")


def plot(out: Path, cfg: Settings, summ: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.6, 3.6))
    for pl, v in summ["planners"].items():
        ax.plot(np.arange(1, cfg.tasks + 1), v["curve"], marker=".", label=pl)
    ax.set_xlabel("deployment (task)")
    ax.set_ylabel("cumulative team time (s)")
    ax.set_title("Learning while deployed: certainty equivalence vs exploration")
    ax.legend()
    path = save_png_atomic(fig, out / "deployed_learning.png")
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv, description=__doc__.split("\n\n")[0])
    if cfg.quick:
        cfg = dataclasses.replace(cfg, n_balls=4, tasks=3, sequences=1)
    out = Path(cfg.out)
    t0 = time.perf_counter()
    recs = run(cfg, out)
    summ = summarise(cfg, recs)
    text = markdown(cfg, summ)
    print(text)
    write_json_atomic(out / "results.json", {"settings": dataclasses.asdict(cfg), "versions": versions(),
                                             "summary": summ, "sequences": recs, "wall_seconds": time.perf_counter() - t0})
    atomic_write(out / "summary.md", lambda fh: fh.write(text))
    plot(out, cfg, summ)
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'}, {out / 'deployed_learning.png'}")
    return summ


if __name__ == "__main__":
    main()
