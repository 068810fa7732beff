"""The rows of BENCHMARKS.md's from-scratch ablation tables, from an ``rdmemory eval relations`` output.

    .venv/bin/python benchmarks/relation_rows.py --scores RELATIONS_JSON [--scores ...] NAME=LABEL ... [--runs DIR]
        [--plot PNG]

Each RELATIONS_JSON is the ``relations.json`` of an ``eval relations`` run over two splits (the first is read as
the objects split, the second as the distractors split, as given to ``--data``); each NAME is a checkpoint name of
one of them (a name two files score differently is refused), printed as LABEL. Columns: overall F1 on each
split, memory pairs, front / behind on the first, inside on both, boundary on the second, the contact of two
objects on both, and with ``--runs`` the minutes of epoch time of the training run ``DIR/NAME`` (its
``last/train_state.json``, read by ``run_times.py``). A score the split cannot give (no such pair) prints as -.
``--plot`` draws the rows' overall F1 on both splits, one line per row, in the order given.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from run_times import run_times  # benchmarks/run_times.py, beside this script

from rdmemory.evaluation.relations import _fmt as _f  # the relations tables' number format

HEADER = ("| model, seed | objects | distractors | memory (obj. / distr.) | front / behind (obj.) "
          "| inside (obj. / distr.) | boundary (distr.) | contact of two objects (obj. / distr.) | minutes |")


def minutes(run: Path) -> str:
    """Epoch time of a training run folder, in whole minutes."""
    return f"{run_times(run)['hours'] * 60:.0f}"


def row(scores: dict, label: str, run_minutes: str = "-") -> str:
    """One markdown row from one checkpoint's scores ({split: scores}, two splits)."""
    if len(scores) < 2:
        raise SystemExit(f"{label}: scored on {list(scores)}; the table needs two splits (objects, distractors)")
    o, t = (scores[s] for s in list(scores)[:2])
    rel, pairs = "per_relation", "per_relation_object_pairs"
    return (f"| {label} | {_f(o['all'])} | {_f(t['all'])} | {_f(o['memory'])} / {_f(t['memory'])} | "
            f"{_f(o[rel]['front'])} / {_f(o[rel]['behind'])} | {_f(o[rel]['inside'])} / {_f(t[rel]['inside'])} | "
            f"{_f(t[rel]['boundary'])} | {_f(o[pairs]['contact'])} / {_f(t[pairs]['contact'])} | {run_minutes} |")


def plot(rows: list[tuple[str, dict]], path: Path) -> None:
    """Each row's overall F1 on the two splits, a horizontal dot pair per row, the first row on top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 0.4 * len(rows) + 1.2))
    splits = list(rows[0][1])[:2]
    ys = range(len(rows) - 1, -1, -1)  # the first row on top
    for k, (marker, split) in enumerate(zip("os", splits, strict=True)):
        ax.scatter([scores[split]["all"] for _, scores in rows], ys, marker=marker, label=split, zorder=3 - k)
    ax.set_yticks(range(len(rows)), [label for label, _ in reversed(rows)])
    ax.set_xlabel("relation F1")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, fontsize=8, frameon=False)
    ax.margins(x=0.08)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scores", type=Path, action="append", required=True,
                    help="relations.json of an `rdmemory eval relations` run (repeat for several)")
    ap.add_argument("rows", nargs="+", metavar="NAME=LABEL", help="a checkpoint name of that run and its row label")
    ap.add_argument("--runs", type=Path, help="folder holding each NAME's training run, for the minutes column")
    ap.add_argument("--plot", type=Path, help="write a PNG of the rows' overall F1 here")
    args = ap.parse_args()
    scores: dict = {}
    for path in args.scores:
        if not path.is_file():
            raise SystemExit(f"{path}: no such file")
        these = json.loads(path.read_text())
        if clash := sorted(n for n in set(these) & set(scores) if these[n] != scores[n]):
            raise SystemExit(f"{path}: checkpoint names {clash} are scored otherwise in an earlier --scores file")
        scores.update(these)
    pairs = []
    for item in args.rows:
        name, sep, label = item.partition("=")
        if not sep or not name:
            raise SystemExit(f"{item!r}: expected NAME=LABEL")
        if name not in scores:
            raise SystemExit(f"{name!r} is in no --scores file (they have {sorted(scores)})")
        pairs.append((name, label))
    lines = [row(scores[name], label, minutes(args.runs / name) if args.runs else "-") for name, label in pairs]
    print("\n".join([HEADER, "|" + "---|" * HEADER.count(" | ") + "---|", *lines]))
    if args.plot:
        plot([(label, scores[name]) for name, label in pairs], args.plot)


if __name__ == "__main__":
    main()
