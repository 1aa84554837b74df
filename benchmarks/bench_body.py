"""BodyModel forward and forward+backward: full mesh vs the marker+hand+feet subset.

    .venv/bin/python benchmarks/bench_body.py
"""
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine_info  # noqa: E402

from saga.body import BodyModel, BodyParams  # noqa: E402


def subset_ids(bm: BodyModel) -> torch.Tensor:
    from saga.body.markers import load_marker_set, load_vertex_sets

    vs = load_vertex_sets()
    parts = [torch.as_tensor(load_marker_set("grasp143").vertex_ids)]
    for k in ("left_hand", "right_hand", "left_foot", "right_foot"):
        parts.append(torch.as_tensor(vs[k]))
    return torch.unique(torch.cat(parts).long())


def bench(fn, reps):
    fn()
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t) / reps


def main():
    bm = BodyModel()
    ids = subset_ids(bm)
    print(f"machine: {machine_info()}")
    print(f"subset: {ids.numel()} of {bm.num_vertices} vertices (143 markers + hands + feet)")
    print(f"{'batch':>5} {'mode':>8} {'fwd full ms':>12} {'fwd sub ms':>11} {'f+b full ms':>12} {'f+b sub ms':>11} {'speed-up f+b':>12}")
    for B in (1, 16, 64):
        p = BodyParams.zeros(B)
        p.body_pose.normal_(0, 0.2)
        reps = 10 if B < 64 else 4

        def fwd(full):
            with torch.no_grad():
                bm(p, full=True) if full else bm(p, vertex_ids=ids)

        def fb(full):
            q = p.detach().requires_grad_()
            out = bm(q, full=True) if full else bm(q, vertex_ids=ids)
            out.vertices.square().sum().backward()

        shape = bm.shape(p.phenotype[:1])
        pose_only = ["transl", "global_orient", "body_pose", "left_hand", "right_hand", "eyes"]

        def fb_fixed(full):  # phenotype fixed: rest bones and rest rows precomputed once
            q = p.detach().requires_grad_(pose_only)
            out = bm(q, full=True, shape=shape) if full else bm(q, vertex_ids=ids, shape=shape)
            out.vertices.square().sum().backward()

        r = [bench(lambda: fwd(True), reps), bench(lambda: fwd(False), reps),
             bench(lambda: fb(True), reps), bench(lambda: fb(False), reps)]
        print(f"{B:>5} {'all':>8} {r[0]*1e3:12.1f} {r[1]*1e3:11.1f} {r[2]*1e3:12.1f} {r[3]*1e3:11.1f} {r[2]/r[3]:11.1f}x")
        f = [bench(lambda: fb_fixed(True), reps), bench(lambda: fb_fixed(False), reps)]
        print(f"{B:>5} {'fixshape':>8} {'':>12} {'':>11} {f[0]*1e3:12.1f} {f[1]*1e3:11.1f} {f[0]/f[1]:11.1f}x")


if __name__ == "__main__":
    main()
