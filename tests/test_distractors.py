"""Distractor objects on the furniture top (scenes/distractors.py, scenes/appearance.py, render/coco.py):
seeded, clear of the object, of each other, of the body and of the front edge, on the top, labelled
as their own segment and COCO category, and absent when their count is zero."""
import hashlib
import json

import numpy as np
import pytest
import trimesh

from scenes.appearance import apply_appearance, sample_appearance
from scenes.build import build_scene
from scenes.distractors import (CLEAR_OF_BODY_M, CLEAR_OF_EACH_OTHER_M, CLEAR_OF_TARGET_M, EDGE_MARGIN_M,
                                FRONT_BAND_M, polygon_distance)
from scenes.objects import load_builtin
from scenes.placement import PlacementConfig, sample_placement
from scenes.scene import SEGMENT_IDS

# sha1 of json.dumps(sample_appearance("varied", seed), sort_keys=True) before distractors existed
LOOKS_BEFORE = {0: "cd0dbae0336d475ccc0156d92a8f2432afc57ce4", 1: "12bc53e03aa2d635100b6cee181563c98ff807e4",
                7: "559715770f4ff4a54b3b6b74e5ead36a236f6b05", 12345: "3931e5f78838243e7162447483c4d1dec1e58d53"}


@pytest.fixture(scope="module")
def mug():
    return load_builtin(ids=["mug"], n_points=256)[0]


def _body(p, T=5):
    """(T, V, 3) a capsule at the start with a 'hand' cylinder moving from the chest to the object; faces."""
    cap = trimesh.creation.capsule(height=1.2, radius=0.18, count=(12, 12))
    cap.apply_translation((0, 0, 0.78))
    V0 = np.asarray(cap.vertices, np.float32)
    arm = trimesh.creation.cylinder(radius=0.05, height=0.1, sections=8)
    A = np.asarray(arm.vertices, np.float32)
    tgt = p.transform[:3, 3]
    frames = [np.concatenate([V0, A + ((1 - s) * np.array([0, 0, 1.2]) + s * tgt)]) for s in np.linspace(0, 1, T)]
    return np.stack(frames).astype(np.float32), np.concatenate([cap.faces, arm.faces + len(V0)]).astype(np.int32)


def _scene(obj, seed, kinds=("table",), support="furniture", T=5):
    cfg = PlacementConfig(height_range=(0.65, 0.8), furniture_kinds=list(kinds), support=support)
    p = sample_placement(np.random.default_rng(seed), obj, config=cfg)
    bv, bf = _body(p, T)
    return build_scene(bv, bf, obj, p.transform, p.support, 30.0,
                       metadata={"placement": p.to_json(), "object": obj.id}), p


def _styled(obj, seed, tmp_path, count=(3, 3), style="varied", **kw):
    scene, p = _scene(obj, seed, **kw)
    return apply_appearance(scene, sample_appearance(style, seed, distractors=count), tmp_path), p


def _footprint(m):
    from scipy.spatial import ConvexHull

    xy = m.world_vertices(0)[:, :2].astype(np.float64)
    return xy[ConvexHull(xy).vertices]


def test_same_seed_same_distractors(mug, tmp_path):
    a, _ = _styled(mug, 3, tmp_path / "a")
    b, _ = _styled(mug, 3, tmp_path / "b")
    ra, rb = a.metadata["appearance"]["distractors"], b.metadata["appearance"]["distractors"]
    assert ra == rb and ra["placed"]
    for ma, mb in zip([m for m in a.meshes if m.segment == "distractor"], [m for m in b.meshes if m.segment == "distractor"]):
        assert ma.name == mb.name
        np.testing.assert_array_equal(ma.world_vertices(0), mb.world_vertices(0))
    c, _ = _styled(mug, 4, tmp_path / "c")
    assert c.metadata["appearance"]["distractors"]["placed"] != ra["placed"]


@pytest.mark.parametrize("kind", ["table", "counter", "cabinet", "shelf"])
def test_clear_of_object_each_other_body_and_edges(mug, tmp_path, kind):
    placed = 0
    for seed in range(4):
        scene, p = _styled(mug, seed, tmp_path, kinds=(kind,))
        d = scene.metadata["appearance"]["distractors"]
        ds = [m for m in scene.meshes if m.segment == "distractor"]
        assert len(ds) == len(d["placed"]) == d["requested"] - d["dropped"]
        assert d["dropped"] == 0 or d["dropped_reason"]
        placed += len(ds)
        obj = trimesh.transform_points(mug.vertices, p.transform)[:, :2]
        from scipy.spatial import ConvexHull

        target = obj[ConvexHull(obj).vertices]
        top = p.support.world_mesh()
        top_v = np.asarray(p.support.mesh.vertices)[np.unique(p.support.part_faces()[0][1])]
        top_v = trimesh.transform_points(top_v, p.support.transform)
        lo, hi = top_v[:, :2].min(0), top_v[:, :2].max(0)  # table, counter, cabinet and shelf tops are boxes
        n = {"+x": (1, 0), "-x": (-1, 0), "+y": (0, 1), "-y": (0, -1)}[p.support.dims["front"]]
        front = max(np.array(n) @ c for c in (lo, hi, (lo[0], hi[1]), (hi[0], lo[1])))
        body = scene.mesh("body")
        B = np.concatenate([body.world_vertices(t) for t in range(scene.num_frames)])
        fps = []
        for m in ds:
            V = m.world_vertices(0)
            fp = _footprint(m)
            assert np.all(fp >= lo + EDGE_MARGIN_M - 1e-6) and np.all(fp <= hi - EDGE_MARGIN_M + 1e-6)
            assert V[:, 2].min() == pytest.approx(p.support.top_z, abs=5e-3)  # stands on the top
            assert top.bounds[1, 2] == pytest.approx(p.support.top_z, abs=1e-6)  # collision box unchanged
            assert polygon_distance(fp, target) >= CLEAR_OF_TARGET_M - 1e-6
            assert (fp @ np.array(n)).max() <= front - FRONT_BAND_M + 1e-6
            assert np.linalg.norm(B[:, None] - V[None, ::20], axis=-1).min() >= CLEAR_OF_BODY_M - 1e-6
            for o in fps:
                assert polygon_distance(fp, o) >= CLEAR_OF_EACH_OTHER_M - 1e-6
            fps.append(fp)
            assert (m.transforms == m.transforms[0]).all()  # never moved (never contacted)
            assert not m.labels
    assert placed > 0


def test_polygon_distance():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    assert polygon_distance(sq, sq + [2, 0]) == pytest.approx(1.0)
    assert polygon_distance(sq, sq + [0.5, 0.5]) == 0.0
    assert polygon_distance(sq, sq * 0.2 + 0.4) == 0.0  # one inside the other
    tri = np.array([[1.5, 0.5], [3, 0], [3, 1.0]])
    assert polygon_distance(sq, tri) == pytest.approx(0.5)


def test_zero_distractors_change_nothing(mug, tmp_path):
    for seed, digest in LOOKS_BEFORE.items():
        look = sample_appearance("varied", seed, distractors=(0, 0))
        assert hashlib.sha1(json.dumps(look, sort_keys=True).encode()).hexdigest() == digest
        assert "distractors" not in look
        with_d = sample_appearance("varied", seed, distractors=(1, 3))
        assert {k: v for k, v in with_d.items() if k != "distractors"} == look  # their own stream
    assert sample_appearance("studio", 5) == {"style": "studio", "version": 1, "seed": 5}
    a, _ = _scene(mug, 2)
    b, _ = _scene(mug, 2)
    a = apply_appearance(a, sample_appearance("varied", 2, distractors=(0, 0)), tmp_path)
    names = [m.name for m in a.meshes]
    assert not any(m.segment == "distractor" for m in a.meshes)
    b = apply_appearance(b, sample_appearance("varied", 2, distractors=(2, 2)), tmp_path)
    assert [m.name for m in b.meshes if m.segment != "distractor"] == names


def test_no_distractors_on_a_pedestal(mug, tmp_path):
    scene, _ = _styled(mug, 1, tmp_path, support="pedestal")
    d = scene.metadata["appearance"]["distractors"]
    assert d["placed"] == [] and d["dropped"] == 3 and d["dropped_reason"] == "no furniture top"


def test_studio_distractors_keep_their_builtin_colour(mug, tmp_path):
    from scenes.procedural import BUILTIN

    scene, _ = _styled(mug, 3, tmp_path, style="studio")
    placed = scene.metadata["appearance"]["distractors"]["placed"]
    assert placed
    for p in placed:
        assert scene.mesh(p["mesh"]).material.color == BUILTIN[p["id"]][1]
    assert all(p["id"] != "mug" for p in placed)  # never the grasped object's own kind


def test_segmentation_instances_and_coco(mug, tmp_path):
    from render.camera import intrinsics_from_fov, look_at
    from render.coco import DISTRACTOR, CocoWriter
    from render.mitsuba_renderer import Renderer
    from scenes.scene import Camera

    scene, p = _styled(mug, 3, tmp_path, style="studio")
    W, H = 96, 72
    c = p.support.world_mesh().bounds.mean(0)
    E = look_at(c + [0, 0, 1.6], c, up=(0, 1.0, 0))
    scene.cameras = [Camera("top", W, H, intrinsics_from_fov(W, H, 60.0), np.repeat(E[None], scene.num_frames, 0))]
    r = Renderer(scene, resolution=(W, H), spp=1)
    r.set_frame(0)
    lab = r.labels("top")
    seg, inst = lab["segmentation"], lab["instance"]
    dk = [k for k, tr in enumerate(r.tracks) if tr.mesh.segment == "distractor"]
    assert len(dk) == len(scene.metadata["appearance"]["distractors"]["placed"]) >= 2
    for k in dk:
        assert np.all(seg[inst == k] == SEGMENT_IDS["distractor"]) and (inst == k).any()
    assert set(np.unique(inst[seg == SEGMENT_IDS["distractor"]])) == set(dk)
    coco = CocoWriter(scene, r.tracks, W, H)
    coco.add("top", 0, r.K["top"], r.world_to_cam("top"), lab)
    j = coco.to_json()
    ann = [a for a in j["annotations"] if a["category_id"] == DISTRACTOR]
    assert len(ann) == len(dk) and {a["attributes"]["mesh"] for a in ann} == {r.tracks[k].mesh.name for k in dk}
    ids = {p["mesh"]: p["id"] for p in scene.metadata["appearance"]["distractors"]["placed"]}
    assert all(a["attributes"]["name"] == ids[a["attributes"]["mesh"]] for a in ann)
    assert any(cat["name"] == "distractor" for cat in j["categories"])
    for a in ann:
        k = next(k for k in dk if r.tracks[k].mesh.name == a["attributes"]["mesh"])
        assert a["area"] == float((inst == k).sum())


def test_usd_has_the_distractors(mug, tmp_path):
    from pxr import Usd

    from scenes.usd_export import export_usd

    scene, _ = _styled(mug, 3, tmp_path, style="studio")
    names = [m.name for m in scene.meshes if m.segment == "distractor"]
    stage = Usd.Stage.Open(str(export_usd(scene, tmp_path / "s.usda", mode="points", usda=True)))
    found = {p.GetAttribute("saga:name").Get() for p in stage.Traverse()
             if p.GetAttribute("saga:segment") and p.GetAttribute("saga:segment").Get() == "distractor"}
    assert found == set(names) and names


def test_config_and_recorded_settings(tmp_path):
    from scenes.appearance import recorded_settings
    from synth.config_io import ConfigError, config_json, from_dict
    from synth.jsonio import write_json

    cfg = from_dict({"appearance": {"distractors": [1, 2]}})
    assert cfg.appearance.distractors == (1, 2) and from_dict({}).appearance.distractors is None
    for bad in ([2, 1], [0.5, 1], [-1, 1], "ab"):
        with pytest.raises(ConfigError, match="distractors"):
            from_dict({"appearance": {"distractors": bad}})
    seq = tmp_path / "run" / "sequences" / "seq_00000"
    seq.mkdir(parents=True)
    assert recorded_settings(seq) == {}
    write_json(tmp_path / "run" / "config.json", config_json(cfg))
    assert recorded_settings(seq)["distractors"] == [1, 2]
    look = sample_appearance("varied", 0, **recorded_settings(seq))
    assert 1 <= look["distractors"]["requested"] <= 2
