"""Reader for rendered datasets: `GraspDataset(OUT)` indexes every (sequence, camera, frame).

OUT may be a run directory (OUT/sequences/<id>/frames/<camera>/<frame>.exr) or one
sequence directory (it has frames/ and annotations.json itself).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np


class GraspDataset:
    """Index -> dict of numpy arrays:

    rgb (H, W, 3) uint8 (sRGB PNG), rgb_linear (H, W, 3) float32 (EXR), depth (H, W) float32
    (planar, 0 = no hit), normal (H, W, 3) float32 world, segmentation (H, W) int32
    (SEGMENT_IDS), contact_object / contact_body (H, W) float32, K (3, 3), world_to_cam
    (4, 4) OpenCV, keypoints_2d (N, 2) pixels, keypoints_3d (N, 3) world, visibility (N,)
    bool (all keypoint tracks concatenated in sorted track order; names in keypoint_names),
    object_pose (4, 4) (identity if the sequence has no rigid object), plus
    sequence (str), camera (str), frame (int).
    """

    def __init__(self, root, cameras=None):
        self.root = Path(root)
        if not self.root.exists():
            raise FileNotFoundError(f"{self.root}: no such dataset directory")
        if (self.root / "annotations.json").is_file():
            seq_dirs = [self.root]
        else:
            seq_dirs = sorted(p for p in (self.root / "sequences").glob("*") if (p / "annotations.json").is_file())
        if not seq_dirs:
            raise FileNotFoundError(f"{self.root}: no rendered sequences (expected annotations.json here or in "
                                    f"sequences/*/; run `synth render` first)")
        self._ann: dict[Path, dict] = {}
        self.items: list[tuple[Path, str, int, int]] = []  # (seq dir, camera, frame, index in annotation lists)
        for s in seq_dirs:
            try:
                ann = json.loads((s / "annotations.json").read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"{s / 'annotations.json'}: not valid JSON ({exc})") from exc
            self._ann[s] = ann
            for cam in sorted(ann["cameras"]):
                if cameras and cam not in cameras:
                    continue
                for j, f in enumerate(ann["frames"]):
                    if (s / "frames" / cam / f"{f:04d}.exr").is_file():
                        self.items.append((s, cam, int(f), j))

    def __len__(self) -> int:
        return len(self.items)

    def annotations(self, sequence: str) -> dict:
        for s, a in self._ann.items():
            if s.name == sequence:
                return a
        raise KeyError(f"no sequence {sequence!r} in {self.root}")

    def __getitem__(self, i: int) -> dict:
        from PIL import Image

        from render.exr import read_frame_exr

        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} frames")
        seq, cam, f, j = self.items[i]
        ann = self._ann[seq]
        ex = read_frame_exr(seq / "frames" / cam / f"{f:04d}.exr")
        png = seq / "rgb" / cam / f"{f:04d}.png"
        rgb = np.asarray(Image.open(png).convert("RGB")) if png.is_file() else None
        if rgb is None:  # PNGs are optional: fall back to the EXR's linear RGB
            lin = np.clip(ex["rgb"], 0, 1)
            rgb = (np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055) * 255 + 0.5).astype(np.uint8)
        c = ann["cameras"][cam]
        kp2, kp3, vis, names = [], [], [], []
        for name in sorted(ann["keypoints"]):
            k = ann["keypoints"][name]
            kp2.append(np.asarray(k["cameras"][cam]["uv"][j], np.float32).reshape(-1, 2))
            kp3.append(np.asarray(k["world"][j], np.float32).reshape(-1, 3))
            vis.append(np.asarray(k["cameras"][cam]["visible"][j], bool))
            names += [f"{name}/{n}" for n in k["names"]]
        poses = ann.get("object_pose") or {}
        pose = np.asarray(next(iter(poses.values()))[j], np.float64) if poses else np.eye(4)
        return {
            "rgb": rgb,
            "rgb_linear": ex["rgb"],
            "depth": ex["depth"],
            "normal": ex["normal"],
            "segmentation": ex["segmentation"],
            "contact_object": ex["contact_object"],
            "contact_body": ex["contact_body"],
            "K": np.asarray(c["K"], np.float64),
            "world_to_cam": np.asarray(c["world_to_cam"][j], np.float64),
            "keypoints_2d": np.concatenate(kp2) if kp2 else np.zeros((0, 2), np.float32),
            "keypoints_3d": np.concatenate(kp3) if kp3 else np.zeros((0, 3), np.float32),
            "visibility": np.concatenate(vis) if vis else np.zeros(0, bool),
            "keypoint_names": names,
            "object_pose": pose,
            "sequence": seq.name,
            "camera": cam,
            "frame": f,
        }
