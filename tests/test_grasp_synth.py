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
    pls = [sample_placement(rng, obj, height_range=(0.8, 1.3)) for _ in range(8)]
    phen = np.stack([sample_phenotype(rng) for _ in range(8)])
    cfg = SynthConfig(ik_steps=160, close_steps=140)  # the bound on steps
    return build_grasp_batch(default_body(), g, pls, phen, seed=0, cfg=cfg)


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
