"""Bootstrap whole-body grasp synthesizer (no learned grasp model).

Per candidate (B candidates of one object optimize together):
1. grasp choice: a grasp type from the object's shape (`grasp_plans`, `saga.grasp.shape`; the
   types are listed at GRASP_TYPES): a wrap of a handle, else a rim grasp of a flat object, a
   precision grasp of a small one, a wrap of an elongated part near the middle, a span (thumb on
   one face, fingers on the opposite one, w <= 9 cm). A wrap puts the palm on the part facing its
   section centre with the knuckle line along the wrap axis; the other types map the hand's
   thumb-to-finger-pads axis onto -n at a surface point p (thumb on p, fingers on q = p - w n)
   and the palm normal onto a random direction a perpendicular to n, never from below.
2. hand placement: the preshaped right hand's frame, measured once on Anny (`_hand_frame`), is
   rotated onto those directions and put so that the palm centre sits at its target. That
   wrist pose is the target.
3. whole-body IK (Adam): root, body pose with the wrist target, soles on z = 0, the
   centre of mass over the feet, no body-object / body-support penetration, a posture
   prior (L2 + limits + the learned prior of `saga.body.priors`).
4. finger closing: hand pose (and the body, anchored, the wrist held on its target but for a
   slide along the approach) with GraspPose-Opt's collision terms plus hand-contact terms: every
   phalanx of the type's fingers (and for wrap and span the palm) pulls its nearest palmar vertex
   onto the surface and SQUEEZE into it, palmar vertices within 2 cm are attracted, hand vertices
   inside the object and object points inside the hand pushed out, the penetrating segments'
   normal forces balanced (`contact_push`), the finger joints kept inside the human ranges; then
   the fingers close until contact, joint by joint (`close_until_contact`).
Diversity: grasp point, approach/roll, stance yaw and distance, body shape (phenotype),
placement (height, yaw, support).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Optional

import numpy as np
import torch

from saga.body.model import BODY_BONES, BodyModel, BodyParams, HAND_BONES
from saga.body.priors import clamp_hand, hand_limit_loss
from saga.body.rotations import matrix_to_rot6d, rot6d_to_matrix
from saga.grasp import closure as C
from saga.grasp import losses as L
from saga.grasp.optimize import Evaluator, body_limit_loss, run_stage, _body_prior
from saga.grasp.parts import SEGMENTS, grasp_parts
from saga.grasp.shape import ObjectShape, analyze_shape
from saga.geometry import SDFGrid
from saga.objgeom import ObjectGeometry

# posture prior weights per body bone (L2 on axis-angles): the reaching arm is free-ish
_BONE_W = torch.tensor([
    0.05 if b.endswith(".R") and b.startswith(("clavicle", "shoulder", "upperarm", "lowerarm", "wrist")) else
    0.5 if b.endswith(".L") and b.startswith(("clavicle", "shoulder", "upperarm", "lowerarm", "wrist")) else
    0.6 if b.startswith(("spine", "neck", "head")) else 1.0
    for b in BODY_BONES])

_NECK_MASK = torch.tensor([1.0 if b.startswith(("neck", "head")) else 0.0 for b in BODY_BONES])
_LEFT_ARM_MASK = torch.tensor([1.0 if b.endswith(".L") and b.startswith(("clavicle", "shoulder", "upperarm", "lowerarm",
                                                                          "wrist")) else 0.0 for b in BODY_BONES])


@dataclass
class SynthConfig:
    ik_steps: int = 160
    ik_lr: float = 0.02
    close_steps: int = 140
    close_lr: float = 0.015
    patience: int = 80
    # closing stage: the wrist keeps its target, linear in the error across the approach direction
    # and beyond close_slide_m (m) along it, and its target rotation (squared Frobenius distance),
    # so the contact terms close the fingers rather than drag the palm off the planned grasp (at
    # 400 / 5 they moved the wrist up to 11 cm and 50 deg on a soup can: the hand ended beside or on
    # top of it); each required pad is pulled onto the surface with a linear term (the squared one
    # fades near contact and left pads 1-3 cm off)
    close_wrist_weight: float = 4000.0
    close_wrist_rot_weight: float = 100.0  # the closing stage's wrist rotation term (squared Frobenius distance)
    close_slide_m: float = 0.02  # m: how far the closing stage may move the wrist along the approach, free
    balance_weight: float = 3000.0  # |contact_push| (m): the penetrating segments' normal forces balance
    close_collision_weight: float = 300.0  # hand vertices inside the object (m, summed); object points inside the hand a third
    # wrist orientation (squared Frobenius distance to the target rotation): a wrap or an opposition
    # only grips when the palm faces the part as planned
    wrist_rot_weight: float = 20.0
    wrist_pos_weight: float = 600.0  # IK: wrist position error (m)
    # a candidate is invalid (info['valid']) when the IK leaves its wrist farther than this from the
    # target (m) or turned more than this (deg): the body cannot reach the planned grasp
    ik_reach_m: float = 0.03
    ik_reach_deg: float = 25.0  # deg: see ik_reach_m
    other_type_rate: float = 0.25  # candidates drawn without the object's preferred grasp type
    part_gap_weight: float = 800.0
    # the finger joints stay inside the human ranges (saga.body.priors.hand_limit_loss, rad^2)
    hand_limit_weight: float = 1000.0
    # after the grasp the neck and head alone turn the face towards the object (an egocentric camera
    # sees what is grasped; the arm chain does not move): a hinge on the angle between the face
    # direction and the eyes-to-object line, free inside the cone
    gaze_weight: float = 20.0
    gaze_cone_deg: float = 15.0
    # in the same final stage the free (left) arm hangs: its upper arm within the cone of straight
    # down (the posture prior alone leaves Anny's A-pose, 45 deg out, and balance lifts it further)
    free_arm_weight: float = 20.0
    free_arm_cone_deg: float = 20.0
    finish_steps: int = 60
    # close_until_contact: flexion steps (rad), how many at most, the gap that counts as contact and
    # the deepest a segment may go into the object (m)
    contact_step_rad: float = 0.03
    contact_steps: int = 40
    contact_gap_m: float = 0.001
    contact_depth_m: float = 0.001
    finish_lr: float = 0.03
    device: str = "cpu"


@dataclass
class GraspObject:
    """An object prepared for grasp synthesis (canonical frame)."""
    id: str
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3)
    points: np.ndarray  # (O, 3) the 2048 label points
    normals: np.ndarray  # (O, 3)
    thickness: np.ndarray  # (O,) inward ray length to the opposite surface, m (inf: none)
    sdf: SDFGrid
    height_offset: float
    shape: ObjectShape  # principal extents, wrap sites, handles (saga.grasp.shape)


def prepare_object(obj, device="cpu") -> GraspObject:
    """SceneObject-like (id, vertices, faces, points, normals, height_offset) -> GraspObject."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(obj.vertices, np.float64), np.asarray(obj.faces), process=False)
    pts = np.asarray(obj.points, np.float64)
    nrm = np.asarray(obj.normals, np.float64)
    origins = pts - 1e-4 * nrm
    thick = np.full(len(pts), np.inf)
    for s in range(0, len(pts), 128):  # chunks keep the ray-triangle candidate arrays small
        sl = slice(s, s + 128)
        locs, ray_idx, _ = mesh.ray.intersects_location(origins[sl], -nrm[sl], multiple_hits=True)
        if len(ray_idx):
            ray_idx = ray_idx + s
            d = np.einsum("ij,ij->i", locs - origins[ray_idx], -nrm[ray_idx])
            ok = d > 2e-3
            np.minimum.at(thick, ray_idx[ok], d[ok])
    # the 2 mm default grid (cached by mesh hash, shared with the pipeline): a 96-cell grid was
    # 3.8 mm on a plate, coarser than its 4 mm rim, and let fingers through undetected
    sdf = SDFGrid.from_mesh(obj.vertices, obj.faces, device=device)
    return GraspObject(obj.id, np.asarray(obj.vertices, np.float32), np.asarray(obj.faces), pts.astype(np.float32),
                       nrm.astype(np.float32), thick.astype(np.float32), sdf, float(obj.height_offset),
                       analyze_shape(pts, nrm))


@functools.lru_cache(maxsize=1)
def _bm_cpu():
    from saga.body.model import default_body

    return default_body("cpu")


# grasp types (meta.json "grasp_type"):
#   wrap       power wrap around a cylinder, handle or grip: palm on the part, fingers closed around
#              its axis, the thumb around the other side
#   precision  fingertips of a small object: thumb pad opposing the index and middle pads
#   rim        thin flat objects (plates, lids): thumb on the top face near the edge, the index and
#              middle fingers under it, the palm outside the rim
#   span       boxes and other parts a hand spans: thumb on one face, fingers on the opposite face,
#              the palm against the face between them
GRASP_TYPES = ("wrap", "precision", "rim", "span")
_PRESHAPE = {"wrap": "power", "precision": "tripod", "rim": "pinch", "span": "lateral"}  # HandSynergy preshapes
_CLOSURES = np.linspace(0.0, 1.0, 11)  # fractions of the way from the open hand to the preshape
_WRAP_CLOSURE = 0.0  # a wrap starts open (a closed start put fingers inside the part); the closing closes it
# palm clearance from the surface (m) and the furthest the palm may sit from the contact line (m)
_CLEARANCE = {"wrap": 0.004, "precision": 0.025, "rim": 0.015, "span": 0.004}
_MAX_EXIT = {"precision": 0.05, "rim": 0.03, "span": 0.07}
# which hand segments (saga.grasp.parts.SEGMENTS: thumb1-3, index1-3, middle1-3, ring1-3, pinky1-3, palm)
# are pulled onto the surface, per grasp type
_SEG_W = {
    "wrap": [0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, .5, .5, .5, 1],
    "precision": [0, 0, 1, 0, 0, 1, 0, 0, 1, 0, 0, .3, 0, 0, 0, 0],
    "rim": [0, .5, 1, 0, 1, 1, 0, 1, 1, 0, .5, .5, 0, 0, 0, 0],
    "span": [0, 1, 1, 0, 1, 1, 0, 1, 1, 0, 1, 1, 0, .5, .5, .5],
}
SQUEEZE = 0.0005  # m: pulled segments are drawn this far into the surface (the hand grips)


def hand_preshape(kind: str, closure: float, device="cpu") -> torch.Tensor:
    """(19, 3) right-hand pose `closure` of the way from the open hand to the type's preshape."""
    syn = _synergy(str(device))
    o, p = syn.preshape("open"), syn.preshape(_PRESHAPE[kind])
    return o + float(closure) * (p - o)


@functools.lru_cache(maxsize=2)
def _synergy(device: str):
    from saga.body.priors import HandSynergy

    return HandSynergy.load(device=device)


@functools.lru_cache(maxsize=2)
def _hand_frame(device: str):
    """Per grasp type, per closure in _CLOSURES: the right hand's frame in wrist-bone coordinates
    (measured on Anny): palm centre, palm normal n, finger direction f, s = n x f, the opposition
    axis o (thumb pad -> the type's finger pads), their gap (m) and thumb_side (+1 when the thumb
    lies on the +s side)."""
    bm = BodyModel(device) if device != "cpu" else _bm_cpu()
    parts = grasp_parts(device)
    pos = {int(g): i for i, g in enumerate(parts.rhand.tolist())}
    tip_pos = [pos[int(t)] for t in parts.tips.tolist()]
    out = {}
    for kind in GRASP_TYPES:
        fingers = [1, 2] if kind in ("precision", "rim") else [1, 2, 3]
        rows = []
        for c in _CLOSURES:
            p = BodyParams.zeros(1, device=device)
            p.right_hand = hand_preshape(kind, c, device)[None].clone()
            with torch.no_grad():
                o = bm(p, vertex_ids=parts.rhand)
            W = o.bone_poses[0, bm.joint_index("wrist.R")]
            Rw, tw = W[:3, :3], W[:3, 3]
            loc = lambda x: Rw.T @ (x - tw)  # noqa: E731
            v = o.vertices[0]
            palm = v[pos[parts.palm_centre]]
            n_h = Rw.T @ torch.as_tensor(parts.palm_normal, dtype=v.dtype, device=device)
            knuckle = o.joints[0, bm.joint_index("finger3-1.R")]
            f_h = loc(knuckle) - loc(o.joints[0, bm.joint_index("wrist.R")])
            f_h = f_h - (f_h @ n_h) * n_h
            f_h = f_h / f_h.norm()
            s_h = torch.linalg.cross(n_h, f_h)
            thumb, pads = loc(v[tip_pos[0]]), torch.stack([loc(v[tip_pos[k]]) for k in fingers]).mean(0)
            o_h = pads - thumb
            side = loc(o.joints[0, bm.joint_index("finger1-2.R")]) - loc(knuckle)
            rows.append(dict(palm=loc(palm), n=n_h, f=f_h, s=s_h, o=o_h / o_h.norm(), gap=float(o_h.norm()),
                             thumb_side=1.0 if float(side @ s_h) > 0 else -1.0, closure=float(c)))
        out[kind] = rows
    return out


def _rand_perp(n: np.ndarray, rng) -> np.ndarray:
    t = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    t /= np.linalg.norm(t)
    b = np.cross(n, t)
    phi = rng.uniform(0, 2 * np.pi)
    return np.cos(phi) * t + np.sin(phi) * b


def _ray_extent(sdf: SDFGrid, start: np.ndarray, direction: np.ndarray, max_d: float = 0.15) -> float:
    """Distance from `start` along `direction` to where the object's SDF turns positive (exit)."""
    ts = np.linspace(0.0, max_d, 76)
    pts = torch.as_tensor(start[None] + ts[:, None] * direction[None], dtype=torch.float32)[None]
    s = sdf.query(pts.to(sdf.lo.device))[0].cpu().numpy()
    out = np.nonzero(s > 0.0)[0]
    return float(ts[out[0]]) if len(out) else max_d


@dataclass
class Candidate:
    kind: str  # one of GRASP_TYPES
    point: int  # index of the contact point p in the object's points
    thickness: float
    wrist_R: np.ndarray  # (3, 3) world
    wrist_t: np.ndarray  # (3,)
    palm_target: np.ndarray  # (3,)
    approach: np.ndarray  # (3,) palm normal a (world)
    root_xy: np.ndarray  # (2,)
    yaw: float  # body facing angle (radians; 0 = Anny's -y)
    closure: float = 0.0  # the hand's start closure (see hand_preshape)


def one_hand_problem(gobj: GraspObject) -> Optional[str]:
    """Why one hand cannot hold the object (None when it can): no grasp type of grasp_plans has a
    site, so every part is thicker than a hand spans (9 cm) and it has no handle, rim or wrap site.
    Two-hand grasps are not made."""
    if grasp_plans(gobj):
        return None
    ext = ", ".join(f"{100 * e:.0f}" for e in gobj.shape.extents)
    thin = np.min(gobj.thickness[np.isfinite(gobj.thickness)], initial=np.inf)
    return (f"{gobj.id} is too big for one hand: extents {ext} cm, its thinnest part {100 * thin:.0f} cm "
            f"through, no handle or rim (two-hand grasps are not made)")


def grasp_plans(gobj: GraspObject) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The object's grasp types in order of preference, each with its sites and their weights:
    [(kind, point ids (S,), probabilities (S,))]. A handle or grip is wrapped first; then a flat
    object gets rim grasps, a small one precision grasps, an elongated one a wrap near its middle;
    spans and precision grasps of thin parts are the fallbacks."""
    sh, w = gobj.shape, gobj.thickness
    dist = np.linalg.norm(sh.cut_centre - sh.centre, axis=1)
    plans = []
    if sh.handle.any():
        plans.append(("wrap", sh.handle, np.exp(-dist / 0.08)))
    if sh.flat:
        P = gobj.points.astype(np.float64) - sh.centre
        radial = np.linalg.norm(P - np.outer(P @ sh.axes[2], sh.axes[2]), axis=1)
        rim = (radial > 0.85 * radial.max()) & (w <= 0.03) & (w >= 0.002)
        plans.append(("rim", rim, np.ones(len(w))))
    if sh.small:
        plans.append(("precision", (w <= 0.075) & (w >= 0.004), np.ones(len(w))))
    if sh.wrap.any():
        plans.append(("wrap", sh.wrap, np.exp(-dist / 0.05)))
    cdist = np.linalg.norm(gobj.points - sh.centre, axis=1)
    plans.append(("span", (w <= 0.09) & (w >= 0.01), np.exp(-cdist / 0.08)))
    plans.append(("precision", (w <= 0.06) & (w >= 0.003), np.exp(-np.minimum(w, 1.0) / 0.04)))
    out = []
    for kind, mask, wt in plans:
        if kind == "wrap":  # sites index the shape's sites
            ids, pr = np.arange(len(sh.sites))[mask], wt[mask]
        else:
            ids, pr = np.nonzero(mask)[0], wt[mask]
        if len(ids):
            out.append((kind, ids, pr / pr.sum()))
    return out


def _reachable(wp: np.ndarray, support_top: Optional[float], support_box: Optional[np.ndarray]) -> np.ndarray:
    """(K, 3) world points -> (K,) bool: a hand can get to them (2 cm above the support, or over
    its edge: points that overhang it by 1 cm are reachable from below too)."""
    if support_top is None:
        return np.ones(len(wp), bool)
    ok = wp[:, 2] > support_top + 0.02
    if support_box is not None:
        lo, hi = np.asarray(support_box)[0, :2] - 0.01, np.asarray(support_box)[1, :2] + 0.01
        ok |= ((wp[:, :2] < lo) | (wp[:, :2] > hi)).any(1)
    return ok


def _wrist_from(H: np.ndarray, G: np.ndarray, palm_world: np.ndarray, palm_h: np.ndarray):
    """Hand-frame columns H (3, 3) onto world columns G (3, 3), the palm centre onto palm_world."""
    Rw = G @ H.T
    return Rw, palm_world - Rw @ palm_h


def _np(x) -> np.ndarray:
    return x.cpu().numpy().astype(np.float64)


def _try_wrap(gobj, R, t, site: int, rng, frames, support_top, support_box):
    """A wrap at shape site `site`: palm on the part facing its section centre, the knuckle line
    along the wrap axis (thumb side up when the axis stands), fingers around. -> (kind, i, Rw, tw, palm, a, closure) or None."""
    sh = gobj.shape
    i = int(sh.sites[site])
    d_c = sh.axis[site]
    p_c = gobj.points[i].astype(np.float64)
    r_c = p_c - sh.cut_centre[site]
    r_c -= (r_c @ d_c) * d_c
    if np.linalg.norm(r_c) < 1e-4:
        return None
    r_c /= np.linalg.norm(r_c)
    if gobj.normals[i] @ r_c < 0.8:  # an edge or an end cap, not the part's side
        return None
    # the palm's width: the part goes on along its axis on both sides of p
    k = min(0.025, max(0.01, float(sh.width[site])))
    probe = p_c - 0.3 * sh.width[site] * r_c + np.outer([-k, k], d_c)
    inside = gobj.sdf.query(torch.as_tensor(probe, dtype=torch.float32, device=gobj.sdf.lo.device)[None])[0]
    if bool((inside > 0).any()):
        return None
    if not _reachable(gobj.points[sh.cuts[site]] @ R.T + t, support_top, support_box).all():
        return None  # the fingers close around the whole section
    a = R @ -r_c
    if a[2] > 0.25:  # palm facing up: the hand would come from below
        return None
    fr = min(frames["wrap"], key=lambda r: abs(r["closure"] - _WRAP_CLOSURE))
    d = R @ d_c
    sign = rng.choice([-1.0, 1.0]) if abs(d[2]) < 0.5 else np.sign(d[2]) * fr["thumb_side"]
    l = sign * d  # world direction of the hand's s axis
    H = np.stack([_np(fr["n"]), _np(fr["s"]), np.cross(_np(fr["n"]), _np(fr["s"]))], 1)
    G = np.stack([a, l, np.cross(a, l)], 1)
    palm = R @ (p_c + _CLEARANCE["wrap"] * r_c) + t
    Rw, tw = _wrist_from(H, G, palm, _np(fr["palm"]))
    if (Rw @ _np(fr["f"]))[2] > 0.6:  # fingers pointing up: an underhand grasp
        return None
    return "wrap", i, Rw, tw, palm, a, fr["closure"]


def _try_oppose(kind, gobj, R, t, i: int, rng, frames, support_top, support_box):
    """Thumb on p (point i), the type's finger pads on the opposite surface q = p - w n, the palm
    beside them facing along a (perpendicular to n). -> as _try_wrap or None."""
    w = float(gobj.thickness[i])
    n_c = gobj.normals[i].astype(np.float64)
    p_c = gobj.points[i].astype(np.float64)
    if kind == "rim" and (R @ n_c)[2] < 0.5:  # the thumb on the top face
        return None
    q_c = p_c - w * n_c
    if not _reachable(np.stack([p_c, q_c]) @ R.T + t, support_top, support_box).all():
        return None
    a_c = _rand_perp(n_c, rng)
    a = R @ a_c
    if a[2] > 0.25:
        return None
    g = R @ -n_c  # thumb -> fingers
    if g[2] > 0.6:
        return None
    mid_c = 0.5 * (p_c + q_c)
    e = _ray_extent(gobj.sdf, mid_c, -a_c)
    if e > _MAX_EXIT[kind]:
        return None
    rows = frames[kind]
    opened = [r for r in rows if r["gap"] >= w + 0.015]
    fr = opened[-1] if opened else rows[0]  # the most closed start whose pads clear the part
    n_h, o_h = _np(fr["n"]), _np(fr["o"])
    n_h = n_h - (n_h @ o_h) * o_h
    n_h /= np.linalg.norm(n_h)
    H = np.stack([n_h, o_h, np.cross(n_h, o_h)], 1)
    G = np.stack([a, g, np.cross(a, g)], 1)
    palm = R @ (mid_c - (e + _CLEARANCE[kind]) * a_c) + t
    Rw, tw = _wrist_from(H, G, palm, _np(fr["palm"]))
    if (Rw @ _np(fr["f"]))[2] > 0.6:
        return None
    return kind, i, Rw, tw, palm, a, fr["closure"]


STANCE_CLEARANCE = 0.12  # m: a stance root this close to the support's box stands in the furniture


def sample_candidate(gobj: GraspObject, pose: np.ndarray, support_top: Optional[float], rng, cfg: SynthConfig,
                     frames, tries: int = 200, support_box: Optional[np.ndarray] = None,
                     stand_near: Optional[np.ndarray] = None) -> Optional[Candidate]:
    """One grasp candidate for the object at `pose` (4, 4), or None if none passes the checks.

    The grasp types of `grasp_plans` are tried in order, `tries` draws each (with probability
    cfg.other_type_rate the preferred type is left out, so a batch also holds other types for the
    quality filter to choose from).
    support_box (2, 3) world AABB: points that overhang it by 1 cm are reachable from below too.
    stand_near (2,) world xy (the motion's start): a stance on that side of the object is drawn
    when one exists within `tries` (else the first one found on the other side).
    A stance whose root stands within STANCE_CLEARANCE of the support box (the body would stand in
    a table or shelf unit) is taken only when no other is found."""
    R, t = pose[:3, :3].astype(np.float64), pose[:3, 3].astype(np.float64)
    fallback = blocked = None
    plans = grasp_plans(gobj)
    if len(plans) > 1 and rng.uniform() < cfg.other_type_rate:  # a batch's candidates are not all of one type
        plans = plans[1:]
    for kind, ids, prob in plans:
        for _ in range(tries):
            j = int(ids[rng.choice(len(ids), p=prob)])
            if kind == "wrap":
                r = _try_wrap(gobj, R, t, j, rng, frames, support_top, support_box)
            else:
                r = _try_oppose(kind, gobj, R, t, j, rng, frames, support_top, support_box)
            if r is None:
                continue
            kind_, i, Rw, tw, palm, a, closure = r
            if not (0.35 < tw[2] < 1.65):
                continue
            g = Rw @ _np(frames[kind_][0]["f"])  # finger direction
            # stance: the body stands behind the forearm (along -fingers), facing the hand
            hx = -(g[:2] + 0.6 * a[:2])
            if np.linalg.norm(hx) < 0.2:
                ang = rng.uniform(0, 2 * np.pi)
                hx = np.array([np.cos(ang), np.sin(ang)])
            hx /= np.linalg.norm(hx)
            facing = _rot2(rng.uniform(-0.35, 0.35)) @ -hx  # body faces toward the hand
            yaw = float(np.arctan2(facing[0], -facing[1]))  # Anny's rest facing is -y
            # right shoulder ~0.18 m to the body's right of the root; reach ~0.45-0.6 m horizontally
            right = np.array([-facing[1], facing[0]]) * -1.0  # body's right: facing rotated -90 deg
            root_xy = tw[:2] - facing * rng.uniform(0.35, 0.55) - right * 0.17
            c = Candidate(kind_, i, float(gobj.thickness[i]), Rw, tw, palm, a, root_xy, yaw, closure)
            if support_box is not None and np.all((root_xy > np.asarray(support_box)[0, :2] - STANCE_CLEARANCE)
                                                  & (root_xy < np.asarray(support_box)[1, :2] + STANCE_CLEARANCE)):
                blocked = blocked or c
                continue
            if stand_near is not None and (root_xy - t[:2]) @ (np.asarray(stand_near, np.float64)[:2] - t[:2]) <= 0:
                fallback = fallback or c
                continue
            return c
        if fallback is not None:
            return fallback
    return fallback or blocked


def _rot2(a):
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _yaw_rot(yaw: float) -> np.ndarray:
    """Rotation about +z taking Anny's rest facing -y to facing (sin yaw... ) as in sample_candidate."""
    c, s = np.cos(yaw), np.sin(yaw)
    # facing = R @ (0, -1) = (s, -c) -> R = [[c, -s], [s, c]]
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _posture(p: BodyParams, bone_w: torch.Tensor, prior) -> torch.Tensor:
    """(B,) the synthesizer's posture prior: weighted L2 on the body axis-angles, joint limits, the
    learned pose prior and an upright pelvis."""
    e = (bone_w[None, :, None] * p.body_pose.square()).flatten(1).sum(1) + 10.0 * body_limit_loss(p.body_pose)
    e = e + 0.001 * prior.nll(p.body_pose)
    Rg = rot6d_to_matrix(p.global_orient)
    return e + 5.0 * (1.0 - Rg[:, 2, 2])  # keep the pelvis roughly upright


def contact_push(hand: torch.Tensor, sd: torch.Tensor, seg_masks: torch.Tensor, geom: ObjectGeometry) -> torch.Tensor:
    """(B, 3) the net push of the object on the hand when each penetrating hand segment is a spring:
    sum_k depth_k n_k over the segments k (seg_masks (K, N) over the hand vertices (B, N, 3), their
    object signed distances sd (B, N)), depth_k the segment's deepest penetration and n_k the object's
    outward normal there (the SDF gradient, held constant). The physics test's contacts are such
    springs (one per bone hull, its force growing with the overlap), so a grasp whose push is not
    near zero shoves the object out of the hand at the first step: a balance of the normal forces,
    the first condition of force closure."""
    big = torch.ones_like(sd)
    mins = [torch.where(m[None], sd, big).min(1) for m in seg_masks]
    vals, idx = torch.stack([m.values for m in mins], 1), torch.stack([m.indices for m in mins], 1)  # (B, K)
    pts = torch.gather(hand, 1, idx[..., None].expand(-1, -1, 3)).detach().requires_grad_(True)
    with torch.enable_grad():
        g, = torch.autograd.grad(geom.query(pts).sum(), pts)
    n = torch.nn.functional.normalize(g, dim=-1)
    return (torch.relu(-vals)[..., None] * n).sum(1)


@torch.no_grad()
def grasp_closure_margin(bm: BodyModel, p: BodyParams, geom: ObjectGeometry, mu: float = 0.5,
                         reach: float = 0.002) -> torch.Tensor:
    """(B,) the force-closure margin (saga.grasp.closure.closure_margin, friction mu) of the right
    hand's contacts: each of its 16 segments (saga.grasp.parts.SEGMENTS) whose vertex nearest the
    object's surface lies within `reach` (the physics squeeze moves every finger hull 2 mm inwards),
    with the object's inward normal there. p: (B,) grasps; geom: the object at their placements.
    Of 48 built-in-object grasps none under 0.15 held the MuJoCo squeeze (0 of 18), 40% of those
    above did; on five YCB objects it did not separate them (docs/benchmarks/grasp_physics.md)."""
    parts = grasp_parts(p.right_hand.device)
    hand = bm(p, vertex_ids=parts.rhand).vertices
    seg_masks = torch.stack([parts.segment_of == k for k in range(len(SEGMENTS))]).to(hand.device)
    pts, gaps = C.segment_contacts(hand, geom.query(hand), seg_masks)
    return C.closure_margin(-C.fd_normals(geom.query, pts), (gaps < reach).float(), mu=mu)


# finger chains: joint indices into HAND_BONES["R"] (proximal first) and their segments in SEGMENTS
_CHAINS = ((0, 1, 2), (7, 8, 9), (10, 11, 12), (13, 14, 15), (16, 17, 18))


@torch.no_grad()
def close_until_contact(p: BodyParams, ev: Evaluator, geom: ObjectGeometry, part_w: torch.Tensor, parts,
                        cfg: Optional[SynthConfig] = None) -> BodyParams:
    """The fingers close until contact, joint by joint (the 'auto-grasp' of GraspIt!, Miller and
    Allen, IEEE RAM 2004), on the hand pose the gradient stages left:

    1. out of the object: every finger chain with a segment deeper than cfg.contact_depth_m in the
       object extends all its joints (inside their ranges) in steps of cfg.contact_step_rad until
       none is that deep (at most 30 steps), and keeps its least deep pose on the way;
    2. close: in steps of cfg.contact_step_rad each joint of the chains the grasp type uses
       (part_w (B, 16) > 0 for one of the chain's segments) flexes, proximal joints first, until
       the segment it carries touches (its nearest vertex within cfg.contact_gap_m of the surface)
       or a flexion step would put one of the segments it moves deeper than cfg.contact_depth_m
       (the step is undone) or the joint reaches its range (saga.body.priors);
    Joints move along their flexion axes only (the abduction and twist of the gradient stages stay).
    Every used segment then touches where the chain could reach the surface, without the
    penetration a gradient trade-off between contact and collision terms leaves; the physics
    squeeze (docs/physics.md) presses those contacts. -> new BodyParams (right_hand changed)."""
    from saga.body.priors import _hand_limit_table, hand_angles

    cfg = cfg or SynthConfig()
    if cfg.contact_steps <= 0:
        return p
    dev = p.right_hand.device
    tab = _hand_limit_table(str(dev))
    flex_ax, lo, hi = tab["R"][:, 0], tab["lo"][:, 0], tab["hi"][:, 0]  # (19, 3), (19,), (19,)
    seg = parts.segment_of.to(dev)
    B = p.batch_size
    nseg = len(SEGMENTS)
    onehot = torch.stack([seg == k for k in range(nseg)])  # (16, Nh)
    big = torch.tensor(1.0, device=dev)

    def seg_sd(hand):
        out, _ = ev(p.replace(right_hand=hand))
        sd = geom.query(out["hand"])  # (B, Nh)
        mins = torch.stack([torch.where(onehot[k][None], sd, big).min(1).values for k in range(nseg)], 1)
        return mins  # (B, 16) each segment's nearest vertex signed distance

    hand = p.right_hand.detach().clone()
    depth, gap, step = cfg.contact_depth_m, cfg.contact_gap_m, cfg.contact_step_rad
    used = torch.stack([part_w[:, [3 * c, 3 * c + 1, 3 * c + 2]].amax(1) > 0 for c in range(len(_CHAINS))], 1)  # (B, 5)
    # 1. out of the object: each chain deeper than `depth` extends all its joints (inside their
    #    ranges) step by step while it is; each chain keeps the pose of its least deep step (a finger
    #    can first sweep deeper, a chain whose back is in the object only goes deeper)
    mins = seg_sd(hand)
    best = torch.stack([mins[:, 3 * c:3 * c + 3].min(1).values for c in range(len(_CHAINS))], 1)  # (B, 5)
    best_hand = hand.clone()
    deep = best < -depth
    for _ in range(30):
        if not bool(deep.any()):
            break
        ang = hand_angles(hand)[..., 0]
        for c, js in enumerate(_CHAINS):
            for j in js:
                room = deep[:, c] & (ang[:, j] - step >= lo[j])
                hand[:, j] -= step * room[:, None].float() * flex_ax[j]
        mins = seg_sd(hand)
        for c, js in enumerate(_CHAINS):
            wc = mins[:, 3 * c:3 * c + 3].min(1).values
            better = deep[:, c] & (wc > best[:, c])
            best[:, c] = torch.where(better, wc, best[:, c])
            best_hand[:, list(js)] = torch.where(better[:, None, None], hand[:, list(js)], best_hand[:, list(js)])
            deep[:, c] &= wc < -depth
    hand = best_hand
    # 2. close, proximal joints first; a joint stops for good once it has stopped
    active = torch.zeros(B, len(_CHAINS), 3, dtype=torch.bool, device=dev)
    active[:] = used[:, :, None]
    for _ in range(cfg.contact_steps):
        if not bool(active.any()):
            break
        for k in range(3):
            mins = seg_sd(hand)
            for c, js in enumerate(_CHAINS):
                touch = mins[:, 3 * c + k] <= gap
                room = hand_angles(hand)[:, js[k], 0] + step <= hi[js[k]]
                active[:, c, k] &= ~touch & room
            trial = hand.clone()
            for c, js in enumerate(_CHAINS):
                trial[:, js[k]] += step * active[:, c, k, None].float() * flex_ax[js[k]]
            mins_t = seg_sd(trial)
            for c, js in enumerate(_CHAINS):
                ok = ~(mins_t[:, 3 * c + k:3 * c + 3] < -depth).any(1)
                take = active[:, c, k] & ok
                hand[:, js[k]] = torch.where(take[:, None], trial[:, js[k]], hand[:, js[k]])
                active[:, c, k] &= ok
    return p.replace(right_hand=hand)


def finish_pose(bm: BodyModel, p: BodyParams, geom: ObjectGeometry, cfg: Optional[SynthConfig] = None,
                ev: Optional[Evaluator] = None) -> BodyParams:
    """The synthesizer's last stage, for any grasp: the neck and head turn the face towards the
    object (an egocentric camera sees what is grasped) and the free (left) arm hangs, clear of the
    object, the support and the ground. Only the neck, head and left-arm bones move (a gradient
    mask), none of them on the path to the right hand, so the grasp itself is unchanged.

    p: (B,) grasps; geom: the object at its B placements (ObjectGeometry, world). ev: an Evaluator
    with a "body" vertex subset and the shape frozen (default: one for p's phenotypes).
    Returns new BodyParams (p when cfg.finish_steps is 0 or both weights are 0).
    """
    cfg = cfg or SynthConfig()
    mask = cfg.gaze_weight * _NECK_MASK + cfg.free_arm_weight * _LEFT_ARM_MASK
    if cfg.finish_steps <= 0 or not bool(mask.any()):
        return p
    dev = p.body_pose.device
    own = ev is None
    if own:
        parts = grasp_parts(dev)
        ev = Evaluator(bm, parts, {"body": parts.body})
        ev.freeze_shape(p.phenotype.detach())
    prior, bone_w = _body_prior(dev), _BONE_W.to(dev)
    head_j, eye_j = bm.joint_index("head"), [bm.joint_index(f"eye.{s}") for s in "LR"]
    shoulder_j, elbow_j = bm.joint_index("upperarm01.L"), bm.joint_index("lowerarm01.L")
    obj_centre = geom.points.mean(1)  # (B, 3)
    down = torch.tensor([0.0, 0.0, -1.0], device=dev)

    def e_finish(p):
        out, P = ev(p)
        arm = P[:, elbow_j, :3, 3] - P[:, shoulder_j, :3, 3]
        eye = 0.5 * (P[:, eye_j[0], :3, 3] + P[:, eye_j[1], :3, 3])
        e = (cfg.gaze_weight * L.gaze_loss(P[:, head_j, :3, 2], eye, obj_centre, cfg.gaze_cone_deg)  # head +z = face
             + cfg.free_arm_weight * L.cone_loss(arm, down.expand_as(arm), cfg.free_arm_cone_deg)
             + _posture(p, bone_w, prior))
        e = e + 300.0 * L.body_clearance_loss(geom.query(out["body"]), 0.01) + 1000.0 * L.below_ground_loss(out["body"])
        if geom.support_box is not None:
            e = e + 300.0 * L.support_collision_loss(out["body"], geom.support_box, margin=0.005)
        return e

    p = run_stage(p, ["body_pose"], cfg.finish_steps, cfg.finish_lr, e_finish, cfg.patience, 1e-4,
                  grad_masks={"body_pose": (mask > 0).float().to(dev)[None, :, None]})
    if own:
        ev.unfreeze()
    return p


def synthesize_batch(bm: BodyModel, gobj: GraspObject, poses: np.ndarray, support_boxes: Optional[np.ndarray],
                     phenotypes: np.ndarray, rng: np.random.Generator, cfg: Optional[SynthConfig] = None,
                     stand_near: Optional[np.ndarray] = None):
    """Synthesize one grasp per placement.

    poses (B, 4, 4) object -> world; support_boxes (B, 2, 3) world AABBs or None;
    phenotypes (B, 6); stand_near (2,) world xy: stances on that side first (see sample_candidate).
    Returns (BodyParams (B,), candidates: list[Candidate | None], info dict).
    Samples whose candidate is None, or whose wrist the IK could not bring within cfg.ik_reach_m /
    cfg.ik_reach_deg of its target (info['reached'] False), are still optimized but should be
    dropped by the caller (their `info['valid']` is False).
    """
    cfg = cfg or SynthConfig()
    dev = torch.device(cfg.device)
    B = len(poses)
    frames = _hand_frame(str(dev))
    parts = grasp_parts(dev)
    cands = []
    for b in range(B):
        top = None if support_boxes is None else float(support_boxes[b, 1, 2])
        box = None if support_boxes is None else support_boxes[b]
        cands.append(sample_candidate(gobj, poses[b], top, rng, cfg, frames, support_box=box, stand_near=stand_near))
    valid = torch.tensor([c is not None for c in cands], device=dev)
    geom = ObjectGeometry.from_object(gobj.points, gobj.normals, gobj.sdf, poses, support_boxes, device=dev)

    phen = torch.as_tensor(phenotypes, dtype=torch.float32, device=dev)
    init = BodyParams.zeros(B, device=dev).replace(phenotype=phen)
    h0 = bm.standing_height(phen)
    Rw_t = torch.eye(3, device=dev).repeat(B, 1, 1)
    tw_t = torch.zeros(B, 3, device=dev)
    hand0 = torch.zeros(B, 19, 3, device=dev)
    part_w = torch.zeros(B, len(SEGMENTS), device=dev)
    backoff = 0.02  # the IK stops short along -a, the closing stage brings the hand in
    a_t = torch.zeros(B, 3, device=dev)  # the approach directions (palm normals at the target)
    for b, c in enumerate(cands):
        if c is None:
            continue
        Ry = torch.as_tensor(_yaw_rot(c.yaw), dtype=torch.float32, device=dev)
        init.global_orient[b] = matrix_to_rot6d(Ry)
        init.transl[b] = torch.tensor([c.root_xy[0], c.root_xy[1], float(h0[b])], device=dev)
        Rw_t[b] = torch.as_tensor(c.wrist_R, dtype=torch.float32, device=dev)
        tw_t[b] = torch.as_tensor(c.wrist_t, dtype=torch.float32, device=dev)
        hand0[b] = hand_preshape(c.kind, c.closure, dev)
        tw_t[b] -= backoff * torch.as_tensor(c.approach, dtype=torch.float32, device=dev)
        part_w[b] = torch.tensor(_SEG_W[c.kind], device=dev)
        a_t[b] = torch.as_tensor(c.approach, dtype=torch.float32, device=dev)
    init.right_hand = hand_preshape("wrap", 0.0, dev).expand(B, 19, 3).clone()
    # a rough arm start: raise the right upper arm forward so Adam starts near the target
    wrist_j = bm.joint_index("wrist.R")
    prior = _body_prior(dev)
    bone_w = _BONE_W.to(dev)
    soles = parts.soles
    sole_sub = soles[torch.arange(0, soles.numel(), 3)]
    side = parts.sole_side[torch.arange(0, soles.numel(), 3)].to(dev)
    body_sub = parts.body
    hand_ids = parts.rhand
    ev = Evaluator(bm, parts, {"hand": hand_ids, "soles": sole_sub, "body": body_sub})
    ev.freeze_shape(phen)
    faces = parts.rhand_faces.to(dev)
    masks = torch.stack([(parts.segment_of.to(dev) == k) & parts.palmar.to(dev) for k in range(len(SEGMENTS))])
    palmar = parts.palmar.to(dev).float()
    seg_masks = torch.stack([parts.segment_of.to(dev) == k for k in range(len(SEGMENTS))])

    def posture(p):
        return _posture(p, bone_w, prior)

    def common(p, out, terms=None):
        sol = out["soles"]
        allv = torch.cat([out["body"], out["hand"]], 1)
        t = {"soles": 300.0 * sol[..., 2].abs().mean(1), "below": 1000.0 * L.below_ground_loss(allv)}
        # both feet carry weight: each foot's lowest sole vertex on the ground
        t["feet"] = sum(300.0 * sol[:, side == s, 2].min(1).values.abs() for s in (0, 1))
        com = out["body"].mean(1)
        t["com"] = 300.0 * L.com_support_loss(com[:, :2], sol[..., :2], radius=0.06)
        t["body_obj"] = 300.0 * L.body_clearance_loss(geom.query(out["body"]), 0.01)
        if geom.support_box is not None:
            t["support"] = 300.0 * L.support_collision_loss(allv, geom.support_box, margin=0.005)
        t["posture"] = posture(p)
        if terms is not None:
            terms.update(t)
        return sum(t.values())

    def wrist_err(poses_):
        W = poses_[:, wrist_j]
        return (W[:, :3, 3] - tw_t).norm(dim=-1), (W[:, :3, :3] - Rw_t).square().sum((1, 2))

    def e_ik(p, terms=None):
        out, P = ev(p)
        dp, dr = wrist_err(P)
        sd_hand = geom.query(out["hand"])
        t = {"common": common(p, out, terms), "wrist_pos": cfg.wrist_pos_weight * dp, "wrist_rot": cfg.wrist_rot_weight * dr,
             "hand_obj": 20.0 * L.hand_collision_loss(sd_hand, 0.003)}
        if terms is not None:
            terms.update(t)
        return sum(t.values())

    p = run_stage(init, ["transl", "global_orient", "body_pose"], cfg.ik_steps, cfg.ik_lr, e_ik, cfg.patience, 1e-4)
    with torch.no_grad():
        dp0, dr0 = wrist_err(ev(p)[1])
    # a wrist the body cannot bring to its target: the closing stage would drag the hand to whatever
    # it touches (the palm beside the part, not the planned grasp)
    angle0 = torch.rad2deg(2 * torch.asin((dr0 / 8).sqrt().clamp(max=1.0)))  # |R - R*|_F^2 = 8 sin^2(theta / 2)
    reached = (dp0 <= cfg.ik_reach_m) & (angle0 <= cfg.ik_reach_deg)
    valid = valid & reached
    anchor_body = p.body_pose.detach().clone()
    p.right_hand = hand0.clone()
    for b, c in enumerate(cands):
        if c is not None:
            tw_t[b] += backoff * torch.as_tensor(c.approach, dtype=torch.float32, device=dev)
    ik_terms: dict = {}
    with torch.no_grad():
        e_ik(p, ik_terms)
    with torch.no_grad():
        out, _ = ev(p)
        near = L.near_subset(geom.points, out["hand"].mean(1), 384)
    near_pts = L.gather_points(geom.points, near)
    hsub = torch.arange(0, hand_ids.numel(), 2, device=dev)

    def e_close(p):
        out, P = ev(p)
        hand = out["hand"]
        sd = geom.query(hand)
        nrm = L.vertex_normals(hand, faces).detach()
        d = P[:, wrist_j, :3, 3] - tw_t
        along = (d * a_t).sum(-1)
        perp = (d - along[:, None] * a_t).norm(dim=-1)
        dr = (P[:, wrist_j, :3, :3] - Rw_t).square().sum((1, 2))
        e = common(p, out) + cfg.close_wrist_weight * (perp + torch.relu(along.abs() - cfg.close_slide_m))
        e = e + cfg.close_wrist_rot_weight * dr
        e = e + 2.0 * (p.body_pose - anchor_body).square().flatten(1).sum(1)
        e = e + 3000.0 * L.part_contact_loss(sd + SQUEEZE, masks, part_w)
        e = e + cfg.part_gap_weight * L.part_gap_loss(sd + SQUEEZE, masks, part_w)
        e = e + 300.0 * L.attraction_loss(sd, palmar[None], radius=0.02)
        e = e + cfg.close_collision_weight * (L.hand_collision_loss(sd, 0.0005) + L.object_point_collision_loss(
            near_pts, hand[:, hsub], nrm[:, hsub], 0.0005) / 3.0)
        e = e + cfg.hand_limit_weight * hand_limit_loss(p.right_hand)
        if cfg.balance_weight > 0:
            e = e + cfg.balance_weight * contact_push(hand, sd, seg_masks, geom).norm(dim=-1)
        return e

    p = run_stage(p, ["right_hand", "body_pose", "transl", "global_orient"], cfg.close_steps, cfg.close_lr, e_close,
                  cfg.patience, 1e-4)
    p = close_until_contact(p, ev, geom, part_w, parts, cfg)
    # the gradient stage's limit term is soft (up to 0.02 rad over a range in a can wrap): project
    p = p.replace(right_hand=clamp_hand(p.right_hand.detach()))
    p = finish_pose(bm, p, geom, cfg, ev=ev)
    ev.unfreeze()
    with torch.no_grad():
        out, P = ev(p)
        dp, dr = wrist_err(P)
    return p, cands, {"valid": valid, "reached": reached, "wrist_err": dp, "geom": geom, "ik_terms": ik_terms}
