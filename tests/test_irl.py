"""MaxEnt IRL: exact gradients, recovery of the expert's policy, and the metrics."""

import gymnasium as gym
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import sortenv  # noqa: F401  (registers BallSort-v0)
from solvers import mdp
from solvers.agents import ExpertAgent
from solvers.demos import record_demonstration
from solvers.irl import IRLProblem, maxent_irl
from solvers.metrics import expert_solution, inverse_learning_error, policy_divergence, reachable_states
from sortenv.discrete_solo import BallSortEnv
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig

SWAPPED = TaskConfig(weights={"RedInRed": -10, "GreenInGreen": 10, "RedInGreen": 10, "GreenInRed": -10,
                              "ActionPenalty": -1})


@pytest.fixture(scope="module")
def default_model():
    return SoloModel()


def demos_for(model, seed, n_episodes=1, weights=None):
    agent = ExpertAgent(model, weights=weights)
    env = BallSortEnv(model=model)
    return record_demonstration(env, agent, seed=seed, n_episodes=n_episodes)


@pytest.mark.parametrize("objective", ["likelihood", "dual"])
@pytest.mark.parametrize("linear", ["direct", "iterative"])
def test_gradient_matches_finite_differences(rng, objective, linear):
    model = SoloModel(TaskConfig(n_balls=4))
    demo = demos_for(model, seed=3)
    prob = IRLProblem(model.P, model.phi, list(demo.episodes()), discount=model.config.discount,
                      terminal=model.terminal, l2=0.05, objective=objective, linear=linear, epsilon=1e-12)
    theta = rng.normal(size=model.task.n_features) * 2.0
    f0, g0, _ = prob.objective(theta)
    h = 1e-4
    fd = np.empty_like(theta)
    for k in range(theta.size):
        e = np.zeros_like(theta)
        e[k] = h
        fd[k] = (prob.objective(theta + e)[0] - prob.objective(theta - e)[0]) / (2 * h)
    np.testing.assert_allclose(g0, fd, rtol=1e-5, atol=1e-6)


def test_dual_gradient_is_feature_expectation_gap(default_model):
    demo = demos_for(default_model, seed=0)
    prob = IRLProblem(default_model.P, default_model.phi, list(demo.episodes()),
                      discount=default_model.config.discount, terminal=default_model.terminal, objective="dual")
    theta = np.array([3.0, 2.0, -1.0, -1.0, -0.5])
    _, grad, mu = prob.objective(theta)
    np.testing.assert_allclose(-grad, prob.mu_demo - mu, atol=1e-12)
    # mu from the visitation of the soft policy, independently
    soft = mdp.soft_value_iteration(default_model.P, default_model.phi @ theta, discount=0.99,
                                    terminal=default_model.terminal)
    pol = soft.policy.copy()
    P_pi = mdp.policy_transition(default_model.P, pol)
    live = ~default_model.terminal
    M = (sp.identity(default_model.n_states) - 0.99 * sp.diags(live.astype(float)) @ P_pi).T.tocsc()
    d = spla.spsolve(M, prob.rho0)
    mu_ref = np.einsum("s,sa,sak->k", d * live, pol, default_model.phi)
    np.testing.assert_allclose(mu, mu_ref, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_one_demonstration_recovers_the_default_policy(default_model, seed):
    demo = demos_for(default_model, seed=seed)
    assert demo.n_episodes == 1 and demo.terminated.all()
    res = maxent_irl(default_model, demo)
    assert res.history["converged"], res.history["message"]
    assert policy_divergence(default_model, res.policy) == 0.0
    ile = inverse_learning_error(default_model, res.policy)
    assert ile["ile_normalised"] < 1e-6
    w = res.weights
    # correct sorts are worth more than the actions they take; every action is penalised
    assert w[0] > 0 and w[1] > 0 and w[4] < 0
    np.testing.assert_allclose(res.soft_policy.sum(axis=1), 1.0, atol=1e-12)
    h = res.history
    assert len(h["grad_norm"]) == len(h["feature_gap"]) == len(h["objective"]) == h["iterations"] + 1
    assert h["objective"][-1] < h["objective"][0]


def test_irl_learns_swapped_preferences_from_the_env():
    """An expert who wants red balls in the green bin: IRL must learn that, not assume matching."""
    model = SoloModel(SWAPPED)
    demo = demos_for(model, seed=5)
    res = maxent_irl(model, demo)
    assert policy_divergence(model, res.policy) == 0.0
    f = model.task.features
    w = dict(zip(f, res.weights))
    assert w["RedInGreen"] > w["RedInRed"]
    assert w["GreenInGreen"] > w["GreenInRed"]
    # and the default-task optimum would diverge badly for this expert
    default_policy = expert_solution(SoloModel()).policy
    assert policy_divergence(model, default_policy) > 0.05


def test_many_demonstrations_and_arrays_input(default_model):
    demo = demos_for(default_model, seed=7, n_episodes=4)
    res = maxent_irl(default_model, demo)
    assert policy_divergence(default_model, res.policy) == 0.0
    arrays = {"P": [default_model.P_action(a) for a in range(default_model.n_actions)], "phi": default_model.phi,
              "terminal": default_model.terminal, "discount": 0.99}
    res2 = maxent_irl(arrays, list(demo.episodes()))
    np.testing.assert_allclose(res2.weights, res.weights, rtol=1e-6, atol=1e-6)


def test_metrics_zero_for_expert_ties_and_positive_for_bad(default_model):
    sol = expert_solution(default_model)
    assert policy_divergence(default_model, sol.policy) == 0.0
    assert inverse_learning_error(default_model, sol.policy)["ile"] == pytest.approx(0.0, abs=1e-9)
    # an action within tol of the best is not divergence (ties); beyond tol it is
    reach = reachable_states(default_model, sol.policy)
    Q = sol.Q[reach]
    order = np.argsort(-Q, axis=1, kind="stable")
    gap = Q[np.arange(reach.size), order[:, 0]] - Q[np.arange(reach.size), order[:, 1]]
    i = int(np.argmin(gap))
    other = sol.policy.copy()
    other[reach[i]] = order[i, 1]
    assert policy_divergence(default_model, other, tol=gap[i] / 2) == pytest.approx(1 / reach.size)
    assert policy_divergence(default_model, other, tol=gap[i] * 2) == 0.0
    share, states = policy_divergence(default_model, other, tol=gap[i] / 2, return_states=True)
    assert states.tolist() == [reach[i]]
    noop = np.full(default_model.n_states, default_model.task.NOOP)
    assert policy_divergence(default_model, noop) == 1.0
    bad = inverse_learning_error(default_model, noop)
    assert bad["ile"] > 1.0 and 0 < bad["ile_normalised"] <= 1.0 + 1e-9
    assert bad["start_gap"] == pytest.approx(sol.V[default_model.start])


def test_irl_errors():
    model = SoloModel(TaskConfig(n_balls=2))
    with pytest.raises(ValueError, match="demos must be"):
        maxent_irl(model, [])
    with pytest.raises(ValueError, match="objective"):
        maxent_irl(model, [(np.array([model.start]), np.array([0]))], objective="magic")
    with pytest.raises(ValueError, match="outside"):
        maxent_irl(model, [(np.array([10**6]), np.array([0]))])


def test_gym_make_env_records_too():
    env = gym.make("BallSort-v0")
    demo = record_demonstration(env, ExpertAgent(), seed=11)
    assert demo.terminated.all()


def test_the_gradient_at_a_new_theta_belongs_to_the_returned_policy():
    # the Newton loop's last factorisation is of the policy soft_solve returns, so the successor features
    # solved with it are that policy's: the first evaluation at a new theta matches a tight reference
    # (its likelihood gradient was off by 3.4e-8 when the newer backup's policy was paired with the older LU)
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.tabular import SoloModel

    m = SoloModel()
    eps = list(record_demonstration(BallSortEnv(m.config), ExpertAgent(m.config), seed=0).episodes())
    kw = dict(discount=m.config.discount, terminal=m.terminal, objective="likelihood", linear="direct")
    theta0, theta1 = np.array([1.0, 1.0, -1.0, -1.0, -0.5]), np.array([8.0, 6.0, -3.0, -2.0, -1.0])
    ref = IRLProblem(m.P, m.phi, eps, epsilon=1e-13, **kw)
    for _ in range(3):
        exact = ref.objective(theta1)
    prob = IRLProblem(m.P, m.phi, eps, **kw)
    prob.objective(theta0)
    first = prob.objective(theta1)
    assert np.abs(first[1] - exact[1]).max() < 1e-8 and np.abs(first[2] - exact[2]).max() < 1e-8


def test_unregularised_dual_says_why_it_diverges():
    """Issue 13: with l2=0 the dual on one 4-ball demonstration (discount 0.9) ran its weights to 1e29
    silently.  It has no finite maximiser there, and the result now says along which directions."""
    from solvers.irl import DualUnboundedWarning

    model = SoloModel(TaskConfig(n_balls=4, discount=0.9))
    demo = demos_for(model, seed=0)
    with pytest.warns(DualUnboundedWarning, match="no finite maximiser") as rec:
        res = maxent_irl(model, demo, objective="dual", l2=0.0)
    names = {r["name"] for r in res.history["unbounded"]}
    # a correct expert never mis-sorts: the wrong sorts are at the least any policy achieves
    assert {"-feature 2", "-feature 3"} <= names
    assert "less RedInGreen" in str(rec[0].message) and "l2 > 0" in str(rec[0].message)
    for r in res.history["unbounded"]:
        assert r["demo"] >= r["best"] - 1e-6 * (1 + abs(r["best"]))
    # the default ridge keeps it finite, and then nothing is reported
    ok = maxent_irl(model, demo, objective="dual")
    assert ok.history["unbounded"] == [] and np.abs(ok.weights).max() < 1e4


def test_unregularised_dual_converges_where_the_demonstrations_are_interior(rng):
    """Many episodes of a soft-optimal expert on a random MDP with dense features: the demonstrated
    feature counts lie inside what policies achieve, the l2=0 dual converges, reports nothing and
    recovers the weights that generated the demonstrations."""
    from solvers.irl import dual_unbounded_directions

    S, A, K, discount = 12, 3, 3, 0.8
    P, _ = mdp.random_mdp(rng, S, A, 4)
    phi = rng.uniform(size=(S, A, K))
    theta_true = np.array([1.0, -0.5, 0.3])
    soft = mdp.soft_value_iteration(P, phi @ theta_true, discount=discount)
    Pd = P.toarray().reshape(A, S, S)
    n, T = 1000, 40  # 1,000 episodes of 40 steps (0.8^40: the truncation is negligible), sampled in lockstep
    states, actions = np.empty((n, T), dtype=np.int64), np.empty((n, T), dtype=np.int64)
    s = rng.integers(S, size=n)
    for t in range(T):
        a = (rng.random(n)[:, None] > np.cumsum(soft.policy[s], axis=1)).sum(axis=1)
        states[:, t], actions[:, t] = s, a
        s = (rng.random(n)[:, None] > np.cumsum(Pd[a, s], axis=1)).sum(axis=1)
    episodes = list(zip(states, actions))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = maxent_irl({"P": P, "phi": phi, "discount": discount}, episodes, objective="dual", l2=0.0)
    assert res.history["converged"] and res.history["unbounded"] == []
    prob = IRLProblem(P, phi, episodes, discount=discount, objective="dual")
    assert dual_unbounded_directions(prob, res.weights) == []
    np.testing.assert_allclose(res.weights, theta_true, atol=0.25)
