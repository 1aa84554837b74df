"""Object loading: every layout, units, sampling, repair and each bad-input error."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import PIL.Image
import pytest
import trimesh

from scenes.objects import ObjectError, load_object, load_objects
from scenes.procedural import BUILTIN, make_builtin

SHARED_YCB = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "objects" / "ycb"
EXPECTED_BUILTIN = [
    "cereal_box", "sugar_box", "soup_can", "bottle", "mug", "wineglass", "bowl", "plate",
    "frying_pan", "tennis_ball", "drill", "banana", "hammer", "marker",
]


@pytest.fixture(scope="module")
def builtin():
    objs, errs = load_objects("builtin")
    assert errs == []
    return {o.id: o for o in objs}


def _write_textured_obj(path: Path, mesh: trimesh.Trimesh, scale: float = 1.0) -> None:
    """OBJ + MTL + PNG with UVs split at every face (so the raw file is not watertight)."""
    m = mesh.copy()
    m.apply_scale(scale)
    m.unmerge_vertices()
    rng = np.random.default_rng(0)
    img = PIL.Image.fromarray((rng.random((8, 8, 3)) * 255).astype(np.uint8))
    m.visual = trimesh.visual.TextureVisuals(uv=rng.random((len(m.vertices), 2)), image=img)
    path.parent.mkdir(parents=True, exist_ok=True)
    m.export(str(path))


def _write(path: Path, mesh: trimesh.Trimesh) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(str(path))
    return path


# ---- built-in library --------------------------------------------------------------------------

def test_builtin_library_ids_and_shapes(builtin):
    assert list(builtin) == EXPECTED_BUILTIN  # stable ids, stable order
    assert len(builtin) >= 12
    colors = set()
    for oid, o in builtin.items():
        raw = make_builtin(oid)
        assert raw.is_watertight and raw.volume > 0, oid
        assert o.watertight and o.mesh.volume > 0, oid
        assert 0.01 <= o.extents.max() <= 1.0, oid
        assert o.source == f"builtin:{oid}" and o.units == "m" and o.warnings == []
        assert o.color == BUILTIN[oid][1]
        colors.add(o.color)
        # canonical frame: bbox centre at the origin, height offset = half the z extent
        c = 0.5 * (o.vertices.min(0) + o.vertices.max(0))
        np.testing.assert_allclose(c, 0, atol=1e-6)
        assert o.height_offset == pytest.approx(o.extents[2] / 2, abs=1e-6)
        assert o.points.shape == (2048, 3) and o.points.dtype == np.float32
        assert o.normals.shape == (2048, 3) and o.normals.dtype == np.float32
        np.testing.assert_allclose(np.linalg.norm(o.normals, axis=1), 1, atol=1e-5)
        assert o.vertices.dtype == np.float32 and o.faces.dtype == np.int32
    assert len(colors) == len(builtin)


def test_realistic_sizes(builtin):
    # a few spot checks against the real objects (cm)
    assert builtin["soup_can"].extents[2] == pytest.approx(0.101, abs=0.005)
    assert builtin["cereal_box"].extents.max() == pytest.approx(0.28, abs=0.01)
    assert 0.3 < builtin["frying_pan"].extents[0] < 0.5
    assert builtin["tennis_ball"].extents.max() == pytest.approx(0.066, abs=0.002)
    # the mug's handle makes it wider in x than in y; the bowl and mug are hollow
    mug = builtin["mug"]
    assert mug.extents[0] > mug.extents[1] + 0.02
    assert mug.mesh.volume < 0.5 * mug.mesh.convex_hull.volume
    assert builtin["bowl"].mesh.volume < 0.5 * builtin["bowl"].mesh.convex_hull.volume


def test_points_on_surface_with_outward_normals(builtin):
    box = builtin["cereal_box"]
    half = box.extents / 2
    on_face = np.isclose(np.abs(box.points), half, atol=1e-5)
    assert on_face.any(axis=1).all()
    ball = builtin["tennis_ball"]
    assert np.all(np.sum(ball.points * ball.normals, axis=1) > 0)  # convex: outward
    _, dist, _ = trimesh.proximity.closest_point(builtin["mug"].mesh, builtin["mug"].points[:200])
    assert dist.max() < 1e-6


def test_sampling_is_deterministic():
    a = load_objects("builtin")[0][3]
    b = load_objects("builtin")[0][3]
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.normals, b.normals)
    assert a.mesh_hash == b.mesh_hash
    from scenes.objects import load_builtin
    c = load_builtin(seed=1, ids=[a.id])[0]
    assert not np.array_equal(a.points, c.points)
    assert c.mesh_hash == a.mesh_hash  # the hash is of the mesh, not the samples
    assert load_builtin(n_points=512, ids=["mug"])[0].points.shape == (512, 3)


# ---- layouts -------------------------------------------------------------------------------------

def test_ho3d_models_layout_with_textures(tmp_path):
    root = tmp_path / "ho3d"
    _write_textured_obj(root / "models" / "006_mustard_bottle" / "textured_simple.obj", make_builtin("bottle"))
    _write_textured_obj(root / "models" / "035_power_drill" / "textured_simple.obj", make_builtin("drill"))
    (root / "README.txt").parent.mkdir(exist_ok=True)
    (root / "README.txt").write_text("not a mesh")
    objs, errs = load_objects(root)
    assert errs == []
    assert [o.id for o in objs] == ["006_mustard_bottle", "035_power_drill"]
    o = objs[0]
    assert o.watertight and o.warnings == []  # UV seams merged for geometry
    assert o.texture is not None and Path(o.texture).is_file()
    assert o.uvs.shape == (len(o.visual_vertices), 2)
    assert len(o.visual_vertices) > len(o.vertices)
    # render mesh and geometry share the canonical frame
    np.testing.assert_allclose(o.visual_vertices.min(0), o.vertices.min(0), atol=1e-6)
    np.testing.assert_allclose(o.extents, make_builtin("bottle").extents, atol=1e-6)


def test_ho3d_flat_layout(tmp_path):
    _write_textured_obj(tmp_path / "021_bleach_cleanser" / "textured_simple.obj", make_builtin("bottle"))
    _write_textured_obj(tmp_path / "010_potted_meat_can" / "textured_simple.obj", make_builtin("soup_can"))
    objs, errs = load_objects(tmp_path)
    assert not errs and sorted(o.id for o in objs) == ["010_potted_meat_can", "021_bleach_cleanser"]


def test_ycb_layouts(tmp_path):
    _write_textured_obj(tmp_path / "025_mug" / "google_16k" / "textured.obj", make_builtin("mug"))
    _write(tmp_path / "024_bowl" / "google_16k" / "nontextured.ply", make_builtin("bowl"))
    _write(tmp_path / "029_plate" / "nontextured.ply", make_builtin("plate"))
    _write(tmp_path / "029_plate" / "textured_vhacd.obj", make_builtin("plate").convex_hull)  # must be ignored
    objs, errs = load_objects(tmp_path)
    assert not errs
    by_id = {o.id: o for o in objs}
    assert sorted(by_id) == ["024_bowl", "025_mug", "029_plate"]
    assert by_id["025_mug"].source.endswith("google_16k/textured.obj") and by_id["025_mug"].texture
    assert by_id["024_bowl"].source.endswith("google_16k/nontextured.ply")
    assert by_id["029_plate"].source.endswith("029_plate/nontextured.ply")
    assert by_id["029_plate"].mesh.volume < 0.5 * by_id["029_plate"].mesh.convex_hull.volume


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "glb", "off"])
def test_flat_folder_each_format(tmp_path, ext):
    src = make_builtin("mug")
    _write(tmp_path / f"mug.{ext}", src)
    _write(tmp_path / f"ball.{ext}", make_builtin("tennis_ball"))
    objs, errs = load_objects(tmp_path)
    assert not errs, errs
    by_id = {o.id: o for o in objs}
    assert sorted(by_id) == ["ball", "mug"]
    assert by_id["mug"].watertight
    np.testing.assert_allclose(by_id["mug"].extents, src.extents, atol=1e-5)
    assert by_id["mug"].mesh.volume == pytest.approx(src.volume, rel=1e-3)


def test_gltf_and_single_file(tmp_path):
    p = _write(tmp_path / "can.gltf", make_builtin("soup_can"))
    o = load_object(p)
    assert o.id == "can" and o.watertight
    objs, errs = load_objects(p)  # a single file is a library of one
    assert [x.id for x in objs] == ["can"] and not errs


@pytest.mark.skipif(not SHARED_YCB.is_dir(), reason="../shared YCB objects not present")
def test_shared_ycb_meshes():
    objs, errs = load_objects(SHARED_YCB)
    assert errs == []
    ids = sorted(p.name for p in SHARED_YCB.iterdir() if p.is_dir())
    assert [o.id for o in objs] == ids
    for o in objs:
        assert o.source.endswith("nontextured.ply"), o.source  # not the vhacd decomposition
        # UVs but no image in these PLYs: no texture (trimesh's grey 2x2 placeholder rendered them grey)
        assert o.texture is None, (o.id, o.texture)
        assert o.units == "m" and o.watertight, o.id
        assert 0.01 < o.extents.max() < 0.5
        # files rest on z = 0 (to within 5 mm): the canonical shift is the height offset
        assert -o.source_to_canonical[2, 3] == pytest.approx(o.height_offset, abs=6e-3)
    ball = next(o for o in objs if o.id == "056_tennis_ball")
    assert ball.extents.max() == pytest.approx(0.067, abs=0.003)


# ---- units ---------------------------------------------------------------------------------------

def test_millimetre_detection(tmp_path):
    m = make_builtin("bottle")
    _write(tmp_path / "mm" / "bottle.ply", m.copy().apply_scale(1000.0))
    _write(tmp_path / "m" / "bottle.ply", m)
    a = load_object(tmp_path / "mm" / "bottle.ply")
    b = load_object(tmp_path / "m" / "bottle.ply")
    assert a.units == "mm" and a.scale == pytest.approx(1e-3) and any("millimetres" in w for w in a.warnings)
    assert b.units == "m" and b.scale == 1.0
    np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-6)
    np.testing.assert_allclose(a.points, b.points, atol=1e-5)
    # source_to_canonical maps file coordinates to the canonical frame
    raw = np.asarray(trimesh.load(tmp_path / "mm" / "bottle.ply").vertices)
    mapped = raw @ a.source_to_canonical[:3, :3].T + a.source_to_canonical[:3, 3]
    np.testing.assert_allclose(mapped.min(0), a.vertices.min(0), atol=1e-6)
    # forced units
    assert load_object(tmp_path / "m" / "bottle.ply", units="m").units == "m"


def test_textured_millimetre_obj(tmp_path):
    _write_textured_obj(tmp_path / "models" / "x" / "textured_simple.obj", make_builtin("soup_can"), scale=1000.0)
    (o,), errs = load_objects(tmp_path)
    assert o.units == "mm" and o.watertight and o.texture
    np.testing.assert_allclose(o.extents, make_builtin("soup_can").extents, atol=1e-6)


# ---- repair --------------------------------------------------------------------------------------

def test_small_hole_is_repaired(tmp_path):
    m = make_builtin("cereal_box")
    m.update_faces(np.arange(1, len(m.faces)))  # drop one triangle
    assert not m.is_watertight
    o = load_object(_write(tmp_path / "holey.ply", m))
    assert o.watertight and any("repaired" in w for w in o.warnings)
    assert o.mesh.volume == pytest.approx(0.19 * 0.07 * 0.28, rel=1e-6)


def test_open_tube_is_accepted_with_warning(tmp_path):
    tube = make_builtin("soup_can")
    side = np.abs(tube.face_normals[:, 2]) < 0.9  # keep the walls, drop top and bottom
    tube.update_faces(side)
    tube.remove_unreferenced_vertices()
    o = load_object(_write(tmp_path / "tube.ply", tube))
    assert not o.watertight
    assert any("voxel fallback" in w for w in o.warnings)
    assert o.points.shape == (2048, 3)


# ---- bad input -----------------------------------------------------------------------------------

def _err(fn, *args):
    with pytest.raises(ObjectError) as info:
        fn(*args)
    return info.value


def test_missing_and_empty_folder(tmp_path):
    e = _err(load_objects, tmp_path / "nope")
    assert "does not exist" in str(e) and "nope" in e.path
    (tmp_path / "empty").mkdir()
    e = _err(load_objects, tmp_path / "empty")
    assert "empty object folder" in e.reason and e.path.endswith("empty")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "readme.txt").write_text("x")
    assert "empty object folder" in _err(load_objects, tmp_path / "docs").reason
    assert "does not exist" in _err(load_object, tmp_path / "nope.obj").reason


def test_each_bad_file_reason(tmp_path):
    (tmp_path / "garbage.ply").write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 99\n\x00\x01")
    (tmp_path / "zero.obj").write_bytes(b"")
    (tmp_path / "points.obj").write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\n")
    flat = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    _write(tmp_path / "flat.ply", flat)
    line = trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], [[0, 1, 2], [1, 2, 3]], process=False)
    _write(tmp_path / "line.off", line)
    _write(tmp_path / "huge.stl", trimesh.creation.box(extents=(2.0, 0.5, 0.5)))
    _write(tmp_path / "tiny.stl", trimesh.creation.box(extents=(0.005, 0.004, 0.003)))
    _write(tmp_path / "huge_mm.stl", trimesh.creation.box(extents=(5000.0, 100.0, 100.0)))
    (tmp_path / "nomesh_dir").mkdir()
    (tmp_path / "nomesh_dir" / "notes.txt").write_text("x")
    _write(tmp_path / "good.ply", make_builtin("tennis_ball"))

    objs, errs = load_objects(tmp_path)
    assert [o.id for o in objs] == ["good"]  # one bad file never stops the others
    reasons = {Path(e.path).name: e.reason for e in errs}
    assert "unreadable" in reasons["garbage.ply"]
    assert "empty file" in reasons["zero.obj"]
    assert "no triangles" in reasons["points.obj"]
    assert "zero-volume" in reasons["flat.ply"]
    assert "degenerate" in reasons["line.off"] or "zero-volume" in reasons["line.off"]
    assert "> 1.0 m" in reasons["huge.stl"]
    assert "< 1 cm" in reasons["tiny.stl"]
    assert "> 1.0 m" in reasons["huge_mm.stl"] and "mm" in reasons["huge_mm.stl"]
    assert "no mesh file" in reasons["nomesh_dir"]
    for e in errs:  # every message names its file
        assert str(e).startswith(e.path) and Path(e.path).name in str(e)


def test_not_a_mesh_extension(tmp_path):
    p = tmp_path / "thing.txt"
    p.write_text("x")
    assert "not a mesh file" in _err(load_object, p).reason


def test_duplicate_ids_reported(tmp_path):
    _write(tmp_path / "ball.ply", make_builtin("tennis_ball"))
    _write(tmp_path / "ball.stl", make_builtin("tennis_ball"))
    objs, errs = load_objects(tmp_path)
    assert [o.id for o in objs] == ["ball"]
    assert len(errs) == 1 and "duplicate object id" in errs[0].reason


# ---- CLI -----------------------------------------------------------------------------------------

def test_synth_objects_cli(tmp_path, capsys):
    from synth.cli import main

    assert main(["objects", "builtin"]) == 0
    out = capsys.readouterr().out
    for oid in EXPECTED_BUILTIN:
        assert oid in out
    assert "extents cm" in out and "2048" in out and "19.0 7.0 28.0" in out

    _write(tmp_path / "good.ply", make_builtin("tennis_ball"))
    (tmp_path / "bad.ply").write_bytes(b"nonsense")
    assert main(["objects", str(tmp_path)]) == 0
    cap = capsys.readouterr()
    assert "good" in cap.out and "bad.ply" in cap.err

    (tmp_path / "good.ply").unlink()
    assert main(["objects", str(tmp_path)]) == 1
    assert main(["objects", str(tmp_path / "missing")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_glb_embedded_texture_is_kept(tmp_path, monkeypatch):
    import numpy as np
    import trimesh
    from PIL import Image

    from scenes.objects import load_object

    monkeypatch.setenv("SAGA_CACHE", str(tmp_path / "cache"))
    box = trimesh.creation.box(extents=(0.1, 0.08, 0.06))
    uv = np.random.default_rng(0).random((len(box.vertices), 2))
    img = Image.fromarray((np.random.default_rng(1).random((8, 8, 3)) * 255).astype(np.uint8))
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=img)
    path = tmp_path / "textured_box.glb"
    box.export(path)
    obj = load_object(path)
    assert obj.texture is not None and Path(obj.texture).is_file()
    assert Image.open(obj.texture).size == (8, 8)
    assert obj.uvs is not None and len(obj.uvs) == len(obj.visual_vertices)
    assert str(tmp_path / "cache") in obj.texture  # nothing written beside the user's file
