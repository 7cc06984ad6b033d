"""The two-robot model of the sorting task: joint states, the shared table, interactions.

A joint state is ``(location_E, arm_E, held_E, location_L, arm_L, held_L, left_<color>..., lock,
transit_E, transit_L)`` (``E`` the expert, ``L`` the learner; the table is shared; ``transit``
the steps a robot still has to go en route, see :mod:`sortenv.task`).  One joint step is the two robots'
individual steps composed in sequence, expert first, then learner on the table the expert left:

* ``E_step``: CSR ``(A * S, S)``, row ``a * S + s``: the joint state after the expert alone
  executes intended action ``a`` from ``s`` by its own single-robot dynamics;
* ``L_step``: the same for the learner.

Where at most one robot can touch the table (not both at it, en route counting as not there)
this composition is exactly the product of the two independent individual models.  Where both
robots are at the table (*interaction states*, ``interaction[s]``), each robot's action has a
*kind* (``kind[r, s, a]``, :data:`sortenv.task.INTERACTION_KINDS`): a reaching action
(``extend``, ``close``, ``pickup``) whose precondition holds, ``hold`` (only with
``TaskConfig.hold_interactions``: any other action taken with the arm extended, the arm stays
out over the table), or none.  A joint action whose two kinds are both set, and not both
``hold``, is *interacting*: its outcome is drawn from the hidden true interaction model
``outcome_prob[context]``

* ``NONE``: no interference, the composition above;
* ``MINOR``: a minor collision, both robots lose the step (the state is unchanged);
* ``MAJOR``: arms locked for ``lock_steps`` steps, held balls lost to the floor.

``context`` numbers the interacting pairs of kinds (``context_pairs``, ``context_name``), expert
kind first, in :data:`~sortenv.task.INTERACTION_KINDS` order: 9 reaching pairs, or with holds
every pair but hold/hold (15).  A locked state counts
down deterministically and releases both arms retracted.  Learners must not read
``outcome_prob``; it is there for the env and for evaluation.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from sortenv.codec import StateCodec
from sortenv.tabular import SoloModel
from sortenv.task import EXTENDED, HOLD, INTERACTION_KINDS, RETRACTED, Task, TaskConfig

__all__ = ["TeamModel", "NONE", "MINOR", "MAJOR", "OUTCOMES", "SEVERITY", "context_pairs", "interaction_kinds",
           "interaction_model", "robot_step_matrix",
           "gather_per_robot", "solo_states", "worse"]

NONE, MINOR, MAJOR = 0, 1, 2
OUTCOMES = ("none", "minor", "major")
#: severity of each outcome label (its index in OUTCOMES): the one order of collision severities
SEVERITY = {name: k for k, name in enumerate(OUTCOMES)}


def worse(a: str, b: str) -> str:
    """The more severe of two outcome labels (:data:`OUTCOMES` order)."""
    return a if SEVERITY[a] >= SEVERITY[b] else b

ROLES = ("expert", "learner")


def interaction_model(task: Task, left_total: np.ndarray):
    """The interaction contexts of a team at the table and their hidden true outcomes, from the
    balls left of each joint state (``left_total``): ``(context_pairs, n_contexts, ctx_of_kinds,
    ctx_offset, outcome_prob)``.

    A context is a pair of kinds at a spread level (:meth:`sortenv.task.Task.spread_level`:
    always 0 on the compact table): ``context = ctx_offset[s] + ctx_of_kinds[kind_1, kind_2]``, the
    first robot's kind (the expert's in a pair) indexing the row.  ``ctx_of_kinds`` is ``-1`` where the
    pair does not interact (row and column ``K``, also reached by index -1, stand for "no kind");
    ``outcome_prob[context, outcome]`` over :data:`OUTCOMES`."""
    K = len(INTERACTION_KINDS)
    pairs = context_pairs(task.config.hold_interactions)
    n_pairs, n_levels = len(pairs), task.n_spread_levels
    ctx_of_kinds = np.full((K + 1, K + 1), -1, dtype=np.int64)
    for i, (e, l) in enumerate(pairs):
        ctx_of_kinds[e, l] = i
    ctx_offset = (task.spread_level(left_total) * n_pairs).astype(np.int64)
    by_level = task.level_collision()
    cp = np.stack([by_level[:, e, l] for e, l in pairs], axis=1).ravel()
    m = task.config.major_fraction
    outcome_prob = np.stack([1.0 - cp, cp * (1.0 - m), cp * m], axis=1)
    return pairs, n_pairs * n_levels, ctx_of_kinds, ctx_offset, outcome_prob


def interaction_kinds(solo: SoloModel, local: np.ndarray, arm: np.ndarray, free: np.ndarray) -> np.ndarray:
    """``(S, A)`` int8: what one robot's action is in an interaction (index in
    :data:`~sortenv.task.INTERACTION_KINDS`), or -1: a reaching action whose precondition holds at its
    local state ``local``, ``hold`` for any other action with its arm extended (``arm``) when the
    configuration has hold interactions; -1 everywhere the robot is not ``free`` to interact."""
    ri = solo.task.reach_index
    k = np.where(solo.valid[local] & (ri >= 0)[None, :], ri[None, :], -1)
    if solo.config.hold_interactions:
        k = np.where((k < 0) & (arm == EXTENDED)[:, None], HOLD, k)
    k[~free] = -1
    return k.astype(np.int8)


def solo_states(solo: SoloModel, loc, arm, held, left: np.ndarray, transit) -> np.ndarray:
    """The solo state index of one robot's local view of each joint state: its own location, arm, held
    and transit, and the shared table's balls left (``left[:, c]`` per color)."""
    fields = {"location": loc, "arm": arm, "held": held, "transit": transit}
    fields.update({f"left_{c}": left[:, i] for i, c in enumerate(solo.task.colors)})
    return solo.codec.encode_fields(fields)


def gather_per_robot(local: np.ndarray, table: np.ndarray) -> np.ndarray:
    """``[table[local[0]], table[local[1]], ...]``: a solo table read at each robot's local states, gathered
    straight into the result (stacking gathered copies doubled the peak: the features alone are 0.6 GB at
    18 balls of three colors with two robots)."""
    out = np.empty((len(local), local.shape[1], *table.shape[1:]), dtype=table.dtype)
    for r in range(len(local)):
        np.take(table, local[r], axis=0, out=out[r])
    return out


def robot_step_matrix(codec: StateCodec, solo: SoloModel, local: np.ndarray, stay: np.ndarray, suffix: str, *,
                      who: str) -> sp.csr_matrix:
    """CSR ``(A * S, S)``, row ``a * S + s``: the joint state after one robot alone executes intended
    action ``a`` from ``s`` by its individual dynamics, the other robots fixed; rows where ``stay`` is
    set keep the state (one entry each, every action).  The robot's fields are ``location<suffix>``,
    ``arm<suffix>``, ``held<suffix>``, ``transit<suffix>`` of ``codec``, ``local`` its solo state in each
    joint state.

    A step moves the robot's own fields, the balls left and its transit, and keeps the others, so the
    successor's full index is ``rest[s] + put[m]``: the joint state's full index without the moved
    fields plus the place values of the solo successor ``m``'s.  Integer sums over the solo rows of
    every action at once, written straight into the CSR arrays: no field table is copied and encoded
    per transition, no COO triplets are sorted."""
    S, A = codec.n_states, solo.n_actions
    F, Fs = codec.fields, solo.task.solo_fields
    left = [f"left_{c}" for c in solo.task.colors]
    moved = F.index(f"location{suffix}", f"arm{suffix}", f"held{suffix}", *left, f"transit{suffix}")
    place = codec.place[moved]
    rest = codec.full_of_state - codec.table[:, moved] @ place
    put = solo.codec.table[:, Fs.index("location", "arm", "held", *left, "transit")] @ place
    active, locked = np.flatnonzero(~stay), np.flatnonzero(stay)
    base = np.arange(A, dtype=np.int64)[:, None]
    G = solo.P[(base * solo.n_states + local[active]).ravel()]  # row a * len(active) + i: active[i] under a
    per_row = np.diff(G.indptr)
    nxt = codec.state_of_full[rest[np.repeat(np.tile(active, A), per_row)] + put[G.indices]]
    if np.any(nxt < 0):  # pragma: no cover - composition left the joint state space
        raise AssertionError(f"{who}'s step leaves the joint state space")
    n_row = np.ones(A * S, dtype=np.int64)
    n_row[(base * S + active).ravel()] = per_row
    indptr = np.r_[0, np.cumsum(n_row)]
    own = np.ones(indptr[-1], dtype=bool)  # entries from the solo rows; the rest are the staying rows' own
    own[indptr[(base * S + locked).ravel()]] = False
    indices, data = np.empty(indptr[-1], dtype=G.indices.dtype), np.empty(indptr[-1])
    indices[own], data[own] = nxt, G.data
    indices[~own], data[~own] = np.tile(locked, A), 1.0
    M = sp.csr_matrix((data, indices, indptr), shape=(A * S, S))
    M.sum_duplicates()
    M.sort_indices()
    return M


def context_pairs(hold_interactions: bool) -> list[tuple[int, int]]:
    """The interacting pairs ``(expert kind, learner kind)`` (indices in
    :data:`~sortenv.task.INTERACTION_KINDS`) in context order: every pair of the kinds in use but
    hold/hold, expert kind first."""
    n = len(INTERACTION_KINDS) if hold_interactions else HOLD
    return [(e, l) for e in range(n) for l in range(n) if not e == l == HOLD]


class TeamModel:
    """Joint-state codec, composition matrices and the true interaction model.

    Args:
        config: task configuration shared by both robots.
        solo: an already built :class:`SoloModel` with ``absorbing=False`` (built if omitted).
    """

    def __init__(self, config: TaskConfig | None = None, *, solo: SoloModel | None = None):
        self.task = Task(config)
        self.config = self.task.config
        if self.config.n_robots != 2:
            raise ValueError(f"TeamModel is the two-robot model; TaskConfig.n_robots={self.config.n_robots} "
                             "is sortenv.crowd.CrowdModel's (any number of robots)")
        if solo is None:
            solo = SoloModel(self.config, absorbing=False)
        if solo.absorbing or solo.config != self.config:
            raise ValueError("TeamModel needs the non-absorbing SoloModel of the same configuration")
        self.solo = solo
        self.codec = StateCodec(self.task.team_fields, self._valid)
        self.n_states = self.codec.n_states
        self.n_actions = self.task.n_actions
        self.fields = self.codec.table
        f = {n: self.fields[:, i] for i, n in enumerate(self.codec.names)}
        self._state_sets(f)
        self._special_successors(f)
        #: step_seconds[r, s, a]: seconds of robot r's step with intended action a (a joint step lasts the longer)
        self.step_seconds = gather_per_robot(self.local, solo.step_seconds)
        self.E_step = self._step_matrix(0)
        self.L_step = self._step_matrix(1)
        self._interaction_model()
        self._kinds_and_masks(f)
        #: field order of the learner's view (own fields first): ``fields[:, swap_roles]``; its own inverse
        self.swap_roles = self.task.team_view(1)
        #: true team reward pieces: R_local[r, s, a] under the configured weights
        self.R_local = gather_per_robot(self.local, solo.reward())
        self.phi_local = gather_per_robot(self.local, solo.phi)

    # ------------------------------------------------------------------ construction
    def _valid(self, location_E, arm_E, held_E, location_L, arm_L, held_L, lock, transit_E, transit_L, **left):
        """Which field tuples are joint states: balls conserved per color, a robot en route is away
        from home with its arm retracted, the arms are locked only in the locked configuration."""
        t = self.task
        ok = np.ones(np.shape(lock), dtype=bool)
        for c, col in enumerate(t.colors):
            ok &= left[f"left_{col}"] + (held_E == 1 + c) + (held_L == 1 + c) <= t.counts[c]
        for loc, arm, tr in ((location_E, arm_E, transit_E), (location_L, arm_L, transit_L)):
            ok &= (tr == 0) | ((arm == RETRACTED) & (loc != t.HOME))
        locked_cfg = ((location_E == t.TABLE) & (location_L == t.TABLE) & (arm_E == EXTENDED)
                      & (arm_L == EXTENDED) & (held_E == t.NOTHING) & (held_L == t.NOTHING))
        return ok & ((lock == 0) | locked_cfg)

    def _state_sets(self, f: dict[str, np.ndarray]) -> None:
        """Per-state views: balls left, lock, transit, each robot's local state, S_I, terminal, start."""
        t = self.task
        self.left = np.ascontiguousarray(self.fields[:, t.team_fields.span("left_")])
        self.lock = f["lock"]
        self.transit = np.stack([f["transit_E"], f["transit_L"]])
        #: solo state index of each robot's local view of the joint state
        self.local = np.stack([solo_states(self.solo, f[f"location_{r}"], f[f"arm_{r}"], f[f"held_{r}"], self.left,
                                                self.transit[k]) for k, r in enumerate(("E", "L"))])
        #: interaction states S_I: both robots at the table (locked states included)
        self.interaction = (f["location_E"] == t.TABLE) & (f["location_L"] == t.TABLE) & (self.transit == 0).all(axis=0)
        self.locked = self.lock > 0
        held_total = (f["held_E"] != t.NOTHING).astype(int) + (f["held_L"] != t.NOTHING)
        self.terminal = (self.left.sum(axis=1) == 0) & (held_total == 0) & (self.lock == 0)
        self.start = self.codec.encode(t.HOME, RETRACTED, t.NOTHING, t.HOME, RETRACTED, t.NOTHING, *t.counts, 0, 0, 0)

    def _special_successors(self, f: dict[str, np.ndarray]) -> None:
        """The deterministic successors of a major collision (arms locked) and of a locked step."""
        S = self.n_states
        lockf = dict(f)
        lockf.update(arm_E=np.full(S, EXTENDED), arm_L=np.full(S, EXTENDED),
                     held_E=np.zeros(S, np.int64), held_L=np.zeros(S, np.int64),
                     lock=np.full(S, self.config.lock_steps))
        self.major_next = np.where(self.interaction & ~self.locked, self.codec.encode_fields(lockf), -1)
        cd = dict(f)
        cd["lock"] = np.maximum(self.lock - 1, 0)
        released = self.lock == 1
        cd["arm_E"] = np.where(released, RETRACTED, f["arm_E"])
        cd["arm_L"] = np.where(released, RETRACTED, f["arm_L"])
        self.lock_next = np.where(self.locked, self.codec.encode_fields(cd), np.arange(S))

    def _interaction_model(self) -> None:
        """The interacting pairs of kinds, their contexts and the hidden true outcome probabilities
        (:func:`interaction_model`)."""
        (self.context_pairs, self.n_contexts, self.ctx_of_kinds, self.ctx_offset,
         self.outcome_prob) = interaction_model(self.task, self.left.sum(axis=1))

    def _kinds_and_masks(self, f: dict[str, np.ndarray]) -> None:
        """What each robot's action is in an interaction, and each robot's action mask."""
        solo = self.solo
        free = self.interaction & ~self.locked & ~self.terminal  # the episode is over in terminal states
        #: kind[r, s, a]: what robot r's action a is in an interaction (index in INTERACTION_KINDS), or -1
        self.kind = np.stack([interaction_kinds(solo, self.local[r], f[("arm_E", "arm_L")[r]], free)
                              for r in range(2)])
        #: action_masks[r, s, a]: what robot r's action mask allows (the precondition; only noop
        #: while the arms are locked or en route)
        masks = np.stack([solo.valid[self.local[r]] for r in range(2)])
        masks[:, self.locked, :] = False
        masks[:, :, self.task.NOOP] = True
        self.action_masks = masks

    # ------------------------------------------------------------------ helpers
    def _step_matrix(self, r: int) -> sp.csr_matrix:
        """Joint transition of robot ``r`` alone acting by its individual dynamics (other fixed;
        locked states stay): :func:`robot_step_matrix`."""
        R = ("E", "L")[r]
        return robot_step_matrix(self.codec, self.solo, self.local[r], self.locked, f"_{R}", who=ROLES[r])

    # ------------------------------------------------------------------ queries
    def contexts(self, s, aE, aL) -> np.ndarray:
        """Interaction context of the joint transitions ``(s, aE, aL)`` (arrays broadcast), -1 where
        they are not interacting."""
        pair = self.ctx_of_kinds[self.kind[0, s, aE], self.kind[1, s, aL]]
        return np.where(pair >= 0, pair + self.ctx_offset[s], -1)

    def context(self, s: int, aE: int, aL: int) -> int:
        """Interaction context of one joint transition, or -1 if it is not interacting."""
        return int(self.contexts(s, aE, aL))

    def interacting(self, s, aE, aL):
        """Whether the joint transition ``(s, aE, aL)`` is interacting (arrays broadcast)."""
        return self.contexts(s, aE, aL) >= 0

    def context_name(self, ctx: int) -> str:
        """``"<expert kind>/<learner kind>"`` of a context index (long table: ``"... @ <n> left"``,
        ``"@ <n>+ left"`` for the pooled level)."""
        level, pair = divmod(int(ctx), len(self.context_pairs))
        e, l = self.context_pairs[pair]
        name = f"{INTERACTION_KINDS[e]}/{INTERACTION_KINDS[l]}"
        if not self.config.long_table:
            return name
        top = self.task.n_spread_levels - 1
        return f"{name} @ {level}{'+' if level == top else ''} left"

    def team_reward(self, s, aE, aL, *, R_local=None, penalty=None):
        """Team reward: the two robots' rewards summed outside S_I, the flat penalty inside."""
        R = self.R_local if R_local is None else R_local
        pen = self.config.interaction_penalty if penalty is None else penalty
        return np.where(self.interaction[s], pen, R[0][s, aE] + R[1][s, aL])

    def describe(self, s: int) -> str:
        t = self.task
        f = self.codec.decode(int(s))
        left = " ".join(f"{c}={f[f'left_{c}']}" for c in t.colors)
        parts = []
        for r, k in ((0, "E"), (1, "L")):
            where = t.locations[f["location_" + k]]
            if f["transit_" + k]:
                where = f"en route to {where} ({f['transit_' + k]} steps to go)"
            parts.append(f"{ROLES[r]}: {where}, {t.arm_positions[f['arm_' + k]]}, holding {t.held_items[f['held_' + k]]}")
        lock = f", arms locked for {f['lock']} steps" if f["lock"] else ""
        return "; ".join(parts) + f"; left {left}{lock}"
