"""Calibration of the discrete abstraction from MuJoCo physics: one module, one data file.

Built only on the public surface of the MuJoCo envs (:mod:`sortenv.mujoco_solo`,
:mod:`sortenv.mujoco_team_v0`): skills-mode rollouts, the observer's discrete task state, the
skill log and the collision labels the physics reports; the joint steps come from
:mod:`sortenv.mujoco.abstraction`.  Nothing here reads the discrete env's hidden truth, and
nothing imports the solvers: whatever needs a policy takes it as an argument (the command
``ballsort calibrate`` passes the expert, ``solvers.agents.ExpertAgent``).

* :func:`measure_skills` -- solo skills-mode rollouts of a given policy (the expert's, with a small
  share ``epsilon`` of random legal actions for coverage: mostly the expert's own path, which is
  what the main job runs; far off it a skill can fail over and over from one state, and those
  repeated, correlated failures would dominate a pooled rate).  A skill *succeeds* when the
  observer's next state is one the skill's intended effect can produce
  (:class:`sortenv.tabular.SoloModel` with ``success_prob = 1``); otherwise its failure is
  classified (``no change``, the effect of another action, or ``other``).  Durations come from the
  skill log, per action kind.
* :func:`measure_interactions` -- targeted two-robot trials at the table: both robots drive to
  the table, each sets up its precondition alone, then both start the two actions of one
  context at once; the outcome is the worst collision label the physics reports until both
  skills end (``none`` / ``minor`` / ``major``, the outcomes of :mod:`sortenv.team`).
* :func:`calibrate` -- both, and the :class:`sortenv.task.TaskConfig` they give
  (:func:`calibrated_config`); :func:`compare_discrete` -- the same rollouts in ``BallSort-v0``
  configured by the calibration, per skill, with 95 % intervals.
* :func:`save_calibration` / :func:`load_calibration` -- the record as versioned JSON
  (:data:`CALIBRATION_PATH`, ``sortenv/data/physics_calibration.json``: the package's one data file),
  read back through :func:`sortenv._io.read_json`, which names the file and the field on an empty,
  truncated or wrongly shaped file.
* :func:`measure_durations` -- the scripted solo sorter's mean skill durations
  (``benchmarks.physics_throughput``); :func:`load_measured_durations` -- the durations of the
  calibration (or of a file :func:`write_measured_durations` wrote) as
  :class:`sortenv.task.ActionDurations`.

Waiting (``noop``) is not measured: the physics' noop skill waits exactly what the config says.
The calibration *chooses* it as long as the shortest arm action (0.5 s), so a waiting robot
decides again as soon as the other can have finished an action; the 2.0 s the former
``skill_durations.json`` held was the default config's wait echoed back (0 samples), not a
measurement, and the calibrated 0.5 s is what the physics world plans and runs with.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from sortenv._io import ArtifactError, field, read_json, write_json_atomic
from sortenv.mujoco.abstraction import TableEnvs, blink, drive_to_table, joint_step
from sortenv.task import INTERACTION_KINDS, ActionDurations, Task, TaskConfig
from sortenv.team import OUTCOMES, context_pairs, worse

__all__ = [
    "CALIBRATION_PATH",
    "DURATIONS_PATH",
    "FORMAT",
    "HINT",
    "LONG_TABLE_CALIBRATION_PATH",
    "VERSION",
    "calibrate",
    "calibrated_config",
    "calibration_path",
    "compare_discrete",
    "load_calibration",
    "load_measured_durations",
    "long_table_near",
    "mean_ci",
    "measure_durations",
    "measure_interactions",
    "measure_long_table",
    "measure_skills",
    "measure_team_durations",
    "save_calibration",
    "success_by_kind",
    "wilson",
    "write_measured_durations",
]

FORMAT = "ballsort.physics_calibration"
VERSION = 1
CALIBRATION_PATH = Path(__file__).resolve().parents[1] / "data" / "physics_calibration.json"
#: the package's calibration of the long table (``TaskConfig.long_table``, :func:`sortenv.task.long_table_task`)
LONG_TABLE_CALIBRATION_PATH = CALIBRATION_PATH.with_name("physics_calibration_long_table.json")
#: where :func:`write_measured_durations` writes by default: a result, not package data
DURATIONS_PATH = Path("results") / "physics_throughput" / "skill_durations.json"
DURATIONS_FORMAT = "ballsort.skill_durations"
#: how to make a calibration again, in every error message that needs one
HINT = "make one with `ballsort calibrate` (or pass the path of a file it wrote)"
#: the contexts the physics trials measure: :class:`sortenv.team.TeamModel`'s with ``hold_interactions``
_PAIRS = context_pairs(True)

Policy = Callable[[np.ndarray], int]


def _as_policy(agent) -> Policy:
    act = getattr(agent, "act", None)
    if callable(act):
        return act
    if callable(agent):
        return agent
    raise ValueError(f"policy must be a callable fields -> action or have act(fields), got {type(agent).__name__}")


# ----------------------------------------------------------------------------- statistics
def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (95 % by default); ``(0, 1)`` for ``n = 0``."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)


def mean_ci(x, z: float = 1.96) -> dict[str, float]:
    """Mean, standard deviation, n and a normal 95 % interval of the mean."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n == 0:
        return {"mean": float("nan"), "std": float("nan"), "n": 0, "lo": float("nan"), "hi": float("nan")}
    m = float(x.mean())
    s = float(x.std(ddof=1)) if n > 1 else 0.0
    h = z * s / math.sqrt(n) if n > 1 else 0.0
    return {"mean": m, "std": s, "n": int(n), "lo": m - h, "hi": m + h}


# ----------------------------------------------------------------------------- skill outcomes
class _Effects:
    """What each action's intended effect can produce from each solo state (success_prob = 1), an
    action taken whole: a drive is one skill, however many steps the discrete model splits it into."""

    def __init__(self, config: TaskConfig):
        from sortenv.tabular import SoloModel

        self.model = SoloModel(config.replace(success_prob=1.0, drive_steps=1), absorbing=False)
        self.task = self.model.task
        self.enc = self.model.codec.encode
        S = self.model.n_states
        self._P = [self.model.P[a * S:(a + 1) * S].tocsr() for a in range(self.model.n_actions)]

    def classify(self, s: int, a: int, s2: int) -> str:
        """``"success"``, ``"no change"``, ``"as <other action>"`` or ``"other"``."""
        if self._P[a][s, s2] > 0:
            return "success"
        if s2 == s:
            return "no change"
        for b in range(self.model.n_actions):
            if b != a and self._P[b][s, s2] > 0:
                return f"as {self.task.actions[b]}"
        return "other"


def _rollouts(step_fn, reset_fn, policy, task: Task, effects: _Effects, *, episodes: int, epsilon: float,
              rng: np.random.Generator, max_steps: int) -> dict[str, Any]:
    """Shared rollout loop of both worlds: ``reset_fn(seed) -> fields``, ``step_fn(a) -> (fields, done, dur)``."""
    samples: dict[str, dict[str, Any]] = {}
    at = task.solo_fields["location"]
    for _ in range(episodes):
        fields = reset_fn(int(rng.integers(2**31)))
        for _ in range(max_steps):
            s = effects.enc(*fields.tolist())
            legal = np.flatnonzero(effects.model.valid[s])
            a = int(policy(fields))
            if rng.random() < epsilon:
                a = int(rng.choice(legal))
            fields2, done, dur = step_fn(a)
            if a != task.NOOP and effects.model.valid[s, a]:
                kind = task.actions[a]
                rec = samples.setdefault(kind, {"n": 0, "success": 0, "failures": {}, "durations": [], "from": {}})
                out = effects.classify(s, a, effects.enc(*fields2.tolist()))
                rec["n"] += 1
                rec["success"] += out == "success"
                if out != "success":
                    rec["failures"][out] = rec["failures"].get(out, 0) + 1
                if dur is not None:
                    rec["durations"].append(float(dur))
                    rec["from"].setdefault(task.locations[int(fields[at])], []).append(float(dur))
            fields = fields2
            if done:
                break
    return samples


def _duration_stats(rec: dict) -> dict:
    """``{"duration", "duration_from"}``: :func:`mean_ci` of a skill's durations (``rec["durations"]``), and of
    those from each location it started at (``rec["from"]``)."""
    return {"duration": mean_ci(rec["durations"]),
            "duration_from": {loc: mean_ci(v) for loc, v in sorted(rec["from"].items())}}


def _summarise_skills(samples: dict) -> dict:
    out = {}
    for kind, rec in sorted(samples.items()):
        lo, hi = wilson(rec["success"], rec["n"])
        out[kind] = {"n": rec["n"], "success": rec["success"], "rate": rec["success"] / max(rec["n"], 1),
                     "ci": [lo, hi], "failures": rec["failures"]} | _duration_stats(rec)
    n = sum(r["n"] for r in samples.values())
    k = sum(r["success"] for r in samples.values())
    lo, hi = wilson(k, n)
    return {"per_skill": out, "pooled": {"n": n, "success": k, "rate": k / max(n, 1), "ci": [lo, hi]}}


def measure_skills(config: TaskConfig, *, policy, episodes: int = 8, epsilon: float = 0.05, seed: int = 0) -> dict:
    """Per-skill success, failure outcomes and durations from solo skills-mode physics rollouts.

    ``policy(fields) -> action`` (or an object with ``act``) on ``[location, arm, held, left...,
    transit]``: the expert's optimal policy of ``config`` in the calibration; with probability
    ``epsilon`` a random legal action is taken instead."""
    from sortenv.mujoco_solo import BallSortMujocoEnv

    env = BallSortMujocoEnv(config)
    state: dict[str, Any] = {}

    def reset_fn(s):
        obs, _ = env.reset(seed=s)
        state["log"] = 0
        return obs["task"]

    def step_fn(a):
        obs, _, term, trunc, _ = env.step(a)
        log = env.sim.skill_log
        dur = log[-1][4] if len(log) > state["log"] else None
        state["log"] = len(log)
        return obs["task"], term or trunc, dur

    t0 = time.perf_counter()
    samples = _rollouts(step_fn, reset_fn, _as_policy(policy), env.task, _Effects(config), episodes=episodes,
                        epsilon=epsilon, rng=np.random.default_rng(seed), max_steps=config.max_steps)
    res = _summarise_skills(samples)
    res["wall_seconds"] = time.perf_counter() - t0
    res["settings"] = {"episodes": episodes, "epsilon": epsilon, "seed": seed}
    return res


def measure_team_durations(config: TaskConfig, *, episodes: int = 8, seed: int = 0) -> dict:
    """Skill durations of two robots sharing the table: scripted team sorts in the MuJoCo team env
    (:func:`sortenv.mujoco.scripted.team_sort_policy`, the learner yielding at the table), every
    valid skill of both robots, per action and per the location it started at.  Each robot reaches
    for the balls nearest it, so the two clear the table from its two sides and each one's reaches
    are shorter than one robot's alone (:func:`measure_skills`).  Returns ``{"per_skill": {action:
    {"n", "duration", "duration_from"}}, "episodes", "elapsed", "wall_seconds", "settings"}`` (the
    shape :func:`calibrated_config` reads)."""
    from sortenv import mujoco_team_v0
    from sortenv.mujoco.scripted import team_sort_policy

    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} is invalid: expected a positive number of team sorts")
    t0 = time.perf_counter()
    env = mujoco_team_v0.parallel_env(config=config.replace(drive_steps=1), timing="async")
    t = env.task
    rng = np.random.default_rng(seed)
    samples: dict[str, dict[str, list[float]]] = {}
    elapsed = []
    for _ in range(episodes):
        obs, infos = env.reset(seed=int(rng.integers(2**31)))
        for _ in range(config.max_steps):
            acts = {a: t.NOOP if infos[a]["busy"] else team_sort_policy(t, obs[a]["task"], yield_to_other=a == "learner")
                    for a in env.agents}
            obs, _, _, _, infos = env.step(acts)
            if not env.agents:
                break
        elapsed.append(float(infos["expert"]["elapsed_time"]))
        for _, a, ok, _, dur, origin in env.sim.skill_log:
            if ok and a != t.NOOP:
                rec = samples.setdefault(t.actions[a], {"durations": [], "from": {}})
                rec["durations"].append(float(dur))
                rec["from"].setdefault(t.locations[origin], []).append(float(dur))
    env.close()
    per = {k: {"n": len(r["durations"])} | _duration_stats(r) for k, r in sorted(samples.items())}
    return {"per_skill": per, "episodes": episodes, "elapsed": mean_ci(elapsed),
            "wall_seconds": time.perf_counter() - t0, "settings": {"episodes": episodes, "seed": seed}}


def compare_discrete(config: TaskConfig, physics: dict, *, policy, episodes: int = 200, seed: int = 1) -> dict:
    """The same rollouts (``policy``, the expert's of ``config``; same ``epsilon``) in ``BallSort-v0``
    configured by ``config``, and, per skill, the physics' and the discrete env's success rates and
    durations with their 95 % intervals, and whether each discrete rate lies in the physics interval."""
    from sortenv.discrete_solo import BallSortEnv

    env = BallSortEnv(config)
    task = env.model.task

    def reset_fn(s):
        obs, _ = env.reset(seed=s)
        return np.asarray(obs)

    def step_fn(a):
        obs, _, term, trunc, _ = env.step(a)
        while obs[-1] > 0 and not (term or trunc):  # en route: the rest of the drive, as one physics skill
            obs, _, term, trunc, _ = env.step(task.NOOP)
        return np.asarray(obs), term or trunc, float(task.durations[a])

    samples = _rollouts(step_fn, reset_fn, _as_policy(policy), task, _Effects(config), episodes=episodes,
                        epsilon=physics["settings"]["epsilon"], rng=np.random.default_rng(seed),
                        max_steps=config.max_steps)
    disc = _summarise_skills(samples)
    rows = {kind: _compare_row(config, task, kind, ph, disc["per_skill"].get(kind))
            for kind, ph in physics["per_skill"].items()}
    return {"per_skill": rows, "pooled": {"physics": physics["pooled"], "discrete": disc["pooled"]},
            "discrete_episodes": episodes}


def _compare_row(config: TaskConfig, task: Task, kind: str, ph: dict, d: dict | None) -> dict:
    p = config.success_of(task.action_kinds[task.actions.index(kind)])
    return {
        "physics_rate": ph["rate"], "physics_ci": ph["ci"], "physics_n": ph["n"],
        "discrete_rate": None if d is None else d["rate"], "discrete_ci": None if d is None else d["ci"],
        "discrete_n": 0 if d is None else d["n"],
        "config_success_prob": p,
        "config_in_physics_ci": ph["ci"][0] - 1e-12 <= p <= ph["ci"][1] + 1e-12,
        "physics_duration": ph["duration"], "discrete_duration": None if d is None else d["duration"],
    }


# ----------------------------------------------------------------------------- two robots
def _setup(env, obs, infos, role: str, kind: str):
    """Bring ``role`` alone (the other blinks) to where ``kind`` (an interaction kind) can be done:
    extend -- nothing; close -- extend; pickup -- extend, close (a ball in hand); hold -- extend
    (then the arm stays out while the robot waits)."""
    t = env.task
    other = "learner" if role == "expert" else "expert"
    seq = {"extend": [], "close": [t.EXTEND], "pickup": [t.EXTEND, t.CLOSE], "hold": [t.EXTEND]}[kind]
    worst = "none"
    for a in seq:
        if not env.agents:
            break
        obs, infos, lab, _ = joint_step(env, obs, infos, {role: a, other: blink(t, obs[other]["action_mask"])})
        worst = worse(lab, worst)
    return obs, infos, worst


def _trial_levels(config: TaskConfig) -> list[tuple[int, tuple[int, int]]]:
    """``(level, (fewest, most) balls on the table)`` of each spread level the interaction trials measure:
    the compact table one level of 1..n_balls balls; the long table each level of 1 ..
    ``spread_levels - 2`` balls, and the pooled top level from ``spread_levels - 1`` balls up (level 0,
    no ball left, has no reach to measure)."""
    t = Task(config)
    if not config.long_table:
        return [(0, (1, config.n_balls))]
    top = t.n_spread_levels - 1
    return [(lv, (lv, lv if lv < top else config.n_balls)) for lv in range(1, min(top, config.n_balls) + 1)]


def measure_interactions(config: TaskConfig, *, trials_per_context: int = 20, seed: int = 0) -> dict:
    """Outcome frequencies of each interaction context at the table, from targeted physics trials.

    Returns ``{"counts": [[none, minor, major] per context], "freq": ..., "contexts": [...],
    "discarded": trials whose set-up already collided, "wall_seconds"}``; context ``e * 4 + l``
    for the expert doing ``INTERACTION_KINDS[e]`` against the learner's ``INTERACTION_KINDS[l]``
    (a hold is a ``noop`` with the arm out), every pair but hold/hold.  On the long table the contexts
    carry the balls left as the team model's do (``level * 15 + pair``, :func:`_trial_levels`), each
    level's trials on the balls a sort leaves (:meth:`TableEnvs.drive_in`); a level without trials
    (no ball left) has NaN frequencies."""
    tables = TableEnvs(config)
    t = Task(config)
    rng = np.random.default_rng(seed)
    n_levels = t.n_spread_levels
    counts = np.zeros((n_levels * len(_PAIRS), len(OUTCOMES)))
    discarded = 0
    t0 = time.perf_counter()
    act = {k: (t.NOOP if k == "hold" else t.actions.index(k)) for k in INTERACTION_KINDS}
    for level, (lo, hi) in _trial_levels(config):
        for pair, (e, l) in enumerate(_PAIRS):
            kE, kL = INTERACTION_KINDS[e], INTERACTION_KINDS[l]
            done = tries = 0
            while done < trials_per_context and tries < 3 * trials_per_context:
                tries += 1
                env = tables.env(rng) if not config.long_table else tables.env(rng, int(rng.integers(lo, hi + 1)))
                obs, infos, lab, _ = tables.drive_in(env, int(rng.integers(2**31)))
                obs, infos, l1 = _setup(env, obs, infos, "expert", kE)
                obs, infos, l2 = _setup(env, obs, infos, "learner", kL)
                if not (env.agents and lab == l1 == l2 == "none" and obs["expert"]["action_mask"][act[kE]]
                        and obs["learner"]["action_mask"][act[kL]]):
                    discarded += 1
                    continue
                _, _, worst, _ = joint_step(env, obs, infos, {"expert": act[kE], "learner": act[kL]})
                counts[level * len(_PAIRS) + pair, OUTCOMES.index(worst)] += 1
                done += 1
    n = counts.sum(axis=1, keepdims=True)
    freq = np.divide(counts, n, out=np.full_like(counts, np.nan), where=n > 0)
    names = [f"{INTERACTION_KINDS[e]}/{INTERACTION_KINDS[l]}" for e, l in _PAIRS]
    if config.long_table:
        top = n_levels - 1
        names = [f"{c} @ {lv}{'+' if lv == top else ''} left" for lv in range(n_levels) for c in names]
    return {"counts": counts.tolist(), "freq": freq.tolist(), "contexts": names,
            "discarded": discarded, "trials_per_context": trials_per_context, "wall_seconds": time.perf_counter() - t0}


# ----------------------------------------------------------------------------- the config
def success_by_kind(base: TaskConfig, skills: dict) -> dict[str, float]:
    """Each action kind's physics success rate (the maximum-likelihood value; the bins' drives
    pooled into ``goto_bin``; a kind never tried gets the pooled rate of all skills)."""
    t = Task(base)
    k_n: dict[str, list[int]] = {}
    for name, rec in skills["per_skill"].items():
        kind = t.action_kinds[t.actions.index(name)]
        acc = k_n.setdefault(kind, [0, 0])
        acc[0] += rec["success"]
        acc[1] += rec["n"]
    pooled = float(skills["pooled"]["rate"]) if skills["pooled"]["n"] else 1.0
    out = {}
    for kind in dict.fromkeys(t.action_kinds):
        if kind == "noop":
            continue
        k, n = k_n.get(kind, [0, 0])
        out[kind] = min(1.0, max(k / n if n else pooled, 1e-6))
    return out


#: skills from one origin needed before its mean duration is written apart from the kind's
MIN_PER_ORIGIN = 3


def _measured_durations(base: TaskConfig, skills: dict) -> dict[str, Any]:
    """:class:`ActionDurations` fields of ``base`` with each measured kind's mean (every bin's
    drives pooled into ``goto_bin``) and, for a kind measured from more than one location with at
    least :data:`MIN_PER_ORIGIN` skills each, the mean from each (``by_origin``)."""
    t = Task(base)
    d = base.durations.as_dict()
    d.pop("by_origin", None)
    pooled: dict[str, list[tuple[float, int]]] = {}
    origins: dict[str, dict[str, list[tuple[float, int]]]] = {}
    for kind, rec in skills["per_skill"].items():
        k = t.action_kinds[t.actions.index(kind)]
        if rec["duration"]["n"]:
            pooled.setdefault(k, []).append((rec["duration"]["mean"], rec["duration"]["n"]))
        for loc, m in rec.get("duration_from", {}).items():
            if m["n"]:
                origins.setdefault(k, {}).setdefault(loc, []).append((m["mean"], m["n"]))

    def mean(parts):
        return round(sum(m * n for m, n in parts) / sum(n for _, n in parts), 3)

    d |= {k: mean(parts) for k, parts in pooled.items()}
    by = []
    for k, locs in sorted(origins.items()):
        enough = {loc: parts for loc, parts in locs.items() if sum(n for _, n in parts) >= MIN_PER_ORIGIN}
        means = {loc: mean(parts) for loc, parts in sorted(enough.items())}
        if len(means) > 1 and any(m != d[k] for m in means.values()):  # the same from everywhere: the mean says it
            by += [(k, loc, m) for loc, m in means.items()]
    return d | ({"by_origin": tuple(by)} if by else {})


def calibrated_config(base: TaskConfig, skills: dict, interactions: dict | None, team: dict | None = None) -> TaskConfig:
    """``base`` with ``success_prob`` = each action kind's physics success rate
    (:func:`success_by_kind`), durations = physics means (and by the location a skill starts at,
    ``ActionDurations.by_origin``, for a kind that starts from more than one),
    ``drive_steps`` = a drive's mean duration over an arm action's (rounded), noop = the shortest
    arm action (rounded to 0.1 s; the physics' noop skill waits what the config says), from
    the interaction trials ``collision_prob`` and ``major_fraction``, and from ``team`` (the
    durations :func:`measure_team_durations` measured, if given) ``team_durations``."""
    from sortenv.task import ActionDurations

    d = _measured_durations(base, skills)
    # time: a drive is split into steps about as long as an arm action, and waiting (noop) lasts
    # as long as the shortest action, so the discrete joint steps time two robots working at once
    # as the asynchronous skills do (see sortenv.task)
    arm = [d[k] for k in ("extend", "close", "pickup", "drop")]
    drive_steps = max(1, int(round((d["goto_table"] + d["goto_bin"]) / 2 / (sum(arm) / len(arm)))))
    d["noop"] = round(min(arm), 1) or min(arm)
    changes: dict[str, Any] = {"success_prob": success_by_kind(base, skills), "durations": ActionDurations(**d),
                               "drive_steps": drive_steps}
    if team is not None:  # two robots at one table: their own means, the same wait
        changes["team_durations"] = ActionDurations(**(_measured_durations(base, team) | {"noop": d["noop"]}))
    if interactions is not None:
        c = np.asarray(interactions["counts"], dtype=float)
        if base.long_table:  # pooled over the levels here; by level in level_collision
            c = c.reshape(-1, len(_PAIRS), len(OUTCOMES)).sum(axis=0)
        n = c.sum(axis=1)
        coll = c[:, 1] + c[:, 2]
        cp = np.array(base.collision_prob, dtype=float)  # hold/hold (never interacting) keeps the base value
        for (e, l), ni, ci in zip(_PAIRS, n, coll):
            if ni > 0:
                cp[e, l] = round(float(ci / ni), 4)
        if base.long_table:
            changes["level_collision"] = _level_collision(base, interactions["counts"], cp)
        changes["collision_prob"] = tuple(tuple(float(x) for x in row) for row in cp)
        changes["hold_interactions"] = True  # physics measures a held arm as an obstacle
        changes["major_fraction"] = float(round(c[:, 2].sum() / coll.sum(), 4)) if coll.sum() > 0 else 0.0
    return base.replace(**changes)


def _level_collision(base: TaskConfig, counts: np.ndarray, pooled: np.ndarray) -> tuple:
    """The long table's :attr:`TaskConfig.level_collision` from the trials' counts by level and pair
    (:func:`measure_interactions`): each context's collision rate, rounded as ``collision_prob``; a
    context without trials (no ball left, or a set-up the balls left cannot give) takes its pair's rate
    pooled over the levels (``pooled``), hold/hold never interacts."""
    per = np.asarray(counts, dtype=float).reshape(-1, len(_PAIRS), len(OUTCOMES))
    out = np.repeat(np.asarray(pooled, dtype=float)[None], Task(base).n_spread_levels, axis=0)
    for lv in range(per.shape[0]):
        for (e, l), row in zip(_PAIRS, per[lv]):
            if row.sum() > 0:
                out[lv, e, l] = round(float((row[1] + row[2]) / row.sum()), 4)
    return tuple(tuple(tuple(float(x) for x in r) for r in t) for t in out)


def calibration_path(config: TaskConfig) -> Path:
    """The package's calibration for ``config``'s table: :data:`LONG_TABLE_CALIBRATION_PATH` for the long
    table, else :data:`CALIBRATION_PATH`."""
    return LONG_TABLE_CALIBRATION_PATH if config.long_table else CALIBRATION_PATH


def calibrate(base: TaskConfig | None = None, *, expert: Callable[[TaskConfig], Any], episodes: int = 8,
              epsilon: float = 0.05, trials_per_context: int = 20, discrete_episodes: int = 200, seed: int = 0,
              log=print) -> dict:
    """Measure skills and interactions in physics, build the calibrated config, compare the
    discrete env configured by it with the physics.  Returns the JSON-ready calibration record.

    ``expert(config)`` gives the policy the skills are measured with (a callable ``fields ->
    action`` or an object with ``act``), once for ``base`` (the physics rollouts) and once for the
    calibrated config (the discrete comparison): ``solvers.agents.ExpertAgent`` is one."""
    base = base if base is not None else TaskConfig()
    t0 = time.perf_counter()
    skills = measure_skills(base, policy=expert(base), episodes=episodes, epsilon=epsilon, seed=seed)
    log(f"skills: {skills['pooled']['success']}/{skills['pooled']['n']} succeeded in {episodes} physics episodes "
        f"({skills['wall_seconds']:.1f} s)")
    inter = measure_interactions(base, trials_per_context=trials_per_context, seed=seed + 1)
    log(f"interactions: {trials_per_context} trials per context, {inter['discarded']} discarded "
        f"({inter['wall_seconds']:.1f} s)")
    team = measure_team_durations(base, episodes=episodes, seed=seed + 3)
    log(f"team durations: {episodes} scripted team sorts, {team['elapsed']['mean']:.1f} s each "
        f"({team['wall_seconds']:.1f} s)")
    cfg = calibrated_config(base, skills, inter, team)
    cmp = compare_discrete(cfg, skills, policy=expert(cfg), episodes=discrete_episodes, seed=seed + 2)
    return {"format": FORMAT, "version": VERSION, "config": cfg.to_dict(), "base_config": base.to_dict(),
            "skills": skills, "team_skills": team, "interactions": inter, "comparison": cmp,
            "summary_choice": "success_prob holds each action kind's physics success rate (maximum likelihood; "
                              "the pooled rate of all skills for a kind never tried)",
            "wall_seconds": time.perf_counter() - t0, "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


# ----------------------------------------------------------------------------- files
def save_calibration(record: dict, path: str | os.PathLike = CALIBRATION_PATH) -> Path:
    """Write a calibration record as JSON, atomically."""
    return write_json_atomic(path, record, indent=1)


def _config_of(rec: dict, path, name: str = "config") -> TaskConfig:
    d = field(rec, name, dict, path=path)
    try:
        return TaskConfig.from_dict(d)
    except (TypeError, ValueError) as exc:
        raise ArtifactError(f"{os.fspath(path)}: field {name!r} is not a valid TaskConfig ({exc})") from None


def load_calibration(path: str | os.PathLike = CALIBRATION_PATH, n_balls: int | None = None) -> tuple[TaskConfig, dict]:
    """``(calibrated TaskConfig, record)`` from a file written by :func:`save_calibration`, validated
    (format, version, the config and the interaction frequencies; an :class:`~sortenv._io.ArtifactError`
    names the file and the field).  ``n_balls`` replaces the ball count when given."""
    rec = read_json(path, what="physics calibration", format=FORMAT, versions=(VERSION,), hint=HINT)
    cfg = _config_of(rec, path)
    inter = field(rec, "interactions", dict, path=path)
    freq = field(inter, "freq", list, path=path, where="interactions")
    try:
        f = np.asarray(freq, dtype=float)
    except (TypeError, ValueError):
        f = np.empty(0)
    n_ctx = len(_PAIRS) * Task(cfg).n_spread_levels  # the long table's contexts carry the balls left
    if f.shape != (n_ctx, len(OUTCOMES)):
        raise ArtifactError(f"{os.fspath(path)}: field 'interactions.freq' has shape {f.shape}, expected "
                            f"({n_ctx}, {len(OUTCOMES)}): one row of {OUTCOMES} frequencies per context")
    if n_balls is not None and n_balls != cfg.n_balls:
        cfg = cfg.replace(n_balls=n_balls)
    return cfg, rec


# ----------------------------------------------------------------------------- durations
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
        for _, a, ok, _, dur, _ in env.sim.skill_log:
            if ok:
                samples[t.action_kinds[a]].append(dur)
    samples["noop"] = samples["noop"] or [float(t.durations[t.NOOP])]
    stats = {k: {"mean": float(np.mean(v)), "std": float(np.std(v)), "n": len(v)} for k, v in samples.items() if v}
    defaults = ActionDurations()
    fields = {k: round(stats[k]["mean"], 3) if k in stats else getattr(defaults, k) for k in samples}
    return ActionDurations(**fields), stats


def write_measured_durations(durations: ActionDurations, stats: dict | None = None,
                             path: Path | str = DURATIONS_PATH) -> Path:
    """Write ``durations`` (the fields of :class:`ActionDurations`) as versioned JSON, atomically
    (by default under ``results/``: the package's durations are the calibration's)."""
    payload = {"format": DURATIONS_FORMAT, "version": 1, "durations": durations.as_dict(), "stats": stats or {},
               "note": "mean simulated seconds per skill of the scripted solo sorter in the MuJoCo world"}
    return write_json_atomic(path, payload, sort_keys=True)


def load_measured_durations(path: Path | str = CALIBRATION_PATH) -> ActionDurations:
    """The measured :class:`ActionDurations`: by default the calibration's (each skill's mean on the
    expert's path, drives whole; ``noop`` the calibration's chosen wait), or those of a file
    :func:`write_measured_durations` wrote.  Validated: unknown fields are an error."""
    rec = read_json(path, what="measured skill durations", hint=HINT)
    if rec.get("format") == FORMAT:
        read_json(path, what="physics calibration", format=FORMAT, versions=(VERSION,), hint=HINT)
        return _config_of(rec, path).durations
    read_json(path, what="measured skill durations", format=DURATIONS_FORMAT, versions=(1,))
    d = field(rec, "durations", dict, path=path)
    known = {f.name for f in dataclasses.fields(ActionDurations)}
    bad = set(d) - known
    if bad:
        raise ArtifactError(f"{os.fspath(path)}: field 'durations' has unknown ActionDurations fields {sorted(bad)}; "
                            f"allowed: {sorted(known)}")
    try:
        return ActionDurations(**d)
    except (TypeError, ValueError) as exc:
        raise ArtifactError(f"{os.fspath(path)}: field 'durations' is not valid ({exc})") from None


# ----------------------------------------------------------------------------- the long table
#: the reaching pairs :func:`measure_long_table` tries by default: both robots reach for a ball at once from
#: retracted arms (extend/extend), and both close on their balls at once with their arms out over them
LONG_TABLE_PAIRS = (("extend", "extend"), ("close", "close"))
#: trials per ball count of :func:`measure_long_table`: one ball (both reach for it), two (the two targets lie
#: anywhere from a few cm to the table's length apart: most of the trials), three, and a full table
LONG_TABLE_TRIALS = {1: 40, 2: 200, 3: 60, 12: 60}
#: edges of the distance bins (shares of the table's length) of :func:`measure_long_table`'s report
LONG_TABLE_BINS = (0.0, 0.05, 0.10, 0.15, 0.20, 0.25, 0.35, 1.0)


def _targets_recorder(env, store: dict, roles=None):
    """A tick callback storing, at the first control step where each of ``roles`` (default: both robots)
    has a target ball, the targets and their centres (the skills' claims: the ball each robot goes for)."""
    sim = env.sim
    roles = sim.roles if roles is None else roles

    def record():
        if "targets" not in store and all(r in sim.claims for r in roles):
            t = {r: int(sim.claims[r]) for r in roles}
            store["targets"] = t
            store["xy"] = {r: sim.phys.ball_pos()[i, :2].tolist() for r, i in t.items()}

    return record


def long_table_near(config: TaskConfig, *, layouts: int = 2000, seed: int = 0) -> dict:
    """How often the two robots' target balls lie within the reach clearance, with ``n`` balls left, by the
    MuJoCo long table's layout rule (:meth:`sortenv.mujoco.world.Layout.draw_balls`; geometry only, no
    physics), against the discrete model's ``near(n)`` (:meth:`sortenv.task.Task.near`).

    ``fresh``: a new layout of ``n`` balls (what ``near(n)`` models); ``mid_sort``: the ``n`` balls left of a
    full layout of ``config.n_balls`` after the others were taken one by one from either end at random (the
    robots take the balls nearest their ends, so the balls left are the middle of the table)."""
    from sortenv.mujoco.world import make_layout

    if not config.long_table:
        raise ValueError("long_table_near needs TaskConfig(long_table=True) (sortenv.task.long_table_task())")
    if isinstance(layouts, bool) or not isinstance(layouts, int) or layouts < 1:
        raise ValueError(f"layouts={layouts!r} is invalid: a positive integer")
    task, c, N = Task(config), config.reach_clearance, config.n_balls
    rng = np.random.default_rng(seed)
    fresh, mid = {}, {}
    full = make_layout(config)
    shares = [np.sort(full.along(full.draw_balls(rng)[:, 1])) for _ in range(layouts)]
    for n in range(1, N + 1):
        lay = make_layout(config.replace(n_balls=n))
        u = np.array([lay.along(lay.draw_balls(rng)[:, 1]) for _ in range(layouts)])
        fresh[n] = float(np.mean(u.max(axis=1) - u.min(axis=1) < c))
    within = np.zeros(N + 1)
    for u in shares:  # take N - 1 balls off the ends, counting the balls left at each count
        lo, hi = 0, N - 1
        for n in range(N, 0, -1):
            within[n] += u[hi] - u[lo] < c
            if rng.random() < 0.5:
                lo += 1
            else:
                hi -= 1
    mid = {n: float(within[n] / layouts) for n in range(1, N + 1)}
    model = {n: float(task.near(n)) for n in range(1, N + 1)}
    return {"clearance": c, "layouts": layouts, "near_model": model, "fresh": fresh, "mid_sort": mid}


def measure_long_table(config: TaskConfig, *, pairs=LONG_TABLE_PAIRS, trials: dict | None = None, seed: int = 0,
                       log=None) -> dict:
    """Collision outcomes of two robots reaching at once on the long table, by how far apart their target
    balls lie (physics trials), against the discrete model's assumption.

    Each trial resets a two-robot skills env of ``config`` with ``k`` balls at random places (``trials``:
    ``{k: trials}``, default :data:`LONG_TABLE_TRIALS`, counts above ``config.n_balls`` skipped), drives both
    robots to the table, sets up each pair's precondition (close: each extends over its ball, the expert
    first while the learner waits), then starts the pair's two actions at once; the outcome is the worst
    collision label until both skills end (:func:`sortenv.mujoco.abstraction.joint_step`).  The targets are
    the balls the skills go for (each robot the ball nearest its own end); their distance along the table is a
    share of :attr:`sortenv.mujoco.world.Layout.length`.  The discrete model says such a pair collides with
    ``collision_prob[e][l]`` when the share is below ``reach_clearance`` and never beyond it.

    A close's set-up has the second robot extend beside the first's arm out over the table: those steps are
    trials too, of ``hold/extend`` (the discrete model's hold interaction, ``hold_interactions``).

    Returns per pair (``"<expert kind>/<learner kind>"``) the trials (share, metres apart in the plane, balls,
    outcome), collision rates within and beyond the clearance with 95 % intervals and by distance bin
    (:data:`LONG_TABLE_BINS`), the model's rates beside them; and the trials discarded, by why: a drive
    or the first set-up extend already collided, or a precondition did not hold (the observer read an
    arm as retracted, say).  ``alone``: those first set-up extends, one robot reaching while the other
    stands at the table with its arm retracted (no interaction in the discrete model), and how often
    they collided."""
    from sortenv.mujoco_team_v0 import parallel_env

    if not config.long_table:
        raise ValueError("measure_long_table needs TaskConfig(long_table=True) (sortenv.task.long_table_task())")
    trials = dict(LONG_TABLE_TRIALS if trials is None else trials)
    if not trials or not all(_is_count(k) and _is_count(v) for k, v in trials.items()):
        raise ValueError(f"trials={trials!r} is invalid: a mapping {{balls on the table: trials}} of positive integers")
    kinds = {"extend", "close"}
    if not pairs or not all(isinstance(p, (tuple, list)) and len(p) == 2 and set(p) <= kinds for p in pairs):
        raise ValueError(f"pairs={pairs!r} is invalid: (expert kind, learner kind) pairs of {sorted(kinds)}")
    t, c = Task(config), config.reach_clearance
    rng = np.random.default_rng(seed)
    envs = {k: parallel_env(config=config.replace(n_balls=k)) for k in sorted(trials) if k <= config.n_balls}
    t0 = time.perf_counter()
    run = _LongTableTrials(t)
    for kE, kL in pairs:
        for k, env in envs.items():
            for _ in range(trials[k]):
                run.trial(env, (kE, kL), int(rng.integers(2**31)))
        if log is not None:
            r = run.rows.get((kE, kL), [])
            w = [x for x in r if x["share"] < c]
            log(f"{kE}/{kL}: {len(r)} trials, collisions within the clearance {sum(x['outcome'] != 'none' for x in w)}/"
                f"{len(w)}, beyond {sum(x['outcome'] != 'none' for x in r if x['share'] >= c)}/{len(r) - len(w)} "
                f"({time.perf_counter() - t0:.0f} s)")
    out: dict[str, Any] = {"clearance": c, "pairs": {}, "trials": {str(k): v for k, v in trials.items()}}
    for (kE, kL), r in run.rows.items():
        p = float(t.collision_prob[INTERACTION_KINDS.index(kE), INTERACTION_KINDS.index(kL)])
        out["pairs"][f"{kE}/{kL}"] = _long_table_summary(r, c, p)
    out["discarded"] = run.discarded
    out["alone"] = _rate(run.alone) | {"rows": run.alone}
    out["wall_seconds"] = time.perf_counter() - t0
    return out


class _LongTableTrials:
    """The trials of :func:`measure_long_table` and what they found: ``rows[pair]``, the first set-up
    extends (``alone``), the trials ``discarded`` by why."""

    def __init__(self, task: Task):
        self.t = task
        self.rows: dict[tuple[str, str], list[dict]] = {}
        self.discarded = {"drive": 0, "set-up": 0, "precondition": 0}
        self.alone: list[dict] = []  # the first set-up extends: one robot reaching beside the other's retracted arm

    def _step(self, env, obs, infos, actions: dict, roles=None):
        """One joint step with the targets of ``roles`` (default both) recorded: ``(obs, infos, worst, store)``."""
        store: dict = {}
        env.sim.tick_callback = _targets_recorder(env, store, roles)
        try:
            obs, infos, worst, _ = joint_step(env, obs, infos, actions)
        finally:
            env.sim.tick_callback = None
        return obs, infos, worst, store

    def reach(self, env, obs, infos, actions: dict, pair: tuple[str, str]):
        """One reaching step whose trial row goes to ``rows[pair]``."""
        obs, infos, worst, store = self._step(env, obs, infos, actions)
        if len(store.get("targets", {})) == 2:
            xy = np.asarray([store["xy"][r] for r in env.sim.roles])
            self.rows.setdefault(pair, []).append({
                "share": _share(env, store), "metres": float(np.hypot(*(xy[0] - xy[1]))), "balls": env.task.config.n_balls,
                "same_ball": store["targets"]["expert"] == store["targets"]["learner"], "outcome": worst,
                "targets_xy": xy.tolist()})
        return obs, infos, worst

    def trial(self, env, pair: tuple[str, str], seed: int) -> None:
        t, (kE, kL) = self.t, pair
        obs, infos, lab, _ = drive_to_table(env, seed)
        if lab != "none" or not env.agents:
            self.discarded["drive"] += 1
            return
        closing = [r for r, kk in (("expert", kE), ("learner", kL)) if kk == "close"]
        for i, r in enumerate(closing):  # set up: each robot that closes extends over its ball, the expert first
            other = "learner" if r == "expert" else "expert"
            acts = {r: t.EXTEND, other: blink(t, obs[other]["action_mask"])}
            if i == 0:  # alone, beside the other's retracted arm
                obs, infos, lab, store = self._step(env, obs, infos, acts, (r,))
                self.alone.append({"robot": r, "balls": env.task.config.n_balls, "outcome": lab,
                                   "target_xy": store.get("xy", {}).get(r)})
            else:  # beside the other's arm out over the table: an extend against a hold
                obs, infos, lab = self.reach(env, obs, infos, acts, ("hold", "extend"))
            if lab != "none" or not env.agents:
                self.discarded["set-up"] += i == 0  # the second extend's collision is a hold/extend trial
                return
        if not all(obs[r]["action_mask"][t.actions.index(kk)] for r, kk in (("expert", kE), ("learner", kL))):
            self.discarded["precondition"] += 1
            return
        self.reach(env, obs, infos, {"expert": t.actions.index(kE), "learner": t.actions.index(kL)}, pair)


def _is_count(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1


def _share(env, store) -> float:
    """Distance along the table between the two robots' targets, as a share of its length."""
    lay = env.sim.layout
    y = [store["xy"][r][1] for r in env.sim.roles]
    return float(abs(y[0] - y[1]) / lay.length)


def _rate(rows) -> dict:
    n = len(rows)
    k = sum(r["outcome"] != "none" for r in rows)
    major = sum(r["outcome"] == "major" for r in rows)
    lo, hi = wilson(k, n)
    return {"n": n, "collisions": k, "major": major, "rate": k / n if n else float("nan"), "ci": [lo, hi]}


def _long_table_summary(rows: list[dict], c: float, model_p: float) -> dict:
    within = [r for r in rows if r["share"] < c]
    beyond = [r for r in rows if r["share"] >= c]
    bins = []
    for lo, hi in zip(LONG_TABLE_BINS[:-1], LONG_TABLE_BINS[1:]):
        b = _rate([r for r in rows if lo <= r["share"] < hi])
        b["shares"] = [lo, hi]
        b["model"] = model_p if hi <= c else (0.0 if lo >= c else None)
        bins.append(b)
    hit = [r["share"] for r in rows if r["outcome"] != "none"]
    clear = [r["share"] for r in rows if r["outcome"] == "none"]
    return {"within": _rate(within), "beyond": _rate(beyond), "model_within": model_p, "model_beyond": 0.0,
            "same_ball": _rate([r for r in rows if r["same_ball"]]),
            "within_other_balls": _rate([r for r in within if not r["same_ball"]]),
            "bins": bins, "farthest_collision": max(hit) if hit else None,
            "nearest_clear": min((s for s in clear if s > 0), default=None), "rows": rows}
