"""GraspMotion-Opt: recover a smooth, contact-aware body motion from infilled markers.

The paper's Alg. GraspMotion-Opt, with every frame optimized in one batch
(B = T frames) instead of frame by frame:
  stage 1 (100 steps, lr 0.01 -> 0.01 after 60 -> 0.003 after 80): E_fit on each frame's markers;
  stage 2 (300 steps, lr 0.01 -> 0.005 after 150):
      E_fit + E_colli (every frame) + E_cont^o (last 5 frames) + E_g (palm facing, alpha_t = 1 - (t/T)^2)
      + E_smooth + E_skat + ground + support + pose prior.
The first frame is the given start pose and the last frame the stage-1 grasp: both stay fixed.

Motion smoothness: instead of the paper's pretrained motion-autoencoder latent we
use an explicit acceleration prior (squared second differences) on the markers and
root, plus the paper's hand-vertex velocity term; it needs no extra model and has
the same effect of damping frame-to-frame jitter (documented in docs/design.md).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import torch

from saga.body.model import BodyModel, BodyParams
from saga.body.rotations import matrix_to_rot6d, rot6d_to_matrix
from saga.objgeom import ObjectGeometry


@dataclass
class MotionOptConfig:
    steps1: int = 100
    steps2: int = 300
    lr1: float = 0.01
    lr2: float = 0.01
    w_fit: float = 1.0
    w_pose: float = 0.0005
    w_prior: float = 0.001
    w_colli: float = 200.0
    w_cont: float = 15.0
    w_palm: float = 1.0
    w_smooth: float = 2000.0  # marker/root acceleration (m^2 per frame^2)
    w_hand_smooth: float = 100.0
    w_skate: float = 100.0
    w_ground: float = 100.0
    w_support: float = 200.0
    skate_sigma: float = 0.002  # m/frame a contact foot may still move (0.06 m/s at 30 fps)
    colli_sigma: float = 0.001  # tolerated penetration (m)
    palm_radius: float = 0.01
    contact_frames: int = 5

    @classmethod
    def fast(cls) -> "MotionOptConfig":
        return cls(steps1=25, steps2=40)


@dataclass
class MotionOptInputs:
    markers: torch.Tensor  # (T, N, 3) target motion markers, world
    marker_ids: torch.Tensor  # (N,) vertex ids of those markers
    foot_contact: torch.Tensor  # (T, 4) probabilities [l_heel, l_toe, r_heel, r_toe]
    start: BodyParams  # (1) first frame, fixed
    end: BodyParams  # (1) grasp pose, fixed (its phenotype is the motion's)
    obj: ObjectGeometry
    object_contact: torch.Tensor  # (2048,) probabilities on obj.points
    vertex_sets: dict = field(default_factory=dict)  # name -> (K,) long: right_hand, left_hand, right_palm, heels, toes


def _lerp_params(a: BodyParams, b: BodyParams, T: int) -> BodyParams:
    w = torch.linspace(0, 1, T, device=a.transl.device)
    out = {}
    for k, va in a.tensors().items():
        vb = getattr(b, k)
        ww = w.reshape(T, *([1] * (va.dim() - 1)))
        out[k] = (1 - ww) * va + ww * vb
    # re-orthonormalize the interpolated root rotations
    out["global_orient"] = matrix_to_rot6d(rot6d_to_matrix(out["global_orient"]))
    return BodyParams(**out)


def _submesh_faces(faces: torch.Tensor, ids: torch.Tensor, num_vertices: int) -> torch.Tensor:
    """Faces of the mesh whose three vertices are all in `ids`, re-indexed into `ids`."""
    remap = torch.full((num_vertices,), -1, dtype=torch.long, device=faces.device)
    remap[ids] = torch.arange(ids.numel(), device=faces.device)
    f = remap[faces]
    return f[(f >= 0).all(1)]


def _normals(v: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
    """(B, V, 3) vertex normals from area-weighted face normals (faces (F, 3))."""
    a, b, c = v[:, f[:, 0]], v[:, f[:, 1]], v[:, f[:, 2]]
    fn = torch.cross(b - a, c - a, dim=-1)
    n = torch.zeros_like(v)
    for k in range(3):
        n.index_add_(1, f[:, k], fn)
    return torch.nn.functional.normalize(n, dim=-1)


def _min_dist2(x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N, 3), (B, M, 3) -> squared distance (B, N) and index (B, N) of the nearest y."""
    d = torch.cdist(x, y)
    m, i = d.min(dim=-1)
    return m.square(), i


class GraspMotionOpt:
    """Batched GraspMotion-Opt over all frames of one sequence."""

    def __init__(self, bm: BodyModel, config: Optional[MotionOptConfig] = None, pose_prior=None):
        self.bm = bm
        self.cfg = config or MotionOptConfig()
        self.prior = pose_prior

    def run(self, inp: MotionOptInputs) -> tuple[BodyParams, dict]:
        cfg, bm = self.cfg, self.bm
        dev = bm.device
        T = inp.markers.shape[0]
        vs = {k: torch.as_tensor(v, dtype=torch.long, device=dev) for k, v in inp.vertex_sets.items()}
        hand = torch.cat([vs["right_hand"], vs["left_hand"]])
        palm = vs["right_palm"]
        feet = torch.cat([vs["left_heel"], vs["left_toe"], vs["right_heel"], vs["right_toe"]])
        foot_groups = [vs["left_heel"].numel(), vs["left_toe"].numel(), vs["right_heel"].numel(), vs["right_toe"].numel()]
        eval_ids = torch.cat([hand, feet])
        n_h, n_p, n_f = hand.numel(), 0, feet.numel()
        target = inp.markers.to(dev)
        contact = inp.foot_contact.to(dev)
        obj = inp.obj.to(dev)
        cont_pts = obj.points[inp.object_contact.to(dev) > 0.5]
        alpha_t = 1 - (torch.arange(T, device=dev, dtype=torch.float32) / (T - 1)) ** 2

        init = _lerp_params(inp.start.to(dev), inp.end.to(dev), T)
        free_names = ("transl", "global_orient", "body_pose", "left_hand", "right_hand")
        free = {k: getattr(init, k)[1:-1].detach().clone().requires_grad_(True) for k in free_names}
        fixed_first, fixed_last = inp.start.to(dev), inp.end.to(dev)

        def assemble() -> BodyParams:
            d = {}
            for k in BodyParams.__dataclass_fields__:
                if k in free:
                    d[k] = torch.cat([getattr(fixed_first, k), free[k], getattr(fixed_last, k)])
                else:
                    d[k] = getattr(init, k)
            return BodyParams(**d)

        stats = {"stage1": [], "stage2": []}
        t0 = time.perf_counter()

        def step_loss(stage: int):
            p = assemble()
            out = bm(p, vertex_ids=eval_ids if stage == 2 else None, marker_ids=inp.marker_ids.to(dev))
            m = out.markers  # (T, N, 3)
            L = {}
            L["fit"] = cfg.w_fit * (m - target).abs().sum(-1).mean()
            L["pose"] = cfg.w_pose * p.body_pose.square().sum((-1, -2)).mean()
            if self.prior is not None:
                L["prior"] = cfg.w_prior * self.prior.nll(p.body_pose).mean()
            if stage == 2:
                v = out.vertices
                vh, vf = v[:, :n_h], v[:, n_h:n_h + n_f]
                vsup = v  # hands and feet are what comes near the support
                sd = obj.sdf(vh)
                L["colli"] = cfg.w_colli * torch.relu(-sd - cfg.colli_sigma).sum(-1).mean()
                L["support"] = cfg.w_support * torch.relu(-obj.support_sdf(vsup)).sum(-1).mean()
                k = cfg.contact_frames
                if cont_pts.shape[0] > 0:
                    d2, _ = _min_dist2(cont_pts[None].expand(k, -1, -1), vh[-k:, : vs["right_hand"].numel()])
                    L["cont"] = cfg.w_cont * d2.mean()
                # palm facing: palm normal vs direction to the closest object point, near the object only
                vrh = v[:, : rh_ids.numel()]  # the right hand leads the hand block
                npalm = _normals(vrh, palm_faces_local)[:, palm_local]
                vp = vrh[:, palm_local]
                d2, idx = _min_dist2(vp, obj.points[None].expand(T, -1, -1))
                near = (d2.sqrt() < cfg.palm_radius).float()
                to_obj = torch.nn.functional.normalize(obj.points[idx] - vp, dim=-1)
                cos = (npalm * to_obj).sum(-1)
                L["palm"] = cfg.w_palm * (alpha_t[:, None] * near * (cos - 1).square()).sum(-1).mean()
                # smoothness: marker and root acceleration, hand vertex velocity
                acc = m[2:] - 2 * m[1:-1] + m[:-2]
                racc = p.transl[2:] - 2 * p.transl[1:-1] + p.transl[:-2]
                L["smooth"] = cfg.w_smooth * (acc.square().sum(-1).mean() + racc.square().sum(-1).mean())
                L["hand_smooth"] = cfg.w_hand_smooth * (vh[1:] - vh[:-1]).square().sum(-1).mean()
                # foot skating where the predicted contacts say the foot is planted
                vel = (vf[1:] - vf[:-1])[..., :2].norm(dim=-1)  # (T-1, n_f) horizontal speed per frame
                c = torch.repeat_interleave(contact[:-1], torch.tensor(foot_groups, device=dev), dim=1)
                L["skate"] = cfg.w_skate * ((c > 0.5).float() * torch.relu(vel - cfg.skate_sigma)).sum(-1).mean()
                zc = torch.repeat_interleave(contact, torch.tensor(foot_groups, device=dev), dim=1)
                L["ground"] = cfg.w_ground * (torch.relu(-vf[..., 2]).sum(-1).mean()
                                              + ((zc > 0.5).float() * vf[..., 2].abs()).sum(-1).mean() / 10)
            return sum(L.values()), L

        # local indices for the palm normals (palm vertices inside the right-hand block)
        rh_ids = vs["right_hand"]
        pos = {int(v): i for i, v in enumerate(rh_ids.tolist())}
        palm_local = torch.tensor([pos[int(v)] for v in palm.tolist() if int(v) in pos], device=dev, dtype=torch.long)
        palm_faces_local = _submesh_faces(bm.faces, rh_ids, bm.num_vertices)

        for stage, steps, lr in ((1, cfg.steps1, cfg.lr1), (2, cfg.steps2, cfg.lr2)):
            opt = torch.optim.Adam(list(free.values()), lr=lr)
            for it in range(steps):
                if stage == 1 and it in (int(0.6 * steps), int(0.8 * steps)):
                    for g in opt.param_groups:
                        g["lr"] = 0.01 if it == int(0.6 * steps) else 0.003
                if stage == 2 and it == steps // 2:
                    for g in opt.param_groups:
                        g["lr"] = 0.005
                opt.zero_grad(set_to_none=True)
                loss, L = step_loss(stage)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"GraspMotion-Opt diverged at stage {stage} step {it}: "
                                             + ", ".join(f"{k}={float(v):.3g}" for k, v in L.items()))
                loss.backward()
                opt.step()
                if it == steps - 1 or it % 50 == 0:
                    stats[f"stage{stage}"].append({k: float(v) for k, v in L.items()})
        with torch.no_grad():
            result = assemble().detach()
        info = {"time_s": time.perf_counter() - t0, "losses": stats, "steps": cfg.steps1 + cfg.steps2}
        return result, info
