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
from saga.geometry import nearest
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
    w_param_smooth: float = 50.0  # body-pose and root-rotation acceleration (rad^2 per frame^2)
    w_hand_smooth: float = 100.0
    w_skate: float = 100.0
    w_ground: float = 100.0
    w_support: float = 200.0
    skate_sigma: float = 0.002  # m/frame a contact foot may still move (0.06 m/s at 30 fps)
    colli_sigma: float = 0.001  # tolerated penetration (m)
    palm_radius: float = 0.01
    contact_frames: int = 5
    vertex_stride: int = 3  # hand and toe vertices used by the per-frame terms: every k-th

    @classmethod
    def fast(cls) -> "MotionOptConfig":
        return cls(steps1=20, steps2=30)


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


class GraspMotionOpt:
    """Batched GraspMotion-Opt over all frames of one sequence.

    Free per frame (all but the first and last): root translation and 6D rotation and the
    body pose. The hands follow the interpolation between the start hand and the grasp hand
    (closing while approaching): optimizing 2 x 19 finger rotations per frame with Adam only
    adds jitter that the hand-smoothness term then has to remove.
    """

    def __init__(self, bm: BodyModel, config: Optional[MotionOptConfig] = None, pose_prior=None):
        self.bm = bm
        self.cfg = config or MotionOptConfig()
        self.prior = pose_prior

    def run(self, inp: MotionOptInputs) -> tuple[BodyParams, dict]:
        cfg, bm = self.cfg, self.bm
        dev = bm.device
        T = inp.markers.shape[0]
        vs = {k: torch.as_tensor(v, dtype=torch.long, device=dev) for k, v in inp.vertex_sets.items()}
        k = max(1, cfg.vertex_stride)
        rh_ids = vs["right_hand"][::k]
        lh_ids = vs["left_hand"][::k]
        feet_parts = [vs["left_heel"], vs["left_toe"][::k], vs["right_heel"], vs["right_toe"][::k]]
        foot_groups = torch.tensor([f.numel() for f in feet_parts], device=dev)
        eval_ids = torch.cat([rh_ids, lh_ids, *feet_parts])
        n_rh, n_h = rh_ids.numel(), rh_ids.numel() + lh_ids.numel()
        marker_ids = inp.marker_ids.to(dev)
        # palm vertices inside the (subsampled) right-hand block, and that block's faces for normals
        pos = {int(v): i for i, v in enumerate(rh_ids.tolist())}
        palm_local = torch.tensor([pos[int(v)] for v in vs["right_palm"].tolist() if int(v) in pos],
                                  device=dev, dtype=torch.long)
        from saga.body.markers import palm_normal_rest

        wrist = bm.joint_index("wrist.R")
        palm_n = torch.as_tensor(palm_normal_rest("R"), dtype=torch.float32, device=dev)
        with torch.no_grad():
            rest_wrist_T = bm.rest_bones(bm.blend_coeffs(inp.end.phenotype.to(dev)[:1]))[0, wrist, :3, :3].T
        target = inp.markers.to(dev)
        contact = inp.foot_contact.to(dev)
        obj = inp.obj.to(dev)
        cont_pts = obj.points[inp.object_contact.to(dev) > 0.5]
        alpha_t = 1 - (torch.arange(T, device=dev, dtype=torch.float32) / (T - 1)) ** 2
        shape = bm.shape(inp.end.phenotype.to(dev)[:1])

        init = _lerp_params(inp.start.to(dev), inp.end.to(dev), T)
        free_names = ("transl", "global_orient", "body_pose")
        free = {n: getattr(init, n)[1:-1].detach().clone().requires_grad_(True) for n in free_names}
        first, last = inp.start.to(dev), inp.end.to(dev)

        def assemble() -> BodyParams:
            d = {}
            for n in BodyParams.__dataclass_fields__:
                d[n] = torch.cat([getattr(first, n), free[n], getattr(last, n)]) if n in free else getattr(init, n)
            return BodyParams(**d)

        def acc(x):
            return x[2:] - 2 * x[1:-1] + x[:-2]

        def step_loss(stage: int):
            p = assemble()
            out = bm(p, vertex_ids=eval_ids if stage == 2 else None, marker_ids=marker_ids, shape=shape)
            m = out.markers  # (T, N, 3)
            L = {"fit": cfg.w_fit * (m - target).abs().sum(-1).mean(),
                 "pose": cfg.w_pose * p.body_pose.square().sum((-1, -2)).mean(),
                 "param_smooth": cfg.w_param_smooth * (acc(p.body_pose).square().sum((-1, -2)).mean()
                                                       + acc(p.global_orient).square().sum(-1).mean())}
            if self.prior is not None:
                L["prior"] = cfg.w_prior * self.prior.nll(p.body_pose).mean()
            if stage == 2:
                v = out.vertices
                vh, vf = v[:, :n_h], v[:, n_h:]
                L["colli"] = cfg.w_colli * torch.relu(-obj.sdf(vh) - cfg.colli_sigma).mean(-1).sum() / T
                L["support"] = cfg.w_support * torch.relu(-obj.support_sdf(v)).mean(-1).sum() / T
                kf = cfg.contact_frames
                if cont_pts.shape[0] > 0:
                    d2, _ = nearest(cont_pts[None].expand(kf, -1, -1), vh[-kf:, :n_rh])
                    L["cont"] = cfg.w_cont * d2.mean()
                # E_g: the palm faces the closest object point, within palm_radius. The palm normal
                # is the rest palm normal carried by the wrist bone (one normal per frame).
                Rw = out.bone_poses[:, wrist, :3, :3] @ rest_wrist_T  # (T, 3, 3) rest -> posed
                npalm = (Rw @ palm_n)[:, None, :]  # (T, 1, 3)
                vp = vh[:, palm_local]
                d2, idx = nearest(vp, obj.points[None].expand(T, -1, -1))
                near = (d2.sqrt() < cfg.palm_radius).float()
                to_obj = torch.nn.functional.normalize(obj.points[idx] - vp, dim=-1)
                cos = (npalm * to_obj).sum(-1)
                L["palm"] = cfg.w_palm * (alpha_t[:, None] * near * (cos - 1).square()).sum(-1).mean()
                L["smooth"] = cfg.w_smooth * (acc(m).square().sum(-1).mean() + acc(p.transl).square().sum(-1).mean())
                L["hand_smooth"] = cfg.w_hand_smooth * (vh[1:] - vh[:-1]).square().sum(-1).mean()
                vel = (vf[1:] - vf[:-1])[..., :2].norm(dim=-1)  # (T-1, n_f) horizontal foot speed per frame
                planted = torch.repeat_interleave(contact, foot_groups, dim=1) > 0.5
                L["skate"] = cfg.w_skate * (planted[:-1].float() * torch.relu(vel - cfg.skate_sigma)).sum(-1).mean()
                L["ground"] = cfg.w_ground * (torch.relu(-vf[..., 2]).sum(-1).mean()
                                              + (planted.float() * vf[..., 2].abs()).sum(-1).mean() / 10)
            return sum(L.values()), L

        stats: dict[str, list] = {"stage1": [], "stage2": []}
        t0 = time.perf_counter()
        for stage, steps, lr in ((1, cfg.steps1, cfg.lr1), (2, cfg.steps2, cfg.lr2)):
            if steps <= 0:
                continue
            opt = torch.optim.Adam(list(free.values()), lr=lr)
            for it in range(steps):
                if stage == 1 and it in (int(0.6 * steps), int(0.8 * steps)):
                    for g in opt.param_groups:  # the appendix: 0.01 after step 60, 0.003 after 80 (of 100)
                        g["lr"] = 0.01 if it == int(0.6 * steps) else 0.003
                if stage == 2 and it == steps // 2:
                    for g in opt.param_groups:  # 0.01 -> 0.005 after 150 (of 300)
                        g["lr"] = 0.005
                opt.zero_grad(set_to_none=True)
                loss, L = step_loss(stage)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"GraspMotion-Opt diverged at stage {stage} step {it}: "
                                             + ", ".join(f"{n}={float(v):.3g}" for n, v in L.items()))
                loss.backward()
                opt.step()
                if it == steps - 1 or it % 50 == 0:
                    stats[f"stage{stage}"].append({n: float(v.detach()) for n, v in L.items()})
        with torch.no_grad():
            result = assemble().detach()
        info = {"time_s": time.perf_counter() - t0, "losses": stats, "steps": cfg.steps1 + cfg.steps2}
        return result, info
