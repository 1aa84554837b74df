"""`synth objects DIR`: list the usable objects of a library (or 'builtin').

Exit status: 0 when at least one object is usable (bad files are listed and skipped), 1 otherwise.
"""
from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", help="object folder (HO3D models/, YCB, flat folder of meshes), one mesh file, or 'builtin'")
    parser.add_argument("--seed", type=int, default=0, help="surface-point sampling seed")
    parser.add_argument("--points", type=int, default=2048, help="surface points per object")


def format_table(objects) -> str:
    rows = [("id", "file", "extents cm (x y z)", "watertight", "points", "units", "notes")]
    for o in objects:
        e = o.extents * 100
        rows.append((o.id, o.source, f"{e[0]:.1f} {e[1]:.1f} {e[2]:.1f}", "yes" if o.watertight else "NO",
                     str(len(o.points)), o.units, "; ".join(o.warnings)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from scenes.objects import ObjectError, load_objects

    try:
        objects, errors = load_objects(args.dir, seed=args.seed, n_points=args.points)
    except ObjectError as exc:
        print(f"synth objects: {exc}", file=sys.stderr)
        return 1
    if objects:
        print(format_table(objects))
    for err in errors:
        print(f"skipped {err}", file=sys.stderr)
    print(f"{len(objects)} usable object(s), {len(errors)} skipped", file=sys.stderr)
    return 0 if objects else 1
