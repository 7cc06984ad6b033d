"""Calibrate the discrete abstraction from MuJoCo physics, and report how far the two are apart.

A thin command line over :func:`solvers.physics_jobs.calibrate` (installed: ``ballsort calibrate``).
Writes the calibration to ``<out>/physics_calibration.json`` by default (``--install``: into the
package, ``sortenv/data/physics_calibration.json``, which the MuJoCo main job reads by default) and
a report, ``<out>/report.md``.

    python -m benchmarks.calibrate_physics            # about a minute
    python -m benchmarks.calibrate_physics --quick    # a few seconds
"""

from __future__ import annotations

from benchmarks._common import parse_settings
from solvers.physics_jobs import CalibrateSettings, calibrate

COMMAND = "python -m benchmarks.calibrate_physics"


def main(argv=None) -> dict:
    return calibrate(parse_settings(CalibrateSettings, argv, prog=COMMAND), command=COMMAND)


if __name__ == "__main__":
    main()
