"""``ballsort``: the installed command line of the suite.

    ballsort solo-vs-team [--sim mujoco] [--learner module:factory] ...   # the main job
    ballsort calibrate [--install] [--table long] ...                    # calibrate the abstraction from physics
    ballsort demo-video ...                                              # GIFs of the MuJoCo world
    ballsort ad-hoc [--teammates paper,red_only] ...                     # the learner with a population of teammates
    ballsort crowd [--sim mujoco] ...                                    # three robots: joining two experts, or two learners
    ballsort datasets [--out datasets] ...                               # demonstrations and team runs as Minari datasets

Each subcommand's options are the fields of its settings dataclass
(:class:`solvers.experiments.Settings`, :class:`solvers.physics_jobs.CalibrateSettings`,
:class:`solvers.physics_jobs.DemoVideoSettings`, :class:`solvers.ad_hoc.Settings`, :class:`solvers.crowd_runs.Settings`,
:class:`solvers.datasets.Settings`);
``ballsort SUBCOMMAND --help`` explains each.
"""

from __future__ import annotations

import argparse
import sys

from solvers.settings import settings_from, settings_parser

__all__ = ["SUBCOMMANDS", "main"]


def _solo_vs_team(s):
    from solvers.experiments import run

    run(s, command="ballsort solo-vs-team")


def _calibrate(s):
    from solvers.physics_jobs import calibrate

    calibrate(s, command="ballsort calibrate")


def _demo_video(s):
    from solvers.physics_jobs import demo_video

    demo_video(s)


def _ad_hoc(s):
    from solvers.ad_hoc import run

    run(s, command="ballsort ad-hoc")


def _crowd(s):
    from solvers.crowd_runs import run

    run(s, command="ballsort crowd")


def _datasets(s):
    from solvers.datasets import write_all

    write_all(s)


def _settings(name: str):
    if name == "datasets":  # its settings import nothing of Minari: --help works without the extra
        from solvers.datasets import Settings

        return Settings
    if name == "ad-hoc":
        from solvers.ad_hoc import Settings

        return Settings
    if name == "crowd":
        from solvers.crowd_runs import Settings

        return Settings
    if name == "solo-vs-team":
        from solvers.experiments import Settings

        return Settings
    from solvers.physics_jobs import CalibrateSettings, DemoVideoSettings

    return CalibrateSettings if name == "calibrate" else DemoVideoSettings


#: subcommand -> (one-line help, job)
SUBCOMMANDS = {
    "solo-vs-team": ("the main job: watch once, learn the reward and the interactions, team up; solo against team",
                     _solo_vs_team),
    "calibrate": ("calibrate the discrete abstraction from MuJoCo physics (skills, durations, collisions)", _calibrate),
    "demo-video": ("render GIFs of a scripted solo and team sort in the MuJoCo world", _demo_video),
    "ad-hoc": ("ad hoc teamwork: watch each teammate of a population once, team up; against alone and the oracle",
               _ad_hoc),
    "crowd": ("more robots at one table: the learner joins two experts, two learners join one; against the experts alone",
              _crowd),
    "datasets": ("write the expert's demonstration and the team's trajectories as Minari datasets (ballsort[datasets])",
                 _datasets),
}


def _parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    parser = argparse.ArgumentParser(prog="ballsort", description="BallSort: robots that learn to team up by watching.",
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="Run `ballsort SUBCOMMAND --help` for a subcommand's settings.")
    sub = parser.add_subparsers(dest="command", metavar="SUBCOMMAND", required=True)
    subs = {}
    for name, (help_, _) in SUBCOMMANDS.items():
        cls = _settings(name)
        subs[name] = sub.add_parser(name, help=help_, description=(cls.__doc__ or help_).strip(),
                                    formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        settings_parser(cls, subs[name])
    return parser, subs


def main(argv: list[str] | None = None) -> int:
    """Run ``ballsort`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser, subs = _parser()
    ns = parser.parse_args(sys.argv[1:] if argv is None else argv)
    settings = settings_from(_settings(ns.command), ns, subs[ns.command])
    SUBCOMMANDS[ns.command][1](settings)
    return 0


if __name__ == "__main__":
    sys.exit(main())
