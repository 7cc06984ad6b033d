"""Interaction outcomes of *overlapping* skills in the team's geometry: the asynchronous truth.

The physics calibration (:func:`sortenv.mujoco.calibration.measure_interactions`, the
``interactions`` block of ``sortenv/data/physics_calibration.json``) measures each interaction
context from a staged set-up: a fresh table of 1..n balls, both robots at it, and the two actions
of the context started at the same instant.  The synchronous model is calibrated by it and stays
so.  On the robots' own clocks (``timing="async"``) two things differ, and this module measures
them instead, in a file of its own (:data:`OVERLAP_PATH`), read only by the asynchronous path
(:func:`solvers.async_plan.plan_async` plans the oracle and predicts with it in physics):

* **the team's geometry**: each trial first runs a scripted team sort
  (:func:`sortenv.mujoco.scripted.team_sort_policy`, each robot reaching for the balls nearest it)
  on the full table until a number of balls drawn uniformly in ``0 .. n_balls - 1`` has left it, so
  the balls still there are those a team leaves (its middle), not a fresh layout's; both robots
  then put down what they hold, retract and wait at the table;
* **the phase**: the context's set-up is made as the staged trials make it (each robot alone brings
  itself to the context's precondition, the other blinking), then the two actions start with one
  robot, drawn at random, later by a delay drawn uniformly within the first ``max_stagger`` (80 %)
  of the other's mean duration -- the rule the learner's staggered interaction learning uses
  (``solvers.worlds.PhysicsSite(stagger=True)``).

The outcome is the worst collision label physics reports until both skills end.  Trials whose
set-up already collided, or whose robots did not come to the context's precondition, are discarded
and counted (as the staged trials do).  Each context is measured from its own seed
(``SeedSequence([seed, context])``), so the counts do not depend on how many processes ran them.

* :func:`measure_overlapping_interactions` -- the trials; counts, frequencies and Wilson 95 %
  intervals per context.
* :func:`save_overlap_interactions` / :func:`load_overlap_interactions` -- the record as versioned
  JSON, written atomically and read back validated (format, version, one row of outcome counts per
  context, the frequencies their counts give; an :class:`~sortenv._io.ArtifactError` names the file
  and the field).
* :func:`overlap_outcome_prob` -- the ``(contexts, outcomes)`` truth for a
  :class:`sortenv.team.TeamModel`, after checking the record was measured on that model's
  calibration.

``python -m benchmarks.calibrate_physics --overlap --install`` measures it again into the package.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from sortenv._io import ArtifactError, field, read_json, write_json_atomic
from sortenv.mujoco.abstraction import blink, joint_step
from sortenv.mujoco.calibration import CALIBRATION_PATH, _setup, wilson
from sortenv.task import EXTENDED, INTERACTION_KINDS, TaskConfig
from sortenv.team import OUTCOMES, context_pairs, worse

__all__ = ["OVERLAP_FORMAT", "OVERLAP_PATH", "OVERLAP_VERSION", "calibration_digest", "load_overlap_interactions",
           "measure_overlapping_interactions", "overlap_outcome_prob", "save_overlap_interactions"]

OVERLAP_FORMAT = "ballsort.overlap_interactions"
OVERLAP_VERSION = 1
#: the package's overlap calibration, beside the physics calibration it was measured on
OVERLAP_PATH = CALIBRATION_PATH.with_name("physics_overlap_interactions.json")
OVERLAP_HINT = "make one with `python -m benchmarks.calibrate_physics --overlap` (or pass the path of a file it wrote)"
#: the contexts measured: :class:`sortenv.team.TeamModel`'s with ``hold_interactions`` (the calibration's)
_PAIRS = context_pairs(True)
CONTEXTS = tuple(f"{INTERACTION_KINDS[e]}/{INTERACTION_KINDS[l]}" for e, l in _PAIRS)
#: the TaskConfig fields the physics calibration sets: the overlap record must be of the same calibration
_CALIBRATED_FIELDS = ("colors", "durations", "team_durations", "success_prob", "collision_prob", "major_fraction",
                      "hold_interactions", "long_table")


def calibration_digest(config: TaskConfig) -> str:
    """A short digest of the fields of ``config`` a physics calibration sets (:data:`_CALIBRATED_FIELDS`):
    two configurations of one calibration (other ball counts, weights, penalties or drive steps) share it."""
    d = config.to_dict()
    sub = {k: d.get(k) for k in _CALIBRATED_FIELDS}
    return hashlib.sha256(json.dumps(sub, sort_keys=True, default=list).encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- one trial
def _team_fields(config: TaskConfig):
    """(the team observation's field index by name, where its ``left_<color>`` fields are)."""
    from sortenv.mujoco.scripted import _fields

    _, by_name, _, left_at = _fields(config)
    return by_name, left_at


def _left(obs, left_at) -> int:
    return int(np.sum(np.asarray(obs["expert"]["task"])[left_at]))


def _settle_at_table(env, obs, infos, tf, max_steps: int):
    """Each robot empties its hand by the scripted sorter (to the bin of the ball's color), retracts its
    arm (``pickup`` on an empty hand) and drives to the table, then waits; returns when both are free
    there, retracted and empty-handed (``None`` if the episode ended or ``max_steps`` control steps passed)."""
    from sortenv.mujoco.scripted import team_sort_policy

    t = env.task
    for _ in range(max_steps):
        if not env.agents:
            return None
        acts, ready = {}, 0
        for a in env.agents:
            v = np.asarray(obs[a]["task"])
            loc, arm, held = (int(v[tf[n]]) for n in ("location", "arm", "held"))
            if infos[a]["busy"]:
                acts[a] = t.NOOP
            elif held != t.NOTHING:
                acts[a] = team_sort_policy(t, v, yield_to_other=False)
            elif arm == EXTENDED:
                acts[a] = t.PICKUP
            elif loc != t.TABLE:
                acts[a] = t.GOTO_TABLE
            else:
                acts[a], ready = blink(t, obs[a]["action_mask"]), ready + 1
        if ready == len(env.agents) and not infos["expert"]["robots_in_contact"]:
            return obs, infos
        obs, _, _, _, infos = env.step(acts)
    return None


def _trial(env, ctx: int, rng: np.random.Generator, tf, left_at, max_stagger: float):
    """One trial of context ``ctx``: ``(outcome label, balls cleared first)``, or ``(None, why)`` when discarded."""
    from sortenv.mujoco.scripted import team_sort_policy

    t = env.task
    e, l = _PAIRS[ctx]
    kE, kL = INTERACTION_KINDS[e], INTERACTION_KINDS[l]
    act = {k: (t.NOOP if k == "hold" else t.actions.index(k)) for k in INTERACTION_KINDS}
    n = env.config.n_balls
    cleared = int(rng.integers(n))
    obs, infos = env.reset(seed=int(rng.integers(2**31)))
    limit = env.config.max_steps * 400  # control steps: far more than a whole team sort takes
    steps = 0
    while env.agents and _left(obs, left_at) > n - cleared and steps < limit:  # the team clears its share
        acts = {a: t.NOOP if infos[a]["busy"] else team_sort_policy(t, obs[a]["task"], yield_to_other=a == "learner")
                for a in env.agents}
        obs, _, _, _, infos = env.step(acts)
        steps += 1
    got = _settle_at_table(env, obs, infos, tf, limit)
    if got is None or _left(got[0], left_at) == 0:
        return None, "the team sort left no ball or did not settle"
    obs, infos = got
    obs, infos, l1 = _setup(env, obs, infos, "expert", kE)
    obs, infos, l2 = _setup(env, obs, infos, "learner", kL)
    if not (env.agents and l1 == l2 == "none" and obs["expert"]["action_mask"][act[kE]]
            and obs["learner"]["action_mask"][act[kL]]):
        return None, "set-up collided or missed the precondition"
    late = ("expert", "learner")[int(rng.integers(2))]
    first = act[kL] if late == "expert" else act[kE]
    delay = {late: float(rng.uniform(0.0, max_stagger * t.durations[first]))}
    _, _, worst, _ = joint_step(env, obs, infos, {"expert": act[kE], "learner": act[kL]}, delay=delay)
    return worse(worst, "none"), cleared


def _context_trials(args) -> dict:
    """All trials of one context (a process of its own when measured in parallel)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sortenv import mujoco_team_v0

    cfg_d, ctx, trials, seed, max_stagger = args
    config = TaskConfig.from_dict(cfg_d)
    env = mujoco_team_v0.parallel_env(config=config)
    tf, left_at = _team_fields(config)
    rng = np.random.default_rng(np.random.SeedSequence([seed, ctx]))
    counts = [0, 0, 0]
    cleared: list[int] = []
    discarded: dict[str, int] = {}
    t0 = time.perf_counter()
    tries = 0
    while sum(counts) < trials and tries < 3 * trials:
        tries += 1
        label, info = _trial(env, ctx, rng, tf, left_at, max_stagger)
        if label is None:
            discarded[info] = discarded.get(info, 0) + 1
            continue
        counts[OUTCOMES.index(label)] += 1
        cleared.append(info)
    env.close()
    return {"counts": counts, "discarded": discarded, "cleared": cleared, "wall_seconds": time.perf_counter() - t0}


# ----------------------------------------------------------------------------- the measurement
def measure_overlapping_interactions(config: TaskConfig, *, trials_per_context: int = 200, seed: int = 0,
                                     max_stagger: float = 0.8, workers: int = 1, contexts=None, log=print) -> dict:
    """Outcome counts of each interaction context from skills overlapping at a random phase in the team's
    geometry (the module docstring): ``trials_per_context`` kept trials per context (at most three times
    as many tried).  ``config``: the calibrated task (``load_calibration``'s; two robots on the compact
    table).  ``contexts``: indices of the contexts to measure (default all; the others get no row counts).
    Returns the JSON-ready record :func:`save_overlap_interactions` writes."""
    if not isinstance(trials_per_context, int) or isinstance(trials_per_context, bool) or trials_per_context < 1:
        raise ValueError(f"trials_per_context={trials_per_context!r} is invalid: expected a positive integer")
    if isinstance(max_stagger, bool) or not isinstance(max_stagger, (int, float)) or not 0.0 <= max_stagger <= 1.0:
        raise ValueError(f"max_stagger={max_stagger!r} is invalid: expected a share of the other's duration in [0, 1]")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers={workers!r} is invalid: expected a positive number of processes")
    if config.n_robots != 2 or config.long_table:
        raise ValueError("the overlap calibration is of two robots at the compact table (TaskConfig.n_robots=2, "
                         "long_table=False)")
    todo = list(range(len(_PAIRS))) if contexts is None else sorted({int(c) for c in contexts})
    if not todo or todo[0] < 0 or todo[-1] >= len(_PAIRS):
        raise ValueError(f"contexts={contexts!r} is invalid: expected indices in 0..{len(_PAIRS) - 1} of {list(CONTEXTS)}")
    cfg = config.replace(drive_steps=1)
    args = [(cfg.to_dict(), c, trials_per_context, seed, float(max_stagger)) for c in todo]
    t0 = time.perf_counter()
    if workers == 1:
        results = [_context_trials(a) for a in args]
    else:
        with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(pool.map(_context_trials, args))
    counts = np.zeros((len(_PAIRS), len(OUTCOMES)), dtype=np.int64)
    per, discarded = {}, {}
    for c, r in zip(todo, results):
        counts[c] = r["counts"]
        n, k = int(sum(r["counts"])), int(r["counts"][1] + r["counts"][2])
        lo, hi = wilson(k, n)
        per[CONTEXTS[c]] = {"n": n, "collisions": k, "major": int(r["counts"][2]), "collision_rate": k / n if n else None,
                            "collision_ci95": [lo, hi], "major_ci95": list(wilson(int(r["counts"][2]), n)),
                            "balls_cleared_mean": float(np.mean(r["cleared"])) if r["cleared"] else None,
                            "discarded": r["discarded"], "wall_seconds": r["wall_seconds"]}
        for why, m in r["discarded"].items():
            discarded[why] = discarded.get(why, 0) + m
        log(f"  {CONTEXTS[c]}: {counts[c].tolist()} ({k}/{n} collide, 95 % {lo:.3f}-{hi:.3f})")
    rows = counts.sum(axis=1, keepdims=True)
    freq = np.divide(counts, rows, out=np.full(counts.shape, np.nan), where=rows > 0)
    return {"format": OVERLAP_FORMAT, "version": OVERLAP_VERSION, "contexts": list(CONTEXTS), "outcomes": list(OUTCOMES),
            "counts": counts.tolist(), "freq": freq.tolist(), "per_context": per, "discarded": discarded,
            "calibration_digest": calibration_digest(config), "n_balls": config.n_balls,
            "settings": {"trials_per_context": trials_per_context, "seed": seed, "max_stagger": float(max_stagger),
                         "contexts": todo, "workers": workers},
            "protocol": "each trial: a scripted team sort clears a uniform 0..n_balls-1 balls from the full table, both "
                        "robots empty their hands and wait retracted at the table, each alone sets up its part of the "
                        "context, then the two actions start with one robot (drawn at random) later by a delay uniform "
                        "in [0, max_stagger * the other's mean duration]; the worst collision label until both end",
            "wall_seconds": time.perf_counter() - t0, "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


# ----------------------------------------------------------------------------- files
def save_overlap_interactions(record: dict, path: str | os.PathLike = OVERLAP_PATH) -> Path:
    """Write an overlap calibration record as JSON, atomically (validated first: what is written can be read)."""
    _validate(record, path)
    return write_json_atomic(path, record, indent=1)


def _floats(raw) -> np.ndarray:
    """``raw`` as a float array, or an empty one when it is not numbers (the shape check then names it)."""
    try:
        return np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        return np.empty(0)


def _validate(rec: dict, path) -> np.ndarray:
    """The ``(contexts, outcomes)`` counts of ``rec``, checked (an :class:`ArtifactError` names the field)."""
    p = os.fspath(path)
    ctx = field(rec, "contexts", list, path=path)
    if list(ctx) != list(CONTEXTS):
        raise ArtifactError(f"{p}: field 'contexts' is {ctx!r}, expected {list(CONTEXTS)} (the calibration's contexts)")
    c = _floats(field(rec, "counts", list, path=path))
    if c.shape != (len(CONTEXTS), len(OUTCOMES)):
        raise ArtifactError(f"{p}: field 'counts' has shape {c.shape}, expected ({len(CONTEXTS)}, {len(OUTCOMES)}): one "
                            f"row of {OUTCOMES} trial counts per context")
    if not np.isfinite(c).all() or (c < 0).any() or (c != np.round(c)).any():
        raise ArtifactError(f"{p}: field 'counts' holds {c.tolist()}: expected non-negative whole trial counts")
    if (c.sum(axis=1) == 0).any():
        empty = [CONTEXTS[i] for i in np.flatnonzero(c.sum(axis=1) == 0)]
        raise ArtifactError(f"{p}: field 'counts' has no trial of context(s) {empty}: every context needs trials")
    f = _floats(field(rec, "freq", list, path=path))
    want = c / c.sum(axis=1, keepdims=True)
    if f.shape != c.shape or not np.allclose(f, want, atol=1e-9):
        raise ArtifactError(f"{p}: field 'freq' is not the frequencies of field 'counts' (each row over its sum)")
    field(rec, "calibration_digest", str, path=path)
    return c


def load_overlap_interactions(path: str | os.PathLike = OVERLAP_PATH) -> dict:
    """The record of a file written by :func:`save_overlap_interactions`, validated (format, version, the
    contexts, the counts and their frequencies, the digest of the calibration it was measured on)."""
    rec = read_json(path, what="overlap interaction calibration", format=OVERLAP_FORMAT, versions=(OVERLAP_VERSION,),
                    hint=OVERLAP_HINT)
    _validate(rec, path)
    return rec


def overlap_outcome_prob(team, path: str | os.PathLike = OVERLAP_PATH) -> np.ndarray:
    """``(n_contexts, 3)`` outcome probabilities of the overlap calibration at ``path`` for ``team`` (a
    :class:`sortenv.team.TeamModel`): the measured frequency of each context.  ``ValueError`` when the team's
    configuration is not of the calibration the record was measured on (:func:`calibration_digest`) or its
    contexts are not the record's (hold interactions on, one spread level: the compact table)."""
    rec = load_overlap_interactions(path)
    if rec["calibration_digest"] != calibration_digest(team.config):
        raise ValueError(f"{os.fspath(path)} was measured on another physics calibration (digest "
                         f"{rec['calibration_digest']}) than this configuration's ({calibration_digest(team.config)}): "
                         f"{OVERLAP_HINT} on this calibration")
    if not team.config.hold_interactions or team.n_contexts != len(CONTEXTS):
        raise ValueError(f"the overlap calibration has the {len(CONTEXTS)} contexts of the compact table with hold "
                         f"interactions; this team model has {team.n_contexts}")
    return np.asarray(rec["freq"], dtype=float)
