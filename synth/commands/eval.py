"""`synth eval RUN_DIR [--json FILE] [--reference REF_RUN]`: the paper's metrics on a run.

`synth eval motion ...` is handed to synth/eval_motion.py (motion infilling on mocap windows,
Table 3), when that module is present.
"""
from __future__ import annotations

import importlib
import sys


def _motion_mode() -> bool:
    return len(sys.argv) > 2 and sys.argv[1] == "eval" and sys.argv[2] == "motion"


def add_arguments(parser) -> None:
    if _motion_mode():
        try:
            mod = importlib.import_module("synth.eval_motion")
        except ModuleNotFoundError as exc:
            if exc.name != "synth.eval_motion":
                raise
            mod = None
        parser.add_argument("mode", choices=["motion"])
        if mod is not None:
            mod.add_arguments(parser)
        parser.set_defaults(_eval_motion=mod)
        return
    parser.add_argument("run_dir", help="a run directory written by `synth generate` (or `motion` for mocap infilling)")
    parser.add_argument("--json", default=None, metavar="FILE", help="where to write the JSON (default RUN_DIR/eval.json)")
    parser.add_argument("--reference", default=None, metavar="REF_RUN",
                        help="a run directory of ground-truth motions (same layout): enables ADE (per group) and PSKL-J")
    parser.add_argument("--no-volume", action="store_true", help="skip the interpenetration volume (mesh booleans)")
    parser.add_argument("--limit", type=int, default=None, help="evaluate only the first N sequences")
    parser.add_argument("--quiet", action="store_true", help="no per-sequence progress lines on stderr")


def run(args) -> int:
    if hasattr(args, "_eval_motion"):
        if args._eval_motion is None:
            print("synth eval motion: not built yet (synth/eval_motion.py is missing)", file=sys.stderr)
            return 3
        return int(args._eval_motion.run(args) or 0)
    from synth.evaluate import main_eval

    return main_eval(args.run_dir, args.json, args.reference, volume=not args.no_volume, limit=args.limit,
                     quiet=args.quiet)
