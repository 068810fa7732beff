"""Where the objects of the reveal-boundary class ended: per run, each goal literal ``boundary(o, table)`` by how
it ended, from the trials' ``final_centres``.

    .venv/bin/python benchmarks/boundary_ends.py RUN_DIR ... [--out DIR] [--keep DIR]

Each RUN_DIR is an ``rdmemory eval planning --classes reveal-boundary`` output folder (``runs/*/run.json``, one per
trial, with ``final_centres``: every segment's true box centre at the end), or a folder ``--keep`` wrote. A literal
that held is "held"; one that did not is "off the table" where the object's centre ended below the table top or past
its edge, otherwise "short of the band" by how far its centre lies from the band's inner line (BOUNDARY_DISTANCE
inside the nearest edge), or "in the band, not above" where the centre is in the band but the label's
``above(o, table)`` fails (the object lies on another one, or tips over the edge). Beside them, the trials whose
executed steps repeat one skill on one object REPEAT or more times in a row (a plan stuck on one object). With
``--out``: ``boundary_ends.md`` and ``run.json``; ``--keep DIR`` copies the trials' logs to DIR/RUN_NAME/
(``first_steps.py``'s layout), so that a results folder keeps what the counts were made from.
"""

from __future__ import annotations

import argparse
import json
import re
import time
from collections import Counter
from pathlib import Path

import torch
from first_steps import keep_logs, trial_logs  # the same trial folders and --keep layout

from rdmemory.cli.provenance import write_benchmark
from rdmemory.planning.planner import inside_edge
from rdmemory.sim.relations import BOUNDARY_DISTANCE
from rdmemory.sim.world import TABLE_XY

LITERAL = re.compile(r"boundary\((\w+), table\)")
EXECUTED = re.compile(r"^step \d+: .* -> (\w+\(\w+\))")  # a trial log's step line: what was executed
REPEAT = 3
CLASSES = ("held", "off the table", "short < 2 cm", "short 2-5 cm", "short 5-10 cm", "short > 10 cm",
           "in the band, not above")


def ending(centre: list[float], held: bool) -> str:
    """How one literal ended: one of CLASSES."""
    if held:
        return "held"
    inside = float(inside_edge(torch.tensor(centre[:2], dtype=torch.float64), TABLE_XY))  # m inside the edge
    if centre[2] < 0 or inside < 0:
        return "off the table"
    short = inside - BOUNDARY_DISTANCE
    if short <= 0:
        return "in the band, not above"
    return ("short < 2 cm" if short < 0.02 else "short 2-5 cm" if short < 0.05 else "short 5-10 cm" if short < 0.10
            else "short > 10 cm")


def longest_repeat(log: list[str]) -> int:
    """The most steps in a row of a trial's ``log`` that executed the same skill on the same object."""
    best, run, last = 0, 0, None
    for line in log:
        m = EXECUTED.match(line)
        if m is None:
            continue
        run = run + 1 if m.group(1) == last else 1
        last, best = m.group(1), max(best, run)
    return best


def count(logs: list[Path]) -> dict[str, Counter]:
    """model (the trials' checkpoint) -> how its literals ended, over the trial logs of one run."""
    out: dict[str, Counter] = {}
    for path in logs:
        trial = json.loads(path.read_text())
        if "final_centres" not in trial:
            raise SystemExit(f"{path}: no final_centres (a run made before they were recorded)")
        names = LITERAL.findall(trial["goal"])
        if len(names) != len(trial["literals_held"]):
            raise SystemExit(f"{path}: goal {trial['goal']!r} is not a reveal-boundary goal")
        c = out.setdefault(trial["model"], Counter())
        for name, held in zip(names, trial["literals_held"], strict=True):
            c[ending(trial["final_centres"][name], held)] += 1
        c["trials"] += 1
        c["goals"] += trial["reached"]
        c["repeats"] += longest_repeat(trial["log"]) >= REPEAT
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="eval planning output folders of the reveal-boundary class")
    parser.add_argument("--out", default="", help="folder for boundary_ends.md and run.json")
    parser.add_argument("--keep", default="", help="copy the trials' logs under this folder")
    args = parser.parse_args()
    t0 = time.perf_counter()
    lines = ["| run | model | goals | literals | " + " | ".join(CLASSES) + f" | trials with {REPEAT}+ same steps |",
             "|---" * (len(CLASSES) + 5) + "|"]
    for run in map(Path, args.runs):
        logs = trial_logs(run)
        if args.keep:
            keep_logs(logs, Path(args.keep) / run.name)
        for model, c in count(logs).items():
            literals = sum(c[k] for k in CLASSES)
            lines.append(f"| {run.name} | {model} | {c['goals']}/{c['trials']} | {literals} | "
                         + " | ".join(str(c[k]) for k in CLASSES) + f" | {c['repeats']} |")
    print("\n".join(lines))
    if args.out:
        write_benchmark(args.out, "boundary_ends", "\n".join(lines), t0)


if __name__ == "__main__":
    main()
