"""``rdmemory demo``: the paper's Fig. 1 situations, end to end in the simulator, on shipped checkpoints.

Each situation is a scripted set-up that hides (or reveals) objects, then a goal that names them, then the
closed loop of :mod:`rdmemory.evaluation.closed_loop` (weights-free tracker, object memory, CEM planner,
execution, replanning):

- ``shelf``: an object is pushed under the shelf, another is pushed as a distractor; goal: place a
  visible object left or right of the hidden one.
- ``container-contact``: an object is put into the pitcher, the pitcher is moved; goal:
  another object in contact with the hidden one (i.e. put it into the container too).
- ``container-dump``: the same set-up; goal: the hidden object in contact with the table (dump it).
- ``behind``: the tall box is pushed aside and an object it hid appears for the first time; goal: that
  object at the table's boundary.

A scene whose set-up does not produce its situation (a missed grasp, an object still visible in a bowl,
no hidden object behind the box) is redrawn with the next seed; the retries are printed and recorded.
Every checkpoint plays the same scenes (same seeds, same set-up), so their runs compare directly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from rdmemory.evaluation.closed_loop import RunConfig, run_episode
from rdmemory.evaluation.goal_choice import SetupFailed, fig1_goal
from rdmemory.evaluation.render import write_run
from rdmemory.models.checkpoint import check_checkpoints, resolve_checkpoint
from rdmemory.planning.rerun_view import require_rerun
from rdmemory.results import write_json
from rdmemory.sim.scenarios import FIG1_SETUPS, fig1_setup

SHIPPED = ("doom=checkpoints/doom", "loom=checkpoints/loom")


@dataclass(frozen=True)
class DemoConfig:
    """What ``rdmemory demo`` does; the CLI flags are these fields."""

    checkpoints: tuple[str, ...] = SHIPPED  # NAME=DIR per model; every model plays the same scenes
    scenarios: tuple[str, ...] = tuple(FIG1_SETUPS)  # which Fig. 1 situations
    seed: int = 0  # the first scene's seed; a scene whose set-up fails is redrawn with the next
    tries: int = 20  # scenes drawn per situation before it is reported as not set up
    # objects, tracker, step budget, horizon, camera and agent of every run (per-run fields are the demo's).
    run: RunConfig = field(default_factory=RunConfig)
    out: str = "out/demo"  # per-run GIF/PNG/JSON, summary.png and demo.json
    # Also write a Rerun recording per run (rdmemory[rerun]): FILE.rrd becomes FILE-<situation>-<model>.rrd
    rerun: str = ""
    # RunConfig fields the demo sets per run: not flags of ``rdmemory demo``.
    PER_RUN: ClassVar[dict[str, tuple[str, ...]]] = {"run": ("scenario", "model", "seed", "distractors", "goal",
                                                             "out", "rerun")}

    def __post_init__(self) -> None:
        if not self.checkpoints:
            raise ValueError("checkpoints: give at least one")
        bad = [s for s in self.scenarios if s not in FIG1_SETUPS]
        if bad or not self.scenarios:
            raise ValueError(f"scenarios: unknown {bad}; use some of {tuple(FIG1_SETUPS)}")
        if self.tries < 1:
            raise ValueError(f"tries must be >= 1, got {self.tries}")
        if self.rerun:
            require_rerun()
        check_checkpoints(self.checkpoints)


def _play(kind: str, cfg: DemoConfig, spec: str, seed: int, strict: bool) -> tuple[dict, list]:
    name, path = resolve_checkpoint(spec)
    rrd = Path(cfg.rerun)
    rc = replace(cfg.run, scenario=FIG1_SETUPS[kind], model=path, seed=seed, distractors=0,
                 out=str(Path(cfg.out) / kind / name),
                 rerun=str(rrd.with_name(f"{rrd.stem}-{kind}-{name}{rrd.suffix}")) if cfg.rerun else "")
    return run_episode(rc, setup=lambda rng, world: fig1_setup(kind, rng, world),
                       choose_goal=lambda w, kf, tracked: fig1_goal(kind, w, kf, tracked), strict_setup=strict)


def run_demo(cfg: DemoConfig, progress: bool = True) -> dict:
    """Every situation for every checkpoint; writes per-run GIF/PNG/JSON, ``summary.png`` and ``demo.json``."""
    say = print if progress else (lambda *a, **k: None)
    out = Path(cfg.out)
    results: dict[str, dict] = {}
    panels: list[tuple[str, list[tuple[str, np.ndarray, str]]]] = []
    t0 = time.perf_counter()
    for kind in cfg.scenarios:
        t_kind = time.perf_counter()
        retries: list[str] = []
        first = None
        for k in range(cfg.tries):
            seed = cfg.seed + k
            try:
                first = _play(kind, cfg, cfg.checkpoints[0], seed, strict=True)
                break
            except SetupFailed as exc:
                retries.append(f"seed {seed}: {exc}")
                say(f"{kind}: seed {seed} redrawn ({exc})")
        if first is None:
            results[kind] = {"error": f"no scene in {cfg.tries} tries gave the situation", "retries": retries}
            say(f"{kind}: skipped, {results[kind]['error']}")
            continue
        runs = {}
        row: list[tuple[str, np.ndarray, str]] = []
        for i, spec in enumerate(cfg.checkpoints):
            name = resolve_checkpoint(spec)[0]
            summary, frames = first if i == 0 else _play(kind, cfg, spec, seed, strict=False)
            write_run(summary, frames, out / kind / name)
            runs[name] = summary
            n_setup = sum(line.startswith("set-up:") for line in summary["log"])
            if i == 0:
                row.append(("after set-up", frames[n_setup][0], summary["goal"]))
            verdict = "reached" if summary["reached"] else "NOT reached"
            row.append((f"{name}: {verdict} in {summary['steps']} step(s)", frames[-1][0], ""))
            say(f"\n== {kind} [{name}], seed {seed} ==")
            say("\n".join(summary["log"]))
            say(f"goal {verdict} after {summary['steps']} step(s)")
        results[kind] = {"seed": seed, "retries": retries, "goal": runs[next(iter(runs))]["goal"],
                         "runs": {n: {"reached": s["reached"], "steps": s["steps"], "literals_held": s["literals_held"],
                                      "log": s["log"], "planning_seconds": s["planning_seconds"]}
                                  for n, s in runs.items()},
                         "seconds": time.perf_counter() - t_kind}
        panels.append((kind, row))
    total = time.perf_counter() - t0
    demo = {"checkpoints": list(cfg.checkpoints), "tracker": cfg.run.tracker, "seconds": total, "scenarios": results}
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "demo.json", demo)
    if panels:
        _summary_png(panels, out / "summary.png")
    say(f"\n{_table(demo)}\n\ndemo took {total:.0f} s; wrote {out}/summary.png, demo.json and a GIF per run "
        f"({out}/SCENARIO/MODEL/run.gif)")
    return demo


def _steps(n: int) -> str:
    return f"{n} step" if n == 1 else f"{n} steps"


def _table(demo: dict) -> str:
    names = [resolve_checkpoint(s)[0] for s in demo["checkpoints"]]
    lines = ["| situation | goal | " + " | ".join(names) + " |", "|---|---|" + "---|" * len(names)]
    for kind, r in demo["scenarios"].items():
        if "error" in r:
            lines.append(f"| {kind} | ({r['error']}) |" + " |" * len(names))
            continue
        cells = [f"{'reached' if r['runs'][n]['reached'] else 'not reached'} ({_steps(r['runs'][n]['steps'])})"
                 for n in names]
        lines.append(f"| {kind} | `{r['goal']}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _summary_png(panels: list[tuple[str, list[tuple[str, np.ndarray, str]]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = max(len(row) for _, row in panels)
    fig, axes = plt.subplots(len(panels), cols, figsize=(3.4 * cols, 3.0 * len(panels)), squeeze=False)
    for r, (kind, row) in enumerate(panels):
        for c in range(cols):
            ax = axes[r, c]
            ax.axis("off")
            if c >= len(row):
                continue
            title, rgb, goal = row[c]
            ax.imshow(rgb)
            ax.set_title(f"{kind}: {title}" if c == 0 else title, fontsize=8)
            if goal:
                ax.text(0.01, -0.04, f"goal: {goal}", transform=ax.transAxes, fontsize=7, va="top")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
