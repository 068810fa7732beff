"""How far from its base the arm reaches with the top-down hand, by height, bearing and wrist yaw.

    .venv/bin/python benchmarks/arm_reach.py

For each height (push strokes run at z 0.02-0.05, the hand comes down from 15 cm above the start) and each
bearing from the base, bisects the largest radius at which the IK (``PandaIK``, from ``READY_Q`` as the skills
start) puts the hand there, over the wrist yaws a push uses. This is how ``robot.TOP_DOWN_REACH`` was chosen: the
planner's push-reach check (``skills.push_out_of_reach``) refuses strokes that end or start farther out.
"""

from __future__ import annotations

import argparse

import numpy as np

from rdmemory.sim.robot import READY_Q, TOP_DOWN_REACH, PandaIK, rotation_top_down


def reach(ik: PandaIK, z: float, bearing: float, yaw: float, lo: float = 0.3, hi: float = 1.0) -> float:
    """Largest radius (m, to 5 mm) at which the hand reaches bearing ``bearing`` at height ``z``."""
    while hi - lo > 0.005:
        r = (lo + hi) / 2
        point = np.array([r * np.cos(bearing), r * np.sin(bearing), z])
        lo, hi = (r, hi) if ik.solve(point, rotation_top_down(yaw), READY_Q).ok else (lo, r)
    return lo


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--heights", type=float, nargs="+", default=[0.02, 0.05, 0.18])
    parser.add_argument("--bearings", type=float, nargs="+", default=[-60, -30, 0, 30, 60], help="degrees")
    parser.add_argument("--yaws", type=float, nargs="+", default=[-90, -45, 0, 45], help="degrees")
    args = parser.parse_args()
    ik = PandaIK()
    print(f"largest radius (m) the top-down hand reaches; TOP_DOWN_REACH = {TOP_DOWN_REACH}")
    print("z (m)  bearing (deg)  " + "  ".join(f"yaw {y:+4.0f}" for y in args.yaws))
    worst = {}
    for z in args.heights:
        for b in args.bearings:
            r = [reach(ik, z, np.radians(b), np.radians(y)) for y in args.yaws]
            worst[z] = min(worst.get(z, 9.0), *r)
            print(f"{z:5.2f}  {b:13.0f}  " + "  ".join(f"{v:8.3f}" for v in r))
    print("smallest over bearings and yaws: " + ", ".join(f"z {z:.2f}: {r:.3f} m" for z, r in worst.items()))


if __name__ == "__main__":
    main()
