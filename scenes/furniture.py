"""Procedural furniture supports: a table, kitchen counter, stool, low cabinet or shelf unit under the object.

Every piece is a list of watertight trimesh boxes and cylinders (not unioned), grouped into material
roles: "top" (the surface the object stands on), "body" (carcass, doors, side panels, boards), "legs"
(legs, apron, plinth) and "handles". It is built in its own frame and turned by a multiple of 90 deg,
so it stays parallel to the world axes (and to the walls of the varied style's rooms), with its front
edge, the one nearest the body's start position, facing the start.

Its collision geometry is its world axis-aligned bounding box, `Support.world_mesh().bounds`: that
box is what GraspPose-Opt, GraspMotion-Opt, the bootstrap synthesizer and `synth eval`'s "body into
the support" keep the body out of. It is conservative: the body never goes under a tabletop or
between a stool's legs.

Placement (furniture_support): the object keeps the position sample_placement drew; the furniture
is built around it, its top `top_z` (exactly), its front edge 3-10 cm in front of the object's
footprint (a flat object, a plate or a lid, overhangs the front edge by a quarter of its smallest
side instead, so its rim can be pinched from below), the object at a drawn place along that edge at
least 5 cm from the sides, the depth at least the object's plus 5 cm behind it. A stool is centred
under the object. The kind is drawn among those whose height range holds top_z (KIND_TOPS), weighed by
KIND_WEIGHTS; the shelf unit takes any height. Every draw comes from the generator passed in (sample_placement passes one
derived from the drawn object pose, so the paper's placement draws are unchanged).
"""
from __future__ import annotations

from typing import Optional, Sequence

import numpy as np
import trimesh

FURNITURE_KINDS = ("table", "counter", "stool", "cabinet", "shelf")
# top heights (m) each kind is drawn for (a shelf unit: any)
KIND_TOPS = {"table": (0.55, 0.85), "counter": (0.80, 1.00), "stool": (0.40, 0.80), "cabinet": (0.40, 1.20),
             "shelf": (0.0, np.inf)}
# (width along the front edge, depth) ranges in m, grown to hold the object where it is larger
KIND_SIZES = {"table": ((0.60, 1.20), (0.50, 0.80)), "counter": ((0.60, 1.50), (0.55, 0.65)),
              "stool": ((0.30, 0.40), (0.30, 0.40)), "cabinet": ((0.60, 1.40), (0.35, 0.50)),
              "shelf": ((0.60, 1.00), (0.28, 0.42))}
# how often each plausible kind is drawn (relative): tables and counters are where things stand most
KIND_WEIGHTS = {"table": 3.0, "counter": 3.0, "stool": 1.0, "cabinet": 2.0, "shelf": 1.5}
STOOL_MAX_FOOTPRINT = 0.45  # m: objects wider than this never stand on a stool
EDGE_GAP = (0.03, 0.10)  # m from the object's footprint to the front edge
SIDE_MARGIN = 0.05  # m from the object's footprint to the side and back edges, at least
FLAT_OVERHANG = 0.25  # a flat object overhangs the front edge by this fraction of its smallest side
ROLES = ("top", "body", "legs", "handles")


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _cyl(x, y, z0, z1, r, sections=20) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=r, height=z1 - z0, sections=sections,
                                     transform=trimesh.transformations.translation_matrix([x, y, (z0 + z1) / 2]))


def plausible_kinds(top_z: float, footprint: float, flat: bool = False,
                    kinds: Sequence[str] = FURNITURE_KINDS) -> list[str]:
    """The kinds whose top-height range holds top_z (the shelf unit always), in FURNITURE_KINDS order.
    footprint: the object's larger horizontal side (m); stools only under small, non-flat objects."""
    out = [k for k in kinds if KIND_TOPS[k][0] <= top_z <= KIND_TOPS[k][1]
           and not (k == "stool" and (flat or footprint > STOOL_MAX_FOOTPRINT))]
    if not out:  # the shelf unit, or where furniture_kinds excludes it the first kind the height allows
        out = ["shelf"] if "shelf" in kinds else \
            [next((k for k in kinds if KIND_TOPS[k][0] <= top_z <= KIND_TOPS[k][1]), kinds[0])]
    return out


# ----------------------------------------------------------------------------------- the pieces
# Each builder: (rng, W, D, H) -> (parts [(role, mesh)], dims). Frame: x along the front edge,
# the front edge at y = -D/2, the back at +D/2, the floor at z = 0, the top surface at z = H.
def _table(rng, W, D, H):
    t = float(rng.uniform(0.025, 0.04))
    round_legs = bool(rng.uniform() < 0.4)
    s = float(rng.uniform(0.04, 0.07))  # leg side (square) or diameter (round)
    inset = float(rng.uniform(0.02, 0.06))
    parts = [("top", _box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H)))]
    cx, cy = W / 2 - inset - s / 2, D / 2 - inset - s / 2
    for sx in (-1, 1):
        for sy in (-1, 1):
            x, y = sx * cx, sy * cy
            if round_legs:
                parts.append(("legs", _cyl(x, y, 0.0, H - t, s / 2)))
            else:
                parts.append(("legs", _box((x - s / 2, y - s / 2, 0), (x + s / 2, y + s / 2, H - t))))
    apron = min(float(rng.uniform(0.06, 0.10)), 0.3 * (H - t))
    a = 0.02  # apron board thickness, between the legs, set back 1 cm from the legs' outer faces
    ox, oy = cx + s / 2 - 0.01, cy + s / 2 - 0.01
    parts += [("legs", _box((-cx, -oy, H - t - apron), (cx, -oy + a, H - t))),
              ("legs", _box((-cx, oy - a, H - t - apron), (cx, oy, H - t))),
              ("legs", _box((-ox, -cy, H - t - apron), (-ox + a, cy, H - t))),
              ("legs", _box((ox - a, -cy, H - t - apron), (ox, cy, H - t)))]
    return parts, {"top_thickness_m": t, "legs": "round" if round_legs else "square", "leg_size_m": s}


def _doors(rng, x0, x1, y_front, z0, z1, handle_z: str):
    """Door panels 18 mm thick in front of y_front between x0..x1 and z0..z1 (3 mm gaps), with bar
    handles 25 mm proud of them (near the top edge, or centred for handle_z='mid')."""
    n = max(1, int(round((x1 - x0) / float(rng.uniform(0.4, 0.6)))))
    w = (x1 - x0) / n
    parts = []
    hl = min(0.16, 0.6 * w)
    for i in range(n):
        a, b = x0 + i * w + 0.0015, x0 + (i + 1) * w - 0.0015
        parts.append(("body", _box((a, y_front - 0.018, z0 + 0.0015), (b, y_front, z1 - 0.0015))))
        hz = z1 - 0.06 if handle_z == "top" else 0.5 * (z0 + z1)
        if z1 - z0 < 0.15:
            hz = 0.5 * (z0 + z1)
        mid = 0.5 * (a + b)
        parts.append(("handles", _box((mid - hl / 2, y_front - 0.043, hz - 0.006), (mid + hl / 2, y_front - 0.018, hz + 0.006))))
    return parts, n


def _counter(rng, W, D, H):
    t = float(rng.uniform(0.03, 0.045))
    over = 0.05  # worktop front overhang over the carcass (doors and handles fit under it)
    plinth, recess = float(rng.uniform(0.08, 0.12)), 0.05
    yc = -D / 2 + over  # carcass front (the doors' back)
    parts = [("top", _box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H))),
             ("body", _box((-W / 2 + 0.005, yc, plinth), (W / 2 - 0.005, D / 2, H - t))),
             ("legs", _box((-W / 2 + 0.01, yc + recess, 0.0), (W / 2 - 0.01, D / 2, plinth)))]
    drawer = bool(H - t - plinth > 0.55 and rng.uniform() < 0.5)
    z_top = H - t - 0.005
    if drawer:
        d, _ = _doors(rng, -W / 2 + 0.005, W / 2 - 0.005, yc, z_top - 0.15, z_top, "mid")
        parts += d
        z_top -= 0.15
    d, n = _doors(rng, -W / 2 + 0.005, W / 2 - 0.005, yc, plinth, z_top, "top")
    return parts + d, {"top_thickness_m": t, "doors": n, "drawers": drawer, "plinth_m": plinth}


def _stool(rng, W, D, H):
    t = float(rng.uniform(0.03, 0.05))
    r_leg = float(rng.uniform(0.012, 0.02))
    n_legs = int(rng.choice([3, 4]))
    round_seat = bool(rng.uniform() < 0.6)
    R = min(W, D) / 2
    parts = [("top", _cyl(0, 0, H - t, H, R, sections=40) if round_seat else
              _box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H)))]
    ring = (R if round_seat else min(W, D) / 2) - 0.03 - r_leg
    ang = np.arange(n_legs) * 2 * np.pi / n_legs + (np.pi / 4 if n_legs == 4 else np.pi / 2)
    foot = ring + float(rng.uniform(0.0, 0.025))  # splayed feet: the bottom of each leg further out
    for a in ang:
        top = np.array([ring * np.cos(a), ring * np.sin(a), H - t])
        sin_tilt = (foot - ring) / float(np.hypot(foot - ring, H - t))
        bottom = np.array([foot * np.cos(a), foot * np.sin(a), r_leg * sin_tilt])  # the tilted end cap touches z = 0
        parts.append(("legs", trimesh.creation.cylinder(radius=r_leg, segment=np.stack([bottom, top]), sections=12)))
    rail_z = 0.3 * (H - t)
    if H > 0.5:  # a footrest ring of bars between the legs
        rr = ring + (foot - ring) * (1 - rail_z / (H - t))
        pts = [np.array([rr * np.cos(a), rr * np.sin(a), rail_z]) for a in ang]
        for i in range(n_legs):
            parts.append(("legs", trimesh.creation.cylinder(radius=0.008, segment=np.stack([pts[i], pts[(i + 1) % n_legs]]),
                                                            sections=8)))
    return parts, {"seat": "round" if round_seat else "square", "seat_thickness_m": t, "legs": n_legs}


def _cabinet(rng, W, D, H):
    t = float(rng.uniform(0.02, 0.03))
    over = 0.045  # top overhang over the carcass front: doors and handles fit under it
    legs = bool(rng.uniform() < 0.5)
    base = float(rng.uniform(0.08, 0.15)) if legs else float(rng.uniform(0.04, 0.08))
    base = min(base, 0.3 * H)
    yc = -D / 2 + over
    parts = [("top", _box((-W / 2, -D / 2, H - t), (W / 2, D / 2, H))),
             ("body", _box((-W / 2 + 0.005, yc, base), (W / 2 - 0.005, D / 2 - 0.005, H - t)))]
    if legs:
        s = 0.035
        for sx in (-1, 1):
            for y in (yc + 0.02, D / 2 - 0.005 - s - 0.02):
                x = sx * (W / 2 - 0.03 - s / 2)
                parts.append(("legs", _box((x - s / 2, y, 0.0), (x + s / 2, y + s, base))))
    else:
        parts.append(("legs", _box((-W / 2 + 0.015, yc + 0.03, 0.0), (W / 2 - 0.015, D / 2 - 0.02, base))))
    d, n = _doors(rng, -W / 2 + 0.005, W / 2 - 0.005, yc, base, H - t - 0.003, "top" if H > 0.6 else "mid")
    return parts + d, {"top_thickness_m": t, "doors": n, "base": "legs" if legs else "plinth", "base_m": base}


def _shelf(rng, W, D, H):
    b = float(rng.uniform(0.018, 0.025))  # board thickness
    side = 0.018
    plinth = min(0.06, 0.2 * H)
    parts = [("top", _box((-W / 2, -D / 2, H - b), (W / 2, D / 2, H))),
             ("body", _box((-W / 2, -D / 2, 0.0), (-W / 2 + side, D / 2, H - b))),
             ("body", _box((W / 2 - side, -D / 2, 0.0), (W / 2, D / 2, H - b))),
             ("body", _box((-W / 2 + side, D / 2 - 0.008, plinth), (W / 2 - side, D / 2, H - b))),  # back panel
             ("legs", _box((-W / 2 + side, -D / 2 + 0.02, 0.0), (W / 2 - side, D / 2 - 0.008, plinth)))]
    spacing = float(rng.uniform(0.28, 0.40))
    inner = H - b - plinth
    n = max(0, int(np.floor(inner / spacing)))
    if inner > 0.05:  # the bottom board on the plinth
        parts.append(("body", _box((-W / 2 + side, -D / 2, plinth), (W / 2 - side, D / 2 - 0.008, plinth + b))))
    for i in range(1, n + 1):
        z = plinth + i * inner / (n + 1)
        parts.append(("body", _box((-W / 2 + side, -D / 2 + 0.01, z - b / 2), (W / 2 - side, D / 2 - 0.008, z + b / 2))))
    return parts, {"board_thickness_m": b, "shelves": n + (1 if inner > 0.05 else 0)}


BUILDERS = {"table": _table, "counter": _counter, "stool": _stool, "cabinet": _cabinet, "shelf": _shelf}


def build_furniture(kind: str, width: float, depth: float, top_z: float, rng: np.random.Generator):
    """(mesh, face_part (F,) int32 index into roles, roles tuple, dims) of one piece in its own frame
    (see the builders' note): its top surface at exactly top_z, inside [-W/2, W/2] x [-D/2, D/2]."""
    if kind not in BUILDERS:
        raise ValueError(f"unknown furniture kind {kind!r} ({', '.join(FURNITURE_KINDS)})")
    parts, dims = BUILDERS[kind](rng, float(width), float(depth), float(top_z))
    roles = tuple(r for r in ROLES if any(p[0] == r for p in parts))
    meshes = [m for _, m in parts]
    face_part = np.concatenate([np.full(len(m.faces), roles.index(r), np.int32) for r, m in parts])
    mesh = trimesh.util.concatenate(meshes)
    v = np.array(mesh.vertices)
    v[np.abs(v[:, 2]) < 1e-4, 2] = 0.0  # tilted leg caps: on the floor exactly
    mesh.vertices = v
    return mesh, face_part, roles, dims


def _snap_axis(v: np.ndarray) -> np.ndarray:
    """The world axis direction (+-x or +-y) nearest to v (2,)."""
    k = int(np.argmax(np.abs(v)))
    out = np.zeros(2)
    out[k] = 1.0 if v[k] >= 0 else -1.0
    return out


def furniture_support(footprint_xy: np.ndarray, top_z: float, start_xy: Sequence[float], rng: np.random.Generator,
                      kind: Optional[str] = None, kinds: Sequence[str] = FURNITURE_KINDS, flat: bool = False):
    """A piece of furniture under an object (see the module docstring) as a scenes.placement.Support.

    footprint_xy (N, 2): world xy of the object's points; top_z: the top surface's height; start_xy:
    where the body starts (the front edge faces it); kind: None draws one of plausible_kinds(kinds);
    flat: the object overhangs the front edge (plates, lids)."""
    from scenes.placement import Support

    if top_z <= 0.005:
        raise ValueError(f"support top at {top_z:.3f} m: object too close to the ground for a support")
    P = np.asarray(footprint_xy, np.float64).reshape(-1, 2)
    centre = 0.5 * (P.min(0) + P.max(0))
    n = _snap_axis(np.asarray(start_xy, np.float64)[:2] - centre)  # towards the start: the front
    t = np.array([-n[1], n[0]])  # along the front edge (the frame's x)
    a_n, a_t = P @ n, P @ t
    ext = np.array([np.ptp(a_t), np.ptp(a_n)])  # object size along the edge, away from it
    if kind is None:
        ks = plausible_kinds(top_z, float(ext.max()), flat, kinds)
        w = np.array([KIND_WEIGHTS[k] for k in ks])
        kind = ks[int(rng.choice(len(ks), p=w / w.sum()))]
    (w0, w1), (d0, d1) = KIND_SIZES[kind]
    W, D = float(rng.uniform(w0, w1)), float(rng.uniform(d0, d1))
    gap = float(rng.uniform(*EDGE_GAP))
    if flat:
        gap = -FLAT_OVERHANG * float(ext.min())
    if kind == "stool" and not flat:  # a seat centred under the object, round seats covering its corners
        W = D = max(W, float(np.hypot(*ext)) + 0.04)
        front = float(a_n.max()) + (D - ext[1]) / 2
        c_t = 0.5 * (a_t.min() + a_t.max())
        gap = float(D - ext[1]) / 2
    else:  # (a flat object on a stool, only where furniture_kinds allows nothing else: a square seat, as here)
        W = max(W, float(ext[0]) + 2 * SIDE_MARGIN)
        D = max(D, float(ext[1]) + gap + SIDE_MARGIN)
        if kind == "stool":
            W = D = max(W, D)
        front = float(a_n.max()) + gap
        lo, hi = a_t.max() + SIDE_MARGIN - W / 2, a_t.min() - SIDE_MARGIN + W / 2  # the centre keeps the margins
        c_t = float(rng.uniform(lo, hi)) if hi > lo else 0.5 * (lo + hi)
    mesh, face_part, roles, dims = build_furniture(kind, W, D, top_z, rng)
    c_n = front - D / 2
    T = np.eye(4)
    T[:2, 0], T[:2, 1] = t, -n  # the frame's -y (its front) faces the start
    T[:2, 3] = c_t * t + c_n * n
    axis = {(1, 0): "+x", (-1, 0): "-x", (0, 1): "+y", (0, -1): "-y"}[(int(n[0]), int(n[1]))]
    dims = {"size_m": [round(W, 4), round(D, 4), round(float(top_z), 4)], "front": axis,
            "edge_gap_m": round(gap, 4), **{k: (round(v, 4) if isinstance(v, float) else v) for k, v in dims.items()}}
    return Support(kind=kind, mesh=mesh, transform=T, top_z=float(top_z), parts=roles, face_part=face_part, dims=dims)


def derived_rng(transform: np.ndarray, salt: int = 0x6675726E) -> np.random.Generator:
    """A generator seeded by an object pose (4, 4): the furniture draws of a placement, made without
    touching the placement's own generator."""
    words = np.frombuffer(np.ascontiguousarray(transform, np.float64).tobytes(), np.uint32)
    return np.random.default_rng(np.random.SeedSequence([salt, *[int(w) for w in words]]))


__all__ = ["BUILDERS", "EDGE_GAP", "FURNITURE_KINDS", "KIND_SIZES", "KIND_TOPS", "KIND_WEIGHTS", "ROLES", "build_furniture",
           "derived_rng", "furniture_support", "plausible_kinds"]
