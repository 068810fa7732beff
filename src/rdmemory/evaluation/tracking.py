"""Tracking evaluation against the simulator's segment ids (``rdmemory eval tracking``).

Per episode the tracker sees each key frame as the camera does: all segment points plus the robot's
points, merged, with the robot's joint state, and the executed action (acted-on object given as the track
the tracker currently has on it). Metrics:

- IDF1, ID switches, MOTA from motmetrics (CLEAR / identity metrics), with 1 - IoU of point sets as the
  distance and IoU >= 0.5 to match; ground truth is every movable object visible in the frame.
- segment IoU: mean IoU of matched (object, segment) pairs.
- re-identification: of the objects that were seen, hidden for at least one key frame and then detected
  again (a segment with IoU >= 0.5), the share that got their earlier track ID back, judged at the first
  detection. Reappearances the segmenter misses (the object is back in view, but with too few points or
  merged into another segment) are counted apart, as ``reappear_missed``; ``reid_strict`` judges every
  reappearance at its first visible frame and counts a miss as a failure.
- false new IDs: tracks started on an object that already had a track.
- per-frame cost of segmentation + tracking.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from rdmemory.data.schema import Episode
from rdmemory.models.memory import prepare_points
from rdmemory.perception.tracking import (
    FrameAction,
    GeometricTracker,
    TrackedSegment,
    match_to_truth,
    merge_frame,
    point_iou,
)
from rdmemory.results import write_json
from rdmemory.training.dataset import SequenceSample, sample_from_episode
from rdmemory.vocabulary import Skill

MATCH_IOU = 0.5


def episode_frame(ep: Episode, t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame t as the camera sees it: (P, 3) points, (P, 3) colours, (P,) true segment (-2 robot)."""
    segs = [ep.segment_points(t, s) for s in range(ep.n_segments)]
    return merge_frame([p for p, _ in segs], [c for _, c in segs], ep.frame_robot_points(t))


@dataclass
class TrackedEpisode:
    frames: list[list[TrackedSegment]]
    labels: list[np.ndarray]
    seconds: list[float]
    assignment: list[dict[int, int]]  # per frame: true segment -> track ID (IoU >= 0.5, Hungarian)


def track_episode(ep: Episode, tracker: GeometricTracker | None = None) -> TrackedEpisode:
    """Run a tracker over an episode's key frames."""
    tracker = tracker or GeometricTracker()
    frames, labels, seconds, assignment = [], [], [], []
    gt_to_track: dict[int, int] = {}
    for t in range(ep.n_frames):
        pts, cols, lab = episode_frame(ep, t)
        action = None
        if t:
            a = ep.actions[t - 1]
            tid = gt_to_track.get(a.segment)
            if tid is not None:
                action = FrameAction(Skill.from_label(a.skill), tid, np.asarray(a.params))
        t0 = time.perf_counter()
        out = tracker.update(pts, cols, ep.qpos[t, :9], action)
        seconds.append(time.perf_counter() - t0)
        match = match_to_truth(out, lab, [s for s in range(ep.n_segments) if not ep.occluded[t, s]], MATCH_IOU)
        gt_to_track.update(match)
        frames.append(out)
        labels.append(lab)
        assignment.append(match)
    return TrackedEpisode(frames, labels, seconds, assignment)


def tracking_metrics(episodes: list[tuple[Episode, TrackedEpisode]]) -> dict:
    """Pool the metrics of the module docstring over tracked episodes."""
    import motmetrics as mm

    accs, ious, reid_ok, reid_n, false_new = [], [], 0, 0, 0
    strict_ok, strict_n, missed = 0, 0, 0
    seconds: list[float] = []
    for ep, tr in episodes:
        acc = mm.MOTAccumulator(auto_id=True)
        last_track: dict[int, int] = {}
        hidden: dict[int, str] = {}  # object -> "hidden" (out of view) or "missed" (back, not detected yet)
        owner: dict[int, int] = {}  # track -> true object it started on
        for t, (out, lab) in enumerate(zip(tr.frames, tr.labels, strict=True)):
            objs = [s for s in range(ep.n_segments) if not ep.is_env[s] and not ep.occluded[t, s]]
            hyps = [ts for ts in out if not ts.segment.is_env]
            dist = np.full((len(objs), len(hyps)), np.nan)
            for i, s in enumerate(objs):
                gi = np.flatnonzero(lab == s)
                for j, ts in enumerate(hyps):
                    v = point_iou(gi, ts.segment.index)
                    if v >= MATCH_IOU:
                        dist[i, j] = 1.0 - v
                        ious.append(v)
            acc.update(objs, [ts.track_id for ts in hyps], dist)
            match = tr.assignment[t]
            for s in range(ep.n_segments):
                if ep.is_env[s]:
                    continue
                if ep.occluded[t, s]:
                    if s in last_track and s not in hidden:
                        hidden[s] = "hidden"
                    continue
                tid = match.get(s)
                if hidden.get(s) == "hidden":
                    strict_n += 1
                    strict_ok += int(tid is not None and tid == last_track[s])
                    if tid is None:
                        missed += 1
                        hidden[s] = "missed"
                if s in hidden and tid is not None:
                    del hidden[s]
                    reid_n += 1
                    reid_ok += int(tid == last_track[s])
                if tid is not None:
                    if tid not in owner:
                        owner[tid] = s
                        if s in last_track:
                            false_new += 1  # a fresh track on an object that had one
                    last_track[s] = tid
        accs.append(acc)
        seconds += tr.seconds
    mh = mm.metrics.create()
    summary = mh.compute_many(accs, metrics=["idf1", "num_switches", "mota", "num_objects"],
                              generate_overall=True).loc["OVERALL"]
    return {"idf1": float(summary["idf1"]), "id_switches": int(summary["num_switches"]),
            "mota": float(summary["mota"]), "gt_detections": int(summary["num_objects"]),
            "segment_iou": float(np.mean(ious)) if ious else float("nan"),
            "reid_accuracy": reid_ok / reid_n if reid_n else float("nan"), "reid_events": reid_n,
            "reappear_missed": missed, "reid_strict": strict_ok / strict_n if strict_n else float("nan"),
            "false_new_ids": false_new, "episodes": len(episodes),
            "ms_per_frame_median": 1000 * float(np.median(seconds)), "ms_per_frame_p95":
            1000 * float(np.percentile(seconds, 95))}


def sample_from_tracking(ep: Episode, tr: TrackedEpisode, n_points: int = 128) -> SequenceSample:
    """The model's input built from the tracker's segments instead of the ground truth.

    Each track is tied to the true segment it covered most often (Hungarian over the whole episode), so
    the labels stay those of the simulator; a track that switches objects feeds the wrong cloud into its
    slot, which is what this measures. Tracks tied to no true segment are left out (no label to score).
    """
    from scipy.optimize import linear_sum_assignment

    base = sample_from_episode(ep, n_points)
    tids = sorted({ts.track_id for out in tr.frames for ts in out})
    votes = np.zeros((ep.n_segments, len(tids)))
    col = {t: i for i, t in enumerate(tids)}
    for match in tr.assignment:
        for s, tid in match.items():
            votes[s, col[tid]] += 1
    rows, cols = linear_sum_assignment(-votes)
    slot_track = {int(r): tids[c] for r, c in zip(rows, cols, strict=True) if votes[r, c] > 0}
    points = np.zeros_like(base.points)
    observed = np.zeros_like(base.observed)
    for t, out in enumerate(tr.frames):
        by_id = {ts.track_id: ts.segment for ts in out}
        for s, tid in slot_track.items():
            seg = by_id.get(tid)
            if seg is not None and len(seg.points) >= 1:
                points[t, s] = prepare_points(seg.points, n_points)
                observed[t, s] = True
    base.points, base.observed = points, observed
    return base


def plot_tracks(ep: Episode, tr: TrackedEpisode, path: str) -> None:
    """Top-down view of every key frame: points coloured by track ID, labelled; hidden tracks greyed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(tr.frames)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.4), squeeze=False)
    cmap = plt.get_cmap("tab10")
    for t, (ax, out) in enumerate(zip(axes[0], tr.frames, strict=True)):
        for ts in out:
            p = ts.segment.points
            if ts.segment.is_env:
                ax.scatter(p[:, 1], p[:, 0], s=0.3, c="0.8")
                continue
            ax.scatter(p[:, 1], p[:, 0], s=1.5, color=cmap(ts.track_id % 10))
            c = p.mean(0)
            ax.text(c[1], c[0], str(ts.track_id), fontsize=9, weight="bold")
        title = "start" if t == 0 else f"after {ep.actions[t - 1].skill}"
        ax.set(title=title, xlim=(0.45, -0.45), ylim=(-0.15, 0.85), aspect="equal")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"episode {ep.index} ({ep.scenario}): track IDs, top view (robot at the bottom)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@dataclass(frozen=True)
class EvalTrackingConfig:
    """What ``rdmemory eval tracking`` does; the CLI flags are these fields."""

    data: tuple[str, ...] = ("data/test-objects", "data/test-distractors")  # split directories to track
    out: str = "out/tracking"  # tracking.md, tracking.json and top-view pictures
    max_episodes: int = 0  # track at most this many episodes per split (0: all)
    pictures: int = 3  # episodes per split drawn as top-view pictures

    def __post_init__(self) -> None:
        if not self.data:
            raise ValueError("data: give at least one split directory")
        if self.max_episodes < 0 or self.pictures < 0:
            raise ValueError(f"max_episodes and pictures must be >= 0, got {self.max_episodes}, {self.pictures}")


def evaluate_tracking(cfg: EvalTrackingConfig, progress: bool = True) -> dict[str, dict]:
    """Track every episode of every split; write ``tracking.md``, ``tracking.json`` and a few PNGs."""
    from pathlib import Path

    from tqdm import tqdm

    from rdmemory.data.storage import dataset_split, list_episodes, read_episode

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for d in cfg.data:
        split = dataset_split(d)
        paths = list_episodes(d)[: cfg.max_episodes or None]
        done = []
        for k, p in enumerate(tqdm(paths, desc=f"track {split}", disable=not progress, unit="ep")):
            ep = read_episode(p)
            tracked = track_episode(ep)
            done.append((ep, tracked))
            if k < cfg.pictures:
                plot_tracks(ep, tracked, str(out / f"{split}_ep{ep.index:03d}.png"))
        results[split] = tracking_metrics(done)
    lines = ["| split | IDF1 | ID switches | MOTA | segment IoU | re-id | re-id events | reappearances missed | "
             "re-id (strict) | false new IDs | ms/frame (median, p95) | episodes |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for split, r in results.items():
        lines.append(f"| {split} | {r['idf1']:.3f} | {r['id_switches']} | {r['mota']:.3f} | {r['segment_iou']:.3f} "
                     f"| {r['reid_accuracy']:.3f} | {r['reid_events']} | {r['reappear_missed']} | "
                     f"{r['reid_strict']:.3f} | {r['false_new_ids']} | "
                     f"{r['ms_per_frame_median']:.0f}, {r['ms_per_frame_p95']:.0f} | {r['episodes']} |")
    (out / "tracking.md").write_text("\n".join(lines) + "\n")
    write_json(out / "tracking.json", results)
    return results
