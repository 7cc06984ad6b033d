"""The method as a library: the five-line use from outside the checkout, the Plan's file format and
its validating reader, the phases as functions."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

from solvers import method
from solvers.method import Plan
from solvers.worlds import REFERENCE_AGENTS, DiscreteWorld
from sortenv._io import ArtifactError
from sortenv.task import TaskConfig

ROOT = Path(__file__).resolve().parents[1]
SMALL = TaskConfig(n_balls=4)

FIVE_LINES = """
from solvers.method import plan
from solvers.worlds import DiscreteWorld
from sortenv import TaskConfig

world = DiscreteWorld(TaskConfig(n_balls=4))
p = plan(world, seed=0, episodes=200)                  # watch, IRL, interaction learning, best response
runs = world.run_trials(p, trials=5, seed=0)           # the expert alone, the team, the naive teammate, the oracle
print({agent: sum(r["time"] for r in rs) / len(rs) for agent, rs in runs.items()})
"""


@pytest.fixture(scope="module")
def small_plan():
    return method.plan(DiscreteWorld(SMALL), seed=0, episodes=100, log=lambda *a: None)


def test_the_method_in_five_lines_from_outside_the_checkout(tmp_path):
    """The README's example, run as written by a fresh interpreter whose working folder is not the checkout."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))  # the packages the wheel ships, without the checkout as cwd
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(FIVE_LINES)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    times = eval(out.stdout.strip().splitlines()[-1])  # noqa: S307 - the dict the example prints
    assert set(times) == set(REFERENCE_AGENTS)
    assert times["team"] < times["solo"] and times["oracle"] <= times["team"] * 1.2
    assert not list(tmp_path.iterdir()), "the library writes nothing unless asked"


def test_the_plan_saves_and_loads_exactly(small_plan, tmp_path):
    p = small_plan
    assert p.world == "discrete" and p.config == SMALL and p.weights.shape == (len(SMALL.weights),)
    S = p.br_policy.shape
    assert p.br_V.shape == p.expert_learned.shape == p.oracle_policy.shape == S
    p.save(tmp_path / "plan.npz")
    q = Plan.load(tmp_path / "plan.npz")
    for k in ("weights", "irl_policy", "expert_learned", "counts", "br_policy", "br_V", "oracle_policy"):
        np.testing.assert_array_equal(getattr(q, k), getattr(p, k), err_msg=k)
    assert q.config == p.config and q.counts_prior == p.counts_prior and q.collision_cost == p.collision_cost
    assert json.dumps(q.info, sort_keys=True) == json.dumps(json.loads(json.dumps(p.info)), sort_keys=True)
    with zipfile.ZipFile(tmp_path / "plan.npz") as z:  # plain arrays only: nothing to unpickle
        assert all(not z.read(n).startswith(b"\x80") for n in z.namelist())
    with pytest.raises(dataclasses_frozen_error()):
        p.world = "mujoco"


def dataclasses_frozen_error():
    import dataclasses

    return dataclasses.FrozenInstanceError


def _write(path: Path, **arrays) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def test_the_plan_reader_names_the_file_and_the_field(small_plan, tmp_path):
    """Issue 11: empty, truncated, wrongly typed, wrongly versioned (the string "1") plans raise
    ArtifactError (a ValueError) naming the file, the field and what was expected."""
    good = tmp_path / "good.npz"
    small_plan.save(good)
    with np.load(good) as z:
        fields = {k: z[k] for k in z.files}
    cases = {
        "empty.npz": (lambda p: p.write_bytes(b""), "plan file is empty"),
        "truncated.npz": (lambda p: p.write_bytes(good.read_bytes()[: good.stat().st_size // 2]), "truncated or corrupted"),
        "version_string.npz": (lambda p: _write(p, **fields | {"version": np.array("1")}),
                               r"version is '1' \(str\), expected an integer"),
        "other_format.npz": (lambda p: _write(p, **fields | {"format": np.array("ballsort.interaction_counts")}),
                             "format is 'ballsort.interaction_counts', expected 'ballsort.plan'"),
        "weights_type.npz": (lambda p: _write(p, **fields | {"weights": np.array(["a", "b"])}),
                             "field 'weights' has dtype <U1, expected kind 'f'"),
        "no_policy.npz": (lambda p: _write(p, **{k: v for k, v in fields.items() if k != "br_policy"}),
                          "field 'br_policy' is missing"),
        "shapes.npz": (lambda p: _write(p, **fields | {"br_V": fields["br_V"][:-1]}),
                       "field 'br_V' has shape"),
        "meta.npz": (lambda p: _write(p, **fields | {"meta": np.array("{not json")}),
                     "field 'meta' is not the plan's JSON record"),
    }
    for name, (make, expected) in cases.items():
        path = tmp_path / name
        make(path)
        with pytest.raises(ArtifactError, match=expected) as err:
            Plan.load(path)
        assert str(path) in str(err.value), name
    with pytest.raises(FileNotFoundError, match="no plan at"):
        Plan.load(tmp_path / "missing.npz")


def test_the_phases_are_functions_with_explicit_seeds(small_plan):
    from sortenv.tabular import SoloModel
    from sortenv.team import TeamModel

    world = DiscreteWorld(SMALL)
    seeds = method.PhaseSeeds.of(0)
    assert seeds == method.PhaseSeeds.of(0) and seeds.demo != seeds.learn
    solo, team = SoloModel(SMALL), TeamModel(SMALL)
    demo = method.watch(world, solo, seeds=seeds)
    irl, ile, div = method.learn_reward(solo, demo)
    np.testing.assert_array_equal(irl.weights, small_plan.weights)
    counts, out = method.learn_interactions(world, team, strategy="random", episodes=100, seeds=seeds)
    np.testing.assert_array_equal(counts.counts, small_plan.counts)
    assert out["interacting"] == counts.counts.sum() == len(out["events"])
    br, _ = method.best_respond(team, irl.weights, irl.policy, counts)
    np.testing.assert_array_equal(br.policy, small_plan.br_policy)
    with pytest.raises(ValueError, match="exploration='smart'"):
        method.plan(world, exploration="smart")
