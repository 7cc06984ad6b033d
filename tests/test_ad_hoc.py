"""The ad hoc benchmark's library (solvers.ad_hoc) and its script: runs to the teammate's goal, resume."""

import dataclasses
import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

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


def test_habit_reading_is_off_by_default_and_keeps_the_recorded_keys():
    from solvers.ad_hoc import Settings, _key

    cfg = Settings()
    assert not cfg.read_habits and cfg.habit_reading() is None
    before = {k: v for k, v in dataclasses.asdict(cfg).items()
              if k not in ("teammates", "out", "fresh", "quick", "read_habits", "habit_episodes", "habits_deployed",
                           "sim", "physics_episodes", "physics_interaction_penalty", "calibration", "workers",
                           "rl", "rl_budget", "rl_seed")}
    assert _key(cfg) == hashlib.sha256(json.dumps(before, sort_keys=True, default=list).encode()).hexdigest()[:16]
    on = Settings(read_habits=True)
    assert _key(on) != _key(cfg) and _key(on) != _key(dataclasses.replace(on, habit_episodes=10))
    assert _key(dataclasses.replace(cfg, habit_episodes=10)) == _key(cfg)  # off: the episodes do not matter
    assert _key(Settings(habits_deployed=True)) not in (_key(cfg), _key(on))
    assert before == {"trials": 100, "n_balls": 12, "learning_episodes": 1000, "seed": 0}  # the keys of before physics
    assert _key(dataclasses.replace(cfg, workers=2, physics_episodes=5, calibration="x.json")) == _key(cfg)
    with pytest.raises(ValueError, match="--habit-episodes=-1 is invalid"):
        Settings(habit_episodes=-1)


def test_a_teammate_defined_anew_is_planned_and_run_anew():
    """Plans and runs are keyed by the teammate's definition as the world expresses it, not only its name."""
    from solvers.ad_hoc import Settings, _key, teammate_key
    from solvers.teammates import TEAMMATES

    cfg = Settings()
    keys = {n: teammate_key(cfg, m) for n, m in TEAMMATES.items()}
    assert len(set(keys.values())) == len(keys) and all(k.startswith(f"{_key(cfg)}-{n}-") for n, k in keys.items())
    clumsy = TEAMMATES["clumsy"]
    clumsier = dataclasses.replace(clumsy, changes={"success_prob": 0.6})
    assert teammate_key(cfg, clumsier) != keys["clumsy"]
    assert teammate_key(cfg, dataclasses.replace(clumsy, doc="reworded")) == keys["clumsy"]  # the words do not matter
    # in physics the same teammate is another task (its slip acted out on the measured rates): another key
    assert teammate_key(Settings(sim="mujoco"), clumsy).split("-")[-1] != keys["clumsy"].split("-")[-1]


def test_the_teammate_world_shows_the_habit_at_the_table():
    from solvers.ad_hoc import TeammateWorld
    from solvers.ba_dec_mdp import expert_joint_policy
    from solvers.teammates import habit_policy, teammate
    from sortenv.tabular import SoloModel

    world = TeammateWorld(teammate("arm_out"), TaskConfig(n_balls=4))
    assert world.config.hold_interactions and world.name == "discrete"
    team = TeamModel(world.config)
    env, agent = world.teammate_at_table(team)
    plain = expert_joint_policy(team, ExpertAgent(SoloModel(world.config)).policy)
    truth = habit_policy(team, "arm_out", plain)
    waits = np.flatnonzero(truth != plain)
    assert waits.size
    for s in waits[:20]:
        obs, _ = env.reset(options={"state": int(s)})
        assert agent.act(obs["expert"]) == truth[s]
    with pytest.raises(ValueError, match="not this world's"):
        world.teammate_at_table(TeamModel(TaskConfig(n_balls=4)))


def test_ad_hoc_benchmark_reads_habits(tmp_path):
    args = [sys.executable, "-m", "benchmarks.ad_hoc", "--n-balls", "4", "--teammates", "arm_out", "--trials", "3",
            "--learning-episodes", "50", "--read-habits", "--habit-episodes", "150", "--out", str(tmp_path)]
    out = subprocess.run(args, capture_output=True, text=True, check=True, timeout=600).stdout
    assert "habit reading (150 episodes at the table)" in out and "- arm_out:" in out
    h = json.loads((tmp_path / "results.json").read_text())["summary"]["teammates"]["arm_out"]["habits"]
    assert h["observations"] >= 150 and h["states_overridden"] > 0
    assert any(d["irl_action"] != d["predicted"] == "noop" for d in h["departures"])
    bad = subprocess.run(args[:3] + ["--habit-episodes", "-1"], capture_output=True, text=True)
    assert bad.returncode != 0 and "--habit-episodes=-1 is invalid" in bad.stderr
