"""Learning while deployed: posterior draws, counts kept across tasks, the exploration bonus."""

import numpy as np
import pytest

from solvers import ba_dec_mdp as bdm
from solvers.agents import ExpertAgent
from solvers.bayes_adaptive import DeployedLearner, deploy, posterior_sample
from sortenv.discrete_team_v0 import parallel_env
from sortenv.task import long_table_task
from sortenv.team import TeamModel


@pytest.fixture(scope="module")
def small():
    cfg = long_table_task(n_balls=4, spread_levels=3)
    team = TeamModel(cfg)
    expert = ExpertAgent(cfg)
    return cfg, team, expert, bdm.expert_joint_policy(team, expert.policy), bdm.JointModel(team, np.array(cfg.weights))


def test_posterior_draws_have_the_dirichlet_mean():
    counts = bdm.InteractionCounts(np.array([[8.0, 1.0, 0.0], [0.0, 0.0, 3.0]]), 1.0)
    rng = np.random.default_rng(0)
    draws = np.stack([posterior_sample(counts, rng) for _ in range(20_000)])
    assert np.allclose(draws.sum(axis=2), 1.0)
    assert np.abs(draws.mean(axis=0) - counts.mean()).max() < 0.01


def test_a_deployed_learner_keeps_what_it_learns_from_task_to_task(small):
    cfg, team, expert, aE, jm = small
    prior = bdm.InteractionCounts.empty(team.n_contexts)
    env = parallel_env(cfg, model=team)
    L = DeployedLearner(jm, aE, prior, planner="beb", rng=np.random.default_rng(0), bonus=50.0)
    recs = deploy(env, expert, L, tasks=4, seed=0)
    counted = [r["interacting_counted"] for r in recs]
    assert counted == sorted(counted) and counted[-1] > 0  # a big bonus makes it try the table beside the expert
    assert prior.counts.sum() == 0  # its starting counts are copied, not changed
    assert L.tasks == 4


def test_certainty_equivalence_from_the_prior_never_learns_and_the_bonus_fades(small):
    cfg, team, expert, aE, jm = small
    env = parallel_env(cfg, model=team)
    ce = DeployedLearner(jm, aE, bdm.InteractionCounts.empty(team.n_contexts), planner="ce", rng=np.random.default_rng(0))
    recs = deploy(env, expert, ce, tasks=3, seed=0)
    assert all(r["interacting_counted"] == 0 for r in recs)  # every interaction looks risky: it never tries one
    known = bdm.InteractionCounts(np.full((team.n_contexts, 3), 1e6), 1.0)
    beb = DeployedLearner(jm, aE, known, planner="beb", rng=np.random.default_rng(0))
    assert np.abs(beb._bonus()).max() < 1e-5  # with everything known, BEB is certainty equivalence


def test_bad_arguments(small):
    _, team, _, aE, jm = small
    prior = bdm.InteractionCounts.empty(team.n_contexts)
    with pytest.raises(ValueError, match="planner='ucb' is invalid"):
        DeployedLearner(jm, aE, prior, planner="ucb", rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="rng must be a numpy Generator"):
        DeployedLearner(jm, aE, prior, planner="psrl", rng=1)
