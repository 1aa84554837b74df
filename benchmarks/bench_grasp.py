"""Grasp dataset benchmark: quality metrics on the accepted set, throughput, picture sheet.

    .venv/bin/python benchmarks/bench_grasp.py --data data/grasps [--sheet docs/grasps_sheet.png]

Prints machine info, the accepted/tried counts and reasons, throughput (accepted grasps per
minute of synthesis time, from summary.json), and on the accepted set: contact rate,
thumb + >= 2 other parts rate, mean interpenetration volume/depth, max feet error.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np


def sheet(data: Path, out: Path, n: int = 16, seed: int = 0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch

    from saga.body.model import BodyParams, default_body
    from saga.grasp.parts import grasp_parts

    files = sorted(data.rglob("b*.npz"))
    items = []
    for f in files:
        with np.load(f, allow_pickle=False) as z:
            for i in range(len(z["markers"])):
                items.append((f, i))
    rng = np.random.default_rng(seed)
    pick = [items[k] for k in rng.permutation(len(items))[:n]]
    bm = default_body()
    parts = grasp_parts()
    cols = 4
    rows = int(np.ceil(len(pick) / cols))
    fig = plt.figure(figsize=(4 * cols, 4 * rows))
    for k, (f, i) in enumerate(pick):
        with np.load(f, allow_pickle=False) as z:
            body = BodyParams.from_numpy({key[5:]: z[key][i:i + 1] for key in z.files if key.startswith("body/")})
            pts = z["points"][i] + z["placement"][i][:3, 3]
            contact = z["object_contact"][i]
            oid, kind = str(z["object_id"]), str(z["kind"][i])
        with torch.no_grad():
            hand = bm(body, vertex_ids=parts.rhand).vertices[0].numpy()
        ax = fig.add_subplot(rows, cols, k + 1, projection="3d")
        c = hand.mean(0)
        ax.plot_trisurf(hand[:, 0], hand[:, 1], hand[:, 2], triangles=parts.rhand_faces.numpy(),
                        color=(0.85, 0.7, 0.6), alpha=0.55, linewidth=0)
        ax.scatter(*pts[~contact].T, s=1.5, c="0.55", depthshade=False)
        ax.scatter(*pts[contact].T, s=4, c="red", depthshade=False)
        r = 0.09
        ax.set_xlim(c[0] - r, c[0] + r); ax.set_ylim(c[1] - r, c[1] + r); ax.set_zlim(c[2] - r, c[2] + r)
        ax.set_box_aspect((1, 1, 1))
        ax.set_title(f"{oid} ({kind}) {contact.sum()} pts", fontsize=9)
        ax.set_axis_off()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="data/grasps")
    ap.add_argument("--sheet", default=None)
    a = ap.parse_args()
    data = Path(a.data)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, python {platform.python_version()}")
    summ = json.loads((data / "summary.json").read_text()) if (data / "summary.json").exists() else {}
    keys = ("part_contact", "depth_cm", "volume_cm3", "feet_err_cm", "object_contact")
    acc = {k: [] for k in keys}
    per = {}
    for f in sorted(data.rglob("b*.npz")):
        with np.load(f, allow_pickle=False) as z:
            for k in keys:
                acc[k].append(z[k])
            per[str(z["object_id"])] = per.get(str(z["object_id"]), 0) + len(z["markers"])
    if not acc["depth_cm"]:
        print("no accepted grasps yet")
        return
    A = {k: np.concatenate(v) for k, v in acc.items()}
    n = len(A["depth_cm"])
    pc = A["part_contact"]
    print(f"accepted {n} over {len(per)} objects; tried {summ.get('tried')}; rejected {summ.get('rejected')}")
    if summ.get("seconds"):
        print(f"throughput: {n / (summ['seconds'] / 60):.2f} accepted grasps / minute of synthesis time "
              f"({summ['seconds'] / 60:.1f} min)")
    print(f"contact: {100 * A['object_contact'].any(1).mean():.1f}% ; thumb + >=2 others: "
          f"{100 * (pc[:, 0] & (pc[:, 1:].sum(1) >= 2)).mean():.1f}%")
    print(f"interpenetration: volume {A['volume_cm3'].mean():.3f} cm^3, depth {A['depth_cm'].mean():.3f} cm (means); "
          f"feet error max {A['feet_err_cm'].max():.2f} cm")
    print("per object:", per)
    if a.sheet:
        sheet(data, Path(a.sheet))
        print("sheet ->", a.sheet)


if __name__ == "__main__":
    main()
