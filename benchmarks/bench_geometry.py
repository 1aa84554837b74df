"""Speed and accuracy of saga.geometry / saga.metrics on this machine.

    .venv/bin/python benchmarks/bench_geometry.py [--objects 005_tomato_soup_can,011_banana] [--resolutions 0.002,0.003,0.004]

Prints: SDF-grid build time and trilinear error vs the exact mesh distance (near-surface
points) per object and node spacing; SDF query throughput (1,600 hand vertices, batch 64);
nearest-distance throughput (2,048 object points vs a 13,718-vertex Anny body, batch 1 and 16);
interpenetration volume (exact manifold3d boolean and 1 mm voxel fallback) and full
per-sample grasp metrics for an Anny body / YCB object pair.
"""
from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from saga import metrics as M
from saga.geometry import SDFGrid, mesh_signed_distance, nearest, signed_distance_to_vertices, vertex_normals

YCB = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "objects" / "ycb"
DEFAULT_OBJECTS = "005_tomato_soup_can,011_banana,077_rubiks_cube,037_scissors,028_skillet_lid"


def machine_info() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",)
    return (f"{platform.platform()} | {cpu} | {os.cpu_count()} cores | torch {torch.__version__} "
            f"({torch.get_num_threads()} threads) | load avg {load[0]:.2f}")


def timeit(fn, repeat=5, warmup=1):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def load_ycb(name: str) -> trimesh.Trimesh:
    return trimesh.load(YCB / name / "nontextured.ply", process=False)


def bench_sdf_accuracy(objects, resolutions):
    print("\n## SDF grid: build time and trilinear error vs exact (near-surface points)")
    print(f"{'object':<26}{'spacing mm':>11}{'nodes':>16}{'build s':>9}{'max err<=5mm':>14}"
          f"{'p99 err<=2cm':>14}{'max err<=2cm':>14}")
    for name in objects:
        rng = np.random.default_rng(0)
        if not (YCB / name).exists():
            print(f"{name:<26} (missing, skipped)")
            continue
        mesh = load_ycb(name)
        pts, fid = trimesh.sample.sample_surface(mesh, 20000, seed=0)
        pts = pts + mesh.face_normals[fid] * rng.uniform(-0.01, 0.02, (len(pts), 1))
        ref = mesh_signed_distance(mesh.vertices, mesh.faces, pts)
        for res in resolutions:
            with tempfile.TemporaryDirectory() as tmp:
                t = time.perf_counter()
                g = SDFGrid.from_mesh(mesh.vertices, mesh.faces, resolution=res, cache_dir=tmp)
                tb = time.perf_counter() - t
            err = np.abs(g.query(torch.tensor(pts, dtype=torch.float32)).numpy() - ref)
            n5, n20 = np.abs(ref) <= 0.005, np.abs(ref) <= 0.02
            print(f"{name:<26}{g.spacing * 1000:>11.2f}{'x'.join(map(str, g.shape)):>16}{tb:>9.2f}"
                  f"{err[n5].max() * 1000:>12.3f}mm{np.percentile(err[n20], 99) * 1000:>12.3f}mm"
                  f"{err[n20].max() * 1000:>12.3f}mm")


def anny_body():
    import anny

    model = anny.Anny().to(torch.float32)
    with torch.no_grad():
        v = model()["vertices"][0].numpy().astype(np.float64)
    return v, model.get_triangular_faces().numpy().astype(np.int64)


def bench_queries(body_v, body_f, obj):
    print("\n## Queries (CPU, median of 5)")
    grid = SDFGrid.from_mesh(obj.vertices, obj.faces, resolution=0.002)
    c = torch.tensor(obj.vertices.mean(0), dtype=torch.float32)
    hand = c + 0.05 * torch.randn(64, 1600, 3)
    t = timeit(lambda: grid.query(hand))
    print(f"SDF query 64 x 1600 pts:             {t * 1e3:8.2f} ms  ({64 * 1600 / t / 1e6:.2f} M pts/s)")
    hp = hand.clone().requires_grad_(True)
    t = timeit(lambda: grid.query(hp).sum().backward())
    print(f"SDF query + backward 64 x 1600:       {t * 1e3:8.2f} ms")
    pose = torch.eye(4).repeat(64, 1, 1)
    t = timeit(lambda: grid.query(hand, pose))
    print(f"SDF query with per-sample pose:       {t * 1e3:8.2f} ms")

    bv = torch.tensor(body_v, dtype=torch.float32)
    bf = torch.tensor(body_f)
    op = torch.tensor(trimesh.sample.sample_surface(obj, 2048, seed=0)[0], dtype=torch.float32)
    for B in (1, 16):
        x = op[None].repeat(B, 1, 1)
        y = bv[None].repeat(B, 1, 1)
        t = timeit(lambda: nearest(x, y), repeat=3)
        print(f"nearest 2048 obj pts vs 13718 verts, B={B:<2} {t * 1e3:8.2f} ms  (k-d tree)")
        if B == 1:
            t = timeit(lambda: nearest(x, y, method="brute"), repeat=3)
            print(f"  same with brute-force cdist, B={B:<2}     {t * 1e3:8.2f} ms  (the GPU path)")
        xr = x.clone().requires_grad_(True)
        yr = y.clone().requires_grad_(True)
        t = timeit(lambda: nearest(xr, yr)[0].sum().backward(), repeat=3)
        print(f"  + backward (grad to both), B={B:<2}     {t * 1e3:8.2f} ms")
        n = vertex_normals(y, bf)
        t = timeit(lambda: signed_distance_to_vertices(x, y, vertex_normals(y, bf)), repeat=3)
        print(f"  signed dist to body incl. normals B={B:<2} {t * 1e3:8.2f} ms")
        del n


def bench_metrics(body_v, body_f, obj):
    print("\n## Per-pair metrics (Anny body, object centred on the right-most vertex)")
    tip = body_v[np.argmin(body_v[:, 0])]
    ov = obj.vertices - obj.vertices.mean(0) + tip
    t = timeit(lambda: M.interpenetration_volume(body_v, body_f, ov, obj.faces, method="exact"), repeat=3)
    vol = M.interpenetration_volume(body_v, body_f, ov, obj.faces, method="exact")
    print(f"interpenetration volume exact (manifold3d): {t * 1e3:8.1f} ms  -> {vol:.3f} cm^3")
    t = timeit(lambda: M.interpenetration_volume(body_v, body_f, ov, obj.faces, method="voxel"), repeat=1, warmup=0)
    vox = M.interpenetration_volume(body_v, body_f, ov, obj.faces, method="voxel")
    print(f"interpenetration volume voxel 1 mm:         {t * 1e3:8.1f} ms  -> {vox:.3f} cm^3")
    t = timeit(lambda: M.interpenetration_depth(body_v, ov, obj.faces), repeat=3)
    print(f"interpenetration depth (exact):             {t * 1e3:8.1f} ms  -> {M.interpenetration_depth(body_v, ov, obj.faces):.3f} cm")
    t = timeit(lambda: M.grasp_metrics(body_v, body_f, ov, obj.faces), repeat=3)
    print(f"grasp_metrics (all per-sample grasp metrics): {t * 1e3:6.1f} ms")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", default=DEFAULT_OBJECTS)
    ap.add_argument("--resolutions", default="0.002,0.003,0.004")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (default 1: on a shared, oversubscribed box more threads are slower)")
    ap.add_argument("--skip-accuracy", action="store_true")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(machine_info())
    if not YCB.exists():
        raise SystemExit(f"{YCB}: YCB objects not found (need ../shared beside the checkout)")
    t = time.perf_counter()
    mesh_signed_distance(np.eye(3), np.array([[0, 1, 2]]), np.zeros((1, 3)))
    print(f"Warp kernel load/compile (first use): {time.perf_counter() - t:.1f} s")
    if not args.skip_accuracy:
        bench_sdf_accuracy(args.objects.split(","), [float(r) for r in args.resolutions.split(",")])
    body_v, body_f = anny_body()
    obj = load_ycb("005_tomato_soup_can")
    bench_queries(body_v, body_f, obj)
    bench_metrics(body_v, body_f, obj)


if __name__ == "__main__":
    main()
