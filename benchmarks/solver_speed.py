"""Speed of our value iteration against ``mdpsolver`` (C++ modified policy iteration) and the
memory bandwidth of one sweep against a numpy copy.

Problems: the single-robot model at 12, 24 and 48 balls (two colors, discount 0.99) and
random sparse MDPs (``--random-states``, 8 actions, 4 successors with exponential
probabilities, normal rewards, discount 0.99).  Both solvers get the same tolerance
``epsilon``; ours is :func:`solvers.mdp.value_iteration` (modified VI, span stopping rule,
``epsilon``-optimal by construction), mdpsolver runs ``algorithm="mpi"``, ``update="standard"``
(span-norm stopping) with its default partial-evaluation limit, both with its OpenMP
threads (``parallel=True``, two cores) and serially; the ratio is taken against the faster
of the two (on this 2-core machine the threaded mode was the slower one, by far, whenever
another process was busy).  Both results are
checked against a reference (exact policy iteration on the sorting models, our value
iteration at ``epsilon / 1000`` on the random ones): the sup-norm value error and the
sub-optimality of each returned policy (evaluated exactly or to ``epsilon / 1000``).

Times are wall-clock seconds of the solve call only (model construction, and mdpsolver's
Python-list input, are excluded), best of ``--repeats``.  The sweep bandwidth counts the
bytes a fused Bellman sweep must stream: ``P``'s data, column indices and row pointers,
``R``, and ``V`` read and written once; the copy bandwidth is ``2 * nbytes / time`` of
``np.copyto`` on an array of the same size as ``P``'s data.

MaxEnt IRL's speed, against the ``imitation`` library measured in the same run, is
``benchmarks/irl_speed.py``.

Run: ``python -m benchmarks.solver_speed`` (``--quick``, ``--help``).  Writes
``results.json`` and ``solver_speed.png`` to ``--out``.
"""

from __future__ import annotations

import os

if __name__ == "__main__":
    # our solvers are single-threaded; OpenBLAS threads on small kernels only add contention
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "2")  # mdpsolver's OpenMP threads: both cores

import dataclasses  # noqa: E402
import gc  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks._common import (  # noqa: E402
    goal,
    goal_lines,
    parse_settings,
    save_png_atomic,
    table,
    versions,
    write_json_atomic,
)
from solvers.mdp import random_mdp  # noqa: E402


@dataclasses.dataclass
class Settings:
    """Value iteration against mdpsolver and sweep bandwidth."""

    solo_balls: tuple[int, ...] = (12, 24, 48)
    """Ball counts of the single-robot models (two colors)."""
    random_states: tuple[int, ...] = (10_000, 100_000, 1_000_000)
    """State counts of the random sparse MDPs."""
    n_actions: int = 8
    """Actions of the random MDPs."""
    successors: int = 4
    """Successor states per (state, action) of the random MDPs."""
    discount: float = 0.99
    """Discount of the random MDPs (the sorting models use their configured 0.99)."""
    epsilon: float = 1e-3
    """Tolerance given to both solvers (our policy is epsilon-optimal in sup-norm)."""
    repeats: int = 3
    """Timed repetitions per solve (the best is reported)."""
    mdpsolver: bool = True
    """Run mdpsolver (off: only our solver)."""
    seed: int = 0
    """Seed of the random MDPs."""
    out: str = "results/solver_speed"
    """Output folder for results.json and solver_speed.png."""
    quick: bool = False
    """Tiny settings for a smoke test."""

    def __post_init__(self):
        if self.quick:
            self.solo_balls, self.random_states, self.repeats = (4,), (2_000,), 1


# ----------------------------------------------------------------------------- problems
def solo_mdp(n_balls):
    from sortenv.tabular import SoloModel
    from sortenv.task import TaskConfig

    m = SoloModel(TaskConfig(n_balls=n_balls))
    return m.P, m.reward(), m.config.discount


def _mdpsolver_input(P, R):
    """mdpsolver's nested lists [state][action][successor] from our action-major CSR."""
    S, A = R.shape
    P = P.tocsr()
    lengths = np.diff(P.indptr)
    if np.all(lengths == lengths[0]):
        k = int(lengths[0])
        probs = P.data.reshape(A, S, k).transpose(1, 0, 2).tolist()
        cols = P.indices.reshape(A, S, k).transpose(1, 0, 2).tolist()
    else:
        data, ind, ptr = P.data.tolist(), P.indices.tolist(), P.indptr.tolist()
        probs = [[data[ptr[a * S + s]:ptr[a * S + s + 1]] for a in range(A)] for s in range(S)]
        cols = [[ind[ptr[a * S + s]:ptr[a * S + s + 1]] for a in range(A)] for s in range(S)]
    return R.tolist(), probs, cols


def _best(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        gc.collect()
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _reference(P, R, discount, eps, exact):
    from solvers import mdp

    if exact:
        return mdp.policy_iteration(P, R, discount=discount).V
    return mdp.value_iteration(P, R, discount=discount, epsilon=eps / 1000).V


def _policy_value(P, R, policy, discount, eps, exact):
    from solvers import mdp

    if exact:
        return mdp.policy_evaluation(P, R, policy, discount=discount)
    V, _ = mdp.evaluate_iterative(mdp.policy_transition(P, policy), mdp.policy_reward(R, policy),
                                  discount=discount, epsilon=eps / 1000)
    return V


def sweep_bandwidth(P, R, discount, repeats=5):
    """Seconds per Bellman sweep, streamed bytes, and a numpy copy's bandwidth on this machine."""
    S, A = R.shape
    Rt = np.ascontiguousarray(R.T)
    V = np.zeros(S)
    n_rep = max(repeats, int(2e8 // max(P.nnz * 12, 1)))

    def sweep():
        Qt = (P @ V).reshape(A, S)
        Qt *= discount
        Qt += Rt
        return Qt.max(axis=0)

    sweep()
    t, _ = _best(lambda: [sweep() for _ in range(n_rep)], 3)
    t_sweep = t / n_rep
    bytes_sweep = P.data.nbytes + P.indices.nbytes + P.indptr.nbytes + R.nbytes + 2 * V.nbytes
    src = np.random.default_rng(0).random(max(P.data.size, 1 << 22))
    dst = np.empty_like(src)
    n_copy = max(3, int(4e8 // src.nbytes))
    tc, _ = _best(lambda: [np.copyto(dst, src) for _ in range(n_copy)], 3)
    t_copy = tc / n_copy
    bw_sweep = bytes_sweep / t_sweep
    bw_copy = 2 * src.nbytes / t_copy
    return {"sweep_seconds": t_sweep, "sweep_bytes": int(bytes_sweep), "sweep_GBps": bw_sweep / 1e9,
            "copy_GBps": bw_copy / 1e9, "copy_bytes": int(2 * src.nbytes), "fraction_of_copy": bw_sweep / bw_copy}


def solve_both(name, P, R, discount, cfg, exact):
    from solvers import mdp

    S, A = R.shape
    eps = cfg.epsilon
    t_ours, res = _best(lambda: mdp.value_iteration(P, R, discount=discount, epsilon=eps), cfg.repeats)
    V_ref = _reference(P, R, discount, eps, exact)
    row = {"problem": name, "states": S, "actions": A, "nnz": int(P.nnz), "ours_seconds": t_ours,
           "ours_backups": res.iterations, "ours_sweeps": res.sweeps,
           "ours_value_error": float(np.max(np.abs(res.V - V_ref))),
           "ours_policy_suboptimality": float(np.max(V_ref - _policy_value(P, R, res.policy, discount, eps, exact)))}
    row.update(sweep_bandwidth(P, R, discount))
    if cfg.mdpsolver:
        import mdpsolver

        t0 = time.perf_counter()
        rewards, probs, cols = _mdpsolver_input(P, R)
        row["mdpsolver_input_seconds"] = time.perf_counter() - t0
        best = {}
        for parallel in (True, False):
            times, runtimes = [], []
            for _ in range(cfg.repeats):
                m = mdpsolver.model()
                m.mdp(discount=discount, rewards=rewards, tranMatProbs=probs, tranMatColumns=cols)
                gc.collect()
                t0 = time.perf_counter()
                m.solve(algorithm="mpi", tolerance=eps, update="standard", verbose=False, parallel=parallel)
                times.append(time.perf_counter() - t0)
                runtimes.append(m.getRuntime())
            tag = "parallel" if parallel else "serial"
            V_m = np.asarray(m.getValueVector(), dtype=float)
            pol_m = np.asarray(m.getPolicy(), dtype=np.int64)
            del m
            gc.collect()
            best[tag] = float(min(times))
            row.update({f"mdpsolver_{tag}_seconds": float(min(times)),
                        f"mdpsolver_{tag}_reported_runtime_ms": float(min(runtimes)),
                        f"mdpsolver_{tag}_value_error": float(np.max(np.abs(V_m - V_ref))),
                        f"mdpsolver_{tag}_policy_suboptimality":
                            float(np.max(V_ref - _policy_value(P, R, pol_m, discount, eps, exact)))})
        del rewards, probs, cols
        fastest = min(best, key=best.get)
        row.update(mdpsolver_seconds=best[fastest], mdpsolver_fastest_mode=fastest,
                   mdpsolver_value_error=row[f"mdpsolver_{fastest}_value_error"],
                   mdpsolver_policy_suboptimality=row[f"mdpsolver_{fastest}_policy_suboptimality"],
                   ratio_ours_to_mdpsolver=t_ours / best[fastest])
    return row


# ----------------------------------------------------------------------------- main
def main(cfg: Settings) -> dict:
    t_start = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    rows = []
    for n in cfg.solo_balls:
        P, R, g = solo_mdp(n)
        rows.append(solve_both(f"solo {n} balls", P, R, g, cfg, exact=True))
        print(f"done: solo {n} balls", flush=True)
    for S in cfg.random_states:
        P, R = random_mdp(rng, S, cfg.n_actions, cfg.successors)
        g = cfg.discount
        rows.append(solve_both(f"random {S}", P, R, g, cfg, exact=False))
        del P, R
        gc.collect()
        print(f"done: random {S}", flush=True)
    goals = []
    if cfg.mdpsolver:
        worst = max(rows, key=lambda r: r["ratio_ours_to_mdpsolver"])
        goals.append(goal(f"solve time ours / mdpsolver, worst problem ({worst['problem']})",
                          worst["ratio_ours_to_mdpsolver"], 1.0, higher_is_better=False, unit="x"))
        for r in rows:
            goals.append(goal(f"solve time ours / mdpsolver, {r['problem']}", r["ratio_ours_to_mdpsolver"], 1.0,
                              higher_is_better=False, unit="x"))
    big = max(rows, key=lambda r: r["nnz"])
    goals.append(goal(f"sweep bandwidth / copy bandwidth ({big['problem']})", big["fraction_of_copy"], 0.5,
                      higher_is_better=True))
    result = {"benchmark": "solver_speed", "settings": dataclasses.asdict(cfg), "versions": versions("mdpsolver"),
              "solves": rows, "goals": goals, "wall_seconds": time.perf_counter() - t_start}
    out = Path(cfg.out)
    write_json_atomic(out / "results.json", result)
    _plot(result, out / "solver_speed.png")
    _print(result)
    return result


def _plot(r, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    rows = r["solves"]
    nnz = [x["nnz"] for x in rows]
    axes[0].loglog(nnz, [x["ours_seconds"] for x in rows], "o-", label="ours (modified VI)")
    if rows and "mdpsolver_seconds" in rows[0]:
        axes[0].loglog(nnz, [x["mdpsolver_serial_seconds"] for x in rows], "s-", label="mdpsolver serial")
        axes[0].loglog(nnz, [x["mdpsolver_parallel_seconds"] for x in rows], "^-", label="mdpsolver 2 threads")
    axes[0].set_xlabel("non-zeros of P")
    axes[0].set_ylabel("seconds per solve")
    axes[0].legend()
    axes[0].set_title(f"epsilon = {r['settings']['epsilon']:g}")
    axes[1].semilogx(nnz, [x["fraction_of_copy"] for x in rows], "o-")
    axes[1].axhline(0.5, color="gray", ls="--", label="goal")
    axes[1].set_xlabel("non-zeros of P")
    axes[1].set_ylabel("sweep bandwidth / copy bandwidth")
    axes[1].legend()
    save_png_atomic(fig, path)
    plt.close(fig)


def _print(r):
    rows = r["solves"]
    has_m = rows and "mdpsolver_seconds" in rows[0]
    hdr = ["problem", "states", "nnz", "ours s", "backups/sweeps", "ours |V-V*|", "ours subopt"]
    if has_m:
        hdr += ["mdpsolver s (threads/serial)", "mdpsolver |V-V*|", "mdpsolver subopt", "ours/mdpsolver"]
    hdr += ["us/sweep", "sweep GB/s", "copy GB/s", "sweep/copy"]
    out = []
    for x in rows:
        line = [x["problem"], x["states"], x["nnz"], x["ours_seconds"], f"{x['ours_backups']}/{x['ours_sweeps']}",
                x["ours_value_error"], x["ours_policy_suboptimality"]]
        if has_m:
            line += [f"{x['mdpsolver_parallel_seconds']:.4g}/{x['mdpsolver_serial_seconds']:.4g}",
                     x["mdpsolver_value_error"], x["mdpsolver_policy_suboptimality"], x["ratio_ours_to_mdpsolver"]]
        line += [1e6 * x["sweep_seconds"], x["sweep_GBps"], x["copy_GBps"], x["fraction_of_copy"]]
        out.append(line)
    print(f"\nvalue iteration, epsilon = {r['settings']['epsilon']:g} (times: best of {r['settings']['repeats']})")
    print(table(out, hdr))
    print("\n" + goal_lines(r["goals"]))
    print(f"\nwall time {r['wall_seconds']:.1f} s; load average at start {r['versions'].get('load_average_1min')} "
          f"on {r['versions']['cpus']} cpus; results in {os.path.join(r['settings']['out'], 'results.json')}")


if __name__ == "__main__":
    main(parse_settings(Settings))
