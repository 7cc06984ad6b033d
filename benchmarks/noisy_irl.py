"""IRL from a noisy observer: naive MaxEnt IRL against noise-aware IRL (EM over the true steps).

In each trial (one seed, one noise level) the expert sorts the table once in ``BallSort-v0``
while the learner reads every step through :class:`solvers.demos.DemoNoise` (``p_state =
p_action =`` the level: a misread state field or a misread action); naive IRL takes the
readings as the truth (:func:`solvers.irl.maxent_irl`), noise-aware IRL knows the noise model
and runs Monte Carlo EM over the true steps (:func:`solvers.noisy_irl.noise_aware_irl`).
Reported per level and method: policy divergence (mean, std, worst, trials at 0 %) and the
share of steps the E-step repaired.  Goal (issue 13): divergence <= 2 % at 10 % noise for the
noise-aware learner (naive: about 10 %).

Run: ``python -m benchmarks.noisy_irl`` (``--quick``, ``--help``).  Finished trials are appended
to ``trials.jsonl`` in ``--out`` as they end, so an interrupted run resumes where it stopped
(``--fresh`` starts over); ``results.json``, ``summary.md`` and ``noisy_irl.png`` are written at the end.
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
    """Naive against noise-aware MaxEnt IRL as the observer's noise grows."""

    trials: int = 20
    """Seeds per noise level."""
    n_balls: int = 12
    """Balls on the table."""
    noise_levels: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2, 0.3)
    """Observation noise levels: the probability that a recorded state, and separately an action, is misread."""
    n_samples: int = 16
    """True trajectories sampled per episode at each E-step."""
    em_iterations: int = 8
    """At most this many EM iterations."""
    seed: int = 0
    """Master seed: trial k of every level uses demonstration seed seed + k."""
    workers: int = 0
    """Worker processes (0: os.cpu_count())."""
    out: str = "results/noisy_irl"
    """Output folder."""
    fresh: bool = False
    """Discard finished trials in --out and start over."""
    sim: str = "discrete"
    """World the demonstration is recorded in: 'discrete' (BallSort-v0) or 'mujoco' (physics, with the package's
    calibration; IRL on the calibrated discrete model, as the main job's learner does)."""
    quick: bool = False
    """Tiny settings for a smoke run (4 balls, 2 trials, levels 0 and 0.1)."""

    def __post_init__(self):
        if self.trials < 1 or self.n_balls < 1:
            raise ValueError(f"--trials={self.trials} and --n-balls={self.n_balls} must be at least 1")
        bad = [x for x in self.noise_levels if not 0.0 <= x < 1.0]
        if bad or not self.noise_levels:
            raise ValueError(f"--noise-levels={list(self.noise_levels)} is invalid: probabilities in [0, 1)")
        if self.sim not in ("discrete", "mujoco"):
            raise ValueError(f"--sim={self.sim!r} is invalid: allowed 'discrete' or 'mujoco'")


def _key(cfg: Settings) -> str:
    # the discrete world's records were keyed before --sim existed: leave it out of their key
    sim = ("sim",) if cfg.sim == "discrete" else ()
    return settings_key(cfg, ignore=("trials", "workers", "out", "fresh", "quick", *sim))


def trial(args: tuple[dict, float, int]) -> dict:
    """One demonstration at one noise level, learned both ways."""
    from solvers.agents import ExpertAgent
    from solvers.demos import DemoNoise, record_demonstration
    from solvers.metrics import policy_divergence
    from solvers.noisy_irl import noise_aware_irl
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.tabular import SoloModel
    from sortenv.task import TaskConfig

    cfg_d, level, seed = args
    noise = DemoNoise(p_state=level, p_action=level)
    if cfg_d["sim"] == "mujoco":
        from solvers.worlds import MujocoWorld

        world = MujocoWorld(TaskConfig(n_balls=cfg_d["n_balls"]))
        # the watcher sees one step per skill: a drive is one step, not the calibrated drive_steps en route
        model = SoloModel(world.task_config().replace(drive_steps=1))
        demo = world.demonstration(model, ExpertAgent(model.config), seed=seed, noise=noise,
                                   rng=np.random.default_rng([seed, 5]))
    else:
        model = SoloModel(TaskConfig(n_balls=cfg_d["n_balls"]))
        demo = record_demonstration(BallSortEnv(model.config), ExpertAgent(model.config), seed=seed, noise=noise)
    t0 = time.perf_counter()
    res = noise_aware_irl(model, demo, noise, rng=np.random.default_rng([seed, 7]), n_samples=cfg_d["n_samples"],
                          em_iterations=cfg_d["em_iterations"])
    misread = float(np.mean((demo.states != demo.true_states) | (demo.actions != demo.true_actions)))
    return {"level": level, "seed": seed, "steps": int(demo.states.size), "misread": misread,
            "naive": policy_divergence(model, res.naive.policy), "aware": policy_divergence(model, res.policy),
            "em_iterations": res.iterations, "repaired": res.repaired_steps, "seconds": time.perf_counter() - t0}


def run_trials(cfg: Settings, out: Path, log=print) -> list[dict]:
    key, path = _key(cfg), out / "trials.jsonl"
    done = {(float(r["level"]), int(r["seed"])): r for r in resume_records(path, key, fresh=cfg.fresh)}
    todo = [(lvl, cfg.seed + k) for lvl in cfg.noise_levels for k in range(cfg.trials) if (lvl, cfg.seed + k) not in done]
    if done:
        log(f"resuming: {len(done)} finished trials read back from {path}, {len(todo)} to run")
    args = [(dataclasses.asdict(cfg), lvl, s) for lvl, s in todo]
    workers = cfg.workers or os.cpu_count() or 1
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for n, rec in enumerate(pool.map(trial, args), 1):
            rec["key"] = key
            append_record(path, rec)
            done[(rec["level"], rec["seed"])] = rec
            if n % max(1, len(args) // 10) == 0 or n == len(args):
                log(f"  {n}/{len(args)} trials")
    return [done[(lvl, cfg.seed + k)] for lvl in cfg.noise_levels for k in range(cfg.trials)]


def summarise(cfg: Settings, recs: list[dict]) -> dict:
    rows = {}
    for lvl in cfg.noise_levels:
        r = [x for x in recs if x["level"] == lvl]
        row = {"misread_steps": float(np.mean([x["misread"] for x in r]))}
        for m in ("naive", "aware"):
            d = np.array([x[m] for x in r])
            row[m] = {"mean": float(d.mean()), "std": float(d.std()), "max": float(d.max()), "zero": int((d == 0).sum())}
        row["repaired"] = float(np.mean([x["repaired"] for x in r]))
        row["seconds"] = float(np.mean([x["seconds"] for x in r]))
        rows[str(lvl)] = row
    goals = []
    if 0.1 in cfg.noise_levels:
        goals.append(goal("noise-aware divergence at 10 % observation noise", 100 * rows["0.1"]["aware"]["mean"], 2.0,
                          higher_is_better=False, unit=" %"))
    return {"levels": rows, "goals": goals}


def plot(out: Path, cfg: Settings, summ: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lv = [100 * x for x in cfg.noise_levels]
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for m, label in (("naive", "naive IRL (readings taken as truth)"), ("aware", "noise-aware IRL (EM)")):
        mean = np.array([100 * summ["levels"][str(x)][m]["mean"] for x in cfg.noise_levels])
        std = np.array([100 * summ["levels"][str(x)][m]["std"] for x in cfg.noise_levels])
        ax.errorbar(lv, mean, yerr=std, marker="o", capsize=3, label=label)
    ax.set_xlabel("observation noise (%)")
    ax.set_ylabel("policy divergence (%)")
    ax.set_title(f"IRL from one noisy demonstration ({cfg.n_balls} balls, {cfg.trials} seeds)")
    ax.legend()
    path = save_png_atomic(fig, out / "noisy_irl.png")
    plt.close(fig)
    return path


def markdown(cfg: Settings, summ: dict) -> str:
    def cell(d: dict) -> str:
        return f"{100 * d['mean']:.2f} +- {100 * d['std']:.2f} % (worst {100 * d['max']:.1f} %; {d['zero']}/{cfg.trials} at 0)"

    rows = []
    for lvl in cfg.noise_levels:
        r = summ["levels"][str(lvl)]
        rows.append([f"{100 * lvl:g} %", f"{100 * r['misread_steps']:.1f} %", cell(r["naive"]), cell(r["aware"]),
                     f"{r['seconds']:.1f}"])
    head = ["noise", "steps misread", "naive divergence", "noise-aware divergence", "s per trial"]
    return (f"# IRL from a noisy observer ({cfg.sim} world, {cfg.n_balls} balls, {cfg.trials} seeds per level)\n\n"
            + table(rows, head) + "\n\n" + goal_lines(summ["goals"]) + "\n")


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv, description=__doc__.split("\n\n")[0])
    if cfg.quick:
        cfg = dataclasses.replace(cfg, n_balls=4, trials=2, noise_levels=(0.0, 0.1))
    out = Path(cfg.out)
    t0 = time.perf_counter()
    recs = run_trials(cfg, out)
    summ = summarise(cfg, recs)
    text = markdown(cfg, summ)
    print(text)
    res = {"settings": dataclasses.asdict(cfg), "versions": versions("numpy", "scipy"), "summary": summ,
           "trials": recs, "wall_seconds": time.perf_counter() - t0}
    write_json_atomic(out / "results.json", res)
    atomic_write(out / "summary.md", lambda fh: fh.write(text))
    plot(out, cfg, summ)
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'}, {out / 'noisy_irl.png'}")
    return res


if __name__ == "__main__":
    main()
