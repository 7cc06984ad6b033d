"""The MJCF world: composition from the configuration, naming, stability under control noise."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sortenv.mujoco.physics import Physics
from sortenv.mujoco.world import ROLES, asset_dir, build_model
from sortenv.task import TaskConfig


def test_assets_are_found_and_robot_is_separate_from_scene():
    d = asset_dir()
    assert (d / "robot.xml").is_file() and (d / "scene.xml").is_file()
    robot = mujoco.MjModel.from_xml_path(str(d / "robot.xml"))  # the robot compiles alone, with its home key
    assert robot.key("home").id == 0 and robot.nu == 9
    for cls in ("visual", "collision"):
        assert mujoco.MjSpec.from_file(str(d / "robot.xml")).find_default(cls) is not None


def test_two_prefixed_robots_balls_and_bins_from_config():
    cfg = TaskConfig(n_balls=9, colors=("red", "green", "blue"))
    model, layout = build_model(cfg)
    for role in ROLES:
        for j in ("base_x", "base_y", "base_yaw", "shoulder_yaw", "shoulder_pitch", "elbow", "wrist", "finger_left"):
            model.joint(f"{role}/{j}")
        model.camera(f"{role}/ego")
    assert sum(model.body(i).name.startswith("ball_") for i in range(model.nbody)) == 9
    for c in cfg.colors:
        model.body(f"bin_{c}")
    assert layout.ball_color == (0, 0, 0, 1, 1, 1, 2, 2, 2)
    assert model.ncam >= 2


def test_the_home_keyframe_parks_each_robot_at_home_in_robot_xmls_home_pose():
    model, layout = build_model(TaskConfig())
    robot = mujoco.MjModel.from_xml_path(str(asset_dir() / "robot.xml"))
    rkey = robot.key("home")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    for role in ROLES:
        for j in range(robot.njnt):
            name = robot.joint(j).name
            want = dict(zip(("base_x", "base_y", "base_yaw"), layout.anchors[role][0])).get(
                name, rkey.qpos[robot.joint(j).qposadr[0]])
            assert data.qpos[model.joint(f"{role}/{name}").qposadr[0]] == want, (role, name)
        for a in range(robot.nu):
            assert data.ctrl[model.actuator(f"{role}/{robot.actuator(a).name}").id] == rkey.ctrl[a]
    assert rkey.qpos[robot.joint("elbow").qposadr[0]] > 1.0  # retracted: the elbow folded, not the zero pose


def test_every_element_is_named():
    model, _ = build_model(TaskConfig())
    for kind, n in (("body", model.nbody), ("joint", model.njnt), ("geom", model.ngeom), ("actuator", model.nu),
                    ("camera", model.ncam)):
        names = [getattr(model, kind)(i).name for i in range(n)]
        unnamed = [i for i, s in enumerate(names) if not s and not (kind == "body" and i == 0)]
        assert not unnamed, f"unnamed {kind}s: {unnamed}"


def test_too_many_balls_is_a_clear_error():
    with pytest.raises(ValueError, match="at most"):
        build_model(TaskConfig(n_balls=40))


def test_robots_do_not_touch_themselves_and_touch_each_other():
    model, layout = build_model(TaskConfig())
    ph = Physics(model, mujoco.MjData(model), layout)
    for k in range(2):
        geoms = np.flatnonzero(ph.geom_robot == k)
        for a in geoms:
            for b in geoms:
                ok = (model.geom_contype[a] & model.geom_conaffinity[b]) or (model.geom_contype[b] & model.geom_conaffinity[a])
                assert not ok, (model.geom(a).name, model.geom(b).name)
    a = model.geom("expert/forearm_collision").id
    b = model.geom("learner/forearm_collision").id
    assert model.geom_contype[a] & model.geom_conaffinity[b]


def test_scene_steps_stably_under_control_noise(rng, no_warnings):
    model, layout = build_model(TaskConfig())
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    for _ in range(200):
        data.ctrl[:] = data.ctrl + 0.1 * (hi - lo) * rng.standard_normal(model.nu)
        np.clip(data.ctrl, lo, hi, out=data.ctrl)
        mujoco.mj_step(model, data, 10)
    assert np.isfinite(data.qpos).all()
    no_warnings(data)
