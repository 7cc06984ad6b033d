"""The discrete team env with asynchronous timing: the ecosystem's checkers, busy robots, and
time and rewards against the semi-Markov model it samples."""

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

from solvers import async_plan as ap
from solvers import ba_dec_mdp as bdm
from sortenv import discrete_team_v0
from sortenv.async_team import AsyncTeamModel
from sortenv.async_team_env import AsyncTeamEnv
from sortenv.task import ActionDurations, TaskConfig

MEASURED = ActionDurations(goto_table=4.412, goto_bin=5.151, extend=0.519, close=0.751, pickup=1.022, drop=1.497,
                           noop=0.5)
CFG = TaskConfig(n_balls=3, durations=MEASURED, hold_interactions=True, max_steps=400)


@pytest.fixture(scope="module")
def model():
    return AsyncTeamModel(CFG, tick=0.25)


@pytest.mark.parametrize("observation", ["fields", "index"])
def test_pettingzoo_tests(model, observation):
    parallel_api_test(discrete_team_v0.parallel_env(CFG, timing="async", model=model, observation=observation),
                      num_cycles=400)
    parallel_seed_test(lambda: discrete_team_v0.parallel_env(CFG, timing="async", model=model, observation=observation))
    api_test(discrete_team_v0.env(CFG, timing="async", model=model, observation=observation), num_cycles=200)


def test_sync_stays_the_default_and_bad_timing_is_refused():
    assert not isinstance(discrete_team_v0.parallel_env(TaskConfig(n_balls=2)), AsyncTeamEnv)
    with pytest.raises(ValueError, match="timing"):
        discrete_team_v0.parallel_env(TaskConfig(n_balls=2), timing="later")


def _random_run(env, seed, rng):
    obs, infos = env.reset(seed=seed)
    while env.agents:
        acts = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}  # masks ignored on purpose
        prev = infos
        obs, rewards, _, _, infos = env.step(acts)
        yield prev, acts, rewards, infos


def test_every_step_is_an_epoch_of_the_model_with_its_time_and_reward(model, rng):
    env = discrete_team_v0.parallel_env(CFG, timing="async", model=model)
    jm = bdm.JointModel(model.team, model.task.weights, collision_cost=0.0, normalise=False)
    steps = 0
    for seed in range(4):
        elapsed = 0.0
        for prev, acts, rewards, infos in _random_run(env, seed, rng):
            x, x2 = prev["expert"]["state"], infos["expert"]["state"]
            aE, aL = np.array([acts["expert"]]), np.array([acts["learner"]])
            ep = model.epochs(np.array([x]), aE, aL, model.team.outcome_prob)
            assert ep.P[0, x2] > 0, (model.describe(x), acts, model.describe(x2))
            lengths = ep.ticks[(ep.col == x2) & (ep.prob > 0)] * model.tick  # the model's lengths of that outcome
            assert np.isclose(lengths, infos["expert"]["epoch_time"]).any()
            want = ap._rewards(model, jm, np.array([x]), aE, aL, ep.ctx, model.team.outcome_prob)[0]
            assert rewards["expert"] == pytest.approx(want)
            elapsed += infos["expert"]["epoch_time"]
            assert infos["expert"]["elapsed_time"] == pytest.approx(elapsed)
            for r, agent in enumerate(("expert", "learner")):
                busy = model.busy[x2] == r
                assert infos[agent]["busy"] == busy
                assert infos[agent]["remaining_time"] == pytest.approx(model.remaining(r)[x2] * model.tick)
                if busy:
                    assert infos[agent]["action_mask"].tolist() == [int(a == model.task.NOOP) for a in range(8)]
            steps += 1
    assert steps > 100


def test_next_states_are_drawn_with_the_model_probabilities(model):
    t = model.task
    F = t.team_fields
    # both at the table, arms out, the expert closing with one tick to go, the learner reaching too
    rows = np.flatnonzero((model.team.fields[:, F["location_E"]] == t.TABLE) & (model.team.fields[:, F["arm_E"]] == 1)
                          & (model.team.fields[:, F["location_L"]] == t.TABLE) & (model.team.fields[:, F["arm_L"]] == 1)
                          & (model.team.fields[:, F["held_E"]] == 0) & (model.team.fields[:, F["held_L"]] == 0)
                          & (model.team.left.sum(axis=1) == 3) & (model.team.lock == 0))
    x = model.index(int(rows[0]), 0, t.CLOSE, 1)
    ep = model.epochs(np.array([x]), np.array([t.NOOP]), np.array([t.CLOSE]), model.team.outcome_prob)
    env = discrete_team_v0.parallel_env(CFG, timing="async", model=model)
    env.reset(seed=0)
    n = 4000
    seen = np.zeros(model.n_states)
    for _ in range(n):
        env.reset(options={"state": x})
        _, _, _, _, infos = env.step({"expert": t.PICKUP, "learner": t.CLOSE})  # the busy expert's action is ignored
        seen[infos["expert"]["state"]] += 1
    p = ep.P.toarray()[0]
    assert set(np.flatnonzero(seen)) <= set(np.flatnonzero(p))
    se = np.sqrt(p * (1 - p) / n)
    assert np.all(np.abs(seen / n - p) <= 4 * se + 1e-9)


def test_mean_task_time_is_the_models_prediction(model):
    """The oracle's joint policy run in the env takes the time the semi-Markov model predicts."""
    orc = ap.async_oracle(model)
    smdp = ap.build_smdp(model, bdm.JointModel(model.team, model.task.weights), model.team.outcome_prob)
    predicted = ap.task_time(model, smdp, orc.policy)
    env = discrete_team_v0.parallel_env(CFG, timing="async", model=model)
    agents = {a: ap.AsyncAgent(model, orc.policy, role=a, joint_actions=True) for a in ("expert", "learner")}
    times = []
    for seed in range(150):
        obs, infos = env.reset(seed=seed)
        while env.agents:
            obs, _, terms, _, infos = env.step({a: agents[a].act(obs[a]) for a in env.agents})
        assert terms["expert"]
        times.append(infos["expert"]["elapsed_time"])
    assert np.mean(times) == pytest.approx(predicted, abs=4 * np.std(times) / np.sqrt(len(times)))
