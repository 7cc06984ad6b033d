"""The MuJoCo base shared by the team (PettingZoo) and solo (Gymnasium) envs: a thin orchestrator.

Like Gymnasium's ``mujoco_env.py`` this does loading, ``frame_skip``, ``dt``, state setting and
rendering once, and joins the parts that each own one responsibility (dm_control's Physics/Task
split):

* :mod:`~sortenv.mujoco.physics` -- named queries over the simulation (ball places, contacts,
  poses, actuator set points); nothing else reads the raw contact array or joint offsets;
* :mod:`~sortenv.mujoco.skills` -- the closed-loop skill controllers;
* :mod:`~sortenv.mujoco.events` -- reward events, falls, the collision state machine;
* :mod:`~sortenv.mujoco.observer` and :mod:`~sortenv.mujoco.observation` -- physics to the
  discrete task state, the observation vectors by name, sensor noise.

The leaves (:mod:`sortenv.mujoco_team_v0`, :mod:`sortenv.mujoco_solo`) only translate to their APIs.

Time is simulated seconds: one control step is ``frame_skip`` physics steps of
``model.opt.timestep`` = 0.005 s (``dt`` = 0.05 s in low-level mode, 0.1 s for the skill
controllers by default, :data:`DEFAULT_FRAME_SKIP`).  A low-level env step is one control step;
a skills env step runs control steps until at least one robot's skill ends.

Low-level action of one robot (``Box``, float64): ``[wheel_left, wheel_right]`` in rad/s
(TurtleBot-like differential drive: wheel radius :data:`WHEEL_RADIUS`, track :data:`WHEEL_TRACK`;
the base moves as that unicycle), the four arm joint position targets in rad (the servo set
points move towards them at :data:`ARM_SERVO_SPEED`; the bounds are the arm's joint limits in
``robot.xml``), and the gripper command in ``[0, 1]`` (0 open, 1 closed).  Out-of-range values
are **clipped** to the box (and ``info["action_clipped"]`` is set); a wrong shape, a value that
is not a number or a non-finite one raises ``ValueError``.

Every ball's place is right after every control step: a ball is read again when it is awake,
has just gone to sleep, or its recorded place disagrees with the fingers (sleeping balls
untouched since their last reading keep theirs; ``benchmarks/physics_soak.py`` checks it).
Simulation instability (a MuJoCo warning, a non-finite state) or a ball leaving the world ends
the episode as truncated with ``info["truncated_reason"]`` and a logged warning.
"""

from __future__ import annotations

import logging
import time

import mujoco
import numpy as np
from gymnasium import spaces

from sortenv.async_team import DEFAULT_TICK, TimeGrid
from sortenv.mujoco import skills as sk
from sortenv.mujoco.events import LOCK_TIME, Events
from sortenv.mujoco.observation import Observation, observation_names, observation_table
from sortenv.mujoco.observer import Observer, SensorNoise
from sortenv.mujoco.physics import BALL_PLACES, BIN, FLOOR, GRIPPER, LOST, TABLE, Physics
from sortenv.mujoco.scene import SceneConfig
from sortenv.mujoco.world import build_model
from sortenv.task import EXTENDED, Task, TaskConfig
from sortenv.team import SEVERITY

__all__ = ["LOCK_TIME", "MODES", "BallSortSim", "observation_names", "observation_table"]

log = logging.getLogger("sortenv.mujoco")

MODES = ("low_level", "skills")
#: how the learner reads the other robot and the table (see :meth:`BallSortSim.task_vector`)
OBSERVERS = ("physics", "camera")
#: physics steps per control step by mode: 0.05 s for low-level control, 0.1 s (10 Hz, a
#: typical ROS rate) for the skill controllers, whose Python then costs little next to the physics
DEFAULT_FRAME_SKIP = {"low_level": 10, "skills": 20}
WHEEL_RADIUS = 0.035
WHEEL_TRACK = 0.23
WHEEL_MAX = 15.0
ARM_SERVO_SPEED = 2.0
"""rad/s: in low-level mode an arm joint's set point moves towards its commanded target at most this fast."""
_ = (BIN, TABLE)  # place codes re-exported for readers of this module
TIMINGS = ("sync", "async")


def _check_timing(timing: str, mode: str, observer: str, roles, config: TaskConfig | None) -> None:
    if timing not in TIMINGS:
        raise ValueError(f"timing={timing!r} is invalid: one of {TIMINGS}")
    if timing == "sync":
        return
    ds = (config or TaskConfig()).drive_steps
    if mode != "skills" or len(roles) != 2 or observer != "physics" or ds != 1:
        raise ValueError(f"timing='async' needs the skills mode, two robots, the physics observer and "
                         f"TaskConfig.drive_steps=1 (a drive is one skill); got mode={mode!r}, {len(roles)} robot(s), "
                         f"observer={observer!r}, drive_steps={ds}")


class BallSortSim:
    """One world, its robots (``roles``) and one episode's bookkeeping."""

    def __init__(self, config: TaskConfig | None = None, *, roles: tuple[str, ...], mode: str = "skills",
                 frame_skip: int | None = None, noise: SensorNoise | None = None, render_mode: str | None = None,
                 width: int = 640, height: int = 480, camera: str = "perspective", scene: SceneConfig | None = None,
                 observer: str = "physics", timing: str = "sync", tick: float = DEFAULT_TICK):
        if mode not in MODES:
            raise ValueError(f"mode={mode!r} is invalid: choose one of {MODES}")
        if frame_skip is None:
            frame_skip = DEFAULT_FRAME_SKIP[mode]
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, int) or frame_skip < 1:
            raise ValueError(f"frame_skip={frame_skip!r} is invalid: a positive integer")
        if observer not in OBSERVERS or (observer == "camera" and len(roles) != 2):
            raise ValueError(f"observer={observer!r} is invalid: one of {OBSERVERS} ('camera' needs two robots: the "
                             "learner watches the expert through its mast cameras)")
        _check_timing(timing, mode, observer, roles, config)
        if mode != "skills" and config is not None and config.extra_slip:
            raise ValueError(f"extra_slip={config.extra_slip} replaces a skill by another; mode={mode!r} has no skills "
                             "(use mode='skills', or extra_slip=0)")
        if noise is not None and not isinstance(noise, SensorNoise):
            raise ValueError(f"noise={noise!r} is invalid: a sortenv.mujoco.observer.SensorNoise or None")
        self.task = Task(config)
        self.config = self.task.config
        self.mode, self.frame_skip, self.noise = mode, frame_skip, noise
        #: the look of the world (:class:`~sortenv.mujoco.scene.SceneConfig`; None: as the MJCF has it)
        self.scene = scene
        #: how the learner reads the expert and the table: "physics" (the observer) or "camera"
        #: (:class:`~sortenv.mujoco.camera.CameraObserver`, made at the first reset)
        self.observer_kind, self.watch, self._watch_key, self._seen = observer, None, None, None
        self.model, self.layout = build_model(self.config, roles, scene)
        self.data = mujoco.MjData(self.model)
        self.phys = Physics(self.model, self.data, self.layout)
        self.roles = self.layout.roles
        self.dt = self.model.opt.timestep * frame_skip
        self.observer = Observer(self.phys, self.task)
        self.obs = Observation(self.phys, self.observer, self.config, noise)
        self.events = Events(self.phys.ball_color, self.task.sort_feature, self.dt)
        self.claims: dict[str, int] = {}
        self.runners = {r: sk.SkillRunner(self.phys, r, self.task, self.dt, self.claims) for r in self.roles}
        self.render_mode, self.width, self.height, self.camera = render_mode, width, height, camera
        self._renderer = None  # the human-mode viewer
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self.obs_names = self.obs.names
        #: the task vector's entry names and radices (:mod:`sortenv.mujoco.observation`)
        self.task_fields, self.task_radices = self.obs.fields, self.obs.radices
        self._set_timing(timing, tick)
        self._build_spaces()
        #: wall-clock seconds spent inside mj_step (for the overhead benchmark); CPU seconds too when
        #: ``measure_cpu`` is set (off by default: reading the process CPU clock is a system call that
        #: costs 10 us to over 1 ms on a loaded VM, twice per control step; the benchmark times the
        #: physics' CPU by replaying the recorded controls instead)
        self.physics_seconds = 0.0
        self.physics_cpu_seconds = 0.0
        self.measure_cpu = False
        self._masks: dict = {}  # action masks by (role, busy, local state): the rules are fixed
        #: called after every control step when set (e.g. to record video frames inside long skills)
        self.tick_callback = None
        #: whether reset() has run (step() before it is an error)
        self.ready = False

    def _set_timing(self, timing: str, tick: float) -> None:
        #: "sync" or "async": with "async" the task vector is the async team env's observation
        #: (:mod:`sortenv.async_team_env`): a busy robot's own fields as they were when its skill
        #: started (its action takes effect when it ends), then each robot's running action and the
        #: ticks still to go on it on :attr:`grid`, read from the skill's progress
        self.timing = timing
        self.grid = TimeGrid(self.task.team_durations_from, tick, noop=self.task.NOOP) if timing == "async" else None
        if self.grid is not None:
            k = int(self.grid.ticks.max())
            self.task_fields = tuple(self.task_fields) + ("run", "rem", "other_run", "other_rem")
            self.task_radices = np.r_[self.task_radices, [self.task.n_actions + 1, k] * 2].astype(np.int64)
        self._at_start: dict[str, np.ndarray] = {}

    def _build_spaces(self) -> None:
        t, p = self.task, self.phys
        vec = spaces.Box(-np.inf, np.inf, (len(self.obs_names),), np.float64)
        if self.mode == "skills":
            self.observation_space = spaces.Dict({
                "observation": vec,
                "task": spaces.MultiDiscrete(self.task_radices),
                "action_mask": spaces.Box(0, 1, (t.n_actions,), np.int8),
            })
            self.action_space = spaces.Discrete(t.n_actions)
        else:
            self.observation_space = vec
            lo = np.concatenate([[-WHEEL_MAX, -WHEEL_MAX], p.arm_low, [0.0]])
            hi = np.concatenate([[WHEEL_MAX, WHEEL_MAX], p.arm_high, [1.0]])
            self.action_space = spaces.Box(lo, hi, dtype=np.float64)

    # --- what other code reads (the events' state) ----------------------------------------------
    @property
    def in_bin(self) -> np.ndarray:
        return self.events.in_bin

    @property
    def fell(self) -> np.ndarray:
        return self.events.fell

    @property
    def counts(self) -> dict[str, int]:
        return self.events.counts

    @property
    def contact(self):
        return self.events.contact

    # --- episode --------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, ball_xy: np.ndarray | None = None) -> None:
        """A new episode: the robots home, the balls at ``ball_xy`` (``(n_balls, 2)`` centres on the
        table's top, checked by :meth:`check_ball_xy`) or, by default, drawn from ``rng``."""
        p = self.phys
        p.reset_home()
        n = p.n_balls
        # the compact table's slots shuffled, or the long table's random places
        xy = self.layout.draw_balls(rng) if ball_xy is None else self.check_ball_xy(ball_xy)
        for i in range(n):
            p.place_ball(i, (xy[i, 0], xy[i, 1], self.layout.table_top + self.layout.ball_radius))
        mujoco.mj_forward(self.model, self.data)
        self.claims.clear()
        #: draws of TaskConfig.extra_slip (seeded from the episode's rng; none drawn when it is 0, so the
        #: default episodes take the random streams they always took)
        self._slip_rng = np.random.default_rng(rng.integers(2 ** 63)) if self.config.extra_slip else None
        for r in self.roles:
            self.runners[r] = sk.SkillRunner(p, r, self.task, self.dt, self.claims, places=self._current_places)
        self.time = 0.0
        self.steps = 0
        #: (role, action, valid, start time, duration in simulated seconds, location it started at) of
        #: every finished skill
        self.skill_log: list[tuple[str, int, bool, float, float, int]] = []
        self._started: dict[str, tuple[int, bool, float, int]] = {}
        self.events.reset()
        self.last_action = dict.fromkeys(self.roles)
        self.unstable: str | None = None
        self._summary = p.contacts()
        self._places = p.ball_places(self._summary)
        self._was_awake = p.balls_awake()
        self._any_was_awake = bool(self._was_awake.any())
        self._any_gripper = bool((self._places == GRIPPER).any())
        self._lost = bool((self._places == LOST).any())
        self._states = self._read_states()
        if self.observer_kind == "camera":
            if self.watch is None:
                from sortenv.mujoco.camera import CameraObserver

                self.watch = CameraObserver(self, watcher=self.roles[1])
            self._seen, self._watch_key = self.watch.reset(), (self.steps, self.time)
        self.ready = True

    def check_ball_xy(self, ball_xy) -> np.ndarray:
        """``ball_xy`` as ``(n_balls, 2)`` floats if every centre lies on the table's top, at least a
        ball's radius in from its edges; a ``ValueError`` naming what is wrong otherwise."""
        try:
            xy = np.asarray(ball_xy, dtype=float)
        except (TypeError, ValueError):
            xy = np.empty(0)
        n, half = self.phys.n_balls, np.asarray(self.layout.table_half) - self.layout.ball_radius
        if xy.shape != (n, 2) or not np.all(np.isfinite(xy)):
            raise ValueError(f"ball_xy has shape {xy.shape}: expected ({n}, 2), the finite (x, y) centre of each ball")
        off = np.any(np.abs(xy) > half, axis=1)
        if off.any():
            raise ValueError(f"ball_xy puts balls {np.flatnonzero(off).tolist()} off the table: each |x| <= {half[0]:.3f} "
                             f"and |y| <= {half[1]:.3f} m (the top's half extents less a ball's radius)")
        return xy

    # --- physics and events ---------------------------------------------------------------
    def _advance(self, phi: np.ndarray) -> str:
        """Step ``frame_skip`` physics steps, then read the events; returns this tick's collision label."""
        if self.measure_cpu:
            c0 = time.process_time()
        t0 = time.perf_counter()
        mujoco.mj_step(self.model, self.data, self.frame_skip)
        self.physics_seconds += time.perf_counter() - t0
        if self.measure_cpu:
            self.physics_cpu_seconds += time.process_time() - c0
        self.time += self.dt
        s = self._summary = self.phys.contacts()
        label = self.events.update(s, self._reclassify(s), phi)
        if self.unstable is None:
            self._check_stable()
        if self.tick_callback is not None:
            self.tick_callback()
        return label

    def _reclassify(self, s) -> list[tuple[int, int, int]]:
        """Read again the place of every ball that may have changed it (see the module docstring);
        ``(ball, bin footprint, bin it rests in)`` of each, for the events."""
        p, places = self.phys, self._places
        awake = p.balls_awake()
        any_awake = awake.any()
        if not (any_awake or self._any_was_awake or s.n_held or self._any_gripper):
            return []  # every ball asleep, none held nor recorded as held: nothing can have moved
        stale = (places == GRIPPER) != (s.held_by >= 0)
        out = []
        for i in np.flatnonzero(awake | self._was_awake | stale).tolist():
            place, inside, rest = p.classify(i, s)
            places[i] = place
            if place == LOST:
                self._lost = True
            out.append((i, inside, rest))
        self._was_awake, self._any_was_awake = awake, any_awake
        self._any_gripper = bool((places == GRIPPER).any())
        return out

    def _check_stable(self) -> None:
        # mj_step's own checks (mj_checkPos/Vel/Acc) raise a warning on any NaN/inf or huge value
        warn = self.phys.warnings() if self.phys.warned() else None
        if warn:
            self.unstable = (f"simulation unstable at t={self.time:.3f} s: {', '.join(warn)}; likely cause: an "
                             "extreme action or a numerical blow-up; the episode is truncated")
        elif self._lost:
            gone = np.flatnonzero(self._places == LOST).tolist()
            self.unstable = (f"ball conservation violated at t={self.time:.3f} s: balls {gone} left the world; "
                             "the episode is truncated")
        if self.unstable is not None:
            log.warning(self.unstable)

    def _current_places(self) -> np.ndarray:
        return self._places

    def _check_finite(self) -> None:
        """Belt and braces next to MuJoCo's warnings: a non-finite state ends the episode."""
        if self.unstable is None and not self.phys.finite_fast():
            self.unstable = (f"simulation unstable at t={self.time:.3f} s: non-finite state; likely cause: an "
                             "extreme action or a numerical blow-up; the episode is truncated")
            log.warning(self.unstable)

    def done(self, colors=None) -> bool:
        """Every ball rests in a bin or on the floor (nothing on the table, in a hand or in flight); with
        ``colors`` (color indices), every ball of those colors: a teammate that wants only some colors
        sorted is done when those are (the ad hoc benchmark's goal), whatever else is left on the table."""
        places, ev = self._places, self.events
        mine = slice(None) if colors is None else np.isin(self.phys.ball_color, np.asarray(colors, dtype=np.int64))
        if ((places[mine] == TABLE) | (places[mine] == GRIPPER)).any():
            return False
        rest = (ev.in_bin >= 0) | (ev.fell & (places == FLOOR) & (self.phys.ball_speed() < 0.05))
        return bool(np.all(rest[mine]))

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
        p = self.phys
        step = ARM_SERVO_SPEED * self.dt
        for r, (a, _) in checked.items():
            yaw = p.base_yaw(r)
            v = WHEEL_RADIUS * (a[0] + a[1]) / 2
            w = WHEEL_RADIUS * (a[1] - a[0]) / WHEEL_TRACK
            p.set_base_ctrl(r, *sk.unicycle_to_ctrl(v, w, yaw))
            # arm servos move their set point at a bounded speed (as the Pincher's Dynamixels do)
            arm = p.arm_ctrl(r)
            arm += np.clip(a[2:6] - arm, -step, step)
            p.set_grip_ctrl(r, p.grip_closed * a[6])
        label = self._advance(phi)
        self.steps += 1
        self._check_finite()
        self._states = self._read_states(self._places)
        return phi, label, {r: cl for r, (_, cl) in checked.items()}, self.dt

    def step_skills(self, actions: dict[str, int]):
        """Start the skill of every idle robot (actions checked by :meth:`check_actions`), then run
        control steps until one skill ends."""
        t = self.task
        phi = np.zeros((len(self.roles), t.n_features))
        started = self._start_skills(actions, phi)
        t0 = self.time
        label = "none"
        runners = [self.runners[r] for r in self.roles]
        severity = SEVERITY
        for _ in range(100000):
            ended = False
            for run in runners:
                ended |= run.tick()
            if ended or self.unstable is not None:
                break
            tick_label = self._advance(phi)
            if tick_label == "major":  # protective stop: the robots of each pair that collided let go and retract
                stopped = {k for pair in self.events.major_pairs for k in pair}
                for k, (r, run) in enumerate(zip(self.roles, runners)):
                    if k not in stopped:
                        continue
                    if not run.busy:
                        self._started[r] = (t.PICKUP, True, self.time, self._location(r))
                    run.release()
                    self._at_start[r] = self._released(r)
            if severity[tick_label] > severity[label]:
                label = tick_label
            for run in runners:
                run.ticked = False
            if self.time - t0 > 120.0:  # pragma: no cover - every skill has its own timeout
                break
        self._log_finished()
        self.steps += 1
        self._check_finite()
        self._states = self._read_states(self._places)
        return phi, label, started, self.time - t0

    def _start_skills(self, actions: dict[str, int], phi: np.ndarray) -> dict[str, int]:
        t = self.task
        i_loc, i_arm, i_held, i_tr = (self.observer.fields.index(f) for f in ("location", "arm", "held", "transit"))
        started = {}
        for k, r in enumerate(self.roles):
            run = self.runners[r]
            if run.busy:
                continue
            a = actions[r]
            if a != t.NOOP:
                phi[k, t.ACTION_PENALTY] += 1.0
            started[r] = a
            if self._slip_rng is not None:  # TaskConfig.extra_slip: another action is executed instead
                a = int(self._slip_rng.choice(t.n_actions, p=t.extra_slip[a]))
            st = self._states[r]
            ok = bool(t.valid(a, st[i_loc], st[i_arm], st[i_held], self.observer.left_total(st), st[i_tr]))
            run.start(a, ok, int(st[i_loc]), st[i_arm] == EXTENDED)
            self._at_start[r] = st
            self._started[r] = (a, ok, self.time, int(st[i_loc]))
        return started

    def _log_finished(self) -> None:
        for r in self.roles:
            run = self.runners[r]
            if not run.busy and run.action is not None and run.finished_action is not None:
                self.last_action[r] = run.finished_action
                run.finished_action = None
                a, ok, t_start, origin = self._started.pop(r)
                self.skill_log.append((r, a, ok, t_start, self.time - t_start, origin))

    def _location(self, role: str) -> int:
        """``role``'s location as the observer last read it."""
        return int(self._states[role][self.observer.fields.index("location")])

    def _read_states(self, places: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Each robot's discrete state by the observer (a robot driving is en route, see :mod:`.observer`)."""
        t = self.task
        out = {}
        left = self.observer.left(self._summary, places)  # the same table for both robots
        for r in self.roles:
            run = self.runners[r]
            drive = None
            a = run.action if run.busy else None
            if a is not None and t.action_kinds[a] in ("goto_table", "goto_bin") and self._started.get(r, (a, False))[1]:
                dest = t.TABLE if a == t.GOTO_TABLE else t.bin_location(a - 1)
                drive = (dest, run.elapsed / t.durations[a])
            out[r] = self.observer.local_state(r, self._summary, places, drive, left)
        return out

    # --- observation, mask, reward ----------------------------------------------------------
    def obs_vector(self, role: str) -> np.ndarray:
        """The observation vector of ``role`` (entries named by :func:`observation_names`)."""
        return self.obs.vector(role)

    def task_vector(self, role: str, rng: np.random.Generator | None = None) -> np.ndarray:
        """The discrete team (or solo) observation of ``role`` (:attr:`task_fields`); more than two robots:
        the joint state seen from ``role`` (:class:`~sortenv.mujoco.observation.CrowdView`)."""
        if len(self.roles) == 1:
            return self.obs.task_vector(self._states[role], None, 0, rng)
        if self.obs.crowd is not None:
            return self.obs.crowd.view(self.joint_state(), self.roles.index(role), rng)
        o = self.roles[1 - self.roles.index(role)]
        own, other = self._states[role], self._states[o]
        lock = min(self.config.lock_steps, 1 if self.events.locked else 0)
        if self.grid is not None:
            running = [self.running(r) for r in (role, o)]
            own, other = self._as_started((role, o), running)
            v = self.obs.task_vector(own, other, lock, rng)
            return np.r_[v, running[0], running[1]].astype(np.int64)
        if self.watch is not None and role == self.watch.watcher:  # what its camera saw (transit, lock: not seen)
            seen = self.camera_reading()
            own, other = own.copy(), other.copy()
            own[3:3 + self.task.n_colors] = seen.left
            other[:3] = seen.location, seen.arm, seen.held
        return self.obs.task_vector(own, other, lock, rng)

    def joint_state(self) -> np.ndarray:
        """More than two robots: the joint state, noise-free, in the crowd model's field order
        (:attr:`~sortenv.mujoco.observation.CrowdView.joint_fields`), read by the observer: each robot's local
        state, the balls left, and the robots whose arms a major contact under way has locked."""
        if self.obs.crowd is None:
            raise ValueError(f"joint_state() is the crowd model's state, for more than two robots; this world has "
                             f"{len(self.roles)} (two robots: task_vector(roles[0]) is the joint state)")
        locked = self.events.locked_robots()
        return self.obs.crowd.joint([self._states[r] for r in self.roles], locked)

    def abstract_state(self, role: str) -> dict[str, int]:
        """``role``'s own abstract state as the observer reads it, by name: ``location``, ``arm``, ``held``,
        ``transit`` and ``lock`` (1 while a major contact under way involving ``role`` locks its arm)."""
        st = self._states[role]
        f = self.observer.fields
        out = {n: int(st[f.index(n)]) for n in ("location", "arm", "held", "transit")}
        out["lock"] = int(self.roles.index(role) in self.events.locked_robots())
        return out

    def balls_left(self) -> dict[str, int]:
        """Balls left on the table per color, as the observer reads them."""
        st = self._states[self.roles[0]]
        return dict(zip(self.task.colors, st[self.observer.left_slice].tolist()))

    def running(self, role: str) -> tuple[int, int]:
        """``(run, rem)`` of ``role`` on :attr:`grid`: 0 and 0 when free, else ``1 + a`` for its running
        skill ``a`` and the ticks still to go on it (:meth:`sortenv.async_team.TimeGrid.remaining` of
        the skill's elapsed time)."""
        run = self.runners[role]
        if not run.busy or run.action is None or not self._started.get(role, (None, False))[1]:
            return 0, 0
        return 1 + run.action, self.grid.remaining(run.action, run.elapsed, self._started[role][3])

    def _released(self, role: str) -> np.ndarray:
        """``role``'s local state as its protective stop's retract starts: where it was, empty-handed."""
        st = self._states[role].copy()
        st[self.observer.fields.index("held")] = self.task.NOTHING
        return st

    def _as_started(self, roles, running) -> list[np.ndarray]:
        """The robots' local states as the async model holds them: a robot running a skill has its own
        fields (location, arm, held) as they were when it started, and a ball its running skill took
        off the table is still counted on the table (its close takes effect when it ends); ``running``:
        each robot's :meth:`running`."""
        f = self.observer.fields
        i_held, left, own = f.index("held"), self.observer.left_slice, [f.index(n) for n in ("location", "arm", "held")]
        states = [self._states[r].copy() for r in roles]
        for r, (run, _) in zip(roles, running):
            if not run:
                continue
            st, start = self._states[r], self._at_start[r]
            if start[i_held] == self.task.NOTHING and st[i_held] != self.task.NOTHING:
                for v in states:
                    v[left.start + st[i_held] - 1] += 1
            k = roles.index(r)
            states[k][own] = start[own]
        return states

    def camera_reading(self):
        """The camera observer's reading after the latest step (one frame per step, read when first asked)."""
        if self._watch_key != (self.steps, self.time):
            self._seen, self._watch_key = self.watch.read(), (self.steps, self.time)
        return self._seen

    def action_mask(self, role: str) -> np.ndarray:
        """1 where the action's precondition holds on the (noise-free) observed state; only noop while busy."""
        t = self.task
        busy = self.runners[role].busy
        st = self._states[role]
        key = (role, busy, tuple(st.tolist()))
        m = self._masks.get(key)
        if m is None:
            m = np.zeros(t.n_actions, dtype=np.int8)
            if busy:
                m[t.NOOP] = 1
            else:
                f = self.observer.fields
                loc, arm, held, tr = (st[f.index(n)] for n in ("location", "arm", "held", "transit"))
                for a in range(t.n_actions):
                    m[a] = bool(t.valid(a, loc, arm, held, self.observer.left_total(st), tr))
            self._masks[key] = m
        return m.copy()

    def observation(self, role: str, rng: np.random.Generator | None = None):
        vec = self.obs.vector(role)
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
        run = self.runners[role]
        info = {
            "busy": run.busy,
            "skill": self.task.actions[run.action] if run.busy and run.action is not None else None,
            "action_mask": self.action_mask(role) if self.mode == "skills" else None,
            "elapsed_time": self.time,
            "features": phi[k].copy(),
            "collision": label,
            "robots_in_contact": bool(self._summary.robots_touch),
            "balls": dict(zip(BALL_PLACES, np.bincount(self._places, minlength=len(BALL_PLACES)).tolist())),
            "balls_in_bins": self.events.in_bin.copy(),
            "task_state": self._states[role].copy(),
            "last_action": self.last_action[role],
        }
        if self.grid is not None:
            info["remaining_time"] = self.running(role)[1] * self.grid.tick
        if len(self.roles) == 2:
            o = self.roles[1 - k]
            info["other_last_action"] = self.observer.misread_action(
                self.last_action[o], self.noise, rng) if rng is not None else self.last_action[o]
            if self.watch is not None and role == self.watch.watcher:
                info["other_last_action"] = self.camera_reading().last_action
        info.update(self.events.counts)
        if len(self.roles) > 2:  # as the discrete crowd env's (sortenv.crowd_env)
            by, n = self.events.by_pair, len(self.roles)
            info["collisions_by_pair"] = {
                f"{self.roles[i]}/{self.roles[j]}": dict(zip(("minor", "major"), by.get((i, j), (0, 0))))
                for i in range(n) for j in range(i + 1, n)}
        if self.unstable is not None:
            info["truncated_reason"] = self.unstable
        return info

    # --- rendering ------------------------------------------------------------------------
    def render(self):
        """The frame of ``render_mode`` (``rgb_array``: ``(height, width, 3)`` uint8 from :attr:`camera`)."""
        if self.render_mode is None:
            return None
        if self.render_mode == "human":
            if self._renderer is None:
                from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

                self._renderer = MujocoRenderer(self.model, self.data, width=self.width, height=self.height)
            return self._renderer.render(self.render_mode)
        return self.camera_frame(self.camera, self.width, self.height)

    def camera_frame(self, camera: str, width: int, height: int) -> np.ndarray:
        """An RGB frame ``(height, width, 3)`` uint8 from the named camera, whatever ``render_mode`` is.

        One ``mujoco.Renderer`` per frame size is kept for the env's life (creating one costs far more
        than a frame: ``benchmarks/render_speed.py``), and it makes its own GL context current before
        drawing, so several envs render correctly in one process (Gymnasium's offscreen viewer does
        not: it draws into whichever context was made current last)."""
        r = self._renderers.get((width, height))
        if r is None:
            r = self._renderers[(width, height)] = mujoco.Renderer(self.model, height, width)
        r.update_scene(self.data, camera=camera)
        return r.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
        if self.watch is not None:
            self.watch.close()
            self.watch = None

