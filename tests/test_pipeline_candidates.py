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
