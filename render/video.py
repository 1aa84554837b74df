"""H.264 MP4 videos from rendered PNG frames (PyAV): per camera, the user-study
side-by-side (first person left, third person right), labelled comparison grids and
the contact-map turntable."""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Optional, Sequence

import numpy as np


def _even(img: np.ndarray) -> np.ndarray:
    """yuv420p needs even sizes: pad by one row/column of edge pixels if needed."""
    H, W = img.shape[:2]
    return np.pad(img, ((0, H % 2), (0, W % 2), (0, 0)), mode="edge") if (H % 2 or W % 2) else img


def write_video(frames: Iterable[np.ndarray], path, fps: float = 30.0, crf: int = 20) -> int:
    """Encode (H, W, 3) uint8 frames to an H.264 MP4; returns the number of frames written."""
    import av
    from fractions import Fraction

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    with av.open(str(path), mode="w") as container:
        stream = None
        for img in frames:
            img = _even(np.ascontiguousarray(img[..., :3], dtype=np.uint8))
            if stream is None:
                stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001))
                stream.width, stream.height = img.shape[1], img.shape[0]
                stream.pix_fmt = "yuv420p"
                stream.options = {"crf": str(crf), "preset": "veryfast"}
            elif img.shape[:2] != (stream.height, stream.width):
                raise ValueError(f"{path}: frame {n} is {img.shape[1]}x{img.shape[0]}, "
                                 f"expected {stream.width}x{stream.height}")
            for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                container.mux(packet)
            n += 1
        if stream is None:
            raise ValueError(f"{path}: no frames to encode")
        for packet in stream.encode():
            container.mux(packet)
    return n


def count_frames(path) -> int:
    """Number of decoded video frames in a file."""
    import av

    with av.open(str(path)) as c:
        return sum(1 for _ in c.decode(video=0))


def read_png(path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def frame_paths(folder) -> list[Path]:
    return sorted(Path(folder).glob("*.png"))


def label(img: np.ndarray, text: str) -> np.ndarray:
    """Draw `text` on a dark band in the top-left corner."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    d = ImageDraw.Draw(im)
    box = d.textbbox((4, 3), text)
    d.rectangle((box[0] - 3, box[1] - 2, box[2] + 3, box[3] + 2), fill=(0, 0, 0))
    d.text((4, 3), text, fill=(255, 255, 255))
    return np.asarray(im)


def side_by_side(left: np.ndarray, right: np.ndarray, gap: int = 4) -> np.ndarray:
    H = max(left.shape[0], right.shape[0])
    pad = lambda a: np.pad(a, ((0, H - a.shape[0]), (0, 0), (0, 0)))  # noqa: E731
    return np.concatenate([pad(left), np.full((H, gap, 3), 255, np.uint8), pad(right)], 1)


def tile(images: Sequence[np.ndarray], cols: int, gap: int = 4) -> np.ndarray:
    """Grid of equally sized images, row-major, white gaps; missing cells stay white."""
    H, W = images[0].shape[:2]
    rows = (len(images) + cols - 1) // cols
    out = np.full((rows * H + (rows - 1) * gap, cols * W + (cols - 1) * gap, 3), 255, np.uint8)
    for i, im in enumerate(images):
        r, c = divmod(i, cols)
        out[r * (H + gap):r * (H + gap) + H, c * (W + gap):c * (W + gap) + W] = im
    return out


def sequence_videos(seq_dir, fps: Optional[float] = None, out_dir=None) -> dict[str, Path]:
    """Videos of one rendered sequence into <seq_dir>/videos: <camera>.mp4 per camera,
    user_study.mp4 (first | third) when both exist, contact.mp4 from the contact turntable."""
    import json

    seq = Path(seq_dir)
    if fps is None:
        ann = seq / "annotations.json"
        fps = float(json.loads(ann.read_text()).get("fps", 30.0)) if ann.is_file() else 30.0
    out = Path(out_dir) if out_dir else seq / "videos"
    made: dict[str, Path] = {}
    cams = sorted(p.name for p in (seq / "rgb").iterdir() if p.is_dir()) if (seq / "rgb").is_dir() else []
    if not cams:
        raise FileNotFoundError(f"{seq}: no rendered frames in rgb/<camera>/ (run `synth render` first)")
    for c in cams:
        write_video((read_png(p) for p in frame_paths(seq / "rgb" / c)), out / f"{c}.mp4", fps)
        made[c] = out / f"{c}.mp4"
    if "first" in cams and "third" in cams:
        first, third = frame_paths(seq / "rgb" / "first"), frame_paths(seq / "rgb" / "third")
        n = min(len(first), len(third))
        frames = (side_by_side(label(read_png(a), "first person"), label(read_png(b), "third person"))
                  for a, b in zip(first[:n], third[:n]))
        write_video(frames, out / "user_study.mp4", fps)
        made["user_study"] = out / "user_study.mp4"
    contact = frame_paths(seq / "contact")
    if contact:
        write_video((label(read_png(p), "object contact") for p in contact), out / "contact.mp4", 12.0)
        made["contact"] = out / "contact.mp4"
    return made


def grid_video(seq_dirs: Sequence[Path], out_path, camera: str = "third", labels: Optional[Sequence[str]] = None,
               cols: Optional[int] = None, fps: float = 30.0) -> int:
    """Several sequences side by side in a labelled grid; shorter ones hold their last frame.
    Returns the number of frames written."""
    seq_dirs = [Path(s) for s in seq_dirs]
    lists = [frame_paths(s / "rgb" / camera) for s in seq_dirs]
    for s, fl in zip(seq_dirs, lists):
        if not fl:
            raise FileNotFoundError(f"{s}: no frames in rgb/{camera}/")
    labels = list(labels) if labels else [s.name for s in seq_dirs]
    cols = cols or int(np.ceil(np.sqrt(len(seq_dirs))))
    n = max(len(fl) for fl in lists)
    frames = (tile([label(read_png(fl[min(i, len(fl) - 1)]), lab) for fl, lab in zip(lists, labels)], cols)
              for i in range(n))
    return write_video(frames, out_path, fps)
