"""The batched envs as a stable-baselines3 ``VecEnv``, so PPO, MaskablePPO and DQN train on them.

:class:`BatchedVecEnv` drives a :class:`sortenv.vector.TabularVectorEnv` (``BallSort-v0`` or
``BallSortTeam-v0`` batched) in Gymnasium's same-step autoreset mode, which is SB3's own
convention: a sub-env whose episode ends is reset in the same step, its last observation in
``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` set when it was
cut off by the step limit rather than finished.  ``env_method("action_masks")`` gives each
sub-env's legal actions (what sb3-contrib's MaskablePPO asks for).  Wrap it in SB3's
``VecMonitor`` for episode statistics.  Sub-env ``i`` of ``BatchedVecEnv(venv, seed=n)`` is
the single env seeded ``n + i`` (the first reset; later resets continue its stream), as SB3's
``DummyVecEnv`` seeds its copies.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

__all__ = ["BatchedVecEnv"]


class BatchedVecEnv(VecEnv):
    """A batched env of the suite as an SB3 ``VecEnv`` (see the module docstring).

    Args:
        venv: a :class:`sortenv.vector.TabularVectorEnv` built with ``autoreset_mode="SameStep"``.
        seed: the seed of the first reset (sub-env ``i`` gets ``seed + i``); ``None``: random.
    """

    def __init__(self, venv, seed: int | None = None):
        if venv.metadata.get("autoreset_mode") is not AutoresetMode.SAME_STEP:
            raise ValueError("BatchedVecEnv needs the batched env in same-step autoreset mode (SB3's convention): "
                             "build it with autoreset_mode='SameStep'")
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self.venv, self._seed, self._actions = venv, seed, None

    def reset(self):
        obs, _ = self.venv.reset(seed=self._seed)
        self._seed = None  # later resets continue each sub-env's stream
        return obs

    def step_async(self, actions) -> None:
        self._actions = np.asarray(actions).reshape(self.venv.action_space.shape).astype(np.int64)

    def step_wait(self):
        obs, rewards, term, trunc, info = self.venv.step(self._actions)
        dones = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            infos[i]["elapsed_time"] = float(info["final_info"]["elapsed_time"][i])
            infos[i]["sorted_correctly"] = int(info["final_info"]["sorted_correctly"][i])
        return obs, rewards.astype(np.float32), dones, infos

    def seed(self, seed: int | None = None) -> Sequence[None]:
        self._seed = seed
        return [None] * self.num_envs

    def close(self) -> None:
        self.venv.close()

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list:
        if method_name != "action_masks":
            raise AttributeError(f"BatchedVecEnv answers env_method('action_masks') only, not {method_name!r}")
        return list(self.venv.action_masks()[self._indices(indices)])

    def get_attr(self, attr_name: str, indices=None) -> list:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"BatchedVecEnv's sub-envs share one batched env: cannot set {attr_name!r} on some of them")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)
