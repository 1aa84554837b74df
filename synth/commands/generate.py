"""`synth generate`: objects in, whole-body grasping motions (+ USD, renders) out."""
from __future__ import annotations

import argparse
import sys

from scenes.appearance import STYLES
from synth.config import CHOICES, PRESETS, GenerateConfig, check_device, parse_resolution


def add_arguments(p: argparse.ArgumentParser) -> None:
    d = GenerateConfig()
    p.add_argument("--config", help="TOML file with any part of the configuration tree (docs/config.md); "
                                    "these options override its values")
    p.add_argument("--preset", choices=list(PRESETS),
                   help="the configuration the others change: default (the paper's optimizer steps) or fast "
                        "(reduced steps, one grasp candidate kept: tests, previews)")
    p.add_argument("--quality", help=argparse.SUPPRESS)
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved configuration as TOML (a --config file) and exit")
    p.add_argument("--objects", help=f"object folder (HO3D, YCB or flat layout) or 'builtin' (default {d.objects})")
    p.add_argument("--count", type=int, help=f"number of sequences (default {d.count})")
    p.add_argument("--out", help=f"run directory (default {d.out})")
    p.add_argument("--seed", type=int, help="global seed; sequence i's seed derives from (seed, i)")
    p.add_argument("--samples-per-placement", type=int, dest="samples_per_placement",
                   help="K sequences share one object, placement and start pose (default 1)")
    p.add_argument("--frames", type=int, help=f"frames per sequence (default {d.frames} = 2 s at 30 fps)")
    p.add_argument("--device", help="torch device for the optimizers: cpu (default) or cuda[:N] (refused, with the "
                                    "reason, where the machine has no CUDA)")
    p.add_argument("--grasp", dest="grasp_source", choices=CHOICES["grasp_source"],
                   help="grasps from WholeGrasp-VAE + GraspPose-Opt (vae) or the bootstrap synthesizer; auto "
                        "(default) uses the model unless its weights record says otherwise, and the run prints "
                        "which it uses and why")
    p.add_argument("--motion", dest="motion_source", choices=CHOICES["motion_source"],
                   help="motion infilling by MotionFill-VAE (vae) or linear interpolation; auto (default) uses "
                        "the model when its weights are shipped")
    p.add_argument("--usd", choices=CHOICES["usd"], help=f"USD export mode (default {d.usd})")
    p.add_argument("--render", dest="render", action="store_true", default=None, help="render with Mitsuba (default)")
    p.add_argument("--no-render", dest="render", action="store_false")
    p.add_argument("--cameras", help=f"comma list of first,third (default {','.join(d.cameras.names)})")
    p.add_argument("--first-person-lens", dest="first_person_lens", choices=["pinhole", "fisheye"],
                   help=f"the egocentric camera's lens (default {d.cameras.first_person_lens}): pinhole, or fisheye "
                        f"(equidistant, r = f theta, 150 deg across its image circle; docs/appearance.md)")
    p.add_argument("--first-person-fov", dest="first_person_fov_deg", type=float, metavar="DEG",
                   help="the egocentric camera's horizontal field of view (a fisheye's: across its image circle; "
                        "default: the preset's for a pinhole, 150 for a fisheye)")
    p.add_argument("--resolution", help="WxH (default %dx%d)" % d.render.resolution)
    p.add_argument("--spp", type=int, help=f"samples per pixel (default {d.render.spp})")
    p.add_argument("--denoise", dest="denoise", action="store_true", default=None,
                   help="denoise the RGB frames with Open Image Denoise (default)")
    p.add_argument("--no-denoise", dest="denoise", action="store_false")
    p.add_argument("--appearance", choices=STYLES,
                   help="the renders' look: varied (default; rooms or outdoor ground with procedural materials, "
                        "drawn lights with an automatic exposure, skin tones and clothing, object materials, "
                        "third-person camera ranges: training data needs that variety to transfer to real "
                        "images) or studio (the neutral grey scene, for user studies and comparisons); "
                        "every choice is seeded by the sequence and written to appearance.json and "
                        "annotations.json (docs/appearance.md)")
    p.add_argument("--hand", choices=CHOICES["hand"],
                   help="the grasping hand: right (default), left, or auto (the hand on the object's side as "
                        "the body starts towards it); recorded in meta.json")
    p.add_argument("--lift", type=float, metavar="SECONDS",
                   help="after the grasp the hand lifts the object 15 cm over SECONDS (e.g. 0.5), the object "
                        "moving rigidly with the hand, as the physics lift check moves it (default 0: the "
                        "sequence ends at the grasp)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core this process may use)")
    p.add_argument("--shard", help="I/N: this machine's share of a job array (whole placement groups)")
    p.add_argument("--executor", choices=CHOICES["executor"])
    p.add_argument("--ray-address", dest="ray_address")
    p.add_argument("--retries", type=int, help="retries per failed sequence (default 0)")
    p.add_argument("--resume", action="store_true", default=None, help="skip finished sequences, redo partial ones")
    p.add_argument("--only", action="append", help="regenerate only this sequence id (repeatable)")
    p.add_argument("--log-format", dest="log_format", choices=CHOICES["log_format"])
    p.add_argument("--fail-on", dest="fail_on", action="append", help=argparse.SUPPRESS)


# flags that set a key inside a section: dest -> (section, ..., key)
SECTION_FLAGS = {"render": ("render", "enabled"), "resolution": ("render", "resolution"), "spp": ("render", "spp"),
                 "denoise": ("render", "denoise"), "cameras": ("cameras", "names"),
                 "first_person_lens": ("cameras", "first_person_lens"),
                 "first_person_fov_deg": ("cameras", "first_person_fov_deg"),
                 "appearance": ("appearance", "style"), "lift": ("pipeline", "lift", "seconds")}
NOT_CONFIG = {"config", "preset", "quality", "print_config", "command", "_command"}


def _flag_values(args) -> dict:
    """The flags given, as a (nested) dict of configuration keys."""
    values: dict = {}
    for k, v in vars(args).items():
        if v is None or k in NOT_CONFIG:
            continue
        if k == "resolution":
            v = parse_resolution(v)
        elif k == "cameras":
            v = [c for c in v.split(",") if c]
        if k in SECTION_FLAGS:
            *sections, key = SECTION_FLAGS[k]
            d = values
            for section in sections:
                d = d.setdefault(section, {})
            d[key] = v
        else:
            values[k] = v
    return values


def config_from_args(args) -> GenerateConfig:
    """The configuration of the command line: --preset's tree (else the --config file's preset, else
    default), the --config file's keys over it, the flags over those. SystemExit with the reason."""
    from synth.config_io import ConfigError, apply, read_toml
    from synth.config import preset

    try:
        if getattr(args, "quality", None) is not None:
            raise ConfigError(f"--quality is now --preset ({', '.join(PRESETS)})")
        path = getattr(args, "config", None)
        data = read_toml(path) if path else {}
        flags = _flag_values(args)
        name = getattr(args, "preset", None) or data.get("preset", "default")
        if name not in PRESETS:
            raise ConfigError(f"config file {path}: preset {name!r}: expected one of {', '.join(PRESETS)}")
        cfg = apply(preset(name), {k: v for k, v in data.items() if k != "preset"}, f"config file {path}")
        cfg = apply(cfg, flags, "command line")
        check_device(cfg.device)
    except ValueError as exc:  # ConfigError included
        raise SystemExit(f"synth generate: {exc}") from None
    return cfg


def run(args) -> int:
    cfg = config_from_args(args)
    if getattr(args, "print_config", False):
        from synth.config_io import to_toml

        sys.stdout.write(to_toml(cfg))
        return 0
    from synth.runner import generate

    return generate(cfg)
