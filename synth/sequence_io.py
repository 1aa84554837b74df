"""One sequence on disk: motion.npz + meta.json, and the AnimatedScene built from them.

motion.npz holds everything a consumer needs to evaluate or re-render without this
library (all world frame, metres, z up):
  body_vertices (T, V, 3) f32, body_faces (F, 3) i32, joints (T, J, 3) f32, bone_poses (T, J, 4, 4) f32,
  markers (T, 143, 3) f32 (grasp set on the body), motion_markers (T, 79, 3) f32 (infilled targets),
  param_<name> (T, ...) f32 body parameters, object_vertices (Vo, 3) f32 at its pose, object_faces (Fo, 3),
  object_pose (4, 4) f64, object_points (2048, 3) / object_normals world, object_contact (2048,) f32,
  object_vertex_contact (Vo,) f32, marker_contact (143,) f32, body_contact (T, V) f16,
  foot_contact (T, 4) f32 [l_heel, l_toe, r_heel, r_toe], support_vertices / support_faces (world; the
  support's collision geometry is their axis-aligned box), support_face_part (F,) i8 per support face its
  material part, an index into meta.json's placement.support.parts (furniture: top, body, legs, handles),
  left_heel_ids, right_heel_ids, left_toe_ids, right_toe_ids, hand_vertex_ids, right_hand_ids i64, fps,
  object_poses (T, 4, 4) f64 the object's pose per frame (object_pose until the grasp frame; with
  `--lift` it then moves rigidly with the hand).
meta.json's "grasp_frame" is the frame of the grasp (the approach's last); frames after it are the
lift ("lift": seconds, height_m, frames). The grasp and motion metrics judge the approach
(approach_view).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import numpy as np

from synth.jsonio import json_default

MOTION_FORMAT_VERSION = 1
# How a sequence's scene is built, where its meta.json does not say (synth.config.CameraConfig and
# AppearanceConfig take their defaults from these)
FIRST_PERSON_PRESET = "aria"  # 110 deg: shows the hands and the object (hololens2: 66 deg)
FIRST_PERSON_PITCH_DEG = 25.0  # camera axis below the head's gaze direction
THIRD_PERSON_SEED_OFFSET = 7  # the studio look's third-person viewpoint: generator seeded by seed + this
GROUND_SIZE_M = 400.0  # the studio ground square: edges beyond the 100 m far clip, a straight horizon


def _object_poses(res, pose: np.ndarray) -> np.ndarray:
    """(T, 4, 4) the object's world pose per frame: `pose` moved by res.object_motion (a lift) if any."""
    T = res.vertices.shape[0]
    motion = getattr(res, "object_motion", None)
    if motion is None:
        return np.repeat(pose[None], T, 0)
    return np.asarray(motion, np.float64) @ pose


def motion_arrays(res, obj, placement, vsets: dict, faces: np.ndarray, fps: float,
                  extra: Optional[dict] = None) -> dict[str, np.ndarray]:
    """The arrays of motion.npz (see the module docstring) from one saga.pipeline.SampleResult,
    its SceneObject and Placement, the body's vertex sets and faces; extra: more arrays (the
    skinning rig for USD: bind_points, bind_world, skin_*)."""
    from scipy.spatial import cKDTree

    pose = np.asarray(placement.transform, np.float64)
    ov = (obj.vertices @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)
    op = (obj.points @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)
    on = (obj.normals @ pose[:3, :3].T).astype(np.float32)
    _, nn = cKDTree(obj.points).query(obj.vertices)
    arrays = dict(
        format_version=np.int32(MOTION_FORMAT_VERSION), fps=np.float32(fps),
        body_vertices=res.vertices.astype(np.float32), body_faces=np.asarray(faces, np.int32),
        joints=res.joints.astype(np.float32), bone_poses=res.bone_poses.astype(np.float32),
        markers=res.markers.astype(np.float32), motion_markers=res.motion_markers.astype(np.float32),
        object_vertices=ov, object_faces=np.asarray(obj.faces, np.int32), object_pose=pose,
        object_points=op, object_normals=on, object_contact=res.object_contact.astype(np.float32),
        object_vertex_contact=res.object_contact[nn].astype(np.float32),
        marker_contact=res.marker_contact.astype(np.float32), body_contact=res.body_contact.astype(np.float16),
        foot_contact=res.foot_contact.astype(np.float32),
        object_poses=_object_poses(res, pose),
    )
    for k, v in res.params.items():
        arrays[f"param_{k}"] = np.asarray(v, np.float32)
    for k in ("left_heel", "right_heel", "left_toe", "right_toe", "right_hand", "left_hand", "left_foot",
              "right_foot"):
        if k in vsets:
            arrays[f"{k}_ids"] = np.asarray(vsets[k], np.int64)
    arrays["hand_vertex_ids"] = np.concatenate([arrays["right_hand_ids"], arrays["left_hand_ids"]])
    if placement.support is not None:
        sm = placement.support.world_mesh()
        arrays["support_vertices"] = np.asarray(sm.vertices, np.float32)
        arrays["support_faces"] = np.asarray(sm.faces, np.int32)
        if placement.support.face_part is not None:  # per face: index into meta's placement.support.parts
            arrays["support_face_part"] = np.asarray(placement.support.face_part, np.int8)
    arrays.update(extra or {})
    return {k: np.asarray(v) for k, v in arrays.items()}


# motion.npz arrays with one row per frame (param_* too)
TIME_ARRAYS = ("body_vertices", "joints", "bone_poses", "markers", "motion_markers", "body_contact", "foot_contact",
               "object_poses")


def approach_view(m: dict, meta: dict) -> dict:
    """motion.npz arrays `m` up to and including the grasp frame (meta["grasp_frame"]); the same dict
    when the sequence ends at its grasp (no lift)."""
    g = meta.get("grasp_frame")
    T = np.asarray(m["body_vertices"]).shape[0] if "body_vertices" in m else None
    if g is None or T is None or int(g) >= T - 1:
        return m
    n = int(g) + 1
    return {k: (np.asarray(v)[:n] if (k in TIME_ARRAYS or k.startswith("param_")) and np.ndim(v) and len(v) == T
                else v) for k, v in m.items()}


def sequence_meta(meta: dict, num_frames: int, fps: float) -> dict:
    """meta.json's content: `meta` plus num_frames, fps and format_version, as JSON reads it back."""
    meta = {**meta, "num_frames": int(num_frames), "fps": float(fps), "format_version": MOTION_FORMAT_VERSION}
    return json.loads(json.dumps(meta, default=json_default))


def write_motion(seq_dir: Path, arrays: dict, meta: dict) -> None:
    """motion.npz and meta.json into seq_dir (which must exist)."""
    seq_dir = Path(seq_dir)
    np.savez_compressed(seq_dir / "motion.npz", **arrays)
    (seq_dir / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True, default=json_default))


def sequence_dirs(path: Path) -> list[Path]:
    """A sequence dir (has motion.npz) or every OUT/sequences/<id>/ with one."""
    path = Path(path)
    if (path / "motion.npz").is_file():
        return [path]
    seqs = sorted(p for p in (path / "sequences").glob("*") if (p / "motion.npz").is_file())
    if not seqs:
        raise FileNotFoundError(f"{path}: neither a sequence directory (motion.npz) nor a run directory "
                                f"with sequences/<id>/motion.npz")
    return seqs


def read_motion(seq_dir: Path) -> dict[str, np.ndarray]:
    path = Path(seq_dir) / "motion.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no motion.npz (is {seq_dir} a sequence folder of `synth generate`?)")
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except Exception as e:  # zip/npz corruption
        raise ValueError(f"{path}: unreadable motion file ({e})") from e


def read_meta(seq_dir: Path) -> dict:
    p = Path(seq_dir) / "meta.json"
    return json.loads(p.read_text()) if p.exists() else {}


def load_scene(seq_dir: Path, resolution: Optional[tuple[int, int]] = None, cameras=("first", "third"),
               skeleton: bool = True, appearance: Optional[str] = None, settings: Optional[dict] = None,
               mount: Optional[dict] = None):
    """The AnimatedScene of a written sequence (for USD export and rendering).

    appearance: "studio" or "varied" (scenes.appearance); None: the style the sequence was last
    rendered with (its appearance.json), else the one its run was generated with (the run's
    config.json), else scenes.appearance.DEFAULT_APPEARANCE. settings: the look's other [appearance]
    keys (scenes.appearance.look_for's keywords); None: the run's config.json's (recorded_settings).
    mount: meta.json's egocentric camera keys replaced (first_person_lens, first_person_fov_deg, ...).
    Textures go to seq_dir/appearance/."""
    seq_dir = Path(seq_dir)
    from scenes.appearance import recorded_settings, recorded_style

    style = appearance or recorded_style(seq_dir)
    return scene_from_motion(read_motion(seq_dir), {**read_meta(seq_dir), **(mount or {})}, resolution, cameras, skeleton,
                             appearance=style, texture_dir=seq_dir / "appearance",
                             settings=recorded_settings(seq_dir) if settings is None else settings)


def scene_from_motion(m: dict, meta: dict, resolution: Optional[tuple[int, int]] = None, cameras=("first", "third"),
                      skeleton: bool = True, appearance: Optional[str] = None, texture_dir: Optional[Path] = None,
                      settings: Optional[dict] = None):
    """The AnimatedScene of a sequence's motion.npz arrays `m` and meta.json dict `meta`, in the
    appearance style `appearance` (None: scenes.appearance.DEFAULT_APPEARANCE) with the look's
    settings (scenes.appearance.look_for's keywords, e.g. distractors; None: the defaults), its
    textures written to texture_dir (None: a folder per look under scenes.textures.cache_dir())."""
    from scenes.build import build_scene
    from scenes.cameras import anny_head_frames, first_person_camera, third_person_camera
    from scenes.scene import SEGMENT_IDS

    T = m["body_vertices"].shape[0]
    W, H = resolution or tuple(meta.get("resolution", (320, 240)))
    obj = _object_from_motion(m, meta)
    support = _support_from_motion(m, meta) if "support_vertices" in m else None
    V = m["body_vertices"].shape[1]
    seg = np.full(V, SEGMENT_IDS["body"], np.int32)
    if "right_hand_ids" in m:
        seg[m["right_hand_ids"]] = SEGMENT_IDS["right_hand"]
    if "left_hand_ids" in m:
        seg[m["left_hand_ids"]] = SEGMENT_IDS["left_hand"]
    cams = []
    from saga.body.model import BodyModel  # noqa: F401  (bone labels only; cheap after the first build)
    labels = meta.get("bone_labels")
    if "first" in cameras and labels:
        pos, fwd, up = anny_head_frames(m["bone_poses"], labels)
        fov = meta.get("first_person_fov_deg")
        cams.append(first_person_camera(pos, fwd, up, preset=meta.get("first_person_preset", FIRST_PERSON_PRESET),
                                        width=W, height=H, name="first",
                                        pitch_deg=float(meta.get("first_person_pitch_deg", FIRST_PERSON_PITCH_DEG)),
                                        lens=meta.get("first_person_lens") or "pinhole",
                                        fov_x_deg=None if fov is None else float(fov)))
    from scenes.appearance import apply_appearance, camera_options, camera_rng, look_for

    look = look_for(meta, appearance, **(settings or {}))  # the style's random choices, drawn from the sequence's seed
    if "third" in cameras:
        rng = camera_rng(look) or np.random.default_rng(
            int(meta.get("seed", 0)) + int(meta.get("third_person_seed_offset", THIRD_PERSON_SEED_OFFSET)))
        pts = np.concatenate([m["body_vertices"][:, ::50], np.broadcast_to(m["object_vertices"][::20],
                              (T,) + m["object_vertices"][::20].shape)], axis=1)
        cams.append(third_person_camera(rng, pts, width=W, height=H, name="third", **camera_options(look)))
    skel = _skeleton(m, meta) if skeleton else None
    body_markers_names = meta.get("marker_names") or [f"m{i}" for i in range(m["markers"].shape[1])]
    kp = {"markers": (m["markers"], body_markers_names)}
    if labels:
        kp["joints"] = (m["joints"], list(labels))
    scene = build_scene(
        body_vertices=m["body_vertices"], body_faces=m["body_faces"], obj=obj,
        object_pose=m["object_poses"] if "object_poses" in m else m["object_pose"], support=support,
        fps=float(m["fps"]), body_labels={"contact": m["body_contact"].astype(np.float32)},
        object_labels={"contact": m["object_vertex_contact"]}, body_vertex_segments=seg, keypoints=kp,
        skeleton=skel, cameras=cams, ground_size=float(meta.get("ground_size_m", GROUND_SIZE_M)),
        metadata={k: meta[k] for k in ("seed", "object", "placement", "models", "group", "id") if k in meta})
    scene.frame_attributes["foot_contact"] = m["foot_contact"]
    return apply_appearance(scene, look, texture_dir)


def _object_from_motion(m: dict, meta: dict):
    """A SceneObject in its canonical frame rebuilt from the sequence (no original file needed);
    the texture is reused when the original file is still where it was."""
    from scenes.objects import object_from_mesh, load_object

    import trimesh

    pose = m["object_pose"]
    src = meta.get("object_source")
    if src and not str(src).startswith("builtin:") and Path(src).exists():
        try:
            return load_object(src, object_id=meta.get("object"))
        except Exception:
            pass
    inv = np.linalg.inv(pose)
    v = m["object_vertices"] @ inv[:3, :3].T + inv[:3, 3]
    mesh = trimesh.Trimesh(v, m["object_faces"], process=False)
    obj = object_from_mesh(mesh, object_id=meta.get("object", "object"), source=str(src or "motion.npz"))
    return obj


def _skeleton(m: dict, meta: dict):
    """UsdSkel-ready rig reproducing body_vertices by LBS (None if the metadata lacks it)."""
    from scenes.scene import Skeleton

    parents = meta.get("bone_parents")
    labels = meta.get("bone_labels")
    if parents is None or labels is None or "bind_points" not in m:
        return None
    W = m["bone_poses"].astype(np.float64)  # (T, J, 4, 4) world
    par = np.asarray(parents)
    local = W.copy()
    for j in range(W.shape[1]):
        if par[j] >= 0:
            local[:, j] = np.linalg.inv(W[:, par[j]]) @ W[:, j]
    return Skeleton(joint_names=list(labels), parents=par, bind_world=m["bind_world"].astype(np.float64), local=local,
                    bind_points=m["bind_points"].astype(np.float32), joint_indices=m["skin_indices"].astype(np.int32),
                    joint_weights=m["skin_weights"].astype(np.float32))


class Sequence:
    """One sequence in memory: the arrays of its motion.npz and the dict of its meta.json.

    `save(dir)` writes exactly the files `synth generate` writes for a sequence (motion.npz,
    meta.json); `Sequence.load(dir)` reads them back, from any sequence folder. The arrays are in
    `arrays` (see the module docstring for each name); the properties below are views of them.
    """

    def __init__(self, arrays: dict, meta: dict, obj=None, placement=None, path: Optional[Path] = None):
        self.arrays = {k: np.asarray(v) for k, v in arrays.items()}
        self.meta = json.loads(json.dumps(meta, default=json_default))  # as meta.json holds it
        self._object = obj
        self._placement = placement
        self.path = None if path is None else Path(path)  # the folder it was loaded from or saved to

    # ------------------------------------------------------------------ files
    def save(self, seq_dir) -> Path:
        """Write motion.npz and meta.json into seq_dir (created if needed); returns seq_dir."""
        seq_dir = Path(seq_dir)
        seq_dir.mkdir(parents=True, exist_ok=True)
        write_motion(seq_dir, self.arrays, self.meta)
        self.path = seq_dir
        return seq_dir

    @classmethod
    def load(cls, seq_dir) -> "Sequence":
        """A sequence folder (motion.npz + meta.json) -> Sequence. FileNotFoundError when seq_dir has
        no motion.npz, ValueError when it is unreadable."""
        seq_dir = Path(seq_dir)
        if not seq_dir.is_dir():
            raise FileNotFoundError(f"{seq_dir}: no such sequence folder")
        return cls(read_motion(seq_dir), read_meta(seq_dir), path=seq_dir)

    # ------------------------------------------------------------------ views
    @property
    def id(self) -> str:
        return str(self.meta.get("id", self.path.name if self.path else "sequence"))

    @property
    def num_frames(self) -> int:
        return int(self.arrays["body_vertices"].shape[0])

    @property
    def fps(self) -> float:
        return float(self.meta.get("fps", self.arrays["fps"]))

    @property
    def params(self) -> dict[str, np.ndarray]:
        """Body parameters per frame, e.g. params["phenotype"] (T, 6), from the param_* arrays."""
        return {k[len("param_"):]: v for k, v in self.arrays.items() if k.startswith("param_")}

    @property
    def quality(self) -> dict:
        """The pipeline's quick checks (meta.json "quality")."""
        return dict(self.meta.get("quality", {}))

    @property
    def object(self):
        """The object as a scenes.objects.SceneObject (canonical frame): the one it was generated
        with, or for a loaded sequence the one load_scene rebuilds (its source file when still there)."""
        if self._object is None:
            self._object = _object_from_motion(self.arrays, self.meta)
        return self._object

    @property
    def placement(self):
        """The object's scenes.placement.Placement (for a loaded sequence rebuilt from meta.json and
        the support mesh in motion.npz)."""
        if self._placement is None:
            self._placement = _placement_from_motion(self.arrays, self.meta)
        return self._placement

    def scene(self, resolution: Optional[tuple[int, int]] = None, cameras=("first", "third"), skeleton: bool = True,
              appearance: Optional[str] = None, settings: Optional[dict] = None):
        """The AnimatedScene that `synth render` and `synth export-usd` build from the saved files;
        settings as load_scene's (None: the run's config.json's for a saved sequence, else the defaults)."""
        if settings is None and self.path is not None:
            from scenes.appearance import recorded_settings

            settings = recorded_settings(self.path)
        return scene_from_motion(self.arrays, self.meta, resolution, cameras, skeleton, appearance=appearance,
                                 texture_dir=None if self.path is None else Path(self.path) / "appearance",
                                 settings=settings)

    def __getattr__(self, name: str):
        # motion.npz arrays as attributes: seq.body_vertices, seq.joints, seq.body_contact, ...
        arrays = self.__dict__.get("arrays")
        if arrays is not None and name in arrays:
            return arrays[name]
        raise AttributeError(f"{type(self).__name__} has no attribute or motion array {name!r}")

    def __repr__(self) -> str:
        return (f"Sequence({self.id!r}, object={self.meta.get('object')!r}, frames={self.num_frames}, "
                f"models={self.meta.get('models')})")


def _support_from_motion(m: dict, meta: dict):
    """The scenes.placement.Support of a saved sequence (world mesh, identity transform), with its
    material parts when motion.npz has support_face_part."""
    from scenes.placement import Support

    import trimesh

    s = (meta.get("placement") or {}).get("support") or {}
    fp = np.asarray(m["support_face_part"], np.int64) if "support_face_part" in m else None
    parts = tuple(s.get("parts") or ("top",))
    if fp is not None and fp.max(initial=0) >= len(parts):
        parts = parts + tuple(f"part{i}" for i in range(len(parts), int(fp.max()) + 1))
    dims = {k: v for k, v in s.items() if k not in ("kind", "top_z", "parts", "box")}
    return Support(kind=s.get("kind", "pedestal"), mesh=trimesh.Trimesh(m["support_vertices"], m["support_faces"],
                                                                         process=False),
                   transform=np.eye(4), top_z=float(s.get("top_z", m["support_vertices"][:, 2].max())),
                   parts=parts, face_part=fp, dims=dims)


def _placement_from_motion(m: dict, meta: dict):
    from scenes.placement import Placement

    p = meta.get("placement")
    if not p:
        raise ValueError("meta.json has no placement")
    support = _support_from_motion(m, meta) if "support_vertices" in m else None
    return Placement(transform=np.asarray(p["transform"], np.float64), height=float(p["height"]),
                     yaw=float(np.radians(p["yaw_deg"])), distance=float(p["distance"]),
                     bearing=float(np.radians(p["bearing_deg"])), position=np.asarray(p["position"], np.float64),
                     support=support, draws=int(p.get("draws", 1)), start_clear=bool(p.get("start_clear", True)))
