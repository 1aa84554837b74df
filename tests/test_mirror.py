"""Left-hand grasps: saga.mirror's body and object mirrors, and a left-hand sequence of a mirrored
placement against the mirror image of the right-hand one."""
import dataclasses

import numpy as np
import pytest
import torch
import trimesh

from saga.body import BodyModel, BodyParams
from saga.body.rotations import axis_angle_to_matrix, matrix_to_rot6d
from saga.mirror import BodyMirror, mirror_box, mirror_grasp_object, mirror_object_pose, mirror_points


@pytest.fixture(scope="module")
def bm():
    return BodyModel("cpu")


def test_mirrored_params_give_the_mirror_image_body(bm):
    torch.manual_seed(0)
    M = BodyMirror(bm)
    assert (M.vertex_perm[M.vertex_perm] == np.arange(len(M.vertex_perm))).mean() > 0.99
    p = BodyParams.zeros(2)
    p = p.replace(body_pose=0.3 * torch.randn_like(p.body_pose), right_hand=0.3 * torch.randn_like(p.right_hand),
                  left_hand=0.2 * torch.randn_like(p.left_hand), phenotype=torch.rand(2, 6),
                  transl=torch.tensor([[0.3, 0.2, 0.9], [1.0, -0.5, 0.8]]),
                  global_orient=matrix_to_rot6d(axis_angle_to_matrix(torch.tensor([[0.1, 0.2, 1.0], [0, 0, -2.0]]))))
    q = M.params(p, 0.4)
    with torch.no_grad():
        v, w = bm.vertices(p).numpy(), bm.vertices(q).numpy()
    d = np.linalg.norm(w - mirror_points(v, 0.4)[:, M.vertex_perm], axis=-1)
    # Anny's rig is symmetric to ~1 mm; its phenotype blend shapes leave a few vertices ~5 mm off
    assert d.mean() < 0.002 and d.max() < 0.01
    back = M.params(q, 0.4)
    for k in ("transl", "global_orient", "body_pose", "left_hand", "right_hand"):
        assert torch.allclose(getattr(back, k), getattr(p, k), atol=1e-5)
    # the left hand's fingers take the right hand's pose, mirrored
    assert not torch.allclose(q.left_hand, p.left_hand)


def test_mirrored_grasp_object_and_world(bm):
    from saga.grasp.synthesize import prepare_object
    from synth.api import load_object

    g = prepare_object(load_object("mug"))
    m = mirror_grasp_object(g)
    q = torch.as_tensor(np.random.default_rng(0).uniform(-0.06, 0.06, (1, 500, 3)), dtype=torch.float32)
    flip = torch.tensor([-1.0, 1.0, 1.0])
    assert torch.allclose(m.sdf(q * flip), g.sdf(q), atol=1e-5)
    assert np.allclose(m.points, g.points * [-1, 1, 1])
    mesh = trimesh.Trimesh(m.vertices, m.faces)
    assert mesh.volume > 0  # faces turned: still outward
    P = np.eye(4)
    P[:3, 3] = [0.7, -0.5, 1.0]
    P2 = mirror_object_pose(P, 0.1)
    assert np.isclose(np.linalg.det(P2[:3, :3]), 1.0)
    # the mirrored object at the mirrored pose is the mirror image of the object at its pose
    pts = g.points[:5].astype(np.float64)
    world = pts @ P[:3, :3].T + P[:3, 3]
    assert np.allclose((pts * [-1, 1, 1]) @ P2[:3, :3].T + P2[:3, 3], mirror_points(world, 0.1))
    box = np.array([[0.2, -1.0, 0.0], [0.5, -0.6, 0.9]])
    assert np.allclose(mirror_box(box, 0.0), [[-0.5, -1.0, 0.0], [-0.2, -0.6, 0.9]])


@pytest.mark.slow
def test_left_hand_grasp_of_the_mirrored_placement_mirrors_the_right_one(bm):
    """The mirror image of the soup can at the mirror image of a placement, grasped with the left
    hand, lands on the mirror image of the right-hand sequence (same seed)."""
    from synth.api import generate_sequence, load_object

    cfg = {"preset": "fast", "frames": 16}
    obj = load_object("soup_can")
    Sx = np.diag([-1.0, 1, 1]).astype(np.float32)
    mv, mf = obj.vertices @ Sx, np.ascontiguousarray(obj.faces[:, ::-1])
    mobj = dataclasses.replace(obj, id="soup_can_mirrored", mesh=trimesh.Trimesh(mv, mf, process=False), vertices=mv,
                               faces=mf, points=obj.points @ Sx, normals=obj.normals @ Sx, visual_vertices=None,
                               visual_faces=None, uvs=None, mesh_hash=obj.mesh_hash + "-mirrored")
    right = generate_sequence(obj, seed=3, config=cfg)
    P, S = right.placement, right.placement.support
    P2 = dataclasses.replace(P, transform=mirror_object_pose(P.transform, 0.0), bearing=-P.bearing,
                             position=mirror_points(P.position, 0.0),
                             support=None if S is None else dataclasses.replace(
                                 S, transform=mirror_object_pose(S.transform, 0.0)))
    left = generate_sequence(mobj, placement=P2, seed=3, config={**cfg, "hand": "left"})
    assert right.meta["hand"] == "right" and left.meta["hand"] == "left"
    M = BodyMirror(bm)
    d = np.linalg.norm(left.arrays["body_vertices"]
                       - mirror_points(right.arrays["body_vertices"], 0.0)[:, M.vertex_perm], axis=-1)
    assert d.max() < 0.02  # measured 1.4 mm
    lh = left.arrays["left_hand_ids"]
    assert d[-1, lh].max() < 0.005
    # the left hand holds it: its contact labels sit on the left hand
    bc = left.arrays["body_contact"][-1].astype(np.float32)
    assert bc[lh].max() > 0.5 and bc[left.arrays["right_hand_ids"]].max() < 0.5
