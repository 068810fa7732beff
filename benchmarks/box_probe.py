"""How well D_r's MLP learns the relation labels from the two segments' visible boxes alone.

    .venv/bin/python benchmarks/box_probe.py --train data/train --test data/tune-objects [--episodes 2000]
        [--epochs 8] [--out DIR]

Every ordered pair of segments both visible in a key frame (ground-truth segments) becomes one example:
10 x [min ; max] of each one's visible cloud (decimetres, as ``ModelConfig.box_state`` holds it) and whether each
is environment. An MLP of D_r's shape (one hidden layer of 128) is trained on the train split's pairs with the
recipe's sqrt positive weights and scored on the test split's after every epoch. Its F1 is what D_r could read
off the boxes of what is seen; the model's own D_r on the same kind of pairs is ``benchmarks/perception.py``'s
"current both visible" row. With ``--out``: ``box_probe.md``, ``box_probe.json``, ``run.json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from rdmemory.cli.provenance import write_benchmark
from rdmemory.evaluation.relations import Counts
from rdmemory.training.dataset import SequenceSample, load_samples
from rdmemory.vocabulary import RELATIONS


def visible_pairs(samples: list[SequenceSample]) -> tuple[torch.Tensor, torch.Tensor]:
    """Features (P, 14) and labels (P, 9) of every ordered pair of segments visible in the same key frame."""
    feats, labels = [], []
    for s in samples:
        n = s.n_objects
        pts = s.points[:, :n].astype(np.float32)  # (F, N, 128, 3)
        box = 10 * np.concatenate([pts.min(2), pts.max(2)], -1)  # (F, N, 6)
        env = s.env[:n].astype(np.float32)
        for t in range(pts.shape[0]):
            seen = np.nonzero(s.observed[t, :n])[0]
            for i in seen:
                for j in seen:
                    if i != j:
                        feats.append(np.concatenate([box[t, i], box[t, j], [env[i], env[j]]]))
                        labels.append(s.relations[t, i, j])
    return torch.tensor(np.array(feats), dtype=torch.float32), torch.tensor(np.array(labels), dtype=torch.float32)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--train", required=True, help="split to fit on")
    parser.add_argument("--test", required=True, help="split to score on")
    parser.add_argument("--episodes", type=int, default=2000, help="first N episodes of --train")
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--out", default="", help="folder for box_probe.md, .json and run.json")
    args = parser.parse_args()
    for name in ("train", "test"):
        if not Path(getattr(args, name)).is_dir():
            parser.error(f"--{name} {getattr(args, name)}: no such directory")
    if args.episodes < 1 or args.epochs < 1:
        parser.error(f"--episodes and --epochs must be >= 1, got {args.episodes}, {args.epochs}")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    t0 = time.perf_counter()
    x_tr, y_tr = visible_pairs(load_samples(args.train, limit=args.episodes))
    x_te, y_te = visible_pairs(load_samples(args.test))
    pos = y_tr.mean(0)
    weight = torch.sqrt((1 - pos) / pos.clamp_min(1e-4)).clamp(1.0, 10.0)  # the recipe's sqrt weighting
    mlp = nn.Sequential(nn.Linear(x_tr.shape[1], 128), nn.ReLU(), nn.Linear(128, len(RELATIONS)))
    opt = torch.optim.Adam(mlp.parameters(), 1e-3)
    rows = []
    for epoch in range(1, args.epochs + 1):
        for b in torch.randperm(len(x_tr)).split(256):
            loss = nn.functional.binary_cross_entropy_with_logits(mlp(x_tr[b]), y_tr[b], pos_weight=weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            c = Counts()
            c.add((mlp(x_te) > 0).numpy(), y_te.numpy().astype(bool))
        rows.append({"epoch": epoch, "all": c.f1(), **{r: c.f1(k) for k, r in enumerate(RELATIONS)}})
        print(f"epoch {epoch}: F1 {c.f1():.3f}", flush=True)
    lines = [f"Pairs: {len(x_tr)} train, {len(x_te)} test.", "",
             "| epoch | all | " + " | ".join(RELATIONS) + " |", "|---|---|" + "---|" * len(RELATIONS)]
    lines += [f"| {r['epoch']} | {r['all']:.3f} | " + " | ".join(f"{r[k]:.2f}" for k in RELATIONS) + " |"
              for r in rows]
    print("\n".join(lines))
    if args.out:
        write_benchmark(args.out, "box_probe", "\n".join(lines), t0,
                        data={"pairs": {"train": len(x_tr), "test": len(x_te)}, "epochs": rows})


if __name__ == "__main__":
    main()
