"""The paper's experiment in physics: the calibrated abstraction and the end-to-end MuJoCo pipeline."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(args, timeout):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "benchmarks.solo_vs_team", *args], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return r, time.perf_counter() - t0


def test_physics_pipeline_end_to_end_and_resume(tmp_path):
    """4 balls: physics demonstration, IRL, physics interaction learning, best response, 10 physics runs
    of each agent (the oracle's joint policy too) over a process pool, reports and a video -- under 2
    minutes; a second call resumes."""
    out = tmp_path / "phys"
    r, wall = _run(["--sim", "mujoco", "--quick", "--out", str(out), "--workers", "2", "--no-progress"], timeout=170)
    assert wall < 120, f"the 4-ball physics pipeline took {wall:.0f} s (budget 120 s)"
    res = json.loads((out / "results.json").read_text())
    assert res["plan"]["world"] == "mujoco"
    runs = res["runs"]
    assert set(runs) == {"solo", "team", "naive", "oracle"} and all(len(v) == 10 for v in runs.values())
    A = res["summary"]["agents"]
    assert A["solo"]["all_sorted_correctly"] == 10
    assert A["team"]["all_sorted_correctly"] >= 9
    assert A["team"]["time_mean"] < A["solo"]["time_mean"]
    assert res["summary"]["welch_t"]["p_value"] < 0.05
    # the interaction counts came from physics episodes, the curve is against physics-measured frequencies
    assert res["plan"]["interacting"]["random"] > 0 and len(res["plan"]["curves"]["random"]) == 40
    assert "oracle_reduction" in res["plan"]["discrete_prediction"]
    assert isinstance(res["task_config"]["success_prob"], dict)  # the calibrated config, not the discrete default
    for f in ("summary.md", "balls_sorted.png", "task_time.png", "linf.png", "plan.npz"):
        assert (out / f).is_file(), f
    assert any((out / f"team_run.{e}").is_file() for e in ("gif", "mp4"))
    assert len((out / "trials.jsonl").read_text().splitlines()) == 40
    # interrupted and restarted: nothing is re-run, the same figures come out
    r2, _ = _run(["--sim", "mujoco", "--quick", "--out", str(out), "--no-video", "--no-progress"], timeout=120)
    assert "read back from plan.npz" in r2.stdout and "0 to go" in r2.stdout
    res2 = json.loads((out / "results.json").read_text())
    assert res2["summary"]["agents"]["team"]["time_mean"] == A["team"]["time_mean"]


def test_calibrated_success_prob_within_physics_intervals():
    """Fresh physics rollouts (a seed the calibration never used): each skill's calibrated success
    probability lies in its 95 % interval, and the pooled success rate of the discrete env
    configured by the calibration lies in the pooled physics interval."""
    from solvers.agents import ExpertAgent
    from sortenv.mujoco import calibration as cal

    cfg, rec = cal.load_calibration()
    assert rec["format"] == cal.FORMAT and rec["version"] == cal.VERSION
    expert = ExpertAgent(cfg)
    phys = cal.measure_skills(cfg, policy=expert, episodes=3, epsilon=rec["skills"]["settings"]["epsilon"], seed=12345)
    cmp = cal.compare_discrete(cfg, phys, policy=expert.act, episodes=100, seed=3)
    for kind, row in cmp["per_skill"].items():
        assert row["config_in_physics_ci"], (kind, row["config_success_prob"], row["physics_ci"])
    assert len(cmp["per_skill"]) >= 6
    lo, hi = phys["pooled"]["ci"]
    d = cmp["pooled"]["discrete"]["rate"]
    assert lo <= d <= hi, (d, phys["pooled"])
    # and the durations the discrete env keeps are the physics means
    for kind, row in cmp["per_skill"].items():
        if row["discrete_duration"] is not None and not kind.startswith("goto_bin"):
            assert row["discrete_duration"]["mean"] == pytest.approx(rec["skills"]["per_skill"][kind]["duration"]["mean"],
                                                                     abs=1e-3)


def test_the_package_holds_one_calibration_whose_durations_are_the_measured_ones():
    """One data file per table: the measured durations are the calibration's (noop: its chosen 0.5 s wait)."""
    from sortenv.mujoco import calibration as cal

    data = sorted(p.name for p in cal.CALIBRATION_PATH.parent.iterdir() if p.suffix == ".json")
    assert {"physics_calibration.json", "physics_calibration_long_table.json"} <= set(data)
    cfg, _ = cal.load_calibration()
    d = cal.load_measured_durations()
    assert d == cfg.durations and d.noop == 0.5 and cfg.drive_steps == 5
    # the calibrated numbers the main job's figures rest on
    assert (d.goto_table, d.goto_bin, d.extend, d.close, d.pickup, d.drop) == (4.412, 5.151, 0.519, 0.751, 1.022, 1.497)
    assert cfg.success_of("extend") == pytest.approx(0.9716981132075472) and cfg.hold_interactions


def test_calibration_file_is_versioned(tmp_path):
    from sortenv.mujoco import calibration as cal

    _, rec = cal.load_calibration()
    p = cal.save_calibration(rec | {"version": 99}, tmp_path / "c.json")
    with pytest.raises(ValueError, match="version"):
        cal.load_calibration(p)
    cfg4, _ = cal.load_calibration(n_balls=4)
    assert cfg4.n_balls == 4
    assert oct(cal.save_calibration(rec, tmp_path / "ok.json").stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


@pytest.mark.parametrize("case,expected", [
    ("empty", "physics calibration file is empty"),
    ("truncated", "not valid JSON"),
    ("list", "is a JSON list, expected an object"),
    ("version_string", r"version is '1' \(str\), expected an integer"),
    ("config_type", r"field 'config' is \[1, 2\] \(list\), expected dict"),
    ("config_values", "field 'config' is not a valid TaskConfig"),
    ("no_interactions", "field 'interactions' is missing"),
    ("freq_shape", r"field 'interactions.freq' has shape \(2,\)"),
])
def test_calibration_loader_names_the_file_and_the_field(tmp_path, case, expected):
    """Issue 11: an empty, truncated or wrongly shaped calibration raises ArtifactError (a ValueError)
    naming the file, the field and what was expected -- never a bare JSONDecodeError or KeyError."""
    from sortenv._io import ArtifactError
    from sortenv.mujoco import calibration as cal

    rec = json.loads(cal.CALIBRATION_PATH.read_text())
    text = json.dumps(rec)
    files = {"empty": "", "truncated": text[: len(text) // 2], "list": "[1, 2]",
             "version_string": json.dumps(rec | {"version": "1"}),
             "config_type": json.dumps(rec | {"config": [1, 2]}),
             "config_values": json.dumps(rec | {"config": rec["config"] | {"n_balls": -3}}),
             "no_interactions": json.dumps({k: v for k, v in rec.items() if k != "interactions"}),
             "freq_shape": json.dumps(rec | {"interactions": {"freq": [1, 2]}})}
    path = tmp_path / f"{case}.json"
    path.write_text(files[case])
    with pytest.raises(ArtifactError, match=expected) as err:
        cal.load_calibration(path)
    assert str(path) in str(err.value)
    with pytest.raises(FileNotFoundError, match="ballsort calibrate"):
        cal.load_calibration(tmp_path / "missing.json")
    if case in ("empty", "truncated", "version_string"):
        with pytest.raises(ArtifactError, match=str(path)):
            cal.load_measured_durations(path)


def test_physics_interaction_episodes_count_modelled_contexts():
    """The one interaction-learning protocol at the physics table (the world supplies the joint step)."""
    from solvers import ba_dec_mdp as bdm
    from solvers.worlds import PhysicsSite
    from sortenv.task import TaskConfig
    from sortenv.team import OUTCOMES

    site = PhysicsSite(TaskConfig(n_balls=3, hold_interactions=True))
    counts = bdm.InteractionCounts.empty(site.team.n_contexts)
    out = bdm.learn_interactions(site, counts, episodes=4, rng=np.random.default_rng(0))
    ev = np.asarray(out["events"]).reshape(-1, 3)
    assert out["interacting"] == len(ev) == counts.counts.sum() and out["steps"] >= len(ev)
    assert np.all((ev[:, 1] >= 0) & (ev[:, 1] < 15)) and np.all((ev[:, 2] >= 0) & (ev[:, 2] < len(OUTCOMES)))
    with pytest.raises(ValueError, match="strategy='active' needs a site"):
        bdm.learn_interactions(site, counts, episodes=1, strategy="active", rng=np.random.default_rng(0))


def test_physics_readings_the_model_has_no_state_for_are_projected_to_a_near_one():
    from sortenv.mujoco.abstraction import project_team_vector
    from sortenv.task import EXTENDED, RETRACTED, TaskConfig
    from sortenv.team import TeamModel

    team = TeamModel(TaskConfig(n_balls=4, drive_steps=3))
    t = team.task
    valid = [t.TABLE, EXTENDED, 0, t.bin_location(1), RETRACTED, 2, 1, 1, 0, 0, 2]
    assert project_team_vector(team, valid).tolist() == valid
    # the other robot read driving off with its arm out (knocked while a major contact lasts)
    knocked = [t.TABLE, EXTENDED, 0, t.bin_location(1), EXTENDED, 2, 1, 1, 1, 0, 2]
    v = project_team_vector(team, knocked)
    assert v.tolist() == valid
    # more balls read on the table than the hands leave
    v = project_team_vector(team, [t.TABLE, EXTENDED, 1, t.TABLE, RETRACTED, 0, 2, 2, 0, 0, 0])
    assert v[6:8].tolist() == [1, 2]
    team.codec.encode(*v.tolist())


def test_noise_aware_irl_from_a_physics_demonstration():
    """--noise-aware in MuJoCo: the physics demonstration has one step per skill, so the EM watches with
    drives of one step (on the planning model's 5-step drives every recorded drive was impossible and
    the plan raised); the expert's policy is then planned on the planning model with the learned weights."""
    from solvers.method import plan
    from solvers.worlds import MujocoWorld
    from sortenv.tabular import SoloModel
    from sortenv.task import TaskConfig

    world = MujocoWorld(TaskConfig(n_balls=4))
    assert world.watcher_config(world.task_config()).drive_steps == 1 < world.task_config().drive_steps
    p = plan(world, seed=0, episodes=0, demo_noise=0.1, noise_aware=True, log=lambda *a: None)
    assert p.irl_policy.shape == (SoloModel(world.task_config()).n_states,)
    assert p.info["divergence"] == 0.0 and p.info["irl_history"]["objective_kind"] == "likelihood"


def test_physics_interaction_learning_is_the_same_with_one_worker_or_two():
    """The episodes are split into a fixed number of chunks, not one per worker (a plan depended on the
    machine's cores, while the resume key ignores --workers): one worker runs the chunks in turn."""
    from solvers import ba_dec_mdp as bdm
    from solvers.method import PhaseSeeds
    from solvers.parallel import Executor
    from solvers.worlds import MujocoWorld
    from sortenv.task import TaskConfig
    from sortenv.team import TeamModel

    out = []
    for workers in (1, 2):
        world = MujocoWorld(TaskConfig(n_balls=3), executor=Executor(workers=workers))
        team = TeamModel(world.task_config())
        counts = bdm.InteractionCounts.empty(team.n_contexts)
        learned = world.learn_interactions(team, counts, strategy="random", episodes=6, seeds=PhaseSeeds.of(0))
        out.append((counts.counts.copy(), learned["linf"], learned["steps"]))
    assert np.array_equal(out[0][0], out[1][0]) and out[0][1:] == out[1][1:] and out[0][2] > 0
