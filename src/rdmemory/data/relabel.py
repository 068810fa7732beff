"""Recompute stored episodes from their simulator states, without simulating again.

Every key frame stores the full MuJoCo ``qpos``, so

- ``rdmemory relabel DIR`` recomputes boxes, poses and the nine relations in place (e.g. after a fix to how
  segment boxes are measured); points, colours and visibility are kept as they are;
- ``rdmemory rerender SRC OUT`` renders every key frame again from the stored state, with the stored camera,
  into a new directory: points, colours, visibility, robot points and labels (e.g. after a fix to how
  objects look that leaves their collision shapes as they were). Actions
  and states are copied; it skips episodes already in ``OUT``, so a stopped run resumes. ``--camera train`` or
  ``novel`` renders the same states from the training or the novel viewpoint instead (jittered per episode as
  ``generate`` does), which separates what a viewpoint costs the model from what the scenes do. The scenarios
  hide objects from the camera they were drawn for, so from another one fewer may be hidden.

Contacts are detected anew at the stored positions (``mj_forward``); a contact that was only grazing when
the frame was recorded may flip. Every file is written atomically.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Iterator
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from rdmemory.data.generate import spawn_pool, stack_frames
from rdmemory.data.schema import DatasetError, Episode
from rdmemory.data.storage import list_episodes, read_episode, write_episode
from rdmemory.sim.camera import NOVEL_CAMERA, TRAIN_CAMERA, CameraSpec, RGBDCamera, jittered
from rdmemory.sim.observation import observe
from rdmemory.sim.world import SceneSpec, World


@dataclass(frozen=True)
class RelabelConfig:
    """What ``rdmemory relabel`` does: boxes, poses and relations recomputed from a dataset's stored states."""

    dir: str  # dataset directory, rewritten in place


@dataclass(frozen=True)
class RerenderConfig:
    """What ``rdmemory rerender`` does: a dataset's key frames rendered again from its stored states."""

    src: str  # dataset directory to read
    out: str  # directory to write the re-rendered episodes into (resumable)
    workers: int = 1  # worker processes
    camera: str = "stored"  # stored: each episode's own camera; train or novel: that viewpoint, jittered per episode

    def __post_init__(self) -> None:
        if self.camera not in RERENDER_CAMERAS:
            raise ValueError(f"camera must be one of {RERENDER_CAMERAS}, got {self.camera!r}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")


RERENDER_CAMERAS = ("stored", "train", "novel")
_VIEWPOINTS = {"train": TRAIN_CAMERA, "novel": NOVEL_CAMERA}


def episode_camera(ep: Episode, camera: str) -> CameraSpec:
    """The camera ``rerender`` draws ``ep`` with: its stored one, or the ``camera`` viewpoint jittered as
    ``generate`` jitters it, from a generator seeded by the episode's seed and index (reproducible)."""
    if camera == "stored":
        return SceneSpec.from_dict(ep.scene).camera
    if camera not in _VIEWPOINTS:
        raise ValueError(f"camera must be one of {RERENDER_CAMERAS}, got {camera!r}")
    return jittered(_VIEWPOINTS[camera], np.random.default_rng(np.random.SeedSequence([ep.seed, ep.index, 2])))


def _world_at_states(ep: Episode) -> tuple[World, Iterator[None]]:
    """The episode's world, and an iterator that puts it in each stored key-frame state in turn."""
    world = World(SceneSpec.from_dict(ep.scene))
    if world.model.nq != ep.qpos.shape[1]:
        raise ValueError(f"episode {ep.index}: stored qpos has {ep.qpos.shape[1]} numbers, its scene needs "
                         f"{world.model.nq}")

    def states() -> Iterator[None]:
        for q in ep.qpos:
            world.data.qpos[:] = q
            world.data.qvel[:] = 0.0
            mujoco.mj_forward(world.model, world.data)
            yield

    return world, states()


def relabel_episode(ep: Episode) -> tuple[Episode, int]:
    """``ep`` with poses, boxes and relations recomputed; also how many relation labels changed."""
    world, states = _world_at_states(ep)
    poses, boxes, rels = [], [], []
    for _ in states:
        b = world.label_boxes()
        poses.append(world.segment_poses())
        boxes.append(b)
        rels.append(world.label_relations(b))
    new_rel = np.stack(rels)
    changed = int((new_rel != ep.relations).sum())
    ep.poses = np.stack(poses).astype(np.float32)
    ep.boxes = np.stack(boxes).astype(np.float32)
    ep.relations = new_rel
    return ep, changed


def _named(path: str | Path, fn, ep: Episode):
    """``fn(ep)``, with a scene that cannot be built (a crafted ``scene_json``, a state of the wrong size) blamed
    on the episode's file."""
    try:
        return fn(ep)
    except ValueError as exc:
        raise DatasetError(f"{path}: field 'scene_json' or 'qpos' does not describe a scene: {exc}") from None


def relabel(root: str | Path, progress: Callable[[int, int], None] | None = None) -> dict:
    """Relabel every episode under ``root`` in place; returns counts."""
    paths = list_episodes(root)
    changed = 0
    for k, p in enumerate(paths):
        ep, n = _named(p, relabel_episode, read_episode(p))
        write_episode(p, ep)
        changed += n
        if progress:
            progress(k + 1, len(paths))
    return {"episodes": len(paths), "relation_labels_changed": changed}


def rerender_episode(ep: Episode, camera: str = "stored") -> Episode:
    """``ep`` with every key frame rendered again from its stored state and camera (labels recomputed too);
    ``camera`` as ``episode_camera``, recorded in the episode's scene.

    Point subsampling draws from a generator seeded by the episode's seed and index, so a re-render is
    reproducible.
    """
    if camera != "stored":
        ep.scene = {**ep.scene, "camera": episode_camera(ep, camera).to_dict()}
    world, states = _world_at_states(ep)
    rng = np.random.default_rng(np.random.SeedSequence([ep.seed, ep.index, 1]))
    cam = RGBDCamera(world.model, world.scene.camera)
    try:
        frames = [observe(world, cam, rng) for _ in states]
    finally:
        cam.close()
    stacked = stack_frames(frames)
    stacked["qpos"] = ep.qpos  # the state as simulated, not as re-read
    for key, value in stacked.items():
        setattr(ep, key, value)
    return ep


def _rerender_file(src: str, target: str, camera: str = "stored") -> tuple[int, int]:
    """Worker task: re-render one episode file into ``target``; (occluded flags changed, segment-frames)."""
    ep = read_episode(src)
    before = ep.occluded.copy()
    ep = _named(src, lambda e: rerender_episode(e, camera), ep)
    write_episode(target, ep)
    return int((before != ep.occluded).sum()), int(before.size)


def rerender(src: str | Path, out: str | Path, workers: int = 1,
             progress: Callable[[int, int], None] | None = None, camera: str = "stored") -> dict:
    """Re-render every episode of ``src`` into ``out`` (same file names and manifest; another ``camera`` than
    the stored one is recorded in it as ``rerender_camera``) with ``workers`` processes; episodes already in
    ``out`` are skipped. Returns counts, including how many segment-frames changed their occluded flag."""
    src, out = Path(src), Path(out)
    RerenderConfig(str(src), str(out), workers, camera)  # the values' checks
    if src.resolve() == out.resolve():
        raise ValueError(f"rerender: the output {out} is the source; give a new directory (the source is kept)")
    paths = list_episodes(src)
    if not (src / "dataset.json").exists():
        raise ValueError(f"{src}: not a dataset directory (dataset.json missing)")
    out.mkdir(parents=True, exist_ok=True)
    manifest = json.loads((src / "dataset.json").read_text())
    if camera != "stored":
        manifest["rerender_camera"] = camera
    if (out / "dataset.json").exists():
        have = json.loads((out / "dataset.json").read_text())
        keys = {*manifest, "rerender_camera"}
        if {k: have.get(k) for k in keys} != {k: manifest.get(k) for k in keys}:
            raise ValueError(f"{out / 'dataset.json'} holds {have}, not the manifest of {src} ({manifest})")
    elif camera == "stored":
        shutil.copyfile(src / "dataset.json", out / "dataset.json")
    else:
        (out / "dataset.json").write_text(json.dumps(manifest, indent=2) + "\n")
    todo = [(str(p), str(out / p.name), camera) for p in paths if not (out / p.name).exists()]
    counts = {"episodes": 0, "skipped": len(paths) - len(todo), "occluded_flags_changed": 0, "segment_frames": 0}

    def tally(result: tuple[int, int]) -> None:
        counts["episodes"] += 1
        counts["occluded_flags_changed"] += result[0]
        counts["segment_frames"] += result[1]
        if progress:
            progress(counts["skipped"] + counts["episodes"], len(paths))

    if workers == 1:
        for job in todo:
            tally(_rerender_file(*job))
        return counts
    with spawn_pool(workers) as pool:
        for fut in as_completed([pool.submit(_rerender_file, *job) for job in todo]):
            tally(fut.result())
    return counts
