"""Throughput of the MuJoCo world: raw physics, env steps in both modes, overhead, real-time
factor, full sorts, rendering, Gymnasium's Pusher-v5 as a reference; plus the scripted solo
robot's success rate over many seeds and the measured mean duration of every skill.

    python -m benchmarks.physics_throughput            # full run (~5 min on 2 cores)
    python -m benchmarks.physics_throughput --quick    # smoke run (seconds)

Goals (ratios measured in this one run): env overhead over the physics it steps <= 15 % (a
low-level step is one 0.05 s control step, where the per-step Python of a PettingZoo/Gymnasium
step is of the order of the physics -- Pusher-v5 is measured alongside; timings are only
meaningful on a quiet machine: the load average is recorded before and after),
real-time factor of the two-robot scene >= 100x on one core, solo success >= 98 % of seeds.
Writes ``<out>/physics_throughput.json`` and the skill durations measured by
:func:`sortenv.mujoco.calibration.measure_durations` to ``<out>/skill_durations.json``, a result
(the package's durations are the calibration's, ``ballsort calibrate --install``).

Overhead is the env's time in ``step`` over the time of the physics it stepped, where that
physics is replayed alone afterwards (:class:`PhysicsReplay`: the recorded controls, the same
``mj_step`` calls, timed once), in wall-clock and in CPU seconds.  The replay is bit-exact
(same final state), so it does exactly the env's physics work.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import numpy as np

from benchmarks._common import parse_settings, table, write_json_atomic
from benchmarks._common import versions as _versions


@dataclasses.dataclass
class Settings:
    """Throughput of the BallSort MuJoCo world (see the module docstring)."""

    seconds: float = 60.0
    """Simulated seconds of raw mj_step and of low-level env play per measurement."""
    episodes: int = 100
    """Seeds of the scripted solo sort (success rate, skill durations, solo wall time)."""
    team_episodes: int = 10
    """Seeds of the scripted team sort (team wall time and real-time factor)."""
    repeats: int = 3
    """Timing passes of each rate measurement; the fastest (least disturbed by other load) is reported."""
    render_frames: int = 30
    """Frames rendered (640x480, rgb_array) to measure frames per second; 0 skips rendering."""
    pusher: bool = True
    """Measure Gymnasium's Pusher-v5 as a reference."""
    quick: bool = False
    """Tiny settings for a smoke test (overrides the counts above; never writes package data)."""
    seed: int = 0
    """First seed."""
    out: str = "results/physics_throughput"
    """Output directory of the JSON results."""


def versions() -> dict[str, str]:
    """The shared version record, plus MuJoCo and the GL backend it rendered with."""
    return _versions("mujoco") | {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "")}


# --- measurements -------------------------------------------------------------------------
def raw_step_rate(model, data, n_steps: int) -> float:
    import mujoco

    mujoco.mj_step(model, data, min(200, n_steps))
    t = time.perf_counter()
    mujoco.mj_step(model, data, n_steps)
    return n_steps / (time.perf_counter() - t)


def low_level_run(env_factory, sim_seconds: float, seed: int, team: bool) -> dict:
    """Smooth random low-level play: env steps/s and overhead over the physics stepped (replayed alone)."""
    env = env_factory()
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    space = env.action_space("expert") if team else env.action_space
    agents = list(env.agents) if team else []
    sim = env.sim if team else env.unwrapped.sim
    replay = PhysicsReplay(sim)
    replay.start_episode()
    n = max(1, int(sim_seconds / sim.dt))
    t, c = time.perf_counter(), time.process_time()
    for i in range(n):
        if i % 20 == 0:
            target = {a: rng.uniform(space.low, space.high) for a in agents} if team else rng.uniform(space.low, space.high)
        out = env.step(target)
        if team and not env.agents or not team and (out[2] or out[3]):
            env.reset(seed=seed + i + 1)
            replay.start_episode()
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    phys, phys_cpu, ticks = replay.replay()
    return {"env_steps_per_s": n / wall, "overhead": (wall - phys) / phys, "rtf": n * sim.dt / wall,
            "physics_steps_per_s": ticks * sim.frame_skip / phys, "cpu_overhead": (cpu - phys_cpu) / phys_cpu,
            "cpu_rtf": n * sim.dt / cpu}


class PhysicsReplay:
    """Records every control step's ``ctrl`` (through ``sim.tick_callback``) and each episode's
    start state, then replays the same ``mj_step`` calls on a fresh ``MjData`` with nothing else
    running, timing them once in wall-clock and CPU seconds: the physics those env steps contain,
    timed alone (as for Pusher-v5 below).  Reading the process CPU clock around every control step
    instead costs a system call each (10 us to over 1 ms on a loaded VM) and would be billed to the
    env."""

    def __init__(self, sim):
        import mujoco

        self.sim, self.mujoco = sim, mujoco
        self.kind = mujoco.mjtState.mjSTATE_INTEGRATION
        self.episodes: list[tuple[np.ndarray, list[np.ndarray]]] = []

    def start_episode(self) -> None:
        m, d = self.sim.model, self.sim.data
        state = np.empty(self.mujoco.mj_stateSize(m, self.kind))
        self.mujoco.mj_getState(m, d, state, self.kind)
        ctrls: list[np.ndarray] = []
        self.episodes.append((state, ctrls))
        self.sim.tick_callback = lambda: ctrls.append(d.ctrl.copy())

    def replay(self) -> tuple[float, float, int]:
        """``(wall s, CPU s, control steps)`` of the recorded physics alone."""
        self.sim.tick_callback = None
        mj, m = self.mujoco, self.sim.model
        d = mj.MjData(m)
        n = 0
        t, c = time.perf_counter(), time.process_time()
        for state, ctrls in self.episodes:
            mj.mj_setState(m, d, state, self.kind)
            for u in ctrls:
                d.ctrl[:] = u
                mj.mj_step(m, d, self.sim.frame_skip)
            n += len(ctrls)
        return time.perf_counter() - t, time.process_time() - c, n


def _rates_of(walls, cpus, in_env_wall, in_env_cpu, sims, steps, replay: PhysicsReplay) -> dict:
    phys, phys_cpu, ticks = replay.replay()
    wall = sum(walls)
    return {"episodes": len(walls), "wall_per_sort_s": float(np.mean(walls)), "sim_per_sort_s": float(np.mean(sims)),
            "env_steps_per_s": steps / wall, "rtf": sum(sims) / wall, "overhead": (in_env_wall - phys) / phys,
            "cpu_rtf": sum(sims) / sum(cpus), "cpu_overhead": (in_env_cpu - phys_cpu) / phys_cpu,
            "cpu_per_sort_s": float(np.mean(cpus)), "raw_physics_rtf": sum(sims) / phys,
            "raw_physics_cpu_rtf": sum(sims) / phys_cpu, "control_steps": ticks}


def skills_solo(seeds) -> dict:
    from sortenv.mujoco.scripted import sort_policy
    from sortenv.mujoco_solo import BallSortMujocoEnv

    env = BallSortMujocoEnv()
    t = env.task
    replay = PhysicsReplay(env.sim)
    ok, walls, cpus, sims, steps, fails = 0, [], [], [], 0, []
    in_env, in_env_wall = 0.0, 0.0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        replay.start_episode()
        w, c = time.perf_counter(), time.process_time()
        for _ in range(t.config.max_steps):
            a = sort_policy(t, obs["task"])
            w1, c1 = time.perf_counter(), time.process_time()
            obs, _, term, trunc, info = env.step(a)
            in_env += time.process_time() - c1
            in_env_wall += time.perf_counter() - w1
            steps += 1
            if term or trunc:
                break
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
        sims.append(info["elapsed_time"])
        good = bool(term and info["sorted_correctly"] == t.config.n_balls and info["sorted_wrongly"] == 0)
        ok += good
        if not good:
            fails.append({"seed": int(seed), "balls": info["balls"], "sorted_correctly": info["sorted_correctly"],
                          "sorted_wrongly": info["sorted_wrongly"], "reason": info.get("truncated_reason")})
    res = _rates_of(walls, cpus, in_env_wall, in_env, sims, steps, replay)
    return {"success_rate": ok / len(walls), "failures": fails, **res}


def skills_team(seeds) -> dict:
    from sortenv.mujoco.scripted import team_sort_policy
    from sortenv.mujoco_team_v0 import parallel_env

    env = parallel_env()
    t = env.task
    replay = PhysicsReplay(env.sim)
    walls, cpus, sims, ok, steps, coll = [], [], [], 0, 0, 0
    in_env, in_env_wall = 0.0, 0.0
    for seed in seeds:
        obs, _ = env.reset(seed=int(seed))
        replay.start_episode()
        w, c = time.perf_counter(), time.process_time()
        while env.agents:
            acts = {a: team_sort_policy(t, obs[a]["task"], yield_to_other=a == "learner") for a in env.agents}
            w1, c1 = time.perf_counter(), time.process_time()
            obs, _, term, trunc, info = env.step(acts)
            in_env += time.process_time() - c1
            in_env_wall += time.perf_counter() - w1
            steps += 1
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
        i = info["expert"]
        sims.append(i["elapsed_time"])
        ok += bool(term["expert"] and i["sorted_correctly"] == t.config.n_balls)
        coll += i["collisions_minor"] + i["collisions_major"]
    return {"success_rate": ok / len(walls), "collisions": coll,
            **_rates_of(walls, cpus, in_env_wall, in_env, sims, steps, replay)}


def render_fps(env, frames: int) -> float | None:
    if frames <= 0:
        return None
    try:
        env.render()
    except Exception as exc:  # noqa: BLE001 - no GL here
        print(f"rendering unavailable: {type(exc).__name__}: {exc}")
        return None
    t = time.perf_counter()
    for _ in range(frames):
        env.render()
    return frames / (time.perf_counter() - t)


def pusher(sim_seconds: float, frames: int, seed: int) -> dict:
    import gymnasium as gym
    import mujoco

    env = gym.make("Pusher-v5", render_mode="rgb_array" if frames else None)
    env.reset(seed=seed)
    u = env.unwrapped
    model, data = u.model, u.data
    n_raw = max(100, int(sim_seconds / model.opt.timestep))
    raw = raw_step_rate(model, data, n_raw)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    n = max(10, int(sim_seconds / u.dt))
    acts = [env.action_space.sample() for _ in range(n)]
    t, c = time.perf_counter(), time.process_time()
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    # the physics those steps contain, timed alone
    d2 = mujoco.MjData(model)
    t, c = time.perf_counter(), time.process_time()
    for a in acts:
        d2.ctrl[:] = a
        mujoco.mj_step(model, d2, u.frame_skip)
    phys, phys_cpu = time.perf_counter() - t, time.process_time() - c
    fps = render_fps(u, frames) if frames else None
    env.close()
    return {"raw_steps_per_s": raw, "env_steps_per_s": n / wall, "overhead": (wall - phys) / phys,
            "rtf": n * u.dt / wall, "render_fps": fps, "cpu_overhead": (cpu - phys_cpu) / phys_cpu,
            "cpu_rtf": n * u.dt / cpu}


def main(s: Settings) -> dict:
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco

    from sortenv.mujoco.calibration import measure_durations, write_measured_durations
    from sortenv.mujoco_solo import BallSortMujocoEnv
    from sortenv.mujoco_team_v0 import parallel_env

    if s.quick:
        s = dataclasses.replace(s, seconds=2.0, episodes=1, team_episodes=1, render_frames=min(s.render_frames, 3),
                                repeats=1)
    res: dict = {"settings": dataclasses.asdict(s), "versions": versions(), "loadavg_before": os.getloadavg()}
    team = parallel_env()
    team.reset(seed=s.seed)
    m, d = team.sim.model, team.sim.data
    n_raw = int(s.seconds / m.opt.timestep)
    reps = max(1, s.repeats)

    def best(fn, key):  # the fastest of `reps` passes: the one least disturbed by other load on the machine
        runs = [fn() for _ in range(reps)]
        return max(runs, key=lambda r: r[key])

    res["raw_team_idle_steps_per_s"] = max(raw_step_rate(m, d, n_raw) for _ in range(reps))
    res["low_level_team"] = best(lambda: low_level_run(lambda: parallel_env(action_mode="low_level"), s.seconds,
                                                       s.seed, True), "env_steps_per_s")
    res["low_level_solo"] = best(lambda: low_level_run(lambda: BallSortMujocoEnv(action_mode="low_level"), s.seconds,
                                                       s.seed, False), "env_steps_per_s")
    seeds = range(s.seed, s.seed + s.episodes)
    res["skills_solo"] = skills_solo(seeds)
    res["skills_team"] = best(lambda: skills_team(range(s.seed, s.seed + s.team_episodes)), "rtf")
    durations, stats = measure_durations(seeds, team.config)  # the one duration measurement
    res["skill_durations"] = durations.as_dict()
    res["skill_duration_stats"] = stats
    res["durations_written_to"] = [str(write_measured_durations(durations, stats, Path(s.out) / "skill_durations.json"))]
    rteam = parallel_env(render_mode="rgb_array")
    rteam.reset(seed=s.seed)
    res["render_fps_640x480"] = render_fps(rteam, s.render_frames)
    rteam.close()
    if s.pusher:
        res["pusher_v5"] = best(lambda: pusher(s.seconds, s.render_frames, s.seed), "env_steps_per_s")
    res["loadavg_after"] = os.getloadavg()
    res["mujoco_timestep"] = m.opt.timestep
    res["control_dt"] = team.sim.dt
    # goals on CPU time of this process ("on one core"): not moved by other load on the machine
    res["goals"] = {
        "skills_env_overhead_le_15pct": max(res["skills_team"]["cpu_overhead"],
                                            res["skills_solo"]["cpu_overhead"]) <= 0.15,
        "low_level_env_overhead_le_15pct": max(res["low_level_team"]["cpu_overhead"],
                                               res["low_level_solo"]["cpu_overhead"]) <= 0.15,
        "team_rtf_ge_100x": res["skills_team"]["cpu_rtf"] >= 100.0,
        "solo_success_ge_98pct": res["skills_solo"]["success_rate"] >= 0.98,
    }
    del mujoco
    return res


def _rates(r: dict) -> str:
    """Wall figures include the policy; the CPU overhead is that of ``env.step`` alone over its mj_step."""
    return (f"wall: RTF {r['rtf']:.0f}x, overhead {100 * r['overhead']:.1f} %; "
            f"CPU: RTF {r['cpu_rtf']:.0f}x, overhead {100 * r['cpu_overhead']:.1f} %")


def report(res: dict) -> str:
    lt, ls, st, ss = res["low_level_team"], res["low_level_solo"], res["skills_team"], res["skills_solo"]
    rows = [
        ["raw mj_step, two-robot scene at rest (steps/s)", res["raw_team_idle_steps_per_s"], ""],
        ["mj_step inside low-level team play (steps/s)", lt["physics_steps_per_s"], ""],
        ["low-level team env (steps/s)", lt["env_steps_per_s"], _rates(lt)],
        ["low-level solo env (steps/s)", ls["env_steps_per_s"], _rates(ls)],
        ["skills team env (steps/s)", st["env_steps_per_s"], _rates(st)],
        ["skills solo env (steps/s)", ss["env_steps_per_s"], _rates(ss)],
        ["full solo sort, skills (wall s)", ss["wall_per_sort_s"],
         f"{ss['sim_per_sort_s']:.1f} sim s, {ss['cpu_per_sort_s']:.2f} CPU s"],
        ["full team sort, skills (wall s)", st["wall_per_sort_s"],
         f"{st['sim_per_sort_s']:.1f} sim s, {st['cpu_per_sort_s']:.2f} CPU s, {st['collisions']} collisions"],
        ["team raw-physics RTF (sim s / s in mj_step)", st["raw_physics_rtf"],
         f"{st['raw_physics_cpu_rtf']:.0f}x per CPU second"],
        ["solo success rate", ss["success_rate"], f"over {ss['episodes']} seeds"],
        ["team success rate", st["success_rate"], f"over {st['episodes']} seeds"],
        ["render 640x480 (frames/s)", res["render_fps_640x480"] if res["render_fps_640x480"] is not None else "n/a", ""],
    ]
    if "pusher_v5" in res:
        p = res["pusher_v5"]
        rows += [["Pusher-v5 raw mj_step (steps/s)", p["raw_steps_per_s"], ""],
                 ["Pusher-v5 env (steps/s)", p["env_steps_per_s"], _rates(p)],
                 ["Pusher-v5 render (frames/s)", p["render_fps"] if p["render_fps"] is not None else "n/a", ""]]
    out = table(rows, ["measurement", "value", "notes"])
    st = res["skill_duration_stats"]
    out += "\n\n" + table([[k, v, st.get(k, {}).get("std", "-"), st.get(k, {}).get("n", 0)]
                           for k, v in res["skill_durations"].items()], ["skill", "mean s", "std s", "n"])
    out += f"\n\nload average before/after: {res['loadavg_before']} / {res['loadavg_after']}"
    out += "\ngoals: " + ", ".join(f"{k}={'met' if v else 'MISSED'}" for k, v in res["goals"].items())
    return out


if __name__ == "__main__":
    settings = parse_settings(Settings)
    np.random.seed(settings.seed)
    results = main(settings)
    print(report(results))
    path = write_json_atomic(Path(settings.out) / "physics_throughput.json", results)
    print(f"\nwrote {path}")
