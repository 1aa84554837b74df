"""Stage 1 of saga.pipeline with WholeGrasp-VAE: c samples per requested grasp are optimized in
one batch and the best one by the quality filter is kept (as the bootstrap branch does)."""
import numpy as np
import pytest
import torch

from saga.body import BodyModel
from saga.grasp.synthesize import prepare_object
from saga.grasp.vae import VAEConfig, WholeGraspVAE
from saga.pipeline import Pipeline, PipelineConfig, PipelineInputs, _pick_candidates
from scenes.objects import load_objects
from scenes.placement import sample_placement


def test_pick_candidates_prefers_accepted_then_contact_then_least_interpenetration():
    lab = {"accepted": np.array([False, True, False, False, False, False, True, True, True]),
           "contact": np.array([True, True, False, True, True, False, True, True, True]),
           "depth_cm": np.array([0.1, 0.4, 0.0, 0.3, 0.2, 0.0, 0.1, 0.2, 0.3]),
           "volume_cm3": np.array([0.0, 0.5, 0.0, 0.2, 0.1, 0.0, 1.4, 0.1, 0.6]),
           "reason": np.array(["weak_grasp", "", "no_contact", "weak_grasp", "penetration_depth", "no_contact",
                               "", "", ""])}
    valid = np.ones(9, bool)
    pick, info = _pick_candidates(lab, valid, n=3, c=3)
    # 0: the accepted row 1; 1: none accepted, in contact and least interpenetration -> row 4;
    # 2: all accepted, the shallow but voluminous row 6 loses to row 7 (0.2 cm + 0.1 cm3)
    assert pick.tolist() == [1, 4, 7]
    assert info["accepted"] == [True, False, True] and info["reason"] == ["", "penetration_depth", ""]
    assert info["candidates"] == 3 and info["accepted_candidates"] == 4


@pytest.mark.slow
@pytest.mark.parametrize("c", [2])
def test_vae_grasp_branch_optimizes_all_candidates_and_keeps_one_each(c):
    torch.set_num_threads(1)
    torch.manual_seed(0)
    objs, _ = load_objects("builtin")
    obj = next(o for o in objs if o.id == "soup_can")
    g = prepare_object(obj)
    rng = np.random.default_rng(0)
    pl = sample_placement(rng, obj, height_range=(0.9, 1.0))
    box = None if pl.support is None else pl.support.world_mesh().bounds.astype(np.float32)
    inp = PipelineInputs(object_id=obj.id, points=obj.points, normals=obj.normals, sdf=g.sdf,
                         pose=pl.transform.astype(np.float32), height=float(pl.height), support_box=box)
    model = WholeGraspVAE(VAEConfig()).eval()
    pipe = Pipeline(BodyModel(), config=PipelineConfig.fast(frames=16, motion_source="linear"),
                    grasp_model=model)
    pipe.cfg.grasp_candidates = c
    params, mc, oc, g_info = pipe.grasp(inp, n=2, seed=3)
    assert params.batch_size == 2 and mc.shape == (2, 143) and oc.shape == (2, 2048)
    info = g_info["info"]
    assert info["candidates"] == c and len(info["accepted"]) == 2 and len(info["reason"]) == 2
    assert all(np.isfinite(v).all() for v in params.numpy().values())
    assert 0.0 <= mc.min() and mc.max() <= 1.0


def test_pick_candidates_prefers_the_near_side_among_accepted():
    lab = {"accepted": np.array([True, True, True, False, True, True]),
           "contact": np.ones(6, bool),
           "depth_cm": np.array([0.0, 0.3, 0.1, 0.0, 0.2, 0.1]),
           "volume_cm3": np.zeros(6),
           "reason": np.array(["", "", "", "weak_grasp", "", ""])}
    near = np.array([False, True, False, True, False, False])
    pick, info = _pick_candidates(lab, np.ones(6, bool), n=2, c=3, near=near)
    # 0: the near accepted row 1 beats the shallower far row 0; 1: the near row 3 is not accepted,
    # so the least interpenetrating accepted row 5 is kept
    assert pick.tolist() == [1, 5] and info["near_side"] == [True, False]


def test_near_side_is_the_side_of_the_start():
    from saga.body.poses import start_pose
    from saga.body.model import BodyParams
    from saga.pipeline import _near_side

    bm = BodyModel()
    # two stances 0.5 m either side of an object at (0, -1): start at the origin
    ps = [start_pose(bm, "relaxed", position=(0.0, y)) for y in (-0.5, -1.5)]
    params = BodyParams.cat(ps)
    near = _near_side(bm, params, (0.0, 0.0), np.array([0.0, -1.0]))
    assert near.tolist() == [True, False]


def test_body_volume_check_rejects_an_object_in_the_body():
    """The filter measures the right hand's volume; a candidate with the object in its thigh passes
    it, and the whole-body check (the eval's exact measure) rejects it; the clear one is kept."""
    import trimesh

    from saga.body.model import BodyParams
    from saga.body.poses import start_pose

    bm = BodyModel()
    ps = [start_pose(bm, "relaxed", position=(0.0, y)) for y in (0.0, 1.0)]  # the second 1 m away
    params = BodyParams.cat(ps)
    with torch.no_grad():
        thigh = bm(ps[0]).joints[0, bm.joint_index("upperleg02.L")].numpy()
        verts = bm(params, full=True).vertices.numpy()
    box = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    pose = np.eye(4, dtype=np.float32)
    pose[:3, 3] = thigh  # a 4 cm cube around the mid-thigh joint: inside the leg
    inp = PipelineInputs(object_id="cube", points=np.zeros((1, 3)), normals=np.zeros((1, 3)), sdf=None,
                         pose=pose, height=float(thigh[2]), mesh_vertices=np.asarray(box.vertices),
                         mesh_faces=np.asarray(box.faces))
    lab = {"accepted": np.array([True, True]), "volume_cm3": np.zeros(2, np.float32),
           "reason": np.array(["", ""], dtype=object)}
    Pipeline(bm, config=PipelineConfig(grasp_source="bootstrap", motion_source="linear"))._check_body_volume(lab, verts, inp, np.ones(2, bool))
    assert lab["accepted"].tolist() == [False, True]
    assert lab["reason"][0] == "penetration_volume" and lab["volume_cm3"][0] > 30.0
    assert lab["body_volume_cm3"][1] == 0.0 and lab["volume_cm3"][1] == 0.0
    # an open mesh (one face missing) takes the voxel path and is rejected as well
    inp.mesh_faces = np.asarray(box.faces)[1:]
    lab = {"accepted": np.array([True, True]), "volume_cm3": np.zeros(2, np.float32),
           "reason": np.array(["", ""], dtype=object)}
    Pipeline(bm, config=PipelineConfig(grasp_source="bootstrap", motion_source="linear"))._check_body_volume(
        lab, verts, inp, np.ones(2, bool))
    assert lab["accepted"].tolist() == [False, True] and lab["volume_cm3"][0] > 30.0


def test_infill_keeps_the_motion_least_into_the_support():
    from saga.body.poses import start_pose
    from saga.pipeline import motion_cost
    from synth.models import _load_motion

    torch.manual_seed(0)
    bm = BodyModel()
    pipe = Pipeline(bm, motion_model=_load_motion("cpu"), config=PipelineConfig(frames=61, grasp_source="bootstrap"))
    start = start_pose(bm, "relaxed")
    end = start_pose(bm, "relaxed", position=(0.3, -0.9), yaw=0.4)
    # a pillar on the way, between start and end
    box = np.array([[0.0, -0.55, 0.0], [0.3, -0.35, 1.4]], np.float32)
    cost = lambda m: motion_cost(m[0], box)  # noqa: E731
    one, _ = pipe.infill(start, end, 1, seed=3)  # no support: the first draw
    best, _ = pipe.infill(start, end, 1, seed=3, support_box=box)
    draws = [pipe.infill(start, end, 1, seed=3 + 7919 * j)[0] for j in range(pipe.cfg.motion_candidates)]
    assert torch.equal(one, draws[0])
    assert cost(best) == pytest.approx(min(cost(d) for d in draws))
    assert cost(best) < cost(one)  # the pillar is in the way of the first draw


def test_motion_cost_is_the_summed_deepest_marker_in_the_support():
    from saga.pipeline import motion_cost

    box = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], np.float32)
    m = torch.full((3, 2, 3), 2.0)  # two markers, three frames, outside the box
    assert motion_cost(m, box) == 0.0
    m[1, 0] = torch.tensor([0.5, 0.5, 0.9])  # 0.1 m deep at frame 1
    m[1, 1] = torch.tensor([0.5, 0.5, 0.95])  # shallower at the same frame: the deepest counts
    m[2, 1] = torch.tensor([0.5, 0.8, 0.5])  # 0.2 m deep at frame 2
    assert motion_cost(m, box) == pytest.approx(0.3, abs=1e-6)


def test_vae_candidates_on_the_start_side_go_to_grasp_pose_opt_first():
    from saga.body.markers import load_marker_set
    from saga.pipeline import _near_first, _near_side_markers

    names = load_marker_set("grasp143").names
    m = torch.zeros(3, len(names), 3)
    waist = [names.index(k) for k in ("LFWT", "RFWT", "LBWT", "RBWT")]
    m[0, waist, 0] = -0.5  # pelvis between the start (x = -2) and the object (x = 0)
    m[1, waist, 0] = 0.5  # behind the object
    m[2, waist, 1] = 0.6  # beside it, 90 deg: not the start's side
    m[1, [names.index("ARIEL")], 0] = -3.0  # other markers do not count
    assert _near_side_markers(m, names, (-2.0, 0.0), (0.0, 0.0)).tolist() == [True, False, False]
    near = np.array([False, True, False, True, False, False, False, False])  # 2 samples x 4 draws
    assert _near_first(near, 2, 4, 2).tolist() == [1, 3, 4, 5]  # sample 1 has none: its first two


def test_support_depth_is_the_deepest_vertex_inside_the_box():
    from saga.pipeline import support_depth

    box = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    v = np.array([[[2.0, 2.0, 2.0], [0.5, 0.1, 0.5]], [[0.5, 0.5, 0.97], [-1.0, 0.0, 0.0]]])  # (T=2, V=2, 3)
    assert support_depth(v, box) == pytest.approx(0.1)
    assert support_depth(v[:, :1] + 5.0, box) == 0.0 and support_depth(v, None) == 0.0


def test_a_motion_in_the_support_is_infilled_and_optimized_again(monkeypatch):
    """GraspMotion-Opt's support term can lose to the marker fit; the pipeline then re-infills from
    fresh draws (new seeds), re-optimizes and keeps the motion least into the support."""
    import saga.pipeline as P
    from saga.body.model import BodyParams
    from saga.body.poses import start_pose

    torch.set_num_threads(1)
    bm = BodyModel()
    T = 6
    pipe = Pipeline(bm, config=PipelineConfig.fast(frames=T, motion_source="vae", grasp_source="bootstrap"),
                    motion_model=object())
    rest = start_pose(bm, "relaxed")
    pipe.grasp = lambda inp, n, seed: (rest, np.zeros((1, 143), np.float32), np.zeros((1, 2048), np.float32),
                                       {"timings": {}, "info": {"accepted": [True]}})
    seeds = []

    def infill(start, end, n, seed, support_box=None):
        seeds.append(seed)
        return torch.full((1, T, 79, 3), float(len(seeds))), torch.zeros(1, T, 4)  # markers carry the draw

    monkeypatch.setattr(pipe, "infill", infill)

    class Opt:  # draw k stands the body at x = [0.0, 0.95, 3.0][k - 1]: deep in the box, partly in it, clear
        def __init__(self, *a, **k):
            pass

        def run(self, mi):
            x = [0.0, 0.95, 3.0][int(mi.markers[0, 0, 0]) - 1]
            p = BodyParams.from_numpy({k: np.repeat(v, T, 0) for k, v in rest.numpy().items()})
            return p.replace(transl=p.transl + torch.tensor([x, 0.0, 0.0])), {"draw": int(mi.markers[0, 0, 0])}

    monkeypatch.setattr(P, "GraspMotionOpt", Opt)
    pts = np.zeros((2048, 3), np.float32)
    sdf = type("S", (), {"query": staticmethod(lambda q: torch.ones(q.shape[:-1]))})()
    box = np.array([[-0.5, -0.5, 0.0], [1.0, 0.5, 1.0]], np.float32)  # the rest body at x = 0 is inside it
    inp = PipelineInputs(object_id="o", points=pts, normals=pts, sdf=sdf, pose=np.eye(4, dtype=np.float32),
                         height=1.0, support_box=box, start_xy=(0.0, 2.0))
    (res,) = pipe.run(inp, 1, seed=11)
    assert len(seeds) == 3 and len(set(seeds)) == 3  # the first draw and two retries, each its own seed
    assert res.info["support_retries"] == 2 and res.info["motion_opt"]["draw"] == 3  # the one clear of the box
    assert res.quality["support_depth_cm"] == 0.0
    pipe.cfg.support_retries = 0
    seeds.clear()
    (res,) = pipe.run(inp, 1, seed=11)
    assert len(seeds) == 1 and res.quality["support_depth_cm"] > 2.0
