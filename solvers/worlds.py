"""The two worlds the method runs in, behind one protocol: the discrete envs and the MuJoCo world.

A :class:`World` answers

* ``task_config()`` -- the configuration the learner plans with (discrete: the one given;
  MuJoCo: the physics calibration, :mod:`sortenv.mujoco.calibration`);
* ``demonstration(solo, expert, seed, noise, rng)`` -- the expert sorts the table once while the
  learner's observer records it (a :class:`solvers.demos.Demonstrations` over solo states);
* ``learn_interactions(team, counts, strategy, episodes, seeds)`` -- the one interaction-learning
  protocol (:func:`solvers.ba_dec_mdp.learn_interactions`) run at the world's table (discrete:
  :class:`~solvers.ba_dec_mdp.DiscreteSite`; MuJoCo: :class:`PhysicsSite`, whose joint step is
  :func:`sortenv.mujoco.abstraction.joint_step`), with the L-infinity curve against
  ``reference_prob(team)`` (discrete: the hidden truth, for the curve only; MuJoCo: the
  physics-measured frequencies of the calibration);
* ``run_trials(plan, trials, seed, learner, replan_every)`` -- evaluation runs of the agents
  (:data:`REFERENCE_AGENTS`, and a user's learner as ``"custom"``), ``{agent: [record, ...]}``
  (:mod:`solvers.evaluate`'s records); MuJoCo runs them in a process pool, one task per trial.

The agents of a run are built in one place, :func:`build_agents`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from solvers import ba_dec_mdp as bdm
from solvers.agents import ExpertAgent, check_agent, load_factory
from solvers.evaluate import run_physics_solo, run_physics_team, run_solo, run_team
from solvers.parallel import Executor
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig
from sortenv.team import TeamModel

__all__ = ["CUSTOM", "REFERENCE_AGENTS", "DiscreteWorld", "MujocoWorld", "PhysicsSite", "World", "build_agents",
           "deployed_learner", "trial_seeds"]

#: the reference agents every world evaluates: the expert alone, the team (true expert + best
#: response), the naive teammate (the learner runs the expert's learned solo policy), the oracle
REFERENCE_AGENTS = ("solo", "team", "naive", "oracle")
#: the name under which a user's learner (``learner=``) is evaluated with the true expert
CUSTOM = "custom"


class World(Protocol):
    """What :func:`solvers.method.plan` and the main job need of a world (module docstring)."""

    name: str
    strategies: tuple[str, ...]

    def task_config(self) -> TaskConfig: ...

    def demonstration(self, solo: SoloModel, expert, *, seed: int, noise, rng: np.random.Generator): ...

    def watcher_config(self, config: TaskConfig) -> TaskConfig: ...

    def reference_prob(self, team: TeamModel) -> np.ndarray: ...

    def learn_interactions(self, team: TeamModel, counts: bdm.InteractionCounts, *, strategy: str, episodes: int,
                           seeds) -> dict: ...

    def plan_extras(self, demo, learned: dict) -> dict: ...

    def agents(self, learner=None) -> tuple[str, ...]: ...

    def run_trials(self, plan, trials: int, *, seed: int = 0, learner=None, replan_every: int = 0,
                   done: dict | None = None, on_done: Callable | None = None) -> dict[str, list[dict]]: ...


#: chunks the MuJoCo world's interaction-learning episodes are split into, whatever the worker count (the split
#: a 2-worker pool made before it was fixed: the plans of this 2-core machine are the same)
LEARNING_CHUNKS = 2


def trial_seeds(seed: int, trials: int, stream: int = 1) -> np.ndarray:
    """The seed of each evaluation run (``stream`` 1: the main job's runs; 3: the MuJoCo world's
    discrete prediction)."""
    return np.random.SeedSequence([seed, stream]).generate_state(trials)


# ----------------------------------------------------------------------------- agents, once
def deployed_learner(plan, team: TeamModel, replan_every: int = 0):
    """The deployed learner: the plan's best response, re-planning every ``replan_every``
    interacting transitions while deployed (0: never)."""
    if not replan_every:
        return bdm.JointPolicyAgent(team, plan.br_policy, role="learner")
    jm = bdm.JointModel(team, plan.weights, collision_cost=plan.collision_cost)
    initial = bdm.BestResponse(policy=plan.br_policy, V=plan.br_V, Q=np.empty((0, 0)), states=team.n_states,
                               nonzeros=0, build_seconds=0.0, solve_seconds=0.0, iterations=0)
    return bdm.ReplanningLearner(jm, plan.expert_learned, plan.interaction_counts(), initial, replan_every=replan_every)


def _factory(learner) -> Callable:
    return load_factory(learner) if isinstance(learner, str) else learner


def build_agents(plan, team: TeamModel, solo: SoloModel, *, learner=None, replan_every: int = 0,
                 names=None, async_plan=None) -> dict[str, tuple[Any, Any]]:
    """``{agent name: (expert-side agent, learner-side agent)}`` (``"solo"``: ``(expert, None)``):
    the true expert alone; with the deployed best response; with the naive teammate; the oracle's
    pair (:func:`solvers.ba_dec_mdp.oracle_agents`); with ``learner`` (a ``"module:factory"`` string
    or a callable ``factory(team, plan) -> TeamAgent``) as :data:`CUSTOM`.  With ``async_plan``
    (:class:`solvers.async_plan.AsyncPlan`) the pairs act on the async observation
    (:func:`solvers.async_plan.async_agents`; the factory gets the
    :class:`~sortenv.async_team.AsyncTeamModel` as ``team``)."""
    names = tuple(names) if names is not None else REFERENCE_AGENTS + ((CUSTOM,) if learner else ())
    expert = ExpertAgent(solo)  # the true expert, in every run
    if async_plan is not None:
        make = _async_makers(plan, async_plan, team, solo, expert, learner, replan_every)
    else:
        make = {
            "solo": lambda: (expert, None),
            "team": lambda: (expert, deployed_learner(plan, team, replan_every)),
            "naive": lambda: (expert, ExpertAgent(solo, weights=plan.weights)),
            "oracle": lambda: bdm.oracle_agents(team, plan.oracle_policy),
            CUSTOM: lambda: (expert, check_agent(_factory(learner)(team, plan), f"learner factory {learner!r}")),
        }
    unknown = set(names) - set(make)
    if unknown or (CUSTOM in names and not learner):
        raise ValueError(f"agents {sorted(unknown) or [CUSTOM]} cannot be built: known {sorted(make)} "
                         f"({CUSTOM!r} needs learner='module:factory')")
    return {n: make[n]() for n in names}


def _async_makers(plan, aplan, team, solo, expert, learner, replan_every: int) -> dict[str, Callable]:
    """:func:`build_agents`' pairs on the async model (:func:`solvers.async_plan.async_agents`); the
    expert alone runs in the solo env, as with synchronous timing."""
    from solvers.async_plan import async_agents

    if replan_every:
        raise ValueError(f"replan_every={replan_every} is invalid with asynchronous timing: the deployed learner does "
                         "not re-plan on the async model (use 0)")
    pairs: dict = {}

    def pair(name: str):
        if not pairs:
            pairs.update(async_agents(aplan, team, expert, ExpertAgent(solo, weights=plan.weights)))
        return pairs[name]

    def custom():
        return pair("team")[0], check_agent(_factory(learner)(aplan.async_model(team), plan), f"learner factory {learner!r}")

    return {"solo": lambda: (expert, None), "team": lambda: pair("team"), "naive": lambda: pair("naive"),
            "oracle": lambda: pair("oracle"), CUSTOM: custom}


class _Trials:
    """The evaluation loop both worlds share: which runs are left, their seeds, the records."""

    def agents(self, learner=None) -> tuple[str, ...]:
        return REFERENCE_AGENTS + ((CUSTOM,) if learner else ())

    def run_trials(self, plan, trials: int, *, seed: int = 0, learner=None, replan_every: int = 0,
                   done: dict | None = None, on_done: Callable | None = None, agents=None,
                   stream: int = 1, async_plan=None) -> dict[str, list[dict]]:
        """``trials`` runs of each agent (``agents``; default :meth:`agents`), skipping those in
        ``done`` (``{(agent, trial): record}``), calling ``on_done(agent, trial, record)`` as each
        ends; with ``async_plan`` (:func:`solvers.async_plan.plan_async`) each robot's action lasts
        its own duration (the discrete async env; in MuJoCo the team env's ``timing="async"``) and
        the pairs plan on the async model.  Returns ``{agent: [record of trial 0, 1, ...]}``."""
        if trials < 1:
            raise ValueError(f"trials={trials} is invalid: expected at least 1")
        agents = tuple(agents) if agents is not None else self.agents(learner)
        done = dict(done or {})
        seeds = trial_seeds(seed, trials, stream)
        todo = [(a, i, int(seeds[i])) for i in range(trials) for a in agents if (a, i) not in done]

        def finish(agent, i, rec):
            done[(agent, i)] = rec
            if on_done is not None:
                on_done(agent, i, rec)

        if todo:
            self._run(plan, todo, finish, learner=learner, replan_every=replan_every,
                      names=sorted({a for a, _, _ in todo}), async_plan=async_plan)
        return {a: [done[(a, i)] for i in range(trials)] for a in agents}


# ============================================================================ discrete
class DiscreteWorld(_Trials):
    """The tabular envs: ``BallSort-v0`` for the demonstration and the expert alone, the two-robot
    parallel env for interaction learning and the team runs; the learner plans with ``config``.
    The runs go in this process, or to ``executor``'s workers (:class:`solvers.parallel.Executor`;
    the same records either way)."""

    name = "discrete"
    strategies = ("random", "active")

    def __init__(self, config: TaskConfig | None = None, *, executor: Executor | None = None):
        self.config = config if config is not None else TaskConfig()
        self.calibration = None
        self.executor = executor

    def task_config(self) -> TaskConfig:
        return self.config

    def watcher_config(self, config: TaskConfig) -> TaskConfig:
        """The task as the watcher sees it: the demonstration's steps are the model's."""
        return config

    def demonstration(self, solo, expert, *, seed: int, noise, rng):
        from solvers.demos import record_demonstration
        from sortenv.discrete_solo import BallSortEnv

        return record_demonstration(BallSortEnv(solo.config, model=solo), expert, seed=seed, n_episodes=1, noise=noise,
                                    rng=rng)

    def reference_prob(self, team):
        return team.outcome_prob  # the hidden truth, read only to draw the curves

    def learn_interactions(self, team, counts, *, strategy: str, episodes: int, seeds) -> dict:
        from sortenv.discrete_team_v0 import parallel_env

        seed = seeds.learn if strategy == "random" else seeds.active
        return bdm.learn_interactions(parallel_env(team.config, model=team), counts, episodes=episodes,
                                      strategy=strategy, rng=np.random.default_rng(seed), true_prob=team.outcome_prob)

    def plan_extras(self, demo, learned) -> dict:
        return {}

    def _run(self, plan, todo, finish, *, learner, replan_every, names, async_plan=None) -> None:
        spec = {"world": "discrete", "plan": plan, "learner": learner, "replan_every": replan_every, "names": names,
                "async_plan": async_plan}
        if self.executor is None:  # in this process: a discrete run takes milliseconds
            runner = _DiscreteRunner(spec)
            for agent, i, s in todo:
                finish(agent, i, runner.run(agent, s))
            return
        with self.executor.pool(self.executor.n_workers(len(todo)), _init_worker, (spec,)) as pool:
            for agent, i, rec in pool.imap_unordered(_trial, todo):
                finish(agent, i, rec)


class _DiscreteRunner:
    """The discrete envs and agents of evaluation runs (in this process, or one per worker)."""

    def __init__(self, spec: dict):
        from sortenv.discrete_solo import BallSortEnv
        from sortenv.discrete_team_v0 import parallel_env

        plan, aplan = spec["plan"], spec["async_plan"]
        tc = plan.config
        solo, team = SoloModel(tc), TeamModel(tc)
        self.agents = build_agents(plan, team, solo, learner=spec["learner"], replan_every=spec["replan_every"],
                                   names=spec["names"], async_plan=aplan)
        self.solo_env = BallSortEnv(tc, model=solo)
        self.team_env = parallel_env(tc, model=team) if aplan is None else \
            parallel_env(tc, timing="async", model=aplan.async_model(team))

    def run(self, agent: str, seed: int) -> dict:
        e, l = self.agents[agent]
        return run_solo(self.solo_env, e, seed=seed) if l is None else run_team(self.team_env, e, l, seed=seed)


# ============================================================================ MuJoCo
class PhysicsSite:
    """The MuJoCo table as a :class:`solvers.ba_dec_mdp.InteractionSite`: per episode both robots
    drive to the table (:class:`sortenv.mujoco.abstraction.TableEnvs`: 1..n_balls balls), each takes
    up to ``max_preroll`` random learning actions alone (so episodes start in varied interaction
    states), then joint steps start both robots' actions at once
    (:func:`sortenv.mujoco.abstraction.joint_step`); the joint state is the observer's reading.
    ``stagger``: one robot, drawn at random, starts its action later, by a delay drawn uniformly
    within the first 80 % of the other's mean duration, so the outcomes counted are those of
    skills overlapping at any phase, as on the robots' own clocks (asynchronous timing)."""

    reachable = None  # physics cannot be put in a chosen state: random play only

    def __init__(self, config: TaskConfig, *, max_preroll: int = 2, stagger: bool = False):
        from sortenv.mujoco.abstraction import TableEnvs

        self.team = TeamModel(config)
        self.tables, self.max_preroll, self.stagger, self.rng = TableEnvs(config), max_preroll, stagger, None
        self.acts = np.array([self.team.task.actions.index(a) for a in bdm.LEARNING_ACTIONS])
        self.env = self.obs = self.infos = None

    def begin(self, rng) -> None:
        pass

    def start(self, rng, target=None) -> None:
        from sortenv.mujoco.abstraction import blink, joint_step

        env = self.env = self.tables.env(rng)
        self.rng = rng
        obs, infos, _, _ = self.tables.drive_in(env, int(rng.integers(2**31)))
        for role, other in (("expert", "learner"), ("learner", "expert")):
            for _ in range(int(rng.integers(self.max_preroll + 1))):
                if not env.agents:
                    break
                a = int(rng.choice(self.acts[obs[role]["action_mask"][self.acts] == 1]))
                obs, infos, _, _ = joint_step(env, obs, infos, {role: a, other: blink(env.task, obs[other]["action_mask"])})
        self.obs, self.infos = obs, infos

    def state(self) -> int:
        from sortenv.mujoco.abstraction import joint_state

        return joint_state(self.team, self.obs["expert"]["task"])

    def masks(self):
        return self.obs["expert"]["action_mask"], self.obs["learner"]["action_mask"]

    def step(self, aE: int, aL: int) -> str:
        from sortenv.mujoco.abstraction import joint_step

        delay = None
        if self.stagger:
            late = ("expert", "learner")[int(self.rng.integers(2))]
            first = aL if late == "expert" else aE
            delay = {late: float(self.rng.uniform(0.0, 0.8 * self.team.task.durations[first]))}
        self.obs, self.infos, worst, _ = joint_step(self.env, self.obs, self.infos, {"expert": aE, "learner": aL},
                                                    delay=delay)
        return worst

    @property
    def done(self) -> bool:
        return not self.env.agents


def _learning_chunk(args) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    cfg_d, n, seed, stagger = args
    site = PhysicsSite(TaskConfig.from_dict(cfg_d), stagger=stagger)
    t0 = time.perf_counter()
    out = bdm.learn_interactions(site, bdm.InteractionCounts.empty(site.team.n_contexts), episodes=n,
                                 rng=np.random.default_rng(seed))
    return out | {"wall_seconds": time.perf_counter() - t0}


class MujocoWorld(_Trials):
    """The MuJoCo world: physics demonstration, interaction learning and runs; the learner plans
    over the calibrated abstraction (``calibration``: a file of :func:`sortenv.mujoco.calibration.save_calibration`,
    default the package's), with ``config``'s ball count and weights (the expert's preferences) and the flat
    ``interaction_penalty``.

    Args:
        config: the ball count (and, for a calibration made here, the task) -- default 12 balls.
        calibration: the calibration file; missing and ``calibrate_into`` given: calibrate now into it.
        interaction_penalty: the flat team reward per step in interaction states (-2 in physics).
        sensor_noise: the observer's probability of misreading each field of the other robot and its action.
        workers: processes for learning and runs (0: ``os.cpu_count()``).
        executor: where the learning chunks and the runs go (:class:`solvers.parallel.Executor`, e.g.
            ``Executor(workers=4, ray=True)`` for Ray; default: ``workers`` local processes).
        drive_steps: plan with drives in this many steps instead of the calibration's (1 for
            asynchronous timing, where a drive is one action that lasts its duration).
        stagger: learn the interactions from skills overlapping at random phases
            (:class:`PhysicsSite`'s ``stagger``; for asynchronous timing).
        observer: how the learner reads the expert and the table, in the demonstration and in the
            team runs: ``"physics"`` (the observer) or ``"camera"`` (its mast cameras,
            :class:`sortenv.mujoco.camera.CameraObserver`; the interaction-learning episodes at the
            table still read the physics).
    """

    name = "mujoco"
    strategies = ("random",)

    def __init__(self, config: TaskConfig | None = None, *, calibration=None, interaction_penalty: float = -2.0,
                 sensor_noise: float = 0.0, workers: int = 0, calibrate_into=None, seed: int = 0, quick: bool = False,
                 drive_steps: int | None = None, stagger: bool = False, observer: str = "physics",
                 executor: Executor | None = None, log=print):
        self.base = config if config is not None else TaskConfig()
        self.executor = executor if executor is not None else Executor(workers=workers)
        self.calibration_path = calibration
        self.interaction_penalty, self.sensor_noise = interaction_penalty, sensor_noise
        self.calibrate_into, self.seed, self.quick, self.log = calibrate_into, seed, quick, log
        if observer not in ("physics", "camera"):
            raise ValueError(f"observer={observer!r} is invalid: allowed 'physics' or 'camera'")
        self.drive_steps, self.stagger, self.observer = drive_steps, stagger, observer
        self._tc: TaskConfig | None = None
        self.calibration: dict | None = None

    # ----------------------------------------------------------------- calibration
    def task_config(self) -> TaskConfig:
        if self._tc is None:
            from sortenv.mujoco import calibration as cal

            path = Path(self.calibration_path) if self.calibration_path else cal.calibration_path(self.base)
            if not path.is_file() and self.calibrate_into is not None:
                path = Path(self.calibrate_into)
                if not path.is_file():
                    self.log(f"no physics calibration found: calibrating now into {path}")
                    q = self.quick
                    rec = cal.calibrate(self.base.replace(interaction_penalty=self.interaction_penalty), expert=ExpertAgent,
                                        episodes=2 if q else 8, trials_per_context=4 if q else 20,
                                        discrete_episodes=50 if q else 200, seed=self.seed, log=self.log)
                    cal.save_calibration(rec, path)
            tc, rec = cal.load_calibration(path, n_balls=self.base.n_balls)
            if tc.long_table != self.base.long_table:
                table = {True: "the long table", False: "the compact table"}
                raise ValueError(f"{path} calibrates {table[tc.long_table]}, this world is {table[self.base.long_table]}: "
                                 f"pass a calibration of {table[self.base.long_table]} (`ballsort calibrate --table "
                                 f"{'long' if self.base.long_table else 'compact'}`)")
            # the base config's weights are the expert's preferences (a teammate's, solvers.teammates):
            # physics measures how the robots move, not what the expert wants
            # and its extra_slip a clumsiness acted out on top of the rates physics measures, its put_back how
            # the skills put a ball back (solvers.teammates.physics_config)
            self._tc = tc.replace(interaction_penalty=self.interaction_penalty, weights=self.base.weights,
                                  extra_slip=self.base.extra_slip, put_back=self.base.put_back)
            if self.drive_steps is not None:  # e.g. 1 for asynchronous timing: a drive is one action
                self._tc = self._tc.replace(drive_steps=self.drive_steps)
            self.calibration = rec | {"path": str(path)}
        return self._tc

    # ----------------------------------------------------------------- phases
    def watcher_config(self, config: TaskConfig) -> TaskConfig:
        """The task as a watcher of the physics demonstration sees it: one step per skill (a drive is one
        step, however many ``drive_steps`` the planning model splits it into)."""
        return config.replace(drive_steps=1)

    def demonstration(self, solo, expert, *, seed: int, noise, rng):
        from gymnasium.wrappers import TimeLimit

        from solvers.demos import record_physics_demonstration
        from sortenv.mujoco_solo import BallSortMujocoEnv

        if self.observer == "camera":
            return self._camera_demonstration(solo, expert, seed, noise)

        # the solo MuJoCo env truncates only on instability: a skill that keeps failing would record forever
        env = TimeLimit(BallSortMujocoEnv(solo.config), max_episode_steps=solo.config.max_steps)
        return record_physics_demonstration(env, expert, seed=seed, n_episodes=1, noise=noise, rng=rng)

    def _camera_demonstration(self, solo, expert, seed: int, noise):
        """The expert sorts alone while the learner watches from home through its mast cameras
        (:func:`solvers.demos.record_camera_demonstration`)."""
        from solvers.demos import record_camera_demonstration
        from sortenv import mujoco_team_v0
        from sortenv.mujoco.camera import CameraObserver

        if noise is not None:
            raise ValueError("demo_noise is the physics observer's synthetic noise; the camera observer makes its own "
                             "errors (use demo_noise=0 with observer='camera')")
        env = mujoco_team_v0.parallel_env(config=solo.config)
        cam = CameraObserver(env.sim)  # headless: MUJOCO_GL=egl (or osmesa) before MuJoCo is imported
        try:
            return record_camera_demonstration(env, expert, cam, seed=seed)
        finally:
            cam.close()
            env.close()

    def reference_prob(self, team):
        """Physics-measured outcome frequencies of the calibration (contexts never tried: NaN)."""
        self.task_config()
        return np.asarray(self.calibration["interactions"]["freq"], dtype=float)

    def learn_interactions(self, team, counts, *, strategy: str, episodes: int, seeds) -> dict:
        """The protocol at the physics table, ``episodes`` split into :data:`LEARNING_CHUNKS` chunks (chunk seeds
        from ``[seeds.master, 7]``) run over the workers; the counts are added episode by episode in chunk order.
        The split is fixed, not the worker count, so a plan is the same on any machine with the same seed."""
        if strategy != "random":
            raise ValueError("the MuJoCo world learns interactions by random play only (the paper's protocol)")
        ref = self.reference_prob(team)
        ok = ~np.isnan(ref).any(axis=1)
        chunks = [len(c) for c in np.array_split(np.arange(episodes), LEARNING_CHUNKS) if len(c)]
        chunk_seeds = np.random.SeedSequence([seeds.master, 7]).generate_state(len(chunks))
        t0 = time.perf_counter()
        args = [(self.task_config().to_dict(), int(n), int(s), self.stagger) for n, s in zip(chunks, chunk_seeds)]
        workers = self.executor.n_workers(len(args)) if args else 1
        if workers <= 1:  # in this process (none at all for 0 episodes)
            results = [_learning_chunk(a) for a in args]
        else:
            with self.executor.pool(workers) as pool:
                results = pool.map(_learning_chunk, args)
        curve = []
        for r in results:
            by_ep: dict[int, list] = {}
            for ep, ctx, o in r["events"]:
                by_ep.setdefault(ep, []).append((ctx, o))
            for ep in range(r["episodes"]):
                for ctx, o in by_ep.get(ep, []):
                    counts.update(ctx, o)
                curve.append(float(np.abs(counts.mean() - ref)[ok].max()) if ok.any() else float("nan"))
        return {"linf": curve, "steps": sum(r["steps"] for r in results),
                "interacting": sum(r["interacting"] for r in results),
                "unmodelled": sum(r["unmodelled"] for r in results), "wall_seconds": time.perf_counter() - t0}

    def plan_extras(self, demo, learned) -> dict:
        return {"unmodelled_collisions": learned["random"][1]["unmodelled"],
                "demo_true_states_match": float(np.mean(demo.states == demo.true_states))}

    # ----------------------------------------------------------------- runs
    def _spec(self, plan, learner=None, replan_every: int = 0, names=None, async_plan=None) -> dict:
        """What a worker needs to rebuild the agents: the plan, plain settings, never envs."""
        return {"plan": plan, "sensor_noise": self.sensor_noise, "learner": learner, "replan_every": replan_every,
                "names": names, "async_plan": async_plan, "observer": self.observer}

    def _run(self, plan, todo, finish, *, learner, replan_every, names, async_plan=None) -> None:
        spec = self._spec(plan, learner, replan_every, names, async_plan)
        n = self.executor.n_workers(len(todo))
        if n == 1 and not self.executor.ray:
            _init_worker(spec)
            for t in todo:
                finish(*_trial(t))
            return
        with self.executor.pool(n, _init_worker, (spec,)) as pool:
            for agent, i, rec in pool.imap_unordered(_trial, todo):
                finish(agent, i, rec)

    def discrete_prediction(self, plan, trials: int, seed: int) -> dict:
        """The discrete env configured by the calibration: the expert alone, the team (same best
        response) and the oracle, ``trials`` runs each: the abstraction's prediction.

        The calibrated config splits each drive into ``drive_steps`` steps about as long as an arm
        action (:func:`sortenv.mujoco.calibration.calibrated_config`), so the synchronous joint
        steps time two robots working at once as the asynchronous physics skills do."""
        tc = plan.config
        runs = DiscreteWorld(tc).run_trials(plan, trials, seed=seed, stream=3, agents=("solo", "team", "oracle"))
        from solvers.report import run_stats

        keep = ("time_mean", "all_sorted_correctly", "major_collisions", "minor_collisions")
        out: dict[str, Any] = {a: {k: v for k, v in run_stats(rs, tc.n_balls).items() if k in keep}
                               for a, rs in runs.items()}
        solo_t = out["solo"]["time_mean"]
        out["oracle_reduction"] = 1.0 - out["oracle"]["time_mean"] / solo_t
        out["team_reduction"] = 1.0 - out["team"]["time_mean"] / solo_t
        out["drive_steps"] = tc.drive_steps
        return out

    def video(self, plan, seed: int, path: Path, *, replan_every: int = 0, async_plan=None) -> str | None:
        """One team run rendered headless, written as MP4 (imageio-ffmpeg) or GIF."""
        import imageio.v2 as imageio

        w = _Worker(self._spec(plan, replan_every=replan_every, names=("team",), async_plan=async_plan), render=True)
        sim = w.team_env.sim
        every = max(1, int(round(0.5 / sim.dt)))
        frames: list[np.ndarray] = []
        ticks = [0]

        def grab():
            ticks[0] += 1
            if ticks[0] % every == 0:
                frames.append(sim.render())

        sim.tick_callback = grab
        rec = w.run("team", seed)
        frames.append(sim.render())
        try:
            import imageio_ffmpeg  # noqa: F401

            out = path.with_suffix(".mp4")
            imageio.mimsave(out, frames, fps=10)
        except ImportError:
            out = path.with_suffix(".gif")
            imageio.mimsave(out, frames, duration=0.1, loop=0)
        self.log(f"video of one team run ({rec['time']:.1f} simulated s, {rec['sorted_correctly']} sorted correctly): {out}")
        return out.name


_WORKER: dict[str, Any] = {}


def _init_worker(spec: dict) -> None:
    if spec.get("world") == "discrete":
        _WORKER["w"] = _DiscreteRunner(spec)
        return
    os.environ.setdefault("MUJOCO_GL", "egl")
    _WORKER["w"] = _Worker(spec)


def _trial(task) -> tuple[str, int, dict]:
    agent, i, seed = task
    return agent, i, _WORKER["w"].run(agent, seed)


class _Worker:
    """One process's envs and agents for physics evaluation runs (after a major collision the
    MuJoCo env itself makes both robots let go and retract, as the discrete model releases its
    locked arms)."""

    def __init__(self, spec: dict, render: bool = False):
        from sortenv.mujoco.observer import SensorNoise
        from sortenv.mujoco_solo import BallSortMujocoEnv
        from sortenv.mujoco_team_v0 import parallel_env

        plan, aplan = spec["plan"], spec.get("async_plan")
        tc = plan.config
        self.team = TeamModel(tc)
        self.agents = build_agents(plan, self.team, SoloModel(tc), learner=spec["learner"],
                                   replan_every=spec["replan_every"], names=spec["names"], async_plan=aplan)
        s = spec["sensor_noise"]
        noise = SensorNoise(state_error=s, action_error=s) if s > 0 else None
        kw = {"render_mode": "rgb_array", "width": 320, "height": 240} if render else {}
        kw["observer"] = spec.get("observer", "physics")
        if aplan is not None:  # each robot's skill on its own clock, read on the plan's grid
            kw |= {"timing": "async", "tick": aplan.tick}
            self.team = aplan.async_model(self.team)
        self.team_env = parallel_env(config=tc, noise=noise, **kw)
        self.solo_env = None if render else BallSortMujocoEnv(tc)

    def run(self, agent: str, seed: int) -> dict:
        t0 = time.perf_counter()
        e, l = self.agents[agent]
        rec = run_physics_solo(self.solo_env, e, seed=seed) if l is None else \
            run_physics_team(self.team_env, self.team, e, l, seed=seed)
        rec["wall_seconds"] = time.perf_counter() - t0
        return rec
