"""Exact point-to-mesh queries (closest point, signed distance) on the CPU.

Backed by NVIDIA Warp's BVH mesh queries (Warp ships with `anny`, so it is always
installed); falls back to trimesh's (much slower) proximity queries if Warp cannot
be imported. Not differentiable: used to precompute SDF grids and for metrics.

Sign convention everywhere in saga.geometry: NEGATIVE INSIDE the mesh.
"""
from __future__ import annotations

import functools
import os

import numpy as np

__all__ = ["mesh_signed_distance", "is_watertight"]


@functools.lru_cache(maxsize=1)
def _warp():
    """Import + initialise Warp once, quietly; None if unavailable."""
    try:
        import warp as wp
    except Exception:  # pragma: no cover - warp is a dependency of anny
        return None
    # Keep Warp's banner and per-module compile lines off stdout.
    if hasattr(wp, "LOG_ERROR") and hasattr(wp.config, "log_level"):
        wp.config.log_level = max(wp.config.log_level, wp.LOG_ERROR)
    wp.config.quiet = True
    # The native library prints a "no CUDA driver" warning to fd 2 on CPU-only machines.
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return wp


@functools.lru_cache(maxsize=1)
def _kernels():
    wp = _warp()

    @wp.kernel
    def _sdf_normal(mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), max_dist: float,
                    out: wp.array(dtype=float), closest: wp.array(dtype=wp.vec3), hit: wp.array(dtype=wp.int32)):
        i = wp.tid()
        p = pts[i]
        q = wp.mesh_query_point_sign_normal(mesh, p, max_dist)
        if q.result:
            c = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
            out[i] = q.sign * wp.length(p - c)
            closest[i] = c
            hit[i] = 1
        else:
            hit[i] = 0

    @wp.kernel
    def _sdf_winding(mesh: wp.uint64, pts: wp.array(dtype=wp.vec3), max_dist: float,
                     out: wp.array(dtype=float), closest: wp.array(dtype=wp.vec3), hit: wp.array(dtype=wp.int32)):
        i = wp.tid()
        p = pts[i]
        q = wp.mesh_query_point_sign_winding_number(mesh, p, max_dist)
        if q.result:
            c = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
            out[i] = q.sign * wp.length(p - c)
            closest[i] = c
            hit[i] = 1
        else:
            hit[i] = 0

    return {"normal": _sdf_normal, "winding": _sdf_winding}


def is_watertight(vertices: np.ndarray, faces: np.ndarray) -> bool:
    import trimesh

    return bool(trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False).is_watertight)


def mesh_signed_distance(
    vertices: np.ndarray,
    faces: np.ndarray,
    points: np.ndarray,
    max_dist: float = 1.0e3,
    sign: str = "auto",
    return_closest: bool = False,
):
    """Exact signed distance from `points` (N, 3) to the triangle mesh, negative inside.

    max_dist: points farther than this from the surface get NaN (and are cheap to reject).
    sign: "winding" (generalized winding number; robust, also for meshes with holes) or
          "normal" (angle-weighted pseudo-normals; ~1.3x faster, but measured to give the
          wrong sign for ~1 in 20,000 near-surface points of watertight YCB scans).
          "auto" = "winding".
    Returns sd (N,) float32 [, closest (N, 3) float32 (NaN where no hit)].
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float32).reshape(-1, 3)
    faces = np.ascontiguousarray(faces, dtype=np.int32).reshape(-1, 3)
    points = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
    if len(faces) == 0:
        raise ValueError("mesh_signed_distance: mesh has no faces")
    if sign == "auto":
        sign = "winding"
    if sign not in ("normal", "winding"):
        raise ValueError(f"mesh_signed_distance: unknown sign method {sign!r}")
    n = len(points)
    if n == 0:
        empty = np.zeros(0, np.float32)
        return (empty, np.zeros((0, 3), np.float32)) if return_closest else empty

    wp = _warp()
    if wp is None or os.environ.get("SAGA_NO_WARP"):
        return _trimesh_signed_distance(vertices, faces, points, max_dist, return_closest)

    mesh = wp.Mesh(
        points=wp.array(vertices, dtype=wp.vec3, device="cpu"),
        indices=wp.array(faces.ravel(), dtype=wp.int32, device="cpu"),
        support_winding_number=(sign == "winding"),
    )
    pts = wp.array(points, dtype=wp.vec3, device="cpu")
    out = wp.zeros(n, dtype=float, device="cpu")
    closest = wp.zeros(n, dtype=wp.vec3, device="cpu")
    hit = wp.zeros(n, dtype=wp.int32, device="cpu")
    wp.launch(_kernels()[sign], dim=n, inputs=[mesh.id, pts, float(max_dist), out, closest, hit], device="cpu")
    wp.synchronize()
    sd = out.numpy().copy()
    ok = hit.numpy().astype(bool)
    sd[~ok] = np.nan
    if not return_closest:
        return sd
    c = closest.numpy().copy()
    c[~ok] = np.nan
    return sd, c


def _trimesh_signed_distance(vertices, faces, points, max_dist, return_closest):
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    closest, dist, _ = trimesh.proximity.closest_point(mesh, points)
    inside = mesh.contains(points)
    sd = np.where(inside, -dist, dist).astype(np.float32)
    far = dist >= max_dist
    sd[far] = np.nan
    closest = closest.astype(np.float32)
    closest[far] = np.nan
    return (sd, closest) if return_closest else sd
