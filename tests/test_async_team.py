"""The asynchronous (semi-Markov) team model and its planners (sortenv.async_team, solvers.async_plan)."""

import numpy as np
import pytest

from solvers import async_plan as ap
from solvers import ba_dec_mdp as bdm
from solvers import mdp
from solvers.agents import ExpertAgent
from sortenv.async_team import AsyncTeamModel
from sortenv.task import EXTENDED, ActionDurations, TaskConfig
from sortenv.team import MAJOR, MINOR, TeamModel

#: the physics' measured durations (sortenv/data/physics_calibration.json), drives in one action
MEASURED = ActionDurations(goto_table=4.412, goto_bin=5.151, extend=0.519, close=0.751, pickup=1.022, drop=1.497,
                           noop=0.5)


@pytest.fixture(scope="module")
def measured():
    cfg = TaskConfig(n_balls=3, durations=MEASURED, hold_interactions=True)
    return AsyncTeamModel(cfg, tick=0.25)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="drive_steps"):
        AsyncTeamModel(TaskConfig(n_balls=2, drive_steps=3))
    with pytest.raises(ValueError, match="tick"):
        AsyncTeamModel(TaskConfig(n_balls=2), tick=0.0)


def test_epochs_are_distributions_and_observations_round_trip(measured, rng):
    m = measured
    x = rng.integers(m.n_states, size=3000)
    ep = m.epochs(x, rng.integers(m.n_actions, size=x.size), rng.integers(m.n_actions, size=x.size),
                  m.team.outcome_prob)
    np.testing.assert_allclose(np.asarray(ep.P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert (ep.dt >= 1 - 1e-9).all() and (ep.ticks >= 1).all()
    for s in x[:300]:
        for r in (0, 1):
            assert m.state_of_observation(m.observation(s, r), r) == s


def _base(m, **f):
    t = m.task
    fields = dict(location_E=t.HOME, arm_E=0, held_E=0, location_L=t.HOME, arm_L=0, held_L=0, lock=0,
                  transit_E=0, transit_L=0) | {f"left_{c}": n for c, n in zip(t.colors, t.counts)}
    return m.team.codec.encode(**(fields | f))


def test_the_shorter_action_ends_first_and_the_other_keeps_its_remaining_time(measured):
    m, t = measured, measured.task
    b = _base(m, location_E=t.TABLE, location_L=t.TABLE)
    ep = m.epochs(np.array([m.index(b)]), np.array([t.EXTEND]), np.array([t.goto_bin(0)]), m.team.outcome_prob)
    at = t.TABLE  # both actions start at the table
    assert m.short[t.EXTEND, at] == 2 and m.p_long[t.EXTEND, at] == pytest.approx(0.076)  # 0.519 s on a 0.25 s grid
    assert ep.dt[0] == pytest.approx(2 + m.p_long[t.EXTEND, at])
    extended = _base(m, location_E=t.TABLE, location_L=t.TABLE, arm_E=EXTENDED)
    drive = t.goto_bin(0)  # 5.151 s: 20 ticks or 21
    p_ext, p_drive = m.p_long[t.EXTEND, at], m.p_long[drive, at]
    for rest, p in ((18, (1 - p_ext) * (1 - p_drive) + p_ext * p_drive), (19, (1 - p_ext) * p_drive),
                    (17, p_ext * (1 - p_drive))):  # 20 - 2 = 21 - 3, 21 - 2, 20 - 3 ticks of the drive to go
        got = ep.P[0, m.index(extended, 1, drive, rest)]  # the extend's own dynamics, the drive goes on
        assert got == pytest.approx(t.success[t.EXTEND] * p)
    assert ep.ctx[0] == -1  # a drive does not interact


def test_overlapping_reaches_at_the_table_interact_with_what_each_robot_is_doing(measured):
    m, t = measured, measured.task
    b = _base(m, location_E=t.TABLE, location_L=t.TABLE, arm_E=EXTENDED, arm_L=EXTENDED)
    x = m.index(b, 0, t.CLOSE, 1)  # the expert closing, one tick to go; the learner free
    ep = m.epochs(np.array([x]), np.array([t.NOOP]), np.array([t.CLOSE]), m.team.outcome_prob)
    ctx = int(ep.ctx[0])
    assert m.team.context_name(ctx) == "close/close"
    p = m.team.outcome_prob[ctx]
    assert ep.dt[0] == 1
    assert ep.P[0, m.index(b)] == pytest.approx(p[MINOR])  # both cut short, nothing changed
    assert ep.P[0, m.index(m.team.major_next[b])] == pytest.approx(p[MAJOR])
    # the learner only waiting beside the expert's close: an arm held out (hold), its own context
    ep = m.epochs(np.array([x]), np.array([t.NOOP]), np.array([t.NOOP]), m.team.outcome_prob)
    assert m.team.context_name(int(ep.ctx[0])) == "close/hold"


@pytest.mark.parametrize("planner", ["best_response", "oracle"])
def test_equal_durations_give_the_synchronous_model(planner):
    """With every action 2 s long both robots always end together: the semi-Markov problem is the
    synchronous one, its values those of the synchronous planners (without slips: the synchronous
    model lets an action whose precondition fails slip into another, the async one waits instead)."""
    cfg = TaskConfig(n_balls=3, success_prob=1.0)
    team = TeamModel(cfg)
    m = AsyncTeamModel(tick=0.5, team=team)
    if planner == "oracle":
        sync, asy = bdm.oracle(team, epsilon=1e-7), ap.async_oracle(m, epsilon=1e-7)
    else:
        pe = bdm.expert_joint_policy(team, ExpertAgent(cfg).policy)
        jm = bdm.JointModel(team, team.task.weights)
        counts = bdm.InteractionCounts.empty(team.n_contexts)
        sync = bdm.best_response(jm, pe, counts, epsilon=1e-7)
        asy = ap.async_best_response(m, jm, pe, counts, epsilon=1e-7)
    reached = np.flatnonzero(~np.isnan(asy.V))
    assert (m.busy[reached] == -1).all()  # nobody is ever left running
    np.testing.assert_allclose(asy.V[reached], sync.V[m.base[reached]], atol=1e-5)


def test_task_time_of_the_expert_alone_is_its_actions_on_the_grid():
    """The learner waits at home; the expert's deterministic solo sort takes the sum of its actions'
    grid durations, whatever the learner's waits cut it into."""
    cfg = TaskConfig(n_balls=2, durations=MEASURED, success_prob=1.0)
    team = TeamModel(cfg)
    m = AsyncTeamModel(tick=0.25, team=team)
    ex = ExpertAgent(cfg)
    pe = bdm.expert_joint_policy(team, ex.policy)
    jm = bdm.JointModel(team, team.task.weights)
    smdp = ap.build_smdp(m, jm, team.outcome_prob, expert_policy=pe)
    stay = np.full(m.n_states, m.task.NOOP)
    s, total, solo = ex.model.start, 0.0, ex.model
    while not solo.terminal[s]:
        a = int(ex.policy[s])
        total += m.seconds[a, solo.codec.table[s, solo.task.solo_fields["location"]]]
        s = int(solo.P_action(a)[s].indices[0])
    assert ap.task_time(m, smdp, stay) == pytest.approx(total)


#: MEASURED with the drive to the table by where it starts, and shorter reaches in a team
BY_ORIGIN = TaskConfig(n_balls=2, success_prob=1.0, durations=ActionDurations(
    **(MEASURED.as_dict() | {"by_origin": [("goto_table", "home", 2.3), ("goto_table", "bin_red", 4.6)]})),
    team_durations=ActionDurations(**(MEASURED.as_dict() | {"extend": 0.444, "by_origin": [("goto_table", "home", 2.3)]})))


def test_an_action_lasts_what_it_lasts_from_where_it_starts_and_a_team_reaches_faster():
    m = AsyncTeamModel(BY_ORIGIN, tick=0.25)
    t = m.task
    home = _base(m)
    ep = m.epochs(np.array([m.index(home)]), np.array([t.GOTO_TABLE]), np.array([t.GOTO_TABLE]), m.team.outcome_prob)
    assert ep.dt[0] == pytest.approx(9 + 0.2 ** 2)  # both drive from home (2.3 s: 9 ticks, 10 at 0.2): the shorter
    at_bin = _base(m, location_E=t.bin_location(1), location_L=t.HOME)  # the expert from bin_green: the mean
    ep = m.epochs(np.array([m.index(at_bin)]), np.array([t.GOTO_TABLE]), np.array([t.NOOP]), m.team.outcome_prob)
    assert ep.dt[0] == pytest.approx(0.5 / 0.25)  # the learner's wait ends first ...
    later = m.index(_base(m, location_E=t.bin_location(1), location_L=t.HOME), 0, t.GOTO_TABLE,
                    int(round(4.412 / 0.25)) - 2)  # ... and the expert's drive goes on for the mean's ticks
    assert ep.P[0, later] > 0
    # no busy state runs longer than its action from where it started
    busy = m.busy >= 0
    origin = np.where(m.busy == 1, m.location(1), m.location(0))
    assert (m.rem[busy] < m.most[m.run[busy], origin[busy]]).all()
    assert m.rem[busy & (m.run == t.GOTO_TABLE) & (origin == t.HOME)].max() == 9  # 10 ticks at most from home
    assert m.seconds[t.EXTEND, t.TABLE] == pytest.approx(0.444)  # the team's reach
    assert ap.solo_seconds(m)[t.EXTEND, t.TABLE] == pytest.approx(0.519)  # a robot alone
    assert ap.solo_seconds(m)[t.GOTO_TABLE].tolist() == pytest.approx([2.3, 4.412, 4.6, 4.412])


def test_the_async_env_draws_each_duration_from_where_the_action_starts():
    from sortenv import discrete_team_v0

    m = AsyncTeamModel(BY_ORIGIN, tick=0.25)
    t = m.task
    env = discrete_team_v0.parallel_env(BY_ORIGIN, timing="async", model=m)
    left = set()
    for seed in range(30):
        env.reset(seed=seed)
        _, _, _, _, infos = env.step({"expert": t.GOTO_TABLE, "learner": t.NOOP})  # the wait ends after 0.5 s
        assert infos["expert"]["busy"] and infos["expert"]["epoch_time"] == 0.5
        left.add(infos["expert"]["remaining_time"])
    assert left == {1.75, 2.0}  # floor(2.3 / 0.25) ticks or one more in all, never the 4.4 s of the mean


def test_ragged_value_iteration_matches_value_iteration(rng):
    P, R = mdp.random_mdp(rng, 60, 4, 3)
    ref = mdp.value_iteration(P, R, discount=0.9, epsilon=1e-8)
    S, A = R.shape
    order = np.argsort(np.repeat(np.arange(S)[None, :], A, axis=0).ravel(), kind="stable")  # pairs by state
    state = np.repeat(np.arange(S)[None, :], A, axis=0).ravel()[order]
    res = mdp.value_iteration_ragged(P[order], R.T.ravel()[order], state, discount=0.9, epsilon=1e-8)
    np.testing.assert_allclose(res.V, ref.V, atol=1e-7)
    np.testing.assert_array_equal(order[res.policy] // S, ref.policy)
    with pytest.raises(ValueError, match="sorted"):
        mdp.value_iteration_ragged(P, R.T.ravel(), state[::-1].copy(), discount=0.9)


def test_ragged_value_iteration_with_uneven_action_sets(rng):
    """Most states with one action, a few with all twelve (the async problems' shape: busy robots
    only continue): the same optimum as the full layout where the missing actions are ruinous."""
    P, R = mdp.random_mdp(rng, 80, 12, 3)
    S, A = R.shape
    keep = np.zeros((A, S), dtype=bool)
    keep[0] = True
    keep[:, rng.choice(S, size=8, replace=False)] = True
    pairs = np.flatnonzero(keep.T.ravel())  # (state, action) pairs sorted by state
    s_of, a_of = pairs // A, pairs % A
    rows = a_of * S + s_of
    res = mdp.value_iteration_ragged(P[rows], R[s_of, a_of], s_of, discount=0.9, epsilon=1e-8)
    ref = mdp.value_iteration(P, np.where(keep.T, R, -1e6), discount=0.9, epsilon=1e-8)
    np.testing.assert_allclose(res.V, ref.V, atol=1e-7)
    np.testing.assert_array_equal(a_of[res.policy], ref.policy)


def test_solving_by_levels_matches_solving_at_once(measured):
    m = measured
    team = m.team
    pe = bdm.expert_joint_policy(team, ExpertAgent(m.config).policy)
    jm = bdm.JointModel(team, team.task.weights)
    smdp = ap.build_smdp(m, jm, team.outcome_prob, expert_policy=pe)
    F = m.task.team_fields
    todo = (team.left.sum(axis=1) + (team.fields[:, F["held_E"]] > 0) + (team.fields[:, F["held_L"]] > 0))
    level = np.r_[todo[m.base[smdp.states]] + 1, 0]
    once = mdp.value_iteration_ragged(smdp.P, smdp.R, smdp.state, discount=smdp.discount, epsilon=1e-6)
    by = mdp.value_iteration_levels(smdp.P, smdp.R, smdp.state, level, discount=smdp.discount, epsilon=1e-6)
    np.testing.assert_allclose(by.V, once.V, atol=2e-6)
    with pytest.raises(ValueError, match="never climb"):
        mdp.value_iteration_levels(smdp.P, smdp.R, smdp.state, level.max() - level, discount=smdp.discount)


def test_refining_a_policy_to_its_own_grid_changes_nothing(measured, rng):
    pol = rng.integers(measured.n_actions, size=measured.n_states)
    noop = measured.task.NOOP
    np.testing.assert_array_equal(ap.refine_policy(measured, measured, pol),
                                  np.where(measured.busy == 1, noop, pol))  # a busy learner continues
    fine = AsyncTeamModel(tick=0.125, team=measured.team)
    refined = ap.refine_policy(measured, fine, pol)
    free = np.flatnonzero(fine.busy < 0)
    np.testing.assert_array_equal(refined[free], pol[measured.free[fine.base[free]]])  # free states: the same base
