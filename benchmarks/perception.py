"""Where a model's relation errors come from: perceiving the current frame, or predicting the next one.

    .venv/bin/python benchmarks/perception.py NAME=RUN_DIR ... --data data/tune-objects [--episodes 60]
        [--tracker oracle|geometric] [--out DIR]

On each episode's segments (the simulator's, ``--tracker oracle``, as ``rdmemory eval relations`` by default, or the
geometric tracker's), per model:
- relation F1 of D_r on the *after-action* prediction (what ``eval relations`` scores), on the *current* state
  (the memory-augmented state of the frame itself: perception alone), and on the current state's pairs of two
  segments visible now; the after-action F1 also apart for the pairs of the acted-on segment (those of actions
  whose skill succeeded and of those that failed, which the model cannot tell beforehand) and the others;
- "persistence": the labels of the frame before, as a prediction (how much the actions change);
- the error of D_p's decoded position on visible movable segments, and of the centre of the visible cloud's own
  box, per world axis (cm): what E_p keeps of where a segment is, against what its cloud holds; and of D_p's
  predicted displacement of the acted-on segment, D_p(x'_t) - D_p(x_{t-1}), against the true one (all actions,
  and those whose skill succeeded).
With ``--out``: ``perception.md``, ``perception.json`` and ``run.json``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.evaluation.relations import Counts, tracked_samples
from rdmemory.models.checkpoint import CONFIG, load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import rollout_sequence
from rdmemory.sim.assets import OCCLUDERS
from rdmemory.training.dataset import SequenceDataset, SequenceSample, collate, load_samples
from rdmemory.vocabulary import RELATIONS, Skill

# Rows of the acted-on displacement table: pushes apart for the tall box where the episodes' scenes are read.
ACTED_KINDS = ("push", "push (tall box)", "push (other objects)", "pick_and_place", "pick_and_dump")
KINDS = ("after_action", "after_action_acted", "after_action_acted_succeeded", "after_action_acted_failed",
         "after_action_others", "current", "current_both_visible", "persistence")


@torch.no_grad()
def measure(model, samples: list[SequenceSample], batch_size: int = 16,
            occluders: list[set[int]] | None = None) -> dict:
    """``occluders``: per sample, the segments of the tall box (as the simulator's segments number them), whose
    pushes are counted apart: a pushed tall box topples or slides, other objects do neither much."""
    counts = {k: Counts() for k in KINDS}
    pose_err, cloud_err, moved_err, moved_ok, moved_skill = [], [], [], [], []
    ds = SequenceDataset(samples, model.cfg.n_ids, random_ids=False)
    for start in range(0, len(ds), batch_size):
        items = [ds[i] for i in range(start, min(start + batch_size, len(ds)))]
        roll = rollout_sequence(model, collate(items), true_displacement=False)
        current = model.relation_decoder(roll["states"]).numpy() > 0  # (B, F, S, S, 9)
        after = model.relation_decoder(roll["predicted"]).numpy() > 0
        pose = model.pose_decoder(roll["states"]).numpy()  # (B, F, S, 3)
        pose_next = model.pose_decoder(roll["predicted"]).numpy()  # D_p of x'_t (B, F, S, 3)
        for b, (s, _) in enumerate(items):
            n = s.n_objects
            off = ~np.eye(n, dtype=bool)
            known = np.logical_or.accumulate(s.observed, axis=0)  # (F, N) seen at some frame <= t
            for t in range(1, s.points.shape[0]):
                scored = off & known[t - 1][:, None] & known[t - 1][None, :]  # as eval relations
                now = scored & known[t][:, None] & known[t][None, :]
                seen = now & s.observed[t][:, None] & s.observed[t][None, :]
                g = s.relations[t]
                counts["after_action"].add(after[b, t, :n, :n][scored], g[scored])
                a = int(s.actor[t - 1])
                acted = np.zeros((n, n), dtype=bool)
                acted[a], acted[:, a] = True, True  # the pairs of the acted-on segment
                counts["after_action_acted"].add(after[b, t, :n, :n][scored & acted], g[scored & acted])
                how = "succeeded" if s.success[t - 1] else "failed"
                counts[f"after_action_acted_{how}"].add(after[b, t, :n, :n][scored & acted], g[scored & acted])
                counts["after_action_others"].add(after[b, t, :n, :n][scored & ~acted], g[scored & ~acted])
                if known[t - 1, a]:
                    moved_err.append((pose_next[b, t, a] - pose[b, t - 1, a]) - (s.pose[t, a] - s.pose[t - 1, a]))
                    moved_ok.append(bool(s.success[t - 1]))
                    kind = Skill(int(s.skill[t - 1])).label
                    if kind == "push" and occluders is not None:
                        kind = "push (tall box)" if a in occluders[start + b] else "push (other objects)"
                    moved_skill.append(kind)
                counts["persistence"].add(s.relations[t - 1][scored], g[scored])
                counts["current"].add(current[b, t, :n, :n][now], g[now])
                counts["current_both_visible"].add(current[b, t, :n, :n][seen], g[seen])
            for t, k in zip(*np.nonzero(s.observed[:, :n] & ~s.env[None, :n]), strict=True):
                pts = s.points[t, k].astype(np.float32)
                pose_err.append(pose[b, t, k] - s.pose[t, k])
                cloud_err.append((pts.min(0) + pts.max(0)) / 2 - s.pose[t, k])
    pe, ce = 100 * np.abs(np.array(pose_err)), 100 * np.abs(np.array(cloud_err))
    me = 100 * np.abs(np.array(moved_err))
    ok = np.array(moved_ok, dtype=bool)
    mo = me[ok]
    # The horizontal distance between the predicted and the true displacement, per skill, of those that succeeded.
    xy = np.linalg.norm(me[:, :2], axis=1)
    by_skill = {}
    for k in ACTED_KINDS:
        e = xy[ok & (np.array(moved_skill) == k)]
        if len(e):
            by_skill[k] = {"n": len(e), "median": float(np.median(e)), "mean": float(e.mean()),
                                 "p90": float(np.percentile(e, 90))}
    return {"f1": {k: {"all": c.f1(), **{r: c.f1(i) for i, r in enumerate(RELATIONS)}} for k, c in counts.items()},
            "pose_error_cm": {"mean": pe.mean(0).tolist(), "median": np.median(pe, 0).tolist(),
                              "p90": np.percentile(pe, 90, 0).tolist()},
            "visible_box_centre_error_cm": {"mean": ce.mean(0).tolist(), "median": np.median(ce, 0).tolist()},
            "acted_displacement_error_cm": {"mean": me.mean(0).tolist(), "median": np.median(me, 0).tolist(),
                                            "p90": np.percentile(me, 90, 0).tolist()},
            "acted_displacement_error_succeeded_cm": {"mean": mo.mean(0).tolist(), "median": np.median(mo, 0).tolist(),
                                                      "p90": np.percentile(mo, 90, 0).tolist()},
            "acted_xy_error_by_skill_cm": by_skill, "actions": len(me), "actions_succeeded": len(mo),
            "segments": len(pose_err)}


def occluder_segments(ep) -> set[int]:
    """The segments of an episode's occluders (the tall box): the environment's segments come first."""
    n_env = ep.n_segments - len(ep.scene["objects"])
    return {n_env + i for i, o in enumerate(ep.scene["objects"]) if o["shape"] in OCCLUDERS}


def markdown(results: dict[str, dict]) -> str:
    lines = ["| model | F1 of | all | " + " | ".join(RELATIONS) + " |", "|---|---|---|" + "---|" * len(RELATIONS)]
    for name, r in results.items():
        for k in KINDS:
            f = r["f1"][k]
            lines.append(f"| {name} | {k.replace('_', ' ')} | {f['all']:.3f} | "
                         + " | ".join(f"{f[x]:.2f}" for x in RELATIONS) + " |")
    lines += ["", "| model | D_p error x / y / z, mean (cm) | median | 90th percentile | visible cloud's box centre,"
              " mean | acted-on displacement, mean / median / p90 (cm, x y z) | the same, skills that succeeded |"
              " segments | actions (succeeded) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        p, c, m = r["pose_error_cm"], r["visible_box_centre_error_cm"], r["acted_displacement_error_cm"]
        mo = r["acted_displacement_error_succeeded_cm"]
        fmt = " / ".join
        lines.append(f"| {name} | {fmt(f'{v:.2f}' for v in p['mean'])} | {fmt(f'{v:.2f}' for v in p['median'])} | "
                     f"{fmt(f'{v:.2f}' for v in p['p90'])} | {fmt(f'{v:.2f}' for v in c['mean'])} | "
                     f"{' / '.join(' '.join(f'{v:.1f}' for v in m[k]) for k in ('mean', 'median', 'p90'))} | "
                     f"{' / '.join(' '.join(f'{v:.1f}' for v in mo[k]) for k in ('mean', 'median', 'p90'))} | "
                     f"{r['segments']} | {r['actions']} ({r['actions_succeeded']}) |")
    lines += ["", "The acted-on displacement's horizontal error (cm) of the skills that succeeded:", "",
              "| model | " + " | ".join(f"{k}: median / mean / p90 (n)" for k in ACTED_KINDS) + " |",
              "|---|" + "---|" * len(ACTED_KINDS)]
    for name, r in results.items():
        cells = []
        for k in ACTED_KINDS:
            e = r["acted_xy_error_by_skill_cm"].get(k)
            cells.append("-" if e is None else f"{e['median']:.1f} / {e['mean']:.1f} / {e['p90']:.1f} ({e['n']})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("checkpoints", nargs="+", help="NAME=RUN_DIR (a run's best/ or an exported checkpoint)")
    parser.add_argument("--data", required=True, help="split directory")
    parser.add_argument("--episodes", type=int, default=60, help="first N episodes of the split")
    parser.add_argument("--tracker", default="oracle", choices=("oracle", "geometric"),
                        help="the simulator's segments and IDs, or the geometric tracker's")
    parser.add_argument("--out", default="", help="folder for perception.md, .json and run.json")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    specs = [resolve_checkpoint(c) for c in args.checkpoints]
    for name, path in specs:  # before the tracking, which takes minutes
        if not (Path(path) / CONFIG).is_file():
            parser.error(f"checkpoint {name}: no {CONFIG} in {path}")
    if not Path(args.data).is_dir():
        parser.error(f"--data {args.data}: no such directory")
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    occluders = None
    if args.tracker == "oracle":
        samples = load_samples(args.data, limit=args.episodes)
        occluders = [occluder_segments(read_episode(p)) for p in list_episodes(args.data)[: len(samples)]]
    else:
        samples = tracked_samples(args.data, args.episodes)
    results = {}
    for name, path in specs:
        model, _ = load_checkpoint(path)
        results[name] = measure(model.eval(), samples, occluders=occluders)
    table = markdown(results)
    print(table)
    if args.out:
        write_benchmark(args.out, "perception", table, t0, data=results)


if __name__ == "__main__":
    main()
