"""Object signed-distance grid and box helpers for the grasp losses (private to saga.grasp).

`ObjectSDF` samples the object's signed distance (negative inside) on a regular grid in
the object's canonical frame once, then answers batched queries by trilinear
interpolation (`grid_sample`), which is differentiable in the query points. Unsigned
distance comes from a k-d tree over dense surface samples, the sign from the nearest
sample's face normal (trimesh's ray-based inside test needs tens of GB on the 16k-face
YCB scans; the normal test needs O(N) memory and is exact for closed meshes wherever the
samples are denser than the wall thickness). Outside the grid the value is
the distance to the grid box plus the value at the clamped point (an upper bound).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F


@dataclass
class ObjectSDF:
    grid: torch.Tensor  # (D, H, W) signed distance, metres, indexed [x, y, z]
    lo: torch.Tensor  # (3,) grid corner (object frame)
    hi: torch.Tensor  # (3,) opposite corner

    @classmethod
    def from_mesh(cls, vertices: np.ndarray, faces: np.ndarray, spacing: float = 0.003, pad: float = 0.04,
                  max_cells: int = 112, n_surface: int = 60000, seed: int = 0, device="cpu") -> "ObjectSDF":
        import trimesh
        from scipy.spatial import cKDTree

        mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces), process=False)
        lo, hi = mesh.bounds[0] - pad, mesh.bounds[1] + pad
        spacing = max(spacing, float((hi - lo).max()) / (max_cells - 1))
        n = np.maximum(np.ceil((hi - lo) / spacing).astype(int) + 1, 2)
        hi = lo + (n - 1) * spacing
        axes = [np.linspace(lo[i], hi[i], n[i]) for i in range(3)]
        g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        rng = np.random.default_rng(seed)
        surf, fi = trimesh.sample.sample_surface(mesh, n_surface, seed=rng)
        normals = mesh.face_normals[fi]
        dist, idx = cKDTree(surf).query(g, workers=1)
        side = np.einsum("ij,ij->i", g - surf[idx], normals[idx])
        sd = np.where(side < 0, -dist, dist).reshape(*n).astype(np.float32)
        return cls(torch.from_numpy(sd).to(device), torch.tensor(lo, dtype=torch.float32, device=device),
                   torch.tensor(hi, dtype=torch.float32, device=device))

    def to(self, device) -> "ObjectSDF":
        return ObjectSDF(self.grid.to(device), self.lo.to(device), self.hi.to(device))

    def query(self, points: torch.Tensor) -> torch.Tensor:
        """(B, N, 3) object-frame points -> (B, N) signed distance (negative inside)."""
        B, N, _ = points.shape
        clamped = torch.maximum(torch.minimum(points, self.hi), self.lo)
        outside = (points - clamped).norm(dim=-1)
        u = 2.0 * (clamped - self.lo) / (self.hi - self.lo) - 1.0  # [-1, 1]
        # grid_sample's (x, y, z) index (W, H, D): our grid is [x, y, z] = (D, H, W) -> flip
        vals = F.grid_sample(self.grid[None, None].expand(B, 1, *self.grid.shape),
                             u.flip(-1).view(B, N, 1, 1, 3), mode="bilinear", padding_mode="border",
                             align_corners=True)
        return vals.view(B, N) + outside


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
