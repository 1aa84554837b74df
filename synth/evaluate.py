"""`synth eval`: the paper's metrics over a run directory written by `synth generate`.

Reads RUN_DIR/manifest.jsonl (last record per id wins; only status "done" is evaluated;
without a manifest every RUN_DIR/sequences/<id>/motion.npz is used) and each sequence's
motion.npz + meta.json. Optional keys are tolerated: a metric whose inputs are missing is
reported as n/a with the reason.

Per sequence (the approach: frames up to meta["grasp_frame"], its last the grasp):  contact, depth_cm, volume_cm3, contact_area_cm2,
success (saga.metrics.grasp_metrics), foot skating (heel vertex sets), non-collision (all frames).
Across the run: means of the above, APD of the last-frame markers within each
meta["group"] (object + placement) with >= 2 samples, averaged over groups; and, with a
reference run (e.g. mocap clips written in the same layout), ADE (best sample of each
group vs the reference's sequence of that group) and PSKL-J in both directions.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import Iterable

import numpy as np

from saga import metrics as M
from synth.jsonio import json_default

# (key, label, paper value, paper row, lower-is-better?)
PAPER = [
    ("apd", "APD [m]", 2.92, "WholeGrasp w/ opt (Tab.1)", False),
    ("contact_ratio", "Contact ratio", 0.94, "WholeGrasp w/ opt (Tab.1)", False),
    ("volume_cm3", "Inter. volume [cm^3]", 0.48, "WholeGrasp w/ opt (Tab.1)", True),
    ("depth_cm", "Inter. depth [cm]", 0.16, "WholeGrasp w/ opt (Tab.1)", True),
    ("ade", "ADE [m]", 0.083, "MotionFill traj+local (Tab.3)", True),
    ("skating", "Foot skating ratio", 0.394, "MotionFill traj+local (Tab.3)", True),
    ("pskl_j_pred_gt", "PSKL-J (P, GT)", 0.772, "MotionFill traj+local (Tab.3)", True),
    ("pskl_j_gt_pred", "PSKL-J (GT, P)", 0.609, "MotionFill traj+local (Tab.3)", True),
    ("non_collision", "Non-collision", 0.9743, "SAGA motions (GRAB: 0.9771)", False),
    ("success_rate", "Grasp success (ours)", None, "-", False),
    ("contact_area_cm2", "Hand contact area [cm^2] (ours)", None, "-", False),
    ("support_depth_cm", "Body into the support, max [cm] (ours)", None, "-", True),
    ("support_frames", "Frames with the body in the support (ours)", None, "-", True),
]
PAPER_VALUES = {k: v for k, _, v, _, _ in PAPER if v is not None}
PAPER_VALUES["non_collision_grab"] = 0.9771


def sequence_dirs(run_dir: Path) -> tuple[list[Path], list[dict]]:
    """The sequence folders to evaluate, and the manifest records of failed ids."""
    from synth import manifest

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: not a directory")
    seq_root = run_dir / "sequences"
    man = run_dir / "manifest.jsonl"
    failed = []
    if man.exists():
        dirs = []
        for sid, rec in sorted(manifest.latest(man).items()):
            if rec.get("status") == "done":
                dirs.append(seq_root / sid)
            else:
                failed.append({"id": sid, "status": rec.get("status"), "error": rec.get("error")})
    else:
        dirs = sorted(p.parent for p in seq_root.glob("*/motion.npz"))
    if not dirs and not failed:
        raise FileNotFoundError(f"{run_dir}: no manifest.jsonl and no sequences/*/motion.npz (is it a `synth generate` run?)")
    return dirs, failed


def _load(seq_dir: Path) -> tuple[dict, dict]:
    from synth.sequence_io import read_meta, read_motion

    return read_motion(seq_dir), read_meta(seq_dir)


def lift_metrics(m: dict, meta: dict, volume: bool = True) -> dict:
    """The lift of a sequence made with `--lift` (frames after meta["grasp_frame"]): the grasp metrics
    at its top with the object where it was carried (object_poses), how far the object rose, and the
    largest heel move while lifting (the feet should stay planted)."""
    g = int(meta["grasp_frame"])
    P = np.asarray(m["object_poses"], np.float64)
    move = P[-1] @ np.linalg.inv(P[g])
    ov = np.asarray(m["object_vertices"], np.float64) @ move[:3, :3].T + move[:3, 3]
    bv = np.asarray(m["body_vertices"], np.float64)
    hand = _ids(m, "hand_vertex_ids")
    out = {f"top_{k}": v for k, v in M.grasp_metrics(bv[-1], m["body_faces"], ov, m["object_faces"],
                                                     hand_vertex_ids=hand, volume=volume).items()
           if k in ("contact", "depth_cm", "volume_cm3")}
    out["rise_cm"] = float((P[-1, 2, 3] - P[g, 2, 3]) * 100)
    heels = _ids(m, "left_heel_ids", "right_heel_ids")
    if heels is not None:
        out["heel_slide_cm"] = float(np.linalg.norm(bv[g:, heels] - bv[g, heels], axis=-1).max() * 100)
    out["frames"] = int(bv.shape[0] - 1 - g)
    return out


def _ids(m: dict, *keys: str):
    parts = [np.asarray(m[k], np.int64).ravel() for k in keys if k in m]
    return np.unique(np.concatenate(parts)) if parts else None


def evaluate_sequence(m: dict, meta: dict, volume: bool = True) -> dict:
    """Per-sequence metrics from one motion.npz dict (see synth/sequence_io.py for the keys)."""
    out: dict = {"id": meta.get("id"), "group": meta.get("group"), "object": meta.get("object")}
    notes = []
    if "body_vertices" not in m or "body_faces" not in m:
        raise ValueError("motion.npz has no body_vertices/body_faces")
    bv = np.asarray(m["body_vertices"], np.float64)
    if bv.ndim == 2:
        bv = bv[None]
    fps = float(np.asarray(m.get("fps", meta.get("fps", 30.0))))
    out["frames"] = int(bv.shape[0])
    last = bv[-1]
    hand = _ids(m, "hand_vertex_ids") if "hand_vertex_ids" in m else _ids(m, "right_hand_ids", "left_hand_ids")
    feet = _ids(m, "left_heel_ids", "right_heel_ids", "left_toe_ids", "right_toe_ids")
    if "object_vertices" in m and "object_faces" in m:
        g = M.grasp_metrics(last, m["body_faces"], m["object_vertices"], m["object_faces"], hand_vertex_ids=hand,
                            foot_vertex_ids=feet, volume=volume)
        out.update(g)
    else:
        notes.append("no object mesh: grasp metrics skipped")
    out["non_collision"] = M.non_collision_score(bv)
    sv = np.asarray(m.get("support_vertices", np.zeros((0, 3))), np.float64).reshape(-1, 3)
    if len(sv):
        out.update(M.support_penetration(bv, sv))
    if "left_heel_ids" in m and "right_heel_ids" in m and bv.shape[0] >= 2:
        lh = bv[:, np.asarray(m["left_heel_ids"], np.int64)].mean(1)
        rh = bv[:, np.asarray(m["right_heel_ids"], np.int64)].mean(1)
        out["skating"] = M.foot_skating_ratio(lh, rh, fps)
    else:
        notes.append("no heel vertex ids: skating skipped")
    if notes:
        out["notes"] = notes
    return out


def _mean(rows: Iterable[dict], key: str):
    vals = [float(r[key]) for r in rows if key in r and r[key] is not None]
    return (float(np.mean(vals)), len(vals)) if vals else (None, 0)


def evaluate_run(run_dir: Path, reference: Path | None = None, volume: bool = True, limit: int | None = None,
                 log=None, mocap_reference: Path | None = None, mocap_split: str | None = "val",
                 physics: bool = False, friction: float = 1.0) -> dict:
    """Every metric that applies to the run; see the module docstring. Returns a JSON-able dict.

    mocap_reference: real mocap (a `synth data mocap` dataset or raw clips) for the naturalness
    ratios; physics: the MuJoCo hold / lift checks at the grasp frame (synth/physics_eval.py)."""
    from synth import naturalness_eval as NE

    t0 = time.time()
    dirs, failed = sequence_dirs(run_dir)
    if limit is not None:
        dirs = dirs[:limit]
    rows, errors = [], []
    markers: dict[str, list] = {}
    motion_markers: dict[str, list] = {}
    joints = []
    nat_rows, nat_joints, phys_rows = [], [], []
    from synth.sequence_io import approach_view

    for n, d in enumerate(dirs):
        try:
            m_all, meta = _load(d)
            meta.setdefault("id", d.name)
            m = approach_view(m_all, meta)
            r = evaluate_sequence(m, meta, volume=volume)
            if meta.get("lift") and m is not m_all:
                r["lift"] = lift_metrics(m_all, meta, volume=volume)
        except Exception as exc:  # one bad sequence never stops the evaluation
            errors.append({"id": d.name, "error": f"{type(exc).__name__}: {exc}"})
            continue
        try:
            nat, nj = NE.sequence_naturalness(m, meta)
            nat_rows.append({**nat, "id": d.name, "skating": r.get("skating")})
            nat_joints.append(nj)
            r["naturalness"] = {k: v for k, v in nat.items() if not isinstance(v, (list, np.ndarray))}
        except Exception as exc:
            r.setdefault("notes", []).append(f"naturalness skipped: {type(exc).__name__}: {exc}")
        if physics:
            phys_rows.append(_physics_row(m, meta, friction))
            r["physics"] = phys_rows[-1]
        rows.append(r)
        key = str(meta.get("group", d.name))
        if "markers" in m:
            markers.setdefault(key, []).append(np.asarray(m["markers"])[-1])
        mm = m.get("motion_markers", m.get("markers"))
        if mm is not None and np.asarray(mm).ndim == 3:
            motion_markers.setdefault(key, []).append(np.asarray(mm))
        if "joints" in m and np.asarray(m["joints"]).ndim == 3:
            joints.append(np.asarray(m["joints"], np.float64))
        if log:
            log(f"[{n + 1}/{len(dirs)}] {d.name}: " + ", ".join(
                f"{k}={r[k]:.3g}" if isinstance(r[k], float) else f"{k}={r[k]}"
                for k in ("contact", "depth_cm", "volume_cm3", "skating") if k in r))

    metrics: dict = {}
    counts: dict = {}
    na: dict = {}
    contact, counts["contact_ratio"] = _mean(rows, "contact")
    metrics["contact_ratio"] = contact
    for k in ("volume_cm3", "depth_cm", "contact_area_cm2", "skating", "non_collision", "support_depth_cm",
              "support_frames"):
        metrics[k], counts[k] = _mean(rows, k)
    metrics["success_rate"], counts["success_rate"] = _mean(rows, "success")
    groups = {k: v for k, v in markers.items() if len(v) >= 2}
    if groups:
        metrics["apd"] = float(np.mean([M.apd(np.stack(v)) for v in groups.values()]))
        counts["apd"] = len(groups)
    else:
        metrics["apd"] = None
        na["apd"] = "no group with >= 2 samples with markers"

    if reference is not None:
        _reference_metrics(Path(reference), motion_markers, joints, metrics, counts, na)
    else:
        metrics["ade"] = metrics["pskl_j_pred_gt"] = metrics["pskl_j_gt_pred"] = None
        na["ade"] = na["pskl_j_pred_gt"] = na["pskl_j_gt_pred"] = "needs ground truth: pass --reference RUN_DIR"
    for k, v in metrics.items():
        if v is None and k not in na:
            na[k] = "no sequence had the inputs"
    ref_nat = None
    if mocap_reference is not None:
        ref_nat = NE.reference_naturalness(Path(mocap_reference), split=mocap_split, log=log)
    naturalness = NE.compare(nat_rows, nat_joints, ref_nat) if nat_rows else None
    physics_summary = None
    if physics:
        from synth.physics_eval import summarize_physics

        physics_summary = summarize_physics(phys_rows)
    lifts = [r["lift"] for r in rows if "lift" in r]
    lift_summary = None
    if lifts:
        keys = [k for k in lifts[0] if k != "frames"]
        lift_summary = {"n": len(lifts), **{k: _mean(lifts, k)[0] for k in keys},
                        "worst_top_contact": float(min(x["top_contact"] for x in lifts))}
    return {
        "run_dir": str(run_dir), "reference": str(reference) if reference else None,
        "num_sequences": len(dirs) + len(failed), "num_evaluated": len(rows),
        "failed_sequences": failed, "errors": errors,
        "metrics": metrics, "counts": counts, "not_available": na, "paper": PAPER_VALUES,
        "per_sequence": rows, "naturalness": naturalness,
        "mocap_reference": str(mocap_reference) if mocap_reference else None, "physics": physics_summary,
        "lift": lift_summary, "seconds": round(time.time() - t0, 2),
    }


def _physics_row(m: dict, meta: dict, friction: float) -> dict:
    """The hold / lift checks of one sequence; a failure is that sequence's row, never the run's."""
    try:
        from synth.physics_eval import physics_for_sequence

        return physics_for_sequence(m, meta, friction=friction)
    except Exception as exc:
        return {"id": meta.get("id"), "object": meta.get("object"), "status": "error",
                "reason": f"{type(exc).__name__}: {exc}"}


def _reference_metrics(ref: Path, motion_markers: dict, joints: list, metrics: dict, counts: dict, na: dict) -> None:
    rdirs, _ = sequence_dirs(ref)
    ref_markers: dict[str, np.ndarray] = {}
    ref_joints = []
    for d in rdirs:
        m, meta = _load(d)
        key = str(meta.get("group", d.name))
        mm = m.get("motion_markers", m.get("markers"))
        if mm is not None and key not in ref_markers:
            ref_markers[key] = np.asarray(mm, np.float64)
        if "joints" in m:
            ref_joints.append(np.asarray(m["joints"], np.float64))
    errs = []
    for key, samples in motion_markers.items():
        gt = ref_markers.get(key)
        same = [s for s in samples if gt is not None and s.shape == gt.shape]
        if same:
            errs.append(M.ade(np.stack(same), gt))
    metrics["ade"], counts["ade"] = (float(np.mean(errs)), len(errs)) if errs else (None, 0)
    if not errs:
        na["ade"] = "no group shared with the reference with matching marker shapes"
    J = {j.shape[1] for j in joints} | {j.shape[1] for j in ref_joints}
    if joints and ref_joints and len(J) == 1:
        T = min(min(j.shape[0] for j in joints), min(j.shape[0] for j in ref_joints))
        if T >= 4:
            kl = M.pskl_j(np.stack([j[:T] for j in joints]), np.stack([j[:T] for j in ref_joints]))
            metrics["pskl_j_pred_gt"], metrics["pskl_j_gt_pred"] = kl
            counts["pskl_j_pred_gt"] = counts["pskl_j_gt_pred"] = len(joints)
            return
    metrics["pskl_j_pred_gt"] = metrics["pskl_j_gt_pred"] = None
    na["pskl_j_pred_gt"] = na["pskl_j_gt_pred"] = "joints missing or of different joint counts in run/reference"


def format_table(result: dict) -> str:
    """The paper's numbers beside ours, one metric per line."""
    lines = [f"{'metric':<34}{'ours':>10}{'paper':>10}  {'n':>5}  paper row / note", "-" * 96]
    for key, label, paper, row, _lower in PAPER:
        v = result["metrics"].get(key)
        ours = "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.4g}"
        pap = "-" if paper is None else f"{paper:g}"
        note = row if v is not None else f"{row}; n/a: {result['not_available'].get(key, '')}"
        lines.append(f"{label:<34}{ours:>10}{pap:>10}  {result['counts'].get(key, 0):>5}  {note}")
    lines.append("-" * 96)
    lines.append(f"sequences: {result['num_evaluated']} evaluated of {result['num_sequences']}"
                 f" ({len(result['failed_sequences'])} failed in generate, {len(result['errors'])} unreadable)"
                 f" in {result['seconds']} s")
    return "\n".join(lines)


def main_eval(run_dir: str, json_path: str | None, reference: str | None, volume: bool, limit: int | None,
              quiet: bool, mocap_reference: str | None = None, mocap_split: str | None = "val",
              physics: bool = False, friction: float = 1.0) -> int:
    from synth.naturalness_eval import format_naturalness

    run = Path(run_dir)
    try:
        res = evaluate_run(run, Path(reference) if reference else None, volume=volume, limit=limit,
                           log=None if quiet else (lambda s: print(s, file=sys.stderr)),
                           mocap_reference=Path(mocap_reference) if mocap_reference else None,
                           mocap_split=mocap_split, physics=physics, friction=friction)
    except (FileNotFoundError, ValueError) as exc:
        print(f"synth eval: {exc}", file=sys.stderr)
        return 2
    print(format_table(res))
    if res.get("lift"):
        lf = res["lift"]
        print(f"\nlift ({lf['n']} sequences, at its top): contact {lf['top_contact']:.3f} (worst "
              f"{lf['worst_top_contact']:.0f}), depth {lf['top_depth_cm']:.3f} cm, volume "
              f"{lf.get('top_volume_cm3') or 0:.3f} cm^3, object rise {lf['rise_cm']:.1f} cm, heel slide "
              f"{lf.get('heel_slide_cm') or 0:.2f} cm")
    if res.get("naturalness"):
        print()
        print(format_naturalness(res["naturalness"]))
    if res.get("physics"):
        from synth.physics_eval import format_physics

        print()
        print(format_physics(res["physics"]))
    out = Path(json_path) if json_path else run / "eval.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=json_default))
    print(f"wrote {out}")
    return 0 if res["num_evaluated"] > 0 else 1
