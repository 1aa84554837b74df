"""Object loading: mesh files or libraries -> SceneObject in SAGA's canonical frame.

Canonical frame (SAGA centres object points "at the geometry center of the object"):
- metres (millimetre files are detected by size and scaled, see `detect_units`);
- the source orientation is kept (YCB/HO3D files are z up), only translated so the
  axis-aligned bounding-box centre is the origin. The box centre, not the vertex
  mean, so the frame does not depend on how finely the scan is tessellated;
- `height_offset` = distance from the canonical origin down to the lowest point
  (= half the z extent). An object placed with its origin at height h above the
  ground has its bottom at z = h - height_offset; SAGA's object height t_O is h.

Surface points: `trimesh.sample.sample_surface` (area-weighted uniform sampling of
faces, then uniform barycentric points) seeded with `seed`; each normal is the
normal of the face the point lies on. Same mesh + seed -> bit-identical points.
"""
from __future__ import annotations

import hashlib
import re
import warnings as _warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import numpy as np
import trimesh

MESH_EXTENSIONS = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
MAX_EXTENT_M = 1.0  # objects over 1 m or under 1 cm are rejected (the paper grasps handheld objects)
MIN_EXTENT_M = 0.01
MIN_HULL_VOLUME_M3 = 1e-8  # 10 mm^3: anything flatter is a degenerate (zero-volume) mesh
# preferred mesh file inside an object folder, in order (HO3D, YCB google_16k, YCB flat)
_PREFERRED = (
    "textured_simple.obj",
    "google_16k/textured.obj",
    "google_16k/nontextured.ply",
    "nontextured.ply",
    "textured.obj",
    "poisson/textured.obj",
    "tsdf/textured.obj",
)
_SKIP_NAMES = ("vhacd", "collision", "convex")  # convex decompositions are not the object's surface


class ObjectError(Exception):
    """A file or folder that cannot be used as an object; says which and why."""

    def __init__(self, path: Union[str, Path], reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


@dataclass
class SceneObject:
    id: str
    source: str  # file it came from ("builtin:<id>" for the procedural library)
    mesh: trimesh.Trimesh  # canonical frame, geometry only (vertices merged, repaired)
    vertices: np.ndarray  # (V, 3) float32 = mesh.vertices
    faces: np.ndarray  # (F, 3) int32 = mesh.faces
    points: np.ndarray  # (N, 3) float32 surface samples (N = 2048 by default)
    normals: np.ndarray  # (N, 3) float32 unit outward normals at `points`
    color: tuple[float, float, float]  # linear RGB albedo hint
    watertight: bool
    units: str  # units found in the file: "m" or "mm"
    scale: float  # file units -> metres (1.0 or 0.001)
    source_to_canonical: np.ndarray  # (4, 4) float64, file coordinates -> canonical metres
    height_offset: float  # canonical origin to lowest point, metres
    mesh_hash: str  # sha1 of canonical vertices (float32) + faces (int32) bytes
    seed: int = 0
    # Textured render mesh (same canonical frame; vertices split at UV seams), when the file has UVs.
    visual_vertices: Optional[np.ndarray] = None  # (Vv, 3) float32
    visual_faces: Optional[np.ndarray] = None  # (Fv, 3) int32
    uvs: Optional[np.ndarray] = None  # (Vv, 2) float32
    texture: Optional[str] = None  # diffuse image path (from the OBJ's MTL map_Kd)
    warnings: list[str] = field(default_factory=list)  # e.g. "not watertight after repair"

    @property
    def extents(self) -> np.ndarray:
        """(3,) bounding-box size in metres."""
        return (self.vertices.max(0) - self.vertices.min(0)).astype(np.float64)

    @property
    def volume(self) -> float:
        return float(abs(self.mesh.volume)) if self.watertight else float(self.mesh.convex_hull.volume)


def detect_units(max_extent: float) -> tuple[str, float]:
    """Units of a file from its largest bounding-box side (in file units).

    <= 1 (allowing 1.5 for slack): metres; >= 10: millimetres (1 cm .. 1 m objects
    are 10 .. 1000 mm). In between is an object over 1 m in metres, or under 1 cm in
    millimetres: both are rejected by the size check, so metres is returned.
    """
    if max_extent >= 10.0:
        return "mm", 1e-3
    return "m", 1.0


def _mtl_texture(obj_path: Path) -> Optional[str]:
    """The first map_Kd of the OBJ's material library, as an existing absolute path."""
    try:
        text = obj_path.read_text(errors="ignore")
    except OSError:
        return None
    for mtl_name in re.findall(r"^\s*mtllib\s+(.+?)\s*$", text, flags=re.M):
        mtl = obj_path.parent / mtl_name
        if not mtl.is_file():
            continue
        for tex in re.findall(r"^\s*map_Kd\s+(?:-\S+\s+\S+\s+)*(.+?)\s*$", mtl.read_text(errors="ignore"), flags=re.M):
            p = (mtl.parent / tex).resolve()
            if p.is_file():
                return str(p)
    return None


def _default_color(object_id: str) -> tuple[float, float, float]:
    h = hashlib.sha1(object_id.encode()).digest()
    return tuple(float(0.25 + 0.6 * b / 255.0) for b in h[:3])


def _embedded_texture(mesh: trimesh.Trimesh, path: Path) -> Optional[str]:
    """A texture image embedded in the file (glTF/GLB, or a PLY's TextureFile) written once to the cache, as a path.

    Cache: $SAGA_CACHE/textures or ~/.cache/saga/textures, keyed by the file's content hash
    (the user's object folder is never written to)."""
    if path.suffix.lower() == ".ply":
        with open(path, "rb") as fh:  # a PLY names its image in a header comment, else it has none:
            if b"TextureFile" not in fh.read(4096):  # trimesh's 2x2 grey placeholder is no texture
                return None
    mat = getattr(getattr(mesh, "visual", None), "material", None)
    img = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
    if img is None or getattr(mesh.visual, "uv", None) is None:
        return None
    import os

    root = Path(os.environ.get("SAGA_CACHE", Path.home() / ".cache" / "saga")) / "textures"
    digest = hashlib.sha1(path.read_bytes()).hexdigest()[:16]
    out = root / f"{path.stem}-{digest}.png"
    if not out.exists():
        root.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(".tmp.png")
        img.save(tmp)
        tmp.replace(out)
    return str(out)


def _read_mesh(path: Path) -> trimesh.Trimesh:
    try:
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise ObjectError(path, f"unreadable mesh file ({type(exc).__name__}: {exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise ObjectError(path, "no triangles in the file (empty mesh or point cloud)")
    return mesh


def object_from_mesh(
    mesh: trimesh.Trimesh,
    object_id: str,
    source: str,
    seed: int = 0,
    n_points: int = 2048,
    color: Optional[tuple[float, float, float]] = None,
    texture: Optional[str] = None,
    units: str = "auto",
) -> SceneObject:
    """Validate, scale, repair and centre a mesh; sample its surface points.

    units: "auto" (detect_units), "m" or "mm". Raises ObjectError naming `source`.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.all(np.isfinite(v)):
        raise ObjectError(source, "non-finite vertex coordinates")
    ext = v.max(0) - v.min(0)
    if units == "auto":
        units, scale = detect_units(float(ext.max()))
    else:
        scale = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}[units]
    ext_m = ext * scale
    if ext_m.max() > MAX_EXTENT_M:
        raise ObjectError(source, f"object is {ext_m.max():.2f} m across (> {MAX_EXTENT_M} m) in {units}; not a handheld object")
    if ext_m.max() < MIN_EXTENT_M:
        raise ObjectError(source, f"object is {ext_m.max() * 100:.2f} cm across (< {MIN_EXTENT_M * 100:.0f} cm) in {units}")

    # geometry copy: UV seams merged so watertightness is about the surface, not the texture atlas
    geo = trimesh.Trimesh(v * scale, np.asarray(mesh.faces), process=False)
    geo.remove_unreferenced_vertices()
    if not geo.is_watertight:
        # only when needed: merging near-duplicate vertices of a closed scan can collapse faces
        geo.merge_vertices(merge_tex=True, merge_norm=True)
        geo.update_faces(geo.nondegenerate_faces())
        geo.update_faces(geo.unique_faces())
        geo.remove_unreferenced_vertices()
    if len(geo.faces) == 0 or geo.area <= 0:
        raise ObjectError(source, "degenerate mesh (all triangles have zero area)")
    try:
        with np.errstate(all="ignore"), _warnings.catch_warnings():
            _warnings.simplefilter("ignore")  # a flat hull's centre of mass divides by zero
            hull_volume = float(geo.convex_hull.volume)
    except Exception:  # qhull fails on flat input
        hull_volume = 0.0
    if hull_volume < MIN_HULL_VOLUME_M3:
        raise ObjectError(source, f"zero-volume mesh (flat or degenerate; convex hull {hull_volume:.2e} m^3)")

    notes: list[str] = []
    if units == "mm":
        notes.append("millimetres detected by size; scaled to metres")
    if not geo.is_watertight:
        trimesh.repair.fill_holes(geo)
        trimesh.repair.fix_normals(geo)
        if geo.is_watertight:
            notes.append("repaired to watertight (holes filled)")
        else:
            notes.append("not watertight after repair: inside tests must use a voxel fallback")
    elif geo.volume < 0:
        geo.invert()  # inward-facing winding
    watertight = bool(geo.is_watertight)
    if watertight and geo.volume <= 0:
        raise ObjectError(source, "zero-volume mesh (watertight but encloses no volume)")

    centre = 0.5 * (geo.bounds[0] + geo.bounds[1])
    geo.apply_translation(-centre)
    S = np.diag([scale, scale, scale, 1.0])
    S[:3, 3] = -centre
    points, face_idx = trimesh.sample.sample_surface(geo, n_points, seed=seed)
    normals = geo.face_normals[face_idx]

    vertices = np.ascontiguousarray(geo.vertices, dtype=np.float32)
    faces = np.ascontiguousarray(geo.faces, dtype=np.int32)
    digest = hashlib.sha1(vertices.tobytes() + faces.tobytes()).hexdigest()

    visual_vertices = visual_faces = uvs = None
    uv = getattr(mesh.visual, "uv", None)
    if uv is not None and len(uv) == len(mesh.vertices):
        visual_vertices = (v * scale - centre).astype(np.float32)
        visual_faces = np.asarray(mesh.faces, dtype=np.int32)
        uvs = np.asarray(uv, dtype=np.float32)
    else:
        texture = None
    if color is None:
        color = _mesh_color(mesh) or _default_color(object_id)
    return SceneObject(
        id=object_id, source=source, mesh=geo, vertices=vertices, faces=faces,
        points=np.asarray(points, dtype=np.float32), normals=np.asarray(normals, dtype=np.float32),
        color=tuple(float(c) for c in color), watertight=watertight, units=units, scale=scale,
        source_to_canonical=S, height_offset=float(-geo.bounds[0, 2]), mesh_hash=digest, seed=seed,
        visual_vertices=visual_vertices, visual_faces=visual_faces, uvs=uvs, texture=texture, warnings=notes,
    )


def _mesh_color(mesh: trimesh.Trimesh) -> Optional[tuple[float, float, float]]:
    """Mean vertex/face colour as linear RGB, if the file had explicit colours."""
    vis = mesh.visual
    if getattr(vis, "kind", None) not in ("vertex", "face"):
        return None
    rgb = np.asarray(vis.vertex_colors if vis.kind == "vertex" else vis.face_colors, dtype=np.float64)[:, :3] / 255.0
    srgb = rgb.mean(0)
    lin = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    return tuple(float(c) for c in lin)


def load_object(path: Union[str, Path], seed: int = 0, n_points: int = 2048, object_id: Optional[str] = None,
                units: str = "auto") -> SceneObject:
    """One mesh file -> SceneObject (id = file stem unless given). Raises ObjectError."""
    path = Path(path)
    if not path.exists():
        raise ObjectError(path, "file does not exist")
    if path.is_dir():
        found = find_mesh_in_folder(path)
        if found is None:
            raise ObjectError(path, f"no mesh file ({', '.join(MESH_EXTENSIONS)}) in this folder")
        return load_object(found, seed, n_points, object_id or path.name, units)
    if path.suffix.lower() not in MESH_EXTENSIONS:
        raise ObjectError(path, f"not a mesh file (extension {path.suffix!r}; expected one of {', '.join(MESH_EXTENSIONS)})")
    if path.stat().st_size == 0:
        raise ObjectError(path, "empty file")
    mesh = _read_mesh(path)
    texture = _mtl_texture(path) if path.suffix.lower() == ".obj" else _embedded_texture(mesh, path)
    return object_from_mesh(mesh, object_id or path.stem, str(path), seed, n_points, texture=texture, units=units)


def load_builtin(seed: int = 0, n_points: int = 2048, ids: Optional[list[str]] = None) -> list[SceneObject]:
    """The procedural library (scenes/procedural.py) as SceneObjects."""
    from scenes.procedural import BUILTIN, make_builtin

    return [
        object_from_mesh(make_builtin(k), k, f"builtin:{k}", seed, n_points, color=BUILTIN[k][1], units="m")
        for k in (ids or list(BUILTIN))
    ]


def find_mesh_in_folder(folder: Path) -> Optional[Path]:
    """The object's mesh inside one object folder (HO3D/YCB names first, then any single mesh)."""
    for rel in _PREFERRED:
        if (folder / rel).is_file():
            return folder / rel
    cands = sorted(
        p for p in folder.rglob("*")
        if p.is_file() and p.suffix.lower() in MESH_EXTENSIONS and not any(s in p.name.lower() for s in _SKIP_NAMES)
    )
    return cands[0] if cands else None


def discover_objects(root: Union[str, Path]) -> tuple[list[tuple[str, Path]], list[ObjectError]]:
    """(id, mesh path) of every object under root, plus folders that hold no mesh.

    Layouts: HO3D `<root>/models/<id>/textured_simple.obj` or `<root>/<id>/textured_simple.obj`;
    YCB `<root>/<id>/google_16k/{textured.obj,nontextured.ply}` or `<root>/<id>/nontextured.ply`;
    flat `<root>/<id>.<ext>`. Raises ObjectError when root is missing or holds nothing usable.
    """
    root = Path(root)
    if not root.exists():
        raise ObjectError(root, "object folder does not exist")
    if root.is_file():
        return [(root.stem, root)], []
    base = root / "models" if (root / "models").is_dir() else root
    found: list[tuple[str, Path]] = []
    errors: list[ObjectError] = []
    seen: dict[str, Path] = {}
    for entry in sorted(base.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.is_dir():
            mesh = find_mesh_in_folder(entry)
            if mesh is None:
                errors.append(ObjectError(entry, "object folder holds no mesh file"))
                continue
            oid = entry.name
        elif entry.suffix.lower() in MESH_EXTENSIONS:
            if any(s in entry.name.lower() for s in _SKIP_NAMES):
                continue
            mesh, oid = entry, entry.stem
        else:
            continue  # READMEs, textures, .mtl files
        if oid in seen:
            errors.append(ObjectError(mesh, f"duplicate object id {oid!r} (already from {seen[oid]}); skipped"))
            continue
        seen[oid] = mesh
        found.append((oid, mesh))
    if not found and not errors:
        raise ObjectError(root, f"empty object folder (no object folders or {', '.join(MESH_EXTENSIONS)} files)")
    return found, errors


def load_objects(root: Union[str, Path], seed: int = 0, n_points: int = 2048) -> tuple[list[SceneObject], list[ObjectError]]:
    """All usable objects of a library; bad files are returned as errors and skipped.

    root: "builtin" for the procedural library, a folder in any supported layout, or one
    mesh file. Raises ObjectError only when root itself is missing or empty.
    """
    if str(root) == "builtin":
        return load_builtin(seed, n_points), []
    found, errors = discover_objects(root)
    objects: list[SceneObject] = []
    for oid, path in found:
        try:
            objects.append(load_object(path, seed, n_points, object_id=oid))
        except ObjectError as exc:
            errors.append(exc)
    return objects, errors
