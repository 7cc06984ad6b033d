"""What each robot observes: the continuous ``Box`` vector and the discrete task vector, by name.

* :func:`observation_names` names every entry of the ``Box`` observation vector; the
  :class:`Observation` writes each named group from a :class:`~sortenv.mujoco.physics.Physics`
  query (no offsets are written by hand: they are found from the names).
* :func:`task_fields` names the task vector's entries: alone, the solo discrete model's fields
  (:func:`sortenv.tabular.local_codec`: ``location, arm, held, left_<color>..., transit``);
  in a team, the discrete team env's observation ``[own location, arm, held, the other's,
  left_<color>..., lock, own transit, the other's transit]``, the other robot's fields prefixed
  ``other_``.  Their radices come from the same codec.
* Sensor noise (:class:`~sortenv.mujoco.observer.SensorNoise`) misreads the other robot's
  location, arm and held fields (a robot reads its own state reliably); alone, every field.

More than two robots (:class:`CrowdView`): the joint state is the crowd model's
(:meth:`sortenv.task.Task.crowd_fields`: each robot's ``location_<i>, arm_<i>, held_<i>``, the balls left,
the lock fields, each robot's ``transit_<i>``), and each robot's task vector is that joint state with the
robots renumbered from its own view (itself first, then the others in robot order): its fields are named
without a suffix, the ``k``-th other robot's prefixed ``other_<k>_``, and a bit set of robots (``locked``)
has its bits renumbered the same way.  The ``Box`` vector ends with each other robot's pose, ``other_<k>_x``...
"""

from __future__ import annotations

import math

import numpy as np

from sortenv.crowd import CrowdViews, robot_suffix
from sortenv.mujoco.observer import Observer, SensorNoise
from sortenv.mujoco.physics import Physics
from sortenv.mujoco.world import ARM_JOINTS, FINGER_JOINTS
from sortenv.task import TaskConfig

__all__ = ["CrowdView", "Observation", "observation_names", "observation_table", "task_fields"]

_POSE = ("x", "y", "cos_yaw", "sin_yaw")
#: fields of the other robot that sensor noise misreads (its transit is read from its drive, not seen)
NOISY_FIELDS = ("other_location", "other_arm", "other_held")


def observation_names(config: TaskConfig, n_robots: int) -> list[str]:
    """Name of each entry of the per-robot observation vector, in order."""
    own = ["base_x", "base_y", "base_cos_yaw", "base_sin_yaw", "base_vx", "base_vy", "base_yaw_rate"]
    own += [f"{j}_pos" for j in ARM_JOINTS] + [f"{j}_vel" for j in ARM_JOINTS]
    own += [f"{j}_pos" for j in FINGER_JOINTS]
    balls = []
    for i in range(config.n_balls):
        balls += [f"ball_{i}_x", f"ball_{i}_y", f"ball_{i}_z"] + [f"ball_{i}_is_{c}" for c in config.colors]
    if n_robots == 2:
        other = [f"other_{f}" for f in _POSE]
    else:  # alone: none; more than two: each other robot's, in robot order skipping the observer
        other = [f"other_{k}_{f}" for k in range(n_robots - 1) for f in _POSE]
    return own + balls + other


def observation_table(config: TaskConfig | None = None, n_robots: int = 2) -> str:
    """Markdown table of the observation vector (generated from :func:`observation_names`)."""
    names = observation_names(config if config is not None else TaskConfig(), n_robots)
    rows = ["| index | name |", "|---|---|"] + [f"| {i} | `{n}` |" for i, n in enumerate(names)]
    return "\n".join(rows)


def task_fields(local_fields: tuple[str, ...], n_robots: int) -> tuple[str, ...]:
    """Names of the task vector's entries, from a robot's local fields (the solo codec's names)."""
    if n_robots == 1:
        return tuple(local_fields)
    body = [f for f in local_fields if f != "transit"]
    robot = body[:3]
    assert robot == ["location", "arm", "held"] and local_fields[-1] == "transit", local_fields
    return tuple(robot + [f"other_{f}" for f in robot] + body[3:] + ["lock", "transit", "other_transit"])


def _span(names: list[str], first: str, n: int) -> slice:
    i = names.index(first)
    return slice(i, i + n)


class Observation:
    """Builds each robot's observations from a :class:`Physics` and an :class:`Observer`."""

    def __init__(self, physics: Physics, observer: Observer, config: TaskConfig, noise: SensorNoise | None):
        self.phys, self.observer, self.noise = physics, observer, noise
        self.roles = physics.roles
        R = len(self.roles)
        self.names = observation_names(config, R)
        n = self.names
        self._base, self._trig, self._vel = _span(n, "base_x", 2), _span(n, "base_cos_yaw", 2), _span(n, "base_vx", 3)
        self._arm, self._arm_vel = _span(n, f"{ARM_JOINTS[0]}_pos", 4), _span(n, f"{ARM_JOINTS[0]}_vel", 4)
        self._fingers = _span(n, f"{FINGER_JOINTS[0]}_pos", 2)
        C, nb = len(config.colors), physics.n_balls
        self._balls = _span(n, "ball_0_x", nb * (3 + C)) if nb else slice(0, 0)
        self._other = (_span(n, "other_x", 2), _span(n, "other_cos_yaw", 2)) if R == 2 else None
        self._others = [(_span(n, f"other_{k}_x", 2), _span(n, f"other_{k}_cos_yaw", 2)) for k in range(R - 1)] \
            if R > 2 else []
        self._template = np.zeros(len(n))
        self._template[self._balls].reshape(nb, 3 + C)[:, 3:] = np.eye(C)[physics.ball_color]
        self.crowd = CrowdView(observer, config, noise, R) if R > 2 else None
        if self.crowd is not None:
            self.fields, self.radices = self.crowd.fields, self.crowd.radices
            return
        # the task vector: names, radices and where each entry comes from in [own local, other local, lock]
        local = observer.fields
        self.fields = task_fields(local, R)
        L = len(local)
        src = {f: k for k, f in enumerate(local)}
        src.update({f"other_{f}": L + k for k, f in enumerate(local)})
        src["lock"] = 2 * L
        self._gather = np.array([src[f] for f in self.fields], dtype=np.int64)
        lock_radix = [config.lock_steps + 1]
        self.radices = np.concatenate([observer.radices, observer.radices, lock_radix])[self._gather] if R == 2 \
            else observer.radices.copy()
        self._noisy = np.array([self.fields.index(f) for f in NOISY_FIELDS]) if R == 2 else None

    def vector(self, role: str) -> np.ndarray:
        """The ``Box`` observation of ``role`` (entries named by :func:`observation_names`)."""
        p = self.phys
        out = self._template.copy()
        pose = p.base_pose(role)
        yaw = float(pose[2])
        out[self._base] = pose[:2]
        out[self._trig] = math.cos(yaw), math.sin(yaw)
        out[self._vel] = p.base_vel(role)
        out[self._arm] = p.arm_q(role)
        out[self._arm_vel] = p.arm_qvel(role)
        out[self._fingers] = p.finger_q(role)
        out[self._balls].reshape(p.n_balls, -1)[:, :3] = p.ball_pos()
        if self._other is not None:
            o = p.base_pose(self.roles[1 - self.roles.index(role)])
            oyaw = float(o[2])
            out[self._other[0]] = o[:2]
            out[self._other[1]] = math.cos(oyaw), math.sin(oyaw)
        if self._others:
            others = [r for r in self.roles if r != role]
            for (xy, trig), r in zip(self._others, others):
                o = p.base_pose(r)
                oyaw = float(o[2])
                out[xy] = o[:2]
                out[trig] = math.cos(oyaw), math.sin(oyaw)
        return out

    def task_vector(self, own: np.ndarray, other: np.ndarray | None, lock: int,
                    rng: np.random.Generator | None = None) -> np.ndarray:
        """The task vector (:attr:`fields`) from the robots' local states; with noise and ``rng``, misread."""
        top = self.radices - 1
        noisy = self.noise is not None and rng is not None
        if other is None:
            v = own.copy()
            if noisy:
                v = self.observer.misread_state(v, self.radices, self.noise, rng)
            return np.minimum(v, top).astype(np.int64)
        v = np.concatenate([own, other, [lock]])[self._gather]
        if noisy:
            v[self._noisy] = self.observer.misread_state(v[self._noisy], self.radices[self._noisy], self.noise, rng)
        return np.minimum(v, top).astype(np.int64)


class CrowdView:
    """More than two robots: the joint state (:meth:`sortenv.task.Task.crowd_fields`) from the robots'
    local states, and each robot's task vector, the joint state seen from it (module docstring)."""

    def __init__(self, observer: Observer, config: TaskConfig, noise: SensorNoise | None, n_robots: int):
        self.observer, self.noise, self.n = observer, noise, int(n_robots)
        F = observer.task.crowd_fields(self.n)
        #: the joint state's fields and radices (the crowd model's), robot ``i``'s fields suffixed ``_<i>``
        self.joint_fields, self.joint_radices = F, np.asarray(F.radices, dtype=np.int64)
        local = {f: k for k, f in enumerate(observer.fields)}
        self._plan = []  # per joint field: (what, robot, local index)
        for name in F.names:
            base, robot = robot_suffix(name, self.n)
            if robot is not None and base in local:
                self._plan.append(("local", robot, local[base]))
            elif robot is None and name in local:
                self._plan.append(("left", -1, local[name]))
            elif name == "lock":
                self._plan.append(("lock", -1, -1))
            elif name == "locked":
                self._plan.append(("locked", -1, -1))
            else:  # pragma: no cover - a field of the crowd model the physics does not read
                raise ValueError(f"the crowd model's field {name!r} has no reading in the MuJoCo observer "
                                 f"(fields: {list(F.names)})")
        self._lock_top = config.lock_steps
        #: a robot's task vector: the joint fields renamed from its view (:class:`sortenv.crowd.CrowdViews`, the
        #: discrete crowd env's observation too; same names and radices for every robot)
        self._views = CrowdViews(F, self.n)
        self.fields, self.radices = self._views.names, self._views.radices
        self._top = self.radices - 1
        self._noisy = np.array([i for i, f in enumerate(self.fields) if f.startswith("other_")
                                and f.split("_", 2)[2] in ("location", "arm", "held")], dtype=np.int64)

    def joint(self, states: list[np.ndarray], locked: tuple[int, ...]) -> np.ndarray:
        """The joint state from each robot's local state (robot order) and the robots whose arms are locked."""
        lock = min(self._lock_top, 1 if locked else 0)
        mask = sum(1 << r for r in locked)
        out = np.empty(len(self._plan), dtype=np.int64)
        for i, (what, r, j) in enumerate(self._plan):
            if what == "local":
                out[i] = states[r][j]
            elif what == "left":
                out[i] = states[0][j]
            elif what == "lock":
                out[i] = lock
            else:
                out[i] = mask
        return np.minimum(out, self.joint_radices - 1)

    def view(self, joint: np.ndarray, k: int, rng: np.random.Generator | None = None) -> np.ndarray:
        """Robot ``k``'s task vector (:attr:`fields`) from the joint state; with noise and ``rng``, misread."""
        v = self._views.view(joint, k)
        if self.noise is not None and rng is not None and len(self._noisy):
            v[self._noisy] = self.observer.misread_state(v[self._noisy], self.radices[self._noisy], self.noise, rng)
        return np.minimum(v, self._top).astype(np.int64)
