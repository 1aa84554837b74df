"""One group of `synth generate` inside a worker: choose, compute, write.

Objects, models and the body are loaded once per process and cached.
"""
from __future__ import annotations

import dataclasses
import functools
import time
import traceback
import warnings
from collections import OrderedDict
from pathlib import Path
from typing import Optional

import numpy as np

from synth.config import GenerateConfig
from synth.runner import commit_sequence, sequence_id


@functools.lru_cache(maxsize=4)
def _objects(root: str):
    """The object library of `--objects`: a folder, one mesh file, "builtin", or "builtin:ID[,ID...]"
    for some of the built-in objects (scenes/procedural.py)."""
    from scenes.objects import ObjectError, load_builtin, load_objects

    if root.startswith("builtin:"):
        from scenes.procedural import BUILTIN

        ids = [k for k in root[len("builtin:"):].split(",") if k]
        unknown = [k for k in ids if k not in BUILTIN]
        if unknown or not ids:
            raise ObjectError(root, f"no built-in object {', '.join(map(repr, unknown)) or 'named'} "
                                    f"(have {', '.join(sorted(BUILTIN))})")
        return load_builtin(ids=ids)
    objs, errors = load_objects(root)
    if not objs:
        reasons = "; ".join(str(e) for e in errors[:5]) or "no mesh files found"
        raise RuntimeError(f"--objects {root}: no usable object ({reasons})")
    return objs


@functools.lru_cache(maxsize=2)
def _body(device: str):
    from saga.body import BodyModel

    return BodyModel(device)


@functools.lru_cache(maxsize=2)
def _models(grasp_source: str, motion_source: str, device: str):
    from synth.models import resolve_sources

    return resolve_sources(grasp_source, motion_source, device)


@functools.lru_cache(maxsize=1)
def _grasp_temperature() -> float:
    from synth.models import _weights_dir, sampling_temperature

    return sampling_temperature(_weights_dir() / "wholegrasp.pt")


_PER_OBJECT: "OrderedDict[tuple, tuple]" = OrderedDict()  # (kind, id(obj), device) -> (obj, value)


def _per_object(kind: str, obj, device: str, build, size: int = 32):
    """A value computed once per object (held by reference, so an id is never reused while cached)."""
    key = (kind, id(obj), device)
    hit = _PER_OBJECT.get(key)
    if hit is not None and hit[0] is obj:
        _PER_OBJECT.move_to_end(key)
        return hit[1]
    value = build()
    _PER_OBJECT[key] = (obj, value)
    while len(_PER_OBJECT) > size:
        _PER_OBJECT.popitem(last=False)
    return value


def _grasp_object(obj, device: str):
    from saga.grasp.synthesize import prepare_object

    return _per_object("grasp", obj, device, lambda: prepare_object(obj, device=device))


def _sdf(obj):
    from saga.geometry import SDFGrid

    # cached on disk by mesh hash
    return _per_object("sdf", obj, "cpu", lambda: SDFGrid.from_mesh(obj.vertices, obj.faces))


def _convex_parts(obj, enabled: bool):
    """The object's CoACD parts (canonical frame, cached on disk) for the pipeline's physics
    selection, or None when it is off or the decomposition fails (the grasp is then chosen
    without physics, with a warning)."""
    if not enabled:
        return None

    def build():
        from synth.physics_eval import convex_parts

        try:
            parts, _ = convex_parts(obj.vertices, obj.faces)
        except Exception as exc:  # noqa: BLE001 - CoACD or a broken mesh: choose without physics
            warnings.warn(f"{obj.id}: no convex decomposition for the physics check of grasp candidates "
                          f"({type(exc).__name__}: {exc}); the grasp is chosen without it", stacklevel=2)
            return None
        return parts or None

    return _per_object("convex_parts", obj, "cpu", build)


def group_rng(seed: int, group: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(group)]))


def sample_seed(seed: int, group: int, k: int) -> int:
    return int(np.random.SeedSequence([int(seed), int(group), int(k)]).generate_state(1)[0] & 0x7FFFFFFF)


def _start_points(bm, pose_name: str, phen: np.ndarray, stride: int = 4) -> np.ndarray:
    """(k * V / stride, 3) world vertices of the start pose for each body shape (as saga.pipeline places it)."""
    import torch

    from saga.pipeline import start_body

    out = []
    with torch.no_grad():
        for ph in phen:
            p = start_body(bm, pose_name, torch.as_tensor(ph, dtype=torch.float32))
            out.append(bm.vertices(p)[0, ::stride].cpu().numpy())
    return np.concatenate(out).astype(np.float64)


def pipeline_config(cfg: GenerateConfig, start_pose: str, sources: dict):
    """cfg.pipeline (a saga.pipeline.PipelineConfig) with the keys the run sets
    (synth.config.PIPELINE_RUN_KEYS) for one start pose and the resolved model sources
    ({"grasp": ..., "motion": ...})."""
    return dataclasses.replace(
        cfg.pipeline, frames=cfg.frames, fps=cfg.fps, grasp_source=sources["grasp"], motion_source=sources["motion"],
        start_pose=start_pose, grasp_temperature=_grasp_temperature() if sources["grasp"] == "vae" else 1.0)


def compute_sequences(cfg: GenerateConfig, group: int, objs: list, indices: Optional[list[int]] = None,
                      placement=None) -> list:
    """The sequences of placement group `group` in memory, nothing written: one
    (index, synth.sequence_io.Sequence) per sequence index of the group that is in `indices` (all of
    the group's when None), or (index, exception) for one that failed (e.g. saga.pipeline.GraspFailed;
    its .traceback holds the text for errors/<id>.txt).

    objs: the object library (a list of SceneObjects) the group draws its object from. placement: a
    scenes.placement.Placement to use instead of drawing one (the draws before it are made all the
    same, so the body shapes and start pose are those of `synth generate`).
    Every random draw comes from group_rng(cfg.seed, group) and sample_seed(cfg.seed, group, 0), as
    `synth generate` makes them: it writes these sequences, synth.api.generate_sequence returns one.
    """
    import torch

    from saga.body.poses import START_POSES
    from saga.pipeline import GraspFailed, Pipeline, PipelineInputs
    from scenes.placement import sample_placement, sample_phenotype
    from synth.sequence_io import Sequence, motion_arrays, sequence_meta

    t_load = time.perf_counter()
    rng = group_rng(cfg.seed, group)
    oi = int(rng.integers(len(objs)))
    obj = objs[oi]
    pose_name = START_POSES[int(rng.integers(len(START_POSES)))]
    bm = _body(cfg.device)
    grasp_model, motion_model, prior, sources = _models(cfg.grasp_source, cfg.motion_source, cfg.device)
    pipe = Pipeline(bm, grasp_model, motion_model, prior, pipeline_config(cfg, pose_name, sources))
    sdf = None if sources["grasp"] == "bootstrap" else _sdf(obj)
    gobj = _grasp_object(obj, cfg.device) if sources["grasp"] == "bootstrap" else None
    if gobj is not None:
        sdf = gobj.sdf  # one grid per object
    k = max(1, cfg.samples_per_placement)
    phen = np.stack([sample_phenotype(rng) for _ in range(k)])
    # the start bodies: a placement whose object or support stands in them is redrawn
    start_points = _start_points(bm, pose_name, phen) if placement is None else None
    t_load = time.perf_counter() - t_load
    # the whole group is one batch; its seed is the first sample's, so --only reproduces it exactly
    group_indices = list(range(group * k, group * k + k))
    indices = group_indices if indices is None else list(indices)
    seed = sample_seed(cfg.seed, group, 0)
    given = placement

    for attempt in range(cfg.placement_attempts if given is None else 1):
        if given is None:
            placement = sample_placement(rng, obj, keep_clear=start_points, config=cfg.placement)
        box = None
        if placement.support is not None:
            box = placement.support.world_mesh().bounds.astype(np.float32)
        inp = PipelineInputs(object_id=obj.id, points=obj.points, normals=obj.normals, sdf=sdf,
                             pose=placement.transform.astype(np.float32), height=float(placement.height),
                             support_box=box, phenotypes=phen, grasp_object=gobj,
                             mesh_vertices=obj.vertices, mesh_faces=obj.faces,
                             convex_parts=_convex_parts(obj, pipe.cfg.physics_select and pipe.cfg.grasp_candidates > 1))
        torch.manual_seed(seed)
        hand = grasping_hand(cfg.hand, placement)
        results = pipe.run(inp, n=len(group_indices), seed=seed, hand=hand)
        # a placement where no sample can be grasped is redrawn (same generator: deterministic)
        if not all(isinstance(r, GraspFailed) for r in results):
            break
    cams = cfg.cameras
    out = []
    for i, res in zip(group_indices, results):
        if i not in indices:
            continue
        if isinstance(res, Exception):  # e.g. GraspFailed: recorded as failed, the group goes on
            res.traceback = f"{type(res).__name__}: {res}\n"
            out.append((i, res))
            continue
        try:
            res.timings["load"] = t_load / max(1, len(indices))
            meta = {
                "id": sequence_id(i), "index": i, "group": f"g{group:05d}", "seed": int(cfg.seed), "sample_seed": seed,
                "sample": i - group * k, "object": obj.id, "object_source": obj.source, "placement": placement.to_json(),
                "start_pose": pose_name, "models": sources, "placement_attempt": attempt, "quality": res.quality, "timings": res.timings,
                "grasp_type": _grasp_type(res, group_indices.index(i)), "hand": hand,
                "grasp_frame": res.grasp_frame % res.vertices.shape[0],
                "bone_labels": list(bm.bone_labels), "bone_parents": list(bm.bone_parents),
                "marker_names": list(pipe.grasp_markers.names), "resolution": list(cfg.render.resolution),
                "first_person_preset": cams.first_person_preset, "first_person_pitch_deg": cams.first_person_pitch_deg,
                "first_person_lens": cams.first_person_lens, "first_person_fov_deg": cams.first_person_fov_deg,
                "third_person_seed_offset": cams.third_person_seed_offset,
                "ground_size_m": cfg.appearance.ground_size_m,
            }
            if "lift" in res.info:
                meta["lift"] = res.info["lift"]
            sel = _grasp_selection(res, group_indices.index(i))
            if sel:
                meta["grasp_selection"] = sel
            with torch.no_grad():
                rest_v, rest_b = bm.rest_model(torch.as_tensor(res.params["phenotype"][:1]))
            m = bm.anny
            extra = dict(bind_points=rest_v[0].cpu().numpy(), bind_world=rest_b[0].cpu().numpy(),
                         skin_indices=m.vertex_bone_indices.cpu().numpy().astype(np.int32),
                         skin_weights=m.vertex_bone_weights.cpu().numpy().astype(np.float32))
            arrays = motion_arrays(res, obj, placement, pipe.vsets_np, bm.faces.cpu().numpy(), cfg.fps, extra)
            out.append((i, Sequence(arrays, sequence_meta(meta, res.vertices.shape[0], cfg.fps), obj=obj,
                                    placement=placement)))
        except Exception as exc:
            exc.traceback = traceback.format_exc()
            out.append((i, exc))
    return out


def grasping_hand(choice: str, placement) -> str:
    """"right" or "left": `--hand`, where auto takes the hand on the object's side of the start
    facing (its bearing counter-clockwise from the facing direction is the body's left)."""
    if choice == "auto":
        return "left" if placement.bearing > 0 else "right"
    return choice


def _grasp_type(res, j: int):
    """The grasp type of sample j (saga.grasp.synthesize.GRASP_TYPES; "vae" for WholeGrasp-VAE grasps)."""
    kinds = ((res.info or {}).get("grasp") or {}).get("kind") or []
    return kinds[j] if j < len(kinds) else None


def _grasp_selection(res, j: int) -> Optional[dict]:
    """Sample j's physics selection (saga.pipeline PipelineConfig.physics_select): of its accepted
    candidates (`tried`), how many MuJoCo tests (static, squeeze, lift; 0-3) the kept grasp held, and
    how many the grasp kept without physics would have held, and the rounds of candidates drawn. None
    when no candidate was simulated."""
    g = (res.info or {}).get("grasp") or {}
    if "physics_held" not in g or j >= len(g["physics_held"]):
        return None
    return {"physics_tests_held": g["physics_held"][j],
            "without_physics_tests_held": g["physics_held_without_selection"][j],
            "candidates_simulated": g["physics_tried"][j], "rounds": g["rounds"][j] if "rounds" in g else 1}


def compute_group(cfg: GenerateConfig, group: int, indices: list[int]) -> list:
    """`synth generate`'s job for one group: compute its sequences and commit each into cfg.out
    (with USD and renders as cfg asks); returns one manifest record (or exception) per index."""
    out = Path(cfg.out)
    records = []
    for i, seq in compute_sequences(cfg, group, _objects(cfg.objects), indices):
        if isinstance(seq, Exception):
            records.append(seq)
            continue
        try:
            t0 = time.perf_counter()
            timings = dict(seq.meta["timings"])

            def write(tmp: Path, seq=seq, timings=timings):
                seq.save(tmp)
                post_process(cfg, tmp, timings)

            commit_sequence(out, seq.id, write)
            timings["write"] = time.perf_counter() - t0 - timings.get("usd", 0) - timings.get("render", 0)
            meta = seq.meta
            records.append({"id": seq.id, "index": i, "group": group, "status": "done", "object": meta["object"],
                            "placement": meta["placement"], "seed": meta["sample_seed"],
                            "start_pose": meta["start_pose"],
                            "timings": {kk: round(v, 3) for kk, v in timings.items()}, "metrics": meta["quality"]})
        except Exception as exc:
            exc.traceback = traceback.format_exc()
            records.append(exc)
    return records


def post_process(cfg: GenerateConfig, seq_dir: Path, timings: dict) -> None:
    """USD export and rendering of a finished sequence folder (before it is committed)."""
    r = cfg.render
    if cfg.usd != "none" or r.enabled:
        from synth.sequence_io import load_scene

        scene = load_scene(seq_dir, resolution=r.resolution, cameras=tuple(cfg.cameras.names),
                           skeleton=cfg.usd == "skel", appearance=cfg.appearance.style)
    if cfg.usd != "none":
        from scenes.usd_export import export_usd

        t = time.perf_counter()
        export_usd(scene, seq_dir / "scene.usdc", mode=cfg.usd)
        timings["usd"] = time.perf_counter() - t
    if r.enabled:
        from render.sequence import render_sequence
        from render.video import sequence_videos

        t = time.perf_counter()
        render_sequence(scene, seq_dir, cameras=[c.name for c in scene.cameras], resolution=r.resolution, spp=r.spp,
                        progress=False, seed=int(cfg.seed), denoise=r.denoise)
        sequence_videos(seq_dir, fps=cfg.fps)
        timings["render"] = time.perf_counter() - t
