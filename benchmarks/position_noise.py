"""What relation F1 a model could score that knew every box exactly but where it is, to within a given error: the
labels of each scored frame recomputed by the rules of ``sim.relations`` from the true boxes, each movable object's
box moved by N(0, sigma) m per axis, scored against the true labels as ``rdmemory eval relations`` scores a model.

    .venv/bin/python benchmarks/position_noise.py --data data/tune-objects data/tune-distractors --episodes 100 \
        [--sigmas 0 0.0025 0.005 0.01 0.02 0.03] [--repeats 3] [--out DIR]

Every relation but contact is a threshold on box faces and centres, so a centimetre's error in where an object is
flips the labels of the pairs that lie within a centimetre of a threshold. D_p is off by 1-2 cm on visible objects
and 2-3 cm on the object a push moved (BENCHMARKS.md, *Push outcomes*); this says what F1 that precision allows, and
which relations it costs. Two noise models: ``all``, every movable object's box moved (a model as imprecise
everywhere), and ``acted``, the acted-on object's box alone (the rest exact: where after-action predictions err
most). The environment (table, shelf) stays; the boxes' sizes stay; the tall box's oriented footprint moves with
its box; contacts stay as the simulator found them. Scored as Table I: frames t >= 1, the ordered pairs of segments
seen at some frame before t.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

import rdmemory  # noqa: F401  (sets the headless GL backend)
from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.sim.relations import relations
from rdmemory.sim.world import SceneSpec, World
from rdmemory.vocabulary import RELATIONS


def frames(path) -> list[dict]:
    """The scored frames of one episode: true boxes, contacts, footprints, labels, the scored pairs and the actor."""
    ep = read_episode(path)
    world = World(SceneSpec.from_dict(ep.scene))
    known = np.logical_or.accumulate(~ep.occluded, axis=0)  # (F, N) seen at some frame <= t
    out = []
    for t in range(1, ep.n_frames):
        world.data.qpos[:] = ep.qpos[t]
        world.data.qvel[:] = 0.0
        mujoco.mj_forward(world.model, world.data)
        boxes = world.label_boxes()
        contact = world.contact_matrix()
        feet = world.label_footprints()
        labels = relations(boxes, contact, world.is_env, world.is_container, feet)
        n = len(boxes)
        scored = ~np.eye(n, dtype=bool) & known[t - 1][:, None] & known[t - 1][None, :]
        out.append({"boxes": boxes, "contact": contact, "feet": feet, "labels": labels, "scored": scored,
                    "is_env": world.is_env, "is_container": world.is_container,
                    "actor": ep.actions[t - 1].segment})
    return out


def noisy_labels(f: dict, sigma: float, mode: str, rng: np.random.Generator) -> np.ndarray:
    """The labels of frame ``f`` with the movable boxes (``mode`` all) or the actor's (``acted``) moved by noise."""
    n = len(f["boxes"])
    shift = rng.normal(0.0, sigma, (n, 3)) if sigma > 0 else np.zeros((n, 3))
    moved = ~f["is_env"] if mode == "all" else np.arange(n) == f["actor"]
    shift[~moved] = 0.0
    boxes = f["boxes"] + shift[:, None, :]
    feet = {k: c + shift[k, :2] for k, c in f["feet"].items()}
    return relations(boxes, f["contact"], f["is_env"], f["is_container"], feet)


def f1(tp: np.ndarray, fp: np.ndarray, fn: np.ndarray) -> float:
    tp, fp, fn = int(tp.sum()), int(fp.sum()), int(fn.sum())
    return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else float("nan")


def measure(all_frames: list[dict], sigma: float, mode: str, repeats: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    k = len(RELATIONS)
    tp, fp, fn = np.zeros(k, np.int64), np.zeros(k, np.int64), np.zeros(k, np.int64)
    for _ in range(repeats if sigma > 0 else 1):
        for f in all_frames:
            g = f["labels"][f["scored"]]
            p = noisy_labels(f, sigma, mode, rng)[f["scored"]]
            tp += (p & g).sum(0)
            fp += (p & ~g).sum(0)
            fn += (~p & g).sum(0)
    return {"all": f1(tp, fp, fn), **{r: f1(tp[i], fp[i], fn[i]) for i, r in enumerate(RELATIONS)}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", nargs="+", default=["data/tune-objects", "data/tune-distractors"])
    parser.add_argument("--episodes", type=int, default=100, help="the first N episodes of each split")
    parser.add_argument("--sigmas", type=float, nargs="+", default=[0.0, 0.0025, 0.005, 0.01, 0.02, 0.03],
                        help="position errors' std per axis (m)")
    parser.add_argument("--repeats", type=int, default=3, help="noise draws per frame and sigma")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    if args.episodes < 1 or args.repeats < 1 or any(s < 0 for s in args.sigmas):
        parser.error("--episodes and --repeats must be >= 1 and --sigmas >= 0")
    t0 = time.perf_counter()
    shown = ("front", "behind", "left", "below", "boundary", "inside")
    rows = ["| split | noise on | sigma (cm) | F1 | " + " | ".join(shown) + " |",
            "|---|---|---|---|" + "---|" * len(shown)]
    data = {}
    for root in args.data:
        paths = list_episodes(root)[: args.episodes]
        if not paths:
            raise SystemExit(f"{root}: no episodes")
        all_frames = [f for p in paths for f in frames(p)]
        for mode in ("all", "acted"):
            for sigma in args.sigmas:
                if mode == "acted" and sigma == 0:
                    continue
                m = measure(all_frames, sigma, mode, args.repeats, args.seed)
                data[f"{root}/{mode}/{sigma}"] = m
                rows.append(f"| {root} | {mode} | {100 * sigma:g} | {m['all']:.3f} | "
                            + " | ".join(f"{m[r]:.3f}" for r in shown) + " |")
        print(f"{root}: {len(paths)} episodes, {len(all_frames)} scored frames", flush=True)
    text = "\n".join(rows)
    print(text)
    if args.out:
        write_benchmark(args.out, "position_noise", text, t0, data)


if __name__ == "__main__":
    main()
