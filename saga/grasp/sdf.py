"""Frame and box helpers for the grasp losses (the object SDF itself is saga.geometry.SDFGrid).
"""
from __future__ import annotations

import torch


def to_object_frame(points: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
    """(B, N, 3) world points, (B, 4, 4) object-to-world -> (B, N, 3) object-frame points."""
    R, t = pose[:, :3, :3], pose[:, :3, 3]
    return torch.einsum("bji,bnj->bni", R, points - t[:, None])


def box_penetration(points: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor, margin: float = 0.0) -> torch.Tensor:
    """(B, N, 3) points, (B, 3) axis-aligned box corners -> (B, N) depth inside the box (0 outside).

    The depth is the distance to the nearest face (how far the point must move to leave);
    `margin` grows the box on every side.
    """
    d = torch.minimum(points - (lo[:, None] - margin), (hi[:, None] + margin) - points)  # (B, N, 3)
    return d.min(dim=-1).values.clamp(min=0.0)
