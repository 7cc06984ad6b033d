"""RL baselines from stable-baselines3 and sb3-contrib: PPO, DQN and MaskablePPO on
``BallSort-v0`` (one robot, true reward) and ``BallSortTeam-v0`` (the learner's role, the true
expert inside, team reward).

These are the "learn from reward by trial and error" counterpart of the reference agents
(IRL from one demonstration + the BA-Dec-MDP best response): no RL is written here, only the
set-up (:data:`ALGOS`), training with seeds and vectorised envs (:func:`train`), saving and
loading (:func:`load`), learning curves (:class:`CurveCallback`) and evaluation of a trained
model or of any ``act(observation)`` agent on fixed seeds (:func:`evaluate_policy_runs`,
:func:`evaluate_agent_runs`).

Observations: PPO and MaskablePPO read the envs' ``MultiDiscrete`` observations directly
(stable-baselines3 one-hot encodes each field inside the policy); DQN gets the same encoding
made explicit by :class:`sortenv.single_agent.OneHotObservation` (a float32 ``Box``).
MaskablePPO reads the legal actions from the envs' ``action_masks()`` (``info["action_mask"]``).

Saved models are stable-baselines3 zip files (``model.save``); they contain pickled Python
objects (``Algo.load`` unpickles them), so load only files you made yourself.

Every run is seeded (``seed`` seeds the algorithm, PyTorch and the vectorised envs, env ``i``
with ``seed + i``); TensorBoard is off (``tensorboard_log=None``) and ``verbose=0``.  With small networks on few
cores, ``torch.set_num_threads(1)`` is much faster than PyTorch's default (the benchmark's
workers set it); :func:`train` leaves the process's setting alone.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

__all__ = ["ALGOS", "ENV_IDS", "AlgoSpec", "CurveCallback", "TqdmCallback", "build_model", "evaluate_agent_runs",
           "env_kwargs", "evaluate_policy_runs", "load", "make_env", "make_vec", "reference_targets", "save_model",
           "summarise_runs", "train"]

#: the envs the baselines train on
ENV_IDS = ("BallSort-v0", "BallSortTeam-v0")


@dataclasses.dataclass(frozen=True)
class AlgoSpec:
    """How one baseline is set up: the class (by import path, resolved lazily), its
    constructor arguments, whether it reads the one-hot observation and the action mask."""

    path: str
    """``module:Class`` of the stable-baselines3 / sb3-contrib algorithm."""
    kwargs: dict
    """Constructor arguments (hyperparameters) besides env, seed, verbose and tensorboard_log."""
    onehot: bool = False
    """Wrap the env in :class:`sortenv.single_agent.OneHotObservation`."""
    masked: bool = False
    """The algorithm takes action masks (MaskablePPO)."""
    n_envs: int = 4
    """Copies of the env in the ``DummyVecEnv``."""

    @property
    def cls(self):
        import importlib

        module, name = self.path.split(":")
        return getattr(importlib.import_module(module), name)


_NET = {"net_arch": [64, 64]}
_PPO = {"policy": "MlpPolicy", "n_steps": 256, "batch_size": 256, "n_epochs": 5, "learning_rate": 3e-4,
        "gamma": 0.99, "gae_lambda": 0.95, "ent_coef": 0.01, "policy_kwargs": _NET}

#: the baselines, by name (hyperparameters: SB3 defaults scaled to this task's short budgets)
ALGOS: dict[str, AlgoSpec] = {
    "PPO": AlgoSpec("stable_baselines3:PPO", _PPO),
    "MaskablePPO": AlgoSpec("sb3_contrib:MaskablePPO", _PPO, masked=True),
    "DQN": AlgoSpec("stable_baselines3:DQN", {
        "policy": "MlpPolicy", "learning_rate": 5e-4, "buffer_size": 50_000, "learning_starts": 1_000,
        "batch_size": 64, "gamma": 0.99, "train_freq": 1, "gradient_steps": 1, "target_update_interval": 1_000,
        "exploration_fraction": 0.3, "exploration_final_eps": 0.05, "policy_kwargs": _NET}, onehot=True),
}


def _spec(algo: str) -> AlgoSpec:
    if algo not in ALGOS:
        raise ValueError(f"algo={algo!r} is unknown: allowed {sorted(ALGOS)}")
    return ALGOS[algo]


def _check_env_id(env_id: str) -> None:
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id={env_id!r} is invalid: the baselines train on {list(ENV_IDS)}")


def env_kwargs(env_id: str, config=None) -> dict:
    """``gymnasium.make`` arguments that let every copy of ``env_id`` share what is costly to
    build: the tabular model it samples from and, for ``BallSortTeam-v0``, the true expert."""
    _check_env_id(env_id)
    kw: dict[str, Any] = {} if config is None else {"config": config}
    if env_id == "BallSort-v0":
        from sortenv.tabular import SoloModel

        kw["model"] = SoloModel(config)
    else:
        from solvers.agents import ExpertAgent
        from sortenv.team import TeamModel

        kw["model"] = TeamModel(config)
        kw["expert"] = ExpertAgent(config)
    return kw


def _wrapper(onehot: bool, masked: bool):
    from sortenv.single_agent import ActionMaskFromInfo, OneHotObservation

    def wrap(env):
        if masked:
            try:
                env.get_wrapper_attr("action_masks")
            except AttributeError:
                env = ActionMaskFromInfo(env)
        return OneHotObservation(env) if onehot else env

    return wrap


def make_env(env_id: str, *, config=None, onehot: bool = False, masked: bool = False, shared: dict | None = None):
    """One env through ``gymnasium.make``: one-hot observation if ``onehot``; ``action_masks()``
    guaranteed if ``masked``; ``shared``: :func:`env_kwargs` already built (else built here)."""
    import gymnasium as gym

    import sortenv  # noqa: F401 - registers the suite's ids

    _check_env_id(env_id)
    env = gym.make(env_id, **(shared if shared is not None else env_kwargs(env_id, config)))
    return _wrapper(onehot, masked)(env)


def make_vec(env_id: str, n_envs: int, *, seed: int, config=None, onehot: bool = False, masked: bool = False,
             shared: dict | None = None):
    """A ``DummyVecEnv`` of ``n_envs`` monitored copies (SB3's ``make_vec_env``), copy ``i``
    seeded ``seed + i``; the other arguments as in :func:`make_env`."""
    from stable_baselines3.common.env_util import make_vec_env

    import sortenv  # noqa: F401

    _check_env_id(env_id)
    return make_vec_env(env_id, n_envs=n_envs, seed=seed,
                        env_kwargs=shared if shared is not None else env_kwargs(env_id, config),
                        wrapper_class=_wrapper(onehot, masked))


# ----------------------------------------------------------------------------- evaluation
def _record(info: dict, ret: float, steps: int, finished: bool) -> dict:
    return {"sorted_correctly": int(info["sorted_correctly"]), "sorted_wrongly": int(info["sorted_wrongly"]),
            "time": float(info["elapsed_time"]), "return": float(ret), "steps": int(steps), "finished": bool(finished),
            "collisions_minor": int(info.get("collisions_minor", 0)),
            "collisions_major": int(info.get("collisions_major", 0))}


def _masks(env) -> np.ndarray:
    return np.asarray(env.get_wrapper_attr("action_masks")(), dtype=bool)


def evaluate_policy_runs(model, envs: Sequence, seeds: Sequence[int], *, masked: bool = False,
                         deterministic: bool = True) -> list[dict]:
    """Run a stable-baselines3 ``model`` for one episode per seed, ``len(envs)`` episodes at a time in lockstep.

    ``envs``: plain (not vectorised) envs of the kind the model was trained on; the episode of
    ``seeds[k]`` runs in ``envs[k % len(envs)]`` from ``reset(seed=seeds[k])``.  Actions are
    ``model.predict(obs, deterministic=deterministic)``, one batch per step (with the action
    masks for MaskablePPO).  Returns one record per seed: ``sorted_correctly``,
    ``sorted_wrongly``, ``time`` (``info["elapsed_time"]``, seconds), ``return`` (sum of
    rewards), ``steps``, ``finished`` (terminated, not truncated), collision counts.
    """
    if not len(envs):
        raise ValueError(f"evaluate_policy_runs got no env for {len(seeds)} seeds: give at least one env")
    out: list[dict] = []
    for start in range(0, len(seeds), len(envs)):
        out += _lockstep(model, envs, seeds[start:start + len(envs)], masked, deterministic)
    return out


def _lockstep(model, envs, seeds, masked, deterministic) -> list[dict]:
    n = len(seeds)
    obs, infos = zip(*(envs[k].reset(seed=int(seeds[k])) for k in range(n)))
    obs, infos = list(obs), list(infos)
    ret, steps = np.zeros(n), np.zeros(n, dtype=int)
    out: list[dict | None] = [None] * n
    live = list(range(n))
    while live:
        batch = np.stack([obs[k] for k in live])
        kw = {"action_masks": np.stack([_masks(envs[k]) for k in live])} if masked else {}
        actions, _ = model.predict(batch, deterministic=deterministic, **kw)
        still = []
        for k, a in zip(live, actions):
            obs[k], r, term, trunc, infos[k] = envs[k].step(int(a))
            ret[k] += r
            steps[k] += 1
            if term or trunc:
                out[k] = _record(infos[k], ret[k], steps[k], term)
            else:
                still.append(k)
        live = still
    return out  # type: ignore[return-value]


def evaluate_agent_runs(env, agent, seeds: Sequence[int]) -> list[dict]:
    """The records of :func:`evaluate_policy_runs` for any agent with ``act(observation)``
    (the reference agents), one episode per seed in the single-agent ``env``."""
    out = []
    for seed in seeds:
        obs, info = env.reset(seed=int(seed))
        ret, steps, term, trunc = 0.0, 0, False, False
        while not (term or trunc):
            obs, r, term, trunc, info = env.step(agent.act(obs))
            ret += r
            steps += 1
        out.append(_record(info, ret, steps, term))
    return out


def summarise_runs(records: Sequence[dict]) -> dict:
    """Means (and the task time's standard deviation) over evaluation records."""
    t = np.array([r["time"] for r in records], dtype=float)
    return {"time_mean": float(t.mean()), "time_std": float(t.std(ddof=1)) if len(t) > 1 else 0.0,
            "correct_mean": float(np.mean([r["sorted_correctly"] for r in records])),
            "wrong_mean": float(np.mean([r["sorted_wrongly"] for r in records])),
            "return_mean": float(np.mean([r["return"] for r in records])),
            "finished": int(sum(r["finished"] for r in records)), "episodes": len(records),
            "collisions_major": int(sum(r["collisions_major"] for r in records))}


def reference_targets(task, seeds: Sequence[int], env_ids: Sequence[str], *, plan_seed: int = 0,
                      learning_episodes: int = 1000, log: Callable[[str], None] = print) -> dict:
    """The targets on ``seeds``: on ``BallSort-v0`` the true expert alone (it plans on the true model:
    0 env steps); on ``BallSortTeam-v0`` the best response of the main job's plan
    (:func:`solvers.method.plan`: one demonstration, IRL, ``learning_episodes`` of interaction
    learning; its env steps are those it consumed).  ``{env_id: {"name", "env_steps", **summarise_runs}}``."""
    from solvers.agents import ExpertAgent
    from solvers.envs import LearnerRoleEnv
    from solvers.method import plan
    from solvers.tabular_rl import batched_runs
    from solvers.worlds import DiscreteWorld, build_agents
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel
    from sortenv.vector import BallSortVectorEnv

    for env_id in env_ids:
        _check_env_id(env_id)
    solo = SoloModel(task)
    expert = ExpertAgent(solo)
    out = {}
    if "BallSort-v0" in env_ids:
        runs = batched_runs(BallSortVectorEnv(len(seeds), task, model=solo), lambda o, s, m: expert.act_many(o), seeds)
        out["BallSort-v0"] = {"name": "expert (true reward)", "env_steps": 0, **summarise_runs(runs)}
    if "BallSortTeam-v0" in env_ids:
        team = TeamModel(task)
        p = plan(DiscreteWorld(task), seed=plan_seed, episodes=learning_episodes, log=log)
        br = build_agents(p, team, solo, names=("team",))["team"][1]
        steps = int(p.info["demo_steps"]) + int(p.info["learning_steps"]["random"])
        runs = evaluate_agent_runs(LearnerRoleEnv(task, model=team, expert=expert), br, seeds)
        out["BallSortTeam-v0"] = {"name": "best response (IRL + BA-Dec-MDP)", "env_steps": steps, **summarise_runs(runs)}
    return out


# ----------------------------------------------------------------------------- callbacks
class CurveCallback(BaseCallback):
    """Evaluates the model being trained every ``every`` env steps (and at step 0 and at the
    end) on fixed seeds: the learning curve, a list of ``{"steps": ..., **summarise_runs}``.

    ``evaluate``: a function ``model -> records`` (as :func:`evaluate_policy_runs` returns) that
    replaces the lockstep episodes in ``envs`` (e.g. one batched env, :func:`solvers.tuning.batched_evaluator`);
    ``stop``: a function of the curve so far, ending training when it returns true (a converged run)."""

    def __init__(self, envs: Sequence, seeds: Sequence[int], *, every: int, masked: bool = False,
                 on_point: Callable[[dict], None] | None = None,
                 evaluate: Callable[[Any], list[dict]] | None = None, stop: Callable[[list[dict]], bool] | None = None):
        super().__init__(verbose=0)
        if every < 1:
            raise ValueError(f"every={every} is invalid: evaluate every >= 1 env steps")
        self.envs, self.seeds, self.every, self.masked = envs, list(seeds), int(every), masked
        self.on_point, self.evaluate, self.stop = on_point, evaluate, stop
        self.curve: list[dict] = []
        self._next = 0

    def _evaluate(self) -> None:
        if self.evaluate is not None:
            recs = self.evaluate(self.model)
        else:
            recs = evaluate_policy_runs(self.model, self.envs, self.seeds, masked=self.masked)
        point = {"steps": int(self.num_timesteps), **summarise_runs(recs)}
        self.curve.append(point)
        if self.on_point is not None:
            self.on_point(point)

    def _on_training_start(self) -> None:
        if self.num_timesteps >= self._next:
            self._evaluate()
            self._next = self.num_timesteps + self.every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._evaluate()
            self._next += self.every * max(1, (self.num_timesteps - self._next) // self.every + 1)
            if self.stop is not None and self.stop(self.curve):
                return False
        return True

    def _on_training_end(self) -> None:
        if not self.curve or self.curve[-1]["steps"] != self.num_timesteps:
            self._evaluate()


class TqdmCallback(BaseCallback):
    """A progress bar over env steps with tqdm (SB3's own ``progress_bar=True`` also needs rich),
    or, with ``report``, a function called with the env steps done since its last call."""

    def __init__(self, total: int, *, desc: str = "", report: Callable[[int], None] | None = None,
                 every: int = 1_000):
        super().__init__(verbose=0)
        self.total, self.desc, self.report, self.every = int(total), desc, report, int(every)
        self._bar = None
        self._last = 0

    def _on_training_start(self) -> None:
        self._last = self.num_timesteps
        if self.report is None:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=self.desc, unit="step", dynamic_ncols=True)

    def _flush(self) -> None:
        d = self.num_timesteps - self._last
        if d <= 0:
            return
        self._last = self.num_timesteps
        if self._bar is not None:
            self._bar.update(d)
        elif self.report is not None:
            self.report(d)

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last >= self.every:
            self._flush()
        return True

    def _on_training_end(self) -> None:
        self._flush()
        if self._bar is not None:
            self._bar.close()


# ----------------------------------------------------------------------------- train / load
def build_model(algo: str, venv, *, seed: int, hyperparameters: dict | None = None):
    """The baseline ``algo`` on the SB3 ``VecEnv`` ``venv``: :attr:`AlgoSpec.kwargs` updated by
    ``hyperparameters``, seeded, on the CPU, silent, without TensorBoard."""
    spec = _spec(algo)
    kwargs = dict(spec.kwargs) | dict(hyperparameters or {})
    policy = kwargs.pop("policy")
    return spec.cls(policy, venv, seed=seed, verbose=0, tensorboard_log=None, device="cpu", **kwargs)


def train(algo: str, env_id: str, *, timesteps: int, seed: int, path: str | os.PathLike | None = None,
          config=None, n_envs: int | None = None, eval_seeds: Sequence[int] = (), eval_every: int = 0,
          progress: bool | Callable[[int], None] = False, hyperparameters: dict | None = None,
          on_point: Callable[[dict], None] | None = None, eval_envs: int = 5) -> dict:
    """Train one baseline; save it with ``model.save(path)`` if ``path`` is given.

    Args:
        algo: a key of :data:`ALGOS`.
        env_id: ``"BallSort-v0"`` or ``"BallSortTeam-v0"``.
        timesteps: env steps of training (summed over the vectorised copies).
        seed: seeds the algorithm, PyTorch and the envs (env copy ``i`` with ``seed + i``).
        path: where to save the model (``.zip``); ``None``: not saved.
        config: the task (:class:`sortenv.task.TaskConfig`), default configuration if ``None``.
        n_envs: copies of the env (default :attr:`AlgoSpec.n_envs`).
        eval_seeds, eval_every: the learning curve: every ``eval_every`` env steps the model is
            evaluated deterministically for one episode per seed (no curve if either is empty/0).
        progress: ``True`` for a tqdm bar, or a function receiving env-step increments.
        hyperparameters: overrides of :attr:`AlgoSpec.kwargs`.
        on_point: called with every curve point as it is measured.
        eval_envs: envs the curve's episodes run in, that many at a time in lockstep.

    Returns ``{"model": the trained model, "curve": [...], "path": saved path or None,
    "seconds": wall time, "eval_envs": the curve's evaluation envs, for reuse}``.
    """
    import time

    spec = _spec(algo)
    _check_env_id(env_id)
    if timesteps < 1:
        raise ValueError(f"timesteps={timesteps} is invalid: train for at least one env step")
    t0 = time.perf_counter()
    shared = env_kwargs(env_id, config)
    venv = make_vec(env_id, n_envs or spec.n_envs, seed=seed, onehot=spec.onehot, masked=spec.masked, shared=shared)
    model = build_model(algo, venv, seed=seed, hyperparameters=hyperparameters)
    callbacks = []
    curve_cb = None
    if len(eval_seeds) and eval_every:
        # a few envs in lockstep: building an env costs more than batching more episodes saves
        envs = [make_env(env_id, onehot=spec.onehot, masked=spec.masked, shared=shared)
                for _ in range(min(len(eval_seeds), eval_envs))]
        curve_cb = CurveCallback(envs, eval_seeds, every=eval_every, masked=spec.masked, on_point=on_point)
        callbacks.append(curve_cb)
    if progress:
        callbacks.append(TqdmCallback(timesteps, desc=f"{algo} {env_id} seed {seed}",
                                      report=None if progress is True else progress))
    model.learn(total_timesteps=int(timesteps), callback=CallbackList(callbacks), progress_bar=False)
    saved = save_model(model, path) if path is not None else None
    venv.close()
    return {"model": model, "curve": curve_cb.curve if curve_cb else [], "path": saved,
            "seconds": time.perf_counter() - t0, "eval_envs": curve_cb.envs if curve_cb else []}


def save_model(model, path: str | os.PathLike) -> Path:
    """``model.save`` to ``path`` atomically: written beside it, then renamed, so a model file is never
    half-written (an interrupted run leaves the old file or none, and a resumed run can trust what it finds)."""
    saved = Path(path)
    saved.parent.mkdir(parents=True, exist_ok=True)
    tmp = saved.with_name(saved.stem + ".partial.zip")
    model.save(tmp)
    os.replace(tmp, saved)
    return saved


def load(algo: str, path: str | os.PathLike, env=None):
    """``Algo.load(path)`` on the CPU.  The zip holds pickled objects: load only your own files."""
    return _spec(algo).cls.load(path, env=env, device="cpu")
