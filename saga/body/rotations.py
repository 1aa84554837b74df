"""Rotation conversions (batched, differentiable).

6D layout follows Zhou et al. 2019 as in PyTorch3D: the first two *rows* of the
rotation matrix, `x = [R[0, :], R[1, :]]`.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt."""
    a1, a2 = x[..., :3], x[..., 3:6]
    b1 = F.normalize(a1, dim=-1)
    b2 = F.normalize(a2 - (b1 * a2).sum(-1, keepdim=True) * b1, dim=-1)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-2)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6)."""
    return R[..., :2, :].reshape(*R.shape[:-2], 6)


def axis_angle_to_matrix(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors -> (..., 3, 3) (Rodrigues; smooth at 0)."""
    angle2 = (v * v).sum(-1, keepdim=True)
    angle = torch.sqrt(angle2 + 1e-12)
    # Taylor-safe coefficients
    small = angle2 < 1e-8
    s = torch.where(small, 1 - angle2 / 6, torch.sin(angle) / angle)
    c = torch.where(small, 0.5 - angle2 / 24, (1 - torch.cos(angle)) / (angle2 + 1e-30))
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    K = torch.stack((zero, -z, y, z, zero, -x, -y, x, zero), -1).reshape(*v.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=v.dtype, device=v.device).expand(K.shape)
    return eye + s[..., None] * K + c[..., None] * (K @ K)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) via quaternions (robust near pi)."""
    import roma

    return roma.rotmat_to_rotvec(R)


def yaw_matrix(yaw: torch.Tensor) -> torch.Tensor:
    """(...,) angle about +z -> (..., 3, 3)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    o, z = torch.ones_like(yaw), torch.zeros_like(yaw)
    return torch.stack((c, -s, z, s, c, z, z, z, o), -1).reshape(*yaw.shape, 3, 3)
