"""Cameras for the animated scene, OpenCV convention (x right, y down, z forward).

world_to_cam maps world points p to camera points R p + t with rows of R = the
camera's (right, down, forward) axes in world coordinates. Pixels: u = fx x/z + cx,
v = fy y/z + cy, (0, 0) the top-left image corner (see scenes/scene.py); the egocentric camera may
instead be an equidistant fisheye (render.camera: u = fx theta x/r + cx, ...).
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from scenes.scene import Camera

# Horizontal FOV (deg), default resolution, near clip and mount of the first-person presets.
# HoloLens 2 PV camera ~64.7 deg at 16:9; Project Aria RGB ~110 deg (a fisheye, here a pinhole unless
# lens="fisheye": then an equidistant fisheye of FISHEYE_FOV_DEG, render.camera).
# ahead: the camera centre sits this far (m) in front of the eyes' midpoint along the face
# direction, as a head-worn device does. At the eyes it would be inside the head (Anny: 0.8-1.7 cm
# under the skin) and see the inside of the head and neck; 5 cm ahead it is 2.2-2.7 cm clear of
# the face in every pose (the head is rigid), so the near clip can be short and nothing is culled.
FIRST_PERSON_PRESETS = {
    "hololens2": {"fov_x_deg": 66.0, "width": 1280, "height": 720, "near": 0.01, "ahead": 0.05},
    "aria": {"fov_x_deg": 110.0, "width": 1024, "height": 1024, "near": 0.01, "ahead": 0.05},
}

LENSES = ("pinhole", "fisheye")
# Field of view (deg) of the egocentric fisheye, across its image circle: the ~150 deg of head-worn
# devices' wide cameras (Project Aria's SLAM cameras, Quest tracking cameras)
FISHEYE_FOV_DEG = 150.0


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("zero-length direction (camera forward/up parallel or degenerate)")
    return v / n


def intrinsics(width: int, height: int, fov_x_deg: float) -> np.ndarray:
    """(3, 3) K with square pixels and the principal point at the image centre."""
    fx = width / (2.0 * np.tan(np.radians(fov_x_deg) / 2.0))
    return np.array([[fx, 0.0, width / 2.0], [0.0, fx, height / 2.0], [0.0, 0.0, 1.0]])


def world_to_cam_from_axes(eye: np.ndarray, forward: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(..., 4, 4) OpenCV extrinsics from camera position, forward and (approximate) up, each (..., 3).

    up is re-orthogonalised against forward; image "down" is -up.
    """
    eye, forward, up = (np.asarray(a, dtype=np.float64) for a in (eye, forward, up))
    z = _normalize(forward)
    x = _normalize(np.cross(z, up))  # right = forward x up (z-up world, looking +y: right = +x)
    y = np.cross(z, x)  # down
    R = np.stack([x, y, z], axis=-2)
    M = np.zeros(eye.shape[:-1] + (4, 4))
    M[..., :3, :3] = R
    M[..., :3, 3] = -np.einsum("...ij,...j->...i", R, eye)
    M[..., 3, 3] = 1.0
    return M


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) world_to_cam (OpenCV) of a camera at eye (3,) looking at target (3,); batched (..., 3) works too."""
    eye = np.asarray(eye, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    up = np.broadcast_to(np.asarray(up, dtype=np.float64), eye.shape)
    return world_to_cam_from_axes(eye, target - eye, up)


def head_frame_from_eyes(eye_left: np.ndarray, eye_right: np.ndarray, head_up: np.ndarray):
    """(position, forward, up), each (T, 3), from the eyes' positions and a head up vector.

    position = midpoint of the eyes; forward = (left - right) x up (for a z-up body that
    looks along -y with its left eye at +x this is -y).
    """
    eye_left, eye_right, head_up = (np.asarray(a, dtype=np.float64) for a in (eye_left, eye_right, head_up))
    lateral = _normalize(eye_left - eye_right)
    forward = _normalize(np.cross(lateral, head_up))
    up = np.cross(forward, lateral)
    return 0.5 * (eye_left + eye_right), forward, up


def anny_head_frames(bone_poses: np.ndarray, bone_labels: list[str]):
    """(position, forward, up), each (T, 3), from Anny bone world poses (T, J, 4, 4).

    Measured on Anny's rest pose: the 'head' bone's local +y is up and local +z is
    the face direction; 'eye.L'/'eye.R' translations are the eyeball centres.
    """
    P = np.asarray(bone_poses, dtype=np.float64)
    head = P[:, bone_labels.index("head")]
    mid = 0.5 * (P[:, bone_labels.index("eye.L"), :3, 3] + P[:, bone_labels.index("eye.R"), :3, 3])
    return mid, _normalize(head[:, :3, 2]), _normalize(head[:, :3, 1])


def first_person_camera(head_positions: np.ndarray, head_forward: np.ndarray, head_up: np.ndarray,
                        preset: str = "hololens2", width: Optional[int] = None, height: Optional[int] = None,
                        name: Optional[str] = None, fov_x_deg: Optional[float] = None, pitch_deg: float = 0.0,
                        ahead: Optional[float] = None, lens: str = "pinhole") -> Camera:
    """Egocentric camera of a head-worn device.

    head_positions (T, 3): the eyes' midpoint; head_forward, head_up (T, 3): the face direction and
    the head's up. The camera centre is `ahead` m (default: the preset's) in front of the eyes along
    head_forward; its axis is pitched `pitch_deg` below head_forward (devices look below the gaze to
    see the hands).

    lens: "pinhole" (fov_x_deg default: the preset's) or "fisheye": an equidistant fisheye
    (render.camera) whose image circle, fov_x_deg across (default FISHEYE_FOV_DEG), spans the image
    width; pixels outside the circle (the corners, and top and bottom of a landscape image) see nothing.
    """
    if lens not in LENSES:
        raise ValueError(f"unknown lens {lens!r} (have {', '.join(LENSES)})")
    if preset not in FIRST_PERSON_PRESETS:
        raise ValueError(f"unknown first-person preset {preset!r} (have {sorted(FIRST_PERSON_PRESETS)})")
    p = FIRST_PERSON_PRESETS[preset]
    w = int(width or p["width"])
    h = int(height or p["height"])
    fwd = _normalize(np.atleast_2d(np.asarray(head_forward, np.float64)))
    pos = np.atleast_2d(np.asarray(head_positions, np.float64)) + float(p["ahead"] if ahead is None else ahead) * fwd
    up = np.atleast_2d(np.asarray(head_up, np.float64))
    a = np.radians(float(pitch_deg))
    if a:  # rotate (forward, up) about the head's right axis; up first made orthogonal to forward
        up = _normalize(up - (up * fwd).sum(-1, keepdims=True) * fwd)
        fwd, up = fwd * np.cos(a) - up * np.sin(a), up * np.cos(a) + fwd * np.sin(a)
    E = world_to_cam_from_axes(pos, fwd, up)
    if lens == "fisheye":
        from render.camera import fisheye_intrinsics, fisheye_lens

        fov = float(fov_x_deg or FISHEYE_FOV_DEG)
        return Camera(name=name or f"first_person_{preset}", width=w, height=h, K=fisheye_intrinsics(w, h, fov),
                      world_to_cam=E, near=p["near"], far=100.0, lens=fisheye_lens(fov))
    return Camera(name=name or f"first_person_{preset}", width=w, height=h,
                  K=intrinsics(w, h, fov_x_deg or p["fov_x_deg"]), world_to_cam=E, near=p["near"], far=100.0)


def _target_points(targets: np.ndarray) -> tuple[np.ndarray, int]:
    """targets (T, N, 3) points per frame, (N, 3) points or a (2, 3) box -> all points (M, 3), T (or 1)."""
    t = np.asarray(targets, dtype=np.float64)
    if t.ndim == 3:
        return t.reshape(-1, 3), t.shape[0]
    if t.ndim == 2 and t.shape[1] == 3:
        return t, 1
    raise ValueError(f"targets must be (T, N, 3), (N, 3) or a (2, 3) box, got shape {t.shape}")


def third_person_camera(rng: np.random.Generator, targets: np.ndarray, width: int = 640, height: int = 480,
                        orbit: bool = False, num_frames: Optional[int] = None,
                        fov_x_deg: float | tuple[float, float] = 50.0,
                        elevation_deg: tuple[float, float] = (10.0, 35.0),
                        azimuth_deg: tuple[float, float] = (0.0, 360.0), orbit_deg: float = 360.0,
                        margin: float = 1.1, name: str = "third_person",
                        distance_scale: float | tuple[float, float] = 1.0,
                        eye_height: Optional[tuple[float, float]] = None) -> Camera:
    """A viewpoint that keeps all targets in frame over the whole sequence.

    targets: (T, N, 3) points (e.g. body vertices and object corners per frame), or
    (N, 3) / a (2, 3) bounding box for a static set. The camera looks at the centre
    of the points' bounding sphere from azimuth ~ U(azimuth_deg), elevation ~ U(elevation_deg),
    at the distance where that sphere (times margin) fits the narrower FOV. orbit:
    the azimuth sweeps orbit_deg over the sequence at constant distance and elevation.

    Ranges (a (lo, hi) pair is drawn uniformly after the azimuth and elevation, in this order; a
    number is used as it is): fov_x_deg, the horizontal field of view; distance_scale, a factor
    (>= 1 keeps the sphere in frame) on that distance. eye_height (lo, hi): the elevation is changed
    so that the camera centre stays that many metres above z = 0 (still looking at the centre, at the
    same distance, so the targets stay in frame).
    """
    pts, T = _target_points(targets)
    T = num_frames or T
    lo, hi = pts.min(0), pts.max(0)
    centre = 0.5 * (lo + hi)
    radius = max(float(np.linalg.norm(pts - centre, axis=1).max()), 0.05) * margin
    az0 = np.radians(rng.uniform(*azimuth_deg))
    el = np.radians(rng.uniform(*elevation_deg))
    fov_x_deg = float(rng.uniform(*fov_x_deg)) if isinstance(fov_x_deg, (tuple, list)) else float(fov_x_deg)
    scale = float(rng.uniform(*distance_scale)) if isinstance(distance_scale, (tuple, list)) else float(distance_scale)
    K = intrinsics(width, height, fov_x_deg)
    fov_y = 2 * np.arctan(height / (2 * K[1, 1]))
    half = 0.5 * min(np.radians(fov_x_deg), fov_y)
    dist = radius / np.sin(half) * scale
    if eye_height is not None:
        z = np.clip(centre[2] + dist * np.sin(el), *eye_height)
        el = float(np.arcsin(np.clip((z - centre[2]) / dist, -1.0, 1.0)))
    az = az0 + (np.radians(orbit_deg) * np.arange(T) / T if orbit else np.zeros(T))  # / T: a 360 deg orbit loops
    eye = centre + dist * np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full(T, np.sin(el))], 1)
    E = look_at(eye, np.broadcast_to(centre, eye.shape))
    return Camera(name=name, width=width, height=height, K=K, world_to_cam=E,
                  near=max(0.01, 0.5 * (dist - radius)), far=100.0)
