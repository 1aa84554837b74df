"""Vertex sets and the 143-marker layout the grasp losses need, derived from Anny once.

Uses `saga.body.markers` (marker set 'grasp143', named vertex sets) when that module is
present; otherwise derives equivalent sets here from Anny's skinning weights and the
rest-pose geometry (documented per field). Everything is computed in the rest pose
with the default phenotype, so the ids are the same for every body shape.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import torch

from saga.body.model import HAND_BONES, BodyModel, BodyParams

FINGERS = ("thumb", "index", "middle", "ring", "pinky")
PARTS = FINGERS + ("palm",)
# hand segments: the three phalanges of each finger (thumb first, proximal first), then the palm
SEGMENTS = tuple(f"{f}{k}" for f in FINGERS for k in (1, 2, 3)) + ("palm",)


@dataclass
class GraspParts:
    rhand: torch.Tensor  # (Nh,) right-hand vertex ids (dominant bone: wrist.R, metacarpals, fingers)
    rhand_faces: torch.Tensor  # (Fh, 3) triangles over positions in `rhand`
    part_of: torch.Tensor  # (Nh,) index into PARTS (-1: back of the hand / wrist)
    segment_of: torch.Tensor  # (Nh,) index into SEGMENTS (-1: back of the hand / wrist)
    palmar: torch.Tensor  # (Nh,) bool: on the gripping side (palm, finger pads, thumb pad)
    tips: torch.Tensor  # (5,) fingertip vertex ids (thumb..pinky)
    palm_centre: int  # vertex id at the centre of the palm
    feet: torch.Tensor  # (Nf,) foot + toe vertex ids, both feet
    soles: torch.Tensor  # (Ns,) sole vertex ids (lowest 1.2 cm of each foot at rest)
    sole_side: torch.Tensor  # (Ns,) 0 left, 1 right
    body: torch.Tensor  # (Nb,) body vertices other than the right hand (collision, centre of mass)
    markers: torch.Tensor  # (143,) marker vertex ids
    marker_groups: tuple  # (143,) 'body' | 'face' | 'hand' | 'finger' | 'palm'
    marker_is_rhand: torch.Tensor  # (143,) bool
    palm_normal: np.ndarray  # (3,) rest-pose right palm normal (world, rest frame)

    def to(self, device) -> "GraspParts":
        kw = {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in self.__dict__.items()}
        return GraspParts(**kw)


def _fps(points: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Farthest point sampling: (N, 3) -> (k,) indices."""
    rng = np.random.default_rng(seed)
    idx = [int(rng.integers(len(points)))]
    d = np.linalg.norm(points - points[idx[0]], axis=1)
    for _ in range(k - 1):
        i = int(d.argmax())
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return np.array(idx)


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


@functools.lru_cache(maxsize=4)
def _parts_cpu() -> GraspParts:
    bm = BodyModel("cpu")
    lab = bm.bone_labels
    with torch.no_grad():
        out = bm(BodyParams.zeros(1), full=True)
    V = out.vertices[0].numpy().astype(np.float64)
    J = out.joints[0].numpy()
    faces = bm.faces.numpy()
    N = _vertex_normals(V, faces)
    dom = bm.skin_weights.argmax(1).numpy()
    bone = lambda n: lab.index(n)  # noqa: E731
    j = lambda n: J[bone(n)]  # noqa: E731

    hand_bones = [bone(n) for n in HAND_BONES["R"]] + [bone("wrist.R")]
    rh = np.nonzero(np.isin(dom, hand_bones))[0]
    pos = -np.ones(len(V), dtype=np.int64)
    pos[rh] = np.arange(len(rh))
    fmask = np.all(pos[faces] >= 0, axis=1)
    rh_faces = pos[faces[fmask]]

    n_palm = np.cross(j("finger2-1.R") - j("finger5-1.R"), j("finger3-1.R") - j("wrist.R"))
    n_palm /= np.linalg.norm(n_palm)  # points out of the palm (+x, down in the A-pose)
    part = -np.ones(len(rh), dtype=np.int64)
    for fi, f in enumerate(range(1, 6)):
        ids = [bone(f"finger{f}-{k}.R") for k in (1, 2, 3)]
        part[np.isin(dom[rh], ids)] = fi
    mc = [bone(f"metacarpal{k}.R") for k in (1, 2, 3, 4)]
    part[np.isin(dom[rh], mc)] = 5
    seg = -np.ones(len(rh), dtype=np.int64)
    for fi, f in enumerate(range(1, 6)):
        for k in (1, 2, 3):
            seg[dom[rh] == bone(f"finger{f}-{k}.R")] = 3 * fi + k - 1
    seg[part == 5] = 15
    palmar = N[rh] @ n_palm > 0.35
    # thumb pad faces the index finger rather than the palm normal
    thumb = part == 0
    to_index = j("finger2-2.R")[None] - V[rh]
    to_index /= np.linalg.norm(to_index, axis=1, keepdims=True)
    palmar[thumb] = np.sum(N[rh][thumb] * to_index[thumb], axis=1) > 0.2
    palmar &= part >= 0
    tips = []
    for f in range(1, 6):
        ids = np.nonzero(dom == bone(f"finger{f}-3.R"))[0]
        tips.append(int(ids[np.argmax(np.linalg.norm(V[ids] - j(f"finger{f}-3.R"), axis=1))]))
    palm_ids = rh[(part == 5) & palmar]
    centre = V[palm_ids].mean(0)
    palm_centre = int(palm_ids[np.argmin(np.linalg.norm(V[palm_ids] - centre, axis=1))])

    foot_bones = [i for i, n in enumerate(lab) if n.startswith(("foot.", "toe"))]
    feet = np.nonzero(np.isin(dom, foot_bones))[0]
    soles, side = [], []
    for s, tag in enumerate(("L", "R")):
        ids = [i for i, n in enumerate(lab) if n.startswith(("foot.", "toe")) and n.endswith(tag)]
        fv = np.nonzero(np.isin(dom, ids))[0]
        sv = fv[V[fv, 2] < V[fv, 2].min() + 0.012]
        soles.append(sv)
        side.append(np.full(len(sv), s))
    soles, side = np.concatenate(soles), np.concatenate(side)

    not_rh = np.setdiff1d(np.arange(len(V)), rh)
    body = not_rh[_fps(V[not_rh], 1500, seed=1)]

    markers, groups = _markers()
    return GraspParts(
        rhand=torch.from_numpy(rh), rhand_faces=torch.from_numpy(rh_faces), part_of=torch.from_numpy(part),
        segment_of=torch.from_numpy(seg),
        palmar=torch.from_numpy(palmar), tips=torch.tensor(tips), palm_centre=palm_centre,
        feet=torch.from_numpy(feet), soles=torch.from_numpy(soles), sole_side=torch.from_numpy(side),
        body=torch.from_numpy(body), markers=torch.from_numpy(markers), marker_groups=tuple(groups),
        marker_is_rhand=torch.from_numpy(np.isin(markers, rh)), palm_normal=n_palm,
    )


def _markers() -> tuple[np.ndarray, list[str]]:
    """The 143 grasp markers ('grasp143', saga.body.markers) and their groups."""
    from saga.body.markers import load_marker_set

    ms = load_marker_set("grasp143")
    return np.asarray(ms.vertex_ids, dtype=np.int64), list(ms.groups)


def grasp_parts(device="cpu") -> GraspParts:
    return _parts_cpu().to(device)


def hand_edge_stretch(bm: BodyModel, right_hand: torch.Tensor) -> torch.Tensor:
    """Worst stretch of the right hand's mesh: max over its edges of |l / l_rest - 1|, with l the
    edge length under the pose and l_rest under the rest pose (default body shape, the rest of the
    body at rest). right_hand (B, 19, 3) -> (B,). Torn or stretched skin in a close-up reads high."""
    parts = grasp_parts(right_hand.device)
    f = parts.rhand_faces
    e = torch.cat([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])  # (E, 2) positions in rhand
    B = right_hand.shape[0]
    with torch.no_grad():
        v = bm(BodyParams.zeros(B, device=right_hand.device).replace(right_hand=right_hand),
               vertex_ids=parts.rhand).vertices
        v0 = bm(BodyParams.zeros(1, device=right_hand.device), vertex_ids=parts.rhand).vertices
    length = (v[:, e[:, 0]] - v[:, e[:, 1]]).norm(dim=-1)
    rest = (v0[:, e[:, 0]] - v0[:, e[:, 1]]).norm(dim=-1).clamp(min=1e-6)
    return (length / rest - 1.0).abs().max(1).values
