"""The task definition: validated configuration, names and indices."""

import json

import numpy as np
import pytest

from sortenv.task import ActionDurations, Task, TaskConfig, feature_names


def test_defaults_follow_the_paper():
    task = Task()
    assert task.counts == (6, 6)
    assert task.actions == ("goto_table", "goto_bin_red", "goto_bin_green", "extend", "close",
                            "pickup", "drop", "noop")
    assert task.features == ("RedInRed", "GreenInGreen", "RedInGreen", "GreenInRed", "ActionPenalty")
    assert task.config.success_prob == 0.9
    # slips: intended with p, the rest uniform over the other seven; noop never slips
    assert np.allclose(task.slip.sum(axis=1), 1.0)
    assert task.slip[0, 0] == pytest.approx(0.9)
    assert task.slip[0, 1] == pytest.approx(0.1 / 7)
    assert task.slip[task.NOOP, task.NOOP] == 1.0


def test_three_colors_extend_actions_and_features():
    task = Task(TaskConfig(n_balls=10, colors=("red", "green", "blue")))
    assert task.counts == (4, 3, 3)
    assert task.n_actions == 9 and task.actions[3] == "goto_bin_blue"
    assert len(task.features) == 3 * 3 + 1
    assert task.features[task.sort_feature[2, 0]] == "BlueInRed"


@pytest.mark.parametrize("field, value, needle", [
    ("n_balls", 0, "n_balls=0"),
    ("n_balls", 2.5, "n_balls=2.5"),
    ("colors", ("red",), "at least two"),
    ("colors", ("red", "red"), "distinct"),
    ("mix", (1.0,), "one per color"),
    ("mix", (1.0, -1.0), "non-negative"),
    ("success_prob", 1.5, "(0, 1]"),
    ("success_prob", 0.0, "(0, 1]"),
    ("discount", 1.0, "open interval"),
    ("max_steps", 0, "positive integer"),
    ("weights", (1.0, 2.0), "5 finite numbers"),
    ("weights", {"RedInRed": 1.0}, "missing"),
    ("weights", (np.nan, 0, 0, 0, 0), "finite"),
    ("collision_prob", ((0.5,),), "4x4"),
    ("collision_prob", ((0.5, 0.5), (0.5, 0.5)), "3x3"),
    ("major_fraction", 2.0, "[0, 1]"),
    ("lock_steps", 0, "1 to 100"),
])
def test_invalid_config_names_field_value_and_allowed(field, value, needle):
    with pytest.raises(ValueError) as err:
        TaskConfig(**{field: value})
    msg = str(err.value)
    assert f"TaskConfig.{field}=" in msg and needle in msg


def test_invalid_duration_is_named():
    with pytest.raises(ValueError, match=r"ActionDurations.extend=-1.*> 0"):
        ActionDurations(extend=-1)


def test_durations_by_origin_and_in_a_team_are_validated_and_read_by_location():
    d = ActionDurations(goto_table=4.4, by_origin=[("goto_table", "home", 2.3), ["goto_table", "bin_red", 4.6]])
    assert d.by_origin == (("goto_table", "bin_red", 4.6), ("goto_table", "home", 2.3))  # sorted tuples: hashable
    cfg = TaskConfig(durations=d, team_durations=ActionDurations(extend=0.4))
    t = Task(cfg)
    assert t.durations[t.GOTO_TABLE] == 4.4  # the synchronous model's: the mean
    assert t.durations_from[t.GOTO_TABLE].tolist() == [2.3, 4.4, 4.6, 4.4]  # home, table, bin_red, bin_green
    assert t.durations_from[t.EXTEND].tolist() == [2.0] * 4
    assert t.team_durations_from[t.EXTEND].tolist() == [0.4] * 4 and t.team_durations_from[t.GOTO_TABLE].tolist() == [2.0] * 4
    assert (Task(TaskConfig()).team_durations_from == Task(TaskConfig()).durations_from).all()  # None: as alone
    back = TaskConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg and hash(back) == hash(cfg)
    with pytest.raises(ValueError, match="by_origin entry .*kind one of"):
        ActionDurations(by_origin=[("fly", "home", 1.0)])
    with pytest.raises(ValueError, match="by_origin entry .*seconds > 0"):
        ActionDurations(by_origin=[("extend", "table", 0.0)])
    with pytest.raises(ValueError, match="gives \\('extend', 'table'\\) twice"):
        ActionDurations(by_origin=[("extend", "table", 1.0), ("extend", "table", 2.0)])
    with pytest.raises(ValueError, match="TaskConfig.durations=.*'bin_blue'.*not one of"):
        TaskConfig(durations=ActionDurations(by_origin=[("extend", "bin_blue", 1.0)]))
    with pytest.raises(ValueError, match="TaskConfig.team_durations=.*None or an ActionDurations"):
        TaskConfig(team_durations={"extend": 1.0})
    with pytest.raises(ValueError, match="unknown ActionDurations fields \\['fly'\\] in team_durations"):
        TaskConfig.from_dict({"team_durations": {"fly": 1.0}})


def test_weights_by_name_and_round_trip_through_json():
    cfg = TaskConfig(weights={"RedInRed": -10, "GreenInGreen": 10, "RedInGreen": 10, "GreenInRed": -10,
                              "ActionPenalty": -1}, mix=(2, 1), n_balls=9)
    assert cfg.weights == (-10.0, 10.0, 10.0, -10.0, -1.0)
    assert cfg.counts == (6, 3)
    back = TaskConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    with pytest.raises(ValueError, match="unknown TaskConfig fields"):
        TaskConfig.from_dict({"n_balls": 4, "balls": 3})


def test_feature_names_general():
    assert feature_names(("a", "b", "c"))[:3] == ("AInA", "BInB", "CInC")
    assert feature_names(("a", "b", "c"))[-1] == "ActionPenalty"


@pytest.mark.parametrize("bad", [8, -1, 1.5, float("nan"), "go", None, True, np.array([1, 2])])
def test_check_action_rejects_with_allowed_list(bad):
    with pytest.raises(ValueError, match=r"agent 'x'.*allowed: 0=goto_table"):
        Task().check_action(bad, "agent 'x'")


def test_check_action_accepts_numpy_ints():
    assert Task().check_action(np.int64(3)) == 3
    assert Task().check_action(np.array(4)) == 4


def test_success_probability_per_action_kind():
    from sortenv.task import Task

    per = {"goto_table": 1.0, "goto_bin": 0.8, "extend": 0.97, "close": 1.0, "pickup": 0.9, "drop": 1.0}
    cfg = TaskConfig(success_prob=per)
    assert dict(cfg.success_prob) == per and cfg.success_of("extend") == 0.97 and cfg.success_of("noop") == 1.0
    assert TaskConfig.from_dict(cfg.to_dict()) == cfg and cfg.to_dict()["success_prob"] == per
    t = Task(cfg)
    np.testing.assert_allclose(t.slip.sum(axis=1), 1.0)
    for a, kind in enumerate(t.action_kinds):
        assert t.slip[a, a] == pytest.approx(cfg.success_of(kind))
    assert t.slip[t.goto_bin(1), t.EXTEND] == pytest.approx(0.2 / (t.n_actions - 1))
    with pytest.raises(ValueError, match="one for each action kind"):
        TaskConfig(success_prob={"extend": 0.9})
    with pytest.raises(ValueError, match="success_prob"):
        TaskConfig(success_prob=dict(per, drop=0.0))


def test_a_table_of_reaching_pairs_keeps_the_default_holds():
    reach = ((0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (0.7, 0.8, 0.9))
    cp = np.asarray(TaskConfig(collision_prob=reach).collision_prob)
    assert cp.shape == (4, 4)
    np.testing.assert_allclose(cp[:3, :3], reach)
    np.testing.assert_allclose(cp[3], np.asarray(TaskConfig().collision_prob)[3])
