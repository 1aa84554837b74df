"""USD export speed and size: one 61-frame Anny sequence (body 13718 vertices, 104 joints, a textured
object, a support, a ground plane, two cameras) in each mode.

    .venv/bin/python benchmarks/bench_usd.py [--frames 61] [--repeats 3] [--usda]

Prints export time (median of the repeats), file size, validation time and the UsdSkel.BakeSkinning
error against our vertices (skel mode), plus machine info. The scene builder is shared with the tests.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=61)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--usda", action="store_true")
    a = ap.parse_args()

    import torch
    from pxr import Usd

    from scenes.usd_export import export_usd, validate_usd
    from test_usd import anny_scene, baked_points, write_texture

    torch.set_num_threads(1)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"python {platform.python_version()}, usd {'.'.join(map(str, Usd.GetVersion()))}, torch threads 1")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        t0 = time.perf_counter()
        scene = anny_scene(T=a.frames, texture=write_texture(d / "tex.png"))
        print(f"scene: {a.frames} frames, body {scene.mesh('body').num_vertices()} vertices, "
              f"{len(scene.mesh('body').skeleton.joint_names)} joints (built in {time.perf_counter() - t0:.1f} s)")
        print(f"{'mode':7s} {'format':6s} {'export s':>9s} {'size MB':>8s} {'validate s':>10s} {'bake err mm':>11s}")
        for mode in ("skel", "points"):
            path = d / f"scene_{mode}.{'usda' if a.usda else 'usdc'}"
            times = []
            for _ in range(a.repeats):
                t0 = time.perf_counter()
                export_usd(scene, path, mode=mode, usda=a.usda)
                times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            errs = validate_usd(path)
            tv = time.perf_counter() - t0
            assert not errs, errs
            bake = "-"
            if mode == "skel":
                b = baked_points(path, "/World/body_rig/body", a.frames)
                bake = f"{np.abs(b - scene.mesh('body').vertices).max() * 1e3:.4f}"
            print(f"{mode:7s} {path.suffix[1:]:6s} {statistics.median(times):9.2f} {path.stat().st_size / 1e6:8.2f} "
                  f"{tv:10.2f} {bake:>11s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
