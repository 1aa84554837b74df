"""Cameras: OpenCV look-at, projection to known pixels, first- and third-person cameras."""
from __future__ import annotations

import numpy as np
import pytest

from scenes.cameras import (
    FIRST_PERSON_PRESETS, anny_head_frames, first_person_camera, head_frame_from_eyes, intrinsics, look_at,
    third_person_camera,
)
from scenes.scene import Camera


def _cam(E, w=640, h=480, fov=60.0):
    return Camera("c", w, h, intrinsics(w, h, fov), np.asarray(E)[None] if np.ndim(E) == 2 else E)


def test_look_at_opencv_axes_and_known_pixels():
    # camera 3 m behind the target along -y, looking +y, z up: image right = +x, image down = -z
    E = look_at([0, -3, 1], [0, 0, 1])
    R = E[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[0], [1, 0, 0], atol=1e-12)  # x right
    np.testing.assert_allclose(R[1], [0, 0, -1], atol=1e-12)  # y down
    np.testing.assert_allclose(R[2], [0, 1, 0], atol=1e-12)  # z forward
    cam = _cam(E)
    fx = cam.K[0, 0]
    assert fx == pytest.approx(320 / np.tan(np.radians(30)))
    pts = np.array([[0, 0, 1], [0.5, 0, 1], [0, 0, 1.3], [0.2, 1.0, 0.8]])
    uv, z = cam.project(pts, 0)
    np.testing.assert_allclose(uv[0], [320, 240], atol=1e-9)
    np.testing.assert_allclose(uv[1], [320 + fx * 0.5 / 3, 240], atol=1e-9)
    np.testing.assert_allclose(uv[2], [320, 240 - fx * 0.3 / 3], atol=1e-9)
    np.testing.assert_allclose(uv[3], [320 + fx * 0.2 / 4, 240 + fx * 0.2 / 4], atol=1e-9)
    np.testing.assert_allclose(z, [3, 3, 3, 4])
    np.testing.assert_allclose(cam.cam_to_world[0, :3, 3], [0, -3, 1], atol=1e-12)
    assert cam.fov_x_deg == pytest.approx(60.0)


def test_look_at_batched_matches_single():
    eyes = np.array([[1, 2, 3], [-2, 0.5, 1.0]])
    tgts = np.array([[0, 0, 1], [0.3, 0.2, 0.9]])
    E = look_at(eyes, tgts)
    for i in range(2):
        np.testing.assert_allclose(E[i], look_at(eyes[i], tgts[i]))


def test_first_person_moves_with_the_head():
    T = 10
    pos = np.stack([np.linspace(0, 1, T), np.zeros(T), np.full(T, 1.6)], 1)
    yaw = np.linspace(0, np.pi / 2, T)  # turning left: from -y toward +x (its left side)
    fwd = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros(T)], 1)
    up = np.tile([0, 0, 1.0], (T, 1))
    cam = first_person_camera(pos, fwd, up, preset="hololens2", ahead=0.0)
    assert cam.world_to_cam.shape == (T, 4, 4)
    assert (cam.width, cam.height) == (1280, 720)
    assert cam.fov_x_deg == pytest.approx(66.0)
    assert cam.near == pytest.approx(FIRST_PERSON_PRESETS["hololens2"]["near"])
    np.testing.assert_allclose(cam.cam_to_world[:, :3, 3], pos, atol=1e-12)
    for t in range(T):
        ahead = pos[t] + 2.0 * fwd[t]
        above = ahead + [0, 0, 0.5]
        uv, z = cam.project(np.stack([ahead, above]), t)
        np.testing.assert_allclose(uv[0], [640, 360], atol=1e-9)
        assert z[0] == pytest.approx(2.0)
        assert uv[1, 1] < 360 and uv[1, 0] == pytest.approx(640)  # up is up in the image
    # a fixed world point drifts across the image as the head moves and turns
    uv_first, _ = cam.project(np.array([[0.0, -2.0, 1.6]]), 0)
    uv_mid, _ = cam.project(np.array([[0.0, -2.0, 1.6]]), 3)
    assert uv_first[0, 0] == pytest.approx(640) and uv_mid[0, 0] > 640 + 50  # turning left: world slides right


def test_aria_preset_and_overrides():
    cam = first_person_camera(np.zeros((1, 3)), [[0, -1, 0]], [[0, 0, 1]], preset="aria")
    assert cam.fov_x_deg == pytest.approx(110.0) and cam.width == cam.height
    cam = first_person_camera(np.zeros((1, 3)), [[0, -1, 0]], [[0, 0, 1]], preset="aria", width=320, height=240)
    assert (cam.width, cam.height) == (320, 240) and cam.fov_x_deg == pytest.approx(110.0)
    with pytest.raises(ValueError, match="unknown first-person preset"):
        first_person_camera(np.zeros((1, 3)), [[0, -1, 0]], [[0, 0, 1]], preset="quest")
    with pytest.raises(ValueError, match="zero-length"):
        first_person_camera(np.zeros((1, 3)), [[0, 0, 1]], [[0, 0, 1]])


def test_head_frame_from_eyes():
    left = np.array([[0.03, -0.1, 1.6]])
    right = np.array([[-0.03, -0.1, 1.6]])
    p, f, u = head_frame_from_eyes(left, right, [[0, 0.1, 1.0]])  # tilted up vector is re-orthogonalised
    np.testing.assert_allclose(p, [[0, -0.1, 1.6]])
    np.testing.assert_allclose(f[0, 0], 0, atol=1e-12)
    assert f[0, 1] < -0.99 and abs(np.dot(f[0], u[0])) < 1e-12


def test_first_person_sits_ahead_of_the_eyes_and_pitches_down():
    pos, fwd, up = np.array([[0.0, 0.0, 1.6]]), np.array([[0.0, -1.0, 0.0]]), np.array([[0.0, 0.0, 1.0]])
    cam = first_person_camera(pos, fwd, up, preset="aria", pitch_deg=30.0)
    ahead = FIRST_PERSON_PRESETS["aria"]["ahead"]
    np.testing.assert_allclose(cam.cam_to_world[0, :3, 3], [0.0, -ahead, 1.6], atol=1e-12)  # along the face
    axis = cam.cam_to_world[0, :3, 2]
    np.testing.assert_allclose(axis, [0.0, -np.cos(np.radians(30)), -np.sin(np.radians(30))], atol=1e-12)
    tilted = first_person_camera(pos, fwd, [[0.0, -0.4, 1.0]], preset="aria", pitch_deg=30.0)  # up not orthogonal
    np.testing.assert_allclose(tilted.world_to_cam, cam.world_to_cam, atol=1e-12)


def test_anny_first_person_camera_is_outside_the_head():
    """At the eyes' midpoint the camera is inside Anny's head (it then sees the inside of the head
    and neck, and culling the head left torn sheets of shoulder in view); the preset's mount puts it
    in front of the face, for several body shapes and a head turned and bent down."""
    pytest.importorskip("anny")
    import torch
    import trimesh

    from saga.body.model import BODY_BONES, BodyParams, default_body
    from scenes.placement import sample_phenotype

    bm = default_body()
    rng = np.random.default_rng(3)
    B = 4
    p = BodyParams.zeros(B).replace(phenotype=torch.as_tensor(np.stack([sample_phenotype(rng) for _ in range(B)]),
                                                              dtype=torch.float32))
    pose = p.body_pose.clone()
    for name, aa in (("neck01", (0.5, 0.0, 0.3)), ("head", (0.4, 0.2, 0.0))):
        pose[1:, BODY_BONES.index(name)] = torch.tensor(aa)
    p = p.replace(body_pose=pose)
    with torch.no_grad():
        out = bm(p, full=True)
    labels = list(bm.bone_labels)
    pos, fwd, up = anny_head_frames(out.bone_poses.numpy(), labels)
    eyes = pos.copy()
    cam = first_person_camera(pos, fwd, up, preset="aria", pitch_deg=25.0)
    faces = bm.faces.numpy()
    for b in range(B):
        mesh = trimesh.Trimesh(out.vertices[b].numpy().astype(np.float64), faces, process=False)
        inside_at_eyes, at_cam = trimesh.proximity.signed_distance(mesh, np.stack([eyes[b], cam.cam_to_world[b, :3, 3]]))
        assert inside_at_eyes > 0  # trimesh: positive inside
        assert at_cam < -cam.near  # outside, farther from the skin than the near clip


def test_third_person_keeps_targets_in_frame():
    rng = np.random.default_rng(0)
    T = 20
    body = rng.normal(size=(T, 300, 3)) * [0.2, 0.15, 0.4] + [0, 0, 0.9]
    body[:, :, 0] += np.linspace(0, 0.8, T)[:, None]  # walks 0.8 m
    obj = np.tile([[0.9, -0.3, 1.2]], (T, 1, 1))
    targets = np.concatenate([body, obj], 1)
    for seed in range(10):
        for orbit in (False, True):
            cam = third_person_camera(np.random.default_rng(seed), targets, 640, 480, orbit=orbit)
            assert cam.world_to_cam.shape == (T, 4, 4)
            eyes = cam.cam_to_world[:, :3, 3]
            centre = 0.5 * (targets.reshape(-1, 3).min(0) + targets.reshape(-1, 3).max(0))
            d = np.linalg.norm(eyes - centre, axis=1)
            np.testing.assert_allclose(d, d[0], rtol=1e-9)
            el = np.degrees(np.arcsin((eyes[:, 2] - centre[2]) / d))
            assert np.all((el >= 10 - 1e-9) & (el <= 35 + 1e-9))
            for t in range(T):
                uv, z = cam.project(targets[t], t)
                assert np.all(z > cam.near)
                assert np.all((uv >= 0) & (uv <= [640, 480]))
            moved = np.linalg.norm(eyes[T // 2] - eyes[0])
            assert (moved > 0.5) if orbit else (moved < 1e-9)


def test_third_person_reproducible_and_box_targets():
    box = np.array([[-0.5, -0.5, 0.0], [0.5, 0.5, 1.8]])
    a = third_person_camera(np.random.default_rng(4), box, num_frames=5)
    b = third_person_camera(np.random.default_rng(4), box, num_frames=5)
    c = third_person_camera(np.random.default_rng(5), box, num_frames=5)
    assert a.world_to_cam.shape == (5, 4, 4)
    np.testing.assert_array_equal(a.world_to_cam, b.world_to_cam)
    assert not np.allclose(a.world_to_cam, c.world_to_cam)
    with pytest.raises(ValueError, match="targets must be"):
        third_person_camera(np.random.default_rng(0), np.zeros((2, 2)))
