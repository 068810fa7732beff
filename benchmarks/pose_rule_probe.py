"""Where the after-action relations lose F1: by D_r, and by the rules of ``sim.relations`` on boxes placed from the same
rolled-out states, first as the model predicts every object, then exactly but for one group of objects.

    .venv/bin/python benchmarks/pose_rule_probe.py --checkpoint checkpoints/doom --data data/tune-objects \
        data/tune-distractors --episodes 100 [--out DIR]

Placements: D_p's centres (with the true half-sizes, or each object's cloud's when last seen); "seen + D_p's move",
an object seen at t-1 at its cloud box's centre moved by D_p(x'_t) - D_p(x_{t-1}) and one hidden at t-1 at D_p's
centre; the true centres. The groups: the acted-on object; the others seen at t-1, static (moved < 1 cm) or moved
(by the action: pushed along, carried inside); the others hidden at t-1. Each group's rows put it where the model
would and every other object at its true centre, so the F1 it loses is that group's share; its centres' horizontal
errors come with them. The rule reads D_r's own `contact` (no box rule gives it); the table and shelf keep their true
boxes; the tall box's oriented footprint moves with its centre. Scored as ``rdmemory eval relations`` scores D_r:
frames t >= 1, the ordered pairs of segments seen at some frame before t and in the predicted state, the memory as
the paper has it. A diagnostic, not a model.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from position_noise import f1, frames  # benchmarks/position_noise.py: the scored frames from the stored states

import rdmemory  # noqa: F401  (sets the headless GL backend)
from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import episode_path
from rdmemory.models.checkpoint import load_checkpoint
from rdmemory.models.memory import rollout_sequence
from rdmemory.sim.relations import relations
from rdmemory.training.dataset import SequenceDataset, collate, load_samples
from rdmemory.vocabulary import RELATIONS

CONTACT = RELATIONS.index("contact")
STATIC = 0.01  # m: an object the action moved less than this stayed where it was
# The movable objects of a scored frame, by what the action did to them and whether they were seen at t-1.
# Each group at "seen + D_p's move": its cloud box's centre at t-1 moved by D_p's predicted move, or D_p's centre for
# what was hidden at t-1.
GROUPS = ("the acted-on object", "others seen, static", "others seen, moved", "others hidden at t-1 (D_p's centre)")
WAYS = ("D_r", "D_p's centres, true half-sizes", "D_p's centres", "seen + D_p's move",
        *(f"true centres but {g}" + ("" if "D_p" in g else ": seen + D_p's move") for g in GROUPS),
        "true centres but others seen, static: D_p's centre", "true centres but others seen, static: seen centre",
        "true centres")


def last_seen_boxes(points: np.ndarray, observed: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) centre and (N, 3) half-size of each segment's cloud box at the last frame < t it was observed
    (zeros if never)."""
    centre, half = np.zeros((points.shape[1], 3)), np.zeros((points.shape[1], 3))
    for s in range(points.shape[1]):
        seen = np.flatnonzero(observed[:t, s])
        if len(seen):
            p = points[seen[-1], s].astype(np.float64)
            centre[s], half[s] = (p.max(0) + p.min(0)) / 2, (p.max(0) - p.min(0)) / 2
    return centre, half


def rule(f: dict, centre: np.ndarray, half: np.ndarray, contact: np.ndarray) -> np.ndarray:
    """(N, N, 9) the rules of ``sim.relations`` on boxes at ``centre`` (N, 3) of half-size ``half`` (N, 3) in frame
    ``f`` (``position_noise.frames``): the environment keeps its true box, the tall box's footprint moves with it."""
    true_c = (f["boxes"][:, 0] + f["boxes"][:, 1]) / 2
    env = f["is_env"][:, None]
    centre = np.where(env, true_c, centre)
    half = np.where(env, (f["boxes"][:, 1] - f["boxes"][:, 0]) / 2, half)
    feet = {j: q + (centre[j] - true_c[j])[:2] for j, q in f["feet"].items()}
    return relations(np.stack([centre - half, centre + half], axis=1), contact, f["is_env"], f["is_container"], feet)


@torch.no_grad()
def probe(model, root: str, episodes: int, batch_size: int = 16) -> dict:
    samples = load_samples(root, limit=episodes, progress=False)
    ds = SequenceDataset(samples, model.cfg.n_ids, random_ids=False)
    k = len(RELATIONS)
    counts = {w: [np.zeros(k, np.int64) for _ in range(3)] for w in WAYS}
    errors: dict[str, list[float]] = {g: [] for g in (*GROUPS, "others seen, static: D_p's centre",
                                                      "others seen, static: seen centre")}
    for start in range(0, len(ds), batch_size):
        items = [ds[i] for i in range(start, min(start + batch_size, len(ds)))]
        roll = rollout_sequence(model, collate(items))
        logits = model.relation_decoder(roll["predicted"]).numpy()  # (B, F, S, S, 9)
        centres = model.pose_decoder(roll["predicted"]).numpy()  # (B, F, S, 3)
        before = model.pose_decoder(roll["states"]).numpy()  # (B, F, S, 3): D_p of the state each prediction left
        pp = roll["predicted_present"].numpy()  # (B, F, S)
        for b, (s, _) in enumerate(items):
            n = s.n_objects
            world_frames = frames(episode_path(root, s.index))
            known = np.logical_or.accumulate(s.observed, axis=0)
            for t in range(1, s.points.shape[0]):
                f = world_frames[t - 1]
                scored = ~np.eye(n, dtype=bool) & known[t - 1][:, None] & known[t - 1][None, :]
                scored &= pp[b, t, :n][:, None] & pp[b, t, :n][None, :]
                gt = s.relations[t][scored]
                dr = logits[b, t, :n, :n] > 0
                true_c = (f["boxes"][:, 0] + f["boxes"][:, 1]) / 2
                true_h = (f["boxes"][:, 1] - f["boxes"][:, 0]) / 2
                seen_c, cloud_h = last_seen_boxes(s.points, s.observed, t)
                pred_c = np.where(f["is_env"][:, None], true_c, centres[b, t, :n])
                # Where it was seen at t-1, moved as D_p predicts (D_p's centre where it was not seen at t-1).
                move = centres[b, t, :n] - before[b, t - 1, :n]
                seen = s.observed[t - 1] & ~f["is_env"]
                moved_c = np.where(seen[:, None], seen_c + move, pred_c)
                actor = np.arange(n) == f["actor"]
                static = np.linalg.norm(s.pose[t, :n] - s.pose[t - 1, :n], axis=-1) < STATIC  # true centres
                # Only objects the state holds (seen before t, in the prediction): a novel object not seen yet has
                # no slot, and its pairs are not scored.
                held = known[t - 1] & pp[b, t, :n] & ~f["is_env"]
                groups = (actor & held, seen & held & ~actor & static, seen & held & ~actor & ~static,
                          ~s.observed[t - 1] & held & ~actor)
                for g, m in zip(GROUPS, groups, strict=True):
                    errors[g].extend(np.linalg.norm((moved_c - true_c)[m, :2], axis=-1))
                errors["others seen, static: D_p's centre"].extend(
                    np.linalg.norm((pred_c - true_c)[groups[1], :2], axis=-1))
                errors["others seen, static: seen centre"].extend(
                    np.linalg.norm((seen_c - true_c)[groups[1], :2], axis=-1))
                placed = [(pred_c, true_h), (pred_c, cloud_h), (moved_c, cloud_h),
                          *((np.where(m[:, None], moved_c, true_c), cloud_h) for m in groups),
                          (np.where(groups[1][:, None], pred_c, true_c), cloud_h),
                          (np.where(groups[1][:, None], seen_c, true_c), cloud_h), (true_c, cloud_h)]
                preds = (dr, *(rule(f, c, h, dr[..., CONTACT]) for c, h in placed))
                for w, p in zip(WAYS, preds, strict=True):
                    p = p[scored]
                    tp, fp, fn = counts[w]
                    tp += (p & gt).sum(0)
                    fp += (p & ~gt).sum(0)
                    fn += (~p & gt).sum(0)
    f1s = {w: {"all": f1(*c), **{r: f1(c[0][i], c[1][i], c[2][i]) for i, r in enumerate(RELATIONS)}}
           for w, c in counts.items()}
    cm = {g: 100 * np.asarray(e) for g, e in errors.items()}
    return {"f1": f1s, "xy_error_cm": {g: {"n": len(e), "median": float(np.median(e)), "mean": float(e.mean()),
                                          "p90": float(np.percentile(e, 90))} for g, e in cm.items() if len(e)}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", default="checkpoints/doom")
    parser.add_argument("--data", nargs="+", default=["data/tune-objects", "data/tune-distractors"])
    parser.add_argument("--episodes", type=int, default=100, help="the first N episodes of each split")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    model, _ = load_checkpoint(args.checkpoint)
    model.eval()
    shown = ("left", "front", "behind", "below", "contact", "boundary", "inside")
    rows = [f"Checkpoint `{args.checkpoint}`.", "",
            "| split | predicted by | F1 | " + " | ".join(shown) + " |", "|---|---|---|" + "---|" * len(shown)]
    data = {}
    errs = ["", "Horizontal error of the predicted centre (cm), by group:", "",
            "| split | group: where it is put | objects | median | mean | p90 |", "|---|---|---|---|---|---|"]
    for root in args.data:
        data[root] = res = probe(model, root, args.episodes)
        for w, m in res["f1"].items():
            rows.append(f"| {root} | {w} | {m['all']:.3f} | " + " | ".join(f"{m[r]:.3f}" for r in shown) + " |")
        for g, e in res["xy_error_cm"].items():
            where = g if ":" in g or "D_p" in g else f"{g}: seen + D_p's move"
            errs.append(f"| {root} | {where} | {e['n']} | {e['median']:.2f} | {e['mean']:.2f} | {e['p90']:.2f} |")
    text = "\n".join(rows + errs)
    print(text)
    if args.out:
        write_benchmark(args.out, "pose_rule_probe", text, t0, data)


if __name__ == "__main__":
    main()
