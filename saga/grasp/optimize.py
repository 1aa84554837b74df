"""GraspPose-Opt (SAGA Sec. 3.1, Eq. 3-6, appendix Alg. WholeGrasp-Opt), batched.

Three Adam stages, global to local:
  1. transl, global_orient          -> E_fit + E_cont^g + support + body   (300 steps, lr 0.016)
  2. + phenotype, body_pose         -> E_fit + E_cont^g + support + body   (400 steps, lr 0.012)
  3. body_pose, hands, eyes         -> E_fit + E_colli + E_cont^o + E_cont^g (+ support, body) (500, 0.008)
Default weights are the appendix's {alpha_cont^o, alpha_cont^m, alpha_colli^O, alpha_colli^B,
alpha_theta} = {15, 15, 100, 200, 0.0005}. Anny is in metres like SMPL-X, so the weights
carry over unscaled; alpha_theta multiplies |theta|^2 of Anny's local-bone axis-angles
(SMPL-X's is on VPoser's latent; the learned body prior of `saga.body.priors` is added with
`w_prior`). Anny's hands have no learned pose space in place of MANO's PCA: hands are optimized
as axis-angles inside the human finger joint ranges of `saga.body.priors.hand_limit_loss`. Unlike the paper, the
ground and support terms act from stage 1 (our sampled markers are less exact about the feet than GRAB's),
and a body term (object points inside the rest of the body, `w_colli_body_o`) frees objects that
sampled markers put inside the torso or the free arm, where the hand-only E_colli sees nothing.
Per sample: the best iterate (lowest stage objective) is kept; with `patience` set a sample stops
once its objective has not improved by `tol` for that many steps (off by default, see the config).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from saga.body.model import BODY_BONES, BodyModel, BodyParams
from saga.body.priors import hand_limit_loss
from saga.grasp import losses as L
from saga.grasp.parts import PARTS, GraspParts, grasp_parts
from saga.geometry import nearest
from saga.objgeom import ObjectGeometry


@dataclass
class GraspOptConfig:
    steps: tuple = (300, 400, 500)
    lrs: tuple = (0.016, 0.012, 0.008)
    w_cont_o: float = 15.0  # alpha_cont^o
    w_cont_m: float = 15.0  # alpha_cont^m
    w_colli_o: float = 100.0  # alpha_colli^O (object points inside the hand)
    w_colli_b: float = 200.0  # alpha_colli^B (hand vertices inside the object)
    w_cont_h: float = 15.0  # alpha_cont^h of WholeGrasp-single's heuristic term (the paper gives none: alpha_cont^m's)
    heuristic_threshold: float = 0.7  # C_h above which a hand vertex is pulled to the object (paper: 0.7)
    heuristic_radius: float = 0.02  # m, only vertices already this close (paper: 2 cm)
    w_theta: float = 0.0005  # alpha_theta
    w_ground: float = 10.0  # alpha_cont (feet heights; the paper gives no value), x mean |h| over soles x 100: at 1 the
    # feet floated off the ground in 8-11 of 16 VAE samples (master chef can, bowl), at 10 in 0-1
    w_support: float = 200.0  # body vertices inside the support box (not in the paper)
    # not in the paper (GRAB's grasps rarely put the torso or the free arm through the object; sampled
    # markers sometimes do, and the hand-only terms cannot see a bottle inside the belly). It pushes
    # object points out of the body rather than body vertices off the object: a body-vertex clearance
    # term in its place costs contact (bottle 0.94 -> 0.75).
    w_colli_body_o: float = 100.0  # object points inside the body (alpha_colli^O's weight), `body_points` of them
    body_points: int = 256
    body_radius: float = 0.15  # m, nearest-vertex sign test range (the body subset is ~3 cm apart)
    w_prior: float = 0.0005  # learned body-pose prior nll
    w_hand_limit: float = 1.0
    sigma_b: float = 0.001  # m, tolerated hand-in-object depth
    sigma_o: float = 0.001  # m, tolerated object-in-hand depth
    fit_shape: bool = True  # stage 2 also fits the phenotype
    # per-sample early stopping (None: every sample runs every step, the best iterate is kept). With
    # 40 steps, samples whose objective rises after a stage's first steps are frozen at their start:
    # on 64 dev samples (bottle, bowl, seeds 1-2) 8 stop 0.6-2 cm short of the object; without it
    # none do, marker errors are 1-3 cm lower, and a batch takes no longer (it runs until its last sample stops)
    patience: Optional[int] = None
    tol: float = 1e-5  # relative improvement that resets the patience counter
    warmup: int = 25  # steps of linear learning-rate warm-up per stage (see run_stage)


# Knees flex about +x only; the other body bones get an L2 pull to the rest pose.
_KNEES = [BODY_BONES.index(f"lowerleg01.{s}") for s in "LR"]


def body_limit_loss(body_pose: torch.Tensor) -> torch.Tensor:
    k = body_pose[:, _KNEES]
    return (torch.relu(-k[..., 0]).square() + k[..., 1:].square().sum(-1)).sum(1)


def _body_prior(device):
    """The learned body-pose prior (saga/assets/pose_prior.npz, shipped) on `device`."""
    from saga.body.priors import BodyPosePrior

    return BodyPosePrior.load(device=device)


class Evaluator:
    """One body evaluation per step returning the vertex groups the losses use.

    With `freeze_shape` the rest bones and rest vertices are computed once (the phenotype
    is not optimized), which saves about a third of each step.
    """

    def __init__(self, bm: BodyModel, parts: GraspParts, groups: dict[str, torch.Tensor]):
        self.bm, self.parts = bm, parts
        self.names = list(groups)
        self.sizes = [int(groups[k].numel()) for k in self.names]
        self.ids = torch.cat([groups[k].to(bm.device) for k in self.names])
        self._cache = None

    def freeze_shape(self, phenotype: torch.Tensor):
        with torch.no_grad():
            c = self.bm.blend_coeffs(phenotype)
            self._cache = (self.bm.rest_bones(c), self.bm.rest_vertices(c, self.ids))

    def unfreeze(self):
        self._cache = None

    def __call__(self, p: BodyParams) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        bm = self.bm
        if self._cache is None:
            out = bm(p, vertex_ids=self.ids)
            v, poses, T = out.vertices, out.bone_poses, out.bone_transforms
        else:
            rest, rv = self._cache
            T, poses = bm.kinematics(p, rest)
            v = bm.skin(T, rv, self.ids)
        self.last_transforms = T  # (B, J, 4, 4): for normals of the evaluated vertices
        return dict(zip(self.names, torch.split(v, self.sizes, dim=1))), poses


class _Tracker:
    """Best iterate and early stopping per sample."""

    def __init__(self, p: BodyParams, patience: Optional[int], tol: float):
        self.best = p.detach()
        B = p.batch_size
        self.best_loss = torch.full((B,), float("inf"), device=p.transl.device)
        self.stale = torch.zeros(B, dtype=torch.long, device=p.transl.device)
        self.patience, self.tol = (float("inf") if patience is None else patience), tol

    def update(self, p: BodyParams, loss: torch.Tensor) -> torch.Tensor:
        loss = loss.detach()
        better = loss < self.best_loss * (1 - self.tol) - 1e-12
        improved = loss < self.best_loss
        for k, v in p.tensors().items():
            b = getattr(self.best, k)
            b[improved] = v.detach()[improved]
        self.best_loss = torch.where(improved, loss, self.best_loss)
        self.stale = torch.where(better, torch.zeros_like(self.stale), self.stale + 1)
        return self.stale < self.patience  # active samples

    def restore_frozen(self, p: BodyParams, active: torch.Tensor):
        with torch.no_grad():
            for k, v in p.tensors().items():
                v[~active] = getattr(self.best, k)[~active]


_DEBUG = bool(__import__("os").environ.get("GRASP_DEBUG"))


def run_stage(p: BodyParams, names: list[str], steps: int, lr: float, objective, patience: Optional[int], tol: float,
              log: Optional[list] = None, grad_masks: Optional[dict] = None, warmup: int = 1) -> BodyParams:
    """Adam on the named fields of p minimizing objective(p) -> (B,); returns the best iterate.
    grad_masks: {name: tensor broadcastable to the field} freezing parts of a field (e.g. some bones)."""
    p = p.detach()
    p.requires_grad_(names)
    opt = torch.optim.Adam([getattr(p, n) for n in names], lr=lr)
    # the paper gives initial rates; decay them (cosine to 10%) so L1 fits settle, after a linear
    # warm-up: Adam's first steps move every parameter by ~lr whatever its gradient, and 35 body bones
    # turning 0.008 rad at once pushed hands centimetres into the object in stage 3
    warm = max(int(warmup), 1)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda i: min(1.0, (i + 1) / warm) * (0.1 + 0.45 * (1 + np.cos(np.pi * min(i / max(steps, 1), 1)))))
    tr = _Tracker(p, patience, tol)
    active = torch.ones(p.batch_size, dtype=torch.bool, device=p.transl.device)
    for it in range(steps):
        opt.zero_grad(set_to_none=True)
        loss = objective(p)
        active = tr.update(p, loss) & active
        if not bool(active.any()):
            break
        (loss * active).sum().backward()
        for n in names:
            gr = getattr(p, n).grad
            bad = ~torch.isfinite(gr).flatten(1).all(1)
            if bool(bad.any()):
                gr[bad] = 0.0  # a sample with a non-finite gradient stops moving
                active = active & ~bad
                if _DEBUG:
                    print("non-finite grad", n, it, bad.nonzero().flatten().tolist(), loss.detach()[bad].tolist())
            if grad_masks and n in grad_masks:
                gr.mul_(grad_masks[n])
        opt.step()
        sched.step()
        tr.restore_frozen(p, active)
        if log is not None and it % 50 == 0:
            log.append((it, float(loss.detach().mean())))
    with torch.no_grad():
        tr.update(p, objective(p))
    return tr.best.detach()


def grasp_pose_opt(bm: BodyModel, obj: ObjectGeometry, target_markers: torch.Tensor, marker_contact: torch.Tensor,
                   object_contact: torch.Tensor, init: Optional[BodyParams] = None,
                   config: Optional[GraspOptConfig] = None, hand_prior: Optional[torch.Tensor] = None
                   ) -> tuple[BodyParams, dict]:
    """GraspPose-Opt: fit Anny to sampled markers and contacts (Alg. WholeGrasp-Opt).

    target_markers (B, 143, 3) world; marker_contact (B, 143) and object_contact (B, O)
    contact probabilities in [0, 1] (O = obj.points.shape[1]); init: starting BodyParams
    (None: rest pose standing at the markers' centroid). hand_prior: (Vh,) contact rates of
    the right-hand vertices (grasp_parts().rhand order): WholeGrasp-single's heuristic
    optimization, whose E_cont^h replaces the mutual contact term (the contacts are then unused).
    Returns the optimized BodyParams and info {'loss': (B,), 'marker_err': (B,) mean marker
    error m, 'terms': dict of (B,)}.
    """
    cfg = config or GraspOptConfig()
    dev = target_markers.device
    parts = grasp_parts(dev)
    B = target_markers.shape[0]
    if target_markers.shape[1] != parts.markers.numel():
        raise ValueError(f"target_markers has {target_markers.shape[1]} markers; the grasp143 layout has "
                         f"{parts.markers.numel()}")
    if init is None:
        init = BodyParams.zeros(B, device=dev)
        init.transl = target_markers.mean(1).detach().clone()
    prior = _body_prior(dev)
    rh_sub = parts.rhand  # all right-hand vertices
    if hand_prior is not None:
        hand_prior = torch.as_tensor(hand_prior, dtype=torch.float32, device=dev)
        if hand_prior.shape != (rh_sub.numel(),):
            raise ValueError(f"hand_prior: expected ({rh_sub.numel()},) right-hand vertex rates, got {tuple(hand_prior.shape)}")
    ev = Evaluator(bm, parts, {"markers": parts.markers, "hand": rh_sub, "soles": parts.soles, "body": parts.body})
    faces = parts.rhand_faces.to(dev)

    def fit(p, out):
        e = L.marker_fit_loss(out["markers"], target_markers)
        e = e + cfg.w_theta * L.pose_l2(p.body_pose, p.right_hand, p.left_hand)
        return e + cfg.w_prior * prior.nll(p.body_pose)

    def e_fit(p):
        # the ground and support terms already hold while the body is placed (stages 1-2): a body
        # fitted to markers alone floats or stands in the support when the sampled markers do,
        # and stage 3 (pose and hands only) could then fix that only by bending the legs
        out, _ = ev(p)
        return (fit(p, out) + cfg.w_ground * ground(out) + cfg.w_support * support(out)
                + body_colli(out))

    body_ids = parts.body.to(dev)
    n_o = obj.points.shape[1]
    obj_sub = obj.points[:, torch.linspace(0, n_o - 1, min(cfg.body_points, n_o), device=dev).long()]
    # the phenotype moves little after stage 1, and the normals are detached anyway
    rest_n = bm.rest_normals(bm.blend_coeffs(init.phenotype.detach()), body_ids) if cfg.w_colli_body_o else None

    def body_colli(out):
        if not cfg.w_colli_body_o:
            return torch.zeros(B, device=dev)
        n = bm.skin_normals(ev.last_transforms.detach(), rest_n, body_ids)
        sd = obj.query(out["body"]).detach()
        return cfg.w_colli_body_o * L.object_points_in_body_loss(obj_sub, out["body"], n, sd, cfg.body_radius)

    def ground(out):
        return 100.0 * L.ground_contact_loss(out["soles"]) / out["soles"].shape[1]

    def support(out):
        if obj.support_box is None:
            return torch.zeros(B, device=dev)
        return L.support_collision_loss(torch.cat([out["body"], out["hand"]], 1), obj.support_box)

    def e_opt(p):
        out, _ = ev(p)
        hand = out["hand"]
        terms = full_terms(p, out)
        return (fit(p, out) + terms["cont"] + cfg.w_colli_b * terms["colli_b"] + cfg.w_colli_o * terms["colli_o"]
                + cfg.w_ground * terms["ground"] + cfg.w_support * terms["support"]
                + terms["colli_body"]
                + cfg.w_hand_limit * (hand_limit_loss(p.right_hand, "R") + hand_limit_loss(p.left_hand, "L")))

    def full_terms(p, out):
        hand = out["hand"]
        sd = obj.query(hand)
        normals = L.vertex_normals(hand, faces)
        _, near_hand = nearest(obj.points, hand)  # (B, O): shared by the contact and collision terms
        if hand_prior is None:
            cont = L.object_contact_loss(obj.points, object_contact, hand, out["markers"], marker_contact,
                                         cfg.w_cont_o, cfg.w_cont_m, obj_idx=near_hand)
        else:
            cont = cfg.w_cont_h * L.heuristic_contact_loss(hand, obj.points, hand_prior, cfg.heuristic_threshold,
                                                           cfg.heuristic_radius)
        t = {
            "cont": cont,
            "colli_b": L.hand_collision_loss(sd, cfg.sigma_b),
            "colli_o": L.object_point_collision_loss(obj.points, hand, normals.detach(), cfg.sigma_o, idx=near_hand),
            "ground": ground(out),
            "support": support(out),
            "colli_body": body_colli(out),
        }
        return t

    log: list = []
    n1, n2, n3 = cfg.steps
    lr1, lr2, lr3 = cfg.lrs
    ev.freeze_shape(init.phenotype)
    p = run_stage(init, ["transl", "global_orient"], n1, lr1, e_fit, cfg.patience, cfg.tol, log, warmup=cfg.warmup)
    names2 = ["transl", "global_orient", "body_pose"] + (["phenotype"] if cfg.fit_shape else [])
    if cfg.fit_shape:
        ev.unfreeze()
    p = run_stage(p, names2, n2, lr2, e_fit, cfg.patience, cfg.tol, log, warmup=cfg.warmup)
    ev.freeze_shape(p.phenotype)
    p = run_stage(p, ["body_pose", "left_hand", "right_hand", "eyes"], n3, lr3, e_opt, cfg.patience, cfg.tol, log, warmup=cfg.warmup)
    with torch.no_grad():
        out, _ = ev(p)
        terms = {k: v.detach() for k, v in full_terms(p, out).items()}
        err = (out["markers"] - target_markers).norm(dim=-1).mean(1)
        loss = e_opt(p)
    ev.unfreeze()
    return p, {"loss": loss.detach(), "marker_err": err, "terms": terms, "log": log}
