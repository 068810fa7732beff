"""How a model moves what it remembers: hidden objects nobody moved, and hidden objects moved with their container.

    .venv/bin/python benchmarks/memory_drift.py NAME=CHECKPOINT ... --data data/tune-objects data/tune-distractors \
        [--episodes 100] [--near 0.1] [--out DIR]

For every successful action t-1 -> t of each episode (the simulator's segments, as ``rdmemory eval relations``),
every segment not observed at t-1 (remembered), not the one acted on, that the state at t-1 holds and that truly
moves less than ``STILL`` m in the action: the distance in x and y between D_p of the one-step prediction x'_t and
D_p of the state x_{t-1}, i.e. how far the model predicts that a hidden object nobody touched moves. (A failed
carry leaves its container's contents still, which a model conditioned on the action alone cannot know: failed
actions are left out.) Split by whether the action aims within ``--near`` m of it (a placement's target or the
pushed object's centre): a placement set down onto an object hidden in a pitcher (the task suite's
contact-contained class) is such an action. A model whose prediction pulls the hidden object towards where another
is placed lets the planner reach ``contact(X, H)`` in its rollout by placing X off H, where the simulator leaves the
two apart. Also, for remembered segments that truly move at least ``MOVED`` (with the container they are in, or
pushed along), by the skill: D_p's error after the action, and the share of the true move the prediction makes
along it (1: all of it; 0: the model leaves the object behind, as after a push of a full pitcher, which the planner
then reads as the object out of it). With ``--out``: ``memory_drift.md`` and ``run.json``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from rdmemory.cli.provenance import write_benchmark
from rdmemory.models.checkpoint import CheckpointError, load_checkpoint, resolve_checkpoint
from rdmemory.models.memory import rollout_sequence
from rdmemory.training.dataset import SequenceDataset, collate, load_samples
from rdmemory.vocabulary import Skill

STILL = 0.01  # m: a hidden object that moves less than this in an action is one nothing moved
MOVED = 0.02  # m: one that moves at least this much was moved (with its container, or pushed along)


@torch.no_grad()
def measure(model, samples, near: float, batch_size: int = 16) -> dict[str, list]:
    """Per successful action and remembered segment j (hidden at t-1, not the one acted on, in the state at t-1):

    - "still near" / "still far": j truly moves less than STILL; the predicted xy motion (m), by the action's aim;
    - "moved by SKILL": j truly moves at least MOVED (with the container it is in, or pushed along); (xy error of
      D_p(x'_t) against j's pose at t (m), the share of the true move the prediction makes along it).
    """
    out: dict[str, list] = {"still near": [], "still far": []}
    ds = SequenceDataset(samples, model.cfg.n_ids, random_ids=False)
    for start in range(0, len(ds), batch_size):
        items = [ds[i] for i in range(start, min(start + batch_size, len(ds)))]
        roll = rollout_sequence(model, collate(items))
        before = model.pose_decoder(roll["states"]).numpy()  # D_p(x_t): (B, F, S, 3)
        after = model.pose_decoder(roll["predicted"]).numpy()  # D_p(x'_t), x'_t predicted from x_{t-1}
        held = roll["present"].numpy()  # (B, F, S): in the state at that frame
        for b, (s, _) in enumerate(items):
            for t in range(1, s.points.shape[0]):
                if not s.success[t - 1]:
                    continue  # a failed carry leaves its container's contents still, which no model can know
                actor, skill = int(s.actor[t - 1]), Skill(int(s.skill[t - 1]))
                # Where the action aims: a placement's or dump's target, a push's object.
                aim = s.theta[t - 1, :2] if skill != Skill.PUSH else s.pose[t - 1, actor, :2]
                true = s.pose[t, :, :2] - s.pose[t - 1, :, :2]  # (N, 2)
                move = np.linalg.norm(s.pose[t] - s.pose[t - 1], axis=-1)
                for j in range(s.n_objects):
                    if s.env[j] or j == actor or s.observed[t - 1, j] or not held[b, t - 1, j]:
                        continue  # visible, acted on, or not in the state (never seen, or no memory)
                    predicted = after[b, t, j, :2] - before[b, t - 1, j, :2]
                    if move[j] < STILL:
                        close = np.linalg.norm(aim - s.pose[t - 1, j, :2]) < near
                        out["still near" if close else "still far"].append(float(np.linalg.norm(predicted)))
                    elif move[j] >= MOVED:
                        along = float(predicted @ true[j] / (true[j] @ true[j]))
                        error = float(np.linalg.norm(after[b, t, j, :2] - s.pose[t, j, :2]))
                        out.setdefault(f"moved by {skill.label}", []).append((error, along))
    return out


def still_row(name: str, root: str, d: dict[str, list]) -> str:
    cells = []
    for k in ("still near", "still far"):
        v = np.array(d[k])
        cells.append(f"{len(v)} | " + (f"{np.median(v) * 100:.1f} / {np.percentile(v, 90) * 100:.1f} / "
                                       f"{np.mean(v > 0.03):.2f}" if len(v) else "-"))
    return f"| {name} | {root} | {cells[0]} | {cells[1]} |"


def moved_rows(name: str, root: str, d: dict[str, list]) -> list[str]:
    rows = []
    for k in sorted(k for k in d if k.startswith("moved")):
        v = np.array(d[k])  # (n, 2): error, along
        rows.append(f"| {name} | {root} | {k[len('moved by '):]} | {len(v)} | {np.median(v[:, 0]) * 100:.1f} | "
                    f"{np.mean(v[:, 0] > 0.03):.2f} | {np.median(v[:, 1]):.2f} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoints", nargs="+", help="NAME=CHECKPOINT (a checkpoint or run directory)")
    parser.add_argument("--data", nargs="+", required=True)
    parser.add_argument("--episodes", type=int, default=100, help="the first this many episodes of each")
    parser.add_argument("--near", type=float, default=0.1, help="m: an action aimed this close counts as near")
    parser.add_argument("--out", default="")
    args = parser.parse_args()
    named = [resolve_checkpoint(c) for c in args.checkpoints]  # (name, checkpoint dir)
    try:  # bad paths fail before any data is read
        models = [(n, load_checkpoint(c)[0].eval()) for n, c in named]
    except CheckpointError as exc:
        raise SystemExit(f"memory_drift: {exc}") from None
    t0 = time.perf_counter()
    torch.set_num_threads(1)
    still = ["| model | data | near: n | near: median / 90th pct (cm) / share > 3 cm | far: n | far: median / 90th "
             "pct (cm) / share > 3 cm |", "|---|---|---|---|---|---|"]
    moved = ["| model | data | skill | n | median error (cm) | share > 3 cm | median share of the true move |",
             "|---|---|---|---|---|---|---|"]
    for root in args.data:
        samples = load_samples(root, args.episodes, progress=False)
        for name, model in models:
            d = measure(model, samples, args.near)
            still.append(still_row(name, root, d))
            moved.extend(moved_rows(name, root, d))
            print(f"{root}: {name} done", flush=True)
    lines = ["Still hidden objects: the predicted motion of one nobody moved", "", *still, "",
             "Moved hidden objects: D_p's error after the action, and how much of the true move it predicts", "",
             *moved]
    text = "\n".join(lines) + "\n"
    if args.out:
        write_benchmark(args.out, "memory_drift", text, t0)
    else:
        print(text, end="")


if __name__ == "__main__":
    main()
