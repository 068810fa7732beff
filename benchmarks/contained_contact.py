"""How often the data shows an object touching one that is inside a container: what ``contact-contained`` asks.

    .venv/bin/python benchmarks/contained_contact.py --data data/train data/train-carry data/train-near --episodes 600

Counts, over every key frame of the first ``--episodes`` episodes of each dataset, the pairs (X, H) whose labels
hold ``contact(X, H)`` while ``inside(H, C)`` for a container C, X being an object other than C (not the table or
the shelf), and how many of those have H hidden. The task suite's ``contact-contained`` class poses exactly such a
goal, with H hidden in a moved pitcher.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.vocabulary import relation_index

CONTACT, INSIDE = relation_index("contact"), relation_index("inside")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", nargs="+", default=["data/train", "data/train-carry", "data/train-near"])
    parser.add_argument("--episodes", type=int, default=600, help="at most this many episodes per dataset")
    parser.add_argument("--out", default="", help="folder for contained_contact.md and run.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows = ["| data | episodes | key frames | contact(X, H), H inside a container | of which H hidden |",
            "|---|---|---|---|---|"]
    for root in args.data:
        paths = list_episodes(root)[: args.episodes]
        frames = pairs = hidden = 0
        for path in paths:
            ep = read_episode(path)
            for t, rel in enumerate(ep.relations):  # rel: (N, N, 9)
                frames += 1
                for h, c in np.argwhere(rel[..., INSIDE]):
                    xs = [x for x in np.flatnonzero(rel[:, h, CONTACT]) if x not in (c, h) and not ep.is_env[x]]
                    pairs += len(xs)
                    hidden += len(xs) * bool(ep.occluded[t, h])
        rows.append(f"| {root} | {len(paths)} | {frames} | {pairs} | {hidden} |")
        print(rows[-1], flush=True)
    if args.out:
        write_benchmark(args.out, "contained_contact", "\n".join(rows), t0)


if __name__ == "__main__":
    main()
