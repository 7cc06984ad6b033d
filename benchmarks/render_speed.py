"""Render rate of the two-robot MuJoCo scene against Gymnasium's Pusher-v5, and where its frame time goes.

    python -m benchmarks.render_speed                 # EGL and OSMesa, 640x480
    python -m benchmarks.render_speed --quick         # smoke run

One process per OpenGL backend (``MUJOCO_GL`` is read when MuJoCo first renders, so a process has
one): in each, Pusher-v5 and our scene render 640x480 ``rgb_array`` frames through their envs'
``render()`` in interleaved rounds (Pusher, then each look of ours, ``--rounds`` times), and the
median time per frame of each is compared with Pusher's *in the same process* (the machine is shared
and its load moves every absolute figure; the ratios of interleaved rounds do not move much).

The looks of ours (:class:`sortenv.mujoco.scene.SceneConfig`): ``shipped`` (the MJCF as it is: no
shadows, no multisampling, no reflection), ``pretty`` (:data:`sortenv.mujoco.scene.PRETTY`, the
look the scene had before: a 2048x2048 shadow map, 4x multisampling, a reflective floor), and
``pretty`` with each of the three switched off alone: the difference is what each costs.  Also
timed: a renderer re-created for every frame (what a per-call renderer would cost; the envs keep
theirs), and the learner's ``head`` camera.  Goal: ``shipped`` >= 1.0x Pusher's rate on each backend.

Writes ``<out>/render_speed.json`` (with versions and the load average).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks._common import goal, goal_lines, parse_settings, table, versions, write_json_atomic

COMMAND = "python -m benchmarks.render_speed"


@dataclasses.dataclass(frozen=True)
class Settings:
    """Render rate of the BallSort MuJoCo scene against Pusher-v5 (see the module docstring)."""

    width: int = 640
    """Frame width in pixels."""
    height: int = 480
    """Frame height in pixels."""
    frames: int = 4
    """Frames per look per round."""
    rounds: int = 5
    """Interleaved rounds (the median frame time over them is reported)."""
    backends: str = "egl,osmesa"
    """MUJOCO_GL backends, comma-separated; each is measured in its own process."""
    camera: str = "perspective"
    """Camera of our scene for the comparison."""
    backend: str = ""
    """Internal: measure this one backend in this process and print its JSON record."""
    quick: bool = False
    """Smoke run: 160x120, one frame, two rounds."""
    out: str = "results/render_speed"
    """Output folder."""


def _looks():
    from sortenv.mujoco.scene import PRETTY

    return {"shipped": None, "pretty": PRETTY,
            "pretty without shadows": dataclasses.replace(PRETTY, shadows=False),
            "pretty without multisampling": dataclasses.replace(PRETTY, multisample=0),
            "pretty without reflection": dataclasses.replace(PRETTY, reflection=0.0)}


def _renderers(s: Settings) -> dict:
    """``{name: render function}``: Pusher-v5, each look of ours, a re-created renderer, the head camera."""
    import gymnasium as gym
    import mujoco

    from sortenv import mujoco_team_v0

    pusher = gym.make("Pusher-v5", render_mode="rgb_array", width=s.width, height=s.height)
    pusher.reset(seed=0)
    pusher.render()  # its viewer and GL context are made on the first call
    ctx = pusher.unwrapped.mujoco_renderer.viewer.opengl_context

    def pusher_frame():  # Gymnasium's viewer draws into the current context: make its own current first
        ctx.make_current()
        return pusher.render()

    fns = {"Pusher-v5": pusher_frame}
    envs = {}
    for name, scene in _looks().items():
        env = envs[name] = mujoco_team_v0.parallel_env(render_mode="rgb_array", width=s.width, height=s.height,
                                                       camera=s.camera, scene=scene)
        env.reset(seed=0)
        fns[name] = env.render
    base = envs["shipped"].sim

    def recreated():
        with mujoco.Renderer(base.model, s.height, s.width) as r:
            r.update_scene(base.data, camera=s.camera)
            return r.render()

    fns["shipped, renderer re-created per frame"] = recreated
    head = mujoco_team_v0.parallel_env(render_mode="rgb_array", width=s.width, height=s.height, camera="learner/head")
    head.reset(seed=0)
    fns["shipped, learner/head camera"] = head.render
    geoms = {"Pusher-v5": _geoms_drawn(pusher.unwrapped.model, pusher.unwrapped.data, -1),
             "ours": _geoms_drawn(base.model, base.data, s.camera)}
    return fns, geoms


def _geoms_drawn(model, data, camera) -> int:
    import mujoco

    with mujoco.Renderer(model, 120, 160) as r:
        r.update_scene(data, camera=camera)
        return int(r.scene.ngeom)


def measure_backend(s: Settings) -> dict:
    """Median seconds per frame of every renderer, interleaved, in this process (``MUJOCO_GL`` already set)."""
    import mujoco

    fns, geoms = _renderers(s)
    for f in fns.values():
        f()  # warm-up: contexts, textures, shaders
    times = {k: [] for k in fns}
    for _ in range(s.rounds):
        for k, f in fns.items():
            t0 = time.perf_counter()
            for _ in range(s.frames):
                frame = f()
            times[k].append((time.perf_counter() - t0) / s.frames)
            assert frame.shape == (s.height, s.width, 3), (k, frame.shape)
    med = {k: float(np.median(v)) for k, v in times.items()}
    p = med["Pusher-v5"]
    return {"backend": os.environ["MUJOCO_GL"], "seconds_per_frame": med,
            "rate_vs_pusher": {k: p / v for k, v in med.items()}, "all_times": times, "geoms_drawn": geoms,
            "versions": versions("mujoco") | {"mujoco_gl": os.environ["MUJOCO_GL"], "mujoco_build": mujoco.__version__}}


def _run_backend(s: Settings, backend: str) -> dict:
    args = [sys.executable, "-m", "benchmarks.render_speed", "--backend", backend,
            "--width", str(s.width), "--height", str(s.height), "--frames", str(s.frames), "--rounds", str(s.rounds),
            "--camera", s.camera]
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    r = subprocess.run(args, env=env, capture_output=True, text=True, check=False, cwd=Path(__file__).resolve().parents[1])
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not lines:
        return {"backend": backend, "error": (r.stderr or r.stdout)[-2000:]}
    return json.loads(lines[-1])


def summary(recs: list[dict]) -> tuple[str, list[dict]]:
    rows, goals = [], []
    for rec in recs:
        if "error" in rec:
            rows.append([rec["backend"], "failed", "-", "-", "-"])
            continue
        for k, v in rec["seconds_per_frame"].items():
            rows.append([rec["backend"], k, f"{1000 * v:.1f}", f"{1 / v:.2f}", f"{rec['rate_vs_pusher'][k]:.2f}x"])
        goals.append(goal(f"{rec['backend']}: shipped render rate / Pusher-v5's", rec["rate_vs_pusher"]["shipped"],
                          1.0, higher_is_better=True, unit="x"))
    text = table(rows, ["MUJOCO_GL", "renderer", "ms per frame", "frames/s", "rate / Pusher-v5"])
    drawn = [f"{r['backend']}: {r['geoms_drawn']}" for r in recs if "geoms_drawn" in r]
    return text + "\ngeoms drawn per frame: " + "; ".join(drawn), goals


def main(argv=None) -> dict:
    s = parse_settings(Settings, argv, prog=COMMAND)
    if s.quick:
        s = dataclasses.replace(s, width=160, height=120, frames=1, rounds=2, quick=False)
    if s.backend:
        os.environ["MUJOCO_GL"] = s.backend
        rec = measure_backend(s)
        print(json.dumps(rec))
        return rec
    t0 = time.perf_counter()
    recs = [_run_backend(s, b.strip()) for b in s.backends.split(",") if b.strip()]
    text, goals = summary(recs)
    print(f"{COMMAND}: {s.width}x{s.height}, {s.rounds} interleaved rounds of {s.frames} frames each")
    print(text)
    print(goal_lines(goals))
    for rec in recs:
        if "error" in rec:
            print(f"{rec['backend']}: failed: {rec['error']}")
    res = {"settings": dataclasses.asdict(s), "versions": versions("mujoco"), "backends": recs, "goals": goals,
           "wall_seconds": time.perf_counter() - t0}
    print(f"wrote {write_json_atomic(Path(s.out) / 'render_speed.json', res)}")
    return res


if __name__ == "__main__":
    main()
