"""Multi-layer EXR frames (RGB + label passes) through the OpenEXR python package."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

# channel name -> (key in the label dict, component or None, dtype written)
_LAYOUT = [
    ("R", "rgb", 0, np.float16), ("G", "rgb", 1, np.float16), ("B", "rgb", 2, np.float16),
    ("depth.Z", "depth", None, np.float32),
    ("normal.X", "normal", 0, np.float16), ("normal.Y", "normal", 1, np.float16), ("normal.Z", "normal", 2, np.float16),
    ("segmentation", "segmentation", None, np.uint32),
    ("contact.object", "contact_object", None, np.float16),
    ("contact.body", "contact_body", None, np.float16),
]
CHANNELS = [c[0] for c in _LAYOUT]


def write_frame_exr(path, rgb: np.ndarray, labels: dict[str, np.ndarray]) -> None:
    """rgb (H, W, 3) linear float; labels as returned by Renderer.labels()."""
    data = {"rgb": rgb, **labels}
    channels = {}
    for name, key, comp, dtype in _LAYOUT:
        a = np.asarray(data[key])
        a = a[..., comp] if comp is not None else a
        channels[name] = np.ascontiguousarray(a.astype(dtype))
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))


def read_exr(path) -> dict[str, np.ndarray]:
    """All channels of an EXR file, by full channel name, as (H, W) arrays."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such EXR file")
    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {k: np.array(v.pixels) for k, v in f.channels().items()}


def read_frame_exr(path) -> dict[str, np.ndarray]:
    """A frame written by write_frame_exr, regrouped: rgb (H, W, 3) float32, depth (H, W) float32,
    normal (H, W, 3) float32, segmentation (H, W) int32, contact_object / contact_body (H, W) float32."""
    ch = read_exr(path)
    missing = [c for c in CHANNELS if c not in ch]
    if missing:
        raise ValueError(f"{path}: missing EXR channels {missing} (has {sorted(ch)})")
    f32 = lambda a: a.astype(np.float32)  # noqa: E731
    return {
        "rgb": np.stack([f32(ch["R"]), f32(ch["G"]), f32(ch["B"])], -1),
        "depth": f32(ch["depth.Z"]),
        "normal": np.stack([f32(ch["normal.X"]), f32(ch["normal.Y"]), f32(ch["normal.Z"])], -1),
        "segmentation": ch["segmentation"].astype(np.int32),
        "contact_object": f32(ch["contact.object"]),
        "contact_body": f32(ch["contact.body"]),
    }
