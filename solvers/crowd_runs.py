"""More robots at one table: the learner joins two experts, or two learners join one (resumable).

``python -m benchmarks.crowd`` (and ``ballsort crowd``) runs :func:`run` with :class:`Settings`.  The
learner watches the expert once and learns its reward and the interactions at the table exactly as in
the main job (:func:`solvers.method.plan` in a :class:`~solvers.worlds.DiscreteWorld`, the same plan
and seeds), then plans in the crowd's model (:func:`solvers.crowd.respond_in_crowd`).  Runs, each in the
discrete env of its team (:mod:`sortenv.crowd_env`, ``TaskConfig.n_robots`` robots):

* ``expert`` and ``pair``: the expert alone and the two-robot team of the same plan (in the discrete
  world the main job's ``solo`` and ``team`` runs, the same seeds; in MuJoCo planned with a drive as one
  step, as the crowd is, where the main job splits a drive into the calibration's steps);
* ``experts``: the ``n_robots - 1`` true experts, each by its own solo policy, the learner parked at home
  (the same table, balls and places as every other team's; in physics the layout of three robots);
* ``experts+learner``: the true experts and the learner's best response to their learned policies;
* ``experts+naive``: the true experts and a copy of the learned expert (the naive teammate);
* ``experts+informed``: the true experts and the best response to their *true* policies under the
  true interaction model, the best a learner of this kind can do;
* ``expert+learners``: the true experts but one, and two learners planned together (with 3 robots:
  one expert and two learners);
* with ``--attribution`` (discrete): ``experts+learner/true interactions`` and ``experts+learner/true reward``,
  the learner's best response with one of its learned ingredients (the interaction counts, the reward
  weights) replaced by the truth.

In the discrete world the summary adds each crowd team's exact expectations in the true crowd model
(:func:`solvers.crowd.forecast`: time, the experts' majors with each other and with a learner), and what
each planner forecast in its own model, beside the runs' means.

Goal (issue 15): with 3 robots and 12 balls of 2 colors the learner's team saves at least 25 % of the
time of the two experts alone.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import resource
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats

from solvers.agents import ExpertAgent
from solvers.crowd import crowd_best_response, crowd_policy, forecast, respond_in_crowd, run_crowd, summarise
from solvers.method import Plan, plan
from solvers.settings import table, versions
from solvers.worlds import DiscreteWorld, trial_seeds
from sortenv._io import ArtifactError, append_record, atomic_write, resume_records, write_json_atomic
from sortenv.crowd import CrowdModel
from sortenv.crowd_env import CrowdEnv
from sortenv.tabular import SoloModel
from sortenv.task import MAX_ROBOTS, TaskConfig

__all__ = ["CROWD_TEAMS", "Settings", "run"]

#: the crowd's teams, in the table's order (module docstring)
CROWD_TEAMS = ("experts", "experts+learner", "experts+naive", "experts+informed", "expert+learners")
#: with ``--attribution``: the learner's plan with one of its two learned ingredients replaced by the truth
ATTRIBUTION_TEAMS = ("experts+learner/true interactions", "experts+learner/true reward")


@dataclasses.dataclass(frozen=True)
class Settings:
    """The learner in a crowd: joining two experts, or two learners joining one."""

    n_robots: int = 3
    """Robots at the table with the learner (the experts and the learner; 3: two experts and a learner)."""
    n_balls: int = 12
    """Balls on the table (two colors)."""
    trials: int = 100
    """Evaluation runs of each team."""
    learning_episodes: int = 1000
    """Interaction-learning episodes (horizon 3, random play: the main job's)."""
    prior: float = 1.0
    """Dirichlet pseudo-counts on every outcome of every interaction context (1: the paper's uniform counts;
    the main job's --prior)."""
    seed: int = 0
    """Master seed (the main job's plan and trial seeds)."""
    out: str = ""
    """Output folder (default results/crowd, results/crowd_mujoco with --sim mujoco)."""
    fresh: bool = False
    """Discard finished runs and the plan in --out and start over."""
    quick: bool = False
    """Tiny settings for a smoke run (4 balls, 5 runs, 100 learning episodes; in MuJoCo 3 runs, 40 episodes)."""
    sim: str = "discrete"
    """World: 'discrete' (the tabular envs) or 'mujoco' (physics: the demonstration, the interaction learning and
    every run in MuJoCo, planned over the physics calibration with a drive as one step)."""
    workers: int = 0
    """MuJoCo: processes for the interaction learning and the two-robot runs (0: every core)."""
    drive_steps: int = 1
    """MuJoCo: steps a drive takes in the planning model (1 or 2; the calibration's 5 would give three robots
    4 billion field tuples to enumerate, 2 gives 1.3 M joint states at 12 balls)."""
    attribution: bool = False
    """Discrete: also run the learner's best response with one learned ingredient replaced by the truth, to tell
    which one costs it time against the informed best response: 'true interactions' (the learned reward and
    experts' policies, the true interaction model) and 'true reward' (the true weights, the learned counts)."""

    def __post_init__(self):
        if not 3 <= self.n_robots <= MAX_ROBOTS:
            raise ValueError(f"--n-robots={self.n_robots} is invalid: from 3 to {MAX_ROBOTS} (two robots are the main job)")
        if not self.prior > 0:
            raise ValueError(f"--prior={self.prior} is invalid: pseudo-counts > 0")
        if self.trials < 1 or self.n_balls < 1 or self.learning_episodes < 0:
            raise ValueError(f"--trials={self.trials} and --n-balls={self.n_balls} must be >= 1, "
                             f"--learning-episodes={self.learning_episodes} >= 0")
        if self.sim not in ("discrete", "mujoco"):
            raise ValueError(f"--sim={self.sim!r} is invalid: allowed 'discrete' or 'mujoco'")
        if self.attribution and self.sim != "discrete":
            raise ValueError("--attribution is for the discrete world (its truth is the crowd model's)")
        if self.drive_steps not in (1, 2) or (self.drive_steps != 1 and self.sim != "mujoco"):
            raise ValueError(f"--drive-steps={self.drive_steps} is invalid: 1 or 2, with --sim mujoco (the discrete task "
                             "has drives of one step)")
        if self.sim == "mujoco":
            from sortenv.mujoco.world import MAX_WORLD_ROBOTS

            if self.n_robots > MAX_WORLD_ROBOTS:
                raise ValueError(f"--n-robots={self.n_robots} with --sim mujoco: the MuJoCo scene has room for "
                                 f"{MAX_WORLD_ROBOTS} robots")

    def resolved(self) -> Settings:
        out = self.out or ("results/crowd_mujoco" if self.sim == "mujoco" else "results/crowd")
        if not self.quick:
            return dataclasses.replace(self, out=out)
        if self.sim == "mujoco":
            return dataclasses.replace(self, quick=False, out=out, n_balls=4, trials=min(self.trials, 3),
                                       learning_episodes=min(self.learning_episodes, 40))
        return dataclasses.replace(self, quick=False, out=out, n_balls=4, trials=min(self.trials, 5),
                                   learning_episodes=min(self.learning_episodes, 100))


def _key(cfg: Settings) -> str:
    keep = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in ("out", "fresh", "quick", "workers")}
    if cfg.sim == "discrete":  # the discrete keys are those of before physics
        keep.pop("sim")
    # the default's keys are those of before these settings
    for name, default in (("prior", 1.0), ("drive_steps", 1), ("attribution", False)):
        if keep[name] == default:
            keep.pop(name)
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]


def _pair_plan(cfg: Settings, out: Path, key: str, log) -> Plan:
    """The main job's two-robot plan, read back from ``plan.npz`` when made with these settings."""
    path = out / "plan.npz"
    if path.is_file() and not cfg.fresh:
        try:
            p = Plan.load(path)
            if p.key == key:
                log(f"resuming: the plan read back from {path}")
                return p
        except ArtifactError as exc:
            log(f"{path} is unreadable ({exc}): planning again")
    p = dataclasses.replace(plan(_world(cfg), seed=cfg.seed, episodes=cfg.learning_episodes, prior=cfg.prior,
                                 log=lambda *a: None), key=key)
    p.save(path)
    return p


def _world(cfg: Settings):
    """The two-robot world the learner watches and learns in: the tabular envs, or MuJoCo over the physics
    calibration with a drive in ``drive_steps`` steps (the crowd's joint states grow with the cube of a robot's)."""
    if cfg.sim == "mujoco":
        from solvers.worlds import MujocoWorld

        return MujocoWorld(TaskConfig(n_balls=cfg.n_balls), drive_steps=cfg.drive_steps, workers=cfg.workers, seed=cfg.seed)
    return DiscreteWorld(TaskConfig(n_balls=cfg.n_balls))


def _teams(cfg: Settings, p: Plan, log) -> tuple[dict, dict]:
    """``({team: (n robots, policies)}, model figures)``: every crowd team's policies over its joint states."""
    N, solo = cfg.n_robots, SoloModel(p.config)
    expert, naive = ExpertAgent(solo), ExpertAgent(solo, weights=p.weights)
    t0 = time.perf_counter()
    crowd = CrowdModel(p.config.replace(n_robots=N))
    build = time.perf_counter() - t0
    log(f"crowd model: {crowd.n_robots} robots, {crowd.n_states:,} joint states, "
        f"{sum(P.nnz for P in crowd.steps):,} non-zeros, built in {build:.1f} s")
    true = [crowd_policy(crowd, r, expert.policy) for r in range(N)]
    one = respond_in_crowd(p, N, model=crowd)
    log(f"the learner's best response: {one.solution.summary()}")
    two = respond_in_crowd(p, N, learners=2, model=crowd)
    log(f"two learners planned together: {two.solution.summary()}")
    informed = crowd_best_response(crowd, p.config.weights, true[:N - 1], crowd.outcome_prob,
                                   collision_cost=p.collision_cost)
    log(f"informed (true policies, true interactions): {informed.summary()}")
    believed = p.interaction_counts().mean()
    swapped = {}  # --attribution: (the plan's own model, its best response)
    if cfg.attribution:
        experts = list(one.experts_learned)
        for name, weights, prob in (("experts+learner/true interactions", p.weights, crowd.outcome_prob),
                                    ("experts+learner/true reward", p.config.weights, believed)):
            swapped[name] = (prob, crowd_best_response(crowd, weights, experts, prob, collision_cost=p.collision_cost))
            log(f"{name}: {swapped[name][1].summary()}")
    idle = np.full(crowd.n_states, crowd.task.NOOP, dtype=np.int64)  # the learner parked at home
    teams = {"experts": (crowd, true[:N - 1] + [idle]),
             "experts+learner": (crowd, true[:N - 1] + [one.policies[0]]),
             "experts+naive": (crowd, true[:N - 1] + [crowd_policy(crowd, N - 1, naive.policy)]),
             "experts+informed": (crowd, true[:N - 1] + [informed.policy]),
             "expert+learners": (crowd, true[:N - 2] + list(two.policies))}
    teams |= {name: (crowd, true[:N - 1] + [sol.policy]) for name, (_, sol) in swapped.items()}
    if cfg.sim == "discrete":  # the exact expectations (the true model is the env's), and what each planner forecast
        t1 = time.perf_counter()
        exact = {name: forecast(m, pols) for name, (m, pols) in teams.items()}
        exact["experts+learner"]["forecast"] = forecast(crowd, list(one.experts_learned) + [one.policies[0]], believed)
        exact["expert+learners"]["forecast"] = forecast(crowd, list(two.experts_learned) + list(two.policies), believed)
        exact["experts+informed"]["forecast"] = exact["experts+informed"] | {}  # it plans in the true model
        for name, (prob, sol) in swapped.items():
            exact[name]["forecast"] = forecast(crowd, list(one.experts_learned) + [sol.policy], prob)
        log(f"exact expectations of every crowd team in {time.perf_counter() - t1:.0f} s")
        teams["exact"] = exact
    figures = {"joint_states": crowd.n_states, "non_zeros": int(sum(P.nnz for P in crowd.steps)),
               "model_seconds": build, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
               **{name: {"seconds": s.build_seconds + s.solve_seconds, "backups": s.iterations, "non_zeros": s.nonzeros}
                  for name, s in (("best_response", one.solution), ("two_learners", two.solution),
                                  ("informed", informed))}}
    return teams, figures


def run(cfg: Settings, *, command: str = "ballsort crowd", log=print) -> dict:
    """Plan, the runs of every team (resumed from ``trials.jsonl``), the summary, ``results.json``,
    ``summary.md`` and ``crowd.png`` under ``cfg.out``."""
    cfg = cfg.resolved()
    out, t0, key = Path(cfg.out), time.perf_counter(), _key(cfg)
    path = out / "trials.jsonl"
    done = {(r["team"], r["trial"]): r for r in resume_records(path, key, fresh=cfg.fresh)}
    if done:
        log(f"resuming: {len(done)} finished runs read back from {path}")
    p = _pair_plan(cfg, out, key, log)
    log(f"IRL divergence {100 * p.info['divergence']:.2f} %, {cfg.learning_episodes} learning episodes")
    world = _world(cfg)
    named = {"solo": "expert", "team": "pair"}  # the world's agents of the two references
    mine = {(a, i): done[(t, i)] for a, t in named.items() for i in range(cfg.trials) if (t, i) in done}

    def on_done(agent, i, rec):
        name = named[agent]
        rec = rec | {"team": name, "trial": i, "key": key}
        append_record(path, rec)
        done[(name, i)] = rec

    world.run_trials(p, cfg.trials, seed=cfg.seed, agents=("solo", "team"), done=mine, on_done=on_done)
    teams, figures = _teams(cfg, p, log)
    exact = teams.pop("exact", None)
    seeds = trial_seeds(cfg.seed, cfg.trials)
    for name in _crowd_teams(cfg):
        run_one = _runner(cfg, name, *teams[name])
        for i in range(cfg.trials):
            if (name, i) not in done:
                rec = run_one(int(seeds[i])) | {"team": name, "trial": i, "key": key}
                append_record(path, rec)
                done[(name, i)] = rec
    runs = {name: [done[(name, i)] for i in range(cfg.trials)] for name in ("expert", "pair") + _crowd_teams(cfg)}
    summ = summarise_runs(cfg, runs, p, exact) | {"model": figures}
    text = markdown(cfg, summ, command)
    log(text)
    write_json_atomic(out / "results.json", {"settings": dataclasses.asdict(cfg), "versions": versions(),
                                             "command": command, "summary": summ,
                                             "wall_seconds": time.perf_counter() - t0})
    atomic_write(out / "summary.md", lambda fh: fh.write(text))
    plot(out, summ)
    log(f"wrote {out / 'results.json'}, {out / 'summary.md'}, {out / 'crowd.png'}")
    return summ


def _crowd_teams(cfg: Settings) -> tuple[str, ...]:
    return CROWD_TEAMS + (ATTRIBUTION_TEAMS if cfg.attribution else ())


def _runner(cfg: Settings, name: str, model: CrowdModel, pols):
    """``run(seed) -> record`` of team ``name`` in its world: the discrete crowd env, or MuJoCo's team env of
    as many robots (the same table, balls and parking poses for every team)."""
    if cfg.sim == "discrete":
        env = CrowdEnv(model.config, model=model, observation="index", agents=_names(model.n_robots, name))
        return lambda seed: run_crowd(env, pols, seed=seed)
    from solvers.crowd import run_physics_crowd
    from sortenv.mujoco_team_v0 import MujocoTeamEnv

    env = MujocoTeamEnv(model.config)
    return lambda seed: run_physics_crowd(env, model, pols, seed=seed)


def _names(n: int, team: str) -> tuple[str, ...]:
    """The agents of ``team``'s env: experts then learners (``expert+learners``: one expert)."""
    if team == "expert+learners":
        return tuple(f"expert_{i}" for i in range(n - 2)) + ("learner_0", "learner_1")
    return tuple(f"expert_{i}" for i in range(n - 1)) + ("learner",)


def _stats(rs: list[dict], n_balls: int) -> dict:
    s = summarise(rs, n_balls)
    learner_major = sum(sum(v["major"] for k, v in r.get("by_pair", {}).items() if "learner" in k) for r in rs)
    return s | {"minor": int(sum(r["collisions_minor"] for r in rs)), "major": int(sum(r["collisions_major"] for r in rs)),
                "learner_major": int(learner_major)}


def _exact_stats(f: dict, first_learner: int) -> dict:
    """A :func:`solvers.crowd.forecast`'s time and majors: the experts' own pairs, the pairs with a learner."""
    def majors(with_learner: bool) -> float:
        return float(sum(v["major"] for k, v in f["by_pair"].items()
                         if (int(k.split("/")[1]) >= first_learner) == with_learner))
    return {"time": f["time"], "steps": f["steps"], "unfinished": f["unfinished"], "experts_major": majors(False),
            "learner_major": majors(True), "by_pair": f["by_pair"]}


def summarise_runs(cfg: Settings, runs: dict, p: Plan, exact: dict | None = None) -> dict:
    """Each team's statistics, the savings against the experts alone and the pair, the goal; with ``exact``
    (the discrete world's :func:`solvers.crowd.forecast` of each crowd team, and of each planned team what its
    planner forecast in its own model) the exact expectations and the savings they give."""
    per = {name: _stats(rs, p.config.n_balls) for name, rs in runs.items()}
    t = {name: np.array([r["time"] for r in rs]) for name, rs in runs.items()}

    rng = np.random.default_rng(0)

    def saving(a: str, b: str) -> dict:
        p_val = float(stats.ttest_ind(t[b], t[a], equal_var=False).pvalue) if len(t[a]) > 1 else float("nan")
        boot = [1.0 - rng.choice(t[a], t[a].size).mean() / rng.choice(t[b], t[b].size).mean() for _ in range(2000)]
        return {"saving": 1.0 - per[a]["time_mean"] / per[b]["time_mean"], "welch_p": p_val,
                "ci95": [float(np.quantile(boot, 0.025)), float(np.quantile(boot, 0.975))]}

    savings = {"experts+learner vs experts": saving("experts+learner", "experts"),
               "experts+informed vs experts": saving("experts+informed", "experts"),
               "experts+naive vs experts": saving("experts+naive", "experts"),
               "experts+learner vs expert": saving("experts+learner", "expert"),
               "expert+learners vs pair": saving("expert+learners", "pair"),
               "pair vs expert": saving("pair", "expert")}
    # after the default ones: their bootstrap draws are the same with and without --attribution
    savings |= {f"{name} vs experts": saving(name, "experts") for name in ATTRIBUTION_TEAMS if name in t}
    goal = savings["experts+learner vs experts"]["saving"]
    out = {"teams": per, "savings": savings, "divergence": p.info["divergence"],
           "goals": {"learner_saves_25_percent": {"value": goal, "target": 0.25, "met": bool(goal >= 0.25)}}}
    if exact:
        N = cfg.n_robots
        first = {name: N - 2 if name == "expert+learners" else N - 1 for name in exact}
        ex = {name: _exact_stats(f, first[name]) | (
            {"forecast": _exact_stats(f["forecast"], first[name])} if "forecast" in f else {})
              for name, f in exact.items()}
        base = ex["experts"]["time"]
        out["exact"] = {"teams": ex, "savings": {f"{name} vs experts": 1.0 - ex[name]["time"] / base for name in ex
                                                 if name not in ("experts", "expert+learners")}}
    return out


_LABELS = {"expert": "the expert alone", "pair": "expert + learner (two robots)",
           "experts": "the experts alone", "experts+learner": "experts + the learner's best response",
           "experts+naive": "experts + the naive teammate", "experts+informed": "experts + the informed best response",
           "expert+learners": "one expert + two learners planned together",
           "experts+learner/true interactions": "experts + the learner's plan with the true interactions",
           "experts+learner/true reward": "experts + the learner's plan with the true reward"}


_COLORS = {"expert": "#999999", "pair": "#777777", "experts": "#555555", "experts+learner": "#e78000",
           "experts+naive": "#c0392b", "experts+informed": "#4a6fc1", "expert+learners": "#2a9d8f",
           "experts+learner/true interactions": "#f2b066", "experts+learner/true reward": "#8fa8dc"}


def markdown(cfg: Settings, summ: dict, command: str = "ballsort crowd") -> str:
    N = cfg.n_robots
    head = ["team", "robots", "time (s)", "all sorted", "minor / major", "majors with a learner"]
    robots = {"expert": 1, "pair": 2, "experts": N - 1}
    rows = [[_LABELS[n], robots.get(n, N), f"{s['time_mean']:.1f} +- {s['time_std']:.1f}",
             f"{s['all_correct']}/{s['episodes']}", f"{s['minor']} / {s['major']}",
             "-" if n in ("expert", "pair", "experts") else s["learner_major"]] for n, s in summ["teams"].items()]
    sv = [[k, f"{100 * v['saving']:.1f} %", f"{100 * v['ci95'][0]:.1f} .. {100 * v['ci95'][1]:.1f} %", f"{v['welch_p']:.2g}"]
          for k, v in summ["savings"].items()]
    m = summ["model"]
    g = summ["goals"]["learner_saves_25_percent"]
    world = " in physics (MuJoCo)" if cfg.sim == "mujoco" else ""
    prior = f", prior {cfg.prior:g}" if cfg.prior != 1.0 else ""
    lines = [f"# {N} robots at one table{world}: {cfg.n_balls} balls, {cfg.trials} runs per team, "
             f"{cfg.learning_episodes} learning episodes{prior}, seed {cfg.seed}", "",
             f"`{' '.join([command, *sys.argv[1:]])}`", "", table(rows, head), "",
             table(sv, ["saving", "time saved", "95 % bootstrap interval", "Welch p"]),
             "", f"Crowd model: {m['joint_states']:,} joint states, {m['non_zeros']:,} non-zeros in the robots' step "
             f"matrices, built in {m['model_seconds']:.1f} s; best response {m['best_response']['seconds']:.1f} s "
             f"({m['best_response']['backups']} backups), two learners {m['two_learners']['seconds']:.1f} s, "
             f"informed {m['informed']['seconds']:.1f} s; peak resident memory {m['peak_rss_mb']:.0f} MB.", "",
             f"[{'MET' if g['met'] else 'MISSED'}] the learner's team saves {100 * g['value']:.1f} % of the experts' "
             f"time alone (goal >= 25 %)"]
    if "exact" in summ:
        ex = summ["exact"]
        erows = []
        for n, e in ex["teams"].items():
            fc = e.get("forecast")
            erows.append([_LABELS[n], f"{e['time']:.1f}", "-" if fc is None else f"{fc['time']:.1f}",
                          f"{e['experts_major']:.2f}", "-" if n == "experts" else f"{e['learner_major']:.2f}",
                          "-" if fc is None else f"{fc['experts_major']:.2f} / {fc['learner_major']:.2f}"])
        lines += ["", "Exact expectations in the true crowd model (`solvers.crowd.forecast`: the policies' chain propagated "
                  f"over {cfg.n_robots} robots' joint states, what the runs above estimate), and what each planner forecast "
                  "in its own model (the experts' learned policies, the posterior mean of its counts):", "",
                  table(erows, ["team", "expected time (s)", "planner's forecast (s)", "majors between experts",
                                "majors with a learner", "forecast majors (experts / with a learner)"]), "",
                  "Exact savings against the experts alone: " + ", ".join(
                      f"{k.split(' vs ')[0]} {100 * v:.1f} %" for k, v in ex["savings"].items()) + "."]
    return "\n".join(lines) + "\n"


def plot(out: Path, summ: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summ["teams"])
    means = [summ["teams"][n]["time_mean"] for n in names]
    sds = [summ["teams"][n]["time_std"] for n in names]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    ax.barh(range(len(names)), means, xerr=sds, color=[_COLORS[n] for n in names])
    ax.set_yticks(range(len(names)), [_LABELS[n] for n in names])
    ax.invert_yaxis()
    ax.set_xlabel("time to sort the table (s, mean +- sd)")
    path = out / "crowd.png"
    atomic_write(path, lambda fh: fig.savefig(fh, dpi=110, bbox_inches="tight", format="png"), binary=True, suffix=".tmp.png")
    plt.close(fig)
    return path
