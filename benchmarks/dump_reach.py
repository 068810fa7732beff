"""Where pick-and-dump works: a full pitcher dumped at each target x, how often its contents come out.

    .venv/bin/python benchmarks/dump_reach.py [--trials 40] [--seed 0] [--out DIR]

Each trial is a fresh world: a pitcher set out as the scenarios set one (tab towards the robot), a cube set into
its cavity by ``pick_and_place``, the pitcher carried to a uniform spot in ``START`` (as the dump class's set-up
moves it), then ``pick_and_dump`` at (x, y), y uniform in the placement bounds, x one of a grid over them. A trial
counts where the carry succeeded with the cube inside (the labels' rule, ``skills.dump.contents``) and the dump
grasped the pitcher; it is *emptied* when the cube is inside it no longer. The rate by x is what
``PlannerConfig.dump_x_min`` (the planner's nearest dump) is set from: the data's ``pushed`` dumps aim anywhere in
the bounds (83 of the 145 full dumps of ``train-pushed`` nearer than x = 0.5, ``benchmarks/container_moves.py``),
and a model refitted on them had CEM dump nearer than x = 0.35 in 24 of 32 first steps.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from rdmemory.cli.provenance import write_benchmark
from rdmemory.sim import assets, skills
from rdmemory.sim.assets import ObjectSpec
from rdmemory.sim.skills.dump import contents
from rdmemory.sim.world import ObjectPose, SceneSpec, World
from rdmemory.vocabulary import WORKSPACE

X_GRID = np.round(np.linspace(WORKSPACE[0], WORKSPACE[1], 9), 3)  # 0.32, 0.36, ..., 0.64
START = (0.45, 0.6, -0.2, 0.2)  # where the full pitcher is carried before the dump (x_lo, x_hi, y_lo, y_hi), m


def trial(rng: np.random.Generator, x: float) -> str:
    """One dump at target x: ``emptied``, ``not emptied``, or why the trial does not count (the skill's status)."""
    pitcher = assets.make_container(rng, "pitcher", "pitcher")
    cube = ObjectSpec("cube", "box", (0.02, 0.02, 0.02), (0.9, 0.1, 0.1, 1.0))
    # As the scenarios set a container out (``scenarios.sample_scene``): its tab towards the robot, where the side
    # grasp reaches it.
    px, py = rng.uniform(0.5, 0.6), rng.uniform(-0.18, 0.12)
    world = World(SceneSpec((pitcher, cube), (ObjectPose(px, py, float(np.arctan2(py, px))),
                                              ObjectPose(0.42, py + (0.2 if py < 0 else -0.2), 0.0))))
    world.settle(0.3)
    ctrl = skills.Controller(world)
    body = world.data.body("pitcher")
    cavity = body.xpos + body.xmat.reshape(3, 3) @ assets.CONTAINER_GEOMETRY["pitcher"].cavity_centre()
    skills.pick_and_place(ctrl, "cube", float(cavity[0]), float(cavity[1]))
    # Then carried with its contents, as the dump class's set-up does before the goal is posed.
    carry = skills.pick_and_place(ctrl, "pitcher", rng.uniform(*START[:2]), rng.uniform(*START[2:]))
    cube_segment = world.scene.n_env + 1
    if not carry.success or cube_segment not in contents(world, 0):
        return "set-up: carry failed or cube not inside"
    result = skills.pick_and_dump(ctrl, "pitcher", x, float(rng.uniform(WORKSPACE[2], WORKSPACE[3])))
    if result.status in (skills.SkillStatus.NOT_GRASPABLE, skills.SkillStatus.BLOCKED,
                         skills.SkillStatus.GRASP_MISSED):
        return f"not grasped: {result.status.value}"
    return f"not emptied: {result.status.value}" if cube_segment in contents(world, 0) else "emptied"


def table(counts: dict[float, Counter]) -> str:
    lines = ["| target x (m) | trials | grasped | emptied | emptied / grasped | not emptied, by the skill's status |",
             "|---|---|---|---|---|---|"]
    for x, c in counts.items():
        failed = {k.split(": ")[1]: v for k, v in sorted(c.items()) if k.startswith("not emptied")}
        grasped = c["emptied"] + sum(failed.values())
        rate = f"{c['emptied'] / grasped:.2f}" if grasped else "-"
        why = ", ".join(f"{k} {v}" for k, v in failed.items())
        lines.append(f"| {x:.2f} | {sum(c.values())} | {grasped} | {c['emptied']} | {rate} | {why} |")
    return "\n".join(lines) + "\n"


def plot(counts: dict[float, Counter], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = list(counts)
    rate = [c["emptied"] / max(1, sum(v for k, v in c.items() if k == "emptied" or k.startswith("not emptied")))
            for c in counts.values()]
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.plot(xs, rate, "o-")
    ax.set_xlabel("dump target x (m, from the robot's base)")
    ax.set_ylabel("emptied / grasped")
    ax.set_ylim(0, 1.05)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=40, help="per target x")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="", help="write dump_reach.md, dump_reach.png and run.json here")
    args = parser.parse_args()
    if args.trials < 1:
        raise SystemExit(f"--trials must be >= 1, got {args.trials}")
    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    counts: dict[float, Counter] = {float(x): Counter() for x in X_GRID}
    with tqdm(total=len(X_GRID) * args.trials, desc="dumps") as bar:
        for _ in range(args.trials):  # x innermost: a run cut short still covers every x alike
            for x in X_GRID:
                counts[float(x)][trial(rng, float(x))] += 1
                bar.update()
    text = table(counts)
    skipped = Counter()
    for c in counts.values():
        skipped.update({k: v for k, v in c.items() if k != "emptied" and not k.startswith("not emptied")})
    text += f"\nNot counted: {dict(skipped) or 'none'}\n"
    print(text, end="")
    if args.out:
        out = write_benchmark(args.out, "dump_reach", text, t0)
        plot(counts, out / "dump_reach.png")


if __name__ == "__main__":
    main()
