"""Planning on the asynchronous (semi-Markov) team model: the best response and the oracle.

:class:`sortenv.async_team.AsyncTeamModel` gives the decision epochs; here they become a
semi-Markov decision problem over async states, solved with the toolkit's
:func:`solvers.mdp.value_iteration_ragged` (a state's choices are only those of the robots that
are free, among the actions their masks allow: a busy robot's one choice is to continue, ``noop``
by convention), level by level of the balls still to sort (on the table or in a hand: no epoch
raises it), :func:`solvers.mdp.value_iteration_levels`.

**Objective: discount per elapsed time.**  A decision epoch of ``dt`` seconds is discounted by
``discount ** (dt / time_unit)``: the configuration's per-step ``discount`` per ``time_unit``
seconds (default the wait, ``durations.noop``; with the paper's equal 2-second actions this is
the synchronous model's discount per joint step, and the two models agree).  Rewards are paid at
the epoch they are decided in: each free robot's own reward for its new action, or the flat
interaction penalty once per epoch in an interaction state, minus the expected collision cost of
an interacting pair (as :class:`solvers.ba_dec_mdp.JointModel`).  The discount is folded into
the transitions exactly: with ``g = discount ** (tick / time_unit)`` the solver's discount is
``g`` (one tick, the shortest epoch) and an outcome ``dt`` ticks later keeps ``g ** (dt - 1)`` of its
probability, the rest going to an absorbing zero-reward sink state (the last state).

Indexing: ``state[k]``, ``choice[k]`` of the ``k``-th (state, choice) pair, sorted by state;
``choice`` is the learner's action (best response) or the joint action ``aE * A + aL`` (oracle).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse as sp

from solvers import mdp
from solvers.ba_dec_mdp import BestResponse, InteractionCounts, JointModel
from sortenv.async_team import AsyncTeamModel, TimeGrid
from sortenv.team import MAJOR, NONE

__all__ = ["DURATION_MODELS", "AsyncAgent", "AsyncPlan", "SemiMarkov", "WhenFree", "async_agents", "async_best_response",
           "async_oracle", "build_smdp", "epoch_statistics", "oracle_truth", "plan_async", "refine_policy",
           "solo_seconds", "solo_task_time", "task_time"]

_CHUNK = 400_000  # (state, choice) pairs built at a time


@dataclasses.dataclass(frozen=True)
class SemiMarkov:
    """A semi-Markov decision problem over async states (module docstring for the indexing)."""

    P: sp.csr_matrix
    """``(K, n_states + 1)`` transitions with the discount folded in (column ``n_states``: the sink)."""
    R: np.ndarray
    """``(K,)`` reward of each pair."""
    state: np.ndarray
    choice: np.ndarray
    dt: np.ndarray
    """``(K,)`` mean ticks of each pair's epoch."""
    T: sp.csr_matrix
    """``(K - 1, n)`` the transitions without the discount (the sink's pair left out)."""
    discount: float
    """The solver's discount ``g``, per tick."""
    states: np.ndarray
    """``(n,)`` the async state of each of the problem's states (the reachable ones, sorted); the
    sink is state ``n``."""


def _choices(model: AsyncTeamModel, x: np.ndarray, joint: bool):
    """The (state, expert action, learner action, choice) pairs of async states ``x`` (sorted),
    sorted by state then choice: the free robots' actions their masks allow."""
    A, noop, masks = model.n_actions, model.task.NOOP, model.team.action_masks
    acts = np.arange(A)
    busy, b = model.busy[x], model.base[x]
    special = model.locked[x] | model.terminal[x]
    l_free = (busy != 1) & ~special
    if not joint:  # the learner's actions; the expert's come from its policy
        aL = np.where(l_free[:, None], acts[None, :], noop)
        ok = masks[1][b[:, None], aL] & (l_free[:, None] | (acts[None, :] == noop))
        i, l = np.nonzero(ok)
        return x[i], np.full(i.size, noop), aL[i, l], aL[i, l]
    e_free = (busy != 0) & ~special
    aE = np.where(e_free[:, None, None], acts[None, :, None], noop) + np.zeros((1, 1, A), np.int64)
    aL = np.where(l_free[:, None, None], acts[None, None, :], noop) + np.zeros((1, A, 1), np.int64)
    ok = masks[0, b[:, None, None], aE] & masks[1, b[:, None, None], aL]
    ok &= (e_free[:, None, None] | (acts[None, :, None] == noop)) & (l_free[:, None, None] | (acts[None, None, :] == noop))
    i, e, l = np.nonzero(ok)  # C order: sorted by state, then aE, then aL
    return x[i], aE[i, e, l], aL[i, e, l], aE[i, e, l] * A + aL[i, e, l]


def _rewards(model: AsyncTeamModel, jm: JointModel, x, aE, aL, ctx, outcome_prob) -> np.ndarray:
    team, b, busy = model.team, model.base[x], model.busy[x]
    noop = model.task.NOOP  # an action outside the mask is a wait, and earns what a wait does
    aE = np.where(team.action_masks[0, b, aE], aE, noop)
    aL = np.where(team.action_masks[1, b, aL], aL, noop)
    r = np.where(busy != 0, jm.R_local[0, b, aE], 0.0) + np.where(busy != 1, jm.R_local[1, b, aL], 0.0)
    r = np.where(team.interaction[b], jm.penalty, r)
    hit = ctx >= 0
    r[hit] -= jm.collision_cost * (1.0 - outcome_prob[ctx[hit], NONE])
    r[team.terminal[b]] = 0.0
    return r


def build_smdp(model: AsyncTeamModel, jm: JointModel, outcome_prob: np.ndarray, *, expert_policy=None,
               time_unit: float | None = None) -> SemiMarkov:
    """The semi-Markov problem of the learner's best response to ``expert_policy`` (``(S_base,)``
    over the synchronous model's joint states, :func:`solvers.ba_dec_mdp.expert_joint_policy`), or,
    with ``expert_policy=None``, of the oracle choosing both robots' actions, over the async states
    reachable from the start (found breadth-first: only their epochs are built)."""
    unit = float(model.config.durations.noop if time_unit is None else time_unit)
    if not unit > 0:
        raise ValueError(f"time_unit={time_unit!r} is invalid: expected a positive number of seconds")
    jm._check_outcomes(outcome_prob)
    pe = None
    if expert_policy is not None:
        pe = np.asarray(expert_policy, dtype=np.int64)
        if pe.shape != (model.team.n_states,):
            raise ValueError(f"expert_policy has shape {pe.shape}, expected ({model.team.n_states},) over joint states")
    g = float(jm.discount) ** (model.tick / unit)
    parts = _reachable_epochs(model, jm, outcome_prob, pe, g)
    states = np.flatnonzero(parts.pop("seen"))
    new = np.full(model.n_states, -1, dtype=np.int64)
    new[states] = np.arange(states.size)
    x = new[np.concatenate(parts["x"])]
    order = np.lexsort((np.concatenate(parts["choice"]), x))
    T = sp.vstack(parts["P"], format="csr")[order][:, states]
    Pg = sp.vstack(parts["Pg"], format="csr")[order][:, states]
    n, N = T.shape
    keep = np.asarray(Pg.sum(axis=1)).ravel()
    sink = sp.csr_matrix((1.0 - keep, (np.arange(n), np.full(n, N))), shape=(n, N + 1))
    P = sp.hstack([Pg, sp.csr_matrix((n, 1))], format="csr") + sink
    P = sp.vstack([P, sp.csr_matrix(([1.0], ([0], [N])), shape=(1, N + 1))], format="csr")
    P.eliminate_zeros()
    return SemiMarkov(P=P, R=np.r_[np.concatenate(parts["R"])[order], 0.0], state=np.r_[x[order], N],
                      choice=np.r_[np.concatenate(parts["choice"])[order], 0],
                      dt=np.r_[np.concatenate(parts["dt"])[order], 1.0], T=T, discount=g, states=states)


def _reachable_epochs(model: AsyncTeamModel, jm: JointModel, outcome_prob, pe, g: float) -> dict:
    """Breadth-first from the start: the epochs of every reachable async state's choices."""
    seen = np.zeros(model.n_states, dtype=bool)
    seen[model.start] = True
    frontier = np.array([model.start])
    parts: dict = {"x": [], "choice": [], "P": [], "Pg": [], "dt": [], "R": []}
    while frontier.size:
        nxt = []
        for lo in range(0, frontier.size, _CHUNK // 16):
            x, aE, aL, choice = _choices(model, frontier[lo:lo + _CHUNK // 16], pe is None)
            if pe is not None:
                aE = pe[model.base[x]]
            ep = model.epochs(x, aE, aL, outcome_prob)
            P, Pg = ep.matrices(g)
            for k, v in (("x", x), ("choice", choice), ("P", P), ("Pg", Pg), ("dt", ep.dt),
                         ("R", _rewards(model, jm, x, aE, aL, ep.ctx, outcome_prob))):
                parts[k].append(v)
            c = P.indices
            nxt.append(c[~seen[c]])
        succ = np.unique(np.concatenate(nxt))
        frontier = succ[~seen[succ]]
        seen[frontier] = True
    parts["seen"] = seen
    return parts


def _solve(model: AsyncTeamModel, smdp: SemiMarkov, t_build: float, epsilon: float, idle: int) -> BestResponse:
    """Solve, and spread the result over every async state (``idle`` and NaN where unreachable)."""
    t0 = time.perf_counter()
    team, base = model.team, model.base[smdp.states]
    F = model.task.team_fields
    todo = (team.left.sum(axis=1) + (team.fields[:, F["held_E"]] > 0) + (team.fields[:, F["held_L"]] > 0))[base]
    res = mdp.value_iteration_levels(smdp.P, smdp.R, smdp.state, np.r_[todo + 1, 0], discount=smdp.discount,
                                     epsilon=epsilon)
    policy = np.full(model.n_states, idle, dtype=np.int64)
    policy[smdp.states] = smdp.choice[res.policy[:-1]]
    V = np.full(model.n_states, np.nan)
    V[smdp.states] = res.V[:-1]
    return BestResponse(policy=policy, V=V, Q=res.Q, states=int(smdp.states.size), nonzeros=int(smdp.P.nnz),
                        build_seconds=t_build, solve_seconds=time.perf_counter() - t0, iterations=res.iterations)


def async_best_response(model: AsyncTeamModel, jm: JointModel, expert_policy: np.ndarray, counts: InteractionCounts,
                        *, epsilon: float = 1e-4, time_unit: float | None = None) -> BestResponse:
    """The learner's best response on the async model to the expert's joint policy ``(S_base,)``
    under the posterior mean of ``counts``; ``policy[x]`` is the learner's action per async state
    (``noop``, "continue", where it is busy)."""
    return _planned(model, jm, counts.mean(), expert_policy, epsilon=epsilon, time_unit=time_unit)[0]


def async_oracle(model: AsyncTeamModel, *, epsilon: float = 1e-4, collision_cost: float | None = None,
                 time_unit: float | None = None, outcome_prob: np.ndarray | None = None) -> BestResponse:
    """Both robots' centrally optimal policy on the async model under the true interaction model and
    weights (evaluation only): ``policy[x]`` is the joint action ``aE * A + aL``.  ``outcome_prob``: the
    truth ``(contexts, outcomes)`` to plan with (default the model's own, ``model.team.outcome_prob``; in
    physics :func:`oracle_truth` gives the overlap calibration's)."""
    truth = model.team.outcome_prob if outcome_prob is None else outcome_prob
    return _planned(model, _true_model(model, collision_cost), truth, None, epsilon=epsilon, time_unit=time_unit)[0]


def _true_model(model: AsyncTeamModel, collision_cost: float | None) -> JointModel:
    """The oracle's rewards: the true weights."""
    return JointModel(model.team, model.task.weights, collision_cost=collision_cost)


#: what :func:`oracle_truth` accepts as ``truth``
TRUTHS = ("auto", "model", "overlap")


def oracle_truth(plan, team, truth="auto") -> tuple[np.ndarray, dict]:
    """The interaction truth the async oracle plans with and is predicted under, and a JSON-ready note of
    where it came from: ``(outcome_prob (n_contexts, 3), {"source", ...})``.

    ``truth``: ``"model"`` -- the team model's own (``team.outcome_prob``: in the discrete world the
    world's truth; in physics the calibration's frequencies from simultaneous starts); ``"overlap"`` --
    the package's overlap calibration (:mod:`sortenv.mujoco.overlap_calibration`: skills overlapping at
    random phases in the team's geometry, checked to be of the plan's calibration); a path -- such a file;
    ``"auto"`` (default) -- ``"overlap"`` for a plan made in physics (``plan.world == "mujoco"``), else
    ``"model"``; or an array of the team's outcome probabilities itself."""
    path = None
    if isinstance(truth, str) and truth in TRUTHS:
        name = truth
        if name == "auto":
            name = "overlap" if getattr(plan, "world", None) == "mujoco" else "model"
        if name == "model":
            return np.asarray(team.outcome_prob, dtype=float), {"source": "model"}
        path = "overlap"
    elif isinstance(truth, str) or hasattr(truth, "__fspath__"):
        if isinstance(truth, str) and not truth.endswith(".json"):
            raise ValueError(f"truth={truth!r} is invalid: allowed {TRUTHS}, the path of an overlap calibration "
                             "(.json), or an array of outcome probabilities per context")
        path = truth
    if path is not None:
        from sortenv.mujoco import overlap_calibration as oc

        path = oc.OVERLAP_PATH if path == "overlap" else path
        p = oc.overlap_outcome_prob(team, path)
        rec = oc.load_overlap_interactions(path)
        return p, {"source": "overlap calibration", "path": str(path), "created": rec.get("created"),
                   "trials_per_context": rec.get("settings", {}).get("trials_per_context")}
    if truth is None:
        raise ValueError(f"truth=None is invalid: allowed {TRUTHS}, the path of an overlap calibration (.json), or an "
                         "array of outcome probabilities per context")
    p = np.asarray(truth, dtype=float)
    if p.shape != team.outcome_prob.shape or not np.isfinite(p).all() or (p < 0).any() or \
            not np.allclose(p.sum(axis=1), 1.0):
        raise ValueError(f"truth of shape {p.shape} is invalid: expected {team.outcome_prob.shape} outcome probabilities "
                         "(each row non-negative, summing to 1)")
    return p, {"source": "given"}


def _planned(model: AsyncTeamModel, jm: JointModel, outcome_prob, expert_policy, *, epsilon: float = 1e-4,
             time_unit: float | None = None) -> tuple[BestResponse, SemiMarkov]:
    """The best response to ``expert_policy`` (``None``: the oracle's joint policy) and the
    semi-Markov problem it was solved on (for :func:`task_time`)."""
    idle = model.task.NOOP if expert_policy is not None else model.task.NOOP * (model.n_actions + 1)
    t0 = time.perf_counter()
    smdp = build_smdp(model, jm, outcome_prob, expert_policy=expert_policy, time_unit=time_unit)
    return _solve(model, smdp, time.perf_counter() - t0, epsilon, idle), smdp


def _policy_rows(smdp: SemiMarkov, policy: np.ndarray) -> np.ndarray:
    """The (state, choice) pair of ``smdp`` that ``policy`` chooses in each of its states."""
    pol = np.asarray(policy, dtype=np.int64)[smdp.states]
    n, width = smdp.states.size, int(smdp.choice.max()) + 1
    key = smdp.state[:-1] * width + smdp.choice[:-1]
    want = np.arange(n) * width + pol
    k = np.minimum(np.searchsorted(key, want), key.size - 1)
    if np.any(key[k] != want):
        raise ValueError("policy chooses a choice the semi-Markov problem does not have in some state")
    return k


def task_time(model: AsyncTeamModel, smdp: SemiMarkov, policy: np.ndarray, *, tol: float = 1e-9,
              max_iter: int = 200_000) -> float:
    """Expected task time in seconds from the start under ``policy`` (a choice per async state, as
    the planners return it, for the problem ``smdp`` was built for); ``inf`` if it does not finish."""
    k = _policy_rows(smdp, policy)
    return _expected(model, smdp, k, np.where(model.terminal[smdp.states], 0.0, smdp.dt[k] * model.tick),
                     tol=tol, max_iter=max_iter)


def epoch_statistics(model: AsyncTeamModel, smdp: SemiMarkov, policy: np.ndarray, outcome_prob: np.ndarray, *,
                     expert_policy: np.ndarray | None = None) -> dict[str, float]:
    """What ``policy`` meets in one task, in expectation from the start: ``epochs`` (decision epochs),
    ``in_interaction_states`` (epochs both robots begin at the table: each pays the flat interaction
    penalty), ``interacting`` (epochs whose two actions form an interaction context: each draws an
    outcome), ``collisions`` and ``major`` (under ``outcome_prob``, the truth ``smdp`` was built with).
    ``expert_policy``: the expert's joint policy ``(S_base,)`` when ``policy`` is the learner's (a best
    response); ``None``: ``policy`` gives joint actions ``aE * A + aL`` (the oracle's)."""
    k = _policy_rows(smdp, policy)
    x, choice = smdp.states, smdp.choice[k]
    A = model.n_actions
    if expert_policy is None:
        aE, aL = choice // A, choice % A
    else:
        aE, aL = np.asarray(expert_policy, dtype=np.int64)[model.base[x]], choice
    ctx = np.concatenate([model.epochs(x[lo:lo + _CHUNK], aE[lo:lo + _CHUNK], aL[lo:lo + _CHUNK], outcome_prob).ctx
                          for lo in range(0, x.size, _CHUNK)])
    live = ~model.terminal[x]
    hit = ctx >= 0
    p = outcome_prob[np.maximum(ctx, 0)]
    costs = {"epochs": live * 1.0, "in_interaction_states": live * model.team.interaction[model.base[x]],
             "interacting": live * hit, "collisions": np.where(hit, 1.0 - p[:, NONE], 0.0),
             "major": np.where(hit, p[:, MAJOR], 0.0)}
    return {name: _expected(model, smdp, k, c.astype(float)) for name, c in costs.items()}


def _expected(model: AsyncTeamModel, smdp: SemiMarkov, k: np.ndarray, c: np.ndarray, *, tol: float = 1e-9,
              max_iter: int = 200_000) -> float:
    """Expected sum from the start of ``c`` (one value per state of ``smdp``) along the pairs ``k``."""
    P = smdp.T[k]
    seen = np.zeros(smdp.states.size, dtype=bool)  # only the states this policy reaches
    start = int(np.searchsorted(smdp.states, model.start))
    frontier = np.array([start])
    seen[frontier] = True
    while frontier.size:
        succ = np.unique(P[frontier].indices)
        frontier = succ[~seen[succ]]
        seen[frontier] = True
    on = np.flatnonzero(seen)
    P, c = P[on][:, on], c[on]
    T = c.copy()
    for _ in range(max_iter):
        T2 = c + P @ T
        if np.max(np.abs(T2 - T)) < tol * max(1.0, float(np.abs(T2).max())):
            return float(T2[np.searchsorted(on, start)])
        T = T2
    return float("inf")


class AsyncAgent:
    """Acts by a policy over async states from a robot's async observation
    (:meth:`sortenv.async_team.AsyncTeamModel.state_of_observation`): its own part of a joint
    action (``joint_actions``) or the action itself; ``noop`` ("continue") while it is busy."""

    def __init__(self, model: AsyncTeamModel, policy: np.ndarray, *, role: str = "learner", joint_actions: bool = False):
        if role not in ("expert", "learner"):
            raise ValueError(f"role={role!r} is invalid: allowed 'expert' or 'learner'")
        self.model, self.policy, self.role, self.joint_actions = model, np.asarray(policy), role, joint_actions
        self._r = 0 if role == "expert" else 1

    def act(self, observation) -> int:
        x = self.model.state_of_observation(observation, self._r)
        if self.model.busy[x] == self._r:
            return int(self.model.task.NOOP)
        a = int(self.policy[x])
        if self.joint_actions:
            A = self.model.n_actions
            return a // A if self._r == 0 else a % A
        return a


class WhenFree:
    """A teammate of the synchronous env (``act`` on the synchronous per-agent fields, such as
    :class:`solvers.agents.ExpertAgent`) in the async env: it acts on the synchronous fields of
    its async observation when its action has ended, and continues (``noop``) while it is busy."""

    def __init__(self, agent, model: AsyncTeamModel):
        self.agent, self.noop = agent, int(model.task.NOOP)
        self._n = len(model.task.team_fields)

    def reset(self) -> None:
        if callable(getattr(self.agent, "reset", None)):
            self.agent.reset()

    def act(self, observation) -> int:
        obs = np.asarray(observation)
        if obs[self._n]:  # its own ``run`` field: busy
            return self.noop
        return int(self.agent.act(obs[:self._n]))


def solo_seconds(model: AsyncTeamModel) -> np.ndarray:
    """``(A, L)`` mean seconds on ``model``'s grid of each action of a robot alone, by where it starts
    (``Task.durations_from``; the model's own, :attr:`~sortenv.async_team.AsyncTeamModel.seconds`,
    are those of two robots at one table, :attr:`sortenv.task.TaskConfig.team_durations`)."""
    return TimeGrid(model.task.durations_from, model.tick, model.rounding, noop=model.task.NOOP).seconds


def solo_task_time(solo, policy: np.ndarray, seconds: np.ndarray, *, tol: float = 1e-10,
                   max_iter: int = 100_000) -> float:
    """Expected time of one robot alone (:class:`sortenv.tabular.SoloModel`, absorbing) sorting the
    table by ``policy`` ``(S,)``, each action lasting ``seconds[a]``, or ``seconds[a, location]``
    where it starts: the exact durations (``Task.durations_from``), or a grid's
    (:attr:`sortenv.async_team.AsyncTeamModel.seconds`), to measure the grid's rounding."""
    S = solo.n_states
    pi = np.asarray(policy, dtype=np.int64)
    P = solo.P[pi * S + np.arange(S)]
    sec = np.asarray(seconds, dtype=float)
    if sec.ndim == 2:
        sec = sec[pi, solo.codec.table[:, solo.task.solo_fields["location"]]]
    else:
        sec = sec[pi]
    c = np.where(solo.terminal, 0.0, sec)
    T = c.copy()
    for _ in range(max_iter):
        T2 = c + P @ T
        if np.max(np.abs(T2 - T)) < tol * max(1.0, float(T2[solo.start])):
            return float(T2[solo.start])
        T = T2
    return float("inf")


def refine_policy(coarse: AsyncTeamModel, fine: AsyncTeamModel, policy: np.ndarray, *,
                  joint_actions: bool = False) -> np.ndarray:
    """``policy`` (over ``coarse``'s async states) as a policy over the states of ``fine``, the same
    task on a finer grid: each fine state acts as the coarse state with the nearest remaining time
    (so that evaluating it on ``fine``, :func:`task_time`, measures what the coarse grid's rounding
    of the durations did to the predicted time of one fixed policy); ``joint_actions``: the policy
    gives joint actions ``aE * A + aL`` (the oracle's)."""
    if fine.team is not coarse.team and fine.config != coarse.config:
        raise ValueError("refine_policy needs two grids of the same task")
    busy = fine.busy >= 0
    run = np.maximum(fine.run, 0)
    origin = np.where(fine.busy == 1, fine.location(1), fine.location(0))
    rem = np.where(busy, np.clip(np.rint(fine.rem * fine.tick / coarse.tick), 1, coarse.most[run, origin] - 1), 0)
    x = coarse.index(fine.base, fine.busy, fine.run, rem.astype(np.int64), check=False)
    x = np.where(x < 0, coarse.free[fine.base], x)  # an action the coarse grid ends within one tick: as ended
    pol = np.asarray(policy)[x]
    noop, A = coarse.task.NOOP, coarse.n_actions
    if joint_actions:  # a busy robot's part continues
        pol = np.where(fine.busy == 0, noop * A + pol % A, np.where(fine.busy == 1, (pol // A) * A + noop, pol))
    return np.where(fine.busy == 1, noop, pol) if not joint_actions else pol


@dataclasses.dataclass
class AsyncPlan:
    """The method's plan (:class:`solvers.method.Plan`, made with ``drive_steps=1``) carried to the
    asynchronous model: the learner's best response and the oracle on :class:`AsyncTeamModel` of
    ``tick`` seconds, and what the model predicts (``predicted``: expected task time in seconds of
    the expert alone on the grid, the team and the oracle, and the savings).  It pickles without its
    model (a worker process rebuilds it, :meth:`async_model`)."""

    tick: float
    br_policy: np.ndarray
    oracle_policy: np.ndarray
    predicted: dict
    info: dict
    model: AsyncTeamModel | None = None

    def async_model(self, team) -> AsyncTeamModel:
        """The async model over ``team`` (a :class:`sortenv.team.TeamModel` of the plan's config), built once."""
        if self.model is None or self.model.team.config != team.config:
            self.model = AsyncTeamModel(tick=self.tick, team=team)
            if self.model.n_states != self.br_policy.size:
                raise ValueError(f"this async plan has {self.br_policy.size} states; the model of this team has "
                                 f"{self.model.n_states}: it was made for another configuration or tick")
        return self.model

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k != "model"} | {"model": None}


#: the duration models :func:`plan_async` compares with ``ablate_durations``: what each keeps of
#: the configuration's (``TaskConfig.durations`` and ``team_durations``)
DURATION_MODELS = {
    "one per action": "each action's mean duration alone, wherever it starts (the calibration before by-origin durations)",
    "by origin": "alone, by the location each action starts at (ActionDurations.by_origin)",
    "by origin, in a team": "the configuration's: two robots at one table have their own (TaskConfig.team_durations)",
}


def _predict(plan, model: AsyncTeamModel, jm: JointModel, truth: np.ndarray):
    """``(best response, oracle, predicted times and savings)`` on ``model``: the team's under its learned
    counts (what it plans with), the oracle's under ``truth`` (what it plans with); ``team_on_truth`` the
    team's policy under ``truth``."""
    from solvers.agents import ExpertAgent

    pred = {}
    br, smdp = _planned(model, jm, plan.interaction_counts().mean(), plan.expert_learned)
    pred["team"] = task_time(model, smdp, br.policy)
    smdp = build_smdp(model, jm, truth, expert_policy=plan.expert_learned)
    pred["team_on_truth"] = task_time(model, smdp, br.policy)
    orc, smdp = _planned(model, _true_model(model, plan.collision_cost), truth, None)
    pred["oracle"] = task_time(model, smdp, orc.policy)
    del smdp
    ex = ExpertAgent(model.config)
    pred["solo"] = solo_task_time(ex.model, ex.policy, solo_seconds(model))
    pred |= {"team_saving": 1 - pred["team"] / pred["solo"], "oracle_saving": 1 - pred["oracle"] / pred["solo"]}
    return br, orc, pred


def plan_async(plan, *, tick: float | None = None, team=None, ablate_durations: bool = False, truth="auto",
               log=print) -> AsyncPlan:
    """The best response to the plan's learned expert (its weights, collision cost and learned
    counts) and the oracle (true weights and interaction model), both on the async model of the
    plan's configuration (``drive_steps`` must be 1), with their predicted task times
    (:func:`task_time`) and the expert alone's (:func:`solo_task_time`, the true expert's policy).

    ``ablate_durations``: also plan and predict with the simpler duration models of
    :data:`DURATION_MODELS` (``info["predicted_by_durations"]``; the plan made is the configuration's).
    ``truth``: the oracle's interaction truth (:func:`oracle_truth`; by default, for a plan made in physics,
    the overlap calibration of skills overlapping at random phases in the team's geometry, read only here:
    the synchronous pipeline keeps the calibration's ``interactions``); ``info["truth"]`` says which."""
    from sortenv.async_team import DEFAULT_TICK
    from sortenv.team import TeamModel

    t0 = time.perf_counter()
    tick = DEFAULT_TICK if tick is None else tick
    team = team if team is not None else TeamModel(plan.config)
    model = AsyncTeamModel(tick=tick, team=team)
    jm = JointModel(team, plan.weights, collision_cost=plan.collision_cost)
    p_true, truth_note = oracle_truth(plan, team, truth)
    br, orc, pred = _predict(plan, model, jm, p_true)
    info = {"tick": model.tick, "async_states": model.n_states, "best_response": br.summary(), "oracle": orc.summary(),
            "seconds": time.perf_counter() - t0, "predicted": pred, "truth": truth_note}
    log(f"async plan (tick {model.tick:g} s, {model.n_states:,} async states): predicted expert alone {pred['solo']:.1f} s, "
        f"team {pred['team']:.1f} s ({100 * pred['team_saving']:.1f} % less), oracle {pred['oracle']:.1f} s "
        f"({100 * pred['oracle_saving']:.1f} % less; its interaction truth: {truth_note['source']}), in "
        f"{info['seconds']:.1f} s")
    if ablate_durations:
        c = plan.config
        alone = dataclasses.replace(c.durations, by_origin=())
        info["predicted_by_durations"] = by = {}
        for name, cfg in (("one per action", c.replace(durations=alone, team_durations=None)),
                          ("by origin", c.replace(team_durations=None))):
            m = AsyncTeamModel(tick=tick, team=TeamModel(cfg))
            by[name] = _predict(plan, m, JointModel(m.team, plan.weights, collision_cost=plan.collision_cost), p_true)[2]
            log(f"  durations {name}: predicted expert alone {by[name]['solo']:.1f} s, team {by[name]['team']:.1f} s, "
                f"oracle {by[name]['oracle']:.1f} s")
            del m
        by["by origin, in a team"] = pred
    return AsyncPlan(tick=model.tick, br_policy=br.policy, oracle_policy=orc.policy, predicted=pred, info=info, model=model)


def async_agents(aplan: AsyncPlan, team, expert, naive) -> dict:
    """The reference pairs on the async model (as :func:`solvers.worlds.build_agents` names them):
    ``team`` the true ``expert`` (acting when free, :class:`WhenFree`) with the async best response,
    ``naive`` the expert with ``naive`` acting when free, ``oracle`` the async oracle's joint policy
    driving both."""
    model = aplan.async_model(team)
    ex = WhenFree(expert, model)
    return {"team": (ex, AsyncAgent(model, aplan.br_policy, role="learner")),
            "naive": (ex, WhenFree(naive, model)),
            "oracle": tuple(AsyncAgent(model, aplan.oracle_policy, role=r, joint_actions=True)
                            for r in ("expert", "learner"))}
