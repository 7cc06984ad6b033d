"""Tuned RL baselines on the batched envs: an Optuna search over a stated space, then several seeds
of the best configuration with learning curves.

Training runs on ``BallSort-v0`` or the learner's role ``BallSortTeam-v0`` batched
(:func:`batched_vec_env`: ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point",
autoreset_mode="SameStep")`` handed to stable-baselines3 by :class:`solvers.sb3_vector.BatchedVecEnv`),
the baselines of :data:`solvers.baselines.ALGOS` built by :func:`solvers.baselines.build_model`.
Evaluation is deterministic, one episode per fixed seed, all seeds at once in one batched env
(:func:`batched_evaluator`: :func:`solvers.tabular_rl.batched_runs`, whose sub-env ``k`` is the single
env under ``seeds[k]``, bit for bit, so the records are those of :func:`solvers.baselines.evaluate_policy_runs`),
summarised by :func:`solvers.baselines.summarise_runs` and recorded along training by
:class:`solvers.baselines.CurveCallback`.

Observations: the envs' ``MultiDiscrete`` fields, which stable-baselines3 one-hot encodes per field
inside every policy (DQN included: the same input as :class:`sortenv.single_agent.OneHotObservation`);
a learned embedding of a field is a linear layer on its one-hot, which the first layer of the
network already is.

:func:`tune` is the search (:data:`SPACES`): a seeded TPE sampler, a median pruner on the objective
measured along each trial's curve, the study kept in an Optuna journal file so an interrupted search
resumes with the trials still to do; the objective (:func:`objective`) is the mean task time plus
``miss_seconds`` per ball not sorted correctly, on fixed seeds, lower is better.  :func:`train_curve`
trains one configuration for one seed with its learning curve (stopping early once it has converged
on a target, :func:`solvers.tabular_rl.converged`); :func:`solvers.baselines.reference_targets` measures the targets.

Optuna is an optional dependency (the ``bench`` extra), imported when a search starts.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["SPACES", "batched_evaluator", "batched_vec_env", "objective",
           "sample_config", "sb3_hyperparameters", "study_summary", "train_curve", "tune"]

#: the search space of each baseline: ``name: ("log", low, high)`` (log-uniform float) or
#: ``name: ("choice", values)``; ``width``: hidden units of both layers of the policy and value networks
SPACES: dict[str, dict[str, tuple]] = {
    "PPO": {
        "learning_rate": ("log", 1e-4, 3e-3),
        "n_steps": ("choice", (16, 32, 64, 128)),
        "batch_size": ("choice", (256, 512, 1024)),
        "n_epochs": ("choice", (3, 5, 10)),
        "gamma": ("choice", (0.98, 0.99, 0.995, 0.999)),
        "gae_lambda": ("choice", (0.9, 0.95, 0.98)),
        "clip_range": ("choice", (0.1, 0.2, 0.3)),
        "ent_coef": ("log", 1e-4, 0.2),
        "width": ("choice", (64, 128, 256)),
    },
    "DQN": {
        "learning_rate": ("log", 1e-4, 3e-3),
        "batch_size": ("choice", (64, 128, 256)),
        "buffer_size": ("choice", (100_000, 300_000, 1_000_000)),
        "gradient_steps": ("choice", (1, 2, 4)),
        "gamma": ("choice", (0.98, 0.99, 0.995)),
        "target_update_interval": ("choice", (2_000, 10_000, 50_000)),
        "exploration_fraction": ("choice", (0.05, 0.1, 0.2, 0.4)),
        "exploration_final_eps": ("choice", (0.01, 0.05, 0.1)),
        "width": ("choice", (64, 128, 256)),
    },
}
SPACES["MaskablePPO"] = SPACES["PPO"]

#: DQN's fixed choices on the batched env (train_freq: one update round per batched step)
_DQN_FIXED = {"learning_starts": 10_000, "train_freq": 1}


def _optuna():
    try:
        import optuna
    except ImportError as exc:
        raise ImportError("solvers.tuning searches with Optuna, which is not installed: "
                          "pip install 'ballsort[bench]' (or pip install 'optuna>=5.1')") from exc
    return optuna


def _check(algo: str, env_id: str) -> None:
    from solvers.baselines import ALGOS, ENV_IDS

    if algo not in SPACES or algo not in ALGOS:
        raise ValueError(f"algo={algo!r} has no search space: allowed {sorted(SPACES)}")
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id={env_id!r} is invalid: the baselines train on {list(ENV_IDS)}")


# ----------------------------------------------------------------------------- envs and evaluation
def batched_vec_env(env_id: str, num_envs: int, *, seed: int, shared: dict):
    """``env_id`` batched (same-step autoreset) as an SB3 ``VecEnv`` in a ``VecMonitor``; sub-env
    ``i`` is the single env seeded ``seed + i``.  ``shared``: :func:`solvers.baselines.env_kwargs`."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecMonitor

    import sortenv  # noqa: F401 - registers the ids
    from solvers.sb3_vector import BatchedVecEnv

    venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                        autoreset_mode="SameStep", **shared)
    return VecMonitor(BatchedVecEnv(venv, seed=seed))


def batched_evaluator(env_id: str, seeds: Sequence[int], *, shared: dict, masked: bool) -> Callable[[Any], list[dict]]:
    """A function ``model -> records``: one deterministic episode per seed, all in one batched env
    (next-step autoreset, sub-env ``k`` from ``reset(seed=seeds[k])``), with the action masks for
    MaskablePPO; the records of :func:`solvers.baselines.evaluate_policy_runs`."""
    import gymnasium as gym

    import sortenv  # noqa: F401
    from solvers.tabular_rl import batched_runs

    if not len(seeds):
        raise ValueError("batched_evaluator got no seeds: give at least one evaluation seed")
    env = gym.make_vec(env_id, num_envs=len(seeds), vectorization_mode="vector_entry_point", **shared)

    def evaluate(model) -> list[dict]:
        def act(obs, states, masks):
            kw = {"action_masks": masks} if masked else {}
            return model.predict(obs, deterministic=True, **kw)[0]

        return batched_runs(env, act, seeds)

    return evaluate


def objective(point: dict, *, n_balls: int, miss_seconds: float) -> float:
    """What the search minimises: the mean task time (an unfinished episode counts its time at
    truncation) plus ``miss_seconds`` per ball not sorted correctly, on average."""
    return float(point["time_mean"] + miss_seconds * (n_balls - point["correct_mean"]))


# ----------------------------------------------------------------------------- configurations
def sample_config(trial, algo: str) -> dict:
    """The trial's point of :data:`SPACES` ``[algo]``, as a flat JSON-able dict."""
    out = {}
    for name, (kind, *args) in SPACES[algo].items():
        if kind == "log":
            out[name] = trial.suggest_float(name, args[0], args[1], log=True)
        else:
            out[name] = trial.suggest_categorical(name, list(args[0]))
    return out


def sb3_hyperparameters(algo: str, config: dict) -> dict:
    """A point of the space as constructor arguments of the algorithm (``width`` -> ``policy_kwargs``)."""
    config = dict(config)
    width = int(config.pop("width", 64))
    out = config | {"policy_kwargs": {"net_arch": [width, width]}}
    return (_DQN_FIXED | out) if algo == "DQN" else out


# ----------------------------------------------------------------------------- one run
def train_curve(algo: str, env_id: str, *, config: dict, timesteps: int, seed: int, eval_seeds: Sequence[int],
                eval_every: int, task=None, num_envs: int = 64, shared: dict | None = None,
                on_point: Callable[[dict], None] | None = None, stop: Callable[[list[dict]], bool] | None = None) -> dict:
    """Train ``algo`` with the point ``config`` of its space on ``env_id`` batched, ``num_envs``
    sub-envs, for ``timesteps`` env steps (fewer if ``stop(curve)`` says so), seed ``seed``.

    The curve: every ``eval_every`` env steps (and before and after training) the deterministic
    policy is evaluated for one episode per ``eval_seeds`` (:func:`batched_evaluator`); each point is
    ``{"steps", "time_mean", "correct_mean", "finished", "episodes", ...}`` and is passed to ``on_point``
    as it is measured.  ``task``: the :class:`sortenv.task.TaskConfig`; ``shared``:
    :func:`solvers.baselines.env_kwargs` of it, built if ``None``.

    Returns ``{"curve", "steps" (env steps trained), "seconds", "steps_per_second", "model"}``.
    """
    from stable_baselines3.common.callbacks import CallbackList

    from solvers.baselines import ALGOS, CurveCallback, build_model, env_kwargs

    _check(algo, env_id)
    if timesteps < 1 or num_envs < 1 or eval_every < 1:
        raise ValueError(f"timesteps={timesteps}, num_envs={num_envs}, eval_every={eval_every}: each must be >= 1")
    shared = env_kwargs(env_id, task) if shared is None else shared
    masked = ALGOS[algo].masked
    t0 = time.perf_counter()
    venv = batched_vec_env(env_id, num_envs, seed=seed, shared=shared)
    model = build_model(algo, venv, seed=seed, hyperparameters=sb3_hyperparameters(algo, config))
    curve = CurveCallback([], eval_seeds, every=eval_every, masked=masked, on_point=on_point, stop=stop,
                          evaluate=batched_evaluator(env_id, eval_seeds, shared=shared, masked=masked))
    model.learn(total_timesteps=int(timesteps), callback=CallbackList([curve]), progress_bar=False)
    venv.close()
    seconds = time.perf_counter() - t0
    return {"curve": curve.curve, "steps": int(model.num_timesteps), "seconds": seconds,
            "steps_per_second": model.num_timesteps / max(seconds, 1e-9), "model": model}


# ----------------------------------------------------------------------------- the search
def _open_study(optuna, storage_path: Path, name: str, seed: int, done: int, startup: int, warmup: int):
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    storage = JournalStorage(JournalFileBackend(str(storage_path)))
    # the sampler is seeded by the count of finished trials: the next trial's point depends only on the
    # seed and the finished history, so a resumed search suggests what the uninterrupted one would have
    sampler = optuna.samplers.TPESampler(seed=seed + done, n_startup_trials=startup)
    pruner = optuna.pruners.MedianPruner(n_startup_trials=startup, n_warmup_steps=warmup)
    return optuna.create_study(storage=storage, study_name=name, sampler=sampler, pruner=pruner,
                               direction="minimize", load_if_exists=True)


def _finished(optuna, study) -> list:
    states = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    return [t for t in study.get_trials(deepcopy=False) if t.state in states]


def _fail_interrupted(optuna, study, log) -> None:
    """Trials left running by an interrupted search are marked failed (TPE ignores them) and run again."""
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        log(f"  trial {t.number} was interrupted: marked failed, its slot runs again")
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)


def tune(algo: str, env_id: str, *, storage: str | Path, n_trials: int, timesteps: int, search_seeds: Sequence[int],
         seed: int = 0, train_seed: int = 1000, task=None, num_envs: int = 64, eval_points: int = 5,
         miss_seconds: float = 20.0, startup_trials: int = 4, warmup_fraction: float = 0.4,
         study_name: str | None = None, log: Callable[[str], None] = print) -> dict:
    """An Optuna search of :data:`SPACES` ``[algo]`` on ``env_id`` (minimising :func:`objective`).

    ``n_trials`` trials (finished or pruned; a resumed search counts those already in ``storage``,
    an Optuna journal file) of ``timesteps`` env steps each, all with training seed ``train_seed``
    (the trials differ by their hyperparameters only); each trial's curve has ``eval_points`` points
    on ``search_seeds``, and the objective of its last point is its value.  Sampler: TPE seeded by
    ``seed`` (plus the count of finished trials), random for the first ``startup_trials``; pruner:
    the median rule from ``startup_trials`` trials on, after ``warmup_fraction`` of the steps.
    The whole search repeats exactly under the same arguments (SB3 runs are seeded, one thread).
    ``study_name``: the study in ``storage`` (default ``"<env_id>/<algo>"``; a name per settings keeps
    searches made with other settings apart).

    Returns :func:`study_summary`.
    """
    optuna = _optuna()
    _check(algo, env_id)
    if n_trials < 1 or timesteps < 1 or eval_points < 1:
        raise ValueError(f"n_trials={n_trials}, timesteps={timesteps}, eval_points={eval_points}: each must be >= 1")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    from solvers.baselines import env_kwargs

    shared = env_kwargs(env_id, task)
    n_balls = int(shared["model"].config.n_balls)
    name, path = study_name or f"{env_id}/{algo}", Path(storage)
    path.parent.mkdir(parents=True, exist_ok=True)
    warmup = int(warmup_fraction * timesteps)
    study = _open_study(optuna, path, name, seed, 0, startup_trials, warmup)
    _fail_interrupted(optuna, study, log)
    while (done := len(_finished(optuna, study))) < n_trials:
        study = _open_study(optuna, path, name, seed, done, startup_trials, warmup)
        trial = study.ask()
        config = sample_config(trial, algo)
        value, state = _run_trial(optuna, trial, algo, env_id, config, timesteps=timesteps, seed=train_seed,
                                  seeds=search_seeds, shared=shared, num_envs=num_envs, points=eval_points,
                                  score=lambda p: objective(p, n_balls=n_balls, miss_seconds=miss_seconds))
        study.tell(trial, value, state=state)
        log(f"  {name} trial {trial.number} ({done + 1}/{n_trials}): {state.name.lower()}, objective "
            f"{'-' if value is None else f'{value:.1f}'}, {trial.user_attrs.get('steps', 0):,} steps, {config}")
    return study_summary(study, algo)


def _run_trial(optuna, trial, algo, env_id, config, *, timesteps, seed, seeds, shared, num_envs, points, score):
    """Train the trial's configuration, reporting the objective at every curve point (pruned if the
    pruner says so); returns ``(value or None, state)``."""
    t0 = time.perf_counter()

    def on_point(p):
        v = score(p)
        trial.set_user_attr("steps", int(p["steps"]))
        trial.set_user_attr("curve", trial.user_attrs.get("curve", []) + [{**p, "objective": v}])
        trial.set_user_attr("seconds", time.perf_counter() - t0)
        if p["steps"] > 0:
            trial.report(v, int(p["steps"]))
            if p["steps"] < timesteps and trial.should_prune():  # at the last point the trial is complete anyway
                raise optuna.TrialPruned()

    try:
        res = train_curve(algo, env_id, config=config, timesteps=timesteps, seed=seed, eval_seeds=seeds,
                          eval_every=max(1, timesteps // points), shared=shared, num_envs=num_envs, on_point=on_point)
    except optuna.TrialPruned:
        return None, optuna.trial.TrialState.PRUNED
    return score(res["curve"][-1]), optuna.trial.TrialState.COMPLETE


def study_summary(study, algo: str) -> dict:
    """The search as JSON: every finished trial (point, state, value, env steps trained, seconds,
    curve), the best complete trial, and the search budget actually spent (env steps and seconds)."""
    optuna = _optuna()
    trials = []
    for t in _finished(optuna, study):
        trials.append({"number": t.number, "state": t.state.name, "config": dict(t.params), "value": t.value,
                       "steps": int(t.user_attrs.get("steps", 0)), "seconds": float(t.user_attrs.get("seconds", 0.0)),
                       "curve": t.user_attrs.get("curve", [])})
    complete = [t for t in trials if t["state"] == "COMPLETE"]
    best = min(complete, key=lambda t: t["value"]) if complete else None
    return {"algo": algo, "space": {k: list(v) for k, v in SPACES[algo].items()}, "trials": trials, "best": best,
            "n_complete": len(complete), "n_pruned": len(trials) - len(complete),
            "search_steps": sum(t["steps"] for t in trials), "search_seconds": sum(t["seconds"] for t in trials)}


# ----------------------------------------------------------------------------- targets
