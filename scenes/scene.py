"""The format-neutral animated scene that USD export and rendering both observe.

Plain dataclasses over numpy; no renderer, USD or SAGA imports (Kubric-style:
the scene is data, renderers and writers observe it).

Conventions (written once, used everywhere):
- metres, right-handed, z up, ground plane at z = 0;
- the body faces -y in its own rest frame (Anny's convention); the right hand grasps;
- time: `num_frames` samples at `fps` (SAGA: 61 frames at 30 fps = 2 s);
- cameras use the OpenCV convention: camera x right, y down, z forward (optical axis);
  `world_to_cam[t]` maps world points to camera coordinates, pixel = K @ (x/z, y/z, 1) for a
  pinhole (a fisheye camera: render.camera's equidistant model with the same K);
  (0, 0) is the top-left corner of the image, so pixel centres sit at integer + 0.5.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Optional

import numpy as np

if TYPE_CHECKING:
    from render.camera import Lens

# Segmentation ids shared by renderer, USD writer and dataset reader.
SEGMENT_IDS: dict[str, int] = {
    "background": 0,
    "ground": 1,
    "support": 2,
    "object": 3,
    "body": 4,
    "left_hand": 5,
    "right_hand": 6,
    "distractor": 7,  # scenery on the support beside the object (scenes.distractors)
}


@dataclass
class Material:
    color: tuple[float, float, float] = (0.7, 0.7, 0.7)  # linear RGB albedo
    texture: Optional[str] = None  # path to an image file (diffuse), used with MeshTrack.uvs
    roughness: float = 0.5
    # renderer-neutral BSDF of an appearance style (scenes/appearance.py, render/materials.py), e.g.
    # {"type": "plastic", "roughness": 0.1}; None: the renderer's default for the segment
    bsdf: Optional[dict] = None


@dataclass
class Skeleton:
    """A linear-blend-skinned rig for one mesh, enough for UsdSkel.

    Skinning reproduces MeshTrack.vertices exactly:
        v_t = sum_k w_k * (world_t[j_k] @ inv(bind_world[j_k])) @ bind_points
    """
    joint_names: list[str]  # (J,) unique names
    parents: np.ndarray  # (J,) int, -1 for the root; parents[j] < j
    bind_world: np.ndarray  # (J, 4, 4) float64 world transform of each joint in the bind pose
    local: np.ndarray  # (T, J, 4, 4) float64 per-frame joint transforms relative to the parent (root: world)
    bind_points: np.ndarray  # (V, 3) float32 mesh in the bind pose (body shape baked in)
    joint_indices: np.ndarray  # (V, K) int32 influences per vertex
    joint_weights: np.ndarray  # (V, K) float32, rows sum to 1

    def world(self) -> np.ndarray:
        """(T, J, 4, 4) world joint transforms from the local ones."""
        T, J = self.local.shape[:2]
        out = np.empty_like(self.local)
        for j in range(J):
            p = int(self.parents[j])
            out[:, j] = self.local[:, j] if p < 0 else out[:, p] @ self.local[:, j]
        return out


@dataclass
class MeshTrack:
    """One named mesh over time: either deforming (vertices (T, V, 3)) or rigid
    (vertices (V, 3) in its own frame plus transforms (T, 4, 4) object-to-world)."""
    name: str
    faces: np.ndarray  # (F, 3) int32 triangles
    vertices: np.ndarray  # (T, V, 3) or (V, 3) float32
    transforms: Optional[np.ndarray] = None  # (T, 4, 4) float64, only for rigid meshes
    segment: str = "object"  # key of SEGMENT_IDS
    vertex_segments: Optional[np.ndarray] = None  # (V,) int segment id per vertex (e.g. hands on the body)
    uvs: Optional[np.ndarray] = None  # (V, 2) float32 per-vertex texture coordinates
    # (F, 3, 2) float32 texture coordinates per triangle corner (an atlas with seams, e.g. Anny's);
    # the renderer splits vertices along the seams for its own mesh and keeps the unsplit normals
    corner_uvs: Optional[np.ndarray] = None
    labels: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (V,) or (T, V) float32, e.g. "contact"
    material: Material = field(default_factory=Material)
    skeleton: Optional[Skeleton] = None

    @property
    def deforming(self) -> bool:
        return self.vertices.ndim == 3

    def num_vertices(self) -> int:
        return self.vertices.shape[-2]

    def world_vertices(self, t: int) -> np.ndarray:
        """(V, 3) float32 world-space vertices at frame t."""
        if self.deforming:
            return self.vertices[t]
        if self.transforms is None:
            return self.vertices
        M = self.transforms[t]
        return (self.vertices @ M[:3, :3].T + M[:3, 3]).astype(np.float32)

    def label(self, name: str, t: int) -> Optional[np.ndarray]:
        """(V,) label at frame t, or None."""
        lab = self.labels.get(name)
        if lab is None:
            return None
        return lab[t] if lab.ndim == 2 else lab


@dataclass
class Camera:
    """A camera, OpenCV convention (x right, y down, z forward): a pinhole, or the lens model of
    `lens` (render.camera.Lens, e.g. an equidistant fisheye) with the same K."""
    name: str
    width: int
    height: int
    K: np.ndarray  # (3, 3) float64 intrinsics in pixels for (width, height)
    world_to_cam: np.ndarray  # (T, 4, 4) float64 extrinsics per frame
    near: float = 0.01
    far: float = 100.0
    lens: Optional["Lens"] = None  # render.camera.Lens; None: pinhole

    @property
    def cam_to_world(self) -> np.ndarray:
        """(T, 4, 4) camera pose in the world."""
        return np.linalg.inv(self.world_to_cam)

    @property
    def fisheye(self) -> bool:
        return self.lens is not None and self.lens.fisheye

    @property
    def fov_x_deg(self) -> float:
        """Horizontal field of view through the principal point, across the image width."""
        if self.fisheye:  # equidistant: theta = r / f
            return float(np.degrees(self.width / self.K[0, 0]))
        return float(np.degrees(2 * np.arctan(self.width / (2 * self.K[0, 0]))))

    def project(self, points: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """points (N, 3) world -> (pixels (N, 2) in (u, v), planar depth (N,) along the optical axis),
        through the camera's lens model (render.camera.project)."""
        from render.camera import project  # numpy only

        M = self.world_to_cam[t]
        pc = np.asarray(points, np.float64) @ M[:3, :3].T + M[:3, 3]
        return project(self.K, self.lens, pc)


@dataclass
class Light:
    kind: str  # "area" (a rectangle emitter), "env" (constant environment), "sun", "sunsky" or "portal"
    intensity: float = 1.0
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    to_world: Optional[np.ndarray] = None  # (4, 4) placement of an area light (unit square in its xy plane, facing -z)
    size: float = 1.0  # side of an area light, metres
    # "sunsky": Mitsuba's sun and sky, the sun towards to_world's z axis, intensity scales both;
    # "portal": an area light that lets light through (a window pane glowing like the sky), placed
    # like "area" (to_world may scale x and y for a rectangle); params: renderer extras (e.g. turbidity)
    params: dict = field(default_factory=dict)


@dataclass
class AnimatedScene:
    fps: float
    num_frames: int
    meshes: list[MeshTrack]
    cameras: list[Camera] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    # named keypoint tracks: name -> (positions (T, K, 3) float32, point names list)
    keypoints: dict[str, tuple[np.ndarray, list[str]]] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)  # JSON-able: seed, object id, placement, model versions, ...
    frame_attributes: dict[str, np.ndarray] = field(default_factory=dict)  # e.g. "foot_contact": (T, 4)

    def mesh(self, name: str) -> MeshTrack:
        for m in self.meshes:
            if m.name == name:
                return m
        raise KeyError(f"scene has no mesh named {name!r} (has {[m.name for m in self.meshes]})")

    def camera(self, name: str) -> Camera:
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(f"scene has no camera named {name!r} (has {[c.name for c in self.cameras]})")

    def validate(self) -> None:
        """Raise ValueError on inconsistent shapes (names the mesh and field)."""
        T = self.num_frames
        for m in self.meshes:
            if m.deforming and m.vertices.shape[0] != T:
                raise ValueError(f"mesh {m.name}: {m.vertices.shape[0]} frames, scene has {T}")
            if m.transforms is not None and m.transforms.shape[0] != T:
                raise ValueError(f"mesh {m.name}: {m.transforms.shape[0]} transforms, scene has {T}")
            if m.faces.max(initial=-1) >= m.num_vertices():
                raise ValueError(f"mesh {m.name}: face index out of range")
            for k, lab in m.labels.items():
                if lab.shape[-1] != m.num_vertices():
                    raise ValueError(f"mesh {m.name}: label {k} has {lab.shape[-1]} values for {m.num_vertices()} vertices")
            if m.segment not in SEGMENT_IDS:
                raise ValueError(f"mesh {m.name}: unknown segment {m.segment!r}")
            if m.corner_uvs is not None and np.shape(m.corner_uvs) != (len(m.faces), 3, 2):
                raise ValueError(f"mesh {m.name}: corner_uvs has shape {np.shape(m.corner_uvs)}, "
                                 f"expected ({len(m.faces)}, 3, 2)")
        for c in self.cameras:
            if c.world_to_cam.shape != (T, 4, 4):
                raise ValueError(f"camera {c.name}: extrinsics shape {c.world_to_cam.shape}, expected {(T, 4, 4)}")
            if not np.all(np.isfinite(c.world_to_cam)):
                raise ValueError(f"camera {c.name}: non-finite extrinsics")
