"""Bootstrap synthesizer: a built-in box gets an accepted whole-body grasp within a bounded
number of optimizer steps; labels have the paper's shapes; the split is by object."""
import numpy as np
import pytest
import torch

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def box_batch():
    from saga.body.model import default_body
    from saga.grasp.dataset import build_grasp_batch
    from saga.grasp.synthesize import SynthConfig, prepare_object
    from scenes.objects import load_builtin
    from scenes.placement import sample_phenotype, sample_placement

    obj = load_builtin(ids=["sugar_box"])[0]
    g = prepare_object(obj)
    rng = np.random.default_rng(3)
    # pedestals: the box alone on its support (furniture tops and the stance they leave: tests/test_furniture.py)
    pls = [sample_placement(rng, obj, height_range=(0.8, 1.3), support="pedestal") for _ in range(8)]
    phen = np.stack([sample_phenotype(rng) for _ in range(8)])
    cfg = SynthConfig(ik_steps=160, close_steps=140)  # the bound on steps
    return build_grasp_batch(default_body(), g, pls, phen, seed=0, cfg=cfg)


@pytest.mark.slow
def test_box_gets_an_accepted_grasp(box_batch):
    s = box_batch
    assert len(s["markers"]) >= 1, dict(zip(s["rejected_reasons"], s["rejected_counts"]))
    assert s["markers"].shape[1:] == (143, 3) and s["points"].shape[1:] == (2048, 3)
    assert s["object_contact"].shape[1] == 2048 and s["object_contact"].any(1).all()
    assert s["part_contact"][:, 0].all()  # thumb in every accepted grasp
    assert (s["part_contact"][:, 1:].sum(1) >= 2).all()
    assert (s["depth_cm"] <= 0.5).all() and (s["feet_err_cm"] <= 1.0).all()
    # canonicalized at the object centre: object points within the object's size of the origin
    assert np.abs(s["points"]).max() < 0.2


def test_split_is_deterministic_by_object():
    from saga.grasp.dataset import object_split

    assert object_split("sugar_box") == object_split("sugar_box")
    ids = [f"obj{i}" for i in range(200)]
    val = sum(object_split(i) == "val" for i in ids)
    assert 10 < val < 60


@pytest.mark.slow
def test_head_turns_to_the_object_and_the_free_arm_hangs(box_batch):
    """The final stage: in every accepted grasp the face direction is within 30 deg of the eyes-to-object
    line and the left upper arm within 30 deg of hanging (without it: faces 65-70 deg away, straight
    ahead or down, and the free arm 20-40 deg out on average, up to 72)."""
    from saga.body.model import BodyParams, default_body

    s = box_batch
    bm = default_body()
    p = BodyParams.from_numpy({k[5:]: v for k, v in s.items() if k.startswith("body/")})
    with torch.no_grad():
        P = bm(p).bone_poses
    head, eyes = bm.joint_index("head"), [bm.joint_index(f"eye.{k}") for k in "LR"]
    eye = 0.5 * (P[:, eyes[0], :3, 3] + P[:, eyes[1], :3, 3])
    centre = torch.as_tensor(s["placement"][:, :3, 3])  # the box is centred on its origin
    d = torch.nn.functional.normalize(centre - eye, dim=-1)
    ang = torch.rad2deg(torch.arccos((torch.nn.functional.normalize(P[:, head, :3, 2], dim=-1) * d).sum(-1)))
    assert (ang < 30).all(), ang
    arm = P[:, bm.joint_index("lowerarm01.L"), :3, 3] - P[:, bm.joint_index("upperarm01.L"), :3, 3]
    arm_ang = torch.rad2deg(torch.arccos(-torch.nn.functional.normalize(arm, dim=-1)[:, 2]))
    assert (arm_ang < 30).all(), arm_ang


def test_gaze_loss_is_a_hinge_outside_the_cone():
    from saga.grasp import losses as L

    eye = torch.zeros(3, 3)
    target = torch.tensor([[0.0, 1.0, 0.0]] * 3)
    fwd = torch.tensor([[0.0, 1.0, 0.1], [0.0, 1.0, 1.0], [1.0, 0.0, 0.0]], requires_grad=True)
    g = L.gaze_loss(fwd, eye, target, cone_deg=15.0)
    v = g.detach()
    assert float(v[0]) == 0.0 and 0.0 < float(v[1]) < float(v[2])
    g.sum().backward()
    assert float(fwd.grad[1, 1]) < 0  # turning towards +y lowers the loss


def test_stand_near_draws_stances_on_the_start_side():
    from saga.grasp.synthesize import SynthConfig, _hand_frame, prepare_object, sample_candidate
    from scenes.objects import load_builtin
    from scenes.placement import sample_placement

    obj = load_builtin(ids=["mug"])[0]
    g = prepare_object(obj)
    frames = _hand_frame("cpu")
    cfg = SynthConfig()
    start = np.zeros(2)
    rng = np.random.default_rng(0)
    near = {None: [], "start": []}
    for k in range(30):
        pl = sample_placement(rng, obj)
        top = pl.support.top_z
        box = pl.support.world_mesh().bounds
        o = pl.transform[:2, 3]
        for key in near:
            c = sample_candidate(g, pl.transform, top, np.random.default_rng(k), cfg, frames, support_box=box,
                                 stand_near=None if key is None else start)
            if c is not None:
                near[key].append(float((c.root_xy - o) @ (start - o) > 0))
    # without it the stance side follows the object's random yaw; with it the start's side wins
    assert 0.2 < np.mean(near[None]) < 0.8
    assert np.mean(near["start"]) > 0.95


def test_finish_pose_turns_the_face_and_drops_the_free_arm_of_any_grasp_only():
    """finish_pose (the synthesizer's last stage, also run on WholeGrasp-VAE grasps by the pipeline)
    moves the neck, head and left arm alone: a body looking ahead with its left arm raised ends up
    facing an object low at its right with the arm down, and every other parameter is unchanged."""
    from saga.body.model import BODY_BONES, BodyParams, default_body
    from saga.objgeom import ObjectGeometry
    from saga.grasp.synthesize import _LEFT_ARM_MASK, _NECK_MASK, finish_pose, prepare_object
    from scenes.objects import load_builtin

    bm = default_body()
    g = prepare_object(load_builtin(ids=["soup_can"])[0])
    p = BodyParams.zeros(2)
    p.transl[:, 2] = float(bm.standing_height(p.phenotype)[0])
    p.body_pose[:, BODY_BONES.index("upperarm01.L")] = torch.tensor([1.2, 0.0, 0.0])  # raised forward
    with torch.no_grad():
        P0 = bm(p).bone_poses
    head, eyes = bm.joint_index("head"), [bm.joint_index(f"eye.{k}") for k in "LR"]
    eye = 0.5 * (P0[:, eyes[0], :3, 3] + P0[:, eyes[1], :3, 3])
    pose = np.repeat(np.eye(4, dtype=np.float32)[None], 2, 0)
    pose[:, :3, 3] = (eye[0] + torch.tensor([-0.35, -0.45, -0.6])).numpy()  # front right, low
    geom = ObjectGeometry.from_object(g.points, g.normals, g.sdf, pose, None)

    def angles(P):
        d = torch.nn.functional.normalize(geom.points.mean(1) - 0.5 * (P[:, eyes[0], :3, 3] + P[:, eyes[1], :3, 3]), dim=-1)
        gaze = torch.rad2deg(torch.arccos((torch.nn.functional.normalize(P[:, head, :3, 2], dim=-1) * d).sum(-1)))
        arm = P[:, bm.joint_index("lowerarm01.L"), :3, 3] - P[:, bm.joint_index("upperarm01.L"), :3, 3]
        return gaze, torch.rad2deg(torch.arccos(-torch.nn.functional.normalize(arm, dim=-1)[:, 2]))

    g0, a0 = angles(P0)
    q = finish_pose(bm, p, geom)
    with torch.no_grad():
        P1 = bm(q).bone_poses
    g1, a1 = angles(P1)
    assert (g0 > 35).all() and (a0 > 60).all()
    assert (g1 < 0.6 * g0).all() and (g1 < 30).all(), (g0, g1)
    assert (a1 < 35).all(), (a0, a1)
    moved = (_NECK_MASK + _LEFT_ARM_MASK) > 0
    torch.testing.assert_close(q.body_pose[:, ~moved], p.body_pose[:, ~moved], rtol=0, atol=0)
    for k in ("transl", "global_orient", "right_hand", "left_hand", "phenotype"):
        torch.testing.assert_close(getattr(q, k), getattr(p, k), rtol=0, atol=0)
    wrist = bm.joint_index("wrist.R")
    torch.testing.assert_close(P1[:, wrist], P0[:, wrist], rtol=0, atol=1e-6)
