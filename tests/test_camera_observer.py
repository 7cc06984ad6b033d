"""The camera observer: color classes against MuJoCo's own segmentation, readings against the physics truth."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from sortenv import mujoco_team_v0  # noqa: E402
from sortenv.mujoco.camera import CameraObserver, confusion, explain, noise_rates, watch_episode  # noqa: E402
from sortenv.mujoco.scene import SceneConfig  # noqa: E402
from sortenv.mujoco.scripted import team_sort_policy  # noqa: E402
from sortenv.task import EXTENDED, RETRACTED, Task  # noqa: E402


def _observer(scene=None, **kw):
    env = mujoco_team_v0.parallel_env(scene=scene)
    try:
        cam = CameraObserver(env.sim, **kw)
    except Exception as exc:  # no GL context can be created here
        pytest.skip(f"no headless GL backend ({os.environ.get('MUJOCO_GL')}): {type(exc).__name__}: {exc}")
    return env, cam


def _ball_misclassification(scene) -> tuple[float, int]:
    """Share of the ball pixels of the learner's head frame whose color class is another ball color than the
    ball's own (the truth from MuJoCo's segmentation render), and how many ball pixels got a ball class."""
    env, cam = _observer(scene, width=320, height=240)
    env.reset(seed=0)
    sim = env.sim
    rgb, _ = cam.cam.frame(sim.data)
    labels = cam.palette.classify(rgb)
    with mujoco.Renderer(sim.model, 240, 320) as r:
        r.enable_segmentation_rendering()
        r.update_scene(sim.data, camera="learner/head")
        seg = r.render()[..., 0]
    color_of_geom = np.full(sim.model.ngeom + 1, -1)
    for i in range(sim.phys.n_balls):
        color_of_geom[sim.model.geom(f"ball_{i}_{sim.task.colors[sim.phys.ball_color[i]]}").id] = sim.phys.ball_color[i]
    truth = np.where(seg >= 0, color_of_geom[np.clip(seg, 0, None)], -1)
    ball = (truth >= 0) & (labels >= 0) & (labels < sim.task.n_colors)
    cam.close()
    return float(np.mean(labels[ball] != truth[ball])), int(ball.sum())


def test_misclassification_near_zero_by_default_and_grows_with_close_colors():
    base, n = _ball_misclassification(None)
    close, n_close = _ball_misclassification(SceneConfig(ball_rgb=((220, 40, 40), (210, 50, 45))))
    assert n > 50 and n_close > 50, "the head camera should see the balls on the table"
    assert base <= 0.01, f"default scene: {base:.3f} of the ball pixels read as the other color"
    assert close >= 0.03 and close > 5 * base, (base, close)


def test_readings_follow_the_physics_on_a_team_sort():
    env, cam = _observer(width=320, height=240)
    frames = watch_episode(env, cam, seed=0, max_steps=30,
                           policy=lambda a, o: team_sort_policy(env.task, o["task"], yield_to_other=a == "learner"))
    assert len(frames) == 30
    for field, radix, least in (("location", 4, 0.9), ("arm", 2, 0.8), ("held", 3, 0.85), ("left", 7, 0.8)):
        M = confusion(frames, field, radix)
        assert M.sum() >= 30 and np.trace(M) / M.sum() >= least, (field, M)
    rates = noise_rates(frames)
    assert 0.0 <= rates["p_state"] <= 1.0 and 0.0 <= rates["p_action"] <= 1.0
    cam.close()


def test_last_action_is_the_change_the_rules_explain():
    t = Task()
    assert explain(t, (t.HOME, RETRACTED, t.NOTHING), (t.TABLE, RETRACTED, t.NOTHING)) == t.GOTO_TABLE
    assert explain(t, (t.TABLE, RETRACTED, 1), (t.bin_location(1), RETRACTED, 1)) == t.goto_bin(1)
    assert explain(t, (t.TABLE, RETRACTED, t.NOTHING), (t.TABLE, EXTENDED, t.NOTHING)) == t.EXTEND
    assert explain(t, (t.TABLE, EXTENDED, t.NOTHING), (t.TABLE, EXTENDED, 2)) == t.CLOSE
    assert explain(t, (t.TABLE, EXTENDED, 2), (t.TABLE, RETRACTED, 2)) == t.PICKUP
    assert explain(t, (t.bin_location(0), EXTENDED, 1), (t.bin_location(0), EXTENDED, t.NOTHING)) == t.DROP
    assert explain(t, (t.TABLE, EXTENDED, 2), (t.TABLE, EXTENDED, 2)) == t.NOOP


def test_bad_use_says_what_is_wrong():
    env, cam = _observer(width=160, height=120)
    with pytest.raises(RuntimeError, match="before reset"):
        cam.read()
    with pytest.raises(ValueError, match="watcher"):
        CameraObserver(env.sim, watcher="nobody")
    with pytest.raises(ValueError, match="camera frame"):
        CameraObserver(env.sim, width=10_000, height=120)
    cam.close()


def test_a_camera_demonstration_is_a_valid_demonstration_close_to_the_truth():
    from solvers.agents import ExpertAgent
    from solvers.demos import record_camera_demonstration
    from sortenv.tabular import SoloModel
    from sortenv.task import TaskConfig

    env = mujoco_team_v0.parallel_env(config=TaskConfig(n_balls=4))
    try:
        cam = CameraObserver(env.sim, width=320, height=240)
    except Exception as exc:
        pytest.skip(f"no headless GL backend: {exc}")
    model = SoloModel(env.sim.config)
    demo = record_camera_demonstration(env, ExpertAgent(model), cam, seed=0)
    assert demo.n_episodes == 1 and len(demo) >= 4 * 5  # at least five steps per ball seen
    assert np.mean(demo.states == demo.true_states) >= 0.75 and np.mean(demo.actions == demo.true_actions) >= 0.6
    t = model.task
    assert demo.actions[0] == t.GOTO_TABLE and demo.true_actions[0] == t.GOTO_TABLE
    cam.close()


def test_the_team_env_with_the_camera_observer_changes_only_what_the_learner_reads():
    envs = {}
    for kind in ("physics", "camera"):
        envs[kind] = env = mujoco_team_v0.parallel_env(observer=kind)
        try:
            env.reset(seed=0)
        except Exception as exc:
            pytest.skip(f"no headless GL backend: {exc}")
    obs = {k: e.reset(seed=0)[0] for k, e in envs.items()}
    fields = envs["camera"].sim.task_fields
    seen = [i for i, f in enumerate(fields) if f.startswith(("other_location", "other_arm", "other_held", "left_"))]
    same = []
    for _ in range(25):
        acts = {a: team_sort_policy(envs["physics"].task, obs["physics"][a]["task"], yield_to_other=a == "learner")
                for a in envs["physics"].agents}
        out = {k: e.step(acts) for k, e in envs.items()}
        obs = {k: o[0] for k, o in out.items()}
        if not envs["physics"].agents:
            break
        p, c = obs["physics"], obs["camera"]
        assert np.array_equal(envs["physics"].sim.data.qpos, envs["camera"].sim.data.qpos)  # physics untouched
        assert np.array_equal(p["expert"]["task"], c["expert"]["task"])
        rest = [i for i in range(len(fields)) if i not in seen]
        assert np.array_equal(p["learner"]["task"][rest], c["learner"]["task"][rest])
        r = envs["camera"].sim.camera_reading()
        assert c["learner"]["task"][fields.index("other_arm")] == r.arm
        assert out["camera"][4]["learner"]["other_last_action"] == r.last_action
        same.append(np.array_equal(p["learner"]["task"][seen], c["learner"]["task"][seen]))
    assert np.mean(same) >= 0.7, same
    for e in envs.values():
        e.close()
    with pytest.raises(ValueError, match="observer"):
        mujoco_team_v0.parallel_env(observer="telepathy")


def test_the_mujoco_world_watches_through_the_camera_with_observer_camera():
    from solvers.agents import ExpertAgent
    from solvers.experiments import Settings
    from solvers.worlds import MujocoWorld
    from sortenv.tabular import SoloModel
    from sortenv.task import TaskConfig

    world = MujocoWorld(TaskConfig(n_balls=3), observer="camera", workers=1)
    solo = SoloModel(world.task_config())
    demo = world.demonstration(solo, ExpertAgent(solo), seed=0, noise=None, rng=np.random.default_rng(0))
    assert len(demo) > 5 and demo.true_states.shape == demo.states.shape  # what it saw, beside the physics truth
    with pytest.raises(ValueError, match="camera observer makes its own errors"):
        world.demonstration(solo, ExpertAgent(solo), seed=0, noise=object(), rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="observer='sonar' is invalid"):
        MujocoWorld(observer="sonar")
    with pytest.raises(ValueError, match="--observer camera is a setting of the MuJoCo world"):
        Settings(observer="camera")
    assert world._spec(None)["observer"] == "camera"  # the team runs' envs read through the camera too
