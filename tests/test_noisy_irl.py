"""Noise-aware IRL: the observation model is the noise's own, the posterior sampler is exact on
a chain small enough to enumerate, and EM repairs a demonstration that naive IRL misreads."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp

from solvers.agents import ExpertAgent
from solvers.demos import DemoNoise, record_demonstration
from solvers.metrics import policy_divergence
from solvers.noisy_irl import ffbs, noise_aware_irl, observation_matrices
from sortenv.discrete_solo import BallSortEnv
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig


@pytest.fixture(scope="module")
def small():
    return SoloModel(TaskConfig(n_balls=2))


def test_observation_matrices_match_the_noise_sampler(small):
    noise = DemoNoise(p_state=0.3, p_action=0.2)
    O_s, O_a = observation_matrices(small, noise)
    assert np.allclose(O_s.sum(axis=1), 1.0) and np.allclose(O_a.sum(axis=1), 1.0)
    rng = np.random.default_rng(0)
    n = 40_000
    for s in (small.start, 7, small.n_states - 3):
        read, acts = noise.apply(small, np.full(n, s), np.full(n, 2), rng)
        freq = np.bincount(read, minlength=small.n_states) / n
        assert np.abs(freq - O_s[s].toarray().ravel()).max() < 0.01, s
        assert np.abs(np.bincount(acts, minlength=small.n_actions) / n - O_a[2]).max() < 0.01


def test_ffbs_samples_the_exact_posterior_of_a_tiny_chain():
    # 3 states, 2 actions, random dynamics, policy and noise: enumerate every true path of 3 steps
    rng = np.random.default_rng(1)
    S, A, T = 3, 2, 3
    blocks = [rng.dirichlet(np.ones(S), size=S) for _ in range(A)]
    P = sp.csr_matrix(np.vstack(blocks))
    pi = rng.dirichlet(np.ones(A), size=S)
    O_s = sp.csr_matrix(rng.dirichlet(np.ones(S) * 3, size=S))
    O_a = rng.dirichlet(np.ones(A) * 3, size=A)
    os_, oa = np.array([0, 2, 1]), np.array([1, 0, 1])
    final = np.array([True, False, True])
    post = {}
    for path in itertools.product(range(S), range(A), range(S), range(A), range(S), range(A), range(S)):
        s, a, last = path[0:6:2], path[1:6:2], path[6]
        if not final[last]:
            continue
        p = 1.0
        for t in range(T):
            p *= O_s[s[t], os_[t]] * pi[s[t], a[t]] * O_a[a[t], oa[t]]
            p *= blocks[a[t]][s[t], s[t + 1] if t + 1 < T else last]
        post[(s, a)] = post.get((s, a), 0.0) + p
    z = sum(post.values())
    st, ac, loglik = ffbs(P, pi, O_s, O_a, os_, oa, rng=np.random.default_rng(2), n_samples=60_000, final_mask=final)
    assert loglik == pytest.approx(np.log(z / S))  # the readings' marginal likelihood, uniform first state
    emp = {}
    for k in range(st.shape[0]):
        key = (tuple(st[k]), tuple(ac[k]))
        emp[key] = emp.get(key, 0) + 1
    for key, p in post.items():
        assert abs(emp.get(key, 0) / st.shape[0] - p / z) < 0.01, key


def test_noise_aware_irl_repairs_what_naive_irl_misreads():
    m = SoloModel()
    noise = DemoNoise(p_state=0.1, p_action=0.1)
    demo = record_demonstration(BallSortEnv(m.config), ExpertAgent(m.config), seed=3, noise=noise)
    res = noise_aware_irl(m, demo, noise, rng=np.random.default_rng(3))
    assert policy_divergence(m, res.naive.policy) > 0.05  # the readings mislead naive IRL on this seed
    assert policy_divergence(m, res.policy) == 0.0
    assert 0.1 < res.repaired_steps < 0.35  # about 19 % of the steps were misread (state or action)


def test_bad_arguments_are_refused(small):
    demo = record_demonstration(BallSortEnv(small.config), ExpertAgent(small.config), seed=0)
    with pytest.raises(ValueError, match="rng must be a numpy Generator"):
        noise_aware_irl(small, demo, DemoNoise(0.1, 0.1), rng=0)
    with pytest.raises(ValueError, match="n_samples=0 is invalid"):
        noise_aware_irl(small, demo, DemoNoise(0.1, 0.1), rng=np.random.default_rng(0), n_samples=0)
    clean = noise_aware_irl(small, demo, DemoNoise(), rng=np.random.default_rng(0))
    assert clean.iterations == 0 and clean.irl is clean.naive  # nothing to repair without noise
