"""Relation-prediction evaluation (the paper's Table I): F1 by number of objects and of distractor actions.

Reading of F1 (the paper's): micro F1 over every ordered pair (i, j), i != j, of the scene's segments and
all nine relations, pooled over episodes and frames. What is scored is the prediction *after an action*:
for every executed action A_t, the relations decoded from x'_{t+1} = delta(x_t, A_t), where x_t is the
memory-augmented state (DOOM / LOOM / Baseline / no-memory), against the simulator's relations at t+1.
Scored are the pairs of segments the robot has observed at least once by frame t (an object never seen
cannot be asked about; a novel object joins once seen). A scored segment that is not in the model's state
(no-memory after an occlusion) gets all relations predicted false. "Occluded pairs" are the scored pairs in
which at least one segment is occluded in frame t+1 (fewer than 20 visible pixels): only memory gets them
right, except in the step that hides it, where the segment is still observed at t. "Memory pairs" are the
scored pairs with a segment not observed at frame t: the state x_t has it from memory alone. "Memory-moved
pairs" are the memory pairs whose remembered segment moves more than ``MOVED_HIDDEN`` in the action A_t
(inside a container that is carried, mostly): remembering where it was is not enough there, the memory has
to move the object with the action. (Measured from where it was last seen instead, nearly every memory pair
counts as moved: the action that hides an object is usually the one that moves it there.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from rdmemory.models.memory import rollout_sequence
from rdmemory.models.relational import RelationalDynamics
from rdmemory.results import write_json
from rdmemory.training.dataset import SequenceDataset, SequenceSample, collate
from rdmemory.vocabulary import RELATIONS

MOVED_HIDDEN = 0.02  # m, box-centre displacement in one action


@dataclass
class Counts:
    """True positives, false positives and false negatives per relation."""

    tp: np.ndarray = field(default_factory=lambda: np.zeros(len(RELATIONS), np.int64))
    fp: np.ndarray = field(default_factory=lambda: np.zeros(len(RELATIONS), np.int64))
    fn: np.ndarray = field(default_factory=lambda: np.zeros(len(RELATIONS), np.int64))
    pairs: int = 0

    def add(self, pred: np.ndarray, gt: np.ndarray) -> None:
        """pred, gt: (P, 9) bool for P pairs."""
        self.tp += (pred & gt).sum(0)
        self.fp += (pred & ~gt).sum(0)
        self.fn += (~pred & gt).sum(0)
        self.pairs += len(pred)

    def __iadd__(self, other: Counts) -> Counts:
        self.tp += other.tp
        self.fp += other.fp
        self.fn += other.fn
        self.pairs += other.pairs
        return self

    def f1(self, relation: int | None = None) -> float:
        sl = slice(None) if relation is None else relation
        tp, fp, fn = (int(np.sum(a[sl])) for a in (self.tp, self.fp, self.fn))
        return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else float("nan")


@dataclass
class EpisodeScore:
    n_objects: int
    distractors: int
    all_pairs: Counts
    occluded_pairs: Counts
    memory_pairs: Counts  # pairs with a segment that x_t holds from memory only (not observed at t)
    moved_pairs: Counts  # memory pairs whose remembered segment moves in the action
    # pairs of two objects (neither the table nor the shelf): there `contact` is rare, where with the table it holds
    # for most pairs, and a D_r that predicts it for every pair with the table and none of two objects scores 0.9
    object_pairs: Counts = field(default_factory=Counts)


def memory_segments(sample: SequenceSample, t: int) -> tuple[np.ndarray, np.ndarray]:
    """(remembered, moved), each (N,) bool, for the prediction of frame t (t >= 1) from the state at t-1:
    segments not observed at t-1, and those of them that move more than ``MOVED_HIDDEN`` in action t-1."""
    remembered = ~sample.observed[t - 1]
    move = np.linalg.norm(sample.pose[t] - sample.pose[t - 1], axis=-1)
    return remembered, remembered & (move > MOVED_HIDDEN)


@torch.no_grad()
def score_episodes(model: RelationalDynamics, samples: list[SequenceSample], batch_size: int = 16,
                   successful_only: bool = False, true_displacement: bool = False,
                   follow_containers: bool = False, follow_placements: bool = False) -> list[EpisodeScore]:
    """Score the after-action relation predictions of every episode (see the module docstring).

    ``successful_only`` skips actions that failed physically (the world did not do what was asked);
    ``true_displacement`` moves DOOM's remembered clouds by the true displacement (an oracle, for analysis);
    ``follow_containers`` by their container's observed motion where D_r puts them inside one
    (``models.memory.next_state``); ``follow_placements`` puts an object placed out of view where it was placed.
    """
    model.eval()
    ds = SequenceDataset(samples, model.cfg.n_ids, random_ids=False)
    scores: list[EpisodeScore] = []
    for start in range(0, len(ds), batch_size):
        items = [ds[i] for i in range(start, min(start + batch_size, len(ds)))]
        batch = collate(items)
        roll = rollout_sequence(model, batch, true_displacement=true_displacement, follow_containers=follow_containers,
                                follow_placements=follow_placements)
        logits = model.relation_decoder(roll["predicted"])  # (B, F, S, S, 9)
        pp = roll["predicted_present"]
        in_state = (pp.unsqueeze(-1) & pp.unsqueeze(-2)).unsqueeze(-1)  # (B, F, S, S, 1)
        pred = ((logits > 0) & in_state).numpy()
        for b, (s, _) in enumerate(items):
            n = s.n_objects
            off_diag = ~np.eye(n, dtype=bool)
            known = np.logical_or.accumulate(s.observed, axis=0)  # (F, N): seen at some frame <= t
            all_c, occ_c, mem_c, moved_c, obj_c = Counts(), Counts(), Counts(), Counts(), Counts()
            objects = ~s.env[:n, None] & ~s.env[None, :n]  # (N, N) pairs of two objects
            for t in range(1, s.points.shape[0]):
                if successful_only and not s.success[t - 1]:
                    continue
                scored = off_diag & known[t - 1][:, None] & known[t - 1][None, :]
                p, g = pred[b, t, :n, :n][scored], s.relations[t][scored]
                all_c.add(p, g)
                remembered, moved = memory_segments(s, t)
                for c, seg in ((occ_c, ~s.observed[t]), (mem_c, remembered), (moved_c, moved)):
                    sel = (seg[:, None] | seg[None, :])[scored]
                    c.add(p[sel], g[sel])
                between = objects[scored]
                obj_c.add(p[between], g[between])
            scores.append(EpisodeScore(s.n_objects, s.distractors, all_c, occ_c, mem_c, moved_c, obj_c))
    return scores


def summarise(scores: list[EpisodeScore]) -> dict:
    """F1 by objects (4..7), by distractors (1..3), all, occluded pairs, per relation; with pair counts, and per
    relation the true positives, false positives and false negatives over all pairs (whether a relation's F1 is
    lost to predictions it should not make or to ones it misses) and over the pairs of two objects."""
    def pool(sel: list[EpisodeScore], which: str = "all_pairs") -> Counts:
        c = Counts()
        for s in sel:
            c += getattr(s, which)
        return c

    out: dict = {"objects": {}, "distractors": {}, "pairs": {}}
    for k in (4, 5, 6, 7):
        c = pool([s for s in scores if s.n_objects == k])
        if c.pairs:
            out["objects"][k], out["pairs"][f"objects={k}"] = c.f1(), c.pairs
    for k in (1, 2, 3):
        c = pool([s for s in scores if s.distractors == k])
        if c.pairs:
            out["distractors"][k], out["pairs"][f"distractors={k}"] = c.f1(), c.pairs
    total, occ = pool(scores), pool(scores, "occluded_pairs")
    mem, moved = pool(scores, "memory_pairs"), pool(scores, "moved_pairs")
    out["all"], out["occluded"], out["memory"], out["memory_moved"] = total.f1(), occ.f1(), mem.f1(), moved.f1()
    out["pairs"]["all"], out["pairs"]["occluded"] = total.pairs, occ.pairs
    out["pairs"]["memory"], out["pairs"]["memory_moved"] = mem.pairs, moved.pairs
    out["per_relation"] = {r: total.f1(i) for i, r in enumerate(RELATIONS)}
    out["per_relation_occluded"] = {r: occ.f1(i) for i, r in enumerate(RELATIONS)}
    objects = pool(scores, "object_pairs")
    for name, c in (("per_relation_counts", total), ("per_relation_counts_object_pairs", objects)):
        out[name] = {r: {"tp": int(c.tp[i]), "fp": int(c.fp[i]), "fn": int(c.fn[i])} for i, r in enumerate(RELATIONS)}
    out["per_relation_object_pairs"] = {r: objects.f1(i) for i, r in enumerate(RELATIONS)}
    out["pairs"]["object_pairs"] = objects.pairs
    return out


def _fmt(v: float | None) -> str:
    return "-" if v is None or v != v else f"{v:.3f}"


def split_name(directory: str, split: str) -> str:
    """What a split directory is called in the tables: its folder name where that ends as its dataset's split does
    (``data/tune-objects``, a ``test-objects`` split with another seed), else the dataset's split name."""
    folder = Path(directory).name
    return folder if folder.endswith(split.rsplit("-", 1)[-1]) else split


def table_splits(splits) -> tuple[str | None, str | None]:
    """The splits of Table I's two halves among ``splits``: by objects (``test-objects``, else the first split
    named ``*objects``, as ``tune-objects``) and by distractor actions (likewise ``*distractors``)."""
    def pick(role: str) -> str | None:
        names = [s for s in splits if s.endswith(role)]
        return f"test-{role}" if f"test-{role}" in names else (names[0] if names else None)

    return pick("objects"), pick("distractors")


def markdown_table(results: dict[str, dict[str, dict]]) -> str:
    """results[checkpoint][split] = ``summarise`` output -> the paper's Table I layout and extras."""
    halves = {name: table_splits(by_split) for name, by_split in results.items()}
    used = sorted({s for pair in halves.values() for s in pair if s})
    lines = [f"Objects columns: {', '.join(s for s in used if s.endswith('objects')) or '-'}; distractor "
             f"columns: {', '.join(s for s in used if s.endswith('distractors')) or '-'}.", "",
             "| Model | Obj 4 | 5 | 6 | 7 | all | Distr. 1 | 2 | 3 | all | occluded (obj) "
             "| occluded (distr.) | memory (obj) | memory (distr.) | memory-moved (obj) | memory-moved (distr.) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, by_split in results.items():
        o, d = (by_split.get(s, {}) if s else {} for s in halves[name])
        row = [name] + [_fmt(o.get("objects", {}).get(k)) for k in (4, 5, 6, 7)] + [_fmt(o.get("all"))]
        row += [_fmt(d.get("distractors", {}).get(k)) for k in (1, 2, 3)] + [_fmt(d.get("all"))]
        row += [_fmt(o.get("occluded")), _fmt(d.get("occluded"))]
        row += [_fmt(split.get(k)) for k in ("memory", "memory_moved") for split in (o, d)]
        lines.append("| " + " | ".join(row) + " |")
    others = [(name, split, summ) for name, by_split in results.items() for split, summ in by_split.items()
              if split not in halves[name]]
    if others:
        lines += ["", "| Model | split | all | occluded | memory | memory-moved |", "|---|---|---|---|---|---|"]
        lines += [f"| {name} | {split} | " + " | ".join(_fmt(summ.get(k)) for k in
                                                     ("all", "occluded", "memory", "memory_moved")) + " |"
                  for name, split, summ in others]
    lines += ["", "Per relation (F1 over all pairs of each split; occluded pairs in brackets):", ""]
    lines.append("| Model | split | " + " | ".join(RELATIONS) + " |")
    lines.append("|---|---|" + "---|" * len(RELATIONS))
    for name, by_split in results.items():
        for split, summ in by_split.items():
            cells = [f"{_fmt(summ['per_relation'][r])} ({_fmt(summ['per_relation_occluded'][r])})"
                     for r in RELATIONS]
            lines.append(f"| {name} | {split} | " + " | ".join(cells) + " |")
    lines += ["", "Per relation over the pairs of two objects (neither is the table or the shelf):", "",
              "| Model | split | " + " | ".join(RELATIONS) + " |", "|---|---|" + "---|" * len(RELATIONS)]
    lines += [f"| {name} | {split} | " + " | ".join(_fmt(summ["per_relation_object_pairs"][r]) for r in RELATIONS)
              + " |" for name, by_split in results.items() for split, summ in by_split.items()]
    lines += ["", "Scored pairs (pair x 9 relations each): " + "; ".join(
        f"{name}/{split}: {summ['pairs']}"
        for name, by_split in results.items() for split, summ in by_split.items())]
    return "\n".join(lines) + "\n"


def plot_table(results: dict[str, dict[str, dict]], path: str) -> None:
    """Two panels as the paper's figure: F1 vs number of objects and vs distractor actions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    titles = ["objects", "distractor actions"]
    for name, by_split in results.items():
        so, sd = table_splits(by_split)
        titles = [so or titles[0], sd or titles[1]]
        o = by_split.get(so, {}).get("objects", {}) if so else {}
        d = by_split.get(sd, {}).get("distractors", {}) if sd else {}
        if o:
            axes[0].plot(list(o), list(o.values()), marker="o", label=name)
        if d:
            axes[1].plot(list(d), list(d.values()), marker="o", label=name)
    axes[0].set(xlabel="number of objects (segments)", ylabel="relation F1", xticks=[4, 5, 6, 7], title=titles[0])
    axes[1].set(xlabel="distractor actions", xticks=[1, 2, 3], title=titles[1])
    for ax in axes:
        ax.grid(alpha=0.3)
    if any(ax.get_legend_handles_labels()[0] for ax in axes):
        (axes[1] if axes[1].lines else axes[0]).legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@dataclass(frozen=True)
class EvalRelationsConfig:
    """What ``rdmemory eval relations`` does; the CLI flags are these fields.

    ``checkpoints`` are run directories or checkpoint directories, optionally named ``NAME=PATH``;
    ``data`` are split directories (their ``dataset.json`` says which split).
    """

    checkpoints: tuple[str, ...] = ("doom=checkpoints/doom",)  # NAME=DIR per model
    data: tuple[str, ...] = ("data/test-objects", "data/test-distractors")  # split directories to score on
    out: str = "out/relations"  # relations.md, relations.json, relations.png
    batch_size: int = 16  # episodes per forward pass
    successful_only: bool = False  # skip the frames after an action that failed physically
    follow_containers: bool = False  # DOOM, LOOM: remembered objects in a seen container move with it (not in paper)
    follow_placements: bool = False  # DOOM, LOOM: an object placed out of view is where it was placed (not in paper)
    max_episodes: int = 0  # score at most this many episodes per split (0: all)
    tracker: str = "oracle"  # "oracle": the simulator's segments and IDs; "geometric": our tracker's

    def __post_init__(self) -> None:
        if self.tracker not in ("oracle", "geometric"):
            raise ValueError(f"tracker must be oracle or geometric, got {self.tracker!r}")
        if not self.checkpoints:
            raise ValueError("checkpoints: give at least one checkpoint")
        if not self.data:
            raise ValueError("data: give at least one split directory")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.max_episodes < 0:
            raise ValueError(f"max_episodes must be >= 0 (0 = all), got {self.max_episodes}")


def tracked_samples(root: str, limit: int | None, progress: bool = True) -> list[SequenceSample]:
    """Samples whose segments and IDs come from ``GeometricTracker`` (see ``sample_from_tracking``)."""
    from tqdm import tqdm

    from rdmemory.data.storage import list_episodes, read_episode
    from rdmemory.evaluation.tracking import sample_from_tracking, track_episode

    out = []
    for p in tqdm(list_episodes(root)[:limit], desc=f"track {root}", disable=not progress, unit="ep"):
        ep = read_episode(p)
        out.append(sample_from_tracking(ep, track_episode(ep)))
    return out


def evaluate_relations(cfg: EvalRelationsConfig, progress: bool = True) -> dict[str, dict[str, dict]]:
    """Run every checkpoint on every split; write ``relations.md``, ``.json`` and ``.png`` into ``out``."""
    from rdmemory.data.storage import dataset_split
    from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint
    from rdmemory.training.dataset import load_samples

    # Checkpoints first: a wrong path fails before minutes of data preparation.
    models = {}
    for spec in cfg.checkpoints:
        name, path = resolve_checkpoint(spec)
        models[name] = load_checkpoint(path)[0]
    names: dict[str, str] = {}  # every split's name before any is read: a clash fails at once
    for d in cfg.data:
        split = split_name(d, dataset_split(d))
        if split in names:
            raise ValueError(f"data: {names[split]} and {d} would both be scored as {split!r}; name their folders "
                             "apart (e.g. tune-objects beside test-objects)")
        names[split] = d
    splits = {}
    for split, d in names.items():
        if cfg.tracker == "oracle":
            splits[split] = load_samples(d, cfg.max_episodes or None, progress=progress)
        else:
            splits[split] = tracked_samples(d, cfg.max_episodes or None, progress=progress)
    results: dict[str, dict[str, dict]] = {}
    for name, model in models.items():
        results[name] = {split: summarise(score_episodes(model, samples, cfg.batch_size, cfg.successful_only,
                                                          follow_containers=cfg.follow_containers,
                                                          follow_placements=cfg.follow_placements))
                         for split, samples in splits.items()}
        if progress:
            print(f"{name}: " + ", ".join(f"{s} F1 {r['all']:.3f} (occluded {r['occluded']:.3f})"
                                          for s, r in results[name].items()), flush=True)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "relations.md").write_text(markdown_table(results))
    write_json(out / "relations.json", results)
    plot_table(results, str(out / "relations.png"))
    return results
