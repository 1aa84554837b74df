"""synth.dataset.GraspDataset over a tiny rendered run directory."""
import json
import shutil

import numpy as np
import pytest

from render.sequence import render_sequence
from scenes.scene import SEGMENT_IDS
from synth.dataset import GraspDataset
from tests.toy_scene import toy_scene

W, H = 64, 48


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    scene = toy_scene(num_frames=2, width=W, height=H)
    render_sequence(scene, out / "sequences" / "s000", resolution=(W, H), spp=2, progress=False,
                    contact_view=False)
    return out, scene


def test_dataset_items(run_dir):
    out, scene = run_dir
    ds = GraspDataset(out)
    assert len(ds) == 2 * 2  # 2 cameras x 2 frames
    item = ds[3]
    assert (item["sequence"], item["camera"], item["frame"]) == ("s000", "third", 1)
    assert item["rgb"].shape == (H, W, 3) and item["rgb"].dtype == np.uint8
    assert item["depth"].shape == (H, W) and item["depth"].dtype == np.float32
    assert item["normal"].shape == (H, W, 3)
    assert item["segmentation"].dtype == np.int32
    assert set(np.unique(item["segmentation"]).tolist()) <= set(SEGMENT_IDS.values())
    assert item["contact_object"].shape == item["contact_body"].shape == (H, W)
    np.testing.assert_allclose(item["K"], scene.camera("third").K)
    np.testing.assert_allclose(item["world_to_cam"], scene.camera("third").world_to_cam[1])
    assert item["keypoints_2d"].shape == (3, 2) and item["visibility"].shape == (3,)
    assert item["keypoint_names"][0] == "markers/body_front"
    np.testing.assert_allclose(item["object_pose"], scene.mesh("ball").transforms[1])
    # depth and 3D keypoints agree with the camera: the visible body marker's depth matches the depth map
    uv, z = scene.camera("third").project(item["keypoints_3d"][:1].astype(float), 1)
    assert abs(item["depth"][int(uv[0, 1]), int(uv[0, 0])] - z[0]) < 0.02
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_dataset_single_sequence_and_errors(run_dir, tmp_path):
    out, _ = run_dir
    assert len(GraspDataset(out / "sequences" / "s000", cameras=["first"])) == 2
    with pytest.raises(FileNotFoundError, match="no rendered sequences"):
        GraspDataset(tmp_path)
    bad = tmp_path / "bad"
    shutil.copytree(out / "sequences" / "s000", bad)
    (bad / "annotations.json").write_text("{not json")
    with pytest.raises(ValueError, match="annotations.json"):
        GraspDataset(bad)
