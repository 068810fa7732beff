"""How well DOOM moves what it remembers: the pose error of hidden objects that move in an action, and the
relation F1 with the true displacement in place of the predicted one (an upper bound for DOOM's memory).

    .venv/bin/python benchmarks/doom_displacement.py --checkpoint checkpoints/doom \
        --data data/v3/test-objects data/v3/test-distractors

For every action whose acted-on scene holds a segment not observed at frame t (remembered) that moves more
than ``MOVED_HIDDEN`` in the action: the distance between the pose D_p decodes from x'_{t+1} and the true
one. Then the split's F1 (all / memory / memory-moved pairs, as ``rdmemory eval relations``) with DOOM's
remembered clouds moved by the predicted displacement (as evaluated) and by the true one.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rdmemory.evaluation import relations as rel
from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import rollout_sequence
from rdmemory.training.dataset import SequenceDataset, collate, load_samples


@torch.no_grad()
def moved_pose_errors(model, samples) -> tuple[list[float], list[float]]:
    """(pose error, true move) in metres of every remembered segment that moves in an action."""
    ds = SequenceDataset(samples, model.cfg.n_ids, random_ids=False)
    errors, moves = [], []
    for start in range(0, len(ds), 16):
        items = [ds[i] for i in range(start, min(start + 16, len(ds)))]
        pose = model.pose_decoder(rollout_sequence(model, collate(items))["predicted"]).numpy()  # (B, F, S, 3)
        for b, (s, _) in enumerate(items):
            seen = np.logical_or.accumulate(s.observed, axis=0)
            for t in range(1, s.points.shape[0]):
                _, moved = rel.memory_segments(s, t)
                for j in np.nonzero(moved & seen[t - 1])[0]:
                    errors.append(float(np.linalg.norm(pose[b, t, j] - s.pose[t, j])))
                    moves.append(float(np.linalg.norm(s.pose[t, j] - s.pose[t - 1, j])))
    return errors, moves


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", default="checkpoints/doom", help="a checkpoint or run directory")
    parser.add_argument("--data", nargs="+", default=["data/test-objects", "data/test-distractors"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = load_checkpoint(resolve_checkpoint(args.checkpoint)[1])[0].eval()
    if model.cfg.memory != "doom":
        raise SystemExit(f"{args.checkpoint}: a {model.cfg.memory} checkpoint; this measures DOOM's memory")
    for root in args.data:
        samples = load_samples(root, None, progress=False)
        errors, moves = moved_pose_errors(model, samples)
        if errors:
            print(f"{root}: {len(errors)} remembered segments moved in an action, median move "
                  f"{np.median(moves):.3f} m, median pose error {np.median(errors):.3f} m")
        for name, oracle in (("predicted displacement", False), ("true displacement", True)):
            summ = rel.summarise(rel.score_episodes(model, samples, true_displacement=oracle))
            print(f"  {name}: F1 all {summ['all']:.3f}, memory {summ['memory']:.3f}, "
                  f"memory-moved {summ['memory_moved']:.3f}")


if __name__ == "__main__":
    main()
