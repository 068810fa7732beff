"""``rdmemory train``: one loop for DOOM, LOOM, the Baseline and no-memory.

Seeded; a progress bar; TensorBoard curves in ``OUT/tb``; after every epoch ``OUT/last`` (weights,
optimizer state, epoch) is rewritten atomically and ``OUT/best`` keeps the lowest validation loss, so
``--resume`` continues a killed run from the last finished epoch. CPU by default, CUDA when present;
under ``torchrun`` (WORLD_SIZE > 1) the same command trains with DistributedDataParallel.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn
from tqdm import tqdm

from rdmemory.models.checkpoint import load_checkpoint, resolve_checkpoint, save_checkpoint
from rdmemory.models.config import MEMORIES, POINTCONV_PRESETS, ModelConfig
from rdmemory.models.relational import RelationalDynamics
from rdmemory.training.dataset import SequenceDataset, collate, load_samples
from rdmemory.training.loss import DecodeWeights, SequenceLoss, relation_pos_weight, sequence_loss
from rdmemory.vocabulary import Skill

if TYPE_CHECKING:
    from rdmemory.training.refit import RefitConfig

LR_SCHEDULES = ("constant", "cosine")
RELATION_WEIGHTINGS = ("none", "sqrt", "sqrt-pairs", "sqrt-pairs-max")
# What a resumed run may change; any other option must be the run's. Runs recorded before an option existed had
# its LEGACY_TRAIN_OPTIONS value.
RESUMABLE_CHANGES = ("epochs", "resume", "device", "threads", "out", "checkpoint_every")
LEGACY_TRAIN_OPTIONS = {"lr_schedule": "constant", "grad_clip": 0.0, "shift": 0.0, "relation_layers": 1,
                        "centred_clouds": False, "rotate": 0.0, "box_state": False, "pose_huber": 0.0,
                        "gated_dynamics": False, "actor_token": False,
                        "actor_weight": 1.0, "ema": 0.0, "layers": 2, "ff": 512, "pointconv": "default"}
WARMUP_STEPS = 100
EMA_DIR = "ema"  # under OUT/last: the weights' moving average of a run with TrainConfig.ema
COSINE_FLOOR = 0.05


def learning_rate(cfg: TrainConfig | RefitConfig, step: int, total_steps: int) -> float:
    """The learning rate of optimiser step ``step`` (0-based) of ``total_steps`` (epochs x steps per epoch): a
    function of the two alone, so a resumed run continues its schedule without any scheduler state.

    cosine: lr x warm x (floor + (1 - floor) (1 + cos(pi step / (total - 1))) / 2), warm rising linearly to 1 over
    the first min(WARMUP_STEPS, total / 10) steps; the decay runs from step 0, so the last step is at floor x lr.
    """
    if cfg.lr_schedule == "constant":
        return cfg.lr
    warm = min(1.0, (step + 1) / max(1, min(WARMUP_STEPS, total_steps // 10)))
    progress = min(1.0, step / max(total_steps - 1, 1))
    return cfg.lr * warm * (COSINE_FLOOR + (1 - COSINE_FLOOR) * 0.5 * (1 + math.cos(math.pi * progress)))


@dataclass(frozen=True)
class TrainConfig:
    """What ``rdmemory train`` does; the CLI flags are these fields. The defaults are the recipe's
    (``scripts/reproduce.sh``, ``configs/train.toml``): every shipped model is trained by them."""

    model: str = "doom"  # which memory: doom, loom, baseline or nomemory
    data: str = "data/train"  # dataset directory; a fixed share of its episodes is held out for validation
    # More dataset directories (e.g. data/train-carry); each is split into training and validation
    # episodes as ``data`` is, so ``data``'s validation episodes stay those of a run without them.
    extra_data: tuple[str, ...] = ()
    init: str = ""  # start from this checkpoint's weights (a fresh optimiser): fine-tuning, e.g. on extra_data
    # run directory: last/ (resumable; its train_state.json is the run's record), best/ (lowest validation loss), tb/
    out: str = "runs/doom"
    # passes over the training episodes (a resumed run continues to this many); from scratch, 20 beat 12 by
    # 0.02-0.03 F1 on the tuning splits (BENCHMARKS.md)
    epochs: int = 20
    # episodes per optimiser step. 8, twice the steps per epoch at about 1.15-1.35 times the epoch time on a CPU: from
    # scratch on 2000 episodes +0.012 to +0.032 F1 over 16 on the tuning splits (three seeds at 10 epochs, two at 20);
    # with lr 1e-3 as well it fell apart (BENCHMARKS.md, "Ablation: optimiser steps"). The shipped models used 16.
    batch_size: int = 8
    lr: float = 3e-4  # Adam learning rate (the peak one under the cosine schedule)
    # constant, or cosine: a linear warm-up over the first 100 steps (a tenth of a shorter run) and a cosine decay
    # to 5% of lr at the run's last step (``learning_rate``; a run resumed to more epochs stretches it). With
    # grad_clip 100, cosine beat constant by 0.012 / 0.007 F1 on the tuning splits at 12 epochs.
    lr_schedule: str = "cosine"
    # clip the gradient's global norm to this before each step (0: no clipping); a trained DOOM's is 100-300
    grad_clip: float = 100.0
    # Augmentation (not in the paper): shift each training sequence by one uniform (dx, dy) in [-shift, shift]
    # metres, at most 0.5; no label changes, as every relation is a rule on boxes relative to each other
    shift: float = 0.0
    # Augmentation (not in the paper): with this probability turn a training sequence by 1-3 quarter turns about
    # the table's centre, the directional labels renamed (``training.dataset.rotated``): a camera seen from the
    # side, and the front / behind pairs that the training view makes rare and narrow become left / right ones;
    # measured at 0.75: -0.07 F1 on the tuning splits (BENCHMARKS.md), so off
    rotate: float = 0.0
    seed: int = 0  # initial weights, the episode order and the random IDs
    resume: bool = False  # continue from OUT/last (weights, optimiser, epoch); without it a used OUT is refused
    # also write OUT/last every this many optimiser steps within an epoch (0: at epoch ends only), so a stopped run
    # loses minutes, not an epoch (an epoch of the recipe is about 13 minutes on one CPU thread); a run resumed
    # from such a point skips the batches already taken and draws what the uninterrupted run would
    checkpoint_every: int = 100
    device: str = "auto"  # auto (cuda when there is one), cpu or cuda
    val_fraction: float = 0.05  # share of the episodes held out for validation
    max_episodes: int = 0  # use at most this many episodes of each dataset (0: all)
    pose_weight: float = 100.0  # weight of the D_p squared error beside the cross entropies (100: decimetres)
    # Not in the paper: with this > 0 (m), D_p's error past it per coordinate counts linearly (Huber; 0: squared).
    # With the squared error, the 2% of a trained DOOM's object-frames that D_p misses by more than 20 cm (among
    # them objects that fell off the table) make about 70% of the pose loss on train, and the pose
    # loss about 90% of the whole. Measured and off: at 0.05 the typical pose is nearer, but relation F1 falls on
    # two seeds and `inside` most (BENCHMARKS.md, "The pose loss's outliers; ...").
    pose_huber: float = 0.0
    # Not in the paper: in L_d, the slots acted on since the rollout's start count this many times in the pose and
    # relation means (1: every slot alike); see training/loss.py. Measured at 4 and off: relation F1 -0.009 / -0.014
    # and -0.003 / +0.002 on the tuning splits, the acted-on object placed worse (BENCHMARKS.md, "Ablation: the
    # acted-on object marked or weighted; ...")
    actor_weight: float = 1.0
    # Not in the paper (as diffusion_policy does): keep an exponential moving average of the weights, this decay per
    # optimiser step (0: off; 0.995 averages over about the last 200 steps). Validation, best/ and so the export read
    # the average; last/ keeps the optimised weights for --resume and the average in last/ema. Measured at 0.995 and
    # off: relation F1 -0.032 / -0.039 and -0.001 / +0.003 on two seeds (BENCHMARKS.md, "Ablation: optimiser steps")
    ema: float = 0.0
    # Per-relation positive weights of the relation cross entropy: none, sqrt (sqrt of negatives / positives
    # in the training data, so rare relations count more), or sqrt-pairs (the same, with the pairs that have an
    # environment segment and the pairs of two objects weighed apart; training/loss.py: the contact of two objects
    # is learnt, `inside` weighs less and is lost, -0.044 / -0.068 and +0.009 / +0.016 F1 on two seeds; off), or
    # sqrt-pairs-max (each kind's weight no lower than sqrt's, so `inside` keeps its weight; at batch 8 -0.040 /
    # -0.046 and +0.003 / +0.009 F1 on two seeds; off)
    relation_weighting: str = "sqrt"
    relative_action: bool = False  # ModelConfig.relative_action (not in the paper)
    push_target: bool = False  # ModelConfig.push_target: a push's token reads its target in the world (not in paper)
    # ModelConfig.gated_dynamics: delta_l takes a gated step per token (not in the paper; the recipe's: +0.02-0.05
    # relation F1 on two seeds, BENCHMARKS.md, "Ablation: a gated step in delta_l")
    gated_dynamics: bool = True
    # ModelConfig.actor_token: delta_l reads the acted-on object's token with a learned vector added (not in the paper;
    # off: no gain on two seeds, BENCHMARKS.md, "Ablation: the acted-on object marked or weighted; ...")
    actor_token: bool = False
    extent_token: bool = False  # ModelConfig.extent_token: each token also sees its cloud's extent (not in the paper)
    relation_layers: int = 1  # ModelConfig.relation_layers: hidden layers of D_r (the authors' code: 2)
    # Capacity. A trained model scores on its own training scenes as on held-out ones (BENCHMARKS.md, *The viewpoint
    # and the training scenes*), yet more of it did not raise relation F1 from scratch on 2000 episodes: ff 2048
    # -0.003 / -0.008, pointconv reference -0.004 / -0.003 (both with a lower validation loss, mostly the pose term),
    # layers 4 -0.042 / -0.059 (BENCHMARKS.md, "Ablation: capacity"). So the defaults stay.
    layers: int = 2  # ModelConfig.layers: transformer layers of E and of delta_l each (the authors' code: 2)
    ff: int = 512  # ModelConfig.ff: the transformers' feed-forward width (the authors' code: 2048)
    pointconv: str = "default"  # ModelConfig.pointconv by name: default or reference (POINTCONV_PRESETS)
    box_relations: bool = False  # ModelConfig.box_relations: D_r also reads each segment's decoded box (not in paper)
    centred_clouds: bool = False  # ModelConfig.centred_clouds: E_p reads clouds in their own frame (not in the paper)
    box_state: bool = False  # ModelConfig.box_state: each segment's state holds its cloud's box (not in the paper)
    # DOOM: move remembered clouds by D_p's predicted displacement in training too (not the true one)
    predicted_displacement: bool = False
    threads: int = 0  # torch CPU threads (0: torch's default)

    def __post_init__(self) -> None:
        if self.model not in MEMORIES:
            raise ValueError(f"model must be one of {MEMORIES}, got {self.model!r}")
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.max_episodes < 0:
            raise ValueError(f"max_episodes must be >= 0 (0 = all), got {self.max_episodes}")
        if self.relation_layers < 1:
            raise ValueError(f"relation_layers must be >= 1, got {self.relation_layers}")
        if self.layers < 1:
            raise ValueError(f"layers must be >= 1, got {self.layers}")
        if self.ff < 1:
            raise ValueError(f"ff must be >= 1, got {self.ff}")
        if self.pointconv not in POINTCONV_PRESETS:
            raise ValueError(f"pointconv must be one of {tuple(POINTCONV_PRESETS)}, got {self.pointconv!r}")
        if not (math.isfinite(self.pose_huber) and self.pose_huber >= 0):
            raise ValueError(f"pose_huber must be >= 0 m (0 = squared error), got {self.pose_huber}")
        if not (math.isfinite(self.actor_weight) and self.actor_weight >= 1):
            raise ValueError(f"actor_weight must be >= 1 (1 = every slot alike), got {self.actor_weight}")
        if not 0.0 <= self.ema < 1.0:
            raise ValueError(f"ema must be a decay in [0, 1) (0 = off), got {self.ema}")
        if self.checkpoint_every < 0:
            raise ValueError(f"checkpoint_every must be >= 0 steps (0 = epoch ends only), got {self.checkpoint_every}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if not (math.isfinite(self.grad_clip) and self.grad_clip >= 0):
            raise ValueError(f"grad_clip must be >= 0 (0 = off), got {self.grad_clip}")
        if not 0.0 <= self.shift <= 0.5:
            raise ValueError(f"shift must be in [0, 0.5] metres, got {self.shift}")
        if not 0.0 <= self.rotate <= 1.0:
            raise ValueError(f"rotate must be a probability in [0, 1], got {self.rotate}")
        if self.relation_weighting not in RELATION_WEIGHTINGS:
            raise ValueError(f"relation_weighting must be one of {RELATION_WEIGHTINGS}, "
                             f"got {self.relation_weighting!r}")
        if self.predicted_displacement and self.model != "doom":
            raise ValueError(f"predicted_displacement moves DOOM's remembered clouds; model is {self.model!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"device must be auto, cpu or cuda, got {self.device!r}")


def _differences(have: dict, want: dict) -> str:
    """'field: run's -> requested' for every field where two config dicts differ."""
    return ", ".join(f"{k}: {have.get(k)!r} -> {want.get(k)!r}" for k in sorted(set(have) | set(want))
                     if have.get(k) != want.get(k))


def resume_changes(stored: dict, cfg: TrainConfig | RefitConfig) -> str:
    """What ``cfg`` changes of a run's recorded options (``_differences``), leaving out RESUMABLE_CHANGES."""
    requested = json.loads(json.dumps(asdict(cfg)))  # tuples as the JSON record holds them: lists
    fixed = [k for k in requested if k not in RESUMABLE_CHANGES]
    return _differences({k: stored.get(k) for k in fixed}, {k: requested[k] for k in fixed})


def held_out(val: float, held: bool = True) -> str:
    """A held-out loss as progress lines print it; ``held`` False: the run holds no episodes out (val_fraction 0,
    or too few episodes), so there is no loss to print (a NaN loss of held-out episodes prints as nan)."""
    return f"val {val:.4f}" if held else "val - (no episodes held out)"


def _resolve_device(name: str) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda requested but torch sees no CUDA device")
    return torch.device(name)


def _to(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def save_optimizer(path: Path, opt: torch.optim.Optimizer, state: dict) -> None:
    tensors, steps = {}, {}
    for i, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v) and v.dim() > 0:
                tensors[f"{i}.{k}"] = v.detach().cpu().contiguous()
            else:
                steps[f"{i}.{k}"] = float(v)
    save_file(tensors, str(path / "optimizer.safetensors.tmp"))
    (path / "train_state.json.tmp").write_text(json.dumps({**state, "optimizer_scalars": steps}, indent=2))
    os.replace(path / "optimizer.safetensors.tmp", path / "optimizer.safetensors")
    os.replace(path / "train_state.json.tmp", path / "train_state.json")


def _save_ema(last: Path, ema: AveragedModel | None, meta: dict, record: dict) -> None:
    """The weights' moving average into ``last/ema`` (a checkpoint of its own), its update count into ``record``,
    before ``save_optimizer`` writes the record: a run resumed from ``last`` continues the average it saved."""
    if ema is not None:
        save_checkpoint(last / EMA_DIR, ema.module, meta)
        record["ema_updates"] = int(ema.n_averaged)


def load_optimizer(path: Path, opt: torch.optim.Optimizer) -> dict:
    state = json.loads((path / "train_state.json").read_text())
    tensors = load_file(str(path / "optimizer.safetensors"))
    sd = opt.state_dict()
    per: dict[int, dict] = {}
    for key, v in tensors.items():
        i, k = key.split(".", 1)
        per.setdefault(int(i), {})[k] = v
    for key, v in state.pop("optimizer_scalars").items():
        i, k = key.split(".", 1)
        per.setdefault(int(i), {})[k] = torch.tensor(v)
    sd["state"] = per
    opt.load_state_dict(sd)
    return state


def split_train_val(n: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic episode split; at least one validation episode when val_fraction > 0."""
    order = np.random.default_rng(seed).permutation(n)
    n_val = 0 if val_fraction == 0 else max(1, int(round(n * val_fraction)))
    return np.sort(order[n_val:]), np.sort(order[:n_val])


def load_split(roots: tuple[str, ...], max_episodes: int, val_fraction: float, seed: int, progress: bool = True
               ) -> tuple[list, list[int], list[int]]:
    """The samples of every dataset directory in ``roots`` with the indices of the training and the validation
    episodes; each directory is split by ``split_train_val``, so a run with more directories keeps the first's
    validation episodes, and a refit of a run (same seed) holds out the run's."""
    samples, tr_idx, va_idx = [], [], []
    for root in roots:
        part = load_samples(root, max_episodes or None, progress=progress)
        tr, va = split_train_val(len(part), val_fraction, seed)
        tr_idx += [len(samples) + int(i) for i in tr]
        va_idx += [len(samples) + int(i) for i in va]
        samples += part
    return samples, tr_idx, va_idx


@torch.no_grad()
def validation_loss(model: RelationalDynamics, loader, device: torch.device,
                    weights: DecodeWeights, predicted_displacement: bool = False) -> float:
    model.eval()
    total, n = 0.0, 0
    for batch in loader:
        loss, _ = sequence_loss(model, _to(batch, device), weights, predicted_displacement)
        total += float(loss) * len(batch["ids"])
        n += len(batch["ids"])
    model.train()
    return total / max(n, 1)


def _init_from(path: str, model_cfg: ModelConfig, device: torch.device) -> tuple[RelationalDynamics, list[str]]:
    """A model of ``model_cfg`` starting from the weights of checkpoint dir ``path``; also the tensors left fresh.

    The checkpoint may be of another memory kind (a Baseline started from a DOOM model): the memories
    share every tensor but the Baseline's history MLP, which then starts fresh. A model without the relative
    action embedding may start one with it (``--relative-action``): the embedding starts fresh with its last
    layer at zero, so the model starts out predicting what the checkpoint does. So may a model without the push
    target (``--push-target``): the push encoder's weights on the two new inputs start at zero; and one without
    the actor vectors (``--actor-token``), which start at zero. Any other difference of config is an error.
    """
    source = load_checkpoint(path, map_location=str(device))[0]
    grows = model_cfg.relative_action and not source.cfg.relative_action
    grows_target = model_cfg.push_target and not source.cfg.push_target
    allowed = replace(source.cfg, memory=model_cfg.memory, relative_action=source.cfg.relative_action or grows,
                      push_target=source.cfg.push_target or grows_target,
                      actor_token=source.cfg.actor_token or model_cfg.actor_token)
    if allowed != model_cfg:
        hint = {(False, True): "; a checkpoint trained without the gated delta_l is fine-tuned with "
                               "--no-gated-dynamics",
                (True, False): "; a checkpoint trained with the gated delta_l is fine-tuned with --gated-dynamics"
                }.get((allowed.gated_dynamics, model_cfg.gated_dynamics), "")
        raise ValueError(f"--init {path}: the checkpoint's model config differs from the requested one in "
                         f"{_differences(asdict(allowed), asdict(model_cfg))}{hint}")
    if source.cfg == model_cfg:
        return source, []
    model = RelationalDynamics(model_cfg).to(device)
    own = model.state_dict()
    first = f"action_encoders.{int(Skill.PUSH)}.mlp.0.weight"  # (hidden, 3), grown to (hidden, 5)
    shared = {k: v for k, v in source.state_dict().items() if k in own and not (grows_target and k == first)}
    model.load_state_dict(shared, strict=False)
    if grows_target:
        with torch.no_grad():
            w = source.state_dict()[first]
            own_first = model.action_encoders[int(Skill.PUSH)].mlp[0].weight
            own_first.zero_()
            own_first[:, : w.shape[1]] = w
        shared[first] = w
    if grows:
        with torch.no_grad():
            for mlp in model.relative_action:
                mlp[-1].weight.zero_()
                mlp[-1].bias.zero_()
    return model, sorted(set(own) - set(shared))


def train(cfg: TrainConfig, model_cfg: ModelConfig | None = None, progress: bool = True) -> dict:
    """Train one model; returns the training record (also in ``OUT/last/train_state.json``)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    device = _resolve_device(cfg.device)
    if world > 1:
        import torch.distributed as dist

        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
            torch.cuda.set_device(device)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed + rank)
    out = Path(cfg.out)
    last = out / "last"
    model_cfg = model_cfg or ModelConfig(memory=cfg.model, relative_action=cfg.relative_action,
                                         extent_token=cfg.extent_token, box_relations=cfg.box_relations,
                                         relation_layers=cfg.relation_layers, centred_clouds=cfg.centred_clouds,
                                         box_state=cfg.box_state, push_target=cfg.push_target,
                                         gated_dynamics=cfg.gated_dynamics, actor_token=cfg.actor_token,
                                         layers=cfg.layers, ff=cfg.ff, pointconv=POINTCONV_PRESETS[cfg.pointconv])
    if model_cfg.memory != cfg.model:
        raise ValueError(f"model config memory {model_cfg.memory!r} differs from --model {cfg.model!r}")

    start_epoch, start_step, record = 0, 0, {"epochs": [], "train_config": asdict(cfg)}
    if cfg.resume and (last / "train_state.json").exists():
        model, _ = load_checkpoint(last, map_location=str(device))
        if model.cfg != model_cfg:
            raise ValueError(f"{last}: the run's model config differs from the requested one in "
                             f"{_differences(asdict(model.cfg), asdict(model_cfg))}; pass the run's options")
        model.train()
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        record = load_optimizer(last, opt)
        changed = resume_changes({**LEGACY_TRAIN_OPTIONS, **record.get("train_config", {})}, cfg)
        if changed:
            raise ValueError(f"{last}: --resume with other training options than the run's: {changed}; pass the "
                             f"run's options (its last/train_state.json) or train into another --out")
        record["train_config"] = asdict(cfg)
        start_epoch, start_step = int(record["next_epoch"]), int(record.pop("next_step", 0))
    else:
        if (last / "train_state.json").exists() and not cfg.resume:
            raise ValueError(f"{out} already holds a run; pass --resume to continue it, or another --out")
        if cfg.init:  # a checkpoint, or a run directory (its best/)
            path = resolve_checkpoint(cfg.init)[1]
            model, fresh = _init_from(path, model_cfg, device)
            record["init"] = {"from": path, "fresh": fresh}
            model.train()
        else:
            model = RelationalDynamics(model_cfg).to(device)
        opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    # The data are read once the run's options and model are known good, so a bad --resume fails at once.
    samples, tr_idx, va_idx = load_split((cfg.data, *cfg.extra_data), cfg.max_episodes, cfg.val_fraction, cfg.seed,
                                         progress and rank == 0)
    if not tr_idx:
        raise ValueError(f"no episode left to train on: {len(samples)} episode(s) in {[cfg.data, *cfg.extra_data]}, "
                         f"all held out for validation by val_fraction {cfg.val_fraction}; generate more episodes "
                         "or lower --val-fraction")
    train_ds = SequenceDataset([samples[i] for i in tr_idx], model_cfg.n_ids, random_ids=True,
                               seed=cfg.seed + rank, shift=cfg.shift, rotate=cfg.rotate)
    val_ds = SequenceDataset([samples[i] for i in va_idx], model_cfg.n_ids, random_ids=False)

    rel_w = None
    if cfg.relation_weighting != "none":
        per_kind = cfg.relation_weighting.startswith("sqrt-pairs")
        env = [samples[i].env for i in tr_idx] if per_kind else None
        rel_w = relation_pos_weight([samples[i].relations for i in tr_idx], env=env,
                                    at_least_pooled=cfg.relation_weighting == "sqrt-pairs-max").to(device)
        record["relation_pos_weight"] = np.round(rel_w.cpu().numpy().astype(float), 3).tolist()
    weights = DecodeWeights(cfg.pose_weight, rel_w, cfg.pose_huber, cfg.actor_weight)
    net: torch.nn.Module = SequenceLoss(model, weights, cfg.predicted_displacement)
    if world > 1:
        # Per-skill dynamics and the Baseline's history MLP sit out some batches: unused parameters.
        net = torch.nn.parallel.DistributedDataParallel(net, find_unused_parameters=True)

    ema = None
    if cfg.ema:
        ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(cfg.ema))
        if start_epoch or start_step:  # a resumed run continues its average, not a fresh copy of the weights
            ema.module.load_state_dict(load_checkpoint(last / EMA_DIR, map_location=str(device))[0].state_dict())
            ema.n_averaged.fill_(int(record.get("ema_updates", 1)))
    averaged = model if ema is None else ema.module  # what validation, best/ and the export read

    writer = None
    if rank == 0:
        from torch.utils.tensorboard import SummaryWriter

        steps_per_epoch = math.ceil(math.ceil(len(train_ds) / world) / cfg.batch_size)
        writer = SummaryWriter(str(out / "tb"), purge_step=start_epoch * steps_per_epoch + start_step)
    val_loader = torch.utils.data.DataLoader(val_ds, batch_size=cfg.batch_size, collate_fn=collate)
    best = record.get("best_val", float("inf"))
    origin = {"init": record["init"]} if "init" in record else {}  # kept in the checkpoints, so in exports too
    for epoch in range(start_epoch, cfg.epochs):
        train_ds.set_key(cfg.seed, epoch, rank)
        if world > 1:
            sampler = torch.utils.data.DistributedSampler(train_ds, world, rank, seed=cfg.seed)
            sampler.set_epoch(epoch)
            order = list(sampler)
        else:
            order = torch.randperm(len(train_ds), generator=torch.Generator().manual_seed(cfg.seed * 1000 + epoch))
            order = order.tolist()
        batches = [order[i:i + cfg.batch_size] for i in range(0, len(order), cfg.batch_size)]
        n_steps, first = len(batches), start_step if epoch == start_epoch else 0
        loader = torch.utils.data.DataLoader(train_ds, batch_sampler=batches[first:], collate_fn=collate)
        t0, seen, running = time.time(), 0, 0.0
        bar = tqdm(loader, desc=f"{cfg.model} epoch {epoch + 1}/{cfg.epochs}", initial=first, total=n_steps,
                   disable=not progress or rank != 0)
        for step, batch in enumerate(bar, start=first):
            gstep = epoch * n_steps + step
            lr = learning_rate(cfg, gstep, cfg.epochs * n_steps)
            for group in opt.param_groups:
                group["lr"] = lr
            batch = _to(batch, device)
            loss, parts = net(batch)
            if not torch.isfinite(loss):
                raise FloatingPointError(
                    f"non-finite loss at epoch {epoch + 1} step {step} training on {[cfg.data, *cfg.extra_data]}: "
                    f"{parts}; the data were checked finite when read, so the optimisation diverged: lower --lr "
                    "or --pose-weight, or --resume from the last good epoch")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip:
                grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip))
                if writer is not None:
                    writer.add_scalar("train/grad_norm", grad_norm, gstep)
            opt.step()
            if ema is not None:
                ema.update_parameters(model)
            seen += len(batch["ids"])
            value = float(loss.detach())
            running = 0.9 * running + 0.1 * value if step > first else value
            bar.set_postfix(loss=f"{running:.3f}")
            if writer is not None:
                writer.add_scalar("train/loss", value, gstep)
                writer.add_scalar("train/lr", lr, gstep)
                for k, v in parts.items():
                    writer.add_scalar(f"train/{k}", v, gstep)
            if rank == 0 and cfg.checkpoint_every and (step + 1) % cfg.checkpoint_every == 0 and step + 1 < n_steps:
                save_checkpoint(last, model, {"epoch": epoch, "step": step + 1, **origin})
                _save_ema(last, ema, {"epoch": epoch, "step": step + 1, **origin}, record)
                save_optimizer(last, opt, {**record, "next_epoch": epoch, "next_step": step + 1, "best_val": best,
                                           "episodes": len(samples), "data": [cfg.data, *cfg.extra_data]})
        seconds = time.time() - t0
        if rank == 0:
            val = (validation_loss(averaged, val_loader, device, weights, cfg.predicted_displacement)
                   if len(val_ds) else float("nan"))
            entry = {"epoch": epoch + 1, "train_loss": running, "val_loss": val, "seconds": seconds,
                     "samples_per_s": seen * world / seconds, "frames_per_s":
                     sum(samples[i].points.shape[0] for i in tr_idx) / seconds if world == 1 else None}
            record["epochs"].append(entry)
            writer.add_scalar("val/loss", val, epoch + 1)
            writer.add_scalar("train/samples_per_s", entry["samples_per_s"], epoch + 1)
            if val < best or not len(val_ds):
                best = val
                save_checkpoint(out / "best", averaged, {"epoch": epoch + 1, "val_loss": val, **origin})
            record.update(next_epoch=epoch + 1, best_val=best, episodes=len(samples), val_episodes=len(val_ds),
                          data=[cfg.data, *cfg.extra_data])
            save_checkpoint(last, model, {"epoch": epoch + 1, "val_loss": val, **origin})
            _save_ema(last, ema, {"epoch": epoch + 1, "val_loss": val, **origin}, record)
            save_optimizer(last, opt, record)
            if progress:
                print(f"epoch {epoch + 1}: train {running:.4f} {held_out(val, len(val_ds) > 0)} "
                      f"({entry['samples_per_s']:.1f} episodes/s)", flush=True)
    if writer is not None:
        writer.close()
    if world > 1:
        torch.distributed.destroy_process_group()
    return record
