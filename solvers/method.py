"""The method as a library: watch once, learn the reward, learn the interactions, best-respond.

Each phase is a function over a :class:`solvers.worlds.World` (the discrete envs or the MuJoCo
world, behind one protocol); :func:`plan` runs them all and returns a :class:`Plan`, a frozen,
typed record that saves to and loads from a versioned ``.npz`` (no pickle)::

    from solvers.method import plan
    from solvers.worlds import DiscreteWorld
    from sortenv.task import TaskConfig

    world = DiscreteWorld(TaskConfig(n_balls=4))
    p = plan(world, seed=0, episodes=200)           # IRL weights, counts, best response, oracle
    runs = world.run_trials(p, trials=5, seed=0)    # {"solo": [...], "team": [...], "naive": [...], "oracle": [...]}

1. :func:`watch` -- the expert (:class:`solvers.agents.ExpertAgent`, the true weights) sorts the
   table once while the learner's observer records it (optionally misreading, :class:`DemoNoise`);
2. :func:`learn_reward` -- MaxEnt IRL from that one demonstration (and its ILE and divergence);
3. :func:`learn_interactions` -- Dirichlet counts from horizon-3 episodes at the table (Fig. 3),
   by random play (the paper's protocol) or active exploration, with the L-infinity curve against
   the world's reference (the discrete hidden truth, or physics-measured frequencies);
4. :func:`best_respond` -- the BA-Dec-MDP best response to the expert's learned policy under the
   posterior-mean model, and the oracle (the centrally optimal joint policy, an evaluation reference).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from typing import Any

import numpy as np

from solvers import ba_dec_mdp as bdm
from solvers.agents import ExpertAgent
from solvers.demos import DemoNoise, Demonstrations
from solvers.irl import IRLResult, maxent_irl
from solvers.metrics import inverse_learning_error, policy_divergence
from sortenv._io import ArtifactError, atomic_write, jsonable, read_npz
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig
from sortenv.team import TeamModel

__all__ = ["PHASES", "PRESETS", "Plan", "PhaseSeeds", "best_respond", "episodes_to_target", "learn_interactions", "learn_reward",
           "plan", "watch"]

PLAN_FORMAT = "ballsort.plan"
PLAN_VERSION = 1
#: the method's choices (keyword arguments of :func:`plan`): the paper's (feature-matching MaxEnt IRL,
#: the flat interaction penalty alone, weights as IRL found them, the Fig. 3 random protocol) and ours
#: (the likelihood objective, weights in units of the learned action penalty, an expected collision cost)
PRESETS = {
    "paper": {"irl_objective": "dual", "normalise": False, "collision_cost": 0.0, "exploration": "random"},
    "ours": {"irl_objective": "likelihood", "normalise": True, "collision_cost": None, "exploration": "random"},
}
#: the random streams of the phases, in the order they are spawned from the master seed
PHASES = ("demo", "noise", "learn", "active", "target")
_ARRAYS = {"weights": "f", "irl_policy": "iu", "expert_learned": "iu", "counts": "f", "br_policy": "iu",
           "br_V": "f", "oracle_policy": "iu"}


@dataclasses.dataclass(frozen=True)
class PhaseSeeds:
    """The master seed and one seed per phase (:data:`PHASES`), spawned from it."""

    master: int
    demo: int
    noise: int
    learn: int
    active: int
    target: int

    @classmethod
    def of(cls, seed: int) -> PhaseSeeds:
        ss = np.random.SeedSequence(seed).spawn(len(PHASES))
        return cls(int(seed), *(int(s.generate_state(1)[0]) for s in ss))


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """What the learner knows after watching once and learning the interactions, and its policy.

    Arrays: ``weights`` ``(K,)`` the IRL weights; ``irl_policy`` ``(S_solo,)`` the expert's learned
    solo policy; ``expert_learned`` ``(S,)`` that policy over joint states; ``counts`` ``(C, 3)``
    the Dirichlet counts ``psi[context, outcome]`` (prior ``counts_prior``); ``br_policy`` and
    ``br_V`` ``(S,)`` the best response (the learner's action per joint state) and its values;
    ``oracle_policy`` ``(S,)`` joint actions ``aE * A + aL`` of the oracle.  ``config`` is the
    configuration planned with (MuJoCo: the calibrated abstraction); ``info`` holds the JSON-ready
    figures of the phases (ILE, divergence, curves, solver statistics, timings, world extras)."""

    world: str
    config: TaskConfig
    weights: np.ndarray
    irl_policy: np.ndarray
    expert_learned: np.ndarray
    counts: np.ndarray
    counts_prior: float
    br_policy: np.ndarray
    br_V: np.ndarray
    oracle_policy: np.ndarray
    collision_cost: float | None = None
    info: dict = dataclasses.field(default_factory=dict)
    key: str = ""
    """The settings the plan was made for (a hash; empty: not recorded)."""

    def interaction_counts(self) -> bdm.InteractionCounts:
        return bdm.InteractionCounts(np.asarray(self.counts, float).copy(), float(self.counts_prior))

    def with_info(self, **more: Any) -> Plan:
        return dataclasses.replace(self, info=self.info | more)

    def summary(self) -> dict:
        """The JSON-ready record of the plan (everything but the arrays)."""
        return {"world": self.world, "counts_prior": self.counts_prior, "collision_cost": self.collision_cost,
                **self.info}

    def save(self, path: str | os.PathLike) -> None:
        """Write the versioned ``.npz`` atomically (temporary file + ``os.replace``)."""
        meta = {"world": self.world, "config": self.config.to_dict(), "counts_prior": self.counts_prior,
                "collision_cost": self.collision_cost, "info": self.info, "key": self.key}
        atomic_write(path, lambda fh: np.savez(fh, format=np.array(PLAN_FORMAT), version=np.array(PLAN_VERSION),
                                               meta=np.array(json.dumps(meta, default=jsonable)),
                                               **{k: np.asarray(getattr(self, k)) for k in _ARRAYS}),
                     binary=True, suffix=".npz.tmp")

    @classmethod
    def load(cls, path: str | os.PathLike) -> Plan:
        """Read a file written by :meth:`save`, validated (an :class:`~sortenv._io.ArtifactError`
        names the file and the field; never unpickles)."""
        z = read_npz(path, what="plan", format=PLAN_FORMAT, versions=(PLAN_VERSION,), arrays=_ARRAYS | {"meta": "U"})
        p = os.fspath(path)
        try:
            meta = json.loads(str(z["meta"]))
            config = TaskConfig.from_dict(meta["config"])
            fields = {k: meta[k] for k in ("world", "counts_prior", "collision_cost", "info", "key")}
        except (ValueError, KeyError, TypeError) as exc:
            raise ArtifactError(f"{p}: field 'meta' is not the plan's JSON record ({type(exc).__name__}: {exc})") from None
        S = z["br_policy"].shape
        for k in ("br_V", "expert_learned", "oracle_policy"):
            if z[k].shape != S:
                raise ArtifactError(f"{p}: field {k!r} has shape {z[k].shape}, expected {S} like 'br_policy'")
        if z["counts"].ndim != 2 or z["counts"].shape[1] != 3 or z["weights"].ndim != 1:
            raise ArtifactError(f"{p}: field 'counts' has shape {z['counts'].shape} (expected (contexts, 3)) or "
                                f"'weights' {z['weights'].shape} (expected (features,))")
        return cls(config=config, **fields, **{k: z[k] for k in _ARRAYS})


# ----------------------------------------------------------------------------- the phases
def watch(world, solo: SoloModel, *, seeds: PhaseSeeds, demo_noise: float = 0.0) -> Demonstrations:
    """Phase 1: the true expert sorts the table once in ``world``; the learner records it."""
    noise = DemoNoise(p_state=demo_noise, p_action=demo_noise) if demo_noise else None
    return world.demonstration(solo, ExpertAgent(solo), seed=seeds.demo, noise=noise,
                               rng=np.random.default_rng(seeds.noise))


def learn_reward(solo: SoloModel, demo: Demonstrations, *, objective: str = "likelihood", noise: DemoNoise | None = None,
                 rng: np.random.Generator | None = None) -> tuple[IRLResult, dict, float]:
    """Phase 2: MaxEnt IRL from the demonstration (``objective`` ``"likelihood"``, ours, or ``"dual"``,
    the paper's feature matching); with ``noise`` (the observer's, known or calibrated) by the noise-aware
    EM of :func:`solvers.noisy_irl.noise_aware_irl`.  Also its ILE and policy divergence."""
    if noise is not None and (noise.p_state > 0 or noise.p_action > 0):
        from solvers.noisy_irl import noise_aware_irl

        irl = noise_aware_irl(solo, demo, noise, rng=rng if rng is not None else np.random.default_rng(0),
                              objective=objective).irl
    else:
        irl = maxent_irl(solo, demo, objective=objective)
    return irl, inverse_learning_error(solo, irl.policy), policy_divergence(solo, irl.policy)


def learn_interactions(world, team: TeamModel, *, strategy: str, episodes: int,
                       seeds: PhaseSeeds, prior: float = 1.0) -> tuple[bdm.InteractionCounts, dict]:
    """Phase 3: interaction counts from ``episodes`` at the table in ``world`` (``strategy``
    ``"random"``, the paper's, or ``"active"``), from a uniform Dirichlet ``prior`` (pseudo-counts per
    outcome), and the L-infinity curve."""
    counts = bdm.InteractionCounts.empty(team.n_contexts, prior)
    out = world.learn_interactions(team, counts, strategy=strategy, episodes=episodes, seeds=seeds)
    return counts, out


def episodes_to_target(team: TeamModel, *, target: float, max_episodes: int, seed: int) -> int | None:
    """Active-exploration episodes the discrete learner needs to reach L-infinity ``target``
    against the hidden truth (evaluation only; ``None``: more than ``max_episodes``)."""
    from sortenv.discrete_team_v0 import parallel_env

    site = bdm.DiscreteSite(parallel_env(team.config, model=team))
    counts = bdm.InteractionCounts.empty(team.n_contexts)
    rng = np.random.default_rng(seed)
    done = 0
    while done < max_episodes:
        batch = min(500, max_episodes - done)
        out = bdm.learn_interactions(site, counts, episodes=batch, strategy="active", rng=rng,
                                     true_prob=team.outcome_prob)
        hit = np.flatnonzero(np.asarray(out["linf"]) <= target)
        if hit.size:
            return done + int(hit[0]) + 1
        done += batch
    return None


def best_respond(team: TeamModel, weights, irl_policy, counts: bdm.InteractionCounts, *,
                 collision_cost: float | None = None, normalise: bool = True,
                 expert_policy: np.ndarray | None = None) -> tuple[bdm.BestResponse, np.ndarray]:
    """Phase 4: the best response to the expert's learned policy, and that policy over joint states
    (``normalise``: the weights in units of the learned ActionPenalty, see :class:`~solvers.ba_dec_mdp.JointModel`;
    ``expert_policy``: the expert's policy over joint states ``(S,)`` to respond to instead of ``irl_policy``'s,
    e.g. with the habits read at the table, :mod:`solvers.habits`)."""
    expert_learned = bdm.expert_joint_policy(team, irl_policy) if expert_policy is None else np.asarray(expert_policy)
    jm = bdm.JointModel(team, weights, collision_cost=collision_cost, normalise=normalise)
    return bdm.best_response(jm, expert_learned, counts), expert_learned


def _stats(r: bdm.BestResponse) -> dict:
    return dataclasses.asdict(r) | {"policy": None, "V": None, "Q": None}


def _read_habits(world, team: TeamModel, irl_policy, reading, seed: int, timings: dict, log):
    """``(the expert's policy over joint states as read at the table, what was read)``, or ``(None, None)``
    without habit reading (:func:`solvers.habits.read_habits`)."""
    if reading is None:
        return None, None
    from solvers.habits import read_habits

    t0 = time.perf_counter()
    model, habits = read_habits(world, team, bdm.expert_joint_policy(team, irl_policy), reading, seed=seed, log=log)
    timings["habit_reading"] = time.perf_counter() - t0
    return model.policy(), habits


def plan(world, *, seed: int = 0, episodes: int = 1000, exploration: str = "random", demo_noise: float = 0.0,
         collision_cost: float | None = None, linf_target: float = 0.02, max_active_episodes: int = 0,
         irl_objective: str = "likelihood", normalise: bool = True, noise_aware: bool = False, prior: float = 1.0,
         read_habits=None, log=print) -> Plan:
    """Phases 1-4 in ``world`` (and the oracle): the :class:`Plan` the learner deploys.

    ``episodes`` interaction-learning episodes by random play, and by active exploration too where
    the world allows it (``exploration`` picks whose counts are planned with); ``max_active_episodes
    > 0`` also measures the active episodes needed to reach ``linf_target`` (discrete only).
    The method's choices (:data:`PRESETS` names the paper's and ours): ``irl_objective`` of MaxEnt
    IRL, ``noise_aware`` IRL when the demonstration is read with ``demo_noise``, ``normalise`` the
    weights by the learned ActionPenalty before planning, ``collision_cost`` (None: the largest learned
    weight; 0: the paper's flat penalty alone), and the Dirichlet ``prior`` of every interaction
    context's outcomes (pseudo-counts each; 1 the paper's uniform counts, smaller trusts experience sooner).
    ``read_habits`` (``True`` or a :class:`solvers.habits.HabitReading`; default off) also watches the
    expert work at the table beside the learner and best-responds to its policy as read there
    (:func:`solvers.habits.read_habits`: IRL's where what it does agrees, what it does where it departs)."""
    from solvers.habits import habit_reading

    reading = habit_reading(read_habits)
    if exploration not in ("random", "active"):
        raise ValueError(f"exploration={exploration!r} is invalid: allowed 'random' or 'active'")
    tc, seeds, timings = world.task_config(), PhaseSeeds.of(seed), {}
    t0 = time.perf_counter()
    solo, team = SoloModel(tc), TeamModel(tc)
    timings["models"] = time.perf_counter() - t0
    demo, irl, ile, div = _reward_phases(world, solo, seeds, demo_noise=demo_noise, noise_aware=noise_aware,
                                         objective=irl_objective, timings=timings)
    log(f"IRL: weights {np.round(irl.weights, 3).tolist()} (true {list(tc.weights)}), ILE {ile['ile']:.4g}, "
        f"divergence {100 * div:.2f} %, {timings['irl']:.2f} s")
    learned = _learn_all(world, team, episodes, seeds, timings, log, prior)
    needed = None
    if max_active_episodes > 0 and "active" in world.strategies:
        needed = episodes_to_target(team, target=linf_target, max_episodes=max_active_episodes, seed=seeds.target)
        log(f"active exploration reaches L-inf <= {linf_target} after "
            f"{needed if needed is not None else f'more than {max_active_episodes}'} episodes")
    counts = learned[exploration if exploration in learned else "random"][0]
    read_policy, habits = _read_habits(world, team, irl.policy, reading, seed, timings, log)
    br, expert_learned = best_respond(team, irl.weights, irl.policy, counts, collision_cost=collision_cost,
                                      normalise=normalise, expert_policy=read_policy)
    log(f"best response: {br.summary()}")
    orc = bdm.oracle(team, collision_cost=collision_cost)  # MuJoCo: under the calibrated interaction model
    log(f"oracle: {orc.summary()}")
    info = {"ile": ile, "divergence": div, "irl_history": irl.history, "demo_steps": int(len(demo)),
            "curves": {k: v[1]["linf"] for k, v in learned.items()},
            "learning_steps": {k: v[1]["steps"] for k, v in learned.items()},
            "interacting": {k: v[1]["interacting"] for k, v in learned.items()},
            "active_episodes_to_target": needed, "br_stats": _stats(br), "oracle_stats": _stats(orc),
            "timings": timings, "learning_episodes": episodes,
            "reference_prob": np.asarray(world.reference_prob(team)).tolist()} | world.plan_extras(demo, learned)
    if habits is not None:
        info["habits"] = habits
    return Plan(world=world.name, config=tc, weights=irl.weights, irl_policy=irl.policy, expert_learned=expert_learned,
                counts=counts.counts, counts_prior=counts.prior, br_policy=br.policy, br_V=br.V,
                oracle_policy=orc.policy, collision_cost=collision_cost, info=info)


def _reward_phases(world, solo: SoloModel, seeds: PhaseSeeds, *, demo_noise: float, noise_aware: bool, objective: str,
                   timings: dict) -> tuple[Demonstrations, IRLResult, dict, float]:
    """Phases 1-2.  A noise-aware learner explains every reading by the dynamics, so it watches with the
    model of the steps it sees (``world.watcher_config``: in physics one step per skill, a drive too, where
    the planning model splits drives into ``drive_steps``); its IRL runs there and the expert's policy is
    then planned on ``solo`` with the learned weights."""
    noise = DemoNoise(p_state=demo_noise, p_action=demo_noise) if noise_aware and demo_noise else None
    seen = solo
    if noise is not None and (watched := world.watcher_config(solo.config)) != solo.config:
        seen = SoloModel(watched)
    t0 = time.perf_counter()
    demo = watch(world, seen, seeds=seeds, demo_noise=demo_noise)
    timings["demonstration"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    irl, ile, div = learn_reward(seen, demo, objective=objective, noise=noise,
                                 rng=np.random.default_rng([seeds.noise, 1]))  # not the misreading's own stream
    if seen is not solo:
        from solvers import mdp

        reward = solo.phi @ irl.weights
        hard = mdp.value_iteration(solo.P, reward, discount=solo.config.discount, epsilon=1e-8)
        soft = mdp.soft_value_iteration(solo.P, reward, discount=solo.config.discount, terminal=solo.terminal)
        irl = dataclasses.replace(irl, reward=reward, policy=hard.policy, soft_policy=soft.policy)
        ile, div = inverse_learning_error(solo, irl.policy), policy_divergence(solo, irl.policy)
    timings["irl"] = time.perf_counter() - t0
    return demo, irl, ile, div


def _learn_all(world, team: TeamModel, episodes: int, seeds: PhaseSeeds, timings: dict, log, prior: float) -> dict:
    learned = {}
    for strategy in ("random", "active"):
        if strategy not in world.strategies:
            continue
        t0 = time.perf_counter()
        counts, out = learn_interactions(world, team, strategy=strategy, episodes=episodes, seeds=seeds, prior=prior)
        timings[f"learning_{strategy}"] = time.perf_counter() - t0
        learned[strategy] = (counts, out)
        curve = out["linf"]
        log(f"interaction learning ({strategy}): {episodes} episodes, {out['interacting']} interacting "
            f"transitions, L-inf {curve[-1] if curve else float('nan'):.4f}"
            + (f", {out['unmodelled']} collisions outside the modelled contexts" if world.name == "mujoco" else ""))
    return learned
