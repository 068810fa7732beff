"""How repeatable a push is: the same push from the same scene with the pushed object moved by a few millimetres
and a degree, as perception would leave its estimate, and how far the outcome and its relations then differ.

    .venv/bin/python benchmarks/push_spread.py --split test-objects --episodes 60 --repeats 4 [--out DIR]

Episode ``i`` of the split gets the scene of ``rdmemory generate`` (``episode_config``, ``sample_scene``), settled;
one random push as the data draws them (a random object, direction uniform, length in ``RANDOM_PUSH``) is executed
from that state once as drawn (the reference) and ``--repeats`` times with the pushed object's start shifted by
N(0, ``--sigma``) m in x and y and turned by N(0, ``--sigma-yaw``) degrees. Per repeat: how far the pushed object's
final centre lies from the reference's, and how its relations to every other segment (both orders, the nine
relations of ``sim.relations``) agree with the reference's, as an F1 of the reference labels taken as the
prediction for the repeat's. That F1 is what a model that knew the scene exactly, up to the perturbation, and
predicted the reference outcome could score on the acted-on pairs: the floor the push's own spread puts under the
after-action F1 of Table I. The unperturbed push is run twice first to check that the simulator is deterministic.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

import rdmemory  # noqa: F401  (sets the headless GL backend)
from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.generate import episode_config
from rdmemory.sim.camera import NOVEL_CAMERA, jittered
from rdmemory.sim.scenarios import sample_scene
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import World
from rdmemory.vocabulary import RANDOM_PUSH, RELATIONS


def push_once(world: World, state: np.ndarray, name: str, params: tuple[float, float], shift: np.ndarray,
              turn: float) -> tuple[np.ndarray, np.ndarray, str]:
    """From ``state``, the object ``name`` moved by ``shift`` (dx, dy) and turned by ``turn`` (rad), then pushed:
    its final centre (3,), its relation rows (2, N_seg, 9) (as first and as second argument) and the status."""
    m, d = world.model, world.data
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    i = world.object_index(name)
    adr = world.object_qadr[i]
    d.qpos[adr : adr + 2] += shift
    w, x, y, z = d.qpos[adr + 3 : adr + 7]
    c, s = np.cos(turn / 2), np.sin(turn / 2)  # turn about the world's z: q_turn * q
    d.qpos[adr + 3 : adr + 7] = (c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w)
    mujoco.mj_forward(m, d)
    res = execute(Controller(world), "push", name, params)
    world.settle(0.2)
    rel = world.label_relations()
    seg = world.scene.n_env + i
    return world.object_position(i), np.stack([rel[seg], rel[:, seg]]), str(res.status)


def f1(pred: np.ndarray, true: np.ndarray) -> float:
    tp = float((pred & true).sum())
    denom = float(pred.sum() + true.sum())
    return 1.0 if denom == 0 else 2 * tp / denom


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--split", default="test-objects")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--sigma", type=float, default=0.002, help="start shift's std per axis (m)")
    parser.add_argument("--sigma-yaw", type=float, default=1.0, help="start turn's std (degrees)")
    parser.add_argument("--seed", type=int, default=7, help="the pushes' and perturbations' draws")
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    if args.episodes < 1 or args.repeats < 1 or args.sigma < 0 or args.sigma_yaw < 0:
        raise SystemExit("--episodes and --repeats must be >= 1, --sigma and --sigma-yaw >= 0")
    t0 = time.perf_counter()
    draw = np.random.default_rng(args.seed)
    moves, deterministic, pushes = [], 0, 0
    pred_all, true_all = [], []  # per relation: the reference's labels and the repeats', acted-on pairs
    for index in range(args.episodes):
        rng = np.random.default_rng(np.random.SeedSequence([1 if args.split == "test-objects" else 2, index]))
        cfg = episode_config(args.split, index, rng)
        world = World(sample_scene(rng, cfg, jittered(NOVEL_CAMERA, rng)))
        world.settle_still()
        state = np.empty(mujoco.mj_stateSize(world.model, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(world.model, world.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        name = world.scene.objects[draw.integers(len(world.scene.objects))].name
        params = (float(draw.uniform(-np.pi, np.pi)), float(draw.uniform(*RANDOM_PUSH)))
        ref_pos, ref_rel, status = push_once(world, state, name, params, np.zeros(2), 0.0)
        again_pos, again_rel, _ = push_once(world, state, name, params, np.zeros(2), 0.0)
        deterministic += bool(np.allclose(ref_pos, again_pos, atol=1e-6) and (ref_rel == again_rel).all())
        if status != "ok":
            continue  # a push that did not execute says nothing of its outcome's spread
        pushes += 1
        for _ in range(args.repeats):
            shift = draw.normal(0, args.sigma, 2)
            turn = np.deg2rad(draw.normal(0, args.sigma_yaw))
            pos, rel, _ = push_once(world, state, name, params, shift, turn)
            moves.append(float(np.linalg.norm(pos[:2] - ref_pos[:2])))
            keep = np.ones(rel.shape[1], dtype=bool)
            keep[world.scene.n_env + world.object_index(name)] = False  # not the object to itself
            pred_all.append(ref_rel[:, keep].reshape(-1, len(RELATIONS)))
            true_all.append(rel[:, keep].reshape(-1, len(RELATIONS)))
        print(f"episode {index}: push {name} {params[0]:+.2f} rad {params[1]:.3f} m, {status}", flush=True)
    if not moves:
        raise SystemExit("no push executed: nothing to measure")
    moves_cm = 100 * np.array(moves)
    pred, true = np.concatenate(pred_all), np.concatenate(true_all)
    lines = [f"{args.split}, {args.episodes} episodes, {pushes} pushes executed, {args.repeats} repeats each; start "
             f"shifted by N(0, {args.sigma * 1000:.1f} mm) per axis and turned by N(0, {args.sigma_yaw:.1f} deg); "
             f"unperturbed pushes repeated identically: {deterministic}/{args.episodes}", "",
             "| final centre off the reference's (cm) | median | mean | 90th percentile | max | share > 2 cm |",
             "|---|---|---|---|---|---|",
             f"| | {np.median(moves_cm):.2f} | {moves_cm.mean():.2f} | {np.percentile(moves_cm, 90):.2f} | "
             f"{moves_cm.max():.2f} | {(moves_cm > 2).mean():.2f} |", "",
             "F1 of the reference's labels against the repeats' on the pushed object's pairs (both orders):", "",
             "| all | " + " | ".join(RELATIONS) + " |", "|---" * (len(RELATIONS) + 1) + "|",
             f"| {f1(pred, true):.3f} | " + " | ".join(f"{f1(pred[:, r], true[:, r]):.3f}"
                                                   for r in range(len(RELATIONS))) + " |"]
    text = "\n".join(lines)
    print(text)
    if args.out:
        write_benchmark(args.out, "push_spread", text, t0)


if __name__ == "__main__":
    main()
