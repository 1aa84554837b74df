"""WholeGrasp-VAE prior temperature on TRAINING objects (how saga/weights/wholegrasp.json's
sampling_temperature was chosen, docs/benchmarks/wholegrasp.md "Prior temperature 2").

    .venv/bin/python benchmarks/grasp_temperature.py                       # sample APD only (~1 min)
    .venv/bin/python benchmarks/grasp_temperature.py --opt --objects mug,drill,cereal_box,wineglass --temps 1,1.5,2

Sample-only: the mean marker APD of 16 prior samples per object at each T, and its ratio to T = 1
(compare with the record's sample_metrics: training grasps' APD / the model's). --opt: the same
samples through GraspPose-Opt, measured as `synth eval grasp` does, beside the bootstrap synthesizer
at that placement. Seed 0, one placement per object (the eval's scenes).
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine_info  # noqa: E402

TRAIN_OBJECTS = "mug,drill,cereal_box,wineglass,hammer,plate,sugar_box,frying_pan,banana,soup_can"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", default=TRAIN_OBJECTS)
    ap.add_argument("--temps", default="1,1.5,2,2.5")
    ap.add_argument("--opt", action="store_true", help="also run GraspPose-Opt and the synthesizer (~2 min per row)")
    ap.add_argument("--libs", default="../shared/data/objects/ycb,builtin")
    args = ap.parse_args()
    torch.set_num_threads(1)
    from saga.body.model import default_body
    from saga.grasp.optimize import grasp_pose_opt
    from saga.grasp.train import marker_apd
    from saga.grasp.vae import sample_grasps
    from synth.eval_grasp.evaluation import (_opt_config, body_metrics, load_models, make_scene, run_bootstrap,
                                             select_objects, summarize)

    print(f"machine: {machine_info()}")
    temps = [float(t) for t in args.temps.split(",")]
    lm = load_models(None)[0]
    trained = set(lm.meta.get("data", {}).get("train", {}).get("objects", []))
    bm = default_body("cpu")
    apd: dict = {}
    for obj in select_objects(args.libs, args.objects.split(","), []):
        if trained and obj.id not in trained:
            print(f"{obj.id}: not a training object of these weights, skipped")
            continue
        scene = make_scene(obj, 0, 16, (0.7, 1.5), False)
        R, c = scene.pose[:3, :3], scene.pose[:3, 3]
        if args.opt:
            b = run_bootstrap(bm, scene, 16, 0, (160, 140), True)["with"]
            print(f"{obj.id} synthesizer: APD {b['apd']:.3f} contact {b['contact_ratio']:.2f} "
                  f"vol {b['volume_cm3']:.2f} depth {b['depth_cm']:.2f} filter {b['accepted_rate']:.2f}", flush=True)
        for tau in temps:
            s = sample_grasps(lm.model, scene.gobj.points @ R.T, scene.gobj.normals @ R.T,
                              float(scene.placement.height), 16, 0, temperature=tau)
            apd.setdefault(tau, []).append(marker_apd(s["markers"]) * 100)
            if not args.opt:
                continue
            t = time.perf_counter()
            p, _ = grasp_pose_opt(bm, scene.geometry(16), s["markers"] + torch.as_tensor(c), s["marker_contact"],
                                  s["object_contact"], None, _opt_config((300, 400, 500), True))
            m = body_metrics(bm, p, scene, True)
            r = summarize(m, m["markers"])
            print(f"{obj.id} T {tau:g}: APD {r['apd']:.3f} contact {r['contact_ratio']:.2f} vol {r['volume_cm3']:.2f} "
                  f"depth {r['depth_cm']:.2f} filter {r['accepted_rate']:.2f} ({(time.perf_counter() - t) / 16:.1f} s/grasp)",
                  flush=True)
    if 1.0 in apd:
        for tau, v in apd.items():
            print(f"T {tau:g}: sample APD {np.mean(v):.1f} cm over {len(v)} objects, {np.mean(v) / np.mean(apd[1.0]):.2f}x T = 1")
    rec = lm.meta.get("sample_metrics", {}).get("train", {})
    if rec:
        print(f"record: the model's samples {rec['apd_cm']:.1f} cm, its training grasps {rec['data_apd_cm']:.1f} cm "
              f"({rec['data_apd_cm'] / rec['apd_cm']:.2f}x)")


if __name__ == "__main__":
    main()
