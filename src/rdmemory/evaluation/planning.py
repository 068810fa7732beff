"""Planning success (the paper's planning figure): closed-loop runs on seeded scenes, success rate by number
of objects (4..7, no distractors) and by distractor actions (1..3, 4-5 objects), per checkpoint.

Each trial is one ``rdmemory run`` episode (occlusion set-up, then plan-execute-replan with the goal about
the hidden object) judged by the simulator's true relations. Trials use the same seeds for every
checkpoint, so the models face the same scenes. Scenes are built as the test splits' are: test shapes, the
novel camera; a container scene always holds the pitcher (the bowl hides nothing).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

from rdmemory.evaluation.closed_loop import RunConfig
from rdmemory.results import write_json

OCCLUSION_SCENARIOS = ("shelf", "container", "behind")
# Which panel of the paper's figure a split stands for: test-objects varies the number of objects, with no
# distractor actions; test-distractors varies the distractor actions.
SPLITS = ("both", "test-objects", "test-distractors")


@dataclass(frozen=True)
class EvalPlanningConfig:
    """What ``rdmemory eval planning`` does; the CLI flags are these fields."""

    # NAME=DIR per model; every model plays the same scenes.
    checkpoints: tuple[str, ...] = ("doom=checkpoints/doom", "loom=checkpoints/loom")
    trials: int = 5  # trials per cell and model; scenarios cycle shelf, container, behind
    seed: int = 1000  # trial k of cell c plays seed + 1000 c + k
    split: str = "both"  # both panels, or only test-objects (objects 4-7) or test-distractors (actions 1-3)
    # Goal classes (goal_choice.GOAL_CLASSES): beside-hidden, contact-contained, dump, inside, shelf-board,
    # reveal-boundary, conjunction; with more than one, each model's rows are named CLASS/MODEL
    classes: tuple[str, ...] = ("beside-hidden",)
    # tracker, step budget, horizon, camera and agent of every trial (per-trial fields are the evaluation's).
    run: RunConfig = field(default_factory=RunConfig)
    # reveal-boundary's step budget: objects x this + 1 (at least run.max_steps). One push per object is not enough:
    # most of the objects of a behind scene need two pushes of the planner's 0.20 m to reach the band, and a
    # placement cannot reach it (the workspace ends 0.15 m inside the table's sides; BENCHMARKS.md)
    boundary_steps: int = 2
    out: str = "out/planning"  # planning.md, planning.json (every trial), planning.png, runs/
    # RunConfig fields each trial sets: not flags of ``rdmemory eval planning``.
    PER_RUN: ClassVar[dict[str, tuple[str, ...]]] = {"run": ("scenario", "model", "seed", "objects", "distractors",
                                                             "goal", "out")}

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {self.split!r}")
        if self.trials < 1:
            raise ValueError(f"trials must be >= 1, got {self.trials}")
        if self.boundary_steps < 1:
            raise ValueError(f"boundary_steps must be >= 1, got {self.boundary_steps}")
        if not self.checkpoints:
            raise ValueError("checkpoints: give at least one")
        from rdmemory.evaluation.goal_choice import GOAL_CLASSES
        from rdmemory.models.checkpoint import check_checkpoints

        check_checkpoints(self.checkpoints)  # before any trial's scene is built or the output folder made

        bad = [c for c in self.classes if c not in GOAL_CLASSES]
        if bad or not self.classes:
            raise ValueError(f"classes: unknown {bad}; use some of {tuple(GOAL_CLASSES)}")


def step_budget(cfg: EvalPlanningConfig, kind: str, objects: int) -> int:
    """The executed steps a trial of goal class ``kind`` with ``objects`` objects may take: ``cfg.run.max_steps``,
    and for reveal-boundary (a literal per object but the tall box; ``objects`` counts as the paper counts, the
    table and the box included) at least ``objects x cfg.boundary_steps + 1``."""
    if kind == "reveal-boundary":
        return max(cfg.run.max_steps, objects * cfg.boundary_steps + 1)
    return cfg.run.max_steps


def cells(split: str = "both") -> list[tuple[str, int, int, int]]:
    """(cell name, objects, distractors, cell index) for the paper's two panels, or the one of ``split``.

    The cell index fixes the trials' seeds, so a split's cells get the same scenes as in the full run.
    """
    out = [(f"objects={k}", k, 0, i) for i, k in enumerate((4, 5, 6, 7))] if split != "test-distractors" else []
    if split != "test-objects":
        out += [(f"distractors={d}", 5, d, 4 + i) for i, d in enumerate((1, 2, 3))]
    return out


def summarise_trials(trials: list[dict]) -> dict[str, dict]:
    """trials: dicts with "model", "cell", "reached" and, where recorded, "literals_held" (one bool per literal
    at the end) -> {model: {cell: {"success", "reached", "trials", "skipped", "literals_held", "literals"}}}.

    A trial whose set-up left no goal to pose (an "error" key: e.g. fewer than two known objects) is
    skipped, not failed: the planner never ran. The literal counts show how far the failed trials of a
    many-literal goal (``boundary(*, table)``) got.
    """
    table: dict[str, dict] = {}
    for t in trials:
        cell = table.setdefault(t["model"], {}).setdefault(t["cell"], {"reached": 0, "trials": 0, "skipped": 0,
                                                                      "literals_held": 0, "literals": 0})
        if "error" in t:
            cell["skipped"] += 1
            continue
        cell["reached"] += int(t["reached"])
        cell["trials"] += 1
        cell["literals_held"] += sum(t.get("literals_held", []))
        cell["literals"] += len(t.get("literals_held", []))
    for by_cell in table.values():
        for c in by_cell.values():
            c["success"] = c["reached"] / c["trials"] if c["trials"] else float("nan")
    return table


def markdown(table: dict[str, dict]) -> str:
    """Goals reached of trials per model and cell, and the literals that held at the end over all cells."""
    names = [c[0] for c in cells()]
    lines = ["| model | " + " | ".join(names) + " | literals held |", "|---|" + "---|" * (len(names) + 1)]
    for model, by_cell in table.items():
        row = [_cell(by_cell[n]) if n in by_cell else "-" for n in names]
        held, total = (sum(c.get(k, 0) for c in by_cell.values()) for k in ("literals_held", "literals"))
        lines.append(f"| {model} | " + " | ".join(row) + f" | {f'{held}/{total}' if total else '-'} |")
    return "\n".join(lines) + "\n"


def _cell(c: dict) -> str:
    return f"{c['reached']}/{c['trials']}" + (f" ({c['skipped']} skipped)" if c.get("skipped") else "")


def class_setup(kind: str, distractors: int):
    """The set-up of goal class ``kind`` (``GOAL_CLASSES``): its Fig. 1 set-up, if any, then ``distractors``
    random actions on objects the set-up left alone, clear of the container or box and of what it acted on;
    None for the classes whose set-up is their scenario's own."""
    from rdmemory.evaluation.goal_choice import GOAL_CLASSES
    from rdmemory.sim.scenarios import fig1_setup, random_action

    scenario, fig1 = GOAL_CLASSES[kind]
    if scenario is None:
        return None

    def setup(rng, world):
        names = [o.name for o in world.scene.objects]
        acted = {names[0]} if scenario in ("container", "behind") else set()
        for action in fig1_setup(fig1, rng, world) if fig1 else ():
            acted.add(action[1])
            yield action
        others = [n for n in names if n not in acted]
        for _ in range(distractors if others else 0):
            yield random_action(rng, world, others, spare=tuple(acted))

    return setup


def evaluate_planning(cfg: EvalPlanningConfig, progress: bool = True) -> dict[str, dict]:
    """Run all trials; write ``planning.md``, ``planning.json`` (every trial) and ``planning.png``."""
    from tqdm import tqdm

    from rdmemory.evaluation.closed_loop import run_episode
    from rdmemory.evaluation.goal_choice import GOAL_CLASSES, NoGoal, SetupFailed, class_goal
    from rdmemory.evaluation.render import write_run
    from rdmemory.models.checkpoint import resolve_checkpoint

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    trials = []
    jobs = [(kind, spec, cell, k) for kind in cfg.classes for spec in cfg.checkpoints for cell in cells(cfg.split)
            for k in range(cfg.trials)]
    for kind, spec, (name, n_obj, n_dis, ci), k in tqdm(jobs, desc="planning trials", disable=not progress):
        model_name, path = resolve_checkpoint(spec)
        label = model_name if len(cfg.classes) == 1 else f"{kind}/{model_name}"
        seed = cfg.seed + 1000 * ci + k
        scenario = GOAL_CLASSES[kind][0] or OCCLUSION_SCENARIOS[k % len(OCCLUSION_SCENARIOS)]
        steps = step_budget(cfg, kind, n_obj)
        rc = replace(cfg.run, scenario=scenario, model=path, seed=seed, objects=n_obj, distractors=n_dis,
                     max_steps=steps, out=str(out / "runs" / f"{label.replace('/', '_')}_{name}_{k}"))
        record = {"model": label, "class": kind, "cell": name, "seed": seed, "scenario": scenario}
        try:
            # A Fig. 1 set-up that did not happen (a missed grasp) is skipped, not planned from.
            s, frames = run_episode(rc, setup=class_setup(kind, n_dis), strict_setup=GOAL_CLASSES[kind][1] is not None,
                                    choose_goal=lambda w, kf, tracked, kind=kind: class_goal(kind, w, kf, tracked))
            write_run(s, frames, Path(rc.out))
            trials.append(record | {"reached": s["reached"], "steps": s["steps"], "goal": s["goal"],
                                    "literals_held": s["literals_held"], "planning_seconds": s["planning_seconds"]}
                          | ({"failure": s["failure"]} if "failure" in s else {}))
        except (NoGoal, SetupFailed) as exc:  # the set-up left no goal to pose: skipped
            trials.append(record | {"reached": False, "steps": 0, "error": str(exc), "planning_seconds": []})
    table = summarise_trials(trials)
    (out / "planning.md").write_text(markdown(table))
    write_json(out / "planning.json", {"table": table, "trials": trials})
    _plot(table, out / "planning.png")
    return table


def _plot(table: dict[str, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    for model, by_cell in table.items():
        xs = [k for k in (4, 5, 6, 7) if f"objects={k}" in by_cell]
        axes[0].plot(xs, [by_cell[f"objects={k}"]["success"] for k in xs], marker="o", label=model)
        ds = [d for d in (1, 2, 3) if f"distractors={d}" in by_cell]
        axes[1].plot(ds, [by_cell[f"distractors={d}"]["success"] for d in ds], marker="o", label=model)
    axes[0].set(xlabel="number of objects", ylabel="planning success", ylim=(-0.05, 1.05), xticks=[4, 5, 6, 7])
    axes[1].set(xlabel="distractor actions", xticks=[1, 2, 3])
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[1].legend(loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
