"""Physics events and the observer: conservation, instability handling, noise."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from sortenv import mujoco_team_v0
from sortenv.mujoco.observer import SensorNoise
from sortenv.mujoco_solo import BallSortMujocoEnv
from sortenv.task import TaskConfig


def test_ball_conservation_under_long_random_low_level_play(no_warnings):
    env = mujoco_team_v0.parallel_env(action_mode="low_level", config=TaskConfig(max_steps=100000))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    spaces = {a: env.action_space(a) for a in env.agents}
    targets = {a: spaces[a].sample() for a in env.agents}
    n = env.config.n_balls
    for t in range(3000):  # 150 simulated seconds of random (but smooth) driving, reaching, grasping
        if t % 20 == 0:
            targets = {a: rng.uniform(spaces[a].low, spaces[a].high) for a in env.agents}
        obs, _, term, trunc, info = env.step(targets)
        balls = info["expert"]["balls"]
        assert sum(balls.values()) == n and balls["lost"] == 0, (t, balls)
        assert not any(trunc.values()), info["expert"].get("truncated_reason")
        if any(term.values()):
            break
        for a in obs:
            assert np.isfinite(obs[a]).all()
    no_warnings(env.sim.data)


def test_instability_truncates_with_a_reason_and_a_warning(caplog):
    env = BallSortMujocoEnv()
    env.reset(seed=0)
    env.sim.data.qvel[env.sim.phys.ball_vadr[0]] = np.nan
    with caplog.at_level(logging.WARNING, logger="sortenv.mujoco"):
        obs, r, term, trunc, info = env.step(env.task.GOTO_TABLE)
    assert trunc and not term
    assert "unstable" in info["truncated_reason"]
    assert any("unstable" in rec.message for rec in caplog.records)
    assert np.isfinite(r) and np.isfinite(obs["observation"]).all()


def test_team_instability_ends_for_both_agents():
    env = mujoco_team_v0.parallel_env()
    env.reset(seed=0)
    env.sim.data.qacc_warmstart[:] = 0
    env.sim.data.qvel[:3] = 1e12
    _, _, term, trunc, info = env.step({"expert": 0, "learner": 0})
    assert trunc == {"expert": True, "learner": True}
    assert env.agents == []
    assert "truncated_reason" in info["learner"]


def test_observer_reads_the_task_state_from_physics():
    env = BallSortMujocoEnv()
    t = env.task
    obs, _ = env.reset(seed=0)
    assert obs["task"].tolist() == [t.HOME, 0, t.NOTHING, 6, 6, 0]
    for a, expect in ((t.GOTO_TABLE, [t.TABLE, 0, 0]), (t.EXTEND, [t.TABLE, 1, 0]), (t.CLOSE, [t.TABLE, 1, None]),
                      (t.PICKUP, [t.TABLE, 0, None])):
        obs, *_ = env.step(a)
        got = obs["task"][:3].tolist()
        assert got[:2] == expect[:2] and (expect[2] is None or got[2] == expect[2])
    assert obs["task"][2] != t.NOTHING and obs["task"][3:5].sum() == 11
    # the mask is the task's rule on that state
    mask = obs["action_mask"]
    st = obs["task"]
    assert mask.tolist() == [int(t.valid(a, st[0], st[1], st[2], st[3:5].sum(), st[5])) for a in range(t.n_actions)]


def test_observer_noise_misreads_with_the_given_probability():
    env = BallSortMujocoEnv()
    env.reset(seed=0)
    obsv = env.sim.observer
    rng = np.random.default_rng(1)
    truth = obsv.local_state("expert")
    always = [obsv.observe("expert", 3, rng=rng, noise=SensorNoise(1.0, 1.0)) for _ in range(50)]
    assert all((s[:-1] != truth[:-1]).all() and a != 3 for s, a in always)  # transit has one value: nothing to misread
    assert all((s >= 0).all() and (s < obsv.radices).all() and 0 <= a < env.task.n_actions for s, a in always)
    never = [obsv.observe("expert", 3, rng=rng, noise=SensorNoise(0.0, 0.0)) for _ in range(10)]
    assert all((s == truth).all() and a == 3 for s, a in never)
    some = np.mean([obsv.observe("expert", 3, rng=rng, noise=SensorNoise(0.0, 0.3))[1] != 3 for _ in range(2000)])
    assert 0.25 < some < 0.35
    with pytest.raises(ValueError, match="probability"):
        SensorNoise(state_error=1.5)


def test_noisy_team_env_misreads_the_other_robot_only():
    env = mujoco_team_v0.parallel_env(noise=SensorNoise(state_error=1.0, action_error=1.0))
    obs, info = env.reset(seed=0)
    truth = env.sim.task_vector("expert")
    seen = obs["expert"]["task"]
    assert (seen[:3] == truth[:3]).all() and (seen[6:] == truth[6:]).all()
    assert (seen[3:6] != truth[3:6]).all()


def test_physics_demonstrations_feed_the_discrete_irl():
    from solvers.demos import DemoNoise, Demonstrations, record_physics_demonstration
    from solvers.irl import demo_feature_expectations
    from sortenv.mujoco.scripted import sort_policy
    from sortenv.tabular import SoloModel

    cfg = TaskConfig(n_balls=4)
    env = BallSortMujocoEnv(cfg)

    class Sorter:
        def act(self, fields):
            return sort_policy(env.task, fields)

    demos = record_physics_demonstration(env, Sorter(), seed=0, noise=DemoNoise(p_state=0.2, p_action=0.1))
    assert isinstance(demos, Demonstrations) and demos.terminated.all()
    model = SoloModel(cfg)
    assert demos.n_states == model.n_states
    # every transition recorded in physics is possible in the discrete model (same rules)
    path = np.r_[demos.true_states, demos.final_states[-1]]
    assert path[0] == model.start
    for t, a in enumerate(demos.true_actions):
        assert model.P_action(int(a))[path[t], path[t + 1]] > 0, (t, model.codec.decode(int(path[t])), int(a))
    mu, _ = demo_feature_expectations(model.phi, list(demos.episodes()), 0.99)
    assert np.isfinite(mu).all()
