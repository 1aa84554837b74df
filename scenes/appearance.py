"""Appearance styles: how a sequence looks, never what it is.

- `studio`: the neutral look (a grey floor to the horizon in a grey void under one area light, a
  uniformly skin-coloured body, the object's own colour or texture, the fixed third-person camera
  ranges). Kept for user-study videos and side-by-side comparisons of motions.
- `varied`: domain randomization for training data (BEDLAM, Kubric, BlenderProc): a room (floor,
  walls and ceiling with procedural materials, sizes and colours drawn) or an outdoor ground, lit
  by ceiling area lights, a sun-and-sky through a window, or the open sky; skin tones over the
  Monk scale and procedural clothing painted through Anny's UV atlas; random object and support
  materials; the third-person camera's distance, height, azimuth and focal length drawn.

Everything is drawn from one generator seeded by `appearance_seed(meta)` (the sequence's sample
seed and index), so the same sequence always looks the same, and recorded as a JSON-able dict in
`scene.metadata["appearance"]` (which render.sequence writes to annotations.json and
appearance.json). Geometry the optimizers used (body, object, support) never changes: the style
changes materials, lights, the room around them and the third-person viewpoint, so the label
passes (depth, segmentation, normals, contacts, keypoints) stay exact. The room's walls and
ceiling are background (segment 0) with their true depth; the room floor is the ground.

Two phases: `sample_appearance(style, seed)` draws every choice that does not depend on the
scene; `apply_appearance(scene, look, texture_dir)` fits them to the scene (the room around the
body, object, support and the cameras; lights above the action; the sun through the window),
writes the textures and sets materials and lights. The exposure is checked at render time
(render.exposure), because it needs a probe render.
"""
from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path
from typing import Optional

import numpy as np

from scenes.scene import SEGMENT_IDS, AnimatedScene, Camera, Light, Material, MeshTrack

STYLES = ("studio", "varied")
# `synth generate` makes training data, which needs appearance variety to transfer to real images;
# `--appearance studio` keeps the neutral look for user studies and comparisons.
DEFAULT_APPEARANCE = "varied"
APPEARANCE_VERSION = 1

# ranges of the varied style (also in docs/appearance.md): the defaults of [appearance.ranges] (DEFAULT_RANGES)
LIGHTING_KINDS = {"ceiling": 0.45, "window": 0.35, "outdoor": 0.20}
OUTDOOR_GROUND_M = 2000.0  # side of the outdoor ground square (its far edge is under 0.1 deg below the horizon)
ROOM_SIZE_M = (4.0, 9.0)  # each side drawn in this range (grown to hold the action and the camera)
ROOM_HEIGHT_M = (2.5, 3.4)
WALL_CLEARANCE_M = 0.4  # walls at least this far from the body, object, support and the cameras
CEILING_CCT_K = (3000.0, 6500.0)
SUN_ELEVATION_DEG = {"window": (15.0, 55.0), "outdoor": (10.0, 70.0)}
TURBIDITY = (2.0, 6.0)
SUN_THROUGH_WINDOW = 0.05  # sun_scale of the sun seen through a window (the sky keeps 1)
PORTAL_RADIANCE = 1.0  # the window pane's glow (the sky's light into the room), before the exposure
SKIN_TONE_RANGE = (0.0, 9.0)  # along the Monk scale: MST 1 .. MST 10
THIRD_PERSON = {  # third_person_camera ranges in the varied style
    "fov_x_deg": (35.0, 70.0),  # 24-51 mm full-frame equivalent at 4:3
    "distance_scale": (1.0, 1.5),  # x the distance at which the action's bounding sphere fills the frame
    "elevation_deg": (5.0, 40.0),
    "azimuth_deg": (0.0, 360.0),
    "eye_height": (0.6, 2.6),  # metres above the floor (a hand-held or tripod camera)
}
FLOORS = {"wood": 0.4, "tiles": 0.25, "carpet": 0.2, "concrete": 0.15}
WALLS = {"plaster": 0.7, "tiles": 0.1, "panels": 0.1, "concrete": 0.1}
OUTDOOR_GROUNDS = {"grass": 0.3, "asphalt": 0.25, "paving": 0.3, "concrete": 0.15}
OBJECT_MATERIALS = {"plastic": 0.4, "painted_metal": 0.2, "ceramic": 0.2, "metal": 0.2}
METALS = ("Al", "Cr", "Cu", "Au", "Ag")
# furniture materials per part role (scenes.furniture.ROLES); the top of a pedestal is look["support"]
FURNITURE_TOPS = {"wood": 0.5, "laminate": 0.2, "painted": 0.15, "stone": 0.15}
FURNITURE_BODIES = {"match": 0.4, "painted": 0.35, "laminate": 0.25}  # match: the top's material
FURNITURE_LEGS = {"metal": 0.35, "painted": 0.3, "match": 0.35}
LAMINATES = {"white": (0.90, 0.90, 0.88), "light grey": (0.72, 0.72, 0.71), "beige": (0.82, 0.76, 0.64),
             "anthracite": (0.22, 0.22, 0.23), "black": (0.06, 0.06, 0.06), "sage": (0.62, 0.68, 0.58)}

# [appearance.ranges] (synth.config.AppearanceRanges): key -> today's value. A *_weights key holds the
# relative weights of its table's choices, in the table's order; the others are (low, high) ranges.
WEIGHT_TABLES = {"lighting_weights": LIGHTING_KINDS, "floor_weights": FLOORS, "wall_weights": WALLS,
                 "outdoor_ground_weights": OUTDOOR_GROUNDS, "object_material_weights": OBJECT_MATERIALS,
                 "furniture_top_weights": FURNITURE_TOPS, "furniture_body_weights": FURNITURE_BODIES,
                 "furniture_leg_weights": FURNITURE_LEGS}
CAMERA_RANGES = {"camera_fov_x_deg": "fov_x_deg", "camera_distance_scale": "distance_scale",
                 "camera_elevation_deg": "elevation_deg", "camera_azimuth_deg": "azimuth_deg",
                 "camera_eye_height_m": "eye_height"}  # key -> THIRD_PERSON's
DEFAULT_RANGES = {
    "room_size_m": ROOM_SIZE_M, "room_height_m": ROOM_HEIGHT_M, "ceiling_cct_k": CEILING_CCT_K,
    "window_sun_elevation_deg": SUN_ELEVATION_DEG["window"], "outdoor_sun_elevation_deg": SUN_ELEVATION_DEG["outdoor"],
    "turbidity": TURBIDITY, "skin_tone": SKIN_TONE_RANGE, **{k: THIRD_PERSON[v] for k, v in CAMERA_RANGES.items()},
    **{k: tuple(t.values()) for k, t in WEIGHT_TABLES.items()},
}


def resolve_ranges(ranges=None) -> dict:
    """DEFAULT_RANGES with the keys of `ranges` (a mapping or a dataclass such as
    synth.config.AppearanceRanges; None: none) set, as tuples of floats; ValueError naming a key
    that is unknown or out of range."""
    import dataclasses

    out = dict(DEFAULT_RANGES)
    given = dataclasses.asdict(ranges) if dataclasses.is_dataclass(ranges) else dict(ranges or {})
    for k, v in given.items():
        if k not in out:
            raise ValueError(f"unknown key {k!r} (have {', '.join(DEFAULT_RANGES)})")
        v = tuple(float(x) for x in v)
        if k in WEIGHT_TABLES:
            names = list(WEIGHT_TABLES[k])
            if len(v) != len(names) or min(v) < 0 or sum(v) <= 0:
                raise ValueError(f"{k} {list(v)}: expected {len(names)} weights >= 0 ({', '.join(names)}), "
                                 f"not all 0")
        elif len(v) != 2 or not v[0] <= v[1]:
            raise ValueError(f"{k} {list(v)}: expected [low, high] with low <= high")
        out[k] = v
    lo, hi = out["skin_tone"]
    if lo < 0 or hi > 9:
        raise ValueError(f"skin_tone {[lo, hi]}: the Monk scale runs from 0 (MST 1) to 9 (MST 10)")
    return out


def _table(R: dict, key: str) -> dict:
    """The weights of R[key] by choice name."""
    return dict(zip(WEIGHT_TABLES[key], R[key]))


def appearance_seed(meta: dict) -> int:
    """The seed of a sequence's appearance: from its sample seed and index (every sequence of a run
    differs; the same sequence always gets the same look)."""
    parts = [0x61707065, int(meta.get("sample_seed", meta.get("seed", 0))) & 0xFFFFFFFF,
             int(meta.get("index", 0)) & 0xFFFFFFFF]
    return int(np.random.SeedSequence(parts).generate_state(1)[0])


def _choice(rng: np.random.Generator, table: dict) -> str:
    keys = list(table)
    p = np.asarray([table[k] for k in keys], np.float64)
    return str(keys[int(rng.choice(len(keys), p=p / p.sum()))])


def _u(rng, lo_hi) -> float:
    return float(rng.uniform(*lo_hi))


def check_style(style: str) -> str:
    if style not in STYLES:
        raise ValueError(f"unknown appearance style {style!r} (have {', '.join(STYLES)})")
    return style


def sample_appearance(style: str, seed: int, distractors: Optional[tuple[int, int]] = None, ranges=None) -> dict:
    """Every random choice of a style that does not depend on the scene, as a JSON-able dict.

    distractors: (low, high) number of distractor objects (scenes.distractors), drawn in their own
    stream; None: the style's DEFAULT_COUNT. With none possible the look has no "distractors" entry.
    ranges: the varied style's ranges and weights ([appearance.ranges], resolve_ranges; None: DEFAULT_RANGES)."""
    check_style(style)
    R = resolve_ranges(ranges)
    look = {"style": style, "version": APPEARANCE_VERSION, "seed": int(seed)}
    d = _distractor_choices(style, seed, distractors, R)
    if style == "studio":
        if d:
            look["distractors"] = d
        return look
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2 ** 31, 8)
    lighting = _choice(rng, _table(R, "lighting_weights"))
    look["lighting"] = {"kind": lighting}
    if lighting == "outdoor":
        look["ground"] = {"kind": _choice(rng, _table(R, "outdoor_ground_weights")), "seed": int(seeds[0])}
    else:
        look["room"] = {"size_m": [_u(rng, R["room_size_m"]), _u(rng, R["room_size_m"]), _u(rng, R["room_height_m"])],
                        "offset": rng.uniform(0, 1, 2).round(4).tolist(),
                        "floor": {"kind": _choice(rng, _table(R, "floor_weights")), "seed": int(seeds[0])},
                        "walls": {"kind": _choice(rng, _table(R, "wall_weights")), "seed": int(seeds[1])},
                        "ceiling": {"kind": "plaster", "seed": int(seeds[2]), "color": [0.92, 0.92, 0.9]}}
    L = look["lighting"]
    if lighting == "ceiling" or (lighting == "window" and rng.uniform() < 0.5):
        grid = [[1, 1], [1, 2], [2, 2], [2, 3]][int(rng.integers(4))]
        L["ceiling_lights"] = {"grid": grid, "size_m": round(_u(rng, (0.6, 1.4)), 3),
                               "cct_k": round(_u(rng, R["ceiling_cct_k"])), "spacing_m": round(_u(rng, (1.2, 2.2)), 3)}
    if lighting in ("window", "outdoor"):
        L["sun"] = {"elevation_deg": round(_u(rng, R[f"{lighting}_sun_elevation_deg"]), 2),
                    "azimuth_deg": round(_u(rng, (-50.0, 50.0) if lighting == "window" else (0.0, 360.0)), 2),
                    "turbidity": round(_u(rng, R["turbidity"]), 2)}
    if lighting == "window":
        L["window"] = {"wall": int(rng.integers(4)), "width_m": round(_u(rng, (1.4, 3.0)), 3),
                       "height_m": round(_u(rng, (1.3, 2.0)), 3), "sill_m": round(_u(rng, (0.4, 0.9)), 3),
                       "position": round(_u(rng, (0.15, 0.85)), 3)}
    from scenes.textures import sample_outfit, skin_tone

    t = _u(rng, R["skin_tone"])
    look["body"] = {"skin_tone_mst": round(1 + t, 3), "skin_srgb": skin_tone(t).round(4).tolist(),
                    "skin_roughness": round(_u(rng, (0.45, 0.65)), 3), "outfit": sample_outfit(rng)}
    look["object"] = _object_material(rng, R)
    look["support"] = ({"kind": "wood", "seed": int(seeds[3])} if rng.uniform() < 0.5 else
                       {"kind": "painted", "color": _paint(rng), "roughness": round(_u(rng, (0.3, 0.8)), 3)})
    look["camera"] = {"third": {v: R[k] for k, v in CAMERA_RANGES.items()}, "seed": int(seeds[4])}
    look["exposure"] = {"target": round(_u(rng, (0.14, 0.24)), 4)}  # grey-card median, see render.exposure
    look["furniture"] = _furniture_materials(np.random.default_rng(int(seeds[5])), R)  # its own stream: the rest unchanged
    if d:
        look["distractors"] = d
    return look


def _distractor_choices(style: str, seed: int, count, R: dict) -> Optional[dict]:
    """How many distractors, their yaws, materials (varied) and the seed that places them; None when
    the count range is (0, 0)."""
    from scenes.distractors import DEFAULT_COUNT, check_count, distractor_rng

    lo, hi = DEFAULT_COUNT[style] if count is None else check_count(count)
    if hi == 0:
        return None
    rng = distractor_rng(seed)
    n = int(rng.integers(lo, hi + 1))
    d = {"count": [lo, hi], "requested": n, "seed": int(rng.integers(0, 2 ** 31)),
         "yaw_deg": [round(float(rng.uniform(0.0, 360.0)), 2) for _ in range(n)]}
    if style == "varied":
        d["materials"] = [_object_material(rng, R) for _ in range(n)]
    return d


def _furniture_materials(rng, R: dict) -> dict:
    """Materials of a furniture support's parts: top, body, legs, handles."""
    def laminate():
        name = str(rng.choice(list(LAMINATES)))
        return {"kind": "laminate", "name": name, "color": list(LAMINATES[name]), "roughness": round(_u(rng, (0.15, 0.4)), 3)}

    def painted():
        return {"kind": "painted", "color": _paint(rng), "roughness": round(_u(rng, (0.3, 0.7)), 3)}

    def metal():
        return {"kind": "metal", "metal": str(rng.choice(["Al", "Cr"])), "roughness": round(_u(rng, (0.1, 0.4)), 3)}

    k = _choice(rng, _table(R, "furniture_top_weights"))
    top = ({"kind": "wood", "seed": int(rng.integers(0, 2 ** 31))} if k == "wood" else laminate() if k == "laminate"
           else painted() if k == "painted" else {"kind": "stone", "seed": int(rng.integers(0, 2 ** 31)),
                                                 "roughness": round(_u(rng, (0.2, 0.5)), 3)})
    b = _choice(rng, _table(R, "furniture_body_weights"))
    body = {"kind": "match"} if b == "match" else painted() if b == "painted" else laminate()
    g = _choice(rng, _table(R, "furniture_leg_weights"))
    legs = metal() if g == "metal" else painted() if g == "painted" else {"kind": "match"}
    handles = metal() if rng.uniform() < 0.7 else {"kind": "painted", "color": hsv_dark(rng), "roughness": 0.4}
    return {"top": top, "body": body, "legs": legs, "handles": handles}


def hsv_dark(rng) -> list[float]:
    from scenes.textures import hsv

    return hsv(rng.uniform(), rng.uniform(0.0, 0.3), rng.uniform(0.03, 0.2)).round(3).tolist()


def look_for(meta: dict, style: Optional[str] = None, *, distractors: Optional[tuple[int, int]] = None,
             ranges=None) -> dict:
    """The look of a sequence from its meta.json dict: `style` (None: DEFAULT_APPEARANCE) drawn from
    appearance_seed(meta); the keyword settings (recorded_settings) as sample_appearance's."""
    return sample_appearance(check_style(style or DEFAULT_APPEARANCE), appearance_seed(meta), distractors, ranges)


SETTINGS = ("distractors", "ranges")  # the [appearance] keys beside the style that look_for takes


def recorded_settings(seq_dir) -> dict:
    """look_for's keyword settings (SETTINGS) as the sequence's run recorded them in its config.json
    ([appearance] of `synth generate`); {} where there is none (the defaults)."""
    try:
        d = json.loads((Path(seq_dir).parent.parent / "config.json").read_text())["resolved"]["appearance"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {k: d[k] for k in SETTINGS if isinstance(d, dict) and k in d}


def recorded_style(seq_dir) -> str:
    """The style a sequence folder records: its appearance.json (written by each render), else its run's
    config.json ([appearance] style of `synth generate`; a plain string in an older one's), else
    DEFAULT_APPEARANCE."""
    seq_dir = Path(seq_dir)
    for path, keys in ((seq_dir / "appearance.json", ("style",)),
                       (seq_dir.parent.parent / "config.json", ("resolved", "appearance"))):
        try:
            d = json.loads(path.read_text())
            for k in keys:
                d = d[k]
            return check_style(str(d["style"] if isinstance(d, dict) else d))
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return DEFAULT_APPEARANCE


def _paint(rng) -> list[float]:
    from scenes.textures import hsv

    return hsv(rng.uniform(), rng.uniform(0.0, 0.6), rng.uniform(0.15, 0.9)).round(3).tolist()


def _object_material(rng, R: dict) -> dict:
    kind = _choice(rng, _table(R, "object_material_weights"))
    if kind == "plastic":
        return {"kind": kind, "color": _paint(rng), "roughness": round(_u(rng, (0.05, 0.35)), 3)}
    if kind == "painted_metal":
        return {"kind": kind, "color": _paint(rng), "roughness": round(_u(rng, (0.2, 0.45)), 3)}
    if kind == "ceramic":
        from scenes.textures import hsv
        return {"kind": kind, "color": hsv(rng.uniform(), rng.uniform(0, 0.35), rng.uniform(0.55, 0.95)).round(3).tolist(),
                "roughness": round(_u(rng, (0.03, 0.15)), 3)}
    return {"kind": kind, "metal": str(rng.choice(METALS)), "roughness": round(_u(rng, (0.08, 0.35)), 3)}


def camera_options(look: Optional[dict]) -> dict:
    """Keyword arguments for scenes.cameras.third_person_camera in this look ({} in the studio style)."""
    if not look or look.get("style") == "studio":
        return {}
    c = look["camera"]["third"]
    return {k: tuple(c[k]) for k in ("fov_x_deg", "distance_scale", "elevation_deg", "azimuth_deg", "eye_height")}


def camera_rng(look: Optional[dict]) -> Optional[np.random.Generator]:
    """The third-person camera's generator in the varied style (None: the caller's own)."""
    if not look or look.get("style") == "studio":
        return None
    return np.random.default_rng(int(look["camera"]["seed"]))


# ----------------------------------------------------------------------------------- geometry helpers
def _quad(p0, du, dv, uv_scale: float, flip: bool = False):
    """A rectangle p0, p0 + du, p0 + du + dv, p0 + dv facing du x dv (flip: the other side)."""
    p0, du, dv = (np.asarray(a, np.float64) for a in (p0, du, dv))
    V = np.array([p0, p0 + du, p0 + du + dv, p0 + dv], np.float32)
    F = np.array([[0, 2, 1], [0, 3, 2]] if flip else [[0, 1, 2], [0, 2, 3]], np.int32)
    lu, lv = np.linalg.norm(du), np.linalg.norm(dv)
    uv = np.array([[0, 0], [lu, 0], [lu, lv], [0, lv]], np.float32) / uv_scale
    return V, F, uv


def _merge(parts):
    Vs, Fs, UVs, off = [], [], [], 0
    for V, F, uv in parts:
        Vs.append(V)
        Fs.append(F + off)
        UVs.append(uv)
        off += len(V)
    return np.concatenate(Vs), np.concatenate(Fs).astype(np.int32), np.concatenate(UVs).astype(np.float32)


def scene_points(scene: AnimatedScene, step: int = 1) -> np.ndarray:
    """(N, 3) world points of every non-ground mesh over all frames (vertices subsampled)."""
    pts = []
    for m in scene.meshes:
        if m.segment in ("ground", "background"):
            continue
        sub = max(1, m.num_vertices() // 400)
        for t in range(0, scene.num_frames, step):
            pts.append(m.world_vertices(t)[::sub])
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def camera_centres(cam: Camera) -> np.ndarray:
    """(T, 3) camera centres in the world."""
    return np.linalg.inv(cam.world_to_cam)[:, :3, 3]


def fit_room(size_m, offset, content: np.ndarray, cameras: list[Camera], clearance: float = WALL_CLEARANCE_M):
    """Axis-aligned room (x0, x1, y0, y1, height) holding the content points and every camera centre with
    `clearance` to the walls and the ceiling: the drawn size where it is large enough, grown where not,
    placed at the drawn offset within the slack. Returns (box, grown: list of the axes that grew)."""
    pts = [np.asarray(content, np.float64).reshape(-1, 3)] + [camera_centres(c) for c in cameras]
    P = np.concatenate(pts)
    lo, hi = P[:, :2].min(0) - clearance, P[:, :2].max(0) + clearance
    need = hi - lo
    size = np.maximum(np.asarray(size_m[:2], np.float64), need)
    grown = [ax for ax, k in (("x", 0), ("y", 1)) if need[k] > size_m[k]]
    start = lo - (size - need) * np.asarray(offset, np.float64)
    top = max(float(size_m[2]), float(P[:, 2].max()) + clearance)
    if top > size_m[2]:
        grown.append("z")
    return (float(start[0]), float(start[0] + size[0]), float(start[1]), float(start[1] + size[1]), top), grown


def inside_room(box, points: np.ndarray, margin: float = 0.0) -> bool:
    x0, x1, y0, y1, h = box
    P = np.asarray(points, np.float64).reshape(-1, 3)
    return bool(np.all((P[:, 0] > x0 + margin) & (P[:, 0] < x1 - margin) & (P[:, 1] > y0 + margin)
                       & (P[:, 1] < y1 - margin) & (P[:, 2] < h - margin) & (P[:, 2] > 0)))


def room_meshes(box, floor_repeat: float, wall_repeat: float, window: Optional[dict] = None):
    """(floor, walls, ceiling) as (V, F, uv) triples facing into the room; walls 0..3 are y = y0, x = x1,
    y = y1, x = x0; a window is a hole in one wall (that wall is then four rectangles around it)."""
    x0, x1, y0, y1, h = box
    floor = _quad((x0, y0, 0), (x1 - x0, 0, 0), (0, y1 - y0, 0), floor_repeat)
    ceiling = _quad((x0, y0, h), (x1 - x0, 0, 0), (0, y1 - y0, 0), 1.0, flip=True)
    corners = [np.array(c, np.float64) for c in ((x0, y0, 0), (x1, y0, 0), (x1, y1, 0), (x0, y1, 0))]
    walls = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        along = b - a
        L = float(np.linalg.norm(along))
        u = along / L
        up = np.array([0, 0, 1.0])
        # wall k faces the room centre: (u x up) points inward for this counter-clockwise corner order
        if window is not None and window["wall"] == k:
            w = min(float(window["width_m"]), L - 0.6)
            wh = min(float(window["height_m"]), h - float(window["sill_m"]) - 0.2)
            s0 = float(window["position"]) * (L - w)
            sill = float(window["sill_m"])
            pieces = [(0.0, s0, 0.0, h), (s0 + w, L, 0.0, h), (s0, s0 + w, 0.0, sill), (s0, s0 + w, sill + wh, h)]
            window.update(resolved={"along_m": [s0, s0 + w], "z_m": [sill, sill + wh]})
        else:
            pieces = [(0.0, L, 0.0, h)]
        for a0, a1, z0, z1 in pieces:
            if a1 - a0 < 1e-3 or z1 - z0 < 1e-3:
                continue
            V, F, uv = _quad(a + u * a0 + up * z0, u * (a1 - a0), up * (z1 - z0), wall_repeat, flip=True)
            uv = uv + np.array([a0, z0], np.float32) / wall_repeat
            walls.append((V, F, uv))
    return floor, _merge(walls), ceiling


def box_corner_uvs(vertices: np.ndarray, faces: np.ndarray, repeat: float) -> np.ndarray:
    """(F, 3, 2) planar texture coordinates per triangle corner, projected along each face's dominant
    normal axis (a box-mapped texture for meshes without uvs, e.g. the support)."""
    V = np.asarray(vertices, np.float64)[np.asarray(faces)]
    n = np.cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
    ax = np.abs(n).argmax(1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[ax]  # the two other axes
    uv = np.take_along_axis(V, keep[:, None, :].repeat(3, 1), 2)
    return (uv / repeat).astype(np.float32)


# ----------------------------------------------------------------------------------- colour temperature
def cct_rgb(kelvin: float) -> np.ndarray:
    """(3,) linear sRGB of a blackbody at `kelvin` (Planckian locus approximation of Kim et al. 2002),
    scaled to luminance 1."""
    T = float(np.clip(kelvin, 1667.0, 25000.0))
    if T <= 4000:
        x = -0.2661239e9 / T ** 3 - 0.2343589e6 / T ** 2 + 0.8776956e3 / T + 0.179910
    else:
        x = -3.0258469e9 / T ** 3 + 2.1070379e6 / T ** 2 + 0.2226347e3 / T + 0.240390
    if T <= 2222:
        y = -1.1063814 * x ** 3 - 1.34811020 * x ** 2 + 2.18555832 * x - 0.20219683
    elif T <= 4000:
        y = -0.9549476 * x ** 3 - 1.37418593 * x ** 2 + 2.09137015 * x - 0.16748867
    else:
        y = 3.0817580 * x ** 3 - 5.87338670 * x ** 2 + 3.75112997 * x - 0.37001483
    XYZ = np.array([x / y, 1.0, (1 - x - y) / y])
    M = np.array([[3.2406, -1.5372, -0.4986], [-0.9689, 1.8758, 0.0415], [0.0557, -0.2040, 1.0570]])
    rgb = np.clip(M @ XYZ, 0.0, None)
    return rgb / (0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2])


def _sun_to_world(direction: np.ndarray) -> np.ndarray:
    """(4, 4) whose z axis points towards the sun (the scenes.scene.Light convention)."""
    z = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.999 else np.array([1.0, 0, 0])
    x /= np.linalg.norm(x)
    M = np.eye(4)
    M[:3, 0], M[:3, 1], M[:3, 2] = x, np.cross(z, x), z
    return M


# ----------------------------------------------------------------------------------- apply
def _texture(kind: str, seed: int, out_dir: Path, name: str, **kw) -> tuple[str, dict]:
    from scenes.textures import save_png, surface

    key = hashlib.sha1(json.dumps([kind, seed, kw], sort_keys=True, default=str).encode()).hexdigest()[:10]
    path = out_dir / f"{name}_{kind}_{key}.png"
    img, params = surface(kind, seed, **kw)
    if not path.is_file():
        save_png(img, path)
    return str(path), params


def apply_appearance(scene: AnimatedScene, look: dict, texture_dir=None) -> AnimatedScene:
    """Fit a look to a scene and set materials, lights and the room (in place; returns the scene).
    Writes its textures into texture_dir (reused when already there). The studio look only records
    itself. The fitted choices go into look (room box, light placements) and scene.metadata["appearance"]."""
    look = copy.deepcopy(look)
    check_style(look["style"])
    if look.get("distractors"):
        _add_distractors(scene, look["distractors"])
    if look["style"] == "studio":
        scene.metadata["appearance"] = look
        return scene
    if texture_dir is None:
        from scenes.textures import cache_dir

        texture_dir = cache_dir() / "looks" / f"{look['seed']:010d}"
    out = Path(texture_dir)
    out.mkdir(parents=True, exist_ok=True)
    meshes = [m for m in scene.meshes if m.segment != "ground"]  # the style's floor or ground replaces it
    content = scene_points(scene)
    third = [c for c in scene.cameras if not c.name.startswith("first")]
    L = look["lighting"]
    lights: list[Light] = []
    new: list[MeshTrack] = []

    if L["kind"] == "outdoor":
        g = look["ground"]
        path, params = _texture(g["kind"], g["seed"], out, "ground")
        g["texture"] = params
        size = OUTDOOR_GROUND_M
        for cam in scene.cameras:  # the ground's far edge inside the far clip: no gap under the horizon
            cam.far = max(cam.far, 1.5 * size)
        c = content[:, :2].mean(0) if len(content) else np.zeros(2)
        V, F, uv = _quad((c[0] - size / 2, c[1] - size / 2, 0), (size, 0, 0), (0, size, 0), params["repeat_m"])
        new.append(MeshTrack("ground", F, V, segment="ground", uvs=uv,
                             material=Material(color=(0.5, 0.5, 0.5), texture=path, roughness=0.9,
                                               bsdf={"type": "diffuse"})))
    else:
        r = look["room"]
        box, grown = fit_room(r["size_m"], r["offset"], content, third)
        r["box"] = [round(v, 4) for v in box]
        r["grown"] = grown
        fpath, fparams = _texture(r["floor"]["kind"], r["floor"]["seed"], out, "floor")
        wpath, wparams = _texture(r["walls"]["kind"], r["walls"]["seed"], out, "walls")
        cpath, cparams = _texture("plaster", r["ceiling"]["seed"], out, "ceiling", color=r["ceiling"]["color"])
        r["floor"]["texture"], r["walls"]["texture"], r["ceiling"]["texture"] = fparams, wparams, cparams
        window = L.get("window")
        floor, walls, ceiling = room_meshes(box, fparams["repeat_m"], wparams["repeat_m"], window)
        floor_rough = {"wood": 0.5, "tiles": 0.35, "carpet": 0.95, "concrete": 0.7}.get(fparams["kind"], 0.7)
        new.append(MeshTrack("ground", floor[1], floor[0], segment="ground", uvs=floor[2],
                             material=Material(color=(0.5, 0.5, 0.5), texture=fpath, roughness=floor_rough,
                                               bsdf={"type": "principled", "roughness": floor_rough,
                                                     "specular": 0.3})))
        new.append(MeshTrack("room_walls", walls[1], walls[0], segment="background", uvs=walls[2],
                             material=Material(color=(0.8, 0.8, 0.8), texture=wpath, roughness=0.85,
                                               bsdf={"type": "diffuse"})))
        new.append(MeshTrack("room_ceiling", ceiling[1], ceiling[0], segment="background", uvs=ceiling[2],
                             material=Material(color=(0.9, 0.9, 0.9), texture=cpath, roughness=0.9,
                                               bsdf={"type": "diffuse"})))
        x0, x1, y0, y1, h = box
        cl = L.get("ceiling_lights")
        if cl:
            nx, ny = cl["grid"]
            c = content[:, :2].mean(0) if len(content) else np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            sp, half = float(cl["spacing_m"]), float(cl["size_m"]) / 2
            rgb = cct_rgb(cl["cct_k"])
            placed = []
            for i in range(nx):
                for j in range(ny):
                    p = c + sp * np.array([i - (nx - 1) / 2, j - (ny - 1) / 2])
                    p = np.clip(p, [x0 + half + 0.05, y0 + half + 0.05], [x1 - half - 0.05, y1 - half - 0.05])
                    M = np.eye(4)
                    M[:3, 3] = [p[0], p[1], h - 0.01]
                    # the same power whatever the size: radiance ~ 1 / area (large panels: fewer fireflies)
                    lights.append(Light(kind="area", intensity=12.0 * (0.6 / float(cl["size_m"])) ** 2,
                                        color=tuple(float(v) for v in rgb), to_world=M, size=float(cl["size_m"])))
                    placed.append([round(float(p[0]), 3), round(float(p[1]), 3), round(h - 0.01, 3)])
            cl["centres"] = placed
            cl["color_linear"] = rgb.round(4).tolist()
    sun = L.get("sun")
    if sun:
        el = np.radians(sun["elevation_deg"])
        if L["kind"] == "window":
            # towards the sun: out through the window wall (its outward normal), turned by the azimuth offset
            outward = [np.array([0, -1.0]), np.array([1.0, 0]), np.array([0, 1.0]), np.array([-1.0, 0])][L["window"]["wall"]]
            a = np.radians(sun["azimuth_deg"])
            hd = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ outward
        else:
            a = np.radians(sun["azimuth_deg"])
            hd = np.array([np.cos(a), np.sin(a)])
        d = np.array([np.cos(el) * hd[0], np.cos(el) * hd[1], np.sin(el)])
        sun["direction"] = d.round(5).tolist()
        # through a window the sun is dimmed (SUN_THROUGH_WINDOW): at full strength a sunlit patch is
        # hundreds of times brighter than the room, beyond any exposure
        sun["sun_scale"] = 1.0 if L["kind"] == "outdoor" else SUN_THROUGH_WINDOW
        lights.append(Light(kind="sunsky", intensity=1.0, to_world=_sun_to_world(d),
                            params={"turbidity": float(sun["turbidity"]), "sun_scale": sun["sun_scale"]}))
        if L["kind"] == "window":  # the sky's light through the pane, sampled directly (a light portal)
            w = L["window"]["resolved"]
            x0, x1, y0, y1, h = look["room"]["box"]
            k = L["window"]["wall"]
            start = [np.array([x0, y0]), np.array([x1, y0]), np.array([x1, y1]), np.array([x0, y1])][k]
            along = [np.array([1.0, 0]), np.array([0, 1.0]), np.array([-1.0, 0]), np.array([0, -1.0])][k]
            mid_a, mid_z = np.mean(w["along_m"]), np.mean(w["z_m"])
            M = np.eye(4)
            M[:2, 3] = start + along * mid_a
            M[2, 3] = mid_z
            M[:3, 0] = np.r_[along, 0.0] * (w["along_m"][1] - w["along_m"][0])
            M[:3, 1] = np.array([0, 0, 1.0]) * (w["z_m"][1] - w["z_m"][0])
            M[:3, 2] = np.r_[outward, 0.0]  # emits along -z: into the room
            if np.linalg.det(M[:3, :3]) < 0:
                M[:3, 0] *= -1
            sky = np.array([0.75, 0.85, 1.0])
            lights.append(Light(kind="portal", intensity=PORTAL_RADIANCE, color=tuple(float(c) for c in sky), to_world=M, size=1.0))
    support_kind = ((scene.metadata.get("placement") or {}).get("support") or {}).get("kind")
    for m in meshes:
        if m.segment == "support":
            _support_part_material(m, look, out, support_kind)
        elif m.segment == "object":
            _object_mat(m, look["object"])
        elif m.segment == "body":
            _body_material(m, look["body"], out)
    scene.meshes = new + meshes
    scene.lights = lights
    scene.metadata["appearance"] = look
    return scene


def _add_distractors(scene: AnimatedScene, d: dict) -> None:
    """Place the look's distractors on the scene's furniture top (scenes.distractors), after the
    scene's other meshes; their record goes into d (placed, dropped)."""
    from scenes.distractors import place_distractors

    tracks, record = place_distractors(scene, d)
    for t, p in zip(tracks, record["placed"]):
        if d.get("materials"):
            _object_mat(t, d["materials"][p["slot"]])
    d.update(record)
    scene.meshes.extend(tracks)


def _support_part_material(m: MeshTrack, look: dict, out: Path, kind: Optional[str]) -> None:
    """A support part's material: a pedestal takes look["support"]; a piece of furniture (kind: its
    scene.metadata placement support kind) the material of the track's role (scenes.build.support_tracks
    names) from look["furniture"], "match" meaning the top's."""
    fur = look.get("furniture")
    if fur is None or kind in (None, "pedestal"):
        _support_material(m, look["support"], out)
        return
    role = m.name[len("support_"):] if m.name.startswith("support_") else "top"
    s = fur.get(role, {"kind": "match"})
    if s.get("kind") == "match":
        s = fur["top"]
    _support_material(m, s, out)


def _support_material(m: MeshTrack, s: dict, out: Path) -> None:
    if s["kind"] == "wood":
        path, params = _texture("wood", s["seed"], out, "support")
        s["texture"] = params
        m.corner_uvs = box_corner_uvs(m.vertices, m.faces, params["repeat_m"] / 2)
        m.material = Material(color=(0.5, 0.4, 0.3), texture=path, roughness=0.5,
                              bsdf={"type": "principled", "roughness": 0.5, "specular": 0.4})
    elif s["kind"] == "stone":
        path, params = _texture("concrete", s["seed"], out, "support")
        s["texture"] = params
        r = float(s["roughness"])
        m.corner_uvs = box_corner_uvs(m.vertices, m.faces, params["repeat_m"] / 2)
        m.material = Material(color=(0.5, 0.5, 0.5), texture=path, roughness=r,
                              bsdf={"type": "principled", "roughness": r, "specular": 0.5})
    elif s["kind"] == "metal":
        r = float(s["roughness"])
        m.material = Material(color=(0.8, 0.8, 0.8), roughness=r, bsdf={"type": "conductor", "material": s["metal"],
                                                                           "roughness": r})
    else:  # painted, laminate
        m.material = Material(color=tuple(float(c) for c in _linear(s["color"])), roughness=float(s["roughness"]),
                              bsdf={"type": "principled", "roughness": float(s["roughness"]), "specular": 0.5})


def _linear(srgb) -> np.ndarray:
    from scenes.textures import srgb_to_linear

    return srgb_to_linear(np.asarray(srgb, np.float64))


def _object_mat(m: MeshTrack, o: dict) -> None:
    if m.material.texture and m.uvs is not None:  # the object's own texture, with a drawn gloss
        o["texture"] = "own"
        r = float(o.get("roughness", 0.4))
        m.material = Material(color=m.material.color, texture=m.material.texture, roughness=r,
                              bsdf={"type": "principled", "roughness": max(r, 0.2), "specular": 0.5})
        return
    kind = o["kind"]
    col = tuple(float(c) for c in _linear(o.get("color", (0.8, 0.8, 0.8))))
    if kind == "plastic":
        bsdf = {"type": "plastic", "roughness": o["roughness"]}
    elif kind == "painted_metal":
        bsdf = {"type": "principled", "roughness": o["roughness"], "specular": 0.6, "clearcoat": 0.6,
                "metallic": 0.1}
    elif kind == "ceramic":
        bsdf = {"type": "principled", "roughness": o["roughness"], "specular": 0.5, "clearcoat": 1.0}
    else:
        bsdf = {"type": "conductor", "material": o["metal"], "roughness": o["roughness"]}
    m.material = Material(color=col, roughness=float(o["roughness"]), bsdf=bsdf)


def _body_material(m: MeshTrack, b: dict, out: Path) -> None:
    from scenes.textures import anny_atlas, atlas_matches, paint_body, save_png

    skin = np.asarray(b["skin_srgb"], np.float64)
    rough = float(b["skin_roughness"])
    atlas = None
    if m.num_vertices() == 13718:
        try:
            atlas = anny_atlas()
        except Exception as exc:  # no anny package data here: plain skin
            b["clothing"] = f"none ({type(exc).__name__}: {exc})"
    if atlas is None or not atlas_matches(atlas, m.faces):
        b.setdefault("clothing", "none (not an Anny mesh)")
        m.material = Material(color=tuple(float(c) for c in _linear(skin)), roughness=rough,
                              bsdf={"type": "principled", "roughness": rough, "specular": 0.35})
        return
    hand_faces = hand_triangles(m)
    key = hashlib.sha1(json.dumps([b, hashlib.sha1(hand_faces.tobytes()).hexdigest(), atlas.size],
                                  sort_keys=True, default=str).encode()).hexdigest()[:10]
    albedo_path, rough_path = out / f"body_{key}.png", out / f"body_{key}_roughness.png"
    if not (albedo_path.is_file() and rough_path.is_file()):
        albedo, rmap, _ = paint_body(atlas, b["outfit"], skin, hand_faces=hand_faces)
        rmap = np.where(rmap == 0.55, rough, rmap)
        save_png(albedo, albedo_path)
        save_png(rmap, rough_path)
    b["clothing"] = "painted"
    m.corner_uvs = atlas.corner_uvs
    m.material = Material(color=tuple(float(c) for c in _linear(skin)), texture=str(albedo_path), roughness=rough,
                          bsdf={"type": "principled", "roughness_texture": str(rough_path), "specular": 0.35})


def hand_triangles(m: MeshTrack) -> np.ndarray:
    """Indices of the triangles with a vertex in a hand segment (left_hand / right_hand)."""
    if m.vertex_segments is None:
        return np.zeros(0, np.int64)
    seg = np.asarray(m.vertex_segments)
    hand = np.isin(seg, [SEGMENT_IDS["left_hand"], SEGMENT_IDS["right_hand"]])
    return np.nonzero(hand[np.asarray(m.faces)].any(1))[0].astype(np.int64)


__all__ = ["DEFAULT_APPEARANCE", "STYLES", "THIRD_PERSON", "appearance_seed", "apply_appearance", "camera_options",
           "camera_rng", "cct_rgb", "check_style", "fit_room", "inside_room", "look_for", "recorded_settings", "resolve_ranges", "recorded_style",
           "room_meshes",
           "sample_appearance"]
