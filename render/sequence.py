"""Render one AnimatedScene into a sequence directory:

    frames/<camera>/<frame:04d>.exr   multi-layer: R G B (linear), depth.Z (planar, m; 0 = no hit),
                                      normal.X/Y/Z (world), segmentation (SEGMENT_IDS), contact.object, contact.body
    rgb/<camera>/<frame:04d>.png      sRGB 8-bit
    contact/<view:04d>.png            turntable of the object coloured by contact probability (if it has labels)
    annotations.json                  cameras, keypoints 2D/3D/visibility, segmentation ids, contact summary, object pose
    annotations_coco.json             COCO: per camera and frame, person (17 keypoints), object and distractor
                                      boxes and masks
                                      (render.coco)

RGB frames are denoised by default (render.denoise: Intel Open Image Denoise guided by albedo and
normal AOVs); every label (depth, normals, segmentation, contacts, keypoint visibility, COCO masks)
comes from the exact one-ray-per-pixel-centre passes, never from the denoised image.

The frame loop runs in two threads: this one renders (scene update, path tracing, AOVs, label
passes, keypoints, COCO), a writer thread denoises each image and writes its EXR and PNG.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from render.camera import in_view, project
from render.exr import CHANNELS, write_frame_exr
from render.mitsuba_renderer import Renderer
from scenes.scene import SEGMENT_IDS, AnimatedScene

DEFAULT_RESOLUTION = (640, 480)
DEFAULT_SPP = 2
DEFAULT_DENOISE = True
FORMAT = "saga-synth-render/1"
# Occlusion tolerance (m) per keypoint track: surface markers 2 cm; joints sit inside the body,
# up to ~15 cm under the skin, so a smaller tolerance would call every joint occluded.
DEFAULT_KEYPOINT_TOLERANCE = {"joints": 0.15, "*": 0.02}
MAX_PENDING = 2  # rendered images waiting for the writer thread (denoise, EXR, PNG)
PNG_LEVEL = 2  # zlib level of the PNG frames


def to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) linear float -> sRGB uint8 (Mitsuba's own conversion)."""
    import mitsuba as mi

    bmp = mi.Bitmap(np.ascontiguousarray(rgb, dtype=np.float32))
    return np.array(bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True))


def keypoint_visibility(uv: np.ndarray, z: np.ndarray, depth: np.ndarray, tolerance: float,
                        inside: Optional[np.ndarray] = None) -> np.ndarray:
    """(K,) bool: in front of the camera, inside the image and not behind the depth map
    by more than `tolerance` metres at its pixel (background pixels do not occlude).
    inside: render.camera.in_view's (K,) mask (a fisheye's image circle); None: a pinhole's."""
    H, W = depth.shape
    if inside is None:
        inside = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    vis = np.zeros(len(z), bool)
    i = np.nonzero(inside)[0]
    d = depth[uv[i, 1].astype(int), uv[i, 0].astype(int)]
    vis[i] = (d <= 0) | (z[i] <= d + tolerance)
    return vis


def render_sequence(scene: AnimatedScene, out_dir, cameras: Optional[Sequence[str]] = None,
                    resolution: tuple[int, int] = DEFAULT_RESOLUTION, spp: int = DEFAULT_SPP, seed: int = 0,
                    progress: bool = True, frames: Optional[Sequence[int]] = None,
                    keypoint_tolerance: float | dict[str, float] | None = None, contact_view: bool = True,
                    variant: Optional[str] = None, denoise: bool = DEFAULT_DENOISE, coco: bool = True) -> dict:
    """Render RGB + labels for every frame and camera into out_dir; returns timings in seconds.

    denoise: denoise the RGB frames (render.denoise; without a usable denoiser the frames are
    rendered plainly, after one warning); coco: also write annotations_coco.json.

    keypoint_tolerance: occlusion tolerance in metres, or per keypoint track name with "*" as the
    default (points inside the body, e.g. joints, need a larger one than surface markers);
    None: DEFAULT_KEYPOINT_TOLERANCE.
    """
    t_start, c_start = time.perf_counter(), time.process_time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from render.exposure import prepare  # appearance styles: the exposure probe, then out/appearance.json

    prepare(scene, out, variant)
    r = Renderer(scene, resolution=resolution, spp=spp, seed=seed, cameras=cameras, variant=variant, denoise=denoise)
    cams = [c.name for c in r.cameras]
    # cameras without head culling first: at most one extra geometry update per frame
    order = sorted(cams, key=lambda c: c in r.hide_head)
    frame_ids = list(range(scene.num_frames)) if frames is None else [int(f) for f in frames]
    coco_writer = None
    if coco:
        from render.coco import CocoWriter

        coco_writer = CocoWriter(scene, r.tracks, r.width, r.height, object_name=scene.metadata.get("object"))
    timings = {"build_s": time.perf_counter() - t_start, "update_s": 0.0, "rgb_s": 0.0, "labels_s": 0.0,
               "write_s": 0.0, "coco_s": 0.0, "wait_s": 0.0}
    W, H = r.width, r.height
    kp_ann = {name: {"names": list(names), "world": np.asarray(pos, np.float32)[frame_ids].round(5).tolist(),
                     "cameras": {c: {"uv": [], "depth": [], "visible": []} for c in cams}}
              for name, (pos, names) in scene.keypoints.items()}
    pix_counts = {c: {"object": [], "body": []} for c in cams}
    body_ids = [SEGMENT_IDS[s] for s in ("body", "left_hand", "right_hand")]

    # The writer thread denoises each image and writes its EXR and PNG while this thread renders the
    # next one (OIDN, zlib and numpy release the GIL); at most MAX_PENDING images wait for it.
    from concurrent.futures import ThreadPoolExecutor

    writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="render-writer")
    pending: list = []
    wtime = {"write_s": 0.0}

    def finish(t: int, c: str, img, lab: dict) -> None:  # in the writer thread
        rgb = r.denoised(img) if isinstance(img, dict) else img
        t0 = time.perf_counter()
        write_frame_exr(out / "frames" / c / f"{t:04d}.exr", rgb, lab)
        png = out / "rgb" / c / f"{t:04d}.png"
        png.parent.mkdir(parents=True, exist_ok=True)
        from PIL import Image
        # zlib level 2: a quarter of the default level 6's CPU time at 640x480 (0.028 vs 0.114 s; level 4
        # 0.045 s), files ~12% larger (docs/benchmarks/render.md)
        Image.fromarray(to_srgb8(rgb)).save(png, compress_level=PNG_LEVEL)
        wtime["write_s"] += time.perf_counter() - t0

    it = frame_ids
    if progress:
        from tqdm import tqdm
        it = tqdm(frame_ids, desc=f"render {out.name}", unit="frame")
    t_loop = time.perf_counter()
    try:
        for t in it:
            t0 = time.perf_counter()
            r.set_frame(t)
            timings["update_s"] += time.perf_counter() - t0
            for c in order:
                t0 = time.perf_counter()
                img = r.rgb_aovs(c) if r.denoise else r.rgb(c)  # denoised in the writer thread
                t1 = time.perf_counter()
                lab = r.labels(c)
                t2 = time.perf_counter()
                while len(pending) >= MAX_PENDING:
                    pending.pop(0).result()
                pending.append(writer.submit(finish, t, c, img, lab))
                timings["rgb_s"] += t1 - t0
                timings["labels_s"] += t2 - t1
                timings["wait_s"] += time.perf_counter() - t2
                cam = scene.camera(c)
                K, lens = r.K[c], r.lens[c]
                for name, (pos, _) in scene.keypoints.items():
                    P = np.asarray(pos[t], np.float64)
                    M = cam.world_to_cam[t]
                    uv, z = project(K, lens, P @ M[:3, :3].T + M[:3, 3])  # the camera's lens model
                    tol = _tolerance(keypoint_tolerance, name)
                    vis = keypoint_visibility(uv, z, lab["depth"], tol, in_view(uv, z, K, lens, W, H))
                    a = kp_ann[name]["cameras"][c]
                    a["uv"].append(uv.round(3).tolist())
                    a["depth"].append(z.round(5).tolist())
                    a["visible"].append(vis.tolist())
                pix_counts[c]["object"].append(int((lab["contact_object"] > 0.5).sum()))
                pix_counts[c]["body"].append(int((lab["contact_body"] > 0.5).sum()))
                if coco_writer is not None:
                    t3 = time.perf_counter()
                    coco_writer.add(c, t, K, cam.world_to_cam[t], lab, lens=lens)
                    timings["coco_s"] += time.perf_counter() - t3
        t0 = time.perf_counter()
        for f in pending:
            f.result()
        timings["wait_s"] += time.perf_counter() - t0
    finally:
        for f in pending:
            f.cancel()
        writer.shutdown(wait=True)
    timings["write_s"] += wtime["write_s"]
    loop_s = time.perf_counter() - t_loop
    t0 = time.perf_counter()
    ann = {
        "format": FORMAT,
        "fps": scene.fps, "num_frames": scene.num_frames, "frames": frame_ids,
        "width": W, "height": H, "spp": r.spp, "seed": seed, "variant": r.variant,
        "pixel_filter": r.rfilter, "denoised": r.denoise, "denoiser": _denoiser_info(r),
        "exr_channels": CHANNELS,
        "depth": "planar depth along the optical axis in metres (every lens model), 0 where no surface",
        "segmentation_ids": dict(SEGMENT_IDS),
        "cameras": {c: {"width": W, "height": H, "convention": "opencv (x right, y down, z forward)",
                        "K": r.K[c].tolist(), "lens": r.lens[c].to_json(),
                        "world_to_cam": np.asarray(scene.camera(c).world_to_cam)[frame_ids].tolist()} for c in cams},
        "keypoints": kp_ann,
        "keypoint_tolerance_m": {n: _tolerance(keypoint_tolerance, n) for n in scene.keypoints},
        "object_pose": _object_poses(scene, frame_ids),
        "contact": _contact_summary(scene, frame_ids, pix_counts),
        "metadata": scene.metadata,
    }
    (out / "annotations.json").write_text(json.dumps(ann))
    timings["write_s"] += time.perf_counter() - t0
    if coco_writer is not None:
        t0 = time.perf_counter()
        (out / "annotations_coco.json").write_text(json.dumps(coco_writer.to_json()))
        timings["coco_s"] += time.perf_counter() - t0
    # rgb_s: path tracing only; the AOV pass and the denoiser (in the writer thread) on their own
    timings["aov_s"], timings["denoise_s"] = r.aov_s, r.denoise_s
    timings["rgb_s"] -= r.aov_s
    if contact_view:
        from render.contact_view import render_contact_view
        t0 = time.perf_counter()
        if render_contact_view(scene, out / "contact", variant=variant):
            timings["contact_view_s"] = time.perf_counter() - t0
    timings["total_s"] = time.perf_counter() - t_start
    timings["cpu_s"] = time.process_time() - c_start  # all threads of the process
    timings["frames"] = len(frame_ids)
    timings["cameras"] = len(cams)
    # the frame loop's wall time per image (its stages overlap: the writer thread denoises and writes)
    timings["per_frame_per_camera_s"] = loop_s / max(1, len(frame_ids) * len(cams))
    return timings


def _denoiser_info(r: Renderer) -> Optional[dict]:
    if not r.denoise:
        return None
    from render.denoise import version

    return {"name": "Intel Open Image Denoise (pyoidn)", "version": version(), "filter": "RT", "hdr": True,
            "quality": r.denoise_quality, "guides": ["albedo", "normal"], "clean_aux": True}


def _tolerance(spec, name: str) -> float:
    spec = DEFAULT_KEYPOINT_TOLERANCE if spec is None else spec
    if isinstance(spec, dict):
        return float(spec.get(name, spec.get("*", 0.02)))
    return float(spec)


def _object_poses(scene: AnimatedScene, frame_ids) -> dict:
    """mesh name -> (T, 4, 4) object-to-world for every mesh with segment 'object'."""
    out = {}
    for m in scene.meshes:
        if m.segment != "object":
            continue
        if m.transforms is not None:
            out[m.name] = np.asarray(m.transforms)[frame_ids].tolist()
        elif not m.deforming:
            out[m.name] = [np.eye(4).tolist()] * len(frame_ids)
    return out


def _contact_summary(scene: AnimatedScene, frame_ids, pix_counts) -> dict:
    summary: dict = {"pixels_above_0.5": pix_counts}
    for m in scene.meshes:
        if "contact" not in m.labels:
            continue
        per = [m.label("contact", t) for t in frame_ids]
        summary[m.name] = {
            "segment": m.segment,
            "vertices_above_0.5": [int((p > 0.5).sum()) for p in per],
            "max": [float(p.max(initial=0.0)) for p in per],
            "mean": [round(float(p.mean()), 5) for p in per],
        }
    return summary
