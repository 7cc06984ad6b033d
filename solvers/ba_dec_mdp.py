"""The learner's collaborative planning model (a Bayes-adaptive Dec-MDP) and its best response.

Section III-B of the paper: the joint state is the pair of local states (with the shared
table); outside the interaction states S_I the joint dynamics are the product of the two
robots' known individual dynamics; inside, the interacting transitions are learned from
Dirichlet counts ``psi`` (uniform prior, posterior mean, eq. 4); the joint reward is the
learned expert reward plus the learner's (the same learned weights) outside S_I and a flat
penalty inside.  With the expert's learned policy fixed, the Bellman equation (eq. 5)
maximises over the learner's actions only, so the best response is the solution of an
ordinary MDP over joint states (:meth:`JointModel.best_response_mdp` writes its sparse matrix); it
and the oracle's joint MDP are solved on factored backups (:mod:`solvers.factored`: the expert's
individual step, then the learner's), by :func:`solvers.mdp.value_iteration`'s modified policy
iteration, without building the matrices.

Design decisions (documented in the README):

* **Tied counts.**  An interacting transition is one from a joint state where both robots
  are at the table and both attempt a reaching action (``extend``, ``close``, ``pickup``)
  whose precondition holds.  Its outcome is one of ``none`` (no interference: the individual
  dynamics compose), ``minor`` (both lose the step) or ``major`` (arms locked, held balls
  lost); what each outcome does to the state is structural and known, its probability is
  not.  The counts ``psi[context, outcome]`` are shared by all joint states with the same
  pair of reaching actions (``context``), which is what lets a few thousand transitions
  teach the model; the induced ``P_I^psi(s' | s, a)`` is the outcome mixture.
* **Certainty equivalence.**  The BA-Dec-MDP's state includes ``psi``; like the paper's
  experiments we plan with the posterior mean and re-plan as counts change
  (:class:`ReplanningLearner`), rather than over the space of count vectors.

The learner never reads :attr:`sortenv.team.TeamModel.outcome_prob` (the hidden truth) nor
the true weights: :class:`JointModel` takes the team model's *structure* (codec, individual
dynamics, interaction states) and the learned weights.  The oracle, an evaluation reference,
is given the truth explicitly by the caller.
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from solvers.factored import FactoredJoint, row_view
from solvers.factored import solve as solve_factored
from sortenv._io import ArtifactError, atomic_write, read_npz
from sortenv.team import MAJOR, MINOR, NONE, OUTCOMES, TeamModel

__all__ = [
    "BestResponse",
    "DiscreteSite",
    "InteractionCounts",
    "InteractionSite",
    "JointModel",
    "JointPolicyAgent",
    "LEARNING_ACTIONS",
    "ReplanningLearner",
    "best_response",
    "expert_joint_policy",
    "joint_of_solo",
    "planning_weights",
    "learn_interactions",
    "oracle",
    "oracle_agents",
]

#: actions the robots take in interaction-learning episodes (the paper's Fig. 3 protocol)
LEARNING_ACTIONS = ("extend", "close", "pickup", "drop", "noop")
_FORMAT = "ballsort.interaction_counts"
_VERSION = 1


@dataclasses.dataclass
class InteractionCounts:
    """Dirichlet counts ``psi[context, outcome]`` over interaction outcomes.

    ``counts`` are the observed transitions; the posterior is Dirichlet(``prior + counts``)
    (``prior = 1``: uniform) and :meth:`mean` its mean (eq. 4).
    """

    counts: np.ndarray
    prior: float = 1.0

    @classmethod
    def empty(cls, n_contexts: int, prior: float = 1.0) -> InteractionCounts:
        if not prior > 0:
            raise ValueError(f"prior={prior!r} is invalid: Dirichlet pseudo-counts must be > 0")
        return cls(np.zeros((n_contexts, len(OUTCOMES))), float(prior))

    def mean(self) -> np.ndarray:
        a = self.counts + self.prior
        return a / a.sum(axis=1, keepdims=True)

    def std(self) -> np.ndarray:
        """Posterior standard deviation of each outcome probability."""
        a = self.counts + self.prior
        a0 = a.sum(axis=1, keepdims=True)
        m = a / a0
        return np.sqrt(m * (1 - m) / (a0 + 1))

    def update(self, context: int, outcome: int) -> None:
        self.counts[context, outcome] += 1

    def linf(self, true_prob: np.ndarray) -> float:
        """L-infinity distance between the posterior mean and ``true_prob`` (evaluation only)."""
        return float(np.abs(self.mean() - true_prob).max())

    def save(self, path: str | os.PathLike) -> None:
        """Write a versioned ``.npz`` atomically (temp file + ``os.replace``)."""
        atomic_write(path, lambda fh: np.savez(fh, format=np.array(_FORMAT), version=np.array(_VERSION),
                                               counts=self.counts, prior=np.array(self.prior),
                                               outcomes=np.array(OUTCOMES)), binary=True, suffix=".npz.tmp")

    @classmethod
    def load(cls, path: str | os.PathLike) -> InteractionCounts:
        """Read a file written by :meth:`save`, validating it (never unpickles)."""
        z = read_npz(path, what="interaction counts", format=_FORMAT, versions=(_VERSION,),
                     arrays={"counts": "iuf", "prior": "iuf", "outcomes": "U"})
        counts, prior, outcomes = z["counts"], z["prior"], tuple(z["outcomes"].tolist())
        if outcomes != OUTCOMES or counts.ndim != 2 or counts.shape[1] != len(OUTCOMES):
            raise ArtifactError(f"{path}: field 'counts' has shape {counts.shape} over {outcomes}, "
                                f"expected (contexts, 3) over {OUTCOMES}")
        if prior.shape != ():
            raise ArtifactError(f"{path}: field 'prior' has shape {prior.shape}, expected a scalar")
        prior = float(prior)
        if not np.all(np.isfinite(counts)) or counts.min() < 0 or not prior > 0:
            raise ArtifactError(f"{path}: field 'counts' must be finite and >= 0 and field 'prior' > 0 (prior {prior})")
        return cls(counts.astype(float), prior)


def expert_joint_policy(team: TeamModel, solo_policy: np.ndarray) -> np.ndarray:
    """The expert's policy over joint states: its solo policy on its local view of the
    state, noop where its own task is done (table and hand empty), the arms are locked or it is
    en route (where every action lets the drive go on)."""
    return joint_of_solo(team.solo, team.local[0], team.locked | (team.transit[0] > 0), solo_policy)


def joint_of_solo(solo, local: np.ndarray, idle: np.ndarray, solo_policy: np.ndarray) -> np.ndarray:
    """A robot's policy over joint states from its solo policy read at its local states ``local``:
    noop where its own task is done (table and hand empty) and where ``idle`` (its arm locked, or en
    route: every action lets the drive go on)."""
    solo_policy = np.asarray(solo_policy)
    if solo_policy.shape != (solo.n_states,):
        raise ValueError(f"solo_policy has shape {solo_policy.shape}, expected ({solo.n_states},) over solo states")
    pi = solo_policy[local].astype(np.int64)
    pi[solo.terminal[local] | idle] = solo.task.NOOP
    return pi


def planning_weights(task, weights, *, normalise: bool = True, collision_cost: float | None = None) -> tuple[np.ndarray, float]:
    """``(weights, collision_cost)`` a learner plans with: the learned ``weights`` (divided by the magnitude of
    their ``ActionPenalty`` weight when ``normalise``) and the expected collision cost (``None``: the largest
    weight, one well-sorted ball's value; see :class:`JointModel`)."""
    w = np.asarray(weights, dtype=float)
    if w.shape != (task.n_features,):
        raise ValueError(f"weights have shape {w.shape}, expected ({task.n_features},) for {task.features}")
    if normalise:
        scale = abs(w[task.ACTION_PENALTY])
        if not scale > 1e-9:
            raise ValueError(f"cannot normalise weights {w.tolist()} by their ActionPenalty weight (zero); "
                             "pass normalise=False")
        w = w / scale
    if collision_cost is None:
        collision_cost = max(float(w.max()), 0.0)
    if not np.isfinite(collision_cost) or collision_cost < 0:
        raise ValueError(f"collision_cost={collision_cost!r} is invalid: expected a finite number >= 0")
    return w, float(collision_cost)


class JointModel:
    """The learner's joint planning model over :class:`~sortenv.team.TeamModel`'s joint states.

    Args:
        team: the joint state space and the robots' individual dynamics (its hidden
            ``outcome_prob`` is never read here).
        weights: reward weights of each robot (the learned expert weights, shared by the learner).
        penalty: flat team reward in interaction states (default: the configuration's).
        discount: planning discount (default: the configuration's).
        normalise: divide the weights by the magnitude of the ``ActionPenalty`` weight first.
            IRL recovers weights only up to scale, while the flat interaction penalty is
            written in units of one action (the paper's -1 against an action penalty of -1);
            without this the penalty's meaning would change with the scale IRL happens to find.
        collision_cost: expected cost charged on an interacting transition, times the
            model's probability that it collides (``1 - P(none)``); ``None`` (default) takes
            the largest weight (the value of one well-sorted ball), 0 gives the paper's flat
            penalty alone.  It makes the learner weigh a collision's damage, which the flat
            penalty does not see, so a best response yields rather than reach with the expert.
    """

    def __init__(self, team: TeamModel, weights, *, penalty: float | None = None, discount: float | None = None,
                 collision_cost: float | None = None, normalise: bool = True):
        self.team = team
        self.task = team.task
        self.weights, self.collision_cost = planning_weights(self.task, weights, normalise=normalise,
                                                             collision_cost=collision_cost)
        w = self.weights
        self.penalty = float(team.config.interaction_penalty if penalty is None else penalty)
        self.discount = float(team.config.discount if discount is None else discount)
        #: R_local[r, s, a]: robot r's reward under the given weights
        self.R_local = team.phi_local @ w
        S = team.n_states
        self._ar = np.arange(S)
        # each action's (S, S) rows of the individual step matrices, as views (no copy of the non-zeros)
        self._L_blocks = [row_view(team.L_step, a * S, (a + 1) * S) for a in range(team.n_actions)]
        self._E_blocks = [row_view(team.E_step, a * S, (a + 1) * S) for a in range(team.n_actions)]
        self._special_rows = team.locked | team.terminal

    # ------------------------------------------------------------------ building blocks
    def _joint_block(self, E_rows: sp.csr_matrix, ctx: np.ndarray, aL: int, outcome_prob: np.ndarray) -> sp.csr_matrix:
        """``(S, S)`` transitions of the joint action (aE[s], aL) for every state s, whose
        interaction contexts are ``ctx`` (:meth:`TeamModel.contexts`)."""
        team = self.team
        S = team.n_states
        comp = (E_rows @ self._L_blocks[aL]).tocsr()
        rows = np.flatnonzero(ctx >= 0)
        p = outcome_prob[ctx[rows]]
        scale = np.ones(S)
        scale[rows] = p[:, NONE]
        scale[self._special_rows] = 0.0
        comp = sp.diags(scale) @ comp
        lock_rows = np.flatnonzero(team.locked)
        term_rows = np.flatnonzero(team.terminal)
        extra = sp.csr_matrix(
            (np.concatenate([p[:, MINOR], p[:, MAJOR], np.ones(lock_rows.size), np.ones(term_rows.size)]),
             (np.concatenate([rows, rows, lock_rows, term_rows]),
              np.concatenate([rows, team.major_next[rows], team.lock_next[lock_rows], term_rows]))),
            shape=(S, S))
        M = (comp + extra).tocsr()
        M.eliminate_zeros()
        return M

    def _reward(self, aE: np.ndarray, aL: int, ctx: np.ndarray, outcome_prob: np.ndarray) -> np.ndarray:
        team = self.team
        r = np.where(team.interaction, self.penalty, self.R_local[0, self._ar, aE] + self.R_local[1, :, aL])
        if self.collision_cost:
            rows = np.flatnonzero(ctx >= 0)
            r[rows] -= self.collision_cost * (1.0 - outcome_prob[ctx[rows], NONE])
        r[team.terminal] = 0.0
        return r

    # ------------------------------------------------------------------ the two MDPs
    def best_response_mdp(self, expert_policy: np.ndarray, outcome_prob: np.ndarray):
        """``(P, R)`` of the learner's MDP with the expert's joint policy fixed (eq. 5).

        ``P`` is CSR ``(A * S, S)`` (row ``aL * S + s``), ``R`` is ``(S, A)``."""
        team = self.team
        S, A = team.n_states, team.n_actions
        aE = np.asarray(expert_policy, dtype=np.int64)
        if aE.shape != (S,):
            raise ValueError(f"expert_policy has shape {aE.shape}, expected ({S},) over joint states")
        self._check_outcomes(outcome_prob)
        E_rows = team.E_step[aE * S + self._ar]
        blocks, rewards = [], []
        for aL in range(A):
            ctx = team.contexts(self._ar, aE, aL)
            blocks.append(self._joint_block(E_rows, ctx, aL, outcome_prob))
            rewards.append(self._reward(aE, aL, ctx, outcome_prob))
        return sp.vstack(blocks, format="csr"), np.stack(rewards, axis=1)

    def joint_mdp(self, outcome_prob: np.ndarray):
        """``(P, R)`` of the centralised MDP over joint actions ``aE * A + aL`` (the oracle's)."""
        team = self.team
        S, A = team.n_states, team.n_actions
        self._check_outcomes(outcome_prob)
        blocks, rewards = [], []
        for aE_ in range(A):
            aE = np.full(S, aE_, dtype=np.int64)
            E_rows = self._E_blocks[aE_]
            for aL in range(A):
                ctx = team.contexts(self._ar, aE, aL)
                blocks.append(self._joint_block(E_rows, ctx, aL, outcome_prob))
                rewards.append(self._reward(aE, aL, ctx, outcome_prob))
        return sp.vstack(blocks, format="csr"), np.stack(rewards, axis=1)

    def _check_outcomes(self, outcome_prob) -> None:
        shape = (self.team.n_contexts, len(OUTCOMES))
        p = np.asarray(outcome_prob)
        if p.shape != shape or np.any(p < 0) or not np.allclose(p.sum(axis=1), 1.0):
            raise ValueError(f"outcome_prob must be {shape} rows of probabilities over {OUTCOMES}, got shape {p.shape}")


@dataclasses.dataclass(frozen=True)
class BestResponse:
    """A solved joint policy: ``policy[s]`` over joint states (learner's action, or joint
    action ``aE * A + aL`` for the oracle), its values and solver statistics."""

    policy: np.ndarray
    V: np.ndarray
    Q: np.ndarray
    states: int
    nonzeros: int
    build_seconds: float
    solve_seconds: float
    iterations: int

    def summary(self) -> str:
        return (f"{self.states:,} joint states, {self.nonzeros:,} non-zeros, built in {self.build_seconds:.2f} s, "
                f"solved in {self.solve_seconds:.2f} s ({self.iterations} backups)")


def best_response(model: JointModel, expert_policy: np.ndarray, counts: InteractionCounts, *,
                  epsilon: float = 1e-4, V0=None) -> BestResponse:
    """The learner's best response to the expert's (joint) policy under the posterior-mean
    interaction model of ``counts``.

    Solved on factored backups (:mod:`solvers.factored`: the expert's fixed step, then each
    learner action's), by the same modified policy iteration as :func:`solvers.mdp.value_iteration`
    on :meth:`JointModel.best_response_mdp`'s matrix (the same policy; a test compares them), whose
    ``A`` composed blocks are never built: ``nonzeros`` counts the step matrices the backups read."""
    t0 = time.perf_counter()
    fj = FactoredJoint(model, counts.mean(), expert_policy=expert_policy)
    build = time.perf_counter() - t0
    policy, V, iterations, seconds = solve_factored(fj, epsilon=epsilon, V0=V0)
    Q = fj.q_block(0, V, fj.learner_values(V))
    return BestResponse(policy=policy, V=V, Q=Q, states=model.team.n_states, nonzeros=fj.nonzeros,
                        build_seconds=build, solve_seconds=seconds, iterations=iterations)


def oracle(team: TeamModel, *, epsilon: float = 1e-4, collision_cost: float | None = None) -> BestResponse:
    """The centrally optimal joint policy for both robots under the *true* interaction model
    and the true weights: an upper bound on teamwork (evaluation only).

    Solved on factored backups (:mod:`solvers.factored`: the expert's step, then the learner's),
    never building :meth:`JointModel.joint_mdp`'s ``A^2`` joint-action blocks, by the same modified
    policy iteration as :func:`solvers.mdp.value_iteration` (the same policy on the two-robot
    defaults; a test compares them).  ``Q`` is not kept (it would be ``(S, A^2)``); ``nonzeros``
    counts the individual step matrices the backups read."""
    model = JointModel(team, team.task.weights, collision_cost=collision_cost)
    t0 = time.perf_counter()
    fj = FactoredJoint(model, team.outcome_prob)
    build = time.perf_counter() - t0
    policy, V, iterations, seconds = solve_factored(fj, epsilon=epsilon)
    return BestResponse(policy=policy, V=V, Q=np.empty((0, 0)), states=team.n_states, nonzeros=fj.nonzeros,
                        build_seconds=build, solve_seconds=seconds, iterations=iterations)


# ---------------------------------------------------------------------- learning the model
def _learning_action_ids(task) -> np.ndarray:
    return np.array([task.actions.index(a) for a in LEARNING_ACTIONS])


class InteractionSite(Protocol):
    """Where interaction-learning episodes run: the world's joint step behind one surface.

    ``team`` is the joint model whose states and contexts the site reports; ``begin(rng)`` is
    called once, ``start(rng, target)`` begins an episode in an interaction state (``target``: a
    context to make triable, for active exploration; sites that cannot choose have ``reachable =
    None`` and ignore it), ``state()`` is the joint state index now, ``masks()`` the two robots'
    action masks, ``step(aE, aL)`` starts both actions at once and returns the worst collision label
    (``"none"``, ``"minor"``, ``"major"``) until both ended, and ``done`` says the episode is over."""

    team: TeamModel
    reachable: np.ndarray | None

    def begin(self, rng: np.random.Generator) -> None: ...

    def start(self, rng: np.random.Generator, target: int | None = None) -> None: ...

    def state(self) -> int: ...

    def masks(self) -> tuple[np.ndarray, np.ndarray]: ...

    def step(self, aE: int, aL: int) -> str: ...

    @property
    def done(self) -> bool: ...


class DiscreteSite:
    """The two-robot discrete env as an :class:`InteractionSite`: an episode starts in a random
    interaction state (both robots at the table, arms free) set by ``reset(options={"state": s})``,
    or, for a ``target`` context, in one where that context can be tried."""

    def __init__(self, env, interaction_states: np.ndarray | None = None):
        team: TeamModel = env.model
        self.env, self.team = env, team
        acts = _learning_action_ids(team.task)
        if interaction_states is None:
            interaction_states = np.flatnonzero(team.interaction & ~team.locked & ~team.terminal)
        st = self.states = np.asarray(interaction_states)
        # which contexts each interaction state offers with allowed learning actions: avail[s_idx, ctx]
        allowed = [team.action_masks[r][st][:, acts] for r in range(2)]
        ctx3 = team.contexts(st[:, None, None], acts[None, :, None], acts[None, None, :])
        ctx3 = np.where(allowed[0][:, :, None] & allowed[1][:, None, :], ctx3, -1)
        self._avail = np.stack([(ctx3 == c).any(axis=(1, 2)) for c in range(team.n_contexts)], axis=1)
        #: contexts an episode can be started for
        self.reachable = self._avail.any(axis=0)
        self._infos: dict = {}

    def begin(self, rng: np.random.Generator) -> None:
        self.env.reset(seed=int(rng.integers(2**63)))  # the env's own stream, from the caller's rng

    def start(self, rng: np.random.Generator, target: int | None = None) -> None:
        pool = self.states if target is None else self.states[self._avail[:, target]]
        _, self._infos = self.env.reset(options={"state": int(rng.choice(pool))})

    def state(self) -> int:
        return int(self._infos["expert"]["state"])

    def masks(self) -> tuple[np.ndarray, np.ndarray]:
        return self._infos["expert"]["action_mask"], self._infos["learner"]["action_mask"]

    def step(self, aE: int, aL: int) -> str:
        _, _, _, _, self._infos = self.env.step({"expert": aE, "learner": aL})
        return self._infos["expert"]["collision"]

    @property
    def done(self) -> bool:
        return not self.env.agents


def learn_interactions(site, counts: InteractionCounts, *, episodes: int, rng: np.random.Generator,
                       horizon: int = 3, strategy: str = "random", true_prob: np.ndarray | None = None,
                       interaction_states: np.ndarray | None = None) -> dict:
    """Learn the interaction counts from episodes at the table (the paper's Fig. 3), in either world.

    ``site`` is an :class:`InteractionSite` (the world supplies its joint step: :class:`DiscreteSite`,
    or the physics' in :mod:`solvers.worlds`), or a two-robot discrete env, wrapped in a
    :class:`DiscreteSite` (``interaction_states``: where its episodes may start).  Each episode
    starts in an interaction state and lasts ``horizon`` joint steps or until a collision; the robots
    take actions among :data:`LEARNING_ACTIONS`.  Every interacting transition
    (:meth:`sortenv.team.TeamModel.interacting` on the joint state) adds its observed outcome to
    ``counts``.  ``strategy="random"`` draws each robot's action uniformly among those of
    :data:`LEARNING_ACTIONS` its action mask allows (a robot does not try to close a gripper that is
    already closed); ``strategy="active"`` starts each episode where the least-known context can be
    tried and, at each step, takes the allowed pair of learning actions whose context's outcome
    probabilities have the largest posterior standard deviation (random actions where no pair
    interacts); it needs a site that can start anywhere (``site.reachable`` not ``None``).

    ``true_prob`` (evaluation only) gives the L-infinity curve after every episode (contexts with a
    NaN row, and those the site cannot reach, are left out).  Returns ``{"linf": [...], "steps": joint steps taken, "interacting":
    transitions counted, "unmodelled": collisions in transitions no context models, "events":
    [[episode, context, outcome], ...], "episodes"}``.
    """
    if strategy not in ("random", "active"):
        raise ValueError(f"strategy={strategy!r} is invalid: allowed 'random' or 'active'")
    if episodes < 0 or horizon < 1:
        raise ValueError(f"episodes={episodes} must be >= 0 and horizon={horizon} >= 1")
    if not hasattr(site, "start"):
        site = DiscreteSite(site, interaction_states)
    if strategy == "active" and getattr(site, "reachable", None) is None:
        raise ValueError("strategy='active' needs a site that can start an episode in any context; "
                         f"{type(site).__name__} cannot (use strategy='random', the paper's protocol)")
    team: TeamModel = site.team
    acts = _learning_action_ids(team.task)
    ok = None if true_prob is None else ~np.isnan(np.asarray(true_prob, dtype=float)).any(axis=1)
    if ok is not None and getattr(site, "reachable", None) is not None:
        ok = ok & site.reachable  # a context no episode can try (close on an empty table) has nothing to learn
    curve, tally = [], {"events": [], "steps": 0, "unmodelled": 0}
    site.begin(rng)
    for ep in range(episodes):
        target = None
        if strategy == "active":
            unc = counts.std().max(axis=1)
            unc[~site.reachable] = -1.0
            target = int(np.argmax(unc))
        site.start(rng, target)
        _episode(site, team, counts, ep, horizon=horizon, acts=acts, strategy=strategy, rng=rng, tally=tally)
        if ok is not None:
            curve.append(float(np.abs(counts.mean() - true_prob)[ok].max()) if ok.any() else float("nan"))
    return {"linf": curve, "steps": tally["steps"], "interacting": len(tally["events"]),
            "unmodelled": tally["unmodelled"], "events": tally["events"], "episodes": episodes}


def _episode(site, team: TeamModel, counts: InteractionCounts, ep: int, *, horizon: int, acts: np.ndarray,
             strategy: str, rng: np.random.Generator, tally: dict) -> None:
    """Up to ``horizon`` joint steps of one learning episode (ends early on a collision)."""
    for _h in range(horizon):
        if site.done:
            break
        s = site.state()
        aE, aL = _pick_pair(team, s, site.masks(), acts, counts, strategy, rng)
        interacting = bool(team.interacting(s, aE, aL))
        outcome = site.step(aE, aL)
        tally["steps"] += 1
        if interacting:
            tally["events"].append([ep, int(team.context(s, aE, aL)), OUTCOMES.index(outcome)])
            counts.update(tally["events"][-1][1], tally["events"][-1][2])
        elif outcome != "none":
            tally["unmodelled"] += 1
        if outcome != "none" or site.done:
            break


def _pick_pair(team: TeamModel, s: int, masks, acts: np.ndarray, counts: InteractionCounts, strategy: str,
               rng: np.random.Generator) -> tuple[int, int]:
    if strategy == "active":
        ok = (masks[0][acts][:, None] == 1) & (masks[1][acts][None, :] == 1)
        ctx2 = np.where(ok, team.contexts(s, acts[:, None], acts[None, :]), -1)
        if (ctx2 >= 0).any():
            unc = np.where(ctx2 >= 0, counts.std().max(axis=1)[np.maximum(ctx2, 0)], -1.0)
            i, j = np.unravel_index(int(np.argmax(unc)), unc.shape)
            return int(acts[i]), int(acts[j])
    return _random_pair(masks, acts, rng)


def _random_pair(masks, acts: np.ndarray, rng: np.random.Generator) -> tuple[int, int]:
    pair = []
    for mask in masks:
        pair.append(int(rng.choice(acts[np.asarray(mask)[acts] == 1])))
    return pair[0], pair[1]


# ---------------------------------------------------------------------- agents
class JointPolicyAgent:
    """Acts by a policy over joint states, from either robot's observation.

    ``role`` is ``"learner"`` (the policy gives the learner's action) or ``"expert"``;
    ``joint_actions=True`` means the policy gives joint actions ``aE * A + aL`` (the oracle)
    and the agent returns its own part.
    """

    def __init__(self, team: TeamModel, policy: np.ndarray, *, role: str = "learner", joint_actions: bool = False):
        if role not in ("expert", "learner"):
            raise ValueError(f"role={role!r} is invalid: allowed 'expert' or 'learner'")
        self.team, self.policy, self.role, self.joint_actions = team, np.asarray(policy), role, joint_actions

    def joint_state(self, observation) -> int:
        obs = np.asarray(observation)
        if obs.ndim == 0:
            return int(obs)
        if self.role == "learner":
            obs = obs[self.team.swap_roles]
        return int(self.team.codec.encode(*obs))

    def act(self, observation) -> int:
        a = int(self.policy[self.joint_state(observation)])
        if self.joint_actions:
            A = self.team.n_actions
            return a // A if self.role == "expert" else a % A
        return a


def oracle_agents(team: TeamModel, policy: np.ndarray) -> tuple[JointPolicyAgent, JointPolicyAgent]:
    """The oracle's pair of agents ``(expert, learner)``: its joint policy over joint actions,
    each robot acting its own part."""
    return (JointPolicyAgent(team, policy, role="expert", joint_actions=True),
            JointPolicyAgent(team, policy, role="learner", joint_actions=True))


class ReplanningLearner(JointPolicyAgent):
    """A best-response learner that keeps counting interaction outcomes while deployed and
    re-plans every ``replan_every`` interacting transitions (warm-started).

    ``reset()`` (called at the start of each evaluated run) restores the counts and the
    policy it was created with, so runs stay independent and a resumed benchmark repeats.
    """

    def __init__(self, model: JointModel, expert_policy: np.ndarray, counts: InteractionCounts,
                 initial: BestResponse, *, replan_every: int, epsilon: float = 1e-4):
        if replan_every < 1:
            raise ValueError(f"replan_every={replan_every} is invalid: expected a positive number of transitions")
        super().__init__(model.team, initial.policy, role="learner")
        self.model, self.expert_policy, self.epsilon = model, np.asarray(expert_policy), epsilon
        self.replan_every = int(replan_every)
        self._initial_counts, self._initial = counts, initial
        self.replans = 0
        self.reset()

    def reset(self) -> None:
        self.counts = InteractionCounts(self._initial_counts.counts.copy(), self._initial_counts.prior)
        self.policy, self._V = self._initial.policy, self._initial.V
        self._seen = 0

    def observe(self, prev_infos, actions, infos) -> None:
        s = prev_infos["expert"]["state"]
        aE, aL = actions["expert"], actions["learner"]
        if not self.team.interacting(s, aE, aL):
            return
        self.counts.update(self.team.context(s, aE, aL), OUTCOMES.index(infos["expert"]["collision"]))
        self._seen += 1
        if self._seen % self.replan_every == 0:
            br = best_response(self.model, self.expert_policy, self.counts, epsilon=self.epsilon, V0=self._V)
            self.policy, self._V = br.policy, br.V
            self.replans += 1
