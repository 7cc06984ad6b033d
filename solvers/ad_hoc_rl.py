"""RL baselines for ad hoc teamwork: the learner's role learned from reward beside the training teammates.

The reference learner of :mod:`solvers.ad_hoc` watches each teammate once and plans; these baselines
instead learn one policy for the learner's role by trial and error (PPO or MaskablePPO of
:mod:`solvers.baselines`) beside the teammates of the *training* split of :data:`solvers.teammates.TEAMMATES`,
and are then met with every teammate, the held-out ones included, with no further learning: the
ad hoc test of a policy that has never seen those teammates.

:class:`PopulationRoleEnv` is ``BallSortTeam-v0`` (:class:`solvers.envs.LearnerRoleEnv`) over a population:
at every reset it draws one teammate uniformly, and the episode is the two-robot discrete env of that
teammate's own task (its weights, so the team reward is the one of its preferences; its slip; its table)
with that teammate inside acting by its own policy, habit included (:func:`solvers.ad_hoc.teammate_agent`).
An episode ends at the teammate's goal (:func:`solvers.ad_hoc.team_goal`, the state where the ad hoc
runs end) or when the env ends.  One policy serves every teammate only if they share the observation
and action spaces: :func:`space_gap` says why a teammate does not (all seven do at any table size: the
long table of ``one_end`` has the compact table's fields, only their dynamics differ).  The observation
does not name the teammate, and the policy (an MLP of the current observation) keeps no memory: it must
serve every training teammate from the joint state alone.

:func:`trained_model` trains (or reads back, by a key of everything the model depends on) and saves the
model atomically; :func:`rl_trials` evaluates the *reloaded* file deterministically with the ad hoc
benchmark's runner and scoring (:func:`solvers.ad_hoc.run_to_goal`) on its trial seeds.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import gymnasium as gym
import numpy as np

from solvers.teammates import Teammate, teammates
from sortenv.task import TaskConfig

__all__ = ["RL_ALGOS", "PolicyLearner", "PopulationRoleEnv", "agent_name", "member", "rl_key", "rl_trials",
           "space_gap", "train_population", "trained_model"]

#: the baselines the ad hoc benchmark trains (no one-hot observation: the policy reads the env's fields)
RL_ALGOS = ("PPO", "MaskablePPO")


def agent_name(algo: str) -> str:
    """The agent's name in the ad hoc records and tables."""
    return f"rl_{algo}"


def member(mate: Teammate, base: TaskConfig) -> dict:
    """What one teammate's episodes need: its task's team model, a two-robot env over it (for one runner at a
    time: :class:`PopulationRoleEnv` makes its own), the teammate acting there by its own policy (habit
    included; stateless, so shared by every env) and its goal states."""
    from solvers.ad_hoc import team_goal, teammate_agent
    from sortenv.discrete_team_v0 import parallel_env
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel

    tc = mate.config(base)
    team = TeamModel(tc)
    return {"name": mate.name, "team": team, "env": parallel_env(tc, model=team),
            "agent": teammate_agent(mate, team, SoloModel(tc)), "goal": team_goal(team)}


def space_gap(ref: dict, other: dict) -> str | None:
    """Why a policy trained in ``ref``'s env cannot be run in ``other``'s (``None``: it can): a different
    observation or action space, or the same shapes over different fields (a field's meaning)."""
    a, b = ref["env"], other["env"]
    if a.observation_space("learner") != b.observation_space("learner"):
        return (f"teammate {other['name']!r}'s observation space {b.observation_space('learner')} is not the "
                f"training teammates' {a.observation_space('learner')}")
    if a.action_space("learner") != b.action_space("learner") or ref["team"].task.actions != other["team"].task.actions:
        return f"teammate {other['name']!r}'s actions {other['team'].task.actions} are not the training teammates'"
    if ref["team"].codec.names != other["team"].codec.names:
        return f"teammate {other['name']!r}'s observation fields {other['team'].codec.names} are not the training ones"
    return None


class PopulationRoleEnv(gym.Env):
    """The learner's role beside a teammate drawn from ``members`` (:func:`member`) at every reset.

    Observation, action space, ``info`` and ``action_masks()`` are ``BallSortTeam-v0``'s; ``info["teammate"]``
    names the teammate of the episode (for bookkeeping, not in the observation).  The draw and each episode's
    env seed come from the env's own generator, so a seeded env repeats its episodes exactly."""

    metadata = {"render_modes": []}

    def __init__(self, members: Sequence[dict]):
        from sortenv.single_agent import SingleAgentView

        if not members:
            raise ValueError("PopulationRoleEnv needs at least one teammate")
        gaps = [g for m in members[1:] if (g := space_gap(members[0], m))]
        if gaps:
            raise ValueError("one policy cannot serve these teammates: " + "; ".join(gaps))
        from sortenv.discrete_team_v0 import parallel_env

        self.members = list(members)  # each copy steps its own envs (an env's episode is its state), sharing the models
        self.views = [SingleAgentView(parallel_env(m["team"].config, model=m["team"]), "learner", {"expert": m["agent"]})
                      for m in self.members]
        self.observation_space = self.views[0].observation_space
        self.action_space = self.views[0].action_space
        self._k = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._k = int(self.np_random.integers(len(self.views)))
        obs, info = self.views[self._k].reset(seed=int(self.np_random.integers(2**31)), options=options)
        return obs, info | {"teammate": self.members[self._k]["name"]}

    def step(self, action):
        obs, r, term, trunc, info = self.views[self._k].step(action)
        term = term or bool(self.members[self._k]["goal"][info["state"]])
        return obs, r, term, trunc, info | {"teammate": self.members[self._k]["name"]}

    def action_masks(self) -> np.ndarray:
        return self.views[self._k].action_masks()


class PolicyLearner:
    """A trained stable-baselines3 model as the learner of :func:`solvers.ad_hoc.run_to_goal`: deterministic
    ``predict`` of the learner's observation, with the legal actions of its joint state for a masked model
    (``TeamModel.action_masks``, what the env's ``info["action_mask"]`` gives)."""

    def __init__(self, model, team, *, masked: bool):
        self.model, self.team, self.masked = model, team, masked

    def act(self, observation) -> int:
        obs = np.asarray(observation)
        kw = {}
        if self.masked:
            s = int(self.team.codec.encode(*obs[self.team.swap_roles]))
            kw["action_masks"] = self.team.action_masks[1, s]
        a, _ = self.model.predict(obs, deterministic=True, **kw)
        return int(a)


def train_population(algo: str, members: Sequence[dict], *, timesteps: int, seed: int, path: Path,
                     n_envs: int | None = None, progress: Callable[[int], None] | None = None) -> dict:
    """Train ``algo`` in ``n_envs`` copies of :class:`PopulationRoleEnv` (copy ``i`` seeded ``seed + i``) and save
    it to ``path`` atomically (:func:`solvers.baselines.save_model`).  One PyTorch thread while training (small
    networks on a shared machine: several times faster than threads fighting), restored after."""
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.env_util import make_vec_env

    from solvers.baselines import ALGOS, TqdmCallback, build_model, save_model

    if algo not in RL_ALGOS:
        raise ValueError(f"algo={algo!r} is invalid for the ad hoc RL baselines: allowed {list(RL_ALGOS)}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    try:
        venv = make_vec_env(lambda: PopulationRoleEnv(members), n_envs=n_envs or ALGOS[algo].n_envs, seed=seed)
        model = build_model(algo, venv, seed=seed)
        cbs = [TqdmCallback(timesteps, report=progress, every=5_000)] if progress else []
        model.learn(total_timesteps=int(timesteps), callback=CallbackList(cbs), progress_bar=False)
        save_model(model, path)
        venv.close()
    finally:
        torch.set_num_threads(threads)
    return {"timesteps": int(model.num_timesteps), "train_seconds": time.perf_counter() - t0}


def rl_key(cfg, algo: str) -> str:
    """A hash of what a trained model depends on: the algorithm and its hyperparameters, the budget and seed,
    the table, and the training teammates' definitions (a changed teammate retrains)."""
    import dataclasses

    from solvers.baselines import ALGOS

    mates = [{"name": m.name, "config": repr(m.config(TaskConfig(n_balls=cfg.n_balls))), "habit": m.habit}
             for m in teammates("train")]
    d = {"algo": algo, "spec": dataclasses.asdict(ALGOS[algo]), "budget": cfg.rl_budget, "seed": cfg.rl_seed,
         "n_balls": cfg.n_balls, "mates": mates, "format": 1}
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def trained_model(cfg, algo: str, out: Path, log=print) -> tuple[object, dict]:
    """``(model, record)``: the model of ``algo`` trained beside the training teammates, read back from
    ``out/rl/<algo>_seed<seed>.zip`` when its record has this key (unless ``cfg.fresh``), else trained and saved
    now; either way the model is loaded from the file (``Algo.load``), so what is evaluated is what was saved."""
    from solvers.baselines import load
    from sortenv._io import ArtifactError, read_json, write_json_atomic

    stem = out / "rl" / f"{algo}_seed{cfg.rl_seed}"
    zip_, rec_path, key = stem.with_suffix(".zip"), stem.with_suffix(".json"), rl_key(cfg, algo)
    rec = None
    if rec_path.is_file() and zip_.is_file() and not cfg.fresh:
        try:
            rec = read_json(rec_path, what="RL baseline's training record")
        except ArtifactError as exc:
            log(f"  {algo}: {exc}: training again")
        rec = rec if rec is not None and rec.get("key") == key else None
    if rec is None:
        names = [m.name for m in teammates("train")]
        log(f"  {algo}: training {cfg.rl_budget:,} env steps beside the training teammates {names}")
        members = [member(m, TaskConfig(n_balls=cfg.n_balls)) for m in teammates("train")]
        done = [0]

        def report(d):
            done[0] += d
            if done[0] % max(cfg.rl_budget // 10, 1) < d:
                log(f"    {algo}: {done[0]:,} / {cfg.rl_budget:,} env steps")

        rec = {"key": key, "algo": algo, "seed": cfg.rl_seed, "budget": cfg.rl_budget, "trained_on": names,
               "model": str(zip_.relative_to(out))}
        rec |= train_population(algo, members, timesteps=cfg.rl_budget, seed=cfg.rl_seed, path=zip_, progress=report)
        write_json_atomic(rec_path, rec)
        log(f"  {algo}: trained in {rec['train_seconds']:.0f} s, saved {zip_}")
    return load(algo, zip_), rec


def rl_trials(mate: Teammate, models: dict, cfg, done: dict, on_done, ref: dict | None = None) -> dict:
    """Every run of each trained model (``{algo: model}``) beside ``mate`` not in ``done`` (``{(agent, trial):
    record}``), on the ad hoc trial seeds, by :func:`solvers.ad_hoc.run_to_goal`; ``on_done(agent, trial, record)``
    after each.  ``ref``: a training teammate's :func:`member`, to check the spaces.  Returns ``{algo: None}`` for
    the models run, ``{algo: reason}`` when ``mate``'s spaces differ from the training ones (not run)."""
    from solvers.ad_hoc import run_to_goal
    from solvers.baselines import ALGOS
    from solvers.worlds import trial_seeds

    m = member(mate, TaskConfig(n_balls=cfg.n_balls))
    gap = space_gap(ref, m) if ref is not None else None
    if gap:
        return {algo: gap for algo in models}
    learners = {algo: PolicyLearner(model, m["team"], masked=ALGOS[algo].masked) for algo, model in models.items()}
    for i, s in enumerate(trial_seeds(cfg.seed, cfg.trials)):
        for algo, learner in learners.items():
            if (agent_name(algo), i) not in done:
                on_done(agent_name(algo), i, run_to_goal(m["env"], m["goal"], m["agent"], learner, seed=int(s)))
    return {algo: None for algo in models}
