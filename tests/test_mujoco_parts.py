"""Each part of the MuJoCo env on its own: the events state machine on synthetic contact
summaries, the one place rule (arrays and floats agree), the observation entries by name, the
task fields against the discrete models' codecs, and each number read from the MJCF."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from sortenv import mujoco_team_v0
from sortenv.mujoco.events import LOCK_TIME, Events
from sortenv.mujoco.physics import BIN, FLOOR, GRIPPER, LOST, TABLE, ContactSummary, _where_scalar, place_rule
from sortenv.mujoco.world import ARM_JOINTS, asset_dir
from sortenv.mujoco_solo import BallSortMujocoEnv
from sortenv.task import Task, TaskConfig

PACKAGE = Path(__file__).resolve().parents[1] / "sortenv"
MINE = ["mujoco/base.py", "mujoco/events.py", "mujoco/observation.py", "mujoco/observer.py", "mujoco/physics.py",
        "mujoco/skills.py", "mujoco/world.py", "mujoco/scripted.py", "mujoco_team_v0.py", "mujoco_solo.py"]


# --- events ---------------------------------------------------------------------------------------
def _summary(n=2, held=(), bins=(), floor=(), touch=False):
    held_by = np.full(n, -1)
    for i, r in held:
        held_by[i] = r
    bin_contact = np.full(n, -1)
    for i, b in bins:
        bin_contact[i] = b
    fl = np.zeros(n, bool)
    fl[list(floor)] = True
    return ContactSummary(held_by, bin_contact, fl, np.zeros(n, bool), touch, int((held_by >= 0).sum()))


@pytest.fixture
def events():
    task = Task(TaskConfig(n_balls=2))  # ball 0 red, ball 1 green
    return Events(np.array([0, 1]), task.sort_feature, dt=0.1), task


def test_a_ball_resting_in_a_bin_rewards_the_robot_that_last_held_it(events):
    ev, task = events
    phi = np.zeros((2, task.n_features))
    assert ev.update(_summary(held=[(0, 1)]), [(0, -1, -1)], phi) == "none"  # the learner holds the red ball
    ev.update(_summary(), [(0, 0, -1)], phi)  # let go over the red bin: not at rest yet
    assert not phi.any() and ev.in_bin[0] == -1
    ev.update(_summary(bins=[(0, 0)]), [(0, 0, 0)], phi)  # at rest in the red bin
    assert phi[1, task.sort_feature[0, 0]] == 1.0 and phi.sum() == 1.0
    ev.update(_summary(bins=[(0, 0)]), [(0, 0, 0)], phi)  # once only
    assert phi.sum() == 1.0 and ev.counts["sorted_correctly"] == 1
    ev.update(_summary(), [(1, 0, 0)], phi)  # a green ball no robot held rolls into the red bin: counted, no reward
    assert phi.sum() == 1.0 and ev.counts["sorted_wrongly"] == 1


def test_a_ball_on_the_floor_outside_the_bins_falls_once(events):
    ev, task = events
    phi = np.zeros((2, task.n_features))
    ev.update(_summary(floor=[1]), [(1, 0, -1)], phi)  # touching the floor geom inside a bin footprint: not a fall
    assert ev.counts["balls_fell"] == 0
    for _ in range(3):
        ev.update(_summary(floor=[1]), [(1, -1, -1)], phi)
    assert ev.counts["balls_fell"] == 1 and ev.fell.tolist() == [False, True]


def test_a_short_contact_is_minor_when_it_ends(events):
    ev, task = events
    phi = np.zeros((2, task.n_features))
    labels = [ev.update(_summary(touch=True), [], phi) for _ in range(int(LOCK_TIME / 0.1) - 1)]
    assert set(labels) == {"none"} and ev.contact.on and ev.counts["robot_contacts"] == 1
    assert ev.update(_summary(), [], phi) == "minor" and not ev.contact.on
    assert (ev.counts["collisions_minor"], ev.counts["collisions_major"]) == (1, 0)


def test_a_contact_longer_than_the_lock_time_is_major_at_once(events):
    ev, task = events
    phi = np.zeros((2, task.n_features))
    labels = [ev.update(_summary(touch=True), [], phi) for _ in range(int(LOCK_TIME / 0.1) + 3)]
    assert labels.count("major") == 1 and labels.index("major") == int(LOCK_TIME / 0.1)  # 1.1 s > LOCK_TIME
    assert ev.locked
    assert ev.update(_summary(), [], phi) == "none"  # its end is not a second collision
    assert (ev.counts["collisions_minor"], ev.counts["collisions_major"]) == (0, 1)


def test_a_contact_that_costs_a_held_ball_is_major(events):
    ev, task = events
    phi = np.zeros((2, task.n_features))
    assert ev.update(_summary(held=[(1, 0)], touch=True), [], phi) == "none"
    assert ev.update(_summary(touch=True), [], phi) == "major"  # the expert let go of ball 1 during the contact
    assert ev.counts["collisions_major"] == 1


# --- the one place rule ---------------------------------------------------------------------------
def test_place_rule_on_arrays_and_on_floats_agree_on_random_states(rng):
    env = BallSortMujocoEnv()
    geo = env.sim.phys.geometry
    n = 20000
    cx = np.array([c[0] for c in geo.bin_center])[rng.integers(len(geo.bin_center), size=n)]
    cy = np.array([c[1] for c in geo.bin_center])[rng.integers(len(geo.bin_center), size=n)]
    near_bin = rng.random(n) < 0.4
    x = np.where(near_bin, cx + rng.uniform(-0.35, 0.35, n), rng.uniform(-3.2, 3.2, n))
    y = np.where(near_bin, cy + rng.uniform(-0.15, 0.15, n), rng.uniform(-3.2, 3.2, n))
    z = rng.uniform(-0.2, 2.2, n)
    x[::997], z[::1999] = np.nan, np.inf
    x[1::50], y[1::50], z[1::50] = rng.uniform(-0.2, 0.2, 400), rng.uniform(-0.27, 0.27, 400), 0.3125  # the table
    speed2 = rng.uniform(0, 0.2, n)
    held_by = np.where(rng.random(n) < 0.1, rng.integers(2, size=n), -1)
    bin_contact = np.where(rng.random(n) < 0.3, rng.integers(len(geo.bin_center), size=n), -1)
    vec = place_rule(x, y, z, speed2, held_by, bin_contact, geo)
    for i in range(n):
        one = place_rule(float(x[i]), float(y[i]), float(z[i]), float(speed2[i]), int(held_by[i]), int(bin_contact[i]),
                         geo, _where_scalar)
        assert tuple(int(v) for v in one) == (int(vec[0][i]), int(vec[1][i]), int(vec[2][i])), i
    assert {TABLE, GRIPPER, BIN, FLOOR, LOST} <= set(vec[0].tolist())
    assert (vec[2] >= 0).any()


def test_the_physics_scalar_path_agrees_with_the_recount_in_play(rng):
    env = mujoco_team_v0.parallel_env(config=TaskConfig(max_steps=200))
    obs, _ = env.reset(seed=2)
    ph = env.sim.phys
    for _ in range(40):
        obs, *_ = env.step({a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents})
        s = ph.contacts()
        places, inside, rest = ph.classify_all(s)
        for i in range(ph.n_balls):
            assert ph.classify(i, s) == (places[i], inside[i], rest[i])
        if not env.agents:
            break


# --- observation by name ----------------------------------------------------------------------------
def test_observation_entries_are_the_physics_queries_they_are_named_after():
    env = mujoco_team_v0.parallel_env()
    obs, _ = env.reset(seed=0)
    t = env.task
    for _ in range(3):
        obs, *_ = env.step({"expert": t.GOTO_TABLE, "learner": t.GOTO_TABLE})
    ph, names = env.sim.phys, env.sim.obs_names
    for role, other in (("expert", "learner"), ("learner", "expert")):
        v = dict(zip(names, obs[role]["observation"].tolist()))
        x, y, yaw = ph.base_pose(role)
        assert (v["base_x"], v["base_y"], v["base_cos_yaw"], v["base_sin_yaw"]) == (x, y, math.cos(yaw), math.sin(yaw))
        assert [v["base_vx"], v["base_vy"], v["base_yaw_rate"]] == ph.base_vel(role).tolist()
        assert [v[f"{j}_pos"] for j in ARM_JOINTS] == ph.arm_q(role).tolist()
        assert [v[f"{j}_vel"] for j in ARM_JOINTS] == ph.arm_qvel(role).tolist()
        assert [v["finger_left_pos"], v["finger_right_pos"]] == ph.finger_q(role).tolist()
        for i, (p, c) in enumerate(zip(ph.ball_pos(), ph.ball_color)):
            assert [v[f"ball_{i}_x"], v[f"ball_{i}_y"], v[f"ball_{i}_z"]] == p.tolist()
            assert [v[f"ball_{i}_is_{col}"] for col in t.colors] == [float(k == c) for k in range(t.n_colors)]
        ox, oy, oyaw = ph.base_pose(other)
        assert (v["other_x"], v["other_y"], v["other_cos_yaw"], v["other_sin_yaw"]) == (ox, oy, math.cos(oyaw),
                                                                                        math.sin(oyaw))


def test_task_fields_and_radices_are_the_discrete_models():
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel

    cfg = TaskConfig(n_balls=4, drive_steps=3)
    team = mujoco_team_v0.parallel_env(config=cfg).sim
    model = TeamModel(cfg)
    # the expert's own fields are the joint state's _E fields, the other's the _L fields
    as_joint = [f[len("other_"):] + "_L" if f.startswith("other_") else (f + "_E" if f in (
        "location", "arm", "held", "transit") else f) for f in team.task_fields]
    assert as_joint == list(model.codec.names)
    assert team.task_radices.tolist() == model.codec.radices.tolist()
    solo = BallSortMujocoEnv(cfg).sim
    assert list(solo.task_fields) == list(SoloModel(cfg).codec.names)
    assert solo.task_radices.tolist() == SoloModel(cfg).codec.radices.tolist()


def test_the_team_task_vector_reads_each_field_from_its_robot():
    env = mujoco_team_v0.parallel_env()
    obs, _ = env.reset(seed=0)
    t = env.task
    obs, *_ = env.step({"expert": t.GOTO_TABLE, "learner": t.NOOP})
    f = env.sim.task_fields
    e, learner = (dict(zip(f, obs[r]["task"].tolist())) for r in ("expert", "learner"))
    st = env.sim._states
    for n, k in (("location", 0), ("arm", 1), ("held", 2)):
        assert e[n] == learner[f"other_{n}"] == st["expert"][k]
        assert learner[n] == e[f"other_{n}"] == st["learner"][k]
    assert e["left_red"] == learner["left_red"] == 6 and e["lock"] == 0


# --- numbers read from the MJCF ------------------------------------------------------------------------
def test_poses_limits_and_sizes_come_from_the_mjcf():
    robot = mujoco.MjModel.from_xml_path(str(asset_dir() / "robot.xml"))
    scene = mujoco.MjModel.from_xml_path(str(asset_dir() / "scene.xml"))
    env = BallSortMujocoEnv(action_mode="low_level")
    sim = env.sim
    ids = [robot.joint(j).id for j in ARM_JOINTS]
    home = robot.key("home").qpos[[robot.joint(j).qposadr[0] for j in ARM_JOINTS]]
    assert sim.phys.arm_home.tolist() == home.tolist()
    assert sim.runners["expert"].arm_home.tolist() == home.tolist()
    assert sim.phys.arm_low.tolist() == robot.jnt_range[ids, 0].tolist()
    assert sim.phys.arm_high.tolist() == robot.jnt_range[ids, 1].tolist()
    assert env.action_space.low[2:6].tolist() == robot.jnt_range[ids, 0].tolist()
    g = scene.geom("table_top")
    assert sim.layout.table_top == g.pos[2] + g.size[2] and sim.layout.table_half == tuple(g.size[:2])
    env.reset(seed=0)
    q = sim.phys.arm_q("expert")
    assert q.tolist() == home.tolist()


def test_only_physics_reads_the_simulation_raw_and_no_function_is_longer_than_60_lines():
    raw = ("data.contact", "data.qpos", "data.qvel", "data.ctrl", ".qadr[", ".vadr[")
    for rel in MINE:
        src = (PACKAGE / rel).read_text()
        if rel != "mujoco/physics.py":
            found = [r for r in raw if r in src]
            assert not found, f"{rel} reads {found}: ask sortenv.mujoco.physics.Physics instead"
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                assert n <= 60, f"{rel}: {node.name} is {n} lines"
