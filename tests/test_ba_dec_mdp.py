"""The learner's joint model, interaction learning and the best response (issue: BA-Dec-MDP)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solvers import ba_dec_mdp as bdm
from solvers import mdp
from solvers.agents import ExpertAgent
from solvers.evaluate import run_team
from sortenv.discrete_team_v0 import parallel_env
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig
from sortenv.team import OUTCOMES, TeamModel

SMALL = TaskConfig(n_balls=4)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def small():
    team = TeamModel(SMALL)
    solo = SoloModel(SMALL)
    expert = ExpertAgent(solo)
    return team, solo, expert, bdm.expert_joint_policy(team, expert.policy)


def _true_counts(team):
    # counts so large that the posterior mean is the truth to 1e-9 (for tests only)
    return bdm.InteractionCounts(team.outcome_prob * 1e12, 1e-3)


def test_non_interaction_rows_are_the_product_of_the_individual_models(small):
    team, _, _, piE = small
    solo = team.solo  # the individual dynamics the joint model composes (not absorbing)
    t = team.task
    C = t.n_colors
    P, _ = bdm.JointModel(team, t.weights).best_response_mdp(piE, _true_counts(team).mean())
    S = team.n_states
    rng = np.random.default_rng(0)
    cand = np.flatnonzero(~team.interaction & ~team.terminal)
    for s in rng.choice(cand, 60, replace=False):
        aL = int(rng.integers(t.n_actions))
        row = P[aL * S + s].toarray().ravel()
        expected = np.zeros(S)
        left = team.left[s]
        rE = solo.P[piE[s] * solo.n_states + team.local[0, s]]
        rL = solo.P[aL * solo.n_states + team.local[1, s]]
        for kE, pE in zip(rE.indices, rE.data):
            for kL, pL in zip(rL.indices, rL.data):
                fE, fL = solo.codec.table[kE], solo.codec.table[kL]
                j = team.codec.encode(*fE[:3], *fL[:3], *(fE[3:3 + C] + fL[3:3 + C] - left), 0, fE[3 + C], fL[3 + C])
                expected[j] += pE * pL
        np.testing.assert_allclose(row, expected, atol=1e-12)


def test_every_row_of_the_planning_mdps_is_a_distribution(small):
    """Best-response and oracle MDPs, terminal and locked states included, with drives of two steps too."""
    team, _, _, piE = small
    jm = bdm.JointModel(team, team.task.weights)
    counts = bdm.InteractionCounts(np.array([[3, 1, 1]] * team.n_contexts, float))
    for P, _ in (jm.best_response_mdp(piE, counts.mean()), jm.joint_mdp(team.outcome_prob)):
        np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    cfg = TaskConfig(n_balls=2, drive_steps=2, hold_interactions=True)
    team2 = TeamModel(cfg)
    pi2 = bdm.expert_joint_policy(team2, ExpertAgent(SoloModel(cfg)).policy)
    P, _ = bdm.JointModel(team2, team2.task.weights).best_response_mdp(pi2, team2.outcome_prob)
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-12)


class _Hidden:
    """Stands for the hidden truth: any read of it fails."""

    def _fail(self, *args, **kwargs):
        raise AssertionError("the learner read the hidden interaction model")

    __array__ = __getitem__ = __getattr__ = __len__ = __iter__ = _fail


def test_learner_never_reads_the_hidden_truth():
    """The learner plans (best response) and learns (interaction episodes) with the very team model
    whose truth is poisoned; only the env, which sampled its outcomes from the truth when it was
    made, keeps using it.  The oracle, which is given the truth, must trip the guard: it is live."""
    team = TeamModel(SMALL)
    env = parallel_env(SMALL, model=team)  # the world's sampler, built from the truth
    piE = bdm.expert_joint_policy(team, ExpertAgent(SMALL).policy)
    team.outcome_prob = _Hidden()
    counts = bdm.InteractionCounts.empty(team.n_contexts)
    out = bdm.learn_interactions(env, counts, episodes=200, rng=np.random.default_rng(1))
    br = bdm.best_response(bdm.JointModel(team, team.task.weights * 3.0), piE, counts)
    assert br.policy.shape == (team.n_states,) and counts.counts.sum() == out["interacting"] > 0
    assert counts.counts[:, 1:].sum() > 0, "the env still collides: its outcomes come from the truth"
    with pytest.raises(AssertionError, match="hidden interaction model"):
        bdm.oracle(team)


def test_counts_converge_to_the_true_interaction_probabilities():
    team = TeamModel(SMALL)
    env = parallel_env(SMALL, model=team)
    counts = bdm.InteractionCounts.empty(team.n_contexts)
    out = bdm.learn_interactions(env, counts, episodes=5000, strategy="active", rng=np.random.default_rng(2),
                                 true_prob=team.outcome_prob)
    n = counts.counts.sum(axis=1, keepdims=True)
    assert n.min() >= 150, "active exploration must try every context"
    p = team.outcome_prob
    # each posterior mean within 4.5 binomial standard errors plus the prior's pull (3 pseudo-counts)
    tol = 4.5 * np.sqrt(p * (1 - p) / n) + 3.0 / (n + 3)
    assert np.all(np.abs(counts.mean() - p) <= tol)
    assert out["linf"][-1] < out["linf"][9] < out["linf"][0]


def test_active_exploration_learns_faster_than_random_play():
    team = TeamModel(SMALL)
    env = parallel_env(SMALL, model=team)
    finals = {}
    for strategy in ("random", "active"):
        c = bdm.InteractionCounts.empty(team.n_contexts)
        finals[strategy] = bdm.learn_interactions(env, c, episodes=300, strategy=strategy,
                                                  rng=np.random.default_rng(3), true_prob=team.outcome_prob)["linf"][-1]
    assert finals["active"] < finals["random"]


def test_best_response_admits_no_improving_single_state_deviation(small):
    team, _, _, piE = small
    jm = bdm.JointModel(team, team.task.weights)
    counts = bdm.InteractionCounts(np.array([[3, 1, 0]] * team.n_contexts, float))  # some learned model
    br = bdm.best_response(jm, piE, counts, epsilon=1e-8)
    P, R = jm.best_response_mdp(piE, counts.mean())
    V = mdp.policy_evaluation(P, R, br.policy, discount=jm.discount)
    Q = mdp.q_values(P, R, V, discount=jm.discount)
    assert np.all(Q.max(axis=1) <= V + 1e-6)
    assert np.abs(V - br.V).max() < 1e-6


def test_value_of_the_best_response_matches_monte_carlo_when_counts_are_the_truth(small):
    team, _, expert, piE = small
    # with the true weights, the true model and no collision cost the planning reward is the env's
    jm = bdm.JointModel(team, team.task.weights, collision_cost=0.0)
    br = bdm.best_response(jm, piE, _true_counts(team), epsilon=1e-8)
    env = parallel_env(SMALL, model=team)
    learner = bdm.JointPolicyAgent(team, br.policy)
    g = jm.discount
    returns = []
    for seed in range(1500):
        obs, infos = env.reset(seed=seed)
        G, k = 0.0, 0
        while env.agents:
            obs, rew, *_ = env.step({"expert": expert.act(obs["expert"]), "learner": learner.act(obs["learner"])})
            G += g ** k * rew["expert"]
            k += 1
        returns.append(G)
    returns = np.asarray(returns)
    se = returns.std(ddof=1) / np.sqrt(returns.size)
    assert abs(returns.mean() - br.V[team.start]) < 4 * se + 1e-9, (returns.mean(), br.V[team.start], se)


def test_team_beats_solo_and_avoids_collisions(small):
    team, _, expert, piE = small
    br = bdm.best_response(bdm.JointModel(team, team.task.weights), piE, _true_counts(team))
    env = parallel_env(SMALL, model=team)
    learner = bdm.JointPolicyAgent(team, br.policy)
    runs = [run_team(env, expert, learner, seed=s) for s in range(40)]
    naive = [run_team(env, expert, ExpertAgent(team.config), seed=s) for s in range(40)]
    assert all(r["finished"] and r["sorted_correctly"] == 4 for r in runs)
    assert sum(r["collisions_major"] for r in runs) == 0
    assert sum(r["collisions_major"] + r["collisions_minor"] for r in naive) > 0


def test_oracle_policy_acts_for_both_robots(small):
    team = small[0]
    orc = bdm.oracle(team)
    A = team.n_actions
    assert orc.policy.max() < A * A
    env = parallel_env(SMALL, model=team)
    e = bdm.JointPolicyAgent(team, orc.policy, role="expert", joint_actions=True)
    L = bdm.JointPolicyAgent(team, orc.policy, role="learner", joint_actions=True)
    assert run_team(env, e, L, seed=0)["finished"]


def test_counts_files_round_trip_and_reject_bad_input(tmp_path):
    c = bdm.InteractionCounts(np.arange(27, dtype=float).reshape(9, 3), 0.5)
    c.save(tmp_path / "c.npz")
    back = bdm.InteractionCounts.load(tmp_path / "c.npz")
    assert np.array_equal(back.counts, c.counts) and back.prior == 0.5
    (tmp_path / "bad.npz").write_bytes(b"not a file")
    with pytest.raises(ValueError, match="bad.npz: the interaction counts is not an .npz"):
        bdm.InteractionCounts.load(tmp_path / "bad.npz")
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(ValueError, match="empty.npz: the interaction counts file is empty"):
        bdm.InteractionCounts.load(tmp_path / "empty.npz")
    whole = (tmp_path / "c.npz").read_bytes()
    (tmp_path / "torn.npz").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(ValueError, match="torn.npz: .*truncated or corrupted"):
        bdm.InteractionCounts.load(tmp_path / "torn.npz")
    fmt = "ballsort.interaction_counts"
    for name, version in (("old.npz", np.array(99)), ("str.npz", np.array("1"))):
        np.savez(tmp_path / name, format=np.array(fmt), version=version,
                 counts=c.counts, prior=np.array(1.0), outcomes=np.array(OUTCOMES))
        with pytest.raises(ValueError, match=f"{name}: version is .*expected an integer in"):
            bdm.InteractionCounts.load(tmp_path / name)
    np.savez(tmp_path / "nocounts.npz", format=np.array(fmt), version=np.array(1), prior=np.array(1.0),
             outcomes=np.array(OUTCOMES))
    with pytest.raises(ValueError, match="nocounts.npz: field 'counts' is missing"):
        bdm.InteractionCounts.load(tmp_path / "nocounts.npz")


def test_bad_arguments_are_named(small):
    team, _, _, piE = small
    with pytest.raises(ValueError, match=r"weights have shape \(3,\)"):
        bdm.JointModel(team, [1, 2, 3])
    jm = bdm.JointModel(team, team.task.weights)
    with pytest.raises(ValueError, match="outcome_prob must be"):
        jm.best_response_mdp(piE, np.ones((2, 3)))
    with pytest.raises(ValueError, match="strategy='smart'"):
        bdm.learn_interactions(parallel_env(SMALL, model=team), bdm.InteractionCounts.empty(9), episodes=1,
                               strategy="smart", rng=np.random.default_rng())
    assert jm.weights[team.task.ACTION_PENALTY] == -1.0  # normalised by the action penalty
    # outcome rows that are not distributions are refused, whatever their shape
    bad = np.tile([0.5, 0.5, 0.5], (team.n_contexts, 1))
    with pytest.raises(ValueError, match="rows of probabilities"):
        jm.best_response_mdp(piE, bad)
    with pytest.raises(ValueError, match="rows of probabilities"):
        jm.joint_mdp(np.tile([1.2, -0.1, -0.1], (team.n_contexts, 1)))


def _bench(out: Path, *extra: str) -> dict:
    cmd = [sys.executable, "-m", "benchmarks.solo_vs_team", "--quick", "--no-progress", "--out", str(out), *extra]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True, timeout=300)
    return json.loads((out / "results.json").read_text())


def test_benchmark_end_to_end_and_resume_after_interruption(tmp_path):
    full = _bench(tmp_path / "full", "--trials", "6")
    for name in ("summary.md", "balls_sorted.png", "task_time.png", "linf.png", "trials.jsonl", "plan.npz"):
        assert (tmp_path / "full" / name).exists()
    s = full["summary"]
    assert set(s["agents"]) == {"solo", "team", "naive", "oracle"}
    assert s["agents"]["team"]["time_mean"] < s["agents"]["solo"]["time_mean"]
    # --beside (on by default in the discrete world): the paper's preset on the same seeds, side by side
    ours, paper = s["presets"].values()
    assert list(s["presets"]) == ["ours (--preset ours)", "the paper's configuration (--preset paper)"]
    assert ours["team_time"] == s["agents"]["team"]["time_mean"] and ours["divergence"] == 0.0
    sub = json.loads((tmp_path / "full" / "paper" / "results.json").read_text())
    assert sub["settings"]["irl_objective"] == "dual" and sub["settings"]["collision_cost"] == 0.0
    assert paper["team_time"] == sub["summary"]["agents"]["team"]["time_mean"]
    assert "## The paper's configuration beside ours" in (tmp_path / "full" / "summary.md").read_text()
    # an interrupted run leaves the plan and some finished trials, the last line torn
    part = tmp_path / "part"
    part.mkdir()
    (part / "plan.npz").write_bytes((tmp_path / "full" / "plan.npz").read_bytes())
    lines = (tmp_path / "full" / "trials.jsonl").read_text().splitlines()
    (part / "trials.jsonl").write_text("\n".join(lines[:9]) + "\n" + lines[9][: len(lines[9]) // 2])
    resumed = _bench(part, "--trials", "6", "--beside", "off")
    assert resumed["runs"] == full["runs"]
    assert resumed["summary"] == {k: v for k, v in full["summary"].items() if k != "presets"}
    # the same settings from scratch give the same results (seeded throughout)
    again = _bench(tmp_path / "again", "--trials", "6", "--beside", "off")
    assert again["runs"] == full["runs"]


def test_benchmark_rejects_bad_settings():
    out = subprocess.run([sys.executable, "-m", "benchmarks.solo_vs_team", "--exploration", "smart"], cwd=ROOT,
                         capture_output=True, text=True)
    assert out.returncode == 2 and "--exploration='smart' is invalid" in out.stderr
