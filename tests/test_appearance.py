"""Appearance styles (scenes/appearance.py, scenes/textures.py, render/materials.py, render/exposure.py):
labels do not depend on the style, the look is reproducible and recorded, clothing leaves hands skin."""
import copy
import json

import numpy as np
import pytest

from render.camera import intrinsics_from_fov, look_at
from render.mitsuba_renderer import Renderer
from scenes.appearance import (LIGHTING_KINDS, apply_appearance, fit_room, hand_triangles, inside_room,
                               sample_appearance, scene_points)
from scenes.cameras import third_person_camera
from scenes.scene import SEGMENT_IDS, AnimatedScene, Camera, Material, MeshTrack
from tests.toy_scene import toy_scene

W, H = 40, 30
TOP_HEIGHT = 2.2  # m above the floor, looking straight down


def _seed_for(kind: str) -> int:
    """A seed whose varied look has the lighting `kind`."""
    for s in range(200):
        if sample_appearance("varied", s)["lighting"]["kind"] == kind:
            return s
    raise AssertionError(kind)


LOOKS = [("studio", 0)] + [("varied", _seed_for(k)) for k in LIGHTING_KINDS]


def _with_top_camera(scene: AnimatedScene) -> AnimatedScene:
    """Adds 'top': a camera TOP_HEIGHT above the floor looking straight down at a patch of bare floor."""
    T = scene.num_frames
    eye = np.array([0.9, -0.9, TOP_HEIGHT])
    E = look_at(eye, eye - np.array([0, 0, 1.0]), up=(0, 1.0, 0))
    scene.cameras.append(Camera("top", W, H, intrinsics_from_fov(W, H, 16.0), np.repeat(E[None], T, 0)))
    return scene


def _styled(style: str, seed: int, tmp_path) -> AnimatedScene:
    return apply_appearance(_with_top_camera(toy_scene(2, W, H)), sample_appearance(style, seed), tmp_path / str(seed))


@pytest.fixture(scope="module")
def studio_labels():
    r = Renderer(_with_top_camera(toy_scene(2, W, H)), resolution=(W, H), spp=1)
    return {c: r.labels(c) for c in ("top", "first", "third")}


@pytest.mark.parametrize("style,seed", LOOKS, ids=[f"{s}-{n}" for s, n in LOOKS])
def test_plane_depth_and_segmentation_exact_in_every_style(style, seed, tmp_path, studio_labels):
    """The floor seen from TOP_HEIGHT straight down has planar depth TOP_HEIGHT and segment ground in every
    style, and the body, hands, object and support pixels of every camera keep their labels."""
    scene = _styled(style, seed, tmp_path)
    r = Renderer(scene, resolution=(W, H), spp=1)
    lab = r.labels("top")
    assert np.all(lab["segmentation"] == SEGMENT_IDS["ground"])
    np.testing.assert_allclose(lab["depth"], TOP_HEIGHT, rtol=0, atol=2e-6)
    np.testing.assert_allclose(lab["normal"], np.broadcast_to([0, 0, 1.0], lab["normal"].shape), atol=1e-6)
    for cam in ("first", "third"):
        lab, ref = r.labels(cam), studio_labels[cam]
        fg = ref["segmentation"] >= SEGMENT_IDS["support"]  # support, object, body, hands
        assert fg.sum() > 50
        assert np.array_equal(lab["segmentation"][fg], ref["segmentation"][fg])
        np.testing.assert_allclose(lab["depth"][fg], ref["depth"][fg], rtol=0, atol=1e-6)
        np.testing.assert_allclose(lab["normal"][fg], ref["normal"][fg], atol=1e-5)
        np.testing.assert_array_equal(lab["contact_object"][fg], ref["contact_object"][fg])
        np.testing.assert_array_equal(lab["contact_body"][fg], ref["contact_body"][fg])


def test_same_seed_same_image(tmp_path):
    look = sample_appearance("varied", _seed_for("ceiling"))
    assert look == sample_appearance("varied", look["seed"])
    assert look != sample_appearance("varied", look["seed"] + 1)
    imgs = []
    for k in range(2):
        scene = apply_appearance(toy_scene(2, 24, 18), look, tmp_path / f"t{k}")
        imgs.append(Renderer(scene, resolution=(24, 18), spp=2, seed=3).rgb("third"))
    assert imgs[0].mean() > 0
    # equal up to the last bit of the film's parallel (atomic) accumulation
    np.testing.assert_allclose(imgs[0], imgs[1], rtol=0, atol=1e-6)


def test_varied_choices_are_recorded(tmp_path):
    from render.sequence import render_sequence

    seed = _seed_for("window")
    scene = _styled("varied", seed, tmp_path)
    look = scene.metadata["appearance"]
    assert look["style"] == "varied" and look["seed"] == seed
    for key in ("lighting", "room", "body", "object", "support", "camera", "exposure"):
        assert key in look, key
    assert look["lighting"]["window"]["resolved"] and look["room"]["box"] and look["lighting"]["sun"]["direction"]
    assert 1 <= look["body"]["skin_tone_mst"] <= 10 and "outfit" in look["body"]
    out = tmp_path / "seq"
    render_sequence(scene, out, cameras=["third"], resolution=(24, 18), spp=1, frames=[0], progress=False,
                    contact_view=False, coco=False, denoise=False)
    side = json.loads((out / "appearance.json").read_text())
    ann = json.loads((out / "annotations.json").read_text())
    assert side == ann["metadata"]["appearance"]
    e = side["exposure"]
    assert e["scale"] > 0 and e["metered_pixels"] > 0 and 0.5 <= e["highlight_guard"] <= 1.0
    # the record rebuilds the same look
    again = sample_appearance("varied", side["seed"])
    assert again["room"]["size_m"] == side["room"]["size_m"] and again["body"] == {
        k: v for k, v in side["body"].items() if k != "clothing"}


def test_exposure_lands_in_range(tmp_path):
    """After calibration the grey-card reading of the subject is the look's target (within noise)."""
    from render.exposure import calibrate, meter

    for kind in LIGHTING_KINDS:
        scene = apply_appearance(toy_scene(2, W, H), sample_appearance("varied", _seed_for(kind)), tmp_path / kind)
        e = calibrate(scene, frames=[1])
        assert e is not None and calibrate(scene) is None  # once only
        reading = meter(scene, frames=[1])["median"]
        assert 0.4 * e["target"] <= reading <= 1.5 * e["target"], (kind, reading, e)


def test_room_holds_the_action_and_the_third_person_camera():
    rng = np.random.default_rng(4)
    T = 20
    pts = rng.uniform([-0.5, -0.5, 0], [0.5, 1.5, 1.8], (T, 60, 3))
    for k in range(20):
        look = sample_appearance("varied", 1000 + k)
        from scenes.appearance import camera_options
        cam = third_person_camera(np.random.default_rng(k), pts, 64, 48, name="third", **camera_options(look))
        uv = np.stack([cam.project(pts[t], t)[0] for t in range(T)])
        assert np.all((uv >= 0) & (uv <= [64, 48])), "targets leave the frame"
        eye_z = cam.cam_to_world[:, 2, 3]
        assert np.all((eye_z >= 0.6 - 1e-9) & (eye_z <= 2.6 + 1e-9))
        if "room" in look:
            box, _ = fit_room(look["room"]["size_m"], look["room"]["offset"], pts.reshape(-1, 3), [cam])
            assert inside_room(box, cam.cam_to_world[:, :3, 3], margin=0.3)
            assert inside_room(box, pts, margin=0.3)


def test_studio_camera_is_unchanged():
    """Without ranges third_person_camera draws exactly what it always drew (azimuth, then elevation)."""
    pts = np.random.default_rng(0).uniform(-1, 1, (5, 30, 3))
    a = third_person_camera(np.random.default_rng(7), pts, 64, 48)
    rng = np.random.default_rng(7)
    az, el = np.radians(rng.uniform(0, 360)), np.radians(rng.uniform(10, 35))
    lo, hi = pts.reshape(-1, 3).min(0), pts.reshape(-1, 3).max(0)
    c = 0.5 * (lo + hi)
    rad = np.linalg.norm(pts.reshape(-1, 3) - c, axis=1).max() * 1.1
    d = rad / np.sin(0.5 * min(np.radians(50.0), 2 * np.arctan(48 / (2 * a.K[1, 1]))))
    eye = c + d * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    np.testing.assert_allclose(a.cam_to_world[0][:3, 3], eye, atol=1e-9)


# ----------------------------------------------------------------------------------- clothing on Anny
@pytest.fixture(scope="module")
def atlas():
    from scenes.textures import anny_atlas

    return anny_atlas()


@pytest.fixture(scope="module")
def hand_sets():
    from saga.body.markers import load_vertex_sets

    vs = load_vertex_sets()
    return vs["left_hand"], vs["right_hand"]


def _anny_track(atlas, hand_sets) -> MeshTrack:
    V = atlas.template.astype(np.float32) + np.array([0, 0, 0.87], np.float32)  # feet near z = 0
    seg = np.full(len(V), SEGMENT_IDS["body"], np.int32)
    seg[hand_sets[0]] = SEGMENT_IDS["left_hand"]
    seg[hand_sets[1]] = SEGMENT_IDS["right_hand"]
    contact = np.zeros(len(V), np.float32)
    contact[hand_sets[1]] = np.linspace(0.2, 1.0, len(hand_sets[1]))
    return MeshTrack("body", atlas.faces.astype(np.int32), np.repeat(V[None], 2, 0), segment="body",
                     vertex_segments=seg, labels={"contact": np.repeat(contact[None], 2, 0)},
                     material=Material(color=(0.7, 0.5, 0.4)))


def test_clothing_never_covers_a_hand(atlas, hand_sets):
    """Every texel a hand triangle can sample (its corners, centroid, and the bilinear neighbours) is skin,
    for many outfits, also with sleeves drawn far past the wrist."""
    from scenes.textures import paint_body, sample_outfit

    body = _anny_track(atlas, hand_sets)
    hf = hand_triangles(body)
    assert len(hf) > 1000
    cuv = atlas.corner_uvs[hf]
    uv = np.concatenate([cuv, cuv.mean(1, keepdims=True), 0.5 * (cuv + np.roll(cuv, 1, 1))], 1).reshape(-1, 2)
    rows, cols = atlas.texel(uv)
    rng = np.random.default_rng(0)
    skin = np.array([0.6, 0.45, 0.35])
    covered = 0
    for k in range(12):
        outfit = sample_outfit(rng)
        if k % 3 == 0:  # long sleeves beyond the wrist, trousers past the ankle
            outfit["top"]["sleeve_end"], outfit["bottom"]["leg_end"] = 3.0, 3.0
        albedo, _, garment = paint_body(atlas, outfit, skin, hand_faces=hf)
        covered += garment.sum()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                r = np.clip(rows + dr, 0, atlas.size - 1)
                c = np.clip(cols + dc, 0, atlas.size - 1)
                assert not garment[r, c].any()
                np.testing.assert_array_equal(albedo[r, c], np.broadcast_to(skin, (len(r), 3)))
    assert covered > 0


def test_clothing_does_not_change_labels(atlas, hand_sets, tmp_path):
    """An Anny body with the clothing texture (seam-split render mesh) has the same contact labels, and the
    same label passes (depth, segmentation, normals, body contact) as the plain studio body."""
    def scene(style):
        body = _anny_track(atlas, hand_sets)
        T = 2
        front = look_at((0.0, -2.4, 1.3), (0.0, 0.0, 1.0))
        hand = look_at((-0.9, -0.9, 1.2), (-0.45, -0.1, 0.95))
        cams = [Camera("first", W, H, intrinsics_from_fov(W, H, 50.0), np.repeat(front[None], T, 0)),
                Camera("third", W, H, intrinsics_from_fov(W, H, 30.0), np.repeat(hand[None], T, 0))]
        s = AnimatedScene(fps=30.0, num_frames=T, meshes=[body], cameras=cams)
        return apply_appearance(s, sample_appearance(style, _seed_for("outdoor")), tmp_path / style)

    plain, clothed = scene("studio"), scene("varied")
    b = clothed.mesh("body")
    assert b.corner_uvs is not None and b.material.texture and clothed.metadata["appearance"]["body"]["clothing"] == "painted"
    np.testing.assert_array_equal(b.labels["contact"], plain.mesh("body").labels["contact"])
    np.testing.assert_array_equal(b.vertices, plain.mesh("body").vertices)
    r0 = Renderer(plain, resolution=(W, H), spp=1)
    r1 = Renderer(clothed, resolution=(W, H), spp=1)
    assert r1._seams, "the clothed body renders through a seam-split mesh"
    for cam in ("first", "third"):
        a, c = r0.labels(cam), r1.labels(cam)
        body = np.isin(a["segmentation"], [SEGMENT_IDS[k] for k in ("body", "left_hand", "right_hand")])
        assert body.sum() > 30
        assert np.array_equal(a["segmentation"][body], c["segmentation"][body])
        np.testing.assert_allclose(c["depth"][body], a["depth"][body], rtol=0, atol=1e-6)
        np.testing.assert_allclose(c["normal"][body], a["normal"][body], atol=1e-5)
        np.testing.assert_allclose(c["contact_body"][body], a["contact_body"][body], atol=1e-6)
    assert (r1.labels("third")["contact_body"] > 0).any()


def test_skin_tones_span_the_monk_scale():
    from scenes.textures import MONK_SKIN_TONES, _hex, skin_tone, srgb_to_linear

    np.testing.assert_allclose(skin_tone(0), _hex(MONK_SKIN_TONES[0]), atol=1e-9)
    np.testing.assert_allclose(skin_tone(9), _hex(MONK_SKIN_TONES[-1]), atol=1e-9)
    lum = np.array([srgb_to_linear(skin_tone(t)) @ [0.2126, 0.7152, 0.0722] for t in range(10)])
    assert lum[0] > 0.7 and lum[-1] < 0.03
    assert np.all(np.diff(lum[2:]) < 0)  # darker along the scale from MST 3 (MST 2 -> 3 is a hue step)
    mid = skin_tone(4.5)  # between two tones: log-linear in linear reflectance
    np.testing.assert_allclose(srgb_to_linear(mid), np.sqrt(srgb_to_linear(_hex(MONK_SKIN_TONES[4]))
                                                            * srgb_to_linear(_hex(MONK_SKIN_TONES[5]))), rtol=1e-9)


def test_recorded_style_precedence(tmp_path):
    from scenes.appearance import DEFAULT_APPEARANCE, recorded_style

    seq = tmp_path / "run" / "sequences" / "seq_00000"
    seq.mkdir(parents=True)
    assert recorded_style(seq) == DEFAULT_APPEARANCE
    (tmp_path / "run" / "config.json").write_text(json.dumps({"resolved": {"appearance": {"style": "studio"}}}))
    assert recorded_style(seq) == "studio"
    (tmp_path / "run" / "config.json").write_text(json.dumps({"resolved": {"appearance": "studio"}}))  # older
    assert recorded_style(seq) == "studio"
    (seq / "appearance.json").write_text(json.dumps({"style": "varied"}))
    assert recorded_style(seq) == "varied"


def test_scene_points_skip_room():
    s = toy_scene(2, W, H)
    n = len(scene_points(s))
    s2 = apply_appearance(copy.deepcopy(s), sample_appearance("varied", _seed_for("ceiling")))
    assert len(scene_points(s2)) == n  # walls, ceiling and floor are not content
