#!/usr/bin/env bash
# A separate virtual environment with the `imitation` library (1.0.1), for the side-by-side
# MaxEnt IRL timing of benchmarks/solver_speed.py (`--imitation-python PATH/bin/python`).
#
# imitation 1.0.1 pins gymnasium 0.29 and stable-baselines3 2.2, which the suite's own
# environment (gymnasium 1.x, stable-baselines3 2.x) cannot share, so it lives in its own venv,
# outside the repository.  The benchmark runs benchmarks/_imitation_worker.py with that
# interpreter; nothing from the venv is ever imported by BallSort.
#
# Usage: bash scripts/imitation_venv.sh [VENV_DIR]     (default /tmp/imitation-venv)
#        then: python -m benchmarks.solver_speed --imitation-python VENV_DIR/bin/python
#
# torch is installed FIRST and pinned: 2.13.0 is the CPU build; letting imitation's plain
# `torch` requirement pick a build would pull a multi-GB CUDA one.
set -euo pipefail
VENV="${1:-/tmp/imitation-venv}"
PYTHON="${PYTHON:-python3}"
IMITATION_VERSION="${IMITATION_VERSION:-1.0.1}"
if [ ! -x "$VENV/bin/python" ]; then
  "$PYTHON" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q torch==2.13.0
"$VENV/bin/python" -m pip install -q "imitation==$IMITATION_VERSION" torch==2.13.0
"$VENV/bin/python" - <<'PY'
import importlib.metadata as md
import imitation.algorithms.mce_irl  # noqa: F401  (fails here, not in the benchmark, if the install is broken)
import torch
print("imitation", md.version("imitation"), "| torch", torch.__version__, "| gymnasium", md.version("gymnasium"),
      "| numpy", md.version("numpy"))
PY
echo "ready: $VENV/bin/python"
