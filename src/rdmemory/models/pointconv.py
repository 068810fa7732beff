"""E_p: the PointConv point-cloud encoder, one 128-d feature per segment, and farthest point sampling.

PointConv (Wu et al., CVPR 2019) with the density-weighted set abstraction of its reference code:
three layers with MLPs 32 / 64 / 128 and density bandwidths 0.1 / 0.2 / 0.4, the last grouping all
points. The reference uses 128 and 64 centres with 8 and 16 neighbours and a 16-channel weight net; our
default is 64 / 32 centres, 8 / 8 neighbours and 8 weight channels, which trains 2.4x faster on a 2-core
CPU (measured in ``benchmarks/training_speed.py``); the reference sizes are one ``PointConvConfig`` away.
No kept library provides PointConv for this torch (see ``../shared/facts.md``), so it is written here
from the paper: kNN groups, an MLP on [relative xyz ; features], an inverse-density scale learned
from a kernel density estimate, and a weight net on relative coordinates whose output is multiplied
with the grouped features.

Clouds enter **FPS-ordered**: ``farthest_point_sample`` returns indices in selection order, and the first
k points of an FPS-ordered cloud are exactly the FPS-k subset of it (greedy selection picks the farthest
remaining point, which is the same whether or not later picks are present). So each layer's sampling of
centres is a prefix slice, free at train time.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from rdmemory.models.config import PointConvConfig


def farthest_point_sample(points: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """Indices of ``k`` points of ``points`` (n, 3) in farthest-point order, starting at ``start``.

    With fewer than ``k`` points, the FPS order of all points is repeated cyclically, so the result
    always has length ``k`` (duplicates do not move the density estimate's support much and keep shapes
    fixed). Raises ``ValueError`` on an empty or non-finite cloud.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {pts.shape}")
    n = pts.shape[0]
    if n == 0:
        raise ValueError("cannot sample from an empty point cloud")
    if not np.isfinite(pts).all():
        raise ValueError("point cloud contains NaN or infinite coordinates")
    m = min(n, k)
    order = np.empty(m, dtype=np.int64)
    dist = np.full(n, np.inf)
    cur = start % n
    for i in range(m):
        order[i] = cur
        dist = np.minimum(dist, ((pts - pts[cur]) ** 2).sum(1))
        cur = int(dist.argmax())
    if m < k:
        order = np.resize(order, k)
    return order


def square_distances(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(B, Q, R) squared distances of ``a`` (B, Q, 3) to ``b`` (B, R, 3): |a|^2 - 2 a.b + |b|^2, the expansion
    ``torch.cdist`` uses for clouds this size, without its square root (which the density would square again)."""
    ab = torch.matmul(a, b.transpose(1, 2))  # (B, Q, R)
    return (a.square().sum(-1, keepdim=True) - 2 * ab + b.square().sum(-1).unsqueeze(1)).clamp_min(0)


def _knn(query: torch.Tensor, ref: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B, Q, k) of the k nearest ``ref`` (B, R, 3) points to each ``query`` (B, Q, 3)."""
    return square_distances(query, ref).topk(k, dim=-1, largest=False).indices


def _gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x: (B, R, C), idx: (B, Q, k) -> (B, Q, k, C)."""
    b, q, k = idx.shape
    flat = idx.reshape(b, q * k, 1).expand(-1, -1, x.shape[-1])
    return x.gather(1, flat).reshape(b, q, k, x.shape[-1])


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.LayerNorm(b), nn.ReLU()]
    return nn.Sequential(*layers)


class PointConvDensitySetAbstraction(nn.Module):
    """One density-weighted PointConv layer: centres = the first ``n_centres`` points (FPS order).

    ``n_centres=None`` groups all points around one centre at the origin (the last layer), so the absolute
    positions reach the feature, as in PointNet++'s ``group_all``.
    """

    def __init__(self, n_centres: int | None, k: int, in_channels: int, out_channels: int,
                 bandwidth: float, weight_channels: int = 16) -> None:
        super().__init__()
        self.n_centres, self.k, self.bandwidth = n_centres, k, bandwidth
        self.mlp = _mlp([in_channels + 3, out_channels])
        self.weight_net = nn.Sequential(nn.Linear(3, 8), nn.ReLU(), nn.Linear(8, weight_channels), nn.ReLU())
        self.density_net = nn.Sequential(nn.Linear(1, 16), nn.ReLU(), nn.Linear(16, 1), nn.Sigmoid())
        self.linear = nn.Linear(out_channels * weight_channels, out_channels)
        self.norm = nn.LayerNorm(out_channels)

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """xyz: (B, n, 3) FPS-ordered; feats: (B, n, C) or None -> centres (B, m, 3), features (B, m, C')."""
        b, n, _ = xyz.shape
        # The grouping and the density depend on the points alone, which carry no gradient in training (DOOM's
        # remembered clouds move by a detached displacement): no graph is kept for them then.
        with torch.set_grad_enabled(torch.is_grad_enabled() and xyz.requires_grad):
            # Gaussian kernel density at every point; its inverse up-weights sparse regions.
            d2 = square_distances(xyz, xyz)
            density = torch.exp(-d2 / (2 * self.bandwidth**2)).mean(-1) / (2.5 * self.bandwidth)  # (B, n)
            inv_density = 1.0 / density.clamp_min(1e-6)
            if self.n_centres is None:
                centres = xyz.new_zeros(b, 1, 3)
                idx = torch.arange(n, device=xyz.device).expand(b, 1, n)  # (B, 1, n)
            else:
                centres = xyz[:, : self.n_centres]
                idx = _knn(centres, xyz, self.k)  # (B, m, k)
            rel = _gather(xyz, idx) - centres.unsqueeze(2)  # (B, m, k, 3)
            inv_d = _gather(inv_density.unsqueeze(-1), idx)  # (B, m, k, 1)
            inv_d = inv_d / inv_d.amax(dim=2, keepdim=True)
        grouped = rel if feats is None else torch.cat([rel, _gather(feats, idx)], dim=-1)
        h = self.mlp(grouped)  # (B, m, k, C')
        h = h * self.density_net(inv_d)
        w = self.weight_net(rel)  # (B, m, k, W)
        out = torch.matmul(h.transpose(2, 3), w)  # (B, m, C', W)
        out = self.linear(out.flatten(2))  # (B, m, C')
        return centres, torch.relu(self.norm(out))


class PointConvEncoder(nn.Module):
    """E_p: one feature ``P^i_t`` per segment from its 128 FPS-ordered points."""

    def __init__(self, cfg: PointConvConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or PointConvConfig()
        c1, c2, c3 = cfg.channels
        bw1, bw2, bw3 = cfg.bandwidths
        w = cfg.weight_channels
        self.sa1 = PointConvDensitySetAbstraction(cfg.centres[0], cfg.neighbours[0], 3, c1, bw1, w)
        self.sa2 = PointConvDensitySetAbstraction(cfg.centres[1], cfg.neighbours[1], c1, c2, bw2, w)
        self.sa3 = PointConvDensitySetAbstraction(None, 0, c2, c3, bw3, w)

    @property
    def out_dim(self) -> int:
        return self.cfg.channels[-1]

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points: (..., 128, 3) world-frame, FPS-ordered -> features (..., 128)."""
        lead = points.shape[:-2]
        xyz = points.reshape(-1, *points.shape[-2:])  # (B*, 128, 3)
        # Absolute xyz is the first layer's input feature: where a segment is matters for relations.
        c1, f1 = self.sa1(xyz, xyz)
        c2, f2 = self.sa2(c1, f1)
        _, f3 = self.sa3(c2, f2)
        return f3.reshape(*lead, -1)
