"""The paper's loss L = L_c + L_ls + L_d (Approach, "Training details").

- L_c: relation / pose / environment-identity losses of the (memory-augmented) state x_t at every step.
- L_ls: sum over start steps t and later steps t+x of ||x_{t+x} - x'_{t+x}||^2, x' rolled out from x_t
  through the executed actions by delta.
- L_d: the same decoding losses on every rolled-out x'_{t+x}.

CE is binary cross entropy (the decoders are sigmoids). Positions are in metres, so the squared pose error
is scaled by ``pose_weight`` (100 = squared error in decimetres) to sit beside the cross entropies;
the paper weights all terms 1 and does not say its units.

Relations are rare to very rare (boundary and inside hold for about 0.5% of ordered pairs, below 2%), and
with equal weights the decoder learns never to predict them. ``relation_pos_weight`` gives each relation's
positives the weight sqrt(negatives / positives) of the training labels, capped (``--relation-weighting
sqrt``); the paper does not say how it handles the imbalance. ``--relation-weighting sqrt-pairs`` counts the
pairs with an environment segment (the table, the shelf) apart from the pairs of two objects, each kind with its
own weights: `contact` holds for most pairs with the table and few of two objects, so one weight over both
leaves the contact of two objects as rare as it is and barely weighed. ``sqrt-pairs-max`` weighs each kind's
positives by the larger of its own weight and the pooled one, so splitting only ever raises a weight: `inside`,
which only pairs of two objects have and which is less rare among them than among all pairs, keeps its pooled
weight, where ``sqrt-pairs`` lowers it.

In L_d, the object an action moves is one slot among four to seven, and the others' poses and relations are
copies of the state's; ``actor_weight`` > 1 counts the slots acted on since the rollout's start that many times
in L_d's means (pose, and relations of the pairs they are in), so delta's error where the scene changes is not
averaged away (not in the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from rdmemory.models.memory import rollout_sequence
from rdmemory.models.relational import RelationalDynamics


@dataclass(frozen=True)
class DecodeWeights:
    """How the decoding losses are weighed, the same in L_c and L_d.

    pose_weight: the D_p squared error's weight beside the cross entropies (100: decimetres);
    rel_pos_weight: (9,) D_r's positive weight per relation, or (2, 9) per pair kind (``relation_pos_weight``),
    None for 1;
    pose_huber: see ``pose_error``;
    actor_weight: in L_d, the weight of the slots acted on since the rollout's start (the others weigh 1).
    """

    pose_weight: float = 100.0
    rel_pos_weight: torch.Tensor | None = None
    pose_huber: float = 0.0
    actor_weight: float = 1.0


def _masked_mean(values: torch.Tensor, mask: torch.Tensor, weight: torch.Tensor | None = None) -> torch.Tensor:
    """Mean of ``values`` (mask shape + trailing dims) over masked entries, weighted by ``weight`` (mask's shape)
    where given; 0 when none."""
    m = mask.to(values.dtype)
    if weight is not None:
        m = m * weight
    while m.dim() < values.dim():
        m = m.unsqueeze(-1)
    m = m.expand_as(values)
    return (values * m).sum() / m.sum().clamp_min(1.0)


def relation_pos_weight(relations: list[np.ndarray], cap: float = 10.0, env: list[np.ndarray] | None = None,
                        at_least_pooled: bool = False) -> torch.Tensor:
    """(9,) weights sqrt(neg / pos) per relation, in [1, cap], from label arrays (T, S, S, 9) (diagonal
    excluded). A relation never positive gets ``cap``. With ``env`` (each array's (S,) environment flags): (2, 9),
    row 0 over the pairs of two objects, row 1 over the pairs with an environment segment (``pair_kind``);
    ``at_least_pooled``: each row no lower than the weights over all pairs together."""
    if at_least_pooled and env is None:
        raise ValueError("at_least_pooled compares the weights per pair kind with the pooled ones; it needs env")
    kinds = 1 if env is None else 2
    pos, total = np.zeros((kinds, relations[0].shape[-1])), np.zeros((kinds, 1))
    for n, r in enumerate(relations):
        off = ~np.eye(r.shape[1], dtype=bool)
        kind = np.zeros(off.shape, np.int64) if env is None else pair_kind(np.asarray(env[n], bool))
        for k in range(kinds):
            sel = off & (kind == k)
            pos[k] += r[:, sel].sum(axis=(0, 1))
            total[k] += r.shape[0] * int(sel.sum())
    if at_least_pooled:
        pos = np.concatenate([pos, pos.sum(0, keepdims=True)])  # (3, 9): objects, environment, all pairs
        total = np.concatenate([total, total.sum(0, keepdims=True)])
    ratio = np.where(pos > 0, (total - pos) / np.maximum(pos, 1), np.inf)
    weight = np.clip(np.sqrt(ratio), 1.0, cap)
    if at_least_pooled:
        weight = np.maximum(weight[:2], weight[2])  # rows: objects, environment; the pooled row the floor
    weight = torch.tensor(weight, dtype=torch.float32)
    return weight[0] if env is None else weight


def pair_kind(env: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
    """(..., S) environment flags -> (..., S, S) 1 where either segment of the pair is the environment, else 0."""
    either = env[..., :, None] | env[..., None, :]
    return either.astype(np.int64) if isinstance(either, np.ndarray) else either.long()


def relation_loss(logits: torch.Tensor, relations: torch.Tensor, present: torch.Tensor,
                  rel_pos_weight: torch.Tensor | None = None, slot_weight: torch.Tensor | None = None,
                  env: torch.Tensor | None = None) -> torch.Tensor:
    """D_r's cross entropy, mean over the ordered pairs of distinct present slots.

    logits, relations: (..., S, S, 9); present: (..., S); rel_pos_weight: (9,), or (2, 9) per pair kind
    (``relation_pos_weight`` with env), which needs env: (B, S) environment flags, the batch's leading axis;
    slot_weight: (..., S), a pair weighing as the heavier of its two slots (None: all 1).
    """
    s = present.shape[-1]
    eye = torch.eye(s, dtype=torch.bool, device=present.device)
    pairs = present.unsqueeze(-1) & present.unsqueeze(-2) & ~eye  # (..., S, S)
    if rel_pos_weight is not None and rel_pos_weight.dim() == 2:
        if env is None:
            raise ValueError("positive weights per pair kind need the segments' environment flags (env)")
        kind = pair_kind(env.bool())  # (B, S, S)
        kind = kind.view(kind.shape[0], *([1] * (logits.dim() - 4)), s, s)  # over any axes between B and the pair
        rel_pos_weight = rel_pos_weight[kind]  # (B, ..., S, S, 9)
    rel = F.binary_cross_entropy_with_logits(logits, relations, reduction="none", pos_weight=rel_pos_weight)
    pair_weight = None
    if slot_weight is not None:
        pair_weight = torch.maximum(slot_weight.unsqueeze(-1), slot_weight.unsqueeze(-2))  # (..., S, S)
    return _masked_mean(rel, pairs, pair_weight)


def pose_error(pred: torch.Tensor, target: torch.Tensor, huber: float = 0.0) -> torch.Tensor:
    """(..., D) -> (...): the squared error summed over the last axis; with ``huber`` > 0 (m), each coordinate's
    error past ``huber`` counts linearly (Huber, scaled to equal the squared error up to ``huber``)."""
    if huber <= 0:
        return (pred - target).square().sum(-1)
    return 2 * F.huber_loss(pred, target, reduction="none", delta=huber).sum(-1)


def decode_loss(model: RelationalDynamics, x: torch.Tensor, present: torch.Tensor, pose: torch.Tensor,
                relations: torch.Tensor, env: torch.Tensor, weights: DecodeWeights = DecodeWeights(),
                size: torch.Tensor | None = None, slot_weight: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor]:
    """Decoding losses of latents x (B, S, W) on the slots ``present`` (B, S).

    pose: (B, S, 3); relations: (B, S, S, 9) in {0, 1}; env: (B, S) in {0, 1};
    size: (B, S, 3) box half-sizes, for the box loss of a ``box_relations`` model (weighted as the pose's);
    slot_weight: (B, S) each slot's weight in the pose and relation means (None: all 1).
    """
    out = model.decode(x)
    env_l = F.binary_cross_entropy_with_logits(out["env"], env, reduction="none")
    pose_l = pose_error(out["pose"], pose, weights.pose_huber)
    parts = {"relations": relation_loss(out["relations"], relations, present, weights.rel_pos_weight, slot_weight,
                                        env),
             "env": _masked_mean(env_l, present),
             "pose": weights.pose_weight * _masked_mean(pose_l, present, slot_weight)}
    if "box" in out:
        if size is None:
            raise ValueError("a box_relations model needs the box half-sizes (batch['size'])")
        box_l = pose_error(out["box"], torch.cat([pose, size], dim=-1), weights.pose_huber)
        parts["box"] = weights.pose_weight * _masked_mean(box_l, present)
    return parts


def latent_rollout_loss(model: RelationalDynamics, batch: dict[str, torch.Tensor], states: torch.Tensor,
                        present: torch.Tensor, weights: DecodeWeights = DecodeWeights()
                        ) -> tuple[torch.Tensor, torch.Tensor]:
    """(L_ls, L_d): x' rolled out by delta from every state x_t through the executed actions, scored against the
    states x_{t+x} (L_ls) and decoded against the labels of frame t+x (L_d).

    states: (B, F, S, W) and present: (B, F, S), as ``rollout_sequence`` returns them.
    """
    n_frames, n_slots = states.shape[1], states.shape[2]
    l_ls = l_d = states.new_zeros(())
    for t in range(n_frames - 1):
        x, pres = states[:, t], present[:, t]
        acted = torch.zeros_like(pres)  # (B, S): acted on in the steps t..u-1
        for u in range(t + 1, n_frames):
            x = model.step(x, pres, batch["ids"], batch["skill"][:, u - 1], batch["actor"][:, u - 1],
                           batch["theta"][:, u - 1])
            pres = pres & batch["frame_valid"][:, u].unsqueeze(-1)
            both = pres & present[:, u]
            l_ls = l_ls + _masked_mean((x - states[:, u]).square(), both)
            slot_weight = None
            if weights.actor_weight != 1.0:
                # padded frames' actor 0 is no action: masked by frame_valid
                acted = acted | (F.one_hot(batch["actor"][:, u - 1], n_slots).bool()
                                 & batch["frame_valid"][:, u].unsqueeze(-1))
                slot_weight = 1.0 + (weights.actor_weight - 1.0) * acted.to(x.dtype)
            d = decode_loss(model, x, pres, batch["pose"][:, u], batch["relations"][:, u], batch["env"], weights,
                            batch["size"][:, u], slot_weight)
            l_d = l_d + sum(d.values())
    return l_ls, l_d


def sequence_loss(model: RelationalDynamics, batch: dict[str, torch.Tensor],
                  weights: DecodeWeights = DecodeWeights(), predicted_displacement: bool = False
                  ) -> tuple[torch.Tensor, dict[str, float]]:
    """L = L_c + L_ls + L_d on a padded batch (``training.dataset.collate``). Returns (loss, parts).

    DOOM's remembered clouds move by the true displacement, as the paper's data provides, unless
    ``predicted_displacement``: then by D_p's, as at test time (the model learns from its own errors).
    """
    roll = rollout_sequence(model, batch, true_displacement=model.cfg.memory == "doom" and not predicted_displacement)
    states, present = roll["states"], roll["present"]
    n_frames = states.shape[1]
    zero = states.new_zeros(())
    parts = {"L_c": zero, "L_ls": zero, "L_d": zero}
    for t in range(n_frames):
        d = decode_loss(model, states[:, t], present[:, t], batch["pose"][:, t], batch["relations"][:, t],
                        batch["env"], weights, batch["size"][:, t])
        parts["L_c"] = parts["L_c"] + sum(d.values())
    parts["L_ls"], parts["L_d"] = latent_rollout_loss(model, batch, states, present, weights)
    loss = parts["L_c"] + parts["L_ls"] + parts["L_d"]
    return loss, {k: float(v.detach()) for k, v in parts.items()}


class SequenceLoss(nn.Module):
    """``sequence_loss`` as a module, so DistributedDataParallel can wrap the whole objective."""

    def __init__(self, model: RelationalDynamics, weights: DecodeWeights = DecodeWeights(),
                 predicted_displacement: bool = False) -> None:
        super().__init__()
        self.model, self.weights, self.predicted_displacement = model, weights, predicted_displacement

    def forward(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """batch: ``training.dataset.collate``'s padded episodes, e.g. points (B, F, S, P, 3)."""
        return sequence_loss(self.model, batch, self.weights, self.predicted_displacement)
