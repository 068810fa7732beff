"""Does the model know that dumping a container, and not pushing it, puts what it holds back on the table?

    .venv/bin/python benchmarks/dump_probe.py --checkpoints doom=checkpoints/doom --data data/tune-objects

For each pitcher scene of a split whose first action put an object H into the pitcher C and left H hidden, the
memory takes the key frames up to the one before the dump (ground-truth segments, the data's own actions, DOOM's
clouds moved by D_p as at test time). From that state the model predicts the dump goal's literals,
``contact(H, table)`` and ``!inside(H, C)``, after one action on C: the data's own pick-and-dump, pushes of C in
eight directions (0.15 m), and a pick-and-place of C to the dump's spot. The probe prints the mean predicted goal
probability (the product of the two literals) per action kind, the simulator's outcome of the data's dumps, and
what the planner's first step is for that goal (skill on C, or another object).
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np
import torch
from planning_speed import episode_memory  # benchmarks/planning_speed.py, beside this script

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import ObjectMemory
from rdmemory.planning.goals import parse_goal
from rdmemory.planning.planner import PlannerConfig, RelationalPlanner, theta_batch
from rdmemory.vocabulary import Skill, relation_index

CONTACT, INSIDE = relation_index("contact"), relation_index("inside")
CONTAINER, TABLE = 1, 0  # container scenes put the container first, after the table


def dump_scenes(model, roots: list[str]):
    """(episode, H, index of the dump action, memory before it) for pitcher scenes that hid H in the pitcher."""
    for path in (p for root in roots for p in list_episodes(root)):
        ep = read_episode(path)
        if ep.scenario != "container" or not ep.segment_names[CONTAINER].startswith("pitcher"):
            continue
        dumps = [i for i, a in enumerate(ep.actions) if a.skill == "pick_and_dump" and a.segment == CONTAINER]
        h = ep.actions[0].segment
        if not dumps or not ep.occluded[dumps[0], h] or not ep.relations[dumps[0]][h, CONTAINER, INSIDE]:
            continue
        mem, seen = episode_memory(model, ep, dumps[0] + 1)
        if seen == dumps[0] and h in mem.in_state() and CONTAINER in mem.in_state():
            yield ep, h, dumps[0], mem


@torch.no_grad()
def goal_probability(model, mem: ObjectMemory, h: int, skills: list[int], params: np.ndarray) -> np.ndarray:
    """p(contact(H, table)) x p(not inside(H, C)) after each (skill, params) acting on C: (N,)."""
    carry = mem.carry
    n = len(skills)
    x = carry.state.expand(n, -1, -1)
    present = carry.present.expand(n, -1)
    ids = torch.arange(x.shape[1]).expand(n, -1)
    skill = torch.tensor(skills)
    theta = theta_batch(skill, torch.tensor(params, dtype=torch.float32))
    x = model.step(x, present, ids, skill, torch.full((n,), CONTAINER), theta)
    a = torch.tensor([h, h])
    b = torch.tensor([TABLE, CONTAINER])
    p = torch.sigmoid(model.relation_decoder.pairs(x, a, b))  # (N, 2, 9)
    return (p[:, 0, CONTACT] * (1 - p[:, 1, INSIDE])).numpy()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoints", nargs="+", default=["doom=checkpoints/doom"])
    parser.add_argument("--data", nargs="+", default=["data/tune-objects"])
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="", help="folder for dump_probe.md and run.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    torch.set_num_threads(args.threads)
    angles = np.linspace(-np.pi, np.pi, 8, endpoint=False)
    lines = ["| model | scenes | data's dumps that emptied | p(goal) after the data's dump | after a push of C "
             "(mean of 8) | after placing C at the dump's spot | planner's first step |",
             "|---|---|---|---|---|---|---|"]
    print("\n".join(lines))
    for spec in args.checkpoints:
        name, path = resolve_checkpoint(spec)
        model, _ = load_checkpoint(path)
        model.eval()
        planner = RelationalPlanner(model, PlannerConfig())
        rows, firsts, emptied = [], Counter(), 0
        for ep, h, k, mem in dump_scenes(model, args.data):
            dump = np.asarray(ep.actions[k].params[:2], float)
            skills = [Skill.PICK_AND_DUMP] + [Skill.PUSH] * 8 + [Skill.PICK_AND_PLACE]
            params = np.vstack([dump, np.c_[angles, np.full(8, 0.15)], dump])
            p = goal_probability(model, mem, h, skills, params)
            rows.append((p[0], p[1:9].mean(), p[9]))
            emptied += bool(ep.relations[k + 1][h, TABLE, CONTACT] and not ep.relations[k + 1][h, CONTAINER, INSIDE])
            names = {ep.segment_names[s]: s for s in mem.in_state()}
            goal = parse_goal(f"contact({ep.segment_names[h]}, table) & !inside({ep.segment_names[h]}, "
                              f"{ep.segment_names[CONTAINER]})", names)
            movable = [s for s in mem.in_state() if not ep.is_env[s]]
            step = planner.plan(mem, goal, movable, {CONTAINER}).steps[0]
            firsts[f"{step.skill} C" if step.track_id == CONTAINER else f"{step.skill} other"] += 1
            if len(rows) >= args.scenes:
                break
        r = np.array(rows)
        lines.append(f"| {name} | {len(r)} | {emptied}/{len(r)} | {r[:, 0].mean():.2f} | {r[:, 1].mean():.2f} | "
                     f"{r[:, 2].mean():.2f} | {', '.join(f'{k} {v}' for k, v in firsts.most_common())} |")
        print(lines[-1], flush=True)
    if args.out:
        write_benchmark(args.out, "dump_probe", "\n".join(lines), t0)


if __name__ == "__main__":
    main()
