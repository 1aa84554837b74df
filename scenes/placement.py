"""Object placement (SAGA Sec. 5 setup) and body-shape sampling.

Paper: objects "in front of the human at different heights (0.5m--1.7m) with
various orientations (0--360 deg around the gravity axis) and different distances
from start point to objects (5cm--1.1m)". Here, each drawn from one seeded
numpy Generator, in this order:
- height h ~ U(0.5, 1.7) m: z of the object's canonical origin (its bbox centre)
  above the ground, i.e. SAGA's object height t_O;
- yaw ~ U(0, 2 pi) about +z, applied to the canonical frame;
- distance d ~ U(0.05, 1.1) m: horizontal distance from the body's start position
  to the object origin;
- bearing b ~ U(-60, 60) deg: angle between the body's facing direction and the
  direction to the object, counter-clockwise about +z positive.
The body starts at `start_xy` facing `facing` (default: origin, -y, Anny's rest frame).
The ranges and the support are a PlacementConfig.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional, Sequence

import numpy as np
import trimesh

FLAT_HEIGHT = 0.05  # m: objects lower than this get a pedestal narrower than their footprint

PHENOTYPE_NAMES = ("gender", "age", "muscle", "weight", "height", "proportions")
# Adult ranges in Anny's [0, 1] phenotype space. Age anchors are linspace(-1/3, 1, 5) over
# (newborn, baby, child, young, old): child = 1/3, young (~25 y) = 2/3, old (~90 y) = 1,
# so 0.62..0.9 is roughly 20..70 years. gender: 0 male, 1 female.
PHENOTYPE_RANGES = {
    "gender": (0.0, 1.0),
    "age": (0.62, 0.9),
    "muscle": (0.25, 0.75),
    "weight": (0.25, 0.75),
    "height": (0.15, 0.85),
    "proportions": (0.3, 0.7),
}


def sample_phenotype(rng: np.random.Generator) -> np.ndarray:
    """(6,) float32 Anny phenotype [gender, age, muscle, weight, height, proportions], adults."""
    lo = np.array([PHENOTYPE_RANGES[k][0] for k in PHENOTYPE_NAMES])
    hi = np.array([PHENOTYPE_RANGES[k][1] for k in PHENOTYPE_NAMES])
    return rng.uniform(lo, hi).astype(np.float32)


@dataclass
class PlacementConfig:
    """How sample_placement draws: the paper's ranges by default."""
    height_range: tuple[float, float] = (0.5, 1.7)  # m, object centre above the ground
    distance_range: tuple[float, float] = (0.05, 1.1)  # m, horizontal start position -> object centre
    max_bearing_deg: float = 60.0  # the object's direction within this angle of the facing direction
    support: str = "pedestal"  # what the object stands on: "pedestal", "table" or "none" (it floats)
    support_gap: float = 0.002  # m between the object's lowest point and the support's top
    body_radius: float = 0.25  # m: a support footprint closer than this to the start is `support_near_start`
    clear_margin: float = 0.02  # m the start body keeps from the object's and the support's boxes
    max_draws: int = 50  # placements drawn until one keeps the start body clear

    def __post_init__(self):
        if self.support is None:
            self.support = "none"
        if self.support not in ("none", "pedestal", "table"):
            raise ValueError(f"placement support {self.support!r}: expected 'pedestal', 'table' or none")
        for name in ("height_range", "distance_range"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"placement {name} ({lo}, {hi}): expected 0 <= low <= high")
        if self.max_draws < 1:
            raise ValueError(f"placement max_draws {self.max_draws}: must be >= 1")


@dataclass
class Support:
    """What the object rests on: a box pedestal or a table, z up, standing on the ground."""
    kind: str  # "pedestal" or "table"
    mesh: trimesh.Trimesh  # in its own frame (origin at the centre of its footprint, z = 0 on the ground)
    transform: np.ndarray  # (4, 4) float64 support-to-world
    top_z: float  # height of the top surface, metres

    def world_mesh(self) -> trimesh.Trimesh:
        return self.mesh.copy().apply_transform(self.transform)


@dataclass
class Placement:
    transform: np.ndarray  # (4, 4) float64 object canonical frame -> world
    height: float  # z of the object origin, metres
    yaw: float  # radians about +z, in [0, 2 pi)
    distance: float  # horizontal distance start -> object origin, metres
    bearing: float  # radians from the facing direction, counter-clockwise positive
    position: np.ndarray  # (3,) float64 world position of the object origin
    support: Optional[Support]
    support_near_start: bool = False  # the support's footprint comes within `body_radius` of the start position
    draws: int = 1  # placements drawn until one kept `keep_clear` out of the object and support
    start_clear: bool = True  # False: no draw in `max_draws` kept the points clear (the last one is returned)

    def to_json(self) -> dict:
        return {
            "height": self.height, "yaw_deg": float(np.degrees(self.yaw)), "distance": self.distance,
            "bearing_deg": float(np.degrees(self.bearing)), "position": [float(x) for x in self.position],
            "transform": np.asarray(self.transform).tolist(),
            "support": None if self.support is None else {"kind": self.support.kind, "top_z": self.support.top_z},
            "draws": self.draws, "start_clear": self.start_clear,
        }


def make_support(footprint_xy: np.ndarray, top_z: float, kind: str = "pedestal",
                 margin: float = 0.02, min_side: float = 0.08) -> Support:
    """A support whose top is at top_z and covers the object's footprint.

    footprint_xy: (N, 2) world xy of the object's points (e.g. its vertices).
    pedestal: one box column, footprint's bounding box + margin (at least min_side).
    table: a 0.03 m top slab at least 0.4 m square on a central 0.06 m leg.
    """
    lo, hi = footprint_xy.min(0), footprint_xy.max(0)
    centre = 0.5 * (lo + hi)
    size = np.maximum(hi - lo + 2 * margin, min_side)
    if top_z <= 0.005:
        raise ValueError(f"support top at {top_z:.3f} m: object too close to the ground for a support")
    if kind == "pedestal":
        mesh = trimesh.creation.box(extents=(size[0], size[1], top_z),
                                    transform=trimesh.transformations.translation_matrix([0, 0, top_z / 2]))
    elif kind == "table":
        size = np.maximum(size, 0.4)
        slab = min(0.03, top_z / 2)
        top = trimesh.creation.box(extents=(size[0], size[1], slab),
                                   transform=trimesh.transformations.translation_matrix([0, 0, top_z - slab / 2]))
        leg_h = top_z - slab + 1e-3  # 1 mm into the slab so the union is one solid
        leg = trimesh.creation.box(extents=(0.06, 0.06, leg_h),
                                   transform=trimesh.transformations.translation_matrix([0, 0, leg_h / 2]))
        mesh = trimesh.boolean.union([top, leg], engine="manifold")
    else:
        raise ValueError(f"unknown support kind {kind!r} (pedestal, table)")
    T = np.eye(4)
    T[:2, 3] = centre
    return Support(kind=kind, mesh=mesh, transform=T, top_z=float(top_z))


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def sample_placement(
    rng: np.random.Generator,
    obj,
    start_xy: Sequence[float] = (0.0, 0.0),
    facing: Sequence[float] = (0.0, -1.0),
    keep_clear: Optional[np.ndarray] = None,
    config: Optional[PlacementConfig] = None,
    **overrides,
) -> Placement:
    """Draw one object placement as in the paper (see module docstring).

    obj: a SceneObject (uses .vertices (V, 3) and .height_offset). config: the ranges and the support
    (default PlacementConfig()); overrides: PlacementConfig fields replacing config's (e.g.
    support=None, the same as "none"). The support's top sits support_gap below the object's lowest point.
    keep_clear: (P, 3) world points (the start body) that must lie outside the object's and the
    support's boxes grown by clear_margin; placements are redrawn (same generator, so
    deterministic) up to max_draws times, and the draws that needed none are unchanged.
    """
    cfg = replace(config or PlacementConfig(), **overrides)
    for draw in range(1, cfg.max_draws + 1):
        p = _draw_placement(rng, obj, start_xy, facing, cfg)
        p.draws = draw
        if keep_clear is None or not _blocks(p, obj, np.asarray(keep_clear, np.float64), cfg.clear_margin):
            return p
    p.start_clear = False
    return p


def _blocks(p: Placement, obj, points: np.ndarray, margin: float) -> bool:
    """Any of points (P, 3) inside the object's or the support's world AABB grown by margin."""
    boxes = [trimesh.transform_points(np.asarray(obj.vertices, np.float64), p.transform)]
    if p.support is not None:
        boxes.append(p.support.world_mesh().vertices)
    for v in boxes:
        lo, hi = v.min(0) - margin, v.max(0) + margin
        if np.any(np.all((points >= lo) & (points <= hi), axis=1)):
            return True
    return False


def object_support(obj, transform: np.ndarray, kind: str = "pedestal", gap: float = 0.002) -> Support:
    """The support of `obj` (a SceneObject) placed by `transform` (4, 4) canonical -> world: its top
    `gap` m below the object's lowest point, covering its footprint. Flat objects (plates, lids) stand
    on a narrower one so their rim overhangs and can be pinched from below, as one picks a plate up
    from a table edge."""
    T = np.asarray(transform, np.float64)
    world_xy = np.asarray(obj.vertices, dtype=np.float64)[:, :2] @ T[:2, :2].T + T[:2, 3]
    flat = float(np.ptp(np.asarray(obj.vertices)[:, 2])) < FLAT_HEIGHT
    margin = -0.25 * float(np.ptp(world_xy, axis=0).min()) if flat else 0.02
    return make_support(world_xy, float(T[2, 3]) - obj.height_offset - gap, kind=kind, margin=margin)


def _draw_placement(rng, obj, start_xy, facing, cfg: PlacementConfig) -> Placement:
    height = float(rng.uniform(*cfg.height_range))
    yaw = float(rng.uniform(0.0, 2 * np.pi))
    distance = float(rng.uniform(*cfg.distance_range))
    bearing = float(np.radians(rng.uniform(-cfg.max_bearing_deg, cfg.max_bearing_deg)))
    f = np.asarray(facing, dtype=np.float64)[:2]
    f = f / np.linalg.norm(f)
    direction = yaw_matrix(bearing)[:2, :2] @ f
    start = np.asarray(start_xy, dtype=np.float64)
    position = np.array([*(start + distance * direction), height])
    T = np.eye(4)
    T[:3, :3] = yaw_matrix(yaw)
    T[:3, 3] = position
    sup = None
    near = False
    if cfg.support != "none":
        sup = object_support(obj, T, cfg.support, cfg.support_gap)
        lo = sup.mesh.bounds[0, :2] + sup.transform[:2, 3]
        hi = sup.mesh.bounds[1, :2] + sup.transform[:2, 3]
        gap = np.maximum(np.maximum(lo - start, start - hi), 0.0)  # distance from start to the footprint box
        near = bool(np.linalg.norm(gap) < cfg.body_radius)
    return Placement(transform=T, height=height, yaw=yaw, distance=distance, bearing=bearing,
                     position=position, support=sup, support_near_start=near)
