"""The built-in procedural object library (`--objects builtin`).

Every shape is made here from trimesh primitives, surfaces of revolution and
manifold3d booleans, in metres, z up, resting on z = 0 (the loader re-centres
them like any file). Sizes follow the real YCB/GRAB objects they stand in for.
Ids and colours are stable: datasets and caches key on them.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import trimesh

_SECTIONS = 48  # angular resolution of revolved shapes


def _revolve(profile: list[tuple[float, float]]) -> trimesh.Trimesh:
    """Solid of revolution about z of a closed (radius, z) profile that starts and ends on the axis."""
    return trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=_SECTIONS)


def _union(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.boolean.union(list(meshes), engine="manifold")


def _box(extents, center=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))


def _cyl(radius, height, center=(0.0, 0.0, 0.0), axis="z", sections=_SECTIONS) -> trimesh.Trimesh:
    T = trimesh.transformations.translation_matrix(center)
    if axis == "x":
        T = T @ trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])
    elif axis == "y":
        T = T @ trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])
    return trimesh.creation.cylinder(radius=radius, height=height, sections=sections, transform=T)


def _hollow_profile(outer: list[tuple[float, float]], wall: float, floor: float) -> list[tuple[float, float]]:
    """Closed profile of a thin-walled vessel: up the outer wall, down the inner one.

    outer: (r, z) points from the bottom rim (r > 0, z = 0) up to the lip; the
    inner wall is the outer one shrunk by `wall`, stopping at the floor height.
    """
    pts = [(0.0, 0.0)] + list(outer)
    inner = [(max(r - wall, 1e-3), z) for r, z in reversed(outer) if z >= floor]
    inner.append((max(outer[0][0] - wall, 1e-3), floor))
    return pts + inner + [(0.0, floor)]


def cereal_box() -> trimesh.Trimesh:
    return _box((0.19, 0.07, 0.28), (0, 0, 0.14))


def sugar_box() -> trimesh.Trimesh:
    return _box((0.09, 0.04, 0.175), (0, 0, 0.0875))


def soup_can() -> trimesh.Trimesh:
    # rolled rims top and bottom, like a tomato soup can (r 3.3 cm, 10 cm tall)
    r, h = 0.033, 0.101
    return _revolve([(0, 0), (r - 0.002, 0), (r, 0.003), (r, h - 0.003), (r - 0.002, h), (0, h)])


def bottle() -> trimesh.Trimesh:
    # a 0.5 l water bottle: body, shoulder, neck and cap
    return _revolve([
        (0, 0), (0.030, 0), (0.033, 0.006), (0.033, 0.150), (0.028, 0.175), (0.016, 0.195),
        (0.013, 0.205), (0.015, 0.205), (0.015, 0.225), (0, 0.225),
    ])


def mug() -> trimesh.Trimesh:
    r, h = 0.040, 0.095
    body = _revolve(_hollow_profile([(r - 0.002, 0.0), (r, 0.004), (r, h)], wall=0.004, floor=0.008))
    # handle: half a torus in the xz plane, its ends buried in the wall
    handle = trimesh.creation.torus(0.030, 0.006, major_sections=48, minor_sections=16)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([r + 0.002, 0, h / 2])
    handle = trimesh.boolean.difference([handle, _cyl(r - 0.002, h, (0, 0, h / 2))], engine="manifold")
    return _union(body, handle)


def wineglass() -> trimesh.Trimesh:
    foot, stem_r = 0.035, 0.004
    bowl = [(0.012, 0.090), (0.030, 0.100), (0.040, 0.125), (0.042, 0.150), (0.040, 0.175), (0.036, 0.200)]
    wall = 0.002
    outer = [(0, 0), (foot, 0), (foot, 0.003), (0.010, 0.008), (stem_r, 0.015), (stem_r, 0.085)] + bowl
    inner = [(r - wall, z) for r, z in reversed(bowl[1:])] + [(0.008, 0.097), (0, 0.097)]
    return _revolve(outer + inner)


def bowl() -> trimesh.Trimesh:
    outer = [(0.040, 0.0), (0.045, 0.006), (0.070, 0.025), (0.078, 0.045), (0.080, 0.055)]
    return _revolve(_hollow_profile(outer, wall=0.004, floor=0.005))


def plate() -> trimesh.Trimesh:
    # foot ring, flat well and a raised rim (r 13 cm)
    return _revolve([
        (0, 0.002), (0.055, 0.002), (0.058, 0.0), (0.062, 0.0), (0.065, 0.004), (0.110, 0.010),
        (0.130, 0.022), (0.130, 0.025), (0.108, 0.014), (0.062, 0.008), (0, 0.008),
    ])


def frying_pan() -> trimesh.Trimesh:
    r = 0.12
    pan = _revolve(_hollow_profile([(0.10, 0.0), (0.115, 0.025), (r, 0.045)], wall=0.004, floor=0.005))
    handle = _box((0.20, 0.028, 0.014), (r + 0.095, 0, 0.032))
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.radians(-8), [0, 1, 0], point=[r, 0, 0.032]))
    return _union(pan, handle)


def tennis_ball() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=3, radius=0.033).apply_translation([0, 0, 0.033])


def drill() -> trimesh.Trimesh:
    # power drill: horizontal motor body along +x, pistol grip, battery pack (an L)
    motor = _cyl(0.030, 0.17, (0.02, 0, 0.20), axis="x")
    chuck = _cyl(0.014, 0.05, (0.13, 0, 0.20), axis="x", sections=24)
    grip = _box((0.045, 0.040, 0.13), (-0.01, 0, 0.12))
    grip.apply_transform(trimesh.transformations.rotation_matrix(np.radians(12), [0, 1, 0], point=[-0.01, 0, 0.12]))
    battery = _box((0.11, 0.075, 0.055), (0.0, 0, 0.0275))
    return _union(motor, chuck, grip, battery)


def banana(n_rings: int = 40, n_sides: int = 20) -> trimesh.Trimesh:
    """A tapered tube swept along a 100° arc (r 11 cm), closed to a point at each end."""
    arc_r, arc = 0.11, np.radians(100)
    s = np.linspace(0.0, 1.0, n_rings)
    theta = -arc / 2 + arc * s
    centres = np.stack([arc_r * np.sin(theta), np.zeros_like(s), arc_r * (1 - np.cos(theta))], axis=1)
    normals = np.stack([-np.sin(theta), np.zeros_like(s), np.cos(theta)], axis=1)
    binormal = np.array([0.0, 1.0, 0.0])
    radius = 0.018 * np.sin(np.pi * s) ** 0.5  # 0 at the tips
    phi = np.linspace(0, 2 * np.pi, n_sides, endpoint=False)
    rings = centres[1:-1, None, :] + radius[1:-1, None, None] * (
        np.cos(phi)[None, :, None] * normals[1:-1, None, :] + np.sin(phi)[None, :, None] * binormal
    )
    verts = np.concatenate([centres[:1], rings.reshape(-1, 3), centres[-1:]])
    faces = []
    R = n_rings - 2
    ring = lambda i, j: 1 + i * n_sides + (j % n_sides)
    for j in range(n_sides):
        faces.append([0, ring(0, j + 1), ring(0, j)])
        faces.append([len(verts) - 1, ring(R - 1, j), ring(R - 1, j + 1)])
        for i in range(R - 1):
            faces.append([ring(i, j), ring(i, j + 1), ring(i + 1, j + 1)])
            faces.append([ring(i, j), ring(i + 1, j + 1), ring(i + 1, j)])
    m = trimesh.Trimesh(verts, np.asarray(faces), process=True)
    trimesh.repair.fix_normals(m)
    return m.apply_translation([0, 0, -m.bounds[0, 2]])


def hammer() -> trimesh.Trimesh:
    handle = _cyl(0.014, 0.30, (0, 0, 0.15), sections=24)
    head = _cyl(0.016, 0.13, (0.01, 0, 0.30), axis="x", sections=24)
    claw = _box((0.06, 0.022, 0.018), (-0.075, 0, 0.305))
    return _union(handle, head, claw)


def marker() -> trimesh.Trimesh:
    # large marker with its cap (YCB 040), lying on its side
    m = _revolve([(0, 0), (0.009, 0), (0.009, 0.11), (0.010, 0.112), (0.010, 0.125), (0.006, 0.128), (0, 0.128)])
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return m.apply_translation(-m.bounds[0])


# id -> (builder, linear RGB colour). Order and ids are part of the data format: append only.
BUILTIN: dict[str, tuple[Callable[[], trimesh.Trimesh], tuple[float, float, float]]] = {
    "cereal_box": (cereal_box, (0.70, 0.12, 0.05)),
    "sugar_box": (sugar_box, (0.85, 0.75, 0.15)),
    "soup_can": (soup_can, (0.60, 0.05, 0.04)),
    "bottle": (bottle, (0.25, 0.45, 0.75)),
    "mug": (mug, (0.80, 0.80, 0.78)),
    "wineglass": (wineglass, (0.75, 0.85, 0.90)),
    "bowl": (bowl, (0.55, 0.20, 0.10)),
    "plate": (plate, (0.90, 0.90, 0.88)),
    "frying_pan": (frying_pan, (0.08, 0.08, 0.09)),
    "tennis_ball": (tennis_ball, (0.55, 0.85, 0.10)),
    "drill": (drill, (0.05, 0.30, 0.55)),
    "banana": (banana, (0.85, 0.70, 0.10)),
    "hammer": (hammer, (0.35, 0.22, 0.12)),
    "marker": (marker, (0.10, 0.10, 0.12)),
}


def make_builtin(object_id: str) -> trimesh.Trimesh:
    """The mesh of one built-in object (metres, z up, resting on z = 0)."""
    try:
        builder = BUILTIN[object_id][0]
    except KeyError:
        raise KeyError(f"no built-in object {object_id!r} (have {sorted(BUILTIN)})") from None
    return builder()
