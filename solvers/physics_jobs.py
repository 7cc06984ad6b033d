"""The MuJoCo world's jobs: calibrate the abstraction from physics, and render demo videos.

``ballsort calibrate`` (:class:`CalibrateSettings`, :func:`calibrate`) measures every skill's
success rate, failure outcomes and duration on the expert's own path (its optimal policy, a share
of random legal actions for coverage) and each interaction context's collision outcome at the
table, builds the calibrated :class:`sortenv.task.TaskConfig` and writes it as versioned JSON --
by default under ``--out``; ``--install`` replaces the package's own
``sortenv/data/physics_calibration.json``, which ``ballsort solo-vs-team --sim mujoco`` reads
(any other file: ``--calibration PATH``) -- with a report comparing, per skill, physics and the
discrete env configured by the calibration, with 95 % intervals.

``ballsort demo-video`` (:class:`DemoVideoSettings`, :func:`demo_video`) renders GIFs of the
scripted solo and team sorts headless (``MUJOCO_GL=egl`` unless set), with a progress bar, and one
still of the team -- under ``--out``; ``--update-assets`` also writes it to the checkout's
``assets/ballsort_mujoco.png`` (the picture the README shows).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np

from solvers.settings import table, versions
from sortenv._io import atomic_write, write_json_atomic

__all__ = ["CalibrateSettings", "DemoVideoSettings", "calibrate", "calibration_report", "demo_video"]


@dataclasses.dataclass(frozen=True)
class CalibrateSettings:
    """Physics calibration of the discrete task configuration."""

    n_balls: int = 12
    """Balls on the table in the skill rollouts (interaction trials draw 1..n_balls)."""
    episodes: int = 8
    """Solo physics sorts for the skill statistics."""
    epsilon: float = 0.05
    """Share of random legal actions in those sorts.  Small: the rates describe the expert's own path, which the
    benchmark runs; off-path random actions leave balls where a skill fails over and over (repeated, correlated
    failures of one state that would dominate a pooled rate; 0.25 gives 0.74 against 0.995 here)."""
    trials_per_context: int = 20
    """Targeted two-robot trials per interaction context."""
    discrete_episodes: int = 200
    """Discrete episodes for the comparison."""
    seed: int = 0
    """Master seed."""
    path: str = ""
    """Where to write the calibration (default: <out>/physics_calibration.json)."""
    install: bool = False
    """Write the calibration into the package instead (sortenv/data/physics_calibration.json, what the MuJoCo main
    job reads by default)."""
    out: str = "results/calibrate_physics"
    """Folder of the report (report.md, calibration_report.json) and, by default, the calibration."""
    quick: bool = False
    """Tiny settings (4 balls, 2 episodes, 4 trials per context); never installs."""
    table: str = "compact"
    """'compact' (the paper's table) or 'long' (sortenv.task.long_table_task: the interaction trials by balls
    left, on the balls a sort leaves, into TaskConfig.level_collision; --install writes
    sortenv/data/physics_calibration_long_table.json, what the MuJoCo long table reads by default)."""

    def __post_init__(self):
        if self.install and self.path:
            raise ValueError("--install writes the package's calibration: give it or --path, not both")
        if self.table not in ("compact", "long"):
            raise ValueError(f"--table={self.table!r} is invalid: allowed 'compact' or 'long'")

    def base_config(self):
        """The task calibrated: the compact table's default or the long table's, with ``n_balls``."""
        from sortenv.task import TaskConfig, long_table_task

        return long_table_task(n_balls=self.n_balls) if self.table == "long" else TaskConfig(n_balls=self.n_balls)


def calibration_report(rec: dict, command: str = "ballsort calibrate") -> str:
    """The physics-against-discrete report of a calibration record (Markdown)."""
    cmp = rec["comparison"]
    sk = rec["skills"]["per_skill"]
    cfg = rec["config"]
    rows = []
    for kind, r in cmp["per_skill"].items():
        dd = r["discrete_duration"]
        pd_ = r["physics_duration"]
        rows.append([kind, r["physics_n"], f"{r['physics_rate']:.3f} [{r['physics_ci'][0]:.3f}, {r['physics_ci'][1]:.3f}]",
                     "-" if r["discrete_rate"] is None else
                     f"{r['discrete_rate']:.3f} [{r['discrete_ci'][0]:.3f}, {r['discrete_ci'][1]:.3f}]",
                     "yes" if r["config_in_physics_ci"] else "NO",
                     f"{pd_['mean']:.3f} [{pd_['lo']:.3f}, {pd_['hi']:.3f}]",
                     "-" if dd is None else f"{dd['mean']:.3f}",
                     ", ".join(f"{k}: {v}" for k, v in sk[kind]["failures"].items()) or "-"])
    P = cmp["pooled"]
    inter = rec["interactions"]
    irows = [[c, *[int(x) for x in n], "-" if f[0] != f[0] else f"{1 - f[0]:.3f}"]
             for c, n, f in zip(inter["contexts"], inter["counts"], inter["freq"])]
    lines = [
        "# Physics calibration of the discrete abstraction", "",
        f"Command: `{command} {' '.join(sys.argv[1:])}`".rstrip(), "",
        "Calibrated `success_prob`, per action kind (its physics success rate, the maximum-likelihood value): "
        + ", ".join(f"{k} **{v:.4f}**" for k, v in cfg["success_prob"].items())
        + f". Pooled over skills: physics {P['physics']['success']}/{P['physics']['n']} "
        f"(95 % CI [{P['physics']['ci'][0]:.4f}, {P['physics']['ci'][1]:.4f}]), the discrete env configured by it "
        f"{P['discrete']['success']}/{P['discrete']['n']} ([{P['discrete']['ci'][0]:.4f}, {P['discrete']['ci'][1]:.4f}]).", "",
        "## Per skill: physics against the calibrated discrete env", "",
        table(rows, ["skill", "n", "physics success [95 % CI]", "discrete success [95 % CI]",
                     "config in physics CI", "physics s [95 % CI]", "discrete s", "physics failures"]), "",
        "Where physics fails a skill, it fails by doing nothing (the column on the right); the discrete model's "
        "failure is the paper's slip (another action, uniformly), so the rates agree, the failure modes do not.", "",
        "## Interaction contexts at the table (physics trials; balls on the table drawn 1..N; "
        "hold: an arm left out while the robot waits)", "",
        table(irows, ["expert/learner", "none", "minor", "major", "P(collision)"]), "",
        f"`collision_prob` from these frequencies; `major_fraction` = {cfg['major_fraction']}; "
        f"{inter['discarded']} trials discarded (their set-up already collided).", "",
        f"Durations (s): {cfg['durations']}.", "",
        *([f"Durations of two robots sharing the table (s; {rec['team_skills']['episodes']} scripted team sorts, "
           f"{rec['team_skills']['elapsed']['mean']:.1f} s each; the asynchronous team model's): {cfg['team_durations']}.", ""]
          if rec.get("team_skills") and cfg.get("team_durations") else []),
        f"Wall time {rec['wall_seconds']:.1f} s.",
    ]
    return "\n".join(lines) + "\n"




def calibrate(s: CalibrateSettings, *, command: str = "ballsort calibrate", log=print) -> dict:
    """Run the calibration with ``s``, write it and its report; returns the record."""
    from solvers.agents import ExpertAgent
    from sortenv.mujoco import calibration as cal

    if s.quick:
        s = dataclasses.replace(s, n_balls=4, episodes=2, trials_per_context=4, discrete_episodes=50, install=False)
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    base = s.base_config()
    path = cal.calibration_path(base) if s.install else Path(s.path) if s.path else out / cal.calibration_path(base).name
    rec = cal.calibrate(base, expert=ExpertAgent, episodes=s.episodes, epsilon=s.epsilon,
                        trials_per_context=s.trials_per_context, discrete_episodes=s.discrete_episodes, seed=s.seed,
                        log=log)
    rec["settings"] = dataclasses.asdict(s)
    rec["versions"] = versions("mujoco")
    cal.save_calibration(rec, path)
    write_json_atomic(out / "calibration_report.json", rec)
    md = calibration_report(rec, command)
    atomic_write(out / "report.md", lambda fh: fh.write(md))
    log(md)
    use = "" if s.install else f"; use it with `ballsort solo-vs-team --sim mujoco --calibration {path}`"
    log(f"wrote {path}, {out / 'report.md'}{use}")
    return rec


# ----------------------------------------------------------------------------- demo video
@dataclasses.dataclass(frozen=True)
class DemoVideoSettings:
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
    """Three balls, coarse frames, no still (smoke test)."""
    still: bool = True
    """Write one still frame of the team at 640x480 to <out>/ballsort_mujoco.png."""
    update_assets: bool = False
    """Also write that still to the checkout's assets/ballsort_mujoco.png (the README's picture)."""
    progress: bool = True
    """Show a progress bar (balls sorted) while rendering."""
    seed: int = 0
    """Seed of both episodes."""
    out: str = "results/render_demo"
    """Output directory."""


def _record(env, policy, agents, settings: DemoVideoSettings, sim, bar=None) -> tuple[list[np.ndarray], dict]:
    """One episode rendered every ``frame_every`` simulated seconds (inside the long skills too)."""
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
            over = term or trunc
        else:
            obs, _, term, trunc, info = env.step({a: policy(a, obs[a]) for a in env.agents})
            info, over = info["expert"], not env.agents
        if bar is not None:
            bar.update(info["sorted_correctly"] + info["sorted_wrongly"] - bar.n)
        if over:
            break
    sim.tick_callback = None
    frames.append(sim.render())
    return frames, info


def _bar(s: DemoVideoSettings, desc: str):
    if not s.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=s.n_balls, desc=desc, unit="ball", file=sys.stderr)


def save_gif(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """An animated GIF of RGB ``frames`` with one palette for all of them (from the first, middle and last
    frame), written atomically: a palette per frame, as imageio's writer builds, costs 5x the CPU time."""
    from PIL import Image

    sample = Image.fromarray(np.concatenate([frames[0], frames[len(frames) // 2], frames[-1]], axis=0))
    palette = sample.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    atomic_write(path, lambda fh: images[0].save(fh, format="gif", save_all=True, append_images=images[1:],
                                                 duration=int(round(1000 / fps)), loop=0), binary=True, suffix=".tmp.gif")


def _episode(s: DemoVideoSettings, env, policy, agents, sim, gif: Path, desc: str) -> dict:
    w = time.perf_counter()
    bar = _bar(s, desc)
    try:
        frames, info = _record(env, policy, agents, s, sim, bar)
    finally:
        if bar is not None:
            bar.close()
    save_gif(gif, frames, s.fps)
    return {"frames": len(frames), "wall_s": time.perf_counter() - w, "sim_s": info["elapsed_time"],
            "sorted_correctly": info["sorted_correctly"], "gif": str(gif)}


def _still(cfg, t, s: DemoVideoSettings, out: Path) -> list[str]:
    import imageio.v2 as imageio

    from sortenv.mujoco.scene import PRETTY
    from sortenv.mujoco.scripted import team_sort_policy
    from sortenv.mujoco.world import asset_dir
    from sortenv.mujoco_team_v0 import parallel_env

    # the still with shadows, multisampling and the floor's reflection (the videos render the fast look)
    team = parallel_env(config=cfg, render_mode="rgb_array", width=640, height=480, camera=s.camera, scene=PRETTY)
    obs, _ = team.reset(seed=s.seed)
    for _ in range(3):  # both robots reaching over the table
        obs, *_ = team.step({a: team_sort_policy(t, obs[a]["task"], yield_to_other=a == "learner") for a in team.agents})
    frame = team.render()
    team.close()
    paths = [out / "ballsort_mujoco.png"]
    if s.update_assets:
        paths.append(asset_dir() / "ballsort_mujoco.png")
    for p in paths:
        atomic_write(p, lambda fh: imageio.imwrite(fh, frame, format="png"), binary=True, suffix=".tmp.png")
    return [str(p) for p in paths]


def demo_video(s: DemoVideoSettings, *, log=print) -> dict:
    """``<out>/solo.gif``, ``<out>/team.gif``, a still and ``<out>/render_demo.json``; returns the record."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    t0, c0 = time.perf_counter(), time.process_time()
    from sortenv.mujoco.scripted import sort_policy, team_sort_policy
    from sortenv.mujoco_solo import BallSortMujocoEnv
    from sortenv.mujoco_team_v0 import parallel_env
    from sortenv.task import TaskConfig

    if s.quick:
        s = dataclasses.replace(s, n_balls=3, frame_every=2.0, width=160, height=120, still=False, update_assets=False)
    cfg = TaskConfig(n_balls=s.n_balls)
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    res: dict = {"settings": dataclasses.asdict(s), "versions": versions("mujoco") | {"MUJOCO_GL": os.environ["MUJOCO_GL"]}}
    kw = dict(render_mode="rgb_array", width=s.width, height=s.height, camera=s.camera)
    solo = BallSortMujocoEnv(cfg, **kw)
    t = solo.task
    res["solo"] = _episode(s, solo, lambda o: sort_policy(t, o["task"]), None, solo.sim, out / "solo.gif", "solo")
    solo.close()
    team = parallel_env(config=cfg, **kw)
    res["team"] = _episode(s, team, lambda a, o: team_sort_policy(t, o["task"], yield_to_other=a == "learner"),
                           team.possible_agents, team.sim, out / "team.gif", "team")
    team.close()
    if s.still:
        res["still"] = _still(cfg, t, s, out)
    for k in ("solo", "team"):
        r = res[k]
        log(f"{k}: {r['frames']} frames, {r['sim_s']:.1f} sim s in {r['wall_s']:.1f} s wall, "
            f"{r['sorted_correctly']} sorted -> {r['gif']}")
    if "still" in res:
        log(f"still -> {', '.join(res['still'])}")
    res["wall_s"], res["cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
    log(f"{res['wall_s']:.1f} s of wall time in all, {res['cpu_s']:.1f} s of CPU time (every thread of this process; "
        f"goal: under 60 s; load average {res['versions'].get('load_average_1min')})")
    log(f"wrote {write_json_atomic(out / 'render_demo.json', res)}")
    return res
