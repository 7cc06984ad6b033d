"""The ad hoc benchmark in physics (``--sim mujoco``, solvers.ad_hoc_physics): what it refuses, the goal
that ends a run short of an empty table, and a tiny run that resumes and agrees with the main job's."""

import json
import subprocess
import sys

import numpy as np
import pytest

from solvers.teammates import TEAMMATES, physics_gap, physics_teammates, puts_balls_back

pytest.importorskip("mujoco")


def test_physics_runs_the_teammates_it_expresses_and_refuses_the_others_by_name():
    from solvers.ad_hoc import Settings

    # one_end: the long table's calibration; red_first and red_only put drawn balls back, and physics takes
    # another; clumsy: its slip acted out on top of physics' own rates (TaskConfig.extra_slip)
    assert physics_teammates() == tuple(TEAMMATES)
    assert Settings(sim="mujoco").resolved().teammates == physics_teammates()
    assert Settings().resolved().teammates == tuple(TEAMMATES)  # the discrete default: the whole population
    from solvers.teammates import Teammate

    locked = Teammate("locked", "held_out", "arms locked longer", changes={"lock_steps": 9})
    assert "changes TaskConfig fields ['lock_steps']" in physics_gap(locked)  # what physics takes from its calibration
    assert puts_balls_back(TEAMMATES["red_only"]) > 0 and puts_balls_back(TEAMMATES["paper"]) == 0
    assert all(physics_gap(TEAMMATES[n]) is None for n in physics_teammates())
    with pytest.raises(ValueError, match="no such protocol"):
        Settings(sim="mujoco", read_habits=True)
    with pytest.raises(ValueError, match="--sim='gazebo' is invalid"):
        Settings(sim="gazebo")


@pytest.mark.parametrize("name", ["red_first", "red_only"])
def test_a_teammate_that_puts_balls_back_sorts_as_it_wants_in_physics(name):
    """A policy that drops a drawn ball back on the table (TaskConfig.put_back="free_slot", which
    solvers.teammates.physics_config gives it): the ball is set down on a free slot and physics' next close
    takes another (the one put back is passed over until the robot drops a ball elsewhere), so the teammate
    alone reaches its goal, every ball it wants sorted in the bin it wants; with the default skills
    ("in_place") it takes the same ball over and over to the step limit."""
    from solvers.agents import ExpertAgent
    from solvers.evaluate import run_physics_solo
    from solvers.teammates import physics_config, wanted_bins
    from solvers.worlds import MujocoWorld
    from sortenv.mujoco_solo import BallSortMujocoEnv
    from sortenv.tabular import SoloModel
    from sortenv.task import TaskConfig

    tc = MujocoWorld(physics_config(TEAMMATES[name], TaskConfig(n_balls=6)), log=lambda *a: None).task_config()
    assert tc.put_back == "free_slot"
    solo = SoloModel(tc)
    env, expert, want = BallSortMujocoEnv(tc), ExpertAgent(solo), wanted_bins(solo.task)
    drop, put_back = solo.task.actions.index("drop"), 0
    act = expert.act

    def counting(obs):
        nonlocal put_back
        a = act(obs)
        put_back += a == drop and obs[0] == solo.task.TABLE and obs[2] != solo.task.NOTHING
        return a

    expert.act = counting
    rec = run_physics_solo(env, expert, seed=0, until=lambda: env.sim.done(np.flatnonzero(want >= 0)))
    assert put_back > 0 and rec["steps"] < 150
    colors, in_bin = env.sim.phys.ball_color, env.sim.events.in_bin
    for c, b in enumerate(want):
        assert (in_bin[colors == c] == b).all() if b >= 0 else (in_bin[colors == c] < 0).all()
    env = BallSortMujocoEnv(tc.replace(put_back="in_place", max_steps=150))
    rec = run_physics_solo(env, ExpertAgent(solo), seed=0, until=lambda: env.sim.done(np.flatnonzero(want >= 0)))
    assert rec["steps"] == 150 and not env.sim.done(np.flatnonzero(want >= 0))


def test_a_physics_run_stops_at_a_goal_of_some_colors():
    """``until`` with ``done(colors)``: the run stops once every red ball rests in a bin, green or not."""
    from solvers.agents import ExpertAgent
    from solvers.evaluate import run_physics_solo
    from sortenv.mujoco import calibration as cal
    from sortenv.mujoco_solo import BallSortMujocoEnv
    from sortenv.tabular import SoloModel

    tc, _ = cal.load_calibration(cal.CALIBRATION_PATH, n_balls=4)
    env, expert = BallSortMujocoEnv(tc), ExpertAgent(SoloModel(tc))
    shorter = 0
    for seed in range(3):
        full = run_physics_solo(env, expert, seed=seed)
        assert full["finished"] and env.sim.done() and env.sim.done([0])
        red = run_physics_solo(env, expert, seed=seed, until=lambda: env.sim.done([0]))
        red_balls = env.sim.phys.ball_color == 0
        assert (env.sim.events.in_bin[red_balls] >= 0).all() and red["steps"] <= full["steps"]
        shorter += red["steps"] < full["steps"]
        if red["steps"] < full["steps"]:
            assert not env.sim.done()  # green left: the whole table is not done
    assert shorter  # in some run the reds were done before the greens


def test_ad_hoc_benchmark_in_physics_runs_resumes_and_is_the_main_jobs_run(tmp_path):
    def args(trials=1):
        return [sys.executable, "-m", "benchmarks.ad_hoc", "--sim", "mujoco", "--n-balls", "3", "--teammates",
                "paper,arm_out", "--trials", str(trials), "--physics-episodes", "4", "--out", str(tmp_path)]

    first = subprocess.run(args(), capture_output=True, text=True, check=True, timeout=600)
    assert "in physics (MuJoCo)" in first.stdout and "| arm_out" in first.stdout
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 2 * 1 * 5
    (tmp_path / "trials.jsonl").write_text("\n".join(lines[:7]) + '\n{"torn')
    again = subprocess.run(args(), capture_output=True, text=True, check=True, timeout=600)
    assert again.stdout.splitlines()[0].startswith("resuming: 7 finished runs")
    table = [ln for ln in first.stdout.splitlines() if ln.startswith("| ")]
    assert table == [ln for ln in again.stdout.splitlines() if ln.startswith("| ")]  # the same figures
    more = subprocess.run(args(2), capture_output=True, text=True, check=True, timeout=600)
    assert more.stdout.splitlines()[0].startswith("resuming: ")  # more runs extend the fewer, not start over
    recs = {}
    for ln in (tmp_path / "trials.jsonl").read_text().splitlines():
        try:
            r = json.loads(ln)
        except json.JSONDecodeError:  # the torn line (its run is run again)
            continue
        recs.setdefault((r["teammate"], r["agent"], r["trial"]), r)
    assert len(recs) == 2 * 2 * 5 and len(lines) == 10

    def same(a, b):  # a run again is the same run (physics is deterministic given the seed), but for its wall time
        return {k: v for k, v in a.items() if k != "wall_seconds"} == {k: v for k, v in b.items() if k != "wall_seconds"}

    assert all(same(recs[(r["teammate"], r["agent"], r["trial"])], r) for r in map(json.loads, lines))
    bad = subprocess.run(args()[:5] + ["--teammates", "nobody"], capture_output=True, text=True)
    assert bad.returncode != 0 and "--teammates=['nobody'] is invalid" in bad.stderr and "red_first" in bad.stderr
    _same_as_the_main_job(tmp_path, recs)


def _same_as_the_main_job(out, recs: dict):
    """For the paper's expert (who wants every ball sorted) a run to its goal is the main job's physics run."""
    from solvers.method import Plan
    from solvers.worlds import MujocoWorld

    plan = Plan.load(out / "plans" / "paper.npz")
    assert plan.world == "mujoco" and plan.config.hold_interactions
    runs = MujocoWorld(plan.config, workers=1).run_trials(plan, 1, agents=("solo", "team", "oracle"))
    mine = {(a, i): r for (m, a, i), r in recs.items() if m == "paper"}
    for ours, theirs in (("alone", "solo"), ("team", "team"), ("oracle", "oracle")):
        a, b = mine[(ours, 0)], runs[theirs][0]
        assert np.isclose(a["time"], b["time"]) and a["collisions_major"] == b["collisions_major"]
        assert a["ok"] == (b["sorted_correctly"] == plan.config.n_balls)
