"""The main job's report: per-agent figures, goals, the Markdown summary and the plots.

Reads the runs (``{agent: [record, ...]}``, :mod:`solvers.evaluate`'s records) and the plan's
JSON record (:meth:`solvers.method.Plan.summary`); the settings are
:class:`solvers.experiments.Settings`.  Every agent evaluated (the reference agents and a user's
learner) appears in the same tables and plots.
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np

from solvers.settings import table

__all__ = ["PAPER_ROW", "configuration_figures", "configurations_table", "markdown", "plots", "run_stats", "summarise"]


def run_stats(rs: list[dict], N: int) -> dict:
    """One agent's figures over its runs (``N`` balls): time, runs sorting all (and all but two)
    correctly, wrong sorts, collisions, balls on the floor, unfinished runs, the histogram."""
    n = len(rs)
    t = np.array([r["time"] for r in rs])
    c = np.array([r["sorted_correctly"] for r in rs])
    out = {
        "time_mean": float(t.mean()), "time_std": float(t.std(ddof=1)) if n > 1 else 0.0,
        "all_sorted_correctly": int((c == N).sum()),
        "runs_sorting_most": int((c >= N - 2).sum()),
        "correct_mean": float(c.mean()), "wrong_total": int(sum(r["sorted_wrongly"] for r in rs)),
        "minor_collisions": int(sum(r["collisions_minor"] for r in rs)),
        "major_collisions": int(sum(r["collisions_major"] for r in rs)),
        "balls_on_floor": int(sum(r["floor"] for r in rs)),
        "unfinished": int(sum(not r["finished"] for r in rs)),
        "histogram": np.bincount(c, minlength=N + 1).tolist(),
    }
    if any("collision_contexts" in r for r in rs):  # MuJoCo: what each robot had started when they touched
        out["collision_contexts"] = dict(Counter(x for r in rs for x in r.get("collision_contexts", [])).most_common())
    return out


def predicted_against_measured(p: dict, per: dict) -> dict | None:
    """With asynchronous timing: the async model's predicted saving of the team and of the oracle
    beside the measured one, and how far apart (relative to the measured)."""
    pred = (p.get("async") or {}).get("predicted")
    if pred is None:
        return None
    solo = per["solo"]["time_mean"]
    out = {}
    for a in ("team", "oracle"):
        if a in per:
            m = 1.0 - per[a]["time_mean"] / solo
            out[a] = {"predicted": pred[f"{a}_saving"], "measured": m,
                      "apart": abs(pred[f"{a}_saving"] - m) / abs(m) if m else float("inf")}
    return out


def _async_goals(cfg, p: dict, per: dict, reduction: float, ratio_oracle) -> dict:
    """Issue 14's goals for ``--timing async``: in MuJoCo the team within 1 % of the oracle, every ball
    correct in every run, no major collision, at least the synchronous pipeline's 50.1 % saved; in the
    discrete world within 3 % of the async oracle; in both the prediction within 3 % of the measured."""
    n, team = cfg.trials, per["team"]
    phys = p.get("world") == "mujoco"
    goals = {f"team sorts all balls correctly in {'all' if phys else '>= 99 % of'} runs": (
                team["all_sorted_correctly"] >= (n if phys else 0.99 * n), f"{team['all_sorted_correctly']}/{n}"),
             "zero major collisions": (team["major_collisions"] == 0, f"{team['major_collisions']}")}
    lim = 1.01 if phys else 1.03
    if ratio_oracle is not None:
        goals[f"team time within {round(100 * (lim - 1))} % of the async oracle's"] = (ratio_oracle <= lim,
                                                                                       f"{ratio_oracle:.3f}x")
    if phys:
        goals["team time reduction >= 50.1 % (the synchronous pipeline's)"] = (reduction >= 0.501, f"{100 * reduction:.1f} %")
    for a, v in (predicted_against_measured(p, per) or {}).items():
        goals[f"{a}: predicted saving within 3 % (relative) of the measured"] = (
            v["apart"] <= 0.03, f"{100 * v['predicted']:.1f} % predicted, {100 * v['measured']:.1f} % measured, "
                                f"{100 * v['apart']:.1f} % apart")
    return goals


def _goals(cfg, p: dict, per: dict, reduction: float, ratio_oracle) -> dict:
    n = cfg.trials
    team = per["team"]
    if "async" in p:
        return _async_goals(cfg, p, per, reduction, ratio_oracle)
    if p.get("world") == "mujoco":
        pred = p["discrete_prediction"]["oracle_reduction"]
        rel = abs(reduction - pred) / abs(pred) if pred else float("inf")
        return {
            "team sorts all balls correctly in >= 95 % of runs": (team["all_sorted_correctly"] >= 0.95 * n,
                                                                  f"{team['all_sorted_correctly']}/{n}"),
            "zero major collisions": (team["major_collisions"] == 0, f"{team['major_collisions']}"),
            "team time reduction >= 45 %": (reduction >= 0.45, f"{100 * reduction:.1f} %"),
            "time reduction within 10 % of the discrete oracle's prediction": (
                rel <= 0.10, f"{100 * reduction:.1f} % vs {100 * pred:.1f} % predicted, {100 * rel:.1f} % apart"),
        }
    linf_random = p["curves"]["random"][-1] if p["curves"]["random"] else float("nan")
    return {
        "team sorts all balls correctly in >= 99 % of runs": (team["all_sorted_correctly"] >= 0.99 * n,
                                                              f"{team['all_sorted_correctly']}/{n}"),
        "zero major collisions": (team["major_collisions"] == 0, f"{team['major_collisions']}"),
        "team time within 5 % of the oracle's": (ratio_oracle <= 1.05, f"{ratio_oracle:.3f}x"),
        f"L-inf <= {cfg.linf_target} after {cfg.learning_episodes} random episodes": (
            linf_random <= cfg.linf_target, f"{linf_random:.4f}"),
    }


def summarise(cfg, p: dict, runs: dict[str, list[dict]]) -> dict:
    """Per-agent figures, the solo-against-team tests, collisions per 100 runs and the goals."""
    from scipy import stats

    n = cfg.trials
    per = {a: run_stats(rs, cfg.n_balls) for a, rs in runs.items()}
    ts, tt = np.array([r["time"] for r in runs["solo"]]), np.array([r["time"] for r in runs["team"]])
    welch = stats.ttest_ind(ts, tt, equal_var=False) if n > 1 else None
    mw = stats.mannwhitneyu(ts, tt, alternative="greater") if n > 1 else None
    reduction = 1.0 - per["team"]["time_mean"] / per["solo"]["time_mean"]
    ratio_oracle = per["team"]["time_mean"] / per["oracle"]["time_mean"] if "oracle" in per else None
    goals = _goals(cfg, p, per, reduction, ratio_oracle)
    per100 = 100.0 / n
    return {
        "agents": per,
        "time_reduction": reduction,
        "time_ratio_team_to_oracle": ratio_oracle,
        "welch_t": None if welch is None else {"statistic": float(welch.statistic), "p_value": float(welch.pvalue)},
        "mann_whitney_solo_slower": None if mw is None else {"statistic": float(mw.statistic), "p_value": float(mw.pvalue)},
        "collisions_per_100_runs": {a: {"minor": per[a]["minor_collisions"] * per100,
                                        "major": per[a]["major_collisions"] * per100} for a in per},
        "linf_after_learning": {k: (v[-1] if v else None) for k, v in p["curves"].items()},
        "active_episodes_to_target": p["active_episodes_to_target"],
        "goals": {k: {"met": bool(v[0]), "value": v[1]} for k, v in goals.items()},
        "predicted_saving": predicted_against_measured(p, per),
    }


def plots(out: Path, cfg, p: dict, runs: dict, summ: dict) -> list[str]:
    """``balls_sorted.png``, ``task_time.png`` and ``linf.png`` in ``out``; returns their names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    N = cfg.n_balls
    fig, ax = plt.subplots(figsize=(7, 3.6))
    shown = [a for a in ("team", "naive", "oracle", "solo") if a in summ["agents"]]
    shown += [a for a in summ["agents"] if a not in shown]  # a user's learner too
    width = 0.8 / len(shown)
    for k, a in enumerate(shown):
        h = summ["agents"][a]["histogram"]
        ax.bar(np.arange(N + 1) + (k - (len(shown) - 1) / 2) * width, h, width=width, label=a)
    ax.set_xlabel("balls sorted correctly in a run")
    ax.set_ylabel("runs")
    ax.set_title(f"Balls sorted correctly per run ({cfg.trials} runs; paper Fig. 4: 86 % sort 10-12)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "balls_sorted.png", dpi=110)
    files.append("balls_sorted.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    data = [[r["time"] for r in runs[a]] for a in runs]
    ax.boxplot(data, tick_labels=list(runs))
    ax.set_ylabel("task time (simulated s)" if p.get("world") == "mujoco" else "task time (s)")
    pv = summ["welch_t"]["p_value"] if summ["welch_t"] else float("nan")
    ax.set_title(f"Time to sort: team {100 * summ['time_reduction']:.1f} % faster than solo (p = {pv:.2g})")
    fig.tight_layout()
    fig.savefig(out / "task_time.png", dpi=110)
    files.append("task_time.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for k, v in p["curves"].items():
        ax.plot(np.arange(1, len(v) + 1), v, label=f"{k} exploration")
    ax.axhline(cfg.linf_target, color="k", ls=":", lw=1, label=f"{cfg.linf_target}")
    ax.set_xlabel("episodes")
    ax.set_ylabel("L-inf(learned, physics-measured)" if p.get("world") == "mujoco" else "L-inf(learned, true)")
    ax.set_yscale("log")
    ax.set_title("Interaction model learned from counts (paper Fig. 3)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "linf.png", dpi=110)
    files.append("linf.png")
    plt.close(fig)
    return files


def markdown(cfg, p: dict, summ: dict, command: str = "ballsort solo-vs-team", files=None) -> str:
    """The summary: the agents' table, the phases' figures, each goal once (met or MISSED)."""
    A = summ["agents"]
    n = cfg.trials
    rows = [[a, f"{A[a]['time_mean']:.1f} +- {A[a]['time_std']:.1f}", f"{A[a]['all_sorted_correctly']}/{n}",
             f"{A[a]['runs_sorting_most']}/{n}", A[a]["minor_collisions"], A[a]["major_collisions"], A[a]["unfinished"]]
            for a in A]
    world = p.get("world", "discrete")
    unit = "simulated s" if world == "mujoco" else "s"
    title = "in MuJoCo physics" if world == "mujoco" else "discrete"
    lines = [f"# Solo against team ({title}): {cfg.n_balls} balls, {n} runs each", "",
             f"Command: `{command} {' '.join(sys.argv[1:])}`".rstrip(), "",
             table(rows, ["agent", f"time ({unit})", f"all {cfg.n_balls} correct", f"{cfg.n_balls - 2}-{cfg.n_balls} correct",
                          "minor coll.", "major coll.", "unfinished"]), ""]
    pv = summ["welch_t"]["p_value"] if summ["welch_t"] else float("nan")
    needed = summ["active_episodes_to_target"] or f"more than {cfg.max_active_episodes}"
    ratio = summ["time_ratio_team_to_oracle"]
    lines += [
        f"- Time: the team takes {100 * summ['time_reduction']:.1f} % less time than the expert alone "
        f"(Welch t-test p = {pv:.3g}; paper: 56.25 % less, p < 0.05)"
        + (f"; team/oracle time ratio {ratio:.3f}." if ratio is not None else "."),
        f"- IRL from one demonstration ({p['demo_steps']} steps): ILE {p['ile']['ile']:.4g} "
        f"(normalised {100 * p['ile']['ile_normalised']:.3f} %), policy divergence {100 * p['divergence']:.2f} % "
        f"(paper: ILE 1.55 +- 1.59, divergence 1.71 % +- 0.99 %).",
        _linf_line(cfg, p, summ, needed),
        f"- Best response: {p['br_stats']['states']:,} joint states, {p['br_stats']['nonzeros']:,} non-zeros, "
        f"built in {p['br_stats']['build_seconds']:.2f} s, solved in {p['br_stats']['solve_seconds']:.2f} s.",
        ]
    if world == "mujoco" and "async" not in p:
        lines += _physics_lines(cfg, p, summ)
    if "async" in p:
        lines += _async_lines(p, summ)
    lines += ["", "## Goals", ""]
    for k, v in summ["goals"].items():
        lines.append(f"- {'met' if v['met'] else 'MISSED'}: {k} ({v['value']})")
    missed = [k for k, v in summ["goals"].items() if not v["met"]]
    if any(k.startswith("L-inf") for k in missed):
        ctx, n_ctx = p["interacting"]["random"], max(int(p["contexts"]), 1)
        lines += ["", f"L-inf after random play is limited by statistics: {ctx} interacting transitions over "
                  f"{n_ctx} contexts leave about {ctx / n_ctx:.0f} "
                  "samples per context, and a posterior mean over n samples of an outcome with probability q errs by "
                  "about sqrt(q(1-q)/n); random joint actions rarely make both robots reach at once. Active exploration "
                  "makes every step an informative one."]
    if missed:
        lines += ["", "Per-run records of every goal: `results.json`."]
    files = files if files is not None else ["balls_sorted.png", "task_time.png", "linf.png"]
    lines += ["", f"Plots: {', '.join(f'`{f}`' for f in files)}."]
    return "\n".join(lines) + "\n"


def _async_lines(p: dict, summ: dict) -> list[str]:
    a = p["async"]
    pred = a["predicted"]
    out = [f"- Asynchronous timing (`--timing async`, a {a['tick']:g} s grid, {a['async_states']:,} async states; "
           f"planned in {a['seconds']:.1f} s): the model predicts the expert alone {pred['solo']:.1f} s, the team "
           f"{pred['team']:.1f} s and the oracle {pred['oracle']:.1f} s."]
    for k, v in (summ.get("predicted_saving") or {}).items():
        out.append(f"- {k}: predicted saving {100 * v['predicted']:.1f} %, measured {100 * v['measured']:.1f} % "
                   f"({100 * v['apart']:.1f} % apart, relative).")
    meas = {k: v["measured"] for k, v in (summ.get("predicted_saving") or {}).items()}
    for name, v in (a.get("predicted_by_durations") or {}).items():
        apart = ", ".join(f"{k} {100 * v[f'{k}_saving']:.1f} % ({100 * abs(v[f'{k}_saving'] - m) / abs(m):.1f} % apart)"
                          for k, m in meas.items() if m)
        out.append(f"- Durations {name}: predicted expert alone {v['solo']:.1f} s, team {v['team']:.1f} s, oracle "
                   f"{v['oracle']:.1f} s; savings {apart}.")
    return out


def _linf_line(cfg, p: dict, summ: dict, needed) -> str:
    L = summ["linf_after_learning"]
    if p.get("world") == "mujoco":
        return (f"- Interaction model: L-inf {L['random']:.4f} against the physics-measured outcome frequencies after "
                f"{p['learning_episodes']} random physics episodes at the table ({p['interacting']['random']} interacting "
                f"transitions; paper: about 0.02 after 1000 episodes against its truth).")
    return (f"- Interaction model: L-inf {L['random']:.4f} after {cfg.learning_episodes} random "
            f"episodes, {L['active']:.4f} after as many active ones (paper: about 0.02); "
            f"active exploration reaches {cfg.linf_target} after {needed} episodes.")


def _oracle_in_physics(d: dict, summ: dict) -> list[str]:
    o = summ["agents"].get("oracle")
    if o is None:
        return []
    red = 1.0 - o["time_mean"] / summ["agents"]["solo"]["time_mean"]
    return [f"- The oracle's joint policy driving both robots in physics: {o['time_mean']:.1f} s ({100 * red:.1f} % less; "
            f"its discrete prediction {100 * d['oracle_reduction']:.1f} %), {o['all_sorted_correctly']} all correct, "
            f"{o['major_collisions']} major collisions: where physics and the prediction differ it is the abstraction's "
            "timing, not the policy."]


def _success_text(p) -> str:
    if isinstance(p, (int, float)):
        return f"{p:.4f}"
    if isinstance(p, dict):
        return "per action kind " + ", ".join(f"{k} {float(v):.3f}" for k, v in p.items())
    return "?"


def _physics_lines(cfg, p: dict, summ: dict) -> list[str]:
    d = p["discrete_prediction"]
    cal = p.get("calibration", {})
    out = [
        f"- Discrete prediction for the calibrated config ({cfg.trials} runs each; drives of "
        f"{d.get('drive_steps', 1)} steps, so joint steps time parallel work): solo "
        f"{d['solo']['time_mean']:.1f} s, best response {d['team']['time_mean']:.1f} s "
        f"({100 * d['team_reduction']:.1f} % less), oracle {d['oracle']['time_mean']:.1f} s "
        f"({100 * d['oracle_reduction']:.1f} % less); physics team {100 * summ['time_reduction']:.1f} % less.",
        *_oracle_in_physics(d, summ),
        f"- Calibration: success_prob {_success_text(cal.get('success_prob'))}, "
        f"collision_prob from physics trials at the table; file `{cal.get('path', '?')}`.",
        f"- Collisions in physics interaction learning outside the modelled interaction contexts: "
        f"{p.get('unmodelled_collisions', 0)}.",
    ]
    if getattr(cfg, "observer", "physics") == "camera":
        out.append(f"- Observer: the learner's mast cameras, in the demonstration and in every team run "
                   f"({p['demo_steps']} demonstration steps seen, {100 * p.get('demo_true_states_match', float('nan')):.1f} % "
                   "of them read as the physics observer reads them).")
    ctx = summ["agents"]["team"].get("collision_contexts")
    if ctx:
        top = "; ".join(f"{k} ({v})" for k, v in list(ctx.items())[:4])
        out.append(f"- Team collisions by what each robot had started when the arms touched: {top}.")
    if cfg.sensor_noise:
        out.append(f"- Sensor noise {cfg.sensor_noise}: the observer misreads each field of the other robot's state "
                   f"and its action with this probability; re-planning every {cfg.replan_every} interacting "
                   f"transitions ({'on' if cfg.replan_every else 'off'}).")
    return out




#: the paper's own figures, as a row of :func:`configurations_table`
PAPER_ROW = ["the paper (published)", "1.55 +- 1.59", "1.71 +- 0.99 %", "about 0.02", "86 %", "-", "12", "6",
             "56.25 % (p < 0.05)", "-"]
_CONFIG_HEAD = ["configuration", "ILE", "divergence", "L-inf", "sorting 10-12", "all 12", "minor / 100", "major / 100",
                "time saved", "team / oracle"]


def configuration_figures(runs: dict[str, list[dict]], info: dict, n_balls: int, exploration: str = "random") -> dict:
    """The paper's figures of one configuration: its plan's ``info`` (:class:`solvers.method.Plan`)
    and the runs of ``"solo"``, ``"team"`` and ``"oracle"`` (ILE, divergence, the L-inf of the counts
    planned with, runs sorting 10-12 and all correctly, collisions per 100 runs, time saved and its
    Welch p-value, team / oracle)."""
    from scipy import stats

    ts, tt = (np.array([r["time"] for r in runs[a]]) for a in ("solo", "team"))
    correct = np.array([r["sorted_correctly"] for r in runs["team"]])
    n = len(tt)
    return {"ile": info["ile"]["ile"], "divergence": info["divergence"],
            "linf": (info["curves"].get(exploration) or [float("nan")])[-1],
            "sorted_10_12": float(np.mean(correct >= n_balls - 2)), "all_correct": float(np.mean(correct == n_balls)),
            "minor_per_100": 100 * sum(r["collisions_minor"] for r in runs["team"]) / n,
            "major_per_100": 100 * sum(r["collisions_major"] for r in runs["team"]) / n,
            "team_time": float(tt.mean()), "solo_time": float(ts.mean()),
            "oracle_time": float(np.mean([r["time"] for r in runs["oracle"]])),
            "time_saved": float(1 - tt.mean() / ts.mean()),
            "welch_p": float(stats.ttest_ind(ts, tt, equal_var=False).pvalue) if n > 1 else float("nan")}


def configurations_table(figures: dict[str, dict]) -> str:
    """Markdown: the paper's published figures, then one row per configuration's
    :func:`configuration_figures`."""
    rows = [PAPER_ROW]
    for name, f in figures.items():
        rows.append([name, f"{f['ile']:.3g}", f"{100 * f['divergence']:.2f} %", f"{f['linf']:.3f}",
                     f"{100 * f['sorted_10_12']:.0f} %", f"{100 * f['all_correct']:.0f} %", f"{f['minor_per_100']:.0f}",
                     f"{f['major_per_100']:.0f}", f"{100 * f['time_saved']:.1f} % (p = {f['welch_p']:.2g})",
                     f"{f['team_time'] / f['oracle_time']:.3f}"])
    return table(rows, _CONFIG_HEAD)
