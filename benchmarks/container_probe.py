"""Where does the planner put an object when asked to put it into a container?

    .venv/bin/python benchmarks/container_probe.py --checkpoint checkpoints/doom --data data/v3/test-objects

For the first container scenes of a test split: the memory gets frame 0 (ground-truth segments), the
planner is asked for inside(target, container) with horizon 1, where the target is the object the data's
own first action put into the container. Prints how often the plan places the target within 5 cm of the
container, and the median distance (a plan acting on another object counts as infinitely far).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator

import numpy as np
import torch

from rdmemory.data.schema import Episode
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import ObjectMemory, update_memory
from rdmemory.planning.goals import parse_goal
from rdmemory.planning.planner import PlannerConfig, RelationalPlanner

CONTAINER = 1  # container scenes put the container first, after the table


def container_scenes(model, root: str) -> Iterator[tuple[Episode, int, ObjectMemory]]:
    """(episode, target, memory of frame 0) for each container scene of ``root`` where the memory holds both the
    target (the object the data's first action put into the container) and the container."""
    for path in list_episodes(root):
        ep = read_episode(path)
        if ep.scenario != "container":
            continue
        target = ep.actions[0].segment
        segs = {s: ep.segment_points(0, s)[0] for s in range(ep.n_segments) if not ep.occluded[0, s]}
        mem = update_memory(model, ObjectMemory(model.cfg.n_ids), segs, None)
        if target in mem.in_state() and CONTAINER in mem.in_state():
            yield ep, target, mem


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkpoint", default="checkpoints/doom")
    parser.add_argument("--data", default="data/v3/test-objects")
    parser.add_argument("--scenes", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model, _ = load_checkpoint(resolve_checkpoint(args.checkpoint)[1])
    planner = RelationalPlanner(model, PlannerConfig(max_horizon=1))
    dists: list[float] = []
    for ep, target, mem in container_scenes(model, args.data):
        names = {ep.segment_names[s]: s for s in mem.in_state()}
        goal = parse_goal(f"inside({ep.segment_names[target]}, {ep.segment_names[CONTAINER]})", names)
        step = planner.plan(mem, goal, [s for s in mem.in_state() if not ep.is_env[s]], {CONTAINER}).steps[0]
        placed = step.skill == "pick_and_place" and step.track_id == target
        dists.append(float(np.linalg.norm(step.params[:2] - ep.poses[0, CONTAINER, :2])) if placed else np.inf)
        print(f"episode {ep.index}: {step} -> {dists[-1]:.3f} m from the container")
        if len(dists) >= args.scenes:
            break
    near = sum(d < 0.05 for d in dists)
    print(f"{args.checkpoint}: {near}/{len(dists)} plans place the target within 5 cm of the container; "
          f"median distance {np.median(dists):.3f} m")


if __name__ == "__main__":
    main()
