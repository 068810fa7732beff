import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco
import rdmemory  # noqa: E402,F401
