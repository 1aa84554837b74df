"""annotations_coco.json of a rendered Anny scene: read back with pycocotools' COCO, masks equal the
segmentation labels, boxes the masks' extents, keypoints where Anny's COCO regressor's 3D points project,
and visibility flags that follow occlusion and the image bounds."""
import json

import numpy as np
import pytest

from render.camera import intrinsics_from_fov, look_at
from render.coco import COCO_KEYPOINTS, keypoint_flags
from render.exr import read_frame_exr
from render.sequence import render_sequence
from scenes.scene import SEGMENT_IDS, Camera

W, H = 160, 120
T = 2
BODY_IDS = [SEGMENT_IDS[k] for k in ("body", "left_hand", "right_hand")]
CENTER = np.array([0.0, 0.45, 0.9])  # the body's middle (it faces -y, its right is -x)


@pytest.fixture(scope="module")
def anny_seq(tmp_path_factory):
    anny = pytest.importorskip("anny")
    pytest.importorskip("pycocotools")
    import torch
    from anny.keypoints import KeypointsRegressor

    from scenes.build import build_scene
    from scenes.objects import load_builtin
    from scenes.placement import make_support

    model = anny.Anny().to(torch.float32)
    with torch.no_grad():
        out = model(pose_parameters=None, phenotype_kwargs=None)
    V0 = out["vertices"][0].numpy().astype(np.float32)
    F = np.asarray(model.get_triangular_faces(), np.int32)
    V0[:, 2] -= V0[:, 2].min()
    V0[:, 1] += 0.45
    bv = np.stack([V0, V0 + np.array([0.0, -0.05, 0.0], np.float32)])  # one step towards the object
    obj = load_builtin(ids=["soup_can"])[0]
    pose = np.eye(4)
    pose[:3, 3] = (0.0, 0.0, 0.8 + obj.height_offset)
    support = make_support((obj.vertices @ pose[:3, :3].T + pose[:3, 3])[:, :2], 0.8)
    K = intrinsics_from_fov(W, H, 50.0)
    cams = [Camera(name, W, H, K.copy(), np.repeat(look_at(eye, target)[None], T, 0))
            for name, eye, target in (("front", (0.3, -2.6, 1.1), CENTER),  # the can stands in front of the belly
                                      ("side", (-3.0, 0.45, 0.9), CENTER),  # from the body's right
                                      ("close", (0.0, -0.6, 1.45), (0.0, 0.45, 1.35)))]  # the head only
    scene = build_scene(body_vertices=bv, body_faces=F, obj=obj, object_pose=pose, support=support, fps=30.0,
                        cameras=cams, metadata={"object": obj.id, "id": "coco_test"})
    dst = tmp_path_factory.mktemp("coco")
    render_sequence(scene, dst, resolution=(W, H), spp=1, progress=False, contact_view=False, denoise=False)
    reg = KeypointsRegressor.coco(model)  # all of Anny's keypoints, by name
    with torch.no_grad():
        kp = reg({"vertices": torch.as_tensor(bv)}).numpy()
    kp = kp[:, [reg.labels.index(n) for n in COCO_KEYPOINTS]]
    return dst, scene, kp


def _coco(dst):
    from pycocotools.coco import COCO

    return COCO(str(dst / "annotations_coco.json"))


def test_coco_file_reads_with_pycocotools(anny_seq):
    dst, scene, _ = anny_seq
    coco = _coco(dst)
    cats = {c["name"]: c for c in coco.loadCats(coco.getCatIds())}
    assert set(cats) == {"person", "object", "distractor"}
    assert cats["person"]["keypoints"] == COCO_KEYPOINTS and len(COCO_KEYPOINTS) == 17
    imgs = coco.loadImgs(coco.getImgIds())
    assert len(imgs) == 3 * T and {(i["camera"], i["frame"]) for i in imgs} == \
        {(c, t) for c in ("front", "side", "close") for t in range(T)}
    for im in imgs:
        assert (dst / im["file_name"]).is_file() and (im["width"], im["height"]) == (W, H)
    objs = coco.loadAnns(coco.getAnnIds(catIds=[cats["object"]["id"]]))
    assert objs and all(a["attributes"]["name"] == "soup_can" for a in objs)
    assert json.loads((dst / "annotations_coco.json").read_text())["info"]["keypoints_source"] == \
        "anny.keypoints.KeypointsRegressor.coco"


def test_masks_and_boxes_match_the_segmentation_labels(anny_seq):
    dst, _, _ = anny_seq
    coco = _coco(dst)
    person, obj = coco.getCatIds(catNms=["person"])[0], coco.getCatIds(catNms=["object"])[0]
    for im in coco.loadImgs(coco.getImgIds()):
        seg = read_frame_exr(dst / im["exr"])["segmentation"]
        for cat, want in ((person, np.isin(seg, BODY_IDS)), (obj, seg == SEGMENT_IDS["object"])):
            anns = coco.loadAnns(coco.getAnnIds(imgIds=[im["id"]], catIds=[cat]))
            assert len(anns) == int(want.any())
            got = np.zeros_like(want)
            for a in anns:
                m = coco.annToMask(a).astype(bool)
                got |= m
                ys, xs = np.nonzero(m)
                x, y, w, h = a["bbox"]
                assert (x, y, x + w - 1, y + h - 1) == (xs.min(), ys.min(), xs.max(), ys.max())
                assert a["area"] == m.sum() and a["iscrowd"] == 0
            np.testing.assert_array_equal(got, want)


def test_keypoints_project_where_the_3d_keypoints_do(anny_seq):
    dst, scene, kp = anny_seq
    coco = _coco(dst)
    person = coco.getCatIds(catNms=["person"])[0]
    labelled = 0
    for im in coco.loadImgs(coco.getImgIds()):
        (a,) = coco.loadAnns(coco.getAnnIds(imgIds=[im["id"]], catIds=[person]))
        k = np.asarray(a["keypoints"], np.float64).reshape(17, 3)
        uv, z = scene.camera(im["camera"]).project(kp[im["frame"]].astype(np.float64), im["frame"])
        inside = (z > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        np.testing.assert_array_equal(k[:, 2] > 0, inside)
        np.testing.assert_allclose(k[inside, :2], uv[inside], atol=0.01)
        assert np.all(k[~inside] == 0)  # COCO: unlabelled points are (0, 0, 0)
        assert a["num_keypoints"] == int(inside.sum())
        labelled += int(inside.sum())
    assert labelled > 0


def test_visibility_follows_occlusion_and_the_frame(anny_seq):
    dst, _, _ = anny_seq
    coco = _coco(dst)
    person = coco.getCatIds(catNms=["person"])[0]
    flags = {}
    for im in coco.loadImgs(coco.getImgIds()):
        (a,) = coco.loadAnns(coco.getAnnIds(imgIds=[im["id"]], catIds=[person]))
        flags[(im["camera"], im["frame"])] = dict(zip(COCO_KEYPOINTS, a["keypoints"][2::3]))
    for t in range(T):
        front, side, close = flags[("front", t)], flags[("side", t)], flags[("close", t)]
        # facing the camera: the head, shoulders and knees are seen
        assert all(front[n] == 2 for n in ("nose", "left_eye", "right_eye", "left_shoulder", "right_shoulder",
                                           "left_knee", "right_knee")), front
        # from the body's right its left leg and ear are behind the right one, the right side is seen
        assert all(side[n] == 1 for n in ("left_ear", "left_hip", "left_knee")), side
        assert all(side[n] == 2 for n in ("right_ear", "right_shoulder", "right_hip", "right_knee")), side
        # the head-only view: legs and hips are outside the image
        assert all(close[n] == 0 for n in ("left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
                                           "right_ankle")), close
        assert close["nose"] == 2


def test_keypoint_flags_unit():
    depth = np.full((4, 4), 2.0, np.float32)
    depth[0, 0] = 0.0  # background
    uv = np.array([[1.5, 1.5], [1.5, 1.5], [1.5, 1.5], [9.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    z = np.array([2.05, 2.2, 2.2, 1.0, -1.0, 5.0])
    under = np.array([0.01, 0.01, 0.1, 0.0, 0.0, 0.0])
    # 5 cm behind the surface, 1 cm under the skin: within 2 d + 2 cm = 4 cm? no -> occluded
    # 20 cm behind, 10 cm under the skin (tolerance 22 cm): visible; out of the image / behind the camera: 0;
    # over a background pixel: visible
    assert keypoint_flags(uv, z, depth, under).tolist() == [1, 1, 2, 0, 0, 2]
