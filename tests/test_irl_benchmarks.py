"""Smoke tests: each IRL/solver benchmark runs end to end with --quick and writes its JSON and plot
(the IRL speed benchmark against imitation: tests/test_irl_vs_imitation.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run(module, out, *extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", module, "--quick", "--out", str(out), *extra], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_irl_accuracy_quick(tmp_path):
    stdout = run("benchmarks.irl_accuracy", tmp_path)
    r = json.loads((tmp_path / "results.json").read_text())
    assert (tmp_path / "irl_accuracy.png").stat().st_size > 0
    assert r["benchmark"] == "irl_accuracy" and r["settings"]["quick"] is True
    assert {"python", "numpy", "scipy", "platform"} <= set(r["versions"])
    assert r["main"]["trials"] == 3 and len(r["trials"]) == 3
    for k in ("ile_mean", "ile_std", "ile_normalised_mean", "divergence_mean", "divergence_std", "seconds_mean"):
        assert k in r["main"]
    assert r["paper"]["ile_mean"] == 1.55
    assert {(c["n_demos"], c["noise"]) for c in r["curve"]} == {(1, 0.0), (2, 0.0), (1, 0.1), (2, 0.1)}
    assert [s["size"] for s in r["scaling"]] == ["12x2", "6x3"] and all(s["states"] > 0 for s in r["scaling"])
    assert len(r["weights"]["true"]) == 5 and all(g["met"] in (True, False) for g in r["goals"])
    assert "ILE" in stdout and "divergence" in stdout and ("MET" in stdout or "MISSED" in stdout)
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_solver_speed_quick(tmp_path):
    pytest.importorskip("mdpsolver")
    stdout = run("benchmarks.solver_speed", tmp_path)
    r = json.loads((tmp_path / "results.json").read_text())
    assert (tmp_path / "solver_speed.png").stat().st_size > 0
    assert r["benchmark"] == "solver_speed"
    eps = r["settings"]["epsilon"]
    assert len(r["solves"]) == 2
    for row in r["solves"]:
        # both solvers reach epsilon-optimal policies; ours also epsilon/2-accurate values
        assert row["ours_value_error"] <= eps / 2 + 1e-9
        assert row["ours_policy_suboptimality"] <= eps
        assert row["mdpsolver_policy_suboptimality"] <= eps
        assert row["ratio_ours_to_mdpsolver"] > 0 and row["sweep_GBps"] > 0 and row["copy_GBps"] > 0
    assert "irl" not in r  # MaxEnt IRL's speed is benchmarks/irl_speed.py (tests/test_irl_vs_imitation.py)
    assert "mdpsolver" in stdout


def test_settings_help_documents_every_field():
    out = subprocess.run([sys.executable, "-m", "benchmarks.irl_accuracy", "--help"], cwd=ROOT, capture_output=True,
                         text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
    assert out.returncode == 0
    for flag in ("--trials", "--noise-levels", "--demo-counts", "--quick", "--out"):
        assert flag in out.stdout
    assert "Trials (seeds) of the main experiment" in out.stdout
    bad = subprocess.run([sys.executable, "-m", "benchmarks.irl_accuracy", "--objective", "magic"], cwd=ROOT,
                         capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)
    assert bad.returncode != 0 and "objective" in bad.stderr
