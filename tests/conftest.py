"""Shared fixtures: a seeded random generator (imitation's ``tests/conftest.py`` pattern) and a
checker that fails on any MuJoCo warning (Menagerie's ``test/model_test.py`` pattern).

Headless rendering: MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first
imported, so it is set here, before any test module is collected (a module that imports MuJoCo at
collection would otherwise fix the default, windowed backend for the whole session, and every later
offscreen context fails)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(scope="module")
def one_torch_thread():
    """Small networks on 2 cores: one PyTorch thread is several times faster than two fighting
    (a module of stable-baselines3 tests uses it: ``pytestmark = pytest.mark.usefixtures(...)``)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def no_warnings():
    """``no_warnings(data)`` asserts that MuJoCo raised no warning on ``data`` (names each one raised)."""
    import mujoco

    def check(data) -> None:
        n = data.warning.number
        assert not n.any(), {mujoco.mjtWarning(i).name: int(k) for i, k in enumerate(n) if k}

    return check
