"""Time as the robots live it: the discrete team with asynchronous timing against its oracle and the
expert alone, what the semi-Markov model costs, and how fast the async env steps (issue 14).

The task is the physics calibration's (``sortenv/data/physics_calibration.json``: the measured skill
durations, success rates and interaction frequencies) with every drive one action
(``drive_steps=1``), timed on the grid of ``--tick`` seconds.  The method plans as in the main job
(the expert's one demonstration, MaxEnt IRL, interaction learning, :func:`solvers.method.plan`),
then the learner best-responds on the async model (:func:`solvers.async_plan.async_best_response`,
discount per elapsed time) and the oracle plans both robots on it with the true model.  Each agent
runs ``--trials`` times in ``discrete_team_v0.parallel_env(timing="async")``: the expert alone (the
learner waits at home), the team (true expert + best response) and the oracle's joint policy.

Also measured: the grid's rounding (the predicted task time of each plan on ``--tick`` against the
same plan on a grid half as fine, the best response re-planned there, and the expert alone on the
grid against its exact durations), the semi-Markov problem's size
and cost for ``--cost-balls`` (each in a fresh process: joint states, non-zeros, build and solve
seconds, peak resident memory), and the async env's steps per second against MPE2's newest
``simple_spread`` in this same process (the median of interleaved rounds, as benchmarks/throughput.py).

Goals (issue 14): the team within 3 % of the async oracle's task time, 0 major collisions, all
balls correct in every run; the 12-ball best response built and solved in under 10 s and 2 GB;
rounding under 1 %; the env at least 10x simple_spread's steps per second.

    python -m benchmarks.async_timing                      # the full run (resumable; --fresh starts over)
    python -m benchmarks.async_timing --trials 3 --n-balls 3 --cost-balls 3 --tick 0.5 --episodes 50 --steps 500
"""

from __future__ import annotations

import dataclasses
import resource
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from benchmarks._common import goal, goal_lines, parse_settings, settings_key, spread_env, table, versions, write_json_atomic
from sortenv._io import append_record, resume_records


@dataclasses.dataclass(frozen=True)
class Settings:
    """The discrete async team, its oracle and the expert alone; the async model's cost; the env's speed."""

    trials: int = 100
    """Evaluation runs of each agent."""
    n_balls: int = 12
    """Balls on the table in the runs."""
    tick: float = 0.25
    """Seconds of the time grid."""
    episodes: int = 1000
    """Interaction-learning episodes of the plan."""
    seed: int = 0
    """Seed of the plan and of the runs."""
    replan_ticks: str = "0.125"
    """Finer grids (seconds, comma-separated, each finer than --tick) on which both plans are made again and
    their predicted task times computed: whether the prediction has converged in the grid."""
    cost_balls: str = "12,24,48"
    """Ball counts of the cost table (comma-separated)."""
    steps: int = 20_000
    """Parallel steps per throughput measurement of the async env (MPE2 gets a tenth)."""
    rounds: int = 5
    """Interleaved throughput rounds; the median is reported."""
    out: str = "results/async_timing"
    """Folder of the results."""
    fresh: bool = False
    """Start over instead of resuming finished runs."""


def task_config(n_balls: int):
    """The calibrated task with drives in one action and a step limit no async run reaches."""
    from sortenv.mujoco.calibration import load_calibration

    cfg, _ = load_calibration(n_balls=n_balls)
    return cfg.replace(drive_steps=1, max_steps=50 * n_balls + 500)


def _plan(cfg: Settings):
    from solvers import async_plan as ap
    from solvers import ba_dec_mdp as bdm
    from solvers.method import plan
    from solvers.worlds import DiscreteWorld
    from sortenv.async_team import AsyncTeamModel

    tc = task_config(cfg.n_balls)
    p = plan(DiscreteWorld(tc), seed=cfg.seed, episodes=cfg.episodes, log=lambda *_: None)
    model = AsyncTeamModel(tc, tick=cfg.tick)
    jm = bdm.JointModel(model.team, p.weights, collision_cost=p.collision_cost)
    br = ap.async_best_response(model, jm, p.expert_learned, p.interaction_counts())
    orc = ap.async_oracle(model, collision_cost=p.collision_cost)
    return tc, p, model, jm, br, orc


def _predictions(cfg: Settings, tc, p, model, jm, br, orc) -> dict:
    """Predicted task times of the plans on the grid; of the same plans on a grid half as fine
    (:func:`solvers.async_plan.refine_policy`: what the grid's rounding does to one policy's time);
    of the best response re-planned on that grid; of the expert alone, on the grid and exact."""
    from solvers import async_plan as ap
    from solvers.agents import ExpertAgent
    from sortenv.async_team import AsyncTeamModel

    counts = p.interaction_counts()
    orc_jm = type(jm)(model.team, model.task.weights, collision_cost=p.collision_cost)
    fine = AsyncTeamModel(tick=cfg.tick / 2, team=model.team)
    out = {}
    for m in (model, fine):
        br_smdp = ap.build_smdp(m, jm, counts.mean(), expert_policy=p.expert_learned)
        orc_smdp = ap.build_smdp(m, orc_jm, model.team.outcome_prob)
        if m is model:
            out |= {"team": ap.task_time(m, br_smdp, br.policy), "oracle": ap.task_time(m, orc_smdp, orc.policy),
                    "oracle_epochs": {f"{m.tick:g}": ap.epoch_statistics(m, orc_smdp, orc.policy, model.team.outcome_prob)}}
        else:
            out |= {"team_half_tick": ap.task_time(m, br_smdp, ap.refine_policy(model, m, br.policy)),
                    "oracle_half_tick": ap.task_time(m, orc_smdp, ap.refine_policy(model, m, orc.policy, joint_actions=True)),
                    "team_replanned_half_tick": ap.task_time(
                        m, br_smdp, ap.async_best_response(m, jm, p.expert_learned, counts).policy)}
        del br_smdp, orc_smdp
    out["replanned"] = _replanned(cfg, model, jm, orc_jm, p, half=(fine, out["team_replanned_half_tick"]))
    for tick, r in out["replanned"].items():  # what each grid's oracle meets in a task (expected)
        out["oracle_epochs"][tick] = r.pop("oracle_epochs")
    ex = ExpertAgent(tc)
    return out | {"solo_grid": ap.solo_task_time(ex.model, ex.policy, ap.solo_seconds(model)),
                  "solo_exact": ap.solo_task_time(ex.model, ex.policy, model.task.durations_from)}


def replan_ticks(cfg: Settings) -> list[float]:
    ticks = [float(t) for t in cfg.replan_ticks.split(",") if t.strip()]
    if any(not 0 < t < cfg.tick for t in ticks):
        raise ValueError(f"--replan-ticks={cfg.replan_ticks!r} is invalid: each a grid finer than --tick={cfg.tick}")
    return sorted(ticks, reverse=True)


def _replanned(cfg: Settings, model, jm, orc_jm, p, half) -> dict[str, dict]:
    """The best response and the oracle made again on each finer grid, and their predicted task
    times there: ``{tick: {"team": s, "oracle": s}}``.  ``half``: the model of the grid half as fine
    and the best response's time re-planned on it, which :func:`_predictions` made already."""
    from solvers import async_plan as ap
    from sortenv.async_team import AsyncTeamModel

    counts = p.interaction_counts()
    out = {}
    for tick in replan_ticks(cfg):
        if tick == half[0].tick:
            m, team = half
        else:
            m = AsyncTeamModel(tick=tick, team=model.team)
            br_smdp = ap.build_smdp(m, jm, counts.mean(), expert_policy=p.expert_learned)
            team = ap.task_time(m, br_smdp, ap.async_best_response(m, jm, p.expert_learned, counts).policy)
            del br_smdp
        orc_smdp = ap.build_smdp(m, orc_jm, model.team.outcome_prob)
        orc_policy = ap.async_oracle(m, collision_cost=p.collision_cost).policy
        oracle = ap.task_time(m, orc_smdp, orc_policy)
        stats = ap.epoch_statistics(m, orc_smdp, orc_policy, model.team.outcome_prob)
        del orc_smdp, m, orc_policy
        out[f"{tick:g}"] = {"team": team, "oracle": oracle, "oracle_epochs": stats}
    return out


def _runs(cfg: Settings, tc, model, br, orc, path: Path, key: str) -> dict[str, list[dict]]:
    from solvers import async_plan as ap
    from solvers.agents import ExpertAgent
    from solvers.evaluate import run_team
    from solvers.worlds import trial_seeds
    from sortenv import discrete_team_v0
    from sortenv.async_team import AsyncTeamModel

    done = {(r["agent"], r["trial"]): r for r in resume_records(path, key, fresh=cfg.fresh)}
    env = discrete_team_v0.parallel_env(tc, timing="async", model=model)
    # the expert alone works with a robot's own durations (the team's are two robots at one table)
    alone = tc.replace(team_durations=None)
    solo_model = model if alone == tc else AsyncTeamModel(alone, tick=model.tick)
    solo_env = env if alone == tc else discrete_team_v0.parallel_env(alone, timing="async", model=solo_model)
    expert = ap.WhenFree(ExpertAgent(tc), model)
    pairs = {"solo": (ap.WhenFree(ExpertAgent(tc), solo_model), ap.WhenFree(_Idle(model.task.NOOP), solo_model)),
             "team": (expert, ap.AsyncAgent(model, br.policy, role="learner")),
             "oracle": (ap.AsyncAgent(model, orc.policy, role="expert", joint_actions=True),
                        ap.AsyncAgent(model, orc.policy, role="learner", joint_actions=True))}
    seeds = trial_seeds(cfg.seed, cfg.trials)
    for i in range(cfg.trials):
        for agent, (e, l) in pairs.items():
            if (agent, i) not in done:
                rec = run_team(solo_env if agent == "solo" else env, e, l, seed=int(seeds[i])) | {
                    "agent": agent, "trial": i, "key": key}
                append_record(path, rec)
                done[(agent, i)] = rec
    return {a: [done[(a, i)] for i in range(cfg.trials)] for a in pairs}


class _Idle:
    """The learner staying at home: the expert alone."""

    def __init__(self, noop: int):
        self.noop = noop

    def act(self, observation) -> int:
        return self.noop


def _cost_child(n_balls: int, tick: float, seed: int) -> dict:
    """The best response's and the oracle's cost at ``n_balls`` (run in a fresh process)."""
    from solvers import async_plan as ap
    from solvers import ba_dec_mdp as bdm
    from solvers.agents import ExpertAgent
    from sortenv.async_team import AsyncTeamModel
    from sortenv.team import TeamModel

    tc = task_config(n_balls)
    cpu0, t0 = time.process_time(), time.perf_counter()
    team = TeamModel(tc)
    model = AsyncTeamModel(tick=tick, team=team)
    t_model, cpu_model = time.perf_counter() - t0, time.process_time() - cpu0
    pe = bdm.expert_joint_policy(team, ExpertAgent(tc).policy)
    jm = bdm.JointModel(team, team.task.weights)
    counts = bdm.InteractionCounts.empty(team.n_contexts)
    cpu1 = time.process_time()
    br = ap.async_best_response(model, jm, pe, counts)
    cpu = time.process_time() - cpu1 + cpu_model
    return {"cpu_seconds": cpu, "n_balls": n_balls, "sync_states": team.n_states, "async_states": model.n_states,
            "model_seconds": t_model, "states": br.states, "nonzeros": br.nonzeros,
            "build_seconds": br.build_seconds, "solve_seconds": br.solve_seconds,
            "total_seconds": t_model + br.build_seconds + br.solve_seconds,
            "peak_mb": _peak_mb()}


def _peak_mb() -> float:
    """This process's peak resident memory in MB: Linux's ``VmHWM`` (``ru_maxrss`` would keep the
    high-water mark of the parent this process was forked from, across exec)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _costs(cfg: Settings, path: Path, key: str) -> list[dict]:
    done = {r["n_balls"]: r for r in resume_records(path, key)}
    for n in [int(b) for b in cfg.cost_balls.split(",") if b.strip()]:
        if n not in done:
            with ProcessPoolExecutor(1, mp_context=get_context("spawn")) as pool:
                rec = pool.submit(_cost_child, n, cfg.tick, cfg.seed).result() | {"key": key}
            append_record(path, rec)
            done[n] = rec
    return [done[int(b)] for b in cfg.cost_balls.split(",") if b.strip()]


def _rate(env, actions: list[dict], seed: int) -> float:
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
        if not env.agents:
            env.reset()
    return len(actions) / (time.perf_counter() - t0)


def _throughput(cfg: Settings, tc, model) -> dict:
    from sortenv import discrete_team_v0

    rng = np.random.default_rng(cfg.seed)
    env = discrete_team_v0.parallel_env(tc, timing="async", model=model)
    acts = [{"expert": int(a), "learner": int(b)} for a, b in rng.integers(model.n_actions, size=(cfg.steps, 2))]
    name, module = spread_env()
    spread = module.parallel_env()
    spread.reset(seed=cfg.seed)
    sp_acts = [{g: int(x) for g, x in zip(spread.possible_agents, row)}
               for row in rng.integers(5, size=(max(cfg.steps // 10, 100), len(spread.possible_agents)))]
    rates = {"async": [], name: []}
    for r in range(cfg.rounds):
        rates["async"].append(_rate(env, acts, cfg.seed + r))
        rates[name].append(_rate(spread, sp_acts, cfg.seed + r))
    med = {k: statistics.median(v) for k, v in rates.items()}
    return {"reference": name, "median": med, "rounds": rates, "ratio": med["async"] / med[name]}


def _summary(runs: dict[str, list[dict]], n_balls: int) -> dict:
    out = {}
    for agent, rs in runs.items():
        t = np.array([r["time"] for r in rs])
        out[agent] = {"time_mean": float(t.mean()), "time_sd": float(t.std(ddof=1)) if t.size > 1 else 0.0,
                      "all_correct": int(sum(r["sorted_correctly"] == n_balls for r in rs)),
                      "minor": int(sum(r["collisions_minor"] for r in rs)),
                      "major": int(sum(r["collisions_major"] for r in rs)), "runs": len(rs)}
    return out


def run(cfg: Settings) -> dict:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    replan_ticks(cfg)  # bad input fails before the plan is made
    key = settings_key(cfg, ignore=("out", "fresh", "cost_balls", "steps", "rounds", "replan_ticks"))
    t0 = time.perf_counter()
    tc, p, model, jm, br, orc = _plan(cfg)
    plan_seconds = time.perf_counter() - t0
    pred = _predictions(cfg, tc, p, model, jm, br, orc)
    summary = _summary(_runs(cfg, tc, model, br, orc, out / "runs.jsonl", key), cfg.n_balls)
    costs = _costs(cfg, out / "costs.jsonl", settings_key(cfg, ignore=("out", "fresh", "cost_balls", "trials", "replan_ticks",
                                                                         "steps", "rounds", "n_balls", "episodes")))
    speed = _throughput(cfg, tc, model)
    return _report(cfg, tc, model, br, orc, pred, summary, costs, speed, plan_seconds)


def _grids(tick: float, pred: dict) -> list[tuple[str, dict]]:
    """``[(grid, {"team": s, "oracle": s}), ...]``: the model's grid, then each finer one re-planned, coarse to fine."""
    return [(f"{tick:g}", {"team": pred["team"], "oracle": pred["oracle"]}), *pred["replanned"].items()]


def _successive_changes(tick: float, pred: dict) -> dict[str, dict]:
    """Relative change of the re-planned predicted times from each grid to the next finer one
    (``{"0.25->0.125": {"team": x, "oracle": y}, ...}``)."""
    grids = _grids(tick, pred)
    return {f"{a}->{b}": {w: abs(pa[w] - pb[w]) / pb[w] for w in ("team", "oracle")}
            for (a, pa), (b, pb) in zip(grids, grids[1:])}


def _against_finest(tick: float, pred: dict) -> dict[str, dict]:
    """Relative difference of each grid's re-planned predicted times from the finest grid's, the nearest
    to the limit of no rounding (``{"0.25": {"team": x, "oracle": y}, ...}``, the finest grid left out):
    what rounding to that grid changes, where :func:`_successive_changes` are how the grids approach the limit."""
    grids = _grids(tick, pred)
    finest = grids[-1][1]
    return {a: {w: abs(pa[w] - finest[w]) / finest[w] for w in ("team", "oracle")} for a, pa in grids[:-1]}


def _report(cfg, tc, model, br, orc, pred, summary, costs, speed, plan_seconds) -> dict:
    team_t, orc_t, solo_t = (summary[a]["time_mean"] for a in ("team", "oracle", "solo"))
    rounding = {"team": abs(pred["team"] - pred["team_half_tick"]) / pred["team_half_tick"],
                "oracle": abs(pred["oracle"] - pred["oracle_half_tick"]) / pred["oracle_half_tick"],
                "team_replanned": abs(pred["team"] - pred["team_replanned_half_tick"]) / pred["team_replanned_half_tick"],
                "solo": abs(pred["solo_grid"] - pred["solo_exact"]) / pred["solo_exact"],
                "replanned": _successive_changes(cfg.tick, pred), "against_finest": _against_finest(cfg.tick, pred)}
    finest = min(replan_ticks(cfg), default=None)
    c12 = next((c for c in costs if c["n_balls"] == 12), None)
    goals = [goal("team over the async oracle's task time - 1", team_t / orc_t - 1, 0.03, higher_is_better=False),
             goal("major collisions (team)", summary["team"]["major"], 0, higher_is_better=False),
             goal("team runs with every ball correct", summary["team"]["all_correct"], cfg.trials,
                  higher_is_better=True),
             goal("grid rounding of the team's predicted time (its plan on a grid half as fine)", rounding["team"],
                  0.01, higher_is_better=False),
             goal("grid rounding of the oracle's predicted time (its plan on a grid half as fine)", rounding["oracle"],
                  0.01, higher_is_better=False),
             goal("grid rounding of the expert alone's time", rounding["solo"], 0.01, higher_is_better=False),
             *[goal(f"grid rounding of the {who}'s predicted time, re-planned on each finer grid (largest change "
                    "between successive grids)", max(c[who] for c in rounding["replanned"].values()), 0.01,
                    higher_is_better=False) for who in ("team", "oracle") if rounding["replanned"]],
             *[goal(f"grid rounding of the {who}'s predicted time on the model's {cfg.tick:g} s grid, against its plan "
                    f"re-planned on the finest grid ({finest:g} s)", rounding["against_finest"][f"{cfg.tick:g}"][who],
                    0.01, higher_is_better=False) for who in ("team", "oracle") if finest is not None],
             goal(f"async env steps per s over {speed['reference']}'s", speed["ratio"], 10.0, higher_is_better=True)]
    if c12 is not None:
        goals += [goal("12-ball best response: model, build and solve seconds", c12["total_seconds"], 10.0,
                       higher_is_better=False),
                  goal("12-ball best response: model, build and solve CPU seconds", c12["cpu_seconds"], 10.0,
                       higher_is_better=False),
                  goal("12-ball best response: peak MB", c12["peak_mb"], 2048.0, higher_is_better=False)]
    result = {"settings": dataclasses.asdict(cfg), "versions": versions("mpe2"), "config": tc.to_dict(),
              "ticks": dict(zip(model.task.actions, model.ticks.tolist())), "plan_seconds": plan_seconds,
              "best_response": br.summary(), "oracle": orc.summary(), "predicted": pred, "rounding": rounding,
              "runs": summary, "saving": {"team": 1 - team_t / solo_t, "oracle": 1 - orc_t / solo_t,
                                          "team_predicted": 1 - pred["team"] / pred["solo_grid"],
                                          "oracle_predicted": 1 - pred["oracle"] / pred["solo_grid"]},
              "costs": costs, "throughput": speed, "goals": goals}
    write_json_atomic(Path(cfg.out) / "results.json", result)
    return result


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv)
    res = run(cfg)
    rows = [[a, f"{s['time_mean']:.1f} +- {s['time_sd']:.1f}", f"{s['all_correct']}/{s['runs']}", s["minor"],
             s["major"]] for a, s in res["runs"].items()]
    print(table(rows, ["agent", "task time (s)", "all correct", "minor", "major"]))
    pr, sv = res["predicted"], res["saving"]
    print(f"predicted: team {pr['team']:.2f} s (its plan on half the tick {pr['team_half_tick']:.2f} s, re-planned there "
          f"{pr['team_replanned_half_tick']:.2f} s), oracle {pr['oracle']:.2f} s (on half the tick "
          f"{pr['oracle_half_tick']:.2f} s); expert alone {pr['solo_grid']:.2f} s on the grid, {pr['solo_exact']:.2f} s exact")
    for tick, r in pr["replanned"].items():
        print(f"re-planned on a {tick} s grid: team {r['team']:.2f} s, oracle {r['oracle']:.2f} s")
    for tick, r in res["rounding"]["against_finest"].items():
        print(f"the {tick} s grid against the finest: team {100 * r['team']:.2f} %, oracle {100 * r['oracle']:.2f} % apart")
    for tick, e in pr["oracle_epochs"].items():
        print(f"the oracle planned on a {tick} s grid, per task (expected): {e['epochs']:.1f} decision epochs, "
              f"{e['in_interaction_states']:.1f} of them in interaction states (each pays the flat penalty), "
              f"{e['interacting']:.2f} interacting (each draws an outcome), {e['collisions']:.3f} collisions "
              f"({e['major']:.3f} major)")
    print(f"saving: team {100 * sv['team']:.1f} % (predicted {100 * sv['team_predicted']:.1f} %), oracle "
          f"{100 * sv['oracle']:.1f} % (predicted {100 * sv['oracle_predicted']:.1f} %)")
    print(table([[c["n_balls"], f"{c['sync_states']:,}", f"{c['async_states']:,}", f"{c['states']:,}",
                  f"{c['nonzeros']:,}", f"{c['model_seconds']:.2f}", f"{c['build_seconds']:.2f}",
                  f"{c['solve_seconds']:.2f}", f"{c['cpu_seconds']:.2f}", f"{c['peak_mb']:.0f}"] for c in res["costs"]],
                ["balls", "sync states", "async states", "reached", "non-zeros", "model s", "build s", "solve s",
                 "CPU s (all three)", "peak MB"]))
    th = res["throughput"]
    print(f"async env {th['median']['async']:,.0f} steps/s, {th['reference']} {th['median'][th['reference']]:,.0f}: "
          f"{th['ratio']:.1f}x")
    print(goal_lines(res["goals"]))
    return res


if __name__ == "__main__":
    main()
