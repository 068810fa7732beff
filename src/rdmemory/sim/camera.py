"""The RGB-D camera: pose from a look-at spec, offscreen renders, and world-frame point clouds.

Depth + segmentation renders give, per key frame, a world-frame point cloud with RGB and a
ground-truth segment id per point. Per-pixel rays are computed once per camera, so unprojection
is one multiply-add per pixel (see ``../shared/facts.md``: a 4x4 transform per pixel is 10x slower).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera that looks from ``position`` at ``lookat`` (world frame, metres)."""

    position: tuple[float, float, float] = (1.20, 0.0, 0.85)
    lookat: tuple[float, float, float] = (0.45, 0.0, 0.0)
    fovy: float = 48.0  # degrees
    width: int = 480
    height: int = 360

    def __post_init__(self) -> None:
        if not (10.0 <= self.fovy <= 120.0):
            raise ValueError(f"camera fovy must be in [10, 120] degrees, got {self.fovy}")
        if self.width < 16 or self.height < 16:
            raise ValueError(f"camera image must be at least 16x16, got {self.width}x{self.height}")
        if np.allclose(self.position, self.lookat):
            raise ValueError("camera position and lookat coincide")

    def xyaxes(self) -> np.ndarray:
        """MuJoCo's camera ``xyaxes``: image right and image up in the world frame."""
        forward = np.asarray(self.lookat, float) - np.asarray(self.position, float)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        return np.concatenate([right, up])

    def intrinsics(self) -> np.ndarray:
        """3x3 pinhole intrinsics K (pixels) for an image with row 0 at the top."""
        f = 0.5 * self.height / np.tan(np.deg2rad(self.fovy) / 2)
        return np.array([[f, 0.0, self.width / 2], [0.0, f, self.height / 2], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> CameraSpec:
        return cls(
            position=tuple(d["position"]),
            lookat=tuple(d["lookat"]),
            fovy=float(d["fovy"]),
            width=int(d["width"]),
            height=int(d["height"]),
        )


def jittered(spec: CameraSpec, rng: np.random.Generator, pos_std: float = 0.02) -> CameraSpec:
    """The same camera nudged a little, as a tripod set up again would be."""
    pos = np.asarray(spec.position) + rng.normal(0.0, pos_std, 3)
    look = np.asarray(spec.lookat) + rng.normal(0.0, pos_std / 2, 3)
    return CameraSpec(
        tuple(float(x) for x in pos), tuple(float(x) for x in look), spec.fovy, spec.width,
        spec.height,
    )


# The viewpoint of the training split, and a novel one (front-left, higher) for the test splits.
TRAIN_CAMERA = CameraSpec()
NOVEL_CAMERA = CameraSpec(position=(1.10, 0.42, 0.95), lookat=(0.45, 0.04, 0.0))


@dataclass
class RGBDFrame:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 metres along the optical axis
    segment: np.ndarray  # (H, W) int16 segment id, -1 background / robot uses ROBOT_SEGMENT


class RGBDCamera:
    """Offscreen RGB, depth and segmentation renders of one model's camera ``name``."""

    def __init__(self, model: mujoco.MjModel, spec: CameraSpec, name: str = "front") -> None:
        self.spec = spec
        self.name = name
        self.renderer = mujoco.Renderer(model, height=spec.height, width=spec.width)
        k = spec.intrinsics()
        u = (np.arange(spec.width) + 0.5 - k[0, 2]) / k[0, 0]
        v = (np.arange(spec.height) + 0.5 - k[1, 2]) / k[1, 1]
        uu, vv = np.meshgrid(u, v)
        # Camera frame as in OpenGL: x right, y up, looking down -z; image rows grow downwards.
        self._rays = np.stack([uu, -vv, -np.ones_like(uu)], axis=-1).reshape(-1, 3)

    def close(self) -> None:
        self.renderer.close()

    def render(self, data: mujoco.MjData, geom_segment: np.ndarray, rgb: bool = True) -> RGBDFrame:
        """Render the three passes; ``geom_segment[g]`` maps geom id to segment id."""
        r = self.renderer
        r.update_scene(data, camera=self.name)
        image = r.render().copy() if rgb else np.zeros((1, 1, 3), np.uint8)
        r.enable_depth_rendering()
        r.update_scene(data, camera=self.name)
        depth = r.render().astype(np.float32)
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        r.update_scene(data, camera=self.name)
        seg = r.render()
        r.disable_segmentation_rendering()
        objid, objtype = seg[..., 0], seg[..., 1]
        # Compare with int(enum): comparing arrays to the enum object is 10,000x slower.
        is_geom = (objtype == int(mujoco.mjtObj.mjOBJ_GEOM)) & (objid >= 0)
        segment = np.full(objid.shape, -1, dtype=np.int16)
        segment[is_geom] = geom_segment[objid[is_geom]]
        return RGBDFrame(image, depth, segment)

    def unproject(self, data: mujoco.MjData, depth: np.ndarray) -> np.ndarray:
        """World-frame points (H*W, 3) of every pixel, in image order."""
        cam = data.camera(self.name)
        rot = cam.xmat.reshape(3, 3)
        pts_cam = self._rays * depth.reshape(-1, 1)
        return pts_cam @ rot.T + cam.xpos
