"""What each of our additions to the paper's method changes: ablations both ways, side by side.

The paper's configuration (:data:`solvers.method.PRESETS` ``"paper"``: feature-matching MaxEnt IRL,
the flat interaction penalty alone, the weights as IRL found them, the Fig. 3 random protocol,
reaching-pair interactions) and ours (``"ours"``: the likelihood objective, weights in units of
the learned action penalty, an expected collision cost).  From ours, each addition is switched
off one at a time; from the paper's, each is switched on one at a time; the additions that are
off by default in the discrete world (active exploration, hold interactions, and noise-aware IRL
with a noisy demonstration) are switched on from both.  Every variant runs the whole method
(:func:`solvers.method.plan`) on the same seeds and ``--trials`` runs of the expert alone, the team
and the oracle, and reports the paper's figures: ILE, policy divergence, the interaction model's
L-infinity error, runs sorting 10-12 and all 12 correctly, minor and major collisions per 100 runs,
and the time saved against the expert alone with its Welch p-value.

Run: ``python -m benchmarks.ablations`` (``--quick``, ``--help``).  Finished variants are appended to
``variants.jsonl`` in ``--out`` (an interrupted run resumes; ``--fresh`` starts over); ``results.json``,
``summary.md`` and ``ablations.png`` are written at the end.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from benchmarks._common import parse_settings, save_png_atomic, settings_key, versions, write_json_atomic
from sortenv._io import append_record, atomic_write, resume_records

#: the additions: (name, the plan's keyword arguments or the task's fields it sets when on, when off)
ADDITIONS = {
    "likelihood IRL objective": ({"irl_objective": "likelihood"}, {"irl_objective": "dual"}),
    "weight normalisation": ({"normalise": True}, {"normalise": False}),
    "expected collision cost": ({"collision_cost": None}, {"collision_cost": 0.0}),
    "active exploration": ({"exploration": "active"}, {"exploration": "random"}),
    "hold interactions": ({"task.hold_interactions": True}, {"task.hold_interactions": False}),
    "noise-aware IRL (10 % noise)": ({"noise_aware": True, "demo_noise": 0.1}, {"noise_aware": False, "demo_noise": 0.1}),
}
#: additions that are on in our discrete default (the rest are switched on from both presets)
OURS_ON = ("likelihood IRL objective", "weight normalisation", "expected collision cost")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Each addition switched off from our configuration and on from the paper's."""

    trials: int = 100
    """Runs of the expert alone, the team and the oracle per variant."""
    n_balls: int = 12
    """Balls on the table."""
    learning_episodes: int = 1000
    """Interaction-learning episodes (the paper's 1,000)."""
    seed: int = 0
    """Master seed (the same demonstration, learning streams and trial seeds in every variant)."""
    out: str = "results/ablations"
    """Output folder."""
    fresh: bool = False
    """Discard finished variants in --out and start over."""
    quick: bool = False
    """Tiny settings for a smoke run (4 balls, 10 trials, 100 episodes)."""


def variants() -> list[tuple[str, str, dict]]:
    """``(name, base preset, plan keyword arguments)`` of every variant, the two presets first."""
    from solvers.method import PRESETS

    out = [("ours", "ours", dict(PRESETS["ours"])), ("paper", "paper", dict(PRESETS["paper"]))]
    for name, (on, off) in ADDITIONS.items():
        if name in OURS_ON:
            out.append((f"ours without {name}", "ours", PRESETS["ours"] | off))
        else:
            if "demo_noise" in off:  # the condition without the addition is not the preset itself: show it too
                out.append((f"ours with {name.split('(')[1][:-1]} (naive IRL)", "ours", PRESETS["ours"] | off))
            out.append((f"ours with {name}", "ours", PRESETS["ours"] | on))
        if "demo_noise" in off:
            out.append((f"paper with {name.split('(')[1][:-1]} (naive IRL)", "paper", PRESETS["paper"] | off))
        out.append((f"paper with {name}", "paper", PRESETS["paper"] | on))
    return out


def _key(cfg: Settings) -> str:
    return settings_key(cfg, ignore=("out", "fresh", "quick"))


def run_variant(cfg: Settings, kwargs: dict) -> dict:
    """The whole method with one variant's choices, and the paper's figures of its runs."""
    from solvers.method import plan
    from solvers.report import configuration_figures
    from solvers.worlds import DiscreteWorld
    from sortenv.task import TaskConfig

    kw = dict(kwargs)
    task = {k[5:]: kw.pop(k) for k in list(kw) if k.startswith("task.")}
    world = DiscreteWorld(TaskConfig(n_balls=cfg.n_balls, **task))
    t0 = time.perf_counter()
    p = plan(world, seed=cfg.seed, episodes=cfg.learning_episodes, log=lambda *a: None, **kw)
    runs = world.run_trials(p, cfg.trials, seed=cfg.seed, agents=("solo", "team", "oracle"))
    figs = configuration_figures(runs, p.info, cfg.n_balls, kw.get("exploration", "random"))
    return figs | {"seconds": time.perf_counter() - t0}


def run(cfg: Settings, out: Path, log=print) -> dict[str, dict]:
    key, path = _key(cfg), out / "variants.jsonl"
    done = {rec["name"]: rec["figures"] for rec in resume_records(path, key, fresh=cfg.fresh)}
    if done:
        log(f"resuming: {len(done)} finished variants read back from {path}")
    for name, _, kwargs in variants():
        if name in done:
            continue
        figs = run_variant(cfg, kwargs)
        append_record(path, {"key": key, "name": name, "kwargs": kwargs, "figures": figs})
        done[name] = figs
        log(f"  {name}: team {figs['team_time']:.1f} s ({100 * figs['time_saved']:.1f} % saved), divergence "
            f"{100 * figs['divergence']:.2f} %, {figs['major_per_100']:.0f} major per 100 ({figs['seconds']:.0f} s)")
    return {name: done[name] for name, _, _ in variants()}


def markdown(cfg: Settings, res: dict) -> str:
    from solvers.report import configurations_table

    return (f"# Ablations: the paper's configuration beside ours, each addition switched ({cfg.n_balls} balls, "
            f"{cfg.trials} runs per agent, {cfg.learning_episodes} learning episodes, seed {cfg.seed})\n\n"
            + configurations_table(res) + "\n")


def plot(out: Path, res: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(res)
    fig, axes = plt.subplots(1, 2, figsize=(11, 0.35 * len(names) + 1.5), sharey=True)
    y = np.arange(len(names))
    axes[0].barh(y, [100 * res[n]["time_saved"] for n in names], color="tab:blue")
    axes[0].axvline(56.25, ls="--", color="gray", label="paper: 56.25 %")
    axes[0].set_xlabel("time saved against the expert alone (%)")
    axes[0].legend(fontsize=8)
    axes[1].barh(y - 0.2, [res[n]["major_per_100"] for n in names], height=0.4, color="tab:red", label="major")
    axes[1].barh(y + 0.2, [res[n]["minor_per_100"] for n in names], height=0.4, color="tab:orange", label="minor")
    axes[1].set_xlabel("collisions per 100 runs")
    axes[1].legend(fontsize=8)
    axes[0].set_yticks(y, names, fontsize=8)
    axes[0].invert_yaxis()
    fig.suptitle("Ablations: each addition switched off from ours and on from the paper's")
    path = save_png_atomic(fig, out / "ablations.png")
    plt.close(fig)
    return path


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv, description=__doc__.split("\n\n")[0])
    if cfg.quick:
        cfg = dataclasses.replace(cfg, n_balls=4, trials=10, learning_episodes=100)
    out = Path(cfg.out)
    t0 = time.perf_counter()
    res = run(cfg, out)
    text = markdown(cfg, res)
    print(text)
    write_json_atomic(out / "results.json", {"settings": dataclasses.asdict(cfg), "versions": versions(),
                                             "variants": res, "wall_seconds": time.perf_counter() - t0})
    atomic_write(out / "summary.md", lambda fh: fh.write(text))
    plot(out, res)
    print(f"wrote {out / 'results.json'}, {out / 'summary.md'}, {out / 'ablations.png'}")
    return res


if __name__ == "__main__":
    main()
