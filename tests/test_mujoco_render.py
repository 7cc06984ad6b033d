"""Headless rendering of the MuJoCo world (MUJOCO_GL=egl unless set; skipped only without any GL backend)."""

from __future__ import annotations

import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from sortenv import mujoco_team_v0  # noqa: E402
from sortenv.mujoco_solo import BallSortMujocoEnv  # noqa: E402


def _frame(env):
    try:
        return env.render()
    except Exception as exc:  # no GL context can be created here
        pytest.skip(f"no headless GL backend ({os.environ.get('MUJOCO_GL')}): {type(exc).__name__}: {exc}; "
                    "install libegl1 (EGL) or libosmesa6 (MUJOCO_GL=osmesa)")


def _has(frame, rgb, tol=60):
    return int(np.sum(np.abs(frame.astype(int) - np.array(rgb)).sum(axis=2) < tol))


@pytest.mark.parametrize("camera", ["perspective", "overhead"])
def test_rendered_frame_is_not_blank_and_shows_both_colors(camera):
    env = mujoco_team_v0.parallel_env(render_mode="rgb_array", camera=camera, width=320, height=240)
    env.reset(seed=0)
    f = _frame(env)
    assert f.shape == (240, 320, 3) and f.dtype == np.uint8
    assert f.std() > 10, "blank frame"
    assert _has(f, (220, 40, 40)) > 20 and _has(f, (40, 170, 60)) > 20, "red and green not both visible"
    env.close()


def test_robot_cameras_and_solo_rendering():
    env = BallSortMujocoEnv(render_mode="rgb_array", camera="expert/ego", width=160, height=120)
    env.reset(seed=0)
    f = _frame(env)
    assert f.shape == (120, 160, 3) and f.std() > 5
    env.close()


def test_named_cameras_overview_and_each_robots_head():
    env = mujoco_team_v0.parallel_env(render_mode="rgb_array", camera="overview", width=160, height=120)
    env.reset(seed=0)
    names = [env.sim.model.camera(i).name for i in range(env.sim.model.ncam)]
    assert {"overview", "expert/head", "learner/head"} <= set(names)
    f = _frame(env)
    assert _has(f, (220, 40, 40), tol=100) > 5 and _has(f, (40, 170, 60), tol=100) > 5
    head = env.sim.camera_frame("learner/head", 160, 120)  # the watcher's camera sees the balls on the table
    assert head.shape == (120, 160, 3)
    assert _has(head, (220, 40, 40), tol=100) > 3 and _has(head, (40, 170, 60), tol=100) > 3
    with pytest.raises(ValueError, match="camera"):
        env.sim.camera_frame("nowhere", 160, 120)
    env.close()


def test_two_envs_render_their_own_scene_in_one_process():
    """Each env's renderer makes its own GL context current: frames never come from the other env."""
    from sortenv.mujoco.scene import SceneConfig

    a = mujoco_team_v0.parallel_env(render_mode="rgb_array", width=160, height=120)
    b = mujoco_team_v0.parallel_env(render_mode="rgb_array", width=160, height=120,
                                    scene=SceneConfig(ball_rgb=((40, 60, 230), (240, 220, 30))))
    a.reset(seed=0)
    b.reset(seed=0)
    fa = _frame(a)
    fb = b.render()
    again = a.render()
    assert np.array_equal(fa, again)
    assert _has(fb, (220, 40, 40)) < _has(fa, (220, 40, 40)) / 4  # b's balls are blue and yellow
    a.close()
    b.close()


def test_scene_config_changes_the_look_never_the_physics():
    from sortenv.mujoco.scene import PRETTY
    from sortenv.mujoco.scripted import team_sort_policy

    looks = [None, dataclasses.replace(PRETTY, ball_rgb=((200, 80, 40), (60, 150, 60)), light_dir=(0.3, 0.2, -1.0),
                                       light_diffuse=0.4, headlight=0.2, ambient=0.5, overview_pos=(1.0, 1.0, 3.0),
                                       head_pos=(0.0, 0.0, 1.2), head_pitch=0.9, head_fovy=80.0)]
    trajs = []
    for scene in looks:
        env = mujoco_team_v0.parallel_env(scene=scene)
        obs, _ = env.reset(seed=1)
        traj = [env.sim.data.qpos.copy()]
        for _ in range(12):
            obs, *_ = env.step({a: team_sort_policy(env.task, obs[a]["task"], yield_to_other=a == "learner")
                                for a in env.agents})
            traj.append(env.sim.data.qpos.copy())
        trajs.append(np.array(traj))
    assert np.array_equal(trajs[0], trajs[1])
    m = mujoco_team_v0.parallel_env(scene=looks[1]).sim.model
    assert m.light_castshadow[0] and m.vis.quality.offsamples == 4 and m.cam_fovy[m.camera("learner/head").id] == 80.0


@pytest.mark.parametrize("bad, match", [
    (dict(ball_rgb=((300, 0, 0), (0, 0, 0))), "ball_rgb"), (dict(light_dir=(0, 0, 0)), "light_dir"),
    (dict(multisample=-1), "multisample"), (dict(headlight=2.0), "headlight"), (dict(head_fovy=0.0), "head_fovy"),
    (dict(marker_rgb=((1, 2, 3),)), "marker_rgb")])
def test_bad_scene_config_says_what_is_wrong(bad, match):
    from sortenv.mujoco.scene import SceneConfig

    with pytest.raises(ValueError, match=match):
        SceneConfig(**bad)


def test_ball_colors_must_match_the_task():
    from sortenv.mujoco.scene import SceneConfig

    with pytest.raises(ValueError, match="one \\(r, g, b\\) per color"):
        mujoco_team_v0.parallel_env(scene=SceneConfig(ball_rgb=((1, 2, 3),)))
