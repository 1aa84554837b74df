"""Distractor objects: built-in procedural objects (scenes/procedural.py) standing on the furniture top
beside the grasped object. They are scenery: never contacted, never seen by the optimizers.

Two phases, as the appearance styles (scenes.appearance): the look draws how many there are, their
yaws and materials (sample_appearance); `place_distractors` fits them to a scene's furniture top
with a generator seeded by the look. Each one is drawn among the built-in objects other than the
grasped one and kept only where all of these hold:

- its footprint (the convex hull of its vertices seen from above) lies on the top, EDGE_MARGIN_M
  inside its edges (nothing hangs over);
- it is at least CLEAR_OF_TARGET_M from the grasped object's footprint (over every frame, a lift
  included) and CLEAR_OF_EACH_OTHER_M from the other distractors;
- it keeps FRONT_BAND_M from the front edge, the one facing the body's start: the approach side;
- every vertex is at least CLEAR_OF_BODY_M from every body vertex of every frame, so the reaching
  arm and hand never pass through it.

A slot where none of TRIES positions of IDS_PER_SLOT objects passes is dropped (the record says how
many were asked for and how many stand). Supports other than furniture (a pedestal) get none.
The furniture's collision box (the support's world AABB, scenes.placement.Support) is unchanged:
the distractors stand on its top.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from scenes.scene import AnimatedScene, Material, MeshTrack

SALT = 0x64697374  # "dist": the distractor stream of a look seed
CLEAR_OF_TARGET_M = 0.12
CLEAR_OF_EACH_OTHER_M = 0.03
CLEAR_OF_BODY_M = 0.08
EDGE_MARGIN_M = 0.015
FRONT_BAND_M = 0.10
GAP_M = 0.002  # above the top, as the grasped object's support_gap
TRIES = 60  # positions per object
IDS_PER_SLOT = 3  # objects tried per slot before it is dropped
# how many a look draws where [appearance] distractors is unset: the studio look stays bare
DEFAULT_COUNT = {"studio": (0, 0), "varied": (0, 3)}
_FRONT = {"+x": (1.0, 0.0), "-x": (-1.0, 0.0), "+y": (0.0, 1.0), "-y": (0.0, -1.0)}


def distractor_rng(look_seed: int) -> np.random.Generator:
    """The generator of a look's distractor draws (its own stream: the look's other draws unchanged)."""
    return np.random.default_rng(np.random.SeedSequence([SALT, int(look_seed) & 0xFFFFFFFF]))


def check_count(count) -> Optional[tuple[int, int]]:
    """(low, high) number of distractors, ints with 0 <= low <= high; None passes through."""
    if count is None:
        return None
    try:
        lo, hi = count
    except (TypeError, ValueError):
        raise ValueError(f"appearance distractors {count!r}: expected [low, high]") from None
    whole = all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool) and float(v).is_integer()
                for v in (lo, hi))
    if not whole or not 0 <= lo <= hi:
        raise ValueError(f"appearance distractors {list(count)}: expected whole numbers 0 <= low <= high")
    return int(lo), int(hi)


# ----------------------------------------------------------------------------------- 2D geometry
def _hull(xy: np.ndarray) -> np.ndarray:
    """(K, 2) convex hull of points (N, 2), counter-clockwise."""
    from scipy.spatial import ConvexHull

    xy = np.asarray(xy, np.float64)
    return xy[ConvexHull(xy).vertices]


def _edges(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return P, np.roll(P, -1, axis=0)


def _separated(A: np.ndarray, B: np.ndarray) -> bool:
    """Convex polygons A (K, 2), B (L, 2) are disjoint (separating axis test)."""
    for P in (A, B):
        a, b = _edges(P)
        normals = np.stack([b[:, 1] - a[:, 1], a[:, 0] - b[:, 0]], 1)
        pa, pb = A @ normals.T, B @ normals.T
        if np.any((pa.max(0) < pb.min(0)) | (pb.max(0) < pa.min(0))):
            return True
    return False


def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) distances from points p (N, 2) to segments a -> b (M, 2)."""
    ab = b - a
    t = np.clip(((p[:, None] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18)[None], 0, 1)
    return np.linalg.norm(p[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1)


def polygon_distance(A: np.ndarray, B: np.ndarray) -> float:
    """Distance between convex polygons A (K, 2) and B (L, 2) (0 where they overlap)."""
    if not _separated(A, B):
        return 0.0
    return float(min(_point_segment(A, *_edges(B)).min(), _point_segment(B, *_edges(A)).min()))


# ----------------------------------------------------------------------------------- placing
def _object_footprint(scene: AnimatedScene) -> Optional[np.ndarray]:
    """(K, 2) hull of the grasped object's xy over all frames, None without an object."""
    pts = []
    for m in scene.meshes:
        if m.segment == "object":
            sub = max(1, m.num_vertices() // 500)
            pts += [m.world_vertices(t)[::sub, :2] for t in range(scene.num_frames)]
    return _hull(np.concatenate(pts)) if pts else None


def _body_points(scene: AnimatedScene, lo: np.ndarray, hi: np.ndarray, z0: float) -> np.ndarray:
    """(N, 3) body vertices of every frame inside the xy box lo..hi (2,) and above z0."""
    out = []
    for m in scene.meshes:
        if m.segment != "body":
            continue
        for t in range(scene.num_frames):
            V = m.world_vertices(t)
            keep = np.all((V[:, :2] >= lo) & (V[:, :2] <= hi), 1) & (V[:, 2] >= z0)
            out.append(V[keep])
    return np.concatenate(out) if out else np.zeros((0, 3), np.float32)


def _local_mesh(object_id: str):
    """(vertices (V, 3) float32 centred on the footprint's box centre, bottom at z = 0; faces (F, 3) int32)."""
    from scenes.procedural import make_builtin

    mesh = make_builtin(object_id)
    V = np.asarray(mesh.vertices, np.float64)
    lo, hi = V.min(0), V.max(0)
    V = V - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    return V.astype(np.float32), np.asarray(mesh.faces, np.int32)


def _yaw(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s], [s, c]])


def place_distractors(scene: AnimatedScene, spec: dict) -> tuple[list[MeshTrack], dict]:
    """The distractor tracks of a scene and their record.

    spec: the look's "distractors" entry (requested: int, yaw_deg: list, seed: int). The scene
    needs scene.metadata["placement"]["support"] (kind, top_z, front: meta.json's record), a rigid
    track named "support" (the top) and, for the clearances, its object and body tracks. Each track
    is rigid (vertices (V, 3) in its own frame, transforms (T, 4, 4)), segment "distractor", named
    distractor_<k>, coloured by scenes.procedural.BUILTIN. The record lists each placed one (id,
    mesh, position, yaw) and the count asked for."""
    from scipy.spatial import ConvexHull, cKDTree

    from scenes.furniture import FURNITURE_KINDS
    from scenes.procedural import BUILTIN

    n = int(spec.get("requested", 0))
    record = {"requested": n, "placed": [], "dropped": 0}
    sup = ((scene.metadata.get("placement") or {}).get("support") or {})
    top = next((m for m in scene.meshes if m.name == "support" and m.segment == "support"), None)
    if n == 0:
        return [], record
    if sup.get("kind") not in FURNITURE_KINDS or top is None:
        record.update(dropped=n, dropped_reason="no furniture top")
        return [], record
    top_z = float(sup.get("top_z", top.world_vertices(0)[:, 2].max()))
    TV = top.world_vertices(0).astype(np.float64)
    top_hull = _hull(TV[TV[:, 2] > top_z - 1e-3, :2])
    eq = ConvexHull(top_hull).equations  # (K, 3): n . p + d <= 0 inside
    front = np.asarray(_FRONT.get(sup.get("front"), (0.0, 0.0)))
    front_limit = float((top_hull @ front).max()) - FRONT_BAND_M if front.any() else np.inf
    target = _object_footprint(scene)
    lo, hi = top_hull.min(0), top_hull.max(0)
    body = _body_points(scene, lo - 0.3, hi + 0.3, top_z - 0.05)
    tree = cKDTree(body) if len(body) else None
    rng = np.random.default_rng(int(spec["seed"]))
    target_id = str(scene.metadata.get("object", scene.metadata.get("object_id", "")))
    ids = [str(k) for k in rng.permutation([k for k in BUILTIN if k != target_id])]
    footprints, tracks = [], []
    T = scene.num_frames
    for k in range(n):
        yaw = float(spec["yaw_deg"][k])
        R = _yaw(yaw)
        done = False
        for _ in range(IDS_PER_SLOT):
            if not ids:
                break
            oid = ids.pop(0)
            V, F = _local_mesh(oid)
            hull0 = _hull(V[:, :2]) @ R.T
            sub = V[:: max(1, len(V) // 300)]
            subw = np.c_[sub[:, :2] @ R.T, sub[:, 2]]
            for _ in range(TRIES):
                c = rng.uniform(lo, hi)
                fp = hull0 + c
                if np.any(fp @ eq[:, :2].T + eq[:, 2] > -EDGE_MARGIN_M):
                    continue
                if (fp @ front).max() > front_limit:
                    continue
                if target is not None and polygon_distance(fp, target) < CLEAR_OF_TARGET_M:
                    continue
                if any(polygon_distance(fp, o) < CLEAR_OF_EACH_OTHER_M for o in footprints):
                    continue
                pos = np.array([c[0], c[1], top_z + GAP_M])
                if tree is not None and tree.query(subw + pos, distance_upper_bound=CLEAR_OF_BODY_M)[0].min() \
                        < CLEAR_OF_BODY_M:
                    continue
                M = np.eye(4)
                M[:2, :2] = R
                M[:3, 3] = pos
                name = f"distractor_{len(tracks)}"
                tracks.append(MeshTrack(name=name, faces=F, vertices=V, transforms=np.repeat(M[None], T, 0),
                                        segment="distractor", material=Material(color=BUILTIN[oid][1], roughness=0.4)))
                footprints.append(fp)
                record["placed"].append({"id": oid, "mesh": name, "slot": k, "position": pos.round(4).tolist(),
                                         "yaw_deg": round(yaw, 2)})
                done = True
                break
            if done:
                break
    record["dropped"] = n - len(tracks)
    if len(tracks) < n:
        record["dropped_reason"] = "no free place on the top"
    return tracks, record


__all__ = ["CLEAR_OF_BODY_M", "CLEAR_OF_EACH_OTHER_M", "CLEAR_OF_TARGET_M", "DEFAULT_COUNT", "EDGE_MARGIN_M",
           "FRONT_BAND_M", "check_count", "distractor_rng", "place_distractors", "polygon_distance"]
