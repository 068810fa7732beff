"""How often a push knocks the tall box (or the pitcher) over, and what of the arm touches it.

    .venv/bin/python benchmarks/tall_box_pushes.py [--boxes 12 --length 0.12 --seed 3 --object tall_box|pitcher]
        [--out DIR] [--strip PNG]

Per object (``assets.make_occluder``, or with ``--object pitcher`` ``assets.make_container``; a random yaw and place
in the middle of the workspace, alone on the table), two pushes from the same start: along its local x (across the
box's thin side) and along its local y (along its wide side), alternately forwards and backwards. A push "knocked it
over" where the object's own z axis ends more than 45 degrees from the vertical (as in
``benchmarks/skill_reliability.py``). Every contact between the object and the robot's bodies during the push is
recorded by the body and its height: the pads push at 1-4 cm; before the fix a top-down hand's housing (6 cm up)
and wrist (13-24 cm up) met the box too. ``--strip`` draws the first object's first push, seen from beside the
stroke, as a row of frames.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
from skill_reliability import upright  # the same test of "knocked over"

import rdmemory  # noqa: F401  (sets the headless GL backend)
from rdmemory.cli.provenance import write_benchmark
from rdmemory.sim.assets import make_container, make_occluder
from rdmemory.sim.camera import CameraSpec
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import ObjectPose, SceneSpec, World

AXES = {"tall_box": ("across its thin side", "along its wide side"),  # the box's local x and y
        "pitcher": ("along its local x", "along its local y")}


def push_box(scene: SceneSpec, direction: float, length: float) -> tuple[str, bool, float, dict[str, list[float]]]:
    """Status, knocked over, horizontal move (m) and the robot bodies' contact heights (m) of one push."""
    world = World(scene)
    world.settle(0.3)
    m, d = world.model, world.data
    body_id = m.body(scene.objects[0].name).id
    start = world.object_position(0)
    heights: dict[str, list[float]] = defaultdict(list)

    def touch() -> None:
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if body_id in (b1, b2):
                body = m.body(b2 if b1 == body_id else b1).name
                if body.startswith("panda"):
                    heights[body].append(float(c.pos[2]))

    ctrl = Controller(world)
    ctrl.on_tick = touch
    res = execute(ctrl, "push", scene.objects[0].name, (float(np.arctan2(np.sin(direction), np.cos(direction))),
                                                         length))
    world.settle(0.3)
    end = world.object_position(0)
    fell = not upright(world, 0)
    return str(res.status), bool(fell), float(np.linalg.norm((end - start)[:2])), heights


def draw_push(scene: SceneSpec, direction: float, length: float, path: str, frames: int = 6) -> None:
    """``frames`` renders of one push, evenly over the skill, from 0.9 m beside the stroke, in a row at ``path``."""
    import matplotlib.pyplot as plt
    import mujoco  # after rdmemory, which chooses the headless GL backend

    pose = scene.poses[0]
    side = np.array([-np.sin(direction), np.cos(direction)]) * 0.9
    camera = CameraSpec(position=(pose.x + side[0], pose.y + side[1], 0.30), lookat=(pose.x, pose.y, 0.10), fovy=40)
    world = World(replace(scene, camera=camera))
    world.settle(0.3)
    renderer = mujoco.Renderer(world.model, 240, 320)
    shots: list[tuple[float, np.ndarray]] = []

    def shoot() -> None:
        if round(world.data.time / 0.02) % 5 == 0:  # every 0.1 s
            renderer.update_scene(world.data, camera="front")
            shots.append((world.data.time, renderer.render().copy()))

    ctrl = Controller(world)
    ctrl.on_tick = shoot
    status = execute(ctrl, "push", scene.objects[0].name, (float(np.arctan2(np.sin(direction), np.cos(direction))),
                                                          length)).status
    picked = [shots[int(k)] for k in np.linspace(0, len(shots) - 1, frames)]
    fig, axes = plt.subplots(1, frames, figsize=(2.4 * frames, 2.2))
    for ax, (t, image) in zip(axes, picked, strict=True):
        ax.imshow(image)
        ax.set_title(f"{t:.1f} s", fontsize=9)
        ax.axis("off")
    fig.suptitle(f"a {100 * length:.0f} cm push of the {scene.objects[0].shape.replace('_', ' ')}: {status}",
                 fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--boxes", type=int, default=12)
    parser.add_argument("--length", type=float, default=0.12, help="push length (m)")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--object", default="tall_box", choices=("tall_box", "pitcher"))
    parser.add_argument("--out", default="")
    parser.add_argument("--strip", default="", help="PNG of the first box's push across its thin side")
    args = parser.parse_args()
    if args.boxes < 1 or not 0 < args.length <= 0.3:
        raise SystemExit("--boxes must be >= 1 and --length in (0, 0.3] m")
    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    axes = AXES[args.object]
    rows = {a: [] for a in axes}
    contact: dict[str, dict[str, list[float]]] = {a: defaultdict(list) for a in axes}
    for k in range(args.boxes):
        box = (make_occluder(rng, "tall_box_0") if args.object == "tall_box"
               else make_container(rng, "pitcher", "pitcher"))
        yaw = float(rng.uniform(-np.pi, np.pi))
        pose = ObjectPose(float(rng.uniform(0.4, 0.55)), float(rng.uniform(-0.15, 0.15)), yaw)
        scene = SceneSpec(objects=(box,), poses=(pose,))
        if k == 0 and args.strip:
            draw_push(scene, yaw, args.length, args.strip)
        for axis, turn in zip(axes, (0.0, np.pi / 2), strict=True):
            status, fell, moved, heights = push_box(scene, yaw + turn + (np.pi if k % 2 else 0.0), args.length)
            rows[axis].append((status, fell, moved))
            for body, zs in heights.items():
                contact[axis][body] += zs
    lines = [f"{args.boxes} objects ({args.object}), a {args.length:.2f} m push each way", "",
             "| push | executed (ok) | knocked over, of those | moved, median (cm) | robot bodies touching it: "
             "height range (cm) |", "|---|---|---|---|---|"]
    for axis in axes:
        ok = [r for r in rows[axis] if r[0] == "ok"]
        moved = np.median([r[2] for r in ok]) * 100 if ok else float("nan")
        bodies = ", ".join(f"{b} {100 * min(z):.0f}-{100 * max(z):.0f}" for b, z in sorted(contact[axis].items()))
        lines.append(f"| {axis} | {len(ok)} of {len(rows[axis])} | {sum(r[1] for r in ok)} | {moved:.1f} | "
                     f"{bodies} |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        write_benchmark(args.out, "tall_box_pushes", text, t0)


if __name__ == "__main__":
    main()
