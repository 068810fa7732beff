"""The relational dynamics model: E_p + I -> E -> (D_p, D_r, D_e), and per-skill latent dynamics delta_l.

Symbols follow the paper (Approach, Appendix "Model details"):
- ``PointConvEncoder`` E_p: segment points -> P^i_t (128-d).
- ``CloudFrame`` (not in the paper, ``ModelConfig.centred_clouds``): E_p reads each cloud about its box centre,
  and the centre and extent are embedded into P^i_t.
- ``IDEmbedding`` I_i: a learned embedding of the segment's (tracker) ID, 128-d.
- ``SceneEncoder`` E: transformer over [P^i_t ; I_i] tokens -> latent x^i_t (256-d).
- ``PoseDecoder`` D_p: x^i -> position of the segment's box centre (m, world frame). Orientation is
  not predicted (as in the reference code); DOOM moves a remembered cloud by translation only.
- ``RelationDecoder`` D_r: [x^i ; x^j] -> the nine relations, sigmoid (logits returned), through
  ``ModelConfig.relation_layers`` hidden layers. With
  ``ModelConfig.box_relations`` (not in the paper) it reads [x^i ; b^i ; x^j ; b^j], b the box ``BoxDecoder``
  decodes from x. With ``ModelConfig.box_pairs`` (not in the paper) it adds ``PairGeometry``'s logits on the two
  boxes of a ``box_state`` state.
- ``EnvDecoder`` D_e: x^i -> environment identity (table/shelf vs movable), sigmoid (logit returned).
- ``ActionEncoder`` M_ac_l: skill parameters theta -> 128-d; the action token is [I_actor ; M_ac_l(theta)].
- ``LatentDynamics`` delta_l: transformer over object tokens + action token; the action output is dropped:
  x'_{t+1} = delta_l(x_t, A_t) as the paper writes it. (A residual x_t + delta_l(...) cannot work with
  post-norm layers: their output is normalised, so the update could never be small, and L_ls stalled.)
- ``HistoryMLP``: the implicit Baseline's h_t = MLP([f_t + h_{t-1}, h_type(t)]).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from rdmemory.models.config import ACTION_DIM, BOX_DIM, ModelConfig
from rdmemory.models.pointconv import PointConvEncoder
from rdmemory.vocabulary import RELATIONS, SKILLS, Skill


def encode_action_params(skill: int, params: np.ndarray) -> np.ndarray:
    """theta for M_ac_l as 3 numbers from the stored skill parameters (``docs/dataset.md``).

    push (direction, length) -> the intended displacement (dx, dy, length); pick_and_place (x, y[, z])
    -> the target (x, y, z or 0); pick_and_dump (x, y) -> the dump position (x, y, 0).
    """
    p = np.nan_to_num(np.asarray(params, dtype=np.float64).reshape(-1)[:3], nan=0.0)
    p = np.pad(p, (0, 3 - p.size))
    if skill == Skill.PUSH:
        return np.array([p[1] * np.cos(p[0]), p[1] * np.sin(p[0]), p[1]], dtype=np.float32)
    if skill in (Skill.PICK_AND_PLACE, Skill.PICK_AND_DUMP):
        return np.array([p[0], p[1], p[2] if skill == Skill.PICK_AND_PLACE else 0.0], dtype=np.float32)
    raise ValueError(f"unknown skill index {skill}; skills are {SKILLS}")


def _transformer(cfg: ModelConfig) -> nn.TransformerEncoder:
    layer = nn.TransformerEncoderLayer(cfg.width, cfg.heads, cfg.ff, cfg.dropout, batch_first=True)
    return nn.TransformerEncoder(layer, cfg.layers, enable_nested_tensor=False)


def _mlp(i: int, h: int, o: int, hidden_layers: int = 1) -> nn.Sequential:
    layers: list[nn.Module] = []
    for k in range(hidden_layers):
        layers += [nn.Linear(i if k == 0 else h, h), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(h, o))


class IDEmbedding(nn.Embedding):
    """I_i: learned embedding of an object's ID (0 <= id < n_ids)."""


class ExtentEncoder(nn.Module):
    """Not in the paper (``ModelConfig.extent_token``): a segment's cloud extent -> a term added to P^i_t."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.mlp = _mlp(6, cfg.decoder_hidden, cfg.point_dim)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points: (..., 128, 3) world frame -> (..., point_dim) from [min xyz ; max xyz] (..., 6)."""
        return self.mlp(torch.cat([points.amin(-2), points.amax(-2)], dim=-1))


class CloudFrame(nn.Module):
    """Not in the paper (``ModelConfig.centred_clouds``): each cloud in its own frame for E_p, and where that
    frame is as a term added to P^i_t.

    The frame is the cloud's box centre c; the term embeds [c ; h] (h the half-extent) by sines and cosines of
    periods from 2 m down to 2 m / 2^(FREQUENCIES-1) (1.6 cm), then an MLP, so that a few centimetres between two
    faces are a large change of the input rather than a 0.01 m one.
    """

    FREQUENCIES = 8
    PERIOD = 2.0  # m, longest period: about the workspace

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.register_buffer("omega", 2 * np.pi / self.PERIOD * 2.0 ** torch.arange(self.FREQUENCIES),
                             persistent=False)
        self.mlp = _mlp(6 * (2 * self.FREQUENCIES + 1), cfg.decoder_hidden, cfg.point_dim)

    def forward(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """points: (..., 128, 3) world frame -> the box centre c (..., 3) and the term (..., point_dim) from
        [c ; h] (..., 6)."""
        lo, hi = points.amin(-2), points.amax(-2)
        ch = torch.cat([(lo + hi) / 2, (hi - lo) / 2], dim=-1)  # (..., 6)
        phase = ch.unsqueeze(-1) * self.omega  # (..., 6, FREQUENCIES)
        feats = torch.cat([ch.unsqueeze(-1), phase.sin(), phase.cos()], dim=-1)  # (..., 6, 2F+1)
        return ch[..., :3], self.mlp(feats.flatten(-2))


class SceneEncoder(nn.Module):
    """E: transformer over the segment tokens of one frame."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.tf = _transformer(cfg)

    def forward(self, tokens: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        """tokens: (B, S, 256); present: (B, S) bool -> latents x (B, S, 256), zero where absent."""
        # A frame with no present token would make attention NaN; let it attend to itself, then zero it.
        keep = present | ~present.any(-1, keepdim=True)
        x = self.tf(tokens, src_key_padding_mask=~keep)
        return x * present.unsqueeze(-1)


class PoseDecoder(nn.Module):
    """D_p: latent (..., 256) -> box-centre position (..., 3) in metres. A ``box_state`` state (..., 262) is read
    without its box: D_p is the model's own estimate, which moves the box in delta_l."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.width = cfg.width
        self.mlp = _mlp(cfg.width, cfg.decoder_hidden, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x[..., : self.width])


class BoxDecoder(nn.Module):
    """Not in the paper (``ModelConfig.box_relations``): latent (..., 256) -> the segment's world box as
    [centre ; half-size] (..., 6), metres. Half-sizes are positive (softplus), about 7 cm at initialisation."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.mlp = _mlp(cfg.width, cfg.decoder_hidden, 6)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.mlp(x)
        return torch.cat([out[..., :3], 0.1 * F.softplus(out[..., 3:])], dim=-1)


BOX_FEATURE_SCALE = 10.0  # D_r reads boxes in decimetres, the scale of the latents' entries (box_relations, box_state)


def cloud_box(points: torch.Tensor) -> torch.Tensor:
    """points: (..., 128, 3) world frame -> BOX_FEATURE_SCALE x [min xyz ; max xyz] (..., 6); 0 for an empty slot."""
    return BOX_FEATURE_SCALE * torch.cat([points.amin(-2), points.amax(-2)], dim=-1)


class PairGeometry(nn.Module):
    """Not in the paper (``ModelConfig.box_pairs``): relation logits from the geometry of two boxes and a few
    numbers of each latent.

    For boxes b = 10 x [lo ; hi] (decimetres) of i and j it reads, per axis, lo_i - hi_j, hi_i - lo_j, lo_i - lo_j
    and hi_i - hi_j (12 numbers: each rule of ``sim.relations`` but contact is a threshold on one or two of them),
    the half-sizes of both (6), and ``KIND`` numbers linearly read from each latent (what kind of object: a
    container, the table), through an MLP of two hidden layers. Its last layer starts at zero, so a D_r given this
    branch starts as the D_r it had.
    """

    KIND = 8
    FACES = 18

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.width = cfg.width
        self.kind = nn.Linear(cfg.width, self.KIND)
        self.mlp = _mlp(self.FACES + 2 * self.KIND, cfg.decoder_hidden, len(RELATIONS), 2)
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    @staticmethod
    def faces(bi: torch.Tensor, bj: torch.Tensor) -> torch.Tensor:
        """bi, bj: (..., 6) boxes [lo ; hi] -> (..., 18) face gaps and half-sizes."""
        lo_i, hi_i, lo_j, hi_j = bi[..., :3], bi[..., 3:], bj[..., :3], bj[..., 3:]
        return torch.cat([lo_i - hi_j, hi_i - lo_j, lo_i - lo_j, hi_i - hi_j, (hi_i - lo_i) / 2, (hi_j - lo_j) / 2],
                         dim=-1)

    def forward(self, si: torch.Tensor, sj: torch.Tensor) -> torch.Tensor:
        """si, sj: (..., 262) ``box_state`` states of i and j -> logits (..., 9)."""
        w = self.width
        geo = self.faces(si[..., w:w + BOX_DIM], sj[..., w:w + BOX_DIM])
        return self.mlp(torch.cat([geo, self.kind(si[..., :w]), self.kind(sj[..., :w])], dim=-1))


class RelationDecoder(nn.Module):
    """D_r: states (B, S, W) -> relation logits (B, S, S, 9) for every ordered pair (i, j); W = 256, or 262 with
    ``box_state`` (the boxes are then read with the latents, or with ``box_pairs`` by ``PairGeometry``)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.box = BoxDecoder(cfg) if cfg.box_relations else None
        self.geometry = PairGeometry(cfg) if cfg.box_pairs else None
        # With box_pairs the MLP reads the latents alone (the shape of a D_r without it, so a refit starts from it).
        self.read = cfg.width if cfg.box_pairs else cfg.state_dim
        per = self.read + (BOX_DIM if self.box is not None else 0)
        self.mlp = _mlp(2 * per, cfg.decoder_hidden, len(RELATIONS), cfg.relation_layers) if cfg.relation_latents \
            else None

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """What the MLP reads of one segment: x (..., 256), or [x ; its decoded box] (..., 262). The box is detached:
        the box loss alone trains it, so it stays the model's estimate of the box rather than a free feature."""
        x = x[..., : self.read]
        if self.box is None:
            return x
        return torch.cat([x, BOX_FEATURE_SCALE * self.box(x).detach()], dim=-1)

    def _logits(self, si: torch.Tensor, sj: torch.Tensor, fi: torch.Tensor, fj: torch.Tensor) -> torch.Tensor:
        if self.mlp is None:
            return self.geometry(si, sj)
        out = self.mlp(torch.cat([fi, fj], dim=-1))
        return out if self.geometry is None else out + self.geometry(si, sj)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.features(x)  # (B, S, W')
        s = f.shape[-2]

        def grid(t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # (B, S, C) -> rows i, columns j (B, S, S, C)
            return t.unsqueeze(-2).expand(*t.shape[:-2], s, s, -1), t.unsqueeze(-3).expand(*t.shape[:-2], s, s, -1)

        (si, sj), (fi, fj) = grid(x), grid(f)
        return self._logits(si, sj, fi, fj)

    def pairs(self, x: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """Only the pairs (a[m], b[m]): x (B, S, 256), a, b (M,) or (B, M) slots -> logits (B, M, 9)."""
        f = self.features(x)
        if a.dim() == 1:
            return self._logits(x[:, a], x[:, b], f[:, a], f[:, b])
        rows = torch.arange(f.shape[0]).unsqueeze(1)
        return self._logits(x[rows, a], x[rows, b], f[rows, a], f[rows, b])


class EnvDecoder(nn.Module):
    """D_e: latent (..., 256) -> environment-identity logit (...); a ``box_state`` state is read without its box."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.width = cfg.width
        self.mlp = _mlp(cfg.width, cfg.decoder_hidden, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp(x[..., : self.width]).squeeze(-1)


class ActionEncoder(nn.Module):
    """M_ac_l: theta (B, in_dim) -> (B, 128) for one skill; in_dim is ACTION_DIM, and 2 more for a push with
    ``ModelConfig.push_target`` (the stroke's target in the world frame)."""

    def __init__(self, cfg: ModelConfig, in_dim: int = ACTION_DIM) -> None:
        super().__init__()
        self.mlp = _mlp(in_dim, cfg.id_dim, cfg.point_dim)

    def forward(self, theta: torch.Tensor) -> torch.Tensor:
        return self.mlp(theta)


class LatentDynamics(nn.Module):
    """delta_l for one skill: x'_{t+1} = out[:, :S] of a transformer over [x_t ; action token]; with
    ``ModelConfig.gated_dynamics`` (not in the paper) x'_{t+1} = x_t + g (out - x_t), g = sigmoid(w . out + b) per
    token, so that a token the action leaves alone can keep its latent exactly."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.tf = _transformer(cfg)
        self.gate = nn.Linear(cfg.width, 1) if cfg.gated_dynamics else None

    def forward(self, x: torch.Tensor, present: torch.Tensor, action_token: torch.Tensor,
                cue: torch.Tensor | None = None) -> torch.Tensor:
        """x: (B, S, 256); present: (B, S); action_token: (B, 256); cue: (B, S, 256) or None, added to what the
        transformer reads of each token but not to the latent a gated step starts from -> x' (B, S, 256)."""
        seen = x if cue is None else x + cue
        tokens = torch.cat([seen, action_token.unsqueeze(1)], dim=1)  # (B, S+1, 256)
        keep = torch.cat([present, present.new_ones(present.shape[0], 1)], dim=1)
        out = self.tf(tokens, src_key_padding_mask=~keep)[:, :-1]
        if self.gate is not None:
            out = x + torch.sigmoid(self.gate(out)) * (out - x)  # gate (B, S, 1)
        return out * present.unsqueeze(-1)


class HistoryMLP(nn.Module):
    """The Baseline's implicit memory h_t = MLP([f_t + h_{t-1} ; h_type(t)]) with h_type 128-d."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.h_type = nn.Embedding(2, 128)  # 0: not observable now, 1: observable now
        self.mlp = _mlp(cfg.width + 128, cfg.width, cfg.width)

    def forward(self, f: torch.Tensor, h_prev: torch.Tensor, observed: torch.Tensor) -> torch.Tensor:
        """f, h_prev: (B, S, 256); observed: (B, S) bool -> h_t (B, S, 256)."""
        return self.mlp(torch.cat([f + h_prev, self.h_type(observed.long())], dim=-1))


class RelationalDynamics(nn.Module):
    """All parts of the model; ``models.memory`` decides how a sequence of frames becomes states."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.point_encoder = PointConvEncoder(cfg.pointconv)
        self.ids = IDEmbedding(cfg.n_ids, cfg.id_dim)
        self.encoder = SceneEncoder(cfg)
        self.pose_decoder = PoseDecoder(cfg)
        self.relation_decoder = RelationDecoder(cfg)
        self.env_decoder = EnvDecoder(cfg)
        self.action_encoders = nn.ModuleList(
            ActionEncoder(cfg, ACTION_DIM + 2 if cfg.push_target and k == Skill.PUSH else ACTION_DIM)
            for k in range(len(SKILLS)))
        self.dynamics = nn.ModuleList(LatentDynamics(cfg) for _ in SKILLS)
        self.history = HistoryMLP(cfg) if cfg.memory == "baseline" else None
        self.relative_action = (nn.ModuleList(_mlp(3, cfg.decoder_hidden, cfg.width) for _ in SKILLS)
                                if cfg.relative_action else None)
        # ModelConfig.actor_token: added to the acted-on object's token in delta_l's input, one vector per skill
        self.actor = nn.Parameter(torch.zeros(len(SKILLS), cfg.width)) if cfg.actor_token else None
        self.extent = ExtentEncoder(cfg) if cfg.extent_token else None
        self.frame = CloudFrame(cfg) if cfg.centred_clouds else None

    def tokens(self, points: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
        """points: (B, S, 128, 3), ids: (B, S) long -> [P^i ; I_i] tokens (B, S, 256)."""
        if self.frame is None:
            p = self.point_encoder(points)  # (B, S, point_dim)
        else:
            centre, where = self.frame(points)
            p = self.point_encoder(points - centre.unsqueeze(-2)) + where
        if self.extent is not None:
            p = p + self.extent(points)
        return torch.cat([p, self.ids(ids)], dim=-1)

    def encode(self, tokens: torch.Tensor, present: torch.Tensor, clouds: torch.Tensor) -> torch.Tensor:
        """The states of one frame: E over the tokens, and with ``box_state`` each slot's cloud box appended.

        tokens: (B, S, 256); present: (B, S); clouds: (B, S, 128, 3) the clouds the tokens were encoded from ->
        (B, S, state_dim), zero where absent.
        """
        x = self.encoder(tokens, present)
        if not self.cfg.box_state:
            return x
        return torch.cat([x, cloud_box(clouds) * present.unsqueeze(-1)], dim=-1)

    def decode(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """x: (B, S, 256) -> pose (B, S, 3), relation logits (B, S, S, 9), env logits (B, S), and with
        ``box_relations`` the decoded box (B, S, 6)."""
        out = {"pose": self.pose_decoder(x), "relations": self.relation_decoder(x), "env": self.env_decoder(x)}
        if self.relation_decoder.box is not None:
            out["box"] = self.relation_decoder.box(x)
        return out

    def step(self, x: torch.Tensor, present: torch.Tensor, ids: torch.Tensor, skill: torch.Tensor,
             actor: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        """One latent step x'_{t+1} = delta_l(x_t, A_t(i, theta)) with a (possibly mixed) batch of skills.

        x: (B, S, state_dim); present, ids: (B, S); skill: (B,) in 0..2; actor: (B,) slot of the acted-on
        segment; theta: (B, 3) -> (B, S, state_dim).
        """
        if self.cfg.box_state:  # delta_l on the latents; the box moves by D_p's predicted position change
            h, box = x[..., : self.cfg.width], x[..., self.cfg.width:]
            h_next = self._step_latent(h, present, ids, skill, actor, theta)
            move = BOX_FEATURE_SCALE * (self.pose_decoder(h_next) - self.pose_decoder(h))  # (B, S, 3)
            return torch.cat([h_next, (box + torch.cat([move, move], -1)) * present.unsqueeze(-1)], dim=-1)
        return self._step_latent(x, present, ids, skill, actor, theta)

    def _step_latent(self, x: torch.Tensor, present: torch.Tensor, ids: torch.Tensor, skill: torch.Tensor,
                     actor: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        """delta_l on latents x (B, S, 256) -> (B, S, 256)."""
        actor_id = ids.gather(1, actor.unsqueeze(1)).squeeze(1)  # (B,)
        rel = self._relative_target(x, skill, actor, theta) if self.relative_action is not None else None
        out = torch.zeros_like(x)
        for k, (enc, dyn) in enumerate(zip(self.action_encoders, self.dynamics, strict=True)):
            sel = skill == k
            if sel.any():
                th = theta[sel]
                if self.cfg.push_target and k == Skill.PUSH:  # + where the stroke sends the object: (b, 5)
                    start = self.pose_decoder(x[sel, actor[sel]])[:, :2].detach()  # (b, 2) D_p's centre
                    th = torch.cat([th, start + th[:, :2]], dim=-1)
                token = torch.cat([self.ids(actor_id[sel]), enc(th)], dim=-1)  # (b, 256)
                cue = None
                if rel is not None:
                    cue = self.relative_action[k](rel[sel]) * present[sel].unsqueeze(-1)
                if self.actor is not None:
                    is_actor = F.one_hot(actor[sel], x.shape[1]).to(x.dtype).unsqueeze(-1)  # (b, S, 1)
                    cue = is_actor * self.actor[k] if cue is None else cue + is_actor * self.actor[k]
                out[sel] = dyn(x[sel], present[sel], token, cue)
        return out

    def _relative_target(self, x: torch.Tensor, skill: torch.Tensor, actor: torch.Tensor,
                         theta: torch.Tensor) -> torch.Tensor:
        """Where the skill sends the actor, relative to each slot: (dx, dy, distance), (B, S, 3).

        Positions are D_p's decoded ones (detached: the pose decoder learns from the pose loss only); a push
        sends the actor by theta's displacement, place and dump to theta's (x, y).
        """
        pos = self.pose_decoder(x)[..., :2].detach()  # (B, S, 2)
        actor_pos = pos.gather(1, actor.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1)  # (B, 2)
        target = torch.where((skill == Skill.PUSH).unsqueeze(1), actor_pos + theta[:, :2], theta[:, :2])  # (B, 2)
        d = target.unsqueeze(1) - pos  # (B, S, 2)
        return torch.cat([d, d.norm(dim=-1, keepdim=True)], dim=-1)
