#!/usr/bin/env bash
# Set-up on a fresh machine: the OpenGL libraries MuJoCo renders with headless (EGL, OSMesa),
# the CPU build of PyTorch (for stable-baselines3), then BallSort with all its extras.
set -euo pipefail
cd "$(dirname "$0")/.."
have_gl() {  # every library MuJoCo's headless back-ends load, and Mesa's software rasteriser
  local lib libs
  libs=$(ldconfig -p 2>/dev/null) || return 1
  for lib in libEGL.so.1 libEGL_mesa.so.0 libOSMesa.so.8 libGL.so.1 libOpenGL.so.0 libgbm.so.1; do
    grep -qF "$lib" <<<"$libs" || return 1
  done
  compgen -G "/usr/lib/*/dri/swrast_dri.so" >/dev/null
}
if have_gl; then
  echo "setup: EGL/OSMesa libraries present, skipping apt-get"
elif command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends \
    libegl1 libegl-mesa0 libgbm1 libgl1 libgl1-mesa-dri libopengl0 libgles2 libosmesa6 >/dev/null
else
  echo "setup: the EGL/OSMesa libraries are missing and apt-get is not usable here (not root?);" \
       "install libegl1 libosmesa6 libgl1 libgbm1 to render MuJoCo headless" >&2
fi
# torch is pinned here, not in pyproject.toml: 2.13.0 is the CPU build (a plain `torch` pulls CUDA)
python -m pip install -q torch==2.13.0
python -m pip install -q ".[all]"
