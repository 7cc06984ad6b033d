"""The overlap calibration (sortenv.mujoco.overlap_calibration): the async oracle's interaction truth in
physics, read only by the asynchronous path (solvers.async_plan.oracle_truth / plan_async)."""

import json
import os
import types

import numpy as np
import pytest

from solvers import async_plan as ap
from sortenv._io import ArtifactError
from sortenv.async_team import AsyncTeamModel
from sortenv.mujoco import overlap_calibration as oc
from sortenv.mujoco.calibration import CALIBRATION_PATH, load_calibration
from sortenv.team import MAJOR, NONE, TeamModel


@pytest.fixture(scope="module")
def cal():
    cfg, rec = load_calibration(n_balls=3)
    return cfg.replace(drive_steps=1), rec


@pytest.fixture(scope="module")
def team(cal):
    return TeamModel(cal[0])


def _record(cfg, counts=None):
    c = np.full((len(oc.CONTEXTS), 3), [8, 1, 1]) if counts is None else np.asarray(counts)
    return {"format": oc.OVERLAP_FORMAT, "version": oc.OVERLAP_VERSION, "contexts": list(oc.CONTEXTS),
            "counts": c.tolist(), "freq": (c / c.sum(axis=1, keepdims=True)).tolist(),
            "calibration_digest": oc.calibration_digest(cfg)}


def test_a_saved_record_loads_back_and_gives_its_frequencies(tmp_path, cal, team):
    counts = np.tile([[7, 2, 1]], (len(oc.CONTEXTS), 1))
    counts[3] = [1, 3, 6]
    path = oc.save_overlap_interactions(_record(cal[0], counts), tmp_path / "o.json")
    assert [p.name for p in tmp_path.iterdir()] == ["o.json"]  # written atomically: no temporary file left
    p = oc.overlap_outcome_prob(team, path)
    np.testing.assert_allclose(p, counts / counts.sum(axis=1, keepdims=True))
    assert p.shape == team.outcome_prob.shape


@pytest.mark.parametrize("change, what", [
    (lambda r: r.update(format="ballsort.physics_calibration"), "format"),
    (lambda r: r.update(version=99), "version"),
    (lambda r: r.update(contexts=r["contexts"][::-1]), "'contexts'"),
    (lambda r: r.update(counts=r["counts"][:-1]), "'counts' has shape"),
    (lambda r: r["counts"][0].__setitem__(0, -1), "non-negative whole"),
    (lambda r: r["counts"][0].__setitem__(0, 1.5), "non-negative whole"),
    (lambda r: r["counts"].__setitem__(2, [0, 0, 0]), "no trial of context"),
    (lambda r: r["freq"][0].__setitem__(0, 0.5), "'freq' is not the frequencies"),
    (lambda r: r.pop("calibration_digest"), "calibration_digest"),
])
def test_a_bad_file_is_refused_naming_the_field(tmp_path, cal, change, what):
    rec = _record(cal[0])
    change(rec)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(rec))
    with pytest.raises(ArtifactError, match=what):
        oc.load_overlap_interactions(path)
    if what not in ("format", "version"):
        with pytest.raises(ArtifactError, match=what):  # and nothing invalid is written
            oc.save_overlap_interactions(rec, tmp_path / "never.json")
        assert not (tmp_path / "never.json").exists()


def test_a_record_of_another_calibration_is_refused(tmp_path, cal, team):
    other = cal[0].replace(major_fraction=0.5)
    path = oc.save_overlap_interactions(_record(other), tmp_path / "o.json")
    with pytest.raises(ValueError, match="another physics calibration"):
        oc.overlap_outcome_prob(team, path)
    # ball counts, weights, penalties and drive steps are not the calibration's: the same digest
    same = cal[0].replace(n_balls=5, interaction_penalty=-3.0, drive_steps=2)
    assert oc.calibration_digest(same) == oc.calibration_digest(cal[0])


def test_the_package_record_is_of_the_package_calibration_and_counts_every_context():
    rec = oc.load_overlap_interactions()
    cfg, _ = load_calibration()
    assert rec["calibration_digest"] == oc.calibration_digest(cfg)
    n = np.asarray(rec["counts"]).sum(axis=1)
    assert (n >= 100).all(), "every context needs enough trials that its frequency is not a guess"
    for row in rec["per_context"].values():
        lo, hi = row["collision_ci95"]
        assert lo <= row["collision_rate"] <= hi


def test_the_async_path_reads_it_and_the_synchronous_path_does_not(tmp_path, monkeypatch, cal, team):
    """A corrupt overlap file: the calibration, its team model and the sync frequencies do not notice; the
    async oracle's truth of a physics plan fails naming the file."""
    bad = tmp_path / "physics_overlap_interactions.json"
    bad.write_text("{ not json")
    monkeypatch.setattr(oc, "OVERLAP_PATH", bad)
    cfg, rec = load_calibration(n_balls=3)
    t = TeamModel(cfg.replace(drive_steps=1))
    np.testing.assert_array_equal(t.outcome_prob, team.outcome_prob)
    assert "interactions" in rec and os.fspath(CALIBRATION_PATH) != os.fspath(bad)
    physics = types.SimpleNamespace(world="mujoco")
    with pytest.raises(ArtifactError, match="physics_overlap_interactions.json"):
        ap.oracle_truth(physics, team)
    # the discrete world's oracle keeps its model's truth, and never opens the file
    p, note = ap.oracle_truth(types.SimpleNamespace(world="discrete"), team)
    assert note == {"source": "model"}
    np.testing.assert_array_equal(p, team.outcome_prob)
    good = oc.save_overlap_interactions(_record(cal[0]), tmp_path / "good.json")
    p, note = ap.oracle_truth(physics, team, str(good))
    assert note["source"] == "overlap calibration" and note["path"] == str(good)
    np.testing.assert_allclose(p[:, NONE], 0.8)


def test_bad_truths_are_refused(team):
    plan = types.SimpleNamespace(world="mujoco")
    for bad in ("overlapping", None):
        with pytest.raises(ValueError, match="truth=.* is invalid: allowed"):
            ap.oracle_truth(plan, team, bad)
    with pytest.raises(ValueError, match="outcome probabilities"):
        ap.oracle_truth(plan, team, np.ones((2, 3)))
    wrong = np.array(team.outcome_prob)
    wrong[0] = [0.5, 0.5, 0.5]
    with pytest.raises(ValueError, match="summing to 1"):
        ap.oracle_truth(plan, team, wrong)


def test_the_oracle_plans_with_the_truth_it_is_given(cal):
    """Where every interaction locks the arms the oracle keeps the robots apart; where none collides it
    works beside the other, and is faster."""
    team = TeamModel(cal[0].replace(n_balls=2))
    m = AsyncTeamModel(tick=0.5, team=team)
    safe, bad = np.zeros_like(team.outcome_prob), np.zeros_like(team.outcome_prob)
    safe[:, NONE], bad[:, MAJOR] = 1.0, 1.0
    times = {}
    for name, p in (("safe", safe), ("bad", bad)):
        orc = ap.async_oracle(m, outcome_prob=p)
        smdp = ap.build_smdp(m, ap._true_model(m, None), p)
        times[name] = ap.task_time(m, smdp, orc.policy)
    assert times["safe"] < times["bad"]


def test_measuring_checks_its_input_and_counts_the_trials_it_keeps(cal):
    cfg = cal[0]
    for kw, what in ((dict(trials_per_context=0), "trials_per_context"), (dict(max_stagger=1.5), "max_stagger"),
                     (dict(workers=0), "workers"), (dict(contexts=[15]), "contexts")):
        with pytest.raises(ValueError, match=what):
            oc.measure_overlapping_interactions(cfg, **kw)
    with pytest.raises(ValueError, match="compact table"):
        oc.measure_overlapping_interactions(cfg.replace(n_robots=3))
    rec = oc.measure_overlapping_interactions(cfg.replace(n_balls=2), trials_per_context=2, contexts=[3],
                                              log=lambda *a: None)
    c = np.asarray(rec["counts"])
    assert c[3].sum() == 2 and c.sum() == 2
    row = rec["per_context"]["extend/hold"]
    assert row["n"] == 2 and 0 <= row["balls_cleared_mean"] <= 1
