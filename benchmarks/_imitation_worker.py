"""Runs the ``imitation`` library's tabular MCE IRL on a problem exported by
``benchmarks/irl_speed.py``, in imitation's own Python environment.

Standalone on purpose: it runs under the interpreter of a separate venv (imitation 1.0.1 pins
gymnasium 0.29 and stable-baselines3 2.2), so it imports only the standard library, numpy,
torch and imitation/seals, never BallSort.

Usage: ``python _imitation_worker.py PROBLEM.npz RESULT.json``

``PROBLEM.npz`` (read with ``allow_pickle=False``), a state-only finite-horizon problem in
imitation's dense tabular form:

* ``format`` = ``"ballsort-imitation-problem"``, ``version`` = 1;
* ``T_state, T_action, T_next, T_prob``: the non-zeros of the dense ``(S, A, S)`` transition
  tensor ``T[s, a, s']`` (``n_states``, ``n_actions`` give its shape);
* ``obs`` ``(S, K + 1)``: observation of each state; the reward is ``obs[:, :K] @ w +
  obs[:, K]`` (the last column is a fixed offset, its coefficient is not learned);
* ``initial`` ``(S,)``: start distribution; ``demo_om`` ``(S,)``: the demonstrations'
  discounted state occupancy (``discount`` per step, as imitation's ``discounted_sum``);
* ``discount``, ``horizon``; ``init`` ``(K,)`` initial weights; ``l2`` (Adam's
  ``weight_decay``, i.e. the gradient of ``l2 / 2 * ||w||^2``), ``lr`` (Adam's learning rate);
* the stopping rule: ``mu_demo`` ``(K,)`` and ``gap_target``: stop at the first iterate with
  ``||mu_demo - obs[:, :K].T @ Dcum|| <= gap_target``; or after ``max_iter`` iterations, or
  once ``budget_seconds`` have passed since the first iteration started.

One iteration is the step of ``imitation.algorithms.mce_irl.MCEIRL`` (reward of every state
from the reward net, ``mce_partition_fh``, ``mce_occupancy_measures``, the loss
``(Dcum - demo_om) @ r``, backward, optimiser step) with one difference: ``MCEIRL`` lets
``mce_occupancy_measures`` compute the policy itself, and that call drops the discount
(``mce_partition_fh(env, reward=reward)``), so for ``discount < 1`` its gradient is not the
MCE IRL gradient; here the policy comes from ``mce_partition_fh(..., discount=discount)`` and
is passed in.  The two calls and their cost are the same.

``RESULT.json`` (written atomically) holds the per-iteration gap and time, the setup times, the
peak resident memory and the versions.  ``RESULT.json.progress`` gets one JSON line per
iteration while it runs, so a caller that has to stop the worker still has what it measured.
"""

from __future__ import annotations

import json
import os
import resource
import sys
import tempfile
import time

FORMAT = "ballsort-imitation-problem"


def rss_mib(field: str = "VmRSS") -> float:
    """Resident memory of this process (``VmRSS``) or its high-water mark (``VmHWM``), MiB."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def write_json_atomic(path: str, data: dict) -> None:
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix="." + os.path.basename(path), suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=2)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def main(problem_path: str, result_path: str) -> dict:
    t_start = time.perf_counter()
    import importlib.metadata as md

    import numpy as np
    import torch as th
    from imitation.algorithms import mce_irl
    from imitation.rewards import reward_nets
    from seals import base_envs

    th.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "2")))
    rss_imports = rss_mib()
    seconds_imports = time.perf_counter() - t_start

    with np.load(problem_path, allow_pickle=False) as z:
        p = {k: z[k] for k in z.files}
    if str(p.get("format")) != FORMAT or int(p.get("version", -1)) != 1:
        raise SystemExit(f"{problem_path}: not a {FORMAT} version 1 file (format={p.get('format')!r})")
    S, A = int(p["n_states"]), int(p["n_actions"])
    obs = np.ascontiguousarray(p["obs"], dtype=np.float64)
    K = obs.shape[1] - 1
    discount, horizon = float(p["discount"]), int(p["horizon"])
    demo_om, mu_demo = p["demo_om"].astype(np.float64), p["mu_demo"].astype(np.float64)
    gap_target, max_iter, budget = float(p["gap_target"]), int(p["max_iter"]), float(p["budget_seconds"])
    rss_loaded = rss_mib()

    t0 = time.perf_counter()
    T = np.zeros((S, A, S))
    T[p["T_state"], p["T_action"], p["T_next"]] = p["T_prob"]
    seconds_dense = time.perf_counter() - t0

    class LinearReward(reward_nets.RewardNet):
        """``r(s) = obs[s, :K] @ w + obs[s, K]``: linear in the features, fixed offset."""

        def __init__(self, observation_space, action_space, init):
            super().__init__(observation_space, action_space)
            self.w = th.nn.Parameter(th.as_tensor(init, dtype=th.float64).clone())

        def forward(self, state, action, next_state, done):
            return state[:, :K] @ self.w + state[:, K]

    t1 = time.perf_counter()
    env = base_envs.TabularModelPOMDP(transition_matrix=T, observation_matrix=obs, reward_matrix=np.zeros(S),
                                      horizon=horizon, initial_state_dist=p["initial"].astype(np.float64))
    net = LinearReward(env.observation_space, env.action_space, p["init"])
    optimiser = th.optim.Adam(net.parameters(), lr=float(p["lr"]), weight_decay=float(p["l2"]))
    obs_t = th.as_tensor(obs)
    demo_t = th.as_tensor(demo_om)
    seconds_setup = time.perf_counter() - t1

    progress = open(result_path + ".progress", "w")
    progress.write(json.dumps({"event": "start", "seconds_since_process_start": time.perf_counter() - t_start,
                               "peak_rss_mib": rss_mib("VmHWM")}) + "\n")
    progress.flush()
    history = {"feature_gap": [], "seconds_at": [], "iteration_seconds": []}
    reached = None
    t_train = time.perf_counter()
    for it in range(max_iter):
        t_it = time.perf_counter()
        optimiser.zero_grad()
        r = net(obs_t, None, None, None)
        r_np = r.detach().numpy()
        _, _, pi = mce_irl.mce_partition_fh(env, reward=r_np, discount=discount)
        _, Dcum = mce_irl.mce_occupancy_measures(env, pi=pi, discount=discount)
        loss = th.dot(th.as_tensor(Dcum) - demo_t, r)
        loss.backward()
        optimiser.step()
        del pi
        now = time.perf_counter()
        gap = float(np.linalg.norm(mu_demo - obs[:, :K].T @ Dcum))  # of the weights this iteration evaluated
        history["feature_gap"].append(gap)
        history["seconds_at"].append(now - t_train)
        history["iteration_seconds"].append(now - t_it)
        progress.write(json.dumps({"event": "iteration", "iteration": it, "feature_gap": gap, "seconds_at": now - t_train,
                                   "iteration_seconds": now - t_it, "peak_rss_mib": rss_mib("VmHWM")}) + "\n")
        progress.flush()
        if gap <= gap_target:
            reached = now - t_train
            break
        if now - t_train >= budget:
            break
    progress.close()
    n = len(history["feature_gap"])
    result = {
        "format": "ballsort-imitation-result", "version": 1,
        "iterations": n, "reached_gap_target": reached is not None, "seconds_to_gap_target": reached,
        "gap_target": gap_target, "final_feature_gap": history["feature_gap"][-1] if n else None,
        "seconds_per_iteration": (sum(history["iteration_seconds"]) / n) if n else None,
        "seconds_training": time.perf_counter() - t_train, "seconds_setup": seconds_setup,
        "seconds_dense_build": seconds_dense, "seconds_imports": seconds_imports,
        "weights": [float(x) for x in net.w.detach().numpy()],
        "states": S, "actions": A, "features": K, "horizon": horizon, "discount": discount,
        "dense_T_bytes": int(T.nbytes),
        "rss_after_imports_mib": rss_imports, "rss_after_load_mib": rss_loaded, "peak_rss_mib": rss_mib("VmHWM"),
        "history": history,
        "versions": {name: md.version(name) for name in ("imitation", "seals", "gymnasium", "stable-baselines3",
                                                          "torch", "numpy", "scipy")},
        "python": sys.version.split()[0], "torch_threads": th.get_num_threads(),
    }
    write_json_atomic(result_path, result)
    return result


if __name__ == "__main__":
    if len(sys.argv) != 3:
        raise SystemExit("usage: python _imitation_worker.py PROBLEM.npz RESULT.json")
    main(sys.argv[1], sys.argv[2])
