"""Calibration of the discrete abstraction from physics, and the physics side of interaction learning.

Built only on the public API of the MuJoCo envs (:mod:`sortenv.mujoco_solo`,
:mod:`sortenv.mujoco_team_v0`): skills-mode rollouts, the observer's discrete task state, the
skill log and the collision labels the physics reports.  Nothing here reads the discrete env's
hidden truth.

* :func:`measure_skills` -- solo skills-mode rollouts (the expert's optimal policy, with a small share
  ``epsilon`` of random legal actions for coverage: mostly the expert's own path, which is what the
  benchmark runs; far off it a skill can fail over and over from one state, and those repeated,
  correlated failures would dominate a pooled rate).  A skill *succeeds* when the observer's next
  state is one the skill's intended effect can produce (:class:`sortenv.tabular.SoloModel` with
  ``success_prob = 1``); otherwise its failure is classified (``no change``, the effect of another
  action, or ``other``).  Durations come from the skill log, per action kind.
* :func:`measure_interactions` -- targeted two-robot trials at the table: both robots drive to
  the table, each sets up its precondition alone, then both start the two actions of one
  context at once; the outcome is the worst collision label the physics reports until both
  skills end (``none`` / ``minor`` / ``major``, the outcomes of :mod:`sortenv.team`).
* :func:`calibrate` -- both, and the :class:`sortenv.task.TaskConfig` they give: a success
  probability per action kind (its physics success rate, the maximum-likelihood value), the mean
  duration per action kind (drives split into ``drive_steps`` steps about as long as an arm
  action), ``collision_prob`` per context and ``major_fraction`` pooled.  :func:`save_calibration` /
  :func:`load_calibration` store it as versioned JSON (``format``, ``version``).
* :func:`compare_discrete` -- the same rollouts in ``BallSort-v0`` configured by the calibration:
  per skill, success rate and duration in both worlds with confidence intervals.
* :func:`physics_learning_episodes` -- the Fig. 3 protocol in physics (random play at the table,
  horizon 3) adding to :class:`solvers.ba_dec_mdp.InteractionCounts` from the physics' collision
  labels, in the same contexts as :mod:`sortenv.team`.

Asynchrony: in skills mode an env step returns when *either* robot's skill ends.  To start two
skills at once (the discrete model's joint step) the robot that finishes first *blinks* -- it is
given an action whose precondition fails, which ends after one control step -- until the other is
done (:func:`joint_step`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from sortenv._io import write_json_atomic
from sortenv.task import INTERACTION_KINDS, RETRACTED, Task, TaskConfig
from sortenv.team import context_pairs

#: the contexts the physics trials measure: :class:`sortenv.team.TeamModel`'s with ``hold_interactions``
_PAIRS = context_pairs(True)

__all__ = [
    "CALIBRATION_PATH",
    "FORMAT",
    "VERSION",
    "calibrate",
    "calibrated_config",
    "compare_discrete",
    "joint_step",
    "load_calibration",
    "measure_interactions",
    "measure_skills",
    "physics_learning_episodes",
    "project_team_vector",
    "save_calibration",
    "wilson",
]

FORMAT = "ballsort.physics_calibration"
VERSION = 1
CALIBRATION_PATH = Path(__file__).resolve().parent / "data" / "physics_calibration.json"
_ORDER = {"none": 0, "minor": 1, "major": 2}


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
                rec = samples.setdefault(kind, {"n": 0, "success": 0, "failures": {}, "durations": []})
                out = effects.classify(s, a, effects.enc(*fields2.tolist()))
                rec["n"] += 1
                rec["success"] += out == "success"
                if out != "success":
                    rec["failures"][out] = rec["failures"].get(out, 0) + 1
                if dur is not None:
                    rec["durations"].append(float(dur))
            fields = fields2
            if done:
                break
    return samples


def _summarise_skills(samples: dict) -> dict:
    out = {}
    for kind, rec in sorted(samples.items()):
        lo, hi = wilson(rec["success"], rec["n"])
        out[kind] = {"n": rec["n"], "success": rec["success"], "rate": rec["success"] / max(rec["n"], 1),
                     "ci": [lo, hi], "failures": rec["failures"], "duration": mean_ci(rec["durations"])}
    n = sum(r["n"] for r in samples.values())
    k = sum(r["success"] for r in samples.values())
    lo, hi = wilson(k, n)
    return {"per_skill": out, "pooled": {"n": n, "success": k, "rate": k / max(n, 1), "ci": [lo, hi]}}


def measure_skills(config: TaskConfig, *, episodes: int = 8, epsilon: float = 0.05, seed: int = 0,
                   policy=None) -> dict:
    """Per-skill success, failure outcomes and durations from solo skills-mode physics rollouts.

    ``policy(fields) -> action`` on ``[location, arm, held, left..., transit]`` (default: the expert's optimal
    policy of ``config``); with probability ``epsilon`` a random legal action is taken instead."""
    from solvers.agents import ExpertAgent
    from sortenv.mujoco_solo import BallSortMujocoEnv

    env = BallSortMujocoEnv(config)
    task = env.task
    effects = _Effects(config)
    policy = policy if policy is not None else ExpertAgent(config).act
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
    samples = _rollouts(step_fn, reset_fn, policy, task, effects, episodes=episodes, epsilon=epsilon,
                        rng=np.random.default_rng(seed), max_steps=config.max_steps)
    res = _summarise_skills(samples)
    res["wall_seconds"] = time.perf_counter() - t0
    res["settings"] = {"episodes": episodes, "epsilon": epsilon, "seed": seed}
    return res


def compare_discrete(config: TaskConfig, physics: dict, *, episodes: int = 200, seed: int = 1) -> dict:
    """The same rollouts (expert policy, same ``epsilon``) in ``BallSort-v0`` configured by ``config``,
    and, per skill, the physics' and the discrete env's success rates and durations with their 95 %
    intervals, and whether each discrete rate lies in the physics interval."""
    from solvers.agents import ExpertAgent
    from sortenv.discrete_solo import BallSortEnv

    env = BallSortEnv(config)
    task = env.model.task if hasattr(env, "model") else Task(config)
    effects = _Effects(config)
    eps = physics["settings"]["epsilon"]
    expert = ExpertAgent(config)

    def reset_fn(s):
        obs, _ = env.reset(seed=s)
        return np.asarray(obs)

    def step_fn(a):
        obs, _, term, trunc, _ = env.step(a)
        while obs[-1] > 0 and not (term or trunc):  # en route: the rest of the drive, as one physics skill
            obs, _, term, trunc, _ = env.step(task.NOOP)
        return np.asarray(obs), term or trunc, float(task.durations[a])

    samples = _rollouts(step_fn, reset_fn, expert.act, task, effects, episodes=episodes, epsilon=eps,
                        rng=np.random.default_rng(seed), max_steps=config.max_steps)
    disc = _summarise_skills(samples)
    rows = {}
    for kind, ph in physics["per_skill"].items():
        d = disc["per_skill"].get(kind)
        p = config.success_of(task.action_kinds[task.actions.index(kind)])
        rows[kind] = {
            "physics_rate": ph["rate"], "physics_ci": ph["ci"], "physics_n": ph["n"],
            "discrete_rate": None if d is None else d["rate"], "discrete_ci": None if d is None else d["ci"],
            "discrete_n": 0 if d is None else d["n"],
            "config_success_prob": p,
            "config_in_physics_ci": ph["ci"][0] - 1e-12 <= p <= ph["ci"][1] + 1e-12,
            "physics_duration": ph["duration"], "discrete_duration": None if d is None else d["duration"],
        }
    return {"per_skill": rows, "pooled": {"physics": physics["pooled"], "discrete": disc["pooled"]},
            "discrete_episodes": episodes}


# ----------------------------------------------------------------------------- two robots
def _blink(task: Task, mask) -> int:
    """An action whose precondition fails for this robot (ends after one control step), else noop."""
    bad = np.flatnonzero(np.asarray(mask) == 0)
    return int(bad[0]) if bad.size else int(task.NOOP)


def joint_step(env, obs, infos, actions: dict[str, int], *, settle: float = 1.5):
    """Start ``actions`` (a dict with an action for each free robot) and step until no robot is busy
    and the robots are out of contact (at most ``settle`` extra simulated seconds); a robot that is
    done early blinks (:func:`_blink`).  Returns ``(obs, infos, worst collision label, steps)``."""
    task = env.task
    worst = "none"
    first = True
    n = 0
    t_end = None
    while env.agents:
        if first:
            act = dict(actions)
            first = False
        else:
            busy = {a: infos[a]["busy"] for a in env.agents}
            if not any(busy.values()):
                if not infos["expert"]["robots_in_contact"]:
                    break
                t_end = infos["expert"]["elapsed_time"] if t_end is None else t_end
                if infos["expert"]["elapsed_time"] - t_end > settle:
                    break
            act = {a: (task.NOOP if busy[a] else _blink(task, obs[a]["action_mask"])) for a in env.agents}
        obs, _, _, _, infos = env.step(act)
        n += 1
        lab = infos["expert"]["collision"]
        worst = lab if _ORDER[lab] > _ORDER[worst] else worst
    return obs, infos, worst, n


def _team_env(config: TaskConfig, noise=None):
    from sortenv.mujoco_team_v0 import parallel_env

    return parallel_env(config=config, noise=noise)


class _Tables:
    """Team envs by ball count: a trial at the table starts with ``k`` balls, ``k`` uniform in
    ``1..n_balls``, so the interaction states met in a sort (many balls left, down to the last one,
    which both robots reach for) are all sampled; the joint state is encoded in the full config's
    codec (fewer balls of each color fit its radices)."""

    def __init__(self, config: TaskConfig):
        self.config = config
        self.envs: dict[int, Any] = {}

    def env(self, rng: np.random.Generator):
        k = int(rng.integers(1, self.config.n_balls + 1))
        if k not in self.envs:
            self.envs[k] = _team_env(self.config.replace(n_balls=k))
        return self.envs[k]


def _to_table(env, seed: int):
    t = env.task
    obs, infos = env.reset(seed=seed)
    return joint_step(env, obs, infos, {"expert": t.GOTO_TABLE, "learner": t.GOTO_TABLE})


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
        obs, infos, lab, _ = joint_step(env, obs, infos, {role: a, other: _blink(t, obs[other]["action_mask"])})
        worst = lab if _ORDER[lab] > _ORDER[worst] else worst
    return obs, infos, worst


def measure_interactions(config: TaskConfig, *, trials_per_context: int = 20, seed: int = 0) -> dict:
    """Outcome frequencies of each interaction context at the table, from targeted physics trials.

    Returns ``{"counts": [[none, minor, major] per context], "freq": ..., "contexts": [...],
    "discarded": trials whose set-up already collided, "wall_seconds"}``; context ``e * 4 + l``
    for the expert doing ``INTERACTION_KINDS[e]`` against the learner's ``INTERACTION_KINDS[l]``
    (a hold is a ``noop`` with the arm out), every pair but hold/hold."""
    from sortenv.team import OUTCOMES

    tables = _Tables(config)
    t = Task(config)
    rng = np.random.default_rng(seed)
    n_ctx = len(_PAIRS)
    counts = np.zeros((n_ctx, len(OUTCOMES)))
    discarded = 0
    t0 = time.perf_counter()
    act = {k: (t.NOOP if k == "hold" else t.actions.index(k)) for k in INTERACTION_KINDS}
    for ctx in range(n_ctx):
        kE, kL = (INTERACTION_KINDS[k] for k in _PAIRS[ctx])
        aE, aL = act[kE], act[kL]
        done = 0
        tries = 0
        while done < trials_per_context and tries < 3 * trials_per_context:
            tries += 1
            env = tables.env(rng)
            obs, infos, lab, _ = _to_table(env, int(rng.integers(2**31)))
            obs, infos, l1 = _setup(env, obs, infos, "expert", kE)
            obs, infos, l2 = _setup(env, obs, infos, "learner", kL)
            ok = (env.agents and lab == l1 == l2 == "none" and obs["expert"]["action_mask"][aE]
                  and obs["learner"]["action_mask"][aL])
            if not ok:
                discarded += 1
                continue
            _, _, worst, _ = joint_step(env, obs, infos, {"expert": aE, "learner": aL})
            counts[ctx, OUTCOMES.index(worst)] += 1
            done += 1
    n = counts.sum(axis=1, keepdims=True)
    freq = np.divide(counts, n, out=np.full_like(counts, np.nan), where=n > 0)
    return {"counts": counts.tolist(), "freq": freq.tolist(),
            "contexts": [f"{INTERACTION_KINDS[e]}/{INTERACTION_KINDS[l]}" for e, l in _PAIRS],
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


def calibrated_config(base: TaskConfig, skills: dict, interactions: dict | None) -> TaskConfig:
    """``base`` with ``success_prob`` = each action kind's physics success rate
    (:func:`success_by_kind`), durations = physics means,
    ``drive_steps`` = a drive's mean duration over an arm action's (rounded), noop = the shortest
    arm action (rounded to 0.1 s; the physics' noop skill waits what the config says), and, from
    the interaction trials, ``collision_prob`` and ``major_fraction``."""
    from sortenv.task import ActionDurations

    d = base.durations.as_dict()
    for kind, rec in skills["per_skill"].items():
        k = Task(base).action_kinds[Task(base).actions.index(kind)]
        if rec["duration"]["n"]:
            d[k] = round(float(rec["duration"]["mean"]), 3)
    if any(kind.startswith("goto_bin_") for kind in skills["per_skill"]):  # one goto_bin duration: pooled
        bins = [r for kind, r in skills["per_skill"].items() if kind.startswith("goto_bin_") and r["duration"]["n"]]
        tot = sum(r["duration"]["n"] for r in bins)
        d["goto_bin"] = round(sum(r["duration"]["mean"] * r["duration"]["n"] for r in bins) / tot, 3)
    # time: a drive is split into steps about as long as an arm action, and waiting (noop) lasts
    # as long as the shortest action, so the discrete joint steps time two robots working at once
    # as the asynchronous skills do (see sortenv.task)
    arm = [d[k] for k in ("extend", "close", "pickup", "drop")]
    drive_steps = max(1, int(round((d["goto_table"] + d["goto_bin"]) / 2 / (sum(arm) / len(arm)))))
    d["noop"] = round(min(arm), 1) or min(arm)
    changes: dict[str, Any] = {"success_prob": success_by_kind(base, skills), "durations": ActionDurations(**d),
                               "drive_steps": drive_steps}
    if interactions is not None:
        c = np.asarray(interactions["counts"], dtype=float)
        n = c.sum(axis=1)
        coll = c[:, 1] + c[:, 2]
        cp = np.array(base.collision_prob, dtype=float)  # hold/hold (never interacting) keeps the base value
        for (e, l), ni, ci in zip(_PAIRS, n, coll):
            if ni > 0:
                cp[e, l] = round(float(ci / ni), 4)
        changes["collision_prob"] = tuple(tuple(float(x) for x in row) for row in cp)
        changes["hold_interactions"] = True  # physics measures a held arm as an obstacle
        changes["major_fraction"] = float(round(c[:, 2].sum() / coll.sum(), 4)) if coll.sum() > 0 else 0.0
    return base.replace(**changes)


def calibrate(base: TaskConfig | None = None, *, episodes: int = 8, epsilon: float = 0.05, trials_per_context: int = 20,
              discrete_episodes: int = 200, seed: int = 0, log=print) -> dict:
    """Measure skills and interactions in physics, build the calibrated config, compare the
    discrete env configured by it with the physics.  Returns the JSON-ready calibration record."""
    base = base if base is not None else TaskConfig()
    t0 = time.perf_counter()
    skills = measure_skills(base, episodes=episodes, epsilon=epsilon, seed=seed)
    log(f"skills: {skills['pooled']['success']}/{skills['pooled']['n']} succeeded in {episodes} physics episodes "
        f"({skills['wall_seconds']:.1f} s)")
    inter = measure_interactions(base, trials_per_context=trials_per_context, seed=seed + 1)
    log(f"interactions: {trials_per_context} trials per context, {inter['discarded']} discarded "
        f"({inter['wall_seconds']:.1f} s)")
    cfg = calibrated_config(base, skills, inter)
    cmp = compare_discrete(cfg, skills, episodes=discrete_episodes, seed=seed + 2)
    return {"format": FORMAT, "version": VERSION, "config": cfg.to_dict(), "base_config": base.to_dict(),
            "skills": skills, "interactions": inter, "comparison": cmp,
            "summary_choice": "success_prob holds each action kind's physics success rate (maximum likelihood; "
                              "the pooled rate of all skills for a kind never tried)",
            "wall_seconds": time.perf_counter() - t0, "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def save_calibration(record: dict, path: str | os.PathLike = CALIBRATION_PATH) -> Path:
    """Write a calibration record as JSON, atomically."""
    return write_json_atomic(path, record, indent=1)


def load_calibration(path: str | os.PathLike = CALIBRATION_PATH, n_balls: int | None = None) -> tuple[TaskConfig, dict]:
    """``(calibrated TaskConfig, record)`` from a file written by :func:`save_calibration`
    (format and version checked; ``n_balls`` replaces the ball count when given)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no physics calibration at {path}: run `python -m benchmarks.calibrate_physics`")
    rec = json.loads(path.read_text())
    if rec.get("format") != FORMAT or rec.get("version") != VERSION:
        raise ValueError(f"{path}: format {rec.get('format')!r} version {rec.get('version')}, "
                         f"expected {FORMAT!r} version {VERSION}; re-run `python -m benchmarks.calibrate_physics`")
    cfg = TaskConfig.from_dict(rec["config"])
    if n_balls is not None and n_balls != cfg.n_balls:
        cfg = cfg.replace(n_balls=n_balls)
    return cfg, rec


# ----------------------------------------------------------------------------- interaction learning
def physics_learning_episodes(config: TaskConfig, *, episodes: int, seed: int, horizon: int = 3,
                              max_preroll: int = 2, encoder=None) -> dict:
    """The paper's Fig. 3 protocol in physics: per episode both robots drive to the table, each
    takes up to ``max_preroll`` random actions alone (so episodes start in varied interaction
    states), then for ``horizon`` joint steps both take random actions among
    :data:`solvers.ba_dec_mdp.LEARNING_ACTIONS` their masks allow, started at once
    (:func:`joint_step`); the episode ends early on a collision.  Every interacting transition
    (both reaching, by :meth:`sortenv.team.TeamModel.interacting` on the observer's joint state)
    adds its physics outcome.  Returns ``{"events": [[episode, context, outcome], ...], "steps",
    "interacting", "unmodelled": collisions in non-interacting transitions, "wall_seconds"}``."""
    from solvers.ba_dec_mdp import LEARNING_ACTIONS
    from sortenv.team import OUTCOMES

    tables = _Tables(config)
    t = Task(config)
    enc = encoder if encoder is not None else _JointEncoder(config)
    acts = np.array([t.actions.index(a) for a in LEARNING_ACTIONS])
    rng = np.random.default_rng(seed)
    events, steps, unmodelled = [], 0, 0
    t0 = time.perf_counter()
    for ep in range(episodes):
        env = tables.env(rng)
        obs, infos, lab, _ = _to_table(env, int(rng.integers(2**31)))
        for role in ("expert", "learner"):
            other = "learner" if role == "expert" else "expert"
            for _ in range(int(rng.integers(max_preroll + 1))):
                if not env.agents:
                    break
                m = obs[role]["action_mask"]
                a = int(rng.choice(acts[m[acts] == 1]))
                obs, infos, l2, _ = joint_step(env, obs, infos, {role: a, other: _blink(t, obs[other]["action_mask"])})
        for _ in range(horizon):
            if not env.agents:
                break
            s = enc.joint(obs["expert"]["task"])
            aE = int(rng.choice(acts[obs["expert"]["action_mask"][acts] == 1]))
            aL = int(rng.choice(acts[obs["learner"]["action_mask"][acts] == 1]))
            inter = bool(enc.team.interacting(s, aE, aL))
            obs, infos, worst, n = joint_step(env, obs, infos, {"expert": aE, "learner": aL})
            steps += 1
            if inter:
                events.append([ep, enc.team.context(s, aE, aL), OUTCOMES.index(worst)])
            elif worst != "none":
                unmodelled += 1
            if worst != "none":
                break
    return {"events": events, "steps": steps, "interacting": len(events), "unmodelled": unmodelled,
            "episodes": episodes, "wall_seconds": time.perf_counter() - t0}


class _JointEncoder:
    """Joint state index of :class:`sortenv.team.TeamModel` from the expert's task vector."""

    def __init__(self, config: TaskConfig):
        from sortenv.team import TeamModel

        self.team = TeamModel(config)

    def joint(self, task_vector) -> int:
        return int(self.team.codec.encode(*project_team_vector(self.team, task_vector).tolist()))


def project_team_vector(team, task_vector) -> np.ndarray:
    """The nearest valid joint state of ``team`` to a per-agent team task vector read from physics.

    The observer reads each field on its own, so a reading can be one the discrete model has no
    state for: ``lock`` set while a major contact lasts although the arms are not both extended
    with empty hands (the discrete locked configuration), or, with sensor noise, the other robot
    read as holding a ball the table count already has, or a robot read driving with its arm out
    (knocked while it drives off).  In that order: ``lock`` is cleared, a driving robot's arm is
    read retracted, balls left are lowered to what the hands leave, the other robot's hand is read
    empty."""
    v = np.asarray(task_vector, dtype=np.int64).copy()
    enc = team.codec.encode
    try:
        enc(*v.tolist())
        return v
    except ValueError:
        pass
    t = team.task
    C = t.n_colors
    v[6 + C] = 0
    for loc, arm, tr in ((0, 1, 7 + C), (3, 4, 8 + C)):
        if v[tr] > 0:
            if v[loc] == t.HOME:
                v[tr] = 0
            v[arm] = RETRACTED
    for c in range(C):
        v[6 + c] = max(0, min(v[6 + c], t.counts[c] - int(v[2] == 1 + c) - int(v[5] == 1 + c)))
    for fix in (None, 5, 2):
        if fix is not None:
            v[fix] = t.NOTHING
        try:
            enc(*v.tolist())
            return v
        except ValueError:
            continue
    raise ValueError(f"task vector {np.asarray(task_vector).tolist()} has no valid joint state near it")


_ = dataclasses  # dataclasses is used by readers extending the records
