"""``rdmemory refit``: D_r (or, with ``parts = "dynamics"``, delta_l; with "both", the two together) retrained on
the frozen states of a trained model (not in the paper).

Why: in joint training D_r's cross entropy is a small share of L = L_c + L_ls + L_d (L_d's pose and rollout
terms dominate the gradient), and D_r reads pairs of visible segments worse than a small MLP fitted on the
same two clouds' boxes alone (``benchmarks/box_probe.py``) - so E keeps what D_r needs and D_r is what falls
short. The refit freezes E_p, E, D_p, D_e and delta_l, rolls every training episode out as the model runs at
test time (DOOM's remembered clouds moved by D_p's own displacement, not the true one) and fits D_r on the
states that it will be asked about: the state of each frame (memory included) and the one-step prediction x'_t
of the frame after each action.

It raises relation F1, and with the planner's confidence floor at 0.99 it costs no planning: on the task suite's
tuning seeds a refitted DOOM v8 plans into containers as often as the trained one and reaches dump goals the
trained one never does (BENCHMARKS.md, "Ablation: the D_r refit at the planner's floor"). With a floor of 0.9 its
placements into containers miss more often, the more so the higher the refit's rate. The recipe runs it after
training and exports the refits.

With ``box_pairs`` the refit first gives the model ``box_state`` and D_r the ``PairGeometry`` branch
(``with_box_pairs``): D_r then reads the two boxes' face gaps, the rule's own quantities, where the plain refit
leaves it to find them in the latents. It perceives better (0.974 on pairs of visible segments), but after an
action it believes D_p's predicted displacement, and plans that dump a container fail with it (BENCHMARKS.md,
"Ablation: D_r reads the two boxes' face gaps"); the recipe does not use it.

In the D_r refit everything but D_r is left bit for bit as trained, so it changes relation predictions only; poses,
latent dynamics and the memory are the trained model's. The run directory is a training run's (``last/`` for
``--resume``, ``best/`` by the relation loss of the held-out episodes), so ``rdmemory export`` takes it.

With ``parts = "dynamics"`` it is delta_l and its action encoders that are fitted, on the training's L_ls + L_d of
the rollouts from every state, every encoder and decoder frozen (the states of what is in view stay as trained;
LOOM's remembered slots are delta_l's own predictions and change with it); measured with ``train-pushed`` it gained
contact-contained plans and lost more dump plans (BENCHMARKS.md, "Ablation: delta_l refitted with train-pushed").
``parts = "both"`` refits the two together, D_r at its rate and delta_l at its own (``part_lr``), on the sum of the
two losses, so that D_r learns to read what the refitted delta_l predicts; it lost dump plans as well, so D_r
lagging delta_l was not the cause: the data's own dumps were (BENCHMARKS.md, same section).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint, save_checkpoint
from rdmemory.models.memory import rollout_sequence
from rdmemory.models.relational import RelationalDynamics
from rdmemory.training.dataset import SequenceDataset, collate
from rdmemory.training.loss import DecodeWeights, latent_rollout_loss, relation_loss, relation_pos_weight
from rdmemory.training.train import (
    LR_SCHEDULES,
    _differences,
    _resolve_device,
    _to,
    held_out,
    learning_rate,
    load_optimizer,
    load_split,
    resume_changes,
    save_optimizer,
)

# The modules each kind of refit trains (RelationalDynamics attribute names); everything else stays as trained.
REFIT_PARTS = {"relations": ("relation_decoder",), "dynamics": ("dynamics", "action_encoders", "relative_action")}
REFIT_PARTS["both"] = REFIT_PARTS["relations"] + REFIT_PARTS["dynamics"]
PART_LR = {"relations": 3e-3, "dynamics": 3e-4}  # RefitConfig.lr = 0 takes these; "both" each module its part's


@dataclass(frozen=True)
class RefitConfig:
    """What ``rdmemory refit`` does; the CLI flags are these fields, the defaults the recipe's opt-in stage's."""

    init: str  # the trained model: a run directory (its best/) or a checkpoint directory
    out: str  # the refit's run directory: last/ (resumable), best/ (lowest held-out loss of what is refitted)
    data: str = "data/train"  # the run's training data: split as ``train`` splits it, so use the run's seed
    extra_data: tuple[str, ...] = ()  # the run's extra_data
    # passes over the training episodes (a resumed run continues to this many); 3 of the recipe's 9120 training
    # episodes are about 1700 steps, the step count of the refit ablation's best row
    epochs: int = 3
    batch_size: int = 16  # episodes per optimiser step
    # Adam learning rate (peak under cosine); 0: each part's own, D_r 3e-3 (ten times the joint training's, which
    # gained twice the relation F1 of the training's own rate: BENCHMARKS.md, "Ablation: the D_r refit"), delta_l
    # 3e-4 (the training's); with parts = both a nonzero lr sets both parts
    lr: float = 0.0
    lr_schedule: str = "cosine"  # as ``train``'s: a short linear warm-up, a cosine decay to 5% of lr
    predicted: bool = True  # D_r's (not used by parts = dynamics): also fit the one-step predictions x'_t
    # share of the batches rolled out with follow_containers and follow_placements on, the memory as ``run``, ``eval
    # planning`` and the demo run it (``models.memory.next_state``); the others as ``eval relations`` (Table I) runs it.
    # Measured at 0.5: relation F1 and the tuning seeds' plans unchanged (BENCHMARKS.md), so 0. With parts = dynamics
    # or both: the share whose target states, what delta_l learns to predict, are the planner's memory's
    follow_share: float = 0.0
    relation_weighting: str = "sqrt"  # per-relation positive weights, as ``train``'s
    # give D_r ``PairGeometry`` (ModelConfig.box_pairs, so box_state: each state carries its cloud's box, moved by
    # D_p's predicted position change); D_r's own MLP starts as trained, the geometry branch at zero. Measured: +0.005
    # / +0.007 relation F1 on the tuning splits, but dump plans lost (BENCHMARKS.md), so off
    box_pairs: bool = False
    relation_latents: bool = True  # with box_pairs: keep D_r's MLP on the latents (off: PairGeometry alone)
    # what is refitted: "relations" (D_r, on the states and the one-step predictions), "dynamics" (delta_l and its
    # action encoders, on L_ls + L_d of the rollouts from every state, the decoders frozen: what the planner's
    # rollouts predict changes, the states of what is in view and what D_r reads from them do not) or "both" (the
    # two, on the sum of their losses, each part at its own rate when lr is 0)
    parts: str = "relations"
    pose_weight: float = 100.0  # with parts = dynamics or both: L_d's pose weight, as ``train``'s
    seed: int = 0  # the run's seed: the same validation episodes are held out; also the episode order
    val_fraction: float = 0.05  # the run's
    max_episodes: int = 0  # use at most this many episodes of each dataset (0: all)
    resume: bool = False  # continue from OUT/last; without it a used OUT is refused
    device: str = "auto"  # auto (cuda when there is one), cpu or cuda
    threads: int = 0  # torch CPU threads (0: torch's default)

    def __post_init__(self) -> None:
        if not self.init or not self.out:
            raise ValueError(f"init and out must name the model to refit and the refit's directory, got "
                             f"{self.init!r} and {self.out!r}")
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.parts not in REFIT_PARTS:
            raise ValueError(f"parts must be one of {tuple(REFIT_PARTS)}, got {self.parts!r}")
        if not (math.isfinite(self.lr) and self.lr >= 0):
            raise ValueError(f"lr must be > 0 (or 0: the part's own, {part_lr(self.parts, 0.0)}), got {self.lr}")
        if self.lr == 0 and self.parts in PART_LR:  # recorded as the rate it ran at; "both" keeps 0, each its own
            object.__setattr__(self, "lr", PART_LR[self.parts])
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.relation_weighting not in ("none", "sqrt"):
            raise ValueError(f"relation_weighting must be none or sqrt, got {self.relation_weighting!r}")
        if not 0.0 <= self.follow_share <= 1.0:
            raise ValueError(f"follow_share must be in [0, 1], got {self.follow_share}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.max_episodes < 0:
            raise ValueError(f"max_episodes must be >= 0 (0 = all), got {self.max_episodes}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")
        if self.parts != "relations" and (self.box_pairs or not self.relation_latents):
            raise ValueError(f"--box-pairs and --no-relation-latents are for --parts relations only, not --parts "
                             f"{self.parts}; leave them out")
        if not self.relation_latents and not self.box_pairs:
            raise ValueError("relation_latents off leaves D_r PairGeometry alone; pass --box-pairs too")


def part_lr(parts: str, lr: float) -> dict[str, float]:
    """The peak rate of each refitted part of ``REFIT_PARTS[parts]`` ("relations", "dynamics"): ``lr``, or with
    ``lr`` 0 the part's own (``PART_LR``), so that a joint refit ("both") moves D_r and delta_l each at the rate it
    was measured at alone."""
    own = [p for p in PART_LR if set(REFIT_PARTS[p]) <= set(REFIT_PARTS[parts])]
    return {p: lr or PART_LR[p] for p in own}


def with_box_pairs(model: RelationalDynamics, latents: bool = True) -> RelationalDynamics:
    """The same trained model with ``box_pairs`` (and ``box_state``) on: every trained tensor copied, D_r's
    ``PairGeometry`` new (its output zero, so the converted model predicts what the trained one did on the same
    latents). Without ``latents`` D_r's MLP on the latents is dropped (``ModelConfig.relation_latents``). A model
    that has box_pairs already is returned as it is."""
    if model.cfg.box_pairs:
        return model
    if model.cfg.box_relations:
        raise ValueError("a box_relations model decodes its own box for D_r; box_pairs reads the cloud's, choose one")
    converted = RelationalDynamics(replace(model.cfg, box_state=True, box_pairs=True, relation_latents=latents))
    missing, unexpected = converted.load_state_dict(model.state_dict(), strict=False)
    assert all(k.startswith("relation_decoder.geometry.") for k in missing), missing
    assert all(k.startswith("relation_decoder.mlp.") and not latents for k in unexpected), unexpected
    return converted.train(model.training).to(next(model.parameters()).device)


def _refitted(model: RelationalDynamics, parts: str) -> list[torch.nn.Module]:
    return [m for name in REFIT_PARTS[parts] if (m := getattr(model, name)) is not None]


def freeze_all_but(model: RelationalDynamics, parts: str = "relations", lr: float = 0.0) -> list[dict]:
    """Freeze every parameter but those of ``REFIT_PARTS[parts]``; returns theirs as optimiser parameter groups,
    one per part with its peak rate ``part_lr(parts, lr)`` under "lr" and "peak_lr". The model goes to eval mode
    (the frozen parts are used as at test time) with the refitted modules alone in train mode."""
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    groups = []
    for part, rate in part_lr(parts, lr).items():
        params = [p for m in _refitted(model, part) for p in m.parameters()]
        for p in params:
            p.requires_grad_(True)
        groups.append({"params": params, "lr": rate, "peak_lr": rate, "part": part})
    for m in _refitted(model, parts):
        m.train()
    return groups


def _frozen_rollout(model: RelationalDynamics, batch: dict[str, torch.Tensor], follow: bool) -> dict:
    """The batch rolled out without gradients as at test time (DOOM's clouds moved by D_p's own displacement; with
    ``follow`` the memory as the planner runs it, follow_containers and follow_placements on)."""
    with torch.no_grad():
        return rollout_sequence(model, batch, true_displacement=False, follow_containers=follow,
                                follow_placements=follow)


def refit_loss(model: RelationalDynamics, batch: dict[str, torch.Tensor], rel_pos_weight: torch.Tensor | None,
               predicted: bool = True, follow: bool = False, roll: dict | None = None) -> torch.Tensor:
    """D_r's cross entropy on the rolled-out states of a batch (``training.dataset.collate``), the rest frozen.

    The rollout (``_frozen_rollout``, or ``roll`` when given) runs without gradients: states (B, F, S, W) and, with
    ``predicted``, the one-step predictions x'_t of frames 1.. (B, F-1, S, W) are fixed inputs to D_r.
    """
    roll = roll or _frozen_rollout(model, batch, follow)
    loss = relation_loss(model.relation_decoder(roll["states"]), batch["relations"], roll["present"], rel_pos_weight)
    if predicted and roll["states"].shape[1] > 1:
        loss = loss + relation_loss(model.relation_decoder(roll["predicted"][:, 1:]), batch["relations"][:, 1:],
                                    roll["predicted_present"][:, 1:], rel_pos_weight)
    return loss


def dynamics_refit_loss(model: RelationalDynamics, batch: dict[str, torch.Tensor], rel_pos_weight: torch.Tensor | None,
                        pose_weight: float = 100.0, follow: bool = False, roll: dict | None = None) -> torch.Tensor:
    """L_ls + L_d (``training.loss.latent_rollout_loss``) of delta_l's rollouts from the states of a batch, which
    are rolled out without gradients (``_frozen_rollout``, or ``roll`` when given)."""
    roll = roll or _frozen_rollout(model, batch, follow)
    l_ls, l_d = latent_rollout_loss(model, batch, roll["states"], roll["present"],
                                    DecodeWeights(pose_weight, rel_pos_weight))
    return l_ls + l_d


def joint_refit_loss(model: RelationalDynamics, batch: dict[str, torch.Tensor], rel_pos_weight: torch.Tensor | None,
                     pose_weight: float = 100.0, predicted: bool = True, follow: bool = False) -> torch.Tensor:
    """D_r and delta_l refitted together ("both"): D_r's cross entropy on the rolled-out states (``refit_loss``)
    plus L_ls + L_d of delta_l's rollouts (``dynamics_refit_loss``), whose L_d trains D_r on delta_l's predictions
    as it moves, as the joint training does; one rollout serves both."""
    roll = _frozen_rollout(model, batch, follow)
    return (refit_loss(model, batch, rel_pos_weight, predicted, roll=roll)
            + dynamics_refit_loss(model, batch, rel_pos_weight, pose_weight, roll=roll))


def _frozen_state(model: RelationalDynamics, parts: str) -> dict[str, torch.Tensor]:
    prefixes = tuple(f"{name}." for name in REFIT_PARTS[parts])
    return {k: v for k, v in model.state_dict().items() if not k.startswith(prefixes)}


def refit(cfg: RefitConfig, progress: bool = True) -> dict:
    """Refit D_r (``cfg.parts``: or delta_l) of ``cfg.init``; returns the refit's record (also in
    ``OUT/last/train_state.json``)."""
    device = _resolve_device(cfg.device)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    out, source = Path(cfg.out), resolve_checkpoint(cfg.init)[1]
    last = out / "last"
    if (last / "train_state.json").exists() and not cfg.resume:
        raise ValueError(f"{out} already holds a refit; pass --resume to continue it, or another --out")
    model, source_record = load_checkpoint(source, map_location=str(device))  # checked before the data are read
    if cfg.box_pairs:
        model = with_box_pairs(model, cfg.relation_latents)
    start_epoch, record = 0, {"epochs": [], "train_config": asdict(cfg), "refit_of": source}
    resuming = cfg.resume and (last / "train_state.json").exists()
    if resuming:
        resumed, _ = load_checkpoint(last, map_location=str(device))
        if resumed.cfg != model.cfg:
            raise ValueError(f"{last}: the refit's model config differs from {source}'s in "
                             f"{_differences(asdict(resumed.cfg), asdict(model.cfg))}")
        model = resumed
    opt = torch.optim.Adam(freeze_all_but(model, cfg.parts, cfg.lr))
    # recorded: with parts = both and lr 0 the config alone does not say them
    rates = {group["part"]: group["peak_lr"] for group in opt.param_groups}
    if resuming:
        record = load_optimizer(last, opt)
        changed = resume_changes(record["train_config"], cfg)
        if record.get("part_lr", rates) != rates:
            changed = ", ".join(filter(None, [changed, f"part_lr: {record['part_lr']} -> {rates}"]))
        if changed:
            raise ValueError(f"{last}: --resume with other options than the refit's: {changed}; pass the refit's "
                             f"options (its last/train_state.json) or refit into another --out")
        record["train_config"] = asdict(cfg)
        start_epoch = int(record["next_epoch"])
    frozen = _frozen_state(model, cfg.parts)
    # The data are read once the refit's options and model are known good, so a bad --resume fails at once.
    samples, tr_idx, va_idx = load_split((cfg.data, *cfg.extra_data), cfg.max_episodes, cfg.val_fraction, cfg.seed,
                                         progress)
    if not tr_idx:
        raise ValueError(f"no episode left to refit on: {len(samples)} episode(s) in {[cfg.data, *cfg.extra_data]}, "
                         f"all held out by val_fraction {cfg.val_fraction}")

    rel_w = (relation_pos_weight([samples[i].relations for i in tr_idx]).to(device)
             if cfg.relation_weighting == "sqrt" else None)

    def loss_of(batch: dict[str, torch.Tensor], follow: bool) -> torch.Tensor:
        if cfg.parts == "dynamics":
            return dynamics_refit_loss(model, batch, rel_w, cfg.pose_weight, follow)
        if cfg.parts == "both":
            return joint_refit_loss(model, batch, rel_w, cfg.pose_weight, cfg.predicted, follow)
        return refit_loss(model, batch, rel_w, cfg.predicted, follow)

    n_ids = model.cfg.n_ids
    train_ds = SequenceDataset([samples[i] for i in tr_idx], n_ids, random_ids=True, seed=cfg.seed)
    val_loader = torch.utils.data.DataLoader(SequenceDataset([samples[i] for i in va_idx], n_ids, random_ids=False),
                                             batch_size=cfg.batch_size, collate_fn=collate)
    # What the trained model was, kept in the refit's checkpoints (so in exports): its directory and record.
    origin = {"refit": {"of": source, "parts": cfg.parts, "record": source_record}}
    best = record.get("best_val", float("inf"))
    unit = replace(cfg, lr=1.0)  # the schedule's shape; each parameter group scales it by its own peak rate
    for epoch in range(start_epoch, cfg.epochs):
        train_ds.set_key(cfg.seed, epoch)
        loader = torch.utils.data.DataLoader(train_ds, cfg.batch_size, shuffle=True, collate_fn=collate,
                                             generator=torch.Generator().manual_seed(cfg.seed * 1000 + epoch))
        t0, running = time.time(), 0.0
        bar = tqdm(loader, desc=f"refit {cfg.parts} epoch {epoch + 1}/{cfg.epochs}", disable=not progress)
        for step, batch in enumerate(bar):
            scale = learning_rate(unit, epoch * len(loader) + step, cfg.epochs * len(loader))
            for group in opt.param_groups:  # each part's schedule, scaled to its own peak
                group["lr"] = group["peak_lr"] * scale
            follow = bool(np.random.default_rng([cfg.seed, epoch, step]).random() < cfg.follow_share)
            loss = loss_of(_to(batch, device), follow)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"non-finite {cfg.parts} loss at refit epoch {epoch + 1} step {step}; lower "
                                         "--lr")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            value = float(loss.detach())
            running = 0.9 * running + 0.1 * value if step else value
            bar.set_postfix(loss=f"{running:.4f}")
        seconds = time.time() - t0
        for m in _refitted(model, cfg.parts):
            m.eval()
        memories = [(w, follow) for w, follow in ((1 - cfg.follow_share, False), (cfg.follow_share, True)) if w]
        losses = []
        with torch.no_grad():  # both memories, weighted by the share of the batches each had
            for b in val_loader:
                batch = _to(b, device)  # once per batch, whichever memories score it
                losses.append((sum(w * float(loss_of(batch, follow)) for w, follow in memories), len(b["ids"])))
        for m in _refitted(model, cfg.parts):
            m.train()
        val = sum(v * n for v, n in losses) / max(sum(n for _, n in losses), 1) if losses else float("nan")
        record["epochs"].append({"epoch": epoch + 1, "train_loss": running, "val_loss": val, "seconds": seconds,
                                 "samples_per_s": len(train_ds) / seconds})
        if val < best or not losses:
            best = val
            save_checkpoint(out / "best", model, {"epoch": epoch + 1, "val_loss": val, **origin})
        record.update(next_epoch=epoch + 1, best_val=best, part_lr=rates, episodes=len(samples),
                      val_episodes=len(va_idx), data=[cfg.data, *cfg.extra_data])
        save_checkpoint(last, model, {"epoch": epoch + 1, "val_loss": val, **origin})
        save_optimizer(last, opt, record)
        if progress:
            print(f"refit epoch {epoch + 1}: train {running:.4f} {held_out(val, bool(va_idx))} "
                  f"({len(train_ds) / seconds:.1f} episodes/s)", flush=True)
    assert all(torch.equal(v, frozen[k]) for k, v in _frozen_state(model, cfg.parts).items()), \
        "refit changed a frozen tensor"
    return record
