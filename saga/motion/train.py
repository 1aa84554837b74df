"""MotionFill-VAE training: data windows, pretraining of each part, joint fine-tuning, CNN-AE baseline.

Data: npz shards (any folder depth) of 61-frame (configurable) windows, as written by
`synth data mocap`: per window markers (W, T, 79, 3) and foot_contact (W, T, 4); the split comes from
a per-window `split` array, a scalar `split`, or 'train'/'val' in the file name. Windows are
re-canonicalized from their own first-frame hips (see representation.py), and left/right mirrored
copies are added for training.

Stages (each a wall-clock budget; checkpoint after every epoch, resumable):
    traj   TrajFill alone                       (Eq. 8 trajectory terms + KL)
    local  LocalMotionFill with the GT trajectory (Eq. 8 local terms + KL)
    joint  both, local conditioned on TrajFill's output
    cnnae  the deterministic CNN-AE baseline (LocalMotionFill without latent), local terms only
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from saga.motion import representation as rep
from saga.motion.localfill import LocalMotionFill
from saga.motion.motionfill import MotionFill, MotionFillConfig, prepare

MARKER_KEYS = ("markers", "marker", "markers_canonical")
CONTACT_KEYS = ("foot_contact", "foot_contacts", "contacts")


# --------------------------------------------------------------------------- data
def load_windows(data_dir, frames: int | None = None) -> dict[str, dict[str, torch.Tensor]]:
    """-> {'train': {'markers' (W, T, N, 3), 'contact' (W, T, 4), 'clip': list}, 'val': {...}}."""
    root = Path(data_dir)
    files = sorted(root.rglob("*.npz")) if root.is_dir() else []
    if not files:
        raise FileNotFoundError(f"{root}: no npz window shards found (build them with `synth data mocap`)")
    parts = {"train": [], "val": []}
    for f in files:
        try:
            d = np.load(f, allow_pickle=False)
        except Exception as e:
            raise ValueError(f"{f}: unreadable npz ({e})") from e
        mk = next((k for k in MARKER_KEYS if k in d.files), None)
        ck = next((k for k in CONTACT_KEYS if k in d.files), None)
        if mk is None:
            continue  # not a window shard (e.g. an index file)
        m = d[mk].astype(np.float32)
        if m.ndim == 3:
            m = m[None]
        if m.ndim != 4 or m.shape[-1] != 3:
            raise ValueError(f"{f}: '{mk}' must be (W, T, N, 3), got {m.shape}")
        c = d[ck].astype(np.float32) if ck else np.zeros(m.shape[:2] + (4,), np.float32)
        if c.ndim == 2:
            c = c[None]
        if frames is not None and m.shape[1] != frames:
            raise ValueError(f"{f}: windows have {m.shape[1]} frames, config wants {frames}")
        W = m.shape[0]
        if "split" in d.files:
            s = np.asarray(d["split"])
            if s.dtype.kind in "iub":  # synth data mocap: 0 = train, 1 = val
                s = np.where(s.astype(int) == 1, "val", "train")
            s = s.astype(str)
            split = np.broadcast_to(s, (W,)) if s.ndim == 0 or s.size == 1 else s
        else:
            name = f.name.lower()
            split = np.full(W, "val" if "val" in name or "test" in name else "train")
        clip = np.asarray(d["clip"]).astype(str) if "clip" in d.files else \
            np.asarray(d["clip_index"]).astype(str) if "clip_index" in d.files else np.full(W, f.stem)
        clip = np.broadcast_to(clip, (W,)) if clip.size == 1 else clip
        for sp in ("train", "val"):
            sel = np.array([str(x).startswith(sp) for x in split])
            if sel.any():
                parts[sp].append((m[sel], c[sel], list(clip[sel])))
    out = {}
    for sp, items in parts.items():
        if not items:
            out[sp] = None
            continue
        m = torch.from_numpy(np.concatenate([i[0] for i in items]))
        c = torch.from_numpy(np.concatenate([i[1] for i in items])).clamp(0, 1)
        out[sp] = {"markers": rep.canonicalize(m), "contact": c, "clip": sum((i[2] for i in items), [])}
    if out["train"] is None:
        raise ValueError(f"{root}: no training windows (split labels found: val only)")
    return out


def mirror(markers: torch.Tensor, contact: torch.Tensor):
    """Left/right mirror (x -> -x, swap partner markers and feet): (W, T, N, 3), (W, T, 4)."""
    mi = torch.as_tensor(rep.marker_layout()["mirror"])
    m = markers[:, :, mi].clone()
    m[..., 0] = -m[..., 0]
    return m, contact[..., [2, 3, 0, 1]]


def synthetic_windows(n: int, frames: int = 61, seed: int = 0, fps: float = 30.0, random_phase: bool = True):
    """Toy walking-like windows for tests / development (no mocap needed): Anny's rest markers carried
    along a curved path with a turning heading, swinging legs and arms and alternating foot contacts.
    random_phase=False fixes the gait phase and rate, so the in-between motion is a function of the
    ends and the trajectory (learnable by a deterministic model: used by the overfit test).
    -> markers (n, T, 79, 3) canonical, contact (n, T, 4)."""
    from saga.body.model import BodyParams, default_body
    from saga.body.markers import load_marker_set

    bm = default_body("cpu")
    ms = load_marker_set("motion79")
    with torch.no_grad():
        rest = bm(BodyParams.zeros(1), marker_ids=torch.as_tensor(ms.vertex_ids)).markers[0]
    rest = rest - torch.tensor([0.0, 0.0, float(rest[:, 2].min())])
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(frames, dtype=torch.float32) / fps
    lay = rep.marker_layout()
    left = torch.tensor([n_[0] == "L" for n_ in ms.names])
    legs = torch.tensor([gr == "body" for gr in ms.groups]) & (rest[:, 2] < 0.55)
    arms = torch.tensor([gr in ("body", "hand", "fingertip") for gr in ms.groups]) & (rest[:, 2] > 0.9) \
        & (rest[:, 0].abs() > 0.2)
    out_m, out_c = [], []
    for _ in range(n):
        speed = 0.2 + 1.2 * torch.rand((), generator=g)
        turn = (torch.rand((), generator=g) - 0.5) * 1.5
        freq = 1.6 + 0.6 * torch.rand((), generator=g)
        phase = 2 * math.pi * torch.rand((), generator=g)
        if not random_phase:
            freq, phase = torch.tensor(1.8), torch.tensor(0.0)
        head = turn * t  # heading (rad), facing (-sin, cos)
        vel = torch.stack([-torch.sin(head), torch.cos(head)], -1) * speed
        pos = torch.cumsum(vel, 0) / fps
        pos = pos - pos[0]
        swing = torch.sin(2 * math.pi * freq * t + phase)  # (T,)
        # body facing +y: turn rest (faces -y) by 180 deg, then by the heading
        base = rest * torch.tensor([-1.0, -1.0, 1.0])
        m = base[None].repeat(frames, 1, 1)
        sgn = torch.where(left, 1.0, -1.0)
        amp = 0.25 * speed.clamp(max=1.0)
        m[:, legs, 1] += amp * swing[:, None] * sgn[legs] * (0.55 - base[legs, 2]) / 0.55
        m[:, arms, 1] -= 0.6 * amp * swing[:, None] * sgn[arms]
        R = rep.rotz(head)  # (T, 3, 3)
        m = m @ R.transpose(-1, -2) + torch.cat([pos, torch.zeros(frames, 1)], -1)[:, None]
        c = torch.stack([(swing < 0.3), (swing < 0.5), (swing > -0.3), (swing > -0.5)], -1).float()
        out_m.append(m)
        out_c.append(c)
    _ = lay
    return rep.canonicalize(torch.stack(out_m)), torch.stack(out_c)


# --------------------------------------------------------------------------- training
@dataclass
class TrainConfig:
    budgets: dict = field(default_factory=lambda: {"traj": 90.0, "local": 420.0, "joint": 240.0, "cnnae": 240.0})
    max_epochs: dict = field(default_factory=lambda: {"traj": 400, "local": 200, "joint": 200, "cnnae": 200})
    batch_size: int = 32
    lr: float = 1e-3
    lr_joint: float = 3e-4
    mirror: bool = True
    seed: int = 0
    threads: int = 1


STAGES = ("traj", "local", "joint", "cnnae")


def _params(model: MotionFill, cnnae: LocalMotionFill, stage: str):
    return {"traj": model.traj.parameters(), "local": model.local.parameters(),
            "joint": model.parameters(), "cnnae": cnnae.parameters()}[stage]


def cnnae_losses(net: LocalMotionFill, model: MotionFill, batch: dict) -> dict:
    """Local terms of Eq. 8 for the deterministic CNN-AE (same representation, GT trajectory)."""
    import torch.nn.functional as F

    from saga.motion.motionfill import _l1_sum

    w = model.config.loss_weights
    img, cimg = model.images(batch["local"], batch["contact"], batch["vel"])
    m, logits, _, _ = net(img, cimg)
    target = img[:, 0, : m.shape[1]]
    out = {"local": _l1_sum(m, target),
           "local_vel": _l1_sum(m[..., 1:] - m[..., :-1], target[..., 1:] - target[..., :-1]),
           "contact": F.binary_cross_entropy_with_logits(logits, batch["contact"].transpose(1, 2),
                                                         reduction="none").flatten(1).sum(1).mean()}
    out["total"] = w["local"] * out["local"] + w["local_vel"] * out["local_vel"] + w["contact"] * out["contact"]
    return out


@torch.no_grad()
def evaluate_losses(model, cnnae, stage, data, batch_size=64) -> float:
    model.eval()
    cnnae.eval()
    tot, n = 0.0, 0
    g = torch.random.get_rng_state()
    torch.manual_seed(1234)
    for a in range(0, len(data["markers"]), batch_size):
        b = prepare(data["markers"][a:a + batch_size], data["contact"][a:a + batch_size])
        L = cnnae_losses(cnnae, model, b) if stage == "cnnae" else model.losses(b, stage)
        tot += float(L["total"].detach()) * len(b["markers"])
        n += len(b["markers"])
    torch.random.set_rng_state(g)
    model.train()
    cnnae.train()
    return tot / max(n, 1)


def train(data: dict, out_dir, model_cfg: MotionFillConfig | None = None, cfg: TrainConfig | None = None,
          stages=STAGES, resume: bool = True, log=print) -> dict:
    """Train (or resume) in `out_dir`: checkpoint.pt (resume state), motionfill.pt / cnnae.pt (weights),
    history.json and loss_curves.png. -> summary dict."""
    cfg = cfg or TrainConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    ck_path = out / "checkpoint.pt"
    train_m, train_c = data["train"]["markers"], data["train"]["contact"]
    if cfg.mirror:
        mm, mc = mirror(train_m, train_c)
        train_m, train_c = torch.cat([train_m, mm]), torch.cat([train_c, mc])
    val = data.get("val")
    model_cfg = model_cfg or MotionFillConfig(frames=train_m.shape[1])
    model = MotionFill(model_cfg)
    cnnae = LocalMotionFill(model_cfg.frames, model_cfg.n_markers, model_cfg.n_contact,
                            widths=model_cfg.widths, deterministic=True)
    state = {"stage_idx": 0, "epoch": 0, "elapsed": {s: 0.0 for s in STAGES}, "history": []}
    opt_state = None
    if resume and ck_path.exists():
        ck = torch.load(ck_path, map_location="cpu", weights_only=False)
        model = MotionFill(MotionFillConfig.from_dict(ck["config"]))
        model.load_state_dict(ck["model"])
        cnnae.load_state_dict(ck["cnnae"])
        state, opt_state = ck["state"], ck.get("opt")
        # re-enter the first stage whose (possibly raised) budget / epoch cap is not used up
        for i, s in enumerate(STAGES):
            done = sum(1 for h in state["history"] if h["stage"] == s)
            if s in stages and i <= state["stage_idx"] - 1 and state["elapsed"][s] < cfg.budgets[s] \
                    and done < cfg.max_epochs[s]:
                state["stage_idx"], state["epoch"] = i, done
                break
        log(f"resumed from {ck_path}: stage {STAGES[min(state['stage_idx'], len(STAGES) - 1)]} epoch {state['epoch']}")
    else:
        full = prepare(train_m, train_c)
        model.norm.fit(full["local"], full["vel"])
    # the CNN-AE shares the normalizer (the same representation)
    n_train = len(train_m)
    log(f"train windows {n_train} (with mirrors), val {0 if val is None else len(val['markers'])}, "
        f"frames {model_cfg.frames}, params {model.num_parameters()}")
    while state["stage_idx"] < len(STAGES):
        stage = STAGES[state["stage_idx"]]
        if stage not in stages:
            state["stage_idx"] += 1
            state["epoch"] = 0
            continue
        lr = cfg.lr_joint if stage == "joint" else cfg.lr
        opt = torch.optim.Adam(_params(model, cnnae, stage), lr=lr)
        if opt_state is not None and opt_state.get("stage") == stage:
            opt.load_state_dict(opt_state["state"])
        opt_state = None
        while state["epoch"] < cfg.max_epochs[stage] and state["elapsed"][stage] < cfg.budgets[stage]:
            t0 = time.perf_counter()
            perm = torch.randperm(n_train)
            tot, nb = 0.0, 0
            for a in range(0, n_train, cfg.batch_size):
                idx = perm[a:a + cfg.batch_size]
                b = prepare(train_m[idx], train_c[idx])
                L = cnnae_losses(cnnae, model, b) if stage == "cnnae" else model.losses(b, stage)
                opt.zero_grad()
                L["total"].backward()
                torch.nn.utils.clip_grad_norm_(_params(model, cnnae, stage), 100.0)
                opt.step()
                tot += float(L["total"].detach())
                nb += 1
            state["epoch"] += 1
            state["elapsed"][stage] += time.perf_counter() - t0
            rec = {"stage": stage, "epoch": state["epoch"], "train": tot / nb,
                   "parts": {k: float(v.detach()) if torch.is_tensor(v) else float(v) for k, v in L.items()}, "time": state["elapsed"][stage]}
            if val is not None:
                rec["val"] = evaluate_losses(model, cnnae, stage, val)
            state["history"].append(rec)
            log(f"[{stage}] epoch {state['epoch']} train {rec['train']:.3f} val {rec.get('val', float('nan')):.3f} "
                f"({state['elapsed'][stage]:.0f}/{cfg.budgets[stage]:.0f} s)")
            _save_atomic({"config": model.config.to_dict(), "model": model.state_dict(), "cnnae": cnnae.state_dict(),
                          "state": state, "opt": {"stage": stage, "state": opt.state_dict()}}, ck_path)
        state["stage_idx"] += 1
        state["epoch"] = 0
        _save_atomic({"config": model.config.to_dict(), "model": model.state_dict(), "cnnae": cnnae.state_dict(),
                      "state": state, "opt": None}, ck_path)
    meta = {"data": {"train_windows": int(len(data["train"]["markers"])),
                     "val_windows": 0 if val is None else int(len(val["markers"])), "mirrored": cfg.mirror},
            "training": {"stages": [s for s in STAGES if s in stages], "seconds": state["elapsed"],
                         "batch_size": cfg.batch_size, "lr": cfg.lr, "lr_joint": cfg.lr_joint, "seed": cfg.seed,
                         "epochs": {s: sum(1 for h in state["history"] if h["stage"] == s) for s in STAGES}},
            "final": {s: next((h for h in reversed(state["history"]) if h["stage"] == s), None) for s in STAGES}}
    model.eval()
    rec = model.save(out / "motionfill.pt", meta)
    save_cnnae(cnnae, model, out / "cnnae.pt")
    (out / "history.json").write_text(json.dumps(state["history"], indent=1))
    plot_history(state["history"], out / "loss_curves.png")
    return {"weights": str(out / "motionfill.pt"), "record": rec, "history": state["history"]}


def _save_atomic(obj, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    tmp.replace(path)


def save_cnnae(net: LocalMotionFill, model: MotionFill, path) -> None:
    """The CNN-AE baseline with the normalizer it was trained with (float16 storage)."""
    sd = {k: v.detach().half() for k, v in net.state_dict().items()}
    nd = {k: v.detach().clone() for k, v in model.norm.state_dict().items()}
    torch.save({"format": "saga.motionfill.cnnae/1", "config": model.config.to_dict(), "state_dict": sd,
                "norm": nd}, path)


def load_cnnae(path, device="cpu") -> tuple[LocalMotionFill, rep.Normalizer]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: CNN-AE baseline weights not found")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
        c = MotionFillConfig.from_dict(ck["config"])
        net = LocalMotionFill(c.frames, c.n_markers, c.n_contact, widths=c.widths, deterministic=True)
        net.load_state_dict({k: v.float() for k, v in ck["state_dict"].items()})
        norm = rep.Normalizer(c.n_markers)
        norm.load_state_dict(ck["norm"])
    except (KeyError, RuntimeError, Exception) as e:
        if isinstance(e, FileNotFoundError):
            raise
        raise ValueError(f"{path}: not a readable CNN-AE checkpoint ({e})") from e
    return net.to(device).eval(), norm.to(device)


def plot_history(history: list, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stages = [s for s in STAGES if any(h["stage"] == s for h in history)]
    if not stages:
        return
    fig, axes = plt.subplots(1, len(stages), figsize=(4 * len(stages), 3.2), squeeze=False)
    for ax, s in zip(axes[0], stages):
        hs = [h for h in history if h["stage"] == s]
        x = np.arange(1, len(hs) + 1)  # epochs of this stage in order (resumed runs continue the count)
        ax.plot(x, [h["train"] for h in hs], label="train")
        if any("val" in h for h in hs):
            ax.plot(x, [h.get("val", np.nan) for h in hs], label="val")
        ax.set_title(s)
        ax.set_xlabel("epoch")
        ax.set_yscale("log")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


__all__ = ["load_windows", "mirror", "synthetic_windows", "TrainConfig", "train", "STAGES", "load_cnnae",
           "save_cnnae", "plot_history", "cnnae_losses"]
