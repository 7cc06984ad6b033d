"""Any number of robots at one table: the discrete joint model of a crowd (``TaskConfig.n_robots``).

The two-robot model (:mod:`sortenv.team`) with ``N`` robots.  A joint state is each robot's
``(location_i, arm_i, held_i)``, the balls left of each color, ``lock`` and ``locked``, and each
robot's ``transit_i`` (:meth:`sortenv.task.Task.crowd_fields`).  One joint step is the robots'
individual steps composed in robot order (robot 0 first, each on the table the ones before it
left), then the lock's countdown:

* ``steps[r]``: CSR ``(A * S, S)``, row ``a * S + s``: the joint state after robot ``r`` alone
  executes intended action ``a`` from ``s`` by its own single-robot dynamics (the two-robot
  model's :func:`~sortenv.team.robot_step_matrix`); a robot whose arm is locked stays put;
* ``countdown[s]``: the lock one step further on (where it reaches 0 the locked arms are released,
  retracted, as in the two-robot model).

Where two or more robots are at the table (*interaction states*), each robot's action has a
*kind* (:func:`sortenv.team.interaction_kinds`: a reaching action, or ``hold`` with
``TaskConfig.hold_interactions``), and **every pair** ``i < j`` of robots whose kinds are both set
(not both ``hold``) is interacting, with the two-robot model's contexts: ``i``'s kind takes the
expert's row of ``collision_prob``, ``j``'s the learner's column.  Each interacting pair draws its
outcome independently from the hidden ``outcome_prob[context]``; then

* every pair ``none``: the composition above;
* some pair ``major`` (and whatever the others drew): the robots of every major pair have their
  arms locked together for ``lock_steps`` steps (extended, held balls lost to the floor); the
  other robots lose the step;
* otherwise (some ``minor``): every robot loses the step (the state is unchanged but for the countdown).

A collision thus costs the whole team its step: with two robots exactly the two-robot model (a test
checks the values of both agree state by state).  A robot whose arm is locked does not interact;
while a lock runs, another pair's major collision locks the union of both sets for ``lock_steps``
again (one countdown; with three robots two free ones beside a locked pair cannot happen).
The team reward is the flat ``interaction_penalty`` for the robots at the table in an interaction
state (two or more there) and every other robot's own reward (a robot dropping a ball at a bin while
two others reach at the table still sorts it): with two robots the two-robot model's (the penalty in
interaction states, the two rewards summed outside).  A joint step lasts as long as the slowest robot's step.  Learners
must not read ``outcome_prob``: it is there for the env and for evaluation.
"""

from __future__ import annotations

import itertools

import numpy as np

from sortenv.codec import StateCodec
from sortenv.tabular import SoloModel
from sortenv.task import EXTENDED, RETRACTED, Task, TaskConfig
from sortenv.team import gather_per_robot, interaction_kinds, interaction_model, robot_step_matrix, solo_states

__all__ = ["CrowdModel", "CrowdViews", "robot_names", "robot_suffix"]


def robot_names(n_robots: int) -> tuple[str, ...]:
    """The agents of a team of ``n_robots``: ``("expert", "learner")`` for two (the paper's team),
    else ``"expert_0"``, ..., ``"expert_<n-2>"`` and ``"learner"`` (the learner is the last robot)."""
    n = int(n_robots)
    if n < 2:
        raise ValueError(f"n_robots={n_robots!r}: a team has at least two robots")
    return ("expert", "learner") if n == 2 else tuple(f"expert_{i}" for i in range(n - 1)) + ("learner",)


def robot_suffix(name: str, n_robots: int) -> tuple[str, int | None]:
    """``("location", 2)`` for the joint field ``"location_2"``; ``(name, None)`` for a field of no robot."""
    base, _, tail = name.rpartition("_")
    if base and tail.isdigit() and int(tail) < n_robots:
        return base, int(tail)
    return name, None


class CrowdViews:
    """Each robot's observation of a crowd's joint state (:meth:`sortenv.task.Task.crowd_fields`), in both
    worlds: the joint fields with the robots renumbered from its view, itself first, then the others in
    robot order.  Its own fields are named without a suffix, the ``k``-th other robot's ``other_<k>_<field>``,
    and the ``locked`` bit set has its bits renumbered the same way (bit 0: its own arm); every robot's view
    has the joint state's radices."""

    def __init__(self, fields, n_robots: int):
        self.n = n = int(n_robots)
        self.names = tuple(self._name(f) for f in fields.names)
        self.radices = np.asarray(fields.radices, dtype=np.int64)
        self._gather, self._order = [], []
        for k in range(n):
            order = [k] + [j for j in range(n) if j != k]  # view index v -> robot order[v]
            g = []
            for name in fields.names:
                base, v = robot_suffix(name, n)
                g.append(fields[f"{base}_{order[v]}"] if v is not None else fields[name])
            self._gather.append(np.array(g, dtype=np.int64))
            self._order.append(order)
        self._locked = fields["locked"]

    def _name(self, field: str) -> str:
        base, v = robot_suffix(field, self.n)
        if v is None:
            return field
        return base if v == 0 else f"other_{v - 1}_{base}"

    def view(self, joint: np.ndarray, k: int) -> np.ndarray:
        """Robot ``k``'s view (:attr:`names`) of the joint state ``joint``."""
        v = np.asarray(joint, dtype=np.int64)[self._gather[k]]
        m = int(joint[self._locked])  # bit ``order[b]`` of the joint mask is bit ``b`` of the view's
        v[self._locked] = sum(((m >> r) & 1) << b for b, r in enumerate(self._order[k]))
        return v


class CrowdModel:
    """Joint-state codec, per-robot step matrices and the true interaction model of
    ``config.n_robots`` robots at one table (see the module docstring).

    Args:
        config: task configuration shared by every robot (``n_robots`` of them).
        solo: an already built :class:`SoloModel` with ``absorbing=False`` (built if omitted).
    """

    def __init__(self, config: TaskConfig | None = None, *, solo: SoloModel | None = None):
        self.task = Task(config)
        self.config = c = self.task.config
        self.n_robots = N = c.n_robots
        if solo is None:
            solo = SoloModel(c, absorbing=False)
        if solo.absorbing or solo.config != c:
            raise ValueError("CrowdModel needs the non-absorbing SoloModel of the same configuration")
        self.solo = solo
        self.fields_layout = self.task.crowd_fields(N)
        self.codec = StateCodec(self.fields_layout, self._valid)
        self.n_states, self.n_actions = self.codec.n_states, self.task.n_actions
        self.fields = self.codec.table
        f = {n: self.fields[:, i] for i, n in enumerate(self.codec.names)}
        self._state_sets(f)
        #: steps[r]: robot r's joint step matrix (its arm locked: it stays)
        self.steps = [robot_step_matrix(self.codec, solo, self.local[r], self.is_locked[r], f"_{r}",
                                        who=f"robot {r}") for r in range(N)]
        self._countdown(f)
        (self.context_pairs, self.n_contexts, self.ctx_of_kinds, self.ctx_offset,
         self.outcome_prob) = interaction_model(self.task, self.left.sum(axis=1))
        #: the robot pairs (i, j), i < j, every one of which can interact at the table
        self.pairs = list(itertools.combinations(range(N), 2))
        #: the free interaction states: two or more robots free at the table, the task not done
        self.free = self._free()
        self.kind = np.stack([interaction_kinds(solo, self.local[r], f[f"arm_{r}"], self.free[r]) for r in range(N)])
        masks = np.stack([solo.valid[self.local[r]] for r in range(N)])
        for r in range(N):
            masks[r, self.is_locked[r], :] = False
        masks[:, :, self.task.NOOP] = True
        #: action_masks[r, s, a]: the precondition (only noop while robot r's arm is locked or it is en route)
        self.action_masks = masks
        #: step_seconds[r, s, a]: seconds of robot r's step with intended action a (a joint step lasts the longest)
        self.step_seconds = gather_per_robot(self.local, solo.step_seconds)
        #: own_reward[r, s]: robot r's own reward counts in the team reward (it is not at the table of an
        #: interaction state, whose robots share the flat penalty instead)
        self.own_reward = ~(self.interaction[None, :] & self.at_table)
        #: true team reward pieces: R_local[r, s, a] under the configured weights
        self.R_local = self.local_rewards(self.task.weights)
        self._major: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------------ construction
    def _valid(self, lock, locked, **f):
        """Balls conserved per color; a robot en route is away from home with its arm retracted; a
        lock holds two or more robots, each at the table with its arm extended and its hand empty."""
        t, N = self.task, self.n_robots
        ok = np.ones(np.shape(lock), dtype=bool)
        for c, col in enumerate(t.colors):
            ok &= f[f"left_{col}"] + sum(f[f"held_{r}"] == 1 + c for r in range(N)) <= t.counts[c]
        n_locked = np.zeros(np.shape(lock), dtype=np.int64)
        for r in range(N):
            loc, arm, held, tr = f[f"location_{r}"], f[f"arm_{r}"], f[f"held_{r}"], f[f"transit_{r}"]
            ok &= (tr == 0) | ((arm == RETRACTED) & (loc != t.HOME))
            bit = (locked >> r) & 1
            n_locked += bit
            ok &= (bit == 0) | ((loc == t.TABLE) & (arm == EXTENDED) & (held == t.NOTHING) & (tr == 0))
        return ok & ((lock == 0) == (locked == 0)) & ((locked == 0) | (n_locked >= 2))

    def _state_sets(self, f: dict[str, np.ndarray]) -> None:
        t, N = self.task, self.n_robots
        F = self.fields_layout
        self.left = np.ascontiguousarray(self.fields[:, F.span("left_")])
        self.lock, self.locked_mask = f["lock"], f["locked"]
        self.transit = np.stack([f[f"transit_{r}"] for r in range(N)])
        self.location = np.stack([f[f"location_{r}"] for r in range(N)])
        self.held = np.stack([f[f"held_{r}"] for r in range(N)])
        #: is_locked[r, s]: robot r's arm is locked
        self.is_locked = np.stack([((self.locked_mask >> r) & 1).astype(bool) for r in range(N)])
        #: solo state index of each robot's local view of the joint state
        self.local = np.stack([solo_states(self.solo, f[f"location_{r}"], f[f"arm_{r}"], f[f"held_{r}"], self.left,
                                           self.transit[r]) for r in range(N)])
        #: at_table[r, s]: robot r is at the table (not en route)
        self.at_table = (self.location == t.TABLE) & (self.transit == 0)
        #: interaction states: two or more robots at the table (locked ones included)
        self.interaction = self.at_table.sum(axis=0) >= 2
        self.locked = self.lock > 0
        self.terminal = (self.left.sum(axis=1) == 0) & (self.held == t.NOTHING).all(axis=0) & (self.lock == 0)
        self.start = self.codec.encode_fields(
            {**{f"location_{r}": t.HOME for r in range(N)}, **{f"arm_{r}": RETRACTED for r in range(N)},
             **{f"held_{r}": t.NOTHING for r in range(N)}, **{f"transit_{r}": 0 for r in range(N)},
             **{f"left_{col}": k for col, k in zip(t.colors, t.counts)}, "lock": 0, "locked": 0})
        self.start = int(self.start)

    def _countdown(self, f: dict[str, np.ndarray]) -> None:
        """``countdown[s]``: the lock one step on; released (lock 1 -> 0) arms retract."""
        cd = dict(f)
        cd["lock"] = np.maximum(self.lock - 1, 0)
        released = self.lock == 1
        cd["locked"] = np.where(released, 0, self.locked_mask)
        for r in range(self.n_robots):
            cd[f"arm_{r}"] = np.where(released & self.is_locked[r], RETRACTED, f[f"arm_{r}"])
        self.countdown = self.codec.encode_fields(cd)
        if np.any(self.countdown < 0):  # pragma: no cover - guarded by _valid
            raise AssertionError("the lock's countdown leaves the joint state space")

    def _free(self) -> np.ndarray:
        """``free[r, s]``: robot r can interact in s (at the table, arm not locked, another such robot
        beside it, the task not done)."""
        able = self.at_table & ~self.is_locked & ~self.terminal[None, :]
        return able & (able.sum(axis=0) >= 2)[None, :]

    # ------------------------------------------------------------------ queries
    def local_rewards(self, weights) -> np.ndarray:
        """``(N, S, A)``: each robot's reward under ``weights`` at its local view."""
        return gather_per_robot(self.local, self.solo.reward(weights))

    def pair_contexts(self, s, actions) -> np.ndarray:
        """``(n_pairs, ...)`` interaction contexts of each robot pair (:attr:`pairs`) at states ``s``
        under the robots' ``actions`` (a sequence of ``N`` arrays broadcasting with ``s``), -1 where the
        pair does not interact."""
        out = []
        for i, j in self.pairs:
            pair = self.ctx_of_kinds[self.kind[i, s, actions[i]], self.kind[j, s, actions[j]]]
            out.append(np.where(pair >= 0, pair + self.ctx_offset[s], -1))
        return np.stack(np.broadcast_arrays(*out))

    def major_next(self, robots: int) -> np.ndarray:
        """``(S,)``: the state after the robots in bitmask ``robots`` collide majorly (their arms locked
        together for ``lock_steps`` steps, extended, hands emptied; the lock of any already locked
        robots joins it), -1 where they are not all free at the table."""
        if robots not in self._major:
            f = {n: self.fields[:, i].copy() for i, n in enumerate(self.codec.names)}
            ok = np.ones(self.n_states, dtype=bool)
            for r in range(self.n_robots):
                if (robots >> r) & 1:
                    ok &= self.free[r]
                    f[f"arm_{r}"][:] = EXTENDED
                    f[f"held_{r}"][:] = self.task.NOTHING
            f["lock"][:] = self.config.lock_steps
            f["locked"] = self.locked_mask | robots
            nxt = self.codec.encode_fields(f)
            self._major[robots] = np.where(ok, nxt, -1)
        return self._major[robots]

    def outcome_sets(self, ctx: np.ndarray, outcome_prob: np.ndarray | None = None):
        """The joint outcome of the interacting pairs whose contexts are ``ctx`` (``(n_pairs, ...)``, -1
        for a pair that does not interact) under ``outcome_prob`` (default the hidden truth):
        ``(P(none), P(minor), {locked robots bitmask: P})``, each of ``ctx``'s trailing shape: no pair
        collides; some collide, none majorly; the robots of the pairs that collide majorly are these."""
        p = self.outcome_prob if outcome_prob is None else np.asarray(outcome_prob)
        hit = ctx >= 0
        q = p[np.maximum(ctx, 0)]
        pn = np.where(hit, q[..., 0], 1.0)
        pM = np.where(hit, q[..., 2], 0.0)
        none = pn.prod(axis=0)
        no_major = (1.0 - pM).prod(axis=0)
        majors: dict[int, np.ndarray] = {}
        live = [k for k in range(len(self.pairs)) if hit[k].any()]
        for n in range(1, len(live) + 1):
            for chosen in itertools.combinations(live, n):
                pr = np.ones(none.shape)
                bits = 0
                for k in live:
                    if k in chosen:
                        pr = pr * pM[k]
                        bits |= (1 << self.pairs[k][0]) | (1 << self.pairs[k][1])
                    else:
                        pr = pr * (1.0 - pM[k])
                if np.any(pr > 0):
                    majors[bits] = majors.get(bits, 0.0) + pr
        return none, no_major - none, majors

    def describe(self, s: int) -> str:
        t = self.task
        f = self.codec.decode(int(s))
        left = " ".join(f"{c}={f[f'left_{c}']}" for c in t.colors)
        parts = []
        for r, name in enumerate(robot_names(self.n_robots)):
            where = t.locations[f[f"location_{r}"]]
            if f[f"transit_{r}"]:
                where = f"en route to {where} ({f[f'transit_{r}']} steps to go)"
            lock = ", arm locked" if (f["locked"] >> r) & 1 else ""
            parts.append(f"{name}: {where}, {t.arm_positions[f[f'arm_{r}']]}, holding {t.held_items[f[f'held_{r}']]}{lock}")
        lock = f", locks for {f['lock']} steps" if f["lock"] else ""
        return "; ".join(parts) + f"; left {left}{lock}"
