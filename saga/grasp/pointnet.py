"""Pure-PyTorch PointNet++ (Qi et al. 2017) set abstraction, sized for CPU.

Farthest point sampling and ball query are plain tensor ops (no CUDA kernels).
Two tricks keep it fast on CPU without changing what the network computes:

* The grouping (FPS centroids + ball-query neighbour indices) depends only on
  the point positions, so it is computed once per cloud (`group_cloud`) and
  shared by every PointNet++ run on the same points (WholeGrasp-VAE runs two:
  the encoder's, with contacts, and the condition's, without).
* The first linear layer of each SA level's shared MLP is applied per point
  before grouping: W [x_j - c, f_j] = (W_x x_j + W_f f_j) - W_x c, which is
  exactly the grouped layer at a fraction of the cost.

Shapes: xyz (B, N, 3), features (B, N, C), centroids (B, M, 3), neighbour
indices (B, M, K).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch
from torch import nn


def farthest_point_sample(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """(B, N, 3) -> (B, m) long indices of m farthest points.

    Deterministic: starts from the point farthest from the cloud's centroid.
    Distances use |x|^2 - 2 x.p + |p|^2 in one baddbmm (3x faster than a
    broadcast difference on CPU).
    """
    B, N, _ = xyz.shape
    if m > N:
        raise ValueError(f"farthest_point_sample: asked for {m} points from a cloud of {N}")
    idx = torch.empty(B, m, dtype=torch.long, device=xyz.device)
    sq = (xyz * xyz).sum(-1)[:, None, :]  # (B, 1, N)
    xt = xyz.transpose(1, 2)
    far = ((xyz - xyz.mean(dim=1, keepdim=True)) ** 2).sum(-1).argmax(dim=1)  # (B,)
    dist = torch.full((B, N), float("inf"), device=xyz.device, dtype=xyz.dtype)
    ar = torch.arange(B, device=xyz.device)
    for i in range(m):
        idx[:, i] = far
        p = xyz[ar, far]  # (B, 3)
        d = torch.baddbmm(sq, p[:, None, :], xt, alpha=-2.0).squeeze(1) + (p * p).sum(-1, keepdim=True)
        torch.minimum(dist, d, out=dist)
        far = dist.argmax(dim=1)
    return idx


def ball_query(xyz: torch.Tensor, centroids: torch.Tensor, radius: float, k: int) -> torch.Tensor:
    """Up to k neighbours of each centroid within `radius`: (B, N, 3), (B, M, 3) -> (B, M, k).

    Takes the k nearest points inside the ball; slots with no point inside the
    ball repeat the nearest one (the centroid itself is a cloud point, so the
    ball is never empty).
    """
    d = torch.cdist(centroids, xyz) ** 2  # (B, M, N)
    k = min(k, xyz.shape[1])
    dk, ik = torch.topk(d, k, dim=-1, largest=False)  # sorted ascending
    outside = dk > radius * radius
    return torch.where(outside, ik[..., :1].expand_as(ik), ik)


def gather(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, N, C), idx (B, ...) long -> (B, ..., C)."""
    B = x.shape[0]
    flat = idx.reshape(B, -1)
    out = torch.gather(x, 1, flat[..., None].expand(-1, -1, x.shape[-1]))
    return out.reshape(*idx.shape, x.shape[-1])


@dataclass
class Grouping:
    """Precomputed sampling/grouping of a batch of clouds for the 2-level SA stack.

    Depends on point positions only, so it can be cached per object and reused.
    """

    xyz: tuple[torch.Tensor, ...]  # xyz per level: (B, N, 3), (B, M1, 3), (B, M2, 3)
    neighbours: tuple[torch.Tensor, ...]  # ball-query indices into the previous level: (B, M1, K1), (B, M2, K2)
    interp_idx: torch.Tensor  # (B, N, 3) the 3 nearest level-1 centroids of each input point
    interp_w: torch.Tensor  # (B, N, 3) their normalized inverse squared-distance weights

    def index(self, idx) -> "Grouping":
        """Select / repeat clouds along the batch: idx (B',) long."""
        return Grouping(tuple(x[idx] for x in self.xyz), tuple(n[idx] for n in self.neighbours),
                        self.interp_idx[idx], self.interp_w[idx])

    @staticmethod
    def cat(items: Sequence["Grouping"]) -> "Grouping":
        return Grouping(tuple(torch.cat(z) for z in zip(*[g.xyz for g in items])),
                        tuple(torch.cat(z) for z in zip(*[g.neighbours for g in items])),
                        torch.cat([g.interp_idx for g in items]), torch.cat([g.interp_w for g in items]))

    def to(self, device) -> "Grouping":
        return Grouping(tuple(x.to(device) for x in self.xyz), tuple(n.to(device) for n in self.neighbours),
                        self.interp_idx.to(device), self.interp_w.to(device))


@torch.no_grad()
def group_cloud(xyz: torch.Tensor, npoints: Sequence[int], radii: Sequence[float],
                nsamples: Sequence[int]) -> Grouping:
    """FPS + ball query for each sampling level, and the level-1 -> points interpolation."""
    levels, neigh = [xyz], []
    cur = xyz
    for m, r, k in zip(npoints, radii, nsamples):
        nxt = gather(cur, farthest_point_sample(cur, m))
        neigh.append(ball_query(cur, nxt, r, k))
        levels.append(nxt)
        cur = nxt
    d = torch.cdist(xyz, levels[1]) ** 2  # (B, N, M1)
    dk, ik = torch.topk(d, 3, dim=-1, largest=False)
    w = 1.0 / (dk + 1e-8)
    return Grouping(tuple(levels), tuple(neigh), ik, w / w.sum(-1, keepdim=True))


def _mlp(dims: Sequence[int], last_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(dims) - 1):
        layers.append(nn.Linear(dims[i], dims[i + 1]))
        if i < len(dims) - 2 or last_act:
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class SetAbstraction(nn.Module):
    """One SA level: grouped shared MLP + max pool. Works on a precomputed grouping."""

    def __init__(self, in_channels: int, mlp: Sequence[int]):
        super().__init__()
        self.first_pt = nn.Linear(in_channels, mlp[0])  # the W_f part of the first layer (per point)
        self.first_xyz = nn.Linear(3, mlp[0], bias=False)  # the W_x part (relative positions)
        self.rest = _mlp([mlp[0], *mlp[1:]]) if len(mlp) > 1 else nn.Identity()
        self.out_channels = mlp[-1]

    def forward(self, xyz: torch.Tensor, feats: torch.Tensor | None, centroids: torch.Tensor,
                neighbours: torch.Tensor) -> torch.Tensor:
        """xyz (B, N, 3), feats (B, N, C) or None, centroids (B, M, 3), neighbours (B, M, K) -> (B, M, C')."""
        h = self.first_xyz(xyz)
        if feats is not None:
            h = h + self.first_pt(feats)
        else:
            h = h + self.first_pt.bias
        g = gather(h, neighbours) - self.first_xyz(centroids)[:, :, None]  # (B, M, K, C0)
        g = self.rest(torch.relu(g))
        return g.max(dim=2).values


class PointNet2(nn.Module):
    """SA(256, 0.2, [64,128]) -> SA(128, 0.25, [128,256]) -> SA([256,512]) (the paper's encoder).

    forward returns the global feature (B, 512) and the per-level features, so
    a decoder can propagate them back to the input points.
    """

    NPOINTS = (256, 128)
    RADII = (0.2, 0.25)
    NSAMPLES = (16, 16)  # neighbours per ball: the paper does not say; 16 keeps CPU training tractable

    def __init__(self, in_channels: int, mlps: Sequence[Sequence[int]] = ((64, 128), (128, 256), (256, 512))):
        super().__init__()
        self.in_channels = in_channels
        self.sa1 = SetAbstraction(in_channels, mlps[0])
        self.sa2 = SetAbstraction(mlps[0][-1], mlps[1])
        self.sa3 = _mlp([3 + mlps[1][-1], *mlps[2]])
        self.out_channels = mlps[2][-1]

    @classmethod
    def group(cls, xyz: torch.Tensor, nsamples: Sequence[int] | None = None) -> Grouping:
        """(B, N, 3) -> the grouping every PointNet2 of this layout can reuse."""
        return group_cloud(xyz, cls.NPOINTS, cls.RADII, nsamples or cls.NSAMPLES)

    def forward(self, grouping: Grouping, feats: torch.Tensor | None):
        """grouping of (B, N, 3) points, feats (B, N, in_channels) -> (global (B, C), [l1 (B, M1, C1), l2 (B, M2, C2)])."""
        x0, x1, x2 = grouping.xyz
        if feats is not None and feats.shape[-1] != self.in_channels:
            raise ValueError(f"PointNet2: expected {self.in_channels} point features, got {feats.shape[-1]}")
        f1 = self.sa1(x0, feats, x1, grouping.neighbours[0])
        f2 = self.sa2(x1, f1, x2, grouping.neighbours[1])
        g = self.sa3(torch.cat([x2, f2], dim=-1)).max(dim=1).values
        return g, [f1, f2]


def propagate(grouping: Grouping, level1_feats: torch.Tensor) -> torch.Tensor:
    """Feature propagation (inverse-distance 3-NN interpolation) of (B, M1, C) centroid features to (B, N, C) points."""
    return (gather(level1_feats, grouping.interp_idx) * grouping.interp_w[..., None]).sum(dim=2)
