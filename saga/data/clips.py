"""2-second training windows from retargeted clips (paper appendix, "Dataset Processing").

Windows: 30 fps, `WINDOW` = 61 frames (2 s plus the end frame), stride configurable; a clip
shorter than a window is padded by repeating its first frame (the paper's rule for GRAB).

Canonical frame (per window, as MOJO / SAGA): origin at the first frame's pelvis (Anny's
root joint) projected on the ground; x = the horizontal component of the left-to-right
shoulder direction (Anny 'upperarm01.L' -> 'upperarm01.R' heads) in the first frame;
z up; y = z cross x, the body's forward. Anny's own rest frame has the body facing -y
with its left on +x, so a rest-pose body lands in the canonical frame turned by 180 deg
about z (canonical = Rz(pi) * Anny rest): facing +y, right on +x.

Root trajectory (T, 4) = (x, y, cos g, sin g) of the pelvis in the canonical frame,
g the heading: the angle about z of the horizontal left-to-right hip direction
('upperleg01.L' -> 'upperleg01.R'), relative to the canonical x axis.

Foot contacts (T, 4) in the order `FOOT_POINTS` (left heel, left toe, right heel, right
toe): a point is in contact when its lowest vertex is within `CONTACT_HEIGHT` of the
ground and its centroid moves slower than `CONTACT_SPEED` (central differences).

Mirroring (augmentation): x -> -x in the canonical frame with left/right swapped
(markers by `MarkerSet.mirror_index`, joints by bone name, contacts by side, heading
g -> -g, body pose by conjugating each bone's rotation with the reflection).

Split: by clip, never by window: a clip is 'val' when the first 8 hex digits of the
SHA-1 of its id, as a fraction of 2^32, fall below `val_fraction`.
"""
from __future__ import annotations

import hashlib
from typing import Optional

import numpy as np
import torch

from saga.body.model import BODY_BONES, HAND_BONES, BodyModel
from saga.body.rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rot6d, rot6d_to_matrix

FPS = 30.0
WINDOW = 61
CONTACT_HEIGHT = 0.05  # m above the ground, lowest vertex of the heel / toe set
CONTACT_SPEED = 0.25  # m/s, centroid speed of the set
FOOT_POINTS = ("left_heel", "left_toe", "right_heel", "right_toe")
MIRROR = np.diag([-1.0, 1.0, 1.0])


# --- split ---------------------------------------------------------------------------
def split_of(clip_id: str, val_fraction: float = 0.1) -> str:
    """Deterministic 'train' / 'val' assignment of a clip id (stable across machines and runs)."""
    h = int(hashlib.sha1(clip_id.encode("utf-8")).hexdigest()[:8], 16) / 2**32
    return "val" if h < val_fraction else "train"


# --- contacts --------------------------------------------------------------------------
def speeds(points: np.ndarray, fps: float) -> np.ndarray:
    """(T, P, D) -> (T, P) speed by central differences (one-sided at the ends)."""
    T = points.shape[0]
    if T < 2:
        return np.zeros(points.shape[:2])
    d = np.diff(points, axis=0) * fps
    v = np.zeros(points.shape)
    v[1:-1] = 0.5 * (d[1:] + d[:-1])
    v[0], v[-1] = d[0], d[-1]
    return np.linalg.norm(v, axis=-1)


def contact_labels(lowest_z: np.ndarray, centroids: np.ndarray, fps: float = FPS,
                   height: float = CONTACT_HEIGHT, speed: float = CONTACT_SPEED) -> np.ndarray:
    """lowest_z (T, P) and centroids (T, P, 3) of the foot sets -> (T, P) bool contact."""
    return (lowest_z <= height) & (speeds(centroids, fps) <= speed)


def foot_sets_from_vertices(verts: np.ndarray, owner: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """verts (T, F, 3) of the concatenated foot sets, owner (F,) set index -> (lowest z (T, 4), centroid (T, 4, 3))."""
    z = np.stack([verts[:, owner == k, 2].min(1) for k in range(4)], 1)
    c = np.stack([verts[:, owner == k].mean(1) for k in range(4)], 1)
    return z, c


# --- canonical frame ---------------------------------------------------------------------
def canonical_transform(pelvis0: np.ndarray, lshoulder0: np.ndarray, rshoulder0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First-frame pelvis and shoulders (3,) -> (R (3, 3) columns = canonical axes in world, origin (3,)).

    A world point p has canonical coordinates R^T (p - origin).
    """
    x = rshoulder0 - lshoulder0
    x = np.array([x[0], x[1], 0.0])
    n = np.linalg.norm(x)
    if n < 1e-6:
        raise ValueError("shoulders are vertically aligned: no horizontal left-to-right direction")
    x /= n
    z = np.array([0.0, 0.0, 1.0])
    y = np.cross(z, x)
    R = np.stack([x, y, z], 1)
    origin = np.array([pelvis0[0], pelvis0[1], 0.0])
    return R, origin


def to_canonical(p: np.ndarray, R: np.ndarray, origin: np.ndarray) -> np.ndarray:
    return (p - origin) @ R


def heading(lhip: np.ndarray, rhip: np.ndarray) -> np.ndarray:
    """(T, 3) hip heads (canonical frame) -> (T,) heading angle g of the left-to-right hip direction."""
    d = rhip - lhip
    return np.arctan2(d[:, 1], d[:, 0])


def root_trajectory(pelvis: np.ndarray, lhip: np.ndarray, rhip: np.ndarray) -> np.ndarray:
    """Canonical-frame (T, 3) positions -> (T, 4) (x, y, cos g, sin g)."""
    g = heading(lhip, rhip)
    return np.stack([pelvis[:, 0], pelvis[:, 1], np.cos(g), np.sin(g)], 1)


# --- mirroring -----------------------------------------------------------------------------
def name_mirror_index(names) -> np.ndarray:
    """Index of each name's left/right twin ('.L' <-> '.R' suffixes, 'L'/'R' prefixes); itself if none."""
    names = list(names)
    pos = {n: i for i, n in enumerate(names)}
    out = np.arange(len(names))
    for i, n in enumerate(names):
        for a, b in ((".L", ".R"), (".R", ".L")):
            if n.endswith(a) and n[: -len(a)] + b in pos:
                out[i] = pos[n[: -len(a)] + b]
        if out[i] == i and n[:1] in ("L", "R") and len(n) > 1:
            twin = ("R" if n[0] == "L" else "L") + n[1:]
            if twin in pos:
                out[i] = pos[twin]
    return out


class PoseMirror:
    """Reflects default-rig BodyParams through the canonical x = 0 plane.

    A bone's local rotation D (in its reference frame U) is the world-aligned rotation
    U D U^T; reflected, that is M U D U^T M, and in the twin bone's frame U':
    D' = S D S^T with S = U'^T M U. Exact when the rig is left/right symmetric
    (checked by the tests: mirrored params give mirrored joints).
    """

    def __init__(self, bm: BodyModel):
        labels = bm.bone_labels
        mi = name_mirror_index(labels)
        with torch.no_grad():
            P = bm.rest_bones(bm.blend_coeffs(torch.full((1, 6), 0.5, device=bm.device)))[0, :, :3, :3]
        U = bm.anny.reference_bone_orientations
        U = P if U is None else U.to(P.device)
        M = torch.tensor(MIRROR, dtype=U.dtype, device=U.device)
        S = U[torch.as_tensor(mi, device=U.device)].transpose(-1, -2) @ M @ U  # S for the twin, from bone j
        self.joint_mirror = mi
        self.M = M

        def group(idx):
            idx = idx.cpu().numpy()
            twin_bone = mi[idx]
            # position in the group of each bone's twin
            where = {b: k for k, b in enumerate(idx)}
            perm = np.array([where[b] for b in twin_bone])
            return torch.as_tensor(perm), S[torch.as_tensor(idx, device=S.device)]

        self.body_perm, self.body_S = group(bm.body_idx)
        self.lhand_S = S[bm.lhand_idx]
        self.rhand_S = S[bm.rhand_idx]
        l, r = bm.lhand_idx.cpu().numpy(), bm.rhand_idx.cpu().numpy()
        assert (mi[l] == r).all(), "hand bones are not left/right twins in order"

    @staticmethod
    def _conj(aa: torch.Tensor, S: torch.Tensor) -> torch.Tensor:
        D = axis_angle_to_matrix(aa)
        return matrix_to_axis_angle(S @ D @ S.transpose(-1, -2))

    def body_pose(self, aa: torch.Tensor) -> torch.Tensor:
        """(..., 35, 3) -> mirrored (..., 35, 3): bone j's mirror goes to its twin's slot."""
        m = self._conj(aa, self.body_S)
        out = torch.empty_like(m)
        out[..., self.body_perm, :] = m
        return out

    def hands(self, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mirrored (left, right) hand poses: the old right hand, reflected, becomes the left one."""
        return self._conj(right, self.rhand_S), self._conj(left, self.lhand_S)

    def global_orient(self, rot6d: torch.Tensor) -> torch.Tensor:
        R = rot6d_to_matrix(rot6d)
        return matrix_to_rot6d(self.M @ R @ self.M)

    def transl(self, t: torch.Tensor) -> torch.Tensor:
        return t * torch.tensor([-1.0, 1.0, 1.0], dtype=t.dtype, device=t.device)


def mirror_window(w: dict, marker_mirror: np.ndarray, joint_mirror: np.ndarray,
                  pose_mirror: Optional[PoseMirror] = None) -> dict:
    """Left/right mirror of one window dict (canonical frame) as stored in the shards (leading dims kept)."""
    out = dict(w)
    flip = np.array([-1.0, 1.0, 1.0], dtype=np.float32)
    out["markers"] = (w["markers"] * flip)[..., marker_mirror, :].astype(w["markers"].dtype)
    out["joints"] = (w["joints"] * flip.astype(w["joints"].dtype))[..., joint_mirror, :]
    out["foot_contact"] = w["foot_contact"][..., [2, 3, 0, 1]]
    rt = w["root_traj"].copy()
    # the new L->R hip direction is minus the reflected old one: (dx, dy) -> (dx, -dy), so g -> -g
    rt[..., 0] *= -1
    rt[..., 3] *= -1
    out["root_traj"] = rt
    if pose_mirror is not None and "body_pose" in w:
        bp = torch.as_tensor(np.asarray(w["body_pose"], dtype=np.float32))
        out["body_pose"] = pose_mirror.body_pose(bp).numpy().astype(w["body_pose"].dtype)
        if "global_orient" in w:
            out["global_orient"] = pose_mirror.global_orient(torch.as_tensor(w["global_orient"])).numpy()
        if "transl" in w:
            out["transl"] = w["transl"] * flip
        if "left_hand" in w and "right_hand" in w:
            lh, rh = pose_mirror.hands(torch.as_tensor(np.asarray(w["left_hand"], np.float32)),
                                       torch.as_tensor(np.asarray(w["right_hand"], np.float32)))
            out["left_hand"] = lh.numpy().astype(w["left_hand"].dtype)
            out["right_hand"] = rh.numpy().astype(w["right_hand"].dtype)
    return out


# --- windows ---------------------------------------------------------------------------------
def window_starts(num_frames: int, window: int = WINDOW, stride: int = 15) -> list[int]:
    """Start frames of the windows of a clip; a clip shorter than a window gives one (padded) window."""
    if num_frames <= window:
        return [0]
    starts = list(range(0, num_frames - window + 1, stride))
    if starts[-1] != num_frames - window:  # keep the clip's end too
        starts.append(num_frames - window)
    return starts


def pad_frames(a: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """(T, ...) with T < window -> (window, ...) by repeating the first frame at the start."""
    T = a.shape[0]
    if T >= window:
        return a
    return np.concatenate([np.repeat(a[:1], window - T, 0), a], 0)


def make_windows(frames: dict, joint_names, fps: float = FPS, window: int = WINDOW, stride: int = 15) -> dict:
    """Per-clip world arrays -> stacked canonical windows.

    frames: 'markers' (T, 79, 3), 'joints' (T, 104, 3), 'foot_lowest_z' (T, 4), 'foot_centroid' (T, 4, 3),
            'transl' (T, 3), 'global_orient' (T, 6), 'body_pose' (T, 35, 3), 'left_hand'/'right_hand' (T, 19, 3)
    -> dict of (N, window, ...) arrays plus 'start' (N,), 'padded' (N,), 'transform' (N, 4, 4) world -> canonical.
    """
    names = list(joint_names)
    ip, il, ir = 0, names.index("upperarm01.L"), names.index("upperarm01.R")
    hl, hr = names.index("upperleg01.L"), names.index("upperleg01.R")
    T = frames["joints"].shape[0]
    contact = contact_labels(frames["foot_lowest_z"], frames["foot_centroid"], fps)
    out: dict[str, list] = {k: [] for k in ("markers", "joints", "foot_contact", "root_traj", "transl",
                                            "global_orient", "body_pose", "left_hand", "right_hand", "start",
                                            "padded", "transform")}
    for s in window_starts(T, window, stride):
        sl = slice(s, s + window)
        f = {k: pad_frames(np.asarray(v[sl]), window) for k, v in frames.items()}
        c = pad_frames(contact[sl], window)
        J = f["joints"]
        R, o = canonical_transform(J[0, ip], J[0, il], J[0, ir])
        Jc = to_canonical(J, R, o)
        out["markers"].append(to_canonical(f["markers"], R, o).astype(np.float32))
        out["joints"].append(Jc.astype(np.float16))
        out["foot_contact"].append(c.astype(np.uint8))
        out["root_traj"].append(root_trajectory(Jc[:, ip], Jc[:, hl], Jc[:, hr]).astype(np.float32))
        out["transl"].append(to_canonical(f["transl"], R, o).astype(np.float32))
        Rg = rot6d_to_matrix(torch.as_tensor(f["global_orient"], dtype=torch.float64)).numpy()
        out["global_orient"].append(matrix_to_rot6d(torch.as_tensor(R.T @ Rg)).numpy().astype(np.float32))
        out["body_pose"].append(f["body_pose"].astype(np.float32))
        out["left_hand"].append(f["left_hand"].astype(np.float16))
        out["right_hand"].append(f["right_hand"].astype(np.float16))
        out["start"].append(s)
        out["padded"].append(T < window)
        X = np.eye(4)
        X[:3, :3], X[:3, 3] = R.T, -R.T @ o
        out["transform"].append(X.astype(np.float32))
    return {k: np.stack(v) for k, v in out.items()}
