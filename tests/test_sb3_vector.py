"""The batched envs as a stable-baselines3 VecEnv (solvers.sb3_vector): SB3's DummyVecEnv over the
single env, step for step, terminal observations and truncation flags included; PPO and
MaskablePPO train on it."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import VecMonitor  # noqa: E402

from solvers.sb3_vector import BatchedVecEnv  # noqa: E402
from sortenv.discrete_solo import BallSortEnv  # noqa: E402
from sortenv.tabular import SoloModel  # noqa: E402
from sortenv.task import TaskConfig  # noqa: E402
from sortenv.vector import BallSortVectorEnv  # noqa: E402

SHORT = TaskConfig(n_balls=3, max_steps=25)


def test_batched_vec_env_is_dummy_vec_env(rng):
    model = SoloModel(SHORT)
    n = 4
    ours = BatchedVecEnv(BallSortVectorEnv(n, SHORT, model=model, autoreset_mode="SameStep"), seed=11)
    ref = make_vec_env(lambda: BallSortEnv(SHORT, model=model), n_envs=n, seed=11)
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    ended = 0
    for t in range(200):
        a = rng.integers(0, model.n_actions, n)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step(a), ref.step(a)
        np.testing.assert_array_equal(o1, o2, err_msg=f"step {t}")
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for k in np.flatnonzero(d1):
            np.testing.assert_array_equal(i1[k]["terminal_observation"], i2[k]["terminal_observation"])
            assert i1[k]["TimeLimit.truncated"] == i2[k].get("TimeLimit.truncated", False)
            ended += 1
    assert ended > 10
    np.testing.assert_array_equal(np.stack(ours.env_method("action_masks")), ours.venv.action_masks())


@pytest.mark.parametrize("algo", ["PPO", "MaskablePPO"])
def test_sb3_trains_on_the_batched_env(algo):
    if algo == "MaskablePPO":
        sb3_contrib = pytest.importorskip("sb3_contrib")
        cls = sb3_contrib.MaskablePPO
    else:
        from stable_baselines3 import PPO as cls
    venv = VecMonitor(BatchedVecEnv(BallSortVectorEnv(8, SHORT, autoreset_mode="SameStep"), seed=0))
    model = cls("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(512)
    assert model.num_timesteps >= 512 and len(model.ep_info_buffer) > 0


def test_refuses_next_step_autoreset():
    with pytest.raises(ValueError, match="same-step"):
        BatchedVecEnv(BallSortVectorEnv(2, SHORT))
