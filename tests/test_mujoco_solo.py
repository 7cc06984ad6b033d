"""BallSortMujoco-v0: one robot alone, both action modes, scripted sorting, actions and rewards."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import sortenv  # noqa: F401  (registers the ids)
from sortenv.mujoco.base import observation_names
from sortenv.mujoco.scripted import sort_policy
from sortenv.mujoco_solo import BallSortMujocoEnv
from sortenv.task import TaskConfig


def test_make_registers_and_truncates_at_the_configured_limit():
    env = gym.make("BallSortMujoco-v0", config=TaskConfig(max_steps=3))
    assert isinstance(env.unwrapped, BallSortMujocoEnv)
    env.reset(seed=0)
    assert [env.step(env.unwrapped.task.NOOP)[3] for _ in range(3)] == [False, False, True]
    low = gym.make("BallSortMujoco-v0", action_mode="low_level")
    assert low.action_space.shape == (7,)


def test_registration_does_not_import_mujoco():
    import subprocess
    import sys

    code = "import sys, gymnasium as gym, sortenv; gym.spec('BallSortMujoco-v0'); gym.make('BallSort-v0'); " \
           "print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("mode", ["skills", "low_level"])
def test_env_checker(mode):
    from gymnasium.utils.env_checker import check_env

    check_env(BallSortMujocoEnv(action_mode=mode), skip_render_check=True)


def test_observation_names_match_the_space():
    env = BallSortMujocoEnv()
    assert env.observation_space["observation"].shape == (len(observation_names(env.config, 1)),)
    assert len(observation_names(env.config, 1)) == 17 + 12 * 5
    from sortenv.discrete_solo import BallSortEnv

    assert (env.observation_space["task"].nvec == BallSortEnv().observation_space.nvec).all()


def _sort(seed: int, config: TaskConfig | None = None):
    env = BallSortMujocoEnv(config)
    obs, info = env.reset(seed=seed)
    t = env.task
    total = 0.0
    before = dict(info)
    for _ in range(500):
        a = sort_policy(t, obs["task"])
        obs, r, term, trunc, info = env.step(a)
        total += r
        # the reward is what physics did this step: +10 per ball that came to rest in its own bin,
        # -10 per ball in another bin, -1 for the (non-noop) skill started
        right = info["sorted_correctly"] - before["sorted_correctly"]
        wrong = info["sorted_wrongly"] - before["sorted_wrongly"]
        assert r == 10.0 * right - 10.0 * wrong - (a != t.NOOP), (a, right, wrong, info["reward_terms"])
        before = info
        assert sum(info["balls"].values()) == env.task.config.n_balls and info["balls"]["lost"] == 0
        if term or trunc:
            break
    return env, info, term, total


@pytest.mark.parametrize("seed", [0, 1, 2, 5, 7, 9])  # 5, 7, 9: balls stacked in a bin
def test_scripted_solo_robot_sorts_all_balls(seed, no_warnings):
    env, info, term, total = _sort(seed)
    assert term
    assert info["sorted_correctly"] == 12 and info["sorted_wrongly"] == 0 and info["balls"]["bin"] == 12
    assert total == pytest.approx(12 * 10 - 72)  # +10 per sort, -1 per action (6 per ball)
    no_warnings(env.sim.data)


def test_a_ball_released_over_a_bin_ends_inside_it():
    env = BallSortMujocoEnv(TaskConfig(n_balls=2))
    env.reset(seed=0)
    sim = env.sim
    ph = sim.phys
    d = sim.data
    cx, cy = ph.bin_center[0]  # the red ball and the green ball, both over the red bin
    for i in range(2):
        a = ph.ball_qadr[i]
        d.qpos[a:a + 3] = (cx - 0.1 + 0.2 * i, cy - 0.03, 0.45)
    d.qvel[:] = 0
    mujoco.mj_forward(sim.model, d)
    for _ in range(40):
        env.step(env.task.NOOP)
    assert sim.in_bin.tolist() == [0, 0]
    assert (ph.inside_bin() == 0).all()
    assert sim.counts["sorted_correctly"] == 1 and sim.counts["sorted_wrongly"] == 1


def test_invalid_and_out_of_range_actions():
    env = BallSortMujocoEnv()
    env.reset(seed=0)
    for bad in (8, -1, 2.5, True, np.array([1, 2])):
        with pytest.raises(ValueError, match="invalid action"):
            env.step(bad)
    # a precondition that fails ends quickly as a no-op (but still costs an action)
    obs, r, *_, info = env.step(env.task.CLOSE)
    assert info["elapsed_time"] == pytest.approx(env.dt) and r == -1.0
    low = BallSortMujocoEnv(action_mode="low_level")
    low.reset(seed=0)
    for bad in (np.full(7, np.nan), np.r_[np.inf, np.zeros(6)]):
        with pytest.raises(ValueError, match="not finite"):
            low.step(bad)
    with pytest.raises(ValueError, match="shape"):
        low.step(np.zeros(8))
    for _ in range(40):  # the arm set points move at a bounded speed towards the clipped targets
        _, _, _, _, info = low.step(np.full(7, 100.0))
        assert info["action_clipped"]
    assert np.allclose(low.sim.data.ctrl[low.sim.phys.act["expert"][3:7]], low.action_space.high[2:6])
    _, _, _, _, info = low.step(np.zeros(7))
    assert not info["action_clipped"]


def test_low_level_wheels_drive_like_a_unicycle():
    env = BallSortMujocoEnv(action_mode="low_level")
    env.reset(seed=0)
    arm = env.sim.runners["expert"].arm_target
    fwd = np.r_[10.0, 10.0, arm, 0.0]
    for _ in range(20):
        env.step(fwd)
    x, y, yaw = env.sim.phys.base_pose("expert")
    assert x > -1.0 + 0.2 and abs(y) < 1e-3 and abs(yaw) < 1e-3
    turn = np.r_[-5.0, 5.0, arm, 0.0]
    for _ in range(20):
        env.step(turn)
    x2, y2, yaw2 = env.sim.phys.base_pose("expert")
    assert yaw2 > 0.5 and np.hypot(x2 - x, y2 - y) < 0.01


@pytest.mark.parametrize("mode", ["skills", "low_level"])
def test_the_bare_env_truncates_at_the_configured_max_steps(mode):
    env = BallSortMujocoEnv(TaskConfig(max_steps=7), action_mode=mode)
    env.reset(seed=0)
    noop = env.task.NOOP if mode == "skills" else np.r_[0.0, 0.0, env.sim.runners["expert"].arm_target, 0.0]
    for k in range(1, 8):
        _, _, term, trunc, _ = env.step(noop)
        assert not term and trunc == (k == 7), k


def test_step_before_reset_is_a_clear_error():
    for mode in ("skills", "low_level"):
        with pytest.raises(RuntimeError, match=r"before reset\(\)"):
            BallSortMujocoEnv(action_mode=mode).step(0)


def test_low_level_action_that_is_not_numbers_is_a_clear_error():
    env = BallSortMujocoEnv(action_mode="low_level")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"7 numbers.*'abc'"):
        env.step("abc")
