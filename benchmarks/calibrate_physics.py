"""Calibrate the discrete abstraction from MuJoCo physics, and report how far the two are apart.

A thin command line over :func:`solvers.physics_jobs.calibrate` (installed: ``ballsort calibrate``).
Writes the calibration to ``<out>/physics_calibration.json`` by default (``--install``: into the
package, ``sortenv/data/physics_calibration.json``, which the MuJoCo main job reads by default) and
a report, ``<out>/report.md``.

``--table long`` calibrates the long table (:func:`sortenv.task.long_table_task`) into its own
contexts: the interaction trials by balls left, each on the balls a sort leaves, give
``TaskConfig.level_collision``; ``--install`` writes ``sortenv/data/physics_calibration_long_table.json``,
which the MuJoCo long table plans over by default.

``--overlap`` measures the interaction outcomes of skills overlapping at random phases in the team's
geometry (:func:`sortenv.mujoco.overlap_calibration.measure_overlapping_interactions`), the
asynchronous model's truth in physics; ``--install`` writes ``sortenv/data/physics_overlap_interactions.json``.

``--long-table`` measures the long table's geometry instead (:class:`LongTableSettings`,
:func:`sortenv.mujoco.calibration.measure_long_table` and :func:`~sortenv.mujoco.calibration.long_table_near`):
two robots reaching at once, by how far apart along the table the balls they go for lie, against the
discrete model's assumption (a reaching pair collides with its ``collision_prob`` within the reach
clearance, never beyond it; ``near(n)`` the chance of that with ``n`` balls left).  It writes
``<out>/long_table.json`` and ``<out>/long_table.md`` (default ``results/calibrate_physics_long_table``).

    python -m benchmarks.calibrate_physics                 # about a minute
    python -m benchmarks.calibrate_physics --quick         # a few seconds
    python -m benchmarks.calibrate_physics --table long    # about 5 minutes at load average 5
    python -m benchmarks.calibrate_physics --overlap --trials-per-context 100   # 20 minutes at load average 5-8
    python -m benchmarks.calibrate_physics --long-table    # about a minute (2.5 at load average 7)
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

from benchmarks._common import parse_settings
from solvers.physics_jobs import CalibrateSettings, calibrate
from sortenv.mujoco.calibration import LONG_TABLE_PAIRS, LONG_TABLE_TRIALS

COMMAND = "python -m benchmarks.calibrate_physics"


@dataclasses.dataclass(frozen=True)
class LongTableSettings:
    """Physics trials of two robots reaching at once on the long table (``--long-table``)."""

    long_table: bool = True
    """Measure the long table (this job)."""
    n_balls: int = 12
    """Balls of the full table (sortenv.task.long_table_task's; the near(n) figures run 1..n_balls)."""
    ball_counts: tuple[int, ...] = tuple(LONG_TABLE_TRIALS)
    """Balls on the table in the physics trials (each a fresh layout); one ball: both robots reach for it."""
    trials: tuple[int, ...] = tuple(LONG_TABLE_TRIALS.values())
    """Trials per reaching pair at each of ball_counts (two balls: their distance spans the table's length)."""
    pairs: tuple[str, ...] = tuple("/".join(p) for p in LONG_TABLE_PAIRS)
    """Reaching pairs (expert/learner) tried at once; a close's set-up is also an extend beside a held arm."""
    layouts: int = 2000
    """Layouts per ball count for the geometric near(n) figures."""
    seed: int = 0
    """Master seed."""
    out: str = "results/calibrate_physics_long_table"
    """Folder of long_table.json and long_table.md."""
    quick: bool = False
    """Tiny settings (a few trials, 200 layouts, 4 balls)."""

    def __post_init__(self):
        if len(self.ball_counts) != len(self.trials) or not self.ball_counts:
            raise ValueError(f"--ball-counts {self.ball_counts} and --trials {self.trials}: one number of trials per "
                             "ball count (the same number of entries, at least one)")
        if any(k < 1 or k > self.n_balls for k in self.ball_counts) or any(n < 1 for n in self.trials):
            raise ValueError(f"--ball-counts {self.ball_counts}: each in 1..n_balls={self.n_balls}; "
                             f"--trials {self.trials}: each >= 1")
        if not all(len(p.split("/")) == 2 and set(p.split("/")) <= {"extend", "close"} for p in self.pairs):
            raise ValueError(f"--pairs {self.pairs}: expert/learner pairs of extend and close, e.g. extend/extend")


@dataclasses.dataclass(frozen=True)
class OverlapSettings:
    """Interaction outcomes of skills overlapping at random phases in the team's geometry (``--overlap``)."""

    overlap: bool = True
    """Measure the overlapping skills (this job)."""
    calibration: str = ""
    """The physics calibration measured on (default: the package's, sortenv/data/physics_calibration.json)."""
    trials_per_context: int = 200
    """Kept trials per interaction context (at most three times as many tried)."""
    seed: int = 0
    """Master seed (each context its own stream: the counts do not depend on --workers)."""
    workers: int = 0
    """Worker processes (0: os.cpu_count())."""
    path: str = ""
    """Where to write (default results/overlap_calibration/physics_overlap_interactions.json)."""
    install: bool = False
    """Write into the package instead (sortenv/data/physics_overlap_interactions.json, what the async oracle
    plans with in physics)."""

    def __post_init__(self):
        if self.install and self.path:
            raise ValueError("--install writes the package's overlap calibration: give it or --path, not both")
        if self.trials_per_context < 1 or self.workers < 0:
            raise ValueError(f"--trials-per-context={self.trials_per_context} must be >= 1 and --workers={self.workers} "
                             ">= 0")


def overlap(s: OverlapSettings, *, command: str = COMMAND, log=print) -> dict:
    """Run the overlap measurement with ``s`` and write its record; returns the record."""
    import os

    from solvers.settings import versions
    from sortenv.mujoco import overlap_calibration as oc
    from sortenv.mujoco.calibration import CALIBRATION_PATH, load_calibration

    src = s.calibration or str(CALIBRATION_PATH)
    cfg, _ = load_calibration(src)
    rec = oc.measure_overlapping_interactions(cfg, trials_per_context=s.trials_per_context, seed=s.seed,
                                              workers=s.workers or max(1, os.cpu_count() or 1), log=log)
    rec |= {"command": f"{command} {' '.join(sys.argv[1:])}".rstrip(), "settings_cli": dataclasses.asdict(s),
            "calibration_path": os.path.relpath(src) if s.calibration else "sortenv/data/physics_calibration.json",
            "versions": versions("mujoco")}
    path = oc.OVERLAP_PATH if s.install else Path(s.path or "results/overlap_calibration/physics_overlap_interactions.json")
    oc.save_overlap_interactions(rec, path)
    log(f"wrote {path} ({rec['wall_seconds']:.0f} s)")
    return rec


def long_table(s: LongTableSettings, *, command: str = COMMAND + " --long-table", log=print) -> dict:
    """Run the long-table measurement with ``s``, write its record and report; returns the record."""
    from solvers.settings import versions
    from sortenv._io import atomic_write, write_json_atomic
    from sortenv.mujoco import calibration as cal
    from sortenv.task import long_table_task

    if s.quick:
        s = dataclasses.replace(s, n_balls=4, ball_counts=(1, 2, 4), trials=(2, 6, 2), layouts=200)
    cfg = long_table_task(n_balls=s.n_balls)
    t0 = time.perf_counter()
    near = cal.long_table_near(cfg, layouts=s.layouts, seed=s.seed)
    log(f"near(n) by the layout rule: {s.layouts} layouts per ball count ({time.perf_counter() - t0:.1f} s)")
    trials = cal.measure_long_table(cfg, pairs=tuple(tuple(p.split("/")) for p in s.pairs),
                                    trials=dict(zip(s.ball_counts, s.trials)), seed=s.seed + 1, log=log)
    from sortenv.mujoco.world import make_layout

    lay = make_layout(cfg)
    rec = {"format": "ballsort.long_table_calibration", "version": 1, "config": cfg.to_dict(),
           "table": {"half": list(lay.table_half), "ball_region": list(lay.ball_region), "length": lay.length,
                     "clearance_m": cfg.reach_clearance * lay.length,
                     "parking": {r: list(lay.anchors[r][1]) for r in lay.roles}},
           "near": near, "trials": trials, "settings": dataclasses.asdict(s), "versions": versions("mujoco"),
           "wall_seconds": time.perf_counter() - t0}
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "long_table.json", rec)
    md = long_table_report(rec, command)
    atomic_write(out / "long_table.md", lambda fh: fh.write(md))
    log(md)
    log(f"wrote {out / 'long_table.json'}, {out / 'long_table.md'}")
    return rec


def _pct(r: dict) -> str:
    if not r["n"]:
        return "-"
    return f"{r['collisions']}/{r['n']} = {r['rate']:.2f} [{r['ci'][0]:.2f}, {r['ci'][1]:.2f}]"


def long_table_report(rec: dict, command: str = COMMAND + " --long-table") -> str:
    """The long-table record as Markdown: collisions within and beyond the clearance and by distance, near(n)."""
    from solvers.settings import table

    tab, near, tr = rec["table"], rec["near"], rec["trials"]
    c = near["clearance"]
    rows = []
    for name, s in tr["pairs"].items():
        rows.append([name, _pct(s["within"]), f"{s['model_within']:.2f}", _pct(s["same_ball"]),
                     _pct(s["within_other_balls"]), _pct(s["beyond"]), "0", s["within"]["major"] + s["beyond"]["major"],
                     "-" if s["farthest_collision"] is None else f"{s['farthest_collision']:.3f}"])
    bins = []
    names = list(tr["pairs"])
    edges = [b["shares"] for b in tr["pairs"][names[0]]["bins"]] if names else []
    for k, (lo, hi) in enumerate(edges):
        row = [f"{lo:.2f}-{hi:.2f} ({lo * tab['length']:.3f}-{hi * tab['length']:.3f} m)"]
        for name in names:
            b = tr["pairs"][name]["bins"][k]
            m = "-" if b["model"] is None else f"{b['model']:.2f}"
            row.append(f"{_pct(b)} (model {m})")
        bins.append(row)
    ns = sorted(int(n) for n in near["near_model"])
    nrows = [[n, f"{near['near_model'][n]:.4f}", f"{near['fresh'][n]:.4f}", f"{near['mid_sort'][n]:.4f}"] for n in ns]
    lines = [
        "# The long table in physics: two arms reaching at once", "",
        f"Command: `{command} {' '.join(a for a in sys.argv[1:] if a != '--long-table')}`".rstrip(), "",
        f"Table top {2 * tab['half'][0]:.2f} x {2 * tab['half'][1]:.2f} m; ball centres within "
        f"{2 * tab['ball_region'][0]:.2f} x {tab['length']:.2f} m, the length positions are shares of; reach clearance "
        f"{c} of it = {tab['clearance_m']:.3f} m; robots parked at "
        + ", ".join(f"{r} ({p[0]:.2f}, {p[1]:.2f})" for r, p in tab["parking"].items()) + ".", "",
        "## Collisions of two robots reaching at once, within and beyond the clearance", "",
        "Physics trials: fresh layouts of " + ", ".join(f"{k} ({n} trials)" for k, n in tr["trials"].items())
        + " balls; each robot reaches for the ball nearest its own end; the share is the distance along the "
        "table between the two balls they went for. Trials discarded: "
        + ", ".join(f"{n} ({why})" for why, n in tr["discarded"].items())
        + " (the drive or the first set-up extend already collided, or a precondition did not hold). The discrete "
        "model: a pair collides with its `collision_prob` within the clearance and never beyond.", "",
        f"One robot reaching alone while the other stands at the table with its arm retracted (the close pairs' "
        f"first set-up extend; no interaction in the discrete model): {_pct(tr['alone'])} collided.", "",
        table(rows, ["expert/learner", "within: collisions [95 % CI]", "model", "of which the same ball",
                     "two balls within", "beyond", "model", "major", "farthest collision (share)"]), "",
        "## By distance along the table", "",
        table(bins, ["share of the length"] + names), "",
        "## The chance that the two balls lie within the clearance, with n balls left", "",
        f"By the physics layout rule ({near['layouts']} layouts per count, no physics): *fresh*, a new layout of "
        "n balls (what the discrete model's `near(n)` assumes); *mid-sort*, the n balls left of a full table after "
        "the others were taken one by one from either end (the robots take the balls nearest their ends).", "",
        table(nrows, ["balls left", "near(n), discrete model", "fresh layout", "mid-sort"]), "",
        f"Wall time {rec['wall_seconds']:.1f} s (trials {tr['wall_seconds']:.1f} s); load average "
        f"{rec['versions'].get('load_average_1min', '?')}.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    args = sys.argv[1:] if argv is None else list(argv)
    if "--overlap" in args:
        return overlap(parse_settings(OverlapSettings, args, prog=COMMAND + " --overlap"))
    if "--long-table" in args:
        return long_table(parse_settings(LongTableSettings, args, prog=COMMAND + " --long-table"))
    return calibrate(parse_settings(CalibrateSettings, argv, prog=COMMAND), command=COMMAND)


if __name__ == "__main__":
    main()
