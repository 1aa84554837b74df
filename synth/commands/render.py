"""`synth render SEQ_DIR|OUT`: render sequences (RGB + labels) with Mitsuba 3."""
from __future__ import annotations

import sys
from pathlib import Path


from synth.config import parse_resolution  # noqa: E402
from synth import sequence_io  # noqa: E402
from synth.sequence_io import sequence_dirs  # noqa: E402


def load_scene(seq_dir, **kw):
    return sequence_io.load_scene(seq_dir, **kw)  # looked up per call (tests substitute it)


def add_arguments(p) -> None:
    from render.sequence import DEFAULT_DENOISE, DEFAULT_RESOLUTION, DEFAULT_SPP

    p.add_argument("path", type=Path, help="a sequence directory or a run directory (OUT/sequences/*)")
    p.add_argument("--cameras", default="first,third", help="comma-separated camera names (default first,third)")
    p.add_argument("--resolution", default="%dx%d" % DEFAULT_RESOLUTION, help="WxH (default %(default)s)")
    p.add_argument("--spp", type=int, default=DEFAULT_SPP, help="samples per pixel (default %(default)s)")
    p.add_argument("--denoise", dest="denoise", action="store_true", default=DEFAULT_DENOISE,
                   help="denoise the RGB frames with Open Image Denoise (default)")
    p.add_argument("--no-denoise", dest="denoise", action="store_false")
    p.add_argument("--appearance", choices=["studio", "varied"], default=None,
                   help="the renders' look (docs/appearance.md): varied (domain-randomized rooms, lights, skin, "
                        "clothing, materials and third-person cameras, for training data) or studio (the neutral "
                        "grey scene, for user studies); default: the style the sequence was last rendered with "
                        "(its appearance.json), else the one its run was generated with, else varied")
    p.add_argument("--first-person-lens", dest="first_person_lens", choices=["pinhole", "fisheye"], default=None,
                   help="the egocentric camera's lens: pinhole or fisheye (equidistant, docs/appearance.md); "
                        "default: the one the sequence was generated with (meta.json)")
    p.add_argument("--first-person-fov", dest="first_person_fov_deg", type=float, default=None, metavar="DEG",
                   help="the egocentric camera's horizontal field of view (a fisheye's: across its image circle); "
                        "default: meta.json's, else the preset's (pinhole) or 150 (fisheye)")
    p.add_argument("--seed", type=int, default=0, help="base seed; frame t uses seed + t")
    p.add_argument("--variant", default=None, help="force a Mitsuba variant (default: llvm_ad_rgb, else scalar_rgb)")
    p.add_argument("--skip-existing", action="store_true", help="skip sequences that already have annotations.json")
    p.add_argument("--no-video", action="store_true", help="do not encode the per-sequence videos")
    p.add_argument("--no-contact-view", action="store_true", help="do not render the object contact turntable")


def run(args) -> int:
    from render.sequence import render_sequence
    from render.video import sequence_videos

    try:
        res = parse_resolution(args.resolution)
        seqs = sequence_dirs(args.path)
    except (ValueError, FileNotFoundError) as exc:
        print(f"synth render: {exc}", file=sys.stderr)
        return 2
    cams = [c for c in args.cameras.split(",") if c] or None
    mount = {k: getattr(args, k) for k in ("first_person_lens", "first_person_fov_deg")
             if getattr(args, k, None) is not None}
    if mount.get("first_person_lens") and "first_person_fov_deg" not in mount:
        mount["first_person_fov_deg"] = None  # the new lens's default, not the sequence's other lens's
    for seq in seqs:
        if args.skip_existing and (seq / "annotations.json").is_file():
            print(f"{seq.name}: already rendered, skipped")
            continue
        try:
            scene = load_scene(seq, resolution=res, cameras=cams, appearance=args.appearance,
                               **({"mount": mount} if mount else {}))
            have = {c.name for c in scene.cameras}
            use = [c for c in cams if c in have] if cams else None
            if cams and not use:
                raise ValueError(f"{seq}: none of the cameras {cams} exist (scene has {sorted(have)})")
            t = render_sequence(scene, seq, cameras=use, resolution=res, spp=args.spp, seed=args.seed,
                                variant=args.variant, contact_view=not args.no_contact_view, denoise=args.denoise)
            if not args.no_video:
                sequence_videos(seq)
        except (RuntimeError, ValueError, FileNotFoundError, KeyError) as exc:
            print(f"synth render: {exc}", file=sys.stderr)
            return 1
        print(f"{seq.name}: {t['frames']} frames x {t['cameras']} cameras in {t['total_s']:.1f} s "
              f"({t['per_frame_per_camera_s']:.2f} s per frame per camera)")
    return 0
