"""Start poses: a small library of natural standing poses on the Anny rig.

Poses are authored as world-axis rotations of single bones from the rest A-pose
and converted to Anny's bone-local axis-angle (`world_to_local`), so they do not
depend on how Anny orients its bone frames.
"""
from __future__ import annotations

import numpy as np
import torch

from saga.body.model import BODY_BONES, BodyModel, BodyParams
from saga.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rot6d, yaw_matrix

# name -> list of (bone, world rotation vector (rad)) applied from the rest A-pose.
# +x is the body's left, -y its front, +z up.
_POSES: dict[str, list[tuple[str, tuple[float, float, float]]]] = {
    "relaxed": [("upperarm01.L", (0, 0.75, 0)), ("upperarm01.R", (0, -0.75, 0)),
                ("lowerarm01.L", (-0.15, 0, 0)), ("lowerarm01.R", (-0.15, 0, 0))],
    "arms_forward": [("upperarm01.L", (-0.25, 0.7, 0)), ("upperarm01.R", (-0.25, -0.7, 0)),
                     ("lowerarm01.L", (-0.5, 0, 0)), ("lowerarm01.R", (-0.5, 0, 0))],
    "left_arm_bent": [("upperarm01.L", (0, 0.55, 0)), ("lowerarm01.L", (-1.0, 0, 0)),
                      ("upperarm01.R", (0, -0.8, 0)), ("lowerarm01.R", (-0.1, 0, 0))],
    "wide_stance": [("upperarm01.L", (0, 0.7, 0)), ("upperarm01.R", (0, -0.7, 0)),
                    ("upperleg01.L", (0, -0.08, 0)), ("upperleg01.R", (0, 0.08, 0)),
                    ("foot.L", (0, 0.08, 0)), ("foot.R", (0, -0.08, 0))],
    "looking_down": [("upperarm01.L", (0, 0.75, 0)), ("upperarm01.R", (0, -0.75, 0)),
                     ("neck01", (0.25, 0, 0)), ("head", (0.15, 0, 0))],
}
START_POSES = tuple(_POSES)


@torch.no_grad()
def world_to_local(bm: BodyModel, phenotype: torch.Tensor, bone: str, rotvec_world) -> torch.Tensor:
    """World-axis rotation of one bone about its head (parents at rest) -> (B, 3) local axis-angle."""
    rest = bm.rest_bones(bm.blend_coeffs(phenotype))  # (B, J, 4, 4)
    U = rest[:, bm.joint_index(bone), :3, :3]
    Rw = axis_angle_to_matrix(torch.as_tensor(rotvec_world, dtype=torch.float32).expand(U.shape[0], 3))
    return matrix_to_axis_angle(U.transpose(-1, -2) @ Rw @ U)


@torch.no_grad()
def start_pose(bm: BodyModel, name: str = "relaxed", phenotype: torch.Tensor | None = None,
               position=(0.0, 0.0), yaw: float = 0.0) -> BodyParams:
    """A standing body (B=1) with soles on z = 0 at `position` (x, y), rotated by `yaw` about +z.

    yaw = 0 faces -y (Anny's rest facing)."""
    if name not in _POSES:
        raise KeyError(f"unknown start pose {name!r}; choose from {START_POSES}")
    device = bm.device
    phen = torch.full((1, 6), 0.5, device=device) if phenotype is None else phenotype.reshape(1, 6).to(device)
    p = BodyParams.zeros(1, device=device).replace(phenotype=phen.clone())
    for bone, rv in _POSES[name]:
        j = BODY_BONES.index(bone)
        p.body_pose[:, j] = world_to_local(bm, phen, bone, rv)
    # put the soles on the ground, then place and turn about the vertical through the root
    p.transl[:, 2] = 0.0
    z = bm.vertices(p)[0, :, 2].min()
    R = yaw_matrix(torch.tensor([float(yaw)], device=device))
    p.global_orient = matrix_to_rot6d(R)
    p.transl = torch.tensor([[position[0], position[1], float(-z)]], device=device)
    return p


def facing_yaw(direction_xy) -> float:
    """Yaw that turns the rest facing (-y) towards the horizontal direction (dx, dy)."""
    dx, dy = float(direction_xy[0]), float(direction_xy[1])
    return float(np.arctan2(dx, -dy))
