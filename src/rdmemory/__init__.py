"""rdmemory: relational dynamics with object memory for planning about occluded objects."""

import os as _os

# MuJoCo reads MUJOCO_GL when it is first imported: choose a headless backend before that.
_os.environ.setdefault("MUJOCO_GL", "egl")
if _os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    _os.environ.setdefault("PYOPENGL_PLATFORM", _os.environ["MUJOCO_GL"])

__version__ = "0.1.0"
