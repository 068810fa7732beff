"""Tracking: persistent object IDs across key frames, through occlusion, with new IDs for novel objects.

``GeometricTracker`` (no learned weights) keeps one ``Track`` per object it has ever seen, observed or
not. Each key frame's object segments are matched to tracks by the Hungarian method
(``scipy.optimize.linear_sum_assignment``) on a cost that mixes

- position: distance from the segment's centroid to where the track is expected, which is its last seen
  position or, for the object the executed skill acted on, where the skill was meant to take it
  (the motion prior; the smaller of the two counts, because skills can fail);
- appearance: hue, saturation and value of the mean colour, and the box size of the points.

A track that was hidden, or was acted on, is matched with a wider position gate. Segments and tracks
left over are then matched on appearance alone (anywhere on the table), because objects also move when
the arm bumps them or a skill half-fails; so a reappearing or knocked object is re-identified rather than
given a new ID. Last, a track seen in the previous frame and matched to nothing now takes a leftover segment
of its colour within the wide gate, whatever its size (the arm knocked it over). Only a segment that looks
like no free track starts a new one (a novel object). The table and the shelf keep fixed IDs 0 and 1.
``OracleTracker`` reads the simulator's segment ids instead.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.optimize import linear_sum_assignment

from rdmemory.perception.segmentation import GeometricSegmenter, Segment, Segmenter, check_frame
from rdmemory.vocabulary import Skill

TABLE_ID, SHELF_ID = 0, 1
FIRST_OBJECT_ID = 2


@dataclass
class Track:
    track_id: int
    kind: str
    position: np.ndarray  # (3,) centroid when last seen
    color: np.ndarray  # (3,) mean RGB in [0, 1]
    size: np.ndarray  # (3,) extent of the points when last seen
    last_seen: int
    expected: np.ndarray | None = None  # (3,) where the motion prior puts it, if it was acted on


@dataclass
class TrackedSegment:
    track_id: int
    segment: Segment


@dataclass
class FrameAction:
    """The skill executed before a key frame: skill index, acted-on track ID, stored skill parameters."""

    skill: int
    track_id: int
    params: np.ndarray


class Tracker(Protocol):
    def update(self, points: np.ndarray, colors: np.ndarray, joint_positions: np.ndarray,
               action: FrameAction | None = None) -> list[TrackedSegment]:
        ...


@dataclass(frozen=True)
class TrackerConfig:
    gate_visible: float = 0.12  # m: a visible track matches segments within this distance
    gate_hidden: float = 0.45  # m: a hidden track may reappear this far from where it was expected
    color_weight: float = 4.0  # cost per unit of colour distance (see _color_distance)
    size_weight: float = 2.0  # cost per metre of box-size difference
    max_cost: float = 4.0  # a gated assignment costlier than this is refused (chosen on train episodes)
    contents_radius: float = 0.12  # m: hidden tracks this close to a carried object move with it
    reid_color: float = 0.12  # appearance-only re-identification: max colour distance
    reid_size: float = 0.08  # ... and max summed box-size difference (m)
    vanished_color: float = 0.4  # a track seen last frame and missing now: max colour distance to a leftover
    # A hidden track (not acted on) takes in the gated match no segment whose box is larger than it was by more
    # than this (m, ``_size_difference``): a tall box the arm knocked over, 21 x 23 cm on its side, took the ID
    # of a 4 cm object of its colour hidden 44 cm away, not its own (the box's was past the visible gate).
    hidden_size: float = 0.15

    def __post_init__(self) -> None:
        for name in ("gate_visible", "gate_hidden", "max_cost", "vanished_color", "hidden_size"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


def _appearance(seg: Segment) -> tuple[np.ndarray, np.ndarray]:
    color = seg.colors.astype(np.float64).mean(0) / 255.0
    # Sorted extents: a toppled or turned object keeps its size.
    size = np.sort(seg.points.max(0) - seg.points.min(0))
    return color, size


def _size_difference(seg: np.ndarray, track: np.ndarray) -> float:
    """Sorted-extent difference (m); a segment smaller than the track counts a third: a reappearing object
    is often seen only in part (half behind the occluder, at the shelf's edge)."""
    d = seg - track
    return float(np.clip(d, 0, None).sum() + np.clip(-d, 0, None).sum() / 3)


def _color_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Distance of two mean RGB colours in [0, 1], from their HSV: the hue difference (a fraction of the
    colour circle, times 6) weighted by the lower saturation, since grey has no reliable hue, plus half the
    saturation and a quarter of the value difference; all times 3.

    Hue is what shading, highlights and a clipped channel change least: a small red object seen lit and
    shaded moved by 0.5 in chromaticity (the measure used before) and by 1 degree in hue.
    """
    ha, hb = colorsys.rgb_to_hsv(*np.clip(a, 0, 1)), colorsys.rgb_to_hsv(*np.clip(b, 0, 1))
    dh = abs(ha[0] - hb[0])
    dh = min(dh, 1.0 - dh)
    return float(3.0 * (6.0 * dh * min(ha[1], hb[1]) + 0.5 * abs(ha[1] - hb[1]) + 0.25 * abs(ha[2] - hb[2])))


def _track_distance(centroid: np.ndarray, track: Track) -> float:
    """Distance (m) from a segment's centroid to the nearer of the track's position and its motion prior."""
    spots = [track.position] + ([track.expected] if track.expected is not None else [])
    return min(float(np.linalg.norm(centroid - p)) for p in spots)


def motion_prior(track: Track, action: FrameAction) -> np.ndarray:
    """Where ``action`` was meant to put the acted-on ``track``'s centroid."""
    p = np.nan_to_num(np.asarray(action.params, dtype=np.float64).reshape(-1), nan=0.0)
    out = track.position.copy()
    if action.skill == Skill.PUSH:
        out[:2] += p[1] * np.array([np.cos(p[0]), np.sin(p[0])])
    elif action.skill in (Skill.PICK_AND_PLACE, Skill.PICK_AND_DUMP):
        out[:2] = p[:2]
    return out


@dataclass
class GeometricTracker:
    """Weights-free tracker over a ``Segmenter``'s segments (see the module docstring)."""

    segmenter: Segmenter = field(default_factory=GeometricSegmenter)
    cfg: TrackerConfig = field(default_factory=TrackerConfig)
    tracks: dict[int, Track] = field(default_factory=dict)
    frame: int = -1
    next_id: int = FIRST_OBJECT_ID

    def update(self, points: np.ndarray, colors: np.ndarray, joint_positions: np.ndarray,
               action: FrameAction | None = None) -> list[TrackedSegment]:
        """Segment and track one key frame; returns its segments with their track IDs."""
        check_frame(points, colors)
        self.frame += 1
        if action is not None:
            if action.track_id not in self.tracks:
                raise KeyError(f"action acts on track {action.track_id}, which the tracker has never seen")
            tr = self.tracks[action.track_id]
            tr.expected = motion_prior(tr, action)
            if action.skill in (Skill.PICK_AND_PLACE, Skill.PICK_AND_DUMP):
                # Hidden objects right by a carried or dumped object were probably in it: they move along.
                shift = tr.expected - tr.position
                for other in self.tracks.values():
                    near = np.linalg.norm(other.position[:2] - tr.position[:2]) < self.cfg.contents_radius
                    if other is not tr and other.kind == "object" and other.last_seen < self.frame - 1 and near:
                        other.expected = other.position + shift
        segments = self.segmenter.segment(points, colors, joint_positions)
        out: list[TrackedSegment] = []
        objects = []
        for seg in segments:
            if seg.kind == "object":
                objects.append(seg)
            else:
                tid = TABLE_ID if seg.kind == "table" else SHELF_ID
                self._refresh(tid, seg)
                out.append(TrackedSegment(tid, seg))
        out += self._assign(objects)
        for tr in self.tracks.values():
            if tr.expected is not None and tr.last_seen < self.frame:
                # Acted on and now unseen (placed behind something, pushed under the shelf): the skill's
                # target is the best guess of where it is.
                tr.position = tr.expected
            tr.expected = None
        return out

    def _refresh(self, tid: int, seg: Segment) -> None:
        color, size = _appearance(seg)
        if tid in self.tracks:
            tr = self.tracks[tid]
            tr.position, tr.color, tr.size, tr.last_seen = seg.centroid, color, size, self.frame
        else:
            self.tracks[tid] = Track(tid, seg.kind, seg.centroid, color, size, self.frame)

    def _assign(self, objects: list[Segment]) -> list[TrackedSegment]:
        cands = [t for t in self.tracks.values() if t.kind == "object"]
        cost = np.full((len(objects), len(cands)), np.inf)
        for i, seg in enumerate(objects):
            color, size = _appearance(seg)
            for j, tr in enumerate(cands):
                dist = _track_distance(seg.centroid, tr)
                hidden = tr.last_seen < self.frame - 1
                gate = self.cfg.gate_hidden if hidden or tr.expected is not None else self.cfg.gate_visible
                if dist > gate:
                    continue
                ds = _size_difference(size, tr.size)
                if hidden and tr.expected is None and ds > self.cfg.hidden_size:
                    continue
                c = dist / gate + self.cfg.color_weight * _color_distance(color, tr.color) + self.cfg.size_weight * ds
                cost[i, j] = c
        matched = _hungarian(cost, self.cfg.max_cost)
        free_segs = [i for i in range(len(objects)) if i not in matched]
        taken = set(matched.values())
        free_tracks = [j for j in range(len(cands)) if j not in taken]
        if free_segs and free_tracks:
            looks = np.full((len(free_segs), len(free_tracks)), np.inf)
            for a, i in enumerate(free_segs):
                color, size = _appearance(objects[i])
                for b, j in enumerate(free_tracks):
                    dc = _color_distance(color, cands[j].color)
                    ds = _size_difference(size, cands[j].size)
                    if dc <= self.cfg.reid_color and ds <= self.cfg.reid_size:
                        looks[a, b] = dc / self.cfg.reid_color + ds / self.cfg.reid_size
            for a, b in _hungarian(looks, np.inf).items():
                matched[free_segs[a]] = free_tracks[b]
        self._match_vanished(objects, cands, matched)
        matched = {i: cands[j].track_id for i, j in matched.items()}
        out = []
        for i, seg in enumerate(objects):
            tid = matched.get(i)
            if tid is None:
                tid, self.next_id = self.next_id, self.next_id + 1
            self._refresh(tid, seg)
            out.append(TrackedSegment(tid, seg))
        return out

    def _match_vanished(self, objects: list[Segment], cands: list[Track], matched: dict[int, int]) -> None:
        """Tracks seen in the last frame but matched to nothing now, against the segments still left.

        A visible object does not vanish without a cause; the usual one is that the arm knocked it over
        or along (a toppled box changes its visible extents and moves its centroid past the visible gate).
        So within the hidden gate, colour alone decides, with a looser bound and no size test.
        """
        free_segs = [i for i in range(len(objects)) if i not in matched]
        taken = set(matched.values())
        gone = [j for j in range(len(cands)) if j not in taken and cands[j].last_seen == self.frame - 1]
        if not free_segs or not gone:
            return
        cost = np.full((len(free_segs), len(gone)), np.inf)
        for a, i in enumerate(free_segs):
            color, _ = _appearance(objects[i])
            for b, j in enumerate(gone):
                dist = _track_distance(objects[i].centroid, cands[j])
                dc = _color_distance(color, cands[j].color)
                if dist <= self.cfg.gate_hidden and dc <= self.cfg.vanished_color:
                    cost[a, b] = dc / self.cfg.vanished_color + dist / self.cfg.gate_hidden
        for a, b in _hungarian(cost, np.inf).items():
            matched[free_segs[a]] = gone[b]

    def hidden_tracks(self) -> list[int]:
        """IDs of tracks not observed in the last frame (kept, with their last pose and appearance)."""
        return [t.track_id for t in self.tracks.values() if t.last_seen < self.frame]


def _hungarian(cost: np.ndarray, max_cost: float) -> dict[int, int]:
    """Row -> column of a minimum-cost assignment, leaving out infinite and too costly pairs."""
    if not cost.size or not np.isfinite(cost).any():
        return {}
    rows, cols = linear_sum_assignment(np.where(np.isfinite(cost), cost, 1e6))
    # The solver pairs every row it can, infinite entries too (as 1e6): they must be dropped even when max_cost is
    # inf, or a leftover segment takes any free track, however unlike it.
    ok = np.isfinite(cost) & (cost <= max_cost)
    return {int(r): int(c) for r, c in zip(rows, cols, strict=True) if ok[r, c]}


class OracleTracker:
    """Ground-truth tracking: segment s of the simulator is track s (``labels`` per point)."""

    def __init__(self, is_env: np.ndarray, min_points: int = 20) -> None:
        from rdmemory.perception.segmentation import OracleSegmenter

        self.segmenter = OracleSegmenter(is_env, min_points)

    def update_labelled(self, points: np.ndarray, colors: np.ndarray, labels: np.ndarray) -> list[TrackedSegment]:
        segs = self.segmenter.segment_labelled(points, colors, labels)
        return [TrackedSegment(int(np.bincount(labels[s.index]).argmax()), s) for s in segs]


def merge_frame(points: list[np.ndarray], colors: list[np.ndarray], robot_points: np.ndarray,
                robot_color: int = 230) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One camera frame from per-segment clouds: (P, 3) points, (P, 3) colours, (P,) true segment (-2 robot).

    The tracker sees only points and colours; the labels are for scoring and the oracle.
    """
    pts = np.vstack([*[np.asarray(p, np.float32).reshape(-1, 3) for p in points], robot_points.astype(np.float32)])
    cols = np.vstack([*[np.asarray(c, np.uint8).reshape(-1, 3) for c in colors],
                      np.full((len(robot_points), 3), robot_color, np.uint8)])
    labels = np.concatenate([np.full(len(p), s) for s, p in enumerate(points)] + [np.full(len(robot_points), -2)])
    return pts, cols, labels.astype(np.int64)


def point_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two sets of point indices (each without repeats)."""
    inter = np.intersect1d(a, b, assume_unique=True).size
    return inter / (a.size + b.size - inter) if inter else 0.0


def match_to_truth(out: list[TrackedSegment], labels: np.ndarray, segments: list[int],
                   min_iou: float = 0.5) -> dict[int, int]:
    """True segment -> track ID for the given (visible) ``segments``: Hungarian on point IoU >= ``min_iou``."""
    idx = {s: np.flatnonzero(labels == s) for s in segments}
    iou = np.zeros((len(segments), len(out)))
    for i, s in enumerate(segments):
        for j, ts in enumerate(out):
            iou[i, j] = point_iou(idx[s], ts.segment.index)
    if not iou.size:
        return {}
    rows, cols = linear_sum_assignment(-iou)
    return {segments[r]: out[c].track_id for r, c in zip(rows, cols, strict=True) if iou[r, c] >= min_iou}
