"""Bootstrap synthesizer grasps under the MuJoCo hold / squeeze / lift tests, per object.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_grasp_physics.py --objects builtin \
        --object soup_can mug plate --n 8 [--json F] [--save DIR]

For each object: its `synth eval grasp` placement (seed --seed), n grasps of the bootstrap synthesizer
(saga.grasp.synthesize, default steps) in one batch, the contact / interpenetration metrics of
`synth eval grasp` and the physics tests of docs/physics.md at --friction. Prints one row per object
(grasp types, contact, volume, depth, accepted, static / squeeze / lift held, seconds per grasp) and
the totals, over all grasps and over those a pipeline keeps (valid and accepted), then the squeeze
hold rate of the grasps whose force-closure margin (saga.grasp.synthesize.grasp_closure_margin) is
under / at least 0.15; the json holds each grasp's margin. --set FIELD=VALUE overrides SynthConfig
fields. --save DIR writes each object's bodies (params.npz) for close-up renders.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", default="builtin", help="object library (folder or 'builtin')")
    ap.add_argument("--object", nargs="+", default=None, help="object ids (default: all of the library)")
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--friction", type=float, default=1.0)
    ap.add_argument("--json", default=None)
    ap.add_argument("--save", default=None)
    ap.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                    help="SynthConfig overrides, e.g. --set close_steps=100 balance_weight=0")
    a = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    from saga.body.model import default_body
    from saga.grasp.synthesize import SynthConfig, grasp_closure_margin, synthesize_batch
    from scenes.objects import load_objects
    from synth.eval_grasp.evaluation import body_metrics, grasp_physics, make_scene

    bm = default_body("cpu")
    objs, _ = load_objects(a.objects)
    if a.object:
        objs = [o for o in objs if o.id in a.object]
    fields = SynthConfig.__dataclass_fields__
    over = {}
    for kv in a.set:
        k, v = kv.split("=", 1)
        if k not in fields:
            ap.error(f"--set: SynthConfig has no field {k!r}")
        t = type(getattr(SynthConfig(), k))
        over[k] = v.lower() in ("1", "true", "yes") if t is bool else t(v)
    rows = []
    print(f"{'object':24s} {'types':28s} cont  vol   dep  acc  static squeeze lift  s/grasp")
    for obj in objs:
        scene = make_scene(obj, a.seed, a.n, (0.7, 1.5), True)
        rng = np.random.default_rng([a.seed, zlib.crc32(obj.id.encode()), 1])
        box = scene.support_box()
        t0, c0 = time.perf_counter(), time.process_time()
        torch.manual_seed(a.seed)
        params, cands, info = synthesize_batch(bm, scene.gobj, np.repeat(scene.pose[None], a.n, 0),
                                               None if box is None else np.repeat(box[None], a.n, 0),
                                               scene.phenotypes[:a.n], rng, SynthConfig(**over))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        m = body_metrics(bm, params, scene, volume=True)
        valid = info["valid"].cpu().numpy()
        margin = grasp_closure_margin(bm, params.detach(), info["geom"]).cpu().numpy()
        ph = grasp_physics(bm, params.detach(), scene, a.friction)
        ps = ph["per_sample"]
        kinds = [c.kind if c is not None else "none" for c in cands]
        r = {"object": obj.id, "kinds": kinds, "valid": valid.tolist(),
             "contact": m["contact"], "volume_cm3": m["volume_cm3"], "depth_cm": m["depth_cm"],
             "accepted": [bool(x and v) for x, v in zip(m["accepted"], valid)],
             "closure_margin": [float(x) for x in margin],
             "static": ps["static"], "squeeze": ps["squeeze"], "lift": ps["lift"], "status": ps["status"],
             "seconds_per_grasp": wall / a.n, "cpu_seconds_per_grasp": cpu / a.n}
        rows.append(r)
        kc = ",".join(f"{k}:{v}" for k, v in Counter(kinds).items())
        print(f"{obj.id:24s} {kc:28s} {np.mean(r['contact']):.2f} {np.mean(r['volume_cm3']):5.2f} "
              f"{np.mean(r['depth_cm']):5.2f} {np.mean(r['accepted']):.2f} {np.mean(r['static']):6.2f} "
              f"{np.mean(r['squeeze']):7.2f} {np.mean(r['lift']):5.2f} {wall / a.n:6.1f}", flush=True)
        if a.save:
            d = Path(a.save)
            d.mkdir(parents=True, exist_ok=True)
            np.savez(d / f"{obj.id}.npz", transform=np.asarray(scene.placement.transform), kinds=np.array(kinds),
                     **{k: v for k, v in params.detach().numpy().items()})
    tot = {k: float(np.mean(sum((r[k] for r in rows), []))) for k in
           ("contact", "volume_cm3", "depth_cm", "accepted", "static", "squeeze", "lift")}
    print("all".ljust(53), " ".join(f"{k}={v:.3f}" for k, v in tot.items()))
    # the grasps a pipeline keeps: valid (the IK reached the wrist target) and through the quality filter
    kept = sum((r["accepted"] for r in rows), [])
    tot["kept"] = int(sum(kept))
    for k in ("static", "squeeze", "lift", "volume_cm3", "depth_cm"):
        v = [x for x, a in zip(sum((r[k] for r in rows), []), kept) if a]
        tot[f"kept_{k}"] = float(np.mean(v)) if v else None
    print(f"kept (valid and accepted): {tot['kept']} of {len(kept)}",
          " ".join(f"{k}={tot['kept_' + k]:.3f}" for k in ("static", "squeeze", "lift", "volume_cm3", "depth_cm")
                   if tot["kept_" + k] is not None))
    # the force-closure margin (saga.grasp.closure) against the squeeze test
    allm = sum((r["closure_margin"] for r in rows), [])
    allq = sum((r["squeeze"] for r in rows), [])
    for lo, hi in ((-9, 0.15), (0.15, 9)):
        q = [x for x, m in zip(allq, allm) if lo <= m < hi]
        print(f"closure margin {'< 0.15' if lo < 0 else '>= 0.15'}: {len(q)} grasps, squeeze held "
              f"{np.mean(q) if q else float('nan'):.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"args": vars(a), "rows": rows, "all": tot}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
