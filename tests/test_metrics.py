"""saga.metrics on analytic cases."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from saga import metrics as M


def _box(extents, center=(0.0, 0.0, 0.0)):
    b = trimesh.creation.box(extents)
    b.apply_translation(center)
    return b


@pytest.fixture(scope="module")
def cubes():
    a = _box((0.1, 0.1, 0.1))
    b = _box((0.1, 0.1, 0.1), (0.09, 0.0, 0.0))  # overlap 1 cm along x
    return a, b


def test_interpenetration_volume_two_cubes_exact(cubes):
    a, b = cubes
    assert M.interpenetration_volume(a.vertices, a.faces, b.vertices, b.faces, method="exact") == pytest.approx(100.0, rel=1e-4)
    assert M.interpenetration_volume(a.vertices, a.faces, b.vertices, b.faces) == pytest.approx(100.0, rel=1e-4)
    far = _box((0.1, 0.1, 0.1), (0.5, 0.0, 0.0))
    assert M.interpenetration_volume(a.vertices, a.faces, far.vertices, far.faces) == 0.0


def test_interpenetration_volume_voxel_fallback(cubes):
    a, b = cubes
    assert M.interpenetration_volume(a.vertices, a.faces, b.vertices, b.faces, method="voxel") == pytest.approx(100.0, rel=0.03)
    # an open mesh (one face removed) cannot go through the exact path; auto falls back
    open_a = trimesh.Trimesh(a.vertices, a.faces[2:], process=False)
    with pytest.raises(ValueError, match="watertight"):
        M.interpenetration_volume(open_a.vertices, open_a.faces, b.vertices, b.faces, method="exact")
    assert M.interpenetration_volume(open_a.vertices, open_a.faces, b.vertices, b.faces) == pytest.approx(100.0, rel=0.05)


def test_interpenetration_depth_sphere_into_box():
    box = _box((0.2, 0.2, 0.1))  # top at z = 0.05
    sph = trimesh.creation.uv_sphere(radius=0.02)
    sph.apply_translation([0.0, 0.0, 0.05 + 0.02 - 0.005])  # pushed 5 mm in
    assert M.interpenetration_depth(sph.vertices, box.vertices, box.faces) == pytest.approx(0.5, abs=1e-3)
    sph.apply_translation([0.0, 0.0, 0.01])  # now 5 mm above
    assert M.interpenetration_depth(sph.vertices, box.vertices, box.faces) == 0.0
    assert M.interpenetration_volume(sph.vertices, sph.faces, box.vertices, box.faces) == 0.0


def test_contact_ratio_and_area():
    obj = _box((0.2, 0.2, 0.1))  # top at z = 0.05
    touching = _box((0.1, 0.1, 0.01), (0.0, 0.0, 0.05 + 0.005 + 0.002))  # bottom 2 mm above the top
    hovering = _box((0.1, 0.1, 0.01), (0.0, 0.0, 0.05 + 0.005 + 0.02))  # 2 cm above
    r = M.contact_ratio([touching.vertices, hovering.vertices, touching.vertices], obj.vertices, obj.faces)
    assert r == pytest.approx(2 / 3)
    # the bottom face (10 cm x 10 cm) is within 5 mm; side faces reach up to 12 mm
    assert M.contact_area(touching.vertices, touching.faces, obj.vertices, obj.faces) == pytest.approx(100.0, rel=1e-4)
    assert M.contact_area(hovering.vertices, hovering.faces, obj.vertices, obj.faces) == 0.0
    # restricted to vertex ids that exclude the bottom corners -> 0
    top_ids = np.nonzero(touching.vertices[:, 2] > 0.056)[0]
    assert M.contact_area(touching.vertices, touching.faces, obj.vertices, obj.faces, vertex_ids=top_ids) == 0.0


def test_grasp_metrics_and_success():
    obj = _box((0.06, 0.06, 0.06), (0.0, 0.0, 1.0))
    body = trimesh.creation.uv_sphere(radius=0.02)
    body.apply_translation([0.0, 0.0, 1.03 + 0.02 - 0.003])  # 3 mm into the object top
    foot = trimesh.creation.box((0.05, 0.05, 0.05))
    foot.apply_translation([0.0, 0.0, 0.025 + 0.004])  # feet 4 mm above the ground
    v = np.concatenate([body.vertices, foot.vertices])
    f = np.concatenate([body.faces, foot.faces + len(body.vertices)])
    r = M.grasp_metrics(v, f, obj.vertices, obj.faces, hand_vertex_ids=np.arange(len(body.vertices)))
    assert r["contact"] and r["success"]
    assert r["depth_cm"] == pytest.approx(0.3, abs=1e-3)
    assert 0.0 < r["volume_cm3"] < 1.0 and r["contact_area_cm2"] > 0.0
    assert r["feet_height_m"] == pytest.approx(0.004, abs=1e-6)
    assert not M.grasp_success(True, 1.5, 0.0)
    assert not M.grasp_success(True, 0.2, 0.05)
    assert not M.grasp_success(False, 0.0, 0.0)
    assert M.grasp_success(True, 1.0, None)


def test_apd():
    x = np.random.default_rng(0).normal(size=(1, 143, 3))
    assert M.apd(np.repeat(x, 5, axis=0)) == 0.0
    y = x + np.array([1.0, 0.0, 0.0]) / np.sqrt(143)  # flattened distance exactly 1
    assert M.apd(np.concatenate([x, y])) == pytest.approx(1.0)
    z = x + 2 * (y - x)
    assert M.apd(torch.tensor(np.concatenate([x, y, z]))) == pytest.approx((1 + 2 + 1) / 3)
    with pytest.raises(ValueError):
        M.apd(x)


def test_ade_min_over_samples():
    gt = np.zeros((10, 143, 3))
    good = gt + np.array([0.03, 0.04, 0.0])  # 5 cm everywhere
    bad = gt + np.array([0.3, 0.0, 0.0])
    assert M.ade(good, gt) == pytest.approx(0.05)
    assert M.ade(np.stack([bad, good, bad]), gt) == pytest.approx(0.05)
    with pytest.raises(ValueError):
        M.ade(np.zeros((3, 5, 143, 3)), gt)


def test_foot_skating():
    T, fps = 30, 30.0
    planted_l = np.tile([[0.1, 0.0, 0.02]], (T, 1))
    planted_r = np.tile([[-0.1, 0.0, 0.02]], (T, 1))
    assert M.foot_skating_ratio(planted_l, planted_r, fps) == 0.0
    slide = np.arange(T)[:, None] * np.array([[0.0, 0.5 / fps, 0.0]])  # 0.5 m/s along y
    assert M.foot_skating_ratio(planted_l + slide, planted_r + slide, fps) == 1.0
    # both heels moving fast but in the air (jump at 30 cm): no skating
    air = np.array([0.0, 0.0, 0.3])
    assert M.foot_skating_ratio(planted_l + slide + air, planted_r + slide + air, fps) == 0.0
    # slow drift (5 cm/s) is below the 75 mm/s threshold
    drift = slide * 0.1
    assert M.foot_skating_ratio(planted_l + drift, planted_r + drift, fps) == 0.0


def test_pskl_j():
    rng = np.random.default_rng(0)
    t = np.linspace(0, 2, 61)[None, :, None, None]
    a = np.sin(2 * np.pi * 1.0 * t) + 0.01 * rng.normal(size=(4, 61, 22, 3))
    kl1, kl2 = M.pskl_j(a, a)
    assert kl1 == pytest.approx(0.0, abs=1e-9) and kl2 == pytest.approx(0.0, abs=1e-9)
    b = np.sin(2 * np.pi * 6.0 * t) + 0.01 * rng.normal(size=(3, 61, 22, 3))
    k_ab, k_ba = M.pskl_j(a, b)
    assert k_ab > 0.5 and k_ba > 0.5
    assert M.power_spectrum(a).sum(axis=1) == pytest.approx(np.ones((4, 66)))


def test_non_collision():
    rng = np.random.default_rng(0)
    v = rng.uniform(-0.5, 0.5, size=(20, 1000, 3))
    v[..., 2] -= v[..., 2].min(axis=1, keepdims=True)  # every frame standing on z=0
    assert M.non_collision_score(v) == 1.0
    sunk = v.copy()
    sunk[:10, :, 2] -= 0.5  # half the frames sunk by 0.5 m (about half their vertices below)
    s = M.non_collision_score(sunk)
    below = (sunk[..., 2] < 0).mean()
    assert s == pytest.approx(1.0 - below)
    assert 0.6 < s < 0.9


def test_non_collision_anny_standing():
    anny = pytest.importorskip("anny")
    model = anny.Anny().to(torch.float32)
    v = model()["vertices"][0].detach().numpy()
    v[:, 2] -= v[:, 2].min()
    assert M.non_collision_score(v) == 1.0


# ---------------------------------------------------------------------------------------------
# synth eval on a tiny synthetic run directory
# ---------------------------------------------------------------------------------------------
def _write_seq(root, sid, group, offset, T=8, with_heels=True, rng=None):
    import json

    rng = rng or np.random.default_rng(0)
    d = root / "sequences" / sid
    d.mkdir(parents=True)
    obj = _box((0.06, 0.06, 0.06), (0.0, 0.0, 1.0))
    hand = _box((0.04, 0.04, 0.02), (0.0, 0.0, 1.03 + 0.01 - offset))  # `offset` m into the object top
    foot = _box((0.1, 0.05, 0.04), (0.0, 0.0, 0.02))
    v = np.concatenate([hand.vertices, foot.vertices]).astype(np.float32)
    f = np.concatenate([hand.faces, foot.faces + len(hand.vertices)]).astype(np.int32)
    verts = np.repeat(v[None], T, axis=0)
    verts[:, len(hand.vertices):, 1] += np.linspace(0, 0.5, T)[:, None]  # feet slide 0.5 m on the ground
    foot_ids = np.arange(len(hand.vertices), len(v))
    arrays = dict(fps=np.float32(30.0), body_vertices=verts, body_faces=f,
                  joints=rng.normal(size=(T, 5, 3)).astype(np.float32),
                  markers=rng.normal(size=(T, 143, 3)).astype(np.float32),
                  object_vertices=obj.vertices.astype(np.float32), object_faces=obj.faces.astype(np.int32),
                  object_pose=np.eye(4), hand_vertex_ids=np.arange(len(hand.vertices)))
    if with_heels:
        arrays.update(left_heel_ids=foot_ids[:4], right_heel_ids=foot_ids[4:])
    np.savez_compressed(d / "motion.npz", **arrays)
    (d / "meta.json").write_text(json.dumps({"id": sid, "group": group, "object": "box"}))
    return arrays


def _manifest(root, recs):
    import json

    with open(root / "manifest.jsonl", "w") as fh:
        for r in recs:
            fh.write(json.dumps(r) + "\n")
        fh.write('{"id": "trunc')  # a truncated last line is skipped


def test_synth_eval_run_dir(tmp_path, capsys):
    import json

    from synth.cli import main

    run = tmp_path / "run"
    a = _write_seq(run, "seq000", "g0", 0.003)
    b = _write_seq(run, "seq001", "g0", 0.001, rng=np.random.default_rng(1))
    _write_seq(run, "seq002", "g1", -0.05, with_heels=False)  # 5 cm above: no contact
    _manifest(run, [{"id": "seq000", "status": "done"}, {"id": "seq001", "status": "done"},
                    {"id": "seq002", "status": "done"}, {"id": "seq003", "status": "failed", "error": "boom"}])
    ref = tmp_path / "ref"
    _write_seq(ref, "gt000", "g0", 0.0, rng=np.random.default_rng(2))
    out = tmp_path / "m.json"
    assert main(["eval", str(run), "--json", str(out), "--reference", str(ref), "--quiet"]) == 0
    table = capsys.readouterr().out
    assert "Contact ratio" in table and "0.94" in table and "0.9743" in table
    res = json.loads(out.read_text())
    m = res["metrics"]
    assert res["num_evaluated"] == 3 and res["num_sequences"] == 4
    assert res["failed_sequences"][0]["id"] == "seq003"
    assert m["contact_ratio"] == pytest.approx(2 / 3)
    assert m["depth_cm"] == pytest.approx((0.3 + 0.1 + 0.0) / 3, abs=1e-3)
    assert m["volume_cm3"] == pytest.approx((16 * 0.3 + 16 * 0.1) / 3, rel=1e-3)  # 4x4 cm x depth
    assert m["skating"] == 1.0 and res["counts"]["skating"] == 2  # seq002 has no heel ids
    assert m["non_collision"] == 1.0
    assert m["success_rate"] == pytest.approx(2 / 3)
    assert m["apd"] == pytest.approx(M.apd(np.stack([a["markers"][-1], b["markers"][-1]])), rel=1e-5)
    assert m["ade"] is not None and m["pskl_j_pred_gt"] is not None and m["pskl_j_gt_pred"] is not None
    per = {r["id"]: r for r in res["per_sequence"]}
    assert per["seq002"]["contact"] is False and "notes" in per["seq002"]


def test_synth_eval_errors(tmp_path, capsys):
    from synth.cli import main

    assert main(["eval", str(tmp_path / "missing")]) == 2
    assert "not a directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["eval", str(tmp_path / "empty")]) == 2
    run = tmp_path / "bad"
    (run / "sequences" / "s0").mkdir(parents=True)
    (run / "sequences" / "s0" / "motion.npz").write_bytes(b"not a zip")
    assert main(["eval", str(run), "--quiet"]) == 1  # nothing evaluable, but a table and JSON
    res_txt = (run / "eval.json").read_text()
    assert "unreadable motion file" in res_txt


def test_support_penetration_known_answers():
    from saga.metrics import support_penetration

    box = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])  # AABB [0, 1]^3
    outside = np.array([[[2.0, 2.0, 2.0], [-0.5, 0.5, 0.5]]])  # (T=1, V=2, 3)
    assert support_penetration(outside, box) == {"support_depth_cm": 0.0, "support_frames": 0.0}
    frames = np.concatenate([outside, np.array([[[0.5, 0.5, 0.97], [3.0, 0.0, 0.0]]])])  # 3 cm under the top
    r = support_penetration(frames, box)
    assert abs(r["support_depth_cm"] - 3.0) < 1e-6 and r["support_frames"] == 0.5
