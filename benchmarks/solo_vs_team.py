"""The main job: watch once, learn the reward, learn the interactions, team up; solo against team.

A thin command line over :func:`solvers.experiments.run` (the installed command is
``ballsort solo-vs-team``; the settings, the resume logic, the summary and the plots live in the
library: :mod:`solvers.experiments`, :mod:`solvers.report`, :mod:`solvers.method`).

Writes ``results.json``, ``summary.md`` and PNG plots into ``--out``.  Finished trials are
appended to ``trials.jsonl`` as they end and the plan to ``plan.npz``, so an interrupted run
resumes where it stopped (same settings; ``--fresh`` starts over).

    python -m benchmarks.solo_vs_team                 # defaults: 12 balls, 100 trials
    python -m benchmarks.solo_vs_team --quick         # a few seconds
    python -m benchmarks.solo_vs_team --sim mujoco    # the same in physics (about 3 minutes on 2 cores)
"""

from __future__ import annotations

from benchmarks._common import parse_settings
from solvers.experiments import Settings, run

COMMAND = "python -m benchmarks.solo_vs_team"


def main(argv=None) -> dict:
    return run(parse_settings(Settings, argv, prog=COMMAND), command=COMMAND)


if __name__ == "__main__":
    main()
