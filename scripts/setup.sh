#!/usr/bin/env bash
# Set up rdmemory on a fresh machine (Python 3.11, pip, gcc): system GL libraries for headless
# MuJoCo rendering, a virtual environment in .venv, and the package with its dev tools.
set -euo pipefail
cd "$(dirname "$0")/.."

need_gl=0
ldconfig -p 2>/dev/null | grep -q "libEGL.so.1" || need_gl=1
ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1 || ls /usr/lib/*/dri/*_dri.so >/dev/null 2>&1 || need_gl=1
if [ "$need_gl" = 1 ]; then
  echo "setup: installing Mesa EGL/OSMesa for offscreen rendering"
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libegl1 libgl1-mesa-dri libosmesa6 >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  python3.11 -m venv .venv 2>/dev/null || python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# torch first, pinned: this spec resolves to the CPU wheel; a loose spec would pull a multi-GB CUDA build.
.venv/bin/python -c "import torch" 2>/dev/null || .venv/bin/python -m pip install -q "torch==2.13.0"
.venv/bin/python -m pip install -q -e ".[dev,rerun]"
echo "setup: ok ($(.venv/bin/python -c 'import mujoco; print("mujoco", mujoco.__version__)'))"
