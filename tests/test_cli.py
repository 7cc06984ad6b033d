"""The command line: every benchmark's and every ``ballsort`` subcommand's ``--help`` works (a
``%`` in a field's docstring once crashed argparse), a resumed run says so in its first line,
results are readable by others, and a user's own learner is evaluated beside the reference agents."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from solvers import cli
from solvers.experiments import Settings, run

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = sorted(p.stem for p in (ROOT / "benchmarks").glob("*.py") if not p.stem.startswith("_"))


def test_every_benchmark_explains_its_settings():
    """``python -m benchmarks.X --help`` for every benchmark, in parallel subprocesses."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = {m: subprocess.Popen([sys.executable, "-m", f"benchmarks.{m}", "--help"], cwd=ROOT, env=env,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for m in BENCHMARKS}
    failed = {}
    for m, p in procs.items():
        out, err = p.communicate(timeout=300)
        if p.returncode != 0 or "usage:" not in out or "--" not in out:
            failed[m] = (p.returncode, err[-800:])
    assert not failed, failed
    assert {"solo_vs_team", "calibrate_physics", "render_demo", "rl_baselines", "irl_accuracy"} <= set(BENCHMARKS)


@pytest.mark.parametrize("sub", sorted(cli.SUBCOMMANDS))
def test_every_subcommand_explains_its_settings(sub, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main([sub, "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: ballsort {sub}") and "--out" in out and "--n-balls" in out


def test_the_command_runs_as_a_module_and_names_its_subcommands():
    out = subprocess.run([sys.executable, "-m", "solvers.cli", "--help"], cwd=ROOT, capture_output=True, text=True,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert out.returncode == 0, out.stderr
    for sub in ("solo-vs-team", "calibrate", "demo-video"):
        assert sub in out.stdout


def test_bad_settings_are_usage_errors(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["solo-vs-team", "--exploration", "smart"])
    assert exit_.value.code == 2 and "--exploration='smart' is invalid" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["calibrate", "--install", "--path", "x.json"])
    assert "--install writes the package's calibration" in capsys.readouterr().err


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


LEARNER = '''
"""A learner of the test's own: the expert's policy on its local state, but it waits while the
expert is at the table (so it never collides)."""
from solvers.agents import ExpertAgent

class Polite:
    def __init__(self, team, plan):
        self.expert = ExpertAgent(plan.config, weights=plan.weights)
        self.task = team.task
        self.resets = 0

    def reset(self):
        self.resets += 1

    def act(self, obs):
        if int(obs[3]) == self.task.TABLE:
            return self.task.NOOP
        return self.expert.act(obs)

def make(team, plan):
    return Polite(team, plan)

def broken(team, plan):
    return object()
'''


def test_a_learner_of_ones_own_is_evaluated_beside_the_reference_agents(tmp_path, monkeypatch, capsys):
    """``--learner module:factory`` (a module the test writes into a folder on sys.path): its runs
    sit in the same tables as the reference agents'; a resumed run says so in its first line; results
    are readable by others."""
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "polite_learner.py").write_text(LEARNER)
    monkeypatch.syspath_prepend(str(mods))
    out = tmp_path / "run"
    cfg = Settings(quick=True, trials=3, learner="polite_learner:make", out=str(out), progress=False,
                   max_active_episodes=0, beside="off")  # the paper's preset beside: tests/test_ba_dec_mdp.py
    res = run(cfg)
    A = res["summary"]["agents"]
    assert set(A) == {"solo", "team", "naive", "oracle", "custom"}
    assert A["custom"]["all_sorted_correctly"] == 3 and A["custom"]["major_collisions"] == 0
    assert all(r["learner"] == "polite_learner:make" for r in res["runs"]["custom"])
    md = (out / "summary.md").read_text()
    assert "| custom" in md
    assert md.count("MISSED") == sum(not g["met"] for g in res["summary"]["goals"].values())
    for f in ("results.json", "summary.md", "plan.npz", "balls_sorted.png"):
        assert (out / f).stat().st_mode & 0o777 == 0o666 & ~_umask(), f
    capsys.readouterr()
    again = run(cfg)
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith(f"resuming in {out}") and "read back from plan.npz" in first and "0 to go" in first
    assert again["runs"] == res["runs"]
    with pytest.raises(TypeError, match="has no act"):
        run(Settings(quick=True, trials=1, learner="polite_learner:broken", out=str(tmp_path / "b"), progress=False,
                     max_active_episodes=0))
    with pytest.raises(ValueError, match="cannot import module 'no_such_module'"):
        run(Settings(quick=True, trials=1, learner="no_such_module:make", out=str(tmp_path / "c"), progress=False,
                     max_active_episodes=0))


def test_summary_lists_each_missed_goal_once(tmp_path):
    res = run(Settings(quick=True, trials=2, out=str(tmp_path), progress=False, max_active_episodes=0, beside="off"))
    md = (tmp_path / "summary.md").read_text()
    for goal in res["summary"]["goals"]:
        assert md.count(goal) == 1, goal
    assert json.loads((tmp_path / "results.json").read_text())["settings"]["n_balls"] == 4
