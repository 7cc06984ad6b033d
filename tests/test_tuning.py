"""The tuned baselines (solvers.tuning, benchmarks.rl_tuned): a seeded search that repeats, resumes
from its journal without redoing finished trials (an interrupted one included), errors that name what
is allowed, the batched evaluation equal to the single-env one, and a --quick run writing its files."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("optuna")

from solvers import baselines as bl  # noqa: E402
from solvers import tuning  # noqa: E402
from sortenv.task import TaskConfig  # noqa: E402

TINY = TaskConfig(n_balls=2, max_steps=30)
SEARCH = dict(n_trials=3, timesteps=128, search_seeds=[3, 4], task=TINY, num_envs=4, eval_points=2, startup_trials=1,
              log=lambda *a: None)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _trials(summary):
    return [(t["config"], t["value"], t["state"]) for t in summary["trials"]]


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    """An uninterrupted search of three trials (MaskablePPO on BallSort-v0, seed 0)."""
    return tuning.tune("MaskablePPO", "BallSort-v0", storage=tmp_path_factory.mktemp("whole") / "j", **SEARCH)


def test_the_search_repeats_under_its_seed_and_differs_under_another(tmp_path, whole):
    a = whole
    b = tuning.tune("MaskablePPO", "BallSort-v0", storage=tmp_path / "b.journal", **SEARCH)
    c = tuning.tune("MaskablePPO", "BallSort-v0", storage=tmp_path / "c.journal", seed=6, **(SEARCH | {"n_trials": 2}))
    assert _trials(a) == _trials(b)
    configs = [t["config"] for t in a["trials"]]
    assert len(configs) == 3 and configs[0] != configs[1]  # the sampler moves between trials
    assert configs[:2] != [t["config"] for t in c["trials"]]
    assert set(configs[0]) == set(tuning.SPACES["MaskablePPO"]) and a["best"] is not None
    assert a["search_steps"] == sum(t["steps"] for t in a["trials"]) >= 3 * 128
    assert all(len(t["curve"]) >= 2 for t in a["trials"])


def test_the_search_resumes_without_redoing_trials(tmp_path, monkeypatch, whole):
    import optuna

    part = tmp_path / "part.journal"
    tuning.tune("MaskablePPO", "BallSort-v0", storage=part, **(SEARCH | {"n_trials": 2}))
    # an interrupted third trial: asked, never told (left RUNNING in the journal)
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    study = optuna.load_study(study_name="BallSort-v0/MaskablePPO", storage=JournalStorage(JournalFileBackend(str(part))))
    study.ask()
    calls = []
    real = tuning.train_curve
    monkeypatch.setattr(tuning, "train_curve", lambda *a, **k: calls.append(1) or real(*a, **k))
    resumed = tuning.tune("MaskablePPO", "BallSort-v0", storage=part, **SEARCH)
    assert len(calls) == 1  # only the third slot trained again
    assert _trials(resumed) == _trials(whole)  # what the uninterrupted search found, trial for trial
    states = [t.state.name for t in study.get_trials()]
    assert states.count("FAIL") == 1 and len(states) == 4
    calls.clear()
    tuning.tune("MaskablePPO", "BallSort-v0", storage=part, **SEARCH)
    assert calls == []  # a finished search trains nothing


def test_bad_input_names_what_is_allowed(tmp_path):
    with pytest.raises(ValueError, match="allowed.*MaskablePPO"):
        tuning.tune("A2C", "BallSort-v0", storage=tmp_path / "j", **SEARCH)
    with pytest.raises(ValueError, match="BallSortTeam-v0"):
        tuning.tune("PPO", "CartPole-v1", storage=tmp_path / "j", **SEARCH)
    with pytest.raises(ValueError, match="n_trials=0"):
        tuning.tune("PPO", "BallSort-v0", storage=tmp_path / "j", **(SEARCH | {"n_trials": 0}))
    from benchmarks.rl_tuned import Settings

    with pytest.raises(ValueError, match="choose among .*MaskablePPO"):
        Settings(algos=("SAC",))
    with pytest.raises(ValueError, match="ALGO=STEPS with ALGO among MaskablePPO,PPO,DQN"):
        Settings(budgets=("DQN:5",))


def test_train_curve_stops_and_the_batched_evaluation_is_the_single_envs():
    seeds = [7, 8, 9]
    res = tuning.train_curve("MaskablePPO", "BallSort-v0", config={"n_steps": 16, "batch_size": 64, "width": 16},
                             timesteps=4096, seed=0, eval_seeds=seeds, eval_every=256, task=TINY, num_envs=8,
                             stop=lambda curve: len(curve) >= 3)
    curve = res["curve"]
    assert [p["steps"] for p in curve[:3]] == [0, 256, 512] and res["steps"] < 4096  # stopped by `stop`
    assert {"time_mean", "correct_mean", "finished", "episodes"} <= set(curve[0]) and curve[0]["episodes"] == 3
    model = res["model"]
    shared = bl.env_kwargs("BallSort-v0", TINY)
    batched = tuning.batched_evaluator("BallSort-v0", seeds, shared=shared, masked=True)(model)
    single = bl.evaluate_policy_runs(model, [bl.make_env("BallSort-v0", masked=True, shared=shared)], seeds, masked=True)
    assert batched == single
    assert tuning.objective({"time_mean": 50.0, "correct_mean": 1.5}, n_balls=2, miss_seconds=20) == 60.0
    assert tuning.sb3_hyperparameters("DQN", {"width": 32})["policy_kwargs"] == {"net_arch": [32, 32]}


def test_quick_benchmark_writes_its_files_and_resumes(tmp_path):
    from benchmarks import rl_tuned

    out = tmp_path / "tuned"
    argv = ["--quick", "--algos", "PPO", "--envs", "BallSort-v0", "--trial-steps", "1024", "--budget", "2048", "--out", str(out)]
    first_log, again_log = [], []
    res = rl_tuned.main(argv, log=first_log.append)
    for name in ("results.json", "summary.md", "rl_tuned.png", "search.journal", "runs.jsonl", "references.jsonl"):
        assert (out / name).stat().st_size > 0, name
    saved = json.loads((out / "results.json").read_text())
    assert "optuna" in saved["versions"] and saved["settings"]["n_balls"] == 3
    s = saved["summary"]["BallSort-v0/PPO"]
    assert len(s["steps_to_target"]) == 2 and len(s["time_curve"]["iqm"]) == len(s["curve_steps"])
    assert np.all(np.array(s["time_curve"]["low"]) <= np.array(s["time_curve"]["high"]))
    assert "Tuned RL baselines" in (out / "summary.md").read_text()
    assert any("trial 1 (2/2)" in line for line in first_log)
    rl_tuned.main(argv, log=again_log.append)  # everything kept: no trial and no seed trains again
    assert not any("trial 0 (" in line or "seed 0:" in line for line in again_log)
    assert json.loads((out / "results.json").read_text())["summary"] == json.loads(json.dumps(res["summary"]))
