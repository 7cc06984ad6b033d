"""The expert's demonstrations and the team's trajectories as Minari datasets, and back.

Minari (Farama's offline-RL dataset format) has no multi-agent datasets, so a team's episodes are
written as one dataset per agent's view plus the joint record:

=============================  ==========================================  ==================================
dataset                        observations (T + 1 per episode)            actions (T per episode)
=============================  ==========================================  ==================================
``<ns>/BallSort-v0/expert-v0``   solo state index, ``Discrete(S)``           the expert's, ``Discrete(A)``
``<ns>/team/expert-v0``          the expert's view, ``MultiDiscrete``        the expert's, ``Discrete(A)``
``<ns>/team/learner-v0``         the learner's view, ``MultiDiscrete``       the learner's, ``Discrete(A)``
``<ns>/team/joint-v0``           joint state index, ``Discrete(S_joint)``    ``[expert, learner]``, ``MultiDiscrete([A, A])``
=============================  ==========================================  ==================================

Rewards are the env's (the team reward in each team dataset), terminations and truncations the
episode's end.  The demonstrations dataset is :class:`solvers.demos.Demonstrations` exactly:
its observations are the *observed* states (noise included), ``infos["true_state"]`` and
``infos["true_action"]`` the true ones (``-1`` after the last step), and the recording's meta
(configuration, noise, seed) is the dataset metadata's ``"ballsort"`` entry, so
:func:`load_demonstrations` gives back the arrays :meth:`Demonstrations.load` reads from the
project's own ``.npz`` file, and IRL learns the same weights from either.  The team datasets'
``infos`` hold the step's ``collision`` outcome (``0`` none, ``1`` minor, ``2`` major).

Minari finds datasets under ``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``); the
writers here take the root folder explicitly (``root=``) and the readers a dataset folder.

    python -m solvers.datasets --out datasets   # write the four datasets (settings: --help)
    ballsort datasets --out datasets            # the same, installed
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from solvers.demos import Demonstrations
from sortenv.team import OUTCOMES

__all__ = ["Settings", "load_demonstrations", "load_episodes", "main", "record_team", "write_all",
           "write_demonstrations", "write_team"]

NAMESPACE = "ballsort"


@contextlib.contextmanager
def _datasets_root(root):
    """Minari reads where datasets live from ``MINARI_DATASETS_PATH`` only: set it for the call, then restore it."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _create(root, dataset_id: str, buffers: list, obs_space, act_space, *, description: str, meta: dict):
    import warnings

    import minari

    with _datasets_root(root), warnings.catch_warnings():
        # no env spec on purpose: the observation space (state index) is not one make() gives
        warnings.filterwarnings("ignore", message=r"(`eval_env` is set to None|env_spec is None)")
        ds = minari.create_dataset_from_buffers(
            dataset_id, buffers, observation_space=obs_space, action_space=act_space, algorithm_name="ballsort",
            author="BallSort", author_email="n/a", code_permalink="https://github.com/ballsort/ballsort",
            description=description)
    ds.storage.update_metadata({"ballsort": json.dumps(meta)})
    return Path(ds.storage.data_path).parent


def write_demonstrations(demos: Demonstrations, root, *, dataset_id: str = f"{NAMESPACE}/BallSort-v0/expert-v0") -> Path:
    """Write ``demos`` as one Minari dataset under ``root``; returns the dataset's folder."""
    from minari.data_collector import EpisodeBuffer

    b = demos.episode_starts
    buffers = []
    for e in range(demos.n_episodes):
        lo, hi = int(b[e]), int(b[e + 1])
        n = hi - lo
        buffers.append(EpisodeBuffer(
            id=e, observations=np.append(demos.states[lo:hi], demos.final_states[e]).astype(np.int64),
            actions=demos.actions[lo:hi].astype(np.int64), rewards=demos.rewards[lo:hi].tolist(),
            terminations=[False] * (n - 1) + [bool(demos.terminated[e])],
            truncations=[False] * (n - 1) + [not bool(demos.terminated[e])],
            infos={"true_state": np.append(demos.true_states[lo:hi], demos.final_states[e]).astype(np.int64),
                   "true_action": np.append(demos.true_actions[lo:hi], -1).astype(np.int64)}))
    return _create(root, dataset_id, buffers, spaces.Discrete(demos.n_states), spaces.Discrete(demos.n_actions),
                   description="The BallSort expert sorting the table alone (BallSort-v0, observation='index'): "
                               "observed states and actions, the true ones in infos.", meta=demos.meta())


def load_episodes(path):
    """The episodes of the Minari dataset in folder ``path`` (``minari.MinariDataset``) and its ballsort meta."""
    from minari import MinariDataset

    ds = MinariDataset(Path(path) / "data")
    return ds, json.loads(ds.storage.metadata["ballsort"])


def load_demonstrations(path) -> Demonstrations:
    """:class:`solvers.demos.Demonstrations` from a dataset of :func:`write_demonstrations`."""
    ds, meta = load_episodes(path)
    eps = sorted(ds.iterate_episodes(), key=lambda ep: ep.id)
    if not eps:
        raise ValueError(f"{path}: the dataset has no episodes")
    starts = np.cumsum([0] + [len(ep.actions) for ep in eps])
    cat = np.concatenate
    return Demonstrations(
        states=cat([ep.observations[:-1] for ep in eps]).astype(np.int64),
        actions=cat([ep.actions for ep in eps]).astype(np.int64),
        true_states=cat([ep.infos["true_state"][:-1] for ep in eps]).astype(np.int64),
        true_actions=cat([ep.infos["true_action"][:-1] for ep in eps]).astype(np.int64),
        rewards=cat([ep.rewards for ep in eps]).astype(float), episode_starts=starts.astype(np.int64),
        final_states=np.array([ep.observations[-1] for ep in eps], dtype=np.int64),
        terminated=np.array([bool(ep.terminations[-1]) for ep in eps]),
        n_states=meta["n_states"], n_actions=meta["n_actions"], config=meta["config"], noise=meta["noise"],
        seed=meta["seed"])


class _Recorder:
    """A two-robot parallel env that records every reset and step (what :func:`record_team` writes)."""

    def __init__(self, env):
        self.env, self.episodes = env, []

    @property
    def agents(self):
        return self.env.agents

    def reset(self, seed=None, options=None):
        obs, infos = self.env.reset(seed=seed, options=options)
        self.episodes.append({"obs": [obs], "state": [infos["expert"]["state"]], "actions": [], "rewards": [],
                              "term": [], "trunc": [], "collision": [0], "seed": seed})
        return obs, infos

    def step(self, actions):
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        ep = self.episodes[-1]
        ep["obs"].append(obs)
        ep["state"].append(infos["expert"]["state"])
        ep["actions"].append([int(actions["expert"]), int(actions["learner"])])
        ep["rewards"].append(float(rewards["expert"]))
        ep["term"].append(bool(terms["expert"]))
        ep["trunc"].append(bool(truncs["expert"]))
        ep["collision"].append(OUTCOMES.index(infos["expert"]["collision"]))
        return obs, rewards, terms, truncs, infos


def record_team(env, expert, learner, seeds) -> list[dict]:
    """One episode per seed of ``expert`` and ``learner`` in the two-robot parallel ``env``, run by
    :func:`solvers.evaluate.run_team` (the run loop of the main job), recorded step by step."""
    from solvers.evaluate import run_team

    rec = _Recorder(env)
    for s in seeds:
        run_team(rec, expert, learner, seed=int(s))
    return rec.episodes


def write_team(episodes: list[dict], env, root, *, name: str = "team") -> dict[str, Path]:
    """The three datasets of the module docstring from :func:`record_team`'s episodes; returns their folders."""
    from minari.data_collector import EpisodeBuffer

    A = env.action_space("expert").n
    views = {"expert": env.observation_space("expert"), "learner": env.observation_space("learner")}
    out = {}
    for view in ("expert", "learner", "joint"):
        buffers = []
        for e, ep in enumerate(episodes):
            acts = np.array(ep["actions"], dtype=np.int64)
            obs = (np.array(ep["state"], dtype=np.int64) if view == "joint"
                   else np.array([o[view] for o in ep["obs"]], dtype=np.int64))
            buffers.append(EpisodeBuffer(id=e, seed=ep["seed"], observations=obs,
                                         actions=acts if view == "joint" else acts[:, 0 if view == "expert" else 1],
                                         rewards=ep["rewards"], terminations=ep["term"], truncations=ep["trunc"],
                                         infos={"collision": np.array(ep["collision"], dtype=np.int64)}))
        obs_space = spaces.Discrete(env.model.n_states) if view == "joint" else views[view]
        act_space = spaces.MultiDiscrete([A, A]) if view == "joint" else spaces.Discrete(A)
        out[view] = _create(root, f"{NAMESPACE}/{name}/{view}-v0", buffers, obs_space, act_space,
                            description=f"BallSort two-robot team, the {view} {'record' if view == 'joint' else 'view'}"
                                        " (Minari has no multi-agent datasets: one per agent plus the joint one).",
                            meta={"view": view, "config": env.config.to_dict(), "seeds": [ep["seed"] for ep in episodes]})
    return out


@dataclasses.dataclass(frozen=True)
class Settings:
    """Write the expert's demonstration and the team's trajectories (true expert + best response) as Minari datasets."""

    out: str = "datasets"
    """Root folder of the datasets (Minari's MINARI_DATASETS_PATH for them)."""
    n_balls: int = 12
    """Balls on the table."""
    demo_episodes: int = 1
    """Episodes of the expert's demonstration (the method watches one)."""
    team_episodes: int = 20
    """Team episodes recorded (the true expert with the best response of the main job's plan)."""
    learning_episodes: int = 1000
    """Interaction-learning episodes of the best response's plan."""
    seed: int = 0
    """Seed of the plan (its demonstration) and of the team episodes."""


def main(argv=None, log=print) -> dict[str, Any]:
    """``python -m solvers.datasets``: :func:`write_all` with the command line's settings."""
    from solvers.settings import parse_settings

    return write_all(parse_settings(Settings, argv, prog="python -m solvers.datasets"), log=log)


def write_all(cfg: Settings, log=print) -> dict[str, Any]:
    """The four datasets of :class:`Settings` ``cfg`` under ``cfg.out``: the demonstration the main
    job's plan learns from (or ``demo_episodes`` of the expert) and ``team_episodes`` of the true
    expert with that plan's best response.  Returns ``{dataset: path}``."""
    from solvers.agents import ExpertAgent
    from solvers.demos import record_demonstration
    from solvers.method import PhaseSeeds, plan, watch
    from solvers.worlds import DiscreteWorld, build_agents
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.discrete_team_v0 import parallel_env
    from sortenv.tabular import SoloModel
    from sortenv.task import TaskConfig
    from sortenv.team import TeamModel

    tc = TaskConfig(n_balls=cfg.n_balls)
    solo, team = SoloModel(tc), TeamModel(tc)
    p = plan(DiscreteWorld(tc), seed=cfg.seed, episodes=cfg.learning_episodes, log=log)
    # the demonstration the plan learned from (phase 1, the same seeds), or more episodes of the expert
    demos = watch(DiscreteWorld(tc), solo, seeds=PhaseSeeds.of(cfg.seed))
    if cfg.demo_episodes > 1:
        demos = record_demonstration(BallSortEnv(tc, model=solo), ExpertAgent(solo), seed=PhaseSeeds.of(cfg.seed).demo,
                                     n_episodes=cfg.demo_episodes)
    paths = {"demonstrations": write_demonstrations(demos, cfg.out)}
    expert, br = build_agents(p, team, solo, names=("team",))["team"]
    seeds = np.random.SeedSequence([cfg.seed, 17]).generate_state(cfg.team_episodes).tolist()
    env = parallel_env(tc, model=team)
    paths.update(write_team(record_team(env, expert, br, seeds), env, cfg.out))
    for k, v in paths.items():
        log(f"{k}: {v}")
    return paths


if __name__ == "__main__":
    main()
