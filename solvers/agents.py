"""Agents: the protocol every teammate follows, and the expert (the optimal single-robot policy).

**The agent protocol** (:class:`TeamAgent`).  An agent is an object with

* ``act(observation) -> int`` -- its action for its own observation: in the two-robot envs the
  per-agent ``MultiDiscrete`` fields ``[own location, own arm, own held, other location, other
  arm, other held, left_<color>..., lock, own transit, other transit]`` (in MuJoCo the observer's
  reading of them, ``obs[agent]["task"]``, projected to the nearest valid joint state); alone,
  the ``BallSort-v0`` fields;
* optionally ``reset()`` -- called at the start of every evaluated run;
* optionally ``observe(prev_infos, actions, infos)`` -- called after every joint step of a
  discrete run (``prev_infos["expert"]["state"]`` is the joint state the step started from,
  ``infos["expert"]["collision"]`` its outcome); in MuJoCo once per interacting joint step, with
  the same two fields.

The reference agents (:class:`ExpertAgent`, :class:`solvers.ba_dec_mdp.JointPolicyAgent`,
:class:`solvers.ba_dec_mdp.ReplanningLearner`) follow it; so must a user's learner evaluated
beside them (``ballsort solo-vs-team --learner module:factory``, :func:`load_factory`).

**The expert.**

:class:`ExpertAgent` answers ``act(observation) -> action`` for

* ``BallSort-v0`` observations: the ``MultiDiscrete`` fields
  ``[location, arm, held, left_<color>..., transit]`` (``observation="fields"``) or the flat
  state index (``observation="index"``);
* the two-robot discrete env's per-agent observation ``[own location, own arm, own held,
  other location, other arm, other held, left_<color>..., lock, own transit, other transit]``:
  the robot acts on its local solo state ``[own location, own arm, own held, left...,
  own transit]``; while the arms are locked (``lock > 0``) it returns ``noop`` (any action is
  ignored then).

A scalar observation is always read as a *solo* state index: the two-robot env's
``observation="index"`` (a joint state index) is not understood and must not be passed;
use its ``"fields"`` observation.

En route (``transit > 0``, where every action lets the drive go on) it returns ``noop``.
In states where the robot's own task is done (table and own hand empty,
``model.terminal``) it returns ``noop``: in the two-robot env those states are not
absorbing and the optimal-policy tie-break there would otherwise drive off.  Elsewhere it
plays the exact optimal policy (:func:`solvers.mdp.policy_iteration`; ties go to the lowest
action index).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np

from solvers import mdp
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig

__all__ = ["ExpertAgent", "IdleAgent", "TeamAgent", "check_agent", "load_factory"]


@runtime_checkable
class TeamAgent(Protocol):
    """What the run loops call on a teammate (see the module docstring): ``act`` is required,
    ``reset()`` and ``observe(prev_infos, actions, infos)`` are used when present."""

    def act(self, observation: Any) -> int: ...


class IdleAgent:
    """A teammate that only waits (``noop``: the task's wait action), so the expert sorts alone."""

    def __init__(self, noop: int):
        self.noop = int(noop)

    def act(self, observation) -> int:
        return self.noop


def check_agent(agent: Any, where: str) -> Any:
    """``agent`` if it follows the protocol, else a ``TypeError`` that says what is missing."""
    if not callable(getattr(agent, "act", None)):
        raise TypeError(f"{where} returned a {type(agent).__name__}, which has no act(observation) -> int: "
                        "a teammate is an object with act(observation) and optionally reset() and "
                        "observe(prev_infos, actions, infos) (solvers.agents.TeamAgent)")
    return agent


def load_factory(spec: str) -> Callable[..., Any]:
    """The callable named by ``"package.module:attribute"`` (imported now).

    A learner factory is called as ``factory(team, plan)`` with the joint model
    (:class:`sortenv.team.TeamModel` of the configuration the learner plans with) and the
    :class:`solvers.method.Plan` (learned weights, the expert's learned policy, the interaction
    counts, ...), and returns a :class:`TeamAgent` acting as the learner."""
    module, sep, attr = str(spec).partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"learner {spec!r} is invalid: expected 'module:factory', e.g. 'my_learner:make'")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"learner {spec!r}: cannot import module {module!r} ({exc}); is it on sys.path "
                         "(PYTHONPATH, or the current folder)?") from None
    obj = mod
    for part in attr.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise ValueError(f"learner {spec!r}: module {module!r} has no attribute {attr!r}")
    if not callable(obj):
        raise ValueError(f"learner {spec!r}: {attr!r} is a {type(obj).__name__}, not a callable factory")
    return obj


class ExpertAgent:
    """Optimal single-robot agent.

    Args:
        model_or_config: a :class:`sortenv.tabular.SoloModel`, a
            :class:`sortenv.task.TaskConfig` or ``None`` (default configuration).  A
            non-absorbing model is replaced by the absorbing model of its configuration (the
            MDP the expert plans in).
        weights: reward weights (array in feature order, or a mapping by feature name);
            default the configuration's true weights.
    """

    def __init__(self, model_or_config: SoloModel | TaskConfig | None = None, weights=None):
        if isinstance(model_or_config, SoloModel):
            model = model_or_config if model_or_config.absorbing else SoloModel(model_or_config.config)
        elif model_or_config is None or isinstance(model_or_config, TaskConfig):
            model = SoloModel(model_or_config)
        else:
            raise ValueError(f"ExpertAgent needs a SoloModel, a TaskConfig or None, got {type(model_or_config).__name__}")
        if weights is not None and not isinstance(weights, np.ndarray) and hasattr(weights, "keys"):
            weights = np.asarray(model.config.replace(weights=dict(weights)).weights)
        self.model = model
        self.task = model.task
        self.weights = model.task.weights.copy() if weights is None else np.asarray(weights, dtype=float)
        self.solution = mdp.policy_iteration(model.P, model.reward(self.weights), discount=model.config.discount)
        #: (S,) optimal action per solo state index
        self.policy = self.solution.policy
        #: (S,) optimal values per solo state index
        self.values = self.solution.V
        self.noop = self.task.NOOP
        C = self.task.n_colors
        self._solo_len = 4 + C
        self._team_len = 9 + C
        self._act = np.where(model.terminal | (model.transit > 0), self.noop, self.policy).astype(np.int64)

    def state_of(self, observation) -> int | None:
        """Solo state index of an observation, or ``None`` while the arms are locked."""
        obs = np.asarray(observation)
        if obs.ndim == 0:
            s = int(obs)
            if not 0 <= s < self.model.n_states:
                raise ValueError(f"state index {s} is out of range 0..{self.model.n_states - 1}")
            return s
        obs = obs.astype(np.int64).ravel()
        C = self.task.n_colors
        if obs.size == self._solo_len:
            local = obs
        elif obs.size == self._team_len:
            if obs[6 + C] > 0:
                return None
            local = np.concatenate([obs[:3], obs[6:6 + C], obs[7 + C:8 + C]])
        else:
            raise ValueError(f"observation {obs.tolist()} has {obs.size} fields: expected a state index, "
                             f"{self._solo_len} solo fields [location, arm, held, left..., transit] or "
                             f"{self._team_len} team fields [own 3, other 3, left..., lock, own transit, other transit]")
        return self.model.codec.encode(*local)

    def act(self, observation) -> int:
        """The expert's action for ``observation`` (see the module docstring)."""
        s = self.state_of(observation)
        if s is None:
            return int(self.noop)
        return int(self._act[s])

    def act_many(self, observations) -> np.ndarray:
        """``act`` of every row of ``observations`` (``(n, fields)``: solo or team fields), as one
        ``(n,)`` array: the batched envs ask it once for every joint state."""
        obs = np.asarray(observations, dtype=np.int64)
        C = self.task.n_colors
        if obs.ndim != 2 or obs.shape[1] not in (self._solo_len, self._team_len):
            raise ValueError(f"observations have shape {obs.shape}: expected (n, {self._solo_len}) solo fields "
                             f"or (n, {self._team_len}) team fields")
        if obs.shape[1] == self._solo_len:
            locked, local = np.zeros(len(obs), dtype=bool), obs
        else:
            locked = obs[:, 6 + C] > 0
            local = np.concatenate([obs[:, :3], obs[:, 6:6 + C], obs[:, 7 + C:8 + C]], axis=1)
        out = np.full(len(obs), self.noop, dtype=np.int64)
        free = ~locked
        out[free] = self._act[self.model.codec.encode(*local[free].T)]
        return out

    __call__ = act
