"""Smoke tests: every MuJoCo benchmark script runs with --quick in a subprocess; the measured
skill durations load as an ActionDurations."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sortenv.mujoco.calibration import load_measured_durations, write_measured_durations
from sortenv.task import ActionDurations, TaskConfig

ROOT = Path(__file__).resolve().parents[1]


def _run(module: str, tmp_path: Path, *extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", module, "--quick", "--out", str(tmp_path), *extra], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


def test_physics_throughput_quick(tmp_path):
    out = _run("benchmarks.physics_throughput", tmp_path, "--render-frames", "2")
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads((tmp_path / "physics_throughput.json").read_text())
    for key in ("raw_team_idle_steps_per_s", "low_level_team", "skills_team", "skills_solo", "skill_durations", "goals"):
        assert key in res
    assert res["versions"]["mujoco"]
    assert "overhead" in out.stdout and "Pusher-v5" in out.stdout


def test_render_demo_quick(tmp_path):
    out = _run("benchmarks.render_demo", tmp_path)
    if out.returncode != 0 and ("EGL" in out.stderr or "OSMesa" in out.stderr or "GL" in out.stderr):
        pytest.skip(f"no headless GL backend: {out.stderr[-500:]}")
    assert out.returncode == 0, out.stderr[-3000:]
    assert (tmp_path / "solo.gif").stat().st_size > 1000 and (tmp_path / "team.gif").stat().st_size > 1000


def test_render_speed_quick(tmp_path):
    out = _run("benchmarks.render_speed", tmp_path, "--backends", os.environ.get("MUJOCO_GL", "egl"))
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads((tmp_path / "render_speed.json").read_text())
    (rec,) = res["backends"]
    if "error" in rec:
        pytest.skip(f"no headless GL backend: {rec['error'][-500:]}")
    assert {"Pusher-v5", "shipped", "pretty"} <= set(rec["rate_vs_pusher"]) and rec["rate_vs_pusher"]["Pusher-v5"] == 1.0
    assert rec["versions"]["mujoco"] and rec["geoms_drawn"]["ours"] > rec["geoms_drawn"]["Pusher-v5"]
    assert "rate / Pusher-v5" in out.stdout and res["goals"]


@pytest.mark.expensive
def test_camera_observer_quick_and_resumes(tmp_path):
    out = _run("benchmarks.camera_observer", tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads((tmp_path / "camera_observer.json").read_text())
    assert set(res["scenes"]) == {"default", "close colors"} and res["versions"]["mujoco"]
    for f in ("location", "arm", "held", "left", "counted", "last_action"):
        M = np.array(res["scenes"]["default"]["fields"][f]["confusion"])
        assert M.ndim == 2 and M.shape[0] == M.shape[1] and M.sum() > 0, f
    assert 0 <= res["scenes"]["default"]["noise_model"]["p_state"] <= 1 and len(res["irl"]) == 1
    again = _run("benchmarks.camera_observer", tmp_path)
    assert again.returncode == 0 and "resuming: 4 finished episodes" in again.stdout


def test_help_explains_every_setting():
    out = subprocess.run([sys.executable, "-m", "benchmarks.physics_throughput", "--help"], cwd=ROOT,
                         capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 0 and "--episodes" in out.stdout and "Seeds of the scripted solo sort" in out.stdout


def test_measured_durations_load_and_configure_the_task(tmp_path):
    d = load_measured_durations()  # the calibration's: one data file in the package
    assert isinstance(d, ActionDurations)
    assert TaskConfig(durations=d).durations == d
    p = write_measured_durations(ActionDurations(goto_table=3.0), {}, tmp_path / "d.json")
    assert load_measured_durations(p).goto_table == 3.0
    bad = json.loads(p.read_text())
    (tmp_path / "bad.json").write_text(json.dumps(bad | {"durations": {"fly": 1.0}}))
    with pytest.raises(ValueError, match="bad.json: field 'durations' has unknown ActionDurations fields"):
        load_measured_durations(tmp_path / "bad.json")
    (tmp_path / "old.json").write_text(json.dumps({"durations": d.as_dict()}))  # no format tag
    with pytest.raises(ValueError, match="old.json: format is None"):
        load_measured_durations(tmp_path / "old.json")
