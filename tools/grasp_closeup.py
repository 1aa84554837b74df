"""Close-up sheet of saved grasps: the right hand and the object from three sides (orthographic).

    .venv/bin/python -m tools.grasp_closeup runs/g1/mug.npz --objects builtin --object mug --out runs/g1/mug.png

The .npz holds BodyParams fields (B, ...) and the object `transform` (4, 4), as
benchmarks/bench_grasp_physics.py --save writes them. One row per grasp (at most --rows), columns:
seen along the palm normal, from the thumb side, and from above.
"""
from __future__ import annotations

import argparse

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("npz")
    ap.add_argument("--objects", default="builtin")
    ap.add_argument("--object", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--rows", type=int, default=4)
    a = ap.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from saga.body.model import BodyParams, default_body
    from saga.grasp.parts import grasp_parts
    from scenes.objects import load_objects
    from synth.eval_grasp.figures import BODY_RGB, draw_meshes

    z = dict(np.load(a.npz))
    T = z.pop("transform")
    kinds = z.pop("kinds", None)
    obj = next(o for o in load_objects(a.objects)[0] if o.id == a.object)
    bm = default_body("cpu")
    p = BodyParams.from_numpy(z)
    with torch.no_grad():
        out = bm(p, full=True)
    V = out.vertices.numpy()
    parts = grasp_parts()
    rh = parts.rhand.numpy()
    F = parts.rhand_faces.numpy()
    ov = np.asarray(obj.vertices, np.float64) @ T[:3, :3].T + T[:3, 3]
    B = min(a.rows, len(V))
    fig, axs = plt.subplots(B, 3, figsize=(9, 3 * B), squeeze=False)
    wj = bm.joint_index("wrist.R")
    for b in range(B):
        h = V[b, rh]
        W = out.bone_poses[b, wj].numpy()
        n = W[:3, :3] @ np.asarray(_palm_local(bm), np.float64)
        c = h.mean(0)
        box = np.stack([c - 0.09, c + 0.09])
        for k, (d, title) in enumerate(((n, "along palm normal"), (-np.cross(n, W[:3, 1]), "side"),
                                        ((0.0, 0.0, -1.0), "from above"))):
            up = (0.0, 1.0, 0.0) if k == 2 else (0.0, 0.0, 1.0)
            draw_meshes(axs[b, k], [(ov, obj.faces, (0.35, 0.55, 0.85)), (h, F, BODY_RGB)], d, up=up, bounds=box)
            axs[b, k].set_title(f"{b}: {'' if kinds is None else kinds[b]} {title}", fontsize=8)
    fig.tight_layout()
    fig.savefig(a.out, dpi=90)
    return 0


def _palm_local(bm):
    import torch

    from saga.body.model import BodyParams
    from saga.grasp.parts import grasp_parts

    with torch.no_grad():
        o = bm(BodyParams.zeros(1))
    W = o.bone_poses[0, bm.joint_index("wrist.R")].numpy()
    return W[:3, :3].T @ grasp_parts().palm_normal


if __name__ == "__main__":
    raise SystemExit(main())
