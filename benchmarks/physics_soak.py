"""Soak test of the MuJoCo world's ball accounting: long random play in both action modes, the
env's accounting checked against a recount from the physics after every step.

After every env step three things the env reports are compared with a fresh reading of the
simulation (:meth:`sortenv.mujoco.physics.Physics.ball_places` on a new contact summary, and
:meth:`~sortenv.mujoco.physics.Physics.gripper_holds`):

* ``info["balls"]`` (balls per place: table, gripper, bin, floor, lost; ``lost`` must be 0);
* the balls-left fields of each robot's task observation (skills mode);
* each robot's held field (skills mode).

A step where any of them disagrees is a violation (goal: 0).  Skills mode plays random actions
from the action mask; low-level mode plays smooth random targets (a new one every 20 steps).

    python -m benchmarks.physics_soak --soak-steps 100000 --skills-share 0.1   # about 20 min on a free core
    python -m benchmarks.physics_soak --quick                 # a few seconds
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from benchmarks._common import parse_settings, versions, write_json_atomic


@dataclasses.dataclass(frozen=True)
class Settings:
    """Random-play soak test of the MuJoCo env's ball accounting."""

    soak_steps: int = 100000
    """Env steps in all, spread over the two action modes by --skills-share."""
    skills_share: float = 0.5
    """Share of the steps played in skills mode (the rest in low-level mode)."""
    max_steps: int = 2000
    """Episode length limit (TaskConfig.max_steps): random play rarely finishes, so episodes end here."""
    seed: int = 0
    """First seed; episode k of a mode is reset with seed + k."""
    quick: bool = False
    """Tiny settings for a smoke test (200 steps)."""
    out: str = "results/physics_soak"
    """Output directory of the JSON results."""

    def __post_init__(self) -> None:
        if self.soak_steps < 1 or not 0.0 <= self.skills_share <= 1.0 or self.max_steps < 1:
            raise ValueError(f"soak_steps={self.soak_steps} (>= 1), skills_share={self.skills_share} (in [0, 1]), "
                             f"max_steps={self.max_steps} (>= 1)")


def recount_violations(env, obs: dict, infos: dict) -> list[str]:
    """What the env reports about the balls that a fresh reading of its physics contradicts (empty: none)."""
    from sortenv.mujoco.physics import BALL_PLACES, GRIPPER, TABLE

    sim = env.sim
    phys, task = sim.phys, sim.task
    summary = phys.contacts()
    places = phys.ball_places(summary)
    fresh = dict(zip(BALL_PLACES, np.bincount(places, minlength=len(BALL_PLACES)).tolist()))
    out = []
    held_now = {r: phys.gripper_holds(r, summary) for r in sim.roles}
    if fresh["lost"]:
        out.append(f"balls lost: {fresh}")
    left = np.bincount(phys.ball_color[places == TABLE], minlength=task.n_colors).tolist()
    for r in sim.roles:
        info = infos[r]
        if info["balls"] != fresh:
            out.append(f"{r}: info['balls'] {info['balls']} != recount {fresh}")
        if held_now[r] >= 0 and places[held_now[r]] != GRIPPER:  # pragma: no cover - one summary, one answer
            out.append(f"{r}: holds ball {held_now[r]} placed {BALL_PLACES[places[held_now[r]]]}")
        if sim.mode == "skills":
            fields, tv = sim.task_fields, obs[r]["task"]
            got_left = [int(tv[fields.index(f"left_{c}")]) for c in task.colors]
            if got_left != left:
                out.append(f"{r}: task balls left {got_left} != recount {left}")
            want_held = task.NOTHING if held_now[r] < 0 else 1 + int(phys.ball_color[held_now[r]])
            own_held = int(tv[fields.index("held")])
            if own_held != want_held:
                out.append(f"{r}: task held {own_held} != physics {want_held}")
    return out


def _skills_actions(env, obs, rng) -> dict:
    return {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in env.agents}


def soak(mode: str, steps: int, *, seed: int = 0, max_steps: int = 2000, stop_at_first: bool = False,
         progress: int = 0) -> dict:
    """Random two-robot play of ``steps`` env steps in ``mode``; violations of the ball accounting."""
    from sortenv import mujoco_team_v0
    from sortenv.task import TaskConfig

    env = mujoco_team_v0.parallel_env(action_mode=mode, config=TaskConfig(max_steps=max_steps))
    rng = np.random.default_rng(seed)
    episodes, terminated, violations, first = 0, 0, 0, []
    obs, infos = env.reset(seed=seed)
    box = env.action_space("expert")
    targets = None
    t0 = time.perf_counter()
    for i in range(steps):
        if not env.agents:
            episodes += 1
            obs, infos = env.reset(seed=seed + episodes)
        if mode == "skills":
            acts = _skills_actions(env, obs, rng)
        else:
            if targets is None or i % 20 == 0:
                targets = {a: rng.uniform(box.low, box.high) for a in env.possible_agents}
            acts = targets
        obs, _, term, trunc, infos = env.step(acts)
        terminated += bool(term["expert"])
        if progress and (i + 1) % progress == 0:
            print(f"{mode}: {i + 1}/{steps} steps, {episodes + 1} episodes, {violations} violations, "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
        bad = recount_violations(env, obs, infos)
        if bad:
            violations += 1
            if len(first) < 10:
                first.append({"step": i, "episode": episodes, "what": bad})
            if stop_at_first:
                break
    env.close()
    return {"mode": mode, "steps": i + 1, "episodes": episodes + 1, "terminated": terminated,
            "violations": violations, "first_violations": first, "wall_s": time.perf_counter() - t0}


def main(s: Settings) -> dict:
    if s.quick:
        s = dataclasses.replace(s, soak_steps=200, max_steps=100)
    n_skills = int(round(s.soak_steps * s.skills_share))
    res: dict = {"settings": dataclasses.asdict(s), "versions": versions("mujoco")}
    every = 0 if s.quick else 1000
    res["skills"] = soak("skills", n_skills, seed=s.seed, max_steps=s.max_steps, progress=every) if n_skills else None
    n_low = s.soak_steps - n_skills
    res["low_level"] = soak("low_level", n_low, seed=s.seed, max_steps=s.max_steps, progress=10 * every) if n_low else None
    runs = [r for r in (res["skills"], res["low_level"]) if r]
    res["steps"] = sum(r["steps"] for r in runs)
    res["episodes"] = sum(r["episodes"] for r in runs)
    res["violations"] = sum(r["violations"] for r in runs)
    res["goal_zero_violations"] = res["violations"] == 0
    return res


def report(res: dict) -> str:
    lines = []
    for r in (res["skills"], res["low_level"]):
        if r:
            lines.append(f"{r['mode']}: {r['steps']} steps, {r['episodes']} episodes ({r['terminated']} sorted to the "
                         f"end), {r['violations']} violations, {r['wall_s']:.0f} s")
            lines += [f"  step {v['step']}: {v['what']}" for v in r["first_violations"]]
    lines.append(f"total: {res['steps']} steps, {res['episodes']} episodes, {res['violations']} violations "
                 f"(goal 0: {'met' if res['goal_zero_violations'] else 'MISSED'})")
    return "\n".join(lines)


if __name__ == "__main__":
    settings = parse_settings(Settings)
    results = main(settings)
    print(report(results))
    path = write_json_atomic(Path(settings.out) / "physics_soak.json", results)
    print(f"\nwrote {path}")
