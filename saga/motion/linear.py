"""Linear-interpolation infilling: the non-learned baseline and the pipeline's fallback.

Root trajectory (x, y, cos g, sin g) and root-relative markers are interpolated
linearly between the start and end poses; foot contacts are predicted from the
interpolated heel/toe marker speed (planted when slower than 75 mm/s, as the
skating metric's threshold).
"""
from __future__ import annotations

import torch


def root_state(markers: torch.Tensor, pelvis: torch.Tensor, forward: torch.Tensor) -> torch.Tensor:
    """(..., 3) pelvis and (..., 3) facing -> (..., 4) root state (x, y, cos g, sin g); g from +y."""
    g = torch.atan2(-forward[..., 0], forward[..., 1])
    return torch.stack([pelvis[..., 0], pelvis[..., 1], torch.cos(g), torch.sin(g)], -1)


def linear_infill(start: torch.Tensor, end: torch.Tensor, T: int, foot_ids: torch.Tensor | None = None,
                  fps: float = 30.0) -> dict[str, torch.Tensor]:
    """start, end (N, 3) world markers -> markers (T, N, 3) and foot_contact (T, 4).

    foot_ids: (4,) marker indices of [l_heel, l_toe, r_heel, r_toe] (for the contacts).
    """
    w = torch.linspace(0, 1, T, dtype=start.dtype, device=start.device)[:, None, None]
    m = (1 - w) * start[None] + w * end[None]
    contact = torch.ones(T, 4, dtype=start.dtype, device=start.device)
    if foot_ids is not None:
        f = m[:, foot_ids]  # (T, 4, 3)
        v = torch.zeros(T, 4, dtype=start.dtype, device=start.device)
        v[1:] = (f[1:] - f[:-1]).norm(dim=-1) * fps
        v[0] = v[1] if T > 1 else 0
        contact = (v < 0.075).to(start.dtype)
    return {"markers": m, "foot_contact": contact}


__all__ = ["linear_infill", "root_state"]
