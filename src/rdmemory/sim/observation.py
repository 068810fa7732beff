"""Labelled key frames: the segmented point cloud and every ground-truth label at one instant.

A key frame is taken with the arm at home. It holds, per segment (table, shelf, objects): the visible points
(world frame) with RGB, the visible pixel count and an occluded flag, the 6-DoF pose and world axis-aligned box
(occluded objects included; the shelf's is its board's), the environment flag, and the nine relations for every
ordered pair. Points of the robot are kept apart (the tracker's robot
self-filter is tested on them). Points are subsampled per segment to keep the dataset small.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rdmemory.sim.camera import RGBDCamera
from rdmemory.sim.world import ROBOT_SEGMENT, World

OCCLUDED_MIN_PIXELS = 20  # fewer visible pixels than this: the segment counts as occluded
MAX_OBJECT_POINTS = 512
MAX_ENV_POINTS = 1024
MAX_ROBOT_POINTS = 256


@dataclass
class KeyFrame:
    points: list[np.ndarray]  # per segment (n_i, 3) float32, world frame
    colors: list[np.ndarray]  # per segment (n_i, 3) uint8
    visible_pixels: np.ndarray  # (N,) int32, before subsampling
    occluded: np.ndarray  # (N,) bool
    poses: np.ndarray  # (N, 7) position + wxyz quaternion
    boxes: np.ndarray  # (N, 2, 3) world AABB min, max
    is_env: np.ndarray  # (N,) bool
    relations: np.ndarray  # (N, N, 9) bool
    robot_points: np.ndarray  # (n_r, 3) float32
    qpos: np.ndarray  # (nq,) the full simulator state, to re-render the frame exactly
    rgb: np.ndarray | None = None  # (H, W, 3) uint8, only when asked for

    @property
    def n_segments(self) -> int:
        return len(self.points)


def _subsample(idx: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    if idx.size <= k:
        return idx
    return np.sort(rng.choice(idx, size=k, replace=False))


def observe(
    world: World, camera: RGBDCamera, rng: np.random.Generator, keep_rgb: bool = False
) -> KeyFrame:
    """Render and label the current state of ``world``."""
    frame = camera.render(world.data, world.geom_segment)
    xyz = camera.unproject(world.data, frame.depth).astype(np.float32)
    seg = frame.segment.reshape(-1)
    rgb = frame.rgb.reshape(-1, 3)
    n = world.n_segments
    counts = np.bincount(seg[seg >= 0], minlength=n).astype(np.int32)[:n]
    # One stable sort groups pixel indices by segment; slicing it is cheaper than n masks.
    order = np.argsort(seg, kind="stable")
    bounds = np.searchsorted(seg[order], np.arange(-2, n + 1))
    points, colors = [], []
    for s in range(n):
        idx = order[bounds[s + 2] : bounds[s + 3]]
        k = MAX_ENV_POINTS if world.is_env[s] else MAX_OBJECT_POINTS
        idx = _subsample(idx, k, rng)
        points.append(xyz[idx])
        colors.append(rgb[idx].astype(np.uint8))
    robot_idx = order[bounds[ROBOT_SEGMENT + 2] : bounds[ROBOT_SEGMENT + 3]]
    robot_idx = _subsample(robot_idx, MAX_ROBOT_POINTS, rng)
    boxes = world.label_boxes()
    return KeyFrame(
        points=points,
        colors=colors,
        visible_pixels=counts,
        occluded=counts < OCCLUDED_MIN_PIXELS,
        poses=world.segment_poses(),
        boxes=boxes,
        is_env=world.is_env.copy(),
        relations=world.label_relations(boxes),
        robot_points=xyz[robot_idx],
        qpos=world.data.qpos.copy(),
        rgb=frame.rgb if keep_rgb else None,
    )
