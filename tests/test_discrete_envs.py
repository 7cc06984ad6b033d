"""BallSort-v0 and the two-robot discrete env against the ecosystem's own checkers, seeds,
invalid input, ball conservation and rendering."""

import importlib.metadata
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from pettingzoo.test import parallel_api_test, parallel_seed_test

import sortenv  # noqa: F401  (registers the ids)
from sortenv import discrete_team_v0
from sortenv.discrete_solo import BallSortEnv
from sortenv.task import TaskConfig
from sortenv.team import TeamModel

SMALL = TaskConfig(n_balls=4)


@pytest.fixture(scope="module")
def small_team():
    return TeamModel(SMALL)


@pytest.mark.parametrize("observation", ["fields", "index"])
def test_gymnasium_env_checker(observation):
    env = gym.make("BallSort-v0", observation=observation)
    check_env(env.unwrapped)
    check_env(env)


@pytest.mark.parametrize("observation", ["fields", "index"])
def test_pettingzoo_parallel_api_and_seed_tests(observation, small_team):
    parallel_api_test(discrete_team_v0.parallel_env(SMALL, observation=observation, model=small_team),
                      num_cycles=500)
    parallel_seed_test(lambda: discrete_team_v0.parallel_env(SMALL, observation=observation, model=small_team))


def test_aec_version_runs(small_team):
    env = discrete_team_v0.env(SMALL, model=small_team)
    env.reset(seed=0)
    for _agent in env.agent_iter(max_iter=50):
        obs, rew, term, trunc, info = env.last()
        env.step(None if term or trunc else int(np.flatnonzero(info["action_mask"])[0]))


def _solo_rollout(env, seed, n_steps):
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    traj = [info["state"]]
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(int(rng.integers(env.action_space.n)))
        traj.append((info["state"], r))
        if term or trunc:
            traj.append("reset")
            obs, info = env.reset()
    return traj


def _team_rollout(env, seed, n_steps):
    rng = np.random.default_rng(seed)
    obs, infos = env.reset(seed=seed)
    traj = [infos["expert"]["state"]]
    for _ in range(n_steps):
        a = rng.integers(env.action_space("expert").n, size=2)
        obs, rew, term, trunc, infos = env.step({"expert": int(a[0]), "learner": int(a[1])})
        traj.append((infos["expert"]["state"], rew["expert"], infos["expert"]["collision"]))
        if not env.agents:
            traj.append("reset")
            obs, infos = env.reset()
    return traj


def test_same_seed_same_trajectory_100_episodes(small_team):
    solo_a, solo_b = BallSortEnv(), BallSortEnv()
    team_a = discrete_team_v0.parallel_env(SMALL, model=small_team)
    team_b = discrete_team_v0.parallel_env(SMALL, model=small_team)
    for seed in range(100):
        assert _solo_rollout(solo_a, seed, 60) == _solo_rollout(solo_b, seed, 60)
        assert _team_rollout(team_a, seed, 60) == _team_rollout(team_b, seed, 60)
    assert _solo_rollout(solo_a, 1, 200) != _solo_rollout(solo_a, 2, 200)


@pytest.mark.parametrize("bad", [8, -1, 2.5, float("nan"), "extend", None, np.array([1, 2])])
def test_invalid_solo_action_is_a_clear_error(bad):
    env = BallSortEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="allowed: 0=goto_table, 1=goto_bin_red"):
        env.step(bad)


@pytest.mark.parametrize("bad", [8, -1, 2.5, float("nan"), "extend", None])
@pytest.mark.parametrize("agent", ["expert", "learner"])
def test_invalid_team_action_names_the_agent(bad, agent, small_team):
    env = discrete_team_v0.parallel_env(SMALL, model=small_team)
    env.reset(seed=0)
    actions = {"expert": 7, "learner": 7}
    actions[agent] = bad
    with pytest.raises(ValueError, match=rf"agent '{agent}'.*allowed: 0=goto_table"):
        env.step(actions)


def test_missing_or_unknown_agent_is_a_clear_error(small_team):
    env = discrete_team_v0.parallel_env(SMALL, model=small_team)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"no action for agent 'learner'.*allowed actions: 0=goto_table"):
        env.step({"expert": 0})
    with pytest.raises(ValueError, match=r"unknown agents \['robot3'\]"):
        env.step({"expert": 0, "learner": 0, "robot3": 1})


def _check_team_conservation(infos, n_balls):
    b = infos["expert"]["balls"]
    assert b["table"] + b["hands"] + b["bins"] + b["floor"] == n_balls, b
    assert infos["learner"]["balls"] == b


def test_ball_conservation_after_long_random_play():
    env = discrete_team_v0.parallel_env()
    rng = np.random.default_rng(0)
    obs, infos = env.reset(seed=0)
    seen = set()
    for _ in range(20000):
        a = rng.integers(8, size=2)
        obs, rew, term, trunc, infos = env.step({"expert": int(a[0]), "learner": int(a[1])})
        _check_team_conservation(infos, 12)
        seen.add(infos["expert"]["collision"])
        if not env.agents:
            obs, infos = env.reset()
    assert seen == {"none", "minor", "major"}
    solo = BallSortEnv()
    _, info = solo.reset(seed=0)
    for _ in range(20000):
        _, _, term, trunc, info = solo.step(int(rng.integers(8)))
        m = solo.model
        s = info["state"]
        assert m.left[s].sum() + (m.held[s] > 0) + info["sorted_correctly"] + info["sorted_wrongly"] == 12
        if term or trunc:
            _, info = solo.reset()


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 7), st.integers(0, 7)), min_size=1, max_size=300),
       st.integers(0, 2**31 - 1))
def test_random_action_sequences_never_raise(actions, seed):
    env = discrete_team_v0.parallel_env(SMALL, model=_HYP_MODEL)
    obs, infos = env.reset(seed=seed)
    for aE, aL in actions:
        for agent, _a in (("expert", aE), ("learner", aL)):
            assert env.observation_space(agent).contains(obs[agent])
        obs, rew, term, trunc, infos = env.step({"expert": aE, "learner": aL})
        _check_team_conservation(infos, 4)
        if not env.agents:
            obs, infos = env.reset()


_HYP_MODEL = TeamModel(SMALL)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 7), min_size=1, max_size=300), st.integers(0, 2**31 - 1))
def test_random_solo_action_sequences_never_raise(actions, seed):
    env = BallSortEnv(SMALL)
    obs, info = env.reset(seed=seed)
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        assert env.observation_space.contains(obs) and np.isfinite(r)
        m, s = env.model, info["state"]
        assert m.left[s].sum() + (m.held[s] > 0) + info["sorted_correctly"] + info["sorted_wrongly"] == 4
        if term or trunc:
            obs, info = env.reset()


def test_locked_arms_allow_only_noop(small_team):
    t = small_team.task
    env = discrete_team_v0.parallel_env(SMALL, model=small_team)
    env.reset(seed=0)
    s = int(np.flatnonzero((small_team.lock == small_team.config.lock_steps) & (small_team.left.sum(1) > 0))[0])
    obs, infos = env.reset(options={"state": s})
    for agent in ("expert", "learner"):
        assert infos[agent]["action_mask"].tolist() == [0] * t.NOOP + [1]
    for _ in range(small_team.config.lock_steps):
        obs, *_ , infos = env.step({"expert": t.CLOSE, "learner": t.EXTEND})
    assert not small_team.locked[infos["expert"]["state"]]


def test_truncates_at_the_step_limit():
    env = BallSortEnv(TaskConfig(max_steps=7))
    env.reset(seed=0)
    flags = [env.step(7)[2:4] for _ in range(7)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_render_modes():
    env = BallSortEnv(render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    colors = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert (220, 40, 40) in colors and (40, 170, 60) in colors  # red and green balls drawn
    text = BallSortEnv(render_mode="ansi")
    text.reset(seed=0)
    assert "table: 6 red, 6 green" in text.render()
    team = discrete_team_v0.parallel_env(render_mode="ansi")
    team.reset(seed=0)
    assert "expert: at home" in team.render() and "learner: at home" in team.render()


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="observation='pixels'.*'fields' or 'index'"):
        BallSortEnv(observation="pixels")
    with pytest.raises(ValueError, match="render_mode='pixels'.*'human', 'ansi', 'rgb_array'"):
        BallSortEnv(render_mode="pixels")
    with pytest.raises(ValueError, match="config must be a TaskConfig"):
        discrete_team_v0.parallel_env({"n_balls": 3})


def _installed() -> bool:
    try:
        importlib.metadata.distribution("ballsort")
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


def _fresh(code: str) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter whose working directory is outside the checkout."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=os.path.expanduser("~"),
                          timeout=120)


@pytest.mark.skipif(not _installed(), reason="needs the ballsort package installed (pip install .), as CI does")
def test_gymnasium_make_with_the_module_prefix_needs_no_import():
    out = _fresh("import sys, gymnasium; env = gymnasium.make('sortenv:BallSort-v0'); obs, _ = env.reset(seed=0); "
                 "print(obs.tolist(), 'mujoco' in sys.modules)")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[0, 0, 0, 6, 6, 0] False"


@pytest.mark.skipif(not _installed(), reason="needs the ballsort package installed (pip install .), as CI does")
def test_import_sortenv_registers_and_nothing_registers_at_start_up():
    out = _fresh("import gymnasium, sortenv; print(gymnasium.make('BallSort-v0').reset(seed=0)[0].tolist())")
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[0, 0, 0, 6, 6, 0]"
    # without `import sortenv` or the prefix the id is unknown: no start-up hook registers it behind the user's back
    out = _fresh("import gymnasium; gymnasium.make('BallSort-v0')")
    assert out.returncode != 0 and "NameNotFound" in out.stderr


@pytest.mark.skipif(not _installed(), reason="needs the ballsort package installed (pip install .), as CI does")
def test_installing_the_wheel_adds_nothing_to_interpreter_start_up():
    files = importlib.metadata.distribution("ballsort").files or []
    pth = [str(f) for f in files if str(f).endswith(".pth")]
    assert pth == [], f"the wheel installs start-up hooks {pth}: every Python start would run them"
    assert importlib.metadata.entry_points(group="gymnasium.envs").select(name="ballsort") == ()
    out = subprocess.run([sys.executable, "-X", "importtime", "-c", "pass"], capture_output=True, text=True,
                         cwd=os.path.expanduser("~"), timeout=60)
    imported = [line.rsplit("|", 1)[-1].strip() for line in out.stderr.splitlines() if "|" in line]
    ours = [m for m in imported if m.split(".")[0] in ("sortenv", "solvers", "gymnasium", "_ballsort_gym_plugin")]
    assert ours == [], f"`python -c pass` imports {ours}"


@pytest.mark.skipif(not _installed(), reason="needs the ballsort package installed (pip install .), as CI does")
def test_installed_package_works_outside_the_checkout_with_its_assets():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    code = ("import gymnasium, sortenv; env = gymnasium.make('BallSortMujoco-v0'); env.reset(seed=0); "
            "print(sortenv.__file__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=os.path.expanduser("~"),
                         check=True, timeout=300)
    where = out.stdout.strip().splitlines()[-1]
    assert not where.startswith(root), f"imported the checkout ({where}), not the installed package"


def test_action_masks_method_matches_info():
    env = BallSortEnv()
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        assert env.action_masks().tolist() == info["action_mask"].astype(bool).tolist()
        _, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(info["action_mask"]))))
        if term or trunc:
            _, info = env.reset()
