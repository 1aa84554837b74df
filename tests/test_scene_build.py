"""build_scene: body motion + object + placement + cameras -> a valid AnimatedScene."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import PIL.Image
import pytest
import trimesh

from scenes.build import SKIN_TONE, build_scene, ground_plane
from scenes.cameras import first_person_camera, third_person_camera
from scenes.objects import load_builtin, load_object
from scenes.placement import sample_placement
from scenes.scene import SEGMENT_IDS, Skeleton

T = 6


@pytest.fixture(scope="module")
def mug():
    return load_builtin(ids=["mug"])[0]


def _body():
    """A capsule 'body' (V, 3) walking 0.5 m along -y over T frames."""
    m = trimesh.creation.capsule(height=1.4, radius=0.2, count=[12, 12])
    m.apply_translation([0, 0, 0.9])
    shift = np.zeros((T, 1, 3))
    shift[:, 0, 1] = -np.linspace(0, 0.5, T)
    return (m.vertices[None] + shift).astype(np.float32), np.asarray(m.faces, np.int32)


def _scene(mug, **kw):
    bv, bf = _body()
    rng = np.random.default_rng(0)
    pl = sample_placement(rng, mug, support="pedestal")  # one part (furniture: tests/test_furniture.py)
    cams = [
        third_person_camera(rng, np.concatenate([bv, np.tile(pl.position, (T, 1, 1))], 1), 320, 240),
        first_person_camera(bv[:, :, :].max(1) * [0, 1, 1], np.tile([0, -1.0, 0], (T, 1)), np.tile([0, 0, 1.0], (T, 1))),
    ]
    args = dict(body_vertices=bv, body_faces=bf, obj=mug, object_pose=pl.transform, support=pl.support, fps=30.0,
                cameras=cams, metadata={"seed": 0, "placement": pl.to_json()})
    args.update(kw)
    return build_scene(**args), pl, bv, bf


def test_scene_contents(mug):
    V = _body()[0].shape[1]
    contact = np.random.default_rng(1).random((T, V)).astype(np.float32)
    seg = np.full(V, SEGMENT_IDS["body"], np.int32)
    seg[:10] = SEGMENT_IDS["right_hand"]
    scene, pl, bv, bf = _scene(mug, body_labels={"contact": contact}, body_vertex_segments=seg)
    scene.validate()
    assert scene.num_frames == T and scene.fps == 30.0
    assert [m.name for m in scene.meshes] == ["ground", "support", "object", "body"]
    assert [m.segment for m in scene.meshes] == ["ground", "support", "object", "body"]

    ground = scene.mesh("ground")
    assert np.all(ground.vertices[:, 2] == 0)
    n = np.cross(*(ground.vertices[ground.faces[0, 1:]] - ground.vertices[ground.faces[0, 0]]))
    assert n[2] > 0  # faces up

    obj = scene.mesh("object")
    assert not obj.deforming and obj.transforms.shape == (T, 4, 4)
    np.testing.assert_allclose(obj.world_vertices(3), mug.vertices @ pl.transform[:3, :3].T + pl.transform[:3, 3], atol=1e-6)
    assert obj.material.color == mug.color

    sup = scene.mesh("support")
    top = sup.world_vertices(0)[:, 2].max()
    assert top == pytest.approx(obj.world_vertices(0)[:, 2].min() - 0.002, abs=1e-6)

    body = scene.mesh("body")
    assert body.deforming and body.vertices.shape == bv.shape
    np.testing.assert_array_equal(body.faces, bf)
    assert body.material.color == SKIN_TONE
    np.testing.assert_array_equal(body.vertex_segments, seg)
    np.testing.assert_array_equal(body.label("contact", 2), contact[2])

    assert [c.name for c in scene.cameras] == ["third_person", "first_person_hololens2"]
    assert {l.kind for l in scene.lights} == {"area", "env"}
    area = next(l for l in scene.lights if l.kind == "area")
    assert area.to_world[2, 3] > 2.0
    assert scene.metadata["object_id"] == "mug" and scene.metadata["object_mesh_hash"] == mug.mesh_hash
    assert scene.metadata["seed"] == 0 and scene.metadata["placement"]["support"]["kind"] == "pedestal"


def test_object_labels_on_points_are_carried_to_the_mesh(mug):
    lab = (mug.points[:, 2] > 0).astype(np.float32)  # upper half of the 2048 points in contact
    scene, *_ = _scene(mug, object_labels={"contact": lab})
    obj = scene.mesh("object")
    c = obj.label("contact", 0)
    assert c.shape == (len(obj.vertices),)
    upper = obj.vertices[:, 2] > 0.01
    lower = obj.vertices[:, 2] < -0.01
    assert c[upper].mean() > 0.95 and c[lower].mean() < 0.05
    # per-frame labels and labels already on the vertices pass through
    scene, *_ = _scene(mug, object_labels={"p": np.tile(lab, (T, 1)), "v": np.ones(len(mug.vertices))})
    assert scene.mesh("object").labels["p"].shape == (T, len(mug.vertices))
    np.testing.assert_array_equal(scene.mesh("object").labels["v"], 1.0)
    with pytest.raises(ValueError, match="object label"):
        _scene(mug, object_labels={"bad": np.ones(7)})


def test_textured_object_uses_render_mesh(tmp_path):
    m = trimesh.creation.box(extents=(0.1, 0.06, 0.2))
    m.unmerge_vertices()
    img = PIL.Image.fromarray(np.full((4, 4, 3), 200, np.uint8))
    m.visual = trimesh.visual.TextureVisuals(uv=np.random.default_rng(0).random((len(m.vertices), 2)), image=img)
    m.export(str(tmp_path / "box.obj"))
    box = load_object(tmp_path / "box.obj")
    scene, *_ = _scene(box, object_labels={"contact": np.ones(2048)})
    obj = scene.mesh("object")
    assert obj.uvs is not None and obj.uvs.shape == (len(obj.vertices), 2)
    assert obj.material.texture and Path(obj.material.texture).is_file()
    assert len(obj.vertices) == len(box.visual_vertices) and obj.labels["contact"].shape == (len(obj.vertices),)


def test_options_and_errors(mug):
    scene, pl, bv, bf = _scene(mug, support=None, object_pose=np.tile(np.eye(4), (T, 1, 1)))
    assert [m.name for m in scene.meshes] == ["ground", "object", "body"]
    kp = np.zeros((T, 3, 3), np.float32)
    scene, *_ = _scene(mug, keypoints={"markers": (kp, ["a", "b", "c"])})
    assert scene.keypoints["markers"][1] == ["a", "b", "c"]
    with pytest.raises(ValueError, match="keypoints"):
        _scene(mug, keypoints={"markers": (kp, ["a", "b"])})
    with pytest.raises(ValueError, match="object_pose"):
        _scene(mug, object_pose=np.eye(3))
    with pytest.raises(ValueError, match="body label"):
        _scene(mug, body_labels={"contact": np.ones(5)})
    with pytest.raises(ValueError, match="body_vertex_segments"):
        _scene(mug, body_vertex_segments=np.ones(5))
    with pytest.raises(ValueError, match="body_vertices"):
        _scene(mug, body_vertices=bv[0])


def test_skeleton_is_attached(mug):
    bv, bf = _body()
    V = bv.shape[1]
    local = np.tile(np.eye(4), (T, 1, 1, 1))
    local[:, 0, 1, 3] = -np.linspace(0, 0.5, T)
    sk = Skeleton(joint_names=["root"], parents=np.array([-1]), bind_world=np.eye(4)[None], local=local,
                  bind_points=bv[0], joint_indices=np.zeros((V, 1), np.int32), joint_weights=np.ones((V, 1), np.float32))
    scene, *_ = _scene(mug, skeleton=sk)
    skel = scene.mesh("body").skeleton
    W = skel.world()
    np.testing.assert_allclose(skel.bind_points + W[:, 0, :3, 3][:, None], bv, atol=1e-6)


def test_ground_plane_helper():
    v, f, uv = ground_plane(4.0, (1.0, 2.0))
    np.testing.assert_allclose(v.min(0), [-1, 0, 0])
    np.testing.assert_allclose(v.max(0), [3, 4, 0])
    assert f.shape == (2, 3) and uv.shape == (4, 2)


def test_default_area_light_above_every_camera():
    """A camera above the one-sided area light saw its unlit back as a black patch."""
    from scenes.build import default_lights
    from scenes.cameras import look_at

    low = third_person_camera(np.random.default_rng(0), np.zeros((T, 4, 3)), 64, 48)
    high = type(low)(name="high", width=64, height=48, K=low.K,
                     world_to_cam=np.tile(look_at([5.0, 0.0, 4.2], [0.0, 0.0, 0.8]), (T, 1, 1)))
    area = [li for li in default_lights((0.0, 0.0), [low, high]) if li.kind == "area"][0]
    assert area.to_world[2, 3] >= 4.2 + 0.5
    assert area.intensity > 8.0  # brighter from higher up
    base = [li for li in default_lights((0.0, 0.0)) if li.kind == "area"][0]
    assert base.to_world[2, 3] == 3.0 and base.intensity == 8.0
