"""Segmentation of one key frame's RGB point cloud into environment and object segments.

``GeometricSegmenter`` needs no learned weights: robot self-filter, horizontal planes by RANSAC (the
lowest large one is the table; a higher one the shelf board, which also takes the legs and panels below
its footprint), then Euclidean clustering of the rest with a colour gate so touching objects of different
colours split; a small cluster right beside a larger one of its colour joins it (``absorb_fragments``).
``OracleSegmenter`` reads the simulator's segment ids (training, ablations).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree


@dataclass
class Segment:
    """Points of one segment in one frame. ``kind``: "table", "shelf" or "object"."""

    points: np.ndarray  # (n, 3) float32 world frame
    colors: np.ndarray  # (n, 3) uint8
    kind: str
    index: np.ndarray  # (n,) indices into the frame's input points

    @property
    def is_env(self) -> bool:
        return self.kind != "object"

    @property
    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0)


class Segmenter(Protocol):
    def segment(self, points: np.ndarray, colors: np.ndarray, joint_positions: np.ndarray) -> list[Segment]:
        """points: (P, 3) world frame; colors: (P, 3) uint8; joint_positions: (9,) robot qpos."""
        ...


def check_frame(points: np.ndarray, colors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate one frame's cloud; raises ``ValueError`` naming what is wrong."""
    pts = np.asarray(points)
    cols = np.asarray(colors)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (P, 3), got {pts.shape}")
    if cols.shape != pts.shape:
        raise ValueError(f"colors must have the points' shape {pts.shape}, got {cols.shape}")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise ValueError(f"{int(bad.sum())} points are NaN or infinite (first at index {int(np.argmax(bad))})")
    return pts.astype(np.float32), cols.astype(np.uint8)


@dataclass(frozen=True)
class SegmenterConfig:
    plane_tolerance: float = 0.008  # m, RANSAC inlier distance
    plane_max_tilt_deg: float = 10.0  # environment planes are horizontal
    min_plane_points: int = 120
    ransac_hypotheses: int = 256
    cluster_radius: float = 0.02  # m, neighbours in one object
    color_gate: float = 0.08  # max chromaticity distance between neighbours in one object
    min_shelf_extent: float = 0.15  # m: a higher plane smaller than this in x or y is an object's top
    min_shelf_height: float = 0.12  # m above the table
    min_object_points: int = 20  # as the dataset's occlusion threshold (20 visible pixels)
    # A cluster of fewer points than this within fragment_gap of a larger cluster of its colour is a piece of
    # that one (a thin part or a shaded face the radius graph split off). Left alone, a 20-point piece 1.5 cm
    # from its 139-point object started a track of its own at the first frame; when the object was carried
    # the piece's track went along (as contents) and took over the object's ID: a planning trial lost its goal.
    fragment_points: int = 60
    fragment_gap: float = 0.04  # m, nearest points
    robot_margin: float = 0.015
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("plane_tolerance", "cluster_radius", "color_gate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.min_object_points < 1 or self.min_plane_points < 3:
            raise ValueError("min_object_points must be >= 1 and min_plane_points >= 3")
        if self.fragment_points < 0 or self.fragment_gap < 0:
            raise ValueError(f"fragment_points and fragment_gap must be >= 0, got {self.fragment_points}, "
                             f"{self.fragment_gap}")


def fit_horizontal_plane(points: np.ndarray, cfg: SegmenterConfig, rng: np.random.Generator
                         ) -> tuple[np.ndarray, np.ndarray] | None:
    """RANSAC for the plane with the most inliers among near-horizontal ones.

    Returns (unit normal (3,), inlier mask (P,)) or None when no plane has ``min_plane_points`` inliers.
    All hypotheses are scored at once (vectorised), which is ~10x faster than open3d's RANSAC here.
    """
    n = len(points)
    if n < cfg.min_plane_points:
        return None
    tri = points[rng.integers(0, n, (cfg.ransac_hypotheses, 3))]  # (H, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normal, axis=1)
    ok = norm > 1e-9
    normal = normal[ok] / norm[ok, None]
    normal *= np.sign(normal[:, 2:3] + 1e-12)
    level = normal[:, 2] > np.cos(np.radians(cfg.plane_max_tilt_deg))
    normal, origin = normal[level], tri[ok][level, 0]
    if not len(normal):
        return None
    dist = np.abs((points[None] - origin[:, None]) @ normal[..., None])[..., 0]  # (H, P)
    counts = (dist < cfg.plane_tolerance).sum(1)
    best = int(counts.argmax())
    if counts[best] < cfg.min_plane_points:
        return None
    inl = dist[best] < cfg.plane_tolerance
    # Refit by least squares on the inliers (z = a x + b y + c), then take inliers again.
    a, b, c = np.linalg.lstsq(np.c_[points[inl, :2], np.ones(inl.sum())], points[inl, 2], rcond=None)[0]
    nrm = np.array([-a, -b, 1.0]) / np.sqrt(a * a + b * b + 1)
    d = np.abs((points - [0, 0, c]) @ nrm)
    return nrm, d < cfg.plane_tolerance


def _chroma(colors: np.ndarray) -> np.ndarray:
    c = colors.astype(np.float32) + 1.0
    return c / c.sum(-1, keepdims=True)


def cluster(points: np.ndarray, colors: np.ndarray, radius: float, color_gate: float) -> np.ndarray:
    """Connected components of the radius graph whose edges join similar colours -> (P,) labels.

    Colour is compared as chromaticity rgb / (r + g + b), which shading changes little.
    """
    if not len(points):
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    if len(pairs):
        chroma = _chroma(colors)
        dc = np.linalg.norm(chroma[pairs[:, 0]] - chroma[pairs[:, 1]], axis=1)
        pairs = pairs[dc < color_gate]
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    return connected_components(g, directed=False)[1]


def absorb_fragments(points: np.ndarray, colors: np.ndarray, groups: list[np.ndarray], max_points: int,
                     gap: float, color_gate: float, min_host: int) -> list[np.ndarray]:
    """Each group (indices into ``points``) of fewer than ``max_points`` points, smallest first, joins the
    nearest group at least as large and of ``min_host`` points or more whose nearest point lies within ``gap``
    and whose mean chromaticity is within ``color_gate`` of its own (so two halves of one object, both small,
    become one); groups that join nothing stay as they are. (Hosts of any size let specks too small to be
    objects add up to one: 2-3 more objects per frame in some test episodes, false ones.)"""
    order = sorted(range(len(groups)), key=lambda k: len(groups[k]))
    parts = {k: [groups[k]] for k in order}
    tone = {k: _chroma(colors[groups[k]]).mean(0) for k in order}
    trees: dict[int, cKDTree] = {}
    for n, k in enumerate(order):
        if len(groups[k]) >= max_points:
            break
        best, best_d = None, gap
        for j in order[n + 1:]:
            if len(groups[j]) < min_host or np.linalg.norm(tone[j] - tone[k]) >= color_gate:
                continue
            if j not in trees:
                trees[j] = cKDTree(points[groups[j]])
            d = float(trees[j].query(points[groups[k]], k=1)[0].min())
            if d <= best_d:
                best, best_d = j, d
        if best is not None:
            parts[best] += parts.pop(k)
    return [np.concatenate(p) for p in parts.values()]


def _in_footprint(points: np.ndarray, plane: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """(P,) bool: which ``points`` lie over the xy box of ``plane``'s points, grown by ``margin``."""
    lo, hi = plane[:, :2].min(0) - margin, plane[:, :2].max(0) + margin
    return ((points[:, :2] >= lo) & (points[:, :2] <= hi)).all(1)


class GeometricSegmenter:
    """Weights-free segmentation (see the module docstring)."""

    def __init__(self, cfg: SegmenterConfig = SegmenterConfig()) -> None:
        self.cfg = cfg
        # The self-filter poses the Panda's collision model with MuJoCo: imported here, so that code that only
        # names tracker types (the agent, the model) does not load MuJoCo.
        from rdmemory.perception.robot_filter import RobotSelfFilter

        self.robot = RobotSelfFilter(cfg.robot_margin)

    def segment(self, points: np.ndarray, colors: np.ndarray, joint_positions: np.ndarray) -> list[Segment]:
        pts, cols = check_frame(points, colors)
        cfg = self.cfg
        rng = np.random.default_rng(cfg.seed)
        idx = np.flatnonzero(~self.robot.robot_mask(pts, joint_positions))
        segments: list[Segment] = []
        planes = []
        rest = idx
        for _ in range(2):
            fit = fit_horizontal_plane(pts[rest], cfg, rng)
            if fit is None:
                break
            planes.append(rest[fit[1]])
            rest = rest[~fit[1]]
        # The table is the plane of the widest footprint (x, y extent; point counts are capped per segment, so the
        # board can hold as many): a board above it is the shelf, and a plane below it (the face of a box that fell
        # on the floor) an object's, given back below. Taken as the lowest plane, such a face became the table.
        planes.sort(key=lambda p: -float(np.prod(np.ptp(pts[p, :2], axis=0))))
        if planes:
            segments.append(Segment(pts[planes[0]], cols[planes[0]], "table", planes[0]))
            table_z = float(np.median(pts[planes[0], 2]))
            # Below the table top and over it: the table's own edge or legs. Beside it (fallen on the floor)
            # points are still objects.
            over = _in_footprint(pts[rest], pts[planes[0]])
            rest = rest[(pts[rest, 2] > table_z + cfg.plane_tolerance) | ~over]
        if len(planes) > 1 and not self._is_shelf(pts[planes[1]], pts[planes[0]]):
            rest = np.concatenate([rest, planes.pop(1)])  # the top of an object: give it back
        if len(planes) > 1:
            board = planes[1]
            # Legs and panels stand under the board's footprint; anything there is hidden from the camera.
            below = pts[rest, 2] < np.median(pts[board, 2]) + 0.02
            under = _in_footprint(pts[rest], pts[board], margin=0.02) & below
            shelf = np.concatenate([board, rest[under]])
            segments.append(Segment(pts[shelf], cols[shelf], "shelf", shelf))
            rest = rest[~under]
        labels = cluster(pts[rest], cols[rest], cfg.cluster_radius, cfg.color_gate)
        objects = [rest[labels == k] for k in np.unique(labels)]
        objects = absorb_fragments(pts, cols, objects, cfg.fragment_points, cfg.fragment_gap, cfg.color_gate,
                                   cfg.min_object_points)
        objects = [o for o in objects if len(o) >= cfg.min_object_points]
        objects.sort(key=lambda o: tuple(pts[o].mean(0)))  # deterministic order
        segments += [Segment(pts[o], cols[o], "object", o) for o in objects]
        return segments


    def _is_shelf(self, plane: np.ndarray, table: np.ndarray) -> bool:
        extent = plane[:, :2].max(0) - plane[:, :2].min(0)
        height = np.median(plane[:, 2]) - np.median(table[:, 2])
        return bool((extent >= self.cfg.min_shelf_extent).all() and height >= self.cfg.min_shelf_height)


class OracleSegmenter:
    """Segments from the simulator's ids: ``labels[p]`` is point p's segment (-2 robot)."""

    def __init__(self, is_env: np.ndarray, min_points: int = 1) -> None:
        self.is_env, self.min_points = np.asarray(is_env, bool), min_points

    def segment_labelled(self, points: np.ndarray, colors: np.ndarray, labels: np.ndarray) -> list[Segment]:
        pts, cols = check_frame(points, colors)
        out = []
        for s in range(len(self.is_env)):
            ix = np.flatnonzero(labels == s)
            if len(ix) >= self.min_points:
                kind = ("table" if s == 0 else "shelf") if self.is_env[s] else "object"
                out.append(Segment(pts[ix], cols[ix], kind, ix))
        return out
