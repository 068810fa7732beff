"""Recompute the geometric labels of stored episodes from their simulator states (``rdmemory relabel``).

Every key frame stores the full MuJoCo ``qpos``, so boxes, poses and the nine relations can be recomputed
without simulating again, e.g. after a fix to how segment boxes are measured. Contacts are detected anew
at the stored positions (``mj_forward``); a contact that was only grazing when the frame was recorded may
flip. Each file is rewritten atomically; points, colours and visibility are kept as they are.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import mujoco
import numpy as np

from rdmemory.data.schema import Episode
from rdmemory.data.storage import list_episodes, read_episode, write_episode
from rdmemory.sim.relations import relations
from rdmemory.sim.world import SceneSpec, World


def relabel_episode(ep: Episode) -> tuple[Episode, int]:
    """``ep`` with poses, boxes and relations recomputed; also how many relation labels changed."""
    world = World(SceneSpec.from_dict(ep.scene))
    if world.model.nq != ep.qpos.shape[1]:
        raise ValueError(f"episode {ep.index}: stored qpos has {ep.qpos.shape[1]} numbers, its scene needs "
                         f"{world.model.nq}")
    poses, boxes, rels = [], [], []
    for q in ep.qpos:
        world.data.qpos[:] = q
        world.data.qvel[:] = 0.0
        mujoco.mj_forward(world.model, world.data)
        b = world.segment_boxes()
        poses.append(world.segment_poses())
        boxes.append(b)
        rels.append(relations(b, world.contact_matrix(), world.is_env))
    new_rel = np.stack(rels)
    changed = int((new_rel != ep.relations).sum())
    ep.poses = np.stack(poses).astype(np.float32)
    ep.boxes = np.stack(boxes).astype(np.float32)
    ep.relations = new_rel
    return ep, changed


def relabel(root: str | Path, progress: Callable[[int, int], None] | None = None) -> dict:
    """Relabel every episode under ``root`` in place; returns counts."""
    paths = list_episodes(root)
    changed = 0
    for k, p in enumerate(paths):
        ep, n = relabel_episode(read_episode(p))
        write_episode(p, ep)
        changed += n
        if progress:
            progress(k + 1, len(paths))
    return {"episodes": len(paths), "relation_labels_changed": changed}
