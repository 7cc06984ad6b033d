"""Factored joint backups (solvers.factored): the same policies as the explicit joint-action matrices."""

import numpy as np
import pytest

from solvers import ba_dec_mdp as bdm
from solvers import mdp
from solvers.agents import ExpertAgent
from solvers.factored import FactoredJoint, row_view, solve
from sortenv.task import TaskConfig
from sortenv.team import TeamModel

CONFIGS = [TaskConfig(n_balls=4), TaskConfig(n_balls=3, colors=("red", "green", "blue")),
           TaskConfig(n_balls=4, hold_interactions=True, drive_steps=2),
           TaskConfig(n_balls=4, long_table=True, success_prob=0.75)]


@pytest.mark.parametrize("cfg", CONFIGS, ids=["compact", "three_colors", "holds_drives", "long_table"])
def test_oracle_matches_the_joint_action_matrix(cfg):
    team = TeamModel(cfg)
    jm = bdm.JointModel(team, team.task.weights)
    P, R = jm.joint_mdp(team.outcome_prob)
    ref = mdp.value_iteration(P, R, discount=jm.discount, epsilon=1e-4)
    orc = bdm.oracle(team)
    assert np.array_equal(orc.policy, ref.policy) and np.abs(orc.V - ref.V).max() < 1e-8
    assert orc.iterations == ref.iterations and orc.nonzeros < P.nnz
    fj = FactoredJoint(jm, team.outcome_prob)
    V = np.random.default_rng(0).normal(size=team.n_states)
    Q = (P @ V).reshape(-1, team.n_states).T * jm.discount + R  # every joint action's backup
    best, arg = fj.backup(V)
    assert np.allclose(best, Q.max(axis=1)) and np.allclose(Q[np.arange(team.n_states), arg], best)  # ties: any best
    P_pi, r_pi = fj.policy_mdp(arg)
    assert abs(P_pi - P[arg * team.n_states + np.arange(team.n_states)]).max() < 1e-12
    assert np.allclose(r_pi, R[np.arange(team.n_states), arg])


@pytest.mark.parametrize("cfg", CONFIGS[:2], ids=["compact", "three_colors"])
def test_best_response_blocks_match_the_matrix(cfg):
    team = TeamModel(cfg)
    piE = bdm.expert_joint_policy(team, ExpertAgent(cfg).policy)
    counts = bdm.InteractionCounts(np.random.default_rng(1).integers(0, 20, (team.n_contexts, 3)).astype(float))
    jm = bdm.JointModel(team, np.asarray(team.task.weights) * 2.5)
    P, R = jm.best_response_mdp(piE, counts.mean())
    ref = mdp.value_iteration(P, R, discount=jm.discount, epsilon=1e-4)
    br = bdm.best_response(jm, piE, counts)
    assert np.array_equal(br.policy, ref.policy) and np.abs(br.V - ref.V).max() < 1e-8
    assert np.abs(br.Q - ref.Q).max() < 1e-8 and br.iterations == ref.iterations
    policy, V, _, _ = solve(FactoredJoint(jm, counts.mean(), expert_policy=piE), V0=ref.V)  # a warm start
    assert np.array_equal(policy, ref.policy)


def test_row_view_shares_the_nonzeros_and_checks_shapes():
    team = TeamModel(TaskConfig(n_balls=3))
    S = team.n_states
    v = row_view(team.E_step, 2 * S, 3 * S)
    assert np.shares_memory(v.data, team.E_step.data) and abs(v - team.E_step[2 * S:3 * S]).max() == 0
    jm = bdm.JointModel(team, team.task.weights)
    with pytest.raises(ValueError, match="expert_policy has shape"):
        FactoredJoint(jm, team.outcome_prob, expert_policy=np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match="outcome_prob must be"):
        FactoredJoint(jm, team.outcome_prob[:2])


def test_scale_benchmark_runs_and_resumes(tmp_path):
    import subprocess
    import sys

    args = [sys.executable, "-m", "benchmarks.scale", "--sizes", "3x2,2x3,3r3x2", "--learning-episodes", "10",
            "--trials", "1", "--out", str(tmp_path)]
    first = subprocess.run(args, capture_output=True, text=True, check=True, timeout=600)
    assert "same policy: True" in first.stdout and "[MET] factored oracle's policy" in first.stdout
    assert "| 3r3x2" in first.stdout and "ROBOTSrBALLSxCOLORS: the two-robot pipeline" in first.stdout
    again = subprocess.run(args, capture_output=True, text=True, check=True, timeout=600)
    assert again.stdout.startswith("resuming: 3 finished sizes")
    bad = subprocess.run(args[:3] + ["--sizes", "12"], capture_output=True, text=True)
    assert bad.returncode != 0 and "expected BALLSxCOLORS" in bad.stderr
