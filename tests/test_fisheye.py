"""The equidistant fisheye lens (render.camera, render.fisheye): projection and unprojection are each
other's inverse, the label passes are exact under it (depth and segmentation of a known plane, points
projected onto the pixels whose label rays hit them), the Mitsuba sensor plugin shoots the label rays,
the RGB silhouette follows the segmentation, and config, annotations, COCO, the dataset reader and
USD carry the lens."""
from __future__ import annotations

import json

import numpy as np
import pytest

from render.camera import (
    PINHOLE, Lens, camera_rays, fisheye_intrinsics, fisheye_lens, in_view, intrinsics_from_fov, look_at,
    pixel_rays, project, unproject,
)
from scenes.scene import SEGMENT_IDS, AnimatedScene, Camera, Light, MeshTrack

W, H = 80, 60
FOV = 150.0


def _fisheye_cam(E, w=W, h=H, fov=FOV, name="fe", T=1):
    return Camera(name, w, h, fisheye_intrinsics(w, h, fov), np.repeat(np.asarray(E)[None], T, 0),
                  lens=fisheye_lens(fov))


def _dirs(n, max_angle, rng):
    theta = rng.uniform(0, max_angle, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1)


# -- the model --------------------------------------------------------------------------------------------
def test_fisheye_round_trip_and_known_pixels():
    rng = np.random.default_rng(0)
    lens = fisheye_lens(FOV)
    K = fisheye_intrinsics(W, H, FOV)
    assert lens.max_angle_deg == 75.0 and K[0, 0] == pytest.approx((W / 2) / np.radians(75.0))
    d = _dirs(2000, np.radians(74.9), rng)
    pts = d * rng.uniform(0.1, 10.0, (len(d), 1))
    uv, z = project(K, lens, pts)
    np.testing.assert_allclose(z, pts[:, 2])
    d2, valid = unproject(K, lens, uv)
    assert valid.all()
    np.testing.assert_allclose(d2, d, atol=1e-12)
    # pixel -> ray -> pixel, anywhere inside the image circle, also with fx != fy and an off-centre point
    K2 = K.copy()
    K2[1, 1] *= 1.1
    K2[:2, 2] += (3.3, -2.1)
    uv0 = rng.uniform(0, [W, H], (2000, 2))
    d3, valid = unproject(K2, lens, uv0)
    assert 0.5 < valid.mean() < 1.0
    np.testing.assert_allclose(project(K2, lens, d3[valid] * 2.5)[0], uv0[valid], atol=1e-9)
    # equidistant: the radius from the principal point is f * theta; the circle's edge at the image's sides
    for theta_deg, r in ((0.0, 0.0), (30.0, K[0, 0] * np.radians(30.0)), (75.0, W / 2)):
        t = np.radians(theta_deg)
        uv, _ = project(K, lens, np.array([[np.sin(t), 0.0, np.cos(t)], [0.0, -np.sin(t), np.cos(t)]]))
        np.testing.assert_allclose(uv, [[W / 2 + r, H / 2], [W / 2, H / 2 - r]], atol=1e-9)
    cam = _fisheye_cam(np.eye(4))
    assert cam.fisheye and cam.fov_x_deg == pytest.approx(FOV)
    # the pinhole is unchanged
    Kp = intrinsics_from_fov(W, H, 60.0)
    pts = _dirs(100, np.radians(20), rng) * 3.0
    uvp, _ = project(Kp, PINHOLE, pts)
    np.testing.assert_allclose(uvp, (pts[:, :2] / pts[:, 2:]) @ Kp[:2, :2].T + Kp[:2, 2])
    np.testing.assert_allclose(project(Kp, None, pts)[0], uvp)
    np.testing.assert_allclose(camera_rays(Kp, W, H)[0], camera_rays(Kp, W, H, PINHOLE)[0])


def test_fisheye_matches_opencv_fisheye_with_zero_distortion():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(1)
    K = fisheye_intrinsics(W, H, FOV)
    pts = _dirs(200, np.radians(74.0), rng) * 2.0
    uv_cv, _ = cv2.fisheye.projectPoints(pts[:, None].astype(np.float64), np.zeros(3), np.zeros(3), K, np.zeros(4))
    np.testing.assert_allclose(project(K, fisheye_lens(FOV), pts)[0], uv_cv[:, 0], atol=1e-6)


def test_fisheye_image_circle_and_in_view():
    lens, K = fisheye_lens(FOV), fisheye_intrinsics(W, H, FOV)
    d, cos = camera_rays(K, W, H, lens)
    has_ray = (cos > 0).reshape(H, W)
    # corners and the top and bottom rows' ends are outside the circle; the centre rows reach the sides
    assert not has_ray[0, 0] and not has_ray[-1, -1] and not has_ray[0, W // 2 - 30]
    assert has_ray[H // 2, 0] and has_ray[H // 2, W - 1] and has_ray[0, W // 2]
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    # a point at 80 deg lands inside the image rectangle (a corner region) but on no ray's pixel
    t = np.radians(80.0)
    p = np.array([[np.sin(t) * np.cos(np.pi / 5), np.sin(t) * np.sin(np.pi / 5), np.cos(t)]])
    uv, z = project(K, lens, p)
    assert 0 <= uv[0, 0] < W and 0 <= uv[0, 1] < H
    assert not in_view(uv, z, K, lens, W, H)[0]
    # every pixel centre with a ray is in view; behind the camera never
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    uvc = np.stack([u.ravel(), v.ravel()], 1)
    np.testing.assert_array_equal(in_view(uvc, np.ones(len(uvc)), K, lens, W, H), cos > 0)
    assert not in_view(np.array([[W / 2, H / 2]]), np.array([-1.0]), K, lens, W, H)[0]
    with pytest.raises(ValueError):
        Lens("fisheye", 95.0)
    with pytest.raises(ValueError):
        Lens("orthographic")
    assert Lens.from_json(fisheye_lens(FOV).to_json()) == fisheye_lens(FOV)
    assert Lens.from_json(None) == PINHOLE and Lens.from_json({"model": "pinhole"}) == PINHOLE


# -- rendering ---------------------------------------------------------------------------------------------
def _plane_scene(E, with_box=True):
    """A 40 m ground square at z = 0 and a box (object) on it, seen by a fisheye camera E."""
    g = 20.0
    ground = MeshTrack("ground", np.array([[0, 1, 2], [0, 2, 3]], np.int32),
                       np.array([[-g, -g, 0], [g, -g, 0], [g, g, 0], [-g, g, 0]], np.float32), segment="ground")
    meshes = [ground]
    if with_box:
        import trimesh

        b = trimesh.creation.box(extents=(0.4, 0.3, 0.3))
        b.apply_translation((0.05, 0.1, 0.15))
        meshes.append(MeshTrack("box", b.faces.astype(np.int32), b.vertices.astype(np.float32), segment="object"))
    return AnimatedScene(fps=30, num_frames=1, meshes=meshes, cameras=[_fisheye_cam(E)],
                         lights=[Light("env", intensity=1.0)])


def test_fisheye_labels_exact_on_a_known_plane():
    from render.mitsuba_renderer import Renderer

    h = 1.2
    E = look_at((0.0, 0.0, h), (0.0, 1.0, h - 0.4))  # looking ahead, 22 deg down: the horizon is in the circle
    scene = _plane_scene(E, with_box=False)
    r = Renderer(scene, resolution=(W, H), spp=1, add_ground=False)
    lab = r.labels("fe")
    o, d, cos = pixel_rays(r.K["fe"], E, W, H, lens=r.lens["fe"])
    has_ray = cos > 0
    down = d[:, 2] < -1e-3
    hits = has_ray & down
    # depth: planar depth of the plane's analytic hit; segmentation ground exactly there
    s = np.where(hits, h / np.where(down, -d[:, 2], 1.0), 0.0)
    far = s > 30.0  # past the square's edge at grazing angles
    exp_depth = np.where(hits & ~far, s * cos, 0.0).reshape(H, W)
    seg = lab["segmentation"].ravel()
    near = (hits & (s < 15.0))
    assert near.sum() > 0.3 * W * H
    np.testing.assert_array_equal(seg[near], SEGMENT_IDS["ground"])
    np.testing.assert_array_equal(seg[~has_ray | ~down], 0)  # above the horizon and outside the circle
    np.testing.assert_allclose(lab["depth"].ravel()[near], exp_depth.ravel()[near], rtol=2e-5)
    assert (lab["depth"].ravel()[~has_ray] == 0).all() and (lab["instance"].ravel()[~has_ray] == -1).all()
    # a point projected with the fisheye lands on the pixel whose label ray hits it: the label's hit
    # points project back to their pixel centres, and random plane points land on pixels whose
    # label (ray hit) is within that pixel's footprint of them
    i = np.nonzero(near)[0]
    q = o + d[i] * (lab["depth"].ravel()[i] / cos[i])[:, None]
    uv, z = scene.cameras[0].project(q, 0)
    centres = np.stack([i % W + 0.5, i // W + 0.5], 1)
    np.testing.assert_allclose(uv, centres, atol=2e-3)
    rng = np.random.default_rng(2)
    P = np.c_[rng.uniform(-3, 3, 500), rng.uniform(0.2, 6, 500), np.zeros(500)]
    uv, z = scene.cameras[0].project(P, 0)
    ok = in_view(uv, z, r.K["fe"], r.lens["fe"], W, H)
    assert ok.sum() > 300
    pix = np.floor(uv[ok]).astype(int)
    k = pix[:, 1] * W + pix[:, 0]
    assert (seg[k] == SEGMENT_IDS["ground"]).all()
    hit = o + d[k] * (lab["depth"].ravel()[k] / cos[k])[:, None]
    footprint = np.linalg.norm(P[ok] - o, axis=1) * np.radians(FOV / 2) / (W / 2) / np.abs(d[k, 2])  # m per px
    assert (np.linalg.norm(hit - P[ok], axis=1) < 1.5 * footprint).all()


def test_fisheye_sensor_rays_are_the_label_rays():
    import mitsuba as mi

    from render.mitsuba_renderer import Renderer

    E = look_at((0.3, -0.2, 1.0), (0.0, 0.0, 0.0), up=(0, 1, 0))
    r = Renderer(_plane_scene(E), resolution=(W, H), spp=1)
    sensor = r._sensors["fe"]
    assert "saga_fisheye" in str(sensor) or "Fisheye" in str(sensor)
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    pos = mi.Point2f(mi.Float((u.ravel() / W).astype(np.float32)), mi.Float((v.ravel() / H).astype(np.float32)))
    o_ref, d_ref, cos = pixel_rays(r.K["fe"], E, W, H, lens=r.lens["fe"])
    for fn in (sensor.sample_ray, sensor.sample_ray_differential):
        ray, weight = fn(mi.Float(0.0), mi.Float(0.5), pos, mi.Point2f(0.5, 0.5))
        d = np.array(ray.d).T
        w = np.array(weight)[0]
        has_ray = cos > 0
        np.testing.assert_array_equal(w > 0, has_ray)
        np.testing.assert_allclose(d[has_ray], d_ref[has_ray], atol=2e-6)
        o = np.array(ray.o).T.reshape(-1, 3)  # one origin (a literal) or one per ray
        np.testing.assert_allclose(o, np.broadcast_to(o_ref, o.shape), atol=1e-6)
    # the sensor follows the camera through set_frame's to_world updates
    scene2 = _plane_scene(E)
    E2 = look_at((0.5, -0.5, 1.5), (0.0, 0.0, 0.0), up=(0, 1, 0))
    scene2.cameras[0].world_to_cam = np.stack([E, E2])
    scene2.num_frames = 2
    for m in scene2.meshes:
        m.vertices = np.repeat(np.asarray(m.vertices)[None], 2, 0) if np.ndim(m.vertices) == 2 else m.vertices
    r2 = Renderer(scene2, resolution=(W, H), spp=1)
    r2.set_frame(1)
    ray, _ = r2._sensors["fe"].sample_ray(mi.Float(0.0), mi.Float(0.5), pos, mi.Point2f(0.5, 0.5))
    o2, d2, _ = pixel_rays(r2.K["fe"], E2, W, H, lens=r2.lens["fe"])
    np.testing.assert_allclose(np.array(ray.d).T[cos > 0], d2[cos > 0], atol=2e-6)


def test_fisheye_sensor_reuses_its_kernel_across_poses():
    """A new camera pose must not compile a new rendering kernel (a literal to_world did: ~1 s a frame)."""
    import drjit as dr

    from render.mitsuba_renderer import Renderer

    E = look_at((0.6, -0.5, 0.9), (0.0, 0.1, 0.1))
    scene = _plane_scene(E)
    scene.cameras[0].world_to_cam = np.stack([E, look_at((0.5, -0.6, 1.0), (0.0, 0.1, 0.1))])
    scene.num_frames = 2
    r = Renderer(scene, resolution=(40, 30), spp=4)
    if r.scalar:
        pytest.skip("no JIT kernels in the scalar variant")
    r.rgb("fe")
    dr.kernel_history()  # clears it
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        r.set_frame(1)
        r.rgb("fe")
        jit = [k for k in dr.kernel_history() if k["type"] == dr.KernelType.JIT]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert jit and all(k["cache_hit"] for k in jit), jit


def test_fisheye_rgb_silhouette_follows_the_segmentation():
    """The box (black) against the bright environment and ground: RGB pixels mostly covered by the box
    are the segmentation's box pixels, up to the pixels on the mask's edge."""
    from scipy.ndimage import binary_dilation, binary_erosion, distance_transform_edt

    from render.mitsuba_renderer import Renderer

    E = look_at((0.6, -0.5, 0.9), (0.0, 0.1, 0.1))
    scene = _plane_scene(E)
    scene.meshes[0].material.color = (1.0, 1.0, 1.0)  # white ground, black box
    scene.meshes[1].material.color = (0.0, 0.0, 0.0)
    r = Renderer(scene, resolution=(W, H), spp=64, add_ground=False)
    img = r.rgb("fe").mean(2)
    lab = r.labels("fe")
    box = lab["segmentation"] == SEGMENT_IDS["object"]
    assert box.sum() > 100
    _, cos = camera_rays(r.K["fe"], W, H, r.lens["fe"])
    has_ray = (cos > 0).reshape(H, W)
    # black outside the image circle (beyond the Gaussian pixel filter's 2-pixel radius)
    assert (img[distance_transform_edt(~has_ray) > 3] == 0).all()
    bright = np.median(img[has_ray & ~box])
    dark_rgb = img < 0.5 * bright
    edge = binary_dilation(box) & ~binary_erosion(box)
    inside = binary_erosion(has_ray, iterations=2)
    wrong = (dark_rgb != box) & inside
    assert not (wrong & ~edge).any(), np.argwhere(wrong & ~edge)
    assert wrong.sum() <= 0.25 * edge.sum()


# -- config, annotations, COCO, dataset, USD ---------------------------------------------------------------
def test_config_carries_the_lens():
    from synth.config import CameraConfig
    from synth.config_io import from_dict, to_toml

    assert CameraConfig().first_person_lens == "pinhole"
    cfg = from_dict({"cameras": {"first_person_lens": "fisheye", "first_person_fov_deg": 140.0}})
    assert cfg.cameras.first_person_lens == "fisheye" and cfg.cameras.first_person_fov_deg == 140.0
    assert 'first_person_lens = "fisheye"' in to_toml(cfg)
    with pytest.raises(ValueError):
        CameraConfig(first_person_lens="orthographic")
    with pytest.raises(ValueError):
        CameraConfig(first_person_lens="fisheye", first_person_fov_deg=185.0)
    from synth.commands import generate
    import argparse

    p = argparse.ArgumentParser()
    generate.add_arguments(p)
    cfg = generate.config_from_args(p.parse_args(["--first-person-lens", "fisheye", "--first-person-fov", "160"]))
    assert (cfg.cameras.first_person_lens, cfg.cameras.first_person_fov_deg) == ("fisheye", 160.0)


def test_first_person_fisheye_camera():
    from scenes.cameras import first_person_camera

    cam = first_person_camera(np.zeros((1, 3)), [[0, -1, 0]], [[0, 0, 1]], preset="aria", width=320, height=240,
                              lens="fisheye")
    assert cam.fisheye and cam.fov_x_deg == pytest.approx(150.0) and cam.lens.max_angle_deg == 75.0
    cam = first_person_camera(np.zeros((1, 3)), [[0, -1, 0]], [[0, 0, 1]], preset="aria", lens="fisheye",
                              fov_x_deg=120.0)
    assert cam.fov_x_deg == pytest.approx(120.0)
    pin = first_person_camera(np.zeros((1, 3)), [[0, -1, 0]], [[0, 0, 1]], preset="aria")
    assert pin.lens is None and pin.fov_x_deg == pytest.approx(110.0)
    with pytest.raises(ValueError):
        first_person_camera(np.zeros((1, 3)), [[0, -1, 0]], [[0, 0, 1]], lens="spherical")


@pytest.fixture(scope="module")
def fisheye_seq(tmp_path_factory):
    """The toy scene with its first camera a 150-deg fisheye, a COCO keypoint track on it, rendered."""
    pytest.importorskip("pycocotools")
    from render.coco import COCO_KEYPOINTS
    from render.sequence import render_sequence
    from tests.toy_scene import BALL_CENTER, toy_scene

    scene = toy_scene(num_frames=2, width=W, height=H)
    first = scene.camera("first")
    scene.cameras[0] = Camera("first", W, H, fisheye_intrinsics(W, H, FOV), first.world_to_cam, lens=fisheye_lens(FOV))
    rng = np.random.default_rng(3)
    cam_to_world = np.linalg.inv(first.world_to_cam[0])
    # 17 points: along rays at 0..88 deg from the axis, 1.2 m away (some outside the image circle)
    theta = np.radians(np.linspace(0, 88, 17))
    phi = rng.uniform(-np.pi, np.pi, 17)
    dc = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], 1) * 1.2
    kp = dc @ cam_to_world[:3, :3].T + cam_to_world[:3, 3]
    kp[0] = BALL_CENTER + np.array([0, 0, 0.07])
    scene.keypoints["coco"] = (np.repeat(kp[None], 2, 0), list(COCO_KEYPOINTS))
    dst = tmp_path_factory.mktemp("fisheye_seq")
    render_sequence(scene, dst, resolution=(W, H), spp=1, progress=False, contact_view=False, denoise=False)
    return dst, scene


def test_annotations_coco_and_dataset_carry_the_lens(fisheye_seq):
    from render.exr import read_frame_exr
    from synth.dataset import GraspDataset, TorchGraspDataset, collate

    dst, scene = fisheye_seq
    ann = json.loads((dst / "annotations.json").read_text())
    cams = ann["cameras"]
    assert cams["first"]["lens"]["model"] == "fisheye" and cams["first"]["lens"]["max_angle_deg"] == 75.0
    assert cams["third"]["lens"] == {"model": "pinhole"}
    assert "planar" in ann["depth"]
    cam = scene.camera("first")
    lens = Lens.from_json(cams["first"]["lens"])
    K = np.asarray(cams["first"]["K"])
    for t in range(2):
        ex = read_frame_exr(dst / "frames" / "first" / f"{t:04d}.exr")
        for name in ("markers", "coco"):
            a = ann["keypoints"][name]["cameras"]["first"]
            P = np.asarray(ann["keypoints"][name]["world"][t], np.float64)
            uv, z = cam.project(P, t)
            np.testing.assert_allclose(a["uv"][t], uv, atol=2e-3)
            vis = np.asarray(a["visible"][t])
            ok = in_view(uv, z, K, lens, W, H)
            assert not (vis & ~ok).any()  # never visible off the image circle
            # visible ones sit on a pixel whose depth label is at (or behind) them
            for k in np.nonzero(vis)[0]:
                d = ex["depth"][int(uv[k, 1]), int(uv[k, 0])]
                assert d == 0 or z[k] <= d + 0.15
        assert not ann["keypoints"]["coco"]["cameras"]["first"]["visible"][t][-1]  # 88 deg: outside the circle
    coco = json.loads((dst / "annotations_coco.json").read_text())
    imgs = {im["id"]: im for im in coco["images"]}
    people = [a for a in coco["annotations"] if a["category_id"] == 1 and imgs[a["image_id"]]["camera"] == "first"]
    assert people
    kp3 = np.asarray(scene.keypoints["coco"][0], np.float64)
    for a in people:
        t = imgs[a["image_id"]]["frame"]
        kp = np.asarray(a["keypoints"], np.float64).reshape(-1, 3)
        uv, z = cam.project(kp3[t], t)
        ok = in_view(uv, z, K, lens, W, H)
        labelled = kp[:, 2] > 0
        assert labelled.any() and not (labelled & ~ok).any() and not ok[-1]
        np.testing.assert_allclose(kp[labelled, :2], uv[labelled], atol=6e-3)
    ds = GraspDataset(dst, cameras=["first"])
    item = ds[0]
    assert item["lens"]["model"] == "fisheye" and Lens.from_json(item["lens"]) == fisheye_lens(FOV)
    depth, seg = item["depth"], item["segmentation"]
    _, cos = camera_rays(item["K"], W, H, Lens.from_json(item["lens"]))
    assert (depth.ravel()[cos == 0] == 0).all() and (seg.ravel()[cos == 0] == 0).all()
    batch = collate([TorchGraspDataset(dst, cameras=["first"])[i] for i in range(2)])
    assert [b["model"] for b in batch["lens"]] == ["fisheye", "fisheye"]


def test_usd_records_the_lens(tmp_path):
    pytest.importorskip("pxr")
    from pxr import Usd

    from scenes.usd_export import export_usd
    from tests.toy_scene import toy_scene

    scene = toy_scene(num_frames=2, width=W, height=H)
    first = scene.camera("first")
    scene.cameras[0] = Camera("first", W, H, fisheye_intrinsics(W, H, FOV), first.world_to_cam, lens=fisheye_lens(FOV))
    path = export_usd(scene, tmp_path / "scene.usda", mode="points")
    stage = Usd.Stage.Open(str(path))
    fe = stage.GetPrimAtPath("/World/Cameras/first")
    assert fe.GetAttribute("saga:lens").Get() == "fisheye_equidistant"
    assert fe.GetAttribute("saga:lensMaxAngleDeg").Get() == pytest.approx(75.0)
    np.testing.assert_allclose(np.asarray(fe.GetAttribute("saga:K").Get()), scene.camera("first").K)
    assert stage.GetPrimAtPath("/World/Cameras/third").GetAttribute("saga:lens").Get() == "pinhole"


def test_synth_render_lens_flags_reach_load_scene(monkeypatch, tmp_path):
    import argparse

    import synth.sequence_io
    from synth.commands import render

    seen = []

    def fake(seq_dir, **kw):
        seen.append(kw)
        raise ValueError("stop here")

    monkeypatch.setattr(synth.sequence_io, "load_scene", fake)
    (tmp_path / "motion.npz").write_bytes(b"")
    p = argparse.ArgumentParser()
    render.add_arguments(p)
    assert render.run(p.parse_args([str(tmp_path), "--first-person-lens", "fisheye"])) == 1
    assert seen[-1]["mount"] == {"first_person_lens": "fisheye", "first_person_fov_deg": None}
    assert render.run(p.parse_args([str(tmp_path), "--first-person-lens", "fisheye", "--first-person-fov", "140"])) == 1
    assert seen[-1]["mount"] == {"first_person_lens": "fisheye", "first_person_fov_deg": 140.0}
    assert render.run(p.parse_args([str(tmp_path)])) == 1
    assert "mount" not in seen[-1]  # the sequence's recorded lens
