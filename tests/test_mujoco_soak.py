"""Soak tests of the MuJoCo env's ball accounting: random play in both action modes, the env's
``info["balls"]``, balls-left and held fields checked against a fresh recount from the physics
(:meth:`Physics.ball_places` on a new contact summary) after every step (issue 11)."""

from __future__ import annotations

import pytest

from benchmarks.physics_soak import soak


@pytest.mark.parametrize("seed, steps", [(11, 60), (4, 90), (0, 120)])
def test_random_skills_play_keeps_every_ball_placed_right(seed, steps):
    """Seeds 11 and 4 released a ball onto the table where it fell asleep still classed as held
    (step 8 and 41 before the fix): only awake balls were reclassified."""
    r = soak("skills", steps, seed=seed, max_steps=400)
    assert r["violations"] == 0, r["first_violations"]


def test_random_low_level_play_keeps_every_ball_placed_right():
    r = soak("low_level", 1500, seed=0, max_steps=700)
    assert r["episodes"] >= 2  # episodes end at the step limit and start again
    assert r["violations"] == 0, r["first_violations"]


def test_soak_benchmark_quick_writes_its_figures_with_versions(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-m", "benchmarks.physics_soak", "--quick", "--out", str(tmp_path)], cwd=root,
                         env=dict(os.environ, PYTHONPATH=str(root)), capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads((tmp_path / "physics_soak.json").read_text())
    assert res["steps"] == 200 and res["violations"] == 0 and res["episodes"] >= 2 and res["versions"]["mujoco"]
    assert "violations" in out.stdout


def test_throughput_benchmark_never_writes_into_the_package():
    import dataclasses

    from benchmarks.physics_throughput import Settings

    assert Settings().out.startswith("results/")
    assert not any("package" in f.name for f in dataclasses.fields(Settings))
