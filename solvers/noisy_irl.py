"""IRL that knows its observer can be wrong: MaxEnt IRL by Monte Carlo EM over the true steps.

The watching robot records each demonstrated step through an observer that misreads it with a
known (or calibrated) noise model, :class:`solvers.demos.DemoNoise`: a state is misread with
probability ``p_state`` (one field changed to another valid value), an action with
probability ``p_action`` (another action, uniformly).  Naive IRL takes the readings as the
truth and learns a reward that explains actions the expert never took in states it was never
in.  Here the true steps are latent variables of a hidden Markov model whose chain is the known
dynamics ``P`` driven by the MaxEnt model of the expert ``pi_theta``, and whose emissions are
the noise model:

* the observation model: ``O_s[s, o] = P(read state o | true state s)``, ``O_a[a, o]`` likewise
  (:func:`observation_matrices`, exact for :class:`~solvers.demos.DemoNoise`'s draw, rejection of
  invalid readings included; a test checks it against the noise's own sampler);
* E-step: forward filtering, backward sampling (FFBS) of ``n_samples`` true trajectories per
  episode from the posterior under the current ``pi_theta`` (an episode that ended with the
  table sorted ended in a terminal state; the start state is what the observation says, under a
  uniform prior);
* M-step: MaxEnt IRL (:func:`solvers.irl.maxent_irl`, the likelihood objective) on the sampled
  true trajectories, warm-started from the previous weights.

This is Monte Carlo EM (Wei and Tanner, 1990) on the marginal likelihood of the observations;
each iteration's samples come from a generator seeded once (``rng``), so runs repeat exactly.
It starts from naive IRL on the readings, and stops after ``em_iterations`` or when the greedy
policy of the learned reward stops changing.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse as sp

from solvers.irl import IRLResult, maxent_irl

__all__ = ["NoisyIRLResult", "ffbs", "noise_aware_irl", "observation_matrices"]


@dataclasses.dataclass(frozen=True)
class NoisyIRLResult:
    """Result of :func:`noise_aware_irl`."""

    irl: IRLResult
    """The last M-step's IRL result (weights, reward, policies, history)."""
    naive: IRLResult
    """IRL on the readings taken as the truth (the EM's starting point)."""
    iterations: int
    """EM iterations run."""
    policy_changes: list
    """Per EM iteration, the number of states whose greedy action changed."""
    repaired_steps: float
    """Mean share of demonstrated steps whose sampled true (state, action) differs from the reading,
    at the last E-step."""
    seconds: float

    @property
    def weights(self) -> np.ndarray:
        return self.irl.weights

    @property
    def policy(self) -> np.ndarray:
        return self.irl.policy


def observation_matrices(model, noise) -> tuple[sp.csr_matrix, np.ndarray]:
    """``(O_s (S, S) CSR, O_a (A, A))``: probability of each reading given the truth under ``noise``
    (``p_state``, ``p_action``) as :meth:`solvers.demos.DemoNoise.apply` draws it on ``model``'s codec.

    A misread state changes one field (uniform over fields with two or more values) to another
    value (uniform), the draw repeated until the tuple is a valid state: so given a misread, the
    reading is a valid single-field neighbour with probability proportional to ``1 / (r_f - 1)``.
    """
    codec = model.codec
    S, A = model.n_states, model.n_actions
    p, q = float(noise.p_state), float(noise.p_action)
    rows, cols, vals = [np.arange(S)], [np.arange(S)], [np.full(S, 1.0 - p)]
    if p > 0:
        nb_rows, nb_cols, nb_w = [], [], []
        tab, place = codec.table, codec.place
        full = tab @ place
        for f, r in enumerate(codec.radices.tolist()):
            if r < 2:
                continue
            for shift in range(1, r):
                new_val = (tab[:, f] + shift) % r
                cand = full + (new_val - tab[:, f]) * place[f]
                s2 = codec.state_of_full[cand]
                ok = s2 >= 0
                nb_rows.append(np.flatnonzero(ok))
                nb_cols.append(s2[ok])
                nb_w.append(np.full(int(ok.sum()), 1.0 / (r - 1)))
        nr, nc, nw = (np.concatenate(x) for x in (nb_rows, nb_cols, nb_w))
        total = np.bincount(nr, weights=nw, minlength=S)
        if np.any(total[np.unique(nr)] <= 0) or np.unique(nr).size != S:  # pragma: no cover - every state has one
            raise ValueError("a state has no valid single-field neighbour: the state-noise model cannot misread it")
        rows.append(nr)
        cols.append(nc)
        vals.append(p * nw / total[nr])
    O_s = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(S, S))
    O_a = np.full((A, A), q / (A - 1) if A > 1 else 0.0)
    np.fill_diagonal(O_a, 1.0 - q if A > 1 else 1.0)
    return O_s, O_a


def ffbs(P, policy: np.ndarray, O_s, O_a: np.ndarray, obs_states: np.ndarray, obs_actions: np.ndarray, *,
         rng: np.random.Generator, n_samples: int, final_mask: np.ndarray | None = None):
    """``(states (n, T), actions (n, T), log_likelihood)``: ``n_samples`` true trajectories of one
    episode drawn from the posterior, and the log marginal likelihood of its readings (uniform prior
    over the first state).

    Args:
        P: CSR ``(A*S, S)`` dynamics (action-major), the chain the true states follow.
        policy: ``(S, A)`` the expert model's action probabilities.
        O_s, O_a: the observation matrices (:func:`observation_matrices`).
        obs_states, obs_actions: the episode's readings ``(T,)``.
        final_mask: ``(S,)`` bool, where the state after the last step must lie (e.g. terminal), or None.
    """
    S, A = policy.shape
    T = len(obs_states)
    O_sc, Pc = O_s.tocsc(), P.tocsc()

    def column(M, j: int) -> tuple[np.ndarray, np.ndarray]:  # rows and values of column j of a CSC matrix
        lo, hi = M.indptr[j], M.indptr[j + 1]
        return M.indices[lo:hi], M.data[lo:hi]

    def like(o: int) -> np.ndarray:  # P(reading o | true state) for every true state
        out = np.zeros(S)
        rows, vals = column(O_sc, int(o))
        out[rows] = vals
        return out

    g = np.empty((T, A, S))  # g[t, a, s] ∝ p(s_t = s, a_t = a | readings up to and including step t)
    f = like(obs_states[0]) / S
    loglik = 0.0
    for t in range(T):
        if f.sum() <= 0:
            raise ValueError(f"step {t}: the readings are impossible under the dynamics and the noise model")
        loglik += np.log(f.sum())
        f /= f.sum()
        g[t] = (f[:, None] * policy * O_a[:, int(obs_actions[t])][None, :]).T
        loglik += np.log(g[t].sum())
        g[t] /= g[t].sum()
        nxt = P.T @ g[t].ravel()  # (S,): predicted next true state
        f = nxt * (like(obs_states[t + 1]) if t + 1 < T else (final_mask if final_mask is not None else 1.0))
    if f.sum() <= 0:
        raise ValueError("the episode's end is impossible under the dynamics and the noise model")
    loglik += np.log(f.sum())
    states = np.empty((n_samples, T), dtype=np.int64)
    actions = np.empty((n_samples, T), dtype=np.int64)
    nxt = rng.choice(S, size=n_samples, p=f / f.sum())
    for t in range(T - 1, -1, -1):
        gt = g[t].ravel()
        for j in np.unique(nxt).tolist():  # the samples that share a successor share its column of P
            who = np.flatnonzero(nxt == j)
            rows, vals = column(Pc, j)
            w = gt[rows] * vals
            pick = rows[rng.choice(rows.size, size=who.size, p=w / w.sum())]
            actions[who, t], states[who, t] = np.divmod(pick, S)
        nxt = states[:, t]
    return states, actions, float(loglik)


def noise_aware_irl(model, demos, noise, *, rng: np.random.Generator, n_samples: int = 16, em_iterations: int = 8,
                    **irl_kwargs) -> NoisyIRLResult:
    """MaxEnt IRL from readings taken through ``noise`` (a :class:`~solvers.demos.DemoNoise`), by Monte
    Carlo EM over the true steps (see the module docstring).

    Args:
        model: a :class:`sortenv.tabular.SoloModel` (``.P``, ``.phi``, ``.codec``, ``.terminal``).
        demos: :class:`solvers.demos.Demonstrations` (``.states``/``.actions`` are the readings).
        noise: the observer's noise model (``p_state``, ``p_action``), known or calibrated.
        rng: the generator of every posterior sample.
        n_samples: true trajectories sampled per episode at each E-step.
        em_iterations: at most this many EM iterations.
        irl_kwargs: passed to :func:`solvers.irl.maxent_irl` (``l2``, ``discount``, ...).
    """
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy Generator, got {type(rng).__name__}")
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 1:
        raise ValueError(f"n_samples={n_samples!r} is invalid: a positive integer")
    if isinstance(em_iterations, bool) or not isinstance(em_iterations, int) or em_iterations < 0:
        raise ValueError(f"em_iterations={em_iterations!r} is invalid: a non-negative integer")
    t0 = time.perf_counter()
    episodes = list(demos.episodes())
    naive = maxent_irl(model, demos, **irl_kwargs)
    if noise.p_state == 0 and noise.p_action == 0:
        return NoisyIRLResult(naive, naive, 0, [], 0.0, time.perf_counter() - t0)
    O_s, O_a = observation_matrices(model, noise)
    ctx = {"P": model.P.tocsr(), "O_s": O_s, "O_a": O_a, "episodes": episodes, "rng": rng, "n_samples": n_samples,
           "finals": [model.terminal if bool(t) else None for t in np.asarray(demos.terminated)]}
    # EM is local: from the naive model the posterior can keep "explaining" a misread by the preference it
    # taught; from the uninformed expert (uniform actions) the dynamics and the noise model decide alone.
    # Both are run; the one whose model makes the readings more likely is kept.
    runs = [_em(model, naive, None, ctx, em_iterations, irl_kwargs),
            _em(model, naive, np.full((model.n_states, model.n_actions), 1.0 / model.n_actions), ctx, em_iterations,
                irl_kwargs)]
    res, changes, repaired, _ = max(runs, key=lambda r: r[3])
    return NoisyIRLResult(res, naive, len(changes), changes, repaired, time.perf_counter() - t0)


def _e_step(policy: np.ndarray, ctx: dict) -> tuple[list, float, float]:
    """Sampled true episodes under ``policy``, the share of steps they change, the readings' log likelihood."""
    sampled, differ, total, loglik = [], 0, 0, 0.0
    for (s_obs, a_obs), fin in zip(ctx["episodes"], ctx["finals"]):
        st, ac, ll = ffbs(ctx["P"], policy, ctx["O_s"], ctx["O_a"], s_obs, a_obs, rng=ctx["rng"],
                          n_samples=ctx["n_samples"], final_mask=fin)
        sampled += list(zip(st, ac))
        differ += int(((st != s_obs[None]) | (ac != a_obs[None])).sum())
        total += st.size
        loglik += ll
    return sampled, differ / total, loglik


def _em(model, naive: IRLResult, policy0, ctx: dict, iterations: int, irl_kwargs: dict):
    """EM from the naive result (its soft policy, or ``policy0`` for the first E-step):
    ``(result, policy changes per iteration, repaired share, log likelihood of the readings)``."""
    res, changes, repaired, policy = naive, [], 0.0, policy0
    for _ in range(iterations):
        sampled, repaired, _ = _e_step(res.soft_policy if policy is None else policy, ctx)
        policy = None
        new = maxent_irl(model, sampled, init=res.weights, **irl_kwargs)
        changes.append(int((new.policy != res.policy).sum()))
        res = new
        if changes[-1] == 0 and len(changes) > 1:
            break
    _, _, loglik = _e_step(res.soft_policy, dict(ctx, n_samples=1))
    return res, changes, repaired, loglik
