"""Minari datasets (solvers.datasets): the demonstrations round-trip exactly (IRL learns the same
weights from the dataset as from the project's own .npz file), the team's episodes are written as
one dataset per agent's view plus the joint record, each the recorded run step for step."""

import dataclasses

import numpy as np
import pytest

pytest.importorskip("minari", reason="the datasets extra")

from solvers.agents import ExpertAgent  # noqa: E402
from solvers.datasets import load_demonstrations, load_episodes, record_team, write_demonstrations, write_team  # noqa: E402
from solvers.demos import DemoNoise, Demonstrations, record_demonstration  # noqa: E402
from solvers.evaluate import run_team  # noqa: E402
from solvers.irl import maxent_irl  # noqa: E402
from sortenv.discrete_solo import BallSortEnv  # noqa: E402
from sortenv.discrete_team_v0 import parallel_env  # noqa: E402
from sortenv.tabular import SoloModel  # noqa: E402
from sortenv.task import TaskConfig  # noqa: E402
from sortenv.team import TeamModel  # noqa: E402

SMALL = TaskConfig(n_balls=4)


def test_irl_from_the_dataset_is_irl_from_the_demonstrations_file(tmp_path):
    solo = SoloModel(SMALL)
    demos = record_demonstration(BallSortEnv(SMALL, model=solo), ExpertAgent(solo), seed=3, n_episodes=3,
                                 noise=DemoNoise(p_state=0.05, p_action=0.05))
    demos.save(tmp_path / "demo.npz")
    from_file = Demonstrations.load(tmp_path / "demo.npz")
    path = write_demonstrations(from_file, tmp_path / "minari")
    back = load_demonstrations(path)
    for f in dataclasses.fields(Demonstrations):
        a, b = getattr(back, f.name), getattr(from_file, f.name)
        assert np.array_equal(a, b) if isinstance(b, np.ndarray) else a == b, f.name
    w_file, w_dataset = maxent_irl(solo, from_file).weights, maxent_irl(solo, back).weights
    np.testing.assert_array_equal(w_dataset, w_file)


def test_team_datasets_are_the_recorded_runs(tmp_path):
    team = TeamModel(SMALL)
    expert = ExpertAgent(SMALL)
    env = parallel_env(SMALL, model=team)
    episodes = record_team(env, expert, expert, seeds=[5, 6])
    assert [len(ep["actions"]) for ep in episodes] == [run_team(env, expert, expert, seed=s)["steps"] for s in (5, 6)]
    paths = write_team(episodes, env, tmp_path / "minari")
    assert set(paths) == {"expert", "learner", "joint"}
    joint, _ = load_episodes(paths["joint"])
    views = {v: load_episodes(paths[v])[0] for v in ("expert", "learner")}
    for e, ep in enumerate(sorted(joint.iterate_episodes(), key=lambda x: x.id)):
        np.testing.assert_array_equal(ep.observations, episodes[e]["state"])
        np.testing.assert_array_equal(ep.actions, episodes[e]["actions"])
        for k, v in enumerate(("expert", "learner")):
            mine = views[v][e]
            np.testing.assert_array_equal(mine.actions, ep.actions[:, k])
            np.testing.assert_array_equal(mine.observations, team.codec.table[ep.observations][:, team.task.team_view(k)])
            np.testing.assert_array_equal(mine.rewards, ep.rewards)
        assert ep.terminations[-1] or ep.truncations[-1]


def test_a_dataset_is_not_overwritten(tmp_path):
    solo = SoloModel(SMALL)
    demos = record_demonstration(BallSortEnv(SMALL, model=solo), ExpertAgent(solo), seed=0)
    write_demonstrations(demos, tmp_path)
    with pytest.raises(ValueError, match="already exists"):
        write_demonstrations(demos, tmp_path)


def test_the_command_writes_four_datasets_that_load(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, "-m", "solvers.datasets", "--out", str(tmp_path), "--n-balls", "3",
                           "--learning-episodes", "10", "--team-episodes", "2"], cwd=root, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(root)}, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    demos = load_demonstrations(tmp_path / "ballsort" / "BallSort-v0" / "expert-v0")
    assert demos.n_episodes == 1 and demos.terminated.all()
    for view in ("expert", "learner", "joint"):
        ds, meta = load_episodes(tmp_path / "ballsort" / "team" / f"{view}-v0")
        assert ds.total_episodes == 2 and meta["view"] == view


def test_the_installed_command_writes_them_too(tmp_path):
    from solvers import cli

    assert cli.main(["datasets", "--out", str(tmp_path), "--n-balls", "2", "--learning-episodes", "5",
                     "--team-episodes", "1"]) == 0
    assert load_demonstrations(tmp_path / "ballsort" / "BallSort-v0" / "expert-v0").n_episodes == 1
    assert load_episodes(tmp_path / "ballsort" / "team" / "joint-v0")[0].total_episodes == 1
