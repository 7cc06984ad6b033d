"""Issue 11's faults in the discrete envs and the ecosystem's tools: the configured step limit in
every env through ``gymnasium.make`` and without it, step before reset, an invalid AEC action
refused when it is given, PettingZoo's render test, and RecordVideo."""

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import api_test, render_test

import sortenv  # noqa: F401  (registers the ids)
from sortenv import discrete_team_v0
from sortenv.discrete_solo import BallSortEnv
from sortenv.task import Task, TaskConfig

SMALL = TaskConfig(n_balls=4)


def _steps_until_done(env, action, limit: int) -> tuple[int, bool]:
    env.reset(seed=0)
    for n in range(1, limit + 1):
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            return n, trunc
    return limit, False


@pytest.mark.parametrize(("env_id", "max_steps"), [("BallSort-v0", 7), ("BallSort-v0", 600), ("BallSortTeam-v0", 7),
                                                   ("BallSortTeam-v0", 20)])
def test_every_discrete_id_truncates_at_the_configured_limit(env_id, max_steps):
    cfg = TaskConfig(n_balls=4, max_steps=max_steps)  # the learner idles: the expert alone needs about 27 steps
    noop = Task(cfg).NOOP
    made = gym.make(env_id, config=cfg)
    assert made.spec.max_episode_steps is None  # no registration-fixed TimeLimit over the config's limit
    assert _steps_until_done(made, noop, 1000) == (max_steps, True)
    assert _steps_until_done(made.unwrapped, noop, 1000) == (max_steps, True)


def test_mujoco_id_truncates_at_the_configured_limit():
    env = gym.make("BallSortMujoco-v0", config=TaskConfig(n_balls=2, max_steps=7))
    noop = env.unwrapped.task.NOOP
    assert _steps_until_done(env, noop, 60) == (7, True)


def test_step_before_reset_is_refused():
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        BallSortEnv(SMALL).step(7)
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        discrete_team_v0.parallel_env(SMALL).step({"expert": 7, "learner": 7})
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        discrete_team_v0.env(SMALL).step(7)


@pytest.mark.parametrize("bad", [99, -1, "abc", float("nan"), 1.5, None])
def test_aec_refuses_an_invalid_expert_action_when_it_is_given(bad):
    env = discrete_team_v0.env(SMALL)
    env.reset(seed=0)
    assert env.agent_selection == "expert"
    with pytest.raises(ValueError, match="agent 'expert'"):
        env.step(bad)
    assert env.agent_selection == "expert"  # nothing moved: the expert may act again
    env.step(Task(SMALL).GOTO_TABLE)
    assert env.agent_selection == "learner"
    env.step(Task(SMALL).GOTO_TABLE)
    assert env.agent_selection == "expert" and env.infos["expert"]["elapsed_time"] > 0  # the joint step ran


def test_parallel_step_names_a_missing_unknown_or_invalid_agent_action():
    env = discrete_team_v0.parallel_env(SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="no action for agent 'learner'"):
        env.step({"expert": 7})
    with pytest.raises(ValueError, match=r"unknown agents \['robot'\]"):
        env.step({"expert": 7, "learner": 7, "robot": 7})
    with pytest.raises(ValueError, match="invalid action 99 for agent 'learner': out of range"):
        env.step({"expert": 7, "learner": 99})
    with pytest.raises(ValueError, match="takes a dict"):
        env.step(7)
    assert env.state().tolist() == env.model.codec.table[env.model.start].tolist()  # nothing moved


def test_pettingzoo_api_and_render_tests_on_the_aec_env(capsys):
    api_test(discrete_team_v0.env(SMALL), num_cycles=50)
    render_test(lambda render_mode=None: discrete_team_v0.env(SMALL, render_mode=render_mode))
    assert "expert: at home" in capsys.readouterr().out  # human mode prints the scene, as PettingZoo's text envs do


def test_human_render_mode_of_the_solo_env_prints_and_returns_none(capsys):
    env = BallSortEnv(SMALL, render_mode="human")
    env.reset(seed=0)
    env.step(0)
    assert env.render() is None
    assert capsys.readouterr().out.count("table: 2 red, 2 green") >= 2


def test_record_video_writes_one_episode(tmp_path):
    pytest.importorskip("moviepy", reason="RecordVideo needs moviepy: pip install 'ballsort[video]'")
    env = gym.wrappers.RecordVideo(gym.make("BallSort-v0", config=SMALL, render_mode="rgb_array"),
                                   video_folder=str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    done, info = False, None
    _, info = env.reset(seed=0)
    while not done:
        a = int(rng.choice(np.flatnonzero(info["action_mask"])))
        _, _, term, trunc, info = env.step(a)
        done = term or trunc
    env.close()
    videos = sorted(tmp_path.glob("*.mp4"))
    assert videos and all(v.stat().st_size > 1000 for v in videos)


def test_throughput_compares_with_the_current_simple_spread_and_fails_loudly_without_it(monkeypatch):
    pytest.importorskip("mpe2", reason="the bench extra")
    from benchmarks import throughput

    name, module = throughput.spread_env()
    assert name.startswith("simple_spread_v") and callable(module.parallel_env)
    monkeypatch.setitem(__import__("sys").modules, "mpe2", None)  # as if mpe2 were not installed
    with pytest.raises(RuntimeError, match=r"mpe2 is not installed: pip install 'ballsort\[bench\]'"):
        throughput.spread_env()


@pytest.mark.parametrize(("mode", "bad"), [("skills", 99), ("skills", "abc"), ("low_level", "abc"), ("low_level", [1.0])])
def test_mujoco_aec_refuses_an_invalid_expert_action_when_it_is_given(mode, bad):
    from sortenv import mujoco_team_v0

    env = mujoco_team_v0.env(config=TaskConfig(n_balls=2), action_mode=mode)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="'expert'"):
        env.step(bad)
    assert env.agent_selection == "expert"


def test_a_record_appended_after_a_torn_line_is_kept(tmp_path):
    """An interrupted append leaves a torn last line; the next record starts a line of its own, so a resumed
    run loses only the torn one (appended to it, the next finished record was lost too)."""
    from sortenv._io import append_record, read_records

    path = tmp_path / "trials.jsonl"
    append_record(path, {"key": "k", "trial": 0})
    with open(path, "a", encoding="utf-8") as fh:
        fh.write('{"key": "k", "tri')  # interrupted mid-line
    append_record(path, {"key": "k", "trial": 1})
    append_record(path, {"key": "k", "trial": 2})
    assert [r["trial"] for r in read_records(path, "k")] == [0, 1, 2]


def test_records_of_several_keys_are_read_in_one_pass_in_file_order(tmp_path):
    from sortenv._io import append_record, read_records

    path = tmp_path / "trials.jsonl"
    for i, k in enumerate(["a", "b", "c", "a", ["a"]]):  # a key that is not a string matches nothing
        append_record(path, {"key": k, "trial": i})
    assert [r["trial"] for r in read_records(path, ["a", "b"])] == [0, 1, 3]
    assert [r["trial"] for r in read_records(path, "a")] == [0, 3] and read_records(path, "ab") == []
