"""Motion naturalness of a run against real motion (`synth eval RUN [--mocap-reference DIR]`).

Generated sequences and real mocap windows go through the same extraction (`MotionTracks` from
Anny's bones and foot vertex sets) and the same statistics (`saga.naturalness`), so their ratio
compares like with like. The reference is a `synth data mocap` dataset (index.json + window shards)
or a folder of raw clips, which is retargeted onto Anny once into a cache folder.
"""
from __future__ import annotations

import hashlib
import sys
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from saga import metrics as M
from saga.naturalness import MotionTracks, motion_naturalness

# The statistics compared with the reference: key -> (label, how a run aggregates it over sequences).
STATS = {
    "jerk_pelvis": ("pelvis jerk [m/s^3]", "median"),
    "jerk_head": ("head jerk [m/s^3]", "median"),
    "jerk_ankles": ("ankle jerk [m/s^3]", "median"),
    "jerk_joints": ("body-joint jerk [m/s^3]", "median"),
    "jitter_pelvis_mm": ("pelvis jitter [mm]", "median"),
    "hf_share": ("joint-accel. power > 7.5 Hz", "median"),
    "head_ang_speed_median": ("head angular speed [deg/s]", "median"),
    "head_ang_acc_median": ("head angular accel. [deg/s^2]", "median"),
    "camera_ang_acc_median": ("egocentric camera angular accel. [deg/s^2]", "median"),
    "ankle_acc_peak": ("peak ankle accel. per sequence [m/s^2]", "median"),
    "skating": ("foot skating ratio", "mean"),
}
# Activities of the real clips, by a substring of the clip id: walking up, reaching, bending down.
ACTIVITIES = {
    "walk": ("02_01", "02_02", "03_01", "03_02", "03_03", "03_04", "131_01", "16_11", "amp_humanoid_walk",
             "sneak2Steps"),
    "reach": ("grabHighR", "74_08"),
    "bend": ("02_06", "26_09", "64_28", "depositFloorR", "squat1Reps"),
}
DEFAULT_ACTIVITIES = ("walk", "reach", "bend")
CURVES_KEPT = 60  # ankle-speed curves stored per side for the report's plot
# Windows overlap (stride 15 of 61 frames) and clips differ in length by 20x: at most this many
# windows per clip, evenly spread, so that one long clip does not make the reference.
WINDOWS_PER_CLIP = 12


def body_joint_indices(labels: list[str]) -> np.ndarray:
    """Indices of the root and the 35 body bones (no fingers, toes or face) in `labels`."""
    from saga.body.model import BODY_BONES

    return np.array([labels.index(n) for n in ("root",) + tuple(BODY_BONES)])


def tracks_from_bones(bone_poses: np.ndarray, labels: list[str], foot_vertices: list[np.ndarray],
                      camera_pitch_deg: Optional[float] = None, camera_preset: Optional[str] = None) -> MotionTracks:
    """MotionTracks of one motion: bone_poses (T, J, 4, 4) world, Anny's bone `labels`, the heel/toe
    vertex sets' positions [(T, n_k, 3)] x 4 in `FOOT_POINTS` order; the egocentric camera as the
    renderer mounts it (scenes.cameras.first_person_camera) when a pitch is given."""
    from scenes.cameras import anny_head_frames, first_person_camera

    P = np.asarray(bone_poses, np.float64)
    j = P[:, :, :3, 3]
    idx = {n: labels.index(n) for n in ("root", "head", "foot.L", "foot.R")}
    cam = None
    if camera_pitch_deg is not None:
        pos, fwd, up = anny_head_frames(P, labels)
        kw = {"preset": camera_preset} if camera_preset else {}
        E = first_person_camera(pos, fwd, up, pitch_deg=camera_pitch_deg, **kw).world_to_cam
        cam = np.transpose(E[:, :3, :3], (0, 2, 1))  # camera-to-world
    fz = np.stack([f[..., 2].min(-1) for f in foot_vertices], 1)
    fc = np.stack([f.mean(-2) for f in foot_vertices], 1)
    return MotionTracks(pelvis=j[:, idx["root"]], head=j[:, idx["head"]],
                        ankles=j[:, [idx["foot.L"], idx["foot.R"]]], joints=j[:, body_joint_indices(labels)],
                        head_rotation=P[:, idx["head"], :3, :3], foot_lowest_z=fz, foot_centroid=fc,
                        camera_rotation=cam)


def tracks_from_motion(m: dict, meta: dict) -> MotionTracks:
    """MotionTracks of a generated sequence (motion.npz arrays `m`, meta.json `meta`)."""
    from synth.sequence_io import FIRST_PERSON_PITCH_DEG, FIRST_PERSON_PRESET

    labels = meta.get("bone_labels")
    if not labels or "bone_poses" not in m:
        raise ValueError("motion.npz/meta.json lack bone_poses/bone_labels: naturalness needs the skeleton")
    missing = [k for k in ("left_heel_ids", "left_toe_ids", "right_heel_ids", "right_toe_ids") if k not in m]
    if missing:
        raise ValueError(f"motion.npz lacks {', '.join(missing)}")
    bv = np.asarray(m["body_vertices"], np.float64)
    feet = [bv[:, np.asarray(m[k], np.int64)] for k in ("left_heel_ids", "left_toe_ids", "right_heel_ids", "right_toe_ids")]
    return tracks_from_bones(m["bone_poses"], list(labels), feet,
                             camera_pitch_deg=float(meta.get("first_person_pitch_deg", FIRST_PERSON_PITCH_DEG)),
                             camera_preset=meta.get("first_person_preset", FIRST_PERSON_PRESET))


def sequence_naturalness(m: dict, meta: dict) -> tuple[dict, np.ndarray]:
    """(per-sequence statistics, body joints (T, J, 3) for PSKL-J) of one generated sequence."""
    tr = tracks_from_motion(m, meta)
    return motion_naturalness(tr, float(np.asarray(m.get("fps", 30.0)))), tr.joints


# ---------------------------------------------------------------------------------------------
# the real reference
# ---------------------------------------------------------------------------------------------
def activity_of(clip_id: str) -> Optional[str]:
    for act, keys in ACTIVITIES.items():
        if any(k in clip_id for k in keys):
            return act
    return None


def _cache_root() -> Path:
    import os

    return Path(os.environ.get("SAGA_CACHE", Path.home() / ".cache" / "saga-synth"))


def reference_dataset(path: Path, split: Optional[str] = "val", activities=DEFAULT_ACTIVITIES,
                      log: Optional[Callable[[str], None]] = None) -> Path:
    """A `synth data mocap` dataset folder for `path`: path itself when it is one, else the clips
    under it of that split and those activities, retargeted once into a cache folder keyed by the
    clips' names and sizes and saga.data.retarget.RETARGET_VERSION."""
    path = Path(path)
    if (path / "index.json").is_file():
        return path
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such mocap folder")
    from saga.data.clips import split_of
    from saga.data.sources import find_clips

    def wanted(cid: str) -> bool:
        return (split is None or split_of(cid) == split) and (activities is None or activity_of(cid) in activities)

    clips = [c for c in find_clips(path) if wanted(c.clip_id)]
    if not clips:
        raise FileNotFoundError(f"{path}: no {split or 'any'}-split {'/'.join(activities or ['any'])} clips "
                                f"(ASF/AMC, BVH or AMP npz), and not a `synth data mocap` dataset (index.json)")
    from saga.data.retarget import RETARGET_VERSION

    key = hashlib.sha1("\n".join([f"retarget:{RETARGET_VERSION}"] + [f"{c.clip_id}:{Path(c.path).stat().st_size}"
                                                                    for c in clips]).encode()).hexdigest()[:16]
    out = _cache_root() / "mocap_reference" / key
    if not (out / "index.json").is_file():
        from saga.data.dataset import build_dataset

        if log:
            log(f"retargeting {len(clips)} mocap clips under {path} onto Anny into {out} (once; minutes)")
        ids = {c.clip_id for c in clips}
        build_dataset(path, out, progress=log is not None, select=lambda cid: cid in ids)
    return out


def reference_tracks(path: Path, split: Optional[str] = "val", activities=DEFAULT_ACTIVITIES,
                     log: Optional[Callable[[str], None]] = None, batch_windows: int = 16,
                     windows_per_clip: int = WINDOWS_PER_CLIP):
    """(tracks, clip ids) of the reference windows: unpadded 61-frame windows of the `split`
    ('val', 'train' or None for all) whose clip is of one of `activities`, at most
    `windows_per_clip` per clip (evenly spread), posed on Anny."""
    import torch

    from saga.body.model import BodyParams, default_body
    from saga.data.clips import FOOT_POINTS
    from saga.data.dataset import MocapWindows
    from saga.data.retarget import vertex_set
    from synth.sequence_io import FIRST_PERSON_PITCH_DEG, FIRST_PERSON_PRESET

    ds = MocapWindows(reference_dataset(path, split, activities, log), split=split)
    keep = [i for i in range(len(ds)) if not int(ds.data["padded"][i])
            and (activities is None or activity_of(ds.clip_id(i)) in activities)]
    by_clip: dict[str, list[int]] = {}
    for i in keep:
        by_clip.setdefault(ds.clip_id(i), []).append(i)
    keep = []
    for ids_ in by_clip.values():
        n = min(len(ids_), windows_per_clip)
        keep += [ids_[int(k)] for k in np.round(np.linspace(0, len(ids_) - 1, n)).astype(int)] if n else []
    if not keep:
        raise ValueError(f"{path}: no unpadded {split or 'any'}-split windows of {', '.join(activities or ['any'])} clips")
    bm = default_body()
    labels = list(bm.bone_labels)
    sets = [vertex_set(n) for n in FOOT_POINTS]
    ids = torch.cat(sets)
    bounds = np.cumsum([0] + [len(s) for s in sets])
    tracks, clip_ids = [], []
    D = ds.data
    for b in range(0, len(keep), batch_windows):
        w = np.asarray(keep[b:b + batch_windows])
        n, T = len(w), D["transl"].shape[1]
        flat = lambda k, *s: torch.as_tensor(np.asarray(D[k][w], np.float32).reshape(n * T, *s))  # noqa: E731
        p = BodyParams(transl=flat("transl", 3), global_orient=flat("global_orient", 6),
                       body_pose=flat("body_pose", len(D["body_pose"][0][0]), 3),
                       left_hand=flat("left_hand", 19, 3), right_hand=flat("right_hand", 19, 3),
                       eyes=torch.zeros(n * T, 2, 3),
                       phenotype=torch.as_tensor(np.repeat(np.asarray(D["phenotype"][w], np.float32), T, 0)))
        with torch.no_grad():
            out = bm(p, vertex_ids=ids)
        poses = out.bone_poses.cpu().numpy().reshape(n, T, len(labels), 4, 4)
        fv = out.vertices.cpu().numpy().reshape(n, T, -1, 3)
        for k in range(n):
            feet = [fv[k, :, bounds[i]:bounds[i + 1]] for i in range(4)]
            tracks.append(tracks_from_bones(poses[k], labels, feet, camera_pitch_deg=FIRST_PERSON_PITCH_DEG,
                                            camera_preset=FIRST_PERSON_PRESET))
            clip_ids.append(ds.clip_id(int(w[k])))
    return tracks, clip_ids


def reference_naturalness(path: Path, split: Optional[str] = "val", activities=DEFAULT_ACTIVITIES,
                          log: Optional[Callable[[str], None]] = None) -> dict:
    """Per-window statistics of the real reference: {'rows': [...], 'joints': (N, T, J, 3),
    'clips': [...]}; each row as `motion_naturalness` plus 'skating' and 'clip'."""
    tracks, clips = reference_tracks(path, split, activities, log)
    rows, joints = [], []
    for tr, cid in zip(tracks, clips):
        r = motion_naturalness(tr, 30.0)
        r["skating"] = M.foot_skating_ratio(tr.foot_centroid[:, 0], tr.foot_centroid[:, 2], 30.0)
        r["clip"] = cid
        rows.append(r)
        joints.append(tr.joints)
    return {"rows": rows, "joints": np.stack(joints), "clips": clips}


# ---------------------------------------------------------------------------------------------
# aggregation
# ---------------------------------------------------------------------------------------------
def _agg(vals: list, how: str) -> Optional[float]:
    v = np.asarray([x for x in vals if x is not None and np.isfinite(x)], np.float64)
    if not len(v):
        return None
    return float(np.median(v) if how == "median" else v.mean())


def summarize(rows: list[dict]) -> dict:
    """Aggregates over sequences (or windows): each STATS key by its rule, plus the step statistics
    pooled over all swings and the 99th percentile of the per-sequence peak ankle acceleration."""
    out = {k: _agg([r.get(k) for r in rows], how) for k, (_, how) in STATS.items()}
    steps = [s for r in rows for s in r.get("steps", [])]
    frames = np.asarray([s["frames"] for s in steps], np.float64)
    lat = np.asarray([s["lateral_cm"] for s in steps], np.float64)
    out.update({
        "num_sequences": len(rows), "num_steps": len(steps),
        "swing_frames_median": float(np.median(frames)) if len(frames) else None,
        "swing_frames_min": float(frames.min()) if len(frames) else None,
        "swings_under_8_frames": int((frames < 8).sum()),
        "swing_lateral_cm_p95": float(np.percentile(lat, 95)) if len(lat) else None,
        "swing_lateral_cm_max": float(lat.max()) if len(lat) else None,
        "swing_peak_speed_median": _agg([s["peak_speed"] for s in steps], "median"),
        "ankle_acc_peak_p99": float(np.percentile([r["ankle_acc_peak"] for r in rows], 99)) if rows else None,
        "ankle_acc_peak_max": float(max(r["ankle_acc_peak"] for r in rows)) if rows else None,
    })
    return out


RATIO_KEYS = tuple(STATS) + ("swing_frames_median", "swing_peak_speed_median")


def compare(run_rows: list[dict], run_joints: list[np.ndarray], ref: Optional[dict]) -> dict:
    """The run's naturalness summary; with a reference also its summary, generated / real ratios,
    PSKL-J in both directions and the real-vs-real floor (two halves of the reference, split by clip)."""
    gen = summarize(run_rows)
    res = {"generated": gen,
           "curves": {"generated": [np.round(r["ankle_speed"], 4).tolist() for r in run_rows[:CURVES_KEPT]]},
           "per_sequence_steps": [{"id": r.get("id"), "steps": r.get("steps", [])} for r in run_rows]}
    if ref is None:
        return res
    real = summarize(ref["rows"])
    res["real"] = real
    res["ratio"] = {k: (gen[k] / real[k] if gen.get(k) is not None and real.get(k) else None) for k in RATIO_KEYS}
    rj = ref["joints"]
    if run_joints and len({j.shape for j in run_joints}) == 1 and run_joints[0].shape[1:] == rj.shape[2:]:
        T = min(run_joints[0].shape[0], rj.shape[1])
        g = np.stack([j[:T] for j in run_joints])
        res["pskl_j"] = dict(zip(("generated_real", "real_generated"), M.pskl_j(g, rj[:, :T])))
    clips = sorted(set(ref["clips"]))
    half = {c: i % 2 for i, c in enumerate(clips)}
    a = np.asarray([half[c] == 0 for c in ref["clips"]])
    if a.any() and (~a).any():
        res["pskl_j_real_floor"] = dict(zip(("a_b", "b_a"), M.pskl_j(rj[a], rj[~a])))
    res["reference_windows"] = len(ref["rows"])
    res["reference_clips"] = clips
    res["per_window"] = [{k: r.get(k) for k in STATS} | {"clip": r["clip"]} for r in ref["rows"]]
    res["curves"]["real"] = [np.round(r["ankle_speed"], 4).tolist() for r in ref["rows"][:CURVES_KEPT]]
    return res


def format_naturalness(res: dict) -> str:
    """A table: generated, real and their ratio per statistic (absolute values without a reference)."""
    gen, real, ratio = res["generated"], res.get("real"), res.get("ratio", {})
    f = lambda v: "n/a" if v is None else f"{v:.4g}"  # noqa: E731
    head = f"{'motion naturalness':<44}{'generated':>11}" + (f"{'real':>11}{'gen/real':>10}" if real else "")
    lines = [head, "-" * len(head)]
    rows = [(k, lab) for k, (lab, _) in STATS.items()] + [
        ("swing_frames_median", "swing duration, median [frames]"),
        ("swing_frames_min", "swing duration, shortest [frames]"),
        ("swings_under_8_frames", "swings shorter than 8 frames"),
        ("swing_peak_speed_median", "swing peak ankle speed, median [m/s]"),
        ("swing_lateral_cm_max", "swing sideways deviation, max [cm]"),
        ("ankle_acc_peak_p99", "peak ankle accel., 99th pct [m/s^2]"),
        ("num_steps", "complete swings")]
    for k, lab in rows:
        line = f"{lab:<44}{f(gen.get(k)):>11}"
        if real:
            line += f"{f(real.get(k)):>11}{f(ratio.get(k)) if k in ratio else '':>10}"
        lines.append(line)
    if "pskl_j" in res:
        p, fl = res["pskl_j"], res.get("pskl_j_real_floor", {})
        lines.append(f"PSKL-J (generated, real) {p['generated_real']:.3f}, (real, generated) {p['real_generated']:.3f}"
                     + (f"; real vs real (two halves by clip) {fl['a_b']:.3f} / {fl['b_a']:.3f}" if fl else ""))
    if real:
        lines.append(f"reference: {res['reference_windows']} windows of {len(res['reference_clips'])} clips")
    return "\n".join(lines)


def log_stderr(s: str) -> None:
    print(s, file=sys.stderr)
