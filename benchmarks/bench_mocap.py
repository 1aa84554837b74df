"""Mocap ingestion speed: readers and retargeting per frame (CPU).

    .venv/bin/python benchmarks/bench_mocap.py [--threads 1]
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import torch

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "motion"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, torch {torch.__version__}, "
          f"threads {a.threads}, load avg {os.getloadavg()[0]:.1f}")
    from saga.data.asf_amc import load_asf_amc
    from saga.data.bvh import read_bvh
    from saga.data.retarget import Retargeter

    t = time.perf_counter()
    c = load_asf_amc(SHARED / "cmu/asfamc/02/02_06.amc", SHARED / "cmu/asfamc/02/02.asf")
    print(f"read ASF/AMC 02_06: {c.num_frames} frames in {time.perf_counter() - t:.2f} s")
    t = time.perf_counter()
    b = read_bvh(SHARED / "cmu/bvh/131_01.bvh")
    print(f"read BVH 131_01: {b.num_frames} frames in {time.perf_counter() - t:.2f} s")
    t = time.perf_counter()
    rt = Retargeter()
    print(f"Retargeter init (cmu_mb rig cached): {time.perf_counter() - t:.2f} s")
    for clip in (c, b):
        rt(clip.segment(0, 120))  # warm-up
        t = time.perf_counter()
        r = rt(clip)
        dt = time.perf_counter() - t
        n = r.params.batch_size
        st = r.stats
        print(f"retarget {clip.name}: {n} frames @30 fps in {dt:.2f} s = {1000 * dt / n:.1f} ms/frame; "
              f"marker err {100 * st['marker_err_mean_m']:.2f} cm mean / {100 * st['marker_err_max_m']:.1f} max; "
              f"slide planted {100 * st['src_slide_m_per_frame']:.2f} src vs {100 * st['anny_slide_m_per_frame']:.2f} "
              f"Anny cm/frame")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
