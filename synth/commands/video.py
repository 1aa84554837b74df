"""`synth video OUT [--grid]`: videos from rendered frames (per camera, user study, contact, grids)."""
from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path


def rendered_sequences(path: Path) -> list[Path]:
    if (path / "rgb").is_dir():
        return [path]
    return sorted(p for p in (path / "sequences").glob("*") if (p / "rgb").is_dir())


def groups(seqs: list[Path]) -> dict[str, list[Path]]:
    """meta.json 'group' -> sequences (same object and placement); sequences without one are left out."""
    out: dict[str, list[Path]] = defaultdict(list)
    for s in seqs:
        meta = s / "meta.json"
        if not meta.is_file():
            continue
        try:
            g = json.loads(meta.read_text()).get("group")
        except json.JSONDecodeError as exc:
            raise ValueError(f"{meta}: not valid JSON ({exc})") from exc
        if g is not None:
            out[str(g)].append(s)
    return dict(out)


def add_arguments(p) -> None:
    p.add_argument("path", type=Path, help="a run directory (OUT/sequences/*) or one rendered sequence")
    p.add_argument("--grid", action="store_true",
                   help="also write OUT/videos/grid_<group>.mp4 comparing the sequences of each meta.json group")
    p.add_argument("--camera", default="third", help="camera used in grids (default %(default)s)")
    p.add_argument("--fps", type=float, default=None, help="frame rate (default: the sequence's)")


def run(args) -> int:
    from render.video import grid_video, sequence_videos

    seqs = rendered_sequences(args.path)
    if not seqs:
        print(f"synth video: {args.path}: no rendered sequences (rgb/<camera>/*.png); run `synth render` first",
              file=sys.stderr)
        return 2
    try:
        for s in seqs:
            made = sequence_videos(s, fps=args.fps)
            print(f"{s.name}: " + ", ".join(str(p.relative_to(s)) for p in made.values()))
        if args.grid:
            gs = groups(seqs)
            if not gs:
                print("synth video --grid: no sequence has a 'group' in meta.json", file=sys.stderr)
                return 1
            for g, members in gs.items():
                out = args.path / "videos" / f"grid_{''.join(c if c.isalnum() or c in '-_' else '_' for c in g)}.mp4"
                n = grid_video(members, out, camera=args.camera, fps=args.fps or 30.0)
                print(f"group {g}: {len(members)} sequences, {n} frames -> {out}")
    except (ValueError, FileNotFoundError) as exc:
        print(f"synth video: {exc}", file=sys.stderr)
        return 1
    return 0
