"""Habit reading (solvers.habits): a posterior over the teammate's policy in joint states, IRL its prior."""

import numpy as np
import pytest

from solvers import ba_dec_mdp as bdm
from solvers.agents import ExpertAgent
from solvers.habits import (
    CLASS_FIELDS,
    HabitModel,
    HabitReading,
    habit_classes,
    habit_reading,
    read_habits,
    watch_at_table,
)
from solvers.teammates import habit_policy, teammate
from sortenv.discrete_team_v0 import parallel_env
from sortenv.task import TaskConfig
from sortenv.team import TeamModel


@pytest.fixture(scope="module")
def arm_out():
    """``(team, irl, truth)``: the arm_out teammate's 4-ball table, its preferences' joint policy (what IRL
    predicts when it recovers the weights) and its true policy, the habit applied."""
    team = TeamModel(teammate("arm_out").config(TaskConfig(n_balls=4)))
    irl = bdm.expert_joint_policy(team, ExpertAgent(team.config).policy)
    return team, irl, habit_policy(team, "arm_out", irl)


def _table_states(team, rng, n):
    return rng.choice(np.flatnonzero(team.interaction & ~team.locked & ~team.terminal), size=n)


def test_classes_keep_the_irl_action_and_the_fields_of_the_habit(arm_out):
    team, irl, truth = arm_out
    classes, keys = habit_classes(team, irl)
    assert classes.shape == (team.n_states,) and keys.shape[1] == len(CLASS_FIELDS) + 1
    assert np.array_equal(keys[classes, -1], irl)  # one IRL action per class: the prior's mode
    changed = truth != irl
    # the habit is a function of the class: every state of a class it touches changes the same way
    for k in np.unique(classes[changed]):
        assert np.unique(truth[classes == k]).size == 1
    assert len(keys) < team.n_states / 10  # classes pool states (the ball counts are not in them)


def test_the_habit_model_recovers_a_known_habit_from_synthetic_observations(arm_out, rng):
    team, irl, truth = arm_out
    assert (truth != irl).any()
    model = HabitModel.of(team, irl)
    assert np.array_equal(model.policy(), irl)  # no observation yet: the prior, IRL's policy
    s = _table_states(team, rng, 3000)
    model.observe(s, truth[s])
    assert np.array_equal(model.policy(), truth)  # every joint state, also the many never observed
    assert all(d["predicted"] == "noop" or d["predicted"] == "extend" for d in model.departures(team.task.actions))


def test_an_override_needs_more_evidence_than_the_prior(arm_out, rng):
    team, irl, truth = arm_out
    s = np.flatnonzero(truth != irl)[:1]
    weak = HabitModel.of(team, irl, trust=5.0, other=0.5)
    weak.observe(np.repeat(s, 4), np.repeat(truth[s], 4))  # 4 + 0.5 < 5: not enough yet
    assert np.array_equal(weak.policy(), irl)
    weak.observe(s, truth[s])  # the fifth: 5.5 > 5, in its fine class; the rest of its class has 0.5 * 5 + 0.5 < 5
    pi = weak.policy()
    assert pi[s[0]] == truth[s[0]] and np.array_equal(pi != irl, weak.fine == weak.fine[s[0]])
    assert ((weak.classes == weak.classes[s[0]]) & (weak.fine != weak.fine[s[0]])).any()  # the rest of the class
    weak.observe(np.repeat(s, 5), np.repeat(truth[s], 5))  # ten in all: 0.5 * 10 + 0.5 > 5 in the rest of the class
    assert np.array_equal(weak.policy() != irl, weak.classes == weak.classes[s[0]])
    weak.observe(np.repeat(s, 12), np.repeat(irl[s], 12))  # the teammate also does what IRL says there, more often
    assert np.array_equal(weak.policy(), irl)
    apart = HabitModel.of(team, irl, share=0.0)  # no pooling: a fine class learns from its own observations only
    apart.observe(np.repeat(s, 50), np.repeat(truth[s], 50))
    assert np.array_equal(apart.policy() != irl, apart.fine == apart.fine[s[0]])


def test_a_habit_that_depends_on_the_colors_left_is_read_per_fine_class(arm_out, rng):
    team, irl, _ = arm_out
    model = HabitModel.of(team, irl)
    table = team.interaction & ~team.terminal & ~team.locked
    k = np.bincount(model.classes[table]).argmax()  # the class of most table states
    members = np.flatnonzero(model.classes == k)
    red_left = team.left[members, 0] > 0
    assert red_left.any() and (~red_left).any()
    alt = next(a for a in range(team.n_actions) if a != irl[members[0]] and model.allowed[members, a].all())
    truth = irl.copy()
    truth[members[red_left]] = alt  # departs from IRL only while red is left
    s = rng.choice(members, size=400)
    model.observe(s, truth[s])
    assert np.array_equal(model.policy()[members], truth[members])
    pooled = HabitModel.of(team, irl, share=1.0, cap=np.inf)  # the whole class pooled: its majority wins in all of it
    pooled.observe(s, truth[s])
    assert not np.array_equal(pooled.policy()[members], truth[members])


def test_habit_reading_is_a_no_op_when_the_teammate_acts_as_irl_predicts(arm_out, rng):
    team, irl, _ = arm_out
    model = HabitModel.of(team, irl, trust=1.01, other=1.0)  # the weakest prior allowed
    s = _table_states(team, rng, 5000)
    model.observe(s, irl[s])
    assert np.array_equal(model.policy(), irl) and model.departures() == []


def test_an_override_respects_the_teammates_action_mask(arm_out):
    team, irl, truth = arm_out
    model = HabitModel.of(team, irl)
    k = model.classes[np.flatnonzero(truth != irl)[0]]
    members = np.flatnonzero(model.classes == k)
    bad = np.flatnonzero(~model.allowed[members].any(axis=0))
    assert bad.size  # e.g. driving off while the arm is out over the table
    model.counts[k, bad[0]] = 100  # an action the mask never allows there wins the counts: IRL's stays
    assert np.array_equal(model.policy(), irl)
    model.counts[k, truth[members[0]]] = 100
    pi = model.policy()
    assert np.array_equal(pi[members], truth[members]) and model.allowed[members, pi[members]].all()


def test_watching_at_the_table_records_what_the_teammate_does(arm_out, rng):
    team, _, truth = arm_out
    env = parallel_env(team.config, model=team)
    mate = bdm.JointPolicyAgent(team, truth, role="expert")
    seen = watch_at_table(env, mate, episodes=200, rng=rng, horizon=3)
    assert seen["steps"] == len(seen["states"]) == len(seen["actions"]) >= 200
    assert np.array_equal(seen["actions"], truth[seen["states"]])
    assert (truth[seen["states"]] != bdm.expert_joint_policy(team, ExpertAgent(team.config).policy)[seen["states"]]).any()
    again = watch_at_table(env, mate, episodes=200, rng=np.random.default_rng(7), horizon=3)
    twice = watch_at_table(env, mate, episodes=200, rng=np.random.default_rng(7), horizon=3)
    assert np.array_equal(again["states"], twice["states"])  # the caller's stream decides everything


def test_bad_settings_and_worlds_are_refused(arm_out):
    team, irl, _ = arm_out
    assert habit_reading(None) is None and habit_reading(False) is None and habit_reading(True) == HabitReading()
    with pytest.raises(ValueError, match="read_habits='yes' is invalid"):
        habit_reading("yes")
    with pytest.raises(ValueError, match="trust > other > 0"):
        HabitReading(trust=0.5, other=0.5)
    with pytest.raises(ValueError, match="horizon=0"):
        HabitReading(horizon=0)
    with pytest.raises(ValueError, match="share=1.5 is invalid"):
        HabitReading(share=1.5)
    with pytest.raises(ValueError, match="cap=-1.0 is invalid"):
        HabitReading(cap=-1.0)
    with pytest.raises(ValueError, match="expected \\(\\d+,\\) over joint states"):
        habit_classes(team, irl[:-1])
    model = HabitModel.of(team, irl)
    with pytest.raises(ValueError, match="same length"):
        model.observe([0, 1], [0])
    with pytest.raises(ValueError, match="out of range"):
        model.observe([team.n_states], [0])

    class Physics:
        name = "mujoco"

    with pytest.raises(ValueError, match="'mujoco' world cannot"):
        read_habits(Physics(), team, irl, HabitReading(episodes=1), seed=0, log=lambda *a: None)


def test_plan_with_habit_reading_is_the_plain_plan_for_the_papers_expert():
    from solvers.method import plan
    from solvers.worlds import DiscreteWorld

    world = DiscreteWorld(TaskConfig(n_balls=4))
    quiet = {"seed": 0, "episodes": 100, "log": lambda *a: None}
    off, on = plan(world, **quiet), plan(world, read_habits=HabitReading(episodes=200), **quiet)
    assert "habits" not in off.info and on.info["habits"]["observations"] >= 200
    assert on.info["habits"]["agree_with_irl"] == 1.0 and on.info["habits"]["states_overridden"] == 0
    for k in ("br_policy", "br_V", "expert_learned", "counts", "weights", "oracle_policy"):
        assert np.array_equal(getattr(off, k), getattr(on, k)), k


def test_on_a_small_table_the_team_reading_habits_beats_the_arm_out_teammate_alone():
    from solvers.ad_hoc import TeammateWorld, run_to_goal, teammate_agent
    from solvers.method import plan
    from solvers.teammates import goal_states
    from solvers.worlds import deployed_learner, trial_seeds
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.tabular import SoloModel

    mate = teammate("arm_out")
    world = TeammateWorld(mate, TaskConfig(n_balls=4))
    quiet = {"seed": 0, "episodes": 300, "log": lambda *a: None}
    plans = {"plain": plan(world, **quiet), "habits": plan(world, read_habits=True, **quiet)}
    assert plans["habits"].info["habits"]["states_overridden"] > 0
    tc = world.config
    solo, team = SoloModel(tc), TeamModel(tc)
    names = team.codec.names
    held = team.fields[:, [names.index("held_E"), names.index("held_L")]]
    seeds = [int(s) for s in trial_seeds(0, 20)]
    alone = [run_to_goal(BallSortEnv(tc, model=solo), goal_states(team.task, solo.left, solo.held[:, None]),
                         ExpertAgent(solo), seed=s)["time"] for s in seeds]
    env, goal, agent = parallel_env(tc, model=team), goal_states(team.task, team.left, held), teammate_agent(mate, team, solo)
    runs = {k: [run_to_goal(env, goal, agent, deployed_learner(p, team), seed=s) for s in seeds] for k, p in plans.items()}
    t = {k: np.mean([r["time"] for r in rs]) for k, rs in runs.items()}
    assert t["habits"] < 0.85 * np.mean(alone) and t["habits"] < 0.85 * t["plain"], (t, np.mean(alone))
    assert sum(r["ok"] for r in runs["habits"]) >= 19


def test_the_deployed_learner_reads_habits_at_work_and_replans():
    import dataclasses

    from solvers.ad_hoc import TeammateWorld, run_to_goal, teammate_agent
    from solvers.habits import HabitReadingLearner, deployed_habit_learner
    from solvers.method import plan
    from solvers.teammates import goal_states
    from solvers.worlds import trial_seeds
    from sortenv.tabular import SoloModel

    mate = teammate("arm_out")
    world = TeammateWorld(mate, TaskConfig(n_balls=4))
    p = plan(world, seed=0, episodes=300, log=lambda *a: None)  # no habit reading before deployment
    tc = world.config
    solo, team = SoloModel(tc), TeamModel(tc)
    learner = deployed_habit_learner(p, team)
    assert isinstance(learner, HabitReadingLearner) and np.array_equal(learner.policy, p.br_policy)
    names = team.codec.names
    goal = goal_states(team.task, team.left, team.fields[:, [names.index("held_E"), names.index("held_L")]])
    env, agent = parallel_env(tc, model=team), teammate_agent(mate, team, solo)
    for seed in trial_seeds(0, 20):  # the habit shows in some runs (the two must meet at the table)
        seed = int(seed)
        run_to_goal(env, goal, agent, learner, seed=seed)
        if learner.replans:
            break
    assert learner.replans > 0 and not np.array_equal(learner.expert_policy, p.expert_learned)
    assert learner.habits.counts.sum() > 0
    learner.reset()  # each run starts from the plan again
    assert np.array_equal(learner.policy, p.br_policy) and learner.habits.counts.sum() == 0
    before = learner.replans
    run_to_goal(env, goal, ExpertAgent(solo), learner, seed=seed)  # a teammate without the habit: IRL was right
    assert learner.replans == before and np.array_equal(learner.expert_policy, p.expert_learned)
    with pytest.raises(ValueError, match="not the habit model's prediction"):
        deployed_habit_learner(dataclasses.replace(p, expert_learned=learner.habits.prior_action * 0), team)
