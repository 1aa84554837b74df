"""How the pipeline chooses among the bootstrap synthesizer's candidates."""
import numpy as np

from saga.pipeline import _pick_candidates


def _lab(accepted, depth):
    m = len(accepted)
    return {"accepted": np.array(accepted), "contact": np.ones(m), "depth_cm": np.array(depth, float),
            "volume_cm3": np.zeros(m), "reason": np.array(["ok" if a else "weak_grasp" for a in accepted])}


def test_an_accepted_unreached_candidate_is_kept_only_when_no_reached_one_is_accepted():
    # 2 samples x 3 candidates; valid = drawn and reached by the IK
    lab = _lab([True, True, False, True, True, False], [0.1, 0.0, 0.0, 0.3, 0.0, 0.0])
    valid = np.array([False, False, False, True, False, False])
    drawn = np.array([True, True, False, True, True, True])
    pick, info = _pick_candidates(lab, valid, 2, 3, drawn=drawn)
    # sample 0: no valid candidate: the accepted unreached one with the least depth; sample 1: the
    # valid accepted one although an unreached one has less depth
    assert pick.tolist() == [1, 3] and info["accepted"] == [True, True]
    # without `drawn`, sample 0 fails as before
    pick, info = _pick_candidates(lab, valid, 2, 3)
    assert info["accepted"] == [False, True] and info["reason"][0] == "no_candidate"
    # a candidate never drawn is never kept
    lab = _lab([True, False, False], [0.0, 0.0, 0.0])
    pick, info = _pick_candidates(lab, np.zeros(3, bool), 1, 3, drawn=np.array([False, True, True]))
    assert info["accepted"] == [False]


def test_physics_holds_rank_accepted_candidates_but_never_rescue_a_rejected_one():
    # one sample, 4 candidates: rejected-but-holding, accepted near-side dropping, accepted far-side
    # holding all three tests, accepted far-side holding one
    lab = _lab([False, True, True, True], [0.0, 0.0, 0.2, 0.0])
    lab["physics"] = np.array([3, 0, 3, 1])
    near = np.array([True, True, False, False])
    valid = np.ones(4, bool)
    pick, info = _pick_candidates(lab, valid, 1, 4, near, holds=lab["physics"])
    assert pick.tolist() == [2] and info["accepted"] == [True]
    assert info["physics_held"] == [3] and info["physics_held_without_selection"] == [0]
    assert info["physics_tried"] == [3]
    # without holds the near-side candidate is kept, as before physics selection
    pick, _ = _pick_candidates(lab, valid, 1, 4, near)
    assert pick.tolist() == [1]


def test_physics_selection_simulates_the_accepted_candidates_of_a_real_grasp_batch():
    """A bootstrap batch of 3 candidates for the built-in soup can: the accepted ones are simulated
    in MuJoCo and the kept grasp holds at least as many tests as the one kept without physics."""
    from dataclasses import replace

    import torch

    from saga.pipeline import Pipeline, PipelineConfig, PipelineInputs
    from scenes.placement import sample_phenotype
    from synth.api import load_object
    from synth.job import _body, _grasp_object
    from synth.physics_eval import convex_parts

    obj = load_object("soup_can")
    bm = _body("cpu")
    gobj = _grasp_object(obj, "cpu")
    parts, _ = convex_parts(obj.vertices, obj.faces)
    pose = np.eye(4, dtype=np.float32)
    pose[:3, 3] = (0.0, 0.6, 0.8)
    top = 0.8 + float(obj.vertices[:, 2].min())  # the can stands on a 60 x 50 cm table
    box = np.array([[-0.3, 0.35, 0.0], [0.3, 0.85, top]], np.float32)
    cfg = PipelineConfig.fast(grasp_source="bootstrap", motion_source="linear", grasp_candidates=3)
    pipe = Pipeline(bm, None, None, None, cfg)
    inp = PipelineInputs(object_id=obj.id, points=obj.points, normals=obj.normals, sdf=gobj.sdf, pose=pose,
                         height=0.8, support_box=box, phenotypes=np.stack([sample_phenotype(np.random.default_rng(0))]),
                         grasp_object=gobj, mesh_vertices=obj.vertices, mesh_faces=obj.faces, convex_parts=parts)
    torch.manual_seed(0)
    _, _, _, g = pipe.grasp(inp, 1, seed=0)
    info = g["info"]
    assert "physics" in g["timings"] and info["physics_tried"][0] == info["accepted_candidates"]
    assert 0 <= info["physics_held_without_selection"][0] <= info["physics_held"][0] <= 3
    # one round only when its kept grasp is accepted and holds in 2 tests, else a second round of 3
    assert info["rounds"][0] in (1, 2)
    if info["rounds"][0] == 1:
        assert info["accepted"][0] and info["physics_held"][0] >= 2
    # off: nothing is simulated
    pipe = Pipeline(bm, None, None, None, replace(cfg, physics_select=False))
    _, _, _, g = pipe.grasp(inp, 1, seed=0)
    assert "physics" not in g["timings"] and "physics_held" not in g["info"]


def test_an_object_too_big_for_one_hand_is_said_so_instead_of_grasped():
    import pytest
    import trimesh

    from saga.grasp.synthesize import one_hand_problem, prepare_object
    from saga.pipeline import GraspFailed
    from synth.api import generate_sequence, load_object

    assert one_hand_problem(prepare_object(load_object("soup_can"))) is None
    box = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    why = one_hand_problem(prepare_object(load_object(box)))
    assert why and "too big for one hand" in why and "40 cm through" in why
    with pytest.raises(GraspFailed, match="too big for one hand"):
        generate_sequence(box, seed=1, config={"preset": "fast", "frames": 16})
