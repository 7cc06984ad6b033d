"""How well MaxEnt IRL recovers the expert from watching it sort the table (paper Sec. IV-B).

In each trial (one seed) the expert (:class:`solvers.agents.ExpertAgent`, optimal under the
true weights) sorts 12 balls once in ``BallSort-v0``; the learner runs
:func:`solvers.irl.maxent_irl` on that single demonstration and plays the optimal policy of
the learned reward.  Reported: inverse learning error (ILE, L2 over all states, and
normalised by ``||V*||``), policy divergence (share of reachable states where the learned
action is not optimal), the learned weights against the true ones (up to scale), next to the
paper's figures (ILE 1.55 +- 1.59, divergence 1.71 % +- 0.99 %).  Then a grid of divergence
against the number of demonstrations and the observation noise, the discounted dual
objective on the same trials for comparison, and timings at larger sizes.

Run: ``python -m benchmarks.irl_accuracy`` (``--quick`` for a smoke run, ``--help`` for the
settings).  Writes ``results.json`` and ``irl_accuracy.png`` to ``--out``.
"""

from __future__ import annotations

import os

if __name__ == "__main__":
    # the solvers are single-threaded; OpenBLAS threads on these small kernels only add contention
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import dataclasses  # noqa: E402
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

PAPER = {"ile_mean": 1.55, "ile_std": 1.59, "divergence_mean": 0.0171, "divergence_std": 0.0099}


@dataclasses.dataclass
class Settings:
    """MaxEnt IRL accuracy over many seeded trials (paper Sec. IV-B)."""

    trials: int = 100
    """Trials (seeds) of the main experiment: one demonstration, no noise."""
    n_balls: int = 12
    """Balls on the table in the main experiment."""
    objective: str = "likelihood"
    """IRL objective: 'likelihood' (causal log-likelihood) or 'dual' (discounted feature matching)."""
    l2: float = 1e-3
    """Ridge penalty of the IRL weights."""
    dual_trials: int = 100
    """Trials of the comparison run with the other objective (0 to skip)."""
    demo_counts: tuple[int, ...] = (1, 2, 5, 10)
    """Numbers of demonstrations on the curve."""
    noise_levels: tuple[float, ...] = (0.0, 0.05, 0.1)
    """Observation noise levels on the curve: each recorded state and action is misread with this probability."""
    curve_trials: int = 30
    """Trials per (demonstrations, noise) point of the curve."""
    sizes: tuple[str, ...] = ("12x2", "24x2", "48x2", "12x3")
    """Problem sizes timed as BALLSxCOLORS."""
    size_trials: int = 3
    """IRL runs per problem size."""
    seed: int = 0
    """Base seed: trial i uses seed + i (curve and size runs use offsets 10000 and 20000)."""
    out: str = "results/irl_accuracy"
    """Output folder for results.json and irl_accuracy.png."""
    quick: bool = False
    """Tiny settings for a smoke test."""

    def __post_init__(self):
        if self.objective not in ("likelihood", "dual"):
            raise ValueError(f"--objective={self.objective!r}: expected 'likelihood' or 'dual'")
        if self.trials < 1:
            raise ValueError("--trials must be >= 1")
        if self.quick:
            self.trials, self.dual_trials, self.curve_trials, self.size_trials = 3, 2, 1, 1
            self.demo_counts, self.noise_levels, self.sizes = (1, 2), (0.0, 0.1), ("12x2", "6x3")


def _config(size: str):
    from sortenv.task import TaskConfig

    balls, colors = (int(x) for x in size.lower().split("x"))
    names = ("red", "green", "blue", "yellow", "purple")[:colors]
    return TaskConfig(n_balls=balls, colors=names)


def run_trial(model, agent, env, *, seed, n_demos=1, noise=0.0, objective="likelihood", l2=1e-3, expert=None):
    """One trial: record, learn, measure.  Returns a dict of figures."""
    from solvers.demos import DemoNoise, record_demonstration
    from solvers.irl import maxent_irl
    from solvers.metrics import inverse_learning_error, policy_divergence

    nm = DemoNoise(p_state=noise, p_action=noise) if noise > 0 else None
    demo = record_demonstration(env, agent, seed=seed, n_episodes=n_demos, noise=nm)
    t0 = time.perf_counter()
    res = maxent_irl(model, demo, objective=objective, l2=l2)
    dt = time.perf_counter() - t0
    ile = inverse_learning_error(model, res.policy, expert=expert)
    div = policy_divergence(model, res.policy, expert=expert)
    return {"seed": seed, "steps": len(demo), "ile": ile["ile"], "ile_normalised": ile["ile_normalised"],
            "ile_reachable": ile["ile_reachable"], "start_gap": ile["start_gap"], "divergence": div,
            "weights": res.weights.tolist(), "seconds": dt, "iterations": res.history["iterations"],
            "evaluations": res.history["n_evaluations"], "converged": res.history["converged"],
            "final_grad_norm": res.history["final_grad_norm"], "final_feature_gap": res.history["final_feature_gap"]}


def _summary(trials: list[dict]) -> dict:
    def ms(k):
        v = np.array([t[k] for t in trials], dtype=float)
        return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0

    out = {}
    for k in ("ile", "ile_normalised", "ile_reachable", "divergence", "seconds", "iterations"):
        out[k + "_mean"], out[k + "_std"] = ms(k)
    div = np.array([t["divergence"] for t in trials])
    out["zero_divergence_trials"] = int((div == 0).sum())
    out["trials"] = len(trials)
    out["seconds_median"] = float(np.median([t["seconds"] for t in trials]))
    out["seconds_max"] = float(np.max([t["seconds"] for t in trials]))
    out["converged"] = int(sum(t["converged"] for t in trials))
    return out


def _weights_summary(trials, true_w, names):
    W = np.array([t["weights"] for t in trials])
    tw = np.asarray(true_w, dtype=float)
    unit = W / np.linalg.norm(W, axis=1, keepdims=True)
    cos = unit @ (tw / np.linalg.norm(tw))
    # scaled so that the action penalty matches the true one (the natural unit of this task)
    ap = W[:, -1:]
    scaled = W * (tw[-1] / np.where(ap != 0, ap, np.nan))
    return {"names": list(names), "true": tw.tolist(), "mean": W.mean(axis=0).tolist(), "std": W.std(axis=0).tolist(),
            "scaled_to_true_action_penalty_mean": np.nanmean(scaled, axis=0).tolist(),
            "scaled_to_true_action_penalty_std": np.nanstd(scaled, axis=0).tolist(),
            "cosine_to_true_mean": float(cos.mean()), "cosine_to_true_min": float(cos.min())}


def _sweep_time(model, repeats=200):
    """Seconds per Bellman backup (one sweep) of value iteration on the true reward."""
    from solvers import mdp

    S, A = model.n_states, model.n_actions
    Rt = np.ascontiguousarray(model.reward().T)
    V = mdp.policy_iteration(model.P, model.reward(), discount=model.config.discount).V
    P = model.P
    t0 = time.perf_counter()
    for _ in range(repeats):
        Qt = (P @ V).reshape(A, S)
        Qt *= 0.99
        Qt += Rt
        Qt.max(axis=0)
    return (time.perf_counter() - t0) / repeats


def main(cfg: Settings) -> dict:
    from solvers.agents import ExpertAgent
    from solvers.metrics import expert_solution
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.tabular import SoloModel

    t_start = time.perf_counter()
    model = SoloModel(_config(f"{cfg.n_balls}x2"))
    agent = ExpertAgent(model)
    env = BallSortEnv(model=model)
    expert = expert_solution(model)
    other = "dual" if cfg.objective == "likelihood" else "likelihood"

    # main experiment
    main_trials = [run_trial(model, agent, env, seed=cfg.seed + i, objective=cfg.objective, l2=cfg.l2, expert=expert)
                   for i in range(cfg.trials)]
    main_sum = _summary(main_trials)
    weights = _weights_summary(main_trials, model.task.weights, model.task.features)
    comp_trials = [run_trial(model, agent, env, seed=cfg.seed + i, objective=other, l2=cfg.l2, expert=expert)
                   for i in range(cfg.dual_trials)]
    comp_sum = _summary(comp_trials) if comp_trials else None

    # curve: divergence against demonstrations and noise
    curve = []
    for noise in cfg.noise_levels:
        for n in cfg.demo_counts:
            tr = [run_trial(model, agent, env, seed=cfg.seed + 10_000 + i, n_demos=n, noise=noise,
                            objective=cfg.objective, l2=cfg.l2, expert=expert) for i in range(cfg.curve_trials)]
            s = _summary(tr)
            curve.append({"n_demos": n, "noise": noise, **{k: s[k] for k in (
                "divergence_mean", "divergence_std", "ile_normalised_mean", "ile_normalised_std",
                "zero_divergence_trials", "trials", "seconds_mean")}})

    # cost against problem size
    scaling = []
    for size in cfg.sizes:
        m = SoloModel(_config(size))
        a = ExpertAgent(m)
        e = BallSortEnv(model=m)
        ex = expert_solution(m)
        tr = [run_trial(m, a, e, seed=cfg.seed + 20_000 + i, objective=cfg.objective, l2=cfg.l2, expert=ex)
              for i in range(cfg.size_trials)]
        s = _summary(tr)
        scaling.append({"size": size, "states": m.n_states, "actions": m.n_actions, "nnz": int(m.P.nnz),
                        "irl_seconds_mean": s["seconds_mean"], "irl_seconds_max": s["seconds_max"],
                        "iterations_mean": s["iterations_mean"], "divergence_mean": s["divergence_mean"],
                        "zero_divergence_trials": s["zero_divergence_trials"], "trials": s["trials"],
                        "vi_sweep_seconds": _sweep_time(m)})

    goals = [
        goal("trials with 0 % policy divergence (1 demo, no noise)", float(main_sum["zero_divergence_trials"]),
             0.95 * cfg.trials, higher_is_better=True, unit=f" of {cfg.trials}"),
        goal("mean normalised ILE", 100 * main_sum["ile_normalised_mean"], 1.0, higher_is_better=False, unit=" %"),
        goal("mean seconds per IRL run (default model; 'well under a second' read as <= 0.5 s)",
             main_sum["seconds_mean"], 0.5, higher_is_better=False, unit=" s"),
    ]
    result = {"benchmark": "irl_accuracy", "settings": dataclasses.asdict(cfg), "versions": versions("mdpsolver"),
              "paper": PAPER, "main": main_sum, "comparison_objective": other, "comparison": comp_sum,
              "weights": weights, "curve": curve, "scaling": scaling, "goals": goals,
              "trials": main_trials, "comparison_trials": comp_trials,
              "model": {"states": model.n_states, "actions": model.n_actions, "nnz": int(model.P.nnz)},
              "wall_seconds": time.perf_counter() - t_start}
    out = Path(cfg.out)
    write_json_atomic(out / "results.json", result)
    _plot(result, out / "irl_accuracy.png")
    _print(result)
    return result


def _plot(r: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    ax = axes[0]
    for noise in sorted({c["noise"] for c in r["curve"]}):
        pts = [c for c in r["curve"] if c["noise"] == noise]
        ax.errorbar([c["n_demos"] for c in pts], [100 * c["divergence_mean"] for c in pts],
                    yerr=[100 * c["divergence_std"] for c in pts], marker="o", capsize=3,
                    label=f"noise {100 * noise:.0f} %")
    ax.axhline(100 * PAPER["divergence_mean"], color="gray", ls="--", label="paper (1 demo)")
    ax.set_xscale("log")
    ax.set_xlabel("demonstrations")
    ax.set_ylabel("policy divergence (%)")
    ax.legend()
    ax.set_title("divergence vs demonstrations and noise")
    ax = axes[1]
    ile = [100 * t["ile_normalised"] for t in r["trials"]]
    ax.hist(ile, bins=20)
    ax.set_xlabel("normalised ILE (%)")
    ax.set_ylabel("trials")
    ax.set_title(f"{r['settings']['objective']}, 1 demo: ILE / ||V*||")
    ax = axes[2]
    w = r["weights"]
    x = np.arange(len(w["names"]))
    ax.bar(x - 0.2, w["true"], 0.4, label="true")
    ax.bar(x + 0.2, w["scaled_to_true_action_penalty_mean"], 0.4, yerr=w["scaled_to_true_action_penalty_std"],
           label="learned (scaled: ActionPenalty = true)")
    ax.set_xticks(x, w["names"], rotation=20)
    ax.legend()
    ax.set_title("weights up to scale")
    save_png_atomic(fig, path)
    plt.close(fig)


def _print(r: dict) -> None:
    m, c = r["main"], r["comparison"]
    rows = [["paper (MaxEnt, Gazebo)", f"{PAPER['ile_mean']:.2f} +- {PAPER['ile_std']:.2f}", "-",
             f"{100 * PAPER['divergence_mean']:.2f} +- {100 * PAPER['divergence_std']:.2f}", "-", "-"]]
    for name, s in ((r["settings"]["objective"], m), (r["comparison_objective"], c)):
        if s is None:
            continue
        rows.append([f"ours, {name}", f"{s['ile_mean']:.3g} +- {s['ile_std']:.3g}",
                     f"{100 * s['ile_normalised_mean']:.3g} +- {100 * s['ile_normalised_std']:.3g}",
                     f"{100 * s['divergence_mean']:.3g} +- {100 * s['divergence_std']:.3g}",
                     f"{s['zero_divergence_trials']}/{s['trials']}",
                     f"{s['seconds_mean']:.3f} (max {s['seconds_max']:.3f})"])
    print(f"\nMaxEnt IRL from one demonstration, {r['settings']['n_balls']} balls; model S={r['model']['states']}, "
          f"A={r['model']['actions']}, nnz={r['model']['nnz']}")
    print(table(rows, ["method", "ILE (L2)", "ILE / ||V*|| (%)", "divergence (%)", "0-div trials", "s per IRL run"]))
    w = r["weights"]
    print("\nweights: true vs learned (mean; scaled so ActionPenalty equals the true one); "
          f"cosine to true: mean {w['cosine_to_true_mean']:.3f}, min {w['cosine_to_true_min']:.3f}")
    print(table([[n, t, mu, s, sc] for n, t, mu, s, sc in zip(w["names"], w["true"], w["mean"], w["std"],
                                                               w["scaled_to_true_action_penalty_mean"])],
                ["feature", "true", "learned mean", "learned std", "learned scaled"]))
    print("\ndivergence against demonstrations and observation noise")
    print(table([[c["n_demos"], f"{100 * c['noise']:.0f} %", f"{100 * c['divergence_mean']:.3g} +- "
                  f"{100 * c['divergence_std']:.3g}", f"{100 * c['ile_normalised_mean']:.3g}",
                  f"{c['zero_divergence_trials']}/{c['trials']}", c["seconds_mean"]] for c in r["curve"]],
                ["demos", "noise", "divergence (%)", "ILE/||V*|| (%)", "0-div trials", "s per run"]))
    print("\ncost against problem size")
    print(table([[s["size"], s["states"], s["nnz"], s["irl_seconds_mean"], 1e6 * s["vi_sweep_seconds"],
                  s["iterations_mean"], f"{s['zero_divergence_trials']}/{s['trials']}"] for s in r["scaling"]],
                ["balls x colors", "states", "P nnz", "s per IRL run", "us per VI sweep", "L-BFGS iters",
                 "0-div trials"]))
    print("\n" + goal_lines(r["goals"]))
    print(f"\nwall time {r['wall_seconds']:.1f} s; load average at start {r['versions'].get('load_average_1min')} "
          f"on {r['versions']['cpus']} cpus; results in {os.path.join(r['settings']['out'], 'results.json')}")


if __name__ == "__main__":
    settings = parse_settings(Settings)
    np.random.seed(settings.seed)  # nothing should draw from the global stream; seeded anyway
    main(settings)
