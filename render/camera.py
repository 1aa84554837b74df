"""OpenCV pinhole cameras <-> Mitsuba perspective sensors, and pixel-centre rays.

OpenCV camera frame: x right, y down, z forward. Mitsuba's camera frame: z forward,
y up, x left, so camera-to-world differs by a rotation of pi about z
(diag(-1, -1, 1)). Mitsuba's principal point offset is in film fractions and, in
that x-left / y-up frame, carries the opposite sign of OpenCV's (cx - W/2, cy - H/2).
"""
from __future__ import annotations

import numpy as np

# OpenCV camera axes -> Mitsuba camera axes (both right-handed, forward = +z).
CV_TO_MITSUBA = np.diag([-1.0, -1.0, 1.0, 1.0])


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(4, 4) OpenCV world_to_cam for a camera at `eye` looking at `target` (z up in the world)."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: view direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # image down
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = -R @ eye
    return M


def intrinsics_from_fov(width: int, height: int, fov_x_deg: float) -> np.ndarray:
    """(3, 3) K with square pixels and a centred principal point."""
    f = width / (2.0 * np.tan(np.radians(fov_x_deg) / 2.0))
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def scale_intrinsics(K: np.ndarray, from_wh: tuple[int, int], to_wh: tuple[int, int]) -> np.ndarray:
    """K for the same camera at another image size (pixel-corner convention: (0, 0) is the top-left corner)."""
    sx, sy = to_wh[0] / from_wh[0], to_wh[1] / from_wh[1]
    S = np.diag([sx, sy, 1.0])
    return S @ np.asarray(K, dtype=np.float64)


def mitsuba_sensor_params(K: np.ndarray, width: int, height: int) -> dict:
    """Mitsuba perspective-sensor fields (x_fov in degrees, principal point offsets) reproducing K.

    Mitsuba has a single focal length; fy is taken equal to fx (a ValueError if they differ by >0.5%).
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if abs(fx - fy) > 5e-3 * fx:
        raise ValueError(f"camera intrinsics have fx={fx:.3f} != fy={fy:.3f}; Mitsuba sensors need square pixels")
    if abs(K[0, 1]) > 1e-9:
        raise ValueError("camera intrinsics have a skew term; Mitsuba sensors cannot represent it")
    return {
        "fov": float(np.degrees(2.0 * np.arctan(width / (2.0 * fx)))),
        "fov_axis": "x",
        "principal_point_offset_x": float((width / 2.0 - cx) / width),
        "principal_point_offset_y": float((height / 2.0 - cy) / height),
    }


def mitsuba_to_world(world_to_cam: np.ndarray) -> np.ndarray:
    """(4, 4) Mitsuba sensor to_world from an OpenCV world_to_cam."""
    return np.linalg.inv(np.asarray(world_to_cam, dtype=np.float64)) @ CV_TO_MITSUBA


def camera_rays(K: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions (H*W, 3) in OpenCV camera space through pixel centres (u + 0.5, v + 0.5),
    row-major, and their cosine with the optical axis (H*W,)."""
    Ki = np.linalg.inv(np.asarray(K, np.float64))
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    u, v = u.ravel(), v.ravel()
    # elementwise (no BLAS call: its threads crawl on a loaded 2-core machine)
    d = np.stack([Ki[r, 0] * u + Ki[r, 1] * v + Ki[r, 2] for r in range(3)], axis=1)
    norm = np.sqrt((d * d).sum(1))
    return d / norm[:, None], d[:, 2] / norm


def rotate(d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(N, 3) directions times R^T, elementwise."""
    return d[:, 0:1] * R[:, 0] + d[:, 1:2] * R[:, 1] + d[:, 2:3] * R[:, 2]


def pixel_rays(K: np.ndarray, world_to_cam: np.ndarray, width: int, height: int, cam_rays=None):
    """Rays through pixel centres (u + 0.5, v + 0.5), row-major.

    Returns origin (3,), unit directions (H*W, 3) in world space and, per ray, the
    cosine between ray and optical axis (H*W,) so that planar depth = distance * cos.
    cam_rays: camera_rays(K, width, height), if already computed.
    """
    d_cam, cos = cam_rays if cam_rays is not None else camera_rays(K, width, height)
    cam_to_world = np.linalg.inv(np.asarray(world_to_cam, np.float64))
    return cam_to_world[:3, 3].copy(), rotate(d_cam, cam_to_world[:3, :3]), cos
