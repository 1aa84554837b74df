"""Grasp-stability physics of generated sequences: inputs for saga.physics, and summaries.

At the grasp frame (a sequence's last frame) the grasping hand and forearm become one convex
hull per bone: each body vertex belongs to the bone with its largest skinning weight, and the
hand's bones (wrist, metacarpals, fingers) and the forearm's (lowerarm01, lowerarm02) are kept.
The object's collision geometry is a CoACD convex decomposition of its mesh (Wei et al.,
SIGGRAPH 2022), computed in the object's own frame and cached on disk; its mass follows from
DENSITY, capped at MAX_MASS, with the centre of mass and inertia of the watertight mesh.
saga.physics.simulate_grasp then runs the static, squeeze and lift tests (docs/physics.md).

Entry points:
  physics_for_sequence(m, meta, friction=1.0, cache_dir=None) -> row     one sequence (motion.npz dict + meta)
  physics_for_bodies(body_vertices, dominant_bone, bone_labels, ...) -> rows   grasps of one object
  summarize_physics(rows) -> dict                                        hold / lift rates per object
  format_physics(summary) -> str                                         the summary as a text table
Every failure (no or broken mesh, NaN input, an exploding simulation) becomes a row with a status
and a reason; none raises.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from saga.physics import DENSITY, MAX_MASS
# CoACD (approximate convex decomposition) for objects whose convex hull is not already close
# (HULL_TOL_M), tuned on YCB scans for hand contact at a few seconds per object: concavity 0.06,
# no merging of the parts afterwards (CoACD's merge down to a part cap took three quarters of its
# time, 13 of 18 s on the YCB cups, and left a coarser fit), a shallow tree search, the mesh first
# simplified to 2 mm (manifold3d). docs/physics.md has the part counts, fit and timings.
COACD_PARAMS = dict(threshold=0.06, merge=False, max_convex_hull=-1, resolution=500, mcts_iterations=20,
                    mcts_nodes=5, mcts_max_depth=1, seed=0)
SIMPLIFY_M = 0.002
DEEP_OVERLAP_M = 0.005  # summaries count the holds of grasps that start more than this deep in the object
HULL_TOL_M = 0.003  # a convex object: its hull is within 3 mm of its surface (CoACD's own residual on YCB)
_CACHE_VERSION = 1
_VERTEX_TOL = 1e-5  # m: the same mesh re-read from a sequence (float32 world coordinates)


def default_cache_dir() -> Path:
    """$SAGA_CACHE/coacd, else ~/.cache/saga-synth/coacd."""
    root = os.environ.get("SAGA_CACHE")
    return (Path(root) if root else Path.home() / ".cache" / "saga-synth") / "coacd"


# --- convex decomposition (cached) --------------------------------------------------------------
def _hull_is_enough(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether the mesh's convex hull alone stays within HULL_TOL_M of the mesh (4000 points sampled
    on the hull): then it is the one part (a ball, a Rubik's cube), and CoACD, which would keep
    cutting at small surface grooves up to its part cap (26 s for the Rubik's cube), is skipped."""
    import trimesh

    from saga.geometry.mesh_query import mesh_signed_distance

    hull = trimesh.Trimesh(vertices, faces, process=False).convex_hull
    pts, _ = trimesh.sample.sample_surface(hull, 4000, seed=0)
    d = mesh_signed_distance(vertices, faces, pts, max_dist=2 * HULL_TOL_M)
    return bool(np.isfinite(d).all() and np.abs(d).max() <= HULL_TOL_M)


def _decompose(vertices: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    import coacd

    try:
        if _hull_is_enough(vertices, faces):
            return [np.asarray(vertices, np.float64)]
    except Exception:  # noqa: BLE001 - a mesh the distance query cannot take: decompose it
        pass
    coacd.set_log_level("error")
    v, f, mode = vertices, faces, "on"  # CoACD's own manifold remeshing for meshes manifold3d refuses
    try:
        import manifold3d as mf

        man = mf.Manifold(mf.Mesh(vert_properties=np.asarray(vertices, np.float32),
                                  tri_verts=np.asarray(faces, np.uint32)))
        if man.status() == mf.Error.NoError and not man.is_empty():
            out = man.simplify(SIMPLIFY_M).to_mesh()
            v, f, mode = np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts), "off"
    except Exception:  # noqa: BLE001 - not a manifold: decompose the mesh as it is
        pass
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(v, np.float64), np.asarray(f, np.int64)),
                            preprocess_mode=mode, **COACD_PARAMS)
    return [np.asarray(p[0], np.float64) for p in parts if len(p[0]) >= 4]


def _coacd_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("coacd")
    except PackageNotFoundError:
        return "?"


def convex_parts(vertices: np.ndarray, faces: np.ndarray, cache_dir: Optional[Path] = None
                 ) -> tuple[list[np.ndarray], dict]:
    """CoACD convex parts of a mesh (V, 3), (F, 3) -> (parts [(Ni, 3) vertices, same frame], info
    {cached: bool, seconds, cpu_seconds}). Cached by content: the key hashes the faces, the vertex
    count and the CoACD settings and version, and a cached entry is used when its vertices agree within 10 um
    (a mesh read back from a sequence's float32 world coordinates is the same mesh)."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    h = hashlib.sha1()
    h.update(faces.tobytes())
    h.update(repr((_CACHE_VERSION, len(vertices), sorted(COACD_PARAMS.items()), SIMPLIFY_M, _coacd_version())).encode())
    folder = root / h.hexdigest()[:20]
    t0, c0 = time.perf_counter(), time.process_time()
    if folder.is_dir():
        for f in sorted(folder.glob("*.npz")):
            try:
                with np.load(f) as z:
                    if z["vertices"].shape == vertices.shape and np.abs(z["vertices"] - vertices).max() <= _VERTEX_TOL:
                        parts = np.split(z["points"], z["offsets"][1:-1])
                        return [p.astype(np.float64) for p in parts], {
                            "cached": True, "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0}
            except Exception:  # noqa: BLE001 - a half-written or foreign file: recompute
                continue
    parts = _decompose(vertices, faces)
    info = {"cached": False, "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0}
    if parts:
        try:  # atomic: workers may share the cache
            folder.mkdir(parents=True, exist_ok=True)
            name = hashlib.sha1(np.ascontiguousarray(vertices).tobytes()).hexdigest()[:16]
            fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, vertices=vertices, points=np.concatenate(parts),
                         offsets=np.cumsum([0] + [len(p) for p in parts]))
            os.replace(tmp, folder / f"{name}.npz")
        except OSError:
            pass  # a read-only cache only costs time
    return parts, info


# --- bodies -------------------------------------------------------------------------------------
def dominant_bones(m: dict) -> np.ndarray:
    """(V,) the bone with each vertex's largest skinning weight: from the sequence's own rig
    (skin_indices / skin_weights (V, K)) when it has one, else Anny's (saga.body.model.BodyModel)."""
    if "skin_indices" in m and "skin_weights" in m:
        idx, w = np.asarray(m["skin_indices"]), np.asarray(m["skin_weights"])
        return idx[np.arange(len(idx)), w.argmax(1)].astype(np.int64)
    from saga.body.model import default_body

    return default_body("cpu").skin_weights.argmax(1).cpu().numpy().astype(np.int64)


def _row(**kw) -> dict:
    from saga.physics import PhysicsConfig

    failed = {"held": False, "displacement_m": float("nan"), "rotation_deg": float("nan"), "touching": False}
    row = {"id": None, "object": None, "status": "ok", "reason": "", "hand": None,
           "friction": PhysicsConfig().friction}
    row.update(kw)
    if row["status"] != "ok":
        for t in ("static", "squeeze", "lift"):
            row.setdefault(t, {**failed, "status": row["status"], "reason": row["reason"]})
    return row


def _object_parts(object_vertices, object_faces, object_pose, cache_dir, density, max_mass):
    """-> (world parts, mass properties in the world, info) for an object mesh given in the world."""
    from saga.physics import placed_object

    pose = np.eye(4) if object_pose is None else np.asarray(object_pose, np.float64)
    R, t = pose[:3, :3], pose[:3, 3]
    canon = (np.asarray(object_vertices, np.float64) - t) @ R  # R^T (v - t): the object's own frame
    parts, info = convex_parts(canon, object_faces, cache_dir)
    if not parts:
        raise ValueError("the convex decomposition returned no parts")
    world, mp = placed_object(parts, canon, object_faces, pose, density, max_mass)
    return world, mp, info


def _check_mesh(v, f) -> Optional[tuple[str, str]]:
    """(status, reason) when the object mesh cannot be used."""
    if v is None or f is None:
        return "no_mesh", "the sequence has no object mesh (object_vertices / object_faces)"
    v, f = np.asarray(v), np.asarray(f)
    if v.ndim != 2 or v.shape[-1] != 3 or len(v) < 4 or f.ndim != 2 or f.shape[-1] != 3 or len(f) < 4:
        return "bad_mesh", f"object mesh of {v.shape} vertices and {f.shape} faces"
    if not np.isfinite(v).all():
        return "bad_input", "NaN or infinite object vertices"
    if f.min() < 0 or f.max() >= len(v):
        return "bad_mesh", "object faces index vertices that do not exist"
    if np.ptp(v, axis=0).max() < 1e-4:
        return "bad_mesh", "object mesh is smaller than 0.1 mm"
    return None


def physics_for_bodies(body_vertices: np.ndarray, dominant_bone: np.ndarray, bone_labels: Sequence[str],
                       object_vertices: np.ndarray, object_faces: np.ndarray, object_pose: Optional[np.ndarray] = None,
                       side: str = "R", friction: float = 1.0, cache_dir: Optional[Path] = None,
                       density: float = DENSITY, max_mass: float = MAX_MASS, ids: Optional[Sequence] = None,
                       object_id: Optional[str] = None, lift: Optional[dict] = None) -> list[dict]:
    """The physics tests for B grasps of one object (one CoACD decomposition for all).

    body_vertices (B, V, 3) world, at the grasp; dominant_bone (V,) indices into bone_labels;
    object_vertices (Vo, 3) world (at object_pose (4, 4), the object's placement; None: the
    decomposition is cached in world coordinates), object_faces (Fo, 3); side 'R' | 'L': the hand;
    lift: {"height_m", "seconds"} of a generated lift (meta.json's "lift"): the lift test rises as
    high and as fast (default PhysicsConfig's 10 cm in 0.5 s).
    -> B rows as physics_for_sequence's."""
    from saga.physics import PhysicsConfig

    B = len(body_vertices)
    ids = list(ids) if ids is not None else [None] * B
    base = dict(object=object_id, hand={"R": "right", "L": "left"}.get(side, side), friction=float(friction))
    bad = _check_mesh(object_vertices, object_faces)
    if bad:
        return [_finite(_row(id=i, status=bad[0], reason=bad[1], **base)) for i in ids]
    t0 = time.perf_counter()
    try:
        parts, mp, info = _object_parts(object_vertices, object_faces, object_pose, cache_dir, density, max_mass)
    except Exception as exc:  # noqa: BLE001 - CoACD or the mass integral failed on this mesh
        return [_finite(_row(id=i, status="bad_mesh", reason=f"object mesh unusable: {type(exc).__name__}: {exc}",
                             **base)) for i in ids]
    t_parts = time.perf_counter() - t0
    cfg = PhysicsConfig(friction=float(friction))
    if lift:
        cfg = replace(cfg, lift_m=float(lift["height_m"]), lift_s=float(lift["seconds"]))
    rows = []
    for b in range(B):
        t1, c1 = time.perf_counter(), time.process_time()
        row = _row(id=ids[b], mass_kg=mp["mass"], mass_source=mp["source"], mass_capped=mp["capped"],
                   n_parts=len(parts), coacd_cached=info["cached"], **base)
        try:
            v = np.asarray(body_vertices[b], np.float64)
            if np.isfinite(v).all():
                row = _simulate_row(row, v, dominant_bone, bone_labels, side, parts, mp, cfg)
            else:
                row = _row(**{**row, "status": "bad_input", "reason": "NaN or infinite body vertices"})
        except Exception as exc:  # noqa: BLE001 - one grasp's failure is that grasp's row
            row = _row(**{**row, "status": "error", "reason": f"{type(exc).__name__}: {exc}"})
        sim_s = time.perf_counter() - t1
        row["seconds"] = {"coacd": info["seconds"] if b == 0 else 0.0, "object": t_parts if b == 0 else 0.0,
                          "simulate": sim_s, "simulate_cpu": time.process_time() - c1}
        rows.append(_finite(row))
    return rows


def _simulate_row(row: dict, v, dominant_bone, bone_labels, side, parts, mp, cfg) -> dict:
    from saga.physics import simulate_body_grasp

    res = simulate_body_grasp(v, dominant_bone, bone_labels, parts, mp, side, cfg)
    row = {**row, **{k: res[k] for k in ("static", "squeeze", "lift")}, "n_hulls": res["n_hulls"],
           "n_parts": res["n_parts"], "parts_dropped": res.get("parts_dropped", 0),
           "initial_gap_m": res["initial_gap_m"], "initial_overlap_m": res["initial_overlap_m"]}
    bad = [(k, res[k]) for k in ("static", "squeeze", "lift") if res[k]["status"] != "ok"]
    if bad:  # the row carries the first failing test's status; each test keeps its own
        row["status"] = bad[0][1]["status"]
        row["reason"] = "; ".join(f"{k}: {r['reason']}" for k, r in bad)
    return row


def _grasping_side(m: dict) -> str:
    """'R' or 'L': the hand nearer the object at the last frame (right on a tie or without hand ids)."""
    from scipy.spatial import cKDTree

    if "left_hand_ids" not in m or "right_hand_ids" not in m:
        return "R"
    pts = m.get("object_points")
    pts = np.asarray(pts if pts is not None else m["object_vertices"], np.float64)
    tree = cKDTree(pts)
    v = np.asarray(m["body_vertices"][-1], np.float64)
    dist = {}
    for s, k in (("R", "right"), ("L", "left")):
        ids = np.asarray(m[f"{k}_hand_ids"], np.int64)
        dist[s] = tree.query(v[ids])[0].min() if len(ids) else np.inf
    return "L" if dist["L"] < dist["R"] else "R"


def physics_for_sequence(m: dict, meta: dict, friction: float = 1.0, cache_dir: Optional[Path] = None) -> dict:
    """Does the sequence's grasp hold? The static, squeeze and lift tests at its grasp frame
    (meta["grasp_frame"], else the last frame); a sequence with a generated lift is lift-tested along it.

    m: the arrays of motion.npz (synth.sequence_io.read_motion): body_vertices (T, V, 3),
       object_vertices (Vo, 3), object_faces (Fo, 3), object_pose (4, 4), right_hand_ids /
       left_hand_ids, and skin_indices / skin_weights (V, K) when present (else Anny's weights);
    meta: meta.json (bone_labels; id and object are copied into the row).
    friction: sliding friction coefficient; cache_dir: CoACD cache (default default_cache_dir()).
    -> {id, object, status, reason, hand ('right'|'left'), friction,
        static / squeeze / lift: {held, displacement_m, rotation_deg, touching, status, reason},
        mass_kg, mass_source, mass_capped, n_parts, parts_dropped, n_hulls, initial_gap_m, initial_overlap_m,
        coacd_cached, seconds {coacd, object, simulate, simulate_cpu, total, total_cpu}} (wall clock;
        *_cpu: this process's CPU time, what one free core takes).
    status: "ok", "no_mesh", "bad_mesh", "bad_input" (NaN or missing arrays), "exploded" (some test's
    simulation blew up; that test's own status says which) or "error"; tests that could not run are
    not held. Never raises."""
    from synth.sequence_io import approach_view

    t0, c0 = time.perf_counter(), time.process_time()
    meta = meta or {}
    m = approach_view(m, meta)  # the grasp frame is its last
    base = dict(id=meta.get("id"), object=meta.get("object"), friction=float(friction))
    try:
        row = _sequence_row(m, meta, friction, cache_dir, base)
    except Exception as exc:  # noqa: BLE001 - a malformed sequence is its own row
        row = _row(status="error", reason=f"{type(exc).__name__}: {exc}", **base)
    row.setdefault("seconds", {}).update(total=time.perf_counter() - t0, total_cpu=time.process_time() - c0)
    return _finite(row)


def _sequence_row(m: dict, meta: dict, friction: float, cache_dir, base: dict) -> dict:
    if "body_vertices" not in m or np.asarray(m["body_vertices"]).ndim != 3 or len(m["body_vertices"]) == 0:
        return _row(status="bad_input", reason="the sequence has no body_vertices (T, V, 3)", **base)
    labels = meta.get("bone_labels")
    if not labels:
        from saga.body.model import default_body

        labels = default_body("cpu").bone_labels
    bad = _check_mesh(m.get("object_vertices"), m.get("object_faces"))
    if bad:
        return _row(status=bad[0], reason=bad[1], **base)
    last = np.asarray(m["body_vertices"][-1], np.float64)
    if not np.isfinite(last).all():
        return _row(status="bad_input", reason="NaN or infinite body vertices at the grasp frame", **base)
    dom = dominant_bones(m)
    if len(dom) != last.shape[0]:
        return _row(status="bad_input", reason=f"{len(dom)} skinning rows for {last.shape[0]} body vertices", **base)
    return physics_for_bodies(last[None], dom, labels, m["object_vertices"], m["object_faces"], m.get("object_pose"),
                              _grasping_side(m), friction, cache_dir, ids=[base["id"]], object_id=base["object"],
                              lift=meta.get("lift"))[0]


def _finite(o):
    """JSON-ready: NaN / inf floats (a test that did not run, no hull in reach) -> None."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (float, np.floating)):
        return float(o) if np.isfinite(o) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


# --- summaries ----------------------------------------------------------------------------------
def _dist(xs) -> dict:
    x = np.asarray([v for v in xs if v is not None and np.isfinite(v)], np.float64)
    if not len(x):
        return {"n": 0, "median_m": None, "p90_m": None, "max_m": None}
    return {"n": int(len(x)), "median_m": float(np.median(x)), "p90_m": float(np.quantile(x, 0.9)),
            "max_m": float(x.max())}


def _summary(rows: list[dict]) -> dict:
    n = len(rows)
    statuses: dict = {}
    for r in rows:
        statuses[r.get("status", "error")] = statuses.get(r.get("status", "error"), 0) + 1
    out = {"n": n, "statuses": statuses}
    for t, key in (("static", "static_hold_rate"), ("squeeze", "squeeze_hold_rate"), ("lift", "lift_rate")):
        held = [bool((r.get(t) or {}).get("held", False)) for r in rows]
        out[key] = float(np.mean(held)) if n else None
        out[f"{t}_touching_rate"] = float(np.mean([bool((r.get(t) or {}).get("touching", False)) for r in rows])) if n else None
        out[f"{t}_displacement"] = _dist([(r.get(t) or {}).get("displacement_m") for r in rows])
    ov = [r.get("initial_overlap_m") for r in rows]
    out["initial_overlap"] = _dist(ov)
    # holds that start with the hand deep in the object: the overlap, not friction, may hold it
    deep = [o is not None and o > DEEP_OVERLAP_M for o in ov]
    for t in ("static", "squeeze", "lift"):
        out[f"{t}_held_with_deep_overlap"] = int(sum(bool((r.get(t) or {}).get("held")) and d for r, d in zip(rows, deep)))
    for key, name in (("total", "seconds_per_sequence"), ("total_cpu", "cpu_seconds_per_sequence")):
        secs = [(r.get("seconds") or {}).get(key) for r in rows]
        secs = [s for s in secs if s is not None]
        out[name] = float(np.mean(secs)) if secs else None
    return out


def summarize_physics(rows: Sequence[dict]) -> dict:
    """Hold rates (static, squeeze), lift rate, touching rates and displacement distributions
    (median, p90, max over the rows that simulated; lift: the lag behind the hand) over all rows
    and per object; the initial hand-object overlap's distribution and how many holds started more
    than DEEP_OVERLAP_M deep; mean seconds per sequence (wall and CPU). Rates count every row: one
    that could not be simulated (statuses) is not held.
    -> {"all": {...}, "objects": {object id: {...}}, "friction": [values seen]}."""
    rows = list(rows)
    by: dict = {}
    for r in rows:
        by.setdefault(str(r.get("object")), []).append(r)
    return {"all": _summary(rows), "objects": {k: _summary(v) for k, v in sorted(by.items())},
            "friction": sorted({float(r["friction"]) for r in rows if r.get("friction") is not None})}


def format_physics(summary: dict) -> str:
    """summarize_physics's result as a text table: one line per object and one for all."""
    def pct(x):
        return "n/a" if x is None else f"{100 * x:.0f}%"

    def cm(d):
        return "n/a" if not d or d.get("median_m") is None else f"{100 * d['median_m']:.1f} / {100 * d['p90_m']:.1f}"

    def sec(s):
        w, c = s.get("seconds_per_sequence"), s.get("cpu_seconds_per_sequence")
        return "n/a" if w is None else f"{w:.1f} ({c:.1f})" if c is not None else f"{w:.1f}"

    fr = ", ".join(f"{f:g}" for f in summary.get("friction", [])) or "?"
    lines = [f"Physics (MuJoCo, friction {fr}): held = the object moved at most 2 cm in 1 s and touches the hand; "
             f"lift = it followed a 10 cm lift within 2 cm. deep: holds of grasps starting over "
             f"{DEEP_OVERLAP_M * 1000:g} mm inside the object",
             f"{'object':<24} {'n':>3} {'static':>7} {'squeeze':>8} {'lift':>5} {'deep':>5}  {'static cm med/p90':>17} "
             f"{'squeeze cm med/p90':>18}  {'s/seq (CPU)':>11}  not simulated"]
    items = list(summary.get("objects", {}).items()) + [("all", summary.get("all", {}))]
    for name, s in items:
        bad = {k: v for k, v in (s.get("statuses") or {}).items() if k != "ok"}
        lines.append(f"{name:<24} {s.get('n', 0):>3} {pct(s.get('static_hold_rate')):>7} "
                     f"{pct(s.get('squeeze_hold_rate')):>8} {pct(s.get('lift_rate')):>5} "
                     f"{s.get('static_held_with_deep_overlap', 0):>5}  "
                     f"{cm(s.get('static_displacement')):>17} {cm(s.get('squeeze_displacement')):>18}  "
                     f"{sec(s):>11}  {', '.join(f'{k} {v}' for k, v in sorted(bad.items())) or '-'}")
    return "\n".join(lines)
