"""Three robots at one MuJoCo table (``TaskConfig(n_robots=3)``, issue 15): the world (poses, lanes, collision
bits, reach), the sim (every robot's skills at once, every pair colliding, balls conserved) and the team env
(agents, the crowd model's joint state, PettingZoo's API)."""

from __future__ import annotations

import hashlib
import itertools
import math

import mujoco
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from sortenv import mujoco_team_v0
from sortenv.mujoco.abstraction import blink
from sortenv.mujoco.physics import BALL_PLACES, TABLE, Physics
from sortenv.mujoco.scripted import crowd_sort_policy
from sortenv.mujoco.skills import PRE_GRASP, arm_fk, arm_ik, to_base
from sortenv.mujoco.world import MAX_WORLD_ROBOTS, SLOT_JITTER, base_radius, build_model, make_layout
from sortenv.task import Task, TaskConfig

ROLES3 = ("expert_0", "expert_1", "learner")


def crowd(**kw) -> TaskConfig:
    return TaskConfig(n_robots=3, **kw)


# --- the world ------------------------------------------------------------------------------------
def test_three_robots_are_attached_each_with_its_own_collision_bit():
    model, layout = build_model(crowd(), ROLES3)
    ph = Physics(model, mujoco.MjData(model), layout)
    for role in ROLES3:
        model.joint(f"{role}/base_x")
        model.actuator(f"{role}/wrist")
    geoms = [np.flatnonzero(ph.geom_robot == k) for k in range(3)]

    def touch(a, b):
        return bool((model.geom_contype[a] & model.geom_conaffinity[b]) or (model.geom_contype[b] & model.geom_conaffinity[a]))

    for k in range(3):  # no robot touches itself ...
        assert not any(touch(a, b) for a in geoms[k] for b in geoms[k])
    for i, j in itertools.combinations(range(3), 2):  # ... and every pair touches, forearm to forearm
        a, b = (model.geom(f"{ROLES3[k]}/forearm_collision").id for k in (i, j))
        assert touch(a, b), (i, j)
    ball = model.geom("ball_0_red").id
    for k in range(3):  # every robot's links push balls
        assert touch(ball, model.geom(f"{ROLES3[k]}/upper_arm_collision").id)


def test_the_scene_has_room_for_three_robots_and_says_so():
    assert MAX_WORLD_ROBOTS == 3
    with pytest.raises(ValueError, match="room for 3 robots"):
        build_model(crowd(), ROLES3 + ("fourth",))
    with pytest.raises(ValueError, match="long MuJoCo table has room for two robots"):
        make_layout(crowd(long_table=True), ROLES3)
    with pytest.raises(ValueError, match="room for 2 bins"):
        make_layout(crowd(n_balls=9, colors=("red", "green", "blue")), ROLES3)
    with pytest.raises(ValueError, match="at most 12 balls"):
        make_layout(crowd(n_balls=13), ROLES3)


def _segment_distance(p, a, b) -> float:
    p, a, b = (np.asarray(v, dtype=float)[:2] for v in (p, a, b))
    d = b - a
    u = 0.0 if not d.any() else float(np.clip(np.dot(p - a, d) / np.dot(d, d), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + u * d)))


def _legs(layout, role):
    """Every straight leg ``role`` drives between two of its parking poses (through its lane)."""
    anchors = layout.anchors[role]
    for o, d in itertools.permutations(range(len(anchors)), 2):
        pts = [anchors[o][:2], *layout.via(role, o, d), anchors[d][:2]]
        yield from zip(pts[:-1], pts[1:])


def test_no_parking_pose_or_drive_comes_within_two_bases_of_another_robots_parking_poses():
    layout = make_layout(crowd(), ROLES3)
    two = 2 * base_radius()
    for r, o in itertools.permutations(ROLES3, 2):
        for pose in layout.anchors[o]:
            for q in layout.anchors[r]:
                assert math.dist(pose[:2], q[:2]) > two, (r, q, o, pose)
            for a, b in _legs(layout, r):
                assert _segment_distance(pose, a, b) > two, (r, a, b, o, pose)
    # the end robot faces the table from its -y end; it reaches each bin from the bin's outer side
    x, y, yaw = layout.anchors["learner"][1]
    assert x == 0.0 and y < -layout.table_half[1] and yaw == pytest.approx(np.pi / 2)
    for b, (_, cy) in enumerate(layout.bin_center):
        _, py, pyaw = layout.anchors["learner"][2 + b]
        assert abs(py) > abs(cy) and np.sign(np.sin(pyaw)) == np.sign(cy - py)
    # the two side robots stand where they stand with two
    two_robots = make_layout(TaskConfig())
    assert layout.anchors["expert_0"] == two_robots.anchors["expert"]
    assert layout.anchors["expert_1"] == two_robots.anchors["learner"]


def test_every_arm_reaches_every_ball_slot_from_its_table_pose():
    model, layout = build_model(crowd(), ROLES3)
    phys = Physics(model, mujoco.MjData(model), layout)
    top, r = layout.table_top, layout.ball_radius
    worst = 0.0
    for role in ROLES3:
        pose = layout.anchors[role][1]
        for sx, sy in layout.slots:
            for dx, dy in itertools.product((-SLOT_JITTER, SLOT_JITTER), repeat=2):
                for z in (top + r + PRE_GRASP, top + r + 0.002, top + 0.14):  # above it, at it, lifted
                    p = to_base(pose, (sx + dx, sy + dy, z))
                    worst = max(worst, float(np.linalg.norm(arm_fk(arm_ik(p, phys.arm_low, phys.arm_high)) - p)))
    assert worst < 1e-9
    hx, hy = layout.table_half
    assert all(abs(x) + SLOT_JITTER + r < hx and abs(y) + SLOT_JITTER + r < hy for x, y in layout.slots)  # on the table


def test_the_three_robot_scene_steps_stably_under_control_noise(rng, no_warnings):
    model, _ = build_model(crowd(), ROLES3)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    for _ in range(100):
        data.ctrl[:] = data.ctrl + 0.1 * (hi - lo) * rng.standard_normal(model.nu)
        np.clip(data.ctrl, lo, hi, out=data.ctrl)
        mujoco.mj_step(model, data, 10)
    assert np.isfinite(data.qpos).all()
    no_warnings(data)


# --- the env --------------------------------------------------------------------------------------
def _sort(env, seed: int, steps: int, check=None):
    obs, infos = env.reset(seed=seed)
    fields = env.sim.task_fields
    traj = [env.sim.data.qpos.copy()]
    for _ in range(steps):
        acts = {a: crowd_sort_policy(env.task, fields, obs[a]["task"]) for a in env.agents}
        obs, _, _, _, infos = env.step(acts)
        traj += [env.sim.data.qpos.copy()] + [obs[a]["task"] for a in env.possible_agents]
        if check is not None:
            check(env, obs, infos)
        if not env.agents:
            break
    return obs, infos, traj


def _balls_conserved(env, obs, infos):
    n = env.config.n_balls
    for a in env.possible_agents:
        b = infos[a]["balls"]
        assert sum(b.values()) == n and b["lost"] == 0, b
    fresh = env.sim.phys.ball_places()  # the env's bookkeeping agrees with a recount from the physics
    assert list(infos["learner"]["balls"].values()) == np.bincount(fresh, minlength=len(BALL_PLACES)).tolist()
    assert sum(env.sim.balls_left().values()) == int((fresh == TABLE).sum())


def test_three_scripted_sorters_sort_all_twelve_balls_and_conserve_them():
    env = mujoco_team_v0.parallel_env(config=crowd(max_steps=400))
    assert env.possible_agents == list(ROLES3)
    _, infos, _ = _sort(env, 0, 400, _balls_conserved)
    i = infos["learner"]
    assert not env.agents and i["sorted_correctly"] == 12 and i["balls"]["bin"] == 12, i
    assert i["elapsed_time"] < 150.0
    done = {r for r, a, ok, *_ in env.sim.skill_log if ok and a == env.task.DROP}
    assert done == set(ROLES3)  # every robot sorted some


def test_random_skills_play_conserves_the_balls_and_reads_states_of_the_space(no_warnings):
    env = mujoco_team_v0.parallel_env(config=crowd(max_steps=100000))
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(200):
        obs, _, _, _, infos = env.step({a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents})
        _balls_conserved(env, obs, infos)
        assert env.state_space.contains(env.state())
    no_warnings(env.sim.data)


def test_same_seed_same_trajectory():
    env = mujoco_team_v0.parallel_env(config=crowd())

    def digest(traj):
        m = hashlib.sha256()
        for a in traj:
            m.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        return m.hexdigest()

    runs = [digest(_sort(env, s, 25)[2]) for s in (3, 3, 4)]
    assert runs[0] == runs[1] != runs[2]


def test_parallel_api_of_the_three_robot_skills_env():
    env = mujoco_team_v0.parallel_env(config=crowd(n_balls=4, max_steps=40))
    parallel_api_test(env, num_cycles=40)


def test_task_vectors_are_the_crowd_models_joint_state_seen_from_each_robot():
    env = mujoco_team_v0.parallel_env(config=crowd(max_steps=60))
    t = env.task
    F = t.crowd_fields(3)
    assert tuple(env.state_space.nvec) == tuple(F.radices)
    fields = env.sim.task_fields
    assert fields[:9] == ("location", "arm", "held", "other_0_location", "other_0_arm", "other_0_held",
                          "other_1_location", "other_1_arm", "other_1_held")
    assert fields[-3:] == ("transit", "other_0_transit", "other_1_transit")
    names = env.sim.obs_names
    assert names[-8:] == [f"other_{k}_{f}" for k in range(2) for f in ("x", "y", "cos_yaw", "sin_yaw")]

    def agree(env, obs, infos):
        s = env.state()
        assert env.state_space.contains(s)
        for k, a in enumerate(env.possible_agents):
            others = [j for j in range(3) if j != k]
            v = obs[a]["task"]
            assert env.observation_space(a)["task"].contains(v)
            for j, view in [(k, "")] + [(j, f"other_{n}_") for n, j in enumerate(others)]:
                st = env.sim.abstract_state(env.possible_agents[j])
                for f in ("location", "arm", "held", "transit"):
                    assert v[fields.index(view + f)] == s[F[f"{f}_{j}"]] == min(st[f], F.radices[F[f"{f}_{j}"]] - 1)
            left = env.sim.balls_left()
            assert [v[fields.index(f"left_{c}")] for c in t.colors] == [s[F[f"left_{c}"]] for c in t.colors] \
                == [left[c] for c in t.colors]
            box = obs[a]["observation"]
            for n, j in enumerate(others):
                assert box[names.index(f"other_{n}_x")] == env.sim.phys.base_pose(env.possible_agents[j])[0]

    _sort(env, 1, 30, agree)


def _reach_for_the_one_ball(env, pair) -> set:
    """Robots ``pair`` drive to the table and reach for its one ball at once (the third waits at home); the
    pairs of robots seen touching meanwhile."""
    t = env.task
    seen: set = set()
    obs, infos = env.reset(seed=0)
    env.sim.tick_callback = lambda: seen.update(env.sim.phys.robot_pairs_in_contact())
    movers = [env.possible_agents[k] for k in pair]

    def act(a):  # a free robot told again what it has done waits (its precondition now fails), the third blinks
        return {r: (t.NOOP if infos[r]["busy"] else a if r in movers else blink(t, obs[r]["action_mask"]))
                for r in env.agents}

    for a in (t.GOTO_TABLE, t.EXTEND, t.CLOSE):
        obs, _, _, _, infos = env.step(act(a))
        while env.agents and any(infos[r]["busy"] for r in movers) and pair not in seen:
            obs, _, _, _, infos = env.step(act(a))
        if pair in seen:
            break
    env.sim.tick_callback = None
    i = infos["learner"]
    assert i["robot_contacts"] >= 1 and sum(i["balls"].values()) == 1
    return seen


def test_each_pair_of_robots_collides_reaching_for_the_same_ball():
    env = mujoco_team_v0.parallel_env(config=crowd(n_balls=1, max_steps=200))
    for pair in itertools.combinations(range(3), 2):
        seen = _reach_for_the_one_ball(env, pair)
        assert pair in seen and seen <= set(itertools.combinations(range(3), 2)), (pair, seen)


def test_every_joint_state_read_along_a_scripted_sort_is_a_state_of_the_crowd_model():
    from sortenv.crowd import CrowdModel

    cfg = crowd(n_balls=4, max_steps=200)
    codec = CrowdModel(cfg).codec
    env = mujoco_team_v0.parallel_env(config=cfg)
    assert tuple(codec.names) == env.sim.obs.crowd.joint_fields.names

    from sortenv.crowd_env import CrowdEnv

    discrete = CrowdEnv(cfg)  # the same agents act in both worlds: each robot's task vector is the discrete view
    assert env.sim.task_fields == discrete.views.names

    def valid(env, obs, infos):
        s = env.state()
        codec.encode(*s.tolist())
        for k, a in enumerate(env.possible_agents):
            assert obs[a]["task"].tolist() == discrete.views.view(s, k).tolist(), a

    _sort(env, 0, 200, valid)
    assert not env.agents


def test_sensor_noise_misreads_only_the_other_robots():
    from sortenv.mujoco.observer import SensorNoise

    env = mujoco_team_v0.parallel_env(config=crowd(), noise=SensorNoise(state_error=1.0))
    fields = env.sim.task_fields
    obs, _ = env.reset(seed=0)
    s = env.state()  # noise-free, robot order
    for k, a in enumerate(env.possible_agents):
        v = obs[a]["task"]
        for n, f in enumerate(fields):
            base = f.split("_", 2)[2] if f.startswith("other_") else None
            if base in ("location", "arm", "held"):
                assert v[n] != env.sim.obs.crowd.view(s, k)[n], (a, f)  # every one misread (probability 1)
            else:
                assert v[n] == env.sim.obs.crowd.view(s, k)[n], (a, f)


def test_low_level_control_of_three_robots(rng, no_warnings):
    env = mujoco_team_v0.parallel_env(action_mode="low_level", config=crowd(max_steps=100))
    obs, _ = env.reset(seed=0)
    box = env.action_space("learner")
    assert all(o.shape == env.observation_space(a).shape for a, o in obs.items())
    for _ in range(60):
        obs, _, _, _, infos = env.step({a: rng.uniform(box.low, box.high) for a in env.agents})
        assert sum(infos["learner"]["balls"].values()) == 12
    no_warnings(env.sim.data)


def test_two_robot_only_readings_are_clear_errors_with_three():
    with pytest.raises(ValueError, match="async"):
        mujoco_team_v0.parallel_env(config=crowd(), timing="async")
    with pytest.raises(ValueError, match="camera"):
        mujoco_team_v0.parallel_env(config=crowd(), observer="camera")


def test_the_two_robot_team_is_unchanged():
    env = mujoco_team_v0.parallel_env()
    assert env.possible_agents == ["expert", "learner"] and env.sim.obs.crowd is None
    assert Task(TaskConfig()).team_fields.names[:3] == ("location_E", "arm_E", "held_E")


def test_the_crowd_benchmark_runs_in_physics(tmp_path):
    """The learner watches and learns in MuJoCo and plans for three robots; every team runs in the physics of
    three robots (the experts alone with the learner parked), each run's collisions counted by pair."""
    import json
    import subprocess
    import sys

    args = [sys.executable, "-m", "benchmarks.crowd", "--sim", "mujoco", "--quick", "--out", str(tmp_path)]
    out = subprocess.run(args, capture_output=True, text=True, check=True, timeout=900)
    assert "in physics (MuJoCo)" in out.stdout and (tmp_path / "crowd.png").is_file()
    res = json.loads((tmp_path / "results.json").read_text())
    teams = res["summary"]["teams"]
    assert teams["expert"]["all_correct"] == 3 and all(t["episodes"] == 3 for t in teams.values())
    runs = [json.loads(line) for line in (tmp_path / "trials.jsonl").read_text().splitlines()]
    crowd = [r for r in runs if r["team"] not in ("expert", "pair")]
    assert len(crowd) == 5 * 3 and all(set(r["by_pair"]) == {"expert_0/expert_1", "expert_0/learner", "expert_1/learner"}
                                       for r in crowd)
    assert all(r["sorted_correctly"] + r["sorted_wrongly"] + r["floor"] <= 4 for r in crowd)
