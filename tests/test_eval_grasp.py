"""`synth eval grasp`: Table-1 evaluation of grasp models beside the bootstrap synthesizer (fast settings)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

OBJECT = "tennis_ball"  # the cheapest built-in object (small, convex)


pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


def _records(n: int) -> list[dict]:
    """Body-shaped grasp records around the built-in tennis ball: Anny's rest markers, shifted so the
    right-hand markers reach the ball, jittered; contacts from distances."""
    from saga.body.model import BodyParams, default_body
    from saga.grasp.parts import grasp_parts
    from scenes.objects import load_builtin

    obj = load_builtin(ids=[OBJECT])[0]
    parts = grasp_parts("cpu")
    with torch.no_grad():
        m0 = default_body()(BodyParams.zeros(1), marker_ids=parts.markers).markers[0].numpy()
    hand = parts.marker_is_rhand.numpy()
    rng = np.random.default_rng(0)
    pts, nrm = np.asarray(obj.points, np.float32), np.asarray(obj.normals, np.float32)
    recs = []
    for i in range(n):
        k = int(rng.integers(len(pts)))
        m = m0 - m0[hand].mean(0) + pts[k] + 0.04 * nrm[k] + rng.normal(0, 0.01, m0.shape)
        d = np.linalg.norm(m[:, None] - pts[None], axis=-1)
        recs.append({"markers": m.astype(np.float32), "marker_contact": (d.min(1) < 0.02).astype(np.float32),
                     "object_points": pts, "object_normals": nrm, "object_contact": (d.min(0) < 0.02).astype(np.float32),
                     "object_height": np.float32(1.0), "object_id": OBJECT})
    return recs


@pytest.fixture(scope="module")
def weights(tmp_path_factory) -> Path:
    """A tiny WholeGrasp-VAE: two training steps, saved with its checksum record."""
    from saga.grasp.train import GraspTensors, train
    from saga.grasp.vae import VAEConfig, WholeGraspVAE
    from synth.weights import save_weights

    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = WholeGraspVAE(VAEConfig())
    data = GraspTensors.from_records(_records(4))
    hist = train(model, data, 1, batch_size=2, max_steps=2)
    assert math.isfinite(hist[-1]["total"])
    path = tmp_path_factory.mktemp("wg") / "wholegrasp.pt"
    save_weights(model.eval(), path, meta={"data": {"train": {"objects": ["cereal_box"]}}})
    return path


def _argv(weights: Path, tmp: Path, *extra) -> list[str]:
    return ["eval", "grasp", "--weights", str(weights), "--object", OBJECT, "--n", "2", "--opt-steps", "3,3,3",
            "--synth-steps", "3,3", "--quiet", *extra]


@pytest.mark.slow
def test_eval_grasp_writes_table_json_and_sheet(weights, tmp_path):
    from synth.cli import main

    js, md, png = tmp_path / "e.json", tmp_path / "e.md", tmp_path / "sheet.png"
    assert main(_argv(weights, tmp_path, "--json", str(js), "--md", str(md), "--sheet", str(png))) == 0
    res = json.loads(js.read_text())
    assert res["settings"]["n"] == 2 and res["settings"]["opt_steps"] == [3, 3, 3]
    (rec,) = res["objects"]
    # the model's record says it trained on cereal_box only: the ball is unseen
    assert rec["object"] == OBJECT and rec["unseen"] is True
    assert set(rec["methods"]) == {"WholeGrasp", "Bootstrap synthesizer"}
    wg, bs = rec["methods"]["WholeGrasp"], rec["methods"]["Bootstrap synthesizer"]
    for row in (wg["without"], wg["with"], bs["with"]):
        assert row["apd"] > 0
        assert 0.0 <= row["contact_ratio"] <= 1.0 and 0.0 <= row["accepted_rate"] <= 1.0
        assert row["volume_cm3"] >= 0.0 and row["depth_cm"] >= 0.0
        assert len(row["per_sample"]["depth_cm"]) == 2
    assert "without" not in bs and wg["seconds_per_grasp"] > 0 and bs["seconds_per_grasp"] > 0
    assert wg["contact_source"] == "predicted"
    assert res["summary"]["unseen"]["objects"] == [OBJECT]
    assert res["summary"]["all"]["WholeGrasp"]["with"]["apd"] == pytest.approx(wg["with"]["apd"])
    c = res["comparison"]["WholeGrasp"]
    assert c["figures"]["contact_ratio"] == pytest.approx(wg["with"]["contact_ratio"])
    assert c["paper"]["contact_ratio"] == 0.94 and set(c["apd_by_object"]) == {OBJECT}
    text = md.read_text()
    assert "| Method | APD" in text
    for row in ("| WholeGrasp w/o opt. |", "| WholeGrasp w/ opt. |", "| Bootstrap synthesizer |"):
        assert row in text
    assert res["sheet"]["object"] == OBJECT and res["sheet"]["samples"] == [0, 1]
    assert png.stat().st_size > 20_000


def test_missing_or_corrupt_weights_give_a_clear_error(weights, tmp_path, capsys):
    from synth.cli import main

    missing = tmp_path / "nope.pt"
    assert main(_argv(missing, tmp_path)) == 2
    err = capsys.readouterr().err
    assert "weights file not found" in err and "nope.pt" in err and "Traceback" not in err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(weights.read_bytes()[:1000])
    bad.with_suffix(".json").write_text(weights.with_suffix(".json").read_text())
    assert main(_argv(bad, tmp_path)) == 2
    assert "corrupt" in capsys.readouterr().err


def test_only_optimized_rows(weights, tmp_path):
    from synth.cli import main

    js = tmp_path / "e.json"
    assert main(_argv(weights, tmp_path, "--no-without", "--no-bootstrap", "--no-volume", "--json", str(js))) == 0
    (rec,) = json.loads(js.read_text())["objects"]
    assert list(rec["methods"]) == ["WholeGrasp"] and set(rec["methods"]["WholeGrasp"]) >= {"with"}
    assert "without" not in rec["methods"]["WholeGrasp"]
    assert rec["methods"]["WholeGrasp"]["with"]["volume_cm3"] is None  # skipped, not zero


def test_bad_options_and_unknown_object(weights, tmp_path, capsys):
    from synth.cli import main

    argv = _argv(weights, tmp_path)
    assert main([*argv[:5], "no_such_object", *argv[6:]]) == 2
    assert "no_such_object" in capsys.readouterr().err
    assert main(_argv(weights, tmp_path, "--opt-steps", "3,3")) == 2
    assert "--opt-steps" in capsys.readouterr().err


def test_dataset_split_and_heuristic_prior(tmp_path):
    import torch

    from saga.body.model import BodyParams, default_body
    from saga.grasp.parts import grasp_parts
    from synth.eval_grasp.evaluation import EvalError, dataset_split, hand_contact_prior, heuristic_threshold

    bm = default_body("cpu")
    params = BodyParams.zeros(4)
    params.transl[:] = torch.tensor([0.0, 0.0, 0.9])
    with torch.no_grad():
        hand = bm(params, vertex_ids=grasp_parts("cpu").rhand).vertices.numpy()  # (4, Vh, 3) world
    centre = np.array([0.3, 0.2, 1.0])
    pts = np.concatenate([hand, hand[:, :2048 - hand.shape[1]]], 1) - centre  # object-centred, as shards
    pts[2:] += 1.0  # grasps 2-3: the object 1 m away from the hand
    placement = np.tile(np.eye(4), (4, 1, 1))
    placement[:, :3, 3] = centre
    body = {f"body/{k}": v for k, v in params.numpy().items()}
    for oid, split in (("bottle", "val"), ("mug", "train")):
        (tmp_path / oid).mkdir()
        np.savez(tmp_path / oid / "b00000.npz", points=pts.astype(np.float32), placement=placement,
                 split=np.array(split), **body)
    # a shard whose placements all failed the filter holds 0 grasps: skipped, not a crash
    empty = {k: v[:0] for k, v in body.items()}
    np.savez(tmp_path / "mug" / "b00001.npz", points=pts[:0].astype(np.float32), placement=placement[:0],
             split=np.array("train"), **empty)
    train_ids, val_ids = dataset_split(tmp_path)
    assert train_ids == ["mug"] and val_ids == ["bottle"]  # sha1 split of the folder names
    prior = hand_contact_prior(tmp_path, train_ids)
    assert prior.shape == (grasp_parts("cpu").rhand.numel(),) and np.allclose(prior, 0.5)
    assert heuristic_threshold(prior) == pytest.approx(0.5)  # a flat prior: its 90th percentile, not 0.7
    assert heuristic_threshold(np.r_[np.full(10, 0.9), np.zeros(10)]) == 0.7
    with pytest.raises(EvalError, match="not found"):
        dataset_split(tmp_path / "missing")


def test_placements_give_one_record_each_and_the_apd_target_uses_their_means(weights, tmp_path):
    from synth.cli import main
    from synth.eval_grasp.evaluation import BOOTSTRAP, apd_by_object

    js, md = tmp_path / "e.json", tmp_path / "e.md"
    assert main(_argv(weights, tmp_path, "--no-without", "--no-volume", "--placements", "2", "--seed", "3",
                      "--json", str(js), "--md", str(md))) == 0
    res = json.loads(js.read_text())
    recs = res["objects"]
    assert [r["seed"] for r in recs] == [3, 4] and res["settings"]["placements"] == 2
    assert recs[0]["placement"] != recs[1]["placement"]  # each seed its own placement
    o = apd_by_object(recs, "WholeGrasp")[OBJECT]
    wg = [r["methods"]["WholeGrasp"]["with"]["apd"] for r in recs]
    bs = [r["methods"][BOOTSTRAP]["with"]["apd"] for r in recs]
    assert o["model"] == pytest.approx(np.mean(wg)) and o["bootstrap"] == pytest.approx(np.mean(bs))
    assert o["placements"] == 2 and o["wins"] == sum(a >= b for a, b in zip(wg, bs))
    assert res["comparison"]["WholeGrasp"]["apd_by_object"][OBJECT] == o
    assert res["summary"]["all"]["WholeGrasp"]["with"]["apd"] == pytest.approx(np.mean(wg))
    text = md.read_text()
    assert "2 placements per object (seeds 3-4" in text and f"APD on {OBJECT}" in text
    assert main(_argv(weights, tmp_path, "--placements", "0")) == 2
