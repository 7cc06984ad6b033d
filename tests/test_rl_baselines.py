"""RL baselines (stable-baselines3 / sb3-contrib) and their benchmark (issue: RL baselines)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solvers import baselines as bl
from solvers.agents import ExpertAgent
from solvers.evaluate import run_solo
from sortenv.discrete_solo import BallSortEnv
from sortenv.task import TaskConfig

SMALL = TaskConfig(n_balls=2)
ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _params(model) -> np.ndarray:
    return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])


@pytest.mark.parametrize("algo,env_id", [("PPO", "BallSortTeam-v0"), ("DQN", "BallSortTeam-v0"),
                                         ("MaskablePPO", "BallSort-v0"), ("MaskablePPO", "BallSortTeam-v0")])
def test_short_run_saves_reloads_and_acts(tmp_path, algo, env_id):
    spec = bl.ALGOS[algo]
    res = bl.train(algo, env_id, timesteps=2_000, seed=0, path=tmp_path / "m.zip", config=SMALL,
                   eval_seeds=[1, 2], eval_every=1_000)
    model = res["model"]
    assert model.num_timesteps >= 2_000 and res["path"].exists()
    assert not list(tmp_path.glob("*.partial.zip"))
    steps = [p["steps"] for p in res["curve"]]
    assert steps[0] == 0 and steps[-1] == model.num_timesteps and steps == sorted(steps) and len(steps) >= 3
    loaded = bl.load(algo, res["path"])
    assert type(loaded) is type(model)
    np.testing.assert_array_equal(_params(loaded), _params(model))
    # the reloaded model acts, legally where it is masked, and as the trained one does
    env = bl.make_env(env_id, config=SMALL, onehot=spec.onehot, masked=spec.masked)
    obs, info = env.reset(seed=3)
    for _ in range(50):
        kw = {"action_masks": env.get_wrapper_attr("action_masks")()} if spec.masked else {}
        a, _ = loaded.predict(obs, deterministic=True, **kw)
        b, _ = model.predict(obs, deterministic=True, **kw)
        assert int(a) == int(b) and env.action_space.contains(int(a))
        if spec.masked:
            assert info["action_mask"][int(a)] == 1
        obs, _, term, trunc, info = env.step(int(a))
        if term or trunc:
            obs, info = env.reset()
    # chunks of len(envs) episodes in lockstep give the same records as one episode at a time
    seeds = [1, 2, 3]
    envs = [bl.make_env(env_id, config=SMALL, onehot=spec.onehot, masked=spec.masked) for _ in range(2)]
    recs = bl.evaluate_policy_runs(loaded, envs, seeds, masked=spec.masked)
    assert recs == [bl.evaluate_policy_runs(loaded, envs[:1], [s], masked=spec.masked)[0] for s in seeds]
    assert len(recs) == 3 and all(set(bl._record(info, 0, 0, False)) == set(r) for r in recs)


def test_seeded_runs_repeat_exactly_and_seeds_differ():
    a = bl.train("PPO", "BallSortTeam-v0", timesteps=512, seed=4, config=SMALL)["model"]
    b = bl.train("PPO", "BallSortTeam-v0", timesteps=512, seed=4, config=SMALL)["model"]
    c = bl.train("PPO", "BallSortTeam-v0", timesteps=512, seed=5, config=SMALL)["model"]
    np.testing.assert_array_equal(_params(a), _params(b))
    assert not np.array_equal(_params(a), _params(c))


def test_dqn_reads_the_onehot_observation_and_ppo_the_fields():
    dqn = bl.train("DQN", "BallSort-v0", timesteps=200, seed=0, config=SMALL)["model"]
    ppo = bl.train("PPO", "BallSort-v0", timesteps=200, seed=0, config=SMALL)["model"]
    assert dqn.observation_space.__class__.__name__ == "Box" and dqn.observation_space.dtype == np.float32
    assert ppo.observation_space.__class__.__name__ == "MultiDiscrete"


def test_evaluate_agent_runs_match_the_reference_runner():
    expert = ExpertAgent(SMALL)
    env = BallSortEnv(SMALL)
    recs = bl.evaluate_agent_runs(env, expert, [0, 1, 2])
    for seed, r in zip([0, 1, 2], recs):
        ref = run_solo(env, expert, seed=seed)
        assert (r["sorted_correctly"], r["time"], r["steps"], r["finished"]) == \
            (ref["sorted_correctly"], ref["time"], ref["steps"], ref["finished"])
        # the return is the tabular model's reward summed along the same (seeded) run
        R = env.model.reward()
        obs, info = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            s, a = info["state"], expert.act(obs)
            total += R[s, a]
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
        assert r["return"] == pytest.approx(total) and total > 0
    s = bl.summarise_runs(recs)
    assert s["finished"] == 3 and s["correct_mean"] == SMALL.n_balls


def test_invalid_arguments_say_what_is_allowed():
    with pytest.raises(ValueError, match="allowed"):
        bl.train("A2C", "BallSort-v0", timesteps=10, seed=0)
    with pytest.raises(ValueError, match="BallSortTeam-v0"):
        bl.train("PPO", "CartPole-v1", timesteps=10, seed=0)
    with pytest.raises(ValueError, match="at least one env"):
        bl.evaluate_policy_runs(None, [], [0])


def test_benchmark_smoke_and_resume(tmp_path):
    out = tmp_path / "rl"
    args = [sys.executable, "-m", "benchmarks.rl_baselines", "--quick", "--budget", "600", "--algos", "PPO,DQN",
            "--workers", "1", "--no-progress", "--out", str(out)]
    first = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, check=True)
    res = json.loads((out / "results.json").read_text())
    assert (out / "learning_curves.png").stat().st_size > 10_000
    md = (out / "summary.md").read_text()
    assert "best response (IRL + BA-Dec-MDP)" in md and "steps to reach" in md
    s = res["summary"]["BallSortTeam-v0/DQN"]
    assert len(s["steps_to_target"]) == 1 and s["final_episodes"] == 10
    ref = res["references"]["BallSortTeam-v0"]["best response (IRL + BA-Dec-MDP)"]
    assert ref["env_steps"] == res["references"]["plan"]["demo_steps"] + res["references"]["plan"]["learning_steps"] > 0
    assert len(list((out / "models").glob("*.zip"))) == 4 and len(list((out / "runs").glob("*.json"))) == 4
    assert "resuming" not in first.stdout
    again = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, check=True)
    assert "4 finished training runs kept" in again.stdout
    assert json.loads((out / "results.json").read_text())["summary"] == res["summary"]


def test_reached_is_the_first_point_meeting_the_reference():
    from benchmarks.rl_baselines import Settings, reached

    cfg = Settings(n_balls=4)
    ref = {"time_mean": 40.0, "correct_mean": 4.0}
    pt = lambda steps, t, c, fin: {"steps": steps, "time_mean": t, "correct_mean": c, "finished": fin, "episodes": 2}  # noqa: E731
    curve = [pt(0, 1000, 0, 0), pt(10, 39, 3.5, 2), pt(20, 38, 4, 1), pt(30, 40, 4, 2), pt(40, 30, 4, 2)]
    assert reached(curve, ref, cfg) == 30
    assert reached(curve[:3], ref, cfg) is None
