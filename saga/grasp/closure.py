"""Force closure of a grasp's contacts: the differentiable estimate of Liu et al. ("Synthesizing
diverse and physically stable grasps with arbitrary hand structures using differentiable force
closure estimator", IEEE RA-L, arXiv:2104.09194) that DexGraspNet (Wang et al., ICRA 2023)
optimizes.

n contacts x_i with inward unit normals c_i (the directions the hand pushes the object) form the
grasp matrix G (6 x 3n): the forces stacked over the torques about the object's centre of mass,

    G = [[ I_3 ,   ...,  I_3  ],
         [[x_1 - m]_x, ..., [x_n - m]_x] / r]

(r a length that makes the torque rows comparable with the force rows). When the contacts push with
equal normal forces the net wrench is G c; ||G c|| = 0 means those pushes cancel, in force and in
torque, so squeezing the contacts together neither shoves the object away nor turns it. The MuJoCo
squeeze of docs/physics.md is such a push: every finger hull moves 2 mm towards the object. The
estimate weights each contact (0: not a contact) so that a partial contact set can be scored.

`closure_margin` is the friction-cone version, the 3-D force part of the Ferrari-Canny epsilon
quality: how far every push on the object can be resisted by some contact's cone. The bootstrap
synthesizer's grasps are scored with it (`saga.grasp.synthesize.grasp_closure_margin`,
benchmarks/bench_grasp_physics.py).

Pure torch; every function is batched and returns one value per sample (or per contact).
"""
from __future__ import annotations

import functools
import math
from typing import Optional

import torch


def grasp_wrench(points: torch.Tensor, normals: torch.Tensor, weights: torch.Tensor, com: torch.Tensor,
                 scale: float = 0.05) -> torch.Tensor:
    """G c: the net wrench (B, 6) of unit pushes along `normals` (B, n, 3, inward: towards the
    object) at `points` (B, n, 3), each scaled by `weights` (B, n), forces first, then the torques
    about `com` (B, 3) divided by `scale` (m)."""
    w = weights[..., None]
    f = (w * normals).sum(1)
    tau = (w * torch.linalg.cross(points - com[:, None], normals, dim=-1)).sum(1) / scale
    return torch.cat([f, tau], -1)


def closure_residual(points: torch.Tensor, normals: torch.Tensor, weights: torch.Tensor, com: torch.Tensor,
                     scale: float = 0.05, normalize: bool = True) -> torch.Tensor:
    """||G c|| (B,) of grasp_wrench; with `normalize` divided by the summed weight (so a residual
    of 1 means all pushes point one way, 0 that they cancel). Samples with no weight read 1."""
    r = grasp_wrench(points, normals, weights, com, scale).norm(dim=-1)
    if normalize:
        tot = weights.sum(1)
        r = torch.where(tot > 1e-9, r / tot.clamp(min=1e-9), torch.ones_like(r))
    return r


def sdf_normals(query, points: torch.Tensor) -> torch.Tensor:
    """Outward unit normals (B, n, 3) of a signed distance `query` ((B, n, 3) -> (B, n)) at points
    (B, n, 3): its gradient, held constant (no gradient flows through it)."""
    x = points.detach().requires_grad_(True)
    with torch.enable_grad():
        g, = torch.autograd.grad(query(x).sum(), x)
    return torch.nn.functional.normalize(g, dim=-1)


def segment_contacts(hand: torch.Tensor, sd: torch.Tensor, seg_masks: torch.Tensor,
                     candidates: Optional[torch.Tensor] = None):
    """Each hand segment's contact candidate: its vertex nearest the surface (or deepest inside).
    hand (B, N, 3), sd (B, N) signed distances, seg_masks (K, N) bool; candidates (N,) bool limits the
    choice (e.g. the palmar vertices; a segment without one falls back to all its vertices).
    -> points (B, K, 3) (differentiable in hand), their signed distances (B, K)."""
    big = torch.ones_like(sd)
    idx, vals = [], []
    for m in seg_masks:
        mm = m
        if candidates is not None and bool((m & candidates).any()):
            mm = m & candidates
        v, i = torch.where(mm[None], sd, big).min(1)
        idx.append(i)
        vals.append(v)
    idx = torch.stack(idx, 1)
    pts = torch.gather(hand, 1, idx[..., None].expand(-1, -1, 3))
    return pts, torch.stack(vals, 1)


def fd_normals(query, points: torch.Tensor, h: float = 0.0015) -> torch.Tensor:
    """Outward unit normals (B, n, 3) of a signed distance `query` at points (B, n, 3) by central
    differences over +-h (m): unlike sdf_normals they are differentiable in the points, so a
    contact that slides over a curved surface turns its normal (an SDF grid's trilinear values have
    no usable second derivative)."""
    B, n, _ = points.shape
    e = torch.eye(3, dtype=points.dtype, device=points.device) * h
    x = torch.cat([points[:, :, None] + e, points[:, :, None] - e], 2).reshape(B, n * 6, 3)
    s = query(x).reshape(B, n, 2, 3)
    return torch.nn.functional.normalize(s[:, :, 0] - s[:, :, 1], dim=-1)


@functools.lru_cache(maxsize=8)
def sphere_directions(k: int = 96, device: str = "cpu") -> torch.Tensor:
    """(k, 3) unit vectors spread evenly over the sphere (Fibonacci lattice)."""
    i = torch.arange(k, dtype=torch.float64) + 0.5
    z = 1.0 - 2.0 * i / k
    r = (1.0 - z * z).sqrt()
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return torch.stack([r * torch.cos(phi), r * torch.sin(phi), z], -1).float().to(device)


def closure_margin(normals: torch.Tensor, weights: torch.Tensor, mu: float = 0.5, k: int = 96,
                   temperature: float = 0.0) -> torch.Tensor:
    """Force-closure margin (B,) of contacts with inward unit normals (B, n, 3), each in contact to
    the degree `weights` (B, n) in [0, 1]: the smallest over directions u of the largest support
    w_k (n_k . u + mu |u - (n_k . u) n_k|) of a contact's friction cone (unit normal force, Coulomb
    friction mu) along u. Positive: every push on the object can be resisted, so squeezing the
    contacts traps it (a pinch of two opposing pads reads mu, contacts all around 1); negative: some
    direction u escapes every contact (fingers on one side of the object read -1). With
    `temperature` > 0 the max and min are soft (log-sum-exp), which spreads the gradient over
    the contacts and directions near the worst ones. The 3-D force part of the Ferrari-Canny
    epsilon quality with one cone per contact (the torques are left to friction)."""
    u = sphere_directions(k, str(normals.device))  # (k, 3)
    dn = torch.einsum("bnc,kc->bnk", normals, u)  # (B, n, k)
    perp = (1.0 - dn.square()).clamp(min=1e-9).sqrt()
    h = weights[..., None] * (dn + mu * perp) + (weights[..., None] - 1.0)  # a missing contact supports -1
    if temperature > 0:
        best = temperature * torch.logsumexp(h / temperature, 1)  # (B, k)
        return -temperature * torch.logsumexp(-best / temperature, 1)
    return h.max(1).values.min(1).values
