"""Reading a teammate's habits from what it does at the table: a posterior over its policy in joint states.

The learner learns the teammate's reward from one solo demonstration (MaxEnt IRL), so what it knows of
the teammate's policy over joint states is the IRL policy on the teammate's local view
(:func:`solvers.ba_dec_mdp.expert_joint_policy`): it assumes the teammate does beside the learner what
it would do alone.  A habit that shows only when the other robot is at the table (``arm_out``,
:mod:`solvers.teammates`) is invisible in that demonstration.  Habit reading watches the teammate
work at the table beside the learner and corrects the IRL policy where what it does departs from it:

* **Observations** (:func:`watch_at_table`): episodes of the interaction-learning protocol (start in
  a random interaction state, both robots at the table, ``horizon`` joint steps, end on a collision)
  in which the teammate acts by its *own* policy while the learner plays random learning actions
  (:data:`solvers.ba_dec_mdp.LEARNING_ACTIONS`, so its arm is often out over the table); each step
  records the joint state and the action the teammate chose (the action, not its outcome: a slip
  is the dynamics', not a habit).  The paper's random protocol does put both robots at the table,
  but both act at random there, so it shows the interactions' outcomes and never the teammate's habits.
* **Classes** (:func:`habit_classes`): joint states with the same teammate fields (location, arm,
  what it holds, en route or not), the same view of the other robot (at the table, its arm), whether
  balls are left on the table, whether the arms are locked, and the same IRL-predicted action.  The
  ball counts are left out, so a few hundred observations speak for thousands of joint states; the
  IRL action is in, so a class's prior is one action.
  Each class is split further by which colors are left on the table (*fine classes*, one flag per
  color), for habits that depend on it (a teammate that puts a ball back while red is left).
* **Prior and posterior** (:class:`HabitModel`): per fine class a Dirichlet over the teammate's
  actions with ``trust`` pseudo-counts on IRL's action and ``other`` on each other action (the IRL
  policy is the prior mean), updated by the actions observed in the fine class, each counting 1,
  and by those observed in the rest of its class, each counting ``share`` and all of them together at
  most ``cap`` (partial pooling: a fine class never observed predicts from its class, and its own
  observations outweigh the rest of its class once it has enough; ``share=0`` keeps the fine classes
  apart, ``share=1`` with an infinite ``cap`` pools the whole class).
* **When it overrides IRL**: at joint state ``s`` the prediction is the action the teammate's action
  mask allows of largest posterior mean in ``s``'s fine class, when that mean is larger than IRL's
  action's; IRL's action otherwise.  So an action replaces IRL's only once its weighted count exceeds
  IRL's by more than ``trust - other`` (defaults: 5 departures seen in the fine class itself, or 10
  in the rest of its class, with none agreeing).  Where every observation agrees with IRL (or none
  was made) IRL's action has the largest posterior mean everywhere, so the prediction is IRL's
  exactly and habit reading is a no-op for a teammate that behaves as IRL predicts (tested).

While deployed, :class:`HabitReadingLearner` (:func:`deployed_habit_learner` of a plan) goes on
counting what the teammate does in every joint step and re-plans its best response whenever the
teammate's predicted policy changes, so a habit can also be read at work, without episodes before.

:func:`read_habits` runs it all in a world that can show its teammate at the table (a world with
``teammate_at_table(team) -> (env, agent)``, e.g. :class:`solvers.ad_hoc.TeammateWorld`; a plain
:class:`~solvers.worlds.DiscreteWorld`, whose teammate is its true expert, too) and is what
:func:`solvers.method.plan` calls with ``read_habits=``.  It is off by default there: the main job's
world (and the MuJoCo world) has no protocol in which the teammate works beside the learner, the
episodes are extra time at the table, and the paper's method and figures stay as they were.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from solvers import ba_dec_mdp as bdm
from sortenv.team import OUTCOMES, TeamModel

__all__ = ["CLASS_FIELDS", "HABIT_STREAM", "HabitModel", "HabitReading", "HabitReadingLearner", "deployed_habit_learner",
           "fine_classes", "habit_classes", "habit_reading", "read_habits", "watch_at_table"]

#: the fields of a habit class (:func:`habit_classes`), then the IRL-predicted action
CLASS_FIELDS = ("location_E", "arm_E", "held_E", "en_route_E", "other_at_table", "arm_L", "balls_left", "locked")
#: the random stream of habit reading, spawned from the master seed (``SeedSequence([master, HABIT_STREAM])``;
#: not one of :data:`solvers.method.PHASES`, so the other phases' seeds stay the paper's)
HABIT_STREAM = 15


@dataclasses.dataclass(frozen=True)
class HabitReading:
    """Settings of habit reading (:func:`read_habits`).

    ``episodes`` at the table of up to ``horizon`` joint steps each; ``trust`` pseudo-counts of each
    class's Dirichlet prior on IRL's action and ``other`` on each other action (``trust > other > 0``);
    ``share`` the weight in a fine class of an observation made in the rest of its class (0 to 1), and
    ``cap`` the most all of those weigh together (``>= 0``, ``inf`` allowed)."""

    episodes: int = 300
    horizon: int = 3
    trust: float = 5.0
    other: float = 0.5
    share: float = 0.5
    cap: float = 10.0

    def __post_init__(self):
        if self.episodes < 0 or self.horizon < 1:
            raise ValueError(f"HabitReading: episodes={self.episodes} must be >= 0 and horizon={self.horizon} >= 1")
        if not (np.isfinite(self.trust) and self.other > 0 and self.trust > self.other):
            raise ValueError(f"HabitReading: trust={self.trust!r} and other={self.other!r} are invalid: the prior "
                             "needs trust > other > 0 (pseudo-counts on IRL's action and on each other action)")
        if not 0.0 <= self.share <= 1.0:
            raise ValueError(f"HabitReading: share={self.share!r} is invalid: the weight of an observation in the rest "
                             "of a fine class's class is in [0, 1]")
        if not self.cap >= 0:
            raise ValueError(f"HabitReading: cap={self.cap!r} is invalid: the most the rest of a class weighs is >= 0")


def habit_reading(option) -> HabitReading | None:
    """``plan``'s ``read_habits=`` as settings: ``None``/``False`` off, ``True`` the defaults, or a :class:`HabitReading`."""
    if option is None or option is False:
        return None
    if option is True:
        return HabitReading()
    if isinstance(option, HabitReading):
        return option
    raise ValueError(f"read_habits={option!r} is invalid: allowed None, False, True or a solvers.habits.HabitReading")


def _class_columns(team: TeamModel) -> np.ndarray:
    """``(S, len(CLASS_FIELDS))`` the class fields of every joint state."""
    t, F, names = team.task, team.fields, team.codec.names
    col = {n: F[:, names.index(n)] for n in ("location_E", "arm_E", "held_E", "location_L", "arm_L")}
    return np.stack([col["location_E"], col["arm_E"], col["held_E"], team.transit[0] > 0,
                     (col["location_L"] == t.TABLE) & (team.transit[1] == 0), col["arm_L"],
                     team.left.sum(axis=1) > 0, team.locked], axis=1).astype(np.int64)


def habit_classes(team: TeamModel, expert_policy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(classes, keys)``: ``classes[s]`` the habit class of joint state ``s`` (``(S,)``) and ``keys[k]``
    the class's :data:`CLASS_FIELDS` values then its IRL action (``(K, len(CLASS_FIELDS) + 1)``);
    ``expert_policy`` is the IRL-predicted teammate action per joint state ``(S,)``."""
    pi = np.asarray(expert_policy)
    if pi.shape != (team.n_states,):
        raise ValueError(f"expert_policy has shape {pi.shape}, expected ({team.n_states},) over joint states")
    if pi.size and (pi.min() < 0 or pi.max() >= team.n_actions):
        raise ValueError(f"expert_policy holds actions outside 0..{team.n_actions - 1}")
    cols = np.concatenate([_class_columns(team), pi.astype(np.int64)[:, None]], axis=1)
    keys, classes = np.unique(cols, axis=0, return_inverse=True)
    return classes.reshape(-1), keys


def fine_classes(team: TeamModel, classes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(fine, keys)``: ``fine[s]`` the fine class of joint state ``s`` (``(S,)``): its class
    (``classes``, :func:`habit_classes`) and which colors are left on the table; ``keys[f]`` the fine
    class's class then one flag per color (``(F, 1 + C)``)."""
    cols = np.concatenate([np.asarray(classes, dtype=np.int64)[:, None], (team.left > 0).astype(np.int64)], axis=1)
    keys, fine = np.unique(cols, axis=0, return_inverse=True)
    return fine.reshape(-1), keys


@dataclasses.dataclass
class HabitModel:
    """A Dirichlet posterior over the teammate's action per habit class, the IRL policy its prior mean.

    ``classes`` ``(S,)`` each joint state's class; ``keys`` ``(K, len(CLASS_FIELDS) + 1)`` the classes
    (:func:`habit_classes`); ``fine`` ``(S,)`` and ``fine_keys`` ``(F, 1 + C)`` the fine classes
    (:func:`fine_classes`); ``prior_action`` ``(S,)`` the IRL-predicted action per joint state;
    ``allowed`` ``(S, A)`` the teammate's action mask; ``counts`` ``(K, A)`` and ``fine_counts``
    ``(F, A)`` the actions observed per class and per fine class; ``prior`` the :class:`HabitReading`
    whose ``trust`` / ``other`` are the prior's pseudo-counts on IRL's action and on each other one,
    ``share`` the weight in a fine class of an observation made in the rest of its class and ``cap``
    the most they weigh together."""

    classes: np.ndarray
    keys: np.ndarray
    fine: np.ndarray
    fine_keys: np.ndarray
    prior_action: np.ndarray
    allowed: np.ndarray
    counts: np.ndarray
    fine_counts: np.ndarray
    prior: HabitReading = HabitReading()

    @classmethod
    def of(cls, team: TeamModel, expert_policy: np.ndarray, reading: HabitReading | None = None,
           **prior) -> HabitModel:
        """The prior: no observation yet, so the prediction is ``expert_policy`` (joint states ``(S,)``);
        its settings those of ``reading`` (default :class:`HabitReading`'s) with the ``prior`` fields
        given (``trust``, ``other``, ``share``, ``cap``) changed, and validated."""
        reading = dataclasses.replace(reading if reading is not None else HabitReading(), **prior)
        classes, keys = habit_classes(team, expert_policy)
        fine, fine_keys = fine_classes(team, classes)
        A = team.n_actions
        return cls(classes=classes, keys=keys, fine=fine, fine_keys=fine_keys,
                   prior_action=np.asarray(expert_policy, dtype=np.int64).copy(),
                   allowed=np.asarray(team.action_masks[0], dtype=bool), counts=np.zeros((len(keys), A)),
                   fine_counts=np.zeros((len(fine_keys), A)), prior=reading)

    @property
    def class_action(self) -> np.ndarray:
        """``(K,)`` IRL's action of each class (the prior's mode)."""
        return self.keys[:, -1]

    def observe(self, states, actions) -> None:
        """Count the teammate's ``actions`` taken in joint ``states`` (equal-length index arrays)."""
        s, a = np.asarray(states, dtype=np.int64).reshape(-1), np.asarray(actions, dtype=np.int64).reshape(-1)
        if s.shape != a.shape:
            raise ValueError(f"states {s.shape} and actions {a.shape} must have the same length")
        S, A = self.allowed.shape
        if s.size and (s.min() < 0 or s.max() >= S or a.min() < 0 or a.max() >= A):
            raise ValueError(f"observations out of range: states must be in 0..{S - 1} and actions in 0..{A - 1}")
        np.add.at(self.counts, (self.classes[s], a), 1.0)
        np.add.at(self.fine_counts, (self.fine[s], a), 1.0)

    def posterior_mean(self) -> np.ndarray:
        """``(F, A)`` the posterior mean of the teammate's action per fine class: the prior (``trust`` on
        IRL's action, ``other`` on each other), the fine class's counts, and the rest of its class's
        counts, each weighing ``share``, together at most ``cap``."""
        k, pr = self.fine_keys[:, 0], self.prior
        rest = self.counts[k] - self.fine_counts
        n = rest.sum(axis=1, keepdims=True)
        weight = np.minimum(pr.share * n, pr.cap)
        alpha = pr.other + self.fine_counts + np.divide(weight * rest, n, out=np.zeros_like(rest), where=n > 0)
        alpha[np.arange(len(alpha)), self.class_action[k]] += pr.trust - pr.other
        return alpha / alpha.sum(axis=1, keepdims=True)

    def policy(self) -> np.ndarray:
        """``(S,)`` the teammate's predicted action per joint state (module docstring: IRL's, unless an
        action its mask allows has a larger posterior mean in the state's fine class)."""
        mean = self.posterior_mean()[self.fine]  # (S, A)
        masked = np.where(self.allowed, mean, -1.0)
        best = masked.argmax(axis=1)
        ar = np.arange(len(best))
        override = masked[ar, best] > mean[ar, self.prior_action]
        return np.where(override, best, self.prior_action)

    def departures(self, action_names=None) -> list[dict]:
        """The fine classes whose prediction departs from IRL somewhere: their class's fields and which
        colors are left, IRL's action, the predicted action (the most common among the states changed),
        the fine class's and its class's counts and how many joint states changed."""
        pi = self.policy()
        changed = pi != self.prior_action
        name = (lambda a: action_names[int(a)]) if action_names is not None else int
        out = []
        for f in np.unique(self.fine[changed]):
            states = changed & (self.fine == f)
            k = self.fine_keys[f, 0]
            out.append({"class": dict(zip(CLASS_FIELDS, self.keys[k, :-1].tolist())),
                        "colors_left": self.fine_keys[f, 1:].tolist(), "irl_action": name(self.class_action[k]),
                        "predicted": name(np.bincount(pi[states], minlength=self.counts.shape[1]).argmax()),
                        "counts": {name(a): int(c) for a, c in enumerate(self.fine_counts[f]) if c},
                        "class_counts": {name(a): int(c) for a, c in enumerate(self.counts[k]) if c},
                        "states_changed": int(states.sum())})
        return out


def watch_at_table(env, teammate, *, episodes: int, rng: np.random.Generator, horizon: int = 3,
                   states: np.ndarray | None = None) -> dict:
    """Episodes at the table in the two-robot discrete ``env``: each starts in a random joint state of
    ``states`` (default the env's interaction states, both robots at the table, arms not locked), then
    for up to ``horizon`` joint steps the ``teammate`` (an agent with ``act(observation)``, the
    ``"expert"`` role) acts by its own policy and the learner takes a random learning action its mask
    allows; an episode ends early on a collision.  Returns ``{"states": (N,), "actions": (N,)``: the
    joint state before each step and the teammate's action there, ``"steps"``, ``"collisions"``
    (by outcome), ``"episodes"}``."""
    if episodes < 0 or horizon < 1:
        raise ValueError(f"episodes={episodes} must be >= 0 and horizon={horizon} >= 1")
    team: TeamModel = env.model
    if states is None:
        states = np.flatnonzero(team.interaction & ~team.locked & ~team.terminal)
    states = np.asarray(states, dtype=np.int64)
    if episodes and states.size == 0:
        raise ValueError("watch_at_table: no joint state to start an episode from")
    acts = np.array([team.task.actions.index(a) for a in bdm.LEARNING_ACTIONS])
    seen_s, seen_a = [], []
    collisions = dict.fromkeys(OUTCOMES[1:], 0)
    env.reset(seed=int(rng.integers(2**63)))
    if hasattr(teammate, "reset"):
        teammate.reset()
    for _ in range(episodes):
        obs, infos = env.reset(options={"state": int(rng.choice(states))})
        for _h in range(horizon):
            if not env.agents:
                break
            s = int(infos["expert"]["state"])
            aE = int(teammate.act(obs["expert"]))
            mask = np.asarray(infos["learner"]["action_mask"])
            aL = int(rng.choice(acts[mask[acts] == 1]))
            seen_s.append(s)
            seen_a.append(aE)
            obs, _, _, _, infos = env.step({"expert": aE, "learner": aL})
            outcome = infos["expert"]["collision"]
            if outcome != "none":
                collisions[outcome] += 1
                break
    return {"states": np.asarray(seen_s, dtype=np.int64), "actions": np.asarray(seen_a, dtype=np.int64),
            "steps": len(seen_s), "collisions": collisions, "episodes": episodes}


def _teammate_at_table(world, team: TeamModel):
    """``(env, agent)``: the world's two-robot env and its teammate acting there by its own policy."""
    if hasattr(world, "teammate_at_table"):
        return world.teammate_at_table(team)
    if getattr(world, "name", None) == "discrete":
        from solvers.agents import ExpertAgent
        from sortenv.discrete_team_v0 import parallel_env
        from sortenv.tabular import SoloModel

        return parallel_env(team.config, model=team), ExpertAgent(SoloModel(team.config))  # its true expert
    raise ValueError(f"read_habits needs a world whose teammate can be watched at the table (a discrete world, or one "
                     f"with teammate_at_table(team)); the {getattr(world, 'name', type(world).__name__)!r} world cannot")


def read_habits(world, team: TeamModel, expert_policy: np.ndarray, reading: HabitReading, *, seed: int,
                log=print) -> tuple[HabitModel, dict]:
    """Watch the world's teammate at the table (:func:`watch_at_table`, ``reading.episodes``; random
    stream ``SeedSequence([seed, HABIT_STREAM])``) and return the :class:`HabitModel` over
    ``expert_policy`` (IRL's prediction per joint state ``(S,)``) updated by what it did, and the
    JSON-ready record of the reading."""
    env, mate = _teammate_at_table(world, team)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), HABIT_STREAM]))
    seen = watch_at_table(env, mate, episodes=reading.episodes, rng=rng, horizon=reading.horizon)
    model = HabitModel.of(team, expert_policy, reading)
    model.observe(seen["states"], seen["actions"])
    pi = model.policy()
    agree = float(np.mean(seen["actions"] == model.prior_action[seen["states"]])) if seen["steps"] else float("nan")
    departures = model.departures(team.task.actions)
    info = {"settings": dataclasses.asdict(reading), "observations": seen["steps"], "collisions": seen["collisions"],
            "observed": np.stack([seen["states"], seen["actions"]], axis=1).tolist(),
            "agree_with_irl": agree, "classes": int(len(model.keys)), "fine_classes": int(len(model.fine_keys)),
            "classes_seen": int((model.counts.sum(axis=1) > 0).sum()), "fine_classes_overridden": len(departures),
            "states_overridden": int((pi != model.prior_action).sum()), "departures": departures}
    log(f"habit reading: {seen['steps']} teammate actions seen in {reading.episodes} episodes at the table, "
        f"{100 * agree:.1f} % as IRL predicts; {len(departures)} fine classes ({info['states_overridden']} joint states) "
        "now predicted from what it did")
    return model, info


class HabitReadingLearner(bdm.JointPolicyAgent):
    """The deployed best response that keeps reading the teammate's habits while it works beside it.

    After every joint step it counts the teammate's action in the joint state it was taken in
    (:meth:`observe`, as :func:`solvers.evaluate.run_team` calls it) into its :class:`HabitModel`, and
    when the teammate's predicted policy changes it re-plans the best response to it under the same
    interaction ``counts`` (:func:`solvers.ba_dec_mdp.best_response`, warm-started).  ``initial`` is
    the best response to ``habits.policy()``; ``reset()`` (at the start of each evaluated run)
    restores the habit counts and the policy it was created with, so runs stay independent."""

    def __init__(self, model: bdm.JointModel, habits: HabitModel, counts: bdm.InteractionCounts,
                 initial: bdm.BestResponse, *, epsilon: float = 1e-4):
        super().__init__(model.team, initial.policy, role="learner")
        if habits.classes.shape != (model.team.n_states,):
            raise ValueError(f"habits are over {habits.classes.shape} states, the team model has {model.team.n_states}")
        self.model, self.counts, self.epsilon = model, counts, epsilon
        self._initial_habits, self._initial = habits, initial
        self.replans = 0
        self.reset()

    def reset(self) -> None:
        h = self._initial_habits
        self.habits = dataclasses.replace(h, counts=h.counts.copy(), fine_counts=h.fine_counts.copy())
        self.expert_policy = self.habits.policy()
        self.policy, self._V = self._initial.policy, self._initial.V

    def observe(self, prev_infos, actions, infos) -> None:
        self.habits.observe([prev_infos["expert"]["state"]], [actions["expert"]])
        pi = self.habits.policy()
        if np.array_equal(pi, self.expert_policy):
            return
        self.expert_policy = pi
        br = bdm.best_response(self.model, pi, self.counts, epsilon=self.epsilon, V0=self._V)
        self.policy, self._V = br.policy, br.V
        self.replans += 1


def deployed_habit_learner(plan, team: TeamModel) -> HabitReadingLearner:
    """The :class:`HabitReadingLearner` of a :class:`solvers.method.Plan`: its habit model rebuilt from
    the observations of the plan's habit reading (``plan.info["habits"]``; none: the IRL prior alone,
    with the default :class:`HabitReading`), its interaction counts, weights and best response."""
    h = plan.info.get("habits")
    reading = HabitReading(**h["settings"]) if h else HabitReading()
    habits = HabitModel.of(team, bdm.expert_joint_policy(team, plan.irl_policy), reading)
    if h:
        seen = np.asarray(h["observed"], dtype=np.int64).reshape(-1, 2)
        habits.observe(seen[:, 0], seen[:, 1])
    if not np.array_equal(habits.policy(), plan.expert_learned):
        raise ValueError("the plan's expert policy is not the habit model's prediction: its best response was not "
                         "planned against these habits")
    jm = bdm.JointModel(team, plan.weights, collision_cost=plan.collision_cost)  # as solvers.worlds.deployed_learner's
    br = bdm.BestResponse(policy=plan.br_policy, V=plan.br_V, Q=np.empty((0, 0)), states=team.n_states, nonzeros=0,
                          build_seconds=0.0, solve_seconds=0.0, iterations=0)
    return HabitReadingLearner(jm, habits, plan.interaction_counts(), br)
