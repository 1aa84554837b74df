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
The ranges and the support are a PlacementConfig. The object stands on a support built around the
drawn pose: by default a piece of furniture (scenes.furniture: a table, counter, stool, cabinet or
shelf unit, its kind and size drawn from a generator derived from the pose, so the draws above are the
paper's whatever the support), or a bare box pedestal; the optimizers and metrics see its world
axis-aligned bounding box.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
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


SUPPORTS = ("furniture", "table", "pedestal", "none")


@dataclass
class PlacementConfig:
    """How sample_placement draws: the paper's ranges by default."""
    height_range: tuple[float, float] = (0.5, 1.7)  # m, object centre above the ground
    distance_range: tuple[float, float] = (0.05, 1.1)  # m, horizontal start position -> object centre
    max_bearing_deg: float = 60.0  # the object's direction within this angle of the facing direction
    # what the object stands on: "furniture" (a kind drawn from furniture_kinds for the top's height),
    # "table" (always a table), "pedestal" (a box column just under the object) or "none" (it floats)
    support: str = "furniture"
    furniture_kinds: list[str] = field(default_factory=lambda: ["table", "counter", "stool", "cabinet", "shelf"])  # support = "furniture" draws among these
    support_gap: float = 0.002  # m between the object's lowest point and the support's top
    body_radius: float = 0.25  # m: a support footprint closer than this to the start is `support_near_start`
    clear_margin: float = 0.02  # m the start body keeps from the object's and the support's boxes
    max_draws: int = 50  # placements drawn until one keeps the start body clear

    def __post_init__(self):
        if self.support is None:
            self.support = "none"
        if self.support not in SUPPORTS:
            raise ValueError(f"placement support {self.support!r}: expected 'furniture', 'table', 'pedestal' or none")
        from scenes.furniture import FURNITURE_KINDS

        self.furniture_kinds = list(self.furniture_kinds)
        bad = [k for k in self.furniture_kinds if k not in FURNITURE_KINDS]
        if bad or not self.furniture_kinds:
            raise ValueError(f"placement furniture_kinds {list(self.furniture_kinds)}: expected some of "
                             f"{', '.join(FURNITURE_KINDS)}")
        for name in ("height_range", "distance_range"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"placement {name} ({lo}, {hi}): expected 0 <= low <= high")
        if self.max_draws < 1:
            raise ValueError(f"placement max_draws {self.max_draws}: must be >= 1")


@dataclass
class Support:
    """What the object rests on, z up, standing on the ground: a box pedestal or a piece of furniture
    (scenes.furniture). Its collision geometry is world_mesh()'s axis-aligned bounding box."""
    kind: str  # "pedestal", or a furniture kind: "table", "counter", "stool", "cabinet", "shelf"
    mesh: trimesh.Trimesh  # in its own frame (origin at the centre of its footprint, z = 0 on the ground)
    transform: np.ndarray  # (4, 4) float64 support-to-world
    top_z: float  # height of the top surface, metres
    parts: tuple[str, ...] = ("top",)  # material roles of the mesh's parts (scenes.furniture.ROLES)
    face_part: Optional[np.ndarray] = None  # (F,) int index into parts per face (None: all parts[0])
    dims: dict = field(default_factory=dict)  # the furniture's drawn sizes and options (meta.json)

    def world_mesh(self) -> trimesh.Trimesh:
        return self.mesh.copy().apply_transform(self.transform)

    def part_faces(self) -> list[tuple[str, np.ndarray]]:
        """(role, faces (F_k, 3) into mesh.vertices) per part that has faces, in `parts` order."""
        F = np.asarray(self.mesh.faces)
        fp = np.zeros(len(F), np.int64) if self.face_part is None else np.asarray(self.face_part)
        return [(r, F[fp == k]) for k, r in enumerate(self.parts) if (fp == k).any()]

    def to_json(self) -> dict:
        return {"kind": self.kind, "top_z": self.top_z, "parts": list(self.parts),
                "box": np.round(self.world_mesh().bounds, 5).tolist(), **self.dims}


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
            "support": None if self.support is None else self.support.to_json(),
            "draws": self.draws, "start_clear": self.start_clear,
        }


def make_support(footprint_xy: np.ndarray, top_z: float, kind: str = "pedestal",
                 margin: float = 0.02, min_side: float = 0.08, start_xy: Sequence[float] = (0.0, 0.0),
                 rng: Optional[np.random.Generator] = None, flat: bool = False,
                 kinds: Optional[Sequence[str]] = None) -> Support:
    """A support whose top is at top_z and covers the object's footprint.

    footprint_xy: (N, 2) world xy of the object's points (e.g. its vertices).
    pedestal: one box column, footprint's bounding box + margin (at least min_side).
    furniture: a kind drawn from `kinds` (default all) for top_z, or a named furniture kind ("table",
    "counter", "stool", "cabinet", "shelf"): scenes.furniture.furniture_support, its front edge
    facing start_xy, drawn from rng (default: seeded by the footprint and top_z); flat: the object
    overhangs that edge. margin and min_side are the pedestal's.
    """
    from scenes.furniture import FURNITURE_KINDS, furniture_support

    lo, hi = footprint_xy.min(0), footprint_xy.max(0)
    centre = 0.5 * (lo + hi)
    size = np.maximum(hi - lo + 2 * margin, min_side)
    if top_z <= 0.005:
        raise ValueError(f"support top at {top_z:.3f} m: object too close to the ground for a support")
    if kind == "furniture" or kind in FURNITURE_KINDS:
        if rng is None:
            from scenes.furniture import derived_rng

            rng = derived_rng(np.r_[np.asarray(footprint_xy, np.float64).ravel()[:14], top_z])
        return furniture_support(footprint_xy, top_z, start_xy, rng, kind=None if kind == "furniture" else kind,
                                 kinds=tuple(kinds or FURNITURE_KINDS), flat=flat)
    if kind != "pedestal":
        raise ValueError(f"unknown support kind {kind!r} (pedestal, furniture, {', '.join(FURNITURE_KINDS)})")
    mesh = trimesh.creation.box(extents=(size[0], size[1], top_z),
                                transform=trimesh.transformations.translation_matrix([0, 0, top_z / 2]))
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


def object_support(obj, transform: np.ndarray, kind: str = "pedestal", gap: float = 0.002,
                   start_xy: Sequence[float] = (0.0, 0.0), kinds: Optional[Sequence[str]] = None) -> Support:
    """The support of `obj` (a SceneObject) placed by `transform` (4, 4) canonical -> world: its top
    `gap` m below the object's lowest point, covering its footprint. Flat objects (plates, lids) stand
    on a narrower pedestal, or overhang the furniture's front edge, so their rim can be pinched from
    below, as one picks a plate up from a table edge. Furniture (kind "furniture" or a furniture
    kind, from `kinds`) faces start_xy and is drawn from a generator derived from `transform`."""
    from scenes.furniture import derived_rng

    T = np.asarray(transform, np.float64)
    world_xy = np.asarray(obj.vertices, dtype=np.float64)[:, :2] @ T[:2, :2].T + T[:2, 3]
    flat = float(np.ptp(np.asarray(obj.vertices)[:, 2])) < FLAT_HEIGHT
    margin = -0.25 * float(np.ptp(world_xy, axis=0).min()) if flat else 0.02
    return make_support(world_xy, float(T[2, 3]) - obj.height_offset - gap, kind=kind, margin=margin,
                        start_xy=start_xy, rng=derived_rng(T), flat=flat, kinds=kinds)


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
        sup = object_support(obj, T, cfg.support, cfg.support_gap, start_xy=start, kinds=cfg.furniture_kinds)
        lo = sup.mesh.bounds[0, :2] + sup.transform[:2, 3]
        hi = sup.mesh.bounds[1, :2] + sup.transform[:2, 3]
        gap = np.maximum(np.maximum(lo - start, start - hi), 0.0)  # distance from start to the footprint box
        near = bool(np.linalg.norm(gap) < cfg.body_radius)
    return Placement(transform=T, height=height, yaw=yaw, distance=distance, bearing=bearing,
                     position=position, support=sup, support_near_start=near)
