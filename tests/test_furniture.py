"""Furniture supports (scenes/furniture.py): heights, footprints, the front edge, seeds, the start body."""
import json

import numpy as np
import pytest

from scenes.furniture import EDGE_GAP, FURNITURE_KINDS, KIND_TOPS, build_furniture, furniture_support, plausible_kinds
from scenes.objects import load_builtin
from scenes.placement import FLAT_HEIGHT, PlacementConfig, sample_placement


@pytest.fixture(scope="module")
def objs():
    return {o.id: o for o in load_builtin()}


def _world(obj, p):
    return obj.vertices.astype(np.float64) @ p.transform[:3, :3].T + p.transform[:3, 3]


def _front(p):
    """Unit xy vector from the object towards the furniture's front edge (the frame's -y)."""
    return -p.support.transform[:2, 1]


@pytest.mark.parametrize("kind", FURNITURE_KINDS)
def test_each_kind_top_height_and_footprint(kind):
    rng = np.random.default_rng(0)
    for top in (0.4, 0.75, 1.1, 1.6):
        W, D = (0.4, 0.4) if kind == "stool" else (0.7, 0.45)
        mesh, face_part, roles, dims = build_furniture(kind, W, D, top, rng)
        assert mesh.bounds[1, 2] == pytest.approx(top, abs=1e-9)  # the top surface exactly at the height
        assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)  # on the floor
        np.testing.assert_allclose(mesh.bounds[:, :2], [[-W / 2, -D / 2], [W / 2, D / 2]], atol=1e-9)
        assert len(face_part) == len(mesh.faces) and roles[0] == "top" and set(face_part) == set(range(len(roles)))
        assert mesh.is_watertight  # every part is a closed solid
        top_faces = mesh.faces[face_part == 0]
        assert mesh.vertices[top_faces][..., 2].max() == pytest.approx(top, abs=1e-9)


@pytest.mark.parametrize("kind", FURNITURE_KINDS)
def test_placed_furniture_covers_the_object_near_the_front_edge(objs, kind):
    cfg = PlacementConfig(distance_range=(0.3, 1.1), furniture_kinds=(kind,))
    for i, (oid, obj) in enumerate(objs.items()):
        for s in range(6):
            p = sample_placement(np.random.default_rng(100 * i + s), obj, config=cfg)
            v = _world(obj, p)
            sup = p.support
            lo, hi = sup.world_mesh().bounds
            flat = float(np.ptp(obj.vertices[:, 2])) < FLAT_HEIGHT
            assert sup.kind == kind
            assert hi[2] == pytest.approx(v[:, 2].min() - 0.002, abs=1e-6) and sup.top_z == pytest.approx(hi[2])
            assert lo[2] == pytest.approx(0.0, abs=1e-9)
            n = _front(p)
            assert np.allclose(np.abs(n), [1, 0]) or np.allclose(np.abs(n), [0, 1])  # parallel to the world axes
            start = np.zeros(2)
            # the front edge faces the start: the start is on its far side
            c = 0.5 * (v[:, :2].min(0) + v[:, :2].max(0))
            assert (start - c) @ n >= np.abs(start - c).max() - 1e-9
            edge = (hi[:2] if n.sum() > 0 else lo[:2]) @ np.abs(n)  # the front face's coordinate along n
            gap = edge * np.sign(n.sum()) - (v[:, :2] @ n).max()  # object footprint -> front edge
            if flat:  # the rim overhangs the front edge (a pinch from below)
                assert gap < -0.01
                assert np.all((c > lo[:2]) & (c < hi[:2]))  # its centre stands on the top
            else:
                assert np.all(lo[:2] <= v[:, :2].min(0) + 1e-9) and np.all(hi[:2] >= v[:, :2].max(0) - 1e-9)
                if sup.kind != "stool":
                    assert EDGE_GAP[0] - 1e-9 <= gap <= EDGE_GAP[1] + 1e-9
                    assert gap == pytest.approx(sup.dims["edge_gap_m"], abs=1e-4)


def test_kinds_follow_the_top_height():
    assert plausible_kinds(1.5, 0.1) == ["shelf"]
    assert plausible_kinds(0.3, 0.1) == ["shelf"]
    assert set(plausible_kinds(0.7, 0.1)) == {"table", "stool", "cabinet", "shelf"}
    assert set(plausible_kinds(0.9, 0.1)) == {"counter", "cabinet", "shelf"}
    assert "stool" not in plausible_kinds(0.6, 0.1, flat=True) and "stool" not in plausible_kinds(0.6, 0.6)
    for k, (lo, hi) in KIND_TOPS.items():
        assert k in plausible_kinds(min(lo + 0.05, 1.0), 0.1) or k == "stool" and lo + 0.05 > 0.8
    # drawn kinds, over many placements: every kind appears, each within its height range
    objs = load_builtin(ids=["mug", "soup_can"])
    seen = {}
    for s in range(300):
        p = sample_placement(np.random.default_rng(s), objs[s % 2])
        seen.setdefault(p.support.kind, []).append(p.support.top_z)
    assert set(seen) == set(FURNITURE_KINDS)
    for k, tops in seen.items():
        assert KIND_TOPS[k][0] <= min(tops) and max(tops) <= KIND_TOPS[k][1]


def test_same_seed_same_furniture_and_the_paper_draws_unchanged(objs):
    mug = objs["mug"]
    a = sample_placement(np.random.default_rng(7), mug)
    b = sample_placement(np.random.default_rng(7), mug)
    np.testing.assert_array_equal(a.support.mesh.vertices, b.support.mesh.vertices)
    np.testing.assert_array_equal(a.support.transform, b.support.transform)
    assert a.to_json() == b.to_json()
    # the furniture comes from its own generator: the pose draws are those of a pedestal run
    for s in range(20):
        f = sample_placement(np.random.default_rng(s), mug)
        q = sample_placement(np.random.default_rng(s), mug, support="pedestal")
        np.testing.assert_array_equal(f.transform, q.transform)
    kinds = {sample_placement(np.random.default_rng(s), mug).support.to_json()["size_m"][0] for s in range(10)}
    assert len(kinds) > 5  # sizes vary with the seed


def test_start_body_never_inside_the_support_box(objs):
    # a slab of points where the body stands, reaching 0.5 m forward (-y), as in test_placement
    g = np.stack(np.meshgrid(np.linspace(-0.3, 0.3, 7), np.linspace(-0.5, 0.2, 8), np.linspace(0, 1.8, 10)), -1)
    pts = g.reshape(-1, 3)
    draws = []
    for s in range(60):
        obj = list(objs.values())[s % len(objs)]
        p = sample_placement(np.random.default_rng(s), obj, keep_clear=pts)
        assert p.start_clear
        lo, hi = p.support.world_mesh().bounds
        assert not np.any(np.all((pts >= lo - 0.02) & (pts <= hi + 0.02), axis=1))
        draws.append(p.draws)
    assert np.mean(draws) < 4  # furniture rarely blocks the start


def test_meta_records_the_furniture(objs, tmp_path):
    from synth.sequence_io import _support_from_motion

    p = sample_placement(np.random.default_rng(3), objs["mug"])
    j = json.loads(json.dumps(p.to_json()))
    s = j["support"]
    assert s["kind"] in FURNITURE_KINDS and s["parts"][0] == "top"
    assert s["size_m"][2] == pytest.approx(p.support.top_z, abs=1e-4) and s["front"] in ("+x", "-x", "+y", "-y")
    np.testing.assert_allclose(s["box"], p.support.world_mesh().bounds, atol=1e-5)
    # the saved form (world mesh + face parts + meta) rebuilds the same parts and box
    w = p.support.world_mesh()
    m = {"support_vertices": np.asarray(w.vertices, np.float32), "support_faces": np.asarray(w.faces, np.int32),
         "support_face_part": np.asarray(p.support.face_part, np.int8)}
    r = _support_from_motion(m, {"placement": j})
    assert r.kind == p.support.kind and r.parts == p.support.parts and r.dims["size_m"] == s["size_m"]
    np.testing.assert_allclose(r.world_mesh().bounds, w.bounds, atol=1e-6)
    assert [k for k, _ in r.part_faces()] == [k for k, _ in p.support.part_faces()]


def test_scene_tracks_and_materials_per_part(objs, tmp_path):
    from scenes.appearance import apply_appearance, sample_appearance
    from scenes.build import support_tracks
    from scenes.scene import AnimatedScene

    cfg = PlacementConfig(furniture_kinds=("counter",), height_range=(1.0, 1.05))
    p = sample_placement(np.random.default_rng(0), objs["mug"], config=cfg)
    assert p.support.kind == "counter"
    tracks = support_tracks(p.support, 2)
    assert [t.name for t in tracks] == ["support", "support_body", "support_legs", "support_handles"]
    assert all(t.segment == "support" for t in tracks)
    assert sum(len(t.faces) for t in tracks) == len(p.support.mesh.faces)
    pts = np.concatenate([t.world_vertices(0) for t in tracks])
    np.testing.assert_allclose([pts.min(0), pts.max(0)], p.support.world_mesh().bounds, atol=1e-6)
    scene = AnimatedScene(fps=30.0, num_frames=2, meshes=tracks, metadata={"placement": p.to_json()})
    for seed in range(40):  # some look gives the body another material than the top
        look = sample_appearance("varied", seed)
        sc = apply_appearance(AnimatedScene(fps=30.0, num_frames=2, meshes=support_tracks(p.support, 2),
                                            metadata=scene.metadata), look, tmp_path)
        mats = {m.name: m.material for m in sc.meshes if m.segment == "support"}
        assert set(mats) == {t.name for t in tracks}
        if mats["support"] != mats["support_body"]:
            break
    else:
        pytest.fail("the counter's body always has the top's material")
    assert set(look["furniture"]) == {"top", "body", "legs", "handles"}


def test_flat_object_pinch_edge_faces_the_start(objs):
    plate = objs["plate"]
    p = sample_placement(np.random.default_rng(0), plate)
    assert p.support.kind != "stool" and p.support.dims["edge_gap_m"] < 0
    lo, hi = p.support.world_mesh().bounds
    v = _world(plate, p)
    n = _front(p)
    over = (v[:, :2] @ n).max() - (hi[:2] if n.sum() > 0 else lo[:2]) @ np.abs(n) * np.sign(n.sum())
    assert over == pytest.approx(0.25 * np.ptp(v[:, :2], 0).min(), abs=0.02)


def test_furniture_support_errors():
    with pytest.raises(ValueError, match="too close to the ground"):
        furniture_support(np.zeros((4, 2)), 0.0, (0, 1), np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown furniture kind"):
        build_furniture("sofa", 1, 1, 0.5, np.random.default_rng(0))
    with pytest.raises(ValueError, match="furniture_kinds"):
        PlacementConfig(furniture_kinds=("sofa",))
    assert PlacementConfig().support == "furniture"
