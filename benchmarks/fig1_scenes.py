"""The paper's Fig. 1 situations over many scenes: ``rdmemory demo`` once per scene seed, goals reached per model.

    .venv/bin/python benchmarks/fig1_scenes.py --seed 90000 --scenes 20 [--stride 100] \
        [--checkpoints doom=checkpoints/doom loom=checkpoints/loom] --out DIR

Scene i of a situation is the demo's scene from seed ``seed + i * stride``: the demo redraws a scene whose set-up
fails with the next seed, up to ``--tries`` times, so a stride above the tries keeps the scenes disjoint. Every model
plays the same scenes. Writes ``DIR/seed_S/`` (the demo's own output per seed: GIFs, pictures, ``demo.json``),
``DIR/fig1_scenes.json`` (every run: seed, goal, reached, steps, the last log line), ``DIR/fig1_scenes.md`` (goals
reached / scenes set up per situation and model) and ``DIR/fig1_scenes.png`` (the same as bars). A seed whose demo
output is already there is read, not played again, so a stopped run resumes (with the same checkpoints and
situations, or it stops and says so).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from rdmemory.cli.provenance import write_benchmark
from rdmemory.evaluation.demo import SHIPPED, DemoConfig, run_demo
from rdmemory.models.checkpoint import resolve_checkpoint
from rdmemory.sim.scenarios import FIG1_SETUPS


def scene_results(demo: dict, seed: int) -> list[dict]:
    """One row per (situation, model) of one demo run; a situation not set up in its tries gives none."""
    rows = []
    for kind, r in demo["scenarios"].items():
        if "error" in r:
            rows.append({"situation": kind, "scene_seed": seed, "set_up": False, "error": r["error"]})
            continue
        for name, run in r["runs"].items():
            rows.append({"situation": kind, "scene_seed": seed, "set_up": True, "played_seed": r["seed"],
                         "model": name, "goal": r["goal"], "reached": run["reached"], "steps": run["steps"],
                         "last": run["log"][-1] if run["log"] else ""})
    return rows


def table(rows: list[dict], models: list[str], situations: list[str]) -> str:
    lines = ["| situation | scenes set up | " + " | ".join(models) + " |", "|---|---|" + "---|" * len(models)]
    for kind in situations:
        mine = [r for r in rows if r["situation"] == kind]
        set_up = len({r["scene_seed"] for r in mine if r["set_up"]})
        cells = []
        for m in models:
            runs = [r for r in mine if r.get("model") == m]
            won = sum(r["reached"] for r in runs)
            cells.append(f"{won}/{len(runs)} ({won / len(runs):.2f})" if runs else "-")
        lines.append(f"| {kind} | {set_up} of {len({r['scene_seed'] for r in mine})} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(rows: list[dict], models: list[str], situations: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(situations), 3.2))
    width = 0.8 / len(models)
    for k, m in enumerate(models):
        share = []
        for kind in situations:
            runs = [r for r in rows if r["situation"] == kind and r.get("model") == m]
            share.append(sum(r["reached"] for r in runs) / len(runs) if runs else 0.0)
        ax.bar(np.arange(len(situations)) + k * width, share, width, label=m)
    ax.axhline(0.95, color="grey", lw=0.8, ls="--", label="target 0.95")
    ax.set_xticks(np.arange(len(situations)) + width * (len(models) - 1) / 2, situations)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("goals reached / scenes")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", nargs="+", default=list(SHIPPED), help="NAME=DIR per model")
    parser.add_argument("--seed", type=int, required=True, help="scene 0's seed")
    parser.add_argument("--scenes", type=int, default=20, help="scenes per situation")
    parser.add_argument("--stride", type=int, default=100, help="seed step from one scene to the next")
    parser.add_argument("--tries", type=int, default=20, help="the demo's redraws of a scene whose set-up fails")
    parser.add_argument("--scenarios", nargs="+", default=list(FIG1_SETUPS), choices=list(FIG1_SETUPS))
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    if args.scenes < 1:
        parser.error(f"--scenes must be >= 1, got {args.scenes}")
    if args.stride <= args.tries:
        parser.error(f"--stride ({args.stride}) must exceed --tries ({args.tries}): scenes would share seeds")
    # Checked before any scene is played: a bad checkpoint fails here, not after minutes of simulation.
    try:
        base = DemoConfig(checkpoints=tuple(args.checkpoints), scenarios=tuple(args.scenarios), tries=args.tries)
    except ValueError as exc:
        parser.error(str(exc))
    models = [resolve_checkpoint(s)[0] for s in args.checkpoints]
    if len(set(models)) < len(models):
        parser.error(f"--checkpoints: a model name is given twice ({models}); each NAME=DIR needs its own NAME")
    out = Path(args.out)
    t0 = time.perf_counter()
    rows: list[dict] = []
    for i in range(args.scenes):
        seed = args.seed + i * args.stride
        run_dir = out / f"seed_{seed}"
        done = run_dir / "demo.json"
        if done.exists():
            demo = json.loads(done.read_text())
            played = (demo["checkpoints"], sorted(demo["scenarios"]))
            if played != (list(args.checkpoints), sorted(args.scenarios)):
                raise SystemExit(f"{done}: played with checkpoints {played[0]} and situations {played[1]}, not "
                                 f"{args.checkpoints} and {sorted(args.scenarios)}; use another --out")
            print(f"seed {seed}: read from {done}", file=sys.stderr)
        else:
            demo = run_demo(replace(base, seed=seed, out=str(run_dir)), progress=False)
        rows += scene_results(demo, seed)
        won = sum(r.get("reached", False) for r in rows)
        print(f"scene {i + 1}/{args.scenes} (seed {seed}): {won} goals reached so far", file=sys.stderr, flush=True)
    md = table(rows, models, args.scenarios)
    write_benchmark(out, "fig1_scenes", md, t0, data={"checkpoints": args.checkpoints, "rows": rows})
    plot(rows, models, args.scenarios, out / "fig1_scenes.png")
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
