"""How hard the gradient clip works in training runs: per run, the gradient's global norm before clipping
(``train/grad_norm`` in the run's TensorBoard log) over the second half of its optimiser steps, where the early
descent is over: its median and 90th percentile, and the share of those steps past the run's ``grad_clip``.

    .venv/bin/python benchmarks/grad_norms.py RUN_DIR ... [--out DIR]

Each RUN_DIR is an ``rdmemory train`` output folder (``tb/`` and ``last/train_state.json``, whose config gives the
clip).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from rdmemory.cli.provenance import write_benchmark


def norms(run: Path) -> tuple[np.ndarray, float]:
    """(the logged gradient norms of ``run``'s second half of steps, the run's clip)."""
    state = run / "last" / "train_state.json"
    if not state.is_file() or not (run / "tb").is_dir():
        raise SystemExit(f"{run}: not a training run folder (needs tb/ and last/train_state.json)")
    clip = float(json.loads(state.read_text())["train_config"]["grad_clip"])
    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    if "train/grad_norm" not in acc.Tags()["scalars"]:
        raise SystemExit(f"{run}: its TensorBoard log has no train/grad_norm")
    g = np.array([e.value for e in acc.Scalars("train/grad_norm")])
    return g[len(g) // 2:], clip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="rdmemory train output folders")
    parser.add_argument("--out", default="", help="folder for grad_norms.md, .json and run.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    lines = ["| run | steps (2nd half) | grad norm p50 | p90 | clip | share past the clip |",
             "|---|---|---|---|---|---|"]
    data = []
    for run in map(Path, args.runs):
        g, clip = norms(run)
        row = {"run": str(run), "steps": len(g), "p50": float(np.median(g)), "p90": float(np.percentile(g, 90)),
               "clip": clip, "clipped": float((g > clip).mean()) if clip > 0 else 0.0}
        data.append(row)
        lines.append(f"| {run} | {row['steps']} | {row['p50']:.0f} | {row['p90']:.0f} | {clip:g} | "
                     f"{row['clipped']:.2f} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        write_benchmark(args.out, "grad_norms", text, t0, data)


if __name__ == "__main__":
    main()
