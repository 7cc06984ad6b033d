"""Shared fixtures: a seeded random generator (imitation's ``tests/conftest.py`` pattern) and a
checker that fails on any MuJoCo warning (Menagerie's ``test/model_test.py`` pattern)."""

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture
def no_warnings():
    """``no_warnings(data)`` asserts that MuJoCo raised no warning on ``data`` (names each one raised)."""
    import mujoco

    def check(data) -> None:
        n = data.warning.number
        assert not n.any(), {mujoco.mjtWarning(i).name: int(k) for i, k in enumerate(n) if k}

    return check
