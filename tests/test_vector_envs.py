"""The batched envs (sortenv.vector, solvers.vector_envs) against the single envs, step by step.

Each batched env is run beside Gymnasium's own ``SyncVectorEnv`` over the single env, in every
autoreset mode, with the same seeds and actions: observations, rewards, terminations,
truncations and every info entry must be equal (bit for bit, floats included)."""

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
from sortenv.vector import BallSortVectorEnv, CsrSampler, TeamVectorEnv, UniformStreams

# short episodes, so that terminations and truncations (and so autoresets) happen in a short test
SHORT = TaskConfig(n_balls=3, max_steps=25)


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


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("observation", ["fields", "index"])
def test_ballsort_vector_matches_single_envs(mode, observation, rng):
    model = SoloModel(SHORT)
    n = 6
    batched = BallSortVectorEnv(n, SHORT, observation=observation, model=model, autoreset_mode=mode, block=5)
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


def test_disabled_autoreset_needs_reset_mask():
    env = BallSortVectorEnv(3, SHORT, autoreset_mode="Disabled")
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


def test_int32_columns_of_big_tables(rng, monkeypatch):
    """A big table keeps its columns as int32 (half the memory); the envs step it bit for bit as the
    single envs (here forced on a small table)."""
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
    solo = BallSortVectorEnv(n, SHORT, model=model, block=4)
    ref = SyncVectorEnv([lambda: BallSortEnv(SHORT, model=model)] * n)
    run_side_by_side(solo, ref, rng, 100, lambda r: r.integers(0, model.n_actions, n))


@pytest.mark.parametrize("dtype", [np.int32, np.uint8, np.int64])
def test_actions_of_any_integer_type(dtype, rng):
    """Actions of any integer type step the env alike (int64 is checked with one reduction, others
    are converted); a negative one is out of range whatever its type."""
    model = SoloModel(SHORT)
    envs = [BallSortVectorEnv(3, SHORT, model=model) for _ in range(2)]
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
