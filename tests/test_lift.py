"""--lift: the hand lifts the object after the grasp (saga.motion.lift), and the object's per-frame
pose goes through motion.npz, the USD and the evaluation."""
import numpy as np
import pytest
import torch

from saga.body import BODY_BONES, BodyModel, BodyParams
from saga.body.markers import load_vertex_sets
from saga.motion.lift import LiftConfig, lift_motion
from saga.physics import cosine_ramp


@pytest.fixture(scope="module")
def bm():
    return BodyModel("cpu")


def _reaching_body(bm) -> BodyParams:
    p = BodyParams.zeros(1)
    p = p.replace(transl=torch.tensor([[0.0, 0.0, float(bm.standing_height(p.phenotype))]]))
    pose = p.body_pose.clone()
    pose[0, BODY_BONES.index("upperarm01.R")] = torch.tensor([0.0, 0.0, 0.8])
    pose[0, BODY_BONES.index("lowerarm01.R")] = torch.tensor([0.6, 0.0, 0.0])
    return p.replace(body_pose=pose)


def test_lift_raises_the_hand_rigidly_and_keeps_the_stance(bm):
    torch.manual_seed(0)
    p = _reaching_body(bm)
    hand = torch.as_tensor(np.asarray(load_vertex_sets()["right_hand"]))
    cfg = LiftConfig(seconds=0.5, height=0.15)
    params, motion, info = lift_motion(bm, p, hand, 30.0, cfg)
    assert params.batch_size == 15 and motion.shape == (15, 4, 4)
    # the object's motion is rigid and ends about 15 cm up, following the lift check's ramp
    R = motion[:, :3, :3]
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-5)
    rise = motion[:, 2, 3]
    assert abs(rise[-1] - 0.15) < 0.01
    assert np.allclose(rise, 0.15 * cosine_ramp(np.arange(1, 16) / 15), atol=0.01)
    assert np.abs(motion[:, :2, 3]).max() < 0.02  # straight up
    assert info["hand_error_mm"] < 15
    # root, legs and fingers stay those of the grasp: the feet do not move
    with torch.no_grad():
        v0, v = bm.vertices(p)[0], bm.vertices(params)
    vs = load_vertex_sets()
    feet = np.concatenate([vs["left_foot"], vs["right_foot"]])
    assert torch.allclose(v[:, feet], v0[None, feet], atol=1e-5)
    assert torch.equal(params.right_hand, p.right_hand.expand(15, -1, -1))


def test_lifted_sequence_through_npz_usd_and_eval(tmp_path):
    from pxr import Usd, UsdGeom

    from synth.api import export_usd, generate_sequence
    from synth.evaluate import evaluate_run, lift_metrics
    from synth.sequence_io import approach_view

    cfg = {"preset": "fast", "frames": 16, "pipeline": {"lift": {"seconds": 0.3}}}
    seq = generate_sequence("soup_can", seed=3, config=cfg)
    m, meta = seq.arrays, seq.meta
    assert meta["num_frames"] == 25 and meta["grasp_frame"] == 15 and meta["lift"]["frames"] == 9
    P = m["object_poses"]
    assert P.shape == (25, 4, 4)
    assert np.allclose(P[:16], m["object_pose"])  # still until the grasp
    assert 0.13 < P[-1, 2, 3] - P[15, 2, 3] < 0.17
    # the hand carries the object: the grasping hand's vertices keep their place in the object's frame
    hand = m["right_hand_ids"]

    def in_object(t):
        inv = np.linalg.inv(P[t])
        return m["body_vertices"][t, hand] @ inv[:3, :3].T + inv[:3, 3]

    assert np.abs(in_object(24) - in_object(15)).max() < 0.01
    # the USD's object follows motion.npz frame by frame
    usd = export_usd(seq, tmp_path / "scene.usdc")
    stage = Usd.Stage.Open(str(usd))
    prim = next(p for p in stage.Traverse() if p.GetName() == "object")
    for t in (0, 15, 20, 24):
        M = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(t)).T
        assert np.allclose(M, P[t], atol=1e-5)
    # the grasp and motion metrics judge the approach; the lift is measured apart
    view = approach_view(m, meta)
    assert view["body_vertices"].shape[0] == 16 and view["param_transl"].shape[0] == 16
    assert view["object_faces"] is m["object_faces"]
    lift = lift_metrics(m, meta, volume=False)
    assert lift["frames"] == 9 and abs(lift["rise_cm"] - 100 * (P[-1, 2, 3] - P[15, 2, 3])) < 1e-6
    assert lift["heel_slide_cm"] < 0.01
    seq.save(tmp_path / "run" / "sequences" / seq.id)
    res = evaluate_run(tmp_path / "run", volume=False)
    assert res["per_sequence"][0]["frames"] == 16 and res["lift"]["n"] == 1
