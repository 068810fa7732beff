"""The on-disk episode schema: one HDF5 file per episode. See ``docs/dataset.md``.

F = frames (key frames, one more than actions), N = segments, T = F - 1 actions.
Points of all frames and segments are stored flat; ``point_offsets[f, s] : point_offsets[f, s+1]``
slices segment s of frame f (offsets run on across frames, so ``point_offsets[f+1, 0] ==
point_offsets[f, N]``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Goes up whenever what a stored episode means changes (its labels, statuses or simulation), not only its layout:
# data of another version is refused, never silently mixed.
SCHEMA_VERSION = 2

# name -> (dtype, shape with symbols F, N, T, P, R, Q and numbers)
FIELDS: dict[str, tuple[str, tuple]] = {
    "poses": ("float32", ("F", "N", 7)),
    "boxes": ("float32", ("F", "N", 2, 3)),
    "visible_pixels": ("int32", ("F", "N")),
    "occluded": ("bool", ("F", "N")),
    "relations": ("bool", ("F", "N", "N", 9)),
    "is_env": ("bool", ("N",)),
    "qpos": ("float64", ("F", "Q")),
    "points": ("float16", ("P", 3)),
    "colors": ("uint8", ("P", 3)),
    "point_offsets": ("int64", ("F", "N+1")),
    "robot_points": ("float16", ("R", 3)),
    "robot_offsets": ("int64", ("F+1",)),
    "action_skill": ("int8", ("T",)),
    "action_segment": ("int16", ("T",)),
    "action_params": ("float32", ("T", 3)),
    "action_success": ("bool", ("T",)),
}
ATTRS = (
    "schema_version", "split", "episode_index", "seed", "scenario", "distractors",
    "scene_json", "segment_names_json", "action_status_json",
)


class DatasetError(Exception):
    """A dataset file that cannot be read as this schema; the message names file and field."""


@dataclass
class Action:
    skill: str
    segment: int  # index of the acted-on segment
    params: tuple[float, ...]
    success: bool
    status: str


@dataclass
class Episode:
    """One episode in memory, as read from (or about to be written to) disk."""

    split: str
    index: int
    seed: int
    scenario: str
    distractors: int
    scene: dict  # SceneSpec.to_dict()
    segment_names: list[str]
    poses: np.ndarray  # (F, N, 7)
    boxes: np.ndarray  # (F, N, 2, 3)
    visible_pixels: np.ndarray  # (F, N)
    occluded: np.ndarray  # (F, N)
    relations: np.ndarray  # (F, N, N, 9)
    is_env: np.ndarray  # (N,)
    qpos: np.ndarray  # (F, Q)
    points: np.ndarray  # (P, 3)
    colors: np.ndarray  # (P, 3)
    point_offsets: np.ndarray  # (F, N + 1)
    robot_points: np.ndarray  # (R, 3)
    robot_offsets: np.ndarray  # (F + 1,)
    actions: list[Action]

    @property
    def n_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def n_segments(self) -> int:
        return int(self.poses.shape[1])

    def segment_points(self, frame: int, segment: int) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) float32 points and (n, 3) uint8 colours of one segment in one frame."""
        if not 0 <= frame < self.n_frames:
            raise IndexError(f"frame {frame} out of range [0, {self.n_frames})")
        if not 0 <= segment < self.n_segments:
            raise IndexError(f"segment {segment} out of range [0, {self.n_segments})")
        a, b = self.point_offsets[frame, segment], self.point_offsets[frame, segment + 1]
        return self.points[a:b].astype(np.float32), self.colors[a:b]

    def frame_robot_points(self, frame: int) -> np.ndarray:
        a, b = self.robot_offsets[frame], self.robot_offsets[frame + 1]
        return self.robot_points[a:b].astype(np.float32)


def expected_shape(spec: tuple, dims: dict[str, int]) -> tuple[int, ...]:
    out = []
    for s in spec:
        if isinstance(s, int):
            out.append(s)
        elif s.endswith("+1"):
            out.append(dims[s[:-2]] + 1)
        else:
            out.append(dims[s])
    return tuple(out)
