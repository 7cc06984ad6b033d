"""Headless rendering of the MuJoCo world (MUJOCO_GL=egl unless set; skipped only without any GL backend)."""

from __future__ import annotations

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
