"""Calibration of the camera observer: each field's confusion against the physics truth, and its noise model.

    python -m benchmarks.camera_observer              # default scene and close ball colors
    python -m benchmarks.camera_observer --quick      # smoke run
    python -m benchmarks.camera_observer --episodes 110 --max-steps 120 --workers 2   # >= 10,000 frames a scene

The learner's mast cameras (:class:`sortenv.mujoco.camera.CameraObserver`: ``head``, ``head_left``,
``head_right``, RGB-D, ``--width`` x ``--height`` each) read the expert after every step of two-robot
skills-mode episodes, half of them the scripted team sort and half random legal play (so every location,
arm state and held color comes up), and each reading is compared with the physics truth (the noise-free
observer's reading of the expert, and its last *finished* skill, ``sim.last_action``).  Per field: accuracy
and the confusion matrix ``M[truth, read]``; also the per-frame pixel count of the balls left (``counted``,
before the observer tracks takes and returns), and where the last action differs, whether the camera is a
frame late (it has not yet seen the skill end), a frame early, or otherwise wrong.
The same on a scene whose two ball colors are close (``--close-rgb``): misclassification should grow.
The noise model of the default scene's readings (``p_state``: a frame's robot state misread;
``p_action``: its last action misread) is :class:`solvers.demos.DemoNoise`'s, what
``solvers.noisy_irl.noise_aware_irl`` takes.

Episodes run in ``--workers`` processes (``--chunk`` episodes per task, each building its env and cameras
once); every reading is kept (the observer tracks the balls and the last action from reading to reading,
so none is skipped).  The results record the wall time and the load average at the start and the end.

Then MaxEnt IRL from camera-observed demonstrations (``--irl-seeds``: the expert sorts alone while the
learner watches from home; :func:`solvers.demos.record_camera_demonstration` segments the readings into
steps) and the learned policy's divergence from the expert's.

Goals (issue 18): per-field accuracy >= 99 % on the default scene over 10,000 frames; 0 % divergence.
Resumable: each finished episode is a line of ``<out>/episodes.jsonl`` (``--fresh`` starts over; the
workers and chunk size may change between runs); writes ``<out>/camera_observer.json`` atomically.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from benchmarks._common import goal, goal_lines, parse_settings, settings_key, table, versions, write_json_atomic

COMMAND = "python -m benchmarks.camera_observer"


@dataclasses.dataclass(frozen=True)
class Settings:
    """Camera observer calibration (see the module docstring)."""

    episodes: int = 20
    """Episodes per scene (half scripted team sorts, half random legal play)."""
    max_steps: int = 120
    """Env steps per episode at most (one reading each)."""
    width: int = 320
    """Camera frame width in pixels."""
    height: int = 240
    """Camera frame height in pixels."""
    close_rgb: str = "220,40,40;210,50,45"
    """Ball colors of the close-color scene, r,g,b;r,g,b ('' skips that scene)."""
    n_balls: int = 12
    """Balls on the table."""
    irl_seeds: int = 3
    """Camera-observed demonstrations (the expert sorting alone, the learner watching from home) learned from by
    MaxEnt IRL, one per seed (0 skips)."""
    seed: int = 0
    """First episode seed."""
    workers: int = 1
    """Worker processes the episodes are split over (each renders its own frames; 1: in this process)."""
    chunk: int = 5
    """Episodes per worker task (each task builds its env and cameras once)."""
    fresh: bool = False
    """Start over instead of resuming finished episodes."""
    quick: bool = False
    """Smoke run: 2 episodes of 6 steps, 160x120."""
    out: str = "results/camera_observer"
    """Output folder."""


def _scenes(s: Settings) -> dict:
    from sortenv.mujoco.scene import SceneConfig

    out = {"default": None}
    if s.close_rgb:
        try:
            rgb = tuple(tuple(int(v) for v in c.split(",")) for c in s.close_rgb.split(";"))
        except ValueError:
            raise ValueError(f"--close-rgb={s.close_rgb!r} is invalid: r,g,b;r,g,b (0-255 integers)") from None
        out["close colors"] = SceneConfig(ball_rgb=rgb)
    return out


def _loadavg() -> list[float] | None:
    try:
        return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return None


def _chunk_task(task: tuple) -> list[dict]:
    """:func:`_chunk` of one ``(settings, scene, seeds)`` task (a worker process's)."""
    return _chunk(*task)


def _chunk(s: Settings, name: str, seeds: list[int]) -> list[dict]:
    """Episodes ``seeds`` of scene ``name``, in one env and one camera observer (a worker's task)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sortenv import mujoco_team_v0
    from sortenv.mujoco.camera import CameraObserver
    from sortenv.task import TaskConfig

    env = mujoco_team_v0.parallel_env(config=TaskConfig(n_balls=s.n_balls), scene=_scenes(s)[name])
    cam = CameraObserver(env.sim, width=s.width, height=s.height)
    try:
        return [{"scene": name, "seed": seed, "frames": _episode(s, env, cam, seed)} for seed in seeds]
    finally:
        cam.close()
        env.close()


def _episode(s: Settings, env, cam, seed: int) -> list[dict]:
    from sortenv.mujoco.camera import watch_episode
    from sortenv.mujoco.scripted import team_sort_policy

    rng = np.random.default_rng(seed)
    if seed % 2 == 0:
        def policy(a, o):
            return team_sort_policy(env.task, o["task"], yield_to_other=a == "learner")
    else:
        def policy(a, o):
            return int(rng.choice(np.flatnonzero(o["action_mask"])))
    return watch_episode(env, cam, seed=seed, policy=policy, max_steps=s.max_steps)


def _action_timing(episodes: list[list[dict]]) -> dict:
    """Where the camera's last action differs from the physics' (its last *finished* skill): ``late``, the
    physics' action of the frame before (the camera has not yet seen the skill end), ``early``, that of the frame
    after (it took the skill's effect for its end), else ``other``; over frames where the physics has one."""
    out = {"frames": 0, "late": 0, "early": 0, "other": 0}
    for frames in episodes:
        for k, f in enumerate(frames):
            t, r = f["truth"]["last_action"], f["read"]["last_action"]
            if t is None:
                continue
            out["frames"] += 1
            if r == t:
                continue
            before = frames[k - 1]["truth"]["last_action"] if k else None
            after = frames[k + 1]["truth"]["last_action"] if k + 1 < len(frames) else None
            out["late" if r == before else "early" if r == after else "other"] += 1
    return out


def _scene_summary(frames: list[dict], task, episodes: list[list[dict]] | None = None) -> dict:
    from sortenv.mujoco.camera import confusion, noise_rates

    C = task.n_colors
    radix = {"location": len(task.locations), "arm": 2, "held": C + 1, "left": max(task.config.counts) + 1,
             "counted": max(task.config.counts) + 1 + 8, "last_action": task.n_actions}
    fields = {}
    for f, k in radix.items():
        M = confusion(frames, f, k)
        fields[f] = {"n": int(M.sum()), "accuracy": float(np.trace(M) / max(M.sum(), 1)), "confusion": M.tolist()}
    out = {"frames": len(frames), "fields": fields, "noise_model": noise_rates(frames)}
    if episodes is not None:
        out["last_action_timing"] = _action_timing(episodes)
    return out


def main(argv=None) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sortenv._io import append_record, resume_records
    from sortenv.task import TaskConfig

    s = parse_settings(Settings, argv, prog=COMMAND)
    if s.quick:
        s = dataclasses.replace(s, episodes=2, max_steps=6, width=160, height=120, quick=False, n_balls=4, irl_seeds=1)
    for f in ("workers", "chunk", "episodes"):
        if getattr(s, f) < 1:
            raise ValueError(f"--{f.replace('_', '-')}={getattr(s, f)} is invalid: a positive integer")
    t0, load0 = time.perf_counter(), _loadavg()
    out = Path(s.out)
    path = out / "episodes.jsonl"
    key = settings_key(s, ignore=("out", "fresh", "workers", "chunk", "irl_seeds"))  # none changes an episode
    done = {(r["scene"], r["seed"]): r for r in resume_records(path, key, fresh=s.fresh)}
    if done:
        print(f"resuming: {len(done)} finished episodes in {path}")
    res = {"settings": dataclasses.asdict(s), "versions": versions("mujoco", "scipy"), "scenes": {}}
    cfg = TaskConfig(n_balls=s.n_balls)
    seeds = list(range(s.seed, s.seed + s.episodes))
    todo = [(name, seeds[k:k + s.chunk]) for name in _scenes(s) for k in range(0, len(seeds), s.chunk)]
    todo = [(name, [x for x in chunk if (name, x) not in done]) for name, chunk in todo]
    todo = [t for t in todo if t[1]]
    w = time.perf_counter()
    if s.workers == 1:
        for name, chunk in todo:
            for rec in _chunk(s, name, chunk):
                done[(name, rec["seed"])] = rec = {"key": key} | rec
                append_record(path, rec)
    else:
        from solvers.parallel import Executor

        with Executor(workers=s.workers).pool(s.workers) as pool:
            for recs in pool.imap_unordered(_chunk_task, [(s, name, chunk) for name, chunk in todo]):
                for rec in recs:
                    done[(rec["scene"], rec["seed"])] = rec = {"key": key} | rec
                    append_record(path, rec)
    from sortenv.task import Task

    for name in _scenes(s):
        episodes = [done[(name, seed)]["frames"] for seed in seeds]
        res["scenes"][name] = _scene_summary([f for e in episodes for f in e], Task(cfg), episodes)
    res["episodes_wall_s"] = time.perf_counter() - w
    noise = res["scenes"]["default"]["noise_model"]  # the calibration's, what noise-aware IRL is given
    res["irl"] = [_irl(cfg, s, seed, noise) for seed in range(s.seed, s.seed + s.irl_seeds)]
    text, goals = _report(res)
    res["goals"], res["wall_seconds"], res["loadavg"] = goals, time.perf_counter() - t0, {"start": load0,
                                                                                           "end": _loadavg()}
    print(f"{COMMAND}: {s.episodes} episodes per scene, {s.width}x{s.height} RGB-D per camera, {s.workers} worker(s)")
    print(text)
    print(goal_lines(goals))
    print(f"wall time {res['wall_seconds']:.0f} s (episodes {res['episodes_wall_s']:.0f} s); load average "
          f"{load0} at the start, {res['loadavg']['end']} at the end")
    print(f"wrote {write_json_atomic(out / 'camera_observer.json', res)}")
    return res


def _irl(cfg, s: Settings, seed: int, noise: dict) -> dict:
    """MaxEnt IRL from one camera-observed demonstration, naive and noise-aware (given ``noise``, the calibrated
    :class:`~solvers.demos.DemoNoise` of the default scene's frames): each learned policy's divergence from the
    expert's."""
    from solvers.agents import ExpertAgent
    from solvers.demos import DemoNoise, record_camera_demonstration
    from solvers.irl import maxent_irl
    from solvers.metrics import policy_divergence
    from solvers.noisy_irl import noise_aware_irl
    from sortenv import mujoco_team_v0
    from sortenv.mujoco.camera import CameraObserver
    from sortenv.tabular import SoloModel

    env = mujoco_team_v0.parallel_env(config=cfg)
    cam = CameraObserver(env.sim, width=s.width, height=s.height)
    model = SoloModel(env.sim.config)
    demo = record_camera_demonstration(env, ExpertAgent(model), cam, seed=seed)
    cam.close()
    env.close()
    div = policy_divergence(model, maxent_irl(model, demo).policy)
    aware = noise_aware_irl(model, demo, DemoNoise(**noise), rng=np.random.default_rng(seed))
    return {"seed": seed, "steps": len(demo), "states_misread": float((demo.states != demo.true_states).mean()),
            "actions_misread": float((demo.actions != demo.true_actions).mean()), "divergence": float(div),
            "divergence_noise_aware": float(policy_divergence(model, aware.irl.policy))}


def _report(res: dict) -> tuple[str, list[dict]]:
    names = list(res["scenes"])
    fields = list(res["scenes"][names[0]]["fields"])
    rows = [[f] + [f"{100 * res['scenes'][n]['fields'][f]['accuracy']:.2f} %" for n in names] for f in fields]
    rows.append(["frames"] + [str(res["scenes"][n]["frames"]) for n in names])
    rows.append(["last action misread: late / early / other (share of frames)"] + [
        "{:.2f} / {:.2f} / {:.2f} %".format(*(100 * res["scenes"][n]["last_action_timing"][k]
                                              / max(res["scenes"][n]["last_action_timing"]["frames"], 1)
                                              for k in ("late", "early", "other"))) for n in names])
    rows.append(["noise model p_state / p_action"] + [
        "{p_state:.3f} / {p_action:.3f}".format(**res["scenes"][n]["noise_model"]) for n in names])
    d = res["scenes"]["default"]
    goals = [goal(f"default scene: {f} accuracy", d["fields"][f]["accuracy"], 0.99, higher_is_better=True)
             for f in ("location", "arm", "held", "left", "last_action")]
    goals.append(goal("default scene: frames", float(d["frames"]), 10000.0, higher_is_better=True))
    text = table(rows, ["field"] + names)
    if res["irl"]:
        irl = [[r["seed"], r["steps"], f"{100 * r['states_misread']:.1f} %", f"{100 * r['actions_misread']:.1f} %",
                f"{100 * r['divergence']:.2f} %", f"{100 * r['divergence_noise_aware']:.2f} %"] for r in res["irl"]]
        text += "\n\nMaxEnt IRL from one camera-observed demonstration per seed:\n" + table(
            irl, ["seed", "steps seen", "states misread", "actions misread", "policy divergence",
                  "noise-aware IRL's"])
        goals.append(goal("IRL from a camera demonstration: worst policy divergence",
                          max(r["divergence"] for r in res["irl"]), 0.0, higher_is_better=False))
    return text, goals


if __name__ == "__main__":
    main()
