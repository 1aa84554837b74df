"""`synth export-usd SEQ_DIR|OUT`: write each sequence as USD (SEQ_DIR/scene.usdc) for DCC tools."""
from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path


from synth import sequence_io  # noqa: E402
from synth.sequence_io import sequence_dirs  # noqa: E402


def _load_scene(seq_dir: Path):
    return sequence_io.load_scene(seq_dir)  # looked up per call (tests substitute it)


def add_arguments(p) -> None:
    p.add_argument("path", type=Path, help="a sequence directory or a run directory (OUT/sequences/*)")
    p.add_argument("--mode", choices=["skel", "points"], default="skel",
                   help="skel: UsdSkel rig + animation (default); points: point-cached body mesh")
    p.add_argument("--usda", action="store_true", help="write text .usda instead of binary .usdc")
    p.add_argument("--copy-textures", action="store_true",
                   help="copy object textures into SEQ_DIR/textures/ (self-contained folder)")
    p.add_argument("--no-heat-map", action="store_true",
                   help="no displayColor copy of the contact probabilities (smaller files; primvars:contact stays)")
    p.add_argument("--validate", action="store_true", help="run pxr's validators on each file written")


def run(args) -> int:
    from scenes.usd_export import export_usd, validate_usd

    try:
        seqs = sequence_dirs(Path(args.path))
    except FileNotFoundError as exc:
        print(f"synth export-usd: {exc}", file=sys.stderr)
        return 2
    failed = 0
    for seq in seqs:
        t0 = time.perf_counter()
        try:
            scene = _load_scene(seq)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                out = export_usd(scene, seq / ("scene.usda" if args.usda else "scene.usdc"), mode=args.mode,
                                 usda=args.usda, copy_textures=args.copy_textures,
                                 heat_map=not args.no_heat_map)
            for w in caught:
                print(f"synth export-usd: {seq.name}: {w.message}", file=sys.stderr)
        except (RuntimeError, ValueError, FileNotFoundError, KeyError, OSError) as exc:
            print(f"synth export-usd: {seq}: {exc}", file=sys.stderr)
            failed += 1
            continue
        dt = time.perf_counter() - t0
        line = f"{out} ({args.mode}, {out.stat().st_size / 1e6:.1f} MB, {dt:.1f} s)"
        if args.validate:
            errs = validate_usd(out)
            line += " valid" if not errs else f" INVALID: {len(errs)} errors"
            for e in errs:
                print(f"  {e}", file=sys.stderr)
            failed += bool(errs)
        print(line)
    return 1 if failed else 0
