"""The MuJoCo base shared by the team (PettingZoo) and solo (Gymnasium) envs.

Like Gymnasium's ``mujoco_env.py`` this does loading, ``frame_skip``, ``dt``, state setting and
rendering once; unlike it, it also owns what both leaves share: the skill runners, the observer,
the contact events and the per-robot observation and reward.  The leaves
(:mod:`sortenv.mujoco_team_v0`, :mod:`sortenv.mujoco_solo`) only translate to their APIs.

Time is simulated seconds: one control step is ``frame_skip`` physics steps of
``model.opt.timestep`` = 0.005 s (``dt`` = 0.05 s in low-level mode, 0.1 s for the skill
controllers by default, :data:`DEFAULT_FRAME_SKIP`).  A low-level env step is one control step;
a skills env step runs control steps until at least one robot's skill ends.

Low-level action of one robot (``Box``, float64): ``[wheel_left, wheel_right]`` in rad/s
(TurtleBot-like differential drive: wheel radius :data:`WHEEL_RADIUS`, track :data:`WHEEL_TRACK`;
the base moves as that unicycle), the four arm joint position targets in rad (the servo set points move towards them at
:data:`ARM_SERVO_SPEED`), and the gripper
command in ``[0, 1]`` (0 open, 1 closed).  Out-of-range values are **clipped** to the box (and
``info["action_clipped"]`` is set); a wrong shape or a non-finite value raises ``ValueError``.

Simulation instability (a MuJoCo warning, a non-finite state) or a ball leaving the world ends
the episode as truncated with ``info["truncated_reason"]`` and a logged warning.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import mujoco
import numpy as np
from gymnasium import spaces

from sortenv.mujoco import skills as sk
from sortenv.mujoco.observer import NoiseModel, Observer
from sortenv.mujoco.physics import BALL_PLACES, BIN, FLOOR, GRIPPER, LOST, TABLE, Physics
from sortenv.mujoco.world import build_model
from sortenv.task import EXTENDED, Task, TaskConfig

__all__ = ["MODES", "BallSortSim", "observation_names", "observation_table"]

log = logging.getLogger("sortenv.mujoco")

MODES = ("low_level", "skills")
#: physics steps per control step by mode: 0.05 s for low-level control, 0.1 s (10 Hz, a
#: typical ROS rate) for the skill controllers, whose Python then costs little next to the physics
DEFAULT_FRAME_SKIP = {"low_level": 10, "skills": 20}
WHEEL_RADIUS = 0.035
WHEEL_TRACK = 0.23
WHEEL_MAX = 15.0
ARM_SERVO_SPEED = 2.0
"""rad/s: in low-level mode an arm joint's set point moves towards its commanded target at most this fast."""
_SEVERITY = {"none": 0, "minor": 1, "major": 2}
LOCK_TIME = 1.0
"""Seconds of continuous robot-robot contact after which the arms count as locked (a major collision)."""


def observation_names(config: TaskConfig, n_robots: int) -> list[str]:
    """Name of each entry of the per-robot observation vector, in order."""
    own = ["base_x", "base_y", "base_cos_yaw", "base_sin_yaw", "base_vx", "base_vy", "base_yaw_rate"]
    own += [f"{j}_pos" for j in sk_joint_names()] + [f"{j}_vel" for j in sk_joint_names()]
    own += ["finger_left_pos", "finger_right_pos"]
    balls = []
    for i in range(config.n_balls):
        balls += [f"ball_{i}_x", f"ball_{i}_y", f"ball_{i}_z"] + [f"ball_{i}_is_{c}" for c in config.colors]
    other = ["other_x", "other_y", "other_cos_yaw", "other_sin_yaw"] if n_robots == 2 else []
    return own + balls + other


def observation_table(config: TaskConfig | None = None, n_robots: int = 2) -> str:
    """Markdown table of the observation vector (generated from :func:`observation_names`)."""
    names = observation_names(config if config is not None else TaskConfig(), n_robots)
    rows = ["| index | name |", "|---|---|"] + [f"| {i} | `{n}` |" for i, n in enumerate(names)]
    return "\n".join(rows)


def sk_joint_names() -> tuple[str, ...]:
    return ("shoulder_yaw", "shoulder_pitch", "elbow", "wrist")


@dataclasses.dataclass
class _Contact:
    on: bool = False
    duration: float = 0.0
    major: bool = False
    held0: tuple = ()


class BallSortSim:
    """One world, its robots (``roles``) and one episode's bookkeeping."""

    def __init__(self, config: TaskConfig | None = None, *, roles: tuple[str, ...], mode: str = "skills",
                 frame_skip: int | None = None, noise: NoiseModel | None = None, render_mode: str | None = None,
                 width: int = 640, height: int = 480, camera: str = "perspective"):
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} is invalid: choose one of {MODES}")
        if frame_skip is None:
            frame_skip = DEFAULT_FRAME_SKIP[mode]
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, int) or frame_skip < 1:
            raise ValueError(f"frame_skip={frame_skip!r} is invalid: a positive integer")
        if noise is not None and not isinstance(noise, NoiseModel):
            raise ValueError(f"noise={noise!r} is invalid: a sortenv.mujoco.observer.NoiseModel or None")
        self.task = Task(config)
        self.config = self.task.config
        self.mode, self.frame_skip, self.noise = mode, frame_skip, noise
        self.model, self.layout = build_model(self.config, roles)
        self.data = mujoco.MjData(self.model)
        self.phys = Physics(self.model, self.data, self.layout)
        self.roles = self.layout.roles
        self.dt = self.model.opt.timestep * frame_skip
        self.observer = Observer(self.phys, self.task)
        self.claims: dict[str, int] = {}
        self.runners = {r: sk.SkillRunner(self.phys, r, self.task, self.dt, self.claims) for r in self.roles}
        self.render_mode, self.width, self.height, self.camera = render_mode, width, height, camera
        self._renderer = None
        self.obs_names = observation_names(self.config, len(self.roles))
        n_obs = len(self.obs_names)
        C, R = self.task.n_colors, len(self.roles)
        self._color_onehot = np.eye(C)[self.phys.ball_color]
        # per-robot joints are contiguous in qpos/qvel (base x, y, yaw, 4 arm joints, 2 fingers)
        for r in self.roles:
            qa, va = self.phys.qadr[r], self.phys.vadr[r]
            if not (np.array_equal(qa, qa[0] + np.arange(9)) and np.array_equal(va, va[0] + np.arange(9))):
                raise AssertionError(f"joints of {r!r} are not contiguous in qpos/qvel")  # pragma: no cover
        self._q0 = {r: int(self.phys.qadr[r][0]) for r in self.roles}
        self._v0 = {r: int(self.phys.vadr[r][0]) for r in self.roles}
        self._obs_template = np.zeros(len(self.obs_names))
        nb, wb = self.phys.n_balls, 3 + C
        self._obs_template[17:17 + nb * wb].reshape(nb, wb)[:, 3:] = self._color_onehot
        vec = spaces.Box(-np.inf, np.inf, (n_obs,), np.float64)
        t = self.task
        radices = [t.n_locations, 2, t.n_held] * R + [n + 1 for n in t.counts] + (
            [self.config.lock_steps + 1] if R == 2 else []) + [t.drive_steps] * R
        self.task_radices = np.array(radices, dtype=np.int64)
        own = ["location", "arm", "held"]
        left = [f"left_{c}" for c in t.colors]
        #: name of each entry of the task vector (own fields unprefixed, the other robot's prefixed ``other_``)
        self.task_fields = tuple(own + left + ["transit"] if R == 1 else
                                 own + [f"other_{f}" for f in own] + left + ["lock", "transit", "other_transit"])
        if mode == "skills":
            self.observation_space = spaces.Dict({
                "observation": vec,
                "task": spaces.MultiDiscrete(self.task_radices),
                "action_mask": spaces.Box(0, 1, (t.n_actions,), np.int8),
            })
            self.action_space = spaces.Discrete(t.n_actions)
        else:
            self.observation_space = vec
            lo = np.concatenate([[-WHEEL_MAX, -WHEEL_MAX], sk.ARM_LOW, [0.0]])
            hi = np.concatenate([[WHEEL_MAX, WHEEL_MAX], sk.ARM_HIGH, [1.0]])
            self.action_space = spaces.Box(lo, hi, dtype=np.float64)
        self._home = self.model.key("home").id
        #: wall-clock and CPU seconds spent inside mj_step (for the overhead benchmark)
        self.physics_seconds = 0.0
        self.physics_cpu_seconds = 0.0
        self._masks: dict = {}  # action masks by (role, busy, local state): the rules are fixed
        #: called after every control step when set (e.g. to record video frames inside long skills)
        self.tick_callback = None
        #: whether reset() has run (step() before it is an error)
        self.ready = False

    # --- episode --------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator) -> None:
        m, d, p = self.model, self.data, self.phys
        mujoco.mj_resetDataKeyframe(m, d, self._home)
        n = p.n_balls
        slots = np.asarray(self.layout.slots, dtype=float)
        order = rng.permutation(n)
        xy = slots[order] + rng.uniform(-0.01, 0.01, size=(n, 2))
        for i in range(n):
            a = p.ball_qadr[i]
            d.qpos[a:a + 3] = (xy[i, 0], xy[i, 1], self.layout.table_top + self.layout.ball_radius)
            d.qpos[a + 3:a + 7] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(m, d)
        self.claims.clear()
        for r in self.roles:
            self.runners[r] = sk.SkillRunner(p, r, self.task, self.dt, self.claims, places=self._current_places)
        self.time = 0.0
        self.steps = 0
        #: (role, action, valid, start time, duration in simulated seconds) of every finished skill
        self.skill_log: list[tuple[str, int, bool, float, float]] = []
        self._started: dict[str, tuple[int, bool, float]] = {}
        self.in_bin = np.full(n, -1, dtype=np.int64)
        self.fell = np.zeros(n, dtype=bool)
        self.last_holder = np.full(n, -1, dtype=np.int64)
        self.contact = _Contact()
        self.counts = {"collisions_minor": 0, "collisions_major": 0, "sorted_correctly": 0, "sorted_wrongly": 0,
                       "balls_fell": 0, "robot_contacts": 0}
        self.last_action = dict.fromkeys(self.roles)
        self.unstable: str | None = None
        self._summary = p.contacts()
        self._places = p.ball_places(self._summary)
        self._was_awake = self.data.body_awake[p.ball_body] != 0
        self._lost = bool((self._places == LOST).any())
        self._states = self._read_states()
        self.ready = True

    # --- physics and events ---------------------------------------------------------------
    def _advance(self, phi: np.ndarray) -> str:
        """Step ``frame_skip`` physics steps, then read the events; returns this tick's collision label."""
        t0, c0 = time.perf_counter(), time.process_time()
        mujoco.mj_step(self.model, self.data, self.frame_skip)
        self.physics_seconds += time.perf_counter() - t0
        self.physics_cpu_seconds += time.process_time() - c0
        self.time += self.dt
        p = self.phys
        s = p.contacts()
        self._summary = s
        label = "none"
        if s.n_held:
            held = s.held_by >= 0
            self.last_holder[held] = s.held_by[held]
        else:
            held = None
        # a ball is reclassified when it is awake, has just gone to sleep (it moved during this tick),
        # or its recorded place disagrees with the fingers (released, or grasped, without moving):
        # sleeping balls untouched since their last reading are skipped
        places = self._places
        awake = self.data.body_awake[p.ball_body] != 0
        stale = (places == GRIPPER) != (s.held_by >= 0)
        for i in np.flatnonzero(awake | self._was_awake | stale).tolist():
            place, inside, rest = p.classify_ball(i, s)
            places[i] = place
            if place == LOST:
                self._lost = True
            if rest >= 0 and self.in_bin[i] < 0:  # a ball comes to rest in a bin: the reward features
                self.in_bin[i] = rest
                c = int(p.ball_color[i])
                k = int(self.last_holder[i])
                if k >= 0:
                    phi[k, self.task.sort_feature[c, rest]] += 1.0
                self.counts["sorted_correctly" if c == rest else "sorted_wrongly"] += 1
            if s.floor_contact[i] and not self.fell[i] and inside < 0:
                self.fell[i] = True
                self.counts["balls_fell"] += 1
        self._was_awake = awake
        # robot-robot contact: minor when it ends in time with nothing lost, major when locked or a ball is lost
        c = self.contact
        if s.robots_touch:
            if not c.on:
                self.contact = c = _Contact(on=True, held0=tuple(np.flatnonzero(held)) if held is not None else ())
                self.counts["robot_contacts"] += 1
            c.duration += self.dt
            lost = any(s.held_by[i] < 0 and self.in_bin[i] < 0 for i in c.held0)
            if not c.major and (c.duration > LOCK_TIME or lost):
                c.major = True
                self.counts["collisions_major"] += 1
                label = "major"
        elif c.on:
            lost = any(s.held_by[i] < 0 and self.in_bin[i] < 0 for i in c.held0)
            if not c.major and lost:
                c.major = True
                self.counts["collisions_major"] += 1
                label = "major"
            elif not c.major:
                self.counts["collisions_minor"] += 1
                label = "minor"
            self.contact = _Contact()
        if self.unstable is None:
            # mj_step's own checks (mj_checkPos/Vel/Acc) raise a warning on any NaN/inf or huge value
            warn = p.warnings() if self.data.warning.number.any() else None
            if warn:
                what = ", ".join(warn)
                self.unstable = (f"simulation unstable at t={self.time:.3f} s: {what}; likely cause: an extreme "
                                 "action or a numerical blow-up; the episode is truncated")
            elif self._lost:
                gone = np.flatnonzero(places == LOST).tolist()
                self.unstable = (f"ball conservation violated at t={self.time:.3f} s: balls {gone} left the world; "
                                 "the episode is truncated")
            if self.unstable is not None:
                log.warning(self.unstable)
        if self.tick_callback is not None:
            self.tick_callback()
        return label

    def _current_places(self) -> np.ndarray:
        return self._places

    def _check_finite(self) -> None:
        """Belt and braces next to MuJoCo's warnings: a non-finite state ends the episode."""
        if self.unstable is None and not self.phys.finite_fast():
            self.unstable = (f"simulation unstable at t={self.time:.3f} s: non-finite state; likely cause: an "
                             "extreme action or a numerical blow-up; the episode is truncated")
            log.warning(self.unstable)

    @staticmethod
    def _worse(a: str, b: str) -> str:
        return a if _SEVERITY[a] >= _SEVERITY[b] else b

    def done(self) -> bool:
        """Every ball rests in a bin or on the floor (nothing on the table, in a hand or in flight)."""
        if ((self._places == TABLE) | (self._places == GRIPPER)).any():
            return False
        return bool(np.all((self.in_bin >= 0) | (self.fell & (self._places == FLOOR) & (self._speed() < 0.05))))

    def _speed(self) -> np.ndarray:
        v = self.data.qvel[self.phys.ball_vadr[:, None] + np.arange(3)[None, :]]
        return np.sqrt(np.sum(v * v, axis=1))

    # --- the two step kinds ---------------------------------------------------------------
    def check_actions(self, actions, live) -> dict:
        """Validate one step's actions before anything changes: a dict with exactly one action per
        live robot, each a valid action of its space (also for a robot busy with a skill, whose action
        is then ignored).  Returns them checked: ints (skills) or ``(clipped array, was clipped)``."""
        if not self.ready:
            raise RuntimeError("step() called before reset(): call reset(seed=...) first")
        live = list(live)
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict {{agent: action}} with one action per live agent {live}; "
                            f"got {type(actions).__name__} {actions!r}")
        unknown = sorted(set(actions) - set(live), key=str)
        if unknown:
            raise ValueError(f"actions for unknown or finished agents {unknown}; live agents: {live}")
        missing = [r for r in live if r not in actions]
        if missing:
            raise ValueError(f"every live agent must send an action (a busy robot's is validated, then ignored); "
                             f"missing {missing}; live agents: {live}")
        if self.mode == "skills":
            return {r: self.task.check_action(actions[r], who=f"robot {r!r}") for r in live}
        return {r: self.check_low_level(r, actions[r]) for r in live}

    def check_low_level(self, role: str, action) -> tuple[np.ndarray, bool]:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            a = None
        box = self.action_space
        if a is None:
            raise ValueError(f"low-level action of {role!r} must be {box.shape[0]} numbers [wheel_left, wheel_right, "
                             f"shoulder_yaw, shoulder_pitch, elbow, wrist, gripper]; got {action!r}")
        if a.shape != box.shape:
            raise ValueError(f"low-level action of {role!r} has shape {a.shape}, expected {box.shape} "
                             "([wheel_left, wheel_right, shoulder_yaw, shoulder_pitch, elbow, wrist, gripper])")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"low-level action of {role!r} is not finite: {a.tolist()}; NaN/inf actions are rejected")
        c = np.clip(a, box.low, box.high)
        return c, bool(np.any(c != a))

    def step_low_level(self, checked: dict[str, tuple[np.ndarray, bool]]):
        """One control step of the actions :meth:`check_actions` returned."""
        phi = np.zeros((len(self.roles), self.task.n_features))
        clipped = {}
        d = self.data
        for r, (a, cl) in checked.items():
            clipped[r] = cl
            act = self.phys.act[r]
            yaw = d.qpos[self.phys.qadr[r][2]]
            v = WHEEL_RADIUS * (a[0] + a[1]) / 2
            w = WHEEL_RADIUS * (a[1] - a[0]) / WHEEL_TRACK
            d.ctrl[act[0]], d.ctrl[act[1]], d.ctrl[act[2]] = sk.unicycle_to_ctrl(v, w, yaw)
            # arm servos move their set point at a bounded speed (as the Pincher's Dynamixels do)
            step = ARM_SERVO_SPEED * self.dt
            d.ctrl[act[3:7]] += np.clip(a[2:6] - d.ctrl[act[3:7]], -step, step)
            d.ctrl[act[7:9]] = sk.GRIP_CLOSED * a[6]
        label = self._advance(phi)
        self.steps += 1
        self._check_finite()
        self._states = self._read_states(self._places)
        return phi, label, clipped, self.dt

    def step_skills(self, actions: dict[str, int]):
        """Start the skill of every idle robot (actions checked by :meth:`check_actions`), then run
        control steps until one skill ends."""
        t = self.task
        phi = np.zeros((len(self.roles), t.n_features))
        started = {}
        for k, r in enumerate(self.roles):
            run = self.runners[r]
            if run.busy:
                continue
            a = actions[r]
            st = self._states[r]
            ok = bool(t.valid(a, st[0], st[1], st[2], st[3:3 + t.n_colors].sum(), st[-1]))
            run.start(a, ok, int(st[0]), st[1] == EXTENDED)
            started[r] = a
            self._started[r] = (a, ok, self.time)
            if a != t.NOOP:
                phi[k, t.ACTION_PENALTY] += 1.0
        t0 = self.time
        label = "none"
        runners = [self.runners[r] for r in self.roles]
        severity = _SEVERITY
        for _ in range(100000):
            ended = False
            for run in runners:
                ended |= run.tick()
            if ended or self.unstable is not None:
                break
            tick_label = self._advance(phi)
            if tick_label == "major":  # protective stop: both robots let go and retract
                for r, run in zip(self.roles, runners):
                    if not run.busy:
                        self._started[r] = (t.PICKUP, True, self.time)
                    run.release()
            if severity[tick_label] > severity[label]:
                label = tick_label
            for run in runners:
                run.ticked = False
            if self.time - t0 > 120.0:  # pragma: no cover - every skill has its own timeout
                break
        for r in self.roles:
            run = self.runners[r]
            if not run.busy and run.action is not None and run.finished_action is not None:
                self.last_action[r] = run.finished_action
                run.finished_action = None
                a, ok, t_start = self._started.pop(r)
                self.skill_log.append((r, a, ok, t_start, self.time - t_start))
        self.steps += 1
        self._check_finite()
        self._states = self._read_states(self._places)
        return phi, label, started, self.time - t0

    def _read_states(self, places: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Each robot's discrete state by the observer (a robot driving is en route, see :mod:`.observer`)."""
        t = self.task
        out = {}
        for r in self.roles:
            run = self.runners[r]
            drive = None
            a = run.action if run.busy else None
            if a is not None and t.action_kinds[a] in ("goto_table", "goto_bin") and self._started.get(r, (a, False))[1]:
                dest = t.TABLE if a == t.GOTO_TABLE else t.bin_location(a - 1)
                drive = (dest, run.elapsed / t.durations[a])
            out[r] = self.observer.local_state(r, self._summary, places, drive)
        return out

    # --- observation, mask, reward ----------------------------------------------------------
    def obs_vector(self, role: str) -> np.ndarray:
        """The observation vector of ``role`` (entries named by :func:`observation_names`)."""
        d, p = self.data, self.phys
        q0, v0 = self._q0[role], self._v0[role]
        out = self._obs_template.copy()
        yaw = float(d.qpos[q0 + 2])
        out[0:2] = d.qpos[q0:q0 + 2]
        out[2], out[3] = math.cos(yaw), math.sin(yaw)
        out[4:7] = d.qvel[v0:v0 + 3]
        out[7:11] = d.qpos[q0 + 3:q0 + 7]
        out[11:15] = d.qvel[v0 + 3:v0 + 7]
        out[15:17] = d.qpos[q0 + 7:q0 + 9]
        n, w = p.n_balls, 3 + self.task.n_colors
        out[17:17 + n * w].reshape(n, w)[:, :3] = p.ball_pos()
        if len(self.roles) == 2:
            o0 = self._q0[self.roles[1 - self.roles.index(role)]]
            oyaw = float(d.qpos[o0 + 2])
            out[-4:-2] = d.qpos[o0:o0 + 2]
            out[-2], out[-1] = math.cos(oyaw), math.sin(oyaw)
        return out

    def task_vector(self, role: str, rng: np.random.Generator | None = None) -> np.ndarray:
        """The discrete team (or solo) observation of ``role``: own fields, the other's, left, lock."""
        own = self._states[role]
        C = self.task.n_colors
        noisy = self.noise is not None and rng is not None
        if len(self.roles) == 1:
            v = own.copy()
        else:
            other = self._states[self.roles[1 - self.roles.index(role)]]
            lock = min(self.config.lock_steps, 1 if (self.contact.on and self.contact.major) else 0)
            v = np.concatenate([own[:3], other[:3], own[3:3 + C], [lock], own[-1:], other[-1:]])
            if noisy:  # the robot reads its own state reliably; noise is in what it sees of the other
                o = self.observer.misread_state(other[:3], self.task_radices[3:6], self.noise, rng)
                v[3:6] = o
                return np.minimum(v, self.task_radices - 1)
        if noisy and len(self.roles) == 1:
            v = self.observer.misread_state(v, self.task_radices, self.noise, rng)
        return np.minimum(v, self.task_radices - 1).astype(np.int64)

    def action_mask(self, role: str) -> np.ndarray:
        """1 where the action's precondition holds on the (noise-free) observed state; only noop while busy."""
        t = self.task
        busy = self.runners[role].busy
        key = (role, busy, tuple(self._states[role].tolist()))
        m = self._masks.get(key)
        if m is None:
            m = np.zeros(t.n_actions, dtype=np.int8)
            if busy:
                m[t.NOOP] = 1
            else:
                st = self._states[role]
                for a in range(t.n_actions):
                    m[a] = bool(t.valid(a, st[0], st[1], st[2], st[3:3 + t.n_colors].sum(), st[-1]))
            self._masks[key] = m
        return m.copy()

    def observation(self, role: str, rng: np.random.Generator | None = None):
        vec = self.obs_vector(role)
        if self.unstable is not None:  # the episode is over (truncated); never hand out NaN
            vec = np.nan_to_num(vec, nan=0.0, posinf=0.0, neginf=0.0)
        if self.mode == "low_level":
            return vec
        return {"observation": vec, "task": self.task_vector(role, rng), "action_mask": self.action_mask(role)}

    def reward(self, phi_row: np.ndarray) -> tuple[float, dict[str, float]]:
        """``phi @ weights`` and its terms by feature name (the reward is the sum of its terms)."""
        terms = {n: float(w * f) for n, w, f in zip(self.task.features, self.task.weights, phi_row) if f}
        return float(phi_row @ self.task.weights), terms

    def info(self, role: str, k: int, phi: np.ndarray, label: str, rng: np.random.Generator | None = None) -> dict:
        places = self._places
        run = self.runners[role]
        info = {
            "busy": run.busy,
            "skill": self.task.actions[run.action] if run.busy and run.action is not None else None,
            "action_mask": self.action_mask(role) if self.mode == "skills" else None,
            "elapsed_time": self.time,
            "features": phi[k].copy(),
            "collision": label,
            "robots_in_contact": bool(self._summary.robots_touch),
            "balls": dict(zip(BALL_PLACES, np.bincount(places, minlength=len(BALL_PLACES)).tolist())),
            "balls_in_bins": self.in_bin.copy(),
            "task_state": self._states[role].copy(),
            "last_action": self.last_action[role],
        }
        if len(self.roles) == 2:
            o = self.roles[1 - k]
            info["other_last_action"] = self.observer.misread_action(
                self.last_action[o], self.noise, rng) if rng is not None else self.last_action[o]
        info.update(self.counts)
        if self.unstable is not None:
            info["truncated_reason"] = self.unstable
        return info

    # --- rendering ------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            self._renderer = MujocoRenderer(self.model, self.data, width=self.width, height=self.height,
                                            camera_name=self.camera if self.render_mode == "rgb_array" else None)
        return self._renderer.render(self.render_mode)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


_ = (TABLE, GRIPPER, BIN)  # place codes re-exported for readers of this module
