"""Baselines and the Table-3 evaluation of motion infilling.

Methods (all on canonical windows (B, T, N, 3), start/end given):
    linear   local-only: root-local markers interpolated linearly between the two ends, placed on the
             given trajectory; traj+local: `saga.motion.linear.linear_infill` (world markers and hence
             the trajectory interpolated linearly).
    cnnae    the deterministic CNN-AE (LocalMotionFill without latent) on the same motion image;
             traj+local uses the straight trajectory (it has no trajectory model of its own).
    ours     MotionFill-VAE: local-only with the ground-truth trajectory, traj+local with TrajFill.
Metrics (saga.metrics): ADE (min over S samples for generative models), foot skating (heel markers),
PSKL-J both directions on the 49 body markers (our 'joints': the motion data carry no joints);
diversity (mean distance between two samples, generative models) and the median per-frame turn of
the pelvis heading (a jittery root shows there).
"""
from __future__ import annotations

import time

import numpy as np
import torch

from saga.motion import representation as rep
from saga.motion.linear import linear_infill
from saga.motion.motionfill import MotionFill, prepare


def linear_local(m0: torch.Tensor, mT: torch.Tensor, traj: torch.Tensor) -> torch.Tensor:
    """(B, N, 3) canonical ends, (B, T+1, 4) trajectory -> (B, T, N, 3): linear local motion on traj."""
    T = traj.shape[1] - 1
    l0 = rep.to_local(m0[:, None], traj[:, :1])
    lT = rep.to_local(mT[:, None], traj[:, T - 1:T])
    w = torch.linspace(0, 1, T, dtype=m0.dtype, device=m0.device)[None, :, None, None]
    out = rep.to_global((1 - w) * l0 + w * lT, traj)
    out[:, 0], out[:, -1] = m0, mT
    return out


def linear_full(m0: torch.Tensor, mT: torch.Tensor, T: int, fps: float = 30.0) -> dict:
    """(B, N, 3) ends -> markers (B, T, N, 3), foot_contact (B, T, 4) via the lead's linear_infill."""
    feet = torch.as_tensor(rep.marker_layout()["feet"])
    outs = [linear_infill(m0[i], mT[i], T, feet, fps) for i in range(m0.shape[0])]
    return {"markers": torch.stack([o["markers"] for o in outs]),
            "foot_contact": torch.stack([o["foot_contact"] for o in outs])}


def _metrics_for(preds: np.ndarray, gts: np.ndarray, fps: float) -> dict:
    """preds (W, S, T, N, 3), gts (W, T, N, 3) -> ADE / skating / PSKL-J."""
    from saga.metrics import ade, foot_skating_ratio, pskl_j

    lay = rep.marker_layout()
    heels = lay["heels"]
    ades = [ade(preds[w], gts[w]) for w in range(len(gts))]
    skate = [foot_skating_ratio(p[:, heels[0]], p[:, heels[1]], fps) for w in range(len(gts)) for p in preds[w]]
    body = np.arange(49)  # motion79 lists the 49 body markers first
    P = preds.reshape(-1, *preds.shape[2:])[:, :, body]
    kl_pg, kl_gp = pskl_j(P, gts[:, :, body])
    out = {"ADE": float(np.mean(ades)), "skating": float(np.mean(skate)),
           "PSKL-J(pred,gt)": kl_pg, "PSKL-J(gt,pred)": kl_gp,
           "heading_step_deg": heading_step_deg(preds.reshape(-1, *preds.shape[2:]))}
    if preds.shape[1] >= 2:
        out["diversity"] = sample_diversity(preds)
    return out


def sample_diversity(preds: np.ndarray) -> float:
    """preds (W, S, T, N, 3) -> mean over windows and sample pairs of the mean per-marker, per-frame
    distance between two samples (m; 0 for a deterministic method)."""
    S = preds.shape[1]
    i, j = np.triu_indices(S, 1)
    return float(np.linalg.norm(preds[:, i] - preds[:, j], axis=-1).mean())


def heading_step_deg(markers: np.ndarray) -> float:
    """(B, T, N, 3) motions -> median per-frame change of the pelvis heading (deg): how much a
    method's root turns from one frame to the next (jitter shows here; mocap: ~1 deg)."""
    g = rep.angle(rep.root_from_markers(torch.as_tensor(markers, dtype=torch.float32)))
    return float(np.degrees(rep.wrap_angle(g.diff(dim=-1)).abs().median()))


@torch.no_grad()
def evaluate(model: MotionFill, windows: dict, cnnae=None, n_samples: int = 10, seed: int = 0,
             batch: int = 32, max_windows: int | None = None) -> dict:
    """Table 3 on canonical windows {'markers' (W, T, N, 3), 'contact' (W, T, 4)}.

    -> {'local': {method: metrics}, 'traj+local': {method: metrics}, 'gt': {'skating': ...}, 'windows': W}.
    cnnae: a deterministic LocalMotionFill (trained with model's normalizer), or None to skip it.
    """
    M = windows["markers"]
    if max_windows is not None:
        M = M[:max_windows]
    W, T = M.shape[:2]
    if T != model.frames:
        raise ValueError(f"evaluate: windows have {T} frames, the model was trained for {model.frames}")
    fps = model.config.fps
    g = torch.Generator().manual_seed(seed)
    res = {s: {"linear": [], "cnnae": [], "MotionFill-VAE": []} for s in ("local", "traj+local")}
    t_sample = []
    for a in range(0, W, batch):
        m = M[a:a + batch]
        b = prepare(m, torch.zeros(*m.shape[:2], 4))
        m0, mT, traj = m[:, 0], m[:, -1], b["traj"]
        res["local"]["linear"].append(linear_local(m0, mT, traj)[:, None])
        res["traj+local"]["linear"].append(linear_full(m0, mT, T, fps)["markers"][:, None])
        if cnnae is not None:
            res["local"]["cnnae"].append(model.infill(m0, mT, traj=traj, local_model=cnnae)["markers"][:, None])
            res["traj+local"]["cnnae"].append(
                model.infill(m0, mT, traj=b["straight"], local_model=cnnae)["markers"][:, None])
        loc, full = [], []
        for s in range(n_samples):
            loc.append(model.infill(m0, mT, generator=g, traj=traj)["markers"])
            t0 = time.perf_counter()
            full.append(model.infill(m0, mT, generator=g)["markers"])
            t_sample.append((time.perf_counter() - t0) / len(m))
        res["local"]["MotionFill-VAE"].append(torch.stack(loc, 1))
        res["traj+local"]["MotionFill-VAE"].append(torch.stack(full, 1))
    gts = M.numpy()
    out = {"windows": W, "samples": n_samples, "frames": T, "fps": fps}
    for setting, methods in res.items():
        out[setting] = {k: _metrics_for(torch.cat(v).numpy(), gts, fps) for k, v in methods.items() if v}
    from saga.metrics import foot_skating_ratio

    heels = rep.marker_layout()["heels"]
    out["gt"] = {"skating": float(np.mean([foot_skating_ratio(x[:, heels[0]], x[:, heels[1]], fps) for x in gts])),
                 "heading_step_deg": heading_step_deg(gts)}
    out["sample_seconds_per_motion"] = float(np.mean(t_sample)) if t_sample else None
    return out


def format_table(res: dict) -> str:
    """Markdown rendering of `evaluate`'s result in the paper's Table 3 layout."""
    lines = ["| setting | method | ADE (m) ↓ | skating ↓ | PSKL-J (pred, gt) ↓ | PSKL-J (gt, pred) ↓ "
             "| diversity (m) | heading step (deg) |",
             "|---|---|---|---|---|---|---|---|"]
    for setting in ("local", "traj+local"):
        for k, v in res[setting].items():
            div = f"{v['diversity']:.3f}" if "diversity" in v else "0"
            step = f"{v['heading_step_deg']:.1f}" if "heading_step_deg" in v else "-"
            lines.append(f"| {setting} | {k} | {v['ADE']:.4f} | {v['skating']:.3f} | "
                         f"{v['PSKL-J(pred,gt)']:.4f} | {v['PSKL-J(gt,pred)']:.4f} | {div} | {step} |")
    gstep = f"{res['gt']['heading_step_deg']:.1f}" if "heading_step_deg" in res["gt"] else "-"
    lines.append(f"| — | ground truth | 0 | {res['gt']['skating']:.3f} | 0 | 0 | - | {gstep} |")
    return "\n".join(lines)


__all__ = ["linear_local", "linear_full", "evaluate", "format_table", "sample_diversity", "heading_step_deg"]
