"""The single-agent view of a PettingZoo parallel env and BallSortTeam-v0 (issue: RL baselines)."""

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

import sortenv  # noqa: F401 - registers the ids
from solvers.agents import ExpertAgent
from solvers.envs import ENTRY_POINT, LearnerRoleEnv
from solvers.evaluate import run_team
from sortenv import discrete_team_v0
from sortenv.single_agent import ActionMaskFromInfo, OneHotObservation, SingleAgentView
from sortenv.task import TaskConfig
from sortenv.team import TeamModel

SMALL = TaskConfig(n_balls=4)
@pytest.fixture(scope="module", autouse=True)
def team_id_from_the_solver_layer():
    """``BallSortTeam-v0``'s env is :class:`solvers.envs.LearnerRoleEnv` (moved out of sortenv)."""
    assert gym.spec("BallSortTeam-v0").entry_point == ENTRY_POINT  # registered by string: nothing imported


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def small_team():
    return TeamModel(SMALL)


@pytest.fixture(scope="module")
def small_expert():
    return ExpertAgent(SMALL)


@pytest.mark.parametrize("env_id", ["BallSort-v0", "BallSortTeam-v0"])
@pytest.mark.parametrize("onehot", [False, True])
def test_sb3_check_env_passes_without_warnings(env_id, onehot):
    env = gym.make(env_id)
    if onehot:
        env = OneHotObservation(env)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)  # raises on any API violation
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_team_env_spaces_and_info_are_the_learners(small_team, small_expert):
    env = LearnerRoleEnv(SMALL, model=small_team, expert=small_expert)
    penv = env.parallel_env
    assert env.observation_space is penv.observation_space("learner")
    assert env.action_space is penv.action_space("learner")
    obs, info = env.reset(seed=3)
    assert obs.shape == (11,) and env.observation_space.contains(obs)
    # the learner's observation: own fields first (the learner is at home, the expert too at the start)
    np.testing.assert_array_equal(obs[6:8], SMALL.counts)
    for key in ("action_mask", "collision", "sorted_correctly", "elapsed_time", "balls", "state"):
        assert key in info
    np.testing.assert_array_equal(env.action_masks(), info["action_mask"].astype(bool))
    assert env.action_masks().dtype == bool
    # while the arms are locked only noop is allowed, and the mask says so
    locked = int(np.flatnonzero(small_team.locked)[0])
    _, info = env.reset(options={"state": locked})
    assert env.action_masks().tolist() == [a == env.unwrapped.parallel_env.task.NOOP for a in range(env.action_space.n)]


def test_the_expert_inside_is_the_true_expert(small_team, small_expert):
    env = gym.make("BallSortTeam-v0", config=SMALL, model=small_team)
    inner = env.unwrapped
    assert type(inner.expert) is ExpertAgent
    np.testing.assert_array_equal(inner.expert.weights, SMALL.weights)
    np.testing.assert_array_equal(inner.expert.policy, small_expert.policy)
    # every expert action taken inside is the true expert's action for the expert's own observation
    rng = np.random.default_rng(1)
    obs, info = env.reset(seed=7)
    n = 0
    done = False
    while not done:
        s = info["state"]
        legal = np.flatnonzero(info["action_mask"])
        obs, _, term, trunc, info = env.step(int(rng.choice(legal)))
        expert_obs = small_team.codec.table[s]  # joint fields are the expert's per-agent observation
        assert info["joint_action"]["expert"] == small_expert.act(expert_obs)
        n += 1
        done = term or trunc
    assert n > 5
    # a fake expert cannot be slipped in
    with pytest.raises(ValueError, match="true expert"):
        LearnerRoleEnv(SMALL, model=small_team, expert=ExpertAgent(SMALL, weights=-np.asarray(SMALL.weights)))


def test_view_replays_run_team_exactly(small_team, small_expert):
    """The view with the true expert gives the same runs as solvers.evaluate.run_team."""
    naive = ExpertAgent(SMALL)  # the learner plays the solo policy: it collides, so the runs are varied
    env = LearnerRoleEnv(SMALL, model=small_team, expert=small_expert)
    times = set()
    for seed in range(6):
        ref = run_team(discrete_team_v0.parallel_env(SMALL, model=small_team), small_expert, naive, seed=seed)
        obs, info = env.reset(seed=seed)
        steps, ret, term, trunc = 0, 0.0, False, False
        while not (term or trunc):
            obs, r, term, trunc, info = env.step(naive.act(obs))
            steps += 1
            ret += r
        got = (info["sorted_correctly"], info["sorted_wrongly"], info["elapsed_time"], steps,
               info["collisions_minor"], info["collisions_major"], bool(term))
        want = (ref["sorted_correctly"], ref["sorted_wrongly"], ref["time"], ref["steps"],
                ref["collisions_minor"], ref["collisions_major"], ref["finished"])
        assert got == want
        times.add(ref["time"])
    assert len(times) > 1  # the seeds matter


def test_reset_with_a_seed_repeats(small_team, small_expert):
    env = LearnerRoleEnv(SMALL, model=small_team, expert=small_expert)

    def roll(seed):
        obs, info = env.reset(seed=seed)
        trace = [obs.tolist()]
        for _ in range(40):
            obs, r, term, trunc, info = env.step(3 if info["action_mask"][3] else 0)  # extend or go to the table
            trace.append((obs.tolist(), r))
            if term or trunc:
                break
        return trace

    assert roll(5) == roll(5)


def test_view_other_role_and_validation(small_team, small_expert):
    penv = discrete_team_v0.parallel_env(SMALL, model=small_team)
    # the expert's role trained, the learner a plain callable that always waits
    noop = penv.task.NOOP
    env = SingleAgentView(penv, agent="expert", others={"learner": lambda obs: noop})
    obs, info = env.reset(seed=0)
    total, done, steps = 0.0, False, 0
    while not done:
        obs, r, term, trunc, info = env.step(small_expert.act(obs))
        assert info["joint_action"]["learner"] == noop
        total += r
        steps += 1
        done = term or trunc
    assert term and info["sorted_correctly"] == SMALL.n_balls
    with pytest.raises(ValueError, match="not an agent"):
        SingleAgentView(penv, agent="robot", others={})
    with pytest.raises(ValueError, match="missing"):
        SingleAgentView(penv, agent="learner", others={})
    with pytest.raises(ValueError, match="act\\(observation\\)"):
        SingleAgentView(penv, agent="learner", others={"expert": 3})
    env = SingleAgentView(penv, agent="learner", others={"expert": small_expert})
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_onehot_encodes_each_field():
    env = OneHotObservation(gym.make("BallSortTeam-v0"))
    nvec = env.unwrapped.observation_space.nvec
    assert env.observation_space.shape == (int(nvec.sum()),) and env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    for _ in range(20):
        obs, *_ = env.step(int(env.action_space.sample()))
        assert env.observation_space.contains(obs)
        parts = np.split(obs, np.cumsum(nvec)[:-1])
        assert all(p.sum() == 1 for p in parts)
        decoded = [int(np.argmax(p)) for p in parts]
        np.testing.assert_array_equal(decoded, env.unwrapped._obs["learner"])
    with pytest.raises(ValueError, match="Box"):
        OneHotObservation(gym.make("CartPole-v1"))


def test_action_mask_from_info_on_the_solo_env():
    env = ActionMaskFromInfo(gym.make("BallSort-v0"))
    with pytest.raises(RuntimeError, match="reset"):
        env.action_masks()
    _, info = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        m = env.action_masks()
        np.testing.assert_array_equal(m, info["action_mask"].astype(bool))
        _, _, term, trunc, info = env.step(int(rng.choice(np.flatnonzero(m))))
        if term or trunc:
            break


def test_adapter_works_for_a_pettingzoo_env_outside_the_suite():
    """Rock-paper-scissors against an opponent who always plays rock: PPO learns paper."""
    from pettingzoo.classic import rps_v2
    from stable_baselines3 import PPO

    penv = rps_v2.parallel_env(max_cycles=10)
    env = SingleAgentView(penv, agent="player_0", others={"player_1": lambda obs: 0})  # 0 = rock
    with pytest.raises(RuntimeError, match="action_mask"):
        env.reset(seed=0)
        env.action_masks()
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, seed=0, verbose=0, device="cpu")
    model.learn(2_048)
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert int(action) == 1  # paper beats rock


def test_make_stays_light():
    code = ("import sys, gymnasium as gym, sortenv; gym.spec('BallSortTeam-v0'); "  # import sortenv registers
            "heavy = [m for m in ('solvers', 'torch', 'stable_baselines3', 'mujoco') if m in sys.modules]; "
            "assert not heavy, heavy; "
            "env = gym.make('BallSortTeam-v0'); "
            "heavy = [m for m in ('torch', 'stable_baselines3', 'mujoco') if m in sys.modules]; assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)
