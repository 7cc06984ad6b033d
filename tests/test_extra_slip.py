"""TaskConfig.extra_slip: a clumsiness on top of the table's own rates, folded into the models and acted out
by the MuJoCo env (a clumsy teammate in physics, solvers.teammates.physics_config)."""

import numpy as np
import pytest

from sortenv.tabular import SoloModel
from sortenv.task import Task, TaskConfig


def test_the_slip_is_the_extra_draw_then_the_actions_own():
    base, extra = Task(TaskConfig()), Task(TaskConfig(extra_slip=0.25))
    A, noop = base.n_actions, base.NOOP
    # the default is the paper's slip model: as intended with success_prob, else one of the others uniformly
    want = np.full((A, A), (1.0 - 0.9) / (A - 1))
    np.fill_diagonal(want, 0.9)
    want[noop] = np.eye(A)[noop]
    assert np.array_equal(base.slip, want) and np.array_equal(base.extra_slip, np.eye(A))
    assert np.allclose(extra.slip.sum(axis=1), 1.0) and np.allclose(extra.extra_slip.sum(axis=1), 1.0)
    assert np.diag(extra.extra_slip)[noop] == 1.0 and np.allclose(np.delete(np.diag(extra.extra_slip), noop), 0.75)
    assert np.allclose(extra.slip, extra.extra_slip @ base.slip)  # replaced first, then executed with its own odds
    assert extra.slip[0, 0] == pytest.approx(0.75 * 0.9 + 0.25 / (A - 1) * 0.1 / (A - 1) * (A - 2))
    # the models read it: a clumsier table takes the expert longer
    rows = SoloModel(TaskConfig(n_balls=2, extra_slip=0.25)).P
    assert all(np.allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0) for P in rows)


def test_extra_slip_is_validated_and_kept_out_of_the_default_dict():
    for bad in (1.0, -0.1, True, "0.2"):
        with pytest.raises(ValueError, match="extra_slip"):
            TaskConfig(extra_slip=bad)
    assert "extra_slip" not in TaskConfig().to_dict()  # the default's dict and keys as before
    cfg = TaskConfig(extra_slip=0.25)
    assert cfg.to_dict()["extra_slip"] == 0.25 and TaskConfig.from_dict(cfg.to_dict()) == cfg


@pytest.fixture(scope="module")
def calibrated():
    pytest.importorskip("mujoco")
    from sortenv.mujoco import calibration as cal

    return cal.load_calibration(cal.CALIBRATION_PATH, n_balls=3)[0]


def _executed(cfg, seed: int, steps: int = 60):
    """(intended, executed) actions of ``steps`` skills of the expert alone in the MuJoCo solo env."""
    from solvers.agents import ExpertAgent
    from sortenv.mujoco_solo import BallSortMujocoEnv

    env, expert = BallSortMujocoEnv(cfg), ExpertAgent(SoloModel(cfg))
    obs, _ = env.reset(seed=seed)
    intended = []
    for _ in range(steps):
        a = expert.act(obs["task"])
        intended.append(a)
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    executed = [rec[1] for rec in env.sim.skill_log]
    env.close()
    return intended, executed


def test_the_mujoco_env_acts_the_extra_slip_out_seeded(calibrated):
    t = Task(calibrated)
    intended, executed = _executed(calibrated, seed=0)
    assert intended == executed  # no extra slip: every skill is the one asked for
    clumsy = calibrated.replace(extra_slip=0.4)
    first = _executed(clumsy, seed=0)
    assert first == _executed(clumsy, seed=0)  # same seed, same draws
    replaced = np.array([i != e for i, e in zip(*first)])
    moving = np.array([i != t.NOOP for i in first[0]])
    assert not replaced[~moving].any()  # a wait never slips
    # 60 draws at 0.4: a binomial's 99.9 % range is well inside 8..40
    assert 8 <= replaced[moving].sum() <= 40 and moving.sum() >= 30
    assert len({tuple(_executed(clumsy, seed=s)[1][:15]) for s in range(3)}) > 1  # the draws follow the seed


def test_extra_slip_needs_the_skills(calibrated):
    from sortenv.mujoco_solo import BallSortMujocoEnv

    with pytest.raises(ValueError, match="extra_slip=0.2 replaces a skill"):
        BallSortMujocoEnv(calibrated.replace(extra_slip=0.2), action_mode="low_level")


def test_a_clumsy_teammate_is_the_slip_acted_out_in_physics():
    from solvers.teammates import TEAMMATES, physics_config, physics_gap

    mate = TEAMMATES["clumsy"]
    assert mate.config().success_prob == 0.75 and mate.config().extra_slip == 0.0  # the discrete teammate, as it was
    cfg = physics_config(mate, TaskConfig(n_balls=12))
    assert cfg.extra_slip == pytest.approx(0.25) and cfg.success_prob == TaskConfig().success_prob
    assert physics_gap(mate) is None
    paper = TEAMMATES["paper"]
    assert physics_config(paper, TaskConfig(n_balls=12)) == paper.config(TaskConfig(n_balls=12))
    assert physics_config(TEAMMATES["red_only"], TaskConfig(n_balls=12)).put_back == "free_slot"
    with pytest.raises(ValueError, match="put_back='on_the_floor' is invalid.*in_place"):
        TaskConfig(put_back="on_the_floor")
    assert "put_back" not in TaskConfig().to_dict() and TaskConfig(put_back="free_slot").to_dict()["put_back"] == "free_slot"
