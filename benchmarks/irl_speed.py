"""MaxEnt IRL speed, ours against the ``imitation`` library's tabular MCE IRL, measured side by
side in one run on the same problems, from the same demonstrations, with the same stopping rule.

Problems (the same arrays go to both):

* the default single-robot sorting model (12 balls, two colors, ``S = 1,064``, 8 actions,
  discount 0.99, terminal states), one expert demonstration;
* random sparse MDPs of ``--random-states`` states (8 actions, 4 successors, discount 0.95)
  with ``--features`` binary *state* features, 20 demonstrated episodes of 200 steps from the
  soft-optimal policy of a random reward;
* ``--ours-only-states`` (20,000): ours runs; imitation is not attempted, and the result
  says by arithmetic why (its dense ``(S, A, S)`` float64 tensor against this machine's memory).

Ours: :func:`solvers.irl.maxent_irl` with ``objective="dual"`` (discounted feature matching,
the objective imitation's MCE IRL ascends; L-BFGS-B, ``l2`` ridge).  Imitation (1.0.1):
``benchmarks/_imitation_worker.py`` under ``--imitation-python`` (a venv made by
``scripts/imitation_venv.sh``), which runs ``MCEIRL``'s step with imitation's own
``mce_partition_fh`` and ``mce_occupancy_measures`` and Adam (``--imitation-lr``,
``weight_decay = l2``: the same ridge).  imitation's ``MCEIRL`` computes its policy with
``mce_partition_fh(env, reward=reward)`` *without* the discount, so for discount < 1 its
gradient is not the MCE IRL gradient; the worker passes in the policy of the discounted call.

How imitation gets the same problem.  imitation's MDPs are dense, finite-horizon and their
reward is a function of the state only.  The horizon is ``H = max(ceil(log(tail) /
log(discount)), longest demonstration)`` real steps (``--horizon-tail``: the discounted weight
left beyond ``H`` is at most ``tail`` of the total).  Random MDPs have state features, so they
go over as they are (``T[s, a, s'] = P[a*S + s, s']``, observations ``f[s]``).  The sorting
model's features depend on the action, so it goes over through an exact embedding: one extra
state per ``(s, a)``; from ``s`` action ``a`` leads to ``(s, a)`` surely, from ``(s, a)`` every
action leads to ``P[a*S + s]``; the reward ``phi[s, a] / sqrt(discount)`` sits on ``(s, a)`` and
the discount per embedded step is ``sqrt(discount)`` (``2H`` embedded steps).  The ``A``
identical actions of a pair state add ``log A`` of entropy per real step everywhere, which
changes no policy; our terminal states (value 0, features ignored) become self-loops whose pair
states carry the fixed reward ``-log(A) / sqrt(discount)``, which cancels their own choice
entropy, so their value is that same constant too.  :func:`imitation_problem` builds both forms;
``tests/test_irl_vs_imitation.py`` checks that they reproduce our values and feature
expectations.

The stopping rule of both: the feature-expectation gap ``||mu_demo - mu_theta||`` at most
``--gap`` times ``||mu_demo||``.  "Time to gap" is the time, from the start of the solver's own
setup (ours: :class:`solvers.irl.IRLProblem`; imitation: the environment, reward net and
optimiser, after its dense tensor is filled), to the first iterate whose gap meets it.
imitation runs until then, or ``--imitation-budget-seconds`` (checked after each iteration), or
is stopped at ``--imitation-timeout-seconds``; a ratio from a run that was stopped is a lower
bound and says so.  One iteration: ours an L-BFGS-B iteration (one or more objective
evaluations), imitation an Adam step.  Peak memory: the high-water resident memory (``VmHWM``)
of each solver's own process; ours and imitation each run in a fresh subprocess reading the same
problem from ``.npz`` files.  Ours has one BLAS thread; imitation's dense products get both cores.

Without ``--imitation-python`` the results say "imitation not available" and give ours only.

Run: ``python -m benchmarks.irl_speed --imitation-python /tmp/imitation-venv/bin/python``
(``--quick``, ``--help``).  Writes ``results.json`` and ``irl_speed.png`` to ``--out``.
"""

from __future__ import annotations

import os

if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # ours is single-threaded; see the docstring

import dataclasses  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

from benchmarks._common import (  # noqa: E402
    atomic_write,
    goal,
    goal_lines,
    parse_settings,
    save_png_atomic,
    table,
    versions,
    write_json_atomic,
)

ROOT = Path(__file__).resolve().parents[1]
WORKER = Path(__file__).resolve().with_name("_imitation_worker.py")
PROBLEM_FORMAT = "ballsort-imitation-problem"
OURS_FORMAT = "ballsort-irl-problem"
NOT_AVAILABLE = "imitation not available"


@dataclasses.dataclass
class Settings:
    """MaxEnt IRL, ours against imitation's MCE IRL, side by side in one run."""

    imitation_python: str = ""
    """Python of a venv with imitation 1.0.1 (make it with scripts/imitation_venv.sh); empty: ours only."""
    sorting: bool = True
    """Include the default sorting model (12 balls, one demonstration)."""
    random_states: tuple[int, ...] = (1024, 10_000)
    """State counts of the random MDPs both solvers run."""
    ours_only_states: tuple[int, ...] = (20_000,)
    """State counts of random MDPs only ours runs (imitation's dense tensor: see the results)."""
    n_actions: int = 8
    """Actions of the random MDPs."""
    successors: int = 4
    """Successor states per (state, action) of the random MDPs."""
    features: int = 5
    """Binary state features of the random MDPs."""
    discount: float = 0.95
    """Discount of the random MDPs (the sorting model uses its configured 0.99)."""
    episodes: int = 20
    """Demonstrated episodes on each random MDP."""
    episode_steps: int = 200
    """Steps per demonstrated episode on the random MDPs."""
    l2: float = 1e-3
    """Ridge penalty of both (ours: l2; imitation: Adam's weight_decay)."""
    gap: float = 1e-2
    """Stopping rule of both: feature gap at most this times ||mu_demo||."""
    horizon_tail: float = 1e-3
    """imitation's finite horizon: discounted weight beyond it at most this fraction of the total."""
    imitation_lr: float = 0.05
    """Adam's learning rate for imitation (its default is 0.01)."""
    imitation_max_iter: int = 5000
    """imitation's iteration limit."""
    imitation_budget_seconds: float = 300.0
    """imitation stops after the iteration that passes this many seconds of training."""
    imitation_timeout_seconds: float = 900.0
    """imitation's process is stopped after this many seconds (its result is then a lower bound)."""
    seed: int = 0
    """Seed of the random MDPs and demonstrations."""
    out: str = "results/irl_speed"
    """Output folder for results.json and irl_speed.png."""
    quick: bool = False
    """Tiny settings for a smoke test."""

    def __post_init__(self):
        if self.quick:
            self.sorting, self.random_states, self.ours_only_states = False, (64,), (128,)
            self.episodes, self.episode_steps = 5, 50
            self.imitation_budget_seconds, self.imitation_timeout_seconds = 20.0, 120.0
        if not 0 < self.gap < 1 or not 0 < self.horizon_tail < 1:
            raise ValueError(f"gap={self.gap} and horizon_tail={self.horizon_tail} must be in (0, 1)")


# ----------------------------------------------------------------------------- problems
def random_irl_problem(rng, S, A, k, K, discount, n_episodes, steps):
    """Random sparse MDP with binary *state* features ``phi[s, a] = f[s]`` (so it is in
    imitation's state-only form as it is) and demonstrations from the soft-optimal policy of
    a random reward.  Returns ``(P, phi (S, A, K), episodes)``."""
    from solvers import mdp

    P, _ = mdp.random_mdp(rng, S, A, k)
    f = (rng.random((S, K)) < 0.3).astype(float)
    phi = np.broadcast_to(f[:, None, :], (S, A, K)).copy()
    soft = mdp.soft_value_iteration(P, phi @ rng.normal(size=K), discount=discount, method="sweep")  # no LU fill-in
    cum = np.cumsum(soft.policy, axis=1)
    Pc = P.tocsr()
    episodes = []
    for _ in range(n_episodes):
        s = int(rng.integers(S))
        st, ac = [], []
        for _ in range(steps):
            a = min(int(np.searchsorted(cum[s], rng.random())), A - 1)
            st.append(s)
            ac.append(a)
            lo, hi = Pc.indptr[a * S + s], Pc.indptr[a * S + s + 1]
            s = int(rng.choice(Pc.indices[lo:hi], p=Pc.data[lo:hi]))
        episodes.append((np.array(st, dtype=np.int64), np.array(ac, dtype=np.int64)))
    return Pc, phi, episodes


def sorting_problem(seed):
    """The default sorting model and one expert demonstration: ``(P, phi, episodes, terminal, discount)``."""
    from solvers.agents import ExpertAgent
    from solvers.demos import record_demonstration
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.tabular import SoloModel

    model = SoloModel()
    demo = record_demonstration(BallSortEnv(model=model), ExpertAgent(model), seed=seed)
    return model.P.tocsr(), model.phi, list(demo.episodes()), model.terminal, model.config.discount


# ----------------------------------------------------------------------------- imitation's form
def horizon_for(discount: float, tail: float, episodes) -> int:
    """Real steps ``H``: ``discount^H <= tail`` and every demonstrated step inside the horizon."""
    return max(int(math.ceil(math.log(tail) / math.log(discount))), max(len(s) for s, _ in episodes))


def _clean_episodes(episodes, terminal):
    """Our IRL drops demonstrated steps in terminal states; so does the export."""
    if terminal is None:
        return episodes
    return [(s[~terminal[s]], a[~terminal[s]]) for s, a in episodes]


def imitation_problem(P, phi, episodes, *, discount: float, terminal=None, horizon_tail: float = 1e-3) -> dict:
    """Our IRL problem in imitation's dense, state-only, finite-horizon form (see the module
    docstring): arrays for ``benchmarks/_imitation_worker.py`` (stopping-rule fields excluded).

    Form ``"state"`` when ``phi[s, a]`` does not depend on ``a`` and there are no terminal
    states; otherwise ``"embedding"`` (``S * (1 + A)`` states, discount ``sqrt(discount)``).
    ``T_*`` hold the non-zeros of ``T[s, a, s']``; ``obs`` is ``(S', K + 1)``, its last column the
    fixed reward offset; ``demo_om`` the demos' discounted state occupancy, so that
    ``obs[:, :K].T @ demo_om`` is our ``mu_demo``."""
    P = sp.csr_matrix(P)
    S = P.shape[1]
    A = P.shape[0] // S
    phi = np.asarray(phi, dtype=float)
    K = phi.shape[2]
    term = None if terminal is None or not np.any(terminal) else np.asarray(terminal, dtype=bool)
    episodes = _clean_episodes(episodes, term)
    H = horizon_for(discount, horizon_tail, episodes)
    n_ep = len(episodes)
    coo = P.tocoo()
    row_s, row_a = coo.row % S, coo.row // S
    state_only = term is None and np.array_equal(phi, np.broadcast_to(phi[:, :1], phi.shape))
    if state_only:
        obs = np.concatenate([phi[:, 0, :], np.zeros((S, 1))], axis=1)
        T_state, T_action, T_next, T_prob = row_s, row_a, coo.col, coo.data
        initial = np.zeros(S)
        demo_om = np.zeros(S)
        for s, _ in episodes:
            initial[s[0]] += 1.0 / n_ep
            np.add.at(demo_om, s, discount ** np.arange(s.size) / n_ep)
        return {"format": PROBLEM_FORMAT, "version": 1, "form": "state", "n_states": S, "n_actions": A,
                "T_state": T_state.astype(np.int64), "T_action": T_action.astype(np.int64),
                "T_next": T_next.astype(np.int64), "T_prob": T_prob.astype(float), "obs": obs, "initial": initial,
                "demo_om": demo_om, "discount": float(discount), "horizon": H, "real_horizon": H}
    # embedding: state s stays s; pair (s, a) is S + a * S + s
    g = math.sqrt(discount)
    Sp = S * (1 + A)
    ar = np.arange(S)
    pair = S + np.arange(A)[None, :] * S + ar[:, None]  # (S, A)
    # from s, action a -> (s, a) surely
    t_s = [np.repeat(ar, A)]
    t_a = [np.tile(np.arange(A), S)]
    t_n = [pair.ravel()]
    t_p = [np.ones(S * A)]
    # from (s, a), every action b -> P[a*S + s]; terminal pairs loop back to s
    keep = np.ones(coo.nnz, dtype=bool) if term is None else ~term[row_s]
    src = S + row_a[keep] * S + row_s[keep]
    for b in range(A):
        t_s.append(src)
        t_a.append(np.full(src.size, b))
        t_n.append(coo.col[keep])
        t_p.append(coo.data[keep])
        if term is not None:
            ts = np.flatnonzero(term)
            for a in range(A):
                t_s.append(S + a * S + ts)
                t_a.append(np.full(ts.size, b))
                t_n.append(ts)
                t_p.append(np.ones(ts.size))
    phi_used = phi.copy()
    offset = np.zeros(Sp)
    if term is not None:
        phi_used[term] = 0.0
        offset[pair[term].ravel()] = -math.log(A) / g
    obs = np.zeros((Sp, K + 1))
    obs[pair.ravel(), :K] = phi_used.reshape(S * A, K) / g
    obs[:, K] = offset
    initial = np.zeros(Sp)
    demo_om = np.zeros(Sp)
    for s, a in episodes:
        if s.size == 0:
            continue
        initial[s[0]] += 1.0 / n_ep
        w = discount ** np.arange(s.size) / n_ep
        np.add.at(demo_om, s, w)
        np.add.at(demo_om, pair[s, a], w * g)
    return {"format": PROBLEM_FORMAT, "version": 1, "form": "embedding", "n_states": Sp, "n_actions": A,
            "T_state": np.concatenate(t_s).astype(np.int64), "T_action": np.concatenate(t_a).astype(np.int64),
            "T_next": np.concatenate(t_n).astype(np.int64), "T_prob": np.concatenate(t_p).astype(float),
            "obs": obs, "initial": initial, "demo_om": demo_om, "discount": g, "horizon": 2 * H, "real_horizon": H}


def dense_bytes(n_states: int, n_actions: int) -> int:
    """Bytes of imitation's float64 transition tensor ``(S, A, S)``."""
    return 8 * n_states * n_actions * n_states


def meminfo() -> dict:
    """``MemTotal`` and ``MemAvailable`` of this machine, bytes (empty where /proc is missing)."""
    out = {}
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                key, val = line.split(":")
                if key in ("MemTotal", "MemAvailable"):
                    out[key] = int(val.split()[0]) * 1024
    except OSError:
        pass
    return out


# ----------------------------------------------------------------------------- files
def write_npz_atomic(path, arrays: dict) -> Path:
    """``np.savez`` through :func:`sortenv._io.atomic_write` (strings as numpy unicode, no pickle)."""
    def write(fh):
        buf = io.BytesIO()
        np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
        fh.write(buf.getvalue())

    return atomic_write(path, write, binary=True, suffix=".tmp.npz")


def export_ours(path, P, phi, episodes, *, discount, terminal, l2) -> Path:
    P = sp.csr_matrix(P)
    return write_npz_atomic(path, {
        "format": OURS_FORMAT, "version": 1, "P_data": P.data, "P_indices": P.indices, "P_indptr": P.indptr,
        "P_shape": np.array(P.shape), "phi": np.asarray(phi, dtype=float),
        "ep_states": np.concatenate([s for s, _ in episodes]), "ep_actions": np.concatenate([a for _, a in episodes]),
        "ep_lengths": np.array([len(s) for s, _ in episodes]),
        "terminal": np.zeros(0, dtype=bool) if terminal is None else np.asarray(terminal, dtype=bool),
        "discount": float(discount), "l2": float(l2)})


def _status_mib(pid: int, field: str) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def run_ours_file(problem_path, result_path) -> dict:
    """Our MaxEnt IRL (dual) on an exported problem, in this process (meant for a fresh one):
    one warm-up call, one timed call; per-iteration gaps and times, peak resident memory."""
    from solvers.irl import maxent_irl

    rss_imports = _status_mib(os.getpid(), "VmRSS")
    with np.load(problem_path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    if str(d["format"]) != OURS_FORMAT or int(d["version"]) != 1:
        raise ValueError(f"{problem_path}: not a {OURS_FORMAT} version 1 file")
    P = sp.csr_matrix((d["P_data"], d["P_indices"], d["P_indptr"]), shape=tuple(int(x) for x in d["P_shape"]))
    bounds = np.r_[0, np.cumsum(d["ep_lengths"])]
    episodes = [(d["ep_states"][b0:b1], d["ep_actions"][b0:b1]) for b0, b1 in zip(bounds[:-1], bounds[1:])]
    terminal = d["terminal"] if d["terminal"].size else None
    arrays = {"P": P, "phi": d["phi"], "terminal": terminal}
    kw = dict(discount=float(d["discount"]), objective="dual", l2=float(d["l2"]))
    rss_loaded = _status_mib(os.getpid(), "VmRSS")
    maxent_irl(arrays, episodes, **kw)  # warm-up (imports, caches)
    t0 = time.perf_counter()
    res = maxent_irl(arrays, episodes, **kw)
    total = time.perf_counter() - t0
    h = res.history
    n_it = max(h["iterations"], 1)
    out = {"seconds_total": total, "iterations": h["iterations"], "evaluations": h["n_evaluations"],
           "seconds_per_iteration": h["seconds_optimiser"] / n_it,
           "seconds_per_evaluation": h["seconds_optimiser"] / max(h["n_evaluations"], 1),
           "seconds_setup": h["seconds_setup"], "final_feature_gap": h["final_feature_gap"],
           "demo_feature_norm": float(np.linalg.norm(res.demo_features)), "converged": h["converged"],
           "linear": h["linear"], "weights": res.weights.tolist(),
           "history": {"feature_gap": h["feature_gap"], "seconds_at": h["seconds_at"]},
           "rss_after_imports_mib": rss_imports, "rss_after_load_mib": rss_loaded,
           "peak_rss_mib": _status_mib(os.getpid(), "VmHWM")}
    write_json_atomic(result_path, out)
    return out


def _run_process(cmd, env, result_path: Path, timeout: float) -> dict:
    """Run ``cmd``; its JSON result, or (stopped at ``timeout``) what its progress file holds."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        peak = _status_mib(proc.pid, "VmHWM")
        proc.kill()
        proc.communicate()
        wall = time.perf_counter() - t0
        prog = Path(str(result_path) + ".progress")
        lines = [json.loads(x) for x in prog.read_text().splitlines() if x.strip()] if prog.exists() else []
        start = [x for x in lines if x.get("event") == "start"]
        its = [x for x in lines if x.get("event") == "iteration"]
        return {"stopped_at_timeout": True, "timeout_seconds": timeout, "wall_seconds": wall,
                "iterations": len(its), "progress": its,
                "seconds_training_at_stop": wall - start[0]["seconds_since_process_start"] if start else None,
                "peak_rss_mib": max([peak or 0.0] + [x["peak_rss_mib"] for x in lines])}
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))} failed (exit {proc.returncode}):\n{err[-3000:]}")
    out = json.loads(result_path.read_text())
    out["wall_seconds"] = time.perf_counter() - t0
    return out


def run_ours(problem_path: Path, result_path: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    code = "import sys; from benchmarks.irl_speed import run_ours_file; run_ours_file(sys.argv[1], sys.argv[2])"
    return _run_process([sys.executable, "-c", code, str(problem_path), str(result_path)], env, result_path, 3600)


def imitation_available(python: str) -> tuple[bool, str]:
    """Whether ``python`` runs and imports imitation; ``(ok, version or reason)``."""
    if not python:
        return False, f"{NOT_AVAILABLE}: no --imitation-python given (make a venv with scripts/imitation_venv.sh)"
    if not os.path.exists(python):
        return False, f"{NOT_AVAILABLE}: {python} does not exist (make it with scripts/imitation_venv.sh)"
    try:
        p = subprocess.run([python, "-c", "import importlib.metadata as m, imitation.algorithms.mce_irl; "
                            "print(m.version('imitation'))"], capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return False, f"{NOT_AVAILABLE}: {python} cannot be run ({exc})"
    if p.returncode != 0:
        return False, f"{NOT_AVAILABLE}: {python} cannot import imitation ({p.stderr.strip().splitlines()[-1:]})"
    return True, p.stdout.strip()


def run_imitation(python, problem: dict, work: Path, name: str, cfg: Settings, *, mu_demo, gap_target, init) -> dict:
    path = work / f"{name}.imitation.npz"
    arrays = dict(problem, mu_demo=np.asarray(mu_demo, dtype=float), gap_target=float(gap_target),
                  init=np.asarray(init, dtype=float), l2=cfg.l2, lr=cfg.imitation_lr, max_iter=cfg.imitation_max_iter,
                  budget_seconds=cfg.imitation_budget_seconds)
    write_npz_atomic(path, arrays)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="2", OMP_NUM_THREADS="2", MKL_NUM_THREADS="2")
    env.pop("PYTHONPATH", None)
    result = work / f"{name}.imitation.json"
    out = _run_process([python, str(WORKER), str(path), str(result)], env, result, cfg.imitation_timeout_seconds)
    path.unlink()
    return out


# ----------------------------------------------------------------------------- one problem
def _first_at(gaps, times, target):
    idx = np.flatnonzero(np.asarray(gaps) <= target)
    return float(np.asarray(times)[idx[0]]) if idx.size else None


def compare(name, P, phi, episodes, *, discount, terminal, cfg: Settings, work: Path, imitation: str | None,
            ours_only_reason: str | None = None) -> dict:
    """One problem: ours in a subprocess, then imitation in its own (or the reason it is not run)."""
    S = P.shape[1]
    A = P.shape[0] // S
    ours_path = work / f"{name}.ours.npz"
    export_ours(ours_path, P, phi, episodes, discount=discount, terminal=terminal, l2=cfg.l2)
    ours = run_ours(ours_path, work / f"{name}.ours.json")
    ours_path.unlink()
    ref = ours["demo_feature_norm"]
    target = cfg.gap * ref
    ours["seconds_to_gap"] = _first_at(ours["history"]["feature_gap"], ours["history"]["seconds_at"], target)
    row = {"problem": name, "states": S, "actions": A, "features": phi.shape[2], "discount": discount,
           "gap_target": target, "gap_target_relative": cfg.gap, "ours": ours}
    prob = imitation_problem(P, phi, episodes, discount=discount, terminal=terminal, horizon_tail=cfg.horizon_tail)
    row.update(imitation_form=prob["form"], imitation_states=prob["n_states"], imitation_horizon=prob["horizon"],
               imitation_real_horizon=prob["real_horizon"],
               imitation_dense_T_bytes=dense_bytes(prob["n_states"], prob["n_actions"]))
    if ours_only_reason is not None:
        row["imitation"] = {"available": False, "reason": ours_only_reason}
        return row
    if imitation is None:
        row["imitation"] = {"available": False, "reason": NOT_AVAILABLE}
        return row
    im = run_imitation(imitation, prob, work, name, cfg, mu_demo=_mu_demo(prob), gap_target=target,
                       init=np.zeros(phi.shape[2]))
    im["available"] = True
    row["imitation"] = im
    row.update(_ratios(ours, im))
    return row


def _mu_demo(prob):
    K = prob["obs"].shape[1] - 1
    return prob["obs"][:, :K].T @ prob["demo_om"]


def _ratios(ours, im) -> dict:
    """imitation / ours, per iteration and to the gap; ``*_lower_bound`` when imitation was stopped
    (then its time is what it spent without finishing, so the true ratio is at least this)."""
    out = {}
    if im.get("stopped_at_timeout"):
        its = im["progress"]
        spent = im["seconds_training_at_stop"] or 0.0  # training time before it was stopped
        if its:  # complete iterations were measured
            per_it, lower = float(np.mean([x["iteration_seconds"] for x in its])), False
        else:  # its first iteration had not finished: it takes at least this long
            per_it, lower = spent, True
        out.update(imitation_seconds_per_iteration=per_it, ratio_per_iteration=per_it / ours["seconds_per_iteration"],
                   ratio_per_iteration_is_lower_bound=lower)
        if ours["seconds_to_gap"]:
            out["ratio_to_gap"] = spent / ours["seconds_to_gap"]
            out["ratio_to_gap_is_lower_bound"] = True
        return out
    out["imitation_seconds_per_iteration"] = im["seconds_per_iteration"]
    out["ratio_per_iteration"] = im["seconds_per_iteration"] / ours["seconds_per_iteration"]
    out["ratio_per_iteration_is_lower_bound"] = False
    if ours["seconds_to_gap"]:
        reached = im["reached_gap_target"]
        t_im = im["seconds_setup"] + (im["seconds_to_gap_target"] if reached else im["seconds_training"])
        out["ratio_to_gap"] = t_im / ours["seconds_to_gap"]
        out["ratio_to_gap_is_lower_bound"] = not reached
    return out


# ----------------------------------------------------------------------------- main
def main(cfg: Settings) -> dict:
    t_start = time.perf_counter()
    ok, info = imitation_available(cfg.imitation_python)
    imitation = cfg.imitation_python if ok else None
    mem = meminfo()
    rows = []
    with tempfile.TemporaryDirectory(prefix="irl_speed_") as tmp:
        work = Path(tmp)
        if cfg.sorting:
            P, phi, eps, term, g = sorting_problem(cfg.seed)
            rows.append(compare(f"solo 12 balls (S={P.shape[1]})", P, phi, eps, discount=g, terminal=term, cfg=cfg,
                                work=work, imitation=imitation))
            print(f"done: {rows[-1]['problem']}", flush=True)
        rng = np.random.default_rng(cfg.seed + 1)
        for S, only in [(s, False) for s in cfg.random_states] + [(s, True) for s in cfg.ours_only_states]:
            P, phi, eps = random_irl_problem(rng, S, cfg.n_actions, cfg.successors, cfg.features, cfg.discount,
                                             cfg.episodes, cfg.episode_steps)
            reason = None
            if only:
                need = dense_bytes(S, cfg.n_actions)
                reason = (f"not attempted: imitation's dense transition tensor alone is {S}^2 x {cfg.n_actions} x 8 B = "
                          f"{need / 2**30:.1f} GiB (arithmetic, not an allocation), against this machine's "
                          f"{mem.get('MemTotal', 0) / 2**30:.1f} GiB total and "
                          f"{mem.get('MemAvailable', 0) / 2**30:.1f} GiB available at the start of this run"
                          + (": it does not fit" if need > mem.get("MemAvailable", 0) else ""))
            rows.append(compare(f"random S={S}, K={cfg.features}", P, phi, eps, discount=cfg.discount, terminal=None,
                                cfg=cfg, work=work, imitation=imitation, ours_only_reason=reason))
            print(f"done: {rows[-1]['problem']}", flush=True)
            del P, phi
    goals = []
    targets = {1024: 30.0, 10_000: 100.0}
    for r in rows:
        want = targets.get(r["states"])
        if want is None or "ratio_per_iteration" not in r:
            continue
        for key, what in (("ratio_per_iteration", "per iteration"), ("ratio_to_gap", "to equal feature gap")):
            if key in r:
                bound = " (lower bound: imitation stopped)" if r.get(key + "_is_lower_bound") else ""
                goals.append(goal(f"IRL ours faster than imitation {what}, {r['problem']}{bound}", r[key], want,
                                  higher_is_better=True, unit="x"))
    vers = versions()
    result = {"benchmark": "irl_speed", "settings": dataclasses.asdict(cfg), "versions": vers,
              "imitation": {"available": ok, "version" if ok else "reason": info, "python": cfg.imitation_python},
              "machine_memory_bytes": mem, "problems": rows, "goals": goals,
              "wall_seconds": time.perf_counter() - t_start}
    if not ok:
        result["imitation_status"] = info
    out = Path(cfg.out)
    write_json_atomic(out / "results.json", result)
    _plot(result, out / "irl_speed.png")
    _print(result)
    return result


def _plot(r, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    rows = r["problems"]
    x = np.arange(len(rows))
    ax.bar(x - 0.2, [p["ours"]["seconds_per_iteration"] for p in rows], 0.4, label="ours (L-BFGS-B iteration)")
    im = [p.get("imitation_seconds_per_iteration", np.nan) for p in rows]
    ax.bar(x + 0.2, im, 0.4, label="imitation 1.0.1 (Adam step)")
    ax.set_yscale("log")
    ax.set_xticks(x, [p["problem"] for p in rows], rotation=15, fontsize=8)
    ax.set_ylabel("seconds per iteration")
    ax.set_title("MaxEnt IRL, measured in one run" + ("" if r["imitation"]["available"] else f" ({NOT_AVAILABLE})"))
    ax.legend()
    save_png_atomic(fig, path)
    plt.close(fig)


def _fmt(v, lower=False):
    if v is None:
        return "-"
    return (">= " if lower else "") + f"{v:.4g}"


def _print(r):
    if not r["imitation"]["available"]:
        print(f"\n{r['imitation']['reason']}")
    lines = []
    for p in r["problems"]:
        o, im = p["ours"], p["imitation"]
        if im.get("available"):
            stopped = im.get("stopped_at_timeout", False)
            im_it = _fmt(p.get("imitation_seconds_per_iteration"), p.get("ratio_per_iteration_is_lower_bound"))
            im_gap = "-" if stopped or not im["reached_gap_target"] else im["seconds_setup"] + im["seconds_to_gap_target"]
            im_cells = [im_it, im_gap, im["iterations"], _fmt(im.get("peak_rss_mib")),
                        _fmt(p.get("ratio_per_iteration"), p.get("ratio_per_iteration_is_lower_bound")),
                        _fmt(p.get("ratio_to_gap"), p.get("ratio_to_gap_is_lower_bound"))]
        else:
            im_cells = ["-", "-", "-", "-", "-", "-"]
        lines.append([p["problem"], f"{p['imitation_form']} S'={p['imitation_states']} H={p['imitation_horizon']}",
                      o["seconds_per_iteration"], _fmt(o["seconds_to_gap"]), o["iterations"], o["peak_rss_mib"]]
                     + im_cells)
    print(f"\nMaxEnt IRL to feature gap <= {r['settings']['gap']:g} ||mu_demo||, ours vs imitation "
          f"({r['imitation'].get('version', 'not available')}), same run")
    print(table(lines, ["problem", "imitation's form", "ours s/iter", "ours s to gap", "ours iters", "ours peak MiB",
                        "imitation s/iter", "imitation s to gap", "imitation iters", "imitation peak MiB",
                        "x per iter", "x to gap"]))
    for p in r["problems"]:
        if not p["imitation"].get("available") and p["imitation"]["reason"] != NOT_AVAILABLE:
            print(f"{p['problem']}: imitation {p['imitation']['reason']}")
        elif p["imitation"].get("stopped_at_timeout"):
            print(f"{p['problem']}: imitation stopped at {p['imitation']['timeout_seconds']:.0f} s after "
                  f"{p['imitation']['iterations']} complete iterations; its figures are lower bounds")
    print("\n" + goal_lines(r["goals"]))
    print(f"\nwall time {r['wall_seconds']:.1f} s; load average at start {r['versions'].get('load_average_1min')} "
          f"on {r['versions']['cpus']} cpus; results in {os.path.join(r['settings']['out'], 'results.json')}")


if __name__ == "__main__":
    main(parse_settings(Settings))
