"""How many pushes the objects of a scene need to reach the table's boundary band, by the planner's push bound.

    .venv/bin/python benchmarks/boundary_reach.py --data data/train data/test-objects --scenario behind

The boundary band is where ``boundary(o, table)`` holds: an object's centre within BOUNDARY_DISTANCE of the table
top's edge (``sim.relations``). Objects start inside the placement bounds (``vocabulary.WORKSPACE``), so each needs
the distance from its centre to the band's reachable sides (left, right, far; the near side lies behind the robot).
A push of length L moves its object by less than L: the pads start PUSH_GAP before the object. The shortfall is
measured on the datasets' successful pushes (L minus the object's displacement, median), and each object of the
scenario's first key frames is counted as one, two or more pushes away at each push bound. This is why the
reveal-boundary class needs pushes longer than the planner's default bound (BENCHMARKS.md).

With ``--checkpoint``, also where the model puts the band: D_r's ``boundary(o, table)`` on the memory-augmented state
of every key frame (ground-truth segments, as ``eval relations``), by the visible object's distance from the table
top's edge, beside the label's share; and after the pushes a plan could make, each visible object of each first
frame pushed towards its nearer side edge by 5-30 cm through delta_l, D_r's ``boundary(o, table)`` by the distance
from the edge of the centre D_p predicts (negative: past the edge, where the object would fall and the label never
holds).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from rdmemory.cli.provenance import write_benchmark
from rdmemory.data.storage import list_episodes, read_episode
from rdmemory.sim.relations import BOUNDARY_DISTANCE
from rdmemory.sim.world import TABLE_CENTER, TABLE_HALF, TABLE_XY


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", nargs="+", default=["data/test-objects"])
    parser.add_argument("--scenario", default="behind", help="the scenario whose scenes are counted")
    parser.add_argument("--episodes", type=int, default=400, help="at most this many episodes per dataset")
    parser.add_argument("--bounds", type=float, nargs="+", default=[0.20, 0.30], help="push bounds (m)")
    parser.add_argument("--checkpoint", default="", help="also D_r's boundary by distance from the edge")
    parser.add_argument("--out", default="", help="folder for boundary_reach.md and run.json")
    args = parser.parse_args()
    t0 = time.perf_counter()
    lines: list[str] = []

    def emit(text: str) -> None:
        print(text, flush=True)
        lines.append(text)

    x_far = TABLE_CENTER[0] + TABLE_HALF[0] - BOUNDARY_DISTANCE  # the band's inner lines
    y_side = TABLE_HALF[1] - BOUNDARY_DISTANCE
    needed, shortfall = [], []
    for root in args.data:
        for path in list_episodes(root)[: args.episodes]:
            ep = read_episode(path)
            centres = ep.boxes.mean(axis=2)  # (F, N, 3)
            for t, a in enumerate(ep.actions):
                if a.skill == "push" and a.success:
                    moved = np.linalg.norm(centres[t + 1, a.segment, :2] - centres[t, a.segment, :2])
                    shortfall.append(a.params[1] - moved)
            if ep.scenario != args.scenario:
                continue
            for s in np.flatnonzero(~ep.is_env):
                x, y = centres[0, s, :2]
                needed.append(max(0.0, min(y_side - abs(y - TABLE_CENTER[1]), x_far - x)))
    if not needed:
        parser.error(f"no {args.scenario!r} episode in {args.data}")
    needed = np.array(needed)
    gap = float(np.median(shortfall))
    emit(f"{len(needed)} objects of {args.scenario!r} scenes in {args.data}; {len(shortfall)} successful pushes "
          f"move their object a median {100 * gap:.1f} cm less than their length")
    emit("travel to the band (m), quantiles 10/25/50/75/90: "
          + " / ".join(f"{v:.3f}" for v in np.percentile(needed, [10, 25, 50, 75, 90])))
    emit("\n| push bound | one push | two pushes | more |\n|---|---|---|---|")
    for bound in args.bounds:
        step = bound - gap
        one, two = np.mean(needed <= step), np.mean((needed > step) & (needed <= 2 * step))
        emit(f"| {bound:.2f} m | {one:.2f} | {two:.2f} | {max(0.0, 1 - one - two):.2f} |")
    if args.checkpoint:
        model_band(args.checkpoint, args.data, args.episodes, emit)
    if args.out:
        write_benchmark(args.out, "boundary_reach", "\n".join(lines), t0)


def model_band(checkpoint: str, roots: list[str], episodes: int, emit=print) -> None:
    """Print D_r's p(boundary(o, table)) by the visible object's distance from the table top's edge."""
    import torch

    from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
    from rdmemory.models.memory import rollout_sequence
    from rdmemory.models.relational import encode_action_params
    from rdmemory.planning.planner import inside_edge
    from rdmemory.training.dataset import SequenceDataset, collate, load_samples
    from rdmemory.vocabulary import Skill, relation_index

    boundary = relation_index("boundary")
    lengths = np.arange(0.05, 0.301, 0.05)
    pushed = []  # (predicted distance from the edge, p) after a push towards the nearer side edge
    model, _ = load_checkpoint(resolve_checkpoint(checkpoint)[1])
    model.eval()
    rows = []  # (distance from the edge, label, p)
    for root in roots:
        ds = SequenceDataset(load_samples(root, episodes, progress=False), model.cfg.n_ids, random_ids=False)
        for start in range(0, len(ds), 16):
            items = [ds[i] for i in range(start, min(start + 16, len(ds)))]
            with torch.no_grad():
                rolled = rollout_sequence(model, collate(items), true_displacement=False)
                states = rolled["states"]
                p = torch.sigmoid(model.relation_decoder(states)[..., boundary]).numpy()  # (B, F, S, S)
            for b, (s, _) in enumerate(items):
                for t, k in zip(*np.nonzero(s.observed[:, : s.n_objects] & ~s.env[None, : s.n_objects]), strict=True):
                    edge = float(inside_edge(torch.from_numpy(s.pose[t, k, :2].astype(np.float64)), TABLE_XY))
                    rows.append((edge, s.relations[t][k, 0, boundary], p[b, t, k, 0]))
                pushed += _pushes_to_the_side(model, states[b:b + 1, 0], rolled["present"][b, 0], s, lengths,
                                              encode_action_params, Skill.PUSH, boundary)
    r = np.array(rows, float)
    emit(f"\nD_r of {checkpoint} on {len(r)} visible objects' key frames of {roots}:\n")
    emit("| from the edge | objects | label holds | mean p | p > 0.5 |\n|---|---|---|---|---|")
    for lo, hi in ((0, 0.05), (0.05, 0.08), (0.08, 0.10), (0.10, 0.12), (0.12, 0.15), (0.15, 0.20), (0.20, 1.0)):
        m = (r[:, 0] >= lo) & (r[:, 0] < hi)
        if m.any():
            emit(f"| {100 * lo:.0f}-{100 * hi:.0f} cm | {m.sum()} | {r[m, 1].mean():.2f} | {r[m, 2].mean():.2f} | "
                  f"{np.mean(r[m, 2] > 0.5):.2f} |")
    q = np.array(pushed, float)
    emit(f"\nAfter {len(q)} pushes of {lengths[0]:.2f}-{lengths[-1]:.2f} m towards the nearer side edge (first "
          "frames), by the distance from the edge of the centre D_p predicts:\n")
    emit("| predicted from the edge | pushes | mean p |\n|---|---|---|")
    for lo, hi in ((-0.15, -0.03), (-0.03, 0.0), (0.0, 0.05), (0.05, 0.10), (0.10, 0.12), (0.12, 0.15), (0.15, 1.0)):
        m = (q[:, 0] >= lo) & (q[:, 0] < hi)
        if m.any():
            emit(f"| {100 * lo:.0f} to {100 * hi:.0f} cm | {m.sum()} | {q[m, 1].mean():.2f} |")


def _pushes_to_the_side(model, state, present, s, lengths, encode, push, boundary) -> list[tuple[float, float]]:
    """Each visible movable object of frame 0 pushed towards its nearer side edge (+-y) by each of ``lengths``:
    (the predicted centre's distance from the table top's edge, p(boundary(o, table))). state: (1, S, W), present:
    (S,)."""
    import torch

    from rdmemory.planning.planner import inside_edge

    out = []
    theta = {d: torch.tensor(np.stack([encode(push, np.array([d, length])) for length in lengths])) for d in
             (np.pi / 2, -np.pi / 2)}
    n = len(lengths)
    present = present.expand(n, -1)
    ids = torch.arange(state.shape[1]).expand(n, -1)
    for k in np.flatnonzero(s.observed[0, : s.n_objects] & ~s.env[: s.n_objects]):
        d = np.pi / 2 if s.pose[0, k, 1] >= TABLE_CENTER[1] else -np.pi / 2
        with torch.no_grad():
            x = model.step(state.expand(n, -1, -1), present, ids, torch.full((n,), push), torch.full((n,), int(k)),
                           theta[d])
            edge = inside_edge(model.pose_decoder(x[:, k])[:, :2], TABLE_XY).numpy()
            p = torch.sigmoid(model.relation_decoder.pairs(x, torch.tensor([int(k)]), torch.tensor([0]))[:, 0,
                                                                                                     boundary])
        out += list(zip(edge.tolist(), p.numpy().tolist(), strict=True))
    return out


if __name__ == "__main__":
    main()
