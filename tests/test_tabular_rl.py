"""Tabular Q-learning over the batched envs (solvers.tabular_rl): it finds the expert's policy on
a small table, repeats exactly under a seed, and its batched evaluation is the single env's."""

import numpy as np
import pytest

from solvers.agents import ExpertAgent
from solvers.baselines import evaluate_agent_runs, summarise_runs
from solvers.envs import LearnerRoleEnv
from solvers.tabular_rl import QLearning, batched_runs, greedy_actions, q_learning, steps_to_reach
from solvers.vector_envs import LearnerRoleVectorEnv
from sortenv.discrete_solo import BallSortEnv
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig
from sortenv.team import TeamModel
from sortenv.vector import BallSortVectorEnv

SMALL = TaskConfig(n_balls=2)
SEEDS = list(range(100, 140))


@pytest.fixture(scope="module")
def solo():
    return SoloModel(SMALL)


def test_batched_runs_are_the_single_env_runs(solo):
    expert = ExpertAgent(solo)
    batched = batched_runs(BallSortVectorEnv(len(SEEDS), SMALL, model=solo), lambda o, s, m: expert.act_many(o), SEEDS)
    assert batched == evaluate_agent_runs(BallSortEnv(SMALL, model=solo), expert, SEEDS)
    cfg = TaskConfig(n_balls=3)
    team, expert3 = TeamModel(cfg), ExpertAgent(cfg)
    noop = team.task.NOOP
    got = batched_runs(LearnerRoleVectorEnv(8, cfg, model=team, expert=expert3), lambda o, s, m: np.full(len(o), noop),
                       SEEDS[:8])
    idle = type("Idle", (), {"act": lambda self, obs: noop})()
    assert got == evaluate_agent_runs(LearnerRoleEnv(cfg, model=team, expert=expert3), idle, SEEDS[:8])


def test_q_learning_reaches_the_expert_on_a_small_table(solo):
    expert = ExpertAgent(solo)
    ev = BallSortVectorEnv(len(SEEDS), SMALL, model=solo)
    target = summarise_runs(batched_runs(ev, lambda o, s, m: expert.act_many(o), SEEDS))

    def evaluate(Q):
        return summarise_runs(batched_runs(ev, lambda o, s, m: greedy_actions(Q, s, m), SEEDS))

    res = q_learning(BallSortVectorEnv(64, SMALL, model=solo), steps=150_000, rng=np.random.default_rng(0),
                     hyper=QLearning(epsilon_steps=30_000), evaluate=evaluate, eval_at=[1_000, 50_000])
    assert res.curve[0]["time_mean"] > target["time_mean"]  # it starts worse than the expert...
    assert steps_to_reach(res.curve, target, n_balls=2) is not None  # ...and reaches it
    start_values = res.Q[solo.start, solo.valid[solo.start]].max()
    assert start_values == pytest.approx(expert.values[solo.start], rel=0.05)  # and its values are the optimal ones


def test_q_learning_repeats_under_a_seed(solo):
    runs = [q_learning(BallSortVectorEnv(16, SMALL, model=solo), steps=5_000, rng=np.random.default_rng(3)) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].Q, runs[1].Q)
    assert runs[0].steps == runs[1].steps >= 5_000


def test_steps_to_reach_criterion():
    target = {"time_mean": 100.0, "correct_mean": 4.0}
    curve = [{"steps": 10, "time_mean": 101.0, "correct_mean": 4.0, "finished": 5, "episodes": 5},
             {"steps": 20, "time_mean": 100.0, "correct_mean": 4.0, "finished": 4, "episodes": 5},
             {"steps": 30, "time_mean": 100.0, "correct_mean": 4.0, "finished": 5, "episodes": 5}]
    assert steps_to_reach(curve, target, n_balls=4) == 30
    assert steps_to_reach(curve, target, tolerance=0.01, n_balls=4) == 10
    assert steps_to_reach(curve[:2], target, n_balls=4) is None


def test_bad_input(solo):
    with pytest.raises(ValueError, match="next-step"):
        q_learning(BallSortVectorEnv(2, SMALL, model=solo, autoreset_mode="SameStep"), steps=10, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="alpha_power"):
        QLearning(alpha_power=0.3)
    with pytest.raises(ValueError, match="one seed per sub-env"):
        batched_runs(BallSortVectorEnv(2, SMALL, model=solo), lambda o, s, m: np.zeros(2, int), [1, 2, 3])


def test_q_learning_stops_when_asked(solo):
    ev = BallSortVectorEnv(4, SMALL, model=solo)

    def evaluate(Q):
        return summarise_runs(batched_runs(ev, lambda o, s, m: greedy_actions(Q, s, m), SEEDS[:4]))

    res = q_learning(BallSortVectorEnv(8, SMALL, model=solo), steps=100_000, rng=np.random.default_rng(0),
                     evaluate=evaluate, eval_at=[100, 1_000, 2_000], stop=lambda curve: len(curve) == 2)
    assert len(res.curve) == 2 and res.steps < 2_000


def test_initial_values_are_kept_where_nothing_was_learned(solo):
    res = q_learning(BallSortVectorEnv(4, SMALL, model=solo), steps=200, rng=np.random.default_rng(0),
                     hyper=QLearning(initial_q=7.5))
    assert np.all(res.Q[res.visits == 0] == 7.5) and np.any(res.Q[res.visits > 0] != 7.5)


def test_iqm_intervals_repeat_under_a_seed_and_leave_numpy_alone():
    """rliable's bootstrap reads numpy's global random state, not the one it is given: the interval
    is made reproducible here (the same values and seed, the same bounds) and the global state kept."""
    from solvers.tabular_rl import iqm_interval

    v = np.random.default_rng(0).random((5, 12)) * 100
    before = np.random.get_state()[1].copy()
    a, b = iqm_interval(v, reps=200, seed=3), iqm_interval(v, reps=200, seed=3)
    assert a == b and iqm_interval(v, reps=200, seed=4) != a
    assert np.array_equal(np.random.get_state()[1], before)
    assert all(lo <= m <= hi for lo, m, hi in zip(a["low"], a["iqm"], a["high"]))
    assert len(iqm_interval(v[:, 0], reps=50, seed=0)["iqm"]) == 1


def test_a_run_has_converged_once_its_last_points_all_reach_the_target():
    from solvers.tabular_rl import converged

    target = {"time_mean": 100.0, "correct_mean": 12.0}
    hit = {"steps": 1, "time_mean": 99.0, "correct_mean": 12.0, "finished": 10, "episodes": 10}
    miss = dict(hit, time_mean=120.0)
    kw = dict(target=target, patience=2, tolerance=0.0, n_balls=12)
    assert converged([miss, hit, hit], **kw) and not converged([hit, miss, hit], **kw)
    assert not converged([hit], **kw) and not converged([hit, hit], **(kw | {"patience": 0}))
