"""Calibrate the discrete abstraction from MuJoCo physics, and report how far the two are apart.

Skills-mode rollouts of the expert (its optimal policy, a share of random legal actions for
coverage) measure each skill's success rate, its failure outcomes and its duration; targeted
trials at the table measure the collision outcome of each interaction context (a reaching
action against a reaching action or an arm held out).  From these:
a :class:`sortenv.task.TaskConfig` (``success_prob`` per action kind, durations, collision
probabilities, major share), saved as versioned JSON (``--path``, default
``sortenv/data/physics_calibration.json``, which ``benchmarks.solo_vs_team --sim mujoco`` reads),
and a report comparing, per skill, success rate and duration in physics and in the discrete env
configured by the calibration, with 95 % intervals.

    python -m benchmarks.calibrate_physics            # about a minute
    python -m benchmarks.calibrate_physics --quick    # a few seconds (does not overwrite the default file)
"""

from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

from benchmarks._common import parse_settings, table, versions, write_json_atomic


@dataclasses.dataclass(frozen=True)
class Settings:
    """Physics calibration of the discrete task configuration."""

    balls: int = 12
    """Balls on the table in the skill rollouts (interaction trials draw 1..balls)."""
    episodes: int = 8
    """Solo physics sorts for the skill statistics."""
    epsilon: float = 0.05
    """Share of random legal actions in those sorts.  Small: the rates describe the expert's own path, which the
    benchmark runs; off-path random actions leave balls where a skill fails over and over (repeated, correlated
    failures of one state that would dominate a pooled rate; 0.25 gives 0.74 against 0.995 here)."""
    trials_per_context: int = 20
    """Targeted two-robot trials per interaction context."""
    discrete_episodes: int = 200
    """Discrete episodes for the comparison."""
    seed: int = 0
    """Master seed."""
    path: str = ""
    """Where to write the calibration (default sortenv/data/physics_calibration.json; --quick: under --out)."""
    out: str = "results/calibrate_physics"
    """Folder of the report (report.md, calibration_report.json)."""
    quick: bool = False
    """Tiny settings (4 balls, 2 episodes, 4 trials per context)."""


def report(rec: dict) -> str:
    cmp = rec["comparison"]
    sk = rec["skills"]["per_skill"]
    cfg = rec["config"]
    rows = []
    for kind, r in cmp["per_skill"].items():
        dd = r["discrete_duration"]
        pd_ = r["physics_duration"]
        rows.append([kind, r["physics_n"], f"{r['physics_rate']:.3f} [{r['physics_ci'][0]:.3f}, {r['physics_ci'][1]:.3f}]",
                     "-" if r["discrete_rate"] is None else
                     f"{r['discrete_rate']:.3f} [{r['discrete_ci'][0]:.3f}, {r['discrete_ci'][1]:.3f}]",
                     "yes" if r["config_in_physics_ci"] else "NO",
                     f"{pd_['mean']:.3f} [{pd_['lo']:.3f}, {pd_['hi']:.3f}]",
                     "-" if dd is None else f"{dd['mean']:.3f}",
                     ", ".join(f"{k}: {v}" for k, v in sk[kind]["failures"].items()) or "-"])
    P = cmp["pooled"]
    inter = rec["interactions"]
    irows = [[c, *[int(x) for x in n], "-" if f[0] != f[0] else f"{1 - f[0]:.3f}"]
             for c, n, f in zip(inter["contexts"], inter["counts"], inter["freq"])]
    lines = [
        "# Physics calibration of the discrete abstraction", "",
        f"Command: `python -m benchmarks.calibrate_physics {' '.join(sys.argv[1:])}`".rstrip(), "",
        "Calibrated `success_prob`, per action kind (its physics success rate, the maximum-likelihood value): "
        + ", ".join(f"{k} **{v:.4f}**" for k, v in cfg["success_prob"].items())
        + f". Pooled over skills: physics {P['physics']['success']}/{P['physics']['n']} "
        f"(95 % CI [{P['physics']['ci'][0]:.4f}, {P['physics']['ci'][1]:.4f}]), the discrete env configured by it "
        f"{P['discrete']['success']}/{P['discrete']['n']} ([{P['discrete']['ci'][0]:.4f}, {P['discrete']['ci'][1]:.4f}]).", "",
        "## Per skill: physics against the calibrated discrete env", "",
        table(rows, ["skill", "n", "physics success [95 % CI]", "discrete success [95 % CI]",
                     "config in physics CI", "physics s [95 % CI]", "discrete s", "physics failures"]), "",
        "Where physics fails a skill, it fails by doing nothing (the column on the right); the discrete model's "
        "failure is the paper's slip (another action, uniformly), so the rates agree, the failure modes do not.", "",
        "## Interaction contexts at the table (physics trials; balls on the table drawn 1..N; "
        "hold: an arm left out while the robot waits)", "",
        table(irows, ["expert/learner", "none", "minor", "major", "P(collision)"]), "",
        f"`collision_prob` from these frequencies; `major_fraction` = {cfg['major_fraction']}; "
        f"{inter['discarded']} trials discarded (their set-up already collided).", "",
        f"Durations (s): {cfg['durations']}.", "",
        f"Wall time {rec['wall_seconds']:.1f} s.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    from sortenv import mujoco_calibration as mc
    from sortenv.task import TaskConfig

    cfg = parse_settings(Settings, argv)
    if cfg.quick:
        cfg = dataclasses.replace(cfg, balls=4, episodes=2, trials_per_context=4, discrete_episodes=50)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    path = Path(cfg.path) if cfg.path else (out / "physics_calibration.json" if cfg.quick else mc.CALIBRATION_PATH)
    rec = mc.calibrate(TaskConfig(n_balls=cfg.balls), episodes=cfg.episodes, epsilon=cfg.epsilon,
                       trials_per_context=cfg.trials_per_context, discrete_episodes=cfg.discrete_episodes, seed=cfg.seed)
    rec["settings"] = dataclasses.asdict(cfg)
    rec["versions"] = versions("mujoco")
    mc.save_calibration(rec, path)
    write_json_atomic(out / "calibration_report.json", rec)
    md = report(rec)
    tmp = out / "report.md.tmp"
    tmp.write_text(md)
    os.replace(tmp, out / "report.md")
    print(md)
    print(f"wrote {path}, {out / 'report.md'}")
    return rec


if __name__ == "__main__":
    main()
