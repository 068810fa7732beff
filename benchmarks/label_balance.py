"""How often each relation holds in a dataset: positives per relation over the ordered pairs of every key frame.

    .venv/bin/python benchmarks/label_balance.py data/train data/train-carry data/test-objects ... [--out DIR]

Per split: its skill executions (and how many succeeded), for each relation the share of ordered off-diagonal
pairs where it holds, and for ``below``, ``above`` and ``inside`` also the pairs that make the paper's tasks possible
(an object under / on the shelf board, an object inside a container). A relation the model is to learn needs enough
positives (the model issue asks for about 5% of its candidate pairs in train). With ``--out``: ``label_balance.md``,
``.json``, ``run.json``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.sim.assets import CONTAINERS
from rdmemory.vocabulary import RELATIONS, relation_index


def balance(root: str) -> dict:
    """Positives and pairs per relation over the split's key frames, and the task pairs named above."""
    pos = np.zeros(len(RELATIONS), np.int64)
    pairs = under_shelf = on_shelf = contained = frames = skills = succeeded = 0
    cand = {"boundary": [0, 0], "inside": [0, 0]}  # positives, candidate pairs
    below, above, inside = relation_index("below"), relation_index("above"), relation_index("inside")
    boundary = relation_index("boundary")
    for path in list_episodes(root):
        ep = read_episode(path)
        n = ep.n_segments
        off = ~np.eye(n, dtype=bool)
        pos += ep.relations[:, off].sum((0, 1))
        pairs += ep.n_frames * int(off.sum())
        frames += ep.n_frames
        skills += len(ep.actions)
        succeeded += sum(bool(a.success) for a in ep.actions)
        if "shelf" in ep.segment_names:
            s = ep.segment_names.index("shelf")
            under_shelf += int(ep.relations[:, :, s, below].sum())
            on_shelf += int(ep.relations[:, :, s, above].sum())
        contained += int(ep.relations[..., inside].sum())
        # Candidate pairs: boundary(i, j) needs a movable i on an environment support j (table, shelf board);
        # inside(i, j) a movable i and a container j.
        movable = ~ep.is_env
        container = np.array([n.split("_")[0] in CONTAINERS for n in ep.segment_names])
        for name, k, js in (("boundary", boundary, ep.is_env), ("inside", inside, container & movable)):
            m = movable[:, None] & js[None, :] & off
            cand[name][0] += int(ep.relations[:, m, k].sum())
            cand[name][1] += ep.n_frames * int(m.sum())
    return {"split": root, "frames": frames, "pairs": pairs, "skills": skills, "succeeded": succeeded,
            "share": {r: float(p / max(pairs, 1)) for r, p in zip(RELATIONS, pos, strict=True)},
            "positives": {r: int(p) for r, p in zip(RELATIONS, pos, strict=True)},
            "under_shelf_board": under_shelf, "on_shelf_board": on_shelf, "inside_a_container": contained,
            "candidate_share": {k: p / max(n, 1) for k, (p, n) in cand.items()}}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("data", nargs="+", help="split directories")
    parser.add_argument("--out", default="", help="folder for label_balance.md, .json and run.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows = [balance(d) for d in args.data]
    lines = ["| split | skill executions (succeeded) | frames | " + " | ".join(RELATIONS)
             + " | under / on the shelf board, inside a container |"
             " boundary / inside of candidate pairs |",
             "|---|---|---|" + "---|" * len(RELATIONS) + "---|---|"]
    for r in rows:
        shares = " | ".join(f"{100 * r['share'][k]:.1f}%" for k in RELATIONS)
        lines.append(f"| {r['split']} | {r['skills']} ({r['succeeded']}) | {r['frames']} | {shares} | "
                     f"{r['under_shelf_board']} / {r['on_shelf_board']},"
                     f" {r['inside_a_container']} | {100 * r['candidate_share']['boundary']:.1f}%"
                     f" / {100 * r['candidate_share']['inside']:.1f}% |")
    print("\n".join(lines))
    if args.out:
        write_benchmark(args.out, "label_balance", "\n".join(lines), t0, data=rows)


if __name__ == "__main__":
    main()
