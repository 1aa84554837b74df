"""What the optimizers need to know about the object and its support, in the world frame.

`ObjectGeometry` bundles the object's 2048 surface points and normals (world), its
signed distance (an SDF grid in the object frame, queried through the pose) and
the support box (analytic box SDF). Pure torch.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import torch


def box_sdf(points: torch.Tensor, center: torch.Tensor, half: torch.Tensor, R: Optional[torch.Tensor] = None
            ) -> torch.Tensor:
    """Signed distance (..., N) of points (..., N, 3) to an oriented box (negative inside)."""
    q = points - center
    if R is not None:
        q = q @ R  # world -> box frame (R: box-to-world rotation)
    d = q.abs() - half
    outside = d.clamp(min=0).norm(dim=-1)
    inside = d.max(dim=-1).values.clamp(max=0)
    return outside + inside


def aabb_center_half(box) -> tuple[torch.Tensor, torch.Tensor]:
    """(2, 3) axis-aligned box (min corner, max corner) -> (center (3,), half extents (3,))."""
    box = torch.as_tensor(box)
    return 0.5 * (box[0] + box[1]), 0.5 * (box[1] - box[0])


def aabb_sdf(points: torch.Tensor, box) -> torch.Tensor:
    """Signed distance (..., N) of points (..., N, 3) to a (2, 3) axis-aligned box (negative inside)."""
    return box_sdf(points, *aabb_center_half(torch.as_tensor(box, dtype=points.dtype, device=points.device)))


@dataclass
class ObjectGeometry:
    points: torch.Tensor  # (N, 3) world surface points (N = 2048)
    normals: torch.Tensor  # (N, 3) world outward normals
    pose: torch.Tensor  # (4, 4) object-to-world
    sdf_local: Callable[[torch.Tensor], torch.Tensor]  # (B, M, 3) object frame -> (B, M)
    support_center: Optional[torch.Tensor] = None  # (3,) world
    support_half: Optional[torch.Tensor] = None  # (3,) half extents
    support_rot: Optional[torch.Tensor] = None  # (3, 3) box-to-world
    height: float = 0.0  # object centre above the ground (m)

    def sdf(self, points: torch.Tensor) -> torch.Tensor:
        """(B, M, 3) world -> (B, M) signed distance to the object surface (negative inside)."""
        R, t = self.pose[:3, :3], self.pose[:3, 3]
        return self.sdf_local((points - t) @ R)

    def support_sdf(self, points: torch.Tensor) -> torch.Tensor:
        """(B, M, 3) -> (B, M) signed distance to the support box (+inf when there is none)."""
        if self.support_center is None:
            return torch.full(points.shape[:-1], float("inf"), device=points.device)
        return box_sdf(points, self.support_center, self.support_half, self.support_rot)

    def to(self, device) -> "ObjectGeometry":
        mv = lambda x: None if x is None else x.to(device)  # noqa: E731
        return ObjectGeometry(self.points.to(device), self.normals.to(device), self.pose.to(device), self.sdf_local,
                              mv(self.support_center), mv(self.support_half), mv(self.support_rot), self.height)
