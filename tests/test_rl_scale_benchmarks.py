"""Smoke runs of the RL-at-scale benchmarks (each script in a subprocess on tiny settings, CleanRL's
pattern): they run, print their figures and write their results file with versions."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_script(module: str, *args: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def test_vector_throughput_runs(tmp_path):
    pytest.importorskip("mpe2", reason="the bench extra")
    out = run_script("benchmarks.vector_throughput", "--quick", "--out", str(tmp_path))
    assert "BallSort-v0 batched (8)" in out and "SyncVectorEnv Taxi-v4" in out
    res = json.loads((tmp_path / "vector_throughput.json").read_text())
    assert res["versions"]["gymnasium"] and len(res["goals"]) == 4
    assert all(v > 0 for v in res["steps_per_second"].values())


@pytest.mark.expensive
def test_tabular_q_runs_and_resumes(tmp_path):
    pytest.importorskip("rliable", reason="the bench extra")
    out = run_script("benchmarks.tabular_q", "--quick", "--out", str(tmp_path))
    assert "steps to target per seed" in out
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["versions"]["rliable"] and set(res["summary"]) == {"BallSort-v0", "BallSortTeam-v0"}
    for s in res["summary"].values():
        c = s["time_curve"]
        assert s["runs"] == 2 and len(c["iqm"]) == len(s["curve_steps"])
        assert all(lo <= m <= hi for lo, m, hi in zip(c["low"], c["iqm"], c["high"]))
    assert res["summary"]["BallSortTeam-v0"]["target_env_steps"] > 0
    runs = (tmp_path / "runs.jsonl").read_text().splitlines()
    (tmp_path / "runs.jsonl").write_text("\n".join(runs[:3]) + "\n")  # interrupted after three runs
    again = run_script("benchmarks.tabular_q", "--quick", "--out", str(tmp_path))
    assert json.loads((tmp_path / "results.json").read_text())["summary"]["BallSort-v0"]["final_time"] == \
        res["summary"]["BallSort-v0"]["final_time"]
    assert len((tmp_path / "runs.jsonl").read_text().splitlines()) == 4 and "steps to target" in again


@pytest.mark.parametrize("extra, package", [("bench", "rliable"), ("bench", "arch"), ("bench", "pandas"),
                                            ("datasets", "minari")])
def test_extra_bounds_hold_for_the_installed_versions(extra, package):
    """The extras' bounds are the ones these benchmarks and tests were run with (what is installed here)."""
    import importlib.metadata

    import tomllib
    from packaging.requirements import Requirement

    extra = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"][extra]
    req = next(Requirement(r) for r in extra if Requirement(r).name == package)
    installed = importlib.metadata.version(package)
    assert req.specifier.contains(installed), f"{package} {installed} is outside the bench extra's {req}"
