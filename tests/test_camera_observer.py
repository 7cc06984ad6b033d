"""The camera observer: color classes against MuJoCo's own segmentation, readings against the physics truth."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from sortenv import mujoco_team_v0  # noqa: E402
from sortenv.mujoco.camera import (  # noqa: E402
    CameraObserver,
    confusion,
    enclosing_center,
    explain,
    noise_rates,
    watch_episode,
)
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


def _random_policy(env, seed):
    rng = np.random.default_rng(seed)
    return lambda a, o: int(rng.choice(np.flatnonzero(o["action_mask"])))


def _team_policy(env):
    return lambda a, o: team_sort_policy(env.task, o["task"], yield_to_other=a == "learner")


def test_readings_follow_the_physics_on_a_team_sort_and_on_random_play():
    env, cam = _observer(width=320, height=240)
    frames = watch_episode(env, cam, seed=0, max_steps=30, policy=_team_policy(env))
    assert len(frames) == 30
    frames += watch_episode(env, cam, seed=1, max_steps=30, policy=_random_policy(env, 1))
    assert len(frames) == 60
    for field, radix, least in (("location", 4, 0.98), ("arm", 2, 0.98), ("held", 3, 0.98), ("left", 7, 0.98),
                                ("last_action", env.task.n_actions, 0.9)):
        M = confusion(frames, field, radix)
        assert M.sum() >= 50 and np.trace(M) / M.sum() >= least, (field, M)
    rates = noise_rates(frames)
    assert 0.0 <= rates["p_state"] <= 0.1 and 0.0 <= rates["p_action"] <= 0.1, rates
    cam.close()


def test_same_seed_same_readings():
    env, cam = _observer(width=160, height=120)
    runs = [watch_episode(env, cam, seed=3, max_steps=12, policy=_random_policy(env, 3)) for _ in range(2)]
    assert runs[0] == runs[1] and len(runs[0]) == 12
    cam.close()


def test_a_robot_behind_the_head_camera_is_read_by_the_cameras_beside_it():
    """The learner turned with its back to the expert: its head camera alone sees no marker of the expert (the
    reading keeps what it had, and says so), the mast's three cameras read it where it is."""
    env = mujoco_team_v0.parallel_env()
    env.reset(seed=0)
    sim = env.sim
    try:
        heads = {k: CameraObserver(sim, width=160, height=120, cameras=c)
                 for k, c in (("head", ("head",)), ("all", ("head", "head_left", "head_right")))}
    except Exception as exc:
        pytest.skip(f"no headless GL backend: {exc}")
    for cam in heads.values():
        cam.reset()
    t = sim.task
    while sim._states["expert"][0] != t.TABLE:  # the expert drives to the table, the learner waits at home
        env.step({"expert": t.GOTO_TABLE, "learner": t.NOOP})
    yaw = sim.model.joint("learner/base_yaw")
    sim.data.qpos[yaw.qposadr[0]] += 5 * math.pi / 6  # the learner turns its back to the table and the expert
    mujoco.mj_forward(sim.model, sim.data)
    r = {k: cam.read() for k, cam in heads.items()}
    assert not r["head"].seen["base"] and r["head"].location == t.HOME  # hidden: the last reading, flagged
    assert r["all"].seen["base"] and r["all"].location == t.TABLE and r["all"].arm == RETRACTED
    for cam in heads.values():
        cam.close()
    with pytest.raises(ValueError, match="cameras=.*is invalid"):
        CameraObserver(sim, cameras=("head", "nowhere"))
    with pytest.raises(ValueError, match="cameras=.*is invalid"):
        CameraObserver(sim, cameras="head")


def test_a_ball_let_go_between_open_fingers_is_not_held():
    """At the table the expert closes on a ball, then drops it in place (the arm out): the ball stays under the
    open hand, but the camera reads the fingers and says nothing is held, as the physics does; the last action
    is the skill finished, once the camera sees it end."""
    env, cam = _observer(width=320, height=240)
    sim, t = env.sim, env.task
    env.reset(seed=0)
    cam.reset()
    got = []
    for a in (t.GOTO_TABLE, t.EXTEND, t.CLOSE, t.DROP):
        env.step({"expert": a, "learner": t.NOOP})
        while sim.runners["expert"].busy:
            env.step({"expert": t.NOOP, "learner": t.NOOP})
            cam.read()
        r = cam.read()
        st = sim._states["expert"]
        got.append((int(st[2]), r.held, sim.last_action["expert"], r.last_action))
    (_, _, _, la_drive), _, (held_t, held_r, _, _), (drop_t, drop_r, la_t, la_r) = got
    assert la_drive == t.GOTO_TABLE
    assert held_t != t.NOTHING and held_r == held_t  # closed on it: held, its color
    assert drop_t == t.NOTHING and drop_r == t.NOTHING and la_t == la_r == t.DROP
    cam.close()


def test_enclosing_center_is_the_middle_of_a_partly_seen_disc():
    rng = np.random.default_rng(0)
    ang, rad = rng.uniform(-2.5, 2.5, 400), 0.16 * np.sqrt(rng.uniform(0, 1, 400))
    pts = np.c_[rad * np.cos(ang), rad * np.sin(ang)] + (1.0, -2.0)  # a disc with a wedge hidden
    assert np.linalg.norm(enclosing_center(pts) - (1.0, -2.0)) < 0.01 < np.linalg.norm(pts.mean(axis=0) - (1.0, -2.0))
    with pytest.raises(ValueError, match="xy of shape"):
        enclosing_center(np.zeros((0, 2)))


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
    # a finished sort ends on the table sorted: the frame after the last skill is read too
    assert demo.terminated[0] and model.terminal[int(demo.final_states[0])] and demo.actions[-1] == t.DROP
    # so noise-aware IRL, which needs a finished episode to end on a finished task, learns from it
    from solvers.demos import DemoNoise
    from solvers.metrics import policy_divergence
    from solvers.noisy_irl import noise_aware_irl

    aware = noise_aware_irl(model, demo, DemoNoise(p_state=0.05, p_action=0.05), rng=np.random.default_rng(0))
    assert policy_divergence(model, aware.policy) <= 0.05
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


def test_the_mast_cameras_turn_120_degrees_apart_and_follow_the_head_pose():
    from sortenv.mujoco.scene import HEAD_CAMERAS, head_xyaxes

    for scene in (None, SceneConfig(head_pos=(0.0, 0.0, 1.2), head_pitch=0.5, head_fovy=90.0)):
        env = mujoco_team_v0.parallel_env(scene=scene)
        env.reset(seed=0)
        phys = env.sim.phys
        axes = {}
        for name, _ in HEAD_CAMERAS:
            pos, R, fovy = phys.camera_pose(f"learner/{name}")
            axes[name] = (pos, -R[:, 2], fovy)  # the optical axis looks along the camera's -z
        head = axes["head"]
        for name, yaw in HEAD_CAMERAS:
            pos, look, fovy = axes[name]
            assert np.allclose(pos, head[0]) and fovy == head[2] and np.isclose(look[2], head[1][2], atol=1e-3)
            turned = math.atan2(look[1], look[0]) - math.atan2(head[1][1], head[1][0])
            assert np.isclose(math.remainder(turned - yaw, 2 * math.pi), 0.0, atol=1e-3), (name, turned)
        if scene is not None:
            assert head[2] == 90.0 and np.isclose(math.asin(-head[1][2]), 0.5, atol=1e-3)
        env.close()
    assert np.allclose(head_xyaxes(math.asin(0.6), 2 * math.pi / 3), [0.866, 0.5, 0, -0.3, 0.5196, 0.8], atol=1e-3)


def test_last_action_sees_an_extend_held_out_at_a_bin_then_a_wait_then_a_pickup():
    """An extend holding a ball at a bin looks like a drop swinging out, so the camera holds it back a reading; the
    reading after it tells: the arm still out after a noop's stillness, a noop; back in the carrying pose still
    holding, a pickup (the rest of a sort: the last action at every end of the expert's skills is the physics')."""
    env, cam = _observer(width=320, height=240)
    t = env.task
    obs, _ = env.reset(seed=0)
    cam.reset()
    script = [t.GOTO_TABLE, t.EXTEND, t.CLOSE, t.PICKUP, None, t.EXTEND, t.NOOP, t.PICKUP, t.EXTEND, t.DROP]
    seen = []
    while script and env.agents:
        run = env.sim.runners["expert"]
        a = t.NOOP
        if not run.busy:
            a = script.pop(0)
            if a is None:  # to the bin of the ball it holds
                a = t.goto_bin(int(env.sim._states["expert"][2]) - 1)
        obs, *_ = env.step({"expert": a, "learner": t.NOOP})
        r = cam.read()
        if not env.sim.runners["expert"].busy:
            seen.append((env.sim.last_action["expert"], r.last_action))
    kinds = [t.action_kinds[truth] for truth, _ in seen]
    assert kinds[-6:] == ["goto_bin", "extend", "noop", "pickup", "extend", "drop"], kinds
    truth, read = zip(*seen)
    # the extends at the bin are held back one reading (a drop passes through that pose); every other end is read
    held_back = [k for k, (a, b) in enumerate(seen) if a != b]
    assert [kinds[k] for k in held_back] == ["extend", "extend"], (kinds, [t.action_kinds[b] for b in read])
    cam.close()


def test_a_robot_turning_in_place_keeps_its_ball_so_the_demonstration_reads_as_the_physics():
    """Seed 1's demonstration: as the expert turns from the table towards a bin, one frame hid the ball in its hand;
    read as let go, the balls left were off by one for the rest of the sort (a quarter of its states).  A robot seen
    turned away from its parking place's heading drives, and keeps what it holds: every state is the physics'."""
    from solvers.agents import ExpertAgent
    from solvers.demos import record_camera_demonstration
    from solvers.irl import maxent_irl
    from solvers.metrics import policy_divergence
    from sortenv.tabular import SoloModel

    env, cam = _observer(width=320, height=240)
    model = SoloModel(env.sim.config)
    demo = record_camera_demonstration(env, ExpertAgent(model), cam, seed=1)
    assert len(demo) >= 12 * 5 and np.array_equal(demo.states, demo.true_states)
    assert np.array_equal(demo.actions, demo.true_actions)
    assert policy_divergence(model, maxent_irl(model, demo).policy) == 0.0
    cam.close()
