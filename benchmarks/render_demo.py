"""Short GIFs of the MuJoCo world: the solo expert sorting, and a scripted team sorting.

A thin command line over :func:`solvers.physics_jobs.demo_video` (installed: ``ballsort demo-video``).

    python -m benchmarks.render_demo            # both episodes, 320x240 GIFs, a still
    python -m benchmarks.render_demo --quick    # three balls, a few seconds of wall time

Writes ``<out>/solo.gif``, ``<out>/team.gif``, ``<out>/render_demo.json`` and one still of the team,
``<out>/ballsort_mujoco.png`` (``--update-assets``: also ``assets/ballsort_mujoco.png``, the picture
the README shows).
"""

from __future__ import annotations

import numpy as np

from benchmarks._common import parse_settings
from solvers.physics_jobs import DemoVideoSettings, demo_video

COMMAND = "python -m benchmarks.render_demo"


def main(argv=None) -> dict:
    return demo_video(parse_settings(DemoVideoSettings, argv, prog=COMMAND))


if __name__ == "__main__":
    np.random.seed(0)  # seeding only here (the episodes are seeded by --seed)
    main()
