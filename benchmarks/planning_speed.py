"""Planning time for a one-step goal and CEM candidates evaluated per second, on real test-split states.

    .venv/bin/python benchmarks/planning_speed.py --checkpoint checkpoints/doom --episodes 10

For each episode the object memory is filled with the episode's key frames (ground-truth segments), then
the planner is asked for left(a, b) between two movable objects with horizon 1. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import statistics

import numpy as np
import torch

from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import ObjectMemory, update_memory
from rdmemory.planning.goals import parse_goal
from rdmemory.planning.planner import PlannerConfig, RelationalPlanner
from rdmemory.vocabulary import Skill


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", default="checkpoints/doom")
    parser.add_argument("--data", default="data/v2/test-objects")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model, _ = load_checkpoint(resolve_checkpoint(args.checkpoint)[1])
    planner = RelationalPlanner(model, PlannerConfig(max_horizon=1))
    times, rates = [], []
    for path in list_episodes(args.data)[: args.episodes]:
        ep = read_episode(path)
        mem = ObjectMemory(model.cfg.n_ids)
        for t in range(ep.n_frames):
            segs = {s: ep.segment_points(t, s)[0] for s in range(ep.n_segments)
                    if not ep.occluded[t, s] and len(ep.segment_points(t, s)[0])}
            act = None
            if t:
                a = ep.actions[t - 1]
                if a.segment not in mem.slots:
                    break
                act = (Skill.from_label(a.skill), a.segment, np.r_[np.asarray(a.params, float), [np.nan] * 3][:3])
            mem = update_memory(model, mem, segs, act)
        movable = [s for s in mem.in_state() if not ep.is_env[s]]
        if len(movable) < 2:
            continue
        names = {ep.segment_names[s]: s for s in mem.in_state()}
        goal = parse_goal(f"left({ep.segment_names[movable[0]]}, {ep.segment_names[movable[1]]})", names)
        res = planner.plan(mem, goal, movable)
        times.append(res.seconds)
        rates.append(res.evaluated / res.seconds)
    print(f"{datetime.date.today()}, {platform.node()}, {args.threads} thread(s), {args.checkpoint}, "
          f"{len(times)} plans, population 256 x 4 iterations, horizon 1")
    print("| median s / plan | max s | candidates / s (median) |\n|---|---|---|")
    print(f"| {statistics.median(times):.3f} | {max(times):.3f} | {statistics.median(rates):.0f} |")


if __name__ == "__main__":
    main()
