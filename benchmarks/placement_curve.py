"""Where does the model think a placement stops landing inside a container? Its curve against the simulator's.

    .venv/bin/python benchmarks/placement_curve.py --checkpoints NAME=DIR ... --data data/tune-objects
        [--truth data/train-near] [--out DIR]

For the container scenes of a split: the memory gets frame 0 (ground-truth segments), and the model predicts
inside(target, container) after pick-and-place of the target (the object the data's first action put into the
container) at a grid of spots 0-16 cm from the container's centre in 8 directions. Printed: the mean predicted
probability by distance. The simulator's curve comes from ``--truth``, a dataset of the ``near`` scenario: the
share of its placements of an object that ended inside the container, by the target's distance from the
container's centre. A model that planned well would follow it; the planner takes any placement predicted at
``goal_confidence`` (0.9) or more, and among those the one nearest the middle of the workspace.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from container_probe import CONTAINER, container_scenes  # benchmarks/container_probe.py, beside this script

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.planning.planner import theta_batch
from rdmemory.vocabulary import RELATIONS, Skill

EDGES = np.arange(0.0, 0.18, 0.02)  # m: the distance bins' edges, and the grid's rings at their middles
DIRECTIONS = 8


def truth_curve(root: str) -> list[float | None]:
    """Share of the ``near`` placements of a small object at each distance bin that ended inside a container."""
    k = RELATIONS.index("inside")
    hits, counts = np.zeros(len(EDGES) - 1), np.zeros(len(EDGES) - 1)
    for path in list_episodes(root):
        ep = read_episode(path)
        conts = [ep.segment_names.index(o["name"]) for o in ep.scene["objects"] if o["shape"] in ("bowl", "pitcher")]
        for t, a in enumerate(ep.actions):
            for j in conts:
                if a.skill != "pick_and_place" or a.segment == j:
                    continue
                b = np.searchsorted(EDGES, np.linalg.norm(np.asarray(a.params[:2]) - ep.poses[t, j, :2])) - 1
                if 0 <= b < len(counts):
                    counts[b] += 1
                    hits[b] += ep.relations[t + 1, a.segment, j, k]
    return [float(h / c) if c else None for h, c in zip(hits, counts, strict=True)]


@torch.no_grad()
def model_curve(spec: str, root: str, scenes: int) -> list[float]:
    """Mean predicted p(inside(target, container)) at each ring, over the first ``scenes`` container scenes."""
    model, _ = load_checkpoint(resolve_checkpoint(spec)[1])
    k = RELATIONS.index("inside")
    rings = (EDGES[:-1] + EDGES[1:]) / 2
    angles = np.linspace(-np.pi, np.pi, DIRECTIONS, endpoint=False)
    offsets = np.stack([np.outer(rings, np.cos(angles)), np.outer(rings, np.sin(angles))], -1).reshape(-1, 2)
    probs, used = [], 0
    for ep, target, mem in container_scenes(model, root):
        carry = mem.carry
        keep = torch.nonzero(carry.present[0]).squeeze(1)
        compact = {int(s): i for i, s in enumerate(keep)}
        n = len(offsets)
        x = carry.state[:, keep].expand(n, -1, -1)  # (n, K, W)
        present = torch.ones(n, len(keep), dtype=torch.bool)
        ids = keep.unsqueeze(0).expand(n, -1)
        skill = torch.full((n,), int(Skill.PICK_AND_PLACE))
        actor = torch.full((n,), compact[mem.slot_of(target)])
        spots = torch.from_numpy(ep.poses[0, CONTAINER, :2] + offsets).float()
        x = model.step(x, present, ids, skill, actor, theta_batch(skill, spots))
        a = torch.tensor([compact[mem.slot_of(target)]])
        b = torch.tensor([compact[mem.slot_of(CONTAINER)]])
        p = torch.sigmoid(model.relation_decoder.pairs(x, a, b)[:, 0, k]).numpy()  # (n,)
        probs.append(p.reshape(len(rings), DIRECTIONS).mean(1))
        used += 1
        if used >= scenes:
            break
    return [float(v) for v in np.mean(probs, 0)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", nargs="+", required=True)
    parser.add_argument("--data", default="data/tune-objects")
    parser.add_argument("--truth", default="data/train-near")
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    rows = {"simulator": truth_curve(args.truth)} if args.truth else {}
    for spec in args.checkpoints:
        rows[resolve_checkpoint(spec)[0]] = model_curve(spec, args.data, args.scenes)
    head = [f"{100 * a:.0f}-{100 * b:.0f} cm" for a, b in zip(EDGES[:-1], EDGES[1:], strict=True)]
    lines = ["| p(inside) after placing at | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for name, curve in rows.items():
        lines.append(f"| {name} | " + " | ".join("-" if v is None else f"{v:.2f}" for v in curve) + " |")
    print("\n".join(lines))
    if args.out:
        write_benchmark(args.out, "placement_curve", "\n".join(lines), t0, data=rows)


if __name__ == "__main__":
    main()
