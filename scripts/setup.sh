#!/usr/bin/env bash
# Set-up on a fresh machine: the OpenGL libraries MuJoCo renders with headless (EGL, OSMesa),
# the CPU build of PyTorch (for stable-baselines3), then BallSort with all its extras.
set -euo pipefail
cd "$(dirname "$0")/.."
if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends \
    libegl1 libegl-mesa0 libgbm1 libgl1 libgl1-mesa-dri libopengl0 libgles2 libosmesa6 >/dev/null
fi
# torch is pinned here, not in pyproject.toml: 2.13.0 is the CPU build (a plain `torch` pulls CUDA)
python -m pip install -q torch==2.13.0
python -m pip install -q ".[all]"
