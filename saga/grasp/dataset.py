"""Whole-body grasp dataset: building batches of labelled grasps and reading shards.

One shard = one synthesized batch of one object (accepted grasps only), an .npz with
(A = accepted grasps in the shard, O = 2048, N = 143):
  object_id () str, split () 'train' | 'val', object_points (O, 3) canonical,
  object_normals (O, 3), points (A, O, 3) and markers (A, N, 3): canonicalized as SAGA
  (translated so the object's geometric centre is the origin; the placement yaw is kept,
  the object height t_O separately in `height` (A,)), marker_contact (A, N) bool,
  object_contact (A, O) bool, part_contact (A, 6) bool, body params (A, ...) as
  `body/<field>` (world frame), placement (A, 4, 4), support_box (A, 2, 3), quality
  numbers depth_cm, volume_cm3, feet_err_cm (A,), grasp kind (A,) str, and
  `rejected` counts per reason for the whole batch.
The split is by object: sha1(object id) mod 100 < VAL_PERCENT -> 'val' (deterministic;
validation objects are never trained on).
"""
from __future__ import annotations

import hashlib
from dataclasses import fields
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from saga.body.model import BodyModel, BodyParams
from saga.grasp.labels import count_reasons, grasp_labels
from saga.grasp.synthesize import GraspObject, SynthConfig, synthesize_batch

VAL_PERCENT = 15


def object_split(object_id: str, val_percent: int = VAL_PERCENT) -> str:
    h = int(hashlib.sha1(object_id.encode()).hexdigest(), 16) % 100
    return "val" if h < val_percent else "train"


def build_grasp_batch(bm: BodyModel, gobj: GraspObject, placements: list, phenotypes: np.ndarray, seed: int,
                      cfg: Optional[SynthConfig] = None) -> dict:
    """Synthesize, label and filter one batch. placements: scenes.placement.Placement list.

    Returns the shard dict (numpy arrays, accepted grasps only) plus 'n_tried'.
    """
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    poses = np.stack([p.transform for p in placements])
    boxes = None
    if all(p.support is not None for p in placements):
        boxes = np.stack([p.support.world_mesh().bounds for p in placements])
    params, cands, info = synthesize_batch(bm, gobj, poses, boxes, phenotypes, rng, cfg)
    lab = grasp_labels(bm, params, info["geom"])
    valid = info["valid"].cpu().numpy()
    reasons = np.where(valid, lab["reason"], "no_candidate")
    acc = lab["accepted"] & valid
    idx = np.nonzero(acc)[0]
    centre = poses[:, :3, 3]
    pts_world = info["geom"].points.cpu().numpy()
    shard = {
        "object_id": np.array(gobj.id),
        "split": np.array(object_split(gobj.id)),
        "object_points": gobj.points,
        "object_normals": gobj.normals,
        "points": (pts_world[idx] - centre[idx, None]).astype(np.float32),
        "markers": (lab["markers"][idx] - centre[idx, None]).astype(np.float32),
        "height": centre[idx, 2].astype(np.float32),
        "marker_contact": lab["marker_contact"][idx],
        "object_contact": lab["object_contact"][idx],
        "part_contact": lab["part_contact"][idx],
        "placement": poses[idx].astype(np.float32),
        "support_box": (boxes[idx] if boxes is not None else np.zeros((len(idx), 2, 3))).astype(np.float32),
        "depth_cm": lab["depth_cm"][idx], "volume_cm3": lab["volume_cm3"][idx], "feet_err_cm": lab["feet_err_cm"][idx],
        "kind": np.array([cands[i].kind for i in idx], dtype="U9"),
        "n_tried": np.array(len(placements)),
    }
    for k, v in params.numpy().items():
        shard[f"body/{k}"] = v[idx]
    rej = count_reasons(reasons)
    rej["no_candidate"] = int((~valid).sum())
    shard["rejected_reasons"] = np.array(list(rej))
    shard["rejected_counts"] = np.array(list(rej.values()))
    return shard


class GraspShards:
    """Reads a dataset folder of shards. `split` filters by the object split."""

    def __init__(self, root, split: Optional[str] = None):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.root}: no grasp dataset folder")
        self.files = sorted(self.root.rglob("*.npz"))
        self.split = split
        self._index = []
        for f in self.files:
            with np.load(f, allow_pickle=False) as z:
                if split is not None and str(z["split"]) != split:
                    continue
                for i in range(len(z["markers"])):
                    self._index.append((f, i))

    def __len__(self) -> int:
        return len(self._index)

    def __getitem__(self, k: int) -> dict:
        f, i = self._index[k]
        with np.load(f, allow_pickle=False) as z:
            item = {key: z[key][i] for key in ("points", "markers", "height", "marker_contact", "object_contact",
                                                "part_contact", "placement", "kind")}
            item["body"] = {fl.name: z[f"body/{fl.name}"][i] for fl in fields(BodyParams)}
            item["object_id"] = str(z["object_id"])
            item["object_normals"] = z["object_normals"]
        return item

    def arrays(self) -> dict:
        """All shards concatenated: markers (A, 143, 3), points (A, 2048, 3), contacts, heights, object ids."""
        keys = ("points", "markers", "height", "marker_contact", "object_contact", "part_contact")
        out = {k: [] for k in keys}
        ids = []
        for f in self.files:
            with np.load(f, allow_pickle=False) as z:
                if self.split is not None and str(z["split"]) != self.split:
                    continue
                for k in keys:
                    out[k].append(z[k])
                ids += [str(z["object_id"])] * len(z["markers"])
        res = {k: (np.concatenate(v) if v else np.zeros((0,))) for k, v in out.items()}
        res["object_id"] = np.array(ids)
        return res
