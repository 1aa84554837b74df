"""Object signed-distance grids, queried differentiably with trilinear interpolation.

The SDF (negative inside) is sampled exactly (see `mesh_query.mesh_signed_distance`)
on a regular grid of nodes over the object's bounding box padded by `padding`, and
interpolated with `torch.nn.functional.grid_sample` (trilinear, align_corners=True),
so gradients w.r.t. the query points are available.

Accuracy (measured on YCB scans, docs/benchmarks/geometry.md): with the default 2 mm node
spacing the maximum trilinear error within 2 cm of the surface is <= 1 mm for compact objects
(p99 ~0.4-0.7 mm) and ~1.2 mm at a thin rim (features thinner than two voxels are smeared);
3 mm / 4 mm grids reach 1.2-1.8 / 1.7-2.2 mm. Grids are capped at `max_cells` nodes per axis,
so very large objects get a coarser spacing (check `.spacing`).

Points outside the grid box get   sdf(clamp(p)) + |p - clamp(p)|,  an upper bound of the
true distance (triangle inequality) that is exact along the box normals and is
continuous with a non-zero outward gradient.

Cost: exact values are needed only near the surface, so the grid is filled
coarse-to-fine: exact SDF on every 2nd node, trilinear upsampling, then exact
(bounded-distance, cheap) queries for the nodes within `band` of the surface.
Grids are cached on disk by a hash of the mesh and the grid parameters in
$SAGA_CACHE/sdf (default ~/.cache/saga/sdf).
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .mesh_query import mesh_signed_distance

__all__ = ["SDFGrid", "default_cache_dir"]

_CACHE_VERSION = 2


def default_cache_dir() -> Path:
    root = os.environ.get("SAGA_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "saga") / "sdf"


def _mesh_hash(vertices: np.ndarray, faces: np.ndarray, *params) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(vertices, dtype=np.float32).tobytes())
    h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    h.update(repr((_CACHE_VERSION, *params)).encode())
    return h.hexdigest()[:20]


def _fill_grid(vertices, faces, lo, spacing, dims, band, sign):
    """Exact-near-surface SDF on the node grid. Returns (nx, ny, nz) float32."""
    nx, ny, nz = dims
    axes = [lo[i] + spacing * np.arange(dims[i], dtype=np.float64) for i in range(3)]
    # Coarse pass: every 2nd node (dims are odd, so the coarse grid spans the box exactly).
    cax = [a[::2] for a in axes]
    cg = np.stack(np.meshgrid(*cax, indexing="ij"), -1).reshape(-1, 3)
    coarse = mesh_signed_distance(vertices, faces, cg, max_dist=1.0e3, sign=sign)
    coarse = coarse.reshape(len(cax[0]), len(cax[1]), len(cax[2]))
    up = F.interpolate(torch.from_numpy(coarse)[None, None], size=(nx, ny, nz), mode="trilinear",
                       align_corners=True)[0, 0].numpy()
    # Nodes whose upsampled value may be within `band` of the surface: the coarse
    # interpolation error is at most the coarse cell diagonal (SDF is 1-Lipschitz).
    slack = 2.0 * spacing * np.sqrt(3.0)
    near = np.abs(up) < band + slack
    idx = np.nonzero(near)
    pts = np.stack([axes[0][idx[0]], axes[1][idx[1]], axes[2][idx[2]]], -1)
    exact = mesh_signed_distance(vertices, faces, pts, max_dist=band + slack, sign=sign)
    grid = up.astype(np.float32)
    got = ~np.isnan(exact)
    grid[idx[0][got], idx[1][got], idx[2][got]] = exact[got]
    # Nodes in the candidate shell that turned out farther than band+slack: keep the
    # upsampled sign, but they are at least that far.
    miss = ~got
    mi = (idx[0][miss], idx[1][miss], idx[2][miss])
    grid[mi] = np.sign(up[mi]) * np.maximum(np.abs(up[mi]), band + slack)
    grid[::2, ::2, ::2] = coarse  # coarse nodes are exact everywhere
    return grid


class SDFGrid:
    """A signed-distance grid of one rigid object (negative inside), in its own frame.

    values: (nx, ny, nz) float32 node values; node (i, j, k) sits at lo + spacing * (i, j, k).
    """

    def __init__(self, values: torch.Tensor, lo, spacing: float):
        values = torch.as_tensor(values, dtype=torch.float32)
        if values.dim() != 3 or min(values.shape) < 2:
            raise ValueError(f"SDFGrid: values must be (nx, ny, nz) with every size >= 2, got {tuple(values.shape)}")
        self.values = values
        self.spacing = float(spacing)
        self.lo = torch.as_tensor(lo, dtype=torch.float32, device=values.device).reshape(3)
        dims = torch.tensor(values.shape, dtype=torch.float32, device=values.device)
        self.hi = self.lo + self.spacing * (dims - 1)
        # grid_sample wants (N, C, D, H, W) with the last grid coordinate indexing W:
        # store z-y-x so that a point's (x, y, z) maps to (W, H, D).
        self._vol = values.permute(2, 1, 0).contiguous()[None, None]

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_mesh(
        cls,
        vertices,
        faces,
        resolution: float = 0.002,
        padding: float = 0.05,
        band: float = 0.02,
        max_cells: int = 256,
        cache_dir: str | os.PathLike | None = None,
        use_cache: bool = True,
        device: str | torch.device = "cpu",
    ) -> "SDFGrid":
        """Build (or load from the disk cache) the SDF grid of a triangle mesh.

        vertices (V, 3) float, faces (F, 3) int, in the object frame (metres).
        resolution: node spacing in metres (coarsened if an axis would exceed max_cells nodes).
        padding: margin around the bounding box, metres. band: distance from the surface
        within which node values are exact (farther nodes are interpolated from the exact
        coarse grid). cache_dir: default $SAGA_CACHE/sdf or ~/.cache/saga/sdf.
        """
        v = np.asarray(vertices.detach().cpu() if torch.is_tensor(vertices) else vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces.detach().cpu() if torch.is_tensor(faces) else faces, dtype=np.int64).reshape(-1, 3)
        if len(v) == 0 or len(f) == 0:
            raise ValueError("SDFGrid.from_mesh: empty mesh")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"SDFGrid.from_mesh: face indices out of range [0, {len(v)})")
        if resolution <= 0 or padding < 0:
            raise ValueError("SDFGrid.from_mesh: resolution must be > 0 and padding >= 0")
        lo = v.min(0) - padding
        hi = v.max(0) + padding
        spacing = max(float(resolution), float((hi - lo).max()) / (max_cells - 1))
        # Odd node counts so the stride-2 coarse grid covers the box exactly.
        dims = np.ceil((hi - lo) / spacing).astype(int) + 1
        dims = dims + (dims % 2 == 0)
        center = 0.5 * (lo + hi)
        lo = center - 0.5 * spacing * (dims - 1)

        key = _mesh_hash(v, f, round(spacing, 9), round(padding, 9), round(band, 9), tuple(dims))
        cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        path = cache / f"{key}.npz"
        if use_cache and path.exists():
            try:
                with np.load(path) as z:
                    return cls(torch.from_numpy(z["values"]), z["lo"], float(z["spacing"])).to(device)
            except Exception:  # corrupt cache entry: rebuild it
                pass
        values = _fill_grid(v, f, lo, spacing, tuple(int(d) for d in dims), band, "winding")
        if use_cache:
            cache.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez_compressed(tmp, values=values, lo=lo.astype(np.float32), spacing=np.float64(spacing))
            os.replace(tmp, path)
        return cls(torch.from_numpy(values), lo.astype(np.float32), spacing).to(device)

    def to(self, device) -> "SDFGrid":
        return SDFGrid(self.values.to(device), self.lo.to(device), self.spacing)

    @property
    def device(self) -> torch.device:
        return self.values.device

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)

    # -- queries ------------------------------------------------------------------------------
    def query(self, points: torch.Tensor, pose: torch.Tensor | None = None) -> torch.Tensor:
        """Signed distance (negative inside) at points (B, N, 3) or (N, 3) -> (B, N) or (N,).

        pose: optional object-to-world transform (4, 4) or (B, 4, 4); the points are then
        in the world frame and are mapped into the object frame first. Differentiable
        w.r.t. points and pose.
        """
        squeeze = points.dim() == 2
        if squeeze:
            points = points[None]
        if points.dim() != 3 or points.shape[-1] != 3:
            raise ValueError(f"SDFGrid.query: points must be (B, N, 3) or (N, 3), got {tuple(points.shape)}")
        p = points.to(self.values.dtype)
        if pose is not None:
            pose = pose.to(p)
            if pose.dim() == 2:
                pose = pose[None]
            R, t = pose[:, :3, :3], pose[:, :3, 3]
            p = torch.einsum("bji,bnj->bni", R, p - t[:, None])  # R^T (p - t)
        B, N, _ = p.shape
        lo, hi = self.lo.to(p), self.hi.to(p)
        pc = torch.maximum(torch.minimum(p, hi), lo)
        outside = torch.linalg.vector_norm(p - pc, dim=-1)  # 0 inside the box
        g = (2.0 * (pc - lo) / (hi - lo) - 1.0).reshape(1, 1, 1, B * N, 3)
        vol = self._vol if self._vol.device == p.device else self._vol.to(p.device)
        val = F.grid_sample(vol, g, mode="bilinear", padding_mode="border", align_corners=True)
        out = val.reshape(B, N) + outside
        return out[0] if squeeze else out

    __call__ = query

    def gradient(self, points: torch.Tensor, pose: torch.Tensor | None = None) -> torch.Tensor:
        """d sdf / d points, same shape as points (outward surface normal near the surface)."""
        with torch.enable_grad():
            p = points.detach().requires_grad_(True)
            (g,) = torch.autograd.grad(self.query(p, pose).sum(), p)
        return g
