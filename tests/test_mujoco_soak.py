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
