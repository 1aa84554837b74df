"""Mitsuba 3 renderer for scenes.scene.AnimatedScene: RGB frames and exact label passes.

The Mitsuba scene is built once per sequence (meshes are `mi.Mesh` objects filled
through `mi.traverse`); each frame only rewrites vertex buffers and sensor poses
through the same parameter table, then `params.update()` rebuilds the BVH.

Label passes do not go through the integrator: rays through pixel centres are cast
with `scene.ray_intersect` (equivalent to 1 spp with a box filter, and exact), and
depth, normals, segment ids and barycentric-interpolated per-vertex labels are read
from the hit (shape, triangle, position). They never go through the denoiser.

RGB frames can be denoised (`denoise=True`): the path tracer's colour, a second pass of Mitsuba's
`aov` integrator (first-hit albedo and shading normal, same sampler, seed and sample count, so
the same sample positions) and Intel Open Image Denoise's RT filter over the three (render.denoise).
Denoised renders use a box pixel filter instead of the Gaussian: OIDN removes uncorrelated
per-pixel noise best, and splatting each sample over the Gaussian's 5x5 footprint was half of
the render's cost at 640x480 (docs/benchmarks/render.md).
"""
from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from render.camera import PINHOLE, camera_rays, mitsuba_sensor_params, mitsuba_to_world, pixel_rays, scale_intrinsics
from render.materials import EXTRA_LIGHT_KINDS, mitsuba_light
from scenes.scene import SEGMENT_IDS, AnimatedScene, Camera, Light, Material, MeshTrack

log = logging.getLogger(__name__)

PREFERRED_VARIANT = "llvm_ad_rgb"
# Russian roulette from the third path vertex on (Mitsuba's default 5 never acts at max_depth 4): unbiased,
# 14% less path tracing in a closed room (varied look) at the same PSNR / SSIM after the denoiser
# (docs/benchmarks/render.md)
RR_DEPTH = 3
FALLBACK_VARIANT = "scalar_rgb"
_VARIANT: Optional[str] = None

# A JIT kernel with min/max and a tiny render: LLVM 15 (Debian's default libLLVM)
# aborts the whole process on drjit's fminimum ("Cannot select"), so probe in a child.
_PROBE = """
import mitsuba as mi, drjit as dr
mi.set_variant({variant!r})
x = dr.minimum(mi.Float([1.0, 2.0]), 1.5); dr.eval(x)
s = mi.load_dict({{'type': 'scene', 'integrator': {{'type': 'path'}}, 'shape': {{'type': 'sphere'}},
    'env': {{'type': 'constant'}},
    'sensor': {{'type': 'perspective', 'film': {{'type': 'hdrfilm', 'width': 4, 'height': 4}}}}}})
img = mi.render(s, spp=1)
print('OK', img.shape)
"""

# Linear-RGB albedos used when a mesh keeps the default Material().
SEGMENT_COLORS: dict[str, tuple[float, float, float]] = {
    "ground": (0.32, 0.32, 0.33),
    "support": (0.42, 0.23, 0.10),  # wood
    "object": (0.12, 0.32, 0.62),
    "body": (0.58, 0.36, 0.25),  # skin
    "left_hand": (0.58, 0.36, 0.25),
    "right_hand": (0.58, 0.36, 0.25),
    "distractor": (0.5, 0.5, 0.5),
}
BODY_SEGMENTS = ("body", "left_hand", "right_hand")


def select_variant(preferred: Optional[str] = None) -> str:
    """Set and return the Mitsuba variant: `llvm_ad_rgb` if its JIT works here, else
    `scalar_rgb` with a warning. `$SYNTH_MITSUBA_VARIANT` forces one (no probe)."""
    global _VARIANT
    import mitsuba as mi

    forced = preferred or os.environ.get("SYNTH_MITSUBA_VARIANT")
    if forced:
        mi.set_variant(forced)
        _VARIANT = forced
        return forced
    if _VARIANT is None:
        ok, why = _probe(PREFERRED_VARIANT)
        if ok:
            _VARIANT = PREFERRED_VARIANT
        else:
            warnings.warn(
                f"Mitsuba variant {PREFERRED_VARIANT} is unusable here ({why}); falling back to the much slower "
                f"{FALLBACK_VARIANT}. Install libLLVM >= 16 (Debian: apt-get install libllvm19) to fix.",
                RuntimeWarning, stacklevel=2)
            _VARIANT = FALLBACK_VARIANT
        os.environ["SYNTH_MITSUBA_VARIANT"] = _VARIANT  # child processes skip the probe
    mi.set_variant(_VARIANT)
    return _VARIANT


def _probe(variant: str) -> tuple[bool, str]:
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE.format(variant=variant)], capture_output=True,
                           text=True, timeout=300)
    except subprocess.TimeoutExpired:
        return False, "probe timed out"
    if r.returncode == 0 and "OK" in r.stdout:
        return True, ""
    lines = [ln for ln in (r.stderr or r.stdout).strip().splitlines() if ln.strip()]
    err = next((ln for ln in lines if "ERROR" in ln), lines[-1] if lines else f"exit code {r.returncode}")
    return False, err.strip()


@dataclass
class _Track:
    """A scene mesh as held by the renderer."""
    key: str  # Mitsuba id, also the parameter prefix
    mesh: MeshTrack
    tri_segment: np.ndarray  # (F,) segment id per triangle (majority of its vertices)
    animated: bool  # vertices change over time


def triangle_segments(mesh: MeshTrack) -> np.ndarray:
    """(F,) int32 segment id per triangle: the majority of its vertices' ids, the mesh's
    own segment on a three-way tie."""
    default = SEGMENT_IDS[mesh.segment]
    F = np.asarray(mesh.faces)
    if mesh.vertex_segments is None:
        return np.full(len(F), default, dtype=np.int32)
    s = np.asarray(mesh.vertex_segments, dtype=np.int32)[F]  # (F, 3)
    out = np.full(len(F), default, dtype=np.int32)
    out = np.where(s[:, 1] == s[:, 2], s[:, 1], out)
    out = np.where(s[:, 0] == s[:, 2], s[:, 0], out)
    out = np.where(s[:, 0] == s[:, 1], s[:, 0], out)
    return out


def ground_track(center_xy=(0.0, 0.0), half_size: float = 15.0) -> MeshTrack:
    """A square ground plane at z = 0 (two triangles, normal +z)."""
    cx, cy = center_xy
    h = half_size
    V = np.array([[cx - h, cy - h, 0], [cx + h, cy - h, 0], [cx + h, cy + h, 0], [cx - h, cy + h, 0]], np.float32)
    return MeshTrack(name="ground", faces=np.array([[0, 1, 2], [0, 2, 3]], np.int32), vertices=V, segment="ground")


class Renderer:
    """Renders one AnimatedScene: `set_frame(t)`, then `rgb(camera)` and `labels(camera)`.

    resolution: (W, H) of every rendered camera; each camera's K is rescaled from its
    own (width, height). vertex_colors: mesh name -> (V, 3) linear RGB overriding that
    mesh's material (used for contact-map views). hide_head: camera name -> radius (m), for an
    egocentric camera that sits inside a body: body triangles with a vertex closer than the radius
    to the camera centre are dropped (made degenerate), and so are the body triangles facing away
    from it, so it does not see the inside of the head, neck or chest. Default none: the cut leaves
    holes through which such a camera sees fragments of the far side of the body (torn sheets of
    shoulder and arm), so scenes put head-worn cameras in front of the face instead
    (scenes.cameras.first_person_camera). Labels of that camera follow the same geometry.
    """

    def __init__(self, scene: AnimatedScene, resolution: tuple[int, int] = (320, 240), spp: int = 16,
                 seed: int = 0, cameras: Optional[Sequence[str]] = None, max_depth: int = 4,
                 variant: Optional[str] = None, vertex_colors: Optional[dict[str, np.ndarray]] = None,
                 add_ground: bool = True, sampler: Optional[str] = None,
                 hide_head: Optional[dict[str, float]] = None, denoise: bool = False,
                 denoise_quality: Optional[str] = None):
        self.variant = select_variant(variant)
        import mitsuba as mi

        self.mi = mi
        import drjit as dr
        self.scalar = self.variant.startswith("scalar")
        self._Float = dr.scalar.ArrayXf if self.scalar else mi.Float
        self._UInt = dr.scalar.ArrayXu if self.scalar else mi.UInt32
        scene.validate()
        self.scene = scene
        self.width, self.height = int(resolution[0]), int(resolution[1])
        self.spp = int(spp)
        self.seed = int(seed)
        # low-discrepancy samples are much cleaner at 16 spp; ldsampler needs a power-of-4 count (it
        # renders 1 spp as 4)
        self.sampler = sampler or ("ldsampler" if self.spp in (4, 16, 64, 256, 1024) else "multijitter")
        names = list(cameras) if cameras else [c.name for c in scene.cameras]
        if not names:
            raise ValueError("scene has no cameras to render")
        self.cameras: list[Camera] = [scene.camera(n) for n in names]
        self.K = {c.name: scale_intrinsics(c.K, (c.width, c.height), (self.width, self.height)) for c in self.cameras}
        self.lens = {c.name: c.lens or PINHOLE for c in self.cameras}  # render.camera.Lens per camera
        self.vertex_colors = vertex_colors or {}
        self.frame = -1
        self._cam_rays: dict = {}
        self.hide_head = dict(hide_head or {})
        self._hidden_for: Optional[str] = None  # camera whose head culling is currently applied
        self.max_depth = int(max_depth)
        self._seams: dict = {}  # mesh key -> render.materials.SeamSplit (meshes with per-corner uvs)
        self._denoiser = None
        if denoise:
            from render.denoise import DEFAULT_QUALITY, get_denoiser

            self.denoise_quality = denoise_quality or DEFAULT_QUALITY
            self._denoiser = get_denoiser(self.denoise_quality)  # None (one warning) if OIDN is unusable
        self._aov_integrator = None
        self.rfilter = "box" if self._denoiser is not None else "gaussian"
        self.denoise_s = 0.0  # seconds spent in the denoiser (rgb() calls)
        self.aov_s = 0.0  # seconds spent in the AOV passes

        meshes = list(scene.meshes)
        if add_ground and not any(m.segment == "ground" for m in meshes):
            meshes.append(ground_track(self._scene_center()[:2]))
        self.tracks: list[_Track] = []
        d: dict = {"type": "scene", "integrator": {"type": "path", "max_depth": int(max_depth), "rr_depth": RR_DEPTH}}
        for i, m in enumerate(meshes):
            key = f"mesh{i}_{_safe(m.name)}"
            d[key] = self._make_mesh(key, m)
            animated = m.deforming or (m.transforms is not None and not np.allclose(m.transforms, m.transforms[:1]))
            self.tracks.append(_Track(key, m, triangle_segments(m), animated))
        # lights instantiated here, in order: the loader builds nested ones in any order, and the emitters'
        # order decides which light a sample picks (the same seed would give different noise)
        d.update({k: mi.load_dict(v) for k, v in self._lights().items()})
        self.sensor_keys = []
        for j, c in enumerate(self.cameras):
            key = f"sensor{j}_{_safe(c.name)}"
            d[key] = self._sensor(c)
            self.sensor_keys.append(key)
        self.mi_scene = mi.load_dict(d)
        self.params = mi.traverse(self.mi_scene)
        # Shape pointer -> our track index, for the label passes (emitter shapes map to -1).
        by_id = {t.key: k for k, t in enumerate(self.tracks)}
        self._shapes = [(s, by_id.get(s.id(), -1)) for s in self.mi_scene.shapes()]
        self._sensors = {c.name: self.mi_scene.sensors()[j] for j, c in enumerate(self.cameras)}
        for key in self.sensor_keys:  # must exist or frame updates would silently do nothing
            if f"{key}.to_world" not in self.params:
                raise RuntimeError(f"Mitsuba sensor {key} exposes no to_world parameter")
        self.set_frame(0)

    # -- construction -------------------------------------------------------------------------------
    def _scene_center(self) -> np.ndarray:
        pts = [m.world_vertices(0) for m in self.scene.meshes if m.segment != "ground"]
        if not pts:
            return np.zeros(3)
        P = np.concatenate(pts)
        return (P.min(0) + P.max(0)) / 2.0

    def _fbuf(self, a: np.ndarray):
        return self._Float(np.ascontiguousarray(a, dtype=np.float32).ravel())

    def _ubuf(self, a: np.ndarray):
        return self._UInt(np.ascontiguousarray(a, dtype=np.uint32).ravel())

    def _make_mesh(self, key: str, m: MeshTrack):
        mi = self.mi
        V, F = m.num_vertices(), len(m.faces)
        if m.material.texture and not os.path.isfile(m.material.texture):
            raise FileNotFoundError(f"mesh {m.name}: texture file {m.material.texture} does not exist")
        smooth = F > 200  # boxes and planes keep flat face normals
        split = None
        if m.material.texture and m.uvs is None and m.corner_uvs is not None:  # an atlas with seams
            from render.materials import SeamSplit

            split = self._seams[key] = SeamSplit(m, smooth)
        textured = bool(m.material.texture) and (m.uvs is not None or split is not None)
        mesh = mi.Mesh(key, V if split is None else split.num_vertices, F, has_vertex_normals=smooth,
                       has_vertex_texcoords=textured)
        p = mi.traverse(mesh)
        for name, buf in self._geometry(key, m.world_vertices(0), m.faces).items():
            p[name] = buf
        if textured:
            uv = np.asarray(m.uvs if split is None else split.uvs, dtype=np.float32).copy()
            uv[:, 1] = 1.0 - uv[:, 1]  # Mitsuba bitmaps have v = 0 at the top row
            p["vertex_texcoords"] = self._fbuf(uv)
        p.update()
        if m.name in self.vertex_colors:
            col = np.asarray(self.vertex_colors[m.name], dtype=np.float32)
            if col.shape != (V, 3):
                raise ValueError(f"vertex_colors[{m.name!r}] has shape {col.shape}, expected {(V, 3)}")
            mesh.add_attribute("vertex_color", 3, self._fbuf(col))
        mesh.set_bsdf(mi.load_dict(self._bsdf(m, textured)))
        return mesh

    def _geometry(self, key: str, V: Optional[np.ndarray] = None, F: Optional[np.ndarray] = None) -> dict:
        """Mitsuba buffers of a mesh's vertex positions V (and faces F), by parameter name: as they are,
        or through the mesh's SeamSplit (split vertices, plus the unsplit mesh's normals)."""
        s = self._seams.get(key)
        out = {}
        if V is not None:
            out["vertex_positions"] = self._fbuf(V if s is None else s.positions(V))
            n = None if s is None else s.normals(V, self._fbuf, self._ubuf)
            if n is not None:
                out["vertex_normals"] = self._fbuf(n)
        if F is not None:
            out["faces"] = self._ubuf(F if s is None else s.faces_of(F))
        return out

    def _bsdf(self, m: MeshTrack, textured: bool) -> dict:
        mat = m.material
        if m.name in self.vertex_colors:
            base = {"type": "mesh_attribute", "name": "vertex_color"}
        elif textured:
            base = {"type": "bitmap", "filename": str(mat.texture)}
        else:
            color = mat.color if mat != Material() else SEGMENT_COLORS.get(m.segment, mat.color)
            base = {"type": "rgb", "value": [float(c) for c in color]}
        if mat.bsdf is not None and m.name not in self.vertex_colors:  # an appearance style's material
            from render.materials import mitsuba_bsdf

            return mitsuba_bsdf(mat, base)
        if m.segment == "ground":
            return {"type": "diffuse", "reflectance": base}
        spec = 0.35 if m.segment in BODY_SEGMENTS else 0.5
        return {"type": "principled", "base_color": base, "roughness": float(mat.roughness), "specular": spec}

    def _lights(self) -> dict:
        mi = self.mi
        lights = list(self.scene.lights) or default_lights(self._scene_center())
        out: dict = {}
        for i, L in enumerate(lights):
            rgb = {"type": "rgb", "value": [float(L.intensity * c) for c in L.color]}
            if L.kind == "env":
                out[f"light{i}"] = {"type": "constant", "radiance": rgb}
            elif L.kind == "area":
                if L.to_world is None:
                    raise ValueError(f"area light {i} has no to_world")
                # scene: unit square facing -z; Mitsuba rectangle: [-1, 1]^2 facing +z
                M = np.asarray(L.to_world, np.float64) @ np.diag([L.size / 2, -L.size / 2, -1.0, 1.0])
                out[f"light{i}"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f(M.tolist()),
                                    "emitter": {"type": "area", "radiance": rgb}}
            elif L.kind == "sun":
                M = np.eye(4) if L.to_world is None else np.asarray(L.to_world, np.float64)
                direction = -M[:3, 2]
                out[f"light{i}"] = {"type": "directional", "direction": direction.tolist(), "irradiance": rgb}
            elif L.kind in EXTRA_LIGHT_KINDS:
                out[f"light{i}"] = mitsuba_light(L)
            else:
                raise ValueError(f"light {i}: unknown kind {L.kind!r} (expected area, env, sun, sunsky or portal)")
        return out

    def _sensor(self, c: Camera) -> dict:
        mi = self.mi
        if self.lens[c.name].fisheye:  # render.fisheye: a Python sensor, rays as camera_rays gives them
            from render.fisheye import register, sensor_params

            register()
            lens = {**sensor_params(self.K[c.name], self.lens[c.name]), "far_clip": float(c.far)}
        else:
            lens = {"type": "perspective", **mitsuba_sensor_params(self.K[c.name], self.width, self.height),
                    "near_clip": float(c.near), "far_clip": float(c.far)}
        return {
            **lens,
            "to_world": mi.ScalarTransform4f(mitsuba_to_world(c.world_to_cam[0]).tolist()),
            "sampler": {"type": self.sampler, "sample_count": self.spp},
            "film": {"type": "hdrfilm", "width": self.width, "height": self.height, "pixel_format": "rgb",
                     "rfilter": {"type": self.rfilter}},
        }

    # -- per frame ------------------------------------------------------------------------------------
    def set_frame(self, t: int) -> None:
        """Move animated meshes and cameras to frame t (one params.update(), no reload)."""
        mi = self.mi
        if not 0 <= t < self.scene.num_frames:
            raise IndexError(f"frame {t} outside [0, {self.scene.num_frames})")
        if t == self.frame:
            return
        restore = self._hidden_for is not None
        for tr in self.tracks:
            if restore and tr.mesh.segment in BODY_SEGMENTS:
                self.params[f"{tr.key}.faces"] = self._geometry(tr.key, F=tr.mesh.faces)["faces"]
            if tr.animated or self.frame < 0:
                V = np.ascontiguousarray(tr.mesh.world_vertices(t), dtype=np.float32)
                for name, buf in self._geometry(tr.key, V).items():
                    self.params[f"{tr.key}.{name}"] = buf
        for key, c in zip(self.sensor_keys, self.cameras):
            self.params[f"{key}.to_world"] = mi.ScalarTransform4f(mitsuba_to_world(c.world_to_cam[t]).tolist())
        self.params.update()
        self.frame = t
        self._hidden_for = None

    def _prepare(self, camera: str) -> None:
        """Apply (or undo) the head culling that `camera` needs; one params.update() on a change."""
        want = camera if camera in self.hide_head else None
        if want == self._hidden_for:
            return
        eye = np.linalg.inv(self.world_to_cam(camera))[:3, 3] if want else None
        for tr in self.tracks:
            if tr.mesh.segment not in BODY_SEGMENTS:
                continue
            F = np.asarray(tr.mesh.faces)
            if want:
                V = tr.mesh.world_vertices(self.frame)
                near = np.linalg.norm(V - eye, axis=1) < self.hide_head[want]
                # and every triangle facing away from the camera: from inside the head (a camera at the
                # eyes looking steeply down) the rays otherwise meet the unlit inside of the neck and
                # chest; from outside a closed mesh back faces are hidden anyway
                v0, v1, v2 = (V[F[:, k]] for k in range(3))
                back = np.einsum("fi,fi->f", np.cross(v1 - v0, v2 - v0), (v0 + v1 + v2) / 3.0 - eye) > 0
                F = np.where((near[F].any(1) | back)[:, None], 0, F)  # degenerate triangles are never hit
            # Mitsuba rebuilds a mesh's BVH only when its vertex_positions change
            for name, buf in self._geometry(tr.key, tr.mesh.world_vertices(self.frame), F).items():
                self.params[f"{tr.key}.{name}"] = buf
        self.params.update()
        self._hidden_for = want

    @property
    def denoise(self) -> bool:
        """Whether rgb() denoises (False when it was not asked for, or OIDN is unusable here)."""
        return self._denoiser is not None

    def _seed(self, seed: Optional[int] = None):
        import drjit as dr
        s = self.seed + self.frame if seed is None else int(seed)
        return dr.opaque(self.mi.UInt32, s) if self.variant.startswith("llvm") else s

    def rgb(self, camera: str, spp: Optional[int] = None, seed: Optional[int] = None) -> np.ndarray:
        """(H, W, 3) float32 linear RGB of the current frame, denoised when self.denoise;
        seed (default self.seed + frame) picks the sample pattern."""
        if self.denoise:
            return self.denoised(self.rgb_aovs(camera, spp, seed))
        self._prepare(camera)
        img = self.mi.render(self.mi_scene, sensor=self._sensors[camera], spp=spp or self.spp, seed=self._seed(seed))
        return np.array(img, dtype=np.float32)[..., :3]

    def denoised(self, aov: dict[str, np.ndarray]) -> np.ndarray:
        """The denoiser over rgb_aovs()' output: (H, W, 3) float32; its raw colour when there is no
        denoiser (any more). Touches no Mitsuba state, so another thread may run it while this one
        renders the next frame (render.sequence does)."""
        dn = self._denoiser
        if dn is None:
            return aov["color"]
        t0 = time.perf_counter()
        try:
            out = dn(aov["color"], aov["albedo"], aov["normal"])
        except Exception as exc:  # a broken OIDN: plain frames from here on
            from render.denoise import disable

            disable(f"OIDN failed: {type(exc).__name__}: {exc}")
            self._denoiser = None
            return aov["color"]
        finally:
            self.denoise_s += time.perf_counter() - t0
        return np.asarray(out, dtype=np.float32)

    def rgb_aovs(self, camera: str, spp: Optional[int] = None, seed: Optional[int] = None) -> dict[str, np.ndarray]:
        """The raw (noisy) colour and the denoiser's guides: color (H, W, 3) linear RGB (the path
        tracer's image); albedo (H, W, 3) first-hit diffuse reflectance and normal (H, W, 3) first-hit
        world shading normal (0 where no surface), from Mitsuba's `aov` integrator with the same
        sampler, seed and sample count, averaged over each pixel's samples by the film's filter."""
        mi = self.mi
        self._prepare(camera)
        spp = spp or self.spp
        color = mi.render(self.mi_scene, sensor=self._sensors[camera], spp=spp, seed=self._seed(seed))
        color = np.array(color, dtype=np.float32)[..., :3]
        t0 = time.perf_counter()
        if self._aov_integrator is None:
            # guides only (no nested integrator): a primary ray per sample; nesting the path tracer
            # in it traced the same colour at 1.7x the cost of the two separate passes
            self._aov_integrator = mi.load_dict({"type": "aov", "aovs": "albedo:albedo,nn:sh_normal"})
        aov = np.array(mi.render(self.mi_scene, sensor=self._sensors[camera], integrator=self._aov_integrator,
                                 spp=spp, seed=self._seed(seed)), dtype=np.float32)
        self.aov_s += time.perf_counter() - t0
        return {"color": color, "albedo": aov[..., 0:3], "normal": aov[..., 3:6]}

    def world_to_cam(self, camera: str) -> np.ndarray:
        return np.asarray(self.scene.camera(camera).world_to_cam[self.frame], np.float64)

    def labels(self, camera: str) -> dict[str, np.ndarray]:
        """Exact label passes of the current frame, one ray per pixel centre.

        Returns depth (H, W) float32 planar depth along the optical axis, for every lens model
        (0 = no hit, or a fisheye pixel outside the image circle),
        normal (H, W, 3) float32 world shading normal (0 = no hit), segmentation (H, W)
        int32 SEGMENT_IDS, instance (H, W) int32 (index into self.tracks, -1 = none),
        contact_object / contact_body (H, W) float32 per-vertex 'contact' labels
        interpolated with barycentrics (0 elsewhere).
        """
        import drjit as dr
        mi = self.mi
        self._prepare(camera)
        W, H = self.width, self.height
        if camera not in self._cam_rays:
            self._cam_rays[camera] = camera_rays(self.K[camera], W, H, self.lens[camera])
        o, d, cos = pixel_rays(self.K[camera], self.world_to_cam(camera), W, H, self._cam_rays[camera])
        N = W * H
        dist, track, prim, normal = self._cast(o, d)
        track = np.where(cos > 0, track, -1)  # a fisheye's pixels outside its image circle have no ray
        seg = np.zeros(N, np.int32)
        c_obj = np.zeros(N, np.float32)
        c_body = np.zeros(N, np.float32)
        for k, tr in enumerate(self.tracks):
            sel = np.nonzero(track == k)[0]
            if sel.size == 0:
                continue
            tri = prim[sel]
            seg[sel] = tr.tri_segment[tri]
            lab = tr.mesh.label("contact", self.frame)
            if lab is None:
                continue
            p = o + d[sel] * dist[sel, None]
            bary = _barycentric(p, tr.mesh.world_vertices(self.frame), np.asarray(tr.mesh.faces)[tri])
            val = (np.asarray(lab, np.float32)[np.asarray(tr.mesh.faces)[tri]] * bary).sum(1)
            if tr.mesh.segment == "object":
                c_obj[sel] = val
            elif tr.mesh.segment in BODY_SEGMENTS:
                c_body[sel] = val
        valid = track >= 0
        depth = np.where(valid, dist * cos, 0.0).astype(np.float32)
        return {
            "depth": depth.reshape(H, W),
            "normal": np.where(valid[:, None], normal, 0.0).reshape(H, W, 3).astype(np.float32),
            "segmentation": seg.reshape(H, W),
            "instance": track.astype(np.int32).reshape(H, W),
            "contact_object": c_obj.reshape(H, W),
            "contact_body": c_body.reshape(H, W),
        }

    def _cast(self, o: np.ndarray, d: np.ndarray):
        """Closest hit on our meshes along rays o + s d (d: (N, 3) unit), passing through
        emitter shapes. Returns distance (N,), track index (N,) (-1 none), triangle (N,),
        world shading normal (N, 3)."""
        mi = self.mi
        N = len(d)
        dist = np.zeros(N)
        track = np.full(N, -1, np.int64)
        prim = np.zeros(N, np.int64)
        normal = np.zeros((N, 3), np.float32)
        if self.scalar:  # slow fallback: one Python call per ray
            lookup = {id(s): k for s, k in self._shapes}
            for n in range(N):
                ray = mi.Ray3f(mi.Point3f(*o), mi.Vector3f(*d[n]))
                acc = 0.0
                for _ in range(4):
                    si = self.mi_scene.ray_intersect(ray)
                    if not si.is_valid():
                        break
                    k = next((kk for s, kk in self._shapes if s == si.shape), -1)
                    acc += si.t
                    if k >= 0:
                        dist[n], track[n], prim[n] = acc, k, si.prim_index
                        normal[n] = np.array(si.sh_frame.n)
                        break
                    ray = si.spawn_ray(ray.d)
            return dist, track, prim, normal
        ray = mi.Ray3f(mi.Point3f(*[np.full(N, o[k], np.float32) for k in range(3)]),
                       mi.Vector3f(*[np.ascontiguousarray(d[:, k], np.float32) for k in range(3)]))
        import drjit as dr
        pending = np.ones(N, bool)
        for _ in range(4):  # pass through emitter shapes (area lights) a few times
            si = self.mi_scene.ray_intersect(ray)
            idx = dr.full(mi.Int32, -2, N)  # -2: miss, -1: a shape we do not track (emitter)
            valid = si.is_valid()
            for shape, k in self._shapes:
                idx = dr.select(valid & (si.shape == mi.ShapePtr(shape)), k, idx)
            n = si.sh_frame.n
            dr.eval(si.t, idx, si.prim_index, n)  # one kernel launch, then cheap copies
            t_hit = np.array(si.t, dtype=np.float64)
            idx = np.array(idx, dtype=np.int64)
            ours = pending & (idx >= 0)
            dist[ours] += t_hit[ours]
            track[ours] = idx[ours]
            prim[ours] = np.array(si.prim_index, dtype=np.int64)[ours]
            normal[ours] = np.array(n, dtype=np.float32).T[ours]
            through = pending & (idx == -1)
            pending &= through
            if not pending.any():
                break
            dist[through] += t_hit[through]
            ray = si.spawn_ray(ray.d)
        return dist, track, prim, normal

    def bare_render(self, camera: str) -> np.ndarray:
        """mi.render of the current state without any update or label pass (benchmark baseline)."""
        self._prepare(camera)
        return np.array(self.mi.render(self.mi_scene, sensor=self._sensors[camera], spp=self.spp, seed=self.seed))


def default_lights(center: np.ndarray) -> list[Light]:
    """An area light above and in front of the scene plus a soft constant environment."""
    from render.camera import look_at

    center = np.asarray(center, np.float64)
    pos = center + np.array([0.8, -1.6, 3.2])
    # look_at gives OpenCV axes (z towards the target); the scene's light faces -z, so flip z (and y).
    M = np.linalg.inv(look_at(pos, center)) @ np.diag([1.0, -1.0, -1.0, 1.0])
    return [Light(kind="area", intensity=9.0, to_world=M, size=1.6),
            Light(kind="env", intensity=0.45, color=(0.95, 0.97, 1.0))]


def _barycentric(p: np.ndarray, V: np.ndarray, tri_faces: np.ndarray) -> np.ndarray:
    """(N, 3) barycentric coordinates of points p (N, 3) in triangles V[tri_faces] (N, 3)."""
    a, b, c = (np.asarray(V, np.float64)[tri_faces[:, i]] for i in range(3))
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) < 1e-30, 1e-30, den)
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    return np.clip(np.stack([1 - w1 - w2, w1, w2], 1), 0.0, 1.0)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in name)


def probe_variant(variant: str = "llvm_ad_rgb") -> tuple[bool, str]:
    """(works, why not): loads the variant *and* runs a kernel and a tiny render in a child
    process (libLLVM 15 loads but crashes on the first kernel)."""
    return _probe(variant)
