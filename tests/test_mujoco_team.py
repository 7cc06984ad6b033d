"""The two-robot MuJoCo env: PettingZoo API, seeding, determinism, concurrency, collisions."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from sortenv import mujoco_team_v0
from sortenv.mujoco.scripted import team_sort_policy
from sortenv.task import TaskConfig


def test_versioned_module_exports():
    assert mujoco_team_v0.parallel_env is not None and mujoco_team_v0.raw_env is not None and mujoco_team_v0.env
    e = mujoco_team_v0.parallel_env()
    assert e.metadata["name"] == "ballsort_mujoco_team_v0"
    assert e.possible_agents == ["expert", "learner"]
    aec = mujoco_team_v0.env()
    aec.reset(seed=0)
    assert aec.agent_selection == "expert"
    from sortenv.mujoco.base import observation_names, observation_table

    assert e.observation_space("expert")["observation"].shape == (len(observation_names(e.config, 2)),)
    assert observation_table().count("\n") == len(observation_names(e.config, 2)) + 1


@pytest.mark.parametrize("mode", ["skills", "low_level"])
def test_parallel_api(mode, no_warnings):
    env = mujoco_team_v0.parallel_env(action_mode=mode, config=TaskConfig(max_steps=120))
    parallel_api_test(env, num_cycles=150)
    no_warnings(env.sim.data)


@pytest.mark.parametrize("mode", ["skills", "low_level"])
def test_parallel_seed(mode):
    parallel_seed_test(lambda: mujoco_team_v0.parallel_env(action_mode=mode, config=TaskConfig(max_steps=60)),
                       num_cycles=60)


def _team_episode(seed: int, max_steps: int = 1000):
    env = mujoco_team_v0.parallel_env()
    obs, _ = env.reset(seed=seed)
    traj = [env.sim.data.qpos.copy()]
    for _ in range(max_steps):
        acts = {a: team_sort_policy(env.task, obs[a]["task"], yield_to_other=a == "learner") for a in env.agents}
        obs, _, term, trunc, info = env.step(acts)
        traj.append(env.sim.data.qpos.copy())
        if any(term.values()) or any(trunc.values()):
            break
    return env, np.array(traj), info, term


def test_same_seed_same_trajectory_to_the_bit_over_a_full_skills_episode():
    _, a, info_a, term = _team_episode(3)
    _, b, info_b, _ = _team_episode(3)
    assert term["expert"], "the scripted team did not finish: the trajectory is not a full episode"
    assert a.shape == b.shape and np.array_equal(a, b)
    assert info_a["expert"]["elapsed_time"] == info_b["expert"]["elapsed_time"]
    _, c, _, _ = _team_episode(4)
    assert not (c.shape == a.shape and np.array_equal(c, a))


def test_scripted_team_sorts_everything(no_warnings):
    env, _, info, term = _team_episode(0)
    assert term["expert"] and term["learner"]
    assert info["expert"]["sorted_correctly"] == 12 and info["expert"]["sorted_wrongly"] == 0
    assert info["expert"]["balls"]["bin"] == 12
    no_warnings(env.sim.data)


def test_skills_run_concurrently_and_a_busy_robot_is_reported():
    env = mujoco_team_v0.parallel_env()
    t = env.task
    obs, info = env.reset(seed=0)
    assert obs["expert"]["action_mask"].tolist() == info["expert"]["action_mask"].tolist()
    # a long drive against a short noop: the step ends with the noop, the driver still busy
    obs, _, _, _, info = env.step({"expert": t.GOTO_TABLE, "learner": t.NOOP})
    assert info["expert"]["busy"] and not info["learner"]["busy"]
    assert info["expert"]["skill"] == "goto_table"
    assert obs["expert"]["action_mask"].tolist() == [0] * t.NOOP + [1]
    assert info["learner"]["elapsed_time"] == pytest.approx(t.config.durations.noop, abs=0.051)
    # the busy robot's action is ignored
    obs, _, _, _, info = env.step({"expert": t.DROP, "learner": t.GOTO_TABLE})
    assert info["expert"]["last_action"] in (None, t.GOTO_TABLE)
    seen = [info["expert"]["last_action"]]
    while info["expert"]["busy"] or info["learner"]["busy"]:
        obs, _, _, _, info = env.step({"expert": t.NOOP, "learner": t.NOOP})
        seen.append(info["expert"]["last_action"])
    assert info["expert"]["task_state"][0] == t.TABLE and info["learner"]["task_state"][0] == t.TABLE
    assert t.GOTO_TABLE in seen


def test_a_driving_robot_is_read_en_route_with_the_steps_it_has_to_go():
    from sortenv.task import ActionDurations, TaskConfig
    from sortenv.team import TeamModel

    cfg = TaskConfig(n_balls=4, drive_steps=5, durations=ActionDurations(noop=0.5))
    env = mujoco_team_v0.parallel_env(config=cfg)
    t = env.task
    C = t.n_colors
    team = TeamModel(cfg)
    obs, info = env.reset(seed=0)
    obs, _, _, _, info = env.step({"expert": t.GOTO_TABLE, "learner": t.NOOP})
    seen = []
    while info["expert"]["busy"]:
        other = obs["learner"]["task"]  # the learner's reading of the driving expert
        assert other[3] == t.TABLE and 1 <= other[8 + C] <= 4
        assert obs["expert"]["task"][7 + C] == other[8 + C]  # the expert's own reading agrees
        team.codec.encode(*obs["expert"]["task"].tolist())  # a state of the discrete model
        seen.append(int(other[8 + C]))
        obs, _, _, _, info = env.step({"expert": t.NOOP, "learner": t.NOOP})
    assert seen == sorted(seen, reverse=True) and len(set(seen)) >= 3  # counts down as the drive goes on
    assert obs["learner"]["task"][3] == t.TABLE and obs["learner"]["task"][8 + C] == 0


def test_two_robots_reaching_for_the_same_ball_collide_and_it_is_counted():
    env = mujoco_team_v0.parallel_env(config=TaskConfig(n_balls=1))
    t = env.task
    obs, info = env.reset(seed=0)
    both = lambda a: {r: a for r in env.agents}  # noqa: E731
    for a in (t.GOTO_TABLE, t.EXTEND):
        obs, _, _, _, info = env.step(both(a))
        while info["expert"]["busy"] or info["learner"]["busy"]:
            # repeating the action waits: its precondition now fails, so it ends at once as a no-op
            obs, _, _, _, info = env.step(both(a))
    if info["expert"]["collisions_minor"] + info["expert"]["collisions_major"] == 0:  # not yet while extending
        assert env.sim.claims == {"expert": 0, "learner": 0}
        for _ in range(6):
            obs, _, _, _, info = env.step(both(t.CLOSE))
            if info["expert"]["collisions_minor"] + info["expert"]["collisions_major"]:
                break
    assert info["expert"]["robot_contacts"] >= 1
    assert info["expert"]["collisions_minor"] + info["expert"]["collisions_major"] >= 1
    assert info["learner"]["collisions_minor"] == info["expert"]["collisions_minor"]


def test_after_a_major_collision_both_robots_let_go_and_retract():
    """The protective stop: the skills running are abandoned, both grippers open, both arms
    retract (the discrete model's locked arms come free retracted, held balls lost)."""
    from sortenv.task import RETRACTED

    env = mujoco_team_v0.parallel_env(config=TaskConfig(n_balls=1))
    t = env.task
    majors = 0
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        both = lambda a: {r: a for r in env.agents}  # noqa: E731
        obs, _, _, _, info = env.step(both(t.GOTO_TABLE))
        while info["expert"]["busy"] or info["learner"]["busy"]:
            obs, _, _, _, info = env.step(both(t.NOOP))
        obs, _, _, _, info = env.step(both(t.EXTEND))  # both reach for the one ball
        while info["expert"]["collisions_major"] == 0 and (info["expert"]["busy"] or info["learner"]["busy"]):
            obs, _, _, _, info = env.step(both(t.NOOP))
        if info["expert"]["collisions_major"] == 0:
            continue
        majors += 1
        assert info["expert"]["busy"] or info["learner"]["busy"]  # releasing: what they are told is ignored
        while info["expert"]["busy"] or info["learner"]["busy"]:
            obs, _, _, _, info = env.step(both(t.CLOSE))
        for r in env.agents:
            assert obs[r]["task"][1] == RETRACTED and obs[r]["task"][2] == t.NOTHING, obs[r]["task"]
        assert not info["expert"]["robots_in_contact"]
        assert sum(info["expert"]["balls"].values()) == 1  # the ball is still somewhere
    assert majors >= 1


def test_team_task_observation_matches_the_discrete_team_env():
    from sortenv.discrete_team_v0 import parallel_env as discrete

    d = discrete()
    m = mujoco_team_v0.parallel_env()
    assert (m.observation_space("expert")["task"].nvec == d.observation_space("expert").nvec).all()
    assert m.action_space("learner").n == d.action_space("learner").n


def test_invalid_actions_are_clear_errors():
    env = mujoco_team_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="out of range"):
        env.step({"expert": 8, "learner": 0})
    with pytest.raises(ValueError, match="unknown or finished"):
        env.step({"robot3": 0})
    low = mujoco_team_v0.parallel_env(action_mode="low_level")
    low.reset(seed=0)
    with pytest.raises(ValueError, match="not finite"):
        low.step({"expert": np.full(7, np.nan), "learner": np.zeros(7)})
    with pytest.raises(ValueError, match="shape"):
        low.step({"expert": np.zeros(3), "learner": np.zeros(7)})


def test_step_before_reset_is_a_clear_error():
    for mode in ("skills", "low_level"):
        with pytest.raises(RuntimeError, match=r"before reset\(\)"):
            mujoco_team_v0.parallel_env(action_mode=mode).step({"expert": 0, "learner": 0})


@pytest.mark.parametrize("mode", ["skills", "low_level"])
def test_actions_that_are_not_a_dict_of_every_live_agent_are_clear_errors(mode):
    env = mujoco_team_v0.parallel_env(action_mode=mode)
    env.reset(seed=0)
    ok = 0 if mode == "skills" else np.zeros(7)
    for bad in (3, [ok, ok], (ok, ok), "abc"):
        with pytest.raises(TypeError, match=r"a dict \{agent: action\}.*'expert', 'learner'"):
            env.step(bad)
    with pytest.raises(ValueError, match=r"every live agent.*missing \['learner'\]"):
        env.step({"expert": ok})
    with pytest.raises(ValueError, match="unknown or finished"):
        env.step({"expert": ok, "learner": ok, "robot3": ok})


def test_low_level_action_that_is_not_numbers_is_a_clear_error():
    env = mujoco_team_v0.parallel_env(action_mode="low_level")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"'expert'.*7 numbers.*'abc'"):
        env.step({"expert": "abc", "learner": np.zeros(7)})


def _snapshot(env):
    s = env.sim
    return (s.data.qpos.copy(), s.data.ctrl.copy(), s.time, s.steps, {r: (run.action, run.elapsed, run.busy)
                                                                        for r, run in s.runners.items()})


def _same(a, b) -> bool:
    return all(np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y for x, y in zip(a, b))


def test_a_busy_robots_action_is_validated_and_nothing_changes_on_a_bad_one():
    env = mujoco_team_v0.parallel_env()
    t = env.task
    env.reset(seed=0)
    _, _, _, _, info = env.step({"expert": t.GOTO_TABLE, "learner": t.NOOP})
    assert info["expert"]["busy"]
    before = _snapshot(env)
    for bad in (99, float("nan"), "drop", None):
        with pytest.raises(ValueError, match=r"invalid action.*'expert'.*allowed: 0=goto_table"):
            env.step({"expert": bad, "learner": t.NOOP})
        assert _same(before, _snapshot(env))
    # the learner's action is bad: the busy expert's valid one must not have been used either
    with pytest.raises(ValueError, match="'learner'"):
        env.step({"expert": t.NOOP, "learner": 8})
    assert _same(before, _snapshot(env))
    low = mujoco_team_v0.parallel_env(action_mode="low_level")
    low.reset(seed=0)
    before = _snapshot(low)
    with pytest.raises(ValueError, match="not finite"):
        low.step({"expert": np.ones(7), "learner": np.full(7, np.nan)})
    assert _same(before, _snapshot(low))


def test_state_space_is_one_multidiscrete_object_holding_every_state():
    from gymnasium import spaces

    from sortenv.team import TeamModel

    env = mujoco_team_v0.parallel_env(config=TaskConfig(max_steps=40))
    assert env.state_space is env.state_space and isinstance(env.state_space, spaces.MultiDiscrete)
    assert env.state_space.nvec.tolist() == TeamModel(env.config).codec.radices.tolist()
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    while env.agents:
        s = env.state()
        assert env.state_space.contains(s), s
        assert np.array_equal(s, obs["expert"]["task"])  # the expert's noise-free view is the joint state
        obs, *_ = env.step({a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents})


def test_pettingzoo_aec_api_and_state_tests():
    """PettingZoo's own checks on the AEC version (``env()``) and its state test on both versions.
    (``max_cycles_test`` does not apply: the episode limit is ``TaskConfig.max_steps``, not a
    ``max_cycles`` argument.)"""
    from pettingzoo.test import api_test, state_test

    cfg = TaskConfig(max_steps=40)
    api_test(mujoco_team_v0.env(config=cfg), num_cycles=40)
    state_test(mujoco_team_v0.env(config=cfg), mujoco_team_v0.parallel_env(config=cfg), num_cycles=40)
