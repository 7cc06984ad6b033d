"""The tabular models: stochastic rows, the configured slip and draw probabilities, the
value of a fixed policy against Monte Carlo, and the two-robot composition."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from sortenv.discrete_solo import BallSortEnv
from sortenv.discrete_team_v0 import parallel_env
from sortenv.tabular import SoloModel
from sortenv.task import EXTENDED, RETRACTED, TaskConfig
from sortenv.team import MAJOR, MINOR, NONE, TeamModel

CONFIGS = [TaskConfig(), TaskConfig(n_balls=7, colors=("red", "green", "blue"), success_prob=0.7),
           TaskConfig(n_balls=4, success_prob=1.0), TaskConfig(n_balls=5, drive_steps=4, success_prob=0.8),
           TaskConfig(n_balls=5, success_prob={"goto_table": 1.0, "goto_bin": 0.7, "extend": 0.95, "close": 1.0,
                                               "pickup": 0.9, "drop": 1.0})]


@pytest.fixture(scope="module")
def team():
    return TeamModel(TaskConfig(n_balls=4))


@pytest.mark.parametrize("cfg", CONFIGS, ids=["default", "three-colors", "deterministic", "drives-of-4-steps",
                                              "per-kind-success"])
@pytest.mark.parametrize("absorbing", [True, False])
def test_every_solo_row_is_a_distribution(cfg, absorbing):
    m = SoloModel(cfg, absorbing=absorbing)
    assert m.P.shape == (m.n_actions * m.n_states, m.n_states)
    assert m.P.data.min() > 0
    np.testing.assert_allclose(np.asarray(m.P.sum(axis=1)).ravel(), 1.0, atol=1e-12)


@pytest.fixture(scope="module")
def driving_team():
    return TeamModel(TaskConfig(n_balls=3, drive_steps=3))


def test_every_team_row_is_a_distribution(team, driving_team):
    for m in (team, driving_team):
        for M in (m.E_step, m.L_step):
            np.testing.assert_allclose(np.asarray(M.sum(axis=1)).ravel(), 1.0, atol=1e-12)
        np.testing.assert_allclose(m.outcome_prob.sum(axis=1), 1.0)


def test_a_drive_takes_drive_steps_steps_en_route_and_its_whole_duration():
    from sortenv.task import ActionDurations

    cfg = TaskConfig(n_balls=2, drive_steps=4, success_prob=1.0, durations=ActionDurations(goto_table=6.0, extend=1.5))
    env = BallSortEnv(cfg)
    t, m = env.task, env.model
    obs, info = env.reset(seed=0)
    obs, r, *_, info = env.step(t.GOTO_TABLE)
    assert r == -1.0 and info["elapsed_time"] == pytest.approx(1.5)  # the drive's first quarter, one action
    for left in (3, 2, 1):
        assert obs[0] == t.TABLE and obs[-1] == left  # en route to the table, steps to go
        assert info["action_mask"].tolist() == [int(a == t.NOOP) for a in range(t.n_actions)]
        obs, r, *_, info = env.step(t.EXTEND)  # ignored en route: the drive goes on, nothing fires
        assert r == 0.0
    assert obs[-1] == 0 and obs[1] == RETRACTED and info["elapsed_time"] == pytest.approx(6.0)
    assert info["action_mask"][t.EXTEND] == 1
    s = info["state"]
    assert "en route" not in m.describe(s) and "en route" in m.describe(m.codec.encode(t.TABLE, 0, 0, 1, 1, 2))
    with pytest.raises(ValueError, match="drive_steps"):
        TaskConfig(drive_steps=0)


def test_solo_time_does_not_depend_on_how_a_drive_is_split():
    from solvers.agents import ExpertAgent
    from solvers.evaluate import run_solo

    times = []
    for ds in (1, 5):
        cfg = TaskConfig(n_balls=4, drive_steps=ds, success_prob=1.0)
        env = BallSortEnv(cfg)
        rec = run_solo(env, ExpertAgent(env.model), seed=3)
        assert rec["sorted_correctly"] == 4
        times.append(rec["time"])
    assert times[0] == pytest.approx(times[1])


def test_a_robot_en_route_is_not_at_the_table_and_a_joint_step_lasts_the_longer_step(driving_team):
    team = driving_team
    t = team.task
    tab = team.fields
    en_route = (team.transit > 0).any(axis=0)
    assert en_route.any() and not (team.interaction & en_route).any()
    assert not (team.kind[:, en_route] >= 0).any()
    # expert arrived at the table extending, learner still two steps from the table
    s = team.codec.encode(t.TABLE, RETRACTED, 0, t.TABLE, RETRACTED, 0, 2, 1, 0, 0, 2)
    assert not team.interaction[s]
    env = parallel_env(team.config, model=team)
    env.reset(seed=0, options={"state": int(s)})
    _, _, _, _, infos = env.step({"expert": t.EXTEND, "learner": t.NOOP})
    expected = max(t.durations[t.EXTEND], t.durations[t.GOTO_TABLE] / 3)
    assert infos["expert"]["elapsed_time"] == pytest.approx(expected)
    nxt = tab[infos["expert"]["state"]]
    assert nxt[1] == EXTENDED and nxt[-1] == 1 and nxt[-2] == 0


def _frequency_matches(count, n, p):
    # binomial: within 4.5 standard errors (a false failure about once in 150,000 runs)
    se = np.sqrt(max(p * (1 - p), 1e-12) / n)
    return abs(count / n - p) <= 4.5 * se + 1e-12


def test_env_samples_success_and_slip_as_configured():
    cfg = TaskConfig(success_prob=0.8)
    env = BallSortEnv(cfg)
    t = env.task
    m = env.model
    start = m.start  # home, retracted, hand empty: goto actions and extend are distinguishable
    n = 20000
    outcomes = {}
    env.reset(seed=0)
    for _ in range(n):
        env.reset(options={"state": start})
        _, _, _, _, info = env.step(t.GOTO_TABLE)
        f = m.codec.decode(info["state"])
        key = (f["location"], f["arm"])
        outcomes[key] = outcomes.get(key, 0) + 1
    slip = (1 - 0.8) / (t.n_actions - 1)
    assert _frequency_matches(outcomes.get((t.TABLE, RETRACTED), 0), n, 0.8)
    assert _frequency_matches(outcomes.get((t.bin_location(0), RETRACTED), 0), n, slip)
    assert _frequency_matches(outcomes.get((t.HOME, EXTENDED), 0), n, slip)
    # close, pickup, drop and noop change nothing from here
    assert _frequency_matches(outcomes.get((t.HOME, RETRACTED), 0), n, 4 * slip)


def test_closing_draws_a_color_in_proportion_to_the_balls_left():
    env = BallSortEnv(TaskConfig(n_balls=8, mix=(1, 3)))
    t, m = env.task, env.model
    s = m.codec.encode(t.TABLE, EXTENDED, t.NOTHING, 2, 6, 0)
    n = 20000
    red = 0
    env.reset(seed=1)
    for _ in range(n):
        env.reset(options={"state": s})
        _, _, _, _, info = env.step(t.CLOSE)
        red += m.held[info["state"]] == 1
    assert _frequency_matches(red, n, 0.9 * 2 / 8)
    row = m.P[t.CLOSE * m.n_states + s].toarray().ravel()
    assert row[m.codec.encode(t.TABLE, EXTENDED, 1, 1, 6, 0)] == pytest.approx(0.9 * 2 / 8)
    assert row[m.codec.encode(t.TABLE, EXTENDED, 2, 2, 5, 0)] == pytest.approx(0.9 * 6 / 8)


def _scripted_policy(m: SoloModel) -> np.ndarray:
    """A hand-written sorting policy over state indices (no solver involved)."""
    t = m.task
    pi = np.full(m.n_states, t.NOOP)
    carrying = m.held != t.NOTHING
    at_bin = m.loc >= 2
    right_bin = at_bin & carrying & (m.loc - 2 == m.held - 1)
    ext = m.arm == EXTENDED
    left = m.left.sum(axis=1) > 0
    at_table = m.loc == t.TABLE
    pi[~carrying & ~at_table & ~ext & left] = t.GOTO_TABLE
    pi[~carrying & ext] = t.PICKUP
    pi[~carrying & at_table & ~ext & left] = t.EXTEND
    pi[~carrying & at_table & ext & left] = t.CLOSE
    pi[carrying & ext] = t.PICKUP
    for c in range(t.n_colors):
        pi[carrying & ~ext & (m.held == 1 + c) & ~right_bin] = t.goto_bin(c)
    pi[right_bin] = t.DROP
    pi[m.terminal] = t.NOOP
    return pi


def test_value_of_a_fixed_policy_matches_monte_carlo():
    cfg = TaskConfig(n_balls=4, discount=0.95)
    env = BallSortEnv(cfg)
    m = env.model
    pi = _scripted_policy(m)
    S = m.n_states
    P_pi = m.P[pi * S + np.arange(S)]
    r_pi = m.reward()[np.arange(S), pi]
    V = spla.spsolve(sp.identity(S, format="csc") - cfg.discount * P_pi.tocsc(), r_pi)
    returns = []
    for seed in range(3000):
        _, info = env.reset(seed=seed)
        G, k, done = 0.0, 0, False
        while not done:
            _, r, term, trunc, info = env.step(int(pi[info["state"]]))
            G += cfg.discount ** k * r
            k += 1
            done = term or trunc
        returns.append(G)
    returns = np.asarray(returns)
    se = returns.std(ddof=1) / np.sqrt(returns.size)
    assert abs(returns.mean() - V[m.start]) < 4 * se, (returns.mean(), V[m.start], se)


def test_scripted_policy_sorts_everything():
    env = BallSortEnv()
    pi = _scripted_policy(env.model)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        term = trunc = False
        while not (term or trunc):
            _, _, term, trunc, info = env.step(int(pi[info["state"]]))
        assert term and info["sorted_correctly"] + info["sorted_wrongly"] == 12
        assert info["sorted_correctly"] >= 11


def _joint_distribution(team: TeamModel, s, aE, aL, outcome_prob=None):
    """Exact next-state distribution of a joint step, from the model's tables."""
    S = team.n_states
    if team.locked[s]:
        d = np.zeros(S)
        d[team.lock_next[s]] = 1
        return d
    e = team.E_step[aE * S + s].toarray().ravel()
    comp = team.L_step[aL * S:(aL + 1) * S].T @ e
    if not team.interacting(s, aE, aL):
        return comp
    p = (team.outcome_prob if outcome_prob is None else outcome_prob)[team.context(s, aE, aL)]
    d = p[NONE] * comp
    d[s] += p[MINOR]
    d[team.major_next[s]] += p[MAJOR]
    return d


def test_non_interacting_joint_steps_are_the_product_of_the_individual_models(team):
    solo = team.solo
    t = team.task
    C = t.n_colors
    rng = np.random.default_rng(3)
    S_ni = np.flatnonzero(~team.interaction)
    for s in rng.choice(S_ni, size=80, replace=False):
        aE, aL = (int(a) for a in rng.integers(t.n_actions, size=2))
        d = _joint_distribution(team, s, aE, aL)
        # the product of the two robots' own rows; each changes the shared table by its own delta
        expected = np.zeros(team.n_states)
        left = team.left[s]
        rows = [solo.P[a * solo.n_states + team.local[r, s]] for r, a in ((0, aE), (1, aL))]
        for kE, pE in zip(rows[0].indices, rows[0].data):
            for kL, pL in zip(rows[1].indices, rows[1].data):
                fE, fL = solo.codec.table[kE], solo.codec.table[kL]
                new_left = left + (fE[3:3 + C] - left) + (fL[3:3 + C] - left)
                j = team.codec.encode(*fE[:3], *fL[:3], *new_left, 0, fE[3 + C], fL[3 + C])
                expected[j] += pE * pL
        np.testing.assert_allclose(d, expected, atol=1e-12, err_msg=team.describe(s))


def test_team_env_samples_the_model(team):
    """Empirical next-state frequencies of the env match the exact joint rows (chi-square-like bound)."""
    env = parallel_env(team.config, model=team)
    t = team.task
    tab = team.codec.table
    # an interacting state: both at the table, both arms extended, hands empty, balls left
    s_int = team.codec.encode(t.TABLE, EXTENDED, 0, t.TABLE, EXTENDED, 0, 2, 2, 0, 0, 0)
    s_far = team.codec.encode(t.TABLE, RETRACTED, 0, t.bin_location(1), RETRACTED, 2, 1, 1, 0, 0, 0)
    cases = [(s_int, t.CLOSE, t.CLOSE), (s_int, t.CLOSE, t.PICKUP), (s_far, t.EXTEND, t.DROP),
             (s_int, t.NOOP, t.DROP)]
    env.reset(seed=5)
    n = 6000
    for s, aE, aL in cases:
        d = _joint_distribution(team, s, aE, aL)
        counts = np.zeros(team.n_states)
        for _ in range(n):
            env.reset(options={"state": int(s)})
            _, _, _, _, info = env.step({"expert": int(aE), "learner": int(aL)})
            counts[info["expert"]["state"]] += 1
        freq = counts / n
        se = np.sqrt(d * (1 - d) / n)
        assert np.all(np.abs(freq - d) <= 4.5 * se + 1e-9), (team.describe(s), t.actions[aE], t.actions[aL])
        assert set(np.flatnonzero(counts)) <= set(np.flatnonzero(d))
    assert tab.shape[0] == team.n_states


def test_interaction_states_and_true_model_are_exposed(team):
    t = team.task
    assert team.interaction.any() and (~team.interaction).any()
    both = (team.codec.field("location_E") == t.TABLE) & (team.codec.field("location_L") == t.TABLE)
    assert np.array_equal(team.interaction, both)
    s = team.codec.encode(t.TABLE, EXTENDED, 0, t.TABLE, EXTENDED, 0, 1, 1, 0, 0, 0)
    close_close = team.context(s, t.CLOSE, t.CLOSE)
    assert team.context_name(close_close) == "close/close"
    assert 1 - team.outcome_prob[close_close, NONE] == pytest.approx(0.95)
    # the paper's model: reaching pairs only
    assert team.context(s, t.NOOP, t.CLOSE) == -1 and team.n_contexts == 9 == team.outcome_prob.shape[0]
    far = team.codec.encode(t.TABLE, EXTENDED, 0, t.bin_location(0), RETRACTED, 0, 1, 1, 0, 0, 0)
    assert team.context(far, t.CLOSE, t.EXTEND) == -1
    # with hold interactions an arm left out over the table is in the way: noop with the arm extended is a hold
    held = TeamModel(team.config.replace(hold_interactions=True))
    assert held.context_name(held.context(s, t.NOOP, t.CLOSE)) == "hold/close"
    assert held.context_name(held.context(s, t.CLOSE, t.DROP)) == "close/hold"
    assert held.context(s, t.NOOP, t.NOOP) == -1  # two holds do not interact
    assert 1 - held.outcome_prob[held.context(s, t.NOOP, t.CLOSE), NONE] == pytest.approx(t.collision_prob[3, 1])
    # with the arm retracted a noop is nothing: only reaching and holding interact
    s2 = team.codec.encode(t.TABLE, RETRACTED, 0, t.TABLE, EXTENDED, 0, 1, 1, 0, 0, 0)
    assert held.context(s2, t.NOOP, t.CLOSE) == -1
    assert held.context_name(held.context(s2, t.EXTEND, t.NOOP)) == "extend/hold"
    assert held.n_contexts == 15 == held.outcome_prob.shape[0]
    assert [held.context_name(c) for c in range(9)][:3] == ["extend/extend", "extend/close", "extend/pickup"]


def test_plain_array_export_matches_the_sparse_model():
    m = SoloModel(TaskConfig(n_balls=4))
    arrays = m.as_arrays(dense=True)
    S, A = m.n_states, m.n_actions
    assert arrays["P"].shape == (A, S, S) and arrays["R"].shape == (S, A)
    np.testing.assert_allclose(arrays["P"].sum(axis=2), 1.0)
    np.testing.assert_array_equal(arrays["P"][m.task.CLOSE], m.P_action(m.task.CLOSE).toarray())
    np.testing.assert_array_equal(arrays["R"], m.reward())
    assert arrays["start"][m.start] == 1.0 and arrays["start"].sum() == 1.0
    with pytest.raises(ValueError, match=r"weights have shape \(2,\), expected \(5,\)"):
        m.reward([1.0, 2.0])


# ---------------------------------------------------------------------- the long table
def test_near_is_the_chance_that_the_balls_reached_from_both_ends_lie_within_the_clearance():
    from sortenv.task import Task

    t = Task(TaskConfig(long_table=True, reach_clearance=0.2, spread_levels=8))
    rng = np.random.default_rng(0)
    for n in range(1, 8):
        x = rng.random((200_000, n))  # a fresh layout per task: each robot reaches the ball nearest its end
        mc = float(((x.max(axis=1) - x.min(axis=1)) < 0.2).mean())
        assert abs(float(t.near(n)) - mc) < 0.005, n
    assert float(t.near(0)) == 0.0 and float(t.near(1)) == 1.0
    assert np.all(Task(TaskConfig()).near(np.arange(5)) == 1.0)  # the compact table: every pair as configured


def test_long_table_contexts_carry_the_balls_left_and_the_compact_table_is_unchanged():
    compact = TeamModel(TaskConfig(n_balls=4))
    assert compact.n_contexts == 9 and np.all(compact.ctx_offset == 0)
    long = TeamModel(TaskConfig(n_balls=4, long_table=True, spread_levels=3))
    assert long.n_contexts == 27
    assert np.allclose(long.outcome_prob[:9], [1.0, 0.0, 0.0])  # no ball left: nothing to reach for
    assert np.allclose(long.outcome_prob[9:18], compact.outcome_prob)  # the last ball: as on the compact table
    t = long.task
    both = np.flatnonzero(long.interaction & ~long.locked & ~long.terminal)
    for s in both[:200]:
        n_left = int(long.left[s].sum())
        c = long.context(int(s), t.CLOSE, t.CLOSE)
        if c >= 0:
            assert c // 9 == min(n_left, 2) and long.context_name(c).startswith("close/close @ ")


def test_the_env_draws_long_table_collisions_by_the_balls_left():
    from sortenv.task import long_table_task

    cfg = long_table_task(n_balls=4, spread_levels=3)
    model = TeamModel(cfg)
    env = parallel_env(cfg, model=model)
    t = model.task
    f = dict(location_E=t.TABLE, arm_E=1, held_E=0, location_L=t.TABLE, arm_L=1, held_L=0, lock=0,
             transit_E=0, transit_L=0)
    for left, expected in (((1, 0), model.outcome_prob[9 + 4]), ((2, 2), model.outcome_prob[18 + 4])):
        s = model.codec.encode(**f, left_red=left[0], left_green=left[1])
        assert model.context(s, t.CLOSE, t.CLOSE) % 9 == 4  # close/close
        out = []
        for i in range(3000):
            env.reset(seed=i, options={"state": s})
            out.append(env.step({"expert": t.CLOSE, "learner": t.CLOSE})[4]["expert"]["collision"])
        freq = np.array([out.count(k) for k in ("none", "minor", "major")]) / len(out)
        assert np.abs(freq - expected).max() < 0.03, (left, freq, expected)


def test_the_linf_curve_leaves_out_contexts_no_episode_can_try():
    from solvers import ba_dec_mdp as bdm
    from sortenv.task import long_table_task

    cfg = long_table_task(n_balls=4, spread_levels=3)
    team = TeamModel(cfg)
    site = bdm.DiscreteSite(parallel_env(cfg, model=team))
    assert not site.reachable.all()  # closing on an empty table cannot be tried
    out = bdm.learn_interactions(site, bdm.InteractionCounts.empty(team.n_contexts), episodes=300,
                                 rng=np.random.default_rng(0), strategy="active", true_prob=team.outcome_prob)
    assert out["linf"][-1] < 0.5  # the unreachable contexts' prior error (2/3) is not counted


def test_a_measured_collision_table_by_level_replaces_near_and_round_trips():
    import json

    from sortenv.task import INTERACTION_KINDS, Task, long_table_task

    base = long_table_task(n_balls=4, spread_levels=3)
    K = len(INTERACTION_KINDS)
    table = np.linspace(0.0, 1.0, 3 * K * K).reshape(3, K, K)
    cfg = base.replace(level_collision=table.tolist())
    team, m = TeamModel(cfg), cfg.major_fraction
    for ctx, (lv, (e, l)) in enumerate((lv, p) for lv in range(3) for p in team.context_pairs):
        assert np.allclose(team.outcome_prob[ctx], [1 - table[lv, e, l], table[lv, e, l] * (1 - m), table[lv, e, l] * m])
    assert TaskConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    assert "level_collision" not in base.to_dict()  # the default's dict (and keys made from it) as before
    same = base.replace(level_collision=Task(base).level_collision().tolist())  # near(n) written out is near(n)
    assert np.array_equal(TeamModel(same).outcome_prob, TeamModel(base).outcome_prob)
    for bad in (table[:2].tolist(), (table * 2).tolist(), "high"):
        with pytest.raises(ValueError, match="level_collision"):
            base.replace(level_collision=bad)
    with pytest.raises(ValueError, match="long_table=True"):
        TaskConfig(level_collision=table.tolist(), spread_levels=3)  # the compact table has one level
