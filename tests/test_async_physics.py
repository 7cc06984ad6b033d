"""Asynchronous timing in physics (issue 14): the MuJoCo team env's ``timing="async"`` reads the
discrete async model's observation from the skills' progress, so the same agents and planner act
in both worlds; ``--timing async`` runs the main job on it."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from sortenv import mujoco_team_v0
from sortenv.async_team import AsyncTeamModel, TimeGrid
from sortenv.mujoco.calibration import load_calibration

AGENTS = ("expert", "learner")


@pytest.fixture(scope="module")
def cfg():
    tc, _ = load_calibration(n_balls=3)
    return tc.replace(drive_steps=1, max_steps=80)


@pytest.fixture(scope="module")
def model(cfg):
    return AsyncTeamModel(cfg)


def test_parallel_api_and_seed_tests(cfg):
    parallel_api_test(mujoco_team_v0.parallel_env(config=cfg, timing="async"), num_cycles=80)
    parallel_seed_test(lambda: mujoco_team_v0.parallel_env(config=cfg, timing="async"), num_cycles=40)


def test_async_timing_needs_one_step_drives_and_the_skills_mode(cfg):
    with pytest.raises(ValueError, match="drive_steps=1"):
        mujoco_team_v0.parallel_env(config=cfg.replace(drive_steps=5), timing="async")
    with pytest.raises(ValueError, match="skills mode"):
        mujoco_team_v0.parallel_env(config=cfg, timing="async", action_mode="low_level")
    with pytest.raises(ValueError, match="timing='later' is invalid"):
        mujoco_team_v0.parallel_env(config=cfg, timing="later")


def test_time_grid_reads_the_remaining_ticks_from_the_elapsed_time():
    g = TimeGrid([4.41, 0.52, 0.5], 0.25, noop=2)
    assert g.short.tolist() == [17, 2, 2] and g.ticks.tolist() == [18, 3, 2]
    assert g.seconds == pytest.approx([4.41, 0.52, 0.5])
    assert g.remaining(0, 0.0) == 17 and g.remaining(0, 1.0) == 14 and g.remaining(0, 4.3) == 1
    assert g.remaining(0, 9.0) == 1  # longer than its mean: one tick from its end
    assert g.remaining(1, 0.1) == 2 and g.remaining(1, 0.5) == 1
    with pytest.raises(ValueError, match="tick=0 is invalid"):
        TimeGrid([1.0], 0, noop=0)


def test_a_grid_by_origin_reads_the_remaining_ticks_from_where_the_skill_started():
    g = TimeGrid([[2.3, 4.6], [0.5, 0.5]], 0.25, noop=1)  # a drive from home (2.3 s) or from a bin (4.6 s)
    assert g.most.tolist() == [[10, 19], [2, 2]] and g.ticks.tolist() == [19, 2]
    assert g.remaining(0, 1.0, origin=0) == 5 and g.remaining(0, 1.0, origin=1) == 14
    assert g.remaining(0, 0.0, origin=0) == 9  # at most its own ticks from home, less one
    with pytest.raises(ValueError, match="origin is needed"):
        g.remaining(0, 1.0)
    with pytest.raises(ValueError, match=r"durations of shape \(2, 2, 1\) are invalid"):
        TimeGrid(np.ones((2, 2, 1)), 0.25, noop=1)


def test_calibrated_durations_by_origin_and_in_a_team():
    from sortenv.mujoco.calibration import _measured_durations, calibrated_config, measure_team_durations
    from sortenv.task import TaskConfig

    def m(mean, n):
        return {"mean": mean, "n": n}

    skills = {"per_skill": {  # synthetic measurements: only goto_table differs by origin with enough of each
        "goto_table": {"duration": m(4.4, 12), "duration_from": {"home": m(2.3, 3), "bin_red": m(4.6, 9)}},
        "extend": {"duration": m(0.5, 10), "duration_from": {"table": m(0.5, 9), "bin_red": m(0.2, 1)}},
        "drop": {"duration": m(1.5, 10), "duration_from": {"bin_red": m(1.5, 5), "bin_green": m(1.5, 5)}}}}
    for rec in skills["per_skill"].values():
        rec |= {"n": rec["duration"]["n"], "success": rec["duration"]["n"]}
    skills["pooled"] = {"n": 32, "rate": 1.0}
    d = _measured_durations(TaskConfig(), skills)
    assert d["goto_table"] == 4.4 and d["extend"] == 0.5 and d["close"] == 2.0  # unmeasured: the base's
    assert d["by_origin"] == (("goto_table", "bin_red", 4.6), ("goto_table", "home", 2.3))
    base = TaskConfig(n_balls=6)
    team = measure_team_durations(base, episodes=2, seed=0)
    drive = team["per_skill"]["goto_table"]
    assert drive["n"] == sum(v["n"] for v in drive["duration_from"].values()) and drive["duration_from"]["home"]["n"] == 4
    cfg = calibrated_config(base, skills, None, team)
    assert cfg.team_durations is not None and cfg.team_durations.noop == cfg.durations.noop
    by = {loc: s for k, loc, s in cfg.team_durations.by_origin if k == "goto_table"}
    assert by["home"] < min(v for loc, v in by.items() if loc != "home")  # from home the table is nearer
    with pytest.raises(ValueError, match="episodes=0 is invalid"):
        measure_team_durations(base, episodes=0)


def _random_episode(cfg, seed: int, steps: int = 70):
    env = mujoco_team_v0.parallel_env(config=cfg, timing="async")
    rng = np.random.default_rng(seed)
    obs, infos = env.reset(seed=seed)
    out = [(obs, infos)]
    for _ in range(steps):
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}
        obs, _, _, _, infos = env.step(acts)
        out.append((obs, infos))
        if not env.agents:
            break
    return env, out


@pytest.mark.parametrize("seed", [0, 1])
def test_every_reading_is_a_state_of_the_async_model_and_a_running_skill_keeps_its_start(cfg, model, seed):
    env, steps = _random_episode(cfg, seed)
    n = len(model.task.team_fields)
    own = [env.sim.task_fields.index(f) for f in ("location", "arm", "held")]
    busy_seen = 0
    started: dict = {}
    for k, (obs, infos) in enumerate(steps):
        views = [obs[a]["task"] for a in AGENTS]
        assert all(env.observation_space(a)["task"].contains(v) for a, v in zip(AGENTS, views))
        xs = {model.state_of_observation(v, r) for r, v in enumerate(views)}  # no projection needed
        assert len(xs) == 1, f"step {k}: the robots read different async states {xs}"
        for a, v in zip(AGENTS, views):
            run, rem = v[n], v[n + 1]
            if not infos[a]["busy"]:
                assert run == 0 and rem == 0 and infos[a]["remaining_time"] == 0
                started[a] = (v[own].copy(), None)
                continue
            busy_seen += 1
            assert run == 1 + env.task.actions.index(infos[a]["skill"])
            assert infos[a]["remaining_time"] == pytest.approx(rem * model.tick)
            fields, last_rem = started[a]
            assert np.array_equal(v[own], fields), f"step {k}: {a}'s own fields moved while its skill runs"
            assert last_rem is None or rem <= last_rem
            started[a] = (fields, rem)
    assert busy_seen > 5, "the episode never had a robot busy while the other decided"


def test_main_job_with_async_timing_in_physics(tmp_path):
    from solvers import experiments

    res = experiments.run(experiments.Settings(sim="mujoco", quick=True, trials=2, timing="async", video=False, workers=1,
                                               physics_episodes=10,
                                               progress=False, out=str(tmp_path)), log=lambda *a: None)
    summ, pj = res["summary"], res["plan"]
    assert res["task_config"]["drive_steps"] == 1
    pred = pj["async"]["predicted"]
    assert 0 < pred["team"] < pred["solo"] and 0 < pred["oracle"] < pred["solo"]
    # the oracle in physics plans with the overlap calibration (skills overlapping at random phases)
    assert pj["async"]["truth"]["source"] == "overlap calibration"
    assert pj["async"]["truth"]["path"].endswith("physics_overlap_interactions.json")
    assert set(summ["predicted_saving"]) == {"team", "oracle"}
    by = pj["async"]["predicted_by_durations"]  # the simpler duration models, planned and predicted beside
    assert list(by) == ["one per action", "by origin", "by origin, in a team"] and by["by origin, in a team"] == pred
    assert by["one per action"]["solo"] != by["by origin"]["solo"]  # the first drive from home is shorter
    assert any("predicted saving within 3 %" in g for g in summ["goals"])
    team = summ["agents"]["team"]
    assert team["all_sorted_correctly"] == 2 and team["time_mean"] < summ["agents"]["solo"]["time_mean"]
    assert "Asynchronous timing" in (tmp_path / "summary.md").read_text()


def test_main_job_with_async_timing_in_the_discrete_world(tmp_path):
    from solvers import experiments
    from sortenv.task import TaskConfig

    res = experiments.run(experiments.Settings(n_balls=4, trials=3, learning_episodes=50, max_active_episodes=50,
                                               timing="async", beside="off", progress=False, out=str(tmp_path)),
                          log=lambda *a: None)
    pred, per = res["plan"]["async"]["predicted"], res["summary"]["agents"]
    assert res["plan"]["async"]["truth"] == {"source": "model"}  # the discrete world is its model
    assert TaskConfig.from_dict(res["task_config"]).drive_steps == 1
    assert per["team"]["all_sorted_correctly"] == 3 and per["team"]["time_mean"] < per["solo"]["time_mean"]
    # the model's expected time of the expert alone is what its runs take on average (4 balls, 3 runs: loose)
    assert abs(pred["solo"] - per["solo"]["time_mean"]) / pred["solo"] < 0.25
    with pytest.raises(ValueError, match="--replan-every is not available with --timing async"):
        experiments.Settings(timing="async", replan_every=1)
    with pytest.raises(ValueError, match="--timing='later' is invalid"):
        experiments.Settings(timing="later")
