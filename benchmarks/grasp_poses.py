"""Top-down grasps of objects lying in random resting poses: the skill's grasp-yaw rule against a rule from
the object's narrowest horizontal width (a candidate fix for missed grasps of tilted objects).

    .venv/bin/python benchmarks/grasp_poses.py --rule current --scenes 40
    .venv/bin/python benchmarks/grasp_poses.py --rule footprint --scenes 40

Per seeded scene (3 objects, train and test shapes): the first graspable non-container object is dropped
from 3 cm in a random orientation and left to settle, then grasped top-down and lifted (``_grasp_top``).
Prints each grasp's status and the tally.
"""

from __future__ import annotations

import argparse
import collections

import mujoco
import numpy as np

from rdmemory.sim import assets
from rdmemory.sim.camera import TRAIN_CAMERA
from rdmemory.sim.scenarios import EpisodeConfig, sample_scene
from rdmemory.sim.skills import Controller, grasping
from rdmemory.sim.world import World


def footprint_yaw(world: World, i: int) -> float:
    """Grasp yaw closing the fingers across the object's narrowest horizontal width, in any pose."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, world.object_quat(i))
    half = np.asarray(world.scene.objects[i].half_extents)
    angles = np.linspace(0, np.pi, 72, endpoint=False)
    u = np.stack([np.cos(angles), np.sin(angles)], 1)  # (72, 2) opening directions
    width = (np.abs(u @ rot.reshape(3, 3)[:2, :]) * half).sum(1)
    return float(angles[np.argmin(width)] - np.pi / 2)  # rotation_top_down opens at yaw + 90 deg


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rule", choices=("current", "footprint"), default="current")
    parser.add_argument("--scenes", type=int, default=40)
    args = parser.parse_args()
    yaw_rule = grasping.grasp_yaw if args.rule == "current" else footprint_yaw
    tally = collections.Counter()
    for seed in range(args.scenes):
        rng = np.random.default_rng(7000 + seed)
        scene = sample_scene(rng, EpisodeConfig("random", 3, 0, assets.TEST_SHAPES + assets.TRAIN_SHAPES),
                             TRAIN_CAMERA)
        world = World(scene)
        graspable = [i for i, o in enumerate(scene.objects) if o.graspable and not o.is_container]
        if not graspable:
            continue
        i = graspable[0]
        adr = world.object_qadr[i]
        q = rng.normal(size=4)
        world.data.qpos[adr + 3 : adr + 7] = q / np.linalg.norm(q)
        world.data.qpos[adr + 2] += 0.03
        mujoco.mj_forward(world.model, world.data)
        world.settle(1.0)
        grasping.grasp_yaw = yaw_rule  # the only difference between the two runs
        _, status, _ = grasping.grasp_top(Controller(world), i)
        tally[status] += 1
        print(seed, scene.objects[i].shape, scene.objects[i].mesh or "", status, flush=True)
    print(f"{args.rule}: {dict(tally)}")


if __name__ == "__main__":
    main()
