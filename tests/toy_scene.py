"""A small hand-built AnimatedScene (ground, table, ball, a swaying capsule 'body' whose
right side is the right hand): the render, video, dataset and appearance tests' scene."""
from __future__ import annotations

import numpy as np
import trimesh

from render.camera import intrinsics_from_fov, look_at
from scenes.scene import SEGMENT_IDS, AnimatedScene, Camera, Material, MeshTrack

TABLE_TOP = 0.72  # z of the support's top face
BALL_RADIUS = 0.07
BALL_CENTER = np.array([0.0, 0.0, TABLE_TOP + BALL_RADIUS])
BODY_XY = np.array([0.0, 0.55])


def toy_scene(num_frames: int = 3, width: int = 64, height: int = 48, fps: float = 30.0) -> AnimatedScene:
    T = num_frames
    ground = trimesh.creation.box(extents=(6.0, 6.0, 0.02))
    ground.apply_translation((0, 0, -0.01))
    ground_track = MeshTrack("ground", ground.faces.astype(np.int32), ground.vertices.astype(np.float32),
                             segment="ground")

    table = trimesh.creation.box(extents=(0.8, 0.5, TABLE_TOP))
    table.apply_translation((0, 0, TABLE_TOP / 2))
    table_track = MeshTrack("table", table.faces.astype(np.int32), table.vertices.astype(np.float32),
                            segment="support")

    ball = trimesh.creation.icosphere(subdivisions=3, radius=BALL_RADIUS)
    bv = ball.vertices.astype(np.float32)
    # object lifted 5 cm over the sequence (rigid transforms)
    tr = np.repeat(np.eye(4)[None], T, 0)
    tr[:, :3, 3] = BALL_CENTER + np.linspace(0, 0.05, T)[:, None] * np.array([0, 0, 1.0])
    contact = (bv[:, 1] > 0.4 * BALL_RADIUS).astype(np.float32)  # the side facing the body (+y)
    ball_track = MeshTrack("ball", ball.faces.astype(np.int32), bv, transforms=tr, segment="object",
                           labels={"contact": contact}, material=Material(color=(0.7, 0.15, 0.1), roughness=0.4))

    body = trimesh.creation.capsule(height=1.2, radius=0.18, count=(16, 16))
    body.apply_translation((BODY_XY[0], BODY_XY[1], 0.78))
    V0 = body.vertices.astype(np.float32)
    sway = np.sin(np.linspace(0, np.pi, T))[:, None] * 0.04
    V = np.repeat(V0[None], T, 0)
    V[:, :, 0] += (sway * np.clip(V0[:, 2] / 1.6, 0, 1)[None]).astype(np.float32)  # lean in x with height
    vseg = np.full(len(V0), SEGMENT_IDS["body"], np.int32)
    vseg[V0[:, 0] < -0.09] = SEGMENT_IDS["right_hand"]  # body faces -y, so its right is -x
    vseg[V0[:, 0] > 0.09] = SEGMENT_IDS["left_hand"]
    body_contact = ((V0[:, 1] < BODY_XY[1] - 0.12) & (np.abs(V0[:, 2] - 0.8) < 0.2)).astype(np.float32)
    body_track = MeshTrack("body", body.faces.astype(np.int32), V, segment="body", vertex_segments=vseg,
                           labels={"contact": body_contact})

    # keypoints: a point on the front of the body surface (facing the object), the ball top, the head top
    front = np.array([BODY_XY[0], BODY_XY[1] - 0.18, 0.8])
    kp = np.zeros((T, 3, 3), np.float32)
    kp[:, 0] = front + np.stack([sway[:, 0] * 0.8 / 1.6, np.zeros(T), np.zeros(T)], 1)
    kp[:, 1] = tr[:, :3, 3] + np.array([0, 0, BALL_RADIUS])
    kp[:, 2] = np.array([BODY_XY[0], BODY_XY[1], 0.78 + 0.6 + 0.18])

    K = intrinsics_from_fov(width, height, 60.0)
    third = look_at((1.6, -1.9, 1.5), (0.0, 0.25, 0.75))
    first = look_at((BODY_XY[0], BODY_XY[1] - 0.3, 1.5), BALL_CENTER)
    cams = [Camera("first", width, height, K.copy(), np.repeat(first[None], T, 0)),
            Camera("third", width, height, K.copy(), np.repeat(third[None], T, 0))]
    return AnimatedScene(fps=fps, num_frames=T, meshes=[ground_track, table_track, ball_track, body_track],
                         cameras=cams, keypoints={"markers": (kp, ["body_front", "ball_top", "head_top"])},
                         metadata={"object": "ball", "group": "toy"})
