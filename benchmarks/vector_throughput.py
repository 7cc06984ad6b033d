"""Env-steps per second of the batched envs against Gymnasium's SyncVectorEnv over Taxi and MPE2.

Goals (issue 16): batched ``BallSort-v0`` at least 50x the env-steps/s of ``SyncVectorEnv`` over
``Taxi-v4`` with 64 envs; the batched two-robot team at least 100x the parallel steps/s of MPE2's
``simple_spread``.  Every env is made through ``gymnasium.make_vec`` (``vector_entry_point`` for
ours, ``sync`` for the references) and stepped with random actions in this one process, one
core, interleaved over several rounds; the median round is kept.  Rates are per second of this
process's CPU time (``time.process_time``), so time the process spends waiting for a core on a
shared, loaded machine counts for neither side of a ratio.  The batched envs are measured at the
reference's 64 envs and at a large batch.  Batched ``BallSort-v0`` is measured with its default
backend (``"auto"``: numba's compiled step when numba is installed, ``pip install 'ballsort[fast]'``)
and with the numpy backend as its own row; the goals are the default backend's, and the results'
versions record numba's.  Every env takes one step before the rounds (a warm-up), so numba's
compilation, or the loading of its cached kernel, is not timed.

    python -m benchmarks.vector_throughput            # full run
    python -m benchmarks.vector_throughput --quick    # smoke run
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from benchmarks._common import goal, goal_lines, parse_settings, spread_env, table, versions, write_json_atomic


@dataclasses.dataclass(frozen=True)
class Settings:
    """Throughput of the batched envs against SyncVectorEnv(Taxi-v4) and MPE2's simple_spread."""

    num_envs: int = 64
    """Sub-envs of the references (SyncVectorEnv over Taxi-v4 and over BallSort-v0) and of the first batched rows."""
    large_num_envs: int = 1024
    """Sub-envs of the large batched rows."""
    batched_steps: int = 2000
    """Batch steps per measurement of a batched env."""
    sync_steps: int = 300
    """Batch steps per measurement of a SyncVectorEnv (one Python step per sub-env: slower)."""
    spread_steps: int = 500
    """Parallel steps per measurement of MPE2's simple_spread."""
    rounds: int = 3
    """Interleaved measurement rounds; the median round is reported."""
    seed: int = 0
    """Seed of the envs and of the random actions."""
    out: str = "results/vector_throughput"
    """Folder of the results file."""
    quick: bool = False
    """Tiny settings for a smoke test."""


def _rate_vector(env, steps: int, rng: np.random.Generator) -> float:
    """Env-steps per CPU second (batch steps x sub-envs) under random actions."""
    env.reset(seed=int(rng.integers(2**31)))
    actions = [env.action_space.sample() for _ in range(steps)]
    step = env.step
    t0 = time.process_time()
    for a in actions:
        step(a)
    return steps * env.num_envs / (time.process_time() - t0)


def _rate_parallel(env, steps: int, rng: np.random.Generator) -> float:
    """Parallel (joint) steps per CPU second of a PettingZoo parallel env under random actions."""
    env.reset(seed=int(rng.integers(2**31)))
    actions = [{ag: env.action_space(ag).sample() for ag in env.possible_agents} for _ in range(steps)]
    t0 = time.process_time()
    for a in actions:
        env.step(a)
        if not env.agents:
            env.reset()
    return steps / (time.process_time() - t0)


def _envs(cfg: Settings):
    """name -> (env, steps, kind) of every measured env."""
    import sortenv  # noqa: F401 - registers the ids
    from solvers.agents import ExpertAgent
    from sortenv.team import TeamModel
    from sortenv.vector import TeamVectorEnv

    team, expert = TeamModel(), ExpertAgent()
    n, big = cfg.num_envs, cfg.large_num_envs
    vec = "vector_entry_point"
    envs = {
        f"Taxi-v4 SyncVectorEnv ({n})": (gym.make_vec("Taxi-v4", n, vectorization_mode="sync"), cfg.sync_steps),
        f"BallSort-v0 SyncVectorEnv ({n})": (gym.make_vec("BallSort-v0", n, vectorization_mode="sync"), cfg.sync_steps),
    }
    for k in (n, big):
        solo = gym.make_vec("BallSort-v0", k, vectorization_mode=vec)
        envs[f"BallSort-v0 batched ({k})"] = (solo, cfg.batched_steps)
        if solo.unwrapped.backend != "numpy":  # the default is compiled: the numpy backend on its own row
            envs[f"BallSort-v0 batched numpy ({k})"] = (gym.make_vec("BallSort-v0", k, vectorization_mode=vec,
                                                                     backend="numpy"), cfg.batched_steps)
        envs[f"BallSortTeam-v0 batched ({k})"] = (gym.make_vec("BallSortTeam-v0", k, vectorization_mode=vec,
                                                               model=team, expert=expert), cfg.batched_steps)
        envs[f"two-robot team batched ({k})"] = (TeamVectorEnv(k, model=team), cfg.batched_steps)
    return envs


def run(cfg: Settings) -> dict:
    rng = np.random.default_rng(cfg.seed)
    envs = _envs(cfg)
    spread_name, spread_module = spread_env()
    spread = spread_module.parallel_env()
    spread_row = f"MPE2 {spread_name} (parallel)"
    rates: dict[str, list[float]] = {k: [] for k in [*envs, spread_row]}
    for env, _ in envs.values():  # warm-up: numba compiles (or loads its cached kernel) at the first step
        env.reset(seed=cfg.seed)
        env.step(env.action_space.sample())
    for _ in range(cfg.rounds):
        for name, (env, steps) in envs.items():
            rates[name].append(_rate_vector(env, steps, rng))
        rates[spread_row].append(_rate_parallel(spread, cfg.spread_steps, rng))
    med = {k: statistics.median(v) for k, v in rates.items()}
    n, big = cfg.num_envs, cfg.large_num_envs
    taxi = med[f"Taxi-v4 SyncVectorEnv ({n})"]
    goals = [goal(f"batched BallSort-v0 ({k}) / SyncVectorEnv Taxi-v4 ({n}) env-steps/s",
                  med[f"BallSort-v0 batched ({k})"] / taxi, 50.0, higher_is_better=True, unit="x") for k in (n, big)]
    goals += [goal(f"batched two-robot team ({k}) / {spread_name} parallel steps/s",
                   med[f"two-robot team batched ({k})"] / med[spread_row], 100.0, higher_is_better=True, unit="x")
              for k in (n, big)]
    ratios = {"batched BallSort-v0 (n) / SyncVectorEnv BallSort-v0 (n)": med[f"BallSort-v0 batched ({n})"]
              / med[f"BallSort-v0 SyncVectorEnv ({n})"],
              "batched BallSortTeam-v0 (large) / SyncVectorEnv Taxi-v4 (n)": med[f"BallSortTeam-v0 batched ({big})"] / taxi}
    for k in (n, big):
        if f"BallSort-v0 batched numpy ({k})" in med:
            ratios[f"batched BallSort-v0 numpy ({k}) / SyncVectorEnv Taxi-v4 (n)"] = (
                med[f"BallSort-v0 batched numpy ({k})"] / taxi)
    backend = envs[f"BallSort-v0 batched ({n})"][0].unwrapped.backend
    return {"settings": dataclasses.asdict(cfg), "versions": versions("mpe2", "numba"), "ballsort_backend": backend,
            "steps_per_second": med, "rounds": rates, "ratios": ratios, "goals": goals}


def main(argv=None) -> dict:
    cfg = parse_settings(Settings, argv)
    if cfg.quick:
        cfg = dataclasses.replace(cfg, num_envs=8, large_num_envs=32, batched_steps=50, sync_steps=20,
                                  spread_steps=20, rounds=1)
    res = run(cfg)
    print(f"BallSort-v0 batched: the {res['ballsort_backend']} backend (default), numba "
          f"{res['versions'].get('numba', 'not installed')}")
    print(table([[k, f"{v:,.0f}"] for k, v in res["steps_per_second"].items()], ["env", "env-steps per CPU second (median)"]))
    print()
    print(table([[k, f"{v:.3g}"] for k, v in res["ratios"].items()], ["ratio", "value"]))
    print(goal_lines(res["goals"]))
    path = write_json_atomic(Path(cfg.out) / "vector_throughput.json", res)
    print(f"\nwrote {path}")
    return res


if __name__ == "__main__":
    main()
