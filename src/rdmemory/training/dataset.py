"""Episodes on disk -> model-ready sequences: FPS-sampled segment clouds, observation masks, labels, actions.

Segments and IDs come from the simulator's ground truth here (the oracle tracker); ``perception``'s
tracker produces the same ``SequenceSample`` fields from raw clouds. The FPS sampling of a dataset is
done once and cached next to it (``.rdmemory_cache_v2.npz``); the cache is rebuilt when the episode
files change.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from rdmemory.data.schema import DatasetError, Episode
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.models.memory import prepare_points
from rdmemory.models.relational import encode_action_params
from rdmemory.vocabulary import Skill, relation_index

CACHE_NAME = ".rdmemory_cache_v2.npz"
N_POINTS = 128


@dataclass
class SequenceSample:
    """One episode as the model sees it. F frames, N segments, T = F - 1 actions."""

    points: np.ndarray  # (F, N, 128, 3) float16, FPS-ordered, zeros where not observed
    observed: np.ndarray  # (F, N) bool: the segment is visible (not occluded) in the frame
    pose: np.ndarray  # (F, N, 3) float32 box centres
    size: np.ndarray  # (F, N, 3) float32 box half-sizes
    relations: np.ndarray  # (F, N, N, 9) bool
    env: np.ndarray  # (N,) bool
    skill: np.ndarray  # (T,) int64
    actor: np.ndarray  # (T,) int64 acted-on segment
    theta: np.ndarray  # (T, 3) float32 (``encode_action_params``)
    success: np.ndarray  # (T,) bool
    n_objects: int  # segments, environment included (the paper's "number of objects")
    distractors: int
    index: int


def sample_from_episode(ep: Episode, n_points: int = N_POINTS) -> SequenceSample:
    """Build a ``SequenceSample`` from one episode (ground-truth segments)."""
    f, n = ep.n_frames, ep.n_segments
    points = np.zeros((f, n, n_points, 3), dtype=np.float16)
    observed = np.zeros((f, n), dtype=bool)
    for t in range(f):
        for s in range(n):
            pts, _ = ep.segment_points(t, s)
            if len(pts) and not ep.occluded[t, s]:
                try:
                    points[t, s] = prepare_points(pts, n_points)
                except ValueError as exc:
                    raise DatasetError(f"episode {ep.index} frame {t} segment {s}: {exc}") from exc
                observed[t, s] = True
    skills = [Skill.from_label(a.skill) for a in ep.actions]
    theta = np.zeros((0, 3), np.float32)
    if skills:
        theta = np.stack([encode_action_params(k, a.params) for k, a in zip(skills, ep.actions, strict=True)])
    return SequenceSample(
        points=points, observed=observed, pose=ep.boxes.mean(axis=2).astype(np.float32),
        size=((ep.boxes[:, :, 1] - ep.boxes[:, :, 0]) / 2).astype(np.float32),
        relations=ep.relations.astype(bool), env=ep.is_env.astype(bool),
        skill=np.array(skills, dtype=np.int64),
        actor=np.array([a.segment for a in ep.actions], dtype=np.int64),
        theta=theta.astype(np.float32), success=np.array([a.success for a in ep.actions], dtype=bool),
        n_objects=n, distractors=ep.distractors, index=ep.index,
    )


# Array fields of a sample and their number of dimensions (the cache stores shapes padded to 5).
_ARRAYS = {"points": 4, "observed": 2, "pose": 3, "size": 3, "relations": 4, "env": 1, "skill": 1, "actor": 1,
           "theta": 2, "success": 1}


def _fingerprint(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        st = p.stat()
        h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()


def load_samples(root: str | Path, limit: int | None = None, progress: bool = True) -> list[SequenceSample]:
    """All episodes of a dataset directory as samples, using (and refreshing) the FPS cache."""
    root = Path(root)
    paths = list_episodes(root)
    if not paths:
        raise DatasetError(f"{root}: no episode files (ep_*.h5) found")
    if limit is not None:
        paths = paths[:limit]
    key = _fingerprint(paths)
    cache = root / (CACHE_NAME if limit is None else f".rdmemory_cache_v2_{limit}.npz")
    if cache.exists():
        try:
            with np.load(cache, allow_pickle=False) as z:
                if str(z["key"]) == key:
                    return _unpack(z)
        except (OSError, ValueError, KeyError):
            pass  # a stale or damaged cache is rebuilt
    samples = [sample_from_episode(read_episode(p)) for p in tqdm(paths, desc=f"prepare {root.name}",
                                                                      disable=not progress, unit="ep")]
    _pack(cache, key, samples)
    return samples


def _pack(path: Path, key: str, samples: list[SequenceSample]) -> None:
    out: dict[str, np.ndarray] = {"key": np.array(key)}
    for name in _ARRAYS:
        arrs = [getattr(s, name) for s in samples]
        out[name] = np.concatenate([a.reshape(-1) for a in arrs])
        out[name + "_shape"] = np.array([a.shape + (0,) * (5 - a.ndim) for a in arrs], dtype=np.int64)
    out["meta"] = np.array([[s.n_objects, s.distractors, s.index] for s in samples], dtype=np.int64)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp.npz")  # per process: torchrun ranks may race
    try:
        np.savez(tmp, **out)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # a read-only dataset just goes uncached


def _unpack(z) -> list[SequenceSample]:
    fields: dict[str, list[np.ndarray]] = {}
    for name, ndim in _ARRAYS.items():
        flat, shapes, pos, parts = z[name], z[name + "_shape"], 0, []
        for shp in shapes:
            shape = tuple(int(v) for v in shp[:ndim])
            size = int(np.prod(shape))
            parts.append(flat[pos:pos + size].reshape(shape))
            pos += size
        fields[name] = parts
    meta = z["meta"]
    return [SequenceSample(**{k: fields[k][i] for k in _ARRAYS}, n_objects=int(meta[i, 0]),
                           distractors=int(meta[i, 1]), index=int(meta[i, 2])) for i in range(len(meta))]


def shifted(s: SequenceSample, d: np.ndarray) -> SequenceSample:
    """The sample moved by the horizontal offset ``d`` (2,) metres: observed clouds, box centres and the absolute
    targets of pick-and-place and pick-and-dump move; push displacements, sizes and relations do not."""
    off = np.array([d[0], d[1], 0.0], dtype=np.float32)
    points = s.points.astype(np.float32) + off * s.observed[..., None, None]  # unobserved clouds stay zeros
    theta = s.theta.copy()
    absolute = (s.skill == Skill.PICK_AND_PLACE) | (s.skill == Skill.PICK_AND_DUMP)
    theta[absolute, :2] += off[:2]
    return replace(s, points=points, pose=s.pose + off, theta=theta)


# The table's centre (x, y), ``sim.world.TABLE_CENTER``, which training may not import (it would load the simulator;
# tests/training/test_train.py checks that the two agree).
TABLE_CENTRE = (0.35, 0.0)
# A quarter turn about z, counter-clockwise: +x -> +y -> -x -> -y, so behind -> left -> front -> right -> behind.
_QUARTER = [relation_index(r) for r in ("left", "right", "front", "behind")]
_QUARTER_FROM = [relation_index(r) for r in ("behind", "front", "left", "right")]  # new left = old behind, ...


def rotated(s: SequenceSample, k: int, pivot: tuple[float, float] = TABLE_CENTRE) -> SequenceSample:
    """The sample turned by ``k`` quarter turns about the vertical axis through ``pivot`` (x, y): clouds, box
    centres and absolute targets turn about the pivot, push displacements turn, half-sizes swap x and y for an
    odd k, and the directional labels are renamed (behind -> left -> front -> right -> behind per turn).

    The labels stay exact: a quarter turn maps world axis-aligned boxes to world axis-aligned boxes, and every
    rule (``sim.relations``) treats the horizontal axes alike, so the relations of the turned boxes are the old
    ones renamed (tested against ``sim.relations.relations``). It is the scene as a camera turned by k x 90
    degrees about the table would see it; the robot's reach is not turned, which only skills' outcomes feel.
    """
    k %= 4
    if k == 0:
        return s
    c, sn = [(1, 0), (0, 1), (-1, 0), (0, -1)][k]
    rot = np.array([[c, -sn], [sn, c]], dtype=np.float32)
    piv = np.asarray(pivot, dtype=np.float32)

    def turn(xy: np.ndarray) -> np.ndarray:  # (..., 2) positions about the pivot
        return (xy - piv) @ rot.T + piv

    points = s.points.astype(np.float32)
    points[..., :2] = turn(points[..., :2])
    points *= s.observed[..., None, None]  # unobserved clouds stay zeros
    pose = s.pose.copy()
    pose[..., :2] = turn(pose[..., :2])
    size = s.size[..., [1, 0, 2]] if k % 2 else s.size.copy()
    theta = s.theta.copy()
    absolute = (s.skill == Skill.PICK_AND_PLACE) | (s.skill == Skill.PICK_AND_DUMP)
    theta[absolute, :2] = turn(theta[absolute, :2])
    theta[~absolute, :2] = theta[~absolute, :2] @ rot.T  # a push's (dx, dy) turns, its length does not
    relations = s.relations.copy()
    for _ in range(k):
        relations[..., _QUARTER] = relations[..., _QUARTER_FROM]
    return replace(s, points=points, pose=pose, size=size, theta=theta, relations=relations)


class SequenceDataset(torch.utils.data.Dataset):
    """Samples with IDs drawn per access: a random injective map of segments to 0..n_ids-1 in training
    (so no meaning is tied to an ID), segment order 0..N-1 otherwise. With ``shift`` > 0 each access also
    moves the sample by a uniform horizontal offset in [-shift, shift] metres (``shifted``); with ``rotate``
    > 0 it is turned, with that probability, by 1-3 quarter turns about the table's centre (``rotated``).

    The draws of access ``i`` come from a generator seeded by (``key``, i) alone, so they do not depend on which
    samples were read before: a run resumed in the middle of an epoch draws what the uninterrupted one would."""

    def __init__(self, samples: list[SequenceSample], n_ids: int, random_ids: bool, seed: int = 0,
                 shift: float = 0.0, rotate: float = 0.0) -> None:
        too_big = [s.index for s in samples if s.n_objects > n_ids]
        if too_big:
            raise ValueError(f"episodes {too_big[:5]} have more segments than the model's {n_ids} IDs")
        self.samples, self.n_ids, self.random_ids, self.shift, self.rotate = samples, n_ids, random_ids, shift, rotate
        self.key: tuple[int, ...] = (seed,)

    def set_key(self, *words: int) -> None:
        """Seed words of the draws from now on, e.g. (seed, epoch, rank) per epoch."""
        self.key = tuple(int(w) for w in words)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> tuple[SequenceSample, np.ndarray]:
        s = self.samples[i]
        rng = np.random.default_rng([*self.key, i])
        ids = rng.permutation(self.n_ids)[: s.n_objects] if self.random_ids else np.arange(s.n_objects)
        if self.rotate and rng.random() < self.rotate:
            s = rotated(s, int(rng.integers(1, 4)))
        if self.shift:
            s = shifted(s, rng.uniform(-self.shift, self.shift, size=2))
        return s, ids


def collate(items: list[tuple[SequenceSample, np.ndarray]]) -> dict[str, torch.Tensor]:
    """Pad a list of samples to (B, F_max, S_max, ...) tensors with ``exists`` / ``frame_valid`` masks."""
    b = len(items)
    f = max(s.points.shape[0] for s, _ in items)
    n = max(s.n_objects for s, _ in items)
    p = items[0][0].points.shape[2]
    t = max(f - 1, 1)
    out = {
        "points": torch.zeros(b, f, n, p, 3), "observed": torch.zeros(b, f, n, dtype=torch.bool),
        "pose": torch.zeros(b, f, n, 3), "size": torch.zeros(b, f, n, 3), "relations": torch.zeros(b, f, n, n, 9),
        "env": torch.zeros(b, n), "exists": torch.zeros(b, n, dtype=torch.bool),
        "ids": torch.zeros(b, n, dtype=torch.long), "frame_valid": torch.zeros(b, f, dtype=torch.bool),
        "skill": torch.zeros(b, t, dtype=torch.long), "actor": torch.zeros(b, t, dtype=torch.long),
        "theta": torch.zeros(b, t, 3), "success": torch.zeros(b, t, dtype=torch.bool),
        "n_objects": torch.zeros(b, dtype=torch.long), "distractors": torch.zeros(b, dtype=torch.long),
    }
    for i, (s, ids) in enumerate(items):
        fi, ni, ti = s.points.shape[0], s.n_objects, s.points.shape[0] - 1
        out["points"][i, :fi, :ni] = torch.from_numpy(s.points.astype(np.float32))
        out["observed"][i, :fi, :ni] = torch.from_numpy(s.observed)
        out["pose"][i, :fi, :ni] = torch.from_numpy(s.pose)
        out["size"][i, :fi, :ni] = torch.from_numpy(s.size)
        out["relations"][i, :fi, :ni, :ni] = torch.from_numpy(s.relations.astype(np.float32))
        out["env"][i, :ni] = torch.from_numpy(s.env.astype(np.float32))
        out["exists"][i, :ni] = True
        out["ids"][i, :ni] = torch.from_numpy(ids)
        out["frame_valid"][i, :fi] = True
        out["skill"][i, :ti] = torch.from_numpy(s.skill)
        out["actor"][i, :ti] = torch.from_numpy(s.actor)
        out["theta"][i, :ti] = torch.from_numpy(s.theta)
        out["success"][i, :ti] = torch.from_numpy(s.success)
        out["n_objects"][i], out["distractors"][i] = s.n_objects, s.distractors
    return out
