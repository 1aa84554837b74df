"""MotionFill-VAE (SAGA Sec. 3.2): TrajFill + LocalMotionFill, losses (Eq. 8-9), sampling, I/O.

Pipeline entry points:
    MotionFill.load(path, device='cpu') -> MotionFill
    infill_world(model, bm, start, end, m0 (79, 3), mT (1, 79, 3), T=61, seed=0)
        -> {'markers': (1, T, 79, 3) world, 'foot_contact': (1, T, 4) probabilities}
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from saga.checksum import sha256_file
from saga.losses import robust_kl
from saga.motion import representation as rep
from saga.motion.localfill import LocalMotionFill
from saga.motion.trajfill import TrajFill

# {lambda_KL, lambda_1..4} from the appendix
LOSS_WEIGHTS = {"kl": 1.0, "traj_vel": 0.05, "contact": 1.0, "local": 1.0, "local_vel": 0.5}


@dataclass
class MotionFillConfig:
    frames: int = 61
    fps: float = 30.0
    n_markers: int = 79
    n_contact: int = 4
    traj_latent: int = 512
    traj_basis: int = 16  # sine modes of TrajFill's deviation (0: the appendix's per-state output)
    local_latent: int = 128
    widths: tuple = (8, 16, 32, 64)
    loss_weights: dict = field(default_factory=lambda: dict(LOSS_WEIGHTS))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["widths"] = list(self.widths)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "MotionFillConfig":
        d = dict(d)
        d["widths"] = tuple(d.get("widths", cls.widths))
        d.setdefault("traj_basis", 0)  # a config without the key is a per-state model
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in known})


def prepare(markers: torch.Tensor, contact: torch.Tensor) -> dict[str, torch.Tensor]:
    """Canonical windows (B, T, N, 3), contacts (B, T, n) -> trajectory / local-motion tensors."""
    root = rep.root_from_markers(markers)  # (B, T, 4)
    traj = rep.extend_trajectory(root)  # (B, T+1, 4)
    T = markers.shape[1]
    straight = rep.straight_trajectory(traj[:, 0], traj[:, T - 1], T)
    return {"markers": markers, "contact": contact, "traj": traj, "straight": straight,
            "local": rep.to_local(markers, traj), "vel": rep.local_velocity(traj)}


def _l1_sum(a, b):
    """Sum over all but the batch dim, mean over the batch (the paper's sums over t)."""
    return (a - b).abs().flatten(1).sum(1).mean()


class MotionFill(nn.Module):
    def __init__(self, config: MotionFillConfig | None = None):
        super().__init__()
        self.config = config or MotionFillConfig()
        c = self.config
        self.traj = TrajFill(c.frames, c.traj_latent, c.traj_basis)
        self.local = LocalMotionFill(c.frames, c.n_markers, c.n_contact, c.local_latent, c.widths)
        self.norm = rep.Normalizer(c.n_markers)

    @property
    def frames(self) -> int:
        return self.config.frames

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    # ------------------------------------------------------------------ training
    def images(self, local, contact, vel):
        img = rep.motion_image(self.norm, local, contact, vel)
        return img, rep.condition_image(img)

    def losses(self, batch: dict, stage: str = "joint") -> dict[str, torch.Tensor]:
        """Eq. 8-9 on a `prepare`d batch. stage: 'traj' (TrajFill only), 'local' (LocalMotionFill with
        the ground-truth trajectory) or 'joint' (local conditioned on TrajFill's reconstruction)."""
        w = self.config.loss_weights
        out = {}
        total = 0.0
        if stage in ("traj", "joint"):
            tr, mu, lv = self.traj(batch["traj"], batch["straight"])
            out["traj"] = _l1_sum(tr, batch["traj"])
            out["traj_vel"] = _l1_sum(tr[:, 1:] - tr[:, :-1], batch["traj"][:, 1:] - batch["traj"][:, :-1])
            out["kl_traj"] = robust_kl(mu, lv)
            total = total + out["traj"] + w["traj_vel"] * out["traj_vel"] + w.get("kl_traj", w["kl"]) * out["kl_traj"]
        if stage in ("local", "joint"):
            vel = batch["vel"] if stage == "local" else rep.local_velocity(tr)
            img, cimg = self.images(batch["local"], batch["contact"], vel)
            m, logits, mu, lv = self.local(img, cimg)
            target = img[:, 0, : m.shape[1]]
            out["local"] = _l1_sum(m, target)
            out["local_vel"] = _l1_sum(m[..., 1:] - m[..., :-1], target[..., 1:] - target[..., :-1])
            out["contact"] = F.binary_cross_entropy_with_logits(
                logits, batch["contact"].transpose(1, 2), reduction="none").flatten(1).sum(1).mean()
            out["kl_local"] = robust_kl(mu, lv)
            total = total + w["local"] * out["local"] + w["local_vel"] * out["local_vel"] \
                + w["contact"] * out["contact"] + w["kl"] * out["kl_local"]
        out["total"] = total
        return out

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def infill(self, m0: torch.Tensor, mT: torch.Tensor, generator: torch.Generator | None = None,
               traj: torch.Tensor | None = None, local_model: LocalMotionFill | None = None) -> dict:
        """Canonical start/end markers (B, N, 3) -> {'markers' (B, T, N, 3) canonical, 'foot_contact'
        (B, T, n) probabilities, 'traj' (B, T+1, 4)}. Pass `traj` (B, T+1, 4) to use a given trajectory
        (local-only infilling); `local_model` swaps in another local network (the CNN-AE baseline)."""
        T = self.frames
        if traj is None:
            g0, gT = rep.root_from_markers(m0), rep.root_from_markers(mT)
            traj = self.traj.sample(rep.straight_trajectory(g0, gT, T), generator)
        vel = rep.local_velocity(traj)
        B, N = m0.shape[:2]
        local = m0.new_zeros(B, T, N, 3)
        local[:, :1] = rep.to_local(m0[:, None], traj[:, :1])
        local[:, -1:] = rep.to_local(mT[:, None], traj[:, T - 1:T])
        _, cimg = self.images(local, m0.new_zeros(B, T, self.config.n_contact), vel)
        net = local_model if local_model is not None else self.local
        m, logits = net.sample(cimg, generator)
        markers = rep.to_global(self.norm.markers_inv(m), traj)
        markers[:, 0], markers[:, -1] = m0, mT
        return {"markers": markers, "foot_contact": torch.sigmoid(logits).transpose(1, 2), "traj": traj}

    # ------------------------------------------------------------------ I/O
    def checkpoint(self) -> dict:
        # float16 storage halves the shipped file; loading casts back to float32
        return {"format": "saga.motionfill/1", "config": self.config.to_dict(),
                "state_dict": {k: v.detach().cpu().half() if v.is_floating_point() else v.cpu()
                               for k, v in self.state_dict().items()}}

    def save(self, path, meta: dict | None = None) -> dict:
        """Write the weights and a `<path>.json` record with the sha256, config and `meta`."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        torch.save(self.checkpoint(), tmp)
        tmp.replace(path)
        rec = {"file": path.name, "sha256": sha256_file(path), "bytes": path.stat().st_size,
               "config": self.config.to_dict(), "parameters": self.num_parameters(), **(meta or {})}
        path.with_suffix(".json").write_text(json.dumps(rec, indent=2))
        return rec

    @classmethod
    def load(cls, path, device="cpu") -> "MotionFill":
        """Load weights saved by `save`; FileNotFoundError / ValueError (naming the file) when missing or
        corrupt; the sha256 in the `.json` record, when present, is checked first."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: MotionFill-VAE weights not found (train them with "
                                    f"`synth train motion --data DIR --out DIR`)")
        rec_path = path.with_suffix(".json")
        if rec_path.is_file():
            try:
                rec = json.loads(rec_path.read_text())
            except json.JSONDecodeError as e:
                raise ValueError(f"{rec_path}: not valid JSON ({e})") from e
            if "sha256" in rec and rec["sha256"] != sha256_file(path):
                raise ValueError(f"{path}: sha256 does not match {rec_path.name} (corrupt or replaced file)")
        try:
            ck = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # truncated zip, wrong format ...
            raise ValueError(f"{path}: not a readable MotionFill-VAE checkpoint ({type(e).__name__}: {e})") from e
        if not isinstance(ck, dict) or ck.get("format") != "saga.motionfill/1":
            raise ValueError(f"{path}: not a MotionFill-VAE checkpoint (format {ck.get('format') if isinstance(ck, dict) else type(ck).__name__})")
        model = cls(MotionFillConfig.from_dict(ck["config"]))
        try:
            model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ck["state_dict"].items()})
        except RuntimeError as e:
            raise ValueError(f"{path}: weights do not fit the stored config ({e})") from e
        return model.to(device).eval()


def shipped_weights_path() -> Path:
    return Path(__file__).resolve().parents[1] / "weights" / "motionfill.pt"


END_BLEND_FRAMES = 20


def blend_ends(markers: torch.Tensor, m0: torch.Tensor, mT: torch.Tensor, frames: int = END_BLEND_FRAMES) -> torch.Tensor:
    """markers (B, T, N, 3) infilled, m0 / mT (B, N, 3) the given first and last frames -> (B, T, N, 3)
    whose first and last frames are m0 and mT exactly.

    The network's own first and last frames miss the given poses by up to ~13 cm; overwriting them
    made a jump on the first and last transition. The two offsets are instead faded out over
    `frames` frames from each end with a minimum-jerk (quintic) ramp, which starts and ends with zero
    velocity and acceleration: the correction adds no jump and at most 60 * offset / (frames / fps)^3
    of jerk."""
    B, T = markers.shape[:2]
    K = max(1, min(int(frames), T - 1))
    u = (torch.arange(T, device=markers.device, dtype=markers.dtype) / K).clamp(0, 1)
    w0 = 1 - u**3 * (10 - 15 * u + 6 * u**2)  # 1 at frame 0, 0 from frame K on
    w1 = w0.flip(0)  # 1 at the last frame
    d0 = (m0 - markers[:, 0])[:, None]
    dT = (mT - markers[:, -1])[:, None]
    out = markers + w0[None, :, None, None] * d0 + w1[None, :, None, None] * dT
    out[:, 0], out[:, -1] = m0, mT  # exact (K = T - 1 would otherwise leave the other end's offset term at 0)
    return out


def infill_world(model: MotionFill, bm=None, start=None, end=None, m0: torch.Tensor = None,
                 mT: torch.Tensor = None, T: int = 61, seed: int = 0) -> dict[str, torch.Tensor]:
    """World-frame infilling for the pipeline.

    m0 (N, 3) world start markers, mT (1, N, 3) world end markers -> {'markers' (1, T, N, 3) world,
    'foot_contact' (1, T, 4) probabilities}. The canonical frame (origin at the start pelvis on the
    ground, y the start facing, x left -> right) is taken from the start markers' hips, as in training
    (`bm`, `start`, `end` are accepted for the pipeline's signature; the markers carry all that is
    needed). A T different from the model's clip length is served by resampling in time. The first and
    last frames equal m0 and mT exactly; the network's misses there are faded in (`blend_ends`).
    """
    if m0 is None or mT is None:
        raise ValueError("infill_world: m0 (N, 3) and mT (1, N, 3) world markers are required")
    m0 = m0.reshape(1, -1, 3)
    mT = mT.reshape(1, -1, 3)
    dev = next(model.parameters()).device
    m0d, mTd = m0.to(dev, torch.float32), mT.to(dev, torch.float32)
    R, o = rep.canonical_transform(m0d)
    c0, cT = rep.to_canonical(m0d, R, o), rep.to_canonical(mTd, R, o)
    g = torch.Generator().manual_seed(int(seed))
    out = model.infill(c0, cT, generator=g)
    markers = rep.from_canonical(out["markers"], R, o)
    contact = out["foot_contact"]
    if T != model.frames:
        markers = rep.time_resample(markers, T, 1)
        contact = rep.time_resample(contact, T, 1)
    markers = markers.to(m0.device, m0.dtype)
    markers = blend_ends(markers, m0, mT)
    return {"markers": markers, "foot_contact": contact.to(m0.device, m0.dtype)}


__all__ = ["MotionFill", "MotionFillConfig", "LOSS_WEIGHTS", "prepare", "infill_world", "blend_ends", "sha256_file",
           "shipped_weights_path"]
