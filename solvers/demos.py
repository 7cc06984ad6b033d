"""Demonstrations: the expert sorting the table, recorded as (state, action) pairs.

:func:`record_demonstration` runs an agent in ``BallSort-v0`` and records, per step, the flat
state the robot was in (``info["state"]``) and the action it chose (the *intended* action;
slips are part of the dynamics the learner knows).  An optional :class:`DemoNoise` makes
the observer misread some of them (the MuJoCo observer's sensor noise in team play is another
thing, :class:`sortenv.mujoco.observer.SensorNoise`).
:func:`record_physics_demonstration` does the same in ``BallSortMujoco-v0``, reading the physics
observer's discrete state, so one IRL reads demonstrations from either world.

File format (``.npz``, read with ``np.load(allow_pickle=False)``; never pickle), version 1:

==================  ==========  =====================================================
key                 dtype       content
==================  ==========  =====================================================
``format``          str         ``"ballsort-demonstrations"``
``version``         int64       ``1``
``states``          int64 (N,)  observed state index of each step
``actions``         int64 (N,)  observed action of each step
``true_states``     int64 (N,)  state before observation noise
``true_actions``    int64 (N,)  action before observation noise
``rewards``         float (N,)  reward received at each step (true weights)
``episode_starts``  int64 (E+1) offsets: episode ``e`` is steps ``[starts[e], starts[e+1])``
``final_states``    int64 (E,)  state after the last step of each episode
``terminated``      bool (E,)   whether the episode ended with the table sorted
``meta``            str         JSON: ``n_states``, ``n_actions``, ``config`` (TaskConfig
                                dict), ``noise``, ``seed``
==================  ==========  =====================================================

:meth:`Demonstrations.load` checks every key, dtype, shape and range and raises a
``ValueError`` that says what is wrong.  Files are written atomically (temporary file in
the same folder, then ``os.replace``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterator
from typing import Any

import numpy as np

from sortenv._io import atomic_write, read_npz

__all__ = ["FORMAT", "VERSION", "DemoNoise", "Demonstrations", "record_demonstration", "record_episodes",
           "record_camera_demonstration", "record_physics_demonstration"]

FORMAT = "ballsort-demonstrations"
VERSION = 1

_INT_KEYS = ("states", "actions", "true_states", "true_actions", "episode_starts", "final_states")


@dataclasses.dataclass(frozen=True)
class DemoNoise:
    """Observation noise of the watching robot on a recorded demonstration.

    Each recorded state is misread with probability ``p_state``: one of its fields, chosen
    uniformly, is read as a different value of that field drawn uniformly, redrawn until the
    tuple is a valid state of the model (a misread location, arm position, held ball or ball
    count).  Each recorded action is misread with probability ``p_action``: replaced by a
    different action drawn uniformly.  All draws come from the ``rng`` passed to :meth:`apply`.
    """

    p_state: float = 0.0
    """Probability that a recorded state is misread."""
    p_action: float = 0.0
    """Probability that a recorded action is misread."""

    def __post_init__(self) -> None:
        for f in ("p_state", "p_action"):
            v = getattr(self, f)
            if not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                raise ValueError(f"DemoNoise.{f}={v!r} is invalid: a probability in [0, 1]")

    def apply(self, model, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator):
        """Observed ``(states, actions)`` from the true ones; ``model`` gives the state codec."""
        states = np.array(states, dtype=np.int64)
        actions = np.array(actions, dtype=np.int64)
        n = states.size
        codec = model.codec
        flip_s = rng.random(n) < self.p_state
        flip_a = rng.random(n) < self.p_action
        for i in np.flatnonzero(flip_s):
            fields = codec.table[states[i]].copy()
            while True:
                f = int(rng.integers(len(codec.names)))
                r = int(codec.radices[f])
                if r < 2:
                    continue
                cand = fields.copy()
                cand[f] = (fields[f] + 1 + int(rng.integers(r - 1))) % r
                s = codec.state_of_full[int(cand @ codec.place)]
                if s >= 0:
                    states[i] = s
                    break
        A = model.n_actions
        k = int(flip_a.sum())
        actions[flip_a] = (actions[flip_a] + 1 + rng.integers(A - 1, size=k)) % A
        return states, actions

    def to_dict(self) -> dict[str, float]:
        return {"p_state": float(self.p_state), "p_action": float(self.p_action)}


@dataclasses.dataclass(frozen=True)
class Demonstrations:
    """Recorded episodes (see the module docstring for the arrays)."""

    states: np.ndarray
    actions: np.ndarray
    true_states: np.ndarray
    true_actions: np.ndarray
    rewards: np.ndarray
    episode_starts: np.ndarray
    final_states: np.ndarray
    terminated: np.ndarray
    n_states: int
    n_actions: int
    config: dict = dataclasses.field(default_factory=dict)
    noise: dict = dataclasses.field(default_factory=lambda: DemoNoise().to_dict())
    seed: int | None = None

    def __post_init__(self) -> None:
        _validate(self._arrays(), self.n_states, self.n_actions)

    @property
    def n_episodes(self) -> int:
        return int(self.episode_starts.size - 1)

    def __len__(self) -> int:
        return int(self.states.size)

    def episodes(self) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Observed ``(states, actions)`` of each episode."""
        b = self.episode_starts
        for e in range(self.n_episodes):
            yield self.states[b[e]:b[e + 1]], self.actions[b[e]:b[e + 1]]

    def subset(self, n: int) -> Demonstrations:
        """The first ``n`` episodes."""
        if not 1 <= n <= self.n_episodes:
            raise ValueError(f"subset({n}): this recording has {self.n_episodes} episodes")
        end = int(self.episode_starts[n])
        return dataclasses.replace(
            self, states=self.states[:end], actions=self.actions[:end], true_states=self.true_states[:end],
            true_actions=self.true_actions[:end], rewards=self.rewards[:end],
            episode_starts=self.episode_starts[:n + 1], final_states=self.final_states[:n],
            terminated=self.terminated[:n])

    def _arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in _INT_KEYS + ("rewards", "terminated")}

    def meta(self) -> dict[str, Any]:
        return {"n_states": int(self.n_states), "n_actions": int(self.n_actions), "config": self.config,
                "noise": self.noise, "seed": self.seed}

    # ------------------------------------------------------------------ files
    def save(self, path) -> None:
        """Write the versioned ``.npz`` atomically (temporary file + ``os.replace``)."""
        atomic_write(path, lambda fh: np.savez(fh, format=np.array(FORMAT), version=np.array(VERSION, dtype=np.int64),
                                               meta=np.array(json.dumps(self.meta(), sort_keys=True)), **self._arrays()),
                     binary=True, suffix=".npz.tmp")

    @classmethod
    def load(cls, path) -> Demonstrations:
        """Read and validate a file written by :meth:`save` (through :func:`sortenv._io.read_npz`: the
        file and the field are named in every error; never unpickles)."""
        path = os.fspath(path)
        data = read_npz(path, what="demonstrations file", format=FORMAT, versions=(VERSION,),
                        arrays={k: "iu" for k in _INT_KEYS} | {"rewards": "f", "terminated": "b", "meta": "U"})
        required = set(_INT_KEYS) | {"rewards", "terminated", "meta"}
        try:
            meta = json.loads(str(data["meta"]))
            n_states, n_actions = int(meta["n_states"]), int(meta["n_actions"])
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path!r}: the meta field is not valid JSON with n_states and n_actions ({exc})") from None
        arrays = {k: data[k] for k in required - {"meta"}}
        for k in _INT_KEYS:
            arrays[k] = arrays[k].astype(np.int64)
        return cls(**arrays, n_states=n_states, n_actions=n_actions, config=meta.get("config") or {},
                   noise=meta.get("noise") or DemoNoise().to_dict(), seed=meta.get("seed"))


def _validate(a: dict[str, np.ndarray], n_states: int, n_actions: int) -> None:
    N = a["states"].shape[0] if a["states"].ndim == 1 else -1
    for k in ("states", "actions", "true_states", "true_actions", "rewards"):
        if a[k].ndim != 1 or a[k].shape[0] != N:
            raise ValueError(f"demonstrations: field {k!r} has shape {a[k].shape}, expected ({N},) like 'states'")
    b = a["episode_starts"]
    if b.ndim != 1 or b.size < 2 or b[0] != 0 or b[-1] != N or np.any(np.diff(b) < 1):
        raise ValueError(f"demonstrations: episode_starts {b.tolist()[:10]} must rise strictly from 0 to the "
                         f"number of steps {N} (every episode non-empty)")
    E = b.size - 1
    for k in ("final_states", "terminated"):
        if a[k].shape != (E,):
            raise ValueError(f"demonstrations: field {k!r} has shape {a[k].shape}, expected ({E},), one per episode")
    for k in ("states", "true_states", "final_states"):
        if a[k].size and (a[k].min() < 0 or a[k].max() >= n_states):
            raise ValueError(f"demonstrations: field {k!r} holds states outside 0..{n_states - 1}")
    for k in ("actions", "true_actions"):
        if a[k].size and (a[k].min() < 0 or a[k].max() >= n_actions):
            raise ValueError(f"demonstrations: field {k!r} holds actions outside 0..{n_actions - 1}")
    if not np.all(np.isfinite(a["rewards"])):
        raise ValueError("demonstrations: field 'rewards' holds non-finite values")


def record_demonstration(env, agent, *, seed: int, n_episodes: int = 1, noise: DemoNoise | None = None,
                         rng: np.random.Generator | None = None) -> Demonstrations:
    """Record ``n_episodes`` of ``agent`` acting in ``env`` (``BallSort-v0``).

    The env is reset with ``seed`` for the first episode and unseeded after (one random
    stream over all episodes).  Each episode runs until it terminates (the table is sorted)
    or truncates.  Observation noise, if any, is drawn from ``rng`` (default
    ``np.random.default_rng([seed, 1])``, independent of the env's stream)."""
    base = env.unwrapped
    model = getattr(base, "model", None)
    if model is None:
        raise ValueError(f"record_demonstration needs BallSort-v0 (an env with .unwrapped.model), got {base!r}")
    return record_episodes(env, agent.act, lambda obs, info: int(info["state"]), model, seed=seed,
                           n_episodes=n_episodes, noise=noise, rng=rng)


def record_episodes(env, act, state_of, model, *, seed: int, n_episodes: int = 1, noise: DemoNoise | None = None,
                    rng: np.random.Generator | None = None, max_steps: int | None = None) -> Demonstrations:
    """The recording loop shared by both worlds: ``act(obs) -> action`` chooses, and
    ``state_of(obs, info) -> state index`` (of ``model``) reads what the watcher sees.

    An episode ends when the env terminates or truncates, or after ``max_steps`` steps (then
    it counts as truncated).  Noise is applied as in :func:`record_demonstration`."""
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, (int, np.integer)) or n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes!r} is invalid: expected a positive integer")
    states, actions, rewards, starts, finals, terms = [], [], [], [0], [], []
    for e in range(n_episodes):
        obs, info = env.reset(seed=int(seed) if e == 0 else None)
        s = state_of(obs, info)
        terminated = False
        k = 0
        while max_steps is None or k < max_steps:
            a = int(act(obs))
            obs, r, terminated, truncated, info = env.step(a)
            states.append(s)
            actions.append(a)
            rewards.append(float(r))
            s = state_of(obs, info)
            k += 1
            if terminated or truncated:
                break
        starts.append(len(states))
        finals.append(s)
        terms.append(bool(terminated))
    true_s = np.asarray(states, dtype=np.int64)
    true_a = np.asarray(actions, dtype=np.int64)
    obs_s, obs_a = true_s.copy(), true_a.copy()
    noise = noise if noise is not None else DemoNoise()
    if noise.p_state > 0 or noise.p_action > 0:
        rng = rng if rng is not None else np.random.default_rng([int(seed), 1])
        obs_s, obs_a = noise.apply(model, true_s, true_a, rng)
    config = model.config.to_dict() if hasattr(model.config, "to_dict") else {}
    return Demonstrations(states=obs_s, actions=obs_a, true_states=true_s, true_actions=true_a,
                          rewards=np.asarray(rewards, dtype=float), episode_starts=np.asarray(starts, dtype=np.int64),
                          final_states=np.asarray(finals, dtype=np.int64), terminated=np.asarray(terms, dtype=bool),
                          n_states=int(model.n_states), n_actions=int(model.n_actions), config=config,
                          noise=noise.to_dict(), seed=int(seed))


def record_physics_demonstration(env, agent, *, seed: int, n_episodes: int = 1, noise: DemoNoise | None = None,
                                 rng: np.random.Generator | None = None) -> Demonstrations:
    """Record ``n_episodes`` of ``agent`` (``agent.act(fields) -> action`` on the ``BallSort-v0``
    observation, i.e. ``obs["task"]``) acting in ``env`` (a skills-mode ``BallSortMujoco-v0``): per
    high-level step the observer's discrete state, encoded by the :class:`~sortenv.tabular.SoloModel`
    codec ``BallSort-v0`` uses, and the action chosen."""
    from sortenv.tabular import SoloModel

    base = env.unwrapped
    if getattr(base, "action_mode", None) != "skills":
        raise ValueError("record_physics_demonstration needs BallSortMujoco-v0 with action_mode='skills'")
    model = SoloModel(base.config)
    enc = model.codec.encode
    # the bare env class has no TimeLimit (gym.make adds one): stop at the configured step limit
    return record_episodes(env, lambda obs: agent.act(obs["task"]), lambda obs, info: enc(*obs["task"].tolist()), model,
                           seed=seed, n_episodes=n_episodes, noise=noise, rng=rng, max_steps=base.config.max_steps)


def record_camera_demonstration(env, agent, observer, *, seed: int, max_steps: int | None = None) -> Demonstrations:
    """One demonstration seen through a camera: ``agent`` (``act(team observation) -> action``, e.g.
    :class:`solvers.agents.ExpertAgent`) sorts the table alone in the two-robot skills env ``env``
    (``BallSortMujocoTeam``: :func:`sortenv.mujoco_team_v0.parallel_env`) while the learner waits at
    home and watches through ``observer`` (:class:`sortenv.mujoco.camera.CameraObserver` of ``env.sim``).

    The watcher does not know when the expert decides, so the demonstration is what it can segment: each
    change of the camera's reading of the expert (location, arm, held, balls left) is one step, its action
    the one whose intended effect explains the change (:func:`sortenv.mujoco.camera.explain`; waits and
    failed skills change nothing and are not seen).  ``true_states`` / ``true_actions`` are the noise-free
    physics observer's reading (the learner's team observation) of the same frames, and the action that
    explains its change between them; ``rewards`` are not seen (zeros)."""
    from sortenv.mujoco.camera import explain
    from sortenv.tabular import SoloModel

    sim = env.sim
    model = SoloModel(sim.config)
    fields = sim.task_fields
    other = [fields.index(f) for f in ("other_location", "other_arm", "other_held")]
    left = [i for i, f in enumerate(fields) if f.startswith("left_")]
    obs, _ = env.reset(seed=int(seed))
    cam = observer.reset()
    read = [(cam.location, cam.arm, cam.held, *cam.left.tolist())]
    true = [tuple(int(obs["learner"]["task"][i]) for i in other + left)]
    terminated = False
    for _ in range(max_steps if max_steps is not None else sim.config.max_steps):
        obs, _, terms, _, _ = env.step({"expert": int(agent.act(obs["expert"]["task"])), "learner": sim.task.NOOP})
        cam = observer.read()  # the frame after every skill, the last one's too
        read.append((cam.location, cam.arm, cam.held, *cam.left.tolist()))
        true.append(tuple(int(obs["learner"]["task"][i]) for i in other + left))
        if not env.agents:
            terminated = bool(terms.get("expert", False))
            break
    return _segmented(model, read, true, terminated, seed, explain)


def _segmented(model, read, true, terminated, seed, explain) -> Demonstrations:
    """The :func:`record_camera_demonstration` of the per-frame readings ``read`` and ``true`` (tuples of
    location, arm, held, balls left per color); a reading that differs from the two around it while they agree
    is taken as theirs (the recording is segmented after the episode, so it may look ahead), and readings that
    are no state of the model (a ball held while every ball of its color is read on the table) are skipped."""
    full = model.codec.state_of_full
    read = [read[k - 1] if 0 < k < len(read) - 1 and read[k - 1] == read[k + 1] != r else r
            for k, r in enumerate(read)]  # a one-frame glitch between two equal readings is a misreading
    ok = [k for k, r in enumerate(read) if full[model.codec.full_index(*r, 0)] >= 0]
    kept = [k for j, k in enumerate(ok) if j == 0 or read[k] != read[ok[j - 1]]]

    def states_actions(rows):
        s = np.asarray([model.codec.encode(*rows[k], 0) for k in kept], dtype=np.int64)
        a = np.asarray([explain(model.task, rows[k][:3], rows[n][:3]) for k, n in zip(kept, kept[1:])], dtype=np.int64)
        return s[:-1], a, int(s[-1])

    s, a, final = states_actions(read)
    ts, ta, _ = states_actions(true)
    config = model.config.to_dict() if hasattr(model.config, "to_dict") else {}
    return Demonstrations(states=s, actions=a, true_states=ts, true_actions=ta, rewards=np.zeros(len(s)),
                          episode_starts=np.array([0, len(s)], dtype=np.int64), final_states=np.array([final]),
                          terminated=np.array([terminated]), n_states=int(model.n_states), n_actions=int(model.n_actions),
                          config=config, noise=DemoNoise().to_dict(), seed=int(seed))
