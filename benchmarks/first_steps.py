"""What the planner did first, in the trials it lost: per run, the first executed step of each failed trial.

    .venv/bin/python benchmarks/first_steps.py RUN_DIR ... [--out FILE.md] [--keep-failed DIR]

Each RUN_DIR is an ``rdmemory eval planning`` output folder, whose ``runs/*/run.json`` hold every trial's log, or a
folder ``--keep-failed`` wrote (one ``.json`` log per trial). For
each folder: the trials posed (a set-up that left no goal has no "goal:" line and is not counted), those reached,
the first steps of the lost ones counted by (skill, the kind of object acted on, the skill's status), and where the
first step was a pick-and-dump, how many of them aimed at the near bound of the placement bounds (x < 0.35 m, where
the data holds almost no dump of a full container). ``--keep-failed DIR`` copies the lost trials' ``run.json`` to
DIR/RUN_NAME/ (the logs, without the GIFs), so that a results folder can keep what the counts were made from.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from collections import Counter
from pathlib import Path

FIRST = re.compile(r"step 1: plan \[(\w+)\(#\d+(.*?)\].*?-> (\w+)\((\w+)\) ?(\w*)")
NEAR_X = 0.35


def kind(name: str) -> str:
    """``pitcher_0`` -> ``pitcher``; every small object (``obj_3``, ``novel_0``) -> ``other object``."""
    base = name.rsplit("_", 1)[0]
    return "other object" if base in ("obj", "novel") else base


def trial_logs(run: Path) -> list[Path]:
    """The trials' ``run.json`` of an ``eval planning`` folder, or the ``*.json`` of a folder ``--keep-failed``
    wrote."""
    if not run.is_dir():
        raise SystemExit(f"{run}: no such folder")
    trials = sorted(run.glob("runs/*/run.json"))
    if not trials and not (run / "planning.json").exists():
        trials = sorted(run.glob("*.json"))  # a --keep-failed folder: one log per trial
    if not trials:
        what = ("an `eval planning` folder whose per-trial runs/ were not kept" if (run / "planning.json").exists()
                else "neither an `eval planning` folder nor a folder of kept trial logs")
        raise SystemExit(f"{run}: no trial logs (runs/*/run.json): {what}")
    return trials


def log_name(path: Path) -> str:
    """The name a kept trial log gets: ``runs/NAME/run.json`` -> ``NAME.json``; a kept log keeps its own."""
    return f"{path.parent.name}.json" if path.name == "run.json" else path.name


def keep_logs(paths: list[Path], dest: Path) -> None:
    """Copy trial logs into ``dest`` (created), each named by ``log_name``: the layout ``trial_logs`` reads back."""
    dest.mkdir(parents=True, exist_ok=True)
    for path in paths:
        shutil.copy(path, dest / log_name(path))


def summarise(run: Path) -> dict:
    trials = trial_logs(run)
    posed = reached = dumps = near = 0
    lost: Counter = Counter()
    failed: list[Path] = []
    for path in trials:
        d = json.loads(path.read_text())
        if "log" not in d:
            raise SystemExit(f"{path}: not a trial's run.json (no log)")
        if not any(line.startswith("goal:") for line in d["log"]):
            continue
        posed += 1
        first = next((FIRST.match(line) for line in d["log"] if line.startswith("step 1:")), None)
        if first and first.group(1) == "pick_and_dump":
            dumps += 1
            near += float(re.search(r"x=([\d.]+)", first.group(2)).group(1)) < NEAR_X
        if d["reached"]:
            reached += 1
            continue
        failed.append(path)
        lost[(first.group(1), kind(first.group(4)), first.group(5) or "ok") if first else ("no step", "", "")] += 1
    return {"posed": posed, "reached": reached, "lost": lost, "dumps": dumps, "near": near, "failed": failed}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="rdmemory eval planning output folders")
    parser.add_argument("--out", default="", help="also write the table to this markdown file")
    parser.add_argument("--keep-failed", default="", help="copy the lost trials' run.json under this folder")
    args = parser.parse_args()
    rows = ["| run | reached / posed | first step of the lost trials (skill, object, status: count) | first steps "
            f"that dump, of them at x < {NEAR_X} m |", "|---|---|---|---|"]
    runs = list(map(Path, args.runs))
    # a row is named by its folder, and by the folder above as well where two runs' folders share a name
    unique = len({r.name for r in runs}) == len(runs)
    for run in runs:
        name = run.name if unique else f"{run.parent.name}/{run.name}"
        s = summarise(run)
        lost = ", ".join(f"{sk} {obj} {st}: {n}" for (sk, obj, st), n in s["lost"].most_common())
        rows.append(f"| {name} | {s['reached']}/{s['posed']} | {lost or '-'} | {s['dumps']}, {s['near']} |")
        if args.keep_failed:
            keep_logs(s["failed"], Path(args.keep_failed) / name)
    table = "\n".join(rows)
    print(table)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(f"`python benchmarks/first_steps.py {' '.join(sys.argv[1:])}`\n\n{table}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
