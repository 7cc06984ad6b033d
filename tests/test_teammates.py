"""The population of teammates (solvers.teammates): registry, preferences as sorted, goals, habits."""

import numpy as np
import pytest

from solvers.agents import ExpertAgent
from solvers.teammates import (
    SPLITS,
    TEAMMATES,
    goal_states,
    habit_policy,
    sort_weights,
    teammate,
    teammates,
    wanted_bins,
)
from sortenv.discrete_solo import BallSortEnv
from sortenv.discrete_team_v0 import parallel_env
from sortenv.task import EXTENDED, Task, TaskConfig
from sortenv.team import TeamModel


def test_registry_is_documented_split_and_valid():
    assert {t.split for t in teammates()} == set(SPLITS)
    for t in teammates():
        assert t.doc and t.name == teammate(t.name).name
        cfg = t.config(TaskConfig(n_balls=4))
        assert cfg.n_balls == 4 and (wanted_bins(Task(cfg)) >= 0).any()
    assert teammate("paper").config() == TaskConfig()  # the paper's expert is the main job's
    assert {t.name for t in teammates("train") + teammates("held_out")} == set(TEAMMATES)
    with pytest.raises(ValueError, match="unknown teammate 'nobody'.*paper"):
        teammate("nobody")
    with pytest.raises(ValueError, match="split='test' is invalid"):
        teammates("test")


def test_sort_weights_any_number_of_colors():
    w = sort_weights(("red", "green", "blue"), lambda i, j, n: 10.0 if j == (i + 1) % n else -10.0)
    assert w["RedInGreen"] == w["GreenInBlue"] == w["BlueInRed"] == 10.0 and w["RedInRed"] == -10.0
    cfg = teammate("mis_sorter").config(TaskConfig(n_balls=6, colors=("red", "green", "blue")))
    assert wanted_bins(Task(cfg)).tolist() == [1, 2, 0]


def _solo_runs(name, n_balls=6, seeds=range(10)):
    cfg = teammate(name).config(TaskConfig(n_balls=n_balls))
    env, expert = BallSortEnv(cfg), ExpertAgent(cfg)
    out = []
    for s in seeds:
        obs, info = env.reset(seed=s)
        drops, done = [], False
        while not done:
            a = expert.act(obs)
            before = obs
            obs, _, term, trunc, info = env.step(a)
            if a == env.task.DROP and before[0] >= 2 and before[2] > 0:
                drops.append(int(before[2]) - 1)
            done = term or trunc
        out.append((info, drops, term))
    return env.task, out


def test_preferences_show_in_the_teammates_own_sorting():
    _, runs = _solo_runs("mis_sorter")
    assert all(np.trace(np.asarray(i["sorted_into"])) == 0 and i["sorted_wrongly"] == 6 for i, _, _ in runs)
    task, runs = _solo_runs("red_only", seeds=range(5))
    for info, _, term in runs:  # every red in the red bin, the greens left alone, the episode never "done"
        into = np.asarray(info["sorted_into"])
        assert into[0, 0] == 3 and into[:, 0].sum() == 3 and not term
    _, runs = _solo_runs("red_first")
    first = [d.index(1) > max(i for i, c in enumerate(d) if c == 0) for _, d, _ in runs if 0 in d and 1 in d]
    assert np.mean(first) >= 0.8  # reds before greens (a slip can still drop a green early)
    _, runs = _solo_runs("paper")
    assert all(np.asarray(i["sorted_into"]).trace() == 6 for i, _, _ in runs)


def test_sorted_into_agrees_with_the_counts_in_the_team_env(rng):
    env = parallel_env(TaskConfig(n_balls=6))
    obs, infos = env.reset(seed=1)
    while env.agents:
        acts = {a: int(rng.choice(np.flatnonzero(infos[a]["action_mask"]))) for a in env.agents}
        obs, _, _, _, infos = env.step(acts)
        i = infos["expert"]
        into = np.asarray(i["sorted_into"])
        assert into.trace() == i["sorted_correctly"] and into.sum() == i["balls"]["bins"]


def test_goal_states_and_the_arm_out_habit():
    team = TeamModel(TaskConfig(n_balls=4))
    names = team.codec.names
    held = team.fields[:, [names.index("held_E"), names.index("held_L")]]
    g = goal_states(team.task, team.left, held)
    assert np.array_equal(g, (team.left.sum(axis=1) == 0) & (held == 0).all(axis=1))  # wants every ball: table and hands empty
    red_only = teammate("red_only").config(TaskConfig(n_balls=4))
    g2 = goal_states(Task(red_only), team.left, held)
    assert np.array_equal(g2, (team.left[:, 0] == 0) & (held != 1).all(axis=1))
    from solvers.ba_dec_mdp import expert_joint_policy

    pi = expert_joint_policy(team, ExpertAgent(team.config).policy)
    habit = habit_policy(team, "arm_out", pi)
    changed = habit != pi
    f = {n: team.fields[:, names.index(n)] for n in ("arm_E", "held_E", "arm_L")}
    assert changed.any() and team.interaction[changed].all() and (f["arm_L"][changed] == EXTENDED).all()
    assert (f["held_E"][changed] == 0).all() and np.isin(habit[changed], [team.task.EXTEND, team.task.NOOP]).all()
    assert np.array_equal(habit_policy(team, None, pi), pi)
    with pytest.raises(ValueError, match="habit='dance' is invalid"):
        habit_policy(team, "dance", pi)


def test_a_teammates_preferences_carry_into_the_mujoco_world():
    from solvers.worlds import MujocoWorld

    default = MujocoWorld().task_config()
    assert default.weights == TaskConfig().weights  # the main job's physics config is unchanged
    for name in ("mis_sorter", "red_only"):
        cfg = teammate(name).config()
        tc = MujocoWorld(cfg).task_config()
        assert tc.weights == cfg.weights and tc.replace(weights=default.weights) == default  # only the weights differ
