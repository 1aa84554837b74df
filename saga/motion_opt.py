"""GraspMotion-Opt: recover a smooth, contact-aware body motion from infilled markers.

The paper's Alg. GraspMotion-Opt, with every frame optimized in one batch
(B = T frames) instead of frame by frame:
  stage 1 (100 steps, lr 0.01 -> 0.01 after 60 -> 0.003 after 80): E_fit on each frame's markers;
  stage 2 (300 steps, lr 0.01 -> 0.005 after 150):
      E_fit + E_colli (every frame) + E_cont^o (last 5 frames) + E_g (palm facing, alpha_t = 1 - (t/T)^2)
      + E_smooth + E_skat + ground + support + pose prior.
The first frame is the given start pose and the last frame the stage-1 grasp: both stay fixed.

Foot skating (added, see docs/design.md "Motion"): MotionFill-VAE's foot-contact
probabilities alone are too low and too noisy to drive E_skat (on the built-in demo
they rarely pass 0.5 on the heels, so the bodies glide). Between the two stages the
planted feet are therefore labelled per side from the predicted contacts AND the
kinematics of the stage-1 fit (a low, slow foot is planted), under a stance constraint
solved exactly by dynamic programming (`stance_labels`): at every frame at least one foot
is planted (single support L, single support R, or double support), the support foot
changes only through a double-support frame, so every frame transition has a foot that
stays planted on both of its ends, and a foot the body carries too far must step.
E_skat (the paper's hinge) is applied to those labels, plus a plant term (the spread of a
planted foot around its stance position: the hinge alone lets a foot slide steadily).

End of the motion (added): the last frame is the grasp and stays fixed, but the frames
before it fit the infilled markers, which need not lead into the grasp (up to 19 cm hand
jumps on the last transition). The last `blend_frames` frames are pulled towards the
grasp pose with a smoothstep ramp, and a hinge on the per-frame hand-vertex displacement
(above `max_hand_step`) removes the remaining jumps; a stiff second hinge just under 5 cm per
frame (`hand_barrier_step`) holds where the soft one loses to marker fit and support clearance
(without it a YCB left hand rounding a pedestal's corner steps 5.3 cm). It joins for the last 30%
of stage 2 only (`barrier_from`): on from the first step, its gradient spikes inflate Adam's second
moments and the feet stop converging (YCB skating 0.019 -> 0.099).

Motion smoothness (added): the free root and body-pose tracks are cubic B-splines over the frames
with a knot every `knot_spacing` (4) frames (saga.motion.basis), not one free value per frame. Per-frame
Adam steps left the fitted body trembling at frame rate (pelvis jerk 5x real mocap's, while the infilled
markers it fits are smooth); as splines the tracks cannot jitter and have 4x fewer parameters. An
acceleration prior on the markers and root and the paper's hand-vertex velocity term stay (the paper
smooths through a pretrained motion autoencoder's latent instead). The planted-foot labels keep every
swing at least `min_swing` frames long (a foot that left and landed in 3 frames snapped).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import torch

from saga.body.model import BodyModel, BodyParams
from saga.body.rotations import matrix_to_rot6d, rot6d_to_matrix
from saga.geometry import nearest
from saga.motion.basis import smooth_basis, spline_track
from saga.objgeom import ObjectGeometry


@dataclass
class MotionOptConfig:
    steps1: int = 100
    steps2: int = 300
    lr1: float = 0.01
    lr2: float = 0.01
    # added: the last tail_frac of stage 2 runs at lr2_tail. Adam's steps stay ~lr in size, and 0.005 rad
    # on a leg chain moves a planted foot by millimetres per frame, above the skating threshold
    lr2_tail: float = 0.001
    tail_frac: float = 0.2
    w_fit: float = 1.0
    w_pose: float = 0.0005
    w_prior: float = 0.001
    w_colli: float = 200.0
    w_cont: float = 15.0
    w_palm: float = 1.0
    w_smooth: float = 2000.0  # marker/root acceleration (m^2 per frame^2)
    w_param_smooth: float = 50.0  # body-pose and root-rotation acceleration (rad^2 per frame^2)
    w_hand_smooth: float = 100.0
    # stance terms 3x weaker than with per-frame tracks: on the spline tracks the former weights held
    # planted feet so still that the swings between them turned short and fast, a tenth let them slide
    # (skating 0.054 on 19 YCB sequences; real feet slide a little: 0.019 on the reference windows)
    w_skate: float = 100.0
    w_plant: float = 1000.0  # spread of a planted foot around its stance position (m^2)
    # a foot's lowest vertex above foot_clearance (m) is penalized: walking feet clear the floor by a few
    # cm; without it a foot the stance labels send to a new place could travel there as a kick (a YCB
    # sequence's heel rose to 43 cm behind the body while the infill kept that foot on the floor)
    w_clearance: float = 1000.0
    foot_clearance: float = 0.12
    w_ground: float = 1000.0  # 100 let the markers push a heel 4.9 cm through the floor for 3 frames (YCB run)
    # the support (pedestal, table) on every evaluated row: hands, feet and, when there is a support,
    # 750 spread body vertices (MotionFill knows no scene: with the hands and feet only, 43 of 50
    # YCB sequences walked a leg or the torso through the pedestal). A sum over the rows, not a mean:
    # a few vertices deep inside must not be diluted by the hundreds outside (the mean's pull was ~1%
    # of the stance terms').
    w_support: float = 2000.0
    support_body_stride: int = 2  # every k-th of saga.grasp.parts' 1,500 body vertices (all: no better, 30% slower)
    skate_sigma: float = 0.001  # m/frame a planted foot may still move (0.03 m/s at 30 fps; metric: 0.075 m/s)
    # planted-foot labels (between the stages): a side's plant cost from the stage-1 fit
    stance_speed: float = 0.25  # m/s (5-frame smoothed horizontal foot speed) at which planting stops paying
    stance_height: float = 0.03  # m: lowest foot vertex above this counts against planting
    stance_contact: float = 1.0  # weight of the predicted contact probability (p - 0.5) in the plant cost
    stance_switch: float = 2.0  # cost of each support change (suppresses one-frame steps)
    stance_reach: float = 0.25  # m the body may carry a planted foot's fitted position before it must step
    min_swing: int = 10  # frames a foot stays in the air between lift-off and touch-down in the labels.
    # swing paths (added): between two stances of one foot (labels), its horizontal centroid stays near the
    # straight segment from where it lifted to where it lands. Without it a swinging foot is bound only by
    # the markers, the ground and the support, and swung round furniture (43-84 cm off its step line).
    # Off by default: at 1e4 a left-hand run of a mirrored placement no longer mirrors the right-hand
    # one (5 cm apart, 2 mm without the term)
    w_swing: float = 0.0  # m^-2 (1e4 measured): squared sideways distance from that segment beyond swing_tol
    swing_tol: float = 0.03  # m sideways a swing may stray for free (real steps: up to ~13 cm)
    w_blend: float = 20.0  # pull of the last blend_frames frames towards the grasp pose (rad^2, m^2)
    blend_frames: int = 10
    # hinge on per-frame hand-vertex displacement above max_hand_step; on the spline tracks 100x stronger
    # hinges (1e4, barrier 1e6) tear the arm away from the infill (right-hand markers 76 cm off on a YCB
    # sequence)
    w_hand_jump: float = 100.0
    max_hand_step: float = 0.03  # m/frame (a step over 5 cm at 30 fps reads as a jump)
    # a stiff second hinge just below 5 cm: the soft one above trades a rare 5 cm step
    # (a hand rounding the support's corner) against marker fit and support clearance
    w_hand_barrier: float = 1.0e4
    hand_barrier_step: float = 0.045  # m/frame
    barrier_from: float = 0.7  # fraction of stage 2 after which the stiff hinge is on
    colli_sigma: float = 0.001  # tolerated penetration (m)
    palm_radius: float = 0.01
    contact_frames: int = 5
    vertex_stride: int = 3  # hand and toe vertices used by the per-frame terms: every k-th
    # the free root and body-pose tracks are cubic B-splines with a knot every `knot_spacing` frames
    # (0: one free value per frame). Frame-rate jitter is then unrepresentable (see smooth_basis)
    knot_spacing: int = 4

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
    obj: ObjectGeometry  # the object at its one placement (B = 1)
    object_contact: torch.Tensor  # (2048,) probabilities on obj.points[0]
    vertex_sets: dict = field(default_factory=dict)  # name -> (K,) long: right_hand, left_hand, right_palm, heels, toes
    fps: float = 30.0


def _lerp_params(a: BodyParams, b: BodyParams, T: int) -> BodyParams:
    """Start/end (1, ...) parameters -> (T, ...): linear, except the root rotation, which is slerped
    (a lerp of two 6D rotations ~180 deg apart degenerates mid-way and flips the body in one frame)."""
    from scipy.spatial.transform import Rotation, Slerp

    w = torch.linspace(0, 1, T, device=a.transl.device)
    out = {}
    for k, va in a.tensors().items():
        vb = getattr(b, k)
        ww = w.reshape(T, *([1] * (va.dim() - 1)))
        out[k] = (1 - ww) * va + ww * vb
    ends = torch.cat([rot6d_to_matrix(a.global_orient), rot6d_to_matrix(b.global_orient)])  # (2, 3, 3)
    R = Slerp([0.0, 1.0], Rotation.from_matrix(ends.detach().cpu().double().numpy()))(w.cpu().numpy())
    out["global_orient"] = matrix_to_rot6d(torch.as_tensor(R.as_matrix(), dtype=a.global_orient.dtype,
                                                           device=a.transl.device))
    return BodyParams(**out)


REACH_COST = 100.0  # plant cost per metre a planted foot is carried beyond stance_reach, per frame
FIXED_FOOT_TOL = 0.02  # m: a foot may stay planted through both fixed ends only if they put it this close


def _box_smooth(x: torch.Tensor, k: int = 5) -> torch.Tensor:
    """(T, ...) -> moving average over k frames (edges replicated)."""
    if x.shape[0] < 2 or k <= 1:
        return x
    pad = k // 2
    xp = torch.cat([x[:1].expand(pad, *x.shape[1:]), x, x[-1:].expand(pad, *x.shape[1:])])
    return xp.unfold(0, k, 1).mean(-1)


def _support_dp(k: np.ndarray, xy: np.ndarray, switch: float, reach: float, min_swing: int = 1) -> np.ndarray:
    """Cheapest support sequence: k (T, 2) per-side plant costs, xy (T, 2, 2) fitted foot positions
    -> (T, 2) bool planted.

    States at frame t: L(a, s) (single support on the left, its stance began at frame a, the right
    foot lifted at frame s), R(a, s) likewise, and LR(a_l, a_r) (double support). L <-> R only
    through LR; each support change costs `switch`; a foot touches down only `min_swing` frames or
    more after it lifted; a planted foot whose fitted position has moved more than `reach` from
    where its stance began pays REACH_COST per metre beyond, per frame (the body carries it away: it
    has to step). Exact dynamic programming over the O(T^2) states, O(T^3) in all.
    """
    T = k.shape[0]
    inf = np.inf
    ms = max(1, int(min_swing))
    L = np.full((T, T), inf); R = np.full((T, T), inf); LR = np.full((T, T), inf)  # L[a, s], LR[a_l, a_r]
    L[0, 0], R[0, 0], LR[0, 0] = k[0, 0], k[0, 1], k[0, 0] + k[0, 1]
    chL = np.full((T, T), -1, np.int64); chR = np.full((T, T), -1, np.int64)  # [t, a]: LR partner when lifted at t
    chLRl = np.full((T, T), -1, np.int64); chLRr = np.full((T, T), -1, np.int64)  # [t, a]: lift frame s
    for t in range(1, T):
        dL = REACH_COST * np.maximum(np.linalg.norm(xy[t, 0] - xy[:, 0], axis=-1) - reach, 0)  # (T,) per anchor
        dR = REACH_COST * np.maximum(np.linalg.norm(xy[t, 1] - xy[:, 1], axis=-1) - reach, 0)
        up_r, up_r_arg = LR.min(1) + switch, LR.argmin(1)  # LR(a, .) -> L(a, t): the right foot lifts at t
        up_l, up_l_arg = LR.min(0) + switch, LR.argmin(0)  # LR(., a) -> R(a, t)
        # touch-down at t of the foot that lifted at s <= t - ms
        s_ok = slice(0, max(0, t - ms + 1))
        Lm = L[:, s_ok]
        down_r = Lm.min(1) + switch if Lm.shape[1] else np.full(T, inf)  # L(a, s) -> LR(a, t)
        down_r_arg = Lm.argmin(1) if Lm.shape[1] else np.full(T, -1)
        Rm = R[:, s_ok]
        down_l = Rm.min(1) + switch if Rm.shape[1] else np.full(T, inf)  # R(a, s) -> LR(t, a)
        down_l_arg = Rm.argmin(1) if Rm.shape[1] else np.full(T, -1)
        nL = L + (k[t, 0] + dL)[:, None]
        nL[:, t] = up_r + k[t, 0] + dL
        chL[t] = up_r_arg
        nR = R + (k[t, 1] + dR)[:, None]
        nR[:, t] = up_l + k[t, 1] + dR
        chR[t] = up_l_arg
        nLR = LR.copy()
        nLR[:, t] = down_r
        chLRr[t] = down_r_arg
        nLR[t, :] = down_l
        chLRl[t] = down_l_arg
        nLR[t, t] = inf
        nLR += k[t, 0] + k[t, 1] + dL[:, None] + dR[None, :]
        L, R, LR = nL, nR, nLR
    # the first and last frames are fixed (start pose, grasp): a foot planted from the first frame to the
    # last would have to be where both put it; where they put it apart, that stance is ruled out
    end_fixed = np.linalg.norm(xy[-1] - xy[0], axis=-1) > FIXED_FOOT_TOL  # (2,)
    if T > 1:
        L[0, :] += REACH_COST * end_fixed[0]
        R[0, :] += REACH_COST * end_fixed[1]
        LR[0, :] += REACH_COST * end_fixed[0]
        LR[:, 0] += REACH_COST * end_fixed[1]
    ends = [L.min(), R.min(), LR.min()]
    kind = int(np.argmin(ends))
    st = (kind, *np.unravel_index(int([L, R, LR][kind].argmin()), (T, T)))
    planted = np.zeros((T, 2), bool)
    for t in range(T - 1, -1, -1):
        kind, i, j = st
        planted[t] = (kind != 1, kind != 0)
        if t == 0:
            break
        if kind == 0:  # L(a=i, s=j)
            st = (2, i, int(chL[t, i])) if j == t else st
        elif kind == 1:
            st = (2, int(chR[t, i]), i) if j == t else st
        else:  # LR(i, j)
            if j == t:
                st = (0, i, int(chLRr[t, i]))
            elif i == t:
                st = (1, j, int(chLRl[t, j]))
    return planted


def stances(planted: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(T, 2) bool planted -> the stances (runs of planted frames of one side) as flat indices:
    frame (P,), stance (P,) of each planted (frame, side) pair, and the side (S,) of each stance."""
    frames, stance, side_of = [], [], []
    for side in range(2):
        edges = torch.diff(torch.nn.functional.pad(planted[:, side].to(torch.int8).cpu(), (1, 1)))
        for a, b in zip(torch.nonzero(edges == 1).flatten().tolist(), torch.nonzero(edges == -1).flatten().tolist()):
            frames += range(a, b)
            stance += [len(side_of)] * (b - a)
            side_of.append(side)
    return (torch.tensor(frames, dtype=torch.long), torch.tensor(stance, dtype=torch.long),
            torch.tensor(side_of, dtype=torch.long))


def stance_labels(centroid: torch.Tensor, lowest: torch.Tensor, contact: torch.Tensor, fps: float,
                  cfg: "MotionOptConfig") -> torch.Tensor:
    """Planted feet per frame from foot kinematics and predicted contacts, with a support foot always.

    centroid: (T, 2, 3) centroid of the left and right foot (heel + toe vertices), world.
    lowest: (T, 2) height of each foot's lowest vertex.
    contact: (T, 4) predicted probabilities [l_heel, l_toe, r_heel, r_toe].
    Returns (T, 2) bool: planted [left, right]. At least one side is planted at every frame, and the
    support changes only through a frame where both are planted (no direct L -> R switch), so every
    transition t -> t+1 has a side planted at t and t+1. Solved exactly by dynamic programming over
    the support states (L, R, LR, each with the frames their stances began) with per-frame plant
    costs and a cost per support change; a foot whose fitted position travels more than
    `stance_reach` during one stance pays for it (a gliding fit would otherwise keep one foot
    planted for the whole approach).
    """
    T = centroid.shape[0]
    if centroid.shape != (T, 2, 3) or lowest.shape != (T, 2) or tuple(contact.shape) != (T, 4):
        raise ValueError(f"stance_labels: centroid (T, 2, 3), lowest (T, 2), contact (T, 4) expected, got "
                         f"{tuple(centroid.shape)}, {tuple(lowest.shape)}, {tuple(contact.shape)}")
    c = centroid
    v = torch.zeros(T, 2, dtype=c.dtype, device=c.device)
    if T > 1:
        d = (c[1:, :, :2] - c[:-1, :, :2]).norm(dim=-1) * fps  # (T-1, 2) horizontal speed
        v[0], v[-1] = d[0], d[-1]
        v[1:-1] = 0.5 * (d[1:] + d[:-1])
    speed = _box_smooth(v)
    height = _box_smooth(lowest)
    prob = torch.stack([contact[:, :2].max(1).values, contact[:, 2:].max(1).values], 1)  # (T, 2)
    # negative = planting this foot is favoured: slow, low and predicted in contact
    k = (speed / cfg.stance_speed - 1 + torch.relu(height - cfg.stance_height) / 0.01
         - cfg.stance_contact * (prob - 0.5))
    k = k.detach().cpu().double().numpy()
    xy = c[..., :2].detach().cpu().double().numpy()  # (T, 2, 2)
    planted = _support_dp(k, xy, cfg.stance_switch, cfg.stance_reach, cfg.min_swing)
    planted = torch.as_tensor(planted)
    return planted.to(c.device)


def swing_plan(planted: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The swings of the planted-foot labels (T, 2) bool, flattened over their frames -> (t, side,
    start, end), each (M,): frame, foot (0 left, 1 right) and the indices of the swing's end points
    in an end-point table laid out as [stance 0 .. stance S-1 (as `stances` numbers them), first
    frame left, right, last frame left, right]. A swing cut by the first or last frame starts or
    ends at that (fixed) frame's foot position."""
    T = planted.shape[0]
    _, _, side_of = stances(planted)
    S = len(side_of)
    order = {0: [], 1: []}  # stance ids of each side in time order
    for k, sd in enumerate(side_of.tolist()):
        order[sd].append(k)
    ts, sides, starts, ends = [], [], [], []
    for side in range(2):
        pl = planted[:, side].cpu().numpy().astype(bool)
        n_before = 0  # stances of this side begun before the current frame
        t = 0
        while t < T:
            if pl[t]:
                n_before += int(t == 0 or not pl[t - 1])
                t += 1
                continue
            a = t
            while t < T and not pl[t]:
                t += 1
            e0 = order[side][n_before - 1] if a > 0 else S + side
            e1 = order[side][n_before] if t < T else S + 2 + side
            ts += range(a, t)
            sides += [side] * (t - a)
            starts += [e0] * (t - a)
            ends += [e1] * (t - a)
    as_long = lambda v: torch.tensor(v, dtype=torch.long)
    return as_long(ts), as_long(sides), as_long(starts), as_long(ends)


def swing_path_penalty(cen: torch.Tensor, stance_cen: torch.Tensor, plan: tuple, cfg: "MotionOptConfig") -> torch.Tensor:
    """cen (T, 2, 2) horizontal foot centroids, stance_cen (S, 2) each stance's mean centroid, plan
    from `swing_plan` -> scalar: a squared hinge (beyond `swing_tol`) on each swing frame's sideways
    distance from the step line through the swing's end points (any distance when they are under
    1 cm apart), summed over frames; progress along the line is free. The end points are
    held fixed: the term shapes the swing, it does not move the stances."""
    t, side, e0, e1 = plan
    if t.numel() == 0:
        return cen.new_zeros(())
    table = torch.cat([stance_cen, cen[0], cen[-1]]).detach()  # (S + 4, 2)
    p0, p1 = table[e0], table[e1]
    seg = p1 - p0
    L = seg.norm(dim=-1, keepdim=True)
    u = seg / L.clamp_min(1e-6)
    q = cen[t, side] - p0
    off = (q - (q * u).sum(-1, keepdim=True) * u).norm(dim=-1)  # sideways of the step line
    off = torch.where(L[:, 0] < 0.01, q.norm(dim=-1), off)  # a foot that lands where it lifted: any distance
    return cfg.w_swing * torch.relu(off - cfg.swing_tol).square().sum()


def hand_step_penalty(dh: torch.Tensor, cfg: MotionOptConfig, barrier: bool = True) -> torch.Tensor:
    """(T-1, n, 3) per-frame hand-vertex displacements -> scalar: a soft hinge above
    `max_hand_step` plus a stiff one above `hand_barrier_step`, squared, summed over vertices,
    averaged over frames."""
    step = dh.norm(dim=-1)
    out = cfg.w_hand_jump * torch.relu(step - cfg.max_hand_step).square().sum(-1).mean()
    if barrier and cfg.w_hand_barrier > 0:
        out = out + cfg.w_hand_barrier * torch.relu(step - cfg.hand_barrier_step).square().sum(-1).mean()
    return out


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
        body_ids = rh_ids[:0]
        if cfg.w_support > 0 and inp.obj.support_box is not None:
            from saga.grasp.parts import grasp_parts

            body_ids = grasp_parts(dev).body[:: max(1, cfg.support_body_stride)]
        eval_ids = torch.cat([rh_ids, lh_ids, *feet_parts, body_ids])
        n_rh, n_h = rh_ids.numel(), rh_ids.numel() + lh_ids.numel()
        n_fe = n_h + int(foot_groups.sum())  # rows [n_h, n_fe) are the feet, [n_fe, end) the body samples
        n_left = int(foot_groups[:2].sum())  # foot block: left heel, left toe | right heel, right toe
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
        cont_pts = obj.points[0][inp.object_contact.to(dev) > 0.5]
        alpha_t = 1 - (torch.arange(T, device=dev, dtype=torch.float32) / (T - 1)) ** 2
        # end blend ramp: 0 before the last blend_frames frames, smoothstep up to 1 at the grasp frame
        K = max(1, min(cfg.blend_frames, T - 1))
        r = ((torch.arange(T, device=dev, dtype=torch.float32) - (T - 1 - K)) / K).clamp(0, 1)
        blend_w = r * r * (3 - 2 * r)  # (T,)
        planted_tr = skate_w = None  # (T-1, n_f): foot vertex planted across transition t -> t+1 (after stage 1)
        shape = bm.shape(inp.end.phenotype.to(dev)[:1])

        init = _lerp_params(inp.start.to(dev), inp.end.to(dev), T)
        # rows already inside the support in the (fixed) start pose are left out of the support term:
        # pushing them out from frame 1 on made a 10 cm jump (a placement may put the pedestal through
        # the start pose's arm)
        support_rows = torch.ones(eval_ids.numel(), device=dev)
        if obj.support_box is not None:
            with torch.no_grad():
                v0 = bm(inp.start.to(dev), vertex_ids=eval_ids, shape=shape).vertices
                support_rows = (obj.support_sdf(v0)[0] >= 0).float()
        free_names = ("transl", "global_orient", "body_pose")
        first, last = inp.start.to(dev), inp.end.to(dev)
        if cfg.knot_spacing > 0:
            basis = smooth_basis(T, cfg.knot_spacing).to(dev)[1:-1]  # (T-2, K)
            free = {n: torch.zeros(basis.shape[1], *getattr(init, n).shape[1:], device=dev, requires_grad=True)
                    for n in free_names}

            def middle(n):
                return spline_track(getattr(init, n)[1:-1], basis, free[n])
        else:
            free = {n: getattr(init, n)[1:-1].detach().clone().requires_grad_(True) for n in free_names}

            def middle(n):
                return free[n]

        def assemble() -> BodyParams:
            d = {}
            for n in BodyParams.__dataclass_fields__:
                d[n] = torch.cat([getattr(first, n), middle(n), getattr(last, n)]) if n in free else getattr(init, n)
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
            if stage == 2 and cfg.w_blend > 0:
                # lead into the grasp: the last frames approach its pose, root rotation and position
                dpose = (p.body_pose - last.body_pose).square().sum((-1, -2)) \
                    + (p.global_orient - last.global_orient).square().sum(-1) \
                    + (p.transl - last.transl).square().sum(-1)
                L["blend"] = cfg.w_blend * (blend_w * dpose).sum() / K
            if self.prior is not None:
                L["prior"] = cfg.w_prior * self.prior.nll(p.body_pose).mean()
            if stage == 2:
                v = out.vertices
                vh, vf = v[:, :n_h], v[:, n_h:n_fe]
                L["colli"] = cfg.w_colli * torch.relu(-obj.query(vh) - cfg.colli_sigma).mean(-1).sum() / T
                L["support"] = cfg.w_support * (torch.relu(-obj.support_sdf(v)) * support_rows).sum(-1).sum() / T
                kf = cfg.contact_frames
                if cont_pts.shape[0] > 0:
                    d2, _ = nearest(cont_pts[None].expand(kf, -1, -1), vh[-kf:, :n_rh])
                    L["cont"] = cfg.w_cont * d2.mean()
                # E_g: the palm faces the closest object point, within palm_radius. The palm normal
                # is the rest palm normal carried by the wrist bone (one normal per frame).
                Rw = out.bone_poses[:, wrist, :3, :3] @ rest_wrist_T  # (T, 3, 3) rest -> posed
                npalm = (Rw @ palm_n)[:, None, :]  # (T, 1, 3)
                vp = vh[:, palm_local]
                d2, idx = nearest(vp, obj.points.expand(T, -1, -1))
                near = (d2.sqrt() < cfg.palm_radius).float()
                to_obj = torch.nn.functional.normalize(obj.points[0][idx] - vp, dim=-1)
                cos = (npalm * to_obj).sum(-1)
                L["palm"] = cfg.w_palm * (alpha_t[:, None] * near * (cos - 1).square()).sum(-1).mean()
                L["smooth"] = cfg.w_smooth * (acc(m).square().sum(-1).mean() + acc(p.transl).square().sum(-1).mean())
                dh = vh[1:] - vh[:-1]
                L["hand_smooth"] = cfg.w_hand_smooth * dh.square().sum(-1).mean()
                # no jumps: a hinge on each hand vertex's per-frame displacement
                L["hand_jump"] = hand_step_penalty(dh, cfg, barrier_on)
                # E_skat (the paper's hinge) on the planted-foot labels; 3D velocity, as the skating metric
                vel = (vf[1:] - vf[:-1]).norm(dim=-1)  # (T-1, n_f) foot vertex displacement per frame
                L["skate"] = cfg.w_skate * (skate_w * torch.relu(vel - cfg.skate_sigma)).sum(-1).mean()
                # added: E_skat is a total variation, so a steady slide through a stance costs no more
                # than the drift between its ends; the spread of each planted foot around its stance
                # mean position penalizes the slide itself
                seg_mean = torch.zeros(n_seg, vf.shape[1], 3, device=dev).index_add_(0, seg_t, vf[seg_f]) \
                    / seg_n[:, None, None]
                spread = (vf[seg_f] - seg_mean[seg_t]).square().sum(-1)  # (n_planted_frames, n_f)
                L["plant"] = cfg.w_plant * (spread * seg_wv).sum() / T
                if swing is not None:
                    cen = torch.stack([vf[:, :n_left].mean(1), vf[:, n_left:].mean(1)], 1)[..., :2]  # (T, 2, 2)
                    stance_cen = (seg_mean[..., :2] * on_side[..., None]).sum(1) / on_side.sum(1, keepdim=True)
                    L["swing"] = swing_path_penalty(cen, stance_cen, swing, cfg) / T
                # ground: no foot below z = 0, and a planted foot's lowest vertex on it (all sole vertices
                # at z = 0 cannot be met at once and make the planted foot dither)
                low = torch.stack([vf[:, :n_left, 2].min(1).values, vf[:, n_left:, 2].min(1).values], 1)  # (T, 2)
                L["ground"] = cfg.w_ground * (torch.relu(-vf[..., 2]).sum(-1).mean()
                                              + (planted.float() * low.abs()).sum(-1).mean())
                if cfg.w_clearance > 0:
                    L["clearance"] = cfg.w_clearance * torch.relu(low - cfg.foot_clearance).square().sum(-1).mean()
            return sum(L.values()), L

        stats: dict[str, list] = {"stage1": [], "stage2": []}
        t0 = time.perf_counter()
        planted = swing = None
        barrier_on = False
        for stage, steps, lr in ((1, cfg.steps1, cfg.lr1), (2, cfg.steps2, cfg.lr2)):
            if steps <= 0:
                continue
            if stage == 2:
                # planted-foot labels from the stage-1 fit's foot kinematics and the predicted contacts
                with torch.no_grad():
                    vf = bm(assemble(), vertex_ids=eval_ids, shape=shape).vertices[:, n_h:n_fe]  # (T, n_f, 3)
                    sides = (vf[:, :n_left], vf[:, n_left:])
                    centroid = torch.stack([f.mean(1) for f in sides], 1)  # (T, 2, 3)
                    lowest = torch.stack([f[..., 2].min(1).values for f in sides], 1)  # (T, 2)
                    planted = stance_labels(centroid, lowest, contact, inp.fps, cfg)  # (T, 2)
                    side_of_v = torch.cat([torch.zeros(n_left, dtype=torch.long, device=dev),
                                           torch.ones(vf.shape[1] - n_left, dtype=torch.long, device=dev)])
                    planted_v = planted[:, side_of_v]  # (T, n_f)
                    planted_tr = planted_v[:-1] & planted_v[1:]
                    # heel and toe blocks weigh the same in all (the subsampled toe has 3x the heel's
                    # vertices; a planted foot would otherwise roll onto its toes, and the skating
                    # metric watches the heels); the total weight is the vertex count, as before
                    group_w = (vf.shape[1] / 4) / foot_groups.float()  # (4,)
                    vert_w = torch.repeat_interleave(group_w, foot_groups)  # (n_f,)
                    skate_w = planted_tr.float() * vert_w[None]
                    seg_f, seg_t, seg_side = stances(planted)
                    n_seg = len(seg_side)
                    seg_f, seg_t = seg_f.to(dev), seg_t.to(dev)
                    seg_n = torch.bincount(seg_t, minlength=n_seg).float()
                    on_side = (side_of_v[None] == seg_side.to(dev)[:, None]).float()  # (n_seg, n_f)
                    seg_wv = on_side[seg_t] * vert_w[None]  # (n_planted_frames, n_f): a vertex counts in its side's
                    if cfg.w_swing > 0:
                        swing = tuple(x.to(dev) for x in swing_plan(planted))
            opt = torch.optim.Adam(list(free.values()), lr=lr)
            for it in range(steps):
                if stage == 1 and it in (int(0.6 * steps), int(0.8 * steps)):
                    for g in opt.param_groups:  # the appendix: 0.01 after step 60, 0.003 after 80 (of 100)
                        g["lr"] = 0.01 if it == int(0.6 * steps) else 0.003
                if stage == 2 and it == steps // 2:
                    for g in opt.param_groups:  # 0.01 -> 0.005 after 150 (of 300)
                        g["lr"] = 0.005
                if stage == 2 and cfg.lr2_tail and it == int((1 - cfg.tail_frac) * steps):
                    for g in opt.param_groups:  # added: Adam at 0.005 keeps the feet dithering by ~mm/frame
                        g["lr"] = cfg.lr2_tail
                barrier_on = stage == 2 and it >= int(cfg.barrier_from * steps)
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
        info = {"time_s": time.perf_counter() - t0, "losses": stats, "steps": cfg.steps1 + cfg.steps2,
                "planted": None if planted is None else planted.cpu().numpy().astype(bool)}
        return result, info
