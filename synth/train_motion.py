"""`synth train motion --data DIR --out DIR`: train MotionFill-VAE (and the CNN-AE baseline).

Writes into --out:
    checkpoint.pt           model + optimizer + stage/epoch + history (resumed automatically)
    motionfill.pt / .json   MotionFill-VAE weights with their sha256 record (ship these)
    cnnae.pt                the deterministic CNN-AE baseline on the same representation
    history.json            per-epoch losses; loss_curves.png
Stages (paper appendix): TrajFill and LocalMotionFill pretrained separately, then jointly.
Each stage runs until its epoch cap or its wall-clock budget, whichever comes first.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, type=Path, help="folder of mocap window shards (*.npz, `synth data mocap`)")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--frames", type=int, default=None, help="clip length in frames (default: the windows'; 61 = 2 s)")
    p.add_argument("--stages", default="traj,local,joint,cnnae", help="comma list of traj,local,joint,cnnae")
    p.add_argument("--minutes", default="1.5,7,4,4",
                   help="wall-clock budget per stage in minutes (traj,local,joint,cnnae)")
    p.add_argument("--epochs", default="400,200,200,200", help="epoch cap per stage (traj,local,joint,cnnae)")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--lr-joint", type=float, default=3e-4)
    p.add_argument("--no-mirror", action="store_true", help="no left/right mirrored copies")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--restart", action="store_true", help="ignore an existing checkpoint.pt in --out")
    p.add_argument("--kl", type=float, default=3.0,
                   help="lambda_KL of LocalMotionFill (default 3, the shipped weights'; the appendix's 1 left "
                        "prior samples less accurate than the CNN-AE: our reconstruction terms are sums over "
                        "frames and markers; 10 is more accurate but half as diverse)")
    p.add_argument("--kl-traj", type=float, default=1.0,
                   help="lambda_KL of TrajFill (default 1, the appendix's and the shipped weights')")
    p.add_argument("--traj-basis", type=int, default=16,
                   help="sine modes of TrajFill's output (default 16; 0: the appendix's one value per state)")


def _four(s: str, what: str) -> list[float]:
    v = [float(x) for x in s.split(",")]
    if len(v) != 4:
        raise ValueError(f"--{what} needs 4 comma-separated values (traj,local,joint,cnnae), got {s!r}")
    return v


def run(args) -> int:
    from saga.motion.motionfill import MotionFillConfig
    from saga.motion.train import STAGES, TrainConfig, load_windows, train

    try:
        data = load_windows(args.data, args.frames)
        minutes, epochs = _four(args.minutes, "minutes"), _four(args.epochs, "epochs")
    except (FileNotFoundError, ValueError) as e:
        print(f"synth train motion: {e}", file=sys.stderr)
        return 2
    stages = [s.strip() for s in args.stages.split(",") if s.strip()]
    bad = [s for s in stages if s not in STAGES]
    if bad:
        print(f"synth train motion: unknown stages {bad} (choose from {STAGES})", file=sys.stderr)
        return 2
    cfg = TrainConfig(budgets={s: 60 * m for s, m in zip(STAGES, minutes)},
                      max_epochs={s: int(e) for s, e in zip(STAGES, epochs)}, batch_size=args.batch_size,
                      lr=args.lr, lr_joint=args.lr_joint, mirror=not args.no_mirror, seed=args.seed,
                      threads=args.threads)
    T = data["train"]["markers"].shape[1]
    mcfg = MotionFillConfig(frames=T, traj_basis=int(args.traj_basis))
    mcfg.loss_weights["kl"] = float(args.kl)
    mcfg.loss_weights["kl_traj"] = float(args.kl_traj)
    res = train(data, args.out, mcfg, cfg, stages=stages, resume=not args.restart,
                log=lambda s: print(s, flush=True))
    print(f"weights: {res['weights']} (sha256 {res['record']['sha256'][:12]}...)")
    return 0
