"""The linear-infill fallback of saga.pipeline: foot contacts come from the foot markers' speed."""
import pytest
import torch

from saga.body import BodyModel
from saga.body.poses import start_pose
from saga.motion.linear import linear_infill
from saga.motion.representation import marker_layout
from saga.pipeline import Pipeline, PipelineConfig


@pytest.fixture(scope="module")
def pipe():
    torch.set_num_threads(1)
    cfg = PipelineConfig.fast(frames=16, grasp_source="bootstrap", motion_source="linear")
    return Pipeline(BodyModel(), config=cfg)


def _moved(p, dxy):
    q = p.replace(transl=p.transl + torch.tensor([[dxy[0], dxy[1], 0.0]]))
    return q


def test_linear_contacts_follow_foot_speed(pipe):
    start = start_pose(pipe.bm, "relaxed")
    # standing still: every foot marker is at rest, all four contacts planted
    m, c = pipe.infill(start, start, 1, seed=0)
    assert m.shape == (1, 16, len(pipe.motion_markers.vertex_ids), 3) and c.shape == (1, 16, 4)
    assert torch.all(c == 1)
    # 1 m in 15 frames at 30 fps = 2 m/s: every foot marker is faster than 75 mm/s, none planted.
    # (guards against contacts that are all ones whatever the motion)
    m, c = pipe.infill(start, _moved(start, (0.0, -1.0)), 1, seed=0)
    assert torch.all(c == 0)


def test_linear_infill_uses_the_heel_and_toe_markers(pipe):
    ids = torch.as_tensor(pipe.motion_markers.vertex_ids)
    with torch.no_grad():
        m0 = pipe.bm(start_pose(pipe.bm, "relaxed"), marker_ids=ids).markers[0]
    feet = torch.as_tensor(marker_layout()["feet"])
    # only the left heel marker moves (slowly: 3 cm over 15 frames = 60 mm/s; then fast)
    mT = m0.clone()
    mT[feet[0], 1] += 0.03
    out = linear_infill(m0, mT, 16, feet, 30.0)
    assert torch.all(out["foot_contact"] == 1)
    mT[feet[0], 1] += 0.5
    out = linear_infill(m0, mT, 16, feet, 30.0)
    assert torch.all(out["foot_contact"][:, 0] == 0) and torch.all(out["foot_contact"][:, 1:] == 1)
    assert torch.allclose(out["markers"][0], m0) and torch.allclose(out["markers"][-1], mT)
