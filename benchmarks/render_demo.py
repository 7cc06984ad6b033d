"""Short GIFs of the MuJoCo world: the solo expert sorting, and a scripted team sorting.

    python -m benchmarks.render_demo            # both episodes, 320x240 GIFs
    python -m benchmarks.render_demo --quick    # three balls, a few seconds of wall time

Frames are rendered headless (``MUJOCO_GL=egl`` unless set) every ``--frame-every`` simulated
seconds, inside the long skills too.  Writes ``<out>/solo.gif``, ``<out>/team.gif``,
``<out>/render_demo.json`` and one still of the team (``--still``, by default
``assets/ballsort_mujoco.png``, the picture the README shows).
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from benchmarks._common import parse_settings, write_json_atomic
from benchmarks.physics_throughput import versions


@dataclasses.dataclass
class Settings:
    """Render GIFs of a scripted solo and team sort in the MuJoCo world."""

    width: int = 320
    """Frame width in pixels."""
    height: int = 240
    """Frame height in pixels."""
    frame_every: float = 0.5
    """Simulated seconds between frames."""
    fps: int = 10
    """Frames per second of the GIFs (playback runs fps * frame_every times faster than real time)."""
    camera: str = "perspective"
    """Camera: perspective, overhead, expert/ego or learner/ego."""
    n_balls: int = 12
    """Balls on the table."""
    quick: bool = False
    """Three balls, coarse frames (smoke test)."""
    still: str = "assets/ballsort_mujoco.png"
    """Where to write one still frame of the team (empty: none)."""
    seed: int = 0
    """Seed of both episodes."""
    out: str = "results/render_demo"
    """Output directory."""


def record(env, policy, agents, settings: Settings, sim) -> tuple[list[np.ndarray], dict]:
    frames: list[np.ndarray] = []
    every = max(1, int(round(settings.frame_every / sim.dt)))
    ticks = [0]

    def grab():
        ticks[0] += 1
        if ticks[0] % every == 0:
            frames.append(sim.render())

    obs, _ = env.reset(seed=settings.seed)
    frames.append(sim.render())
    sim.tick_callback = grab
    info: dict = {}
    for _ in range(sim.config.max_steps):
        if agents is None:
            obs, _, term, trunc, info = env.step(policy(obs))
            if term or trunc:
                break
        else:
            obs, _, term, trunc, info = env.step({a: policy(a, obs[a]) for a in env.agents})
            info = info["expert"]
            if not env.agents:
                break
    sim.tick_callback = None
    frames.append(sim.render())
    return frames, info


def main(s: Settings) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import imageio.v2 as imageio

    from sortenv.mujoco.scripted import sort_policy, team_sort_policy
    from sortenv.mujoco_solo import BallSortMujocoEnv
    from sortenv.mujoco_team_v0 import parallel_env
    from sortenv.task import TaskConfig

    if s.quick:
        s = dataclasses.replace(s, n_balls=3, frame_every=2.0, width=160, height=120)
    cfg = TaskConfig(n_balls=s.n_balls)
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    res: dict = {"settings": dataclasses.asdict(s), "versions": versions()}
    kw = dict(render_mode="rgb_array", width=s.width, height=s.height, camera=s.camera)
    solo = BallSortMujocoEnv(cfg, **kw)
    t = solo.task
    w = time.perf_counter()
    frames, info = record(solo, lambda o: sort_policy(t, o["task"]), None, s, solo.sim)
    imageio.mimsave(out / "solo.gif", frames, duration=1.0 / s.fps, loop=0)
    res["solo"] = {"frames": len(frames), "wall_s": time.perf_counter() - w, "sim_s": info["elapsed_time"],
                   "sorted_correctly": info["sorted_correctly"], "gif": str(out / "solo.gif")}
    solo.close()
    team = parallel_env(config=cfg, **kw)
    w = time.perf_counter()
    frames, info = record(team, lambda a, o: team_sort_policy(t, o["task"], yield_to_other=a == "learner"),
                          team.possible_agents, s, team.sim)
    imageio.mimsave(out / "team.gif", frames, duration=1.0 / s.fps, loop=0)
    res["team"] = {"frames": len(frames), "wall_s": time.perf_counter() - w, "sim_s": info["elapsed_time"],
                   "sorted_correctly": info["sorted_correctly"], "gif": str(out / "team.gif")}
    if s.still and not s.quick:
        # a still mid-episode: both robots at work
        team.sim.close()  # a new renderer at full size
        team.sim.width, team.sim.height = 640, 480
        obs, _ = team.reset(seed=s.seed)
        for _ in range(3):  # both robots reaching over the table
            obs, *_ = team.step({a: team_sort_policy(t, obs[a]["task"], yield_to_other=a == "learner")
                                 for a in team.agents})
        imageio.imwrite(s.still, team.render())
        res["still"] = s.still
    team.close()
    return res


if __name__ == "__main__":
    settings = parse_settings(Settings)
    np.random.seed(settings.seed)
    results = main(settings)
    for k in ("solo", "team"):
        r = results[k]
        print(f"{k}: {r['frames']} frames, {r['sim_s']:.1f} sim s in {r['wall_s']:.1f} s wall, "
              f"{r['sorted_correctly']} sorted -> {r['gif']}")
    if "still" in results:
        print(f"still -> {results['still']}")
    print(f"wrote {write_json_atomic(Path(settings.out) / 'render_demo.json', results)}")
