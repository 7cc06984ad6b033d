"""The expert agent in both discrete envs, demonstration recording, noise, and the file format."""

import json
import os

import numpy as np
import pytest

from solvers.agents import ExpertAgent
from solvers.demos import VERSION, DemoNoise, Demonstrations, record_demonstration
from sortenv.discrete_solo import BallSortEnv
from sortenv.discrete_team_v0 import TeamEnv
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig


@pytest.fixture(scope="module")
def agent():
    return ExpertAgent()


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_expert_sorts_every_ball(agent, seed):
    env = BallSortEnv(model=agent.model)
    obs, info = env.reset(seed=seed)
    for _ in range(env.config.max_steps):
        obs, _, term, trunc, info = env.step(agent.act(obs))
        if term or trunc:
            break
    assert term and info["sorted_correctly"] == env.config.n_balls and info["sorted_wrongly"] == 0


def test_expert_on_index_observations_and_three_colors():
    cfg = TaskConfig(n_balls=6, colors=("red", "green", "blue"))
    agent = ExpertAgent(cfg)
    env = BallSortEnv(cfg, observation="index")
    obs, _ = env.reset(seed=4)
    for _ in range(cfg.max_steps):
        obs, _, term, trunc, info = env.step(agent.act(obs))
        if term or trunc:
            break
    assert term and info["sorted_correctly"] == 6
    assert agent.policy.shape == agent.values.shape == (agent.model.n_states,)
    assert agent.act(agent.model.start) == agent.policy[agent.model.start]


def test_expert_in_team_env_noop_when_done_or_locked(agent):
    env = TeamEnv()
    obs, _ = env.reset(seed=0)
    t = agent.task
    for _ in range(400):
        obs, _, term, trunc, info = env.step({"expert": agent.act(obs["expert"]), "learner": t.NOOP})
        if term["expert"] or trunc["expert"]:
            break
    assert info["expert"]["sorted_correctly"] == env.config.n_balls
    C = t.n_colors
    own_done = np.array([1, 0, 0, 0, 0, 0] + [0] * C + [0, 0, 0])  # at the table, table and own hand empty
    assert agent.act(own_done) == t.NOOP
    locked = np.array([1, 1, 0, 1, 1, 0] + [3] * C + [2, 0, 0])
    assert agent.act(locked) == t.NOOP
    unlocked = locked.copy()
    unlocked[6 + C] = 0
    s = agent.model.codec.encode(1, 1, 0, *([3] * C), 0)
    assert agent.act(unlocked) == agent.policy[s] == t.CLOSE
    with pytest.raises(ValueError, match="fields"):
        agent.act(np.zeros(4, dtype=int))


def test_expert_weights_by_name_change_the_policy():
    swapped = {"RedInRed": -10, "GreenInGreen": 10, "RedInGreen": 10, "GreenInRed": -10, "ActionPenalty": -1}
    a = ExpertAgent(SoloModel(), weights=swapped)
    env = BallSortEnv(model=a.model)
    obs, info = env.reset(seed=0)
    for _ in range(500):
        obs, _, term, trunc, info = env.step(a.act(obs))
        if term or trunc:
            break
    assert term and info["sorted_correctly"] == 6 and info["sorted_wrongly"] == 6


def test_record_matches_the_env_and_repeats(agent):
    env = BallSortEnv(model=agent.model)
    d = record_demonstration(env, agent, seed=9, n_episodes=2)
    assert d.n_episodes == 2 and d.terminated.all()
    assert d.states[0] == agent.model.start == d.states[d.episode_starts[1]]
    assert np.array_equal(d.actions, agent.policy[d.states])
    assert np.array_equal(d.states, d.true_states) and np.array_equal(d.actions, d.true_actions)
    assert agent.model.terminal[d.final_states].all()
    np.testing.assert_allclose(d.rewards, agent.model.reward()[d.states, d.actions])
    # consecutive states follow the dynamics
    P = agent.model.P
    S = agent.model.n_states
    for e in range(2):
        lo, hi = d.episode_starts[e], d.episode_starts[e + 1]
        nxt = np.r_[d.states[lo + 1:hi], d.final_states[e]]
        assert np.all(np.asarray(P[d.actions[lo:hi] * S + d.states[lo:hi], nxt]).ravel() > 0)
    again = record_demonstration(env, agent, seed=9, n_episodes=2)
    assert np.array_equal(again.states, d.states)
    assert d.subset(1).n_episodes == 1 and len(d.subset(1)) == d.episode_starts[1]


def test_noise_model_rates_and_validity(agent, rng):
    m = agent.model
    states = np.full(4000, m.start)
    actions = np.zeros(4000, dtype=np.int64)
    s, a = DemoNoise(p_state=0.1, p_action=0.2).apply(m, states, actions, rng)
    assert abs((s != states).mean() - 0.1) < 0.02 and abs((a != actions).mean() - 0.2) < 0.02
    assert np.all((s >= 0) & (s < m.n_states)) and np.all((a >= 0) & (a < m.n_actions))
    s1, a1 = DemoNoise(p_state=1.0, p_action=1.0).apply(m, states[:50], actions[:50], rng)
    assert np.all(s1 != m.start) and np.all(a1 != 0)
    # a misread differs in exactly one field
    assert np.all((m.codec.table[s1] != m.codec.table[m.start]).sum(axis=1) == 1)
    with pytest.raises(ValueError, match="p_state"):
        DemoNoise(p_state=1.5)
    env = BallSortEnv(model=m)
    d = record_demonstration(env, agent, seed=2, noise=DemoNoise(0.3, 0.3))
    assert (d.states != d.true_states).any() and (d.actions != d.true_actions).any()
    assert d.noise == {"p_state": 0.3, "p_action": 0.3}


def test_save_load_round_trip(agent, tmp_path):
    env = BallSortEnv(model=agent.model)
    d = record_demonstration(env, agent, seed=1, n_episodes=2, noise=DemoNoise(0.05, 0.05))
    path = tmp_path / "demo.npz"
    d.save(path)
    assert sorted(os.listdir(tmp_path)) == ["demo.npz"]  # no temporary file left behind
    e = Demonstrations.load(path)
    for k in ("states", "actions", "true_states", "true_actions", "rewards", "episode_starts", "final_states",
              "terminated"):
        assert np.array_equal(getattr(e, k), getattr(d, k)), k
    assert (e.n_states, e.n_actions, e.seed, e.noise) == (d.n_states, d.n_actions, 1, d.noise)
    assert e.config == json.loads(json.dumps(d.config))
    with np.load(path, allow_pickle=False) as z:
        assert int(z["version"]) == VERSION


def _rewrite(path, out, **changes):
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files}
    data.update(changes)
    for k in [k for k, v in changes.items() if v is None]:
        del data[k]
    with open(out, "wb") as fh:
        np.savez(fh, **data)


def test_load_rejects_bad_files(agent, tmp_path):
    d = record_demonstration(BallSortEnv(model=agent.model), agent, seed=0)
    good = tmp_path / "good.npz"
    d.save(good)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="bad.npz: the demonstrations file is not an .npz"):
        Demonstrations.load(bad)
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError):
        Demonstrations.load(trunc)
    cases = {
        "version": ({"version": np.array(VERSION + 1)}, "version"),
        "format": ({"format": np.array("something-else")}, "format is 'something-else', expected 'ballsort-demonstrations'"),
        "missing": ({"actions": None}, "field 'actions' is missing"),
        "range": ({"states": d.states + d.n_states}, "outside"),
        "dtype": ({"actions": d.actions.astype(float)}, "dtype"),
        "offsets": ({"episode_starts": np.array([0, 3])}, "episode_starts"),
        "meta": ({"meta": np.array("{not json")}, "meta"),
        "pickle": ({"states": np.array([object()], dtype=object)}, "pickle"),
    }
    for name, (changes, msg) in cases.items():
        out = tmp_path / f"{name}.npz"
        _rewrite(good, out, **changes)
        with pytest.raises(ValueError, match=msg):
            Demonstrations.load(out)
