"""How often the tall box hides an object set down behind it, by gap and box height (geometry only: the object
is put there directly, no arm), from the test splits' novel camera.

    .venv/bin/python benchmarks/behind_hiding.py --scenes 30

Scene ``k`` is a ``behind`` scene of 5 segments with test shapes (seed ``k``), drawn once; its box is made
each height in turn and the first small object the scripted set-up could pick (and, separately, the lowest
one) is set down ``scenarios.behind_spot(..., gap)``, let settle, and the key frame's occluded flag read.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

import rdmemory  # noqa: F401  (sets the headless GL backend; before mujoco is imported)
from rdmemory.sim import assets
from rdmemory.sim.camera import NOVEL_CAMERA, RGBDCamera, jittered
from rdmemory.sim.observation import observe
from rdmemory.sim.scenarios import EpisodeConfig, behind_spot, sample_scene
from rdmemory.sim.world import World

GAPS = (0.01, 0.02, 0.03, 0.05, 0.07)
HEIGHTS = (0.16, 0.20, 0.24)  # m, the box's full height


def main() -> None:
    import mujoco

    parser = argparse.ArgumentParser()
    parser.add_argument("--scenes", type=int, default=30)
    args = parser.parse_args()
    first = {(g, h): 0 for g in GAPS for h in HEIGHTS}
    lowest = dict(first)
    for seed in range(args.scenes):
        rng = np.random.default_rng(seed)
        base = sample_scene(rng, EpisodeConfig("behind", 5, 0, assets.TEST_SHAPES), jittered(NOVEL_CAMERA, rng))
        for h in HEIGHTS:
            occ = base.objects[0]
            occ = dataclasses.replace(occ, half_extents=(*occ.half_extents[:2], h / 2))
            scene = dataclasses.replace(base, objects=(occ, *base.objects[1:]))
            world = World(scene)
            world.settle(0.2)
            cam = RGBDCamera(world.model, scene.camera)
            small = [o.name for o in scene.objects[1:] if o.graspable and not o.name.startswith("novel_")]
            low = min(small, key=lambda n: scene.objects[world.object_index(n)].half_extents[2])
            for name, table in ((small[0], first), (low, lowest)):
                i = world.object_index(name)
                for g in GAPS:
                    saved = world.data.qpos.copy()
                    adr = world.object_qadr[i]
                    x, y = behind_spot(world, name, g)
                    world.data.qpos[adr : adr + 3] = (x, y, scene.objects[i].half_extents[2] + 0.003)
                    world.data.qvel[:] = 0
                    world.settle(0.2)
                    table[(g, h)] += int(observe(world, cam, rng).occluded[scene.n_env + i])
                    world.data.qpos[:] = saved
                    world.data.qvel[:] = 0
                    mujoco.mj_forward(world.model, world.data)
            cam.close()
    print(f"hidden, of {args.scenes} scenes: the first pickable object | the lowest one")
    print("| gap (m) | " + " | ".join(f"box {h:.2f} m" for h in HEIGHTS) + " |")
    print("|---|" + "---|" * len(HEIGHTS))
    for g in GAPS:
        print(f"| {g:.2f} | " + " | ".join(f"{first[(g, h)]} \\| {lowest[(g, h)]}" for h in HEIGHTS) + " |")


if __name__ == "__main__":
    main()
