"""WholeGrasp-VAE training loop (pure torch; the synth layer does files and checkpoints).

Data are held as `GraspTensors`: per-grasp tensors plus the object clouds stored
once per object (many grasps share an object), so the PointNet++ grouping (FPS +
ball query) is computed once per object and the condition PointNet++ runs once
per distinct object in a batch.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Optional, Sequence

import numpy as np
import torch

from saga.grasp.pointnet import Grouping
from saga.grasp.vae import LossWeights, WholeGraspVAE, vae_loss


@dataclass
class GraspTensors:
    """G grasps over U object clouds (N markers, P object points)."""

    markers: torch.Tensor  # (G, N, 3) object-centred
    marker_contact: torch.Tensor  # (G, N) {0, 1}
    object_contact: torch.Tensor  # (G, P) {0, 1}
    object_height: torch.Tensor  # (G,) height of the object centre above the ground
    cloud: torch.Tensor  # (G,) long index into points / normals
    points: torch.Tensor  # (U, P, 3) object-centred
    normals: torch.Tensor  # (U, P, 3)
    object_ids: list  # (U,) object id of each cloud

    def __len__(self) -> int:
        return self.markers.shape[0]

    @classmethod
    def from_records(cls, records: Iterable[dict]) -> "GraspTensors":
        """From per-grasp dicts with keys markers, marker_contact, object_points, object_normals,
        object_contact, object_height, object_id (arrays or tensors). Identical clouds are stored once."""
        keys: dict = {}
        pts, nrm, oids = [], [], []
        cols = {k: [] for k in ("markers", "marker_contact", "object_contact", "object_height", "cloud")}
        for i, r in enumerate(records):
            try:
                p = np.ascontiguousarray(r["object_points"], dtype=np.float32)
                n = np.ascontiguousarray(r["object_normals"], dtype=np.float32)
                key = (str(r.get("object_id", "")), hash(p.tobytes()))
                if key not in keys:
                    keys[key] = len(pts)
                    pts.append(p)
                    nrm.append(n)
                    oids.append(str(r.get("object_id", "")))
                cols["cloud"].append(keys[key])
                for k in ("markers", "marker_contact", "object_contact"):
                    cols[k].append(np.asarray(r[k], dtype=np.float32))
                cols["object_height"].append(float(np.asarray(r["object_height"]).reshape(())))
            except KeyError as exc:
                raise KeyError(f"grasp record {i} lacks field {exc.args[0]!r}") from None
        if not cols["cloud"]:
            raise ValueError("no grasp records")
        t = lambda x, dt=torch.float32: torch.as_tensor(np.stack(x), dtype=dt)  # noqa: E731
        return cls(t(cols["markers"]), t(cols["marker_contact"]), t(cols["object_contact"]),
                   torch.as_tensor(cols["object_height"], dtype=torch.float32), t(cols["cloud"], torch.long),
                   t(pts), t(nrm), oids)

    def subset(self, idx) -> "GraspTensors":
        idx = torch.as_tensor(idx, dtype=torch.long)
        return GraspTensors(self.markers[idx], self.marker_contact[idx], self.object_contact[idx],
                            self.object_height[idx], self.cloud[idx], self.points, self.normals, self.object_ids)

    def by_objects(self, object_ids: Sequence[str]) -> "GraspTensors":
        keep = {str(o) for o in object_ids}
        mask = torch.tensor([self.object_ids[c] in keep for c in self.cloud.tolist()], dtype=torch.bool)
        return self.subset(torch.nonzero(mask).flatten())

    def summary(self) -> dict:
        used = sorted({self.object_ids[c] for c in self.cloud.tolist()})
        return {"grasps": len(self), "objects": used, "n_objects": len(used),
                "marker_contact_rate": float(self.marker_contact.mean()),
                "object_contact_rate": float(self.object_contact.mean()),
                "object_height_range": [float(self.object_height.min()), float(self.object_height.max())]}


def split_by_object(data: GraspTensors, val_fraction: float = 0.15, seed: int = 0,
                    val_objects: Optional[Sequence[str]] = None) -> tuple[list, list]:
    """Object-level split (as the paper holds out whole objects). -> (train ids, val ids)."""
    ids = sorted({data.object_ids[c] for c in data.cloud.tolist()})
    if val_objects is not None:
        val = [o for o in ids if o in set(val_objects)]
    else:
        rng = np.random.default_rng(seed)
        n_val = int(round(len(ids) * val_fraction)) if len(ids) > 2 else 0
        val = sorted(rng.choice(ids, size=n_val, replace=False).tolist()) if n_val else []
    return [o for o in ids if o not in set(val)], val


class Batcher:
    """Moves batches to the device and caches one grouping per object cloud."""

    def __init__(self, model: WholeGraspVAE, data: GraspTensors, device):
        self.model, self.data, self.device = model, data, torch.device(device)
        self.points = data.points.to(self.device)
        self.normals = data.normals.to(self.device)
        self.grouping = Grouping.cat([model.group(self.points[u:u + 1]) for u in range(self.points.shape[0])])

    def batch(self, idx: torch.Tensor):
        d, dev = self.data, self.device
        cloud = d.cloud[idx].to(dev)
        uniq, inv = torch.unique(cloud, return_inverse=True)
        b = {"markers": d.markers[idx].to(dev), "marker_contact": d.marker_contact[idx].to(dev),
             "object_contact": d.object_contact[idx].to(dev), "object_height": d.object_height[idx].to(dev),
             "object_points": self.points[cloud], "object_normals": self.normals[cloud]}
        g_u = self.grouping.index(uniq)
        # the condition PointNet++ runs once per distinct object, then is repeated per grasp
        cond = self.model.condition(self.points[uniq], self.normals[uniq], torch.zeros(len(uniq), device=dev), g_u)
        cond = cond.index(inv)
        cond.height = b["object_height"].reshape(-1, 1)
        return b, cond, self.grouping.index(cloud)


@torch.no_grad()
def evaluate(model: WholeGraspVAE, data: GraspTensors, epoch: int, weights: LossWeights | None = None,
             batch_size: int = 16, device="cpu", seed: int = 0) -> dict:
    """Mean losses on `data` (posterior samples with a fixed generator) and the marker error in cm."""
    model.eval()
    bt = Batcher(model, data, device)
    gen = torch.Generator().manual_seed(seed)
    sums: dict = {}
    n = 0
    for s in range(0, len(data), batch_size):
        idx = torch.arange(s, min(s + batch_size, len(data)))
        b, cond, g = bt.batch(idx)
        mu, logvar = model.encode(cond, b["markers"], b.get("marker_contact"), b.get("object_contact"),
                                  b["object_normals"], g)
        eps = torch.randn(mu.shape, generator=gen).to(mu.device)
        out = model.decode(mu + torch.exp(0.5 * logvar) * eps, cond)
        out["mu"], out["logvar"] = mu, logvar
        _, terms = vae_loss(model, b, out, epoch, weights)
        terms["marker_err_cm"] = float((out["markers"] - b["markers"]).norm(dim=-1).mean() * 100)
        if model.config.has_contacts:
            pm = out["marker_contact_logits"] > 0
            po = out["object_contact_logits"] > 0
            terms["marker_contact_acc"] = float((pm == (b["marker_contact"] > 0.5)).float().mean())
            terms["object_contact_acc"] = float((po == (b["object_contact"] > 0.5)).float().mean())
        k = len(idx)
        for key, v in terms.items():
            sums[key] = sums.get(key, 0.0) + v * k
        n += k
    model.train()
    return {k: v / max(n, 1) for k, v in sums.items()}


def marker_apd(markers: torch.Tensor) -> float:
    """Average pairwise distance between n marker sets (n, N, 3): mean over pairs of the mean per-marker L2 (m)."""
    n = markers.shape[0]
    if n < 2:
        return 0.0
    d = (markers[:, None] - markers[None]).norm(dim=-1).mean(-1)  # (n, n)
    return float(d.sum() / (n * (n - 1)))


@torch.no_grad()
def evaluate_samples(model: WholeGraspVAE, data: GraspTensors, n: int = 16, seed: int = 0) -> dict:
    """Prior samples per object, like for like with the data: for up to n grasps of each object, one
    sample conditioned on that grasp's cloud (its placement yaw) and height. Reports, in cm and averaged
    over objects, the samples' marker APD beside the same grasps' APD, and plausibility (each sample's
    mean marker distance to the nearest data grasp of that object)."""
    from saga.grasp.vae import sample_grasps

    rows = []
    oid = [data.object_ids[c] for c in data.cloud.tolist()]
    for o in sorted(set(oid)):
        sel = [i for i, x in enumerate(oid) if x == o]
        pick = sel[:: max(1, len(sel) // n)][:n]
        samples = []
        for j, i in enumerate(pick):
            u = int(data.cloud[i])
            s = sample_grasps(model, data.points[u], data.normals[u], float(data.object_height[i]), n=1,
                              seed=seed * 7919 + j)
            samples.append(s)
        sm = torch.cat([s["markers"] for s in samples])
        gt = data.markers[sel].to(sm.device)
        nearest = (sm[:, None] - gt[None]).norm(dim=-1).mean(-1).min(dim=1).values
        row = {"apd_cm": marker_apd(sm) * 100, "data_apd_cm": marker_apd(data.markers[pick]) * 100,
               "nearest_data_cm": float(nearest.mean()) * 100}
        if model.config.has_contacts:
            row["mean_object_contact"] = float(torch.cat([s["object_contact"] for s in samples]).mean())
            row["data_object_contact"] = float(data.object_contact[sel].mean())
        rows.append(row)
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]} | {"objects": len(rows)}


def train(model: WholeGraspVAE, data: GraspTensors, epochs: int, *, val: Optional[GraspTensors] = None,
          batch_size: int = 16, lr: float = 5e-4, weights: LossWeights | None = None, device="cpu", seed: int = 0,
          optimizer: Optional[torch.optim.Optimizer] = None, start_epoch: int = 0, history: Optional[list] = None,
          on_epoch_end: Optional[Callable[[int, WholeGraspVAE, torch.optim.Optimizer, list], None]] = None,
          progress: Optional[Callable] = None, max_steps: Optional[int] = None, time_limit_s: Optional[float] = None,
          init_output: bool = True):
    """Train for epochs start_epoch+1 .. epochs (1-based, lambda_KL = 0.005 * epoch).

    progress: a tqdm-like factory `progress(total=, initial=, desc=)` or None.
    on_epoch_end(epoch, model, optimizer, history) is where the caller checkpoints.
    history: list of per-epoch dicts (train means, and val_* when val is given); returned.
    time_limit_s stops after the epoch during which the limit is passed.
    init_output: on a fresh run (start_epoch 0) start the marker decoder at the data's mean grasp;
    False when fine-tuning trained weights.
    """
    weights = weights or LossWeights()
    device = torch.device(device)
    model.to(device).train()
    if start_epoch == 0 and init_output:
        model.init_from_data(data.markers.to(device))
    optimizer = optimizer or torch.optim.Adam(model.parameters(), lr=lr)
    history = list(history or [])
    bt = Batcher(model, data, device)
    steps_per_epoch = max(1, math.ceil(len(data) / batch_size))
    bar = progress(total=(epochs - start_epoch) * steps_per_epoch, desc=f"train {model.config.kind}") if progress else None
    t0 = time.time()
    step = 0
    for epoch in range(start_epoch + 1, epochs + 1):
        g = torch.Generator().manual_seed(seed * 100003 + epoch)
        perm = torch.randperm(len(data), generator=g)
        sums: dict = {}
        seen = 0
        for s in range(0, len(data), batch_size):
            idx = perm[s:s + batch_size]
            b, cond, grp = bt.batch(idx)
            out = model(b, cond, grp, generator=g)
            loss, terms = vae_loss(model, b, out, epoch, weights)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 100.0)
            optimizer.step()
            for k, v in terms.items():
                sums[k] = sums.get(k, 0.0) + v * len(idx)
            seen += len(idx)
            step += 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix(epoch=epoch, loss=f"{terms['total']:.3f}")
            if max_steps is not None and step >= max_steps:
                break
        rec = {"epoch": epoch, "kl_weight": weights.kl_weight(epoch), "time_s": time.time() - t0}
        rec.update({k: v / max(seen, 1) for k, v in sums.items()})
        if val is not None and len(val):
            rec.update({f"val_{k}": v for k, v in evaluate(model, val, epoch, weights, batch_size, device).items()})
        history.append(rec)
        if on_epoch_end is not None:
            on_epoch_end(epoch, model, optimizer, history)
        if (max_steps is not None and step >= max_steps) or (time_limit_s is not None and time.time() - t0 > time_limit_s):
            break
    if bar is not None:
        bar.close()
    return history


__all__ = ["GraspTensors", "Batcher", "train", "evaluate", "evaluate_samples", "marker_apd", "split_by_object"]
