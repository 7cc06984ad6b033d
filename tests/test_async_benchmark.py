"""Smoke run of benchmarks/async_timing in a subprocess with tiny settings (resumable, results written)."""

import json
import subprocess
import sys

import pytest


@pytest.mark.expensive
def test_async_timing_smoke(tmp_path):
    out = tmp_path / "async"
    cmd = [sys.executable, "-m", "benchmarks.async_timing", "--trials", "2", "--n-balls", "2", "--cost-balls", "2",
           "--tick", "0.5", "--episodes", "20", "--steps", "300", "--rounds", "1", "--out", str(out)]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    res = json.loads((out / "results.json").read_text())
    assert set(res["runs"]) == {"solo", "team", "oracle"} and res["versions"]
    assert all(r["runs"] == 2 for r in res["runs"].values())
    assert res["costs"][0]["n_balls"] == 2 and res["costs"][0]["states"] > 0
    # both plans made again on the finer grid (the default --replan-ticks 0.125), their change reported
    assert set(res["predicted"]["replanned"]) == {"0.125"} and set(res["rounding"]["replanned"]) == {"0.5->0.125"}
    assert all(v > 0 for v in res["predicted"]["replanned"]["0.125"].values())
    # the model's grid against the finest: with one finer grid, the same change as the successive one
    assert set(res["rounding"]["against_finest"]) == {"0.5"}
    assert res["rounding"]["against_finest"]["0.5"] == pytest.approx(res["rounding"]["replanned"]["0.5->0.125"])
    assert any("against its plan re-planned on the finest grid" in g["goal"] for g in res["goals"])
    # what each grid's oracle meets per task: epochs, those in interaction states, interacting ones, collisions
    ep = res["predicted"]["oracle_epochs"]
    assert set(ep) == {"0.5", "0.125"}
    for e in ep.values():
        assert e["epochs"] >= e["in_interaction_states"] >= e["interacting"] >= 0
        assert e["collisions"] >= e["major"] - 1e-12 and e["major"] >= 0
    lines = (out / "runs.jsonl").read_text().splitlines()
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)  # resumes: no run is repeated
    assert again.returncode == 0, again.stderr[-3000:]
    assert (out / "runs.jsonl").read_text().splitlines() == lines


def test_replan_ticks_must_be_finer_than_the_grid():
    from benchmarks.async_timing import Settings, replan_ticks

    assert replan_ticks(Settings(tick=0.25, replan_ticks="0.0625,0.125")) == [0.125, 0.0625]
    with pytest.raises(ValueError, match="finer than --tick=0.25"):
        replan_ticks(Settings(tick=0.25, replan_ticks="0.25"))
