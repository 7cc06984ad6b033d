"""Measured skill durations: what one high-level action takes in the MuJoCo world, in seconds.

:func:`measure_durations` runs the scripted solo sorter on a few seeds and averages the
simulated duration of every skill that ran with its precondition met, per action kind, into a
:class:`sortenv.task.ActionDurations`.  :func:`write_measured_durations` stores it as JSON
(``sortenv/data/skill_durations.json``, written by ``python -m benchmarks.physics_throughput``);
:func:`load_measured_durations` reads it back, so a discrete env configured with
``TaskConfig(durations=load_measured_durations())`` keeps time as the physics does.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from sortenv._io import write_json_atomic
from sortenv.task import ActionDurations, TaskConfig

__all__ = ["DURATIONS_PATH", "load_measured_durations", "measure_durations", "write_measured_durations"]

DURATIONS_PATH = Path(__file__).resolve().parents[1] / "data" / "skill_durations.json"


def measure_durations(seeds: Iterable[int] = range(5), config: TaskConfig | None = None) -> tuple[ActionDurations, dict]:
    """Mean simulated seconds per action kind over scripted solo sorts; also the raw statistics
    (``{kind: {"mean", "std", "n"}}``).  ``noop`` is the configured wait (the skill waits exactly that)."""
    from sortenv.mujoco.scripted import sort_policy
    from sortenv.mujoco_solo import BallSortMujocoEnv

    env = BallSortMujocoEnv(config)
    t = env.task
    samples: dict[str, list[float]] = {k: [] for k in dataclasses.asdict(ActionDurations())}
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        for _ in range(t.config.max_steps):
            obs, _, term, trunc, _ = env.step(sort_policy(t, obs["task"]))
            if term or trunc:
                break
        for _, a, ok, _, dur in env.sim.skill_log:
            if ok:
                samples[t.action_kinds[a]].append(dur)
    samples["noop"] = samples["noop"] or [float(t.durations[t.NOOP])]
    stats = {k: {"mean": float(np.mean(v)), "std": float(np.std(v)), "n": len(v)} for k, v in samples.items() if v}
    defaults = ActionDurations()
    fields = {k: round(stats[k]["mean"], 3) if k in stats else getattr(defaults, k) for k in samples}
    return ActionDurations(**fields), stats


def write_measured_durations(durations: ActionDurations, stats: dict | None = None, path: Path | str = DURATIONS_PATH) -> Path:
    """Write ``durations`` (the fields of :class:`ActionDurations`) as JSON, atomically."""
    payload = {"durations": durations.as_dict(), "stats": stats or {},
               "note": "mean simulated seconds per skill of the scripted solo sorter in the MuJoCo world"}
    return write_json_atomic(path, payload, sort_keys=True)


def load_measured_durations(path: Path | str = DURATIONS_PATH) -> ActionDurations:
    """The measured :class:`ActionDurations` (validated; unknown fields are an error)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no measured skill durations at {path}: run `python -m benchmarks.physics_throughput`")
    data = json.loads(path.read_text())
    d = data.get("durations", data)
    known = {f.name for f in dataclasses.fields(ActionDurations)}
    bad = set(d) - known
    if bad:
        raise ValueError(f"{path}: unknown ActionDurations fields {sorted(bad)}; allowed: {sorted(known)}")
    return ActionDurations(**d)
