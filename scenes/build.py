"""Assemble the format-neutral AnimatedScene from a body motion, an object and its placement."""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
from scipy.spatial import cKDTree

from scenes.objects import SceneObject
from scenes.placement import Support
from scenes.scene import SEGMENT_IDS, AnimatedScene, Camera, Light, Material, MeshTrack, Skeleton

SKIN_TONE = (0.745, 0.412, 0.283)  # linear RGB of sRGB (224, 172, 145)
GROUND_COLOR = (0.45, 0.45, 0.43)
SUPPORT_COLOR = (0.55, 0.42, 0.30)


def ground_plane(size: float = 10.0, center_xy: Sequence[float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A square at z = 0 facing +z: vertices (4, 3) float32, faces (2, 3) int32, uvs (4, 2) (1 uv unit = 1 m)."""
    h = size / 2.0
    cx, cy = center_xy
    v = np.array([[cx - h, cy - h, 0], [cx + h, cy - h, 0], [cx + h, cy + h, 0], [cx - h, cy + h, 0]], np.float32)
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    uv = ((v[:, :2] - v[0, :2]) / 1.0).astype(np.float32)
    return v, f, uv


def _per_frame(transform: np.ndarray, T: int, what: str) -> np.ndarray:
    M = np.asarray(transform, dtype=np.float64)
    if M.shape == (4, 4):
        return np.repeat(M[None], T, axis=0)
    if M.shape == (T, 4, 4):
        return M.copy()
    raise ValueError(f"{what}: expected (4, 4) or ({T}, 4, 4), got {M.shape}")


def _labels(labels: Optional[dict], T: int, V: int, what: str) -> dict[str, np.ndarray]:
    out = {}
    for k, lab in (labels or {}).items():
        a = np.asarray(lab, dtype=np.float32)
        if a.shape not in ((V,), (T, V)):
            raise ValueError(f"{what} label {k!r}: expected ({V},) or ({T}, {V}), got {a.shape}")
        out[k] = a
    return out


def object_labels_to_vertices(obj: SceneObject, labels: dict, vertices: np.ndarray) -> dict[str, np.ndarray]:
    """Carry object labels given on obj.points (N,) / obj.vertices (V,) (or (T, .)) to `vertices`
    (M, 3) by nearest neighbour (e.g. SAGA's 2048-point contact map onto the render mesh)."""
    out = {}
    for k, lab in (labels or {}).items():
        a = np.asarray(lab, dtype=np.float32)
        n = a.shape[-1]
        if n == len(obj.points):  # points first: SAGA's contact maps live on the 2048 points
            src = obj.points
        elif n == len(vertices):
            out[k] = a
            continue
        elif n == len(obj.vertices):
            src = obj.vertices
        else:
            raise ValueError(f"object label {k!r} has {n} values: neither {len(obj.points)} points nor {len(obj.vertices)} vertices")
        _, idx = cKDTree(src).query(vertices)
        out[k] = a[..., idx]
    return out


def default_lights(center_xy: Sequence[float], cameras: Sequence[Camera] = ()) -> list[Light]:
    """A 2 m square area light facing down plus a dim constant environment.

    The emitter is one-sided: a camera above it sees its unlit back as a black patch, so it
    rises above the highest camera (at least 3 m) and brightens with the squared height to
    light the scene as it would from 3 m.
    """
    eye_z = [float(np.linalg.inv(c.world_to_cam)[:, 2, 3].max()) for c in cameras]
    z = max([3.0] + [e + 0.5 for e in eye_z])
    L = np.eye(4)
    L[:3, 3] = [center_xy[0], center_xy[1], z]
    return [Light(kind="area", intensity=8.0 * (z / 3.0) ** 2, to_world=L, size=2.0), Light(kind="env", intensity=0.4)]


def support_tracks(support: Support, T: int) -> list[MeshTrack]:
    """One rigid MeshTrack (segment "support") per material part of the support: the first is named
    "support", the others "support_<role>" (scenes.furniture.ROLES: body, legs, handles)."""
    V = np.asarray(support.mesh.vertices, np.float32)
    out = []
    for k, (role, F) in enumerate(support.part_faces()):
        used, inv = np.unique(F, return_inverse=True)
        shade = 1.0 if role in ("top", "body") else 0.55  # legs and handles darker in the plain look
        out.append(MeshTrack(
            name="support" if k == 0 else f"support_{role}", faces=inv.reshape(-1, 3).astype(np.int32),
            vertices=V[used], transforms=_per_frame(support.transform, T, "support.transform"), segment="support",
            material=Material(color=tuple(shade * c for c in SUPPORT_COLOR), roughness=0.7)))
    return out


def build_scene(
    body_vertices: np.ndarray,
    body_faces: np.ndarray,
    obj: SceneObject,
    object_pose: np.ndarray,
    support: Optional[Support],
    fps: float,
    body_labels: Optional[dict] = None,
    object_labels: Optional[dict] = None,
    body_vertex_segments: Optional[np.ndarray] = None,
    keypoints: Optional[dict] = None,
    skeleton: Optional[Skeleton] = None,
    cameras: Sequence[Camera] = (),
    metadata: Optional[dict] = None,
    body_uvs: Optional[np.ndarray] = None,
    ground_size: float = 10.0,
    lights: Optional[list[Light]] = None,
) -> AnimatedScene:
    """One grasp sequence as an AnimatedScene with meshes ground, support (if any), object, body.

    body_vertices (T, V, 3) world; body_faces (F, 3); object_pose (4, 4) or (T, 4, 4) object
    canonical frame -> world (the object track is rigid); body_labels name -> (V,) or (T, V)
    (e.g. "contact"); object_labels on obj.points (N,) or obj.vertices, carried to the render
    mesh; body_vertex_segments (V,) SEGMENT_IDS values (hands); keypoints name -> ((T, K, 3), names).
    Lights default to default_lights (an area light above the cameras plus a dim environment).
    """
    bv = np.asarray(body_vertices, dtype=np.float32)
    if bv.ndim != 3 or bv.shape[2] != 3:
        raise ValueError(f"body_vertices: expected (T, V, 3), got {bv.shape}")
    T, V = bv.shape[:2]
    obj_T = _per_frame(object_pose, T, "object_pose")

    mid_xy = 0.5 * (bv[0, :, :2].mean(0) + obj_T[0, :2, 3])  # between the body's start and the object
    gv, gf, guv = ground_plane(ground_size, center_xy=mid_xy)
    meshes = [MeshTrack(name="ground", faces=gf, vertices=gv, segment="ground", uvs=guv,
                        material=Material(color=GROUND_COLOR, roughness=0.9))]
    if support is not None:
        meshes += support_tracks(support, T)

    textured = obj.visual_vertices is not None
    ov = obj.visual_vertices if textured else obj.vertices
    of = obj.visual_faces if textured else obj.faces
    meshes.append(MeshTrack(
        name="object", faces=of, vertices=ov, transforms=obj_T, segment="object",
        uvs=obj.uvs if textured else None,
        labels=object_labels_to_vertices(obj, object_labels or {}, ov),
        material=Material(color=obj.color, texture=obj.texture if textured else None, roughness=0.4)))

    seg = None
    if body_vertex_segments is not None:
        seg = np.asarray(body_vertex_segments, dtype=np.int32)
        if seg.shape != (V,):
            raise ValueError(f"body_vertex_segments: expected ({V},), got {seg.shape}")
    meshes.append(MeshTrack(
        name="body", faces=np.asarray(body_faces, np.int32), vertices=bv, segment="body",
        vertex_segments=seg, uvs=None if body_uvs is None else np.asarray(body_uvs, np.float32),
        labels=_labels(body_labels, T, V, "body"), material=Material(color=SKIN_TONE, roughness=0.6),
        skeleton=skeleton))

    if lights is None:
        lights = default_lights(mid_xy, cameras)

    meta = {"object_id": obj.id, "object_source": obj.source, "object_mesh_hash": obj.mesh_hash,
            "object_units": obj.units, "object_watertight": obj.watertight, "fps": float(fps), "num_frames": T}
    meta.update(metadata or {})
    kp = {}
    for k, (pos, names) in (keypoints or {}).items():
        pos = np.asarray(pos, dtype=np.float32)
        if pos.ndim != 3 or pos.shape[0] != T or pos.shape[1] != len(names):
            raise ValueError(f"keypoints {k!r}: expected ({T}, {len(names)}, 3), got {pos.shape}")
        kp[k] = (pos, list(names))
    scene = AnimatedScene(fps=float(fps), num_frames=T, meshes=meshes, cameras=list(cameras), lights=lights,
                          keypoints=kp, metadata=meta)
    scene.validate()
    return scene


__all__ = ["build_scene", "support_tracks", "default_lights", "ground_plane", "object_labels_to_vertices", "SKIN_TONE", "SEGMENT_IDS"]
