"""Reader for rendered datasets: `GraspDataset(OUT)` indexes every (sequence, camera, frame).

OUT may be a run directory (OUT/sequences/<id>/frames/<camera>/<frame>.exr) or one
sequence directory (it has frames/ and annotations.json itself). GraspDataset returns numpy
arrays; TorchGraspDataset (a torch Dataset) returns tensors, and `collate` batches them
(docs/api.md).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from torch.utils.data import Dataset


class GraspDataset:
    """Index -> dict of numpy arrays:

    rgb (H, W, 3) uint8 (sRGB PNG), rgb_linear (H, W, 3) float32 (EXR), depth (H, W) float32
    (planar, 0 = no hit), normal (H, W, 3) float32 world, segmentation (H, W) int32
    (SEGMENT_IDS), contact_object / contact_body (H, W) float32, K (3, 3), lens (dict: the
    camera's lens record, {"model": "pinhole"} or an equidistant fisheye's, render.camera.Lens;
    render.camera.project / unproject take Lens.from_json(lens)), world_to_cam (4, 4) OpenCV,
    keypoints_2d (N, 2) pixels, keypoints_3d (N, 3) world, visibility (N,)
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
            unrendered = [p for p in (self.root / "sequences").glob("*") if (p / "motion.npz").is_file()]
            if (self.root / "motion.npz").is_file() or unrendered:
                n = max(1, len(unrendered))
                raise FileNotFoundError(f"{self.root}: no rendered sequences ({n} sequence(s) with motion.npz but "
                                        f"no annotations.json: render them with `synth render {self.root}` or "
                                        f"synth.api.render_sequence)")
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
        if not self.items:
            have = sorted({c for a in self._ann.values() for c in a.get("cameras", {})})
            which = f" of the cameras {list(cameras)} (the annotations have {have})" if cameras else ""
            raise FileNotFoundError(f"{self.root}: no rendered frames{which}: annotations.json is there but no "
                                    f"frames/<camera>/NNNN.exr it lists")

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
            "lens": dict(c.get("lens") or {"model": "pinhole"}),  # annotations written before lenses: pinhole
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


# --------------------------------------------------------------------------- PyTorch
# per-item fields collate stacks into one tensor (all items of a run share their shapes) ...
FIXED_FIELDS = ("rgb", "depth", "normal", "segmentation", "contact_object", "contact_body", "K", "world_to_cam",
                "object_pose", "frame")
# ... and those it keeps as lists (keypoint counts differ between keypoint sets; names and ids)
LIST_FIELDS = ("keypoints_2d", "keypoints_3d", "visibility", "keypoint_names", "sequence", "camera", "lens")


class TorchGraspDataset(Dataset):
    """A map-style torch.utils.data.Dataset over a rendered run folder (or one rendered sequence
    folder), one item per (sequence, camera, frame), read with GraspDataset. Each item is a dict:

        rgb            (3, H, W) float32  sRGB in [0, 1] (the PNG)
        depth          (H, W)    float32  planar depth along the optical axis, metres, 0 = no surface
        normal         (3, H, W) float32  world-frame surface normal
        segmentation   (H, W)    int64    scenes.scene.SEGMENT_IDS (0 background)
        contact_object (H, W)    float32  contact probability of the object surface seen at each pixel
        contact_body   (H, W)    float32  contact probability of the body surface seen at each pixel
        K              (3, 3)    float32  intrinsics, pixels
        lens           dict               lens model record: {"model": "pinhole"} or a fisheye's
                                          (render.camera.Lens.from_json)
        world_to_cam   (4, 4)    float32  extrinsics, OpenCV convention (x right, y down, z forward)
        object_pose    (4, 4)    float32  object canonical frame -> world
        keypoints_2d   (N, 2)    float32  pixels (u right, v down)
        keypoints_3d   (N, 3)    float32  world, metres
        visibility     (N,)      bool     in the image and not occluded
        keypoint_names list[str] (N)      "<track>/<name>", e.g. "markers/RWRA", "joints/head"
        sequence, camera (str), frame (int)

    The N keypoints are every track of the annotations (joints, markers) in sorted track order.
    Batch with `collate`: torch.utils.data.DataLoader(ds, batch_size=8, collate_fn=collate).
    """

    def __init__(self, root, cameras=None):
        self.reader = GraspDataset(root, cameras=cameras)
        self.root = self.reader.root

    def __len__(self) -> int:
        return len(self.reader)

    @property
    def items(self) -> list[tuple[str, str, int]]:
        """(sequence, camera, frame) of each index."""
        return [(s.name, c, f) for s, c, f, _ in self.reader.items]

    def __getitem__(self, i: int) -> dict:
        import torch

        d = self.reader[i]
        f32 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))  # noqa: E731
        return {
            "rgb": torch.from_numpy(np.ascontiguousarray(d["rgb"].transpose(2, 0, 1))).float().div_(255.0),
            "depth": f32(d["depth"]),
            "normal": f32(d["normal"].transpose(2, 0, 1)),
            "segmentation": torch.from_numpy(d["segmentation"].astype(np.int64)),
            "contact_object": f32(d["contact_object"]),
            "contact_body": f32(d["contact_body"]),
            "K": f32(d["K"]),
            "lens": d["lens"],
            "world_to_cam": f32(d["world_to_cam"]),
            "object_pose": f32(d["object_pose"]),
            "keypoints_2d": f32(d["keypoints_2d"]),
            "keypoints_3d": f32(d["keypoints_3d"]),
            "visibility": torch.from_numpy(np.asarray(d["visibility"], bool)),
            "keypoint_names": list(d["keypoint_names"]),
            "sequence": d["sequence"],
            "camera": d["camera"],
            "frame": int(d["frame"]),
        }


def collate(items: list[dict]) -> dict:
    """Batch TorchGraspDataset items: FIXED_FIELDS stacked into (B, ...) tensors (frame: (B,) int64),
    LIST_FIELDS (keypoints, their names, sequence and camera names) kept as lists of length B.
    Images of different sizes cannot be stacked: a ValueError says which field and sizes."""
    import torch

    if not items:
        raise ValueError("collate: empty batch")
    out: dict = {}
    for k in items[0]:
        vals = [it[k] for it in items]
        if k in LIST_FIELDS or not (k in FIXED_FIELDS or isinstance(vals[0], torch.Tensor)):
            out[k] = vals
        elif k == "frame":
            out[k] = torch.as_tensor(vals, dtype=torch.int64)
        else:
            shapes = {tuple(v.shape) for v in vals}
            if len(shapes) > 1:
                raise ValueError(f"collate: field {k!r} has different shapes in one batch {sorted(shapes)} "
                                 f"(sequences rendered at different resolutions); batch them separately")
            out[k] = torch.stack(vals)
    return out

