"""Calibration of the camera observer: each field's confusion against the physics truth, and its noise model.

    python -m benchmarks.camera_observer              # default scene and close ball colors
    python -m benchmarks.camera_observer --quick      # smoke run

The learner's head camera (:class:`sortenv.mujoco.camera.CameraObserver`, RGB-D, ``--width`` x
``--height``) reads the expert after every step of two-robot skills-mode episodes, half of them the
scripted team sort and half random legal play (so every location, arm state and held color comes up),
and each reading is compared with the physics truth (the noise-free observer's reading of the expert,
its last finished skill).  Per field: accuracy and the confusion matrix ``M[truth, read]``; also the
per-frame pixel count of the balls left (``counted``, before the observer tracks takes and returns).
The same on a scene whose two ball colors are close (``--close-rgb``): misclassification should grow.
The noise model of the default scene's readings (``p_state``: a frame's robot state misread;
``p_action``: its last action misread) is :class:`solvers.demos.DemoNoise`'s, what
``solvers.noisy_irl.noise_aware_irl`` takes.

Then MaxEnt IRL from camera-observed demonstrations (``--irl-seeds``: the expert sorts alone while the
learner watches from home; :func:`solvers.demos.record_camera_demonstration` segments the readings into
steps) and the learned policy's divergence from the expert's.

Goals (issue 18): per-field accuracy >= 99 % on the default scene over 10,000 frames; 0 % divergence.
Resumable: each finished episode is a line of ``<out>/episodes.jsonl`` (``--fresh`` starts over);
writes ``<out>/camera_observer.json``.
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


def _scene_summary(frames: list[dict], task) -> dict:
    from sortenv.mujoco.camera import confusion, noise_rates

    C = task.n_colors
    radix = {"location": len(task.locations), "arm": 2, "held": C + 1, "left": max(task.config.counts) + 1,
             "counted": max(task.config.counts) + 1 + 8, "last_action": task.n_actions}
    fields = {}
    for f, k in radix.items():
        M = confusion(frames, f, k)
        fields[f] = {"n": int(M.sum()), "accuracy": float(np.trace(M) / max(M.sum(), 1)), "confusion": M.tolist()}
    return {"frames": len(frames), "fields": fields, "noise_model": noise_rates(frames)}


def main(argv=None) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sortenv import mujoco_team_v0
    from sortenv._io import append_record, resume_records
    from sortenv.mujoco.camera import CameraObserver
    from sortenv.task import TaskConfig

    s = parse_settings(Settings, argv, prog=COMMAND)
    if s.quick:
        s = dataclasses.replace(s, episodes=2, max_steps=6, width=160, height=120, quick=False, n_balls=4, irl_seeds=1)
    t0 = time.perf_counter()
    out = Path(s.out)
    path = out / "episodes.jsonl"
    key = settings_key(s, ignore=("out", "fresh"))
    done = {(r["scene"], r["seed"]): r for r in resume_records(path, key, fresh=s.fresh)}
    if done:
        print(f"resuming: {len(done)} finished episodes in {path}")
    res = {"settings": dataclasses.asdict(s), "versions": versions("mujoco", "scipy"), "scenes": {}}
    cfg = TaskConfig(n_balls=s.n_balls)
    for name, scene in _scenes(s).items():
        env = mujoco_team_v0.parallel_env(config=cfg, scene=scene)
        cam = CameraObserver(env.sim, width=s.width, height=s.height)
        frames, w = [], time.perf_counter()
        for seed in range(s.seed, s.seed + s.episodes):
            rec = done.get((name, seed))
            if rec is None:
                rec = {"key": key, "scene": name, "seed": seed, "frames": _episode(s, env, cam, seed)}
                append_record(path, rec)
            frames += rec["frames"]
        cam.close()
        env.close()
        res["scenes"][name] = _scene_summary(frames, env.task) | {"wall_s": time.perf_counter() - w}
    res["irl"] = [_irl(cfg, s, seed) for seed in range(s.seed, s.seed + s.irl_seeds)]
    text, goals = _report(res)
    print(f"{COMMAND}: {s.episodes} episodes per scene, {s.width}x{s.height} RGB-D")
    print(text)
    print(goal_lines(goals))
    res["goals"], res["wall_seconds"] = goals, time.perf_counter() - t0
    print(f"wrote {write_json_atomic(out / 'camera_observer.json', res)}")
    return res


def _irl(cfg, s: Settings, seed: int) -> dict:
    """MaxEnt IRL from one camera-observed demonstration: the learned policy's divergence from the expert's."""
    from solvers.agents import ExpertAgent
    from solvers.demos import record_camera_demonstration
    from solvers.irl import maxent_irl
    from solvers.metrics import policy_divergence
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
    return {"seed": seed, "steps": len(demo), "states_misread": float((demo.states != demo.true_states).mean()),
            "actions_misread": float((demo.actions != demo.true_actions).mean()), "divergence": float(div)}


def _report(res: dict) -> tuple[str, list[dict]]:
    names = list(res["scenes"])
    fields = list(res["scenes"][names[0]]["fields"])
    rows = [[f] + [f"{100 * res['scenes'][n]['fields'][f]['accuracy']:.2f} %" for n in names] for f in fields]
    rows.append(["frames"] + [str(res["scenes"][n]["frames"]) for n in names])
    rows.append(["noise model p_state / p_action"] + [
        "{p_state:.3f} / {p_action:.3f}".format(**res["scenes"][n]["noise_model"]) for n in names])
    d = res["scenes"]["default"]
    goals = [goal(f"default scene: {f} accuracy", d["fields"][f]["accuracy"], 0.99, higher_is_better=True)
             for f in ("location", "arm", "held", "left", "last_action")]
    goals.append(goal("default scene: frames", float(d["frames"]), 10000.0, higher_is_better=True))
    text = table(rows, ["field"] + names)
    if res["irl"]:
        irl = [[r["seed"], r["steps"], f"{100 * r['states_misread']:.1f} %", f"{100 * r['actions_misread']:.1f} %",
                f"{100 * r['divergence']:.2f} %"] for r in res["irl"]]
        text += "\n\nMaxEnt IRL from one camera-observed demonstration per seed:\n" + table(
            irl, ["seed", "steps seen", "states misread", "actions misread", "policy divergence"])
        goals.append(goal("IRL from a camera demonstration: worst policy divergence",
                          max(r["divergence"] for r in res["irl"]), 0.0, higher_is_better=False))
    return text, goals


if __name__ == "__main__":
    main()
