"""Training throughput on this CPU: episodes/s and frames/s of one optimisation step, per memory and
for the reference PointConv sizes against our default, all in one run (ratios are what to compare).

    .venv/bin/python benchmarks/training_speed.py --data data/train --threads 1

Prints a Markdown table; copy it into BENCHMARKS.md with the machine and date it prints.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import time

import torch

from rdmemory.models.config import POINTCONV_PRESETS, ModelConfig
from rdmemory.models.relational import RelationalDynamics
from rdmemory.training.dataset import SequenceDataset, collate, load_samples
from rdmemory.training.loss import sequence_loss


def step_time(cfg: ModelConfig, batches: list[dict], repeats: int) -> float:
    torch.manual_seed(0)
    model = RelationalDynamics(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    times = []
    for r in range(repeats + 1):
        for b in batches:
            t = time.perf_counter()
            loss, _ = sequence_loss(model, b)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if r:  # the first pass warms up allocators
                times.append(time.perf_counter() - t)
    return sum(times)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", default="data/train")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    samples = load_samples(args.data, limit=args.episodes, progress=False)
    ds = SequenceDataset(samples, 16, random_ids=True)
    batches = [collate([ds[i] for i in range(s, min(s + args.batch_size, len(ds)))])
               for s in range(0, len(ds), args.batch_size)]
    frames = sum(int(b["frame_valid"].sum()) for b in batches) * args.repeats
    episodes = len(ds) * args.repeats
    print(f"{datetime.date.today()}, {platform.node()}, {args.threads} thread(s), {len(ds)} episodes "
          f"({frames // args.repeats} frames), batch {args.batch_size}")
    print("| model | PointConv | episodes/s | frames/s |\n|---|---|---|---|")
    rows = [(m, "default", ModelConfig(memory=m)) for m in ("doom", "loom", "baseline", "nomemory")]
    rows.append(("doom", "reference sizes", ModelConfig(memory="doom", pointconv=POINTCONV_PRESETS["reference"])))
    for memory, pc, cfg in rows:
        s = step_time(cfg, batches, args.repeats)
        print(f"| {memory} | {pc} | {episodes / s:.1f} | {frames / s:.1f} |", flush=True)


if __name__ == "__main__":
    main()
