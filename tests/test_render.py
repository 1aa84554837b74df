"""Tiny Mitsuba renders (64x48, 4 spp) of tests.toy_scene: camera convention, label passes, EXR."""
import json

import numpy as np
import pytest

from render.camera import intrinsics_from_fov, look_at, pixel_rays
from render.exr import CHANNELS, read_exr, read_frame_exr
from render.mitsuba_renderer import Renderer, triangle_segments
from render.sequence import render_sequence
from scenes.scene import SEGMENT_IDS, MeshTrack
from tests.toy_scene import BALL_CENTER, BODY_XY, toy_scene

W, H = 64, 48
BODY_IDS = {SEGMENT_IDS[k] for k in ("body", "left_hand", "right_hand")}


@pytest.fixture(scope="module")
def scene():
    return toy_scene(num_frames=3, width=W, height=H)


@pytest.fixture(scope="module")
def renderer(scene):
    return Renderer(scene, resolution=(W, H), spp=4, seed=0)


@pytest.fixture(scope="module")
def seq(scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("seq")
    timings = render_sequence(scene, out, resolution=(W, H), spp=4, progress=False, contact_view=False)
    return out, timings


def pixel_of(scene, cam, point, t=0):
    uv, z = scene.camera(cam).project(np.asarray(point, np.float64)[None], t)
    return int(uv[0, 1]), int(uv[0, 0]), float(z[0])  # row, col, depth


def test_sensor_matches_opencv_projection(renderer, scene):
    """Mitsuba's sensor ray through the pixel where OpenCV projects a point passes through that point,
    also with an off-centre principal point."""
    import mitsuba as mi

    for cam in ("first", "third"):
        c = scene.camera(cam)
        uv, _ = c.project(BALL_CENTER[None], 0)
        ray, _ = renderer._sensors[cam].sample_ray(0.0, 0.5, mi.Point2f(float(uv[0, 0] / W), float(uv[0, 1] / H)),
                                                    mi.Point2f(0.5, 0.5))
        o, d = np.array(ray.o).ravel(), np.array(ray.d).ravel()
        eye = c.cam_to_world[0][:3, 3]  # rays start on the near plane, on the line from the eye
        to_p = BALL_CENTER - eye
        np.testing.assert_allclose(d, to_p / np.linalg.norm(to_p), atol=1e-5)
        np.testing.assert_allclose(np.cross(o - eye, d), 0, atol=1e-5)

    s = toy_scene(1, W, H)
    K = intrinsics_from_fov(W, H, 50.0)
    K[0, 2], K[1, 2] = 40.0, 18.0  # off centre
    s.cameras[1].K = K
    r = Renderer(s, resolution=(W, H), spp=1)
    P = np.array([[0.3, -0.1, 0.9], [-0.2, 0.3, 0.2]])
    uv, _ = s.camera("third").project(P, 0)
    for p, (u, v) in zip(P, uv):
        ray, _ = r._sensors["third"].sample_ray(0.0, 0.5, mi.Point2f(float(u / W), float(v / H)), mi.Point2f(0.5, 0.5))
        d = np.array(ray.d).ravel()
        eye = s.camera("third").cam_to_world[0][:3, 3]
        np.testing.assert_allclose(d, (p - eye) / np.linalg.norm(p - eye), atol=1e-5)


def test_segmentation_matches_shapes(renderer, scene):
    renderer.set_frame(0)
    lab = renderer.labels("third")
    seg = lab["segmentation"]
    assert seg.shape == (H, W) and seg.dtype == np.int32
    r, c, _ = pixel_of(scene, "third", BALL_CENTER)
    assert seg[r, c] == SEGMENT_IDS["object"]
    r, c, _ = pixel_of(scene, "third", (0.0, 0.0, 0.4))  # front face of the table
    assert seg[r, c] == SEGMENT_IDS["support"]
    r, c, _ = pixel_of(scene, "third", (BODY_XY[0], BODY_XY[1] - 0.18, 1.2))  # upper body, centre
    assert seg[r, c] == SEGMENT_IDS["body"]
    assert seg[0, 0] == SEGMENT_IDS["background"] and seg[-1, 0] == SEGMENT_IDS["ground"]
    assert {SEGMENT_IDS["left_hand"], SEGMENT_IDS["right_hand"]} <= set(np.unique(seg).tolist())
    # no label pass sees the area light: ground/background only where no mesh
    assert set(np.unique(seg).tolist()) <= set(SEGMENT_IDS.values())
    # contact maps only on their own segments
    assert np.all(lab["contact_object"][seg != SEGMENT_IDS["object"]] == 0)
    assert np.all(lab["contact_body"][~np.isin(seg, list(BODY_IDS))] == 0)
    first = renderer.labels("first")  # looks at the ball from the body's side, where its contact is
    obj = first["segmentation"] == SEGMENT_IDS["object"]
    assert first["contact_object"][obj].max() > 0.9 and first["contact_object"][obj].min() < 0.1
    assert np.all(first["contact_object"][~obj] == 0)


def test_triangle_segments_majority():
    m = MeshTrack("m", np.array([[0, 1, 2], [1, 2, 3], [0, 2, 4]], np.int32), np.zeros((5, 3), np.float32),
                  segment="body", vertex_segments=np.array([6, 6, 4, 4, 5]))
    assert triangle_segments(m).tolist() == [6, 4, 4]  # [6,6,4] -> 6, [6,4,4] -> 4, three-way tie -> body


def test_planar_depth_of_ground_is_analytic(renderer, scene):
    renderer.set_frame(0)
    lab = renderer.labels("third")
    ground = lab["segmentation"] == SEGMENT_IDS["ground"]
    assert ground.sum() > 100
    cam = scene.camera("third")
    o, d, _ = pixel_rays(cam.K, cam.world_to_cam[0], W, H)
    s = -o[2] / d[:, 2]  # ray parameter where z = 0
    P = o + s[:, None] * d
    z_cam = (P @ cam.world_to_cam[0][:3, :3].T + cam.world_to_cam[0][:3, 3])[:, 2].reshape(H, W)
    np.testing.assert_allclose(lab["depth"][ground], z_cam[ground], rtol=1e-4)
    # planar depth, not the ray distance (they differ off-axis)
    assert not np.allclose(lab["depth"][ground], s.reshape(H, W)[ground], rtol=1e-3)
    np.testing.assert_allclose(lab["normal"][ground], np.tile([0, 0, 1.0], (ground.sum(), 1)), atol=1e-4)
    assert np.all(lab["depth"][lab["segmentation"] == 0] == 0)


def test_rigid_object_moves_between_frames(renderer, scene):
    """Per-frame updates through mi.traverse: the ball (lifted 5 cm) changes its depth at a fixed pixel."""
    top = scene.keypoints["markers"][0][:, 1]
    renderer.set_frame(2)
    lab2 = renderer.labels("first")
    r, c, z = pixel_of(scene, "first", top[2], t=2)
    assert lab2["segmentation"][r, c] == SEGMENT_IDS["object"]
    renderer.set_frame(0)
    lab0 = renderer.labels("first")
    assert not np.array_equal(lab0["depth"], lab2["depth"])


def test_rgb_deterministic_and_plausible(renderer):
    renderer.set_frame(1)
    a = renderer.rgb("third")
    b = renderer.rgb("third")
    np.testing.assert_allclose(a, b, atol=1e-5)  # same seed (splat order may differ in the last bits)
    renderer.seed += 1
    try:
        c = renderer.rgb("third")
    finally:
        renderer.seed -= 1
    assert np.abs(a - c).max() > 1e-3  # another seed, other noise
    assert a.shape == (H, W, 3) and np.isfinite(a).all() and 0.05 < a.mean() < 2.0
    lab = renderer.labels("third")
    obj = lab["segmentation"] == SEGMENT_IDS["object"]
    assert a[obj][:, 0].mean() > a[obj][:, 2].mean()  # the red ball renders red


def test_sequence_outputs(seq, scene):
    out, timings = seq
    for cam in ("first", "third"):
        for t in range(3):
            assert (out / "frames" / cam / f"{t:04d}.exr").is_file()
            assert (out / "rgb" / cam / f"{t:04d}.png").is_file()
    ch = read_exr(out / "frames" / "third" / "0001.exr")
    assert set(CHANNELS) == set(ch)
    assert ch["depth.Z"].dtype == np.float32 and ch["depth.Z"].shape == (H, W)
    fr = read_frame_exr(out / "frames" / "third" / "0001.exr")
    r = Renderer(scene, resolution=(W, H), spp=4)
    r.set_frame(1)
    lab = r.labels("third")
    np.testing.assert_array_equal(fr["depth"], lab["depth"])
    np.testing.assert_array_equal(fr["segmentation"], lab["segmentation"])
    ann = json.loads((out / "annotations.json").read_text())
    assert ann["segmentation_ids"] == SEGMENT_IDS
    assert np.allclose(ann["cameras"]["third"]["K"], scene.camera("third").K)
    assert np.array(ann["cameras"]["first"]["world_to_cam"]).shape == (3, 4, 4)
    assert np.allclose(ann["object_pose"]["ball"], scene.mesh("ball").transforms)
    assert ann["contact"]["ball"]["vertices_above_0.5"][0] > 0
    assert timings["frames"] == 3 and timings["total_s"] > 0


def test_keypoints_land_on_expected_segments(seq, scene):
    out, _ = seq
    ann = json.loads((out / "annotations.json").read_text())
    kp = ann["keypoints"]["markers"]
    assert kp["names"] == ["body_front", "ball_top", "head_top"]
    for cam, idx, segs in (("third", 0, BODY_IDS), ("first", 1, {SEGMENT_IDS["object"]})):
        for t in range(3):
            u, v = kp["cameras"][cam]["uv"][t][idx]
            assert kp["cameras"][cam]["visible"][t][idx]
            fr = read_frame_exr(out / "frames" / cam / f"{t:04d}.exr")
            assert int(fr["segmentation"][int(v), int(u)]) in segs
            exp_uv, _ = scene.camera(cam).project(np.asarray(scene.keypoints["markers"][0][t, idx:idx + 1], float), t)
            np.testing.assert_allclose([u, v], exp_uv[0], atol=1e-2)


def test_keypoint_occlusion():
    """A point behind the table (seen from the third camera) is not visible; in front it is."""
    from render.sequence import keypoint_visibility

    depth = np.full((4, 4), 2.0, np.float32)
    uv = np.array([[1.5, 1.5], [1.5, 1.5], [9.0, 1.0], [1.0, 1.0]])
    z = np.array([2.01, 2.5, 1.0, -1.0])
    assert keypoint_visibility(uv, z, depth, 0.02).tolist() == [True, False, False, False]


def test_contact_view(scene, tmp_path):
    from render.contact_view import contact_colors, render_contact_view

    assert render_contact_view(scene, tmp_path, views=2, resolution=(32, 32), spp=2)
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["0000.png", "0001.png"]
    col = contact_colors(np.array([0.0, 1.0]))
    assert col.shape == (2, 3) and col[1].sum() > col[0].sum()


def test_egocentric_camera_hides_the_head():
    """A first-person camera inside the head sees the inside of the body unless the head is culled."""
    s = toy_scene(2, W, H)
    eye = (BODY_XY[0], BODY_XY[1], 1.45)  # inside the capsule's top
    s.cameras[0].world_to_cam = np.repeat(look_at(eye, BALL_CENTER)[None], 2, 0)
    seen = Renderer(s, resolution=(W, H), spp=1, hide_head={}).labels("first")
    assert np.all(np.isin(seen["segmentation"], list(BODY_IDS))) and seen["depth"].max() < 0.7  # ball: 0.86 m
    r = Renderer(s, resolution=(W, H), spp=1, hide_head={"first": 0.3})
    for t in (0, 1):
        r.set_frame(t)
        third_before = r.labels("third")
        lab = r.labels("first")
        assert SEGMENT_IDS["object"] in lab["segmentation"] and SEGMENT_IDS["support"] in lab["segmentation"]
        # culling is undone for the other cameras
        np.testing.assert_array_equal(r.labels("third")["segmentation"], third_before["segmentation"])
        assert r.labels("third")["segmentation"][pixel_of(s, "third", (BODY_XY[0], BODY_XY[1] - 0.18, 1.3))[:2]] \
            == SEGMENT_IDS["body"]


def test_egocentric_camera_culls_back_faces_inside_the_body():
    """Beyond the head radius, a camera inside the body still sees through it: the body triangles
    facing away from the camera (the inside of the capsule) are dropped for that camera only."""
    s = toy_scene(1, W, H)
    eye = (BODY_XY[0], BODY_XY[1], 1.2)  # deep inside the capsule
    s.cameras[0].world_to_cam = look_at(eye, BALL_CENTER)[None]
    r = Renderer(s, resolution=(W, H), spp=1, hide_head={"first": 0.01})  # the radius culls nothing here
    lab = r.labels("first")
    assert SEGMENT_IDS["object"] in lab["segmentation"]
    assert r.labels("third")["segmentation"][pixel_of(s, "third", (BODY_XY[0], BODY_XY[1] - 0.18, 1.3))[:2]] \
        == SEGMENT_IDS["body"]  # the third camera still sees the whole body


def test_scalar_fallback_matches_llvm_labels(monkeypatch):
    """If the llvm variant's probe fails, the renderer warns and falls back to scalar_rgb, whose
    (per-ray) label passes agree with the vectorised llvm ones."""
    import mitsuba as mi

    import render.mitsuba_renderer as mr

    s = toy_scene(1, 32, 24)
    ref = Renderer(s, resolution=(32, 24), spp=1, variant="llvm_ad_rgb").labels("third")
    monkeypatch.setattr(mr, "_VARIANT", None)
    monkeypatch.delenv("SYNTH_MITSUBA_VARIANT", raising=False)
    monkeypatch.setattr(mr, "_probe", lambda variant: (False, "simulated failure"))
    try:
        with pytest.warns(RuntimeWarning, match="falling back"):
            r = Renderer(s, resolution=(32, 24), spp=1)
        assert r.variant == "scalar_rgb"
        lab = r.labels("third")
        img = r.rgb("third")
    finally:
        mi.set_variant("llvm_ad_rgb")
    assert img.shape == (24, 32, 3) and np.isfinite(img).all()
    same = lab["segmentation"] == ref["segmentation"]
    assert same.mean() > 0.99  # ties on silhouettes may differ
    np.testing.assert_allclose(lab["depth"][same], ref["depth"][same], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(lab["contact_body"][same], ref["contact_body"][same], atol=1e-4)


def test_textured_object_uses_its_uvs(tmp_path):
    """A quad textured red on the left (u < 0.5) and blue on the right renders those colours there."""
    from PIL import Image

    from scenes.scene import AnimatedScene, Camera, Light, Material

    tex = np.zeros((8, 8, 3), np.uint8)
    tex[:, :4] = (255, 0, 0)
    tex[:, 4:] = (0, 0, 255)
    Image.fromarray(tex).save(tmp_path / "tex.png")
    V = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    quad = MeshTrack("quad", np.array([[0, 1, 2], [0, 2, 3]], np.int32), V, segment="object",
                     uvs=np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32),
                     material=Material(texture=str(tmp_path / "tex.png")))
    K = intrinsics_from_fov(W, H, 60.0)
    cam = Camera("top", W, H, K, look_at((0, 0, 2.0), (0, 0, 0), up=(0, 1, 0))[None])
    s = AnimatedScene(fps=30, num_frames=1, meshes=[quad], cameras=[cam], lights=[Light("env", intensity=1.0)])
    img = Renderer(s, resolution=(W, H), spp=4, add_ground=False).rgb("top")
    r, c_left, _ = pixel_of(s, "top", (-0.5, 0.0, 0.0))
    _, c_right, _ = pixel_of(s, "top", (0.5, 0.0, 0.0))
    assert img[r, c_left, 0] > 0.5 and img[r, c_left, 2] < 0.1
    assert img[r, c_right, 2] > 0.5 and img[r, c_right, 0] < 0.1
    # v follows the OBJ convention: v = 1 is the top row of the image
    tex2 = np.zeros((8, 8, 3), np.uint8)
    tex2[:4] = (255, 0, 0)
    tex2[4:] = (0, 0, 255)
    Image.fromarray(tex2).save(tmp_path / "tex2.png")
    quad.material = Material(texture=str(tmp_path / "tex2.png"))
    img = Renderer(s, resolution=(W, H), spp=4, add_ground=False).rgb("top")
    r_top, c, _ = pixel_of(s, "top", (0.0, 0.5, 0.0))  # v = 0.75
    r_bot, _, _ = pixel_of(s, "top", (0.0, -0.5, 0.0))  # v = 0.25
    assert img[r_top, c, 0] > 0.5 and img[r_top, c, 2] < 0.1
    assert img[r_bot, c, 2] > 0.5 and img[r_bot, c, 0] < 0.1


def test_anny_first_person_view_sees_only_the_outside_of_the_body():
    """The head-worn camera of scenes.cameras sits in front of the face, so the default renderer
    (no culling) sees the body from outside: body pixels face the camera. At the eyes' midpoint
    (inside the head) most of them are the inside of the head; culling it (the old default) showed
    torn sheets of the far shoulder through the neck."""
    pytest.importorskip("anny")
    import torch

    from render.camera import pixel_rays
    from saga.body.model import BODY_BONES, BodyParams, default_body
    from scenes.cameras import anny_head_frames, first_person_camera
    from scenes.scene import AnimatedScene, Light

    bm = default_body()
    p = BodyParams.zeros(1)
    pose = p.body_pose.clone()
    for name, aa in (("spine02", (0.6, 0.0, 0.0)), ("neck01", (0.5, 0.0, 0.0)), ("head", (0.4, 0.0, 0.0)),
                     ("upperarm01.R", (0.6, 0.0, 0.0)), ("upperarm01.L", (0.6, 0.0, 0.0))):
        pose[0, BODY_BONES.index(name)] = torch.tensor(aa)  # bent forward, looking down, arms forward
    with torch.no_grad():
        out = bm(p.replace(body_pose=pose), full=True)
    V = out.vertices[0].numpy().astype(np.float32)
    body = MeshTrack("body", bm.faces.numpy().astype(np.int32), V[None], segment="body")
    pos, fwd, up = anny_head_frames(out.bone_poses.numpy(), list(bm.bone_labels))
    fronts = {}
    for ahead in (None, 0.0):
        cam = first_person_camera(pos, fwd, up, preset="aria", width=W, height=H, name="first", pitch_deg=25.0,
                                  ahead=ahead)
        s = AnimatedScene(fps=30, num_frames=1, meshes=[body], cameras=[cam], lights=[Light("env", intensity=1.0)])
        r = Renderer(s, resolution=(W, H), spp=1)
        assert r.hide_head == {}
        lab = r.labels("first")
        _, d, _ = pixel_rays(r.K["first"], cam.world_to_cam[0], W, H)
        hit = np.isin(lab["segmentation"].ravel(), list(BODY_IDS))
        assert hit.sum() > 0.15 * W * H, hit.sum()  # chest and both arms
        fronts[ahead] = float(np.mean((lab["normal"].reshape(-1, 3)[hit] * d[hit]).sum(1) < 0))
    assert fronts[None] > 0.98, fronts
    assert fronts[0.0] < 0.5, fronts  # the check sees the difference


# -- denoising ---------------------------------------------------------------------------------------------
@pytest.fixture
def fresh_denoiser(monkeypatch):
    """render.denoise's per-process state, reset for the test and restored after it."""
    import render.denoise as dn

    for name in ("_checked", "_ok", "_warned"):
        monkeypatch.setattr(dn, name, False)
    return dn


def test_aov_guides_and_denoised_rgb(scene):
    """The AOV pass gives first-hit albedo and unit shading normals where the labels see a surface; the
    denoised 4-spp image is closer to a 256-spp reference than its noisy input; labels do not change."""
    pytest.importorskip("pyoidn")
    r = Renderer(scene, resolution=(W, H), spp=4, denoise=True)
    assert r.denoise and r.rfilter == "box"
    r.set_frame(0)
    lab = r.labels("third")
    aov = r.rgb_aovs("third")
    hit = lab["segmentation"] > 0
    n = np.linalg.norm(aov["normal"], axis=-1)
    from scipy.ndimage import binary_dilation

    far = ~binary_dilation(hit, iterations=1)  # pixels a sample can only miss (edge pixels mix)
    assert np.median(n[hit]) > 0.99 and far.sum() > 100 and np.all(n[far] < 1e-6)
    ball = lab["segmentation"] == SEGMENT_IDS["object"]
    np.testing.assert_allclose(np.median(aov["albedo"][ball], axis=0), (0.7, 0.15, 0.1), atol=0.02)
    ref = np.mean([r.rgb_aovs("third", spp=16, seed=1000 + i)["color"] for i in range(16)], axis=0)
    den = r.rgb("third")
    assert den.shape == (H, W, 3) and den.dtype == np.float32 and np.isfinite(den).all()
    err = lambda img: float(np.mean((np.clip(img, 0, 1) - np.clip(ref, 0, 1)) ** 2))  # noqa: E731
    assert err(den) < 0.6 * err(aov["color"]), (err(den), err(aov["color"]))
    assert r.denoise_s > 0 and r.aov_s > 0
    plain = Renderer(scene, resolution=(W, H), spp=4)  # labels are the same exact passes either way
    plain.set_frame(0)
    for k, v in plain.labels("third").items():  # (two scene builds: normals may differ in the last bit)
        if k in ("segmentation", "instance"):
            np.testing.assert_array_equal(lab[k], v, err_msg=k)
        else:
            np.testing.assert_allclose(lab[k], v, atol=1e-6, err_msg=k)


def test_missing_denoiser_falls_back_with_one_warning(scene, tmp_path, monkeypatch, fresh_denoiser, caplog):
    import sys

    monkeypatch.setitem(sys.modules, "pyoidn", None)  # `import pyoidn` raises ImportError
    with caplog.at_level("WARNING", logger="render.denoise"):
        r = Renderer(scene, resolution=(W, H), spp=4, denoise=True)
        Renderer(scene, resolution=(W, H), spp=4, denoise=True)
        render_sequence(scene, tmp_path, resolution=(W, H), spp=4, progress=False, contact_view=False, frames=[0])
    assert not r.denoise and r.rfilter == "gaussian"
    np.testing.assert_allclose(r.rgb("third"), Renderer(scene, resolution=(W, H), spp=4).rgb("third"), atol=1e-5)
    recs = [x for x in caplog.records if x.name == "render.denoise"]
    assert len(recs) == 1 and "\n" not in recs[0].getMessage() and "without denoising" in recs[0].getMessage()
    assert "pyoidn" in recs[0].getMessage()
    ann = json.loads((tmp_path / "annotations.json").read_text())
    assert ann["denoised"] is False and ann["denoiser"] is None and ann["pixel_filter"] == "gaussian"


def test_broken_denoiser_falls_back_with_one_warning(scene, monkeypatch, fresh_denoiser, caplog):
    """OIDN that imports but fails on a frame: that frame and the next come back raw, one warning."""
    pytest.importorskip("pyoidn")
    import pyoidn

    r = Renderer(scene, resolution=(W, H), spp=4, denoise=True)
    assert r.denoise

    def boom(*a, **k):
        raise RuntimeError("OIDN filter execution failed (error 1): simulated")

    monkeypatch.setattr(pyoidn, "denoise", boom)
    with caplog.at_level("WARNING", logger="render.denoise"):
        first = r.rgb("third")
        second = r.rgb("third")
        Renderer(scene, resolution=(W, H), spp=4, denoise=True)  # the process has given up on OIDN
    raw = r.rgb_aovs("third")["color"]
    np.testing.assert_allclose(first, raw, atol=1e-5)
    np.testing.assert_allclose(second, raw, atol=1e-5)
    assert not r.denoise
    recs = [x for x in caplog.records if x.name == "render.denoise"]
    assert len(recs) == 1 and "simulated" in recs[0].getMessage() and "\n" not in recs[0].getMessage()


def test_sequence_records_the_denoiser(seq):
    pytest.importorskip("pyoidn")
    out, timings = seq
    ann = json.loads((out / "annotations.json").read_text())
    assert ann["denoised"] is True and ann["pixel_filter"] == "box" and ann["spp"] == 4
    assert ann["denoiser"]["guides"] == ["albedo", "normal"] and ann["denoiser"]["version"]
    assert timings["denoise_s"] > 0 and timings["aov_s"] > 0
    assert (out / "annotations_coco.json").is_file()  # the toy body is no Anny mesh: masks, no keypoints
    coco = json.loads((out / "annotations_coco.json").read_text())
    assert coco["info"]["keypoints_source"].startswith("the body mesh has")
    assert all(a["num_keypoints"] == 0 for a in coco["annotations"] if a["category_id"] == 1)


def test_cli_render_options():
    """synth generate and synth render take --resolution/--spp/--denoise|--no-denoise; the generate
    config (written to config.json, and compared on resume) carries them."""
    import argparse

    from render.sequence import DEFAULT_DENOISE, DEFAULT_RESOLUTION, DEFAULT_SPP
    from synth.commands import generate, render
    from synth.config_io import result_dict

    g = argparse.ArgumentParser()
    generate.add_arguments(g)
    cfg = generate.config_from_args(g.parse_args([]))
    r = cfg.render
    assert (r.resolution, r.spp, r.denoise) == (DEFAULT_RESOLUTION, DEFAULT_SPP, DEFAULT_DENOISE)
    cfg = generate.config_from_args(g.parse_args(["--no-denoise", "--spp", "16", "--resolution", "320x240"]))
    assert cfg.render.denoise is False and (cfg.render.resolution, cfg.render.spp) == ((320, 240), 16)
    assert result_dict(cfg)["render"] == {"enabled": True, "resolution": [320, 240], "spp": 16, "denoise": False}
    r = argparse.ArgumentParser()
    render.add_arguments(r)
    a = r.parse_args(["some/dir"])
    assert (a.denoise, a.spp, a.resolution) == (DEFAULT_DENOISE, DEFAULT_SPP, "%dx%d" % DEFAULT_RESOLUTION)
    assert r.parse_args(["some/dir", "--no-denoise"]).denoise is False


def test_sequence_writer_thread_matches_direct_renders(seq, scene):
    """The frames the writer thread denoises and writes are what Renderer.rgb gives for that frame and
    camera (same seed), and every label channel is the exact pass."""
    out, timings = seq
    r = Renderer(scene, resolution=(W, H), spp=4, denoise=True)
    r.set_frame(2)
    for cam in ("first", "third"):
        fr = read_frame_exr(out / "frames" / cam / "0002.exr")
        np.testing.assert_allclose(fr["rgb"], r.rgb(cam), rtol=2e-3, atol=2e-3)  # half-float EXR
        lab = r.labels(cam)
        np.testing.assert_array_equal(fr["segmentation"], lab["segmentation"])
        np.testing.assert_array_equal(fr["depth"], lab["depth"])
    assert timings["cpu_s"] > 0 and timings["wait_s"] >= 0


def test_sequence_writer_errors_reach_the_caller(scene, tmp_path, monkeypatch):
    import render.sequence as rs

    def boom(*a, **k):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(rs, "write_frame_exr", boom)
    with pytest.raises(OSError, match="simulated"):
        render_sequence(scene, tmp_path, resolution=(W, H), spp=4, progress=False, contact_view=False, frames=[0, 1])
