"""A two-number rule for where a push sends its object, as a yardstick for delta_l's pushes.

    .venv/bin/python benchmarks/push_rule.py --train data/train --data data/tune-objects data/tune-distractors
        [--episodes 1000 --test-episodes 100 --out DIR]

On the pushes of objects other than the tall box that succeeded in the first ``--episodes`` episodes of ``--train``,
a least-squares fit of the object's move along the push's direction as ``a * length + b`` (nothing across it); on
the first ``--test-episodes`` of each ``--data`` split, the horizontal distance between the rule's end point (from
the true start centre) and the true one, and the same for "it does not move", for pushes of the tall box (which
topples or slides) and of the other objects apart. ``benchmarks/perception.py`` gives the models'
error on the same pushes (its per-skill table), from their own decoded start.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from perception import occluder_segments  # the same rule for which segments are the tall box

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode


def pushes(root: str, episodes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Of every push that succeeded: length (P,), unit direction (P, 2), the object's true move (P, 2), m, and
    whether it pushed the tall box (P,)."""
    lengths, dirs, moves, tall = [], [], [], []
    for path in list_episodes(root)[:episodes]:
        ep = read_episode(path)
        occluders = occluder_segments(ep)
        for t, a in enumerate(ep.actions):
            if a.skill != "push" or not a.success:
                continue
            lengths.append(float(a.params[1]))
            dirs.append([np.cos(a.params[0]), np.sin(a.params[0])])
            moves.append(ep.poses[t + 1, a.segment, :2] - ep.poses[t, a.segment, :2])
            tall.append(a.segment in occluders)
    if not lengths:
        raise SystemExit(f"{root}: no push that succeeded in its first {episodes} episodes")
    return np.array(lengths), np.array(dirs), np.array(moves), np.array(tall)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--train", default="data/train")
    parser.add_argument("--data", nargs="+", default=["data/tune-objects", "data/tune-distractors"])
    parser.add_argument("--episodes", type=int, default=1000, help="training episodes the rule is fitted on")
    parser.add_argument("--test-episodes", type=int, default=100, help="episodes of each --data split")
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    t0 = time.perf_counter()
    length, d, move, tall = pushes(args.train, args.episodes)
    length, d, move = length[~tall], d[~tall], move[~tall]  # the rule is for objects that slide, not topple
    along = (move * d).sum(1)
    (a, b), *_ = np.linalg.lstsq(np.stack([length, np.ones_like(length)], 1), along, rcond=None)
    lines = [f"Fitted on the {len(length)} pushes of objects other than the tall box that succeeded in the first "
             f"{args.episodes} episodes of {args.train}: move along the push = {a:.3f} x length {b:+.3f} m (residual "
             f"std {np.std(along - a * length - b) * 100:.1f} cm; across it std "
             f"{np.std(move[:, 0] * -d[:, 1] + move[:, 1] * d[:, 0]) * 100:.1f} cm)", "",
             "| split | pushed | pushes | rule: median / mean / p90 (cm) | no move: median / mean / p90 (cm) |",
             "|---|---|---|---|---|"]
    for root in args.data:
        length, d, move, tall = pushes(root, args.test_episodes)
        rule = np.linalg.norm((a * length + b)[:, None] * d - move, axis=1) * 100
        still = np.linalg.norm(move, axis=1) * 100
        fmt = lambda e: f"{np.median(e):.1f} / {e.mean():.1f} / {np.percentile(e, 90):.1f}"  # noqa: E731
        for name, sel in (("the tall box", tall), ("other objects", ~tall)):
            if sel.any():
                lines.append(f"| {root} | {name} | {int(sel.sum())} | {fmt(rule[sel])} | {fmt(still[sel])} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        write_benchmark(args.out, "push_rule", text, t0)


if __name__ == "__main__":
    main()
