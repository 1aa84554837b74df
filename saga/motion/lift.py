"""Picking the object up after the grasp: the lift frames that follow GraspMotion-Opt's motion.

The body keeps its stance (root, legs, head and fingers as at the grasp frame) and raises the
grasping hand `height` m straight up along the physics lift check's profile (saga.physics.cosine_ramp,
so `synth eval --physics` tests the same lift), by bending the spine and the grasping arm. The object
moves rigidly with the hand: its per-frame motion is the wrist bone's, which carries every finger
bone (their local rotations stay those of the grasp), so the grasp is exactly the grasp frame's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from saga.body.model import BODY_BONES, BodyModel, BodyParams
from saga.physics import cosine_ramp

SPINE = ("spine05", "spine04", "spine03", "spine02", "spine01")
ARM = ("clavicle", "shoulder01", "upperarm01", "upperarm02", "lowerarm01", "lowerarm02", "wrist")


@dataclass
class LiftConfig:
    seconds: float = 0.0  # 0: no lift
    height: float = 0.15  # m the grasping hand rises
    steps: int = 150  # Adam steps for all lift frames at once
    lr: float = 0.02
    w_spine: float = 1.0  # rad^-2: the spine bends less than the arm
    w_arm: float = 0.05
    w_smooth: float = 100.0  # acceleration of the pose change, rad^2 per frame^2

    def __post_init__(self):
        if self.seconds < 0 or self.height < 0:
            raise ValueError(f"lift seconds {self.seconds} / height {self.height}: must be >= 0")

    def frames(self, fps: float) -> int:
        return int(round(self.seconds * fps))


def lift_bones(side: str = "R") -> tuple[list[int], list[float]]:
    """BODY_BONES indices the lift moves (spine, then the grasping arm) and whether each is spine (1) or arm (0)."""
    names = list(SPINE) + [f"{b}.{side}" for b in ARM]
    return [BODY_BONES.index(n) for n in names], [1.0] * len(SPINE) + [0.0] * len(ARM)


def lift_motion(bm: BodyModel, grasp: BodyParams, hand_ids: torch.Tensor, fps: float, cfg: LiftConfig,
                side: str = "R") -> tuple[BodyParams, np.ndarray, dict]:
    """The lift after one grasp frame.

    grasp: (1) body parameters at the grasp frame; hand_ids (Vh,) the grasping hand's vertices.
    -> params (L, ...) of the L = cfg.frames(fps) lift frames, hand_motion (L, 4, 4) float64 rigid
    world motion of the hand from the grasp frame (apply it to the object's pose), info
    {"hand_error_mm": worst distance of a hand vertex from its lifted target, "rise_cm"}.
    """
    L = cfg.frames(fps)
    if L < 1:
        raise ValueError(f"lift of {cfg.seconds} s at {fps} fps: no frame")
    dev = bm.device
    grasp = grasp.detach().to(dev)
    ids = torch.as_tensor(hand_ids, dtype=torch.long, device=dev)
    wrist = bm.joint_index(f"wrist.{side}")
    with torch.no_grad():
        out0 = bm(grasp, vertex_ids=ids)
        v0, W0 = out0.vertices[0], out0.bone_poses[0, wrist].double()
    s = torch.as_tensor(cosine_ramp(np.arange(1, L + 1) / L), dtype=v0.dtype, device=dev)  # (L,)
    target = v0[None] + s[:, None, None] * torch.tensor([0.0, 0.0, cfg.height], dtype=v0.dtype, device=dev)
    bones, is_spine = lift_bones(side)
    bones_t = torch.as_tensor(bones, device=dev)
    w_reg = torch.as_tensor([cfg.w_spine if k else cfg.w_arm for k in is_spine], dtype=v0.dtype, device=dev)
    base = grasp.expand(L)
    delta = torch.zeros(L, len(bones), 3, device=dev, requires_grad=True)
    opt = torch.optim.Adam([delta], lr=cfg.lr)
    shape = bm.shape(grasp.phenotype)
    zero = torch.zeros(2, len(bones), 3, device=dev)

    def params_of(d):
        pose = base.body_pose.index_add(1, bones_t, d)
        return base.replace(body_pose=pose)

    for _ in range(cfg.steps):
        opt.zero_grad()
        v = bm(params_of(delta), vertex_ids=ids, shape=shape).vertices
        d = torch.cat([zero, delta])  # the grasp frame's zero change, twice: the lift starts at rest
        acc = d[2:] - 2 * d[1:-1] + d[:-2]
        loss = ((v - target).square().sum(-1).mean() * 1e4
                + (w_reg[None, :, None] * delta.square()).sum((1, 2)).mean()
                + cfg.w_smooth * acc.square().sum((1, 2)).mean())
        loss.backward()
        opt.step()
    with torch.no_grad():
        params = params_of(delta.detach())
        out = bm(params, vertex_ids=ids)
        W = out.bone_poses[:, wrist].double()  # (L, 4, 4)
        motion = (W @ torch.linalg.inv(W0)[None]).cpu().numpy()
        err = (out.vertices - target).norm(dim=-1).max()
        rise = float(out.vertices[-1, :, 2].mean() - v0[:, 2].mean())
    return params, motion, {"hand_error_mm": float(err) * 1000, "rise_cm": rise * 100, "frames": L}


__all__ = ["LiftConfig", "lift_bones", "lift_motion"]
