"""`synth eval motion --mocap DIR [--json FILE]`: motion infilling in the paper's Table 3 form.

DIR holds mocap window shards (*.npz, as `synth data mocap` writes; the 'val' windows are used unless
--split all). Methods: linear interpolation, the CNN-AE baseline and MotionFill-VAE, each local-only
(ground-truth trajectory) and trajectory + local. Metrics: ADE (min over --samples for the VAE), foot
skating, PSKL-J both directions.
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mocap", required=True, type=Path, help="folder of mocap window shards (*.npz)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the results as JSON here")
    p.add_argument("--weights", type=Path, default=None, help="MotionFill-VAE weights (default: shipped)")
    p.add_argument("--cnnae", type=Path, default=None, help="CNN-AE weights (default: next to --weights)")
    p.add_argument("--samples", type=int, default=10, help="samples per window for the min-ADE (paper: 10)")
    p.add_argument("--split", choices=("val", "train", "all"), default="val")
    p.add_argument("--max-windows", type=int, default=None)
    p.add_argument("--seed", type=int, default=0)


def run(args) -> int:
    import torch

    from saga.motion.baselines import evaluate, format_table
    from saga.motion.motionfill import MotionFill, shipped_weights_path
    from saga.motion.train import load_cnnae, load_windows

    torch.set_num_threads(1)
    wpath = args.weights or shipped_weights_path()
    try:
        model = MotionFill.load(wpath)
        data = load_windows(args.mocap, model.frames)
    except (FileNotFoundError, ValueError) as e:
        print(f"synth eval motion: {e}", file=sys.stderr)
        return 2
    if args.split == "all":
        parts = [d for d in (data["train"], data["val"]) if d is not None]
        win = {k: torch.cat([d[k] for d in parts]) for k in ("markers", "contact")}
    else:
        win = data[args.split]
        if win is None:
            print(f"synth eval motion: {args.mocap} has no '{args.split}' windows", file=sys.stderr)
            return 2
    cpath = args.cnnae or Path(wpath).with_name(Path(wpath).stem + "_cnnae.pt")
    if not cpath.is_file():
        cpath = Path(wpath).with_name("cnnae.pt")
    cnnae = None
    try:
        cnnae, _ = load_cnnae(cpath)
    except FileNotFoundError:
        print(f"synth eval motion: no CNN-AE weights at {cpath}; skipping that baseline", file=sys.stderr)
    res = evaluate(model, win, cnnae=cnnae, n_samples=args.samples, seed=args.seed, max_windows=args.max_windows)
    res["weights"] = str(wpath)
    res["data"] = str(args.mocap)
    res["split"] = args.split
    res["machine"] = f"{platform.machine()} {platform.processor() or ''} torch {torch.__version__}".strip()
    print(format_table(res))
    print(f"windows {res['windows']}, sampling {res['sample_seconds_per_motion'] * 1000:.1f} ms per motion")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=2))
    return 0
