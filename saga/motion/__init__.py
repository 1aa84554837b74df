"""Stage 2 of SAGA: generative motion infilling (MotionFill-VAE) and its baselines."""
from saga.motion.linear import linear_infill  # noqa: F401
from saga.motion.motionfill import MotionFill, MotionFillConfig, infill_world  # noqa: F401

__all__ = ["MotionFill", "MotionFillConfig", "infill_world", "linear_infill"]
