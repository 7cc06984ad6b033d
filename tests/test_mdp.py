"""The tabular MDP toolkit against brute force, hand solutions and Monte Carlo rollouts."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp

from solvers import mdp
from sortenv.discrete_solo import BallSortEnv
from sortenv.tabular import SoloModel


def random_mdp(rng, S, A, k=None):
    """Random MDP in the project's layout: CSR (A*S, S), R (S, A); k successors per row (dense if None)."""
    k = S if k is None else k
    rows = np.repeat(np.arange(A * S), k)
    cols = np.concatenate([rng.choice(S, size=k, replace=False) for _ in range(A * S)])
    vals = rng.dirichlet(np.ones(k), size=A * S).ravel()
    P = sp.csr_matrix((vals, (rows, cols)), shape=(A * S, S))
    R = rng.normal(size=(S, A))
    return P, R


def brute_force(P, R, discount):
    """Optimal values and the set of optimal policies by enumerating every deterministic policy."""
    S, A = R.shape
    Pd = P.toarray().reshape(A, S, S)
    best, values = None, {}
    for pol in itertools.product(range(A), repeat=S):
        pol = np.array(pol)
        P_pi = Pd[pol, np.arange(S)]
        V = np.linalg.solve(np.eye(S) - discount * P_pi, R[np.arange(S), pol])
        values[tuple(pol)] = V
        best = V if best is None else np.maximum(best, V)
    # the optimum is attained by one policy in every state at once
    assert any(np.allclose(V, best, atol=1e-10) for V in values.values())
    return best, values


@pytest.mark.parametrize("S", [3, 4])
@pytest.mark.parametrize("discount", [0.5, 0.95])
def test_value_iteration_matches_brute_force(rng, S, discount):
    P, R = random_mdp(rng, S, 2)
    V_star, values = brute_force(P, R, discount)
    for partial in (0, None):
        res = mdp.value_iteration(P, R, discount=discount, epsilon=1e-8, partial_steps=partial)
        assert np.max(np.abs(res.V - V_star)) <= 0.5e-8 + 1e-12
        # the returned policy is epsilon-optimal
        assert np.max(V_star - values[tuple(res.policy)]) <= 1e-8
        np.testing.assert_allclose(res.Q, mdp.q_values(P, R, res.V, discount=discount))
    pi = mdp.policy_iteration(P, R, discount=discount)
    np.testing.assert_allclose(pi.V, V_star, atol=1e-10)


def test_hand_solved_two_state_mdp():
    # state 0: stay (reward 0) or go to 1 (reward -1); state 1: stay (reward +1) or go to 0 (reward 0)
    # gamma = 0.9: V(1) = 1 / 0.1 = 10, V(0) = max(0.9 V(0), -1 + 0.9 * 10) = 8; policy (go, stay)
    S, A = 2, 2
    stay, go = 0, 1
    P = np.zeros((A * S, S))
    P[stay * S + 0, 0] = 1
    P[stay * S + 1, 1] = 1
    P[go * S + 0, 1] = 1
    P[go * S + 1, 0] = 1
    R = np.array([[0.0, -1.0], [1.0, 0.0]])
    res = mdp.value_iteration(sp.csr_matrix(P), R, discount=0.9, epsilon=1e-9)
    np.testing.assert_allclose(res.V, [8.0, 10.0], atol=1e-9)
    assert res.policy.tolist() == [go, stay]
    np.testing.assert_allclose(res.Q, [[7.2, 8.0], [10.0, 7.2]], atol=1e-8)
    pe = mdp.policy_evaluation(sp.csr_matrix(P), R, np.array([stay, stay]), discount=0.9)
    np.testing.assert_allclose(pe, [0.0, 10.0], atol=1e-12)


def test_greedy_tie_breaking_is_lowest_index_within_tol():
    Q = np.array([[1.0, 1.0, 0.5], [0.0, 2.0, 2.0 + 1e-12], [3.0, 2.0, 3.0 + 1e-3]])
    assert mdp.greedy_policy(Q).tolist() == [0, 1, 2]
    assert mdp.greedy_policy(Q, tol=1e-2).tolist() == [0, 1, 0]


def test_epsilon_optimality_on_sparse_random_mdp(rng):
    P, R = random_mdp(rng, 300, 4, k=3)
    exact = mdp.policy_iteration(P, R, discount=0.97)
    for eps in (1e-2, 1e-6):
        res = mdp.value_iteration(P, R, discount=0.97, epsilon=eps)
        V_pi = mdp.policy_evaluation(P, R, res.policy, discount=0.97)
        assert np.max(exact.V - V_pi) <= eps
        assert np.max(np.abs(res.V - exact.V)) <= eps / 2 + 1e-12
        assert res.residual < eps * 0.03 / 0.97


def test_policy_evaluation_direct_iterative_and_stochastic(rng):
    P, R = random_mdp(rng, 50, 3, k=4)
    pol = rng.integers(3, size=50)
    d = mdp.policy_evaluation(P, R, pol, discount=0.9)
    it = mdp.policy_evaluation(P, R, pol, discount=0.9, method="iterative", epsilon=1e-10)
    np.testing.assert_allclose(d, it, atol=1e-9)
    onehot = np.eye(3)[pol]
    np.testing.assert_allclose(mdp.policy_evaluation(P, R, onehot, discount=0.9), d, atol=1e-10)
    mix = rng.dirichlet(np.ones(3), size=50)
    V = mdp.policy_evaluation(P, R, mix, discount=0.9)
    # Bellman equation of the stochastic policy
    Q = mdp.q_values(P, R, V, discount=0.9)
    np.testing.assert_allclose((mix * Q).sum(axis=1), V, atol=1e-10)
    ev, _ = mdp.evaluate_iterative(mdp.policy_transition(P, mix), mdp.policy_reward(R, mix), discount=0.9)
    np.testing.assert_allclose(ev, V, atol=1e-9)


def test_policy_evaluation_matches_monte_carlo_in_env():
    model = SoloModel()
    g = model.config.discount
    sol = mdp.policy_iteration(model.P, model.reward(), discount=g)
    # a deliberately different policy too: the optimal one but goto_table replaced by extend at home
    other = sol.policy.copy()
    home = (model.loc == model.task.HOME) & ~model.terminal
    other[home] = model.task.EXTEND
    env = BallSortEnv(model=model, observation="index")
    for pol in (sol.policy, other):
        V = mdp.policy_evaluation(model.P, model.reward(), pol, discount=g)
        returns = []
        for ep in range(300):
            s, _ = env.reset(seed=1000 + ep)
            ret, w = 0.0, 1.0
            while True:
                s, r, term, trunc, _ = env.step(int(pol[int(s)]))
                ret += w * r
                w *= g
                if term or trunc:
                    break
            returns.append(ret)
        returns = np.asarray(returns)
        se = returns.std(ddof=1) / np.sqrt(returns.size)
        assert abs(returns.mean() - V[model.start]) < 4 * se + 1e-9, (returns.mean(), V[model.start], se)


def test_soft_value_iteration_tends_to_hard_as_temperature_falls():
    model = SoloModel()
    g = model.config.discount
    R = model.reward()
    hard = mdp.policy_iteration(model.P, R, discount=g)
    gaps = []
    for tau in (1.0, 0.1, 0.01):
        soft = mdp.soft_value_iteration(model.P, R, discount=g, temperature=tau)
        gap = np.max(np.abs(soft.V - hard.V))
        # 0 <= V_soft - V* <= tau log A / (1 - gamma)
        assert np.all(soft.V >= hard.V - 1e-7)
        assert gap <= tau * np.log(model.n_actions) / (1 - g) + 1e-7
        gaps.append(gap)
        np.testing.assert_allclose(soft.policy.sum(axis=1), 1.0, atol=1e-12)
    assert gaps[0] > gaps[1] > gaps[2]
    # at low temperature the soft policy's mode is an optimal action in every non-terminal state
    soft = mdp.soft_value_iteration(model.P, R, discount=g, temperature=1e-3)
    mode = soft.policy.argmax(axis=1)
    live = ~model.terminal
    Qm = hard.Q[live]
    assert np.all(Qm[np.arange(live.sum()), mode[live]] >= Qm.max(axis=1) - 1e-2)


def test_soft_newton_and_sweep_agree(rng):
    P, R = random_mdp(rng, 200, 4, k=3)
    term = np.zeros(200, dtype=bool)
    term[:5] = True
    a = mdp.soft_value_iteration(P, R, discount=0.95, method="newton", terminal=term)
    b = mdp.soft_value_iteration(P, R, discount=0.95, method="sweep", terminal=term, epsilon=1e-10)
    np.testing.assert_allclose(a.V, b.V, atol=1e-8)
    np.testing.assert_allclose(a.V[term], 0.0, atol=1e-12)
    # the soft Bellman equation holds off the terminal states
    lse = np.log(np.exp(a.Q).sum(axis=1))
    np.testing.assert_allclose(a.V[~term], lse[~term], atol=1e-9)


def test_finite_horizon_against_enumeration(rng):
    P, R = random_mdp(rng, 3, 2)
    res = mdp.finite_horizon_value_iteration(P, R, horizon=3, discount=1.0)
    Pd = P.toarray().reshape(2, 3, 3)
    # brute force over all non-stationary deterministic policies for horizon 3
    best = np.full(3, -np.inf)
    for p0, p1, p2 in itertools.product(itertools.product(range(2), repeat=3), repeat=3):
        V = np.zeros(3)
        for pol in (p2, p1, p0):
            pol = np.array(pol)
            V = R[np.arange(3), pol] + Pd[pol, np.arange(3)] @ V
        best = np.maximum(best, V)
    np.testing.assert_allclose(res.V[0], best, atol=1e-12)
    assert res.V.shape == (4, 3) and res.policy.shape == (3, 3)
    np.testing.assert_allclose(res.V[3], 0.0)
    # long discounted horizon approaches the infinite-horizon optimum
    long = mdp.finite_horizon_value_iteration(P, R, horizon=400, discount=0.9)
    inf = mdp.value_iteration(P, R, discount=0.9, epsilon=1e-10)
    np.testing.assert_allclose(long.V[0], inf.V, atol=1e-8)


def test_state_visitation_discounted_and_finite(rng):
    P, R = random_mdp(rng, 40, 3, k=4)
    pol = rng.integers(3, size=40)
    d = mdp.state_visitation(P, pol, 0, discount=0.9)
    assert d.sum() == pytest.approx(10.0)
    dh = mdp.state_visitation(P, pol, 0, discount=0.9, horizon=500)
    np.testing.assert_allclose(d, dh, atol=1e-12)
    d3 = mdp.state_visitation(P, pol, 0, horizon=3)
    assert d3.sum() == pytest.approx(3.0)
    # value = visitation-weighted rewards
    V = mdp.policy_evaluation(P, R, pol, discount=0.9)
    assert d @ mdp.policy_reward(R, pol) == pytest.approx(V[0])


def test_policy_transition_stochastic_fold_matches(rng):
    P, _ = random_mdp(rng, 30, 4, k=3)
    mix = rng.dirichlet(np.ones(4), size=30)
    ref = sum(sp.diags(mix[:, a]) @ P[a * 30:(a + 1) * 30] for a in range(4))
    np.testing.assert_allclose(mdp.policy_transition(P, mix).toarray(), ref.toarray(), atol=1e-15)
    folder = mdp._PolicyFolder(P, 30, 4)
    np.testing.assert_allclose(folder.fold(mix.T.copy()).toarray(), ref.toarray(), atol=1e-15)
    lu = folder.factor(mix.T.copy(), 0.9)
    b = rng.normal(size=30)
    M = np.eye(30) - 0.9 * ref.toarray()
    np.testing.assert_allclose(M @ lu.solve(b), b, atol=1e-12)
    np.testing.assert_allclose(M.T @ lu.solve(b, trans="T"), b, atol=1e-12)


def test_errors_name_the_shapes(rng):
    P, R = random_mdp(rng, 4, 2)
    with pytest.raises(ValueError, match=r"R has shape \(4, 3\)"):
        mdp.value_iteration(P, np.zeros((4, 3)), discount=0.9)
    with pytest.raises(ValueError, match="discount"):
        mdp.value_iteration(P, R, discount=1.0)
    with pytest.raises(ValueError, match="expected \\(A\\*S, S\\)"):
        mdp.check_mdp(sp.csr_matrix(np.zeros((5, 4))))
    with pytest.raises(ValueError, match="policy has shape"):
        mdp.policy_evaluation(P, R, np.zeros(3, dtype=int), discount=0.9)
    with pytest.raises(ValueError, match="method"):
        mdp.policy_evaluation(P, R, np.zeros(4, dtype=int), discount=0.9, method="magic")


def test_visitation_iterative_matches_direct(rng):
    P, _ = random_mdp(rng, 300, 4, k=3)
    mix = rng.dirichlet(np.ones(4), size=300)
    start = rng.dirichlet(np.ones(300))
    direct = mdp.state_visitation(P, mix, start, discount=0.95)
    PT = mdp.policy_transition(P, mix).T.tocsr()
    it, steps = mdp.visitation_iterative(PT, start, discount=0.95, epsilon=1e-10)
    assert steps < 200
    np.testing.assert_allclose(it, direct, atol=1e-9)
