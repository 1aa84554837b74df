"""COCO-format labels of a rendered sequence: annotations_coco.json.

One COCO file per sequence; each image is one frame of one camera (`camera` and `frame` name it,
`file_name` is its PNG under rgb/). Per image, from the exact label passes (never the denoised
RGB):

- a `person` annotation for the body (the body and both hands' segments): the 17 COCO keypoints,
  bounding box and instance mask (RLE, pycocotools' mask.encode);
- an `object` annotation for each object mesh, its name in `attributes.name`: box and mask;
- a `distractor` annotation for each distractor mesh (scenes.distractors: scenery beside the
  object, never grasped), its built-in object id in `attributes.name`: box and mask.

An annotation is written only when its mask is not empty. Boxes are [x, y, w, h] of the mask's
pixels (x, y the top-left corner of the first pixel), area the mask's pixel count.

Keypoints: the COCO keypoints regressed from the body mesh with the regressor that ships with
Anny (`anny.keypoints.KeypointsRegressor.coco`: fixed vertex weights, so they follow any pose and
body shape), or a scene keypoint track named "coco" when there is one. Each is projected with the
camera's K and lens model (render.camera.project: pinhole or equidistant fisheye; pixel (0, 0) is
the top-left image corner) and flagged as COCO does: v = 0 (not labelled, x = y = 0) behind the
camera or outside the image (for a fisheye: on a pixel outside its image circle); v = 1 (labelled, not visible) when the
surface the depth label sees at its pixel is more than `2 d + 2 cm` in front of it, d being the
keypoint's depth under the skin (its distance to the nearest body vertex in that frame; a ray
through a limb travels up to twice its radius inside it at 30 degrees); v = 2 otherwise.
"""
from __future__ import annotations

import functools
from typing import Optional

import numpy as np

from render.camera import in_view, project
from scenes.scene import SEGMENT_IDS, AnimatedScene

COCO_KEYPOINTS = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
                  "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
                  "right_knee", "left_ankle", "right_ankle"]
# COCO's person skeleton (1-based keypoint indices), as in its person_keypoints annotation files
COCO_SKELETON = [[16, 14], [14, 12], [17, 15], [15, 13], [12, 13], [6, 12], [7, 13], [6, 7], [6, 8], [7, 9],
                 [8, 10], [9, 11], [2, 3], [1, 2], [1, 3], [2, 4], [3, 5], [4, 6], [5, 7]]
PERSON, OBJECT, DISTRACTOR = 1, 2, 3
CATEGORIES = [
    {"id": PERSON, "name": "person", "supercategory": "person", "keypoints": COCO_KEYPOINTS,
     "skeleton": COCO_SKELETON},
    {"id": OBJECT, "name": "object", "supercategory": "object"},
    {"id": DISTRACTOR, "name": "distractor", "supercategory": "object"},
]
BODY_SEGMENTS = ("body", "left_hand", "right_hand")
SKIN_TOLERANCE = (2.0, 0.02)  # visible if the seen surface is at most 2 d + 2 cm in front of the keypoint


@functools.lru_cache(maxsize=1)
def anny_coco_weights() -> np.ndarray:
    """(17, V) float32 vertex weights of Anny's COCO keypoint regressor (rows sum to 1)."""
    import torch
    import anny
    from anny.keypoints import KeypointsRegressor

    model = anny.Anny().to(torch.float32)
    reg = KeypointsRegressor.coco(model, labels=COCO_KEYPOINTS)
    return reg.regression_weights.detach().cpu().numpy().astype(np.float32)


def body_mesh(scene: AnimatedScene):
    """The scene's deforming body mesh track, or None."""
    return next((m for m in scene.meshes if m.segment == "body"), None)


def coco_keypoints_3d(scene: AnimatedScene) -> tuple[Optional[np.ndarray], str]:
    """((T, 17, 3) world positions or None, where they come from)."""
    if "coco" in scene.keypoints:
        pos, names = scene.keypoints["coco"]
        if list(names) != COCO_KEYPOINTS:
            raise ValueError(f"scene keypoints 'coco' are named {names}, expected {COCO_KEYPOINTS}")
        return np.asarray(pos, np.float64), "scene keypoint track 'coco'"
    body = body_mesh(scene)
    if body is None:
        return None, "no body mesh"
    try:
        W = anny_coco_weights()
    except Exception as exc:  # anny not installed or its data missing
        return None, f"Anny's COCO regressor is unavailable ({type(exc).__name__}: {exc})"
    if W.shape[1] != body.num_vertices():
        return None, f"the body mesh has {body.num_vertices()} vertices, Anny's regressor takes {W.shape[1]}"
    V = np.stack([body.world_vertices(t) for t in range(scene.num_frames)]).astype(np.float64)
    return np.einsum("kv,tvc->tkc", W.astype(np.float64), V), "anny.keypoints.KeypointsRegressor.coco"


def depth_under_skin(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(K,) distance of each point (K, 3) to the nearest of the vertices (V, 3)."""
    d2 = np.full(len(points), np.inf)
    V = np.asarray(vertices, np.float64)
    for k, p in enumerate(np.asarray(points, np.float64)):
        d2[k] = ((V - p) ** 2).sum(1).min()
    return np.sqrt(d2)


def keypoint_flags(uv: np.ndarray, z: np.ndarray, depth: np.ndarray, under_skin: np.ndarray,
                   inside: Optional[np.ndarray] = None) -> np.ndarray:
    """(K,) COCO visibility 0/1/2 of keypoints at pixels uv (K, 2) with camera depth z (K,), given the
    planar depth label (H, W) (0 = no surface) and each keypoint's depth under the skin (K,).
    inside: render.camera.in_view's (K,) mask (a fisheye's image circle); None: a pinhole's."""
    H, W = depth.shape
    if inside is None:
        inside = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    v = np.zeros(len(z), np.int64)
    i = np.nonzero(inside)[0]
    d = depth[uv[i, 1].astype(int), uv[i, 0].astype(int)]
    tol = SKIN_TOLERANCE[0] * under_skin[i] + SKIN_TOLERANCE[1]
    v[i] = np.where((d <= 0) | (z[i] <= d + tol), 2, 1)
    return v


def rle(mask: np.ndarray) -> dict:
    """pycocotools' compressed RLE of a (H, W) bool mask, JSON-ready (counts as str)."""
    from pycocotools import mask as mask_utils

    r = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(x) for x in r["size"]], "counts": r["counts"].decode("ascii")}


def mask_box(mask: np.ndarray) -> list[float]:
    """[x, y, w, h] of the mask's pixels."""
    ys, xs = np.nonzero(mask)
    return [float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)]


class CocoWriter:
    """Collects COCO images and annotations frame by frame (add()), then to_json()."""

    def __init__(self, scene: AnimatedScene, tracks, width: int, height: int, object_name: Optional[str] = None):
        """tracks: the renderer's tracks (their index is the label pass's `instance` id)."""
        self.scene, self.width, self.height = scene, int(width), int(height)
        self.body_ids = [SEGMENT_IDS[s] for s in BODY_SEGMENTS]
        self.objects = [(k, tr.mesh.name) for k, tr in enumerate(tracks) if tr.mesh.segment == "object"]
        self.object_name = object_name
        ids = {p["mesh"]: p["id"] for p in ((scene.metadata.get("appearance") or {}).get("distractors") or {})
               .get("placed", [])}
        self.distractors = [(k, tr.mesh.name, ids.get(tr.mesh.name, tr.mesh.name)) for k, tr in enumerate(tracks)
                            if tr.mesh.segment == "distractor"]
        self.kp3d, self.kp_source = coco_keypoints_3d(scene)
        self._under: dict[int, np.ndarray] = {}
        self.images: list[dict] = []
        self.annotations: list[dict] = []

    def _under_skin(self, t: int) -> np.ndarray:
        if t not in self._under:
            body = body_mesh(self.scene)
            self._under[t] = depth_under_skin(self.kp3d[t], body.world_vertices(t)) if body is not None \
                else np.zeros(len(COCO_KEYPOINTS))
        return self._under[t]

    def add(self, camera: str, t: int, K: np.ndarray, world_to_cam: np.ndarray, labels: dict, lens=None) -> None:
        """One rendered frame of one camera: labels as Renderer.labels() returns them; lens: the
        camera's render.camera.Lens (None: pinhole)."""
        image_id = len(self.images) + 1
        self.images.append({"id": image_id, "file_name": f"rgb/{camera}/{t:04d}.png", "width": self.width,
                            "height": self.height, "camera": camera, "frame": int(t),
                            "exr": f"frames/{camera}/{t:04d}.exr"})
        seg, inst = labels["segmentation"], labels["instance"]
        body = np.isin(seg, self.body_ids)
        if body.any():
            ann = self._ann(image_id, PERSON, body)
            if self.kp3d is not None:
                M = np.asarray(world_to_cam, np.float64)
                uv, z = project(K, lens, self.kp3d[t] @ M[:3, :3].T + M[:3, 3])
                flags = keypoint_flags(uv, z, labels["depth"], self._under_skin(t),
                                       in_view(uv, z, K, lens, self.width, self.height))
                kp = np.concatenate([np.where(flags[:, None] > 0, uv, 0.0), flags[:, None]], 1)
                ann["keypoints"] = [round(float(x), 2) if j % 3 < 2 else int(x) for j, x in enumerate(kp.ravel())]
                ann["num_keypoints"] = int((flags > 0).sum())
            else:
                ann["keypoints"] = [0] * (3 * len(COCO_KEYPOINTS))
                ann["num_keypoints"] = 0
            self.annotations.append(ann)
        for k, name in self.objects:
            m = (inst == k) & (seg == SEGMENT_IDS["object"])
            if m.any():
                ann = self._ann(image_id, OBJECT, m)
                ann["attributes"] = {"name": self.object_name or name, "mesh": name}
                self.annotations.append(ann)
        for k, name, oid in self.distractors:
            m = (inst == k) & (seg == SEGMENT_IDS["distractor"])
            if m.any():
                ann = self._ann(image_id, DISTRACTOR, m)
                ann["attributes"] = {"name": oid, "mesh": name}
                self.annotations.append(ann)

    def _ann(self, image_id: int, category: int, mask: np.ndarray) -> dict:
        return {"id": len(self.annotations) + 1, "image_id": image_id, "category_id": category, "iscrowd": 0,
                "area": float(mask.sum()), "bbox": mask_box(mask), "segmentation": rle(mask)}

    def to_json(self) -> dict:
        return {
            "info": {"description": "saga-synth rendered sequence: COCO person keypoints and instance masks "
                                    "from the exact label passes",
                     "keypoints_source": self.kp_source or "none",
                     "visibility": "0: behind the camera or outside the image; 1: occluded (the depth label's "
                                   "surface more than 2 d + 2 cm in front, d the keypoint's depth under the skin); "
                                   "2: visible",
                     "sequence": self.scene.metadata.get("id"), "object": self.object_name},
            "images": self.images, "annotations": self.annotations, "categories": CATEGORIES,
        }
