#!/usr/bin/env bash
# A separate virtual environment with Ray RLlib, for the multi-agent PPO baseline of
# benchmarks/rllib_team.py (`--rllib-python VENV_DIR/bin/python`).
#
# ray[rllib] 2.61 pins gymnasium 1.2.2 while BallSort requires gymnasium >= 1.4, so RLlib lives in its
# own venv, outside the repository.  The benchmark runs benchmarks/_rllib_worker.py with that
# interpreter; nothing from the venv is ever imported by BallSort.  BallSort itself goes into the venv
# with --no-deps (its code imports and steps under gymnasium 1.2.2; the check below fails the build if
# that ever stops being true), so pip does not try to replace RLlib's gymnasium.
#
# Usage: bash scripts/rllib_venv.sh [VENV_DIR]     (default /tmp/rllib-venv)
#        then: python -m benchmarks.rllib_team --rllib-python VENV_DIR/bin/python
#
# torch is installed FIRST and pinned: 2.13.0 is the CPU build; letting RLlib's plain `torch`
# requirement pick a build would pull a multi-GB CUDA one.
set -euo pipefail
VENV="${1:-/tmp/rllib-venv}"
PYTHON="${PYTHON:-python3}"
RAY_VERSION="${RAY_VERSION:-2.61.0}"
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q torch==2.13.0
"$VENV/bin/python" -m pip install -q "ray[rllib]==$RAY_VERSION" "pettingzoo>=1.28" scipy torch==2.13.0
# BallSort without its dependencies (its gymnasium>=1.4 pin would replace RLlib's 1.2.2); its other
# needs (numpy, scipy, pettingzoo) are installed above; mujoco is not needed by the discrete team env.
"$VENV/bin/python" -m pip install -q --no-deps "$REPO"
"$VENV/bin/python" - <<'PY'
import importlib.metadata as md

import ray.rllib.env.wrappers.pettingzoo_env  # noqa: F401  (fails here, not in the benchmark, if the install is broken)
import torch

import sortenv.discrete_team_v0 as team
from solvers.agents import ExpertAgent
from sortenv.task import TaskConfig

env = team.parallel_env(TaskConfig())
obs, infos = env.reset(seed=0)
expert = ExpertAgent(TaskConfig())
print("ray", md.version("ray"), "| torch", torch.__version__, "| gymnasium", md.version("gymnasium"),
      "| pettingzoo", md.version("pettingzoo"), "| numpy", md.version("numpy"), "| ballsort", md.version("ballsort"))
PY
echo "ready: $VENV/bin/python"
