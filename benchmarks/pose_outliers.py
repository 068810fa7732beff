"""How much of a model's training loss its worst pose errors make: the case for ``train --pose-huber``.

    .venv/bin/python benchmarks/pose_outliers.py --checkpoints doom=checkpoints/doom
        [--data data/train data/train-edge --episodes 160 --far 0.2 --out DIR]

On the first ``--episodes`` episodes of each ``--data`` split, batched as training batches them (16 episodes, the
IDs fixed), the training objective (``training.loss.sequence_loss``, the squared pose error) split into its terms:
D_p's pose term, D_r's relation term, D_e's and, apart, L_ls; summed over every decoded state (the frames' and the
latent rollouts'). Then D_p's error on every decoded (state, present object): its percentiles, the share of those
farther off than ``--far`` metres, and their share of the squared pose error's sum.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import rdmemory.training.loss as loss_module
from rdmemory.cli.provenance import write_benchmark
from rdmemory.models.checkpoint import check_checkpoints, load_checkpoint, resolve_checkpoint
from rdmemory.training.dataset import SequenceDataset, collate, load_samples


def measure(model, root: str, episodes: int) -> dict:
    """The loss terms' means per batch and D_p's errors (m) on ``root``'s first ``episodes`` episodes."""
    terms: dict[str, float] = {}
    errors: list[np.ndarray] = []
    plain = loss_module.decode_loss

    def recording(m, x, present, pose, *args, **kwargs):  # every decoded state passes here
        parts = plain(m, x, present, pose, *args, **kwargs)
        errors.append((m.decode(x)["pose"] - pose).norm(dim=-1)[present].numpy())
        for k, v in parts.items():
            terms[k] = terms.get(k, 0.0) + float(v)
        return parts

    samples = load_samples(root, limit=episodes, progress=False)
    loader = torch.utils.data.DataLoader(SequenceDataset(samples, model.cfg.n_ids, random_ids=False),
                                         batch_size=16, collate_fn=collate)
    loss_module.decode_loss = recording
    total, l_ls, batches = 0.0, 0.0, 0
    try:
        with torch.no_grad():
            for batch in loader:
                loss, parts = loss_module.sequence_loss(model, batch)
                total, l_ls, batches = total + float(loss), l_ls + parts["L_ls"], batches + 1
    finally:
        loss_module.decode_loss = plain
    return {"episodes": len(samples), "batches": batches, "loss": total / batches, "L_ls": l_ls / batches,
            **{k: v / batches for k, v in terms.items()}, "errors": np.concatenate(errors)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", nargs="+", default=["doom=checkpoints/doom"], help="NAME=DIR ...")
    parser.add_argument("--data", nargs="+", default=["data/train", "data/train-edge"])
    parser.add_argument("--episodes", type=int, default=160, help="episodes of each --data split")
    parser.add_argument("--far", type=float, default=0.2, help="an error past this (m) counts as far")
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    t0 = time.perf_counter()
    torch.manual_seed(0)
    check_checkpoints(args.checkpoints)  # before any model or data is read
    models = {}
    for spec in args.checkpoints:
        name, path = resolve_checkpoint(spec)
        models[name] = load_checkpoint(path)[0].eval()
    lines = [f"First {args.episodes} episodes of each split, batches of 16, the training objective with the squared "
             "pose error. Loss terms: mean per batch, summed over its decoded states.", "",
             "| model | split | loss | pose | relations | env | L_ls | pose error p50 / p90 / p99 (cm) | "
             f"past {args.far * 100:.0f} cm | their share of the squared error |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    data = []
    for name, model in models.items():
        for root in args.data:
            r = measure(model, root, args.episodes)
            e = r.pop("errors")
            far, sq = e > args.far, e ** 2
            row = {"model": name, "split": root, **r, "objects": len(e),
                   "error_cm_p50_p90_p99": np.percentile(e * 100, [50, 90, 99]).round(2).tolist(),
                   "far_fraction": float(far.mean()), "far_share": float(sq[far].sum() / sq.sum())}
            data.append(row)
            p50, p90, p99 = row["error_cm_p50_p90_p99"]
            lines.append(f"| {name} | {root} | {r['loss']:.2f} | {r['pose']:.2f} | {r['relations']:.2f} | "
                         f"{r['env']:.3f} | {r['L_ls']:.2f} | {p50:.1f} / {p90:.1f} / {p99:.1f} | "
                         f"{row['far_fraction']:.3f} | {row['far_share']:.2f} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        write_benchmark(args.out, "pose_outliers", text, t0, data)


if __name__ == "__main__":
    main()
