"""Retargeting source clips onto Anny.

Two steps:
1. Drive Anny's `cmu_mb` rig (bones named for the CMU skeleton, same mesh as the
   default rig) with the clip. Each cmu_mb bone c follows one source bone s:
   its world orientation is  W_c(t) = dG_s(t) C_c P_c,  where dG_s(t) is the source
   bone's world rotation from its rest pose (`Clip.delta`), P_c the cmu_mb rest
   orientation and C_c the smallest rotation taking the Anny rest bone direction onto
   the source rest bone direction. C_c absorbs the rest-pose difference (the CMU
   T-pose or arms-down BVH rest vs Anny's A-pose). The root follows the source root
   translation, scaled by the ratio of leg lengths; the phenotype's height is chosen
   so that Anny's leg length matches the subject's.
2. Express every frame on the default rig (`saga.body.BodyModel`) in closed form,
   root to leaves (`DefaultRigFitter.initial_params`, in the spirit of
   `anny.AnnyInverter`'s joint-wise registration): each bone's head is where its posed
   parent puts it; a bone with skin of its own takes the rotation about that head that
   best maps its most-weighted rest vertices onto the cmu_mb-posed ones, pinned by where
   its skinned children's heads must go (weighted Kabsch); a bone without (clavicle,
   shoulder01, neck) turns so its first skinned descendant's head lands right. World
   orientations become local-bone axis-angles. An optional batched Adam refinement
   (`steps` > 0; off by default: it adds frame-to-frame jitter for no accuracy gain)
   fits markers + a vertex sample with a foot-lock term. A per-clip height offset puts
   the soles on the floor.
Measured (docs/benchmarks/mocap.md): round-trip marker error ~0.5 cm on CMU walks, and the
feet slide no more than the source's where the source foot is planted.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from saga.body.model import BODY_BONES, HAND_BONES, BodyModel, BodyParams, default_body
from saga.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rot6d, special_procrustes
from saga.data.clip import Clip

CMU_MB_BONES = (
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LowerBack", "Spine", "Spine1",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LThumb", "LeftFingerBase", "LeftHandFinger1",
    "Neck", "Neck1", "Head", "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RThumb",
    "RightFingerBase", "RightHandFinger1", "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
)


def _sided(table: dict[str, str]) -> dict[str, str]:
    out = {}
    for k, v in table.items():
        if "{S}" in k or "{s}" in k or "{Side}" in k:
            for S, s, Side in (("L", "l", "Left"), ("R", "r", "Right")):
                out[k.format(S=S, s=s, Side=Side)] = v.format(S=S, s=s, Side=Side)
        else:
            out[k] = v
    return out


# cmu_mb bone <- source bone, per source naming convention.
ASF_TO_CMU_MB = _sided({
    "root": "Hips", "{s}hipjoint": "{S}HipJoint", "{s}femur": "{Side}UpLeg", "{s}tibia": "{Side}Leg",
    "{s}foot": "{Side}Foot", "{s}toes": "{Side}ToeBase", "lowerback": "LowerBack", "upperback": "Spine",
    "thorax": "Spine1", "lowerneck": "Neck", "upperneck": "Neck1", "head": "Head",
    "{s}clavicle": "{Side}Shoulder", "{s}humerus": "{Side}Arm", "{s}radius": "{Side}ForeArm",
    "{s}wrist": "{Side}Hand", "{s}hand": "{Side}FingerBase", "{s}fingers": "{Side}HandFinger1",
    "{s}thumb": "{S}Thumb",
})
# cgspeed "3dsMax-friendly" BVH names (cmu/bvh/131_*.bvh).
BVH_3DSMAX_TO_CMU_MB = _sided({
    "Hips": "Hips", "{S}HipJoint": "{S}HipJoint", "{Side}Hip": "{Side}UpLeg", "{Side}Knee": "{Side}Leg",
    "{Side}Ankle": "{Side}Foot", "{Side}Toe": "{Side}ToeBase", "lowerback": "LowerBack", "Chest": "Spine",
    "Chest2": "Spine1", "lowerneck": "Neck", "Neck": "Neck1", "Head": "Head", "{Side}Collar": "{Side}Shoulder",
    "{Side}Shoulder": "{Side}Arm", "{Side}Elbow": "{Side}ForeArm", "{Side}Wrist": "{Side}Hand",
    "{s}hand": "{Side}FingerBase", "{S}Fingers": "{Side}HandFinger1", "{S}Thumb": "{S}Thumb",
})
# cgspeed "MotionBuilder-friendly" BVH names: the cmu_mb names, except the index finger.
BVH_MB_TO_CMU_MB = {**{b: b for b in CMU_MB_BONES}, "LeftHandIndex1": "LeftHandFinger1",
                    "RightHandIndex1": "RightHandFinger1"}
# 15-joint AMP humanoid: the unmapped cmu_mb bones keep their rest offset to the parent.
AMP_TO_CMU_MB = {"pelvis": "Hips", "torso": "Spine", "head": "Neck1"}
for _side, _Side in (("left", "Left"), ("right", "Right")):
    AMP_TO_CMU_MB.update({f"{_side}_upper_arm": f"{_Side}Arm", f"{_side}_lower_arm": f"{_Side}ForeArm",
                          f"{_side}_hand": f"{_Side}Hand", f"{_side}_thigh": f"{_Side}UpLeg",
                          f"{_side}_shin": f"{_Side}Leg", f"{_side}_foot": f"{_Side}Foot"})


def cmu_mb_mapping(clip: Clip) -> dict[str, int]:
    """cmu_mb bone -> index of the source bone it follows (unmapped bones keep their rest offset to the parent)."""
    names = set(clip.bone_names)
    best, best_n = None, -1
    for table in (ASF_TO_CMU_MB, BVH_3DSMAX_TO_CMU_MB, BVH_MB_TO_CMU_MB, AMP_TO_CMU_MB):
        n = len(names & set(table))
        if n > best_n:
            best, best_n = table, n
    out = {best[n]: clip.index(n) for n in clip.bone_names if n in best}
    if "Hips" not in out:
        raise ValueError(f"{clip.name}: no root bone among {clip.bone_names[:5]}... (unknown skeleton naming)")
    if len(out) < 9:
        raise ValueError(f"{clip.name}: only {len(out)} bones map onto Anny's cmu_mb rig; unknown skeleton naming")
    return out


def _kabsch(x: torch.Tensor, y: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Weighted rigid fit y ~ R x + t over (..., N, 3) points, (..., N) weights -> R (..., 3, 3), t (..., 3)."""
    ws = w.sum(-1, keepdim=True).clamp_min(1e-12)
    cx = (w[..., None] * x).sum(-2) / ws
    cy = (w[..., None] * y).sum(-2) / ws
    M = torch.einsum("...n,...ni,...nj->...ij", w, y - cy[..., None, :], x - cx[..., None, :])
    R = special_procrustes(M)
    return R, cy - (R @ cx[..., None])[..., 0]


def _batched_min_rotation(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(T, 3), (T, 3) -> (T, 3, 3) smallest rotations taking the directions of a onto b."""
    a = torch.nn.functional.normalize(a, dim=-1)
    b = torch.nn.functional.normalize(b, dim=-1)
    v = torch.cross(a, b, dim=-1)
    s = v.norm(dim=-1).clamp_min(1e-9)
    ang = torch.atan2(s, (a * b).sum(-1))
    return axis_angle_to_matrix(v / s[:, None] * ang[:, None])


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3,), (3,) unit -> 3x3 smallest rotation taking a onto b."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = np.linalg.norm(v)
    if s < 1e-8:
        if c > 0:
            return np.eye(3)
        axis = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * ((1 - c) / s**2)


@functools.lru_cache(maxsize=2)
def _cmu_mb_anny(device: str):
    import anny  # first build of this rig takes ~3 min, then it is cached in ~/.cache/anny

    m = anny.Anny(rig="cmu_mb", pose_parameterization="world-orient", skinning_method="lbs").to(torch.float32)
    return m.to(device).eval()


class CmuMbRig:
    """Anny with the `cmu_mb` rig, posed by world bone orientations."""

    def __init__(self, device="cpu"):
        self.device = torch.device(device)
        self.anny = _cmu_mb_anny(str(self.device))
        self.bone_labels = list(self.anny.bone_labels)
        self.parents = [int(p) for p in self.anny.bone_parents]

    def coeffs(self, phenotype: torch.Tensor) -> torch.Tensor:
        m = self.anny
        p = phenotype.to(self.device).clamp(0, 1)
        return m._get_phenotype_blendshape_coefficients(p, p.new_zeros(p.shape[0], len(m.local_change_labels)),
                                                        p.new_zeros(p.shape[0], len(m.facial_action_labels)))

    def rest(self, phenotype: torch.Tensor) -> dict[str, torch.Tensor]:
        """(1, 6) -> {'rest_vertices' (1, V, 3), 'rest_bone_poses' (1, 31, 4, 4)}."""
        return self.anny.get_rest_model(self.coeffs(phenotype))

    def leg_length(self, phenotype: torch.Tensor) -> torch.Tensor:
        m = self.anny
        c = self.coeffs(phenotype)
        P = m.template_bone_heads[None] + torch.einsum("bk,kjc->bjc", c, m.bone_heads_blendshapes)
        i, k, f = (self.bone_labels.index(n) for n in ("LeftUpLeg", "LeftLeg", "LeftFoot"))
        return (P[:, k] - P[:, i]).norm(dim=-1) + (P[:, f] - P[:, k]).norm(dim=-1)

    def pose(self, orient: torch.Tensor, root: torch.Tensor, phenotype: torch.Tensor, vertex_ids=None):
        """World orientations (T, 31, 3, 3) and root head (T, 3) -> (vertices (T, Vs, 3), bone poses (T, 31, 4, 4))."""
        rest = self.rest(phenotype)
        T = orient.shape[0]
        D = torch.zeros(T, len(self.bone_labels), 4, 4, dtype=orient.dtype, device=orient.device)
        D[..., :3, :3] = orient
        D[:, 0, :3, 3] = root
        D[..., 3, 3] = 1
        Tr, W = self.anny.get_bone_transforms(D, rest["rest_bone_poses"], pose_parameterization="world-orient")
        rv = rest["rest_vertices"]
        m = self.anny
        wi = m.vertex_bone_indices.long()
        ww = m.vertex_bone_weights
        if vertex_ids is not None:
            rv, wi, ww = rv[:, vertex_ids], wi[vertex_ids], ww[vertex_ids]
        A = torch.einsum("vk,tvkrc->tvrc", ww, Tr[:, wi, :3, :])  # (T, Vs, 3, 4)
        v = (A[..., :3] @ rv[0][None, :, :, None]).squeeze(-1) + A[..., 3]
        return v, W


def match_phenotype(clip: Clip, rig: CmuMbRig, base: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, float]:
    """Phenotype (1, 6) whose 'height' gives Anny the subject's leg length; and the leg-length ratio Anny/source."""
    names = clip.bone_names
    m = cmu_mb_mapping(clip)
    inv = {v: k for k, v in m.items()}
    up, knee, foot = (m.get(n) for n in ("LeftUpLeg", "LeftLeg", "LeftFoot"))
    if None in (up, knee, foot):
        raise ValueError(f"{clip.name}: left leg bones not found in {names}")
    h = clip.rest_heads
    src_leg = float(np.linalg.norm(h[knee] - h[up]) + np.linalg.norm(h[foot] - h[knee]))
    p = torch.full((1, 6), 0.5) if base is None else base.clone().reshape(1, 6)
    lo, hi = 0.0, 1.0
    for _ in range(18):  # leg length grows with the height parameter
        mid = 0.5 * (lo + hi)
        p[0, 4] = mid
        if float(rig.leg_length(p)) < src_leg:
            lo = mid
        else:
            hi = mid
    p[0, 4] = 0.5 * (lo + hi)
    del inv
    return p, float(rig.leg_length(p)) / src_leg


def drive_cmu_mb(clip: Clip, rig: CmuMbRig, phenotype: torch.Tensor, scale: float, vertex_ids=None,
                 chunk: int = 256):
    """Pose the cmu_mb rig with a clip -> (vertices (T, Vs, 3), bone poses (T, 31, 4, 4)) float32."""
    mapping = cmu_mb_mapping(clip)
    P = rig.rest(phenotype)["rest_bone_poses"][0].double().cpu().numpy()  # (31, 4, 4)
    dG = clip.delta()  # (T, J, 3, 3)
    T = clip.num_frames
    labels, parents = rig.bone_labels, rig.parents
    W = np.zeros((T, len(labels), 3, 3))
    for c, name in enumerate(labels):  # parents come first in Anny's bone order
        s = mapping.get(name)
        Pc = P[c, :3, :3]
        if s is None:
            p = parents[c]
            W[:, c] = W[:, p] @ (P[p, :3, :3].T @ Pc)
            continue
        C = np.eye(3)
        src_dir = clip.rest_tails[s] - clip.rest_heads[s]
        if c != 0 and np.linalg.norm(src_dir) > 0.01:
            C = _min_rotation(Pc[:, 1], src_dir / np.linalg.norm(src_dir))  # Anny bones point along local y
        W[:, c] = dG[:, s] @ (C @ Pc)
    root = clip.heads[:, mapping["Hips"]] * scale
    orient = torch.as_tensor(W, dtype=torch.float32, device=rig.device)
    root = torch.as_tensor(root, dtype=torch.float32, device=rig.device)
    vs, ws = [], []
    with torch.no_grad():
        for a in range(0, T, chunk):
            v, w = rig.pose(orient[a:a + chunk], root[a:a + chunk], phenotype.to(rig.device), vertex_ids)
            vs.append(v)
            ws.append(w)
    return torch.cat(vs), torch.cat(ws)


# The refinement's correction is a cubic B-spline with a knot every this many frames (see refine).
REFINE_KNOT_SPACING = 3
# Bumped whenever a change alters retargeted motions: caches of retargeted clips key on it.
RETARGET_VERSION = 2


# --- default-rig fit --------------------------------------------------------------
class DefaultRigFitter:
    """Default-rig BodyParams from cmu_mb-posed meshes (see the module docstring)."""

    def __init__(self, bm: Optional[BodyModel] = None, top_k: int = 48, min_weight: float = 0.05):
        self.bm = bm or default_body()
        W = self.bm.skin_weights  # (V, J)
        J = W.shape[1]
        ids = torch.zeros(J, top_k, dtype=torch.long)
        wts = torch.zeros(J, top_k)
        for j in range(J):
            # the most-weighted vertices, spread over the bone (many carry weight 1: take every n-th)
            col = W[:, j]
            cand = torch.nonzero(col >= max(min_weight, 0.5 * float(col.max()))).flatten()
            if cand.numel() >= top_k:
                i = cand[torch.linspace(0, cand.numel() - 1, top_k).long()]
            else:
                i = col.topk(top_k).indices
            w = col[i]
            ids[j], wts[j] = i, torch.where(w >= min_weight, w, torch.zeros_like(w))
        # root: no skin weight of its own; it follows the pelvis and lower spine
        lab = self.bm.bone_labels
        pel = [lab.index(n) for n in ("pelvis.L", "pelvis.R", "spine05", "spine04")]
        w, i = W[:, pel].sum(1).topk(top_k)
        ids[0], wts[0] = i, w
        self.ids, self.wts = ids.to(self.bm.device), wts.to(self.bm.device)
        self.valid = (wts > 0).sum(1) >= 4
        # bones that carry skin of their own; the others aim at their first such descendant
        self.dominant = [bool(j > 0 and (W[:, j] > 0.5).sum() >= 4) for j in range(J)]
        parents = self.bm.bone_parents
        kids = [[c for c in range(J) if parents[c] == j] for j in range(J)]
        self.dominant_kids = [[c for c in kids[j] if self.dominant[c]] for j in range(J)]
        self.child_weight = 30.0  # relative to the bone's own vertex weights
        self.aim = []
        for j in range(J):
            d = kids[j][0] if kids[j] else -1
            while d >= 0 and not self.dominant[d]:
                d = kids[d][0] if kids[d] else -1
            self.aim.append(d)
        self.U = self.bm.anny.reference_bone_orientations  # (J, 3, 3) or None

    def rest(self, phenotype: torch.Tensor):
        c = self.bm.blend_coeffs(phenotype.to(self.bm.device))
        return self.bm.rest_vertices(c)[0], self.bm.rest_bones(c)[0]  # (V, 3), (J, 4, 4)

    @torch.no_grad()
    def initial_params(self, verts: torch.Tensor, phenotype: torch.Tensor) -> BodyParams:
        """Closed-form BodyParams (T frames) from cmu_mb-posed vertices (T, V, 3).

        Root to leaves: each bone's head is where its posed parent puts it; a bone with its own skin
        takes the rotation about that head that best maps its rest vertices onto the posed ones
        (weighted Kabsch); a bone without (clavicle, shoulder01, neck) turns so that its first skinned
        descendant's head lands where that descendant's free rigid fit puts it.
        """
        bm = self.bm
        rv, P = self.rest(phenotype)
        T, J = verts.shape[0], bm.num_joints
        dev = verts.device
        X = rv[self.ids]  # (J, k, 3)
        Y = verts[:, self.ids]  # (T, J, k, 3)
        w = self.wts[None].expand(T, -1, -1)
        Rf, tf = _kabsch(X[None].expand(T, -1, -1, -1), Y, w)
        h, Rr = P[:, :3, 3], P[:, :3, :3]
        goal = (Rf @ h[None, :, :, None])[..., 0] + tf  # (T, J, 3) each bone's head per its free fit
        off = bm.bone_offsets(P[None])[0]  # (J, 3) each head in its parent's posed frame
        parents = bm.bone_parents
        Wr = torch.zeros(T, J, 3, 3, device=dev)
        H = torch.zeros(T, J, 3, device=dev)
        Wr[:, 0], H[:, 0] = Rf[:, 0], goal[:, 0]
        for j in range(1, J):
            pj = parents[j]
            H[:, j] = H[:, pj] + (Wr[:, pj] @ off[j][None, :, None])[..., 0]
            inherit = Wr[:, pj] @ Rr[pj].T @ Rr[j]
            if self.dominant[j]:
                xr = X[j] - h[j]
                yr = Y[:, j] - H[:, j, None]
                # rotation about the head only (Kabsch without centring)
                M = torch.einsum("tk,tki,kj->tij", w[:, j], yr, xr)
                # pinned by where the skinned children's heads must go, so errors do not pile up the chain
                wsum = w[:, j].sum(-1)
                for k in self.dominant_kids[j]:
                    M = M + self.child_weight * wsum[:, None, None] * torch.einsum(
                        "ti,j->tij", goal[:, k] - H[:, j], h[k] - h[j])
                Wr[:, j] = special_procrustes(M) @ Rr[j]
            elif self.aim[j] >= 0:
                d = self.aim[j]
                a = (Wr[:, pj] @ Rr[pj].T @ (h[d] - h[j])[:, None])[..., 0]
                b = goal[:, d] - H[:, j]
                Wr[:, j] = _batched_min_rotation(a, b) @ inherit
            else:
                Wr[:, j] = inherit
        U = Rr if self.U is None else self.U
        par = torch.tensor([0] + parents[1:], device=dev)
        # local-bone: W_c = W_p U_p^T U_c D_c  ->  D_c = U_c^T U_p W_p^T W_c
        D = U.transpose(-1, -2)[None] @ U[par][None] @ Wr[:, par].transpose(-1, -2) @ Wr
        aa = matrix_to_axis_angle(D)
        p = BodyParams.zeros(T, device=bm.device)
        return p.replace(transl=H[:, 0], global_orient=matrix_to_rot6d(Wr[:, 0]), body_pose=aa[:, bm.body_idx],
                         left_hand=aa[:, bm.lhand_idx], right_hand=aa[:, bm.rhand_idx],
                         phenotype=phenotype.to(bm.device).expand(T, 6).clone())

    def refine(self, params: BodyParams, targets: torch.Tensor, target_ids: torch.Tensor, steps: int = 40,
               lr: float = 0.01, lock: Optional[dict] = None, knot_spacing: int = REFINE_KNOT_SPACING) -> BodyParams:
        """Adam over all frames on the target vertices (T, N, 3) at `target_ids` (N,).

        The correction to `params` is a cubic B-spline over the frames with a knot every `knot_spacing`
        frames (0: one free value per frame). Free per frame, the refinement added frame-rate jitter to
        the smooth closed-form fit (an HDM05 pelvis' jerk went from 45 to 152 m/s^3; the source's: 44).
        lock: optional {'ids': (F,) foot vertex ids, 'mask': (T-1, F) float, 'weight': float}: penalizes the
        horizontal motion of those vertices between frames t and t+1 where mask is set (planted source feet).
        """
        from saga.motion.basis import smooth_basis, spline_track

        names = ("transl", "global_orient", "body_pose", "left_hand", "right_hand")
        T = params.transl.shape[0]
        if knot_spacing > 0 and T >= 3:
            basis = smooth_basis(T, knot_spacing, fixed_ends=False).to(self.bm.device)
            coeffs = {n: torch.zeros(basis.shape[1], *getattr(params, n).shape[1:], device=self.bm.device,
                                     requires_grad=True) for n in names}
            base = params.detach()

            def current() -> BodyParams:
                return base.replace(**{n: spline_track(getattr(base, n), basis, coeffs[n]) for n in names})
            free = list(coeffs.values())
        else:
            p0 = params.detach().requires_grad_(names)

            def current() -> BodyParams:
                return p0
            free = [getattr(p0, n) for n in names]
        opt = torch.optim.Adam(free, lr=lr)
        sched = torch.optim.lr_scheduler.MultiStepLR(opt, [int(steps * 0.6), int(steps * 0.85)], 0.3)
        ids = target_ids.to(self.bm.device)
        vid = ids if lock is None else torch.cat([ids, lock["ids"].to(self.bm.device)])
        shape = self.bm.shape(params.phenotype[:1])
        for _ in range(steps):
            opt.zero_grad()
            p = current()
            v = self.bm(p, vertex_ids=vid, shape=shape).vertices
            loss = ((v[:, : ids.numel()] - targets) ** 2).sum(-1).mean()
            if lock is not None:
                f = v[:, ids.numel():, :2]
                dv = (f[1:] - f[:-1]).norm(dim=-1)  # (T-1, F)
                loss = loss + lock["weight"] * (dv * lock["mask"]).pow(2).sum() / lock["mask"].sum().clamp_min(1)
            # a weak pull to rest keeps unobserved twists (clavicles, neck) tame
            loss = loss + 1e-5 * (p.body_pose ** 2).sum(-1).mean()
            loss.backward()
            opt.step()
            sched.step()
        with torch.no_grad():
            return current().detach()


@dataclass
class Retargeted:
    """One clip on the default Anny rig (T frames at `fps`)."""

    name: str
    source: str
    fps: float
    params: BodyParams  # T frames
    joints: torch.Tensor  # (T, 104, 3)
    markers: torch.Tensor  # (T, 79, 3)
    cmu_markers: torch.Tensor  # (T, 79, 3) markers of the cmu_mb-posed mesh (the fit target)
    src_planted: np.ndarray  # (T, 2) bool: source left/right foot planted
    stats: dict


# --- marker / vertex sets (saga.body.markers) ---------------------------------------------
def marker_ids(name: str = "motion79") -> torch.Tensor:
    from saga.body.markers import load_marker_set

    return torch.as_tensor(np.asarray(load_marker_set(name).vertex_ids), dtype=torch.long)


def vertex_set(name: str) -> torch.Tensor:
    from saga.body.markers import load_vertex_sets

    return torch.as_tensor(np.asarray(load_vertex_sets()[name]), dtype=torch.long)


FOOT_POINTS = ("left_heel", "left_toe", "right_heel", "right_toe")  # the order of every foot-contact array


def source_foot_points(clip: Clip) -> np.ndarray:
    """(T, 4, 3) source ankle and toe positions (left heel, left toe, right heel, right toe)."""
    m = cmu_mb_mapping(clip)
    out = []
    for side in ("Left", "Right"):
        foot = m.get(f"{side}Foot")
        toe = m.get(f"{side}ToeBase")
        out.append(clip.heads[:, foot])
        # toe joint; without a toe bone (AMP) the foot bone's tail
        out.append(clip.heads[:, toe] if toe is not None else clip.tails[:, foot])
    return np.stack(out, 1)


def planted(points: np.ndarray, fps: float, max_speed: float = 0.25, max_height: float = 0.12) -> np.ndarray:
    """(T, P, 3) -> (T, P) bool: speed below max_speed (m/s) and within max_height of the point's lowest z."""
    v = np.zeros(points.shape[:2])
    d = np.linalg.norm(np.diff(points, axis=0), axis=-1) * fps
    v[1:-1] = 0.5 * (d[1:] + d[:-1])
    v[0], v[-1] = d[0], d[-1]
    z = points[..., 2]
    return (v < max_speed) & (z - z.min(0, keepdims=True) < max_height)


def _sliding(points: np.ndarray, mask: np.ndarray) -> float:
    """Mean horizontal displacement per frame (m) of (T, P, 3) points over pairs (t, t+1) planted at both."""
    m = mask[1:] & mask[:-1]
    d = np.linalg.norm(np.diff(points[..., :2], axis=0), axis=-1)
    return float(d[m].mean()) if m.any() else 0.0


class Retargeter:
    """clip -> `Retargeted` on the default rig. Reuse one instance for a corpus."""

    def __init__(self, device="cpu", n_vertex_targets: int = 200, steps: int = 40, lr: float = 0.002,
                 lock_weight: float = 30.0):
        """steps: Adam steps of the all-frames refinement with the planted-foot lock after the
        closed-form fit (0: closed form only, ~3x faster; on HDM05 jog clips its feet slid 0.28-0.31
        cm/frame where the source's were planted and slid 0.23-0.27, with 40 steps 0.11-0.13)."""
        self.device = torch.device(device)
        self.rig = CmuMbRig(device)
        self.fitter = DefaultRigFitter(default_body(device))
        self.bm = self.fitter.bm
        self.marker_ids = marker_ids("motion79")
        # a fixed, even sample of the outer skin as extra fit targets
        V = self.bm.num_vertices
        self.sample_ids = torch.linspace(0, V - 1, n_vertex_targets).long()
        self.target_ids = torch.cat([self.marker_ids, self.sample_ids])
        self.foot_ids = [vertex_set(n) for n in FOOT_POINTS]
        self.steps, self.lr, self.lock_weight = steps, lr, lock_weight
        self.needed_ids = torch.unique(torch.cat([self.fitter.ids.flatten().cpu(), self.target_ids,
                                                  *self.foot_ids])).to(self.device)

    def __call__(self, clip: Clip, fps: float = 30.0, chunk: int = 256) -> Retargeted:
        c = clip.resample(fps)
        T = c.num_frames
        phen, scale = match_phenotype(c, self.rig)
        # drive cmu_mb and take the closed-form default-rig pose chunk by chunk (full meshes are big)
        inits, targets = [], []
        need = self.needed_ids
        V = self.bm.num_vertices
        for a in range(0, T, chunk):
            vs, _ = drive_cmu_mb(c.segment(a, a + chunk), self.rig, phen, scale, vertex_ids=need)
            v = vs.new_zeros(vs.shape[0], V, 3)
            v[:, need] = vs  # only the rows the fit reads are filled
            inits.append(self.fitter.initial_params(v, phen))
            targets.append(v[:, self.target_ids])
        p0 = BodyParams.cat(inits)
        tgt = torch.cat(targets)
        nm = self.marker_ids.numel()
        # planted source feet -> lock the matching Anny heel / toe vertices
        src = source_foot_points(c) * scale
        src_pl = planted(src, fps)
        lock_ids = torch.cat(self.foot_ids)
        owner = torch.cat([torch.full((len(f),), k) for k, f in enumerate(self.foot_ids)])
        pl = torch.as_tensor(src_pl)
        mask = (pl[1:] & pl[:-1])[:, owner].float().to(self.device)
        lock = {"ids": lock_ids, "mask": mask, "weight": self.lock_weight}
        shape = self.bm.shape(phen)
        out_ids = torch.cat([lock_ids, self.marker_ids]).to(self.device)
        nl = lock_ids.numel()
        with torch.no_grad():
            f0 = self.bm(p0, vertex_ids=out_ids, shape=shape).vertices[:, :nl].cpu().numpy()
        init_slide = _sliding(np.stack([f0[:, owner.numpy() == k].mean(1) for k in range(4)], 1), src_pl)
        p = p0
        if self.steps > 0:
            p = self.fitter.refine(p0, tgt, self.target_ids, steps=self.steps, lr=self.lr, lock=lock)
        with torch.no_grad():
            out = self.bm(p, vertex_ids=out_ids, shape=shape)
            joints, v = out.joints, out.vertices
            # per-clip height offset: the 5th percentile over frames of the lowest sole vertex goes to z = 0
            dz = -float(torch.quantile(v[:, :nl, 2].min(dim=1).values, 0.05))
            shift = torch.tensor([0.0, 0.0, dz], device=v.device)
            p = p.replace(transl=p.transl + shift)
            joints, v = joints + shift, v + shift
        out_markers = v[:, nl:]
        err = (out_markers - tgt[:, :nm] - shift).norm(dim=-1)
        feet = v[:, :nl].cpu().numpy()
        foot_pts = np.stack([feet[:, owner.numpy() == k].mean(1) for k in range(4)], 1)  # (T, 4, 3)
        stats = {
            "frames": T, "fps": fps, "phenotype_height": float(phen[0, 4]), "leg_scale": scale,
            "marker_err_mean_m": float(err.mean()), "marker_err_max_m": float(err.max()),
            "ground_offset_m": dz,
            "src_slide_m_per_frame": _sliding(src, src_pl),
            "anny_slide_m_per_frame": _sliding(foot_pts, src_pl),
            "anny_slide_before_lock_m_per_frame": init_slide,
            "planted_fraction": float(src_pl.mean()),
        }
        return Retargeted(c.name, c.source, fps, p.detach(), joints, out_markers, tgt[:, :nm] + shift, src_pl, stats)
