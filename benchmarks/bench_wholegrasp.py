"""WholeGrasp-VAE speed on this machine: sampling (batch 16), a training step (batch 16), weights size.

Usage: .venv/bin/python benchmarks/bench_wholegrasp.py [--threads 1] [--weights PATH]
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--weights", default=None, help="a .pt to time (default: a fresh model)")
    ap.add_argument("--reps", type=int, default=3)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    from test_grasp_vae import synthetic_records

    from saga.grasp.train import Batcher, GraspTensors
    from saga.grasp.vae import KINDS, VAEConfig, WholeGraspVAE, sample_grasps, size_mb, vae_loss

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, "
          f"torch {torch.__version__}, threads {a.threads}, load avg {os.getloadavg()[0]:.1f}")
    recs = synthetic_records(16, 4)
    data = GraspTensors.from_records(recs)
    r = recs[0]
    for kind in KINDS:
        if a.weights and kind == "wholegrasp":
            from synth.weights import load_weights
            model = load_weights(a.weights)
        else:
            model = WholeGraspVAE(VAEConfig(kind=kind), marker_ids=torch.arange(0, 143 * 90, 90))
        ts = []
        for _ in range(a.reps):
            t = time.perf_counter()
            sample_grasps(model, r["object_points"], r["object_normals"], 0.8, n=16, seed=0)
            ts.append(time.perf_counter() - t)
        bt = Batcher(model, data, "cpu")
        opt = torch.optim.Adam(model.parameters(), 1e-4)
        tt = []
        for _ in range(a.reps):
            t = time.perf_counter()
            b, cond, g = bt.batch(torch.arange(16))
            out = model(b, cond, g)
            loss, _ = vae_loss(model, b, out, 1)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tt.append(time.perf_counter() - t)
        print(f"{kind:10s} params {model.num_parameters() / 1e6:.2f} M, {size_mb(model):.1f} MB | "
              f"sample n=16 (one object, incl. FPS/grouping): {min(ts) * 1e3:.0f} ms | "
              f"train step batch 16 (4 objects): {min(tt):.2f} s")


if __name__ == "__main__":
    main()
