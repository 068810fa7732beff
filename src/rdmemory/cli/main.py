"""The ``rdmemory`` command. Subcommands are parsed from the library's config dataclasses."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from rdmemory.data.generate import GenerateConfig
from rdmemory.data.schema import DatasetError


def _add_dataclass_args(parser: argparse.ArgumentParser, cls: type) -> None:
    for f in dataclasses.fields(cls):
        default = f.default
        flag = f"--{f.name.replace('_', '-')}"
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=default, dest=f.name)
        elif isinstance(default, tuple):
            kind = type(default[0]) if default else str
            parser.add_argument(flag, type=kind, nargs="+", default=default, dest=f.name,
                                help=f"(default: {' '.join(map(str, default))})")
        else:
            kind = type(default) if default is not dataclasses.MISSING else str
            parser.add_argument(flag, type=kind, default=default, dest=f.name, help=f"(default: {default})")


def _from_args(cls: type, args: argparse.Namespace):
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def cmd_train(args: argparse.Namespace) -> int:
    from rdmemory.training.train import TrainConfig, train

    cfg = _from_args(TrainConfig, args)
    record = train(cfg)
    if os.environ.get("RANK", "0") != "0":
        return 0  # under torchrun only rank 0 reports
    last = record["epochs"][-1] if record["epochs"] else {}
    val = last.get("val_loss", float("nan"))
    print(f"trained {cfg.model} to epoch {record.get('next_epoch')} (val loss {val:.4f}) -> {cfg.out}/best, "
          f"{cfg.out}/last")
    return 0


def cmd_eval_relations(args: argparse.Namespace) -> int:
    from rdmemory.evaluation.relations import EvalRelationsConfig, evaluate_relations

    cfg = _from_args(EvalRelationsConfig, args)
    evaluate_relations(cfg)
    print(f"wrote {cfg.out}/relations.md, relations.json, relations.png")
    return 0


def cmd_generate(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from rdmemory.data.generate import generate
    from rdmemory.data.storage import episode_path

    cfg = _from_args(GenerateConfig, args)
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
    from rdmemory.data.show import show_episode
    from rdmemory.data.storage import episode_path, read_episode

    path = episode_path(args.dir, args.episode)
    if not Path(args.dir).is_dir():
        raise ValueError(f"{args.dir}: no such dataset directory")
    if not path.exists():
        raise ValueError(f"{args.dir}: has no episode {args.episode} ({path.name} missing)")
    out = show_episode(read_episode(path), args.out)
    print(f"wrote {out}")
    return 0


def cmd_eval_tracking(args: argparse.Namespace) -> int:
    from rdmemory.evaluation.tracking import EvalTrackingConfig, evaluate_tracking

    cfg = _from_args(EvalTrackingConfig, args)
    for split, r in evaluate_tracking(cfg).items():
        print(f"{split}: IDF1 {r['idf1']:.3f}, {r['id_switches']} ID switches, re-id {r['reid_accuracy']:.3f} "
              f"({r['reid_events']} events), {r['false_new_ids']} false new IDs, "
              f"{r['ms_per_frame_median']:.0f} ms/frame")
    print(f"wrote {cfg.out}/tracking.md, tracking.json and pictures")
    return 0


def cmd_eval_planning(args: argparse.Namespace) -> int:
    from rdmemory.evaluation.planning import EvalPlanningConfig, evaluate_planning, markdown

    cfg = _from_args(EvalPlanningConfig, args)
    print(markdown(evaluate_planning(cfg)))
    print(f"wrote {cfg.out}/planning.md, planning.json, planning.png")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from rdmemory.planning.closed_loop import RunConfig, run

    cfg = _from_args(RunConfig, args)
    summary = run(cfg)
    print(f"wrote {cfg.out}/run.gif, run.png, run.json")
    return 0 if summary["reached"] else 1


def cmd_demo(args: argparse.Namespace) -> int:
    from rdmemory.planning.demo import DemoConfig, run_demo

    demo = run_demo(_from_args(DemoConfig, args))
    return 0 if all("runs" in r for r in demo["scenarios"].values()) else 1


def cmd_export(args: argparse.Namespace) -> int:
    from rdmemory.models.checkpoint import export_checkpoint

    out = export_checkpoint(args.source, args.out, half=args.half)
    size = (out / "model.safetensors").stat().st_size / 2**20
    print(f"exported {args.source} -> {out} ({size:.1f} MiB, {'float16' if args.half else 'float32'})")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from rdmemory.planning.replay import ReplayConfig, replay

    replay(_from_args(ReplayConfig, args))
    return 0


def cmd_sample_sequence(args: argparse.Namespace) -> int:
    from rdmemory.data.recorded import render_sample

    out = render_sample(args.out, seed=args.seed)
    print(f"wrote a recorded sequence (camera.json, color/, depth/, actions.json) to {out}")
    return 0


def cmd_relabel(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from rdmemory.data.relabel import relabel

    bar = tqdm(desc=f"relabel {args.dir}", unit="ep")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.update(1)

    out = relabel(args.dir, progress)
    bar.close()
    print(f"relabelled {out['episodes']} episodes in {args.dir}; {out['relation_labels_changed']} relation labels "
          "changed")
    return 0


def cmd_rerender(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from rdmemory.data.relabel import rerender

    bar = tqdm(desc=f"rerender {args.src} -> {args.out}", unit="ep")

    def progress(done: int, total: int) -> None:
        bar.total = total
        bar.n = done
        bar.refresh()

    out = rerender(args.src, args.out, args.workers, progress)
    bar.close()
    share = out["occluded_flags_changed"] / max(out["segment_frames"], 1)
    print(f"re-rendered {out['episodes']} episodes into {args.out} ({out['skipped']} already there); the occluded "
          f"flag changed on {out['occluded_flags_changed']} of {out['segment_frames']} segment-frames ({share:.1%})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rdmemory", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="generate a dataset split")
    _add_dataclass_args(gen, GenerateConfig)
    gen.set_defaults(func=cmd_generate)
    show = sub.add_parser("show", help="draw one episode to a PNG")
    show.add_argument("dir", help="dataset directory")
    show.add_argument("--episode", type=int, default=0)
    show.add_argument("--out", default="episode.png")
    show.set_defaults(func=cmd_show)
    rl = sub.add_parser("relabel", help="recompute boxes, poses and relations of a dataset from its stored states")
    rl.add_argument("dir", help="dataset directory")
    rl.set_defaults(func=cmd_relabel)
    rr = sub.add_parser("rerender", help="render a dataset's key frames again from its stored states into a new "
                        "directory (resumable)")
    rr.add_argument("src", help="dataset directory to read")
    rr.add_argument("out", help="directory to write the re-rendered episodes into")
    rr.add_argument("--workers", type=int, default=1)
    rr.set_defaults(func=cmd_rerender)
    ex = sub.add_parser("export", help="copy a checkpoint's weights and config alone (float16 by default)")
    ex.add_argument("source", help="run or checkpoint directory")
    ex.add_argument("out", help="directory to write model.safetensors and model.json into")
    ex.add_argument("--half", action=argparse.BooleanOptionalAction, default=True)
    ex.set_defaults(func=cmd_export)
    smp = sub.add_parser("sample-sequence", help="render a short sequence in the recorded RGB-D format")
    smp.add_argument("out", help="directory to write the sequence into")
    smp.add_argument("--seed", type=int, default=4)
    smp.set_defaults(func=cmd_sample_sequence)
    from rdmemory.evaluation.planning import EvalPlanningConfig
    from rdmemory.evaluation.relations import EvalRelationsConfig
    from rdmemory.evaluation.tracking import EvalTrackingConfig
    from rdmemory.planning.closed_loop import RunConfig
    from rdmemory.planning.demo import DemoConfig
    from rdmemory.planning.replay import ReplayConfig
    from rdmemory.training.train import TrainConfig

    ev = sub.add_parser("eval", help="evaluate checkpoints and the tracker")
    ev_sub = ev.add_subparsers(dest="what", required=True)
    commands = [
        (sub, "train", TrainConfig, cmd_train, "train a relational dynamics model (doom, loom, baseline, nomemory)"),
        (sub, "demo", DemoConfig, cmd_demo, "the paper's Fig. 1 situations on the shipped checkpoints"),
        (sub, "run", RunConfig, cmd_run, "closed loop in the simulator: track, remember, plan, execute"),
        (sub, "replay", ReplayConfig, cmd_replay, "track, remember and plan on a recorded RGB-D sequence"),
        (ev_sub, "relations", EvalRelationsConfig, cmd_eval_relations, "relation F1 as the paper's Table I"),
        (ev_sub, "tracking", EvalTrackingConfig, cmd_eval_tracking, "tracking metrics against the simulator"),
        (ev_sub, "planning", EvalPlanningConfig, cmd_eval_planning, "closed-loop planning success"),
    ]
    for parent, name, cfg_cls, func, help_text in commands:
        p = parent.add_parser(name, help=help_text)
        _add_dataclass_args(p, cfg_cls)
        p.set_defaults(func=func)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, KeyError, DatasetError, FloatingPointError) as exc:  # GoalError, CheckpointError too
        print(f"rdmemory {args.command}: error: {exc}", file=sys.stderr)
        return 2

if __name__ == "__main__":
    sys.exit(main())
