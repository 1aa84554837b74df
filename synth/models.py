"""Which models a run uses: shipped weights when present, the non-learned stand-ins otherwise.

    grasp:  "vae" (WholeGrasp-VAE + GraspPose-Opt) | "bootstrap" (optimization-based synthesizer)
    motion: "vae" (MotionFill-VAE) | "linear" (linear infilling)
"auto" picks the learned model when its shipped weights exist and load.
"""
from __future__ import annotations

import sys
from pathlib import Path


def _weights_dir() -> Path:
    from importlib.resources import files

    return Path(str(files("saga") / "weights"))


def _load_grasp(device: str):
    from synth.weights import load_wholegrasp  # checks the sha256 beside the file

    return load_wholegrasp(device=device)


def _load_motion(device: str):
    from saga.motion.motionfill import MotionFill

    return MotionFill.load(_weights_dir() / "motionfill.pt", device=device)


def _load_prior():
    try:
        from saga.body.priors import BodyPosePrior
    except ImportError:
        return None
    try:
        return BodyPosePrior.load()
    except (FileNotFoundError, ValueError):
        return None


def resolve_sources(grasp: str, motion: str, device: str = "cpu"):
    """-> (grasp_model | None, motion_model | None, pose_prior | None, {'grasp': ..., 'motion': ...})."""
    gm = mm = None
    sources = {}
    if grasp in ("auto", "vae"):
        try:
            gm = _load_grasp(device)
            sources["grasp"] = "vae"
        except Exception as e:  # noqa: BLE001 - auto falls back, and says why
            if grasp == "vae":
                raise
            print(f"synth: WholeGrasp-VAE unavailable ({e}); using the bootstrap grasp synthesizer", file=sys.stderr)
            sources["grasp"] = "bootstrap"
    else:
        sources["grasp"] = grasp
    if motion in ("auto", "vae"):
        try:
            mm = _load_motion(device)
            sources["motion"] = "vae"
        except Exception as e:  # noqa: BLE001 - auto falls back, and says why
            if motion == "vae":
                raise
            print(f"synth: MotionFill-VAE unavailable ({e}); using linear infilling", file=sys.stderr)
            sources["motion"] = "linear"
    else:
        sources["motion"] = motion
    return gm, mm, _load_prior(), sources
