"""Tabular Q-learning over the batched envs: the honest baseline for a tabular task.

:func:`q_learning` learns ``Q[s, a]`` from reward alone, over every sub-env of a batched env
(:class:`sortenv.vector.BallSortVectorEnv`, or :class:`solvers.vector_envs.LearnerRoleVectorEnv`
where the learner's observation is a relabelling of the joint state, so the learner's role is an
MDP over joint states) with the batch's ``state_index`` as the table's row.  Updates (Watkins's
Q-learning, Sutton & Barto 2018, Sec. 6.5)::

    Q[s, a] += alpha_n (r + gamma * (1 - terminated) * max_{a' legal in s'} Q[s', a'] - Q[s, a])

with ``alpha_n = max(n(s, a) ** -alpha_power, alpha_min)`` (``n``: visits of ``(s, a)`` so far,
the batch's visits included, so duplicates in one batch average), and epsilon-greedy behaviour
over the legal actions (``info["action_mask"]``): epsilon falls linearly from ``epsilon_start``
to ``epsilon_end`` over ``epsilon_steps`` env steps.  Truncated episodes bootstrap; the
next-step autoreset transition (reward 0 into the next episode's first state) is not learned
from.  The greedy policy (:func:`greedy_actions`) is evaluated along the way by a caller-given
``evaluate(Q)``; :func:`batched_runs` runs any batched policy for one episode per seed, the
records of :func:`solvers.baselines.evaluate_policy_runs` (same keys).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode

__all__ = ["QLearning", "QResult", "batched_runs", "converged", "greedy_actions", "iqm_interval", "q_learning", "steps_to_reach"]


@dataclasses.dataclass(frozen=True)
class QLearning:
    """Hyperparameters of :func:`q_learning` (see the module docstring)."""

    alpha_power: float = 0.6
    """Step size ``n(s, a) ** -alpha_power`` (in (0.5, 1]: the Robbins-Monro conditions hold)."""
    alpha_min: float = 0.0
    """Floor of the step size (0: it decays forever)."""
    epsilon_start: float = 1.0
    """Exploration rate at the start."""
    epsilon_end: float = 0.05
    """Exploration rate after ``epsilon_steps`` env steps."""
    epsilon_steps: int = 500_000
    """Env steps over which the exploration rate falls linearly."""
    discount: float | None = None
    """Discount of the targets; ``None``: the task's ``TaskConfig.discount`` (the expert's)."""
    initial_q: float = 0.0
    """Initial value of every ``Q[s, a]``.  With 0, ``noop`` (no cost, the state stays) has the fixed
    point ``Q[s, noop] = gamma * max_a Q[s, a] = 0`` while the working actions' estimates are still
    negative, so the greedy policy does nothing in states whose value has not propagated back yet;
    an optimistic value (above every state's value) makes each state's actions be tried first."""

    def __post_init__(self):
        if not 0.5 < self.alpha_power <= 1.0:
            raise ValueError(f"alpha_power={self.alpha_power} is invalid: expected in (0.5, 1]")
        if not 0.0 <= self.alpha_min <= 1.0:
            raise ValueError(f"alpha_min={self.alpha_min} is invalid: expected in [0, 1]")
        if not (0.0 <= self.epsilon_end <= 1.0 and 0.0 <= self.epsilon_start <= 1.0):
            raise ValueError(f"epsilon_start={self.epsilon_start}, epsilon_end={self.epsilon_end}: expected in [0, 1]")
        if self.epsilon_steps < 1:
            raise ValueError(f"epsilon_steps={self.epsilon_steps} is invalid: expected >= 1")
        if self.discount is not None and not 0.0 < self.discount < 1.0:
            raise ValueError(f"discount={self.discount} is invalid: expected in (0, 1) or None")

    def epsilon(self, steps: int) -> float:
        frac = min(steps / self.epsilon_steps, 1.0)
        return self.epsilon_start + frac * (self.epsilon_end - self.epsilon_start)


@dataclasses.dataclass(frozen=True)
class QResult:
    """What :func:`q_learning` returns: ``Q[s, a]``, the visit counts ``n[s, a]``, the learning
    curve (``[{"steps": env steps, **evaluate(Q)}, ...]``), the env steps taken and the seconds."""

    Q: np.ndarray
    visits: np.ndarray
    curve: list
    steps: int
    seconds: float


def greedy_actions(Q: np.ndarray, states: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """``argmax`` of ``Q[states]`` over the legal actions (``masks``, bool ``(n, A)``); ties go to the
    lowest action index."""
    return np.where(masks, Q[states], -np.inf).argmax(axis=1)


def _legal_max(Q: np.ndarray, states: np.ndarray, masks: np.ndarray) -> np.ndarray:
    return np.where(masks, Q[states], -np.inf).max(axis=1)


def _random_legal(rng: np.random.Generator, masks: np.ndarray) -> np.ndarray:
    """A uniformly random legal action per row (the largest of a uniform key per legal action)."""
    return np.where(masks, rng.random(masks.shape), -1.0).argmax(axis=1)


def q_learning(env, *, steps: int, rng: np.random.Generator, hyper: QLearning = QLearning(),
               evaluate: Callable[[np.ndarray], dict] | None = None, eval_at: Sequence[int] = (),
               on_point: Callable[[dict], None] | None = None,
               stop: Callable[[list], bool] | None = None) -> QResult:
    """Q-learning over every sub-env of the batched ``env`` for ``steps`` env steps (see the module docstring).

    ``env``: a batched env of this suite in next-step autoreset mode (``state_index`` and
    ``info["action_mask"]``); ``rng`` draws the exploration and the env's reset seed;
    ``evaluate(Q) -> dict`` is called before the first update at or past each of ``eval_at``
    (env steps) and at the end, each point passed to ``on_point`` as it is made; ``stop(curve)``,
    asked after each point, ends the training early when it returns True (a run that has converged).
    """
    if env.metadata.get("autoreset_mode") is not AutoresetMode.NEXT_STEP:
        raise ValueError(f"q_learning needs a next-step autoreset env, got {env.metadata.get('autoreset_mode')}")
    if steps < 1:
        raise ValueError(f"steps={steps} is invalid: train for at least one env step")
    n_states, n_actions = env.model.n_states, env.single_action_space.n
    gamma = env.config.discount if hyper.discount is None else hyper.discount
    Q = np.full((n_states, n_actions), float(hyper.initial_q))
    visits = np.zeros((n_states, n_actions), dtype=np.int64)
    _, info = env.reset(seed=int(rng.integers(2**31)))
    s, masks = env.state_index, info["action_mask"].astype(bool)
    fresh = np.ones(env.num_envs, dtype=bool)  # False: this step is the autoreset into the next episode
    todo, curve, done_steps, t0 = sorted(set(int(x) for x in eval_at)), [], 0, time.perf_counter()

    def point():
        p = {"steps": done_steps, **evaluate(Q)}
        curve.append(p)
        if on_point is not None:
            on_point(p)

    while done_steps < steps:
        while evaluate is not None and todo and todo[0] <= done_steps:
            todo = [x for x in todo if x > done_steps]
            point()
        if stop is not None and curve and stop(curve):
            break
        explore = rng.random(env.num_envs) < hyper.epsilon(done_steps)
        a = np.where(explore, _random_legal(rng, masks), greedy_actions(Q, s, masks))
        _, r, term, trunc, info = env.step(a)
        s2, masks2 = env.state_index, info["action_mask"].astype(bool)
        ss, aa = s[fresh], a[fresh]
        target = r[fresh] + gamma * np.where(term[fresh], 0.0, _legal_max(Q, s2[fresh], masks2[fresh]))
        np.add.at(visits, (ss, aa), 1)
        alpha = np.maximum(visits[ss, aa] ** -hyper.alpha_power, hyper.alpha_min)
        np.add.at(Q, (ss, aa), alpha * (target - Q[ss, aa]))
        done_steps += int(fresh.sum())
        fresh = ~(term | trunc)
        s, masks = s2, masks2
    if evaluate is not None and (not curve or curve[-1]["steps"] != done_steps):
        point()
    return QResult(Q=Q, visits=visits, curve=curve, steps=done_steps, seconds=time.perf_counter() - t0)


def batched_runs(env, act: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray], seeds: Sequence[int]) -> list[dict]:
    """One episode per seed, all at once: sub-env ``k`` of ``env`` (``num_envs == len(seeds)``,
    next-step autoreset) from ``reset(seed=seeds[k])``, actions ``act(obs, states, masks)`` for the
    batch.  Returns one record per seed, as :func:`solvers.baselines.evaluate_policy_runs`:
    ``sorted_correctly``, ``sorted_wrongly``, ``time``, ``return``, ``steps``, ``finished``,
    ``collisions_minor``, ``collisions_major``."""
    n = env.num_envs
    if len(seeds) != n:
        raise ValueError(f"batched_runs got {len(seeds)} seeds for {n} sub-envs: give one seed per sub-env")
    obs, info = env.reset(seed=[int(x) for x in seeds])
    ret, steps = np.zeros(n), np.zeros(n, dtype=np.int64)
    live, records = np.ones(n, dtype=bool), [None] * n
    while live.any():
        obs, r, term, trunc, info = env.step(act(obs, env.state_index, info["action_mask"].astype(bool)))
        ret += np.where(live, r, 0.0)
        steps += live
        for k in np.flatnonzero(live & (term | trunc)):
            records[k] = {"sorted_correctly": int(info["sorted_correctly"][k]),
                          "sorted_wrongly": int(info["sorted_wrongly"][k]), "time": float(info["elapsed_time"][k]),
                          "return": float(ret[k]), "steps": int(steps[k]), "finished": bool(term[k]),
                          "collisions_minor": int(info.get("collisions_minor", np.zeros(n, int))[k]),
                          "collisions_major": int(info.get("collisions_major", np.zeros(n, int))[k])}
        live &= ~(term | trunc)
    return records


def steps_to_reach(curve: Sequence[dict], target: dict, *, tolerance: float = 0.0, n_balls: int) -> int | None:
    """Env steps of the first curve point that reaches ``target`` (a summary with ``time_mean`` and
    ``correct_mean`` on the same seeds): every episode finished, mean task time at most
    ``(1 + tolerance)`` times the target's and mean correct sorts at least the target's minus
    ``tolerance * n_balls`` (the criterion of ``benchmarks.rl_baselines``); ``None`` if none does."""
    for p in curve:
        if (p["finished"] == p["episodes"] and p["time_mean"] <= (1 + tolerance) * target["time_mean"]
                and p["correct_mean"] >= target["correct_mean"] - tolerance * n_balls):
            return int(p["steps"])
    return None


def converged(curve: Sequence[dict], target: dict, *, patience: int, tolerance: float, n_balls: int) -> bool:
    """The last ``patience`` curve points all reach ``target`` (:func:`steps_to_reach`): a run that has
    converged there and may stop (``patience`` 0: never)."""
    tail = list(curve[-patience:]) if patience > 0 else []
    return len(tail) == patience > 0 and all(
        steps_to_reach([p], target, tolerance=tolerance, n_balls=n_balls) is not None for p in tail)


def iqm_interval(values: np.ndarray, *, reps: int, seed: int) -> dict[str, list[float]]:
    """rliable's interquartile mean over runs (the rows of ``values``, ``(runs,)`` or ``(runs,
    points)``) with its 95 % stratified-bootstrap interval, per column: ``{"iqm", "low", "high"}``.

    rliable's bootstrap draws its resamples from numpy's global random state and ignores the
    ``random_state`` it is given (``StratifiedBootstrap.update_indices`` calls ``np.random.choice``),
    so the global state is seeded with ``seed`` for the call and put back after it: the same
    values and seed give the same interval, in any process."""
    from rliable import library, metrics

    v = np.asarray(values, dtype=float)
    v = v[:, None] if v.ndim == 1 else v

    def iqm(x):
        return np.array([metrics.aggregate_iqm(x[:, 0, t]) for t in range(x.shape[2])])

    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        point, ci = library.get_interval_estimates({"r": v[:, None, :]}, iqm, reps=reps,
                                                   random_state=np.random.RandomState(seed))
    finally:
        np.random.set_state(saved)
    return {"iqm": point["r"].tolist(), "low": ci["r"][0].tolist(), "high": ci["r"][1].tolist()}
