"""Steps per second of the discrete envs against Gymnasium's Taxi and PettingZoo's MPE2.

Goals: a ``BallSort-v0`` step costs no more than a ``Taxi-v4`` step (ratio <= 1.0, both
unwrapped and through ``gymnasium.make``); the two-robot env runs at least 10x the parallel
steps per second of MPE2's ``simple_spread`` (its newest version installed: ``simple_spread_v4`` in
mpe2 1.2; a missing mpe2 or spread env is an error, never a silently dropped row).  All figures are measured in this one
process, interleaved over several rounds, and the median round is kept, so the ratios hold
on a shared, noisy machine.

    python -m benchmarks.throughput            # full run
    python -m benchmarks.throughput --quick    # smoke run
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from benchmarks._common import parse_settings, spread_env, table, versions, write_json_atomic


@dataclasses.dataclass(frozen=True)
class Settings:
    """Throughput of BallSort's discrete envs against reference envs."""

    steps: int = 200_000
    """Environment steps per measurement of a single-agent env."""
    parallel_steps: int = 50_000
    """Parallel (joint) steps per measurement of a multi-agent env (MPE2 gets a tenth of them)."""
    rounds: int = 5
    """Interleaved measurement rounds; the median round is reported."""
    seed: int = 0
    """Seed of the envs and of the pre-drawn random actions."""
    out: str = "results/throughput"
    """Folder of the results file."""
    quick: bool = False
    """Tiny settings for a smoke test."""


def _rate_single(env, actions: np.ndarray, seed: int) -> float:
    env.reset(seed=seed)
    acts = actions.tolist()
    step, reset = env.step, env.reset
    t0 = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = step(a)
        if term or trunc:
            reset()
    return len(acts) / (time.perf_counter() - t0)


def _rate_parallel(env, actions: list[dict], seed: int) -> float:
    env.reset(seed=seed)
    step, reset = env.step, env.reset
    t0 = time.perf_counter()
    for a in actions:
        step(a)
        if not env.agents:
            reset()
    return len(actions) / (time.perf_counter() - t0)


def run(cfg: Settings) -> dict:
    import sortenv  # noqa: F401 - registers BallSort-v0
    from sortenv import discrete_team_v0

    rng = np.random.default_rng(cfg.seed)
    n, n_par = cfg.steps, cfg.parallel_steps
    solo_actions = rng.integers(8, size=n)
    taxi_actions = rng.integers(6, size=n)
    team = discrete_team_v0.parallel_env()
    team_actions = [{"expert": int(a), "learner": int(b)} for a, b in rng.integers(8, size=(n_par, 2))]
    envs = {
        "BallSort-v0 (unwrapped)": (gym.make("BallSort-v0").unwrapped, solo_actions),
        "Taxi-v4 (unwrapped)": (gym.make("Taxi-v4").unwrapped, taxi_actions),
        "BallSort-v0 (gymnasium.make)": (gym.make("BallSort-v0"), solo_actions),
        "Taxi-v4 (gymnasium.make)": (gym.make("Taxi-v4"), taxi_actions),
    }
    spread_name, spread_module = spread_env()
    spread = spread_module.parallel_env()
    spread.reset(seed=cfg.seed)
    n_spread = max(n_par // 10, 100)
    spread_actions = [{ag: int(x) for ag, x in zip(spread.possible_agents, row)}
                      for row in rng.integers(5, size=(n_spread, len(spread.possible_agents)))]
    spread_row = f"MPE2 {spread_name} (parallel)"
    rates: dict[str, list[float]] = {k: [] for k in envs}
    rates["discrete_team_v0 (parallel)"] = []
    rates[spread_row] = []
    for r in range(cfg.rounds):
        for name, (env, acts) in envs.items():
            rates[name].append(_rate_single(env, acts, cfg.seed + r))
        rates["discrete_team_v0 (parallel)"].append(_rate_parallel(team, team_actions, cfg.seed + r))
        rates[spread_row].append(_rate_parallel(spread, spread_actions, cfg.seed + r))
    med = {k: statistics.median(v) for k, v in rates.items()}
    ratios = {
        "BallSort/Taxi step cost, unwrapped": med["Taxi-v4 (unwrapped)"] / med["BallSort-v0 (unwrapped)"],
        "BallSort/Taxi step cost, gymnasium.make": med["Taxi-v4 (gymnasium.make)"] / med["BallSort-v0 (gymnasium.make)"],
    }
    goals = {
        "BallSort/Taxi step cost, unwrapped": ("<=", 1.0),
        "BallSort/Taxi step cost, gymnasium.make": ("<=", 1.0),
    }
    ratios[f"team/{spread_name} parallel steps per s"] = med["discrete_team_v0 (parallel)"] / med[spread_row]
    goals[f"team/{spread_name} parallel steps per s"] = (">=", 10.0)
    met = {k: (ratios[k] <= g if op == "<=" else ratios[k] >= g) for k, (op, g) in goals.items()}
    return {"settings": dataclasses.asdict(cfg), "versions": versions("mpe2"), "steps_per_second": med,
            "rounds": rates, "ratios": ratios, "goals": {k: f"{op} {g}" for k, (op, g) in goals.items()},
            "goals_met": met}


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv)
    if cfg.quick:
        cfg = dataclasses.replace(cfg, steps=2000, parallel_steps=2000, rounds=1)
    res = run(cfg)
    print(table([[k, f"{v:,.0f}"] for k, v in res["steps_per_second"].items()], ["env", "steps/s (median)"]))
    print()
    print(table([[k, v, res["goals"][k], "met" if res["goals_met"][k] else "MISSED"] for k, v in res["ratios"].items()],
                ["ratio", "value", "goal", ""]))
    path = write_json_atomic(Path(cfg.out) / "throughput.json", res)
    print(f"\nwrote {path}")
    return res


if __name__ == "__main__":
    main()
