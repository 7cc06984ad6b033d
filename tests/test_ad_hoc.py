"""The ad hoc benchmark's library (solvers.ad_hoc) and its script: runs to the teammate's goal, resume."""

import subprocess
import sys

from solvers.agents import ExpertAgent
from solvers.teammates import goal_states
from sortenv.discrete_team_v0 import parallel_env
from sortenv.task import TaskConfig
from sortenv.team import TeamModel


def test_run_to_goal_is_the_main_jobs_run_for_the_papers_expert():
    from solvers.ad_hoc import run_to_goal
    from solvers.evaluate import run_team

    cfg = TaskConfig(n_balls=4)
    team = TeamModel(cfg)
    env = parallel_env(cfg, model=team)
    e = ExpertAgent(cfg)
    names = team.codec.names
    goal = goal_states(team.task, team.left, team.fields[:, [names.index("held_E"), names.index("held_L")]])
    for seed in range(3):
        a = run_to_goal(env, goal, e, ExpertAgent(cfg), seed=seed)
        b = run_team(env, e, ExpertAgent(cfg), seed=seed)
        assert a["time"] == b["time"] and a["collisions_major"] == b["collisions_major"]
        assert a["ok"] == (b["sorted_correctly"] == 4)


def test_ad_hoc_benchmark_runs_and_resumes(tmp_path):
    args = [sys.executable, "-m", "benchmarks.ad_hoc", "--n-balls", "4", "--teammates", "paper,red_only", "--trials", "2",
            "--learning-episodes", "20", "--out", str(tmp_path)]
    first = subprocess.run(args, capture_output=True, text=True, check=True, timeout=600)
    assert "| red_only" in first.stdout and (tmp_path / "ad_hoc.png").is_file()
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 2 * 2 * 5
    (tmp_path / "trials.jsonl").write_text("\n".join(lines[:7]) + '\n{"torn')
    again = subprocess.run(args, capture_output=True, text=True, check=True, timeout=600)
    assert again.stdout.splitlines()[0].startswith("resuming: 7 finished runs")
    table = [ln for ln in first.stdout.splitlines() if ln.startswith("| ")]
    assert table == [ln for ln in again.stdout.splitlines() if ln.startswith("| ")]  # the same figures
    bad = subprocess.run(args[:3] + ["--teammates", "nobody"], capture_output=True, text=True)
    assert bad.returncode != 0 and "choose among" in bad.stderr
