"""Ad hoc teamwork: the learner watches each teammate of the population once, learns and teams up.

A thin command line over :func:`solvers.ad_hoc.run` (the installed command is ``ballsort ad-hoc``;
the population is :mod:`solvers.teammates`, the runs, the summary and the plot live in
:mod:`solvers.ad_hoc`).  Per teammate: team time against the teammate alone, the oracle for its
task and the best response to its true policy; runs sorted as the teammate wants; collisions; the
naive teammate beside them.

Writes ``results.json``, ``summary.md`` and ``ad_hoc.png`` into ``--out``.  Plans are saved under
``plans/`` and finished runs appended to ``trials.jsonl``, so an interrupted run resumes (same
settings; ``--fresh`` starts over).

    python -m benchmarks.ad_hoc                       # the whole population, 100 runs each
    python -m benchmarks.ad_hoc --quick               # about a minute
    python -m benchmarks.ad_hoc --teammates paper,red_only
    python -m benchmarks.ad_hoc --sim mujoco          # in physics: the teammates physics can express
    python -m benchmarks.ad_hoc --rl MaskablePPO,PPO --rl-budget 200000   # and the RL baselines

With ``--rl`` (off by default: the reference agents' runs are the same either way, and read back when
finished) each named baseline is trained once by reward beside the four training teammates
(:mod:`solvers.ad_hoc_rl`; model and record under ``rl/``, read back when made with the same settings) and
its reloaded model, deterministic, is run with every teammate in the team's place; its rows are a second
table of ``summary.md`` and an ``rl`` entry of ``results.json``.

With ``--sim mujoco`` (:mod:`solvers.ad_hoc_physics`) each teammate's demonstration, the interaction
learning and every run are MuJoCo's, planned over the physics calibration; output in
``results/ad_hoc_mujoco``.  A teammate physics cannot express (a discrete slip) is refused with the
reason (:func:`solvers.teammates.physics_gap`).
"""

from __future__ import annotations

from benchmarks._common import parse_settings
from solvers.ad_hoc import Settings, run

COMMAND = "python -m benchmarks.ad_hoc"


def main(argv=None) -> dict:
    return run(parse_settings(Settings, argv, prog=COMMAND), command=COMMAND)


if __name__ == "__main__":
    main()
