"""Temporally smooth parameterizations of per-frame tracks.

A track optimized with one free value per frame picks up frame-rate jitter (Adam's steps are about
the learning rate in size, independently per frame); expressed as a cubic B-spline with a knot every
few frames, jitter is unrepresentable and the parameter count drops several-fold.
"""
from __future__ import annotations

import torch


def smooth_basis(T: int, spacing: int, fixed_ends: bool = True) -> torch.Tensor:
    """(T, K) uniform cubic B-spline basis over frames 0..T-1 with a knot every `spacing` frames.

    Basis function j is the cardinal cubic B-spline centred at frame (j - 1) * spacing, j = 0..K-1,
    the centres covering [-spacing, T - 1 + spacing]; K = ceil((T - 1) / spacing) + 3.
    fixed_ends: the straight line through the first and last rows is subtracted, so every combination
    is 0 at the first and last frame (both fixed) and differs from a cubic spline only by a linear term
    (same second and third derivatives); the two combinations that are linear over the frames then
    vanish, so the basis is rank-deficient by 2 (harmless for gradient descent)."""
    if spacing < 1 or T < 3:
        raise ValueError(f"smooth_basis: need T >= 3 and spacing >= 1, got T={T}, spacing={spacing}")
    K = -(-(T - 1) // spacing) + 3
    t = torch.arange(T, dtype=torch.float64)[:, None]
    c = (torch.arange(K, dtype=torch.float64)[None] - 1) * spacing
    x = ((t - c) / spacing).abs()
    N = torch.where(x < 1, 2 / 3 - x**2 + x**3 / 2, torch.where(x < 2, (2 - x) ** 3 / 6, torch.zeros_like(x)))
    if fixed_ends:
        u = torch.linspace(0, 1, T, dtype=torch.float64)[:, None]
        N = N - (1 - u) * N[:1] - u * N[-1:]
    return N.float()


def spline_track(base: torch.Tensor, basis: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
    """base (T, ...) + basis (T, K) @ coeffs (K, ...) -> (T, ...)."""
    K = basis.shape[1]
    return base + (basis @ coeffs.reshape(K, -1)).reshape(base.shape)
