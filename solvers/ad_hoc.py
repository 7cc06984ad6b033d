"""Ad hoc teamwork against a population of teammates (:mod:`solvers.teammates`), resumable.

``ballsort ad-hoc`` (and ``python -m benchmarks.ad_hoc``) runs :func:`run` with :class:`Settings`.
For each teammate the learner watches it sort the table once, learns its reward by IRL and the
interactions at the table, and teams up (:func:`solvers.method.plan` over a
:class:`~solvers.worlds.DiscreteWorld` of the teammate's task).  Then ``--trials`` runs each of

* ``alone``: the teammate sorting alone;
* ``team``: the teammate with the learner's best response;
* ``naive``: the teammate with the naive learner (the teammate's learned solo policy);
* ``oracle``: both robots driven by the centrally optimal joint policy for the teammate's task
  (its weights, its slip, the true interaction model), the main job's oracle;
* ``informed``: the teammate with the best response to its *true* policy (habits included) under
  the true interaction model: the best any partner of that teammate can do.

A run ends when nothing the teammate wants is left undone (:func:`solvers.teammates.goal_states`;
for a teammate that wants every ball sorted, when the table and the hands are empty, as in the
main job) or at the step limit.  Its record: the time, whether every ball the teammate wants
sorted went where it wants and none went where it does not (``as_wanted``), collisions.

With ``--read-habits`` the learner also watches the teammate work at the table beside it before
planning (:mod:`solvers.habits`; ``--habit-episodes`` episodes in :class:`TeammateWorld`, where the
teammate acts by its own policy, habit included) and best-responds to the policy read there; with
``--habits-deployed`` the deployed learner goes on reading them in every run and re-plans when the
teammate's predicted policy changes (:class:`solvers.habits.HabitReadingLearner`).

With ``--rl MaskablePPO,PPO`` RL baselines learn the learner's role from reward beside the training
teammates only (:mod:`solvers.ad_hoc_rl`) and their reloaded models run with every teammate, held-out ones
included, in the team's place, scored as the team is; their records carry a key of their own, so the other
agents' runs are the same with or without them.

With ``--sim mujoco`` the same in physics (:mod:`solvers.ad_hoc_physics`): the teammate's physics
demonstration, IRL, interaction learning at the physics table, the plan over the physics calibration,
and every run in MuJoCo; by default the teammates physics can express (:func:`solvers.teammates.physics_teammates`;
naming another is an error that says why, :func:`solvers.teammates.physics_gap`).

Goals (issue 15), per teammate: the team faster than the teammate alone, within 5 % of the oracle,
sorting as the teammate wants in at least 95 % of the runs, 0 major collisions.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from solvers import ba_dec_mdp as bdm
from solvers import mdp
from solvers.agents import ExpertAgent
from solvers.evaluate import reset_agent, team_step
from solvers.habits import HabitReading, deployed_habit_learner
from solvers.method import Plan, plan
from solvers.settings import table, versions
from solvers.teammates import (
    TEAMMATES,
    Teammate,
    goal_states,
    habit_policy,
    physics_gap,
    physics_teammates,
    teammate,
    wanted_bins,
)
from solvers.worlds import DiscreteWorld, deployed_learner, trial_seeds
from sortenv._io import ArtifactError, append_record, atomic_write, jsonable, read_records, resume_records, write_json_atomic
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig
from sortenv.team import TeamModel

__all__ = ["AGENTS", "Settings", "TeammateWorld", "informed_response", "run", "run_to_goal", "score", "summarise",
           "team_goal", "teammate_agent"]

#: the agents of each teammate's runs (module docstring)
AGENTS = ("alone", "team", "naive", "oracle", "informed")


@dataclasses.dataclass(frozen=True)
class Settings:
    """Ad hoc teamwork: the learner watches each teammate of the population once and teams up."""

    teammates: tuple[str, ...] = ()
    """Teammates to meet (solvers.teammates.TEAMMATES; default: all of them, and with --sim mujoco those physics
    can express, solvers.teammates.physics_teammates())."""
    trials: int = 100
    """Evaluation runs of each agent per teammate."""
    n_balls: int = 12
    """Balls on the table."""
    learning_episodes: int = 1000
    """Interaction-learning episodes per teammate (horizon 3, random play: the paper's protocol)."""
    seed: int = 0
    """Master seed (the same plan and trial seeds as the main job's for the paper's expert)."""
    out: str = ""
    """Output folder (default results/ad_hoc, results/ad_hoc_mujoco with --sim mujoco)."""
    fresh: bool = False
    """Discard finished plans and trials in --out and start over."""
    quick: bool = False
    """Tiny settings for a smoke run (4 balls, 5 trials, 100 learning episodes; in MuJoCo 3 trials, 40 episodes)."""
    read_habits: bool = False
    """Read the teammate's habits at the table before planning (solvers.habits), off: the paper's method."""
    habit_episodes: int = HabitReading.episodes
    """Habit-reading episodes at the table per teammate (with --read-habits; horizon 3)."""
    habits_deployed: bool = False
    """Keep reading the teammate's habits while deployed, re-planning when its predicted policy changes."""
    sim: str = "discrete"
    """World: 'discrete' (the tabular envs) or 'mujoco' (physics, planned over the calibrated abstraction)."""
    physics_episodes: int = 1000
    """MuJoCo: interaction-learning episodes at the physics table (replaces --learning-episodes there)."""
    physics_interaction_penalty: float = -2.0
    """MuJoCo: the flat team reward per step in interaction states, the main job's physics choice (README, "The
    whole method in physics")."""
    calibration: str = ""
    """MuJoCo: physics calibration JSON (default: the package's, sortenv/data/physics_calibration.json)."""
    workers: int = 1
    """MuJoCo: processes for the physics runs (1: this one; 0: every core); the records do not depend on it."""
    rl: tuple[str, ...] = ()
    """RL baselines to train beside the training teammates and run with every teammate (PPO, MaskablePPO;
    solvers.ad_hoc_rl); off by default: the reference agents' records are unchanged either way."""
    rl_budget: int = 200_000
    """With --rl: env steps of training of each baseline (over all training teammates)."""
    rl_seed: int = 0
    """With --rl: the training seed (the algorithm, PyTorch, the envs and the draw of teammates)."""

    def __post_init__(self):
        bad = [n for n in self.teammates if n not in TEAMMATES]
        if bad:
            raise ValueError(f"--teammates={list(self.teammates)} is invalid: choose among {sorted(TEAMMATES)}")
        if self.trials < 1 or self.learning_episodes < 0 or self.n_balls < 1 or self.physics_episodes < 0:
            raise ValueError(f"--trials={self.trials} and --n-balls={self.n_balls} must be >= 1 and "
                             f"--learning-episodes={self.learning_episodes}, --physics-episodes={self.physics_episodes} >= 0")
        if self.habit_episodes < 0:
            raise ValueError(f"--habit-episodes={self.habit_episodes} is invalid: expected >= 0")
        if self.sim not in ("discrete", "mujoco"):
            raise ValueError(f"--sim={self.sim!r} is invalid: allowed 'discrete' or 'mujoco'")
        if self.sim == "mujoco":
            self._check_physics()
        self._check_rl()

    def _check_rl(self) -> None:
        """Refuse what the RL baselines cannot run: an algorithm they do not set up, a budget of nothing, physics."""
        from solvers.ad_hoc_rl import RL_ALGOS

        bad = [a for a in self.rl if a not in RL_ALGOS]
        if bad or len(set(self.rl)) != len(self.rl):
            raise ValueError(f"--rl={','.join(self.rl)} is invalid: choose among {','.join(RL_ALGOS)}, each once "
                             "(DQN reads a one-hot observation the ad hoc runner does not make)")
        if self.rl_budget < 1:
            raise ValueError(f"--rl-budget={self.rl_budget} is invalid: expected at least 1 env step")
        if self.rl and self.sim == "mujoco":
            raise ValueError("--rl trains in the discrete env (solvers.ad_hoc_rl): use it without --sim mujoco")

    def _check_physics(self) -> None:
        """Refuse, by name and reason, what the MuJoCo world cannot run faithfully."""
        gaps = [physics_gap(TEAMMATES[n]) for n in self.teammates]
        if any(gaps):
            raise ValueError("; ".join(g for g in gaps if g) + f" (physics runs {list(physics_teammates())})")
        if self.read_habits or self.habits_deployed:
            raise ValueError("--read-habits and --habits-deployed read the teammate beside the learner in the discrete "
                             "env (solvers.habits); the physics table has no such protocol yet: use them without --sim mujoco")
        if self.workers < 0:
            raise ValueError(f"--workers={self.workers} is invalid: expected >= 0 (0: every core)")

    def habit_reading(self) -> HabitReading | None:
        """The plan's ``read_habits=`` (None: off)."""
        return HabitReading(episodes=self.habit_episodes) if self.read_habits else None

    @property
    def mujoco(self) -> bool:
        return self.sim == "mujoco"

    @property
    def episodes(self) -> int:
        """The interaction-learning episodes of this world."""
        return self.physics_episodes if self.mujoco else self.learning_episodes

    def resolved(self) -> Settings:
        """``--quick`` applied and the defaults of ``--teammates`` and ``--out`` filled in."""
        cfg = self
        if cfg.quick:
            cfg = dataclasses.replace(cfg, n_balls=4, trials=3, physics_episodes=min(cfg.physics_episodes, 40)) \
                if cfg.mujoco else dataclasses.replace(cfg, n_balls=4, trials=5, learning_episodes=100)
        if not cfg.teammates:
            cfg = dataclasses.replace(cfg, teammates=physics_teammates() if cfg.mujoco else tuple(TEAMMATES))
        if not cfg.out:
            cfg = dataclasses.replace(cfg, out="results/ad_hoc" + ("_mujoco" if cfg.mujoco else ""))
        return cfg


# ----------------------------------------------------------------------------- agents and runs
class TeammateWorld(DiscreteWorld):
    """The discrete world of a teammate of the population: :class:`~solvers.worlds.DiscreteWorld` over
    ``mate.config(base)`` (its solo demonstration is the one of :func:`solvers.method.watch`, where a
    habit shown only beside another robot cannot show), whose teammate can also be watched working at
    the table beside the learner, habit included (:meth:`teammate_at_table`, for :mod:`solvers.habits`)."""

    def __init__(self, mate: Teammate, base: TaskConfig | None = None):
        super().__init__(mate.config(base))
        self.mate = mate

    def teammate_at_table(self, team: TeamModel):
        """``(env, agent)``: the two-robot env of ``team`` and the teammate acting there by its true policy."""
        from sortenv.discrete_team_v0 import parallel_env

        if team.config != self.config:
            raise ValueError("teammate_at_table: the team model's configuration is not this world's")
        return parallel_env(team.config, model=team), teammate_agent(self.mate, team, SoloModel(team.config))


def teammate_agent(mate: Teammate, team: TeamModel, solo: SoloModel):
    """The teammate in the two-robot env: the optimal policy of its weights (:class:`ExpertAgent`),
    with its habit (:func:`solvers.teammates.habit_policy`) where it has one."""
    expert = ExpertAgent(solo)
    if mate.habit is None:
        return expert
    return bdm.JointPolicyAgent(team, teammate_policy(mate, team, expert), role="expert")


def team_goal(team: TeamModel) -> np.ndarray:
    """``(S,)`` the joint states of ``team`` where nothing its teammate wants is left undone
    (:func:`solvers.teammates.goal_states` over both robots' hands): where a run ends."""
    held = team.fields[:, [team.codec.names.index("held_E"), team.codec.names.index("held_L")]]
    return goal_states(team.task, team.left, held)


def teammate_policy(mate: Teammate, team: TeamModel, expert: ExpertAgent) -> np.ndarray:
    """The teammate's true policy over joint states ``(S,)``."""
    return habit_policy(team, mate.habit, bdm.expert_joint_policy(team, expert.policy))


def informed_response(team: TeamModel, policy: np.ndarray, *, collision_cost: float | None = None,
                      epsilon: float = 1e-4) -> bdm.BestResponse:
    """The best response to the teammate's true joint ``policy`` under the true interaction model
    and the true weights (evaluation only: it reads the hidden truth)."""
    t0 = time.perf_counter()
    jm = bdm.JointModel(team, team.task.weights, collision_cost=collision_cost)
    P, R = jm.best_response_mdp(policy, team.outcome_prob)
    build = time.perf_counter() - t0
    res = mdp.value_iteration(P, R, discount=jm.discount, epsilon=epsilon)
    return bdm.BestResponse(policy=res.policy, V=res.V, Q=np.empty((0, 0)), states=R.shape[0], nonzeros=int(P.nnz),
                            build_seconds=build, solve_seconds=time.perf_counter() - t0 - build,
                            iterations=res.iterations)


def score(task, sorted_into) -> tuple[int, int, int]:
    """``(as wanted, wanted in all, unwanted)``: balls of wanted colors in their wanted bins, balls of
    wanted colors at the start, and balls in a bin the teammate's weights say no to (weight < 0)."""
    into = np.asarray(sorted_into)
    want = wanted_bins(task)
    colors = np.flatnonzero(want >= 0)
    w = task.weights[task.sort_feature]
    return (int(into[colors, want[colors]].sum()), int(np.asarray(task.counts)[colors].sum()),
            int(into[w < 0].sum()))


def run_to_goal(env, goal: np.ndarray, expert, learner=None, *, seed: int) -> dict:
    """One run of ``expert`` alone (``learner`` None: ``BallSort-v0``) or with ``learner`` (the two-robot
    env) until ``goal[state]`` holds (a state index array of the env's states) or the env ends; a
    learner's ``reset()`` is called first and its ``observe(prev_infos, actions, infos)`` after every
    joint step, when it has them (as :func:`solvers.evaluate.run_team` does)."""
    out = env.reset(seed=seed)
    obs, info = out if learner is None else (out[0], out[1]["expert"])
    infos = out[1]
    reset_agent(learner)
    steps, reached = 0, bool(goal[info["state"]])
    while not reached:
        if learner is None:
            obs, _, term, trunc, info = env.step(expert.act(obs))
            over = term or trunc
        else:
            obs, _, infos = team_step(env, obs, infos, expert, learner)
            info, over = infos["expert"], not env.agents
        steps += 1
        reached = bool(goal[info["state"]])
        if over:
            break
    good, wanted, bad = score(env.task, info["sorted_into"])
    return {"time": float(info["elapsed_time"]), "steps": steps, "reached": reached, "as_wanted": good,
            "wanted": wanted, "unwanted": bad, "ok": bool(reached and good == wanted and bad == 0),
            "collisions_minor": int(info.get("collisions_minor", 0)), "collisions_major": int(info.get("collisions_major", 0))}


def _pairs(mate: Teammate, p: Plan, team: TeamModel, solo: SoloModel, informed: bdm.BestResponse, *,
           habits_deployed: bool = False) -> dict:
    mate_agent = teammate_agent(mate, team, solo)
    learner = deployed_habit_learner(p, team) if habits_deployed else deployed_learner(p, team)
    return {"alone": (ExpertAgent(solo), None), "team": (mate_agent, learner),
            "naive": (mate_agent, ExpertAgent(solo, weights=p.weights)),
            "oracle": bdm.oracle_agents(team, p.oracle_policy),
            "informed": (mate_agent, bdm.JointPolicyAgent(team, informed.policy, role="learner"))}


def _trials(mate: Teammate, p: Plan, cfg: Settings, done: dict, on_done) -> None:
    """Every run of one teammate not in ``done`` (``{(agent, trial): record}``), ``on_done`` after each
    (in MuJoCo: :func:`solvers.ad_hoc_physics.physics_trials`)."""
    if cfg.mujoco:
        from solvers.ad_hoc_physics import physics_trials

        return physics_trials(mate, p, cfg, done, on_done, AGENTS)
    from sortenv.discrete_solo import BallSortEnv
    from sortenv.discrete_team_v0 import parallel_env

    tc = p.config
    solo, team = SoloModel(tc), TeamModel(tc)
    expert = ExpertAgent(solo)
    informed = informed_response(team, teammate_policy(mate, team, expert))
    pairs = _pairs(mate, p, team, solo, informed, habits_deployed=cfg.habits_deployed)
    goals = {"solo": goal_states(team.task, solo.left, solo.held[:, None]), "team": team_goal(team)}
    envs = {"solo": BallSortEnv(tc, model=solo), "team": parallel_env(tc, model=team)}
    for i, s in enumerate(trial_seeds(cfg.seed, cfg.trials)):
        for agent in AGENTS:
            if (agent, i) in done:
                continue
            e, l = pairs[agent]
            kind = "solo" if l is None else "team"
            on_done(agent, i, run_to_goal(envs[kind], goals[kind], e, l, seed=int(s)))


# ----------------------------------------------------------------------------- the job
#: the settings of the MuJoCo world only (not in a discrete key: the keys of before physics)
_PHYSICS_ONLY = ("sim", "physics_episodes", "physics_interaction_penalty", "calibration")


def _key(cfg: Settings) -> str:
    """A hash of the settings a record or plan depends on (not which teammates, where, --fresh or --workers, nor
    the RL baselines': their records carry a key of their own, :func:`_rl_runs`, so --rl reuses the plans and runs);
    in MuJoCo not --trials either (the trial seeds of fewer runs are the first of more, so a run of 30 extends
    to 100) and the calibration planned over instead of --calibration's path."""
    import hashlib
    import json

    skip = ("teammates", "out", "fresh", "quick", "workers", "rl", "rl_budget", "rl_seed") \
        + (() if cfg.read_habits else ("read_habits", "habit_episodes")) \
        + (() if cfg.habits_deployed else ("habits_deployed",)) \
        + (("trials", "learning_episodes", "calibration") if cfg.mujoco else _PHYSICS_ONLY)
    keep = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in skip}  # off: the keys of before habit reading
    if cfg.mujoco:
        from solvers.ad_hoc_physics import calibration_key

        keep["calibration"] = calibration_key(cfg)
    return hashlib.sha256(json.dumps(keep, sort_keys=True, default=list).encode()).hexdigest()[:16]


def teammate_key(cfg: Settings, mate: Teammate, settings_key: str | None = None) -> str:
    """The key of ``mate``'s plan and runs: :func:`_key` of the settings (``settings_key`` when the caller has
    it: in MuJoCo it reads both calibrations), the teammate's name and a hash of its definition as the world
    expresses it (its task, :func:`solvers.teammates.physics_config` in MuJoCo, and its habit), so that a
    teammate defined anew is planned and run anew, never read back from its old definition."""
    import hashlib
    import json

    from solvers.teammates import physics_config

    base = TaskConfig(n_balls=cfg.n_balls)
    task = physics_config(mate, base) if cfg.mujoco else mate.config(base)
    blob = json.dumps({"task": task.to_dict(), "habit": mate.habit}, sort_keys=True, default=jsonable)
    return f"{settings_key or _key(cfg)}-{mate.name}-{hashlib.sha256(blob.encode()).hexdigest()[:12]}"


def _plan_for(mate: Teammate, cfg: Settings, out: Path, key: str, log) -> Plan:
    """The learner's plan for ``mate``: read back from ``plans/<name>.npz`` when it was made with ``key`` (these
    settings and this definition of the teammate, :func:`teammate_key`), else made now (watch once, IRL,
    interaction learning, best response, oracle) and saved."""
    path = out / "plans" / f"{mate.name}.npz"
    if path.is_file() and not cfg.fresh:
        try:
            p = Plan.load(path)
            if p.key == key:
                return p
        except ArtifactError as exc:
            log(f"  {path} is unreadable ({exc}): planning again")
    if cfg.mujoco:
        from solvers.ad_hoc_physics import physics_world

        world = physics_world(mate, cfg, log=log)
    else:
        world = TeammateWorld(mate, TaskConfig(n_balls=cfg.n_balls))
    p = dataclasses.replace(plan(world, seed=cfg.seed, episodes=cfg.episodes,
                                 read_habits=cfg.habit_reading(), log=lambda *a: None), key=key)
    p.save(path)
    return p


def run(cfg: Settings, *, command: str = "ballsort ad-hoc", log=print) -> dict:
    """Every teammate of ``cfg.teammates``: plan, runs (resumed from ``trials.jsonl``), summary,
    table, plot and ``results.json`` under ``cfg.out``."""
    cfg = cfg.resolved()
    out, t0 = Path(cfg.out), time.perf_counter()
    path = out / "trials.jsonl"
    settings = _key(cfg)
    keys = {name: teammate_key(cfg, teammate(name), settings) for name in cfg.teammates}
    done: dict[str, dict] = {name: {} for name in keys}
    for r in resume_records(path, keys.values(), fresh=cfg.fresh):
        if r.get("teammate") in keys and r["key"] == keys[r["teammate"]]:
            done[r["teammate"]][(r["agent"], r["trial"])] = r
    if any(done.values()):
        log(f"resuming: {sum(map(len, done.values()))} finished runs read back from {path}")
    runs, plans = {}, {}
    models = _rl_models(cfg, out, log)
    for name in cfg.teammates:
        mate, key = teammate(name), keys[name]
        tp = time.perf_counter()
        if cfg.mujoco:
            log(f"  {name}: watching, learning and planning in physics (or reading the plan back)")
        p = plans[name] = _plan_for(mate, cfg, out, key, log)
        mine = done[name]

        def on_done(agent, i, rec, name=name, mine=mine, key=key):
            rec = rec | {"teammate": name, "agent": agent, "trial": i, "key": key}
            append_record(path, rec)
            mine[(agent, i)] = rec

        _trials(mate, p, cfg, mine, on_done)
        runs[name] = {a: [mine[(a, i)] for i in range(cfg.trials)] for a in AGENTS}
        if models:
            runs[name] |= _rl_runs(mate, models, cfg, path, key, log)
        log(f"  {name}: planned and ran in {time.perf_counter() - tp:.0f} s")
    summ = summarise(cfg, runs, plans, models)
    text = markdown(cfg, summ, command)
    log(text)
    write_json_atomic(out / "results.json", {"settings": dataclasses.asdict(cfg),
                                             "versions": versions(*(("mujoco",) if cfg.mujoco else ())),
                                             "command": command, "summary": summ,
                                             "wall_seconds": time.perf_counter() - t0})
    atomic_write(out / "summary.md", lambda fh: fh.write(text))
    plot(out, summ, "MuJoCo" if cfg.mujoco else "")
    log(f"wrote {out / 'results.json'}, {out / 'summary.md'}, {out / 'ad_hoc.png'}")
    return summ


def _rl_models(cfg: Settings, out: Path, log) -> dict:
    """``{algo: {"model", "record", "ref"}}`` for ``--rl`` (empty when off): each baseline trained beside the
    training teammates, or read back (:func:`solvers.ad_hoc_rl.trained_model`), and a training teammate's env
    to check every evaluated teammate's spaces against."""
    if not cfg.rl:
        return {}
    from solvers.ad_hoc_rl import member, trained_model
    from solvers.teammates import teammates

    ref = member(teammates("train")[0], TaskConfig(n_balls=cfg.n_balls))
    models = {}
    for algo in cfg.rl:
        model, rec = trained_model(cfg, algo, out, log)
        models[algo] = {"model": model, "record": rec, "ref": ref}
    return models


def _rl_runs(mate: Teammate, models: dict, cfg: Settings, path: Path, key: str, log) -> dict:
    """``{agent: records}`` of the RL baselines beside ``mate`` (none for a teammate whose spaces differ), resumed
    from ``trials.jsonl``: their records' key is the run's and the model's, so the reference agents' resume
    never reads them and a retrained model's runs are made again."""
    from solvers.ad_hoc_rl import agent_name, rl_key, rl_trials

    keys = {agent_name(a): f"{key}-rl-{rl_key(cfg, a)}" for a in models}
    mine = {(r["agent"], r["trial"]): r for r in read_records(path, keys.values()) if r["teammate"] == mate.name}
    if mine:
        log(f"  {mate.name}: {len(mine)} finished RL runs read back")

    def on_done(agent, i, rec):
        rec = rec | {"teammate": mate.name, "agent": agent, "trial": i, "key": keys[agent]}
        append_record(path, rec)
        mine[(agent, i)] = rec

    ref = next(iter(models.values()))["ref"]
    gaps = rl_trials(mate, {a: m["model"] for a, m in models.items()}, cfg, mine, on_done, ref=ref)
    for algo, gap in gaps.items():
        if gap:
            models[algo].setdefault("skipped", {})[mate.name] = gap
            log(f"  {mate.name}: {algo} not run: {gap}")
    return {agent_name(a): [mine[(agent_name(a), i)] for i in range(cfg.trials)] for a, g in gaps.items() if not g}


# ----------------------------------------------------------------------------- the report
def _stats(rs: list[dict]) -> dict:
    t = np.array([r["time"] for r in rs])
    return {"time_mean": float(t.mean()), "time_std": float(t.std(ddof=1)) if len(t) > 1 else 0.0,
            "ok": int(sum(r["ok"] for r in rs)), "reached": int(sum(r["reached"] for r in rs)),
            "minor": int(sum(r["collisions_minor"] for r in rs)), "major": int(sum(r["collisions_major"] for r in rs)),
            "runs": len(rs)}


def _mate_goals(per: dict, trials: int) -> dict:
    team, alone, orc, inf = per["team"], per["alone"], per["oracle"], per["informed"]
    return {"faster_than_alone": team["time_mean"] < alone["time_mean"],
            "within_5_percent_of_oracle": team["time_mean"] <= 1.05 * orc["time_mean"],
            "sorted_as_wanted_95": team["ok"] >= 0.95 * trials, "no_major": team["major"] == 0,
            "team_over_oracle": team["time_mean"] / orc["time_mean"],
            "team_over_informed": team["time_mean"] / inf["time_mean"],
            "saving_vs_alone": 1.0 - team["time_mean"] / alone["time_mean"]}


def summarise(cfg: Settings, runs: dict, plans: dict, models: dict | None = None) -> dict:
    """Per teammate: each agent's statistics, the plan's figures and the issue's goals; and how many
    teammates of each split meet each goal (with ``models``, the RL baselines', :func:`_rl_summary`)."""
    mates = {}
    for name, by_agent in runs.items():
        per = {a: _stats(rs) for a, rs in by_agent.items()}
        p = plans[name]
        mates[name] = {"split": TEAMMATES[name].split, "doc": TEAMMATES[name].doc, "agents": per,
                       "goals": _mate_goals(per, cfg.trials), "weights_learned": np.round(p.weights, 3).tolist(),
                       "weights_true": list(p.config.weights), "divergence": p.info["divergence"],
                       "linf": p.info["curves"]["random"][-1] if p.info["curves"]["random"] else None}
        if cfg.mujoco:
            mates[name] |= {"floor": {a: int(sum(r.get("floor", 0) for r in rs)) for a, rs in by_agent.items()},
                            "unmodelled_collisions": p.info.get("unmodelled_collisions")}
        if "habits" in p.info:
            h = p.info["habits"]
            mates[name]["habits"] = {k: h[k] for k in ("observations", "agree_with_irl", "classes_seen",
                                                        "fine_classes_overridden", "states_overridden", "departures")}
    names = ("faster_than_alone", "within_5_percent_of_oracle", "sorted_as_wanted_95", "no_major")
    tally = {split: {g: sum(m["goals"][g] for m in mates.values() if m["split"] == split) for g in names}
             | {"teammates": sum(m["split"] == split for m in mates.values())} for split in ("train", "held_out")}
    out = {"teammates": mates, "goals_met": tally}
    if models:
        out["rl"] = _rl_summary(cfg, mates, models, names)
    return out


def _rl_summary(cfg: Settings, mates: dict, models: dict, names: tuple) -> dict:
    """Per RL baseline: its training record, the issue's goals per teammate (its runs in the team's place,
    against the same alone, oracle and informed runs), the teammates it was not run with and why, and the tally
    per split.  Also writes each teammate's ``rl`` entry (the goals by algorithm)."""
    from solvers.ad_hoc_rl import agent_name

    out = {}
    for algo, m in models.items():
        goals = {}
        for name, mt in mates.items():
            a = mt["agents"]
            if agent_name(algo) in a:
                goals[name] = _mate_goals(a | {"team": a[agent_name(algo)]}, cfg.trials)
                mt.setdefault("rl", {})[algo] = goals[name]
        tally = {split: {g: sum(goals[n][g] for n in goals if mates[n]["split"] == split) for g in names}
                 | {"teammates": sum(mates[n]["split"] == split for n in goals)} for split in ("train", "held_out")}
        rec = {k: v for k, v in m["record"].items() if k != "key"}
        out[algo] = {"training": rec, "goals_met": tally, "not_run": m.get("skipped", {})}
    return out


def _row(name: str, m: dict, trials: int) -> list:
    a, g = m["agents"], m["goals"]
    t = {k: f"{v['time_mean']:.1f}" for k, v in a.items()}
    return [name, m["split"], t["alone"], f"{a['team']['time_mean']:.1f} +- {a['team']['time_std']:.1f}", t["oracle"],
            t["informed"], t["naive"], f"{100 * g['saving_vs_alone']:.1f} %", f"{g['team_over_oracle']:.3f}",
            f"{g['team_over_informed']:.3f}",
            f"{a['team']['ok']}/{trials}", f"{a['team']['minor']} / {a['team']['major']}",
            f"{a['naive']['ok']}/{trials}", f"{a['naive']['major']}", f"{100 * m['divergence']:.2f} %"]


def markdown(cfg: Settings, summ: dict, command: str = "ballsort ad-hoc") -> str:
    head = ["teammate", "split", "alone (s)", "team (s)", "oracle (s)", "informed (s)", "naive (s)", "saved",
            "team / oracle", "team / informed", "team as wanted", "team minor / major", "naive as wanted", "naive major",
            "IRL divergence"]
    rows = [_row(n, m, cfg.trials) for n, m in summ["teammates"].items()]
    habits = f", habit reading ({cfg.habit_episodes} episodes at the table)" if cfg.read_habits else ""
    habits += ", habits read while deployed" if cfg.habits_deployed else ""
    world = " in physics (MuJoCo)" if cfg.mujoco else ""
    where = " at the physics table" if cfg.mujoco else ""
    lines = [f"# Ad hoc teamwork{world}: {len(rows)} teammates, {cfg.n_balls} balls, {cfg.trials} runs each, "
             f"{cfg.episodes} learning episodes{where}{habits}, seed {cfg.seed}", "",
             f"`{' '.join([command, *sys.argv[1:]])}`", "",
             table(rows, head), "", *_physics_notes(cfg, summ), "Goals met (of the teammates in each split):", ""]
    for split, t in summ["goals_met"].items():
        n = t["teammates"]
        if n:
            lines.append(f"- {split}: faster than alone {t['faster_than_alone']}/{n}, within 5 % of the oracle "
                         f"{t['within_5_percent_of_oracle']}/{n}, as wanted in >= 95 % of runs "
                         f"{t['sorted_as_wanted_95']}/{n}, no major collision {t['no_major']}/{n}")
    lines += _rl_markdown(cfg, summ)
    read = {n: m["habits"] for n, m in summ["teammates"].items() if "habits" in m}
    if read:
        lines += ["", "Habit reading (teammate actions seen at the table, share as IRL predicts, fine classes and joint "
                  "states now predicted from what it did):", ""]
        lines += [f"- {n}: {h['observations']} actions, {100 * h['agree_with_irl']:.1f} % as IRL predicts, "
                  f"{h['fine_classes_overridden']} fine classes ({h['states_overridden']} joint states) overridden"
                  for n, h in read.items()]
    return "\n".join(lines) + "\n"


def _rl_markdown(cfg: Settings, summ: dict) -> list[str]:
    """The RL baselines' table (none without --rl): per teammate and baseline the issue's metrics beside the
    teammate alone, the oracle and the reference learner's team, then the goals met per split."""
    if "rl" not in summ:
        return []
    from solvers.ad_hoc_rl import agent_name

    head = ["teammate", "split", "agent", "time (s)", "alone (s)", "oracle (s)", "team (s)", "/ oracle", "saved",
            "as wanted", "goal reached", "minor / major"]
    rows = []
    for name, m in summ["teammates"].items():
        a = m["agents"]
        for algo in summ["rl"]:
            r = a.get(agent_name(algo))
            if r is None:
                continue
            g = m["rl"][algo]
            rows.append([name, m["split"], algo, f"{r['time_mean']:.1f} +- {r['time_std']:.1f}",
                         f"{a['alone']['time_mean']:.1f}", f"{a['oracle']['time_mean']:.1f}",
                         f"{a['team']['time_mean']:.1f}", f"{g['team_over_oracle']:.3f}",
                         f"{100 * g['saving_vs_alone']:.1f} %", f"{r['ok']}/{cfg.trials}", f"{r['reached']}/{cfg.trials}",
                         f"{r['minor']} / {r['major']}"])
    lines = ["", f"RL baselines trained beside the training teammates ({cfg.rl_budget:,} env steps, seed {cfg.rl_seed}; "
             "the reloaded model, deterministic), run with each teammate in the team's place:", "", table(rows, head), ""]
    for algo, r in summ["rl"].items():
        tr = r["training"]
        lines.append(f"- {algo} (trained on {', '.join(tr['trained_on'])}: {tr['timesteps']:,} env steps, "
                     f"{tr['train_seconds']:.0f} s): " + "; ".join(
                         f"{split} faster than alone {t['faster_than_alone']}/{t['teammates']}, within 5 % of the "
                         f"oracle {t['within_5_percent_of_oracle']}/{t['teammates']}, as wanted in >= 95 % "
                         f"{t['sorted_as_wanted_95']}/{t['teammates']}, no major {t['no_major']}/{t['teammates']}"
                         for split, t in r["goals_met"].items() if t["teammates"]))
        lines += [f"  - not run with {n}: {why}" for n, why in r["not_run"].items()]
    return lines


def _physics_notes(cfg: Settings, summ: dict) -> list[str]:
    """What the MuJoCo table's figures mean where they differ from the discrete ones (none in discrete)."""
    if not cfg.mujoco:
        return []
    floor = ", ".join(f"{n} {m['floor']['team']}/{m['floor']['naive']}" for n, m in summ["teammates"].items())
    return ["Oracle and informed are planned under the physics calibration's interaction model (the measured "
            "frequencies) and run in physics; balls on the floor in all runs (team / naive): " + floor + ".", ""]


def plot(out: Path, summ: dict, world: str = "") -> Path:
    """Mean task time of each agent per teammate (bars), one group per teammate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summ["teammates"])
    agents = [a for a in summ["teammates"][names[0]]["agents"] if all(a in m["agents"] for m in summ["teammates"].values())]
    fig, ax = plt.subplots(figsize=(1.4 * len(names) + 2.5, 3.8))
    width = 0.8 / len(agents)
    for k, agent in enumerate(agents):
        y = [summ["teammates"][n]["agents"][agent]["time_mean"] for n in names]
        ax.bar(np.arange(len(names)) + (k - (len(agents) - 1) / 2) * width, y, width, label=agent)
    ax.set_xticks(np.arange(len(names)))
    ax.set_xticklabels([f"{n}\n({summ['teammates'][n]['split']})" for n in names], fontsize=8)
    ax.set_ylabel("time until the teammate's goal (s)")
    ax.set_title("Ad hoc teamwork: the learner with each teammate" + (f" ({world})" if world else ""))
    ax.legend(fontsize=8, ncol=len(agents))
    path = atomic_write(out / "ad_hoc.png", lambda fh: fig.savefig(fh, dpi=110, bbox_inches="tight", format="png"), binary=True,
               suffix=".tmp.png")
    plt.close(fig)
    return path
