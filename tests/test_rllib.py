"""RLlib's multi-agent PPO on the team env (issue 16, "RL at scale"): settings, the benchmark without its
venv, the masked view of the env RLlib trains on, the run records read back with validation, and, where
a venv with RLlib is given (``BALLSORT_RLLIB_PYTHON``), the real worker and benchmark for a tiny budget."""

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import _rllib_worker as worker
from benchmarks import rllib_team
from solvers.agents import ExpertAgent, IdleAgent
from solvers.evaluate import run_team, summarise_team_runs
from sortenv.discrete_team_v0 import parallel_env
from sortenv.task import TaskConfig
from sortenv.team import TeamModel

ROOT = Path(__file__).resolve().parents[1]
SMALL = TaskConfig(n_balls=2)


@pytest.fixture(scope="module")
def team():
    return TeamModel(SMALL)


# ----------------------------------------------------------------------------- settings and the missing venv
@pytest.mark.parametrize("changes, says", [
    ({"mode": "solo"}, "--mode='solo' is invalid: allowed learner, both or all"),
    ({"budget": 0}, "--budget=0 is invalid"),
    ({"seeds": ()}, "--seeds is empty"),
    ({"seeds": (1, 1)}, "expected distinct seeds"),
    ({"eval_episodes": 20, "final_episodes": 10}, "--eval-episodes=20 exceeds --final-episodes=10"),
    ({"curve_points": 0}, "must be >= 1"),
    ({"timeout_seconds": 0.0}, "--timeout-seconds=0.0 is invalid"),
])
def test_bad_settings_say_what_is_wrong(changes, says):
    with pytest.raises(ValueError) as exc:
        rllib_team.Settings(**changes)
    assert says in str(exc.value)


def test_modes_and_quick_settings():
    assert rllib_team.Settings().modes == ("learner", "both")
    assert rllib_team.Settings(mode="both").modes == ("both",)
    q = rllib_team.quick(rllib_team.Settings(seeds=(3, 4)))
    assert q.seeds == (3,) and q.n_balls == 4 and q.budget == 4_000 and q.eval_episodes <= q.final_episodes


def test_without_the_venv_the_benchmark_says_how_to_build_it(tmp_path):
    not_python = tmp_path / "python"
    not_python.write_text("#!/bin/sh\necho \"ModuleNotFoundError: No module named 'ray'\" >&2\nexit 1\n")
    not_python.chmod(0o755)
    for given, says in (("", "--rllib-python is not set"), (str(tmp_path / "nope" / "python"), "is not an executable"),
                        (str(not_python), "importing ray.rllib, torch, gymnasium and pettingzoo failed "
                                          "(ModuleNotFoundError: No module named 'ray')")):
        with pytest.raises(rllib_team.RLlibUnavailable) as exc:
            rllib_team.main(["--rllib-python", given, "--out", str(tmp_path / "out"), "--quick"])
        assert says in str(exc.value) and "bash scripts/rllib_venv.sh" in str(exc.value)
    assert not (tmp_path / "out").exists()  # nothing measured, nothing written
    proc = subprocess.run([sys.executable, "-m", "benchmarks.rllib_team", "--out", str(tmp_path / "out")], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert proc.returncode == 2 and "bash scripts/rllib_venv.sh" in proc.stderr and "Traceback" not in proc.stderr


# ----------------------------------------------------------------------------- the env RLlib sees
def test_onehot_round_trips_every_joint_state_in_both_views(team):
    code = worker.OneHot(team.codec.radices)
    assert code.size == int(team.codec.radices.sum())
    for view in (team.fields, team.fields[:, team.swap_roles]):
        x = np.stack([code.encode(f) for f in view])
        assert (x.sum(axis=1) == len(team.codec.radices)).all()
        np.testing.assert_array_equal(code.decode(x), view)
    with pytest.raises(ValueError, match="do not fit the radices"):
        code.encode(team.codec.radices)  # one past every field
    with pytest.raises(ValueError, match="expected a non-empty list"):
        worker.OneHot([3, 0])


def test_the_expert_module_logic_plays_the_expert(team):
    """What ExpertRLModule does with a batch (decode, act_many) is the expert's act, row by row."""
    expert, code = ExpertAgent(SMALL), worker.OneHot(team.codec.radices)
    view = team.fields[::7]
    acts = expert.act_many(code.decode(np.stack([code.encode(f) for f in view])))
    assert acts.tolist() == [expert.act(f) for f in view]


def test_masked_env_is_the_team_env_with_masks_in_the_observation(rng, team):
    env, plain = worker.MaskedTeamEnv(SMALL, model=team), parallel_env(SMALL, model=team)
    space = env.observation_space("learner")
    assert space is env.observation_space("expert") and space["action_mask"].shape == (team.n_actions,)
    for seed in range(3):
        obs, infos = env.reset(seed=seed)
        pobs, pinfos = plain.reset(seed=seed)
        while env.agents:
            for a in env.agents:
                assert space.contains(obs[a])
                np.testing.assert_array_equal(obs[a]["action_mask"], pinfos[a]["action_mask"])
                np.testing.assert_array_equal(worker.model_mask(team, a, pobs[a]), pinfos[a]["action_mask"])
                np.testing.assert_array_equal(env.code.decode(obs[a]["observations"][None])[0], pobs[a])
            acts = {a: int(rng.choice(np.flatnonzero(pinfos[a]["action_mask"]))) for a in env.agents}
            obs, rew, term, trunc, infos = env.step(acts)
            pobs, prew, pterm, ptrunc, pinfos = plain.step(acts)
            assert (rew, term, trunc) == (prew, pterm, ptrunc)
            assert infos["learner"]["elapsed_time"] == pinfos["learner"]["elapsed_time"]
        assert env.agents == plain.agents == []


def test_masked_env_refuses_an_action_its_mask_forbids(team):
    env = worker.MaskedTeamEnv(SMALL, model=team)
    obs, infos = env.reset(seed=0)
    bad = int(np.flatnonzero(infos["learner"]["action_mask"] == 0)[0])
    with pytest.raises(ValueError, match=f"agent 'learner' chose action {bad}, which its action mask forbids"):
        env.step({"expert": team.task.NOOP, "learner": bad})
    # the plain team env takes it (the reason the wrapper checks)
    plain = parallel_env(SMALL, model=team)
    plain.reset(seed=0)
    plain.step({"expert": team.task.NOOP, "learner": bad})


# ----------------------------------------------------------------------------- specs and records
def _cfg(tmp_path, **kw):
    base = {"rllib_python": "x", "n_balls": 2, "budget": 100, "seeds": (0,), "curve_points": 2, "eval_episodes": 2,
            "final_episodes": 3, "learning_episodes": 20, "out": str(tmp_path)}
    return rllib_team.Settings(**(base | kw))


def test_the_benchmarks_spec_is_what_the_worker_accepts(tmp_path):
    cfg = _cfg(tmp_path)
    spec = rllib_team.run_spec(cfg, "both", 0, tmp_path)
    assert worker.check_spec(copy.deepcopy(spec)) == spec
    assert set(rllib_team.PPO) == set(worker.PPO_KEYS) and rllib_team.FORMAT == worker.FORMAT
    assert TaskConfig.from_dict(spec["task"]) == SMALL and spec["eval_seeds"] == rllib_team.eval_seeds(cfg)
    # the key changes with what changes the results, not with the output folder
    assert rllib_team.run_spec(cfg, "both", 0, tmp_path / "elsewhere")["key"] == spec["key"]
    for other in (rllib_team.run_spec(cfg, "both", 1, tmp_path), rllib_team.run_spec(cfg, "learner", 0, tmp_path),
                  rllib_team.run_spec(_cfg(tmp_path, budget=200), "both", 0, tmp_path)):
        assert other["key"] != spec["key"]
    for field, value, says in (("mode", "solo", "mode 'solo' is invalid"), ("budget", 0, "must be >= 1"),
                               ("eval_seeds", [], "non-empty list"), ("curve_episodes", 4, "must be in 1..3"),
                               ("ppo", {"lr": 1e-3}, "expected exactly"), ("seed", True, "expected a int"),
                               ("version", 2, "expected 'ballsort-rllib-run' version 1")):
        with pytest.raises(ValueError) as exc:
            worker.check_spec(spec | {field: value})
        assert says in str(exc.value)


def _record(spec, team):
    """A well-formed result of ``spec``: real team-env runs of the expert and an idle learner (its numbers are
    not a measurement of anything here: they exercise the validation)."""
    env, expert, idle = parallel_env(SMALL, model=team), ExpertAgent(SMALL), IdleAgent(team.task.NOOP)
    runs = [run_team(env, expert, idle, seed=s) for s in spec["eval_seeds"]]
    point = summarise_team_runs(runs[:spec["curve_episodes"]])
    curve = [{"steps": 0, "iteration": 0} | point, {"steps": spec["budget"], "iteration": 1} | point]
    return {"format": worker.FORMAT, "version": worker.VERSION, "key": spec["key"], "mode": spec["mode"],
            "seed": spec["seed"], "trained": ["learner"] if spec["mode"] == "learner" else ["expert", "learner"],
            "env_steps": spec["budget"], "train_seconds": 1.0, "curve": curve, "final_runs": runs,
            "expert_alone_runs": runs, "versions": {"ray": "2.61.0", "torch": "2.13.0", "gymnasium": "1.2.2"}}


@pytest.mark.parametrize("break_it, says", [
    (lambda r: r.update(key="0" * 16), "key is '0000000000000000'"),
    (lambda r: r.update(format="other"), "expected 'ballsort-rllib-run' version 1"),
    (lambda r: r["final_runs"].pop(), "final_runs has 2 runs: expected 3"),
    (lambda r: r["expert_alone_runs"][0].pop("time"), "lacks ['time']"),
    (lambda r: r["curve"].pop(0), "must start with the point before training"),
    (lambda r: r["curve"].reverse(), "must start with the point before training"),
    (lambda r: r.update(env_steps=50), "does not cover the budget 100"),
    (lambda r: r.update(trained=["learner"]), "mode 'both' trains ['expert', 'learner']"),
    (lambda r: r["versions"].pop("ray"), "versions lack ['ray']"),
    (lambda r: r.pop("curve"), "has no 'curve'"),
])
def test_run_records_are_read_back_only_when_complete(tmp_path, team, break_it, says):
    cfg = _cfg(tmp_path)
    spec = rllib_team.run_spec(cfg, "both", 0, tmp_path)
    rec = _record(spec, team)
    assert rllib_team.check_result(copy.deepcopy(rec), spec) == rec
    (tmp_path / "runs").mkdir()
    path = tmp_path / "runs" / "both__seed0.json"
    path.write_text(json.dumps(rec))
    assert rllib_team.read_run(tmp_path, spec) == rec
    bad = copy.deepcopy(rec)
    break_it(bad)
    with pytest.raises(ValueError) as exc:
        rllib_team.check_result(bad, spec)
    assert says in str(exc.value)
    path.write_text(json.dumps(bad))
    assert rllib_team.read_run(tmp_path, spec) is None  # a broken record is run again, never reported
    path.write_text(json.dumps(rec)[:-20])
    assert rllib_team.read_run(tmp_path, spec) is None


def test_reaching_a_reference_needs_every_episode_finished():
    ref = {"time_mean": 100.0, "correct_mean": 4.0}
    curve = [{"steps": 0, "time_mean": 90.0, "correct_mean": 4.0, "finished": 1, "episodes": 2},
             {"steps": 10, "time_mean": 101.0, "correct_mean": 4.0, "finished": 2, "episodes": 2},
             {"steps": 20, "time_mean": 100.0, "correct_mean": 4.0, "finished": 2, "episodes": 2}]
    assert rllib_team.reached(curve, ref) == 20
    assert rllib_team.reached(curve[:2], ref) is None


# ----------------------------------------------------------------------------- the real thing
RLLIB_PYTHON = os.environ.get("BALLSORT_RLLIB_PYTHON", "")


@pytest.mark.skipif(not RLLIB_PYTHON, reason="BALLSORT_RLLIB_PYTHON is not set: no venv with RLlib "
                    "(make one with scripts/rllib_venv.sh and point the variable at its bin/python)")
def test_real_worker_and_benchmark_for_a_tiny_budget(tmp_path, team):
    argv = ["--rllib-python", RLLIB_PYTHON, "--n-balls", "2", "--budget", "2000", "--seeds", "0", "--curve-points", "1",
            "--eval-episodes", "2", "--final-episodes", "3", "--learning-episodes", "20", "--out", str(tmp_path)]
    res = rllib_team.main(argv)
    assert res["versions"]["worker"]["ray"] == "2.61.0" and res["versions"]["worker"]["gymnasium"] == "1.2.2"
    assert res["versions"]["main"]["gymnasium"] != res["versions"]["worker"]["gymnasium"]
    from benchmarks._common import parse_settings

    seeds = rllib_team.eval_seeds(parse_settings(rllib_team.Settings, argv))
    expert, env = ExpertAgent(SMALL), parallel_env(SMALL, model=team)
    alone = [run_team(env, expert, IdleAgent(team.task.NOOP), seed=s) for s in seeds]
    for run in res["runs"].values():
        assert run["env_steps"] >= 2000 and run["curve"][0]["steps"] == 0 and run["curve"][-1]["steps"] == run["env_steps"]
        assert run["expert_alone_runs"] == alone  # the venv's env (gymnasium 1.2.2) steps as this one does
        assert run["ballsort_from"] == str(ROOT)  # the worker ran this checkout's code
        ckpt = Path(run["checkpoint"])
        assert (ckpt / "learner_group" / "learner" / "rl_module" / "learner").is_dir()
    assert res["runs"]["learner__seed0"]["trained"] == ["learner"]
    assert res["runs"]["both__seed0"]["trained"] == ["expert", "learner"]
    assert (tmp_path / "learning_curves.png").stat().st_size > 0 and "RLlib PPO" in (tmp_path / "summary.md").read_text()
    # an interrupted benchmark keeps its finished runs: a second call runs no worker
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*__seed0.json")}
    again = rllib_team.main(argv)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps and again["runs"] == res["runs"]

