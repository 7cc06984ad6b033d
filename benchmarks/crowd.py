"""More robots at one table: the learner joins two experts, two learners join one.

A thin command line over :func:`solvers.crowd_runs.run` (the installed command is ``ballsort crowd``;
the model is :mod:`sortenv.crowd`, the planner :mod:`solvers.crowd`).  The learner watches the expert
once and learns as in the main job, then best-responds in the crowd's model; every team runs in the
discrete env of ``TaskConfig.n_robots`` robots.

Writes ``results.json``, ``summary.md`` and ``crowd.png`` into ``--out``; the plan is saved as
``plan.npz`` and finished runs appended to ``trials.jsonl``, so an interrupted run resumes (same
settings; ``--fresh`` starts over).

    python -m benchmarks.crowd                 # 3 robots, 12 balls, 100 runs per team
    python -m benchmarks.crowd --quick         # a smoke run
    python -m benchmarks.crowd --attribution   # also the learner's plan with the true interactions, the true reward
"""

from __future__ import annotations

from benchmarks._common import parse_settings
from solvers.crowd_runs import Settings, run

COMMAND = "python -m benchmarks.crowd"


def main(argv=None) -> dict:
    return run(parse_settings(Settings, argv, prog=COMMAND), command=COMMAND)


if __name__ == "__main__":
    main()
