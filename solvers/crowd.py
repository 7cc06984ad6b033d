"""Best responses in a crowd: one learner (or two, planned together) beside robots whose policies are fixed.

:class:`sortenv.crowd.CrowdModel` composes the robots' steps in robot order, so with robots
``0 .. k-1`` following fixed policies ``a_r(s)`` (the experts' learned policies) their part of a
joint step is one ``(S, S)`` matrix, ``Pre``: robot 0's rows under its actions, each next robot's
step under the action chosen at ``s`` (column ``m`` of row ``s`` moved to ``a_r(s) * S + m``, times
the robot's stacked ``(A * S, S)`` step matrix, the shift :meth:`solvers.factored.FactoredJoint.policy_mdp`
makes).  The planned robots are the last ones: one learner, whose every action's backup is
``Pre @ (L_step V')``, or two learners planned centrally, the first's action a *block* as the
oracle's expert actions are in :mod:`solvers.factored`.  ``V' = V[countdown]`` (the lock counts down
after the robots' steps).  Where robots interact, each interacting pair's outcome is drawn from the
planning model's ``outcome_prob`` (:meth:`~sortenv.crowd.CrowdModel.outcome_sets`: nobody collides,
only minor collisions, or which robots lock), and the reward is the model's
(the flat penalty for the robots at an interaction's table, every other robot's own reward:
:attr:`~sortenv.crowd.CrowdModel.own_reward`) minus ``collision_cost`` times the probability that something
collides.

The problem is solved by :func:`solvers.factored.solve` (the modified policy iteration of
:func:`solvers.mdp.value_iteration`), with this class's backups and policy matrices.  With two robots
it is the two-robot best response (a test compares the values state by state).
"""

from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace
from typing import Any

import numpy as np
import scipy.sparse as sp

from solvers.ba_dec_mdp import BestResponse, joint_of_solo, planning_weights
from solvers.evaluate import summarise_team_runs
from solvers.factored import BlockBackups, row_view
from solvers.factored import solve as solve_factored
from sortenv.crowd import CrowdModel

__all__ = ["CrowdResponse", "FactoredCrowd", "crowd_best_response", "crowd_policy", "forecast", "respond_in_crowd",
           "run_crowd", "run_physics_crowd", "summarise"]


def crowd_policy(model: CrowdModel, robot: int, solo_policy) -> np.ndarray:
    """Robot ``robot``'s policy over the crowd's joint states from its solo policy (noop where its own
    task is done, its arm is locked or it is en route)."""
    if not 0 <= int(robot) < model.n_robots:
        raise ValueError(f"robot={robot!r} is invalid: 0..{model.n_robots - 1}")
    r = int(robot)
    return joint_of_solo(model.solo, model.local[r], model.is_locked[r] | (model.transit[r] > 0), solo_policy)


def _shift(M: sp.csr_matrix, a: np.ndarray, A: int) -> sp.csr_matrix:
    """``(S, A * S)``: row ``s`` of ``M`` with each column ``m`` moved to ``a[s] * S + m``."""
    S = M.shape[0]
    rows = np.repeat(np.arange(S), np.diff(M.indptr))
    return sp.csr_matrix((M.data, M.indices.astype(np.int64) + a[rows] * S, M.indptr), shape=(S, A * S))


class FactoredCrowd(BlockBackups):
    """Bellman backups of the crowd's planning problem: robots ``0 .. k-1`` fixed to ``fixed[r]``
    (``(S,)`` actions over joint states), the rest (one or two) planned.

    Args:
        model: the crowd's joint states and individual dynamics (its ``outcome_prob`` is not read).
        weights: every robot's reward weights (the learned expert weights, shared by the learner).
        outcome_prob: ``(n_contexts, 3)`` the planning model's interaction outcomes (the posterior
            mean of the learner's counts; the truth for an oracle).
        fixed: the fixed robots' joint policies, robot 0 first.
        penalty, discount, collision_cost, normalise: as :class:`solvers.ba_dec_mdp.JointModel`.
    """

    def __init__(self, model: CrowdModel, weights, outcome_prob, fixed, *, penalty: float | None = None,
                 discount: float | None = None, collision_cost: float | None = None, normalise: bool = True):
        self.model, N, S, A = model, model.n_robots, model.n_states, model.n_actions
        self.S, self.A, self.ar = S, A, np.arange(S)
        fixed = [np.asarray(a, dtype=np.int64) for a in fixed]
        if not 1 <= N - len(fixed) <= 2:
            raise ValueError(f"{len(fixed)} fixed policies for {N} robots: plan one or two robots (the last ones)")
        for r, a in enumerate(fixed):
            if a.shape != (S,) or a.min() < 0 or a.max() >= A:
                raise ValueError(f"fixed[{r}] must be ({S},) actions in 0..{A - 1} over joint states, got shape {a.shape}")
        self.fixed = fixed
        p = np.asarray(outcome_prob, dtype=float)
        if p.shape != (model.n_contexts, 3) or np.any(p < 0) or not np.allclose(p.sum(axis=1), 1.0):
            raise ValueError(f"outcome_prob must be ({model.n_contexts}, 3) rows of probabilities, got shape {p.shape}")
        self.p = p
        w, self.collision_cost = planning_weights(model.task, weights, normalise=normalise, collision_cost=collision_cost)
        self.penalty = float(model.config.interaction_penalty if penalty is None else penalty)
        self.jm = SimpleNamespace(discount=float(model.config.discount if discount is None else discount))
        R = model.local_rewards(w) * model.own_reward[:, :, None]  # the robots at an interaction's table share the penalty
        self.planned = list(range(len(fixed), N))
        self.learner = N - 1
        self._fixed_reward = sum((R[r, self.ar, a] for r, a in enumerate(fixed)), np.zeros(S))
        self._fixed_reward += np.where(model.interaction, self.penalty, 0.0)
        self._R_block = R[self.planned[0]] if len(self.planned) == 2 else None
        self._R_learner = R[self.learner]
        self.pre = self._pre()
        self.L = model.steps[self.learner]
        n_blocks = 1 if len(self.planned) == 1 else A
        self.blocks = list(range(n_blocks))
        self._B = None if n_blocks == 1 else [row_view(model.steps[self.planned[0]], k * S, (k + 1) * S)
                                              for k in range(A)]
        self.I = np.flatnonzero(model.free.any(axis=0))
        self.terminal = np.flatnonzero(model.terminal)
        self._mixes: dict[int, tuple] = {}
        self._rewards: dict[int, np.ndarray] = {}
        self.nonzeros = int(self.L.nnz) + (int(self.pre.nnz) if self.pre is not None else 0) + (
            int(model.steps[self.planned[0]].nnz) if n_blocks > 1 else 0)

    def _pre(self) -> sp.csr_matrix | None:
        """The fixed robots' composed step, ``(S, S)``, or ``None`` without fixed robots."""
        if not self.fixed:
            return None
        m, S = self.model, self.S
        P = m.steps[0][self.fixed[0] * S + self.ar]
        for r in range(1, len(self.fixed)):
            P = (_shift(P, self.fixed[r], self.A) @ m.steps[r]).tocsr()
        P.sum_duplicates()
        return P

    def _actions(self, rows: np.ndarray, block, learner) -> list:
        acts = [a[rows][:, None] if np.ndim(learner) == 2 else a[rows] for a in self.fixed]
        if len(self.planned) == 2:
            acts.append(block)
        acts.append(learner)
        return acts

    def _mix(self, k: int):
        """Block ``k``'s interacting rows over the free interaction states: ``(P(none), P(minor),
        [(major successors, P)])``, each ``(len(I), A)``; cached."""
        if k not in self._mixes:
            I = self.I
            ctx = self.model.pair_contexts(I[:, None], self._actions(I, k, np.arange(self.A)[None, :]))
            none, minor, majors = self.model.outcome_sets(ctx, self.p)
            self._mixes[k] = (none, minor, [(self.model.major_next(b)[I], pr) for b, pr in majors.items()])
        return self._mixes[k]

    def _reward(self, k: int) -> np.ndarray:
        """``(S, A)`` team reward of block ``k`` and every learner action (the expected collision cost on
        interacting rows, 0 in terminal states); cached: it does not change between backups."""
        if k not in self._rewards:
            R = self._fixed_reward[:, None] + self._R_learner
            if self._R_block is not None:
                R = R + self._R_block[:, k][:, None]
            if self.collision_cost:
                R[self.I] -= self.collision_cost * (1.0 - self._mix(k)[0])
            R[self.terminal] = 0.0
            self._rewards[k] = R
        return self._rewards[k]

    def learner_values(self, V: np.ndarray) -> np.ndarray:
        """``LV[m, a] = (L_step[a] V[countdown])(m)``."""
        return np.ascontiguousarray((self.L @ V[self.model.countdown]).reshape(self.A, self.S).T)

    def q_block(self, k: int, V: np.ndarray, LV: np.ndarray) -> np.ndarray:
        X = LV if self._B is None else self._B[k] @ LV
        cont = X if self.pre is None else self.pre @ X
        if cont is LV:  # rows are written below: LV serves every block
            cont = LV.copy()
        I = self.I
        none, minor, majors = self._mix(k)
        c = none * cont[I] + minor * V[self.model.countdown[I]][:, None]
        for nxt, pr in majors:
            c += pr * V[np.maximum(nxt, 0)][:, None]
        cont[I] = c
        cont[self.terminal] = V[self.terminal][:, None]
        return self._reward(k) + self.jm.discount * cont

    def policy_mdp(self, pi: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(P_pi, r_pi)`` of joint-index policy ``pi`` (``block * A + learner action``)."""
        S, A, m, I = self.S, self.A, self.model, self.I
        k, aL = np.divmod(np.asarray(pi, dtype=np.int64), A)
        P = self.pre if self.pre is not None else sp.identity(S, format="csr")
        if self._B is not None:
            P = (_shift(P, k, A) @ m.steps[self.planned[0]]).tocsr()
        P = (_shift(P, aL, A) @ self.L).tocsr()
        P = sp.csr_matrix((P.data, m.countdown[P.indices], P.indptr), shape=(S, S))
        ctx = m.pair_contexts(I, self._actions(I, k[I], aL[I]))
        none, minor, majors = m.outcome_sets(ctx, self.p)
        scale = np.ones(S)
        scale[I] = none
        scale[self.terminal] = 0.0
        rows, cols, vals = [I, self.terminal], [m.countdown[I], self.terminal], [minor, np.ones(self.terminal.size)]
        for b, pr in majors.items():
            rows.append(I)
            cols.append(np.maximum(m.major_next(b)[I], 0))
            vals.append(pr)
        P = sp.diags(scale) @ P + sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                                shape=(S, S))
        P = P.tocsr()
        P.sum_duplicates()
        P.eliminate_zeros()
        r = np.empty(S)
        for b in self.blocks:  # each state's reward under its block and learner action, as the backups read it
            at = np.flatnonzero(k == b)
            r[at] = self._reward(b)[at, aL[at]]
        return P, r


def crowd_best_response(model: CrowdModel, weights, fixed, outcome_prob, *, collision_cost: float | None = None,
                        normalise: bool = True, epsilon: float = 1e-4) -> BestResponse:
    """The best response of the last robot (or the last two, planned together: ``policy`` is then the
    joint index ``a_first * A + a_last``) to the fixed policies ``fixed`` of robots ``0 .. k-1``
    under the planning model ``outcome_prob`` (:class:`FactoredCrowd`)."""
    t0 = time.perf_counter()
    fc = FactoredCrowd(model, weights, outcome_prob, fixed, collision_cost=collision_cost, normalise=normalise)
    build = time.perf_counter() - t0
    policy, V, iterations, seconds = solve_factored(fc, epsilon=epsilon)
    return BestResponse(policy=policy, V=V, Q=np.empty((0, 0)), states=model.n_states, nonzeros=fc.nonzeros,
                        build_seconds=build, solve_seconds=seconds, iterations=iterations)


@dataclasses.dataclass(frozen=True)
class CrowdResponse:
    """A crowd's plan: the model, the planned robots' policies over its joint states (``policies[i]`` for
    robot ``first + i``), the experts' policies as the learner learned them, and the solve."""

    model: CrowdModel
    first: int
    policies: tuple[np.ndarray, ...]
    experts_learned: tuple[np.ndarray, ...]
    solution: BestResponse


def respond_in_crowd(plan, n_robots: int, *, learners: int = 1, model: CrowdModel | None = None,
                     collision_cost: float | None = None) -> CrowdResponse:
    """The last ``learners`` robots (1, or 2 planned together) of a crowd of ``n_robots`` best-respond to
    the experts (robots ``0 .. n_robots - learners - 1``), from a two-robot :class:`solvers.method.Plan`:
    every expert follows the learned reward's policy (``plan.irl_policy``: the learner watched one of
    them), the interactions are the plan's learned counts (the posterior mean; a pair's contexts are the
    same whichever two robots reach, so what was learned beside one robot holds for every pair), the
    weights the learned ones (normalised, as the two-robot best response)."""
    if learners not in (1, 2) or n_robots - learners < 1:
        raise ValueError(f"learners={learners!r} with n_robots={n_robots!r}: one or two learners and at least one expert")
    cfg = plan.config.replace(n_robots=int(n_robots))
    model = model if model is not None else CrowdModel(cfg)
    if model.config != cfg:
        raise ValueError("model was built for another configuration than the plan's with n_robots")
    k = n_robots - learners
    experts = tuple(crowd_policy(model, r, plan.irl_policy) for r in range(k))
    counts = plan.interaction_counts()
    cc = plan.collision_cost if collision_cost is None else collision_cost
    sol = crowd_best_response(model, plan.weights, list(experts), counts.mean(), collision_cost=cc)
    pols = (sol.policy,) if learners == 1 else tuple(np.divmod(sol.policy, model.n_actions))
    return CrowdResponse(model=model, first=k, policies=pols, experts_learned=experts, solution=sol)


def forecast(model: CrowdModel, policies, outcome_prob=None, *, horizon: int | None = None) -> dict[str, Any]:
    """Exact expectations of one episode of the crowd env from its start, robot ``r`` acting
    ``policies[r][s]`` (``(S,)`` arrays over joint states, robot order, as :func:`run_crowd`), under the
    interaction model ``outcome_prob`` (default the hidden truth: what :func:`run_crowd`'s records estimate;
    a planner's own model, e.g. the posterior mean of its counts, gives what that planner predicts).

    The policy's chain (:meth:`FactoredCrowd.policy_mdp`) is propagated forward for ``horizon`` steps
    (default ``config.max_steps``, where the env truncates).  Returns ``time`` (s, a joint step lasting its
    slowest robot's step), ``steps``, ``unfinished`` (the probability that the task is not done by then) and
    ``by_pair``: each pair's (:attr:`CrowdModel.pairs`) expected ``minor`` and ``major`` draws, ``steps``
    (interacting steps) and ``major_by_context`` (expected majors per interaction context, a list over
    ``range(model.n_contexts)``), keyed as :func:`run_crowd`'s ``by_pair`` with the robots' indices
    (``"0/1"``)."""
    N, S = model.n_robots, model.n_states
    pols = [np.asarray(a, dtype=np.int64) for a in policies]
    if len(pols) != N:
        raise ValueError(f"{len(pols)} policies for {N} robots")
    p = model.outcome_prob if outcome_prob is None else np.asarray(outcome_prob, dtype=float)
    H = int(model.config.max_steps if horizon is None else horizon)
    if H < 0:
        raise ValueError(f"horizon={horizon!r} is invalid: >= 0 steps")
    fc = FactoredCrowd(model, model.task.weights, p, pols[:-1], collision_cost=0.0, normalise=False)
    P, _ = fc.policy_mdp(pols[-1])
    PT = P.T.tocsr()
    ar = np.arange(S)
    seconds = np.max([model.step_seconds[r, ar, pols[r]] for r in range(N)], axis=0)
    seconds[model.terminal] = 0.0
    x, occupancy, live = np.zeros(S), np.zeros(S), ~model.terminal
    x[model.start] = 1.0
    for _ in range(H):
        occupancy += x
        x = PT @ x
        if x[live].sum() < 1e-15:  # done in every run but a negligible share: the rest adds nothing
            break
    occupancy[model.terminal] = 0.0  # the env stops there
    I = fc.I
    ctx = model.pair_contexts(I, [a[I] for a in pols])
    d = occupancy[I]
    by_pair = {}
    for k, (i, j) in enumerate(model.pairs):
        hit = ctx[k] >= 0
        c = ctx[k][hit]
        w = d[hit]
        by_pair[f"{i}/{j}"] = {"minor": float(w @ p[c, 1]), "major": float(w @ p[c, 2]), "steps": float(w.sum()),
                               "major_by_context": np.bincount(c, w * p[c, 2], minlength=model.n_contexts).tolist()}
    return {"time": float(occupancy @ seconds), "steps": float(occupancy.sum()),
            "unfinished": float(x[live].sum()), "by_pair": by_pair}


def run_crowd(env, policies, *, seed: int) -> dict[str, Any]:
    """One episode of a crowd env (``observation="index"``) with robot ``r`` acting ``policies[r][s]``
    (``(S,)`` arrays over joint states, one per robot in robot order).  The record of
    :func:`solvers.evaluate.run_team`."""
    if len(policies) != len(env.possible_agents):
        raise ValueError(f"{len(policies)} policies for {len(env.possible_agents)} robots {env.possible_agents}")
    obs, infos = env.reset(seed=seed)
    steps, term, names = 0, False, env.possible_agents
    while env.agents:
        s = env.state_index
        obs, _, terms, _, infos = env.step({a: int(p[s]) for a, p in zip(names, policies)})
        steps += 1
        term = terms[names[0]]
    i = infos[names[0]]
    return {"by_pair": i["collisions_by_pair"], "sorted_correctly": i["sorted_correctly"],
            "sorted_wrongly": i["sorted_wrongly"], "time": i["elapsed_time"], "steps": steps,
            "collisions_minor": i["collisions_minor"], "collisions_major": i["collisions_major"],
            "floor": i["balls"]["floor"], "finished": bool(term)}


def run_physics_crowd(env, model: CrowdModel, policies, *, seed: int) -> dict[str, Any]:
    """One episode of the MuJoCo team env of ``model.n_robots`` robots (skills mode): whenever a robot is
    free it acts ``policies[r][s]`` at the joint state ``s`` the physics reads (``env.state()``, the crowd
    model's fields, projected on the model's states: :func:`sortenv.mujoco.abstraction.project_crowd_state`),
    a busy robot's noop is ignored.  The record of :func:`run_crowd` (``by_pair``: the
    collisions of each pair of robots, as the physics labels them) and the robots' contacts."""
    if len(policies) != model.n_robots or len(env.possible_agents) != model.n_robots:
        raise ValueError(f"{len(policies)} policies and {len(env.possible_agents)} robots for a model of {model.n_robots}")
    from sortenv.mujoco.abstraction import project_crowd_state

    _, infos = env.reset(seed=seed)
    names, noop, steps, term = env.possible_agents, model.task.NOOP, 0, False
    while env.agents:
        s = project_crowd_state(model, env.state())
        acts = {a: noop if infos[a]["busy"] else int(p[s]) for a, p in zip(names, policies)}
        _, _, terms, _, infos = env.step(acts)
        steps += 1
        term = terms[names[0]]
    i = infos[names[0]]
    return {"by_pair": i.get("collisions_by_pair", {}), "sorted_correctly": i["sorted_correctly"],
            "sorted_wrongly": i["sorted_wrongly"], "time": i["elapsed_time"], "steps": steps,
            "collisions_minor": i["collisions_minor"], "collisions_major": i["collisions_major"],
            "floor": i["balls"]["floor"], "finished": bool(term), "robot_contacts": i["robot_contacts"]}


def summarise(runs, n_balls: int) -> dict[str, Any]:
    """Means of :func:`run_crowd` records (:func:`solvers.evaluate.summarise_team_runs`) and the runs that
    sorted all ``n_balls`` correctly."""
    out = summarise_team_runs(runs)
    out["all_correct"] = int(sum(r["sorted_correctly"] == n_balls and r["finished"] for r in runs))
    return out
