"""What the data shows of a container moved while it holds something: per skill, where its contents end up.

    .venv/bin/python benchmarks/container_moves.py --data data/train data/train-carry data/train-near \
        data/train-contained --episodes 600 [--out DIR]

For every action on a container (``ObjectSpec.is_container``) whose key frame before has objects inside it
(the label ``inside(h, c)``), each such object is counted once by the action's skill and status and by where the
key frame after puts it: still inside the container, on the table (``contact(h, table)`` and no longer inside), or
elsewhere; whether it was hidden in the frame before; and, for a placement or a dump, whether it aimed nearer the
robot than x = NEAR_X (the scripted scenarios send a container to x >= 0.5, where the side grasp works; the
planner's bounds reach 0.32) and whether the skill found the container lying on its side (``not_graspable``). The
planner's dump goal, ``contact(H, table) & !inside(H, C)``, is what a push or a placement of the container that
spilled its contents would reach; how often the data shows pushes of a container holding an object, and how they
end, is what D_r and delta_l can learn about it (BENCHMARKS.md, *The task suite at full size*).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.sim.world import SceneSpec
from rdmemory.vocabulary import relation_index

INSIDE, CONTACT = relation_index("inside"), relation_index("contact")
NEAR_X = 0.5  # m


def count(root: str, episodes: int) -> Counter:
    """(skill, status, where, seen, near) -> objects, over the first ``episodes`` episodes of the dataset ``root``."""
    paths = list_episodes(root)[:episodes]
    if not paths:
        raise SystemExit(f"{root}: no episodes")
    out: Counter = Counter()
    for path in paths:
        ep = read_episode(path)
        objects = SceneSpec.from_dict(ep.scene).objects
        names = {o.name for o in objects}
        index = {n: i for i, n in enumerate(ep.segment_names)}
        seg = {index[o.name] for o in objects if o.is_container and o.name in index}
        table = index["table"]
        for k, a in enumerate(ep.actions[: ep.relations.shape[0] - 1]):
            if a.segment not in seg:
                continue
            before, after = ep.relations[k], ep.relations[k + 1]
            for h in range(len(ep.segment_names)):
                if ep.segment_names[h] not in names or not before[h, a.segment, INSIDE]:
                    continue
                where = ("inside" if after[h, a.segment, INSIDE] else
                         "table" if after[h, table, CONTACT] else "elsewhere")
                near = a.skill != "push" and a.params[0] < NEAR_X
                out[(a.skill, a.status, where, "hidden" if ep.occluded[k, h] else "seen", near)] += 1
    return out


def table(counts: dict[str, Counter]) -> str:
    lines = ["| data | skill | moves with contents | of them hidden | contents still inside | on the table | "
             f"elsewhere | aimed at x < {NEAR_X} m | found lying on its side |", "|---" * 9 + "|"]
    for root, c in counts.items():
        for skill in ("push", "pick_and_place", "pick_and_dump"):
            rows = {k: v for k, v in c.items() if k[0] == skill}
            if not rows:
                lines.append(f"| {root} | {skill} | 0 | | | | | | |")
                continue
            total = sum(rows.values())
            by = Counter()
            for (_, status, where, seen, near), v in rows.items():
                by[where] += v
                by[seen] += v
                by["near"] += v * near
                by["on_side"] += v * (status == "not_graspable")  # a container is not graspable only lying down
            aimed, on_side = ("", "") if skill == "push" else (by["near"], by["on_side"])
            lines.append(f"| {root} | {skill} | {total} | {by['hidden']} | {by['inside']} | {by['table']} | "
                         f"{by['elsewhere']} | {aimed} | {on_side} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=600, help="the first this many episodes of each")
    parser.add_argument("--out", default="", help="write container_moves.md and run.json here")
    args = parser.parse_args()
    t0 = time.perf_counter()
    counts = {root: count(root, args.episodes) for root in args.data}
    text = table(counts)
    print(text, end="")
    if args.out:
        write_benchmark(args.out, "container_moves", text, t0)


if __name__ == "__main__":
    main()
