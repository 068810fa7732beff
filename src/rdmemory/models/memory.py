"""Object memories: how a sequence of observations and actions becomes the model's state at each step.

Four ways, one code path (``next_state``), used alike by training, evaluation and the online
``ObjectMemory`` that the tracker and planner drive:

- ``doom`` (Direct Occluded Object Memory): a segment that was in the state and is not observed now
  keeps its last observed cloud, moved each step by the predicted position change
  D_p(x'_t) - D_p(x_{t-1}), and is encoded with the current observation by E_p and E.
- ``loom`` (Latent Occluded Object Memory): such a segment's token is the predicted latent x'_t =
  delta(x_{t-1}, A_{t-1}), concatenated with the encoded current tokens.
- ``baseline`` (implicit memory): per segment h_t = MLP([f_t + h_{t-1} ; h_type(t)]), h_0 = f_0, where
  f_t = [E_p(O_t) ; I] for observed segments and 0 for unobserved ones; E runs over h_t.
- ``nomemory`` (the prior work): unobserved segments drop out of the state.

When a remembered segment is observed again its observation replaces the memory entry; a segment seen
for the first time (a novel object) simply joins the state. ``present`` marks the slots in the state.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import torch

from rdmemory.models.pointconv import farthest_point_sample
from rdmemory.models.relational import RelationalDynamics, encode_action_params
from rdmemory.vocabulary import RELATIONS, Skill


@dataclass
class Carry:
    """What the memory passes from step t-1 to step t (batched; S slots)."""

    state: torch.Tensor  # (B, S, W) latent x_t (memory-augmented); W = ModelConfig.state_dim
    present: torch.Tensor  # (B, S) bool: slot is in the state
    cloud: torch.Tensor  # (B, S, n, 3) last cloud per slot (DOOM moves it while unobserved)
    history: torch.Tensor  # (B, S, W) Baseline h_t (zeros for the others)


def encode_observed(model: RelationalDynamics, points: torch.Tensor, observed: torch.Tensor,
                    ids: torch.Tensor) -> torch.Tensor:
    """[E_p(O^i) ; I_i] only where observed. points: (B, S, n, 3); observed, ids: (B, S) -> (B, S, W)."""
    out = points.new_zeros(*observed.shape, model.cfg.width)
    if observed.any():
        out[observed] = model.tokens(points[observed].unsqueeze(0), ids[observed].unsqueeze(0))[0]
    return out


def first_state(model: RelationalDynamics, points: torch.Tensor, observed: torch.Tensor,
                ids: torch.Tensor) -> Carry:
    """The state at t = 0 from the first observation. points: (B, S, n, 3); observed, ids: (B, S)."""
    tok = encode_observed(model, points, observed, ids)
    history = tok if model.cfg.memory == "baseline" else torch.zeros_like(tok)
    clouds = points * observed[..., None, None]
    return Carry(model.encode(tok, observed, clouds), observed.clone(), clouds, history)


def container_motion(model: RelationalDynamics, carry: Carry, points: torch.Tensor, observed: torch.Tensor,
                     actor: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The observed displacement of the container each slot was predicted inside at t-1 (not in the paper).

    A container counts where D_r put the slot inside it (p > 0.5), it was the object acted on, and it is
    observed at t-1 and at t; its displacement is that of its cloud's centroid. (A container nobody moved
    is left out: its centroid shifts when something else hides part of it.) points: (B, S, n, 3),
    observed: (B, S), actor: (B,) slots -> displacement (B, S, 3), a mask (B, S) of the slots that have such a
    container, and that container's observed centroid at t (B, S, 3).
    """
    p_inside = torch.sigmoid(model.relation_decoder(carry.state)[..., RELATIONS.index("inside")])  # (B, S_i, S_j)
    acted = torch.zeros_like(observed).scatter_(1, actor.unsqueeze(1), True)  # (B, S)
    seen_both = carry.present & observed & acted  # (B, S) as container j
    motion = (points.mean(-2) - carry.cloud.mean(-2)) * seen_both.unsqueeze(-1)  # (B, S, 3)
    eye = torch.eye(p_inside.shape[-1], dtype=torch.bool, device=p_inside.device)
    candidates = (p_inside * seen_both.unsqueeze(1)).masked_fill(eye, 0.0)
    best_p, best = candidates.max(-1)  # (B, S_i)
    index = best.unsqueeze(-1).expand(-1, -1, 3)  # (B, S_i, 3)
    return motion.gather(1, index), best_p > 0.5, points.mean(-2).gather(1, index)


def _recentred(cloud: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """Each slot's cloud (B, S, n, 3) moved so that its centroid is at ``centre`` (B, S, 3)."""
    return cloud - cloud.mean(-2, keepdim=True) + centre.unsqueeze(-2)


def placed_out_of_view(carry: Carry, remembered: torch.Tensor, skill: torch.Tensor, actor: torch.Tensor,
                       theta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The acted-on slot of a pick-and-place that is remembered now (put down out of view), and where its last
    cloud's centroid goes: (x, y) of the placement, z as it was (not in the paper). remembered: (B, S);
    skill, actor: (B,); theta: (B, 3) -> mask (B, S), target centroid (B, S, 3)."""
    placing = (skill == Skill.PICK_AND_PLACE).unsqueeze(1)  # (B, 1)
    mask = torch.zeros_like(remembered).scatter_(1, actor.unsqueeze(1), placing) & remembered
    target = carry.cloud.mean(-2).clone()  # (B, S, 3)
    target[..., :2] = theta[:, None, :2]
    return mask, target


def next_state(model: RelationalDynamics, carry: Carry, points: torch.Tensor, observed: torch.Tensor,
               ids: torch.Tensor, skill: torch.Tensor, actor: torch.Tensor, theta: torch.Tensor,
               displacement: torch.Tensor | None = None, follow_containers: bool = False,
               follow_placements: bool = False) -> tuple[Carry, torch.Tensor]:
    """The state at t from the state at t-1, the action A_{t-1} and the observation at t.

    points: (B, S, n, 3); observed, ids: (B, S); skill, actor: (B,); theta: (B, 3). ``displacement``
    (B, S, 3) replaces DOOM's predicted position change (training uses the true one, as the paper's
    data generation does). With ``follow_containers`` (not in the paper), for a remembered slot that D_r put
    inside the acted-on container, observed before and after (``container_motion``): DOOM's cloud moves as that
    container was seen to move instead of by D_p; LOOM's slot is encoded from its last cloud set at that
    container's observed centroid instead of carried as x'_t. With ``follow_placements`` (not in the paper), the
    object a pick-and-place put down out of view is where the arm let it go (``placed_out_of_view``): DOOM's
    cloud and LOOM's encoded cloud are moved there. Returns the new carry and the one-step prediction x'_t
    (B, S, W), whose slots are ``carry.present``.
    """
    memory = model.cfg.memory
    x_pred = model.step(carry.state, carry.present, ids, skill, actor, theta)
    remembered = carry.present & ~observed  # in the state before, not observed now
    placed = torch.zeros_like(remembered)
    if follow_placements and memory in ("doom", "loom"):
        placed, target = placed_out_of_view(carry, remembered, skill, actor, theta)
    if memory == "doom":
        if displacement is None:
            displacement = model.pose_decoder(x_pred) - model.pose_decoder(carry.state)
            if follow_containers:
                seen, has, _ = container_motion(model, carry, points, observed, actor)
                displacement = torch.where(has.unsqueeze(-1), seen, displacement)
            if placed.any():
                displacement = torch.where(placed.unsqueeze(-1), target - carry.cloud.mean(-2), displacement)
        moved = carry.cloud + displacement.detach().unsqueeze(-2) * remembered[..., None, None]
        cloud = torch.where(observed[..., None, None], points, moved)
        present = observed | remembered
        tok = encode_observed(model, cloud, present, ids)
        return Carry(model.encode(tok, present, cloud), present, cloud, carry.history), x_pred
    cloud = torch.where(observed[..., None, None], points, carry.cloud)
    if memory == "loom":
        present = observed | remembered
        encoded = observed  # the slots E encodes from a cloud; the other remembered ones keep x'_t
        if follow_containers:
            # A remembered slot D_r put inside the acted-on container is encoded from its last cloud set at the
            # container's observed centroid, instead of carried as delta's latent. (Moved by the container's
            # motion, as DOOM's, the cloud stayed where it was last seen, before it was put in: on the table.)
            _, has, centroid = container_motion(model, carry, points, observed, actor)
            carried = remembered & has
            cloud = torch.where(carried[..., None, None], _recentred(carry.cloud, centroid), cloud)
            encoded = observed | carried
        if placed.any():
            cloud = torch.where(placed[..., None, None], _recentred(carry.cloud, target), cloud)
            encoded = encoded | placed
        tok = encode_observed(model, cloud, encoded, ids)
        state = torch.where((remembered & ~encoded).unsqueeze(-1), x_pred, model.encode(tok, encoded, cloud))
        return Carry(state, present, cloud, carry.history), x_pred
    tok = encode_observed(model, points, observed, ids)
    if memory == "baseline":
        present = observed | carry.present
        history = model.history(tok, carry.history, observed) * present.unsqueeze(-1)
        # f_t = 0 for an unobserved segment, and so is its box: what the Baseline knows of it is in h_t alone.
        return Carry(model.encode(history, present, points * observed[..., None, None]), present, cloud, history), \
            x_pred
    return Carry(model.encode(tok, observed, points), observed.clone(), cloud, carry.history), x_pred


def rollout_sequence(model: RelationalDynamics, batch: dict[str, torch.Tensor],
                     true_displacement: bool = False, follow_containers: bool = False,
                     follow_placements: bool = False) -> dict[str, torch.Tensor]:
    """Memory-augmented states of every frame of a batch of episodes (keys as ``training.dataset``).

    Returns ``states`` (B, F, S, W) and ``present`` (B, F, S); ``predicted`` (B, F, S, W), the one-step
    predictions x'_t from the state at t-1 (frame 0: zeros), with slots ``predicted_present`` (B, F, S).
    """
    points, observed, ids = batch["points"], batch["observed"], batch["ids"]
    observed = observed & batch["frame_valid"].unsqueeze(-1)
    carry = first_state(model, points[:, 0], observed[:, 0], ids)
    states, present = [carry.state], [carry.present]
    predicted, predicted_present = [torch.zeros_like(carry.state)], [torch.zeros_like(carry.present)]
    for t in range(1, points.shape[1]):
        disp = None
        if true_displacement:
            disp = batch["pose"][:, t] - batch["pose"][:, t - 1]
        prev_present = carry.present
        carry, x_pred = next_state(model, carry, points[:, t], observed[:, t], ids, batch["skill"][:, t - 1],
                                   batch["actor"][:, t - 1], batch["theta"][:, t - 1], disp, follow_containers,
                                   follow_placements)
        # Past the end of an episode the state stays empty.
        valid = batch["frame_valid"][:, t].unsqueeze(-1)
        carry = replace(carry, present=carry.present & valid)
        states.append(carry.state)
        present.append(carry.present)
        predicted.append(x_pred)
        predicted_present.append(prev_present & valid)
    return {"states": torch.stack(states, 1), "present": torch.stack(present, 1),
            "predicted": torch.stack(predicted, 1), "predicted_present": torch.stack(predicted_present, 1)}


def prepare_points(points: np.ndarray, n: int = 128) -> np.ndarray:
    """A segment's cloud (m, 3) -> (n, 3) float32 in FPS order, the encoder's input."""
    pts = np.asarray(points, dtype=np.float32)
    return pts[farthest_point_sample(pts, n)]


@dataclass
class ObjectMemory:
    """The online memory of one scene, keyed by the tracker's object IDs. Pass it around; never global.

    ``slots`` maps tracker ID -> slot (and ID-embedding index), assigned in order of first appearance.
    ``carry`` is None before the first observation.
    """

    capacity: int
    slots: dict[int, int] = field(default_factory=dict)
    carry: Carry | None = None
    last_prediction: torch.Tensor | None = None  # x'_t of the last update, (1, S, W)
    follow_containers: bool = False  # DOOM and LOOM: ``next_state``'s follow_containers
    follow_placements: bool = False  # DOOM and LOOM: ``next_state``'s follow_placements

    def slot_of(self, track_id: int) -> int:
        if track_id not in self.slots:
            raise KeyError(f"object {track_id} is not in the memory (known: {sorted(self.slots)})")
        return self.slots[track_id]

    def in_state(self) -> list[int]:
        """Tracker IDs currently in the state (observed or remembered)."""
        if self.carry is None:
            return []
        present = self.carry.present[0]
        return [tid for tid, s in self.slots.items() if bool(present[s])]

    def remembered(self, observed_ids: list[int]) -> list[int]:
        return [tid for tid in self.in_state() if tid not in observed_ids]


@torch.no_grad()
def update_memory(model: RelationalDynamics, memory: ObjectMemory, segments: dict[int, np.ndarray],
                  action: tuple[int, int, np.ndarray] | None = None) -> ObjectMemory:
    """Feed one key frame (tracker ID -> (m, 3) points) and the action that led to it into ``memory``.

    ``action`` is (skill index, tracker ID of the acted-on object, stored skill parameters); None for the
    first frame. Returns the updated memory (the input is not modified).
    """
    n_pts = model.cfg.pointconv.n_points
    slots = dict(memory.slots)
    for tid in segments:
        if tid not in slots:
            if len(slots) >= memory.capacity:
                raise ValueError(f"memory is full ({memory.capacity} objects); cannot add object {tid}")
            slots[tid] = len(slots)
    s = memory.capacity
    points = torch.zeros(1, s, n_pts, 3)
    observed = torch.zeros(1, s, dtype=torch.bool)
    for tid, pts in segments.items():
        try:
            points[0, slots[tid]] = torch.from_numpy(prepare_points(pts, n_pts))
        except ValueError as exc:
            raise ValueError(f"object {tid}: {exc}") from exc
        observed[0, slots[tid]] = True
    ids = torch.arange(s).unsqueeze(0)
    if memory.carry is None:
        if action is not None:
            raise ValueError("the first frame of a memory cannot come with an action")
        return replace(memory, slots=slots, carry=first_state(model, points, observed, ids), last_prediction=None)
    if action is None:
        raise ValueError("every frame after the first needs the action that led to it")
    skill, actor_id, params = action
    if actor_id not in slots:
        raise KeyError(f"action acts on object {actor_id}, which the memory has never seen")
    theta = torch.from_numpy(encode_action_params(skill, params)).unsqueeze(0)
    carry, x_pred = next_state(model, memory.carry, points, observed, ids, torch.tensor([skill]),
                               torch.tensor([slots[actor_id]]), theta, follow_containers=memory.follow_containers,
                               follow_placements=memory.follow_placements)
    return replace(memory, slots=slots, carry=carry, last_prediction=x_pred)
