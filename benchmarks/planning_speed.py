"""Planning time per replanning step by horizon, and CEM candidates evaluated per second, on real test-split states.

    .venv/bin/python benchmarks/planning_speed.py --checkpoint checkpoints/doom --episodes 10 --horizons 1 2 3 4 5

For each episode the object memory is filled with the episode's key frames (ground-truth segments). Horizon 1 asks
left(a, b) between two movable objects; horizon H > 1 asks boundary(o, table) for H movable objects that are not
on the boundary, with the planner's horizons fixed to H (max_horizon = horizon_limit = H): the kind of goal whose
plans grow with its unmet literals. The CEM settings are the closed loop's. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import statistics
import time

import numpy as np
import torch

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import ObjectMemory, update_memory
from rdmemory.planning.cem import CEMConfig
from rdmemory.planning.goals import parse_goal
from rdmemory.planning.planner import PlannerConfig, RelationalPlanner
from rdmemory.vocabulary import Skill, relation_index

BOUNDARY = relation_index("boundary")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", default="checkpoints/doom")
    parser.add_argument("--data", default="data/v2/test-objects")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--horizons", type=int, nargs="+", default=[1])
    parser.add_argument("--out", default="", help="folder for planning_speed.md and run.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    if min(args.horizons) < 1:
        parser.error(f"--horizons must be >= 1, got {args.horizons}")
    torch.set_num_threads(args.threads)
    model, _ = load_checkpoint(resolve_checkpoint(args.checkpoint)[1])
    memories = list(filled_memories(model, args.data, args.episodes))
    lines = [f"{datetime.date.today()}, {platform.node()}, {args.threads} thread(s), {args.checkpoint}, "
             f"{len(memories)} states of {args.data}, CEM {CEMConfig().population} x {CEMConfig().iterations} "
             "iterations", "", "| horizon | plans | median s / plan | p95 s | max s | candidates / s (median) |",
             "|---|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    for horizon in args.horizons:
        planner = RelationalPlanner(model, PlannerConfig(max_horizon=horizon, horizon_limit=horizon))
        times, rates = [], []
        for ep, mem, seen in memories:
            movable = [s for s in mem.in_state() if not ep.is_env[s]]
            names = {ep.segment_names[s]: s for s in mem.in_state()}
            if horizon == 1:
                text = f"left({ep.segment_names[movable[0]]}, {ep.segment_names[movable[1]]})"
            else:
                off_edge = [s for s in movable if not ep.relations[seen][s, 0, BOUNDARY]]
                if len(off_edge) < horizon:
                    continue
                text = " & ".join(f"boundary({ep.segment_names[s]}, table)" for s in off_edge[:horizon])
            res = planner.plan(mem, parse_goal(text, names), movable)
            times.append(res.seconds)
            rates.append(res.evaluated / res.seconds)
        if times:
            lines.append(f"| {horizon} | {len(times)} | {statistics.median(times):.3f} | "
                         f"{np.percentile(times, 95):.3f} | {max(times):.3f} | {statistics.median(rates):.0f} |")
            print(lines[-1], flush=True)
    if args.out:
        write_benchmark(args.out, "planning_speed", "\n".join(lines), t0)


def episode_memory(model, ep, frames: int) -> tuple[ObjectMemory, int]:
    """The memory of ``ep``'s first ``frames`` key frames (ground-truth segments, the data's own actions), stopped
    before an action on a segment it does not hold; also the last key frame it took."""
    mem, seen = ObjectMemory(model.cfg.n_ids), 0
    for t in range(frames):
        segs = {}
        for s in range(ep.n_segments):
            pts = ep.segment_points(t, s)[0]
            if not ep.occluded[t, s] and len(pts):
                segs[s] = pts
        act = None
        if t:
            a = ep.actions[t - 1]
            if a.segment not in mem.slots:
                break
            act = (Skill.from_label(a.skill), a.segment, np.r_[np.asarray(a.params, float), [np.nan] * 3][:3])
        mem, seen = update_memory(model, mem, segs, act), t
    return mem, seen


def filled_memories(model, data: str, episodes: int):
    """(episode, memory, last key frame it saw) for the first ``episodes`` episodes with two movable objects in the
    memory of all their key frames (``episode_memory``); the table is segment 0."""
    for path in list_episodes(data)[:episodes]:
        ep = read_episode(path)
        mem, seen = episode_memory(model, ep, ep.n_frames)
        if sum(not ep.is_env[s] for s in mem.in_state()) >= 2:
            yield ep, mem, seen


if __name__ == "__main__":
    main()
