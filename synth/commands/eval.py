"""`synth eval RUN_DIR [--json FILE] [--reference REF_RUN]`: the paper's metrics on a run."""
from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("run_dir", help="a run directory written by `synth generate`")
    parser.add_argument("--json", default=None, metavar="FILE", help="where to write the JSON (default RUN_DIR/eval.json)")
    parser.add_argument("--reference", default=None, metavar="REF_RUN",
                        help="a run directory of ground-truth motions (same layout): enables ADE (per group) and PSKL-J")
    parser.add_argument("--no-volume", action="store_true", help="skip the interpenetration volume (mesh booleans)")
    parser.add_argument("--limit", type=int, default=None, help="evaluate only the first N sequences")
    parser.add_argument("--quiet", action="store_true", help="no per-sequence progress lines on stderr")


def run(args) -> int:
    from synth.evaluate import main_eval

    return main_eval(args.run_dir, args.json, args.reference, volume=not args.no_volume, limit=args.limit,
                     quiet=args.quiet)
