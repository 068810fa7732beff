"""What training and refit runs took, from their own records: per run, the epochs done of those asked for, the
hours of epoch time, the median epoch's seconds and episodes per second, the best epoch and its held-out loss.

    .venv/bin/python benchmarks/run_times.py RUN_DIR ... [--out DIR]

Each RUN_DIR is an ``rdmemory train`` or ``rdmemory refit`` output folder; its ``last/train_state.json`` holds
every finished epoch (a resumed run's epochs across all its sessions). Epoch time leaves out data loading before
the first epoch and the validation after each; what else ran on the machine meanwhile is not recorded, so say it
beside the numbers.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from rdmemory.cli.provenance import write_benchmark


def run_times(run: Path) -> dict:
    """The row of one run folder (see the module docstring)."""
    state = run / "last" / "train_state.json"
    if not state.is_file():
        raise SystemExit(f"{run}: not a training or refit run folder (no last/train_state.json)")
    record = json.loads(state.read_text())
    epochs = record.get("epochs") or []
    if not epochs:
        raise SystemExit(f"{state}: no finished epoch yet")
    seconds = np.array([e["seconds"] for e in epochs], dtype=float)
    rates = np.array([e["samples_per_s"] for e in epochs], dtype=float)
    vals = np.array([e["val_loss"] for e in epochs], dtype=float)
    best = int(np.nanargmin(vals)) if np.isfinite(vals).any() else -1
    return {"run": str(run), "kind": "refit" if "refit_of" in record else "train",
            "epochs": len(epochs), "asked": int(record["train_config"]["epochs"]),
            "hours": float(seconds.sum() / 3600), "median_epoch_s": float(np.median(seconds)),
            "median_episodes_per_s": float(np.median(rates)), "episodes": record.get("episodes"),
            "best_epoch": epochs[best]["epoch"] if best >= 0 else None,
            "best_val": float(vals[best]) if best >= 0 else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="rdmemory train or refit output folders")
    parser.add_argument("--out", default="", help="folder for run_times.md, .json and run.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows = [run_times(Path(r)) for r in args.runs]
    lines = ["| run | kind | epochs (of) | epoch time (h) | median epoch (s) | episodes/s (median) | best epoch | "
             "best held-out loss |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        best = f"{r['best_epoch']} | {r['best_val']:.3f}" if r["best_epoch"] is not None else "- | -"
        lines.append(f"| {r['run']} | {r['kind']} | {r['epochs']} ({r['asked']}) | {r['hours']:.2f} | "
                     f"{r['median_epoch_s']:.0f} | {r['median_episodes_per_s']:.1f} | {best} |")
    lines.append(f"| all | | | {sum(r['hours'] for r in rows):.2f} | | | | |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        write_benchmark(args.out, "run_times", text, t0, rows)


if __name__ == "__main__":
    main()
