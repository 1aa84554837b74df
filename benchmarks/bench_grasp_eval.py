"""Seconds per grasp of WholeGrasp sampling + GraspPose-Opt at batch 16,
on the same object placement `synth eval grasp` uses; wall and process CPU time (the box is shared).

Usage: .venv/bin/python benchmarks/bench_grasp_eval.py --weights W.pt [--object bottle] [--n 16] [--threads 1]
       [--opt-steps 300,400,500]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--weights", required=True, help="a WholeGrasp-VAE checkpoint (any kind)")
    ap.add_argument("--object", default="bottle", help="a built-in object id (default bottle, a validation object)")
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--opt-steps", default="300,400,500")
    a = ap.parse_args()
    import torch

    torch.set_num_threads(a.threads)
    from _machine import machine_info

    from saga.body.model import default_body
    from saga.grasp.optimize import grasp_pose_opt
    from saga.grasp.vae import sample_grasps
    from scenes.objects import load_builtin
    from synth.eval_grasp.evaluation import _opt_config, _steps, load_models, make_scene

    lm = load_models(a.weights)[0]
    scene = make_scene(load_builtin(ids=[a.object])[0], a.seed, a.n, (0.7, 1.5), True)
    bm = default_body()
    R, c = scene.pose[:3, :3], scene.pose[:3, 3]
    print(f"machine: {machine_info()}; load avg {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    w0, c0 = time.perf_counter(), time.process_time()
    s = sample_grasps(lm.model, scene.gobj.points @ R.T, scene.gobj.normals @ R.T, float(scene.placement.height),
                      a.n, a.seed, temperature=lm.temperature)  # the record's sampling temperature
    ws, cs = time.perf_counter() - w0, time.process_time() - c0
    markers = s["markers"] + torch.as_tensor(c)
    if "marker_contact" in s:
        mc, oc = s["marker_contact"], s["object_contact"]
    else:  # no contact outputs and no prior given here: the contact terms get zeros (same cost per step)
        mc, oc = torch.zeros(a.n, markers.shape[1]), torch.zeros(a.n, scene.gobj.points.shape[0])
    init = None
    if "body_params" in s:
        init = s["body_params"].replace(transl=s["body_params"].transl + torch.as_tensor(c)).detach()
    w1, c1 = time.perf_counter(), time.process_time()
    _, info = grasp_pose_opt(bm, scene.geometry(a.n), markers, mc, oc, init,
                             _opt_config(_steps(a.opt_steps, 3, "--opt-steps"), True))
    wo, co = time.perf_counter() - w1, time.process_time() - c1
    print(f"{lm.label} (T = {lm.temperature:g}) on {a.object}, seed {a.seed}, batch {a.n}, GraspPose-Opt steps {a.opt_steps}: sampling {ws:.2f} s wall "
          f"({cs:.2f} s CPU), GraspPose-Opt {wo:.1f} s wall ({co:.1f} s CPU) -> "
          f"{(ws + wo) / a.n:.2f} s per grasp wall, {(cs + co) / a.n:.2f} s CPU; "
          f"marker error after opt {float(info['marker_err'].mean()) * 100:.1f} cm")


if __name__ == "__main__":
    main()
