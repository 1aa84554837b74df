"""Contact-map view: a turntable of the object alone, coloured by its per-vertex contact probability."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from render.camera import intrinsics_from_fov, look_at
from scenes.scene import AnimatedScene, Camera, Light, MeshTrack


def contact_colors(p: np.ndarray, cmap: str = "inferno") -> np.ndarray:
    """(V,) contact probability in [0, 1] -> (V, 3) linear RGB from a matplotlib colormap."""
    from matplotlib import colormaps

    srgb = colormaps[cmap](np.clip(np.asarray(p, np.float64), 0, 1))[:, :3]
    return np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4).astype(np.float32)


def grasp_frame(m: MeshTrack, num_frames: int) -> int:
    """The frame with the most contact (the last one for a static label)."""
    lab = m.labels["contact"]
    return int(np.argmax(lab.sum(1))) if lab.ndim == 2 else num_frames - 1


def render_contact_view(scene: AnimatedScene, out_dir, views: int = 16, resolution=(160, 160), spp: int = 16,
                        variant: Optional[str] = None, elevation_deg: float = 35.0) -> bool:
    """Write out_dir/<view:04d>.png for the first 'object' mesh with a 'contact' label.
    Returns False (writing nothing) if there is none."""
    from PIL import Image

    from render.mitsuba_renderer import Renderer
    from render.sequence import to_srgb8

    obj = next((m for m in scene.meshes if m.segment == "object" and "contact" in m.labels), None)
    if obj is None:
        return False
    t = grasp_frame(obj, scene.num_frames)
    V = np.asarray(obj.vertices[t] if obj.deforming else obj.vertices, np.float32)
    center = (V.min(0) + V.max(0)) / 2
    V = V - center
    radius = float(np.linalg.norm(V, axis=1).max())
    W, H = resolution
    K = intrinsics_from_fov(W, H, 40.0)
    dist = radius / np.sin(np.radians(20.0)) * 1.1
    el = np.radians(elevation_deg)
    w2c = np.stack([look_at(dist * np.array([np.cos(a) * np.cos(el), np.sin(a) * np.cos(el), np.sin(el)]), (0, 0, 0))
                    for a in np.linspace(0, 2 * np.pi, views, endpoint=False)])
    track = MeshTrack("object", np.asarray(obj.faces), V, segment="object",
                      labels={"contact": np.asarray(obj.label("contact", t), np.float32)})
    key = np.linalg.inv(look_at((2 * dist, -2 * dist, 3 * dist), (0, 0, 0))) @ np.diag([1.0, -1.0, -1.0, 1.0])
    s = AnimatedScene(fps=scene.fps, num_frames=views, meshes=[track],
                      cameras=[Camera("orbit", W, H, K, w2c)],
                      lights=[Light("env", intensity=0.8), Light("area", intensity=6.0, to_world=key, size=2 * dist)])
    r = Renderer(s, resolution=resolution, spp=spp, variant=variant, add_ground=False,
                 vertex_colors={"object": contact_colors(track.labels["contact"])})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for i in range(views):
        r.set_frame(i)
        Image.fromarray(to_srgb8(r.rgb("orbit"))).save(out / f"{i:04d}.png")
    return True
