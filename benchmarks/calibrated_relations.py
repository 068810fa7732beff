"""Any ``rdmemory`` command with D_r's logits calibrated: each relation's logit less the log of its positive weight.

    .venv/bin/python benchmarks/calibrated_relations.py --data data/train data/train-carry data/train-near \
        data/train-contained -- eval relations --config configs/eval-relations.toml --checkpoints doom=checkpoints/doom

D_r is trained with ``training.loss.relation_pos_weight``: the positives of each relation weigh w = sqrt(negatives /
positives), capped at 10 (boundary 10, inside 5.5, below 4.9, front / behind 3.7 over the training splits). A cross
entropy whose positives weigh w is least where the predicted odds are w times the label's odds, so D_r's p reads
higher than how often the relation holds: p = 0.9 for boundary where it holds one time in two, and its 0.5 threshold
lies where it holds one time in eleven. Lowering each logit by log w gives the label's probability (at least where
D_r fits its loss). This script computes w as the training does, over the first ``--episodes`` episodes of each
named dataset (diagonal pairs left out, the weights rounded to 3 decimals in their logs, which it prints), patches
D_r with the offsets and runs the command after ``--`` in this process, so that every consumer of D_r reads the
calibrated logits: the relation F1, the memory's follow rules and the planner. The ablation in BENCHMARKS.md
("Ablation: D_r's probabilities calibrated") is this script against the same command without it.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

from rdmemory.cli.main import main as rdmemory_main
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.models.relational import RelationDecoder
from rdmemory.training.loss import relation_pos_weight
from rdmemory.vocabulary import RELATIONS


def log_weights(datasets: list[str], episodes: int) -> torch.Tensor:
    """(9,) log of ``relation_pos_weight`` over the first ``episodes`` episodes of each dataset, to 3 decimals."""
    labels = []
    for root in datasets:
        paths = list_episodes(root)[:episodes]
        if not paths:
            raise SystemExit(f"{root}: no episodes")
        labels += [read_episode(p).relations.astype(np.float32) for p in paths]
    return torch.log(relation_pos_weight(labels)).mul(1000).round().div(1000)


def main() -> int:
    argv = sys.argv[1:]
    if "--" not in argv:
        raise SystemExit("usage: calibrated_relations.py --data DIR ... [--episodes N] -- RDMEMORY-COMMAND ...")
    cut = argv.index("--")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", nargs="+", default=[], help="the training datasets whose labels give w")
    parser.add_argument("--episodes", type=int, default=200, help="the first this many episodes of each")
    parser.add_argument("--offsets", default="", help="log w given instead: nine numbers, comma-separated")
    args = parser.parse_args(argv[:cut])
    if args.offsets:
        offset = torch.tensor([float(v) for v in args.offsets.split(",")])
        if offset.shape != (len(RELATIONS),):
            raise SystemExit(f"--offsets needs {len(RELATIONS)} numbers ({', '.join(RELATIONS)}), got {args.offsets}")
    elif args.data:
        offset = log_weights(args.data, args.episodes)
    else:
        raise SystemExit("give --data (the training datasets) or --offsets")
    print("log w per relation: " + ", ".join(f"{r} {v:.3f}" for r, v in zip(RELATIONS, offset.tolist(),
                                                                              strict=True)), flush=True)
    plain = RelationDecoder._logits

    def calibrated(self, si, sj, fi, fj):  # the same signature as RelationDecoder._logits
        return plain(self, si, sj, fi, fj) - offset.to(fi.device)

    RelationDecoder._logits = calibrated
    return rdmemory_main(argv[cut + 1:])


if __name__ == "__main__":
    sys.exit(main())
