"""Does what the learner learns change what it does?  Team time against interaction-learning episodes
on the long table, where some interactions are safe and the learner cannot know which in advance.

The world (:func:`sortenv.task.long_table_task`): a processing line with the balls at random places
along a long table, a new layout every task; two arms reaching at once interfere only when their
balls lie close together, which is rare while the table is full and near certain for the last ball
(``TaskConfig.long_table``).  The interaction contexts carry how many balls are left, the learner's
Dirichlet prior is uniform, so before learning every interaction looks as dangerous as any other.
Drives and drops are short next to the arm's work at the table, so working at the table at once
pays where it is safe.

For each Dirichlet prior (``--priors``: the paper's uniform unit counts, and a weaker one that
trusts experience sooner) and number of learning episodes (the paper's Fig. 3 protocol, random
play) the whole method runs (:func:`solvers.method.plan`: watch once, IRL, learn the interactions, best-respond) and the
team (true expert + best response) sorts the table ``--trials`` times.  References on the same
seeds: the expert alone, the best response planned on the true interaction model (what learning can
reach at most), and the oracle (both robots central, true model).  Goals (issue 13): team time
improves by at least 10 % from 0 to 1,000 episodes, is within 3 % of the oracle by 1,000 episodes,
with 0 major collisions in 100 runs.

In physics (``--sim mujoco``) the same on the MuJoCo long table: the demonstration, the learning
episodes at the table and every run in physics, planned over the long table's calibration into its
contexts (``ballsort calibrate --table long``: the collision rate of each context by balls left,
measured on the balls a sort leaves).

Run: ``python -m benchmarks.learning_matters`` (``--quick``, ``--help``).  Each finished point is
appended to ``points.jsonl`` in ``--out`` (an interrupted run resumes; ``--fresh`` starts over);
``results.json``, ``summary.md`` and ``learning_matters.png`` are written at the end.
"""

from __future__ import annotations

import dataclasses
import time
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
    """Team time and collisions against interaction-learning episodes on the long table."""

    episodes: tuple[int, ...] = (0, 30, 100, 300, 1000, 3000)
    """Interaction-learning episodes at each point of the curve."""
    trials: int = 100
    """Team runs per point (and runs of each reference)."""
    n_balls: int = 12
    """Balls on the table."""
    reach_clearance: float = 0.15
    """Share of the table's length within which two reaching arms interfere."""
    spread_levels: int = 6
    """Contexts for 0 .. spread_levels - 2 balls left and one for more."""
    exploration: str = "random"
    """How the counts are gathered: 'random' (the paper's protocol) or 'active'."""
    priors: tuple[float, ...] = (1.0, 0.1)
    """Dirichlet pseudo-counts per outcome before learning, one curve each (1: the paper's uniform counts)."""
    seed: int = 0
    """Master seed (the same demonstration, learning streams and trial seeds at every point)."""
    out: str = ""
    """Output folder (default results/learning_matters, results/learning_matters_mujoco with --sim mujoco)."""
    fresh: bool = False
    """Discard finished points in --out and start over."""
    quick: bool = False
    """Tiny settings for a smoke run (4 balls, 10 trials, 0 and 100 episodes)."""
    sim: str = "discrete"
    """World: 'discrete' (the tabular envs) or 'mujoco' (physics: the long table lengthened in the scene,
    planned over its calibration into the contexts, sortenv/data/physics_calibration_long_table.json, whose
    clearance and levels replace --reach-clearance and --spread-levels; learning and runs in physics)."""
    calibration: str = ""
    """MuJoCo: the long table's physics calibration JSON (default: the package's)."""
    workers: int = 0
    """MuJoCo: worker processes for the learning episodes and the runs (0: os.cpu_count())."""

    def __post_init__(self):
        if self.trials < 1 or any(e < 0 for e in self.episodes) or not self.episodes:
            raise ValueError(f"--trials={self.trials} must be >= 1 and --episodes={list(self.episodes)} non-negative")
        if not self.priors or not all(p > 0 for p in self.priors):
            raise ValueError(f"--priors={list(self.priors)} is invalid: one or more positive pseudo-counts")
        if self.exploration not in ("random", "active"):
            raise ValueError(f"--exploration={self.exploration!r} is invalid: allowed 'random' or 'active'")
        if self.sim not in ("discrete", "mujoco"):
            raise ValueError(f"--sim={self.sim!r} is invalid: allowed 'discrete' or 'mujoco'")
        if self.sim == "mujoco" and self.exploration != "random":
            raise ValueError("--exploration active needs a world that can be put in a chosen state: the MuJoCo "
                             "world learns by random play only (use --exploration random with --sim mujoco)")

    def task_config(self):
        from sortenv.task import long_table_task

        return long_table_task(n_balls=self.n_balls, reach_clearance=self.reach_clearance,
                               spread_levels=self.spread_levels)


def _key(cfg: Settings) -> str:
    # the discrete world's keys are those of before the MuJoCo world existed
    physics = ("sim", "calibration", "workers") if cfg.sim == "discrete" else ("workers",)
    return settings_key(cfg, ignore=("episodes", "priors", "out", "fresh", "quick") + physics)


def make_world(cfg: Settings):
    """The discrete world of the settings' long table, or the MuJoCo one (``--sim mujoco``)."""
    from solvers.worlds import DiscreteWorld, MujocoWorld

    if cfg.sim == "discrete":
        return DiscreteWorld(cfg.task_config())
    return MujocoWorld(cfg.task_config(), calibration=cfg.calibration or None, workers=cfg.workers)


def summarise_runs(runs: list[dict], n_balls: int) -> dict:
    t = np.array([r["time"] for r in runs])
    return {"time_mean": float(t.mean()), "time_std": float(t.std()), "n": len(runs),
            "all_correct": int(sum(r["sorted_correctly"] == n_balls for r in runs)),
            "finished": int(sum(r["finished"] for r in runs)),
            "minor": int(sum(r.get("collisions_minor", 0) for r in runs)),
            "major": int(sum(r.get("collisions_major", 0) for r in runs))}


def point(cfg: Settings, world, episodes: int, prior: float, log=print) -> dict:
    """The whole method with ``episodes`` learning episodes from ``prior``, and the team's runs."""
    from solvers.method import plan

    t0 = time.perf_counter()
    p = plan(world, seed=cfg.seed, episodes=episodes, exploration=cfg.exploration, prior=prior, log=lambda *a: None)
    runs = world.run_trials(p, cfg.trials, seed=cfg.seed, agents=("team",))["team"]
    rec = {"episodes": episodes, "prior": prior, "team": summarise_runs(runs, cfg.n_balls),
           "seconds": time.perf_counter() - t0,
           "interacting": p.info["interacting"].get(cfg.exploration, 0),
           "linf": (p.info["curves"].get(cfg.exploration) or [float("nan")])[-1]}
    log(f"  prior {prior:g}, {episodes:>5} episodes: team {rec['team']['time_mean']:.1f} s, {rec['team']['major']} major, "
        f"{rec['team']['minor']} minor collisions ({rec['seconds']:.1f} s)")
    return rec


def references(cfg: Settings, world, log=print) -> dict:
    """The expert alone, the oracle and the best response to the learned expert under the true model."""
    import dataclasses as dc

    from solvers import ba_dec_mdp as bdm
    from solvers.method import best_respond, plan
    from sortenv.team import TeamModel

    p = plan(world, seed=cfg.seed, episodes=0, log=lambda *a: None)
    runs = world.run_trials(p, cfg.trials, seed=cfg.seed, agents=("solo", "oracle"))
    team = TeamModel(p.config)
    truth = bdm.InteractionCounts(team.outcome_prob * 1e9, 1.0)  # a posterior mean equal to the truth
    br, _ = best_respond(team, p.weights, p.irl_policy, truth)
    p_truth = dc.replace(p, counts=truth.counts, br_policy=br.policy, br_V=br.V)
    runs["team_true_model"] = world.run_trials(p_truth, cfg.trials, seed=cfg.seed, agents=("team",))["team"]
    out = {k: summarise_runs(v, cfg.n_balls) for k, v in runs.items()}
    log("references: " + ", ".join(f"{k} {v['time_mean']:.1f} s ({v['major']} major)" for k, v in out.items()))
    return out


def run(cfg: Settings, out: Path, log=print, world=None) -> dict:
    key, path = _key(cfg), out / "points.jsonl"
    done = {rec["name"]: rec["value"] for rec in resume_records(path, key, fresh=cfg.fresh)}
    if done:
        log(f"resuming: {len(done)} finished parts read back from {path}")
    world = make_world(cfg) if world is None else world

    def keep(name, value):
        append_record(path, {"key": key, "name": name, "value": value})
        done[name] = value

    if "references" not in done:
        keep("references", references(cfg, world, log))
    names = {(q, n): f"prior={q:g},episodes={n}" for q in cfg.priors for n in cfg.episodes}
    for (q, n), name in names.items():
        if name not in done:
            keep(name, point(cfg, world, n, q, log))
    return {"references": done["references"], "points": [done[name] for name in names.values()]}


def summarise(cfg: Settings, res: dict) -> dict:
    orc = res["references"]["oracle"]["time_mean"]
    goals = []
    for q in cfg.priors:
        pts = {p["episodes"]: p["team"] for p in res["points"] if p["prior"] == q}
        if 0 in pts and 1000 in pts:
            gain = 100 * (pts[0]["time_mean"] - pts[1000]["time_mean"]) / pts[0]["time_mean"]
            goals.append(goal(f"prior {q:g}: team time saved by 1,000 learning episodes against none", gain, 10.0,
                              higher_is_better=True, unit=" %"))
        if 1000 in pts:
            goals.append(goal(f"prior {q:g}: team time / oracle time at 1,000 episodes", pts[1000]["time_mean"] / orc,
                              1.03, higher_is_better=False))
            goals.append(goal(f"prior {q:g}: major collisions in the team's runs at 1,000 episodes", pts[1000]["major"],
                              0.0, higher_is_better=False))
    truth = res["references"]["team_true_model"]["time_mean"] / orc
    return {"goals": goals, "true_model_over_oracle": truth}


def markdown(cfg: Settings, res: dict, summ: dict) -> str:
    ref = res["references"]
    rows = [[f"{p['prior']:g}", f"{p['episodes']:,}", f"{p['team']['time_mean']:.1f} +- {p['team']['time_std']:.1f}",
             f"{p['team']['time_mean'] / ref['oracle']['time_mean']:.3f}", f"{p['team']['all_correct']}/{p['team']['n']}",
             p["team"]["minor"], p["team"]["major"], f"{p['linf']:.3f}"] for p in res["points"]]
    names = {"solo": "expert alone", "team_true_model": "best response, true interaction model", "oracle": "oracle"}
    rrows = [[names[k], f"{v['time_mean']:.1f} +- {v['time_std']:.1f}", f"{v['all_correct']}/{v['n']}", v["minor"],
              v["major"]] for k, v in ref.items()]
    where = ("in physics (MuJoCo; the calibration's clearance and levels)" if cfg.sim == "mujoco"
             else f"clearance {cfg.reach_clearance}")
    return (f"# Learning matters: team time against learning episodes on the long table ({cfg.n_balls} balls, "
            f"{where}, {cfg.trials} runs per point, exploration {cfg.exploration})\n\n"
            + table(rows, ["prior", "learning episodes", "team time (s)", "/ oracle", "all sorted", "minor", "major",
                           "L-inf"])
            + "\n\n" + table(rrows, ["reference", "time (s)", "all sorted", "minor", "major"]) + "\n\n"
            + f"The best response planned on the true interaction model is {summ['true_model_over_oracle']:.3f} x the "
              "oracle's time: what learning the interactions can reach at most, against a fixed expert.\n\n"
            + goal_lines(summ["goals"]) + "\n")


def plot(out: Path, cfg: Settings, res: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.8, 3.6))
    for q in cfg.priors:
        pts = [p for p in res["points"] if p["prior"] == q]
        ax.errorbar([max(p["episodes"], 1) for p in pts], [p["team"]["time_mean"] for p in pts],
                    yerr=[p["team"]["time_std"] for p in pts], marker="o", capsize=3,
                    label=f"team, Dirichlet prior {q:g}")
    styles = {"solo": ("expert alone", ":"), "team_true_model": ("best response, true model", "--"),
              "oracle": ("oracle", "-.")}
    for k, (label, ls) in styles.items():
        ax.axhline(res["references"][k]["time_mean"], ls=ls, color="gray", label=label)
    ax.set_xscale("log")
    ax.set_xlabel("interaction-learning episodes (0 drawn at 1)")
    ax.set_ylabel("task time (s)")
    ax.set_title("Long table: what is learned decides what is done")
    ax.legend(fontsize=7)
    path = save_png_atomic(fig, out / "learning_matters.png")
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv, description=__doc__.split("\n\n")[0])
    if cfg.quick:
        cfg = dataclasses.replace(cfg, n_balls=4, trials=10, episodes=(0, 100))
    t0 = time.perf_counter()
    if not cfg.out:
        cfg = dataclasses.replace(cfg, out="results/learning_matters" + ("_mujoco" if cfg.sim == "mujoco" else ""))
    out = Path(cfg.out)
    world = make_world(cfg)
    res = run(cfg, out, world=world)
    summ = summarise(cfg, res)
    text = markdown(cfg, res, summ)
    print(text)
    result = {"settings": dataclasses.asdict(cfg), "versions": versions("mujoco"), "config": world.task_config().to_dict(),
              **res, "summary": summ, "wall_seconds": time.perf_counter() - t0}
    write_json_atomic(out / "results.json", result)
    atomic_write(out / "summary.md", lambda fh: fh.write(text))
    plot(out, cfg, res)
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'}, {out / 'learning_matters.png'}")
    return result


if __name__ == "__main__":
    main()
