"""Does D_r read the latent as precisely as D_p does? The after-action relations of Table I predicted two ways from
the same rolled-out states: by D_r, and by the rules of ``sim.relations`` applied to boxes centred where D_p puts
each object, with its true half-size (``true sizes``) or the half-size of its cloud when last seen (``cloud sizes``).

    .venv/bin/python benchmarks/pose_rule_probe.py --checkpoint checkpoints/doom --data data/tune-objects \
        data/tune-distractors --episodes 100 [--out DIR]

The rule reads D_r's own `contact` (no box rule gives it); the environment (table, shelf) keeps its true box, and the
tall box's oriented footprint moves with its centre. Scored as ``rdmemory eval relations`` scores D_r: frames t >= 1,
the ordered pairs of segments seen at some frame before t and in the predicted state, the memory as the paper has it.
Where the rule on D_p's centres scores above D_r, D_r loses precision that the latent holds; where it scores
below, D_r knows more than D_p's centre (the extent along the camera's depth axis, say). A diagnostic, not a model.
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
WAYS = ("D_r", "rule on D_p, true sizes", "rule on D_p, cloud sizes", "rule on the seen centre + D_p's move",
        "rule on the seen centre + D_p's move of the actor", "rule on true centres but the actor's (seen + D_p's move)",
        "rule on true centres but the others' (seen + D_p's move)", "rule on true centres, cloud sizes")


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
                seen_now = s.observed[t - 1][:, None] & ~f["is_env"][:, None]
                moved_c = np.where(seen_now, seen_c + move, pred_c)
                actor = (np.arange(n) == f["actor"])[:, None]
                actor_c = np.where(seen_now, seen_c + move * actor, pred_c)

                preds = (dr, *(rule(f, c, h, dr[..., CONTACT]) for c, h in (
                    (pred_c, true_h), (pred_c, cloud_h), (moved_c, cloud_h), (actor_c, cloud_h),
                    (np.where(actor, moved_c, true_c), cloud_h), (np.where(actor, true_c, moved_c), cloud_h),
                    (true_c, cloud_h))))
                for w, p in zip(WAYS, preds, strict=True):
                    p = p[scored]
                    tp, fp, fn = counts[w]
                    tp += (p & gt).sum(0)
                    fp += (p & ~gt).sum(0)
                    fn += (~p & gt).sum(0)
    return {w: {"all": f1(*c), **{r: f1(c[0][i], c[1][i], c[2][i]) for i, r in enumerate(RELATIONS)}}
            for w, c in counts.items()}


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
    for root in args.data:
        data[root] = res = probe(model, root, args.episodes)
        for w, m in res.items():
            rows.append(f"| {root} | {w} | {m['all']:.3f} | " + " | ".join(f"{m[r]:.3f}" for r in shown) + " |")
    text = "\n".join(rows)
    print(text)
    if args.out:
        write_benchmark(args.out, "pose_rule_probe", text, t0, data)


if __name__ == "__main__":
    main()
