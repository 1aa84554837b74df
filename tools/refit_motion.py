"""Re-run GraspMotion-Opt on the sequences of finished runs and measure the motion against real mocap.

A development tool for the motion stage: the infilled markers, foot contacts, start pose, grasp pose,
object contacts and placement are read back from each sequence's motion.npz, GraspMotion-Opt runs again
with the given config overrides, and the result is measured as `synth eval --mocap-reference` measures a
run (saga.naturalness against the cached real windows) plus the pipeline's cheap checks (hand step,
support depth, last-frame contact and penetration, skating).

    python -m tools.refit_motion runs/nat_ycb runs/nat_builtin --limit 6 --set w_plant=1000 --json out.json
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch


def _value(s: str):
    for cast in (int, float):
        try:
            return cast(s)
        except ValueError:
            pass
    return {"true": True, "false": False, "none": None}.get(s.lower(), s)


def sequence_inputs(seq_dir: Path, objs: dict, vsets: dict, marker_ids: torch.Tensor):
    """MotionOptInputs of a saved sequence, its object contacts and world geometry."""
    from saga.body.model import BodyParams
    from saga.motion_opt import MotionOptInputs
    from saga.pipeline import PipelineInputs
    from synth.job import _grasp_object

    m = dict(np.load(seq_dir / "motion.npz"))
    meta = json.loads((seq_dir / "meta.json").read_text())
    obj = objs[meta["object"]]
    sv = m.get("support_vertices")
    box = None if sv is None or not len(sv) else np.stack([sv.min(0), sv.max(0)]).astype(np.float32)
    inp = PipelineInputs(object_id=obj.id, points=obj.points, normals=obj.normals, sdf=_grasp_object(obj, "cpu").sdf,
                         pose=np.asarray(m["object_pose"], np.float32), height=float(meta["placement"]["height"]),
                         support_box=box)
    world = inp.geometry(1)
    p = {k[len("param_"):]: torch.as_tensor(m[k], dtype=torch.float32) for k in m if k.startswith("param_")}
    params = BodyParams(**p)
    mi = MotionOptInputs(markers=torch.as_tensor(m["motion_markers"]), marker_ids=marker_ids,
                         foot_contact=torch.as_tensor(m["foot_contact"]), start=params.index(slice(0, 1)),
                         end=params.index(slice(-1, None)), obj=world,
                         object_contact=torch.as_tensor(m["object_contact"]), vertex_sets=vsets)
    return mi, m, meta, box


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--limit", type=int, default=0, help="first N sequences per run (0: all)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="MotionOptConfig override")
    ap.add_argument("--reference", type=Path, default=Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motion")
    ap.add_argument("--json", type=Path, help="write per-sequence rows and the comparison here")
    ap.add_argument("--only", default="", help="comma-separated sequence ids (e.g. seq_00003)")
    ap.add_argument("--reblend", action="store_true",
                    help="stored infills with pinned ends: extrapolate the network's end frames and fade the "
                         "offsets in (saga.motion.motionfill.blend_ends), as infill_world now does")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--stored", action="store_true", help="measure the stored motions, no refit")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)

    from saga import metrics as M
    from saga.motion_opt import GraspMotionOpt, MotionOptConfig
    from saga.naturalness import motion_naturalness
    from saga.pipeline import Pipeline, PipelineConfig, support_depth
    from synth.job import _body, _models, _objects
    from synth.naturalness_eval import compare, format_naturalness, reference_naturalness, tracks_from_bones

    cfg = MotionOptConfig()
    for kv in a.set:
        k, v = kv.split("=", 1)
        if k not in {f.name for f in dataclasses.fields(cfg)}:
            raise SystemExit(f"--set {kv}: MotionOptConfig has no field {k!r}")
        setattr(cfg, k, _value(v))
    bm = _body("cpu")
    _, _, prior, _ = _models("auto", "auto", "cpu")
    pipe = Pipeline(bm, None, None, prior, PipelineConfig(grasp_source="bootstrap", motion_source="linear"))
    opt = GraspMotionOpt(bm, cfg, prior)
    labels = list(bm.bone_labels)
    marker_ids = torch.as_tensor(pipe.motion_markers.vertex_ids)
    rows, joints = [], []
    for run in a.runs:
        conf = json.loads((run / "config.json").read_text())["resolved"]
        objs = {o.id: o for o in _objects(conf["objects"])}
        seqs = sorted(d for d in (run / "sequences").iterdir() if (d / "motion.npz").is_file())
        if a.only:
            seqs = [d for d in seqs if d.name in a.only.split(",")]
        for d in seqs[: a.limit or None]:
            mi, m, meta, box = sequence_inputs(d, objs, pipe.vsets, marker_ids)
            if a.reblend:
                from saga.motion.motionfill import blend_ends

                M0 = mi.markers.clone()
                M0[0], M0[-1] = 2 * M0[1] - M0[2], 2 * M0[-2] - M0[-3]
                mi = dataclasses.replace(mi, markers=blend_ends(M0[None], mi.markers[None, 0], mi.markers[None, -1])[0])
            t0 = time.perf_counter()
            if a.stored:
                verts, bones, dt = m["body_vertices"], m["bone_poses"], 0.0
                q = dict(meta["quality"])
            else:
                params, info = opt.run(mi)
                dt = time.perf_counter() - t0
                res = pipe._finish(mi.obj, params, mi.markers, m["marker_contact"], m["object_contact"], mi.foot_contact)
                verts, bones, q = res.vertices, res.bone_poses, dict(res.quality)
                q["support_depth_cm"] = support_depth(verts, box) * 100
                with torch.no_grad():
                    fit = bm(params, marker_ids=marker_ids).markers - mi.markers
                q["fit_mm"] = float(fit.norm(dim=-1).mean() * 1000)
            feet = [verts[:, pipe.vsets_np[k]] for k in ("left_heel", "left_toe", "right_heel", "right_toe")]
            tr = tracks_from_bones(bones, labels, feet, camera_pitch_deg=25.0, camera_preset="aria")
            r = motion_naturalness(tr, 30.0)
            r["skating"] = M.foot_skating_ratio(tr.foot_centroid[:, 0], tr.foot_centroid[:, 2], 30.0)
            r.update(id=f"{run.name}/{d.name}", object=meta["object"], opt_s=dt, **{f"q_{k}": v for k, v in q.items()})
            rows.append(r)
            joints.append(tr.joints)
            print(f"{r['id']:<28} {meta['object']:<24} opt {dt:5.1f}s  pelvis jerk {r['jerk_pelvis']:6.0f}  "
                  f"head {r['jerk_head']:6.0f}  ankle peak {r['ankle_acc_peak']:5.0f}  skate {r['skating']:.3f}  "
                  f"hand step {q.get('max_hand_step_cm', float('nan')):.1f} cm  support {q.get('support_depth_cm', 0):.2f} cm  "
                  f"contact {q.get('last_contact', 0):.0f}  pen {q.get('last_penetration_cm', 0):.2f} cm  fit {q.get('fit_mm', 0):.0f} mm  "
                  f"swings {[s['frames'] for s in r['steps']]}", flush=True)
    ref = reference_naturalness(a.reference, log=lambda s: print(s, file=sys.stderr))
    res = compare(rows, joints, ref)
    print(format_naturalness(res))
    qs = {k: [r[k] for r in rows] for k in rows[0] if k.startswith("q_")}
    print("checks: " + ", ".join(f"{k[2:]} max {max(v):.2f}" for k, v in qs.items()))
    print(f"GraspMotion-Opt median {np.median([r['opt_s'] for r in rows]):.1f} s per sequence ({a.threads} thread)")
    if a.json:
        a.json.write_text(json.dumps({"config": dataclasses.asdict(cfg), "rows": [
            {k: v for k, v in r.items() if k not in ("ankle_speed",)} for r in rows],
            "comparison": {k: v for k, v in res.items() if k not in ("curves", "per_window", "per_sequence_steps")}},
            default=lambda o: o.tolist() if hasattr(o, "tolist") else float(o), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
