"""Smoke runs of the benchmarks that show what the learning changes (CleanRL's pattern: each script's
main on tiny settings), and that an interrupted run resumes from its finished records."""

import json

import pytest


def test_noisy_irl_benchmark_runs_and_resumes(tmp_path):
    from benchmarks import noisy_irl

    args = ["--quick", "--workers", "1", "--out", str(tmp_path)]
    res = noisy_irl.main(args)
    assert set(res["summary"]["levels"]) == {"0.0", "0.1"} and len(res["trials"]) == 4
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    (tmp_path / "trials.jsonl").write_text("\n".join(lines[:3]) + '\n{"torn')  # interrupted after 3 trials
    again = noisy_irl.main(args)
    strip = [{k: v for k, v in t.items() if k != "seconds"} for t in res["trials"]]
    assert again["trials"][:3] == res["trials"][:3]  # the 3 finished trials read back as they were
    assert [{k: v for k, v in t.items() if k != "seconds"} for t in again["trials"]] == strip  # the 4th run again
    assert json.loads((tmp_path / "results.json").read_text())["versions"]["numpy"]


def test_learning_matters_and_deployed_learning_run(tmp_path):
    from benchmarks import deployed_learning, learning_matters

    lm = learning_matters.main(["--quick", "--out", str(tmp_path / "lm")])
    assert [(p["prior"], p["episodes"]) for p in lm["points"]] == [(1.0, 0), (1.0, 100), (0.1, 0), (0.1, 100)]
    assert "oracle" in lm["references"] and len(lm["summary"]["goals"]) == 0  # goals need the 1,000-episode point
    dl = deployed_learning.main(["--quick", "--workers", "1", "--out", str(tmp_path / "dl")])
    assert set(dl["planners"]) == {f"{pl}, prior {q}" for pl in ("ce", "psrl", "beb") for q in ("1", "0.1")}
    assert len(dl["planners"]["ce, prior 1"]["curve"]) == 3 and len(dl["goals"]) == 4


@pytest.mark.expensive
def test_ablations_run_every_variant(tmp_path):
    from benchmarks import ablations

    res = ablations.main(["--quick", "--out", str(tmp_path)])
    assert list(res) == [name for name, _, _ in ablations.variants()]
    assert res["ours"]["divergence"] == 0.0 and res["paper"]["welch_p"] < 0.05


def test_noisy_irl_in_physics_reads_one_step_per_skill():
    """A physics demonstration is one step per skill (a drive is one step), so the noise-aware EM runs on
    the calibrated model with drives of one step; on the calibrated drive_steps every drive looked impossible."""
    import dataclasses

    from benchmarks import noisy_irl

    cfg = dataclasses.replace(noisy_irl.Settings(), n_balls=4, sim="mujoco", n_samples=4, em_iterations=2)
    rec = noisy_irl.trial((dataclasses.asdict(cfg), 0.1, 0))
    assert rec["misread"] > 0 and 0.0 <= rec["aware"] <= rec["naive"] + 0.05 and rec["steps"] > 10
