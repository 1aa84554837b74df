"""Camera models (OpenCV pinhole, equidistant fisheye) <-> Mitsuba sensors, projection and pixel-centre rays.

OpenCV camera frame: x right, y down, z forward. Mitsuba's camera frame: z forward,
y up, x left, so camera-to-world differs by a rotation of pi about z
(diag(-1, -1, 1)). Mitsuba's principal point offset is in film fractions and, in
that x-left / y-up frame, carries the opposite sign of OpenCV's (cx - W/2, cy - H/2).

Lens models (`Lens`), both with the intrinsics K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels,
(0, 0) the top-left image corner, a camera point (x, y, z) at angle theta = atan2(sqrt(x^2 + y^2), z)
from the optical axis:

- pinhole: u = fx x / z + cx, v = fy y / z + cy;
- fisheye (equidistant, r = f theta; OpenCV's cv2.fisheye model with D = 0, Kannala-Brandt with
  zero coefficients): u = fx theta x / r + cx, v = fy theta y / r + cy, r = sqrt(x^2 + y^2). Only
  rays up to `max_angle_deg` (< 90) from the axis are imaged: the image circle. A pixel whose centre
  lies outside it has no ray (no label, black in the RGB).

`project` (point -> pixel) and `camera_rays` (pixel centre -> ray) are each other's inverse for
both, and are what the renderer, the label passes, keypoints and COCO use.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

LENS_MODELS = ("pinhole", "fisheye")


@dataclass(frozen=True)
class Lens:
    """A camera's lens model beside its K: `pinhole`, or `fisheye` (equidistant, r = f theta) imaging
    rays up to max_angle_deg from the optical axis (a fisheye's half field of view)."""
    model: str = "pinhole"
    max_angle_deg: Optional[float] = None  # fisheye only: the image circle's half angle, 0 < a < 90

    def __post_init__(self):
        if self.model not in LENS_MODELS:
            raise ValueError(f"lens model {self.model!r}: expected one of {', '.join(LENS_MODELS)}")
        if self.model == "fisheye":
            if self.max_angle_deg is None or not 0.0 < float(self.max_angle_deg) < 90.0:
                raise ValueError(f"fisheye lens max_angle_deg {self.max_angle_deg}: must be in (0, 90) "
                                 f"(a field of view under 180 deg)")
        elif self.max_angle_deg is not None:
            raise ValueError("a pinhole lens has no max_angle_deg")

    @property
    def fisheye(self) -> bool:
        return self.model == "fisheye"

    @property
    def max_angle(self) -> float:
        """Half field of view in radians (fisheye), pi / 2 for a pinhole (anything in front)."""
        return float(np.radians(self.max_angle_deg)) if self.fisheye else 0.5 * np.pi

    def to_json(self) -> dict:
        """The record written to annotations.json (`cameras.<name>.lens`)."""
        if not self.fisheye:
            return {"model": "pinhole"}
        return {"model": "fisheye", "projection": "equidistant: r = f * theta (OpenCV cv2.fisheye with D = 0)",
                "max_angle_deg": float(self.max_angle_deg), "opencv_fisheye_D": [0.0, 0.0, 0.0, 0.0]}

    @staticmethod
    def from_json(d: Optional[dict]) -> "Lens":
        """The Lens of an annotations.json camera record (none: pinhole, as written before lenses)."""
        if not d or d.get("model", "pinhole") == "pinhole":
            return PINHOLE
        return Lens("fisheye", float(d["max_angle_deg"]))


PINHOLE = Lens()


def fisheye_lens(fov_deg: float) -> Lens:
    """An equidistant fisheye imaging a field of view of fov_deg (its image circle's full angle)."""
    return Lens("fisheye", 0.5 * float(fov_deg))


def fisheye_intrinsics(width: int, height: int, fov_deg: float) -> np.ndarray:
    """(3, 3) K of an equidistant fisheye whose image circle (fov_deg across) spans the image width:
    f = (width / 2) / (fov / 2), square pixels, the principal point at the image centre."""
    f = (width / 2.0) / np.radians(0.5 * float(fov_deg))
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def project(K: np.ndarray, lens: Optional[Lens], points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera points (N, 3) (OpenCV frame) -> (pixels (N, 2) (u, v), planar depth z (N,)).

    Pinhole: the perspective division (z near 0 clamped); fisheye: equidistant, defined for every
    direction (use `in_view` to tell which points the image shows)."""
    K = np.asarray(K, np.float64)
    pc = np.asarray(points_cam, np.float64)
    z = pc[:, 2]
    if lens is None or not lens.fisheye:
        xy = pc[:, :2] / np.where(np.abs(z) < 1e-9, 1e-9, z)[:, None]
    else:
        r = np.sqrt(pc[:, 0] ** 2 + pc[:, 1] ** 2)
        theta = np.arctan2(r, z)
        on_axis = r < 1e-12  # theta / r -> 1 / z
        xy = pc[:, :2] * np.where(on_axis, 1.0 / np.maximum(z, 1e-12), theta / np.where(on_axis, 1.0, r))[:, None]
    uv = np.stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]], 1)
    return uv, z


def unproject(K: np.ndarray, lens: Optional[Lens], uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) (continuous, (0, 0) the top-left corner) -> (unit directions (N, 3) in the OpenCV
    camera frame, valid (N,) bool). Invalid: a fisheye pixel outside the image circle (its direction
    is then the optical axis)."""
    K = np.asarray(K, np.float64)
    uv = np.asarray(uv, np.float64)
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    if lens is None or not lens.fisheye:
        d = np.stack([x, y, np.ones_like(x)], 1)
        return d / np.sqrt((d * d).sum(1))[:, None], np.ones(len(x), bool)
    theta = np.sqrt(x * x + y * y)
    valid = theta <= lens.max_angle
    s = np.where(theta > 1e-12, np.sin(theta) / np.maximum(theta, 1e-300), 1.0)
    d = np.stack([x * s, y * s, np.cos(theta)], 1)
    d[~valid] = (0.0, 0.0, 1.0)
    return d, valid


def in_view(uv: np.ndarray, z: np.ndarray, K: np.ndarray, lens: Optional[Lens], width: int, height: int,
            points_cam: Optional[np.ndarray] = None) -> np.ndarray:
    """(N,) bool: points projected to uv (N, 2) with planar depth z (N,) land on a pixel of the
    width x height image that has a ray (inside the image; a fisheye's: the pixel centre inside the
    image circle), and are in front of the camera (pinhole: z > 0; fisheye: within its max angle)."""
    uv = np.asarray(uv, np.float64)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    if lens is None or not lens.fisheye:
        return ok & (np.asarray(z) > 0)
    ok &= np.asarray(z) > 0  # max angle < 90 deg: nothing behind the image plane is imaged
    i = np.nonzero(ok)[0]
    centres = np.floor(uv[i]) + 0.5
    ok[i] = unproject(K, lens, centres)[1]
    return ok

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


def camera_rays(K: np.ndarray, width: int, height: int, lens: Optional[Lens] = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions (H*W, 3) in OpenCV camera space through pixel centres (u + 0.5, v + 0.5),
    row-major, and their cosine with the optical axis (H*W,). A fisheye pixel without a ray (its
    centre outside the image circle) has cosine 0 (and the optical axis as direction)."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    u, v = u.ravel(), v.ravel()
    if lens is not None and lens.fisheye:
        d, valid = unproject(K, lens, np.stack([u, v], 1))
        return d, np.where(valid, d[:, 2], 0.0)
    Ki = np.linalg.inv(np.asarray(K, np.float64))
    # elementwise (no BLAS call: its threads crawl on a loaded 2-core machine)
    d = np.stack([Ki[r, 0] * u + Ki[r, 1] * v + Ki[r, 2] for r in range(3)], axis=1)
    norm = np.sqrt((d * d).sum(1))
    return d / norm[:, None], d[:, 2] / norm


def rotate(d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(N, 3) directions times R^T, elementwise."""
    return d[:, 0:1] * R[:, 0] + d[:, 1:2] * R[:, 1] + d[:, 2:3] * R[:, 2]


def pixel_rays(K: np.ndarray, world_to_cam: np.ndarray, width: int, height: int, cam_rays=None,
               lens: Optional[Lens] = None):
    """Rays through pixel centres (u + 0.5, v + 0.5), row-major.

    Returns origin (3,), unit directions (H*W, 3) in world space and, per ray, the
    cosine between ray and optical axis (H*W,) so that planar depth = distance * cos
    (0: a fisheye pixel without a ray). cam_rays: camera_rays(K, width, height, lens), if already computed.
    """
    d_cam, cos = cam_rays if cam_rays is not None else camera_rays(K, width, height, lens)
    cam_to_world = np.linalg.inv(np.asarray(world_to_cam, np.float64))
    return cam_to_world[:3, 3].copy(), rotate(d_cam, cam_to_world[:3, :3]), cos
