"""Scale: the whole pipeline (watch, IRL, interaction learning, best response, oracle) at bigger tables.

For each size ``NxC`` (N balls of C colors) a fresh process runs :func:`solvers.method.plan` over a
:class:`~solvers.worlds.DiscreteWorld` (its team env included: interaction learning runs in it),
then a few runs of the expert alone and of the team, and reports the joint states, the non-zeros
the solvers read (the team model's individual step matrices: the oracle and the best response are
solved on factored backups, :mod:`solvers.factored`), the time of each phase and the process's peak
memory (``ru_maxrss``).  Where the joint-action matrix of the oracle is small enough
(``--reference-max-states``) it is built too, as the reference the factored oracle is compared
with in the same process: its non-zeros, its time, and whether the two policies agree.

Goal (issue 15): 18 balls of 3 colors, the whole pipeline including the oracle under 4 GB peak and
2 minutes; 24 balls of 3 colors runs.

Run: ``python -m benchmarks.scale`` (``--quick``, ``--help``).  Each finished size is appended to
``sizes.jsonl`` in ``--out`` (an interrupted run resumes; ``--fresh`` starts over).
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from benchmarks._common import goal, goal_lines, parse_settings, settings_key, table, versions, write_json_atomic
from sortenv._io import append_record, atomic_write, resume_records

COLORS = ("red", "green", "blue", "yellow")


@dataclasses.dataclass(frozen=True)
class Settings:
    """The whole pipeline at bigger tables: joint states, non-zeros, time and peak memory."""

    sizes: tuple[str, ...] = ("12x2", "24x2", "12x3", "18x3", "24x3", "3r12x2")
    """Table sizes, each BALLSxCOLORS, or ROBOTSrBALLSxCOLORS for more robots (3r12x2: three robots, the learner's
    best response to two experts planned in the crowd model after the two-robot pipeline, solvers.crowd)."""
    learning_episodes: int = 1000
    """Interaction-learning episodes (the main job's)."""
    trials: int = 5
    """Runs of the expert alone and of the team after planning (to show the plan runs)."""
    reference_max_states: int = 30_000
    """Build the oracle's joint-action matrix as the reference up to this many joint states."""
    seed: int = 0
    """Master seed."""
    out: str = "results/scale"
    """Output folder."""
    fresh: bool = False
    """Discard finished sizes in --out and start over."""
    quick: bool = False
    """Tiny settings for a smoke run (4x2, 3x3 and 3r3x2, 50 learning episodes, 2 runs)."""

    def __post_init__(self):
        for s in self.sizes:
            robots, _, rest = s.rpartition("r")
            n, _, c = rest.partition("x")
            if not (n.isdigit() and c.isdigit() and 2 <= int(c) <= len(COLORS) and int(n) >= 1
                    and (not robots or robots.isdigit() and 3 <= int(robots) <= 4)):
                raise ValueError(f"--sizes entry {s!r} is invalid: expected BALLSxCOLORS with 2..{len(COLORS)} colors, "
                                 "e.g. 18x3, or ROBOTSrBALLSxCOLORS with 3 or 4 robots, e.g. 3r12x2")


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def measure(args: tuple[str, dict]) -> dict:
    """One size in this (fresh) process: plan, a few runs, the reference oracle where small."""
    size, d = args
    import numpy as np

    from solvers import ba_dec_mdp as bdm
    from solvers import mdp
    from solvers.method import plan
    from solvers.worlds import DiscreteWorld
    from sortenv.task import TaskConfig
    from sortenv.team import TeamModel

    robots, _, rest = size.rpartition("r")
    n, c = (int(x) for x in rest.split("x"))
    cfg = TaskConfig(n_balls=n, colors=COLORS[:c])
    base = _rss_mb()
    t0, c0 = time.perf_counter(), time.process_time()
    world = DiscreteWorld(cfg)
    p = plan(world, seed=d["seed"], episodes=d["learning_episodes"], log=lambda *a: None)
    pipeline, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak_plan = _rss_mb()
    runs = world.run_trials(p, d["trials"], seed=d["seed"], agents=("solo", "team"))
    rec = {"size": size, "n_balls": n, "n_colors": c, "joint_states": p.info["br_stats"]["states"],
           "nonzeros": p.info["oracle_stats"]["nonzeros"], "pipeline_seconds": pipeline, "pipeline_cpu_seconds": cpu,
           "timings": p.info["timings"], "br": p.info["br_stats"], "oracle": p.info["oracle_stats"],
           "peak_mb_plan": peak_plan, "baseline_mb": base,
           "solo_time": float(np.mean([r["time"] for r in runs["solo"]])),
           "team_time": float(np.mean([r["time"] for r in runs["team"]])),
           "team_major": int(sum(r["collisions_major"] for r in runs["team"]))}
    if robots:
        rec |= _crowd(p, int(robots), time.perf_counter() - t0, time.process_time() - c0)
    elif rec["joint_states"] <= d["reference_max_states"]:
        team = TeamModel(cfg)
        jm = bdm.JointModel(team, team.task.weights)
        t1 = time.perf_counter()
        P, R = jm.joint_mdp(team.outcome_prob)
        ref = mdp.value_iteration(P, R, discount=jm.discount, epsilon=1e-4)
        rec["reference"] = {"nonzeros": int(P.nnz), "seconds": time.perf_counter() - t1,
                            "same_policy": bool(np.array_equal(ref.policy, p.oracle_policy))}
    rec["peak_mb"] = _rss_mb()
    return rec


def _crowd(p, robots: int, t_pair: float, cpu_pair: float) -> dict:
    """More robots: the crowd model and the learner's best response to the experts after the two-robot
    pipeline (the whole pipeline's time is both); no oracle (it would plan every robot at once)."""
    from solvers.crowd import respond_in_crowd
    from sortenv.crowd import CrowdModel

    t0, c0 = time.perf_counter(), time.process_time()
    crowd = CrowdModel(p.config.replace(n_robots=robots))
    built = time.perf_counter() - t0
    r = respond_in_crowd(p, robots, model=crowd)
    s = r.solution
    return {"n_robots": robots, "joint_states": crowd.n_states, "nonzeros": None, "crowd_model_seconds": built,
            "br": {"states": crowd.n_states, "nonzeros": s.nonzeros, "build_seconds": s.build_seconds,
                   "solve_seconds": s.solve_seconds, "iterations": s.iterations},
            "step_nonzeros": int(sum(P.nnz for P in crowd.steps)),
            "pipeline_seconds": t_pair + time.perf_counter() - t0, "pipeline_cpu_seconds": cpu_pair + time.process_time() - c0,
            "peak_mb_plan": _rss_mb()}


def run(cfg: Settings, out: Path, log=print) -> list[dict]:
    key, path = settings_key(cfg, ignore=("sizes", "out", "fresh", "quick")), out / "sizes.jsonl"
    done = {r["size"]: r for r in resume_records(path, key, fresh=cfg.fresh)}
    if done:
        log(f"resuming: {len(done)} finished sizes read back from {path}")
    for size in cfg.sizes:
        if size in done:
            continue
        with ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn")) as pool:  # a fresh peak per size
            rec = pool.submit(measure, (size, dataclasses.asdict(cfg))).result()
        rec["key"] = key
        append_record(path, rec)
        done[size] = rec
        log(f"  {size}: {rec['joint_states']:,} joint states, pipeline {rec['pipeline_seconds']:.0f} s, "
            f"peak {rec['peak_mb']:,.0f} MB")
    return [done[s] for s in cfg.sizes]


def summarise(recs: list[dict]) -> dict:
    goals = []
    by = {r["size"]: r for r in recs}
    if "18x3" in by:
        r = by["18x3"]
        goals.append(goal("18x3: peak memory of the whole pipeline (MB)", r["peak_mb_plan"], 4096, higher_is_better=False))
        goals.append(goal("18x3: wall time of the whole pipeline (s)", r["pipeline_seconds"], 120, higher_is_better=False))
        if "pipeline_cpu_seconds" in r:
            goals.append(goal("18x3: CPU time of the whole pipeline (s; the machine is shared)", r["pipeline_cpu_seconds"], 120,
                              higher_is_better=False))
    if "24x3" in by:
        goals.append(goal("24x3 runs: team runs finished with a plan (team time > 0)", float(by["24x3"]["team_time"] > 0), 1,
                          higher_is_better=True))
    same = [r["reference"]["same_policy"] for r in recs if "reference" in r]
    if same:
        goals.append(goal("factored oracle's policy = the joint-action matrix's, where both were built (share)",
                          float(sum(same)) / len(same), 1.0, higher_is_better=True))
    return {"sizes": recs, "goals": goals}


def markdown(cfg: Settings, summ: dict) -> str:
    rows = []
    for r in summ["sizes"]:
        t = r["timings"]
        ref, crowd = r.get("reference"), "n_robots" in r
        rows.append([r["size"], f"{r['joint_states']:,}", "-" if crowd else f"{r['nonzeros']:,}", f"{r['br']['nonzeros']:,}",
                     f"{ref['nonzeros']:,} ({ref['seconds']:.1f} s, same policy: {ref['same_policy']})" if ref else "not built",
                     f"{t['models'] + r.get('crowd_model_seconds', 0.0):.1f}",
                     f"{t['learning_random'] + t.get('learning_active', 0.0):.1f}",
                     f"{r['br']['build_seconds'] + r['br']['solve_seconds']:.1f}",
                     "-" if crowd else f"{r['oracle']['build_seconds'] + r['oracle']['solve_seconds']:.1f}",
                     f"{r['pipeline_seconds']:.0f} ({r['pipeline_cpu_seconds']:.0f} CPU)" if "pipeline_cpu_seconds" in r
                     else f"{r['pipeline_seconds']:.0f}",
                     f"{r['peak_mb_plan']:,.0f}", f"{r['solo_time']:.0f} / {r['team_time']:.0f}"])
    head = ["size", "joint states", "non-zeros read (oracle)", "non-zeros read (best response)",
            "oracle joint-action matrix (reference)", "models (s)", "interaction learning (s)", "best response (s)",
            "oracle (s)", "whole pipeline (wall s)", "peak memory (MB)", f"alone / team time ({cfg.trials} runs, s)"]
    note = ("\n\nROBOTSrBALLSxCOLORS: the two-robot pipeline, then the crowd model and the learner's best response to "
            "the experts (its joint states; models: both models; best response: the crowd's; alone / team: the two-robot "
            "runs; no oracle of the crowd is built)." if any("n_robots" in r for r in summ["sizes"]) else "")
    return (f"# Scale: the whole pipeline ({cfg.learning_episodes} learning episodes, seed {cfg.seed})\n\n"
            + table(rows, head) + note + "\n\n" + goal_lines(summ["goals"]) + "\n")


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv, description=__doc__.split("\n\n")[0])
    if cfg.quick:
        cfg = dataclasses.replace(cfg, sizes=("4x2", "3x3", "3r3x2"), learning_episodes=50, trials=2)
    out = Path(cfg.out)
    t0 = time.perf_counter()
    summ = summarise(run(cfg, out))
    text = markdown(cfg, summ)
    print(text)
    write_json_atomic(out / "results.json", {"settings": dataclasses.asdict(cfg), "versions": versions(),
                                             "summary": summ, "wall_seconds": time.perf_counter() - t0})
    atomic_write(out / "summary.md", lambda fh: fh.write(text))
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'}")
    return summ


if __name__ == "__main__":
    main()
