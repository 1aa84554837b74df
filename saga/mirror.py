"""Left-right mirroring: a left-hand grasp is the right-hand grasp of the mirrored world, mirrored back.

The mirror is the vertical plane x = x0 of the world (S: x -> 2 x0 - x), which keeps axis-aligned
support boxes axis-aligned. Anny's template and rig are symmetric about its own x = 0 plane (rest
vertices to 0.4 mm, bone heads to 1.3 mm), so a mirrored body is again an Anny body: bone j's local
rotation L maps onto its mate j' (.L <-> .R) as C^T L C with C = B_j^T S B_j' (B: rest world
rotations; C is improper), i.e. axis-angle w -> -C^T w; the root's rotation G -> S G S.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from saga.body.model import BODY_BONES, EYE_BONES, HAND_BONES, BodyModel, BodyParams
from saga.body.rotations import matrix_to_rot6d, rot6d_to_matrix

SX = np.diag([-1.0, 1.0, 1.0])


def mate(name: str) -> str:
    """A bone or marker's mirror-side name: "x.L" <-> "x.R" (bones), central names unchanged."""
    if name.endswith(".L"):
        return name[:-2] + ".R"
    if name.endswith(".R"):
        return name[:-2] + ".L"
    return name


def world_mirror(x0: float) -> np.ndarray:
    """(4, 4) the reflection x -> 2 x0 - x (its own inverse)."""
    S = np.eye(4)
    S[0, 0], S[0, 3] = -1.0, 2.0 * x0
    return S


def mirror_points(p: np.ndarray, x0: float) -> np.ndarray:
    """(..., 3) world points reflected in x = x0."""
    q = np.array(p, dtype=np.result_type(p, np.float32), copy=True)
    q[..., 0] = 2.0 * x0 - q[..., 0]
    return q


def mirror_box(box: np.ndarray, x0: float) -> np.ndarray:
    """(2, 3) AABB [lo, hi] reflected in x = x0."""
    b = np.array(box, copy=True)
    b[0, 0], b[1, 0] = 2.0 * x0 - box[1, 0], 2.0 * x0 - box[0, 0]
    return b


def mirror_rigid(M: np.ndarray, x0: float) -> np.ndarray:
    """(..., 4, 4) world rigid motions (point -> point) seen in the mirror: S M S."""
    S = world_mirror(x0)
    return S @ np.asarray(M, np.float64) @ S


def mirror_object_pose(pose: np.ndarray, x0: float) -> np.ndarray:
    """(4, 4) canonical -> world pose of an object -> the pose of its mirror image (the canonical
    frame mirrored too, x -> -x, see mirror_grasp_object), a proper rigid transform: S P Sx."""
    Sx = np.diag([-1.0, 1.0, 1.0, 1.0])
    return world_mirror(x0) @ np.asarray(pose, np.float64) @ Sx


class BodyMirror:
    """Mirrors BodyParams, vertices and marker sets of one body model."""

    def __init__(self, bm: BodyModel):
        from scipy.spatial import cKDTree

        self.bm = bm
        labels = list(bm.bone_labels)
        self.bone_mate = np.array([labels.index(mate(n)) for n in labels])
        with torch.no_grad():
            rest = bm.vertices(BodyParams.zeros(1, device=bm.device))[0].cpu().numpy()
        self.rest = rest
        # vertex i's mirror image is vertex perm[i]
        self.vertex_perm = cKDTree(rest).query(rest @ SX)[1]

    def marker_perm(self, vertex_ids) -> np.ndarray:
        """(N,) for markers on vertex_ids (N,): marker i's mirror image is marker perm[i]."""
        from scipy.spatial import cKDTree

        ids = np.asarray(vertex_ids, np.int64)
        pts = self.rest[ids]
        return cKDTree(pts).query(pts @ SX)[1]

    def _corrections(self, phenotype: torch.Tensor) -> torch.Tensor:
        """(B, J, 3, 3) C_j = B_j^T S B_j' for each bone j (rest world rotations of each body shape)."""
        with torch.no_grad():
            Bw = self.bm.rest_bones(self.bm.blend_coeffs(phenotype))[..., :3, :3].double()  # (B, J, 3, 3)
        S = torch.as_tensor(SX, dtype=Bw.dtype, device=Bw.device)
        return Bw.transpose(-1, -2) @ S @ Bw[:, self.bone_mate]

    def params(self, p: BodyParams, x0: float) -> BodyParams:
        """The mirror image of bodies p (B) in the plane x = x0."""
        C = self._corrections(p.phenotype)  # (B, J, 3, 3)
        labels = list(self.bm.bone_labels)

        def mirror_set(pose: torch.Tensor, names, mate_names) -> torch.Tensor:
            """pose (B, K, 3) axis-angle of bones `names` -> that of `mate_names` (their mates, in order)."""
            j = [labels.index(n) for n in names]
            src = [names.index(mate(n)) for n in mate_names]  # which source bone lands on each target
            Cj = C[:, j][:, src]  # (B, K, 3, 3)
            w = pose.double()[:, src]
            return (-(Cj.transpose(-1, -2) @ w[..., None])[..., 0]).to(pose.dtype)

        body = mirror_set(p.body_pose, list(BODY_BONES), list(BODY_BONES))
        both = list(HAND_BONES["L"]) + list(HAND_BONES["R"])
        hands = mirror_set(torch.cat([p.left_hand, p.right_hand], 1), both, both)
        eyes = mirror_set(p.eyes, list(EYE_BONES), list(EYE_BONES))
        S = torch.as_tensor(SX, dtype=torch.float64, device=p.transl.device)
        G = rot6d_to_matrix(p.global_orient).double()
        G2 = matrix_to_rot6d((S @ G @ S).to(p.global_orient.dtype))
        t = p.transl.clone()
        t[:, 0] = 2.0 * x0 - t[:, 0]
        nh = len(HAND_BONES["L"])
        return p.replace(transl=t, global_orient=G2, body_pose=body, left_hand=hands[:, :nh],
                         right_hand=hands[:, nh:], eyes=eyes)


def mirror_sdf(sdf):
    """An object-frame signed distance seen in the mirror x -> -x: an SDFGrid flipped along x (exact),
    any other callable (B, N, 3) -> (B, N) wrapped."""
    if hasattr(sdf, "values"):
        from saga.geometry import SDFGrid

        lo = sdf.lo.clone()
        lo[0] = -sdf.hi[0]
        return SDFGrid(sdf.values.flip(0), lo, sdf.spacing)
    flip = torch.tensor([-1.0, 1.0, 1.0])
    return lambda q: sdf(q * flip.to(q))


def mirror_grasp_object(gobj):
    """A saga.grasp.synthesize.GraspObject's mirror image in its own frame (x -> -x): mesh (faces
    turned to keep the normals outward), label points (same order), SDF grid (flipped), shape."""
    from saga.grasp.shape import analyze_shape

    grid = mirror_sdf(gobj.sdf)
    pts, nrm = gobj.points @ SX.astype(np.float32), gobj.normals @ SX.astype(np.float32)
    return dataclasses.replace(gobj, vertices=gobj.vertices @ SX.astype(np.float32),
                               faces=np.ascontiguousarray(gobj.faces[:, ::-1]), points=pts, normals=nrm,
                               sdf=grid, shape=analyze_shape(pts.astype(np.float64), nrm.astype(np.float64)))


def mirror_inputs(inp: Any, x0: float, grasp_object=None):
    """saga.pipeline.PipelineInputs of the mirrored world: the object's mirror image at the mirrored
    pose, the support box, the start position and facing reflected. grasp_object: the mirrored
    GraspObject (mirror_grasp_object of inp.grasp_object) when the bootstrap synthesizer grasps;
    its SDF then serves the pipeline too."""
    f32 = SX.astype(np.float32)
    if grasp_object is not None:
        sdf = grasp_object.sdf
    else:
        sdf = None if inp.sdf is None else mirror_sdf(inp.sdf)
    sx, sy = inp.start_xy
    fx, fy = inp.start_facing
    return dataclasses.replace(
        inp, points=np.asarray(inp.points) @ f32, normals=np.asarray(inp.normals) @ f32, sdf=sdf,
        pose=mirror_object_pose(inp.pose, x0).astype(np.float32),
        support_box=None if inp.support_box is None else mirror_box(np.asarray(inp.support_box), x0),
        start_xy=(2.0 * x0 - sx, sy), start_facing=(-fx, fy), grasp_object=grasp_object,
        mesh_vertices=None if inp.mesh_vertices is None else np.asarray(inp.mesh_vertices) @ f32,
        mesh_faces=None if inp.mesh_faces is None else np.ascontiguousarray(np.asarray(inp.mesh_faces)[:, ::-1]),
        convex_parts=None if inp.convex_parts is None else [np.asarray(p) @ f32 for p in inp.convex_parts])


__all__ = ["BodyMirror", "mate", "mirror_box", "mirror_grasp_object", "mirror_inputs", "mirror_object_pose",
           "mirror_points", "mirror_rigid", "mirror_sdf", "world_mirror"]
