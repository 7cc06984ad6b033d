"""More robots at one table: the crowd model (sortenv.crowd), its env, the planner (solvers.crowd), the benchmark."""

import json
import subprocess
import sys

import numpy as np
import pytest
import scipy.sparse as sp
from pettingzoo.test import parallel_api_test, parallel_seed_test

from solvers import ba_dec_mdp as bdm
from solvers.agents import ExpertAgent
from solvers.crowd import FactoredCrowd, crowd_best_response, crowd_policy, forecast, run_crowd
from sortenv import discrete_team_v0
from sortenv.crowd import CrowdModel
from sortenv.crowd_env import CrowdEnv
from sortenv.task import TaskConfig
from sortenv.team import TeamModel


def _team_to_crowd(team: TeamModel, crowd: CrowdModel) -> np.ndarray:
    """The crowd state of each two-robot state (the same fields; the lock holds both robots)."""
    f = {n: team.fields[:, i] for i, n in enumerate(team.codec.names)}
    cf = {f"{k}_{r}": f[f"{k}_{R}"] for r, R in ((0, "E"), (1, "L")) for k in ("location", "arm", "held", "transit")}
    cf |= {n: f[n] for n in f if n.startswith("left_")}
    cf |= {"lock": f["lock"], "locked": np.where(f["lock"] > 0, 3, 0)}
    return crowd.codec.encode_fields(cf)


@pytest.mark.parametrize("cfg", [TaskConfig(n_balls=5), TaskConfig(n_balls=4, hold_interactions=True, drive_steps=2),
                                 TaskConfig(n_balls=4, collision_prob=((0.5,) * 3,) * 3, major_fraction=0.6)])
def test_two_robots_are_the_two_robot_model_state_by_state(cfg):
    team, crowd = TeamModel(cfg), CrowdModel(cfg)
    idx = _team_to_crowd(team, crowd)
    assert (idx >= 0).all() and np.unique(idx).size == crowd.n_states == team.n_states
    S, A = team.n_states, team.n_actions
    perm = sp.csr_matrix((np.ones(S), (np.arange(S), idx)), shape=(S, S))  # team state -> crowd state
    for r, M in ((0, team.E_step), (1, team.L_step)):
        C = crowd.steps[r]
        rows = (np.arange(A)[:, None] * S + idx[None, :]).ravel()
        free = np.tile(~team.locked, A)  # locked rows: the team model counts down, the crowd after the steps
        assert abs(C[rows][free] - (M @ perm)[free]).max() < 1e-12
    assert np.array_equal(crowd.countdown[idx], idx[team.lock_next])
    major = (team.major_next >= 0) & ~team.terminal  # where a major collision can happen
    assert np.array_equal(crowd.major_next(3)[idx][major], idx[team.major_next[major]])
    assert np.array_equal(crowd.kind[:, idx], team.kind) and np.array_equal(crowd.action_masks[:, idx], team.action_masks)
    assert np.array_equal(crowd.interaction[idx], team.interaction) and np.array_equal(crowd.terminal[idx], team.terminal)
    # the planner: the best response to the expert and the oracle give the two-robot values in every state
    expert = ExpertAgent(team.solo)
    ej = bdm.expert_joint_policy(team, expert.policy)
    assert np.array_equal(crowd_policy(crowd, 0, expert.policy)[idx], ej)
    prior = bdm.InteractionCounts.empty(team.n_contexts)
    br = bdm.best_response(bdm.JointModel(team, cfg.weights), ej, prior)
    cb = crowd_best_response(crowd, cfg.weights, [crowd_policy(crowd, 0, expert.policy)], prior.mean())
    assert np.abs(cb.V[idx] - br.V).max() < 1e-9 and np.array_equal(cb.policy[idx], br.policy)
    orc = bdm.oracle(team)
    co = crowd_best_response(crowd, cfg.weights, [], crowd.outcome_prob)
    assert np.abs(co.V[idx] - orc.V).max() < 1e-9


@pytest.fixture(scope="module")
def three():
    cfg = TaskConfig(n_balls=4, n_robots=3)
    return cfg, CrowdModel(cfg)


def test_three_robots_rows_sum_to_one_and_balls_are_conserved(three):
    cfg, m = three
    for P in m.steps:
        assert np.allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0)
    assert m.n_robots == 3 and len(m.pairs) == 3 and m.interaction.any() and m.locked.any()
    env = CrowdEnv(cfg, model=m)
    rng = np.random.default_rng(0)
    for seed in range(5):
        _, infos = env.reset(seed=seed)
        while env.agents:
            acts = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents}
            _, _, _, _, infos = env.step(acts)
            i = infos["learner"]
            assert sum(i["balls"].values()) == 4
            by = i["collisions_by_pair"]
            assert sum(v["major"] for v in by.values()) == i["collisions_major"]
            assert sum(v["minor"] for v in by.values()) == i["collisions_minor"]
    assert env.render() is None
    img = CrowdEnv(cfg, model=m, render_mode="rgb_array")
    img.reset(seed=0)
    assert img.render().ndim == 3
    text = CrowdEnv(cfg, model=m, render_mode="ansi")
    text.reset(seed=0)
    assert "expert_1: at home" in text.render()


def test_three_robot_env_passes_pettingzoo_tests(three):
    cfg, m = three
    env = discrete_team_v0.parallel_env(cfg, model=m)
    assert env.possible_agents == ["expert_0", "expert_1", "learner"]
    parallel_api_test(env, num_cycles=300)
    parallel_seed_test(lambda: discrete_team_v0.parallel_env(cfg, model=m))
    o, _ = env.reset(seed=0)
    assert all(env.observation_space(a).contains(o[a]) for a in env.agents)
    assert o["learner"].tolist()[:3] == [0, 0, 0] and len(o["learner"]) == len(env.observation_space("learner").nvec)
    s = int(np.flatnonzero(m.locked & (m.is_locked[0] != m.is_locked[2]))[0])  # robots 0 or 2 locked, not both
    env.reset(options={"state": s})
    views = {a: env._observe(s)[a] for a in env.possible_agents}
    locked = env.views.names.index("locked")
    for k, a in enumerate(env.possible_agents):  # its own arm is bit 0, the others' follow in robot order
        order = [k] + [j for j in range(3) if j != k]
        assert views[a][locked] == sum(int(m.is_locked[r, s]) << b for b, r in enumerate(order))
        assert views[a][env.views.names.index("location")] == m.location[k, s]


def test_the_best_responses_value_is_what_the_env_returns(three):
    """The planner's model and the env agree: a policy's value under the true model (no collision cost,
    the true weights) matches the mean discounted return of env rollouts, two experts beside it."""
    cfg, m = three
    expert = ExpertAgent(cfg)
    experts = [crowd_policy(m, r, expert.policy) for r in range(2)]
    br = crowd_best_response(m, cfg.weights, experts, m.outcome_prob)
    fc = FactoredCrowd(m, cfg.weights, m.outcome_prob, experts, collision_cost=0.0, normalise=False)
    P, r = fc.policy_mdp(br.policy)
    V = np.zeros(m.n_states)
    for _ in range(5000):  # the policy's own value, by evaluation sweeps (a direct solve fills in)
        V, before = r + cfg.discount * (P @ V), V
        if np.abs(V - before).max() < 1e-10:
            break
    env = CrowdEnv(cfg, model=m, observation="index")
    pols, returns = experts + [br.policy], []
    for seed in range(1500):
        env.reset(seed=seed)
        g, k = 0.0, 0
        while env.agents:
            s = env.state_index
            _, rew, _, _, _ = env.step({a: int(p[s]) for a, p in zip(env.possible_agents, pols)})
            g += cfg.discount ** k * rew["learner"]
            k += 1
        returns.append(g)
    se = np.std(returns) / np.sqrt(len(returns))
    assert abs(np.mean(returns) - V[m.start]) < 4 * se + 1e-6, (np.mean(returns), V[m.start], se)


def test_the_forecast_is_what_the_env_runs(three):
    """The exact expectations of a crowd team (time, each pair's minor and major collisions) are the means of
    env runs, and a planner's own model forecasts what it believes (the prior believes in more collisions)."""
    cfg, m = three
    expert = ExpertAgent(cfg)
    experts = [crowd_policy(m, r, expert.policy) for r in range(2)]
    prior = bdm.InteractionCounts.empty(m.n_contexts).mean()
    pols = experts + [crowd_best_response(m, cfg.weights, experts, m.outcome_prob).policy]
    f = forecast(m, pols)
    env = CrowdEnv(cfg, model=m, observation="index")
    runs = [run_crowd(env, pols, seed=s) for s in range(1000)]
    for key, got, want in [("time", [r["time"] for r in runs], f["time"]), ("steps", [r["steps"] for r in runs], f["steps"])] + [
            (f"{p} {o}", [r["by_pair"][f"expert_{p[0]}/{'learner' if p[2] == '2' else 'expert_1'}"][o] for r in runs],
             f["by_pair"][p][o]) for p in ("0/1", "0/2", "1/2") for o in ("minor", "major")]:
        se = np.std(got) / np.sqrt(len(got))
        assert abs(np.mean(got) - want) < 4 * se + 1e-9, (key, np.mean(got), want, se)
    assert f["unfinished"] < 1e-9 and f["by_pair"]["0/1"]["major"] > 0
    assert np.isclose(sum(f["by_pair"]["0/1"]["major_by_context"]), f["by_pair"]["0/1"]["major"])
    believed = forecast(m, pols, prior)
    assert believed["by_pair"]["0/1"]["major"] > f["by_pair"]["0/1"]["major"] and believed["time"] > f["time"]
    assert forecast(m, pols, horizon=0)["time"] == 0.0


def test_the_learner_beside_two_experts_is_faster_than_they_are(three):
    cfg, m = three
    expert = ExpertAgent(cfg)
    experts = [crowd_policy(m, r, expert.policy) for r in range(2)]
    br = crowd_best_response(m, cfg.weights, experts, bdm.InteractionCounts.empty(m.n_contexts).mean())
    two = CrowdModel(cfg.replace(n_robots=2))
    env2, env3 = CrowdEnv(two.config, model=two, observation="index"), CrowdEnv(cfg, model=m, observation="index")
    alone = [run_crowd(env2, [crowd_policy(two, r, expert.policy) for r in range(2)], seed=s)["time"] for s in range(30)]
    team = [run_crowd(env3, experts + [br.policy], seed=s) for s in range(30)]
    naive = [run_crowd(env3, experts + [crowd_policy(m, 2, expert.policy)], seed=s) for s in range(30)]
    assert np.mean([t["time"] for t in team]) < np.mean(alone)

    def learner_majors(runs):
        return sum(sum(v["major"] for k, v in t["by_pair"].items() if "learner" in k) for t in runs)

    assert learner_majors(team) < learner_majors(naive) / 4  # it yields where a third expert reaches


def test_bad_crowds_say_what_is_allowed():
    with pytest.raises(ValueError, match="n_robots=1 is invalid"):
        TaskConfig(n_robots=1)
    with pytest.raises(ValueError, match="sortenv.crowd.CrowdModel"):
        TeamModel(TaskConfig(n_robots=3))
    with pytest.raises(ValueError, match="timing='async' is for two robots"):
        discrete_team_v0.parallel_env(TaskConfig(n_balls=2, n_robots=3), timing="async")
    cfg = TaskConfig(n_balls=2, n_robots=3)
    m = CrowdModel(cfg)
    with pytest.raises(ValueError, match="3 distinct non-empty names"):
        CrowdEnv(cfg, model=m, agents=("a", "b"))
    with pytest.raises(ValueError, match="plan one or two robots"):
        FactoredCrowd(m, cfg.weights, m.outcome_prob, [])
    assert "n_robots" not in TaskConfig().to_dict() and TaskConfig.from_dict(cfg.to_dict()) == cfg


def test_crowd_benchmark_runs_and_resumes(tmp_path):
    args = [sys.executable, "-m", "benchmarks.crowd", "--quick", "--trials", "3", "--out", str(tmp_path)]
    first = subprocess.run(args, capture_output=True, text=True, check=True, timeout=600)
    assert "| one expert + two learners" in first.stdout and (tmp_path / "crowd.png").is_file()
    res = json.loads((tmp_path / "results.json").read_text())
    assert set(res["summary"]["teams"]) == {"expert", "pair", "experts", "experts+learner", "experts+naive",
                                            "experts+informed", "expert+learners"}
    lines = (tmp_path / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 7 * 3  # the expert alone, the pair, the five crowd teams
    (tmp_path / "trials.jsonl").write_text("\n".join(lines[:7]) + '\n{"torn')
    again = subprocess.run(args, capture_output=True, text=True, check=True, timeout=600)
    assert again.stdout.splitlines()[0].startswith("resuming: 7 finished runs")
    rows = [ln for ln in first.stdout.splitlines() if ln.startswith("| ")]
    assert rows == [ln for ln in again.stdout.splitlines() if ln.startswith("| ")]
    bad = subprocess.run(args[:3] + ["--n-robots", "2"], capture_output=True, text=True)
    assert bad.returncode != 0 and "from 3 to" in bad.stderr


def test_crowd_attribution_is_an_option_that_keeps_the_default_runs():
    import dataclasses
    import hashlib

    from solvers.crowd_runs import ATTRIBUTION_TEAMS, CROWD_TEAMS, Settings, _crowd_teams, _key

    with pytest.raises(ValueError, match="--attribution is for the discrete world"):
        Settings(attribution=True, sim="mujoco")
    drop = ("out", "fresh", "quick", "workers", "sim", "prior", "drive_steps", "attribution")
    keep = {k: v for k, v in dataclasses.asdict(Settings()).items() if k not in drop}
    # the default's key is the one of before the option: its finished runs resume
    assert _key(Settings()) == hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]
    assert _key(Settings(attribution=True)) != _key(Settings())
    assert _crowd_teams(Settings()) == CROWD_TEAMS
    assert _crowd_teams(Settings(attribution=True)) == CROWD_TEAMS + ATTRIBUTION_TEAMS


def test_a_physics_reading_is_projected_on_the_nearest_crowd_state():
    from sortenv.mujoco.abstraction import project_crowd_state

    cfg = TaskConfig(n_balls=2, n_robots=3)
    m = CrowdModel(cfg)
    names = m.codec.names
    for s in (m.start, int(np.flatnonzero(m.locked)[0])):  # a state of the model reads as itself
        assert project_crowd_state(m, m.fields[s]) == s
    # read in physics: robots 0 and 2 locked, but robot 2's arm already retracting (not the locked configuration)
    v = dict(zip(names, [0] * len(names)))
    v |= {"location_0": 1, "arm_0": 1, "location_1": 1, "location_2": 1, "left_red": 1, "lock": 1, "locked": 5}
    f = m.codec.decode(project_crowd_state(m, [v[n] for n in names]))
    assert f["lock"] == 0 and f["locked"] == 0 and f["arm_0"] == 1 and f["left_red"] == 1
    v |= {"arm_2": 1, "held_1": 1, "left_red": 1}  # the lock holds; a hand and the table count one ball twice
    f = m.codec.decode(project_crowd_state(m, [v[n] for n in names]))
    assert f["locked"] == 5 and f["lock"] == 1 and f["held_1"] == 1 and f["left_red"] == 0
