"""`synth eval RUN_DIR [--json FILE] [--reference REF_RUN]`: the paper's metrics on a run.

Modes handed to their own modules:
    `synth eval motion ...`  synth/eval_motion.py: motion infilling on mocap windows (Table 3)
    `synth eval grasp ...`   synth/eval_grasp/: whole-body grasp models vs the bootstrap synthesizer (Table 1)
"""
from __future__ import annotations

import sys

MODES = {"motion": "synth.eval_motion", "grasp": "synth.eval_grasp"}


def _mode() -> str | None:
    return sys.argv[2] if len(sys.argv) > 2 and sys.argv[1] == "eval" and sys.argv[2] in MODES else None


def add_arguments(parser) -> None:
    mode = _mode()
    if mode is not None:
        import importlib

        parser.add_argument("mode", choices=[mode])
        importlib.import_module(MODES[mode]).add_arguments(parser)
        parser.set_defaults(_eval_mode=mode)
        return
    parser.add_argument("run_dir", help="a run directory written by `synth generate` (or `motion` for mocap infilling)")
    parser.add_argument("--json", default=None, metavar="FILE", help="where to write the JSON (default RUN_DIR/eval.json)")
    parser.add_argument("--reference", default=None, metavar="REF_RUN",
                        help="a run directory of ground-truth motions (same layout): enables ADE (per group) and PSKL-J")
    parser.add_argument("--no-volume", action="store_true", help="skip the interpenetration volume (mesh booleans)")
    parser.add_argument("--limit", type=int, default=None, help="evaluate only the first N sequences")
    parser.add_argument("--quiet", action="store_true", help="no per-sequence progress lines on stderr")
    parser.add_argument("--mocap-reference", default=None, metavar="DIR",
                        help="real mocap (a `synth data mocap` dataset, or clips it reads) to compare the motion "
                             "naturalness with: prints generated / real ratios and PSKL-J against real motion")
    parser.add_argument("--mocap-split", default="val", choices=["val", "train", "all"],
                        help="which windows of the mocap reference (default val: clips no model trains on)")
    parser.add_argument("--physics", action="store_true",
                        help="MuJoCo checks at the grasp frame: does the object stay in the hand with the support "
                             "removed (static and squeezing) and follow a 10 cm lift")
    parser.add_argument("--friction", type=float, default=1.0, help="friction coefficient of --physics (default 1.0)")


def run(args) -> int:
    if hasattr(args, "_eval_mode"):
        import importlib

        return int(importlib.import_module(MODES[args._eval_mode]).run(args) or 0)
    from synth.evaluate import main_eval

    return main_eval(args.run_dir, args.json, args.reference, volume=not args.no_volume, limit=args.limit,
                     quiet=args.quiet, mocap_reference=args.mocap_reference,
                     mocap_split=None if args.mocap_split == "all" else args.mocap_split,
                     physics=args.physics, friction=args.friction)
