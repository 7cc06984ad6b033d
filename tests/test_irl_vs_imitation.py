"""MaxEnt IRL against imitation: the export to imitation's form is exact, the benchmark says when
imitation is not there (and never falls back to a constant), and, where a venv with imitation
is given (``BALLSORT_IMITATION_PYTHON``), the worker runs the real library on the same problem."""

import json
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from benchmarks import irl_speed
from solvers import mdp
from solvers.irl import IRLProblem

ROOT = Path(__file__).resolve().parents[1]


def tiny_mdp(rng, S=7, A=3, K=3, terminal=True, state_only=False):
    """Random MDP with 3 successors per row; states 0 and 1 terminal (absorbing) if asked."""
    rows = []
    for _ in range(A * S):
        p = np.zeros(S)
        idx = rng.choice(S, size=3, replace=False)
        p[idx] = rng.exponential(size=3)
        rows.append(p / p.sum())
    P = np.array(rows)
    term = np.zeros(S, dtype=bool)
    if terminal:
        term[:2] = True
        for a in range(A):
            P[a * S + np.flatnonzero(term)] = np.eye(S)[np.flatnonzero(term)]
    if state_only:
        phi = np.broadcast_to((rng.random((S, 1, K)) < 0.5).astype(float), (S, A, K)).copy()
    else:
        phi = (rng.random((S, A, K)) < 0.5).astype(float)
    episodes = []
    for _ in range(3):
        s = rng.integers(2 if terminal else 0, S, size=6)
        s[-1] = 0 if terminal else s[-1]  # a demonstrated step in a terminal state is dropped
        episodes.append((s.astype(np.int64), rng.integers(A, size=6).astype(np.int64)))
    return sp.csr_matrix(P), phi, episodes, (term if terminal else None)


def exact_mu(P, phi, theta, discount, terminal, rho0):
    """Our discounted feature expectations of the soft-optimal policy, solved exactly (LU), terminal
    states without outflow and features, as :class:`solvers.irl.IRLProblem` defines them."""
    S, A, K = phi.shape
    ph = phi.copy()
    if terminal is not None:
        ph[terminal] = 0.0
    pi = mdp.soft_value_iteration(P, ph @ theta, discount=discount, terminal=terminal, epsilon=1e-13).policy
    pt = pi.copy()
    if terminal is not None:
        pt[terminal] = 0.0
    P_pi = sp.csr_matrix(sum(P[a * S:(a + 1) * S].multiply(pt[:, [a]]) for a in range(A)))
    d = spla.spsolve(sp.identity(S, format="csc") - discount * P_pi.T.tocsc(), rho0)
    return np.einsum("s,sa,sak->k", d, pt, ph)


def dense(prob):
    S, A = prob["n_states"], prob["n_actions"]
    T = np.zeros((S, A, S))
    T[prob["T_state"], prob["T_action"], prob["T_next"]] = prob["T_prob"]
    return T


def finite_horizon_mce(prob, theta):
    """Reference finite-horizon soft values and discounted occupancy of a state-only dense problem,
    by the recurrences imitation documents (Ziebart 2010, (9.1)-(9.3)): ``V[t, s]``, ``Dcum``."""
    T, H, g = dense(prob), prob["horizon"], prob["discount"]
    K = prob["obs"].shape[1] - 1
    r = prob["obs"][:, :K] @ theta + prob["obs"][:, K]
    S, A = prob["n_states"], prob["n_actions"]
    V = np.zeros((H, S))
    pi = np.zeros((H, S, A))
    nxt = np.zeros(S)
    for t in range(H - 1, -1, -1):
        Q = r[:, None] + (g * (T @ nxt) if t < H - 1 else 0.0)
        m = Q.max(axis=1)
        V[t] = m + np.log(np.exp(Q - m[:, None]).sum(axis=1))
        pi[t] = np.exp(Q - V[t][:, None])
        nxt = V[t]
    D = prob["initial"].copy()
    Dcum = D.copy()
    for t in range(H):
        D = np.einsum("s,sa,sax->x", D, pi[t], T)
        Dcum += g ** (t + 1) * D
    return V, Dcum


@pytest.mark.parametrize("terminal, state_only", [(True, False), (False, False), (False, True)])
def test_export_reproduces_our_values_and_feature_expectations(rng, terminal, state_only):
    P, phi, episodes, term = tiny_mdp(rng, terminal=terminal, state_only=state_only)
    g = 0.9
    prob = irl_speed.imitation_problem(P, phi, episodes, discount=g, terminal=term, horizon_tail=1e-12)
    assert prob["form"] == ("state" if state_only else "embedding")
    S, A, K = phi.shape
    ours = IRLProblem(P, phi, episodes, discount=g, terminal=term, objective="dual")
    K_obs = prob["obs"].shape[1] - 1
    # the demonstrations' feature expectations are ours exactly
    np.testing.assert_allclose(prob["obs"][:, :K_obs].T @ prob["demo_om"], ours.mu_demo, rtol=1e-12, atol=1e-12)
    for theta in (np.zeros(K), rng.normal(size=K)):
        mu = exact_mu(P, phi, theta, g, term, ours.rho0)
        # IRLProblem's own first evaluation at a theta agrees only to ~1e-7 (see the report of issue 17)
        np.testing.assert_allclose(ours.objective(theta)[2], mu, rtol=1e-5)
        V_fh, Dcum = finite_horizon_mce(prob, theta)
        np.testing.assert_allclose(prob["obs"][:, :K_obs].T @ Dcum, mu, rtol=1e-8, atol=1e-8)
        V = mdp.soft_value_iteration(P, phi @ theta, discount=g, terminal=term, epsilon=1e-12).V
        diff = V_fh[0, :S] - V  # the embedding adds one constant (pair-state entropy) to every value
        if state_only:
            np.testing.assert_allclose(diff, 0.0, atol=1e-8)
        else:
            assert np.ptp(diff) < 1e-8
            np.testing.assert_allclose(diff, math.sqrt(g) * math.log(A) / (1 - g), rtol=1e-8)


def test_export_sizes_and_horizon(rng):
    P, phi, episodes, term = tiny_mdp(rng)
    prob = irl_speed.imitation_problem(P, phi, episodes, discount=0.9, terminal=term, horizon_tail=1e-3)
    S, A, _ = phi.shape
    assert prob["n_states"] == S * (1 + A) and prob["horizon"] == 2 * prob["real_horizon"]
    assert prob["real_horizon"] == math.ceil(math.log(1e-3) / math.log(0.9))
    np.testing.assert_allclose(dense(prob).sum(axis=2), 1.0)
    assert irl_speed.dense_bytes(20_000, 8) == 8 * 8 * 20_000**2


def test_npz_export_is_atomic_and_pickle_free(tmp_path, rng):
    P, phi, episodes, term = tiny_mdp(rng)
    prob = irl_speed.imitation_problem(P, phi, episodes, discount=0.9, terminal=term)
    path = irl_speed.write_npz_atomic(tmp_path / "p.npz", prob)
    with np.load(path, allow_pickle=False) as z:
        assert str(z["format"]) == irl_speed.PROBLEM_FORMAT and z["obs"].shape == prob["obs"].shape
    assert os.listdir(tmp_path) == ["p.npz"]


def test_benchmark_without_imitation_says_so(tmp_path, capsys, monkeypatch):
    from benchmarks._common import parse_settings

    monkeypatch.setenv("MPLBACKEND", "Agg")
    cfg = parse_settings(irl_speed.Settings, ["--no-sorting", "--random-states", "48", "--ours-only-states", "",
                                              "--episodes", "4", "--episode-steps", "30", "--out", str(tmp_path),
                                              "--imitation-python", str(tmp_path / "no-such-venv" / "python")])
    irl_speed.main(cfg)
    stdout = capsys.readouterr().out
    r = json.loads((tmp_path / "results.json").read_text())
    assert r["imitation"]["available"] is False and r["imitation"]["reason"].startswith("imitation not available")
    assert "imitation not available" in r["imitation_status"] and "imitation not available" in stdout
    (row,) = r["problems"]
    assert row["imitation"] == {"available": False, "reason": "imitation not available"}
    assert row["ours"]["seconds_per_iteration"] > 0 and row["ours"]["peak_rss_mib"] > 0
    assert not any("ratio" in k for k in row) and r["goals"] == []
    # no constant stands in for a measurement, anywhere
    assert "imitation_seconds_per_iteration" not in json.dumps(r)
    assert (tmp_path / "irl_speed.png").stat().st_size > 0
    from benchmarks import solver_speed
    assert not hasattr(solver_speed, "IMITATION_SECONDS_PER_ITERATION")


IMITATION_PYTHON = os.environ.get("BALLSORT_IMITATION_PYTHON", "")


@pytest.mark.skipif(not IMITATION_PYTHON, reason="BALLSORT_IMITATION_PYTHON is not set: no venv with imitation "
                    "(make one with scripts/imitation_venv.sh and point the variable at its bin/python)")
def test_worker_runs_real_imitation_on_the_same_problem(tmp_path, rng):
    # the embedding with terminal states, the form that needs every part of the export
    P, phi, episodes, term = tiny_mdp(rng, terminal=True)
    g = 0.9
    prob = irl_speed.imitation_problem(P, phi, episodes, discount=g, terminal=term, horizon_tail=1e-8)
    theta = rng.normal(size=phi.shape[2])
    ours = IRLProblem(P, phi, episodes, discount=g, terminal=term, objective="dual")
    mu = exact_mu(P, phi, theta, g, term, ours.rho0)
    path = tmp_path / "p.npz"
    irl_speed.write_npz_atomic(path, dict(prob, mu_demo=ours.mu_demo, gap_target=0.0, init=theta, l2=0.0, lr=0.05,
                                          max_iter=3, budget_seconds=60.0))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([IMITATION_PYTHON, str(irl_speed.WORKER), str(path), str(tmp_path / "r.json")],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["versions"]["imitation"] == "1.0.1" and r["iterations"] == 3
    # imitation's feature gap at our weights is ours, to the horizon's truncation
    assert r["history"]["feature_gap"][0] == pytest.approx(np.linalg.norm(ours.mu_demo - mu), abs=1e-6)
    assert r["peak_rss_mib"] >= r["rss_after_imports_mib"] > 0
