"""The Python API: one sequence in memory, its files, renders, USD, and a PyTorch dataset.

    seq = generate_sequence("mug", seed=3)          # what `synth generate` makes for that object and seed
    seq.save("out/sequences/mug")                   # motion.npz + meta.json, as `synth generate` writes them
    render_sequence(seq, "out/sequences/mug", resolution=(160, 120), spp=4)
    export_usd(seq, "out/sequences/mug/scene.usdc")
    ds = TorchGraspDataset("out")                   # per (sequence, camera, frame) tensors

See docs/api.md. Everything here calls the code paths of the commands (synth.job, render.sequence,
scenes.usd_export, synth.dataset); nothing is computed differently.
"""
from __future__ import annotations

import dataclasses
import functools
from contextlib import contextmanager
from pathlib import Path
from typing import Optional, Sequence as _Seq, Union

import numpy as np

from synth.config import GenerateConfig, parse_resolution, preset
from synth.dataset import GraspDataset, TorchGraspDataset, collate
from synth.sequence_io import Sequence

__all__ = ["generate_sequence", "Sequence", "render_sequence", "export_usd", "place_object", "load_object",
           "GenerateConfig", "preset", "GraspDataset", "TorchGraspDataset", "collate"]


# --------------------------------------------------------------------------- objects and placements
def load_object(obj):
    """A scenes.objects.SceneObject from a built-in name ("mug" or "builtin:mug", see
    scenes/procedural.py), a mesh file or one object's folder (loaded as `synth generate --objects`
    loads it), a trimesh.Trimesh, or a SceneObject (returned as is). Loaded objects are cached.
    Raises scenes.objects.ObjectError naming the path and why it cannot be used."""
    from scenes.objects import ObjectError, SceneObject

    import trimesh

    if isinstance(obj, SceneObject):
        return obj
    if isinstance(obj, trimesh.Trimesh):
        from scenes.objects import object_from_mesh

        return object_from_mesh(obj, "object", "trimesh")
    if not isinstance(obj, (str, Path)):
        raise TypeError(f"object: expected a built-in name, a mesh path, a SceneObject or a trimesh.Trimesh, "
                        f"got {type(obj).__name__}")
    from scenes.procedural import BUILTIN
    from synth.job import _objects

    s = str(obj)
    if s.startswith("builtin:") or (s in BUILTIN and not Path(s).exists()):
        return _objects(s if s.startswith("builtin:") else f"builtin:{s}")[0]
    path = Path(s).expanduser()
    if not path.exists():
        raise ObjectError(path, f"no such mesh file or folder (and not a built-in object: "
                                f"{', '.join(sorted(BUILTIN))})")
    st = path.stat()
    return _load_path(str(path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=8)
def _load_path(path: str, mtime_ns: int, size: int):
    from scenes.objects import load_object as _load

    p = Path(path)
    # as `synth generate --objects FILE` does (scenes.objects.load_objects: id = the file's stem)
    return _load(p, object_id=p.stem if p.is_file() else p.name)


def place_object(obj, position, yaw_deg: float = 0.0, support: Optional[str] = "pedestal",
                 start_xy=(0.0, 0.0), facing=(0.0, -1.0)):
    """A scenes.placement.Placement with the object's centre at `position` (x, y, z world, metres,
    z up; the body starts at start_xy facing `facing`, by default the origin facing -y), turned by
    yaw_deg about +z, standing on a support ("pedestal", "table" or None) as sample_placement builds it."""
    from scenes.placement import Placement, object_support, yaw_matrix

    obj = load_object(obj)
    pos = np.asarray(position, np.float64).reshape(3)
    yaw = float(np.radians(yaw_deg)) % (2 * np.pi)
    T = np.eye(4)
    T[:3, :3] = yaw_matrix(yaw)
    T[:3, 3] = pos
    d = pos[:2] - np.asarray(start_xy, np.float64)
    f = np.asarray(facing, np.float64)[:2] / np.linalg.norm(facing)
    bearing = float(np.arctan2(f[0] * d[1] - f[1] * d[0], f @ d))
    sup = None if support is None else object_support(obj, T, support)
    return Placement(transform=T, height=float(pos[2]), yaw=yaw, distance=float(np.linalg.norm(d)), bearing=bearing,
                     position=pos, support=sup)


# --------------------------------------------------------------------------- generation
def _config(config, seed: Optional[int]) -> GenerateConfig:
    from synth.config_io import from_dict

    if config is None:
        cfg = preset()
    elif isinstance(config, GenerateConfig):
        cfg = config
    elif isinstance(config, dict):
        cfg = from_dict(config, "config")
    else:
        raise TypeError(f"config: expected a synth.config.GenerateConfig or a dict of its keys "
                        f"(docs/config.md), got {type(config).__name__}")
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=int(seed))
    return cfg


@contextmanager
def _deterministic(workers: int):
    """torch's deterministic kernels and the threads of one of `workers` workers for the call, as
    `synth generate`'s workers run (the same seed and thread count give the same motion bit for bit;
    results differ between thread counts); the previous settings are restored."""
    import torch

    from synth.runner import _threads_per_worker

    was, warn = torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled()
    threads = torch.get_num_threads()
    torch.use_deterministic_algorithms(True, warn_only=True)
    torch.set_num_threads(_threads_per_worker(workers))
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(was, warn_only=warn)
        torch.set_num_threads(threads)


def generate_sequence(object, placement=None, seed: Optional[int] = None,
                      config: Union[GenerateConfig, dict, None] = None, *, index: int = 0) -> Sequence:
    """One whole-body grasping sequence in memory, nothing written.

    object: a built-in name ("mug"), a mesh file or object folder, a SceneObject or a trimesh.Trimesh
        (see load_object).
    placement: None draws one from the seed as `synth generate` does; or a scenes.placement.Placement
        (place_object builds one; a Sequence's .placement reuses its placement).
    seed: `synth generate --seed` (None: config's seed, 0 by default).
    config: a synth.config.GenerateConfig (synth.config.preset builds one) or a dict of its keys as
        a TOML file holds them (docs/config.md), e.g. {"preset": "fast", "frames": 16,
        "placement": {"support": "table"}}. The run-folder keys (out, workers, usd, [render], ...)
        are not used; [render] resolution and [cameras] are recorded for rendering.
    index: the sequence index of `synth generate` (seq_<index>; with samples_per_placement K its group
        is index // K, computed as one batch as the command does).

    With the object as the only object of the library, the result is what `synth generate --objects
    OBJECT --seed SEED` writes as sequence `index` (built-in names: `--objects builtin:NAME`), array
    for array. Raises saga.pipeline.GraspFailed when no grasp passes the quality filter (the command
    records such a sequence as failed), scenes.objects.ObjectError for an unusable object.
    """
    from scenes.placement import Placement

    cfg = _config(config, seed)
    obj = load_object(object)
    if isinstance(placement, Sequence):
        placement = placement.placement
    if placement is not None and not isinstance(placement, Placement):
        raise TypeError(f"placement: expected None, a scenes.placement.Placement or a Sequence, "
                        f"got {type(placement).__name__}")
    if index < 0:
        raise ValueError(f"index={index}: must be >= 0")
    from synth.job import compute_sequences

    k = max(1, cfg.samples_per_placement)
    with _deterministic(cfg.workers):
        (_, seq), = compute_sequences(cfg, index // k, [obj], [index], placement=placement)
    if isinstance(seq, Exception):
        raise seq
    return seq


# --------------------------------------------------------------------------- stages on a sequence
def _as_sequence(seq_or_dir) -> Sequence:
    if isinstance(seq_or_dir, Sequence):
        return seq_or_dir
    if isinstance(seq_or_dir, (str, Path)):
        return Sequence.load(seq_or_dir)
    raise TypeError(f"expected a Sequence or a sequence folder, got {type(seq_or_dir).__name__}")


def render_sequence(seq_or_dir, out_dir=None, *, cameras: _Seq[str] = ("first", "third"),
                    resolution: Union[tuple[int, int], str, None] = None, spp: Optional[int] = None,
                    frames: Optional[_Seq[int]] = None, seed: Optional[int] = None, contact_view: bool = True,
                    video: bool = False, variant: Optional[str] = None, progress: bool = False,
                    appearance: Optional[str] = None, **render_options) -> Path:
    """Render a sequence with Mitsuba 3 as `synth render` does (render.sequence.render_sequence):
    rgb/<camera>/NNNN.png, frames/<camera>/NNNN.exr (depth, segmentation, normals, contact),
    annotations.json (cameras, 2D/3D keypoints), contact/ (the object turntable, contact_view) and
    with video=True videos/*.mp4. Returns the folder.

    seq_or_dir: a Sequence or a sequence folder. out_dir: where to write (default: the sequence's
    own folder); a Sequence is saved there first (motion.npz, meta.json) unless it is that folder,
    so out_dir becomes a sequence folder as `synth generate` writes it.
    resolution: (W, H) or "WxH" (default: the one in its meta.json, from the config's [render] resolution).
    spp: samples per pixel (default render.sequence.DEFAULT_SPP). frames: a subset of frame indices
    (default all). seed: the render seed (default the sequence's seed, as `synth generate`).
    appearance: "varied" or "studio" (scenes.appearance; default scenes.appearance.DEFAULT_APPEARANCE).
    render_options: more keyword arguments of render.sequence.render_sequence (e.g. keypoint_tolerance).
    """
    from render.sequence import DEFAULT_RESOLUTION, DEFAULT_SPP, render_sequence as _render

    seq = _as_sequence(seq_or_dir)
    if out_dir is None:
        if seq.path is None:
            raise ValueError("render_sequence: out_dir is needed for a sequence that has not been saved")
        out_dir = seq.path
    out_dir = Path(out_dir)
    if seq.path is None or seq.path.resolve() != out_dir.resolve():
        seq.save(out_dir)
    if isinstance(resolution, str):
        resolution = parse_resolution(resolution)
    res = tuple(resolution) if resolution is not None else tuple(seq.meta.get("resolution", DEFAULT_RESOLUTION))
    cams = [c for c in cameras if c]
    scene = seq.scene(resolution=res, cameras=tuple(cams), appearance=appearance)
    have = [c.name for c in scene.cameras]
    use = [c for c in cams if c in have]
    if not use:
        raise ValueError(f"{out_dir}: none of the cameras {cams} exist (the scene has {have})")
    if frames is not None:
        bad = [f for f in frames if not 0 <= int(f) < seq.num_frames]
        if bad:
            raise ValueError(f"frames {bad}: out of range for {seq.num_frames} frames")
    _render(scene, out_dir, cameras=use, resolution=res, spp=DEFAULT_SPP if spp is None else int(spp),
            seed=int(seq.meta.get("seed", 0)) if seed is None else int(seed), progress=progress, frames=frames,
            contact_view=contact_view, variant=variant, **render_options)
    if video:
        from render.video import sequence_videos

        sequence_videos(out_dir, fps=seq.fps)
    return out_dir


def export_usd(seq_or_dir, path=None, *, mode: str = "skel", copy_textures: bool = False,
               heat_map: bool = True) -> Path:
    """Write the sequence as USD, as `synth export-usd` does (scenes.usd_export.export_usd): the body
    (UsdSkel rig with mode="skel", or a point cache with "points"), the object, its support, the two
    cameras and the contact primvars. path: a .usdc/.usda/.usd file or a folder (-> scene.usdc);
    default <sequence folder>/scene.usdc. Returns the file written."""
    from scenes.usd_export import export_usd as _export

    if mode not in ("skel", "points"):
        raise ValueError(f"mode={mode!r}: expected 'skel' or 'points'")
    seq = _as_sequence(seq_or_dir)
    if path is None:
        if seq.path is None:
            raise ValueError("export_usd: path is needed for a sequence that has not been saved")
        path = seq.path / "scene.usdc"
    path = Path(path)
    scene = seq.scene(skeleton=mode == "skel")
    return _export(scene, path, mode=mode, usda=path.suffix.lower() == ".usda", copy_textures=copy_textures,
                   heat_map=heat_map)
