"""The ``rdmemory`` command. Subcommands are parsed from the library's config dataclasses."""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from rdmemory.cli.args import add_dataclass_args, apply_config, from_args
from rdmemory.cli.provenance import provenance, write_provenance
from rdmemory.data.schema import DatasetError


def cmd_train(args: argparse.Namespace) -> int:
    from rdmemory.training.train import TrainConfig, held_out, train

    cfg = from_args(TrainConfig, args)
    record = train(cfg)
    if os.environ.get("RANK", "0") != "0":
        return 0  # under torchrun only rank 0 reports
    last = record["epochs"][-1] if record["epochs"] else {}
    val = held_out(last.get("val_loss", math.nan), bool(record.get("val_episodes", 1)))
    print(f"trained {cfg.model} to epoch {record.get('next_epoch')} ({val}) -> {cfg.out}/best, {cfg.out}/last")
    return 0


def cmd_refit(args: argparse.Namespace) -> int:
    from rdmemory.training.refit import RefitConfig, refit
    from rdmemory.training.train import held_out

    cfg = from_args(RefitConfig, args)
    record = refit(cfg)
    what = {"relations": ("D_r", "relation loss"), "dynamics": ("delta_l", "rollout loss L_ls + L_d"),
            "both": ("D_r and delta_l", "relation loss + L_ls + L_d")}[cfg.parts]
    val = held_out(record.get("best_val", math.nan), bool(record.get("val_episodes", 1)))
    print(f"refitted {what[0]} of {record['refit_of']} to epoch {record.get('next_epoch')} ({what[1]}: {val}) -> "
          f"{cfg.out}/best, {cfg.out}/last")
    return 0


def cmd_eval_relations(args: argparse.Namespace) -> int:
    from rdmemory.evaluation.relations import EvalRelationsConfig, evaluate_relations

    cfg = from_args(EvalRelationsConfig, args)
    evaluate_relations(cfg)
    print(f"wrote {cfg.out}/relations.md, relations.json, relations.png")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from rdmemory.data.generate import GenerateConfig, generate
    from rdmemory.data.storage import episode_path

    cfg = from_args(GenerateConfig, args)
    done = sum(episode_path(cfg.out, i).exists() for i in range(cfg.episodes))
    bar = tqdm(total=cfg.episodes, initial=done, desc=f"generate {cfg.split}", unit="ep")
    skills = [0]

    def progress(summary: dict) -> None:
        skills[0] += summary["skills"]
        bar.update(1)
        bar.set_postfix(skills=skills[0])

    totals = generate(cfg, progress=progress)
    bar.close()
    rate = totals["skills"] / totals["seconds"] if totals["seconds"] > 0 else float("nan")
    print(
        f"wrote {totals['episodes']} episodes ({totals['skipped']} already there), "
        f"{totals['skills']} skill executions ({totals['succeeded']} succeeded) in "
        f"{totals['seconds']:.1f} s = {rate:.2f} skills/s -> {cfg.out}"
    )
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from rdmemory.data.show import ShowConfig, show_episode
    from rdmemory.data.storage import episode_path, read_episode

    cfg = from_args(ShowConfig, args)
    path = episode_path(cfg.dir, cfg.episode)
    if not Path(cfg.dir).is_dir():
        raise ValueError(f"{cfg.dir}: no such dataset directory")
    if not path.exists():
        raise ValueError(f"{cfg.dir}: has no episode {cfg.episode} ({path.name} missing)")
    try:
        out = show_episode(read_episode(path), cfg.out)
    except ValueError as exc:
        raise ValueError(f"{path}: field 'scene_json' does not describe a scene: {exc}") from None
    print(f"wrote {out}")
    return 0


def cmd_eval_tracking(args: argparse.Namespace) -> int:
    from rdmemory.evaluation.tracking import EvalTrackingConfig, evaluate_tracking

    cfg = from_args(EvalTrackingConfig, args)
    for split, r in evaluate_tracking(cfg).items():
        print(f"{split}: IDF1 {r['idf1']:.3f}, {r['id_switches']} ID switches, re-id {r['reid_accuracy']:.3f} "
              f"({r['reid_events']} events), {r['false_new_ids']} false new IDs, "
              f"{r['ms_per_frame_median']:.0f} ms/frame")
    print(f"wrote {cfg.out}/tracking.md, tracking.json and pictures")
    return 0


def cmd_eval_planning(args: argparse.Namespace) -> int:
    from rdmemory.evaluation.planning import EvalPlanningConfig, evaluate_planning, markdown

    cfg = from_args(EvalPlanningConfig, args)
    print(markdown(evaluate_planning(cfg)))
    print(f"wrote {cfg.out}/planning.md, planning.json, planning.png")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from rdmemory.evaluation.closed_loop import RunConfig, run
    from rdmemory.evaluation.goal_choice import NoGoal

    cfg = from_args(RunConfig, args)
    try:
        summary = run(cfg)
    except NoGoal as exc:  # the scene's set-up gave nothing to ask about: another scene may (the demo redraws)
        raise NoGoal(f"{exc}; --seed {cfg.seed} drew this scene, another --seed draws another") from exc
    print(f"wrote {cfg.out}/run.gif, run.png, run.json")
    return 0 if summary["reached"] else 1


def cmd_demo(args: argparse.Namespace) -> int:
    from rdmemory.evaluation.demo import DemoConfig, run_demo

    demo = run_demo(from_args(DemoConfig, args))
    return 0 if all("runs" in r for r in demo["scenarios"].values()) else 1


def cmd_export(args: argparse.Namespace) -> int:
    from rdmemory.models.checkpoint import ExportConfig, export_checkpoint

    cfg = from_args(ExportConfig, args)
    out = export_checkpoint(cfg.source, cfg.out, half=cfg.half)
    size = (out / "model.safetensors").stat().st_size / 2**20
    print(f"exported {cfg.source} -> {out} ({size:.1f} MiB, {'float16' if cfg.half else 'float32'})")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from rdmemory.planning.replay import ReplayConfig, replay

    replay(from_args(ReplayConfig, args))
    return 0


def cmd_sample_sequence(args: argparse.Namespace) -> int:
    from rdmemory.data.recorded import SampleSequenceConfig, render_sample

    cfg = from_args(SampleSequenceConfig, args)
    if cfg.format == "folder":
        out = render_sample(cfg.out, seed=cfg.seed)
    else:
        import tempfile

        from rdmemory.data.rosbag import write_bag

        with tempfile.TemporaryDirectory() as tmp:
            out = write_bag(render_sample(Path(tmp) / "seq", seed=cfg.seed), cfg.out, storage=cfg.format)
        print(f"wrote a ROS 2 bag ({cfg.format}) with actions.json to {out}")
        return 0
    print(f"wrote a recorded sequence (camera.json, color/, depth/, actions.json) to {out}")
    return 0


def cmd_relabel(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from rdmemory.data.relabel import RelabelConfig, relabel

    cfg = from_args(RelabelConfig, args)
    bar = tqdm(desc=f"relabel {cfg.dir}", unit="ep")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(1)

    out = relabel(cfg.dir, progress)
    bar.close()
    print(f"relabelled {out['episodes']} episodes in {cfg.dir}; {out['relation_labels_changed']} relation labels "
          "changed")
    return 0


def cmd_rerender(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from rdmemory.data.relabel import RerenderConfig, rerender

    cfg = from_args(RerenderConfig, args)
    bar = tqdm(desc=f"rerender {cfg.src} -> {cfg.out}", unit="ep")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    out = rerender(cfg.src, cfg.out, cfg.workers, progress, cfg.camera)
    bar.close()
    share = out["occluded_flags_changed"] / max(out["segment_frames"], 1)
    print(f"re-rendered {out['episodes']} episodes into {cfg.out} ({out['skipped']} already there); the occluded "
          f"flag changed on {out['occluded_flags_changed']} of {out['segment_frames']} segment-frames ({share:.1%})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from rdmemory.data.generate import GenerateConfig
    from rdmemory.data.recorded import SampleSequenceConfig
    from rdmemory.data.relabel import RelabelConfig, RerenderConfig
    from rdmemory.data.show import ShowConfig
    from rdmemory.evaluation.closed_loop import RunConfig
    from rdmemory.evaluation.demo import DemoConfig
    from rdmemory.evaluation.planning import EvalPlanningConfig
    from rdmemory.evaluation.relations import EvalRelationsConfig
    from rdmemory.evaluation.tracking import EvalTrackingConfig
    from rdmemory.models.checkpoint import ExportConfig
    from rdmemory.planning.replay import ReplayConfig
    from rdmemory.training.refit import RefitConfig
    from rdmemory.training.train import TrainConfig

    parser = argparse.ArgumentParser(prog="rdmemory", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    ev = sub.add_parser("eval", help="evaluate checkpoints and the tracker")
    ev_sub = ev.add_subparsers(dest="what", required=True)
    commands = [
        (sub, "demo", DemoConfig, cmd_demo, "the paper's Fig. 1 situations on the shipped checkpoints"),
        (sub, "generate", GenerateConfig, cmd_generate, "generate a dataset split (resumable)"),
        (sub, "show", ShowConfig, cmd_show, "draw one episode to a PNG"),
        (sub, "relabel", RelabelConfig, cmd_relabel, "recompute boxes, poses and relations of a dataset from its "
         "stored states"),
        (sub, "rerender", RerenderConfig, cmd_rerender, "render a dataset's key frames again from its stored "
         "states into a new directory (resumable)"),
        (sub, "train", TrainConfig, cmd_train, "train a relational dynamics model (doom, loom, baseline, nomemory)"),
        (sub, "refit", RefitConfig, cmd_refit, "retrain D_r (--parts dynamics: delta_l; both: the two) on a "
         "trained model's frozen states (not in the paper)"),
        (sub, "export", ExportConfig, cmd_export, "copy a checkpoint's weights and config alone (float16 by default)"),
        (sub, "run", RunConfig, cmd_run, "closed loop in the simulator: track, remember, plan, execute"),
        (sub, "replay", ReplayConfig, cmd_replay, "track, remember and plan on a recorded RGB-D sequence"),
        (sub, "sample-sequence", SampleSequenceConfig, cmd_sample_sequence, "render a short sequence in the "
         "recorded RGB-D format"),
        (ev_sub, "relations", EvalRelationsConfig, cmd_eval_relations, "relation F1 as the paper's Table I"),
        (ev_sub, "tracking", EvalTrackingConfig, cmd_eval_tracking, "tracking metrics against the simulator"),
        (ev_sub, "planning", EvalPlanningConfig, cmd_eval_planning, "closed-loop planning success"),
    ]
    for parent, name, cfg_cls, func, help_text in commands:
        p = parent.add_parser(name, help=help_text, description=f"{help_text}.")
        add_dataclass_args(p, cfg_cls)
        p.add_argument("--config", metavar="FILE.toml", default="",
                       help="read flag values from a TOML file of `flag_name = value` lines; flags given on the "
                       "command line override them (presets: configs/)")
        p.set_defaults(func=func, subparser=p, config_cls=cfg_cls)
    return parser


def check_out_dir(out: str | None) -> None:
    """Fail before any work where OUT cannot be a folder this process writes into."""
    if not out:
        return
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {out}: is a file, not a folder")
    parent = next((p for p in (path, *path.parents) if p.exists()), Path("."))
    if not parent.is_dir():
        raise ValueError(f"--out {out}: {parent} is a file, so no folder can be made there")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"--out {out}: {parent} is not writable")


# Commands whose OUT folder holds a result: they record how it was made in OUT/run.json.
RECORDED = {"demo", "run", "replay", "eval"}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.config:  # the file's values become the defaults, and the command line is read again over them
            apply_config(args.subparser, args.config)
            args = parser.parse_args(argv)
        if args.command not in ("show",):  # show's --out is a file; every other OUT is a folder
            check_out_dir(getattr(args, "out", None))
        # The record's commit and uncommitted state are the code that starts running: a commit made while a long
        # evaluation runs is not what it ran.
        started = provenance(argv, 0.0) if args.command in RECORDED else None
        t0 = time.perf_counter()
        code = args.func(args)
    except (ValueError, KeyError, DatasetError, FloatingPointError, OSError) as exc:  # GoalError, CheckpointError
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc  # KeyError's str() quotes it
        print(f"{args.subparser.prog}: error: {message}", file=sys.stderr)  # as argparse's: "rdmemory eval planning"
        return 2
    except KeyboardInterrupt:
        print(f"{args.subparser.prog}: interrupted; what was written is kept, and generate, train and rerender "
              "resume when run again", file=sys.stderr)
        return 130
    out = getattr(args, "out", None)
    if started and out and Path(out).is_dir() and os.environ.get("RANK", "0") == "0":
        record = {**started, "seconds": round(time.perf_counter() - t0, 1)}
        if getattr(args, "checkpoints", None):  # which folder each NAME=DIR read: a run directory means its best/
            from rdmemory.models.checkpoint import resolve_checkpoint

            record["checkpoints"] = dict(resolve_checkpoint(c) for c in args.checkpoints)
        write_provenance(out, record)
    return code

if __name__ == "__main__":
    sys.exit(main())
