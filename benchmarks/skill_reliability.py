"""How often each skill does what was asked, on the scripted test-split episodes (no rendering).

    .venv/bin/python benchmarks/skill_reliability.py --episodes 120 [--splits test-objects test-distractors test-carry]
        [--out results/skills]

Episode ``i`` of each test split gets the scene and the scripted actions of ``rdmemory generate`` (same
``episode_config``, ``sample_scene`` and ``episode_actions``), but only one key frame is rendered (after the
action that should hide an object: was it hidden?), so the random draws, and with them the episodes, differ
from the stored dataset's. Prints per skill the share that succeeded and the failure statuses, the same for
picks of each shape class, and how often the hiding action of each scenario did what was asked and hid its
object, and how often a standing tall box stays up through a push of its own and through the other actions.
With ``--out`` the table goes to ``OUT/skills.md``, every execution to ``OUT/skills.json`` and how the
run was made to ``OUT/run.json``.
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

import rdmemory  # noqa: F401  (sets the headless GL backend)
from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.generate import episode_config
from rdmemory.sim.camera import NOVEL_CAMERA, RGBDCamera, jittered
from rdmemory.sim.observation import observe
from rdmemory.sim.scenarios import episode_actions, sample_scene
from rdmemory.sim.skills import Controller, execute
from rdmemory.sim.world import World

HIDING = ("shelf", "container", "behind", "carry")  # scenarios whose first scripted action hides an object
# (container, carry: into a pitcher)


def upright(world: World, i: int) -> bool:
    """Whether object i's own z axis is within 45 degrees of the vertical."""
    return world.data.body(world.scene.objects[i].name).xmat[8] > np.cos(np.pi / 4)


def run(split: str, episodes: int, seed: int) -> list[tuple[str, str, str]]:
    """(skill, shape, status) of every executed action; (check, "", verdict) of every hiding check and (check, the
    acting skill, verdict) of every tall-box check, under the same three keys in ``skills.json``."""
    out = []
    for index in range(episodes):
        rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
        cfg = episode_config(split, index, rng)
        scene = sample_scene(rng, cfg, jittered(NOVEL_CAMERA, rng))
        world = World(scene)
        world.settle(0.3)
        ctrl = Controller(world)
        cam = RGBDCamera(world.model, scene.camera)
        tall = [i for i, o in enumerate(scene.objects) if o.shape == "tall_box"]
        for k, (skill, name, params) in enumerate(episode_actions(rng, world, cfg)):
            up = {i for i in tall if upright(world, i)}
            res = execute(ctrl, skill, name, params)
            world.settle(0.2)
            out.append((skill, scene.objects[world.object_index(name)].shape, res.status))
            for i in up:  # did the action knock a standing tall box over?
                acted = "pushed itself" if skill == "push" and world.object_index(name) == i else "other actions"
                out.append((f"tall box stays up ({acted})", skill, "ok" if upright(world, i) else "knocked over"))
            pitcher = scene.objects[0].shape == "pitcher"  # a bowl leaves what is in it in view
            if k == 0 and cfg.scenario in HIDING and (cfg.scenario not in ("container", "carry") or pitcher):
                # Did the scripted action that should hide an object hide it?
                hidden = observe(world, cam, rng).occluded[scene.n_env + world.object_index(name)]
                # "ok" only when the skill also did what was asked: an object that rides up in the pitcher
                # with the hand is hidden too.
                verdict = "not hidden" if not hidden else "ok" if res.success else f"hidden, {res.status}"
                out.append((f"hides ({cfg.scenario})", "", verdict))
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=120, help="per test split")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--splits", nargs="+", default=["test-objects", "test-distractors"])
    parser.add_argument("--out", default="", help="folder for skills.md, skills.json and run.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows = [r for split in args.splits for r in run(split, args.episodes, args.seed)]
    seconds = time.perf_counter() - t0
    print(f"{len(rows)} skills in {seconds:.0f} s")
    lines = ["| skill | n | ok | failures |", "|---|---|---|---|"]

    def line(label: str, sel: list) -> None:
        c = collections.Counter(r[2] for r in sel)
        fails = ", ".join(f"{k} {v}" for k, v in c.most_common() if k != "ok")
        lines.append(f"| {label} | {len(sel)} | {c['ok'] / max(1, len(sel)):.2f} | {fails} |")

    line("all skills", [r for r in rows if r[0] in ("push", "pick_and_place", "pick_and_dump")])
    kept_up = (f"tall box stays up ({a})" for a in ("pushed itself", "other actions"))
    for skill in ("push", "pick_and_place", "pick_and_dump", *(f"hides ({s})" for s in HIDING), *kept_up):
        line(skill, [r for r in rows if r[0] == skill])
    for shape in sorted({r[1] for r in rows if r[0] == "pick_and_place"}):
        line(f"pick_and_place {shape}", [r for r in rows if r[0] == "pick_and_place" and r[1] == shape])
    print("\n".join(lines))
    if args.out:
        write_benchmark(args.out, "skills", "\n".join(lines), t0, script="skill_reliability",
                        data=[dict(zip(("skill", "shape", "status"), r, strict=True)) for r in rows])


if __name__ == "__main__":
    main()
