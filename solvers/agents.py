"""The expert: the optimal policy of the single-robot MDP under the true weights, as an agent.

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

import numpy as np

from solvers import mdp
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig

__all__ = ["ExpertAgent"]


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

    __call__ = act
