"""One table of the task suite from several ``rdmemory eval planning`` runs: goals per class and model, by cell.

    .venv/bin/python benchmarks/suite_table.py RUN_DIR ... [--out FILE.md] [--plot FILE.png] [--skipped-in RUN_DIR]...
        [--without RUN_DIR CLASS]...

Runs of disjoint seed ranges (``--seed``) or of other models on the same scenes add up: each RUN_DIR's
``planning.json`` holds every trial, and a trial is counted once per (model, class, cell, seed). Writes the goals
reached / posed per class and model (a set-up that leaves no goal is skipped, as in ``planning.md``), the same by
cell, the literals held at the end, and the planning time per replanning step (median and 95th percentile over every
step of the model's trials, and of its reveal-boundary trials, the longest plans). ``--plot`` draws the goals
reached per class as bars, one per model. ``--skipped-in RUN_DIR`` (once per run) counts a trial as skipped wherever
the same (class, cell, seed) was skipped in one of those runs: runs made before a set-up rule changed
(``goal_choice``) compared with runs after it on the goals both pose. ``--without RUN_DIR CLASS`` leaves out that
run's trials of that class, where a later run of the class on the same seeds replaces them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from rdmemory.evaluation.planning import markdown, summarise_trials


def load_trials(runs: list[str], without: tuple[tuple[str, str], ...] = ()) -> list[dict]:
    """Every trial of the runs' ``planning.json`` but those of a (RUN_DIR, class) in ``without``; a (model, class,
    cell, seed) seen twice is an error."""
    trials, seen = [], {}
    dropped = {(str(Path(run)), kind) for run, kind in without}
    for run in runs:
        path = Path(run) / "planning.json"
        if not path.exists():
            raise SystemExit(f"{run}: no planning.json (not an `rdmemory eval planning` output folder)")
        for t in json.loads(path.read_text())["trials"]:
            if (str(Path(run)), t["class"]) in dropped:
                continue
            key = (t["model"], t["class"], t["cell"], t["seed"])
            if key in seen:
                raise SystemExit(f"{run}: trial {key} is also in {seen[key]}; give runs of disjoint seeds")
            seen[key] = run
            trials.append(t)
    return trials


def skipped_as_in(trials: list[dict], others: list[dict]) -> list[dict]:
    """``trials`` with every (class, cell, seed) that one of ``others`` skipped marked skipped too (its reason)."""
    gone = {(t["class"], t["cell"], t["seed"]): t["error"] for t in others if "error" in t}
    return [t if "error" in t or (k := (t["class"], t["cell"], t["seed"])) not in gone
            else {**t, "reached": False, "planning_seconds": [], "error": f"skipped in --skipped-in: {gone[k]}"}
            for t in trials]


def model_of(trial: dict) -> str:
    return trial["model"].split("/")[-1]  # rows are CLASS/MODEL with several classes


def by_row(trials: list[dict]) -> dict[str, dict]:
    """``summarise_trials`` (the counting of planning.md) with rows CLASS/MODEL whatever each run named them (a
    one-class run names its rows MODEL)."""
    return summarise_trials([{**t, "model": f"{t['class']}/{model_of(t)}"} for t in trials])


def class_total(rows: dict[str, dict], k: str, m: str) -> dict[str, int]:
    """The counts of class ``k`` and model ``m`` summed over the cells of ``by_row``'s table."""
    cells = rows.get(f"{k}/{m}", {})
    return {n: sum(c[n] for c in cells.values()) for n in ("reached", "trials", "skipped", "literals_held", "literals")}


def table(trials: list[dict]) -> str:
    models = list(dict.fromkeys(model_of(t) for t in trials))
    classes = list(dict.fromkeys(t["class"] for t in trials))
    rows = by_row(trials)

    def share(c: dict[str, int]) -> str:
        return f"{c['reached']}/{c['trials']} ({c['reached'] / c['trials']:.2f})" if c["trials"] else "-"

    head = ["| class | " + " | ".join(models) + " |", "|---" * (len(models) + 1) + "|"]
    lines = head + [f"| {k} | " + " | ".join(share(class_total(rows, k, m)) for m in models) + " |" for k in classes]
    lines += ["", "Literals held at the end (skipped set-ups in brackets):", ""] + head
    def held(c: dict[str, int]) -> str:
        return f"{c['literals_held']}/{c['literals']} ({c['skipped']})"

    lines += [f"| {k} | " + " | ".join(held(class_total(rows, k, m)) for m in models) + " |" for k in classes]
    lines += ["", "By cell, goals reached / posed (`planning.md`'s rows):", "", markdown(rows).rstrip("\n")]
    lines += ["", "Planning time per replanning step (s):", "",
              "| model | steps | median | 95th percentile | reveal-boundary median | its 95th percentile |",
              "|---|---|---|---|---|---|"]
    for m in models:
        every = np.array([s for t in trials if model_of(t) == m for s in t.get("planning_seconds", [])])
        edge = np.array([s for t in trials if model_of(t) == m and t["class"] == "reveal-boundary"
                         for s in t.get("planning_seconds", [])])
        if len(every) == 0:
            continue
        tail = f"{np.median(edge):.2f} | {np.percentile(edge, 95):.2f}" if len(edge) else "- | -"
        lines.append(f"| {m} | {len(every)} | {np.median(every):.2f} | {np.percentile(every, 95):.2f} | {tail} |")
    return "\n".join(lines) + "\n"


def plot(trials: list[dict], path: str) -> None:
    """Bars of the share of goals reached per class, one bar per model, each labelled with its count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = list(dict.fromkeys(model_of(t) for t in trials))
    classes = list(dict.fromkeys(t["class"] for t in trials))
    rows = by_row(trials)
    fig, ax = plt.subplots(figsize=(11, 3.8))
    width = 0.8 / len(models)
    for i, m in enumerate(models):
        reached = [class_total(rows, k, m)["reached"] for k in classes]
        n = [class_total(rows, k, m)["trials"] for k in classes]
        xs = np.arange(len(classes)) + (i - (len(models) - 1) / 2) * width
        bars = ax.bar(xs, [r / max(c, 1) for r, c in zip(reached, n, strict=True)], width, label=m)
        ax.bar_label(bars, [f"{r}/{c}" for r, c in zip(reached, n, strict=True)], fontsize=6, padding=1)
    ax.set(xticks=np.arange(len(classes)), xticklabels=classes, ylabel="goals reached", ylim=(0, 1.28),
           yticks=np.linspace(0, 1, 6))
    ax.axhline(0.9, color="grey", lw=0.8, ls="--")  # the planning issue's target per class
    ax.legend(loc="upper center", ncol=len(models), fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="`rdmemory eval planning` output folders")
    parser.add_argument("--out", default="", help="also write the table here")
    parser.add_argument("--plot", default="", help="and a bar chart of the goals reached per class here")
    # one folder per flag, so that the positional RUN_DIRs may follow it
    parser.add_argument("--skipped-in", action="append", default=[], metavar="RUN_DIR",
                        help="count as skipped the trials this run skipped (the same class, cell and seed); repeatable")
    parser.add_argument("--without", nargs=2, action="append", default=[], metavar=("RUN_DIR", "CLASS"),
                        help="leave out this run's trials of this class (a later run of it replaces them); repeatable")
    args = parser.parse_args()
    trials = load_trials(args.runs, tuple(map(tuple, args.without)))
    if args.skipped_in:
        trials = skipped_as_in(trials, load_trials(args.skipped_in))
    text = table(trials)
    print(text, end="")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
    if args.plot:
        plot(trials, args.plot)


if __name__ == "__main__":
    main()
