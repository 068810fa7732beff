"""Recorded RGB-D sequences: the format a real camera's frames come in, reading it, and a rendered sample.

A sequence directory holds::

    camera.json    {"width": W, "height": H, "fx", "fy", "cx", "cy": pixels,
                    "depth_scale": metres per depth unit (0.001 = millimetres),
                    "T_base_camera": 4x4 pose of the camera in the robot base frame,
                                     OpenCV axes (x right, y down, z forward)}
    color/000000.png ...   8-bit RGB, H x W
    depth/000000.png ...   16-bit single-channel depth along the optical axis; 0 = no reading
    actions.json   [{"frame": k, "skill": "push" | "pick_and_place" | "pick_and_dump",
                     "point": [x, y, z] (base frame: a point on the object acted on),
                     "params": [...] (as in docs/dataset.md)}, ...]
                   action k was executed between frames k-1 and k
    joints.json    optional: [[9 joint positions] per frame]; without it every frame is taken with the arm
                   at home (as the simulator's key frames are)

Every frame is a key frame. Reading checks all of it up front and names the file and field at fault, so a
bad recording fails before any tracking is done.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rdmemory.data.schema import DatasetError
from rdmemory.sim.robot import HOME_Q
from rdmemory.vocabulary import SKILLS

N_PARAMS = 2  # every skill: push (heading, length), pick_and_place and pick_and_dump (x, y)
HOME_JOINTS = np.r_[HOME_Q, 0.04, 0.04]  # arm at home, gripper open


@dataclass(frozen=True)
class SampleSequenceConfig:
    """What ``rdmemory sample-sequence`` does: a short recorded-format RGB-D sequence rendered by the simulator."""

    out: str  # directory to write the sequence into
    seed: int = 4  # the scene and its actions
    format: str = "folder"  # folder (PNGs and JSON) or a ROS 2 bag: mcap or sqlite3

    def __post_init__(self) -> None:
        if self.format not in ("folder", "mcap", "sqlite3"):
            raise ValueError(f"format must be folder, mcap or sqlite3, got {self.format!r}")


class RecordingError(DatasetError):
    """A recorded sequence that cannot be read; the message names the file and the field."""


@dataclass(frozen=True)
class CameraModel:
    """Pinhole intrinsics (pixels), depth units and the camera pose in the robot base frame (OpenCV axes)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float
    T_base_camera: np.ndarray  # (4, 4)

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx,
                "cy": self.cy, "depth_scale": self.depth_scale, "T_base_camera": self.T_base_camera.tolist()}

    def unproject(self, depth_units: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Base-frame points (P, 3) of the pixels with a depth reading, and their flat pixel indices (P,)."""
        z = depth_units.astype(np.float64).reshape(-1) * self.depth_scale
        valid = np.flatnonzero(z > 0)
        v, u = np.divmod(valid, self.width)
        zc = z[valid]
        cam = np.stack([(u + 0.5 - self.cx) / self.fx * zc, (v + 0.5 - self.cy) / self.fy * zc, zc], axis=1)
        r, t = self.T_base_camera[:3, :3], self.T_base_camera[:3, 3]
        return (cam @ r.T + t).astype(np.float32), valid

    def project(self, point: np.ndarray) -> tuple[float, float] | None:
        """Pixel (u, v) of a base-frame point (3,), the inverse of :meth:`unproject`; None behind the camera."""
        r, t = self.T_base_camera[:3, :3], self.T_base_camera[:3, 3]
        c = r.T @ (np.asarray(point, float) - t)  # rigid inverse of T_base_camera
        if c[2] <= 0:
            return None
        return self.fx * c[0] / c[2] + self.cx - 0.5, self.fy * c[1] / c[2] + self.cy - 0.5


@dataclass
class RecordedAction:
    frame: int
    skill: str
    point: np.ndarray  # (3,)
    params: np.ndarray  # (2,)


@dataclass
class Recording:
    root: Path
    camera: CameraModel
    color: list[Path]
    depth: list[Path]
    actions: list[RecordedAction]
    joints: np.ndarray  # (F, 9)
    # In-memory frames (RGB, depth) of a recording that is not a folder of PNGs (a ROS 2 bag); ``color`` and
    # ``depth`` then only name where each frame came from.
    images: list[tuple[np.ndarray, np.ndarray]] | None = None

    def __len__(self) -> int:
        return len(self.color)

    def frame(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(RGB (H, W, 3) uint8, depth (H, W) uint16) of frame k, checked against the camera."""
        if self.images is not None:
            rgb, depth = self.images[k]
        else:
            rgb, depth = _read_png(self.color[k]), _read_png(self.depth[k])
        h, w = self.camera.height, self.camera.width
        if rgb.ndim != 3 or rgb.shape[2] < 3 or rgb.dtype != np.uint8:
            raise RecordingError(f"{self.color[k]}: colour must be 8-bit RGB, got shape {rgb.shape} {rgb.dtype}")
        if depth.ndim != 2 or depth.dtype != np.uint16:
            raise RecordingError(f"{self.depth[k]}: depth must be a 16-bit single-channel PNG, got shape "
                                 f"{depth.shape} {depth.dtype}")
        for path, img in ((self.color[k], rgb), (self.depth[k], depth)):
            if img.shape[:2] != (h, w):
                raise RecordingError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, camera.json says {w}x{h}")
        return rgb[..., :3], depth


# A frame bigger than this is refused before it is decoded (a crafted PNG can claim billions of pixels).
MAX_FRAME_PIXELS = 4096 * 4096


def _read_png(path: Path) -> np.ndarray:
    """A frame's pixels; RecordingError naming the file for anything that is not a readable PNG of sane size."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            if im.format != "PNG":
                raise RecordingError(f"{path}: not a PNG (it is {im.format})")
            if im.width * im.height > MAX_FRAME_PIXELS:
                raise RecordingError(f"{path}: {im.width}x{im.height} pixels, more than a frame may have")
            im.load()
            return np.asarray(im)
    except RecordingError:
        raise
    except Exception as exc:  # PIL raises many types (SyntaxError, OSError, DecompressionBombError, ...)
        raise RecordingError(f"{path}: not a readable PNG ({type(exc).__name__}: {exc})") from None


def _inside(root: Path, path: Path) -> Path:
    """``path`` if it is a regular file inside ``root`` (links resolved); RecordingError otherwise."""
    real, base = path.resolve(), root.resolve()
    if base not in real.parents:
        raise RecordingError(f"{path}: points outside the sequence folder {root} (to {real})")
    if not real.is_file():
        raise RecordingError(f"{path}: not a regular file")
    return path


def _load_json(path: Path):
    if not path.exists():
        raise RecordingError(f"{path}: missing")
    _inside(path.parent, path)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RecordingError(f"{path}: not valid JSON ({exc})") from exc


def _camera(path: Path) -> CameraModel:
    d = _load_json(path)
    if not isinstance(d, dict):
        raise RecordingError(f"{path}: must be a JSON object with the camera's fields, got {type(d).__name__}")
    fields = ("width", "height", "fx", "fy", "cx", "cy", "depth_scale", "T_base_camera")
    missing = [f for f in fields if f not in d]
    if missing:
        raise RecordingError(f"{path}: missing field(s) {missing}")
    try:
        w, h = int(d["width"]), int(d["height"])
        fx, fy, cx, cy, scale = (float(d[f]) for f in ("fx", "fy", "cx", "cy", "depth_scale"))
        pose = np.asarray(d["T_base_camera"], dtype=float)
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{path}: a field is not a number ({exc})") from exc
    if not (np.isfinite([fx, fy, cx, cy, scale]).all() and np.isfinite(pose).all()):
        raise RecordingError(f"{path}: intrinsics, depth_scale and T_base_camera must be finite numbers")
    if w < 16 or h < 16 or w * h > MAX_FRAME_PIXELS:
        raise RecordingError(f"{path}: width/height {w}x{h} too small or too large")
    if not (fx > 0 and fy > 0):
        raise RecordingError(f"{path}: fx, fy must be > 0, got {fx}, {fy}")
    if not (0 <= cx <= w and 0 <= cy <= h):
        raise RecordingError(f"{path}: principal point ({cx}, {cy}) lies outside the {w}x{h} image")
    if not scale > 0:
        raise RecordingError(f"{path}: depth_scale must be > 0, got {scale}")
    if pose.shape != (4, 4) or not np.allclose(pose[3], [0, 0, 0, 1]):
        raise RecordingError(f"{path}: T_base_camera must be a 4x4 homogeneous transform")
    r = pose[:3, :3]
    if not (np.allclose(r @ r.T, np.eye(3), atol=1e-4) and np.linalg.det(r) > 0):
        raise RecordingError(f"{path}: T_base_camera's rotation is not a rotation (orthonormal, det +1)")
    return CameraModel(w, h, fx, fy, cx, cy, scale, pose)


def read_recording(root: str | Path) -> Recording:
    """Read and check a recorded sequence directory (see the module docstring)."""
    root = Path(root)
    if not root.is_dir():
        raise RecordingError(f"{root}: no such sequence directory")
    camera = _camera(root / "camera.json")
    color = sorted((root / "color").glob("*.png"))
    depth = sorted((root / "depth").glob("*.png"))
    if not color:
        raise RecordingError(f"{root / 'color'}: no frames (*.png)")
    names_c, names_d = [p.name for p in color], [p.name for p in depth]
    if names_c != names_d:
        only_c, only_d = sorted(set(names_c) - set(names_d)), sorted(set(names_d) - set(names_c))
        raise RecordingError(f"{root}: colour and depth frames differ: depth missing for {only_c[:3]}, "
                             f"colour missing for {only_d[:3]}")
    expected = [f"{k:06d}.png" for k in range(len(color))]
    if names_c != expected:
        gap = next(e for e, n in zip(expected, names_c, strict=False) if e != n)
        raise RecordingError(f"{root / 'color'}: frames must be numbered 000000.png on without gaps; {gap} missing")
    actions = read_actions(root / "actions.json", len(color))
    joints = np.tile(HOME_JOINTS, (len(color), 1))
    if (root / "joints.json").exists():
        try:
            joints = np.asarray(_load_json(root / "joints.json"), float)
        except (TypeError, ValueError) as exc:
            raise RecordingError(f"{root / 'joints.json'}: must be rows of 9 numbers ({exc})") from None
        if joints.shape != (len(color), 9):
            raise RecordingError(f"{root / 'joints.json'}: need {len(color)} rows of 9 joint positions, got shape "
                                 f"{joints.shape}")
    if not np.isfinite(joints).all():
        raise RecordingError(f"{root / 'joints.json'}: joint positions must be finite")
    for path in (*color, *depth):  # every frame checked before any is processed
        _inside(root, path)
        _read_png(path)
    return Recording(root, camera, color, depth, actions, joints)


def read_actions(path: Path, n_frames: int) -> list[RecordedAction]:
    """The executed skills of ``actions.json`` (the module docstring's format), checked, in frame order."""
    raw = _load_json(path)
    if not isinstance(raw, list):
        raise RecordingError(f"{path}: must be a list of actions")
    actions = []
    for i, a in enumerate(raw):
        where = f"{path}: action {i}"
        try:
            skill, frame = a["skill"], int(a["frame"])
            point, params = np.asarray(a["point"], float), np.asarray(a["params"], float)
        except (KeyError, TypeError, ValueError) as exc:
            raise RecordingError(f"{where}: needs frame, skill, point, params ({exc})") from exc
        if skill not in SKILLS:
            raise RecordingError(f"{where}: skill {skill!r} is not one of {SKILLS}")
        if not 1 <= frame < n_frames:
            raise RecordingError(f"{where}: frame {frame} outside 1..{n_frames - 1}")
        if point.shape != (3,) or params.shape != (N_PARAMS,):
            raise RecordingError(f"{where}: point needs 3 numbers and params {N_PARAMS}, got "
                                 f"{point.shape[0] if point.ndim else 1} and {params.size}")
        if not (np.isfinite(point).all() and np.isfinite(params).all()) or np.abs(point).max() > 10:
            raise RecordingError(f"{where}: point and params must be finite (point within 10 m of the base), got "
                                 f"point {point.tolist()}, params {params.tolist()}")
        if skill == "push" and not (abs(params[0]) <= np.pi + 1e-3 and 0 < params[1] <= 1.0):
            raise RecordingError(f"{where}: push params are (direction in [-pi, pi] rad, length in (0, 1] m), got "
                                 f"{params.tolist()}")
        if skill != "push" and np.abs(params).max() > 10:
            raise RecordingError(f"{where}: {skill} params are (x, y) within 10 m of the base, got {params.tolist()}")
        actions.append(RecordedAction(frame, skill, point, params))
    if len({a.frame for a in actions}) != len(actions):
        raise RecordingError(f"{path}: more than one action before the same frame")
    return sorted(actions, key=lambda a: a.frame)


def write_recording(root: str | Path, camera: CameraModel, frames: list[tuple[np.ndarray, np.ndarray]],
                    actions: list[dict]) -> Path:
    """Write a sequence: ``frames`` are (RGB uint8, depth uint16) pairs; ``actions`` as in actions.json."""
    import imageio.v2 as imageio

    root = Path(root)
    (root / "color").mkdir(parents=True, exist_ok=True)
    (root / "depth").mkdir(parents=True, exist_ok=True)
    (root / "camera.json").write_text(json.dumps(camera.to_dict(), indent=2))
    for k, (rgb, depth) in enumerate(frames):
        imageio.imwrite(root / "color" / f"{k:06d}.png", rgb)
        imageio.imwrite(root / "depth" / f"{k:06d}.png", depth.astype(np.uint16))
    (root / "actions.json").write_text(json.dumps(actions, indent=2))
    return root


def render_sample(root: str | Path, seed: int = 4, scale: float = 4 / 3) -> Path:
    """Render a short simulated sequence in the recorded format: the Fig. 1 shelf set-up (an object pushed
    under the shelf, then a distractor push), three frames at ``scale`` times the simulator's resolution
    (640 x 480 by default, as a real RGB-D camera gives)."""
    from rdmemory.sim import assets
    from rdmemory.sim.camera import TRAIN_CAMERA, CameraSpec, RGBDCamera
    from rdmemory.sim.scenarios import EpisodeConfig, fig1_setup, sample_scene
    from rdmemory.sim.skills import Controller, execute
    from rdmemory.sim.world import World

    rng = np.random.default_rng(seed)
    spec = CameraSpec(TRAIN_CAMERA.position, TRAIN_CAMERA.lookat, TRAIN_CAMERA.fovy,
                      int(TRAIN_CAMERA.width * scale), int(TRAIN_CAMERA.height * scale))
    world = World(sample_scene(rng, EpisodeConfig("shelf", 5, 0, assets.TRAIN_SHAPES), spec))
    world.settle(0.3)
    cam = RGBDCamera(world.model, spec)
    k = spec.intrinsics()
    gl = world.data.camera(cam.name)
    pose = np.eye(4)
    pose[:3, :3] = gl.xmat.reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])  # OpenGL camera axes -> OpenCV
    pose[:3, 3] = gl.xpos
    camera = CameraModel(spec.width, spec.height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]),
                         0.001, pose)

    def shoot() -> tuple[np.ndarray, np.ndarray]:
        f = cam.render(world.data, world.geom_segment)
        mm = np.where(f.depth < 3.0, np.round(f.depth * 1000.0), 0)  # past 3 m: no reading
        return f.rgb, mm.astype(np.uint16)

    ctrl = Controller(world)
    frames, actions = [shoot()], []
    try:
        for skill, name, params in fig1_setup("shelf", rng, world):
            point = world.object_position(world.object_index(name)).tolist()
            res = execute(ctrl, skill, name, params)
            world.settle(0.2)
            actions.append({"frame": len(frames), "skill": skill, "point": point, "params": list(params),
                            "note": f"{name}: {res.status}"})
            frames.append(shoot())
    finally:
        cam.close()
    return write_recording(root, camera, frames, actions)
