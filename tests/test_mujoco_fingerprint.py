"""Trajectory fingerprints of today's MuJoCo behaviour: the skills' control outputs and event
timing must stay bit-identical through refactors (the MuJoCo main job's figures depend on them).

Each fingerprint is the SHA-256 (first 16 hex digits) of the float64 bytes of ``qpos`` after every
env step (and, for random play, both robots' task observations), recorded on the code before the
physics split (commit 7f7c922).  A change here means the simulation itself changed: if that is
intended, say why in the commit and record the new figures.  Float results are bit-exact only on
the same MuJoCo build and CPU family, so the digests are checked where they were recorded
(``mujoco.__version__`` below) and the readable figures (steps, simulated seconds) everywhere.

Each skills-mode trajectory has two digests, one per kind of machine it was recorded on: the
machines of the first five sessions, and an AMD EPYC without AVX-512 (session 6), where the
same code gave the same readable figures and the same physics job results to the digit but other
last bits.  MuJoCo's own stepping agrees on both (the low-level play, which drives the joints
directly, has one digest), so the likely cause is the skills' set points, computed with numpy's
vectorised transcendental functions, whose last-bit rounding depends on the SIMD extensions numpy
dispatches to (numpy here finds X86_V3, not the AVX-512 X86_V4).
"""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np
import pytest

from sortenv import mujoco_team_v0
from sortenv.mujoco.scripted import sort_policy, team_sort_policy
from sortenv.mujoco_solo import BallSortMujocoEnv
from sortenv.task import TaskConfig

RECORDED_ON = "4.1.0"


def _digest(arrays) -> str:
    m = hashlib.sha256()
    for a in arrays:
        m.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return m.hexdigest()[:16]


def _check_digest(got: str, *wants: str) -> None:
    """``got`` is one of the digests recorded for this trajectory (one per kind of machine, module docstring)."""
    if mujoco.__version__ != RECORDED_ON:
        pytest.skip(f"digests recorded on MuJoCo {RECORDED_ON}, this is {mujoco.__version__}")
    assert got in wants, f"digest {got}: the trajectory changed (recorded: {', '.join(wants)})"


def test_scripted_team_sort_seed_0():
    env = mujoco_team_v0.parallel_env()
    obs, _ = env.reset(seed=0)
    traj = [env.sim.data.qpos.copy()]
    while env.agents:
        acts = {a: team_sort_policy(env.task, obs[a]["task"], yield_to_other=a == "learner") for a in env.agents}
        obs, _, _, _, info = env.step(acts)
        traj.append(env.sim.data.qpos.copy())
    assert (len(traj) - 1, round(info["expert"]["elapsed_time"], 6), len(env.sim.skill_log)) == (72, 81.4, 75)
    _check_digest(_digest(traj), "26f3501adcccc515", "2f5c25652ffcb2d4")


def test_scripted_solo_sort_seed_0():
    env = BallSortMujocoEnv()
    obs, _ = env.reset(seed=0)
    traj = [env.sim.data.qpos.copy()]
    for _ in range(500):
        obs, _, term, trunc, info = env.step(sort_policy(env.task, obs["task"]))
        traj.append(env.sim.data.qpos.copy())
        if term or trunc:
            break
    assert (len(traj) - 1, round(info["elapsed_time"], 6)) == (72, 160.4)
    _check_digest(_digest(traj), "59a46d97fbeaecae", "cde0645d80ee11c4")


def test_random_skills_play_seed_0():
    env = mujoco_team_v0.parallel_env(config=TaskConfig(max_steps=100000))
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    traj = []
    for _ in range(300):
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, _, _, _, info = env.step(acts)
        traj += [env.sim.data.qpos.copy(), obs["expert"]["task"], obs["learner"]["task"]]
    i = info["expert"]
    assert (round(i["elapsed_time"], 6), i["collisions_minor"], i["collisions_major"]) == (384.4, 0, 0)
    _check_digest(_digest(traj), "df07501bea7d40fe", "ed74eac5c2c4e555")


def test_random_low_level_play_seed_0():
    env = mujoco_team_v0.parallel_env(action_mode="low_level", config=TaskConfig(max_steps=100000))
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    box = env.action_space("expert")
    traj = []
    for t in range(400):
        if t % 20 == 0:
            targets = {a: rng.uniform(box.low, box.high) for a in env.agents}
        env.step(targets)
        traj.append(env.sim.data.qpos.copy())
    _check_digest(_digest(traj), "2c17d8a16094cd88")
