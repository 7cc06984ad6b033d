"""The batched envs (sortenv.vector, solvers.vector_envs) against the single envs, step by step.

Each batched env is run beside Gymnasium's own ``SyncVectorEnv`` over the single env, in every
autoreset mode, with the same seeds and actions: observations, rewards, terminations,
truncations and every info entry must be equal (bit for bit, floats included)."""

import importlib.util
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import sortenv  # noqa: F401  (registers the ids)
from solvers.agents import ExpertAgent
from solvers.envs import LearnerRoleEnv
from solvers.vector_envs import LearnerRoleVectorEnv
from sortenv import discrete_team_v0
from sortenv.discrete_solo import BallSortEnv
from sortenv.tabular import SoloModel
from sortenv.task import TaskConfig
from sortenv.team import TeamModel
from sortenv.vector import BallSortVectorEnv, CsrSampler, TeamVectorEnv, UniformStreams, _compiled_solo_step, _solo_backend

# short episodes, so that terminations and truncations (and so autoresets) happen in a short test
SHORT = TaskConfig(n_balls=3, max_steps=25)

NO_NUMBA = importlib.util.find_spec("numba") is None
#: BallSortVectorEnv's backends; the numba one is skipped where numba is not installed (CI installs it with .[all])
BACKENDS = ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    NO_NUMBA, reason="numba is not installed (pip install 'ballsort[fast]'): only the numpy backend is tested"))]


def assert_info_equal(got: dict, want: dict, where: str) -> None:
    assert set(got) == set(want), f"{where}: keys {sorted(got)} != {sorted(want)}"
    for k, w in want.items():
        if k.startswith("_"):
            continue
        if isinstance(w, dict):
            assert_info_equal(got[k], w, f"{where}.{k}")
            continue
        mask = want["_" + k]
        np.testing.assert_array_equal(got["_" + k], mask, err_msg=f"{where}: mask of {k}")
        for i in np.flatnonzero(mask):
            g, v = got[k][i], w[i]
            assert np.array_equal(np.asarray(g), np.asarray(v)), f"{where}: {k}[{i}] = {g!r}, single env {v!r}"


def run_side_by_side(batched, reference, rng, steps: int, random_actions) -> int:
    """Step both with the same actions; returns how many episodes ended."""
    ob, ib = batched.reset(seed=7)
    orf, irf = reference.reset(seed=7)
    np.testing.assert_array_equal(ob, orf)
    assert_info_equal(ib, irf, "reset")
    ended = 0
    for t in range(steps):
        a = random_actions(rng)
        got, want = batched.step(a), reference.step(a)
        for name, g, w in zip(("obs", "reward", "terminated", "truncated"), got[:4], want[:4]):
            assert np.array_equal(g, w), f"step {t}: {name} {g} != single env {w}"
            assert np.asarray(g).dtype == np.asarray(w).dtype or name == "obs", f"step {t}: {name} dtype"
        assert_info_equal(got[4], want[4], f"step {t}")
        ended += int(np.sum(got[2] | got[3]))
    return ended


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("observation", ["fields", "index"])
def test_ballsort_vector_matches_single_envs(mode, observation, backend, rng):
    model = SoloModel(SHORT)
    n = 6
    batched = BallSortVectorEnv(n, SHORT, observation=observation, model=model, autoreset_mode=mode, block=5,
                                backend=backend)
    assert batched.backend == backend
    reference = SyncVectorEnv([lambda: BallSortEnv(SHORT, observation=observation, model=model)] * n,
                              autoreset_mode=mode)
    ended = run_side_by_side(batched, reference, rng, 300, lambda r: r.integers(0, model.n_actions, n))
    assert ended > 10  # the test went through many autoresets


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_learner_role_vector_matches_single_envs(mode, rng):
    team, expert = TeamModel(SHORT), ExpertAgent(SHORT)
    n = 5
    batched = LearnerRoleVectorEnv(n, SHORT, model=team, expert=expert, autoreset_mode=mode, block=3)
    reference = SyncVectorEnv([lambda: LearnerRoleEnv(SHORT, model=team, expert=expert)] * n, autoreset_mode=mode)
    ended = run_side_by_side(batched, reference, rng, 300, lambda r: r.integers(0, team.n_actions, n))
    assert ended > 10


def test_learner_role_vector_meets_collisions(rng):
    """The learner goes to the table and reaches while the expert works there: the interaction
    draws (outcome, then both moves) stay in step with the single env, collisions included."""
    cfg = TaskConfig(n_balls=4, max_steps=60)
    team, expert = TeamModel(cfg), ExpertAgent(cfg)
    n = 8
    batched = LearnerRoleVectorEnv(n, cfg, model=team, expert=expert, block=4)
    reference = SyncVectorEnv([lambda: LearnerRoleEnv(cfg, model=team, expert=expert)] * n)
    reach = [team.task.GOTO_TABLE, team.task.EXTEND, team.task.CLOSE, team.task.PICKUP]
    run_side_by_side(batched, reference, rng, 400, lambda r: r.choice(reach, n))
    _, _, _, _, info = batched.step(np.full(n, team.task.NOOP))
    assert (info["collisions_minor"] + info["collisions_major"]).sum() > 0, "no collision in 400 steps: the test saw none"


def test_team_vector_matches_parallel_env(rng):
    team = TeamModel(SHORT)
    n, A = 4, team.n_actions
    batched = TeamVectorEnv(n, SHORT, model=team, block=2)
    singles = [discrete_team_v0.parallel_env(SHORT, model=team) for _ in range(n)]
    obs, _ = batched.reset(seed=3)
    for i, e in enumerate(singles):
        o, _ = e.reset(seed=3 + i)
        np.testing.assert_array_equal(obs[i], [o["expert"], o["learner"]])
    done = np.zeros(n, dtype=bool)
    for t in range(300):
        a = rng.integers(0, A, (n, 2))
        obs, r, term, trunc, info = batched.step(a)
        for i, e in enumerate(singles):
            if done[i]:  # next-step autoreset: the single env is reset without a seed
                o, _ = e.reset()
                assert r[i] == 0.0 and not term[i] and not trunc[i]
            else:
                o, rr, tt, tr, inf = e.step({"expert": int(a[i, 0]), "learner": int(a[i, 1])})
                assert (r[i], term[i], trunc[i]) == (rr["learner"], tt["learner"], tr["learner"]), f"step {t} env {i}"
                assert info["collision"][i] == inf["learner"]["collision"]
                np.testing.assert_array_equal(info["action_mask"][i], [inf["expert"]["action_mask"],
                                                                       inf["learner"]["action_mask"]])
            np.testing.assert_array_equal(obs[i], [o["expert"], o["learner"]], err_msg=f"step {t} env {i}")
        done = term | trunc


def test_csr_sampler_is_the_scalar_table(rng):
    from sortenv.discrete_solo import SamplingTable

    P = TeamModel(SHORT).E_step
    rows = rng.integers(0, P.shape[0], 5000)
    u = rng.random(5000)
    u[:50] = 0.0  # the edges of the search
    u[50:100] = np.nextafter(1.0, 0.0)
    table = SamplingTable(P)
    np.testing.assert_array_equal(CsrSampler(P).sample(rows, u), [table.sample(int(k), float(x)) for k, x in zip(rows, u)])


def test_make_vec_gives_the_batched_envs():
    env = gym.make_vec("BallSort-v0", num_envs=64, vectorization_mode="vector_entry_point")
    assert isinstance(env.unwrapped, BallSortVectorEnv) and env.num_envs == 64
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs, info = env.reset(seed=0)
    assert obs.shape == (64, len(env.single_observation_space.nvec)) and info["action_mask"].shape == (64, 8)
    assert env.observation_space.contains(obs)
    team = gym.make_vec("BallSortTeam-v0", num_envs=3, vectorization_mode="vector_entry_point", config=SHORT)
    assert isinstance(team.unwrapped, LearnerRoleVectorEnv)
    assert team.action_masks().shape == (3, team.single_action_space.n)


@pytest.mark.parametrize("backend", BACKENDS)
def test_disabled_autoreset_needs_reset_mask(backend):
    env = BallSortVectorEnv(3, SHORT, autoreset_mode="Disabled", backend=backend)
    env.reset(seed=1)
    for _ in range(SHORT.max_steps):
        _, _, term, trunc, _ = env.step(np.full(3, env.task.NOOP))
    assert trunc.all() and not term.any()
    with pytest.raises(RuntimeError, match="reset_mask"):
        env.step(np.zeros(3, dtype=int))
    obs, _ = env.reset(options={"reset_mask": np.array([True, False, True])})
    with pytest.raises(RuntimeError, match=r"\[1\]"):
        env.step(np.zeros(3, dtype=int))


@pytest.mark.parametrize("bad, match", [
    (dict(num_envs=0), "num_envs"),
    (dict(observation="pixels"), "observation"),
    (dict(autoreset_mode="Sometimes"), "autoreset_mode"),
])
def test_bad_construction(bad, match):
    with pytest.raises(ValueError, match=match):
        BallSortVectorEnv(**{"num_envs": 2, **bad})


def test_bad_step_and_reset_input():
    env = BallSortVectorEnv(2, SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match="out of range"):
        env.step(np.array([0, 99]))
    with pytest.raises(ValueError, match="one per sub-env"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="out of range"):
        env.reset(options={"state": 10**6})
    with pytest.raises(ValueError, match="true expert"):
        LearnerRoleVectorEnv(2, SHORT, expert=ExpertAgent(SHORT, weights=np.zeros(len(SHORT.weights))))


def test_expert_act_many_is_act():
    team, expert = TeamModel(SHORT), ExpertAgent(SHORT)
    views = team.codec.table[:, team.swap_roles]  # the learner's views are team observations too
    np.testing.assert_array_equal(expert.act_many(views), [expert.act(o) for o in views])
    solo = SoloModel(SHORT).codec.table
    np.testing.assert_array_equal(expert.act_many(solo), [expert.act(o) for o in solo])
    with pytest.raises(ValueError, match="expected"):
        expert.act_many(solo[:, :3])


@pytest.mark.parametrize("block, ahead, copies, lockstep", [(1, 3, 1, False), (2, 3, 4, False), (5, 1, 8, False),
                                                         (256, 3, 2, False), (5, 1, 8, True), (4, 2, 2, True)])
def test_uniform_streams_are_each_generators_numbers(block, ahead, copies, lockstep, rng):
    """However far the streams are peeked and however unevenly they are consumed (0 up to ``ahead``
    numbers a step, or one each by ``next()``, the lockstep path; some streams reseeded on the way),
    each stream gives its own generator's numbers in order, the same in every column: the buffer is
    only a cache of each generator."""
    from gymnasium.utils import seeding

    n = 5
    streams = UniformStreams(n, block, ahead=ahead, copies=copies, lockstep=lockstep)
    ref, pending = [None] * n, [[] for _ in range(n)]  # each stream's generator, its numbers drawn not yet used

    def seed(i, value):
        streams.seed(i, value)
        ref[i], _ = seeding.np_random(value)
        pending[i] = []

    for i in range(n):
        seed(i, 100 + i)
    for t in range(300):
        if t % 97 == 50:
            seed(int(rng.integers(n)), 1000 + t)
        if t % 40 < 25:  # runs of next(): one number of every stream (or of a mask of them)
            mask = None if t % 40 < 20 else rng.random(n) < 0.5
            got = streams.next(None if mask is None else mask.astype(np.int64))
            for i in range(n):
                pending[i] += [ref[i].random() for _ in range(1 - len(pending[i]))]
                assert (got[i] == pending[i][0]).all(), f"step {t}: stream {i}, next()"
                pending[i] = pending[i][1 if mask is None or mask[i] else 0:]
            continue
        streams.ensure(ahead)
        peeked = [streams.peek(streams.pos + j) for j in range(ahead)]
        used = rng.integers(0, ahead + 1, n)
        for i in range(n):
            pending[i] += [ref[i].random() for _ in range(ahead - len(pending[i]))]
            for j in range(ahead):
                assert (peeked[j][i] == pending[i][j]).all(), f"step {t}: stream {i}, number {j} ahead"
            pending[i] = pending[i][used[i]:]
        streams.consume(used, ahead)
    assert streams.draw(np.array([1, 3])).shape == (2,)


def test_csr_sampler_takes_uniforms_in_columns(rng):
    """The samplers read a uniform repeated across columns (as UniformStreams gives it) as they read
    one per row, and ``entry`` indexes the flat columns."""
    P = TeamModel(SHORT).L_step
    sampler = CsrSampler(P)
    rows = rng.integers(0, P.shape[0], 2000)
    u = rng.random(2000)
    wide = np.repeat(u[:, None], sampler.cum.shape[1] + 3, axis=1)
    np.testing.assert_array_equal(sampler.sample(rows, wide), sampler.sample(rows, u))
    k, cols = sampler.draw(rows, u)
    np.testing.assert_array_equal(cols, sampler.columns.ravel()[k])
    np.testing.assert_array_equal(k // sampler.width, rows)


@pytest.mark.parametrize("backend", BACKENDS)
def test_int32_columns_of_big_tables(backend, rng, monkeypatch):
    """A big table keeps its columns as int32 (half the memory); the envs step it bit for bit as the
    single envs (here forced on a small table; BallSort-v0 with each backend)."""
    monkeypatch.setattr(CsrSampler, "INT32_ABOVE", 0)
    team, expert = TeamModel(SHORT), ExpertAgent(SHORT)
    assert CsrSampler(team.E_step).columns.dtype == np.int32
    n = 4
    batched = LearnerRoleVectorEnv(n, SHORT, model=team, expert=expert, block=3)
    reference = SyncVectorEnv([lambda: LearnerRoleEnv(SHORT, model=team, expert=expert)] * n)
    assert batched.state_index.dtype == np.int64
    run_side_by_side(batched, reference, rng, 100, lambda r: r.integers(0, team.n_actions, n))
    assert batched.state_index.dtype == np.int64
    model = SoloModel(SHORT)
    solo = BallSortVectorEnv(n, SHORT, model=model, block=4, backend=backend)
    assert solo._sampler.columns.dtype == np.int32
    ref = SyncVectorEnv([lambda: BallSortEnv(SHORT, model=model)] * n)
    run_side_by_side(solo, ref, rng, 100, lambda r: r.integers(0, model.n_actions, n))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dtype", [np.int32, np.uint8, np.int64])
def test_actions_of_any_integer_type(dtype, backend, rng):
    """Actions of any integer type step the env alike (int64 is checked with one reduction, others
    are converted); a negative one is out of range whatever its type."""
    model = SoloModel(SHORT)
    envs = [BallSortVectorEnv(3, SHORT, model=model, backend=backend) for _ in range(2)]
    for e in envs:
        e.reset(seed=5)
    for _ in range(40):
        a = rng.integers(0, model.n_actions, 3)
        got, want = envs[0].step(a.astype(dtype)), envs[1].step(a)
        for g, w in zip(got[:4], want[:4]):
            np.testing.assert_array_equal(g, w)
    for bad in (np.array([0, -1, 2]), np.array([0, -1, 2], dtype=np.int32), np.array([0, 2**40, 1])):
        with pytest.raises(ValueError, match="out of range"):
            envs[0].step(bad)
    team = TeamVectorEnv(2, SHORT, model=TeamModel(SHORT))
    team.reset(seed=0)
    with pytest.raises(ValueError, match="out of range"):
        team.step(np.array([[0, 1], [-3, 0]]))


def assert_same(got, want, where: str) -> None:
    """Equal values of the same types and dtypes, nested dicts and object arrays (``final_obs``) included."""
    assert type(got) is type(want), f"{where}: {type(got).__name__} != {type(want).__name__}"
    if isinstance(want, dict):
        assert list(got) == list(want), f"{where}: keys {list(got)} != {list(want)}"
        for k in want:
            assert_same(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, tuple):
        assert len(got) == len(want), f"{where}: length"
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same(g, w, f"{where}[{i}]")
    elif isinstance(want, np.ndarray) and want.dtype == object:
        assert got.shape == want.shape, f"{where}: shape"
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same(g, w, f"{where}[{i}]")
    elif isinstance(want, np.ndarray):
        assert got.dtype == want.dtype and np.array_equal(got, want), f"{where}: {got!r} != {want!r}"
    else:
        assert got == want, f"{where}: {got!r} != {want!r}"


def assert_same_streams(a: UniformStreams, b: UniformStreams, where: str) -> None:
    """The same numbers held at the same positions, and every generator in the same state: all later draws agree."""
    np.testing.assert_array_equal(a.pos, b.pos, err_msg=f"{where}: stream positions")
    np.testing.assert_array_equal(a._end, b._end, err_msg=f"{where}: stream ends")
    for i in range(len(a.generators)):
        held = slice(int(a.pos[i]), int(a._end[i]))
        np.testing.assert_array_equal(a._buf[held], b._buf[held], err_msg=f"{where}: stream {i}'s numbers")
        assert a.generators[i].bit_generator.state == b.generators[i].bit_generator.state, f"{where}: generator {i}"


@pytest.mark.skipif(NO_NUMBA, reason="numba is not installed (pip install 'ballsort[fast]'): nothing to compare")
@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_numba_backend_is_the_numpy_backend(mode, rng):
    """Thousands of random steps of both backends side by side, with autoresets, seeded and partial
    resets and (in the disabled mode) the caller's resets: every output the same, bit for bit, and the
    same uniforms consumed, so that numpy steps after numba steps continue both alike."""
    model, n = SoloModel(SHORT), 16
    nb, ref = (BallSortVectorEnv(n, SHORT, model=model, autoreset_mode=mode, block=7, backend=b)
               for b in ("numba", "numpy"))
    assert (nb.backend, ref.backend) == ("numba", "numpy")
    assert_same(nb.reset(seed=11), ref.reset(seed=11), "reset")
    done = np.zeros(n, dtype=bool)
    for t in range(3050):
        if t == 3000:
            assert_same_streams(nb._streams, ref._streams, "after 3000 steps")
            nb.backend, nb._kernel = _solo_backend("numpy")  # on with numpy from where numba left off
        if t % 700 == 699:  # a seeded reset of some sub-envs, one of them started elsewhere
            mask = (rng.random(n) < 0.5) | done
            mask[t % n] = True
            options = {"reset_mask": mask, "state": rng.integers(0, model.n_states, n)}
            assert_same(nb.reset(seed=t, options=options), ref.reset(seed=t, options=options), f"reset at {t}")
        elif mode is AutoresetMode.DISABLED and done.any():
            options = {"reset_mask": done.copy()}
            assert_same(nb.reset(options=options), ref.reset(options=options), f"reset at {t}")
        a = rng.integers(0, model.n_actions, n)
        got, want = nb.step(a), ref.step(a)
        assert_same(got, want, f"step {t} ({nb.backend})")
        done = got[2] | got[3]


def test_bad_backend(monkeypatch):
    for bad in ("cuda", "Numba", None, 1):
        with pytest.raises(ValueError, match=r"backend=.* is invalid: allowed 'numpy', 'numba', 'auto'"):
            BallSortVectorEnv(2, SHORT, backend=bad)
    env = gym.make_vec("BallSort-v0", num_envs=2, vectorization_mode="vector_entry_point", backend="numpy")
    assert env.unwrapped.backend == "numpy"
    _compiled_solo_step.cache_clear()
    monkeypatch.setitem(sys.modules, "numba", None)  # numba not importable
    try:
        with pytest.raises(ImportError, match=r"pip install 'ballsort\[fast\]'"):
            BallSortVectorEnv(2, SHORT, backend="numba")
        assert BallSortVectorEnv(2, SHORT).backend == "numpy"  # auto falls back
    finally:
        _compiled_solo_step.cache_clear()


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
@pytest.mark.parametrize("make", [lambda: BallSortVectorEnv(8, TaskConfig(n_balls=4), backend="numpy"),
                                  lambda: TeamVectorEnv(8, TaskConfig(n_balls=4))], ids=["solo", "team"])
def test_a_copy_steps_as_the_original(make, how):
    """The counters' and the uniforms' standing views are views of the copy's own arrays again
    (a copy that kept them as separate arrays counted sorts into arrays the info never read)."""
    import copy
    import pickle

    env = make()
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def act(e, r):
        m = e.action_masks()
        if m.ndim == 3:  # the team: one action per robot
            return np.stack([np.where(m[:, k], r.random(m[:, k].shape), -1).argmax(1) for k in range(2)], 1)
        return np.where(m, r.random(m.shape), -1).argmax(1)

    for _ in range(7):
        env.step(act(env, rng))
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    rng2 = copy.deepcopy(rng)
    for _ in range(300):
        a, b = env.step(act(env, rng)), twin.step(act(twin, rng2))
        for x, y in zip(a[:4], b[:4]):
            np.testing.assert_array_equal(x, y)
        assert a[4].keys() == b[4].keys()
        for k in a[4]:
            if isinstance(a[4][k], dict):
                for kk in a[4][k]:
                    np.testing.assert_array_equal(a[4][k][kk], b[4][k][kk])
            else:
                np.testing.assert_array_equal(a[4][k], b[4][k], err_msg=k)
