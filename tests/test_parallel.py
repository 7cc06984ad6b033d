"""Where the work runs (solvers.parallel): local processes or Ray, with the same figures (issue 16:
"a Ray run of the main job and of the baselines gives the same figures as the local run", tested
on a local two-worker Ray)."""

import json
import shutil

import pytest

from solvers.parallel import Executor, worker_cached

ray = pytest.importorskip("ray", reason="Ray is the cluster extra: pip install 'ballsort[cluster]'")


@pytest.fixture(scope="module")
def local_ray():
    """One local two-worker Ray for the module (an Executor reuses a Ray already running here)."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_bad_settings_say_what_is_allowed():
    with pytest.raises(ValueError, match="whole number >= 0"):
        Executor(workers=-1)
    with pytest.raises(ValueError, match="without ray=True"):
        Executor(ray_address="auto")
    with pytest.raises(ValueError, match="expected an address"):
        Executor(ray=True, ray_address=" ")
    assert Executor(workers=3).n_workers(tasks=2) == 2 and Executor(workers=3).n_workers(tasks=0) == 1


@pytest.mark.parametrize("use_ray", [False, True])
def test_pools_map_and_raise_a_failed_task_where_it_is_read(use_ray, request):
    if use_ray:
        request.getfixturevalue("local_ray")
    ex = Executor(workers=2, ray=use_ray)
    with ex.pool(2) as pool:
        # builtins: Ray's workers import a task's module, and this test module is not on their path
        assert sorted(pool.imap_unordered(abs, [-1, 2, -3])) == [1, 2, 3]
        assert pool.map(abs, [-3, 4]) == [3, 4]
        with pytest.raises(ValueError, match="invalid literal"):
            list(pool.imap_unordered(int, ["7", "seven"]))
    assert ray.is_initialized() == use_ray  # a Ray that was running before the pool stays up


def test_worker_cache_builds_once_per_key():
    made = []
    for _ in range(3):
        assert worker_cached(("test", 1), lambda: made.append(1) or "model") == "model"
    assert made == [1]


def _main_job(tmp_path, name, **kw):
    from solvers.experiments import Settings, run

    cfg = Settings(quick=True, beside="off", progress=False, out=str(tmp_path / name), **kw)
    return run(cfg, log=lambda *a: None)


def test_discrete_main_job_on_ray_gives_the_local_figures(tmp_path, local_ray):
    here = _main_job(tmp_path, "here")
    on_ray = _main_job(tmp_path, "ray", ray=True, workers=2)
    assert on_ray["runs"] == here["runs"] and on_ray["summary"] == here["summary"]
    assert "ray" in on_ray["versions"] and on_ray["settings"]["ray"]


def test_physics_runs_on_ray_are_the_local_runs(tmp_path, local_ray):
    """The MuJoCo world's runs: the same plan (read back), run by two local processes and by two
    Ray workers, give the same records but for their wall time."""
    here = _main_job(tmp_path, "here", sim="mujoco", trials=2, workers=2, video=False)
    (tmp_path / "ray").mkdir()
    for f in ("plan.npz", "physics_calibration.json"):
        if (tmp_path / "here" / f).exists():
            shutil.copy(tmp_path / "here" / f, tmp_path / "ray" / f)
    on_ray = _main_job(tmp_path, "ray", sim="mujoco", trials=2, workers=2, video=False, ray=True)

    def records(res):
        return {a: [{k: v for k, v in r.items() if k != "wall_seconds"} for r in rs] for a, rs in res["runs"].items()}

    assert records(on_ray) == records(here) and len(records(here)["team"]) == 2


def test_tabular_q_seeds_on_ray_give_the_local_figures(tmp_path, local_ray):
    from benchmarks import tabular_q

    def summary(*extra):
        res = tabular_q.main(["--quick", "--envs", "BallSort-v0", "--out", str(tmp_path / "-".join(extra or ("here",))),
                              *extra], log=lambda *a: None)
        return {e: {k: v for k, v in s.items() if "second" not in k} for e, s in res["summary"].items()}

    assert summary("--ray", "--workers", "2") == summary()
    with pytest.raises(SystemExit):
        tabular_q.main(["--ray-address", "auto", "--out", str(tmp_path / "bad")])


def test_rl_baseline_runs_on_ray_give_the_local_figures(tmp_path, local_ray):
    import torch

    from benchmarks import rl_baselines

    threads = torch.get_num_threads()  # a run in this process sets one PyTorch thread
    base = ["--quick", "--budget", "400", "--algos", "PPO", "--envs", "BallSort-v0", "--seeds", "0,1", "--no-progress"]
    try:
        here = rl_baselines.main(base + ["--workers", "1", "--out", str(tmp_path / "here")])
    finally:
        torch.set_num_threads(threads)
    on_ray = rl_baselines.main(base + ["--ray", "--workers", "2", "--out", str(tmp_path / "ray")])
    def figures(res):
        return {k: {f: v for f, v in s.items() if "seconds" not in f} for k, s in res["summary"].items()}

    assert figures(on_ray) == figures(here)
    for name, rec in here["runs"].items():
        assert on_ray["runs"][name]["curve"] == rec["curve"] and on_ray["runs"][name]["final"] == rec["final"]
    saved = json.loads((tmp_path / "ray" / "runs" / f"{next(iter(here['runs']))}.json").read_text())
    assert saved["model"].startswith("models/")
