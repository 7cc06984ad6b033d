"""RL baselines of ad hoc teamwork (solvers.ad_hoc_rl): trained beside the training teammates, run with all."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solvers.teammates import TEAMMATES, teammate, teammates
from sortenv.task import TaskConfig

ROOT = Path(__file__).resolve().parents[1]
SMALL = TaskConfig(n_balls=2)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_every_teammate_shares_the_training_spaces_and_other_tables_do_not():
    from solvers.ad_hoc_rl import PopulationRoleEnv, member, space_gap

    ref = member(teammate("paper"), SMALL)
    assert all(space_gap(ref, member(t, SMALL)) is None for t in TEAMMATES.values())
    other = member(teammate("paper"), TaskConfig(n_balls=3))
    assert "observation space" in space_gap(ref, other)
    with pytest.raises(ValueError, match="one policy cannot serve"):
        PopulationRoleEnv([ref, other])


def test_the_population_env_draws_teammates_acting_by_their_own_policy_and_ends_at_their_goal():
    from solvers.ad_hoc import teammate_policy
    from solvers.ad_hoc_rl import PopulationRoleEnv, member
    from solvers.agents import ExpertAgent
    from sortenv.tabular import SoloModel

    members = [member(teammate(n), SMALL) for n in ("arm_out", "red_only")]
    env = PopulationRoleEnv(members)
    truth = {m["name"]: teammate_policy(teammate(m["name"]), m["team"], ExpertAgent(SoloModel(m["team"].config)))
             for m in members}
    seen, ended, rng = {}, [], np.random.default_rng(0)
    obs, info = env.reset(seed=3)
    for _ in range(3000):
        name, s = info["teammate"], info["state"]
        legal = np.flatnonzero(env.action_masks())
        obs, r, term, trunc, info = env.step(int(rng.choice(legal)))
        assert info["joint_action"]["expert"] == truth[name][s]  # its own policy, habit included
        seen[name] = seen.get(name, 0) + 1
        if term or trunc:
            m = next(m for m in members if m["name"] == name)
            assert trunc or m["goal"][info["state"]]  # an episode ends at its teammate's goal
            ended.append((name, term, bool(m["team"].terminal[info["state"]])))
            obs, info = env.reset()
    assert set(seen) == {"arm_out", "red_only"}
    assert ("red_only", True, False) in ended  # red_only's episodes end with green left on the table, at its goal
    assert ("arm_out", True, True) in ended
    env2 = PopulationRoleEnv(members)
    first = [env2.reset(seed=3)[1]["teammate"]] + [env2.reset()[1]["teammate"] for _ in range(9)]
    again = [env2.reset(seed=3)[1]["teammate"]] + [env2.reset()[1]["teammate"] for _ in range(9)]
    assert first == again and len(set(first)) == 2  # seeded: the same draws


def test_the_policy_learner_masks_as_the_env_does(tmp_path):
    from solvers.ad_hoc_rl import PolicyLearner, member, train_population
    from solvers.baselines import load

    members = [member(t, SMALL) for t in teammates("train")]
    train_population("MaskablePPO", members, timesteps=512, seed=0, path=tmp_path / "m.zip")
    model = load("MaskablePPO", tmp_path / "m.zip")
    m = member(teammate("one_end"), SMALL)
    learner = PolicyLearner(model, m["team"], masked=True)
    obs, infos = m["env"].reset(seed=1)
    for _ in range(40):
        s = infos["learner"]["state"]
        np.testing.assert_array_equal(m["team"].action_masks[1, s], infos["learner"]["action_mask"].astype(bool))
        a = learner.act(obs["learner"])
        assert infos["learner"]["action_mask"][a]
        obs, _, _, _, infos = m["env"].step({"expert": m["agent"].act(obs["expert"]), "learner": a})
        if not m["env"].agents:
            obs, infos = m["env"].reset()


def test_ad_hoc_benchmark_trains_saves_reloads_and_resumes_the_rl_baseline(tmp_path):
    args = [sys.executable, "-m", "benchmarks.ad_hoc", "--n-balls", "2", "--teammates", "paper,red_only", "--trials", "2",
            "--learning-episodes", "20", "--out", str(tmp_path)]
    plain = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, check=True, timeout=300)
    before = (tmp_path / "trials.jsonl").read_text()
    rl = args + ["--rl", "MaskablePPO", "--rl-budget", "512"]
    first = subprocess.run(rl, cwd=ROOT, capture_output=True, text=True, check=True, timeout=300)
    assert "MaskablePPO: training 512 env steps" in first.stdout
    assert (tmp_path / "trials.jsonl").read_text().startswith(before)  # the reference runs read back, not made again
    assert [ln for ln in plain.stdout.splitlines() if ln.startswith("| paper")] == \
        [ln for ln in first.stdout.splitlines() if ln.startswith("| paper") and "MaskablePPO" not in ln]
    rows = [ln for ln in first.stdout.splitlines() if "| MaskablePPO" in ln]
    assert len(rows) == 2 and rows[1].startswith("| red_only") and "held_out" in rows[1]
    res = json.loads((tmp_path / "results.json").read_text())["summary"]
    assert res["rl"]["MaskablePPO"]["training"]["trained_on"] == [t.name for t in teammates("train")]
    assert res["teammates"]["red_only"]["agents"]["rl_MaskablePPO"]["runs"] == 2
    assert (tmp_path / "rl" / "MaskablePPO_seed0.zip").is_file() and not list((tmp_path / "rl").glob("*.partial.zip"))
    again = subprocess.run(rl, cwd=ROOT, capture_output=True, text=True, check=True, timeout=300)
    assert "MaskablePPO: training" not in again.stdout  # the saved model is read back
    assert "2 finished RL runs read back" in again.stdout
    assert [ln for ln in first.stdout.splitlines() if ln.startswith("| ")] == \
        [ln for ln in again.stdout.splitlines() if ln.startswith("| ")]
    bad = subprocess.run(args + ["--rl", "DQN"], cwd=ROOT, capture_output=True, text=True)
    assert bad.returncode != 0 and "--rl=DQN is invalid" in bad.stderr


def test_rl_settings_are_checked_and_leave_the_reference_key_alone():
    import dataclasses

    from solvers.ad_hoc import Settings, _key

    cfg = Settings()
    assert cfg.rl == () and _key(dataclasses.replace(cfg, rl=("PPO",), rl_budget=5, rl_seed=3)) == _key(cfg)
    with pytest.raises(ValueError, match="--rl-budget=0 is invalid"):
        Settings(rl=("PPO",), rl_budget=0)
    with pytest.raises(ValueError, match="without --sim mujoco"):
        Settings(rl=("MaskablePPO",), sim="mujoco", teammates=("paper",))
