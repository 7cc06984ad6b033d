"""The long table (``TaskConfig.long_table``) in the MuJoCo world (issue 13): the table lengthened in
the spec from the config, balls at random places along it drawn per episode from the env's seed,
each robot reaching for the ball nearest its own end, the scripted sorters on it, ball conservation,
and the compact default untouched."""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np
import pytest

from sortenv import mujoco_team_v0
from sortenv.mujoco.scripted import sort_policy, team_sort_policy
from sortenv.mujoco.skills import PRE_GRASP, SHOULDER, arm_fk, arm_ik, to_base
from sortenv.mujoco.world import (
    LONG_PARK_OFFSET,
    LONG_TABLE_HALF,
    LONG_TABLE_MAX_BALLS,
    MIN_BALL_GAP,
    PARK_GAP,
    TABLE_MARGIN,
    asset_dir,
    base_radius,
    build_model,
    build_spec,
)
from sortenv.mujoco_solo import BallSortMujocoEnv
from sortenv.task import Task, TaskConfig, long_table_task


def _scene_table():
    g = mujoco.MjSpec.from_file(str(asset_dir() / "scene.xml")).geom("table_top")
    return np.array(g.size), np.array(g.pos)


# ---------------------------------------------------------------------- the world
def test_the_compact_default_is_the_scene_as_written():
    size, pos = _scene_table()
    model, layout = build_model(TaskConfig())
    g = model.geom("table_top")
    assert np.array_equal(model.geom_size[g.id], size) and np.array_equal(model.geom_pos[g.id], pos)
    assert not layout.long_table and layout.ends == () and layout.anchors["expert"][1] == (-0.36, 0.0, 0.0)
    assert len(layout.slots) == 12 and layout.slots[0] == (-0.09, -0.135)  # the compact grid


def test_the_long_table_is_lengthened_in_the_spec_and_the_robots_park_beside_it():
    size, pos = _scene_table()
    model, layout = build_model(long_table_task())
    g = model.geom("table_top").id
    assert tuple(model.geom_size[g][:2]) == LONG_TABLE_HALF == layout.table_half
    assert model.geom_size[g][2] == size[2] and np.array_equal(model.geom_pos[g], pos)  # same height, thickness
    inset = size[:2] - np.abs(mujoco.MjSpec.from_file(str(asset_dir() / "scene.xml")).geom("table_leg_1").pos[:2])
    for k in range(1, 5):
        leg = model.geom(f"table_leg_{k}").id
        assert np.allclose(np.abs(model.geom_pos[leg][:2]), np.array(LONG_TABLE_HALF) - inset)
    assert layout.long_table and layout.ends == (-1.0, 1.0)
    assert layout.ball_region == (LONG_TABLE_HALF[0] - TABLE_MARGIN, LONG_TABLE_HALF[1] - TABLE_MARGIN)
    for k, role in enumerate(layout.roles):  # beside the table, off its middle towards the robot's own end
        x, y, _ = layout.anchors[role][1]
        assert abs(x) == LONG_TABLE_HALF[0] + base_radius() + PARK_GAP and np.sign(x) == (-1, 1)[k]
        assert y == layout.ends[k] * LONG_PARK_OFFSET
    # the long table stands clear of the bins, and a base parked at it clears its edge
    assert LONG_TABLE_HALF[1] < min(abs(cy) for _, cy in layout.bin_center) - layout.bin_half[1]
    assert abs(layout.anchors["expert"][1][0]) - base_radius() > LONG_TABLE_HALF[0]


def test_both_arms_reach_every_ball_place_of_the_long_table_from_their_parking_poses():
    model, layout = build_model(long_table_task())
    d = mujoco.MjData(model)
    from sortenv.mujoco.physics import Physics

    phys = Physics(model, d, layout)
    bx, by = layout.ball_region
    top, r = layout.table_top, layout.ball_radius
    worst = 0.0
    for role in layout.roles:
        pose = layout.anchors[role][1]
        for x in np.linspace(-bx, bx, 5):
            for y in np.linspace(-by, by, 13):
                for z in (top + r + PRE_GRASP, top + r + 0.002, top + 0.14):  # above it, at it, lifted
                    p = to_base(pose, (x, y, z))
                    q = arm_ik(p, phys.arm_low, phys.arm_high)
                    worst = max(worst, float(np.linalg.norm(arm_fk(q) - p)))
    assert worst < 1e-9
    # ... with a few cm to spare: the far corner of the ball region 5 cm further along is out of reach
    pose = layout.anchors["expert"][1]
    p = to_base(pose, (bx, by + 0.05, top + r + PRE_GRASP))
    assert np.linalg.norm(arm_fk(arm_ik(p, phys.arm_low, phys.arm_high)) - p) > 1e-3
    assert SHOULDER[0] > 0  # the shoulder sits ahead of the base's centre, towards the table


def test_long_table_layouts_are_drawn_per_episode_from_the_seed():
    _, layout = build_model(long_table_task())
    draw = [layout.draw_balls(np.random.default_rng(s)) for s in (0, 0, 1)]
    assert np.array_equal(draw[0], draw[1]) and not np.array_equal(draw[0], draw[2])
    bx, by = layout.ball_region
    us = []
    for s in range(300):
        xy = layout.draw_balls(np.random.default_rng(s))
        assert xy.shape == (12, 2) and np.all(np.abs(xy[:, 0]) <= bx) and np.all(np.abs(xy[:, 1]) <= by)
        gaps = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))[np.triu_indices(12, 1)]
        assert gaps.min() >= MIN_BALL_GAP - 1e-12
        us.append(layout.along(xy[:, 1]))
    us = np.concatenate(us)
    assert us.min() >= 0.0 and us.max() <= 1.0
    hist = np.histogram(us, bins=5, range=(0, 1))[0] / us.size
    assert np.all(np.abs(hist - 0.2) < 0.03), hist  # near uniform along the table, as near(n) assumes


def test_the_env_places_the_balls_it_drew_and_a_seed_gives_the_same_table():
    env = BallSortMujocoEnv(long_table_task())
    env.reset(seed=3)
    lay = env.sim.layout
    a = env.sim.phys.ball_pos().copy()
    assert np.array_equal(a[:, :2], lay.draw_balls(np.random.default_rng(3)))  # the env's np_random, seeded
    assert np.allclose(a[:, 2], lay.table_top + lay.ball_radius)
    env.reset(seed=3)
    assert np.array_equal(a, env.sim.phys.ball_pos())
    env.reset(seed=4)
    assert not np.allclose(a, env.sim.phys.ball_pos())


def test_bad_long_table_configurations_are_refused_clearly():
    with pytest.raises(ValueError, match=f"at most {LONG_TABLE_MAX_BALLS} balls.*n_balls=13"):
        build_spec(long_table_task(n_balls=13))
    build_spec(long_table_task(n_balls=1))  # one ball: on the middle line


def test_each_robot_reaches_for_the_ball_nearest_its_own_end():
    env = mujoco_team_v0.parallel_env(config=long_table_task())
    t = env.task
    for seed in (0, 1):
        obs, infos = env.reset(seed=seed)
        from sortenv.mujoco.abstraction import joint_step

        obs, infos, _, _ = joint_step(env, obs, infos, {"expert": t.GOTO_TABLE, "learner": t.GOTO_TABLE})
        y = env.sim.phys.ball_pos()[:, 1].copy()
        obs, infos, _, _ = joint_step(env, obs, infos, {"expert": t.EXTEND, "learner": t.EXTEND})
        assert env.sim.claims == {"expert": int(np.argmin(y)), "learner": int(np.argmax(y))}
        for role in ("expert", "learner"):  # and the hand is over it
            g = env.sim.phys.grasp_pos(role)
            b = env.sim.phys.ball_pos()[env.sim.claims[role]]
            assert np.hypot(*(g[:2] - b[:2])) < 0.02, role


# ---------------------------------------------------------------------- the skills on it
def _ball_accounting(env, obs, info) -> list[str]:
    from benchmarks.physics_soak import recount_violations

    return recount_violations(env, {"expert": obs}, {"expert": info})


@pytest.mark.parametrize("seed", [0, 1, 2, 5])
def test_the_scripted_solo_sorter_sorts_the_long_table(seed):
    env = BallSortMujocoEnv(long_table_task())
    obs, info = env.reset(seed=seed)
    n = env.task.config.n_balls
    for _ in range(500):
        obs, _, term, trunc, info = env.step(sort_policy(env.task, obs["task"]))
        assert _ball_accounting(env, obs, info) == []
        assert sum(info["balls"].values()) == n and info["balls"]["lost"] == 0
        if term or trunc:
            break
    assert term and not trunc
    assert info["balls"] == {"table": 0, "gripper": 0, "bin": n, "floor": 0, "lost": 0}
    want = np.asarray(env.sim.layout.ball_color)
    assert np.array_equal(info["balls_in_bins"], want)  # every ball in the bin of its color


def test_random_play_on_the_long_table_keeps_every_ball_placed_right():
    from benchmarks.physics_soak import recount_violations

    env = mujoco_team_v0.parallel_env(config=long_table_task(max_steps=400))
    rng = np.random.default_rng(7)
    obs, infos = env.reset(seed=7)
    for _ in range(80):
        if not env.agents:
            obs, infos = env.reset(seed=8)
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, _, _, _, infos = env.step(acts)
        assert recount_violations(env, obs, infos) == []


def test_the_scripted_team_sorts_the_long_table_and_a_seed_gives_the_same_trajectory():
    def run(seed):
        env = mujoco_team_v0.parallel_env(config=long_table_task())
        obs, _ = env.reset(seed=seed)
        m = hashlib.sha256()
        while env.agents:
            acts = {a: team_sort_policy(env.task, obs[a]["task"], yield_to_other=a == "learner") for a in env.agents}
            obs, _, _, _, info = env.step(acts)
            m.update(env.sim.data.qpos.tobytes())
        return m.hexdigest(), info["expert"]

    (h1, i1), (h2, _), (h3, _) = run(0), run(0), run(1)
    assert h1 == h2 and h1 != h3
    assert i1["balls"]["bin"] == Task(long_table_task()).config.n_balls
    assert np.array_equal(i1["balls_in_bins"], build_model(long_table_task())[1].ball_color)


# ---------------------------------------------------------------------- the calibration measures it
def test_near_by_the_layout_rule_against_the_discrete_model():
    from sortenv.mujoco.calibration import long_table_near

    cfg = long_table_task(n_balls=4)
    r = long_table_near(cfg, layouts=400, seed=0)
    t = Task(cfg)
    assert r["near_model"] == {n: float(t.near(n)) for n in range(1, 5)}
    assert r["fresh"][1] == r["mid_sort"][1] == 1.0  # one ball: both robots reach for it
    assert abs(r["fresh"][2] - t.near(2)) < 0.07  # a fresh layout is near uniform along the table
    assert r["mid_sort"][2] > r["fresh"][2] + 0.1  # the balls left of a sort from the ends lie in the middle
    with pytest.raises(ValueError, match="long_table"):
        long_table_near(TaskConfig(n_balls=4))
    with pytest.raises(ValueError, match="layouts=0"):
        long_table_near(cfg, layouts=0)


def test_measure_long_table_trials_record_the_targets_distance_and_outcome():
    from sortenv.mujoco.calibration import measure_long_table

    cfg = long_table_task(n_balls=3)
    r = measure_long_table(cfg, pairs=(("extend", "extend"),), trials={1: 2, 2: 4, 5: 1}, seed=0)
    s = r["pairs"]["extend/extend"]
    rows = s["rows"]
    assert len(rows) + sum(r["discarded"].values()) == 6  # five balls are more than the config's three: skipped
    for row in rows:
        assert 0.0 <= row["share"] <= 1.0 and row["outcome"] in ("none", "minor", "major")
        assert row["same_ball"] == (row["balls"] == 1)
        if row["same_ball"]:
            assert row["share"] == 0.0 and row["metres"] == 0.0
        else:
            (xe, ye), (xl, yl) = row["targets_xy"]
            assert ye < yl  # the expert went for the ball nearest the -y end, the learner the +y end
    assert s["within"]["n"] + s["beyond"]["n"] == len(rows) == sum(b["n"] for b in s["bins"])
    assert s["model_within"] == Task(cfg).collision_prob[0, 0] and s["model_beyond"] == 0.0
    assert r["alone"]["n"] == 0 and set(r["pairs"]) == {"extend/extend"}  # no close: no set-up, no hold/extend
    for bad, match in (({"pairs": (("extend", "drop"),)}, "pairs="), ({"trials": {0: 3}}, "trials="),
                       ({"trials": {2: True}}, "trials=")):
        with pytest.raises(ValueError, match=match):
            measure_long_table(cfg, **bad)
    with pytest.raises(ValueError, match="long_table"):
        measure_long_table(TaskConfig(n_balls=3))


def test_the_long_table_calibration_command_writes_its_figures(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-m", "benchmarks.calibrate_physics", "--long-table", "--quick", "--out",
                          str(tmp_path)], cwd=root, env=dict(os.environ, PYTHONPATH=str(root)), capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    rec = json.loads((tmp_path / "long_table.json").read_text())
    assert rec["config"]["long_table"] and set(rec["trials"]["pairs"]) >= {"extend/extend", "close/close"}
    assert rec["table"]["clearance_m"] == pytest.approx(0.15 * rec["table"]["length"])
    assert rec["trials"]["alone"]["n"] >= 1 and "arm retracted" in (tmp_path / "long_table.md").read_text()
    md = (tmp_path / "long_table.md").read_text()
    assert "within the clearance" in md and "near(n)" in md
    bad = subprocess.run([sys.executable, "-m", "benchmarks.calibrate_physics", "--long-table", "--ball-counts", "1,2",
                          "--trials", "5", "--out", str(tmp_path)], cwd=root, env=dict(os.environ, PYTHONPATH=str(root)),
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "one number of trials per ball count" in bad.stderr


def test_a_table_cleared_from_both_ends_leaves_the_middle_of_a_full_layout():
    from sortenv.mujoco.world import make_layout

    full_cfg = long_table_task(n_balls=12)
    for k in (1, 3, 6):
        lay = make_layout(full_cfg.replace(n_balls=k))
        xy = lay.cleared_from_ends(np.random.default_rng(k), 12)
        full = lay.draw_balls(np.random.default_rng(k), 12)  # the same draw: the layout it was cleared from
        ys = np.sort(full[:, 1])
        assert xy.shape == (k, 2) and {tuple(p) for p in xy} <= {tuple(p) for p in full}
        taken = 12 - k  # alternately from the two ends: the k left are a run in the middle
        lo = np.searchsorted(ys, xy[:, 1].min())
        assert lo in (taken // 2, taken - taken // 2) and np.allclose(np.sort(xy[:, 1]), ys[lo:lo + k])
    with pytest.raises(ValueError, match="n_full"):
        make_layout(full_cfg.replace(n_balls=4)).cleared_from_ends(np.random.default_rng(0), 3)
    with pytest.raises(ValueError, match="long table"):
        make_layout(TaskConfig(n_balls=4)).cleared_from_ends(np.random.default_rng(0), 12)


def test_the_team_env_places_the_balls_where_reset_says_and_names_a_bad_placement():
    env = mujoco_team_v0.parallel_env(config=long_table_task(n_balls=3))
    xy = np.array([[0.0, -0.2], [0.05, 0.0], [-0.05, 0.25]])
    env.reset(seed=0, options={"ball_xy": xy})
    assert np.allclose(env.sim.phys.ball_pos()[:, :2], xy, atol=1e-6)
    with pytest.raises(ValueError, match=r"shape \(2, 2\): expected \(3, 2\)"):
        env.reset(seed=0, options={"ball_xy": xy[:2]})
    with pytest.raises(ValueError, match=r"balls \[1\] off the table"):
        env.reset(seed=0, options={"ball_xy": xy + [[0, 0], [0, 5.0], [0, 0]]})
    env.reset(seed=0, options={"layout": "mine"})  # another option is ignored: the balls are drawn
    assert not np.allclose(env.sim.phys.ball_pos()[:, :2], xy, atol=1e-3)
    env.close()


def test_the_long_table_calibration_is_the_package_s_and_carries_collisions_by_balls_left():
    from sortenv.mujoco import calibration as cal
    from sortenv.team import TeamModel

    assert cal.calibration_path(long_table_task()) == cal.LONG_TABLE_CALIBRATION_PATH
    assert cal.calibration_path(TaskConfig()) == cal.CALIBRATION_PATH
    cfg, rec = cal.load_calibration(cal.LONG_TABLE_CALIBRATION_PATH)
    assert cfg.long_table and cfg.hold_interactions and cfg.level_collision is not None
    team = TeamModel(cfg)
    freq = np.asarray(rec["interactions"]["freq"], dtype=float)
    assert freq.shape == (team.n_contexts, 3) and np.isnan(freq[:15]).all()  # no ball left: nothing to measure
    n = np.asarray(rec["interactions"]["counts"]).sum(axis=1)
    measured = n > 0
    # the model's collision odds are the trials' rates wherever there were trials
    assert np.allclose((1 - team.outcome_prob[:, 0])[measured], (1 - freq[:, 0])[measured], atol=1e-4)
    lc = np.asarray(cfg.level_collision)
    ee = [lc[lv, 0, 0] for lv in range(1, cfg.spread_levels)]
    assert ee[0] > 0.5 > ee[-1]  # extend/extend: the last ball nearly always collides, a full table rarely


def test_a_world_refuses_a_calibration_of_the_other_table():
    from solvers.worlds import MujocoWorld
    from sortenv.mujoco import calibration as cal

    w = MujocoWorld(long_table_task(n_balls=4))
    assert w.task_config().long_table and w.calibration["path"] == str(cal.LONG_TABLE_CALIBRATION_PATH)
    with pytest.raises(ValueError, match="calibrates the compact table, this world is the long table"):
        MujocoWorld(long_table_task(n_balls=4), calibration=cal.CALIBRATION_PATH).task_config()


def test_learning_matters_runs_in_physics(tmp_path):
    from benchmarks import learning_matters

    res = learning_matters.main(["--sim", "mujoco", "--n-balls", "4", "--trials", "3", "--episodes", "0,20",
                                 "--priors", "0.1", "--workers", "1", "--out", str(tmp_path / "lm")])
    assert res["config"]["long_table"] and res["config"]["level_collision"]
    assert [p["episodes"] for p in res["points"]] == [0, 20] and res["points"][1]["interacting"] > 0
    for k in ("solo", "oracle", "team_true_model"):
        assert res["references"][k]["n"] == 3
    assert res["references"]["solo"]["all_correct"] == 3
    assert (tmp_path / "lm" / "learning_matters.png").is_file()
