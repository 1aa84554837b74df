"""Grasp-stability physics (saga.physics, synth.physics_eval): known answers on boxes and plates,
one Anny hand, and the failure rows."""
import numpy as np
import pytest

pytest.importorskip("mujoco")

from saga.physics import PhysicsConfig, mass_properties, simulate_grasp  # noqa: E402


def box(centre, half) -> np.ndarray:
    """(8, 3) corners of an axis-aligned box."""
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    return np.asarray(centre, float) + s * np.asarray(half, float)


def box_mesh(centre, half):
    import trimesh

    m = trimesh.creation.box(extents=2 * np.asarray(half, float))
    m.apply_translation(centre)
    return np.asarray(m.vertices), np.asarray(m.faces)


CUBE_C, CUBE_H = np.array([0.3, -0.2, 1.0]), 0.03  # a 6 cm cube 1 m up


def cube_mass():
    return mass_properties(*box_mesh(CUBE_C, [CUBE_H] * 3))


def run(hulls, fingers=None, friction=1.0, parts=None):
    mp = cube_mass()
    parts = parts if parts is not None else [box(CUBE_C, [CUBE_H] * 3)]
    fingers = fingers if fingers is not None else [True] * len(hulls)
    return simulate_grasp(hulls, fingers, parts, mp["mass"], mp["com"], mp["inertia"], PhysicsConfig(friction=friction))


def test_mass_properties_of_a_box():
    mp = cube_mass()
    assert mp["source"] == "mesh" and not mp["capped"]
    assert mp["mass"] == pytest.approx(500 * 0.06 ** 3)
    assert np.allclose(mp["com"], CUBE_C)
    assert np.allclose(mp["inertia"], np.eye(3) * mp["mass"] * (0.06 ** 2 + 0.06 ** 2) / 12)
    big = mass_properties(*box_mesh([0, 0, 0], [0.1, 0.1, 0.1]))  # 8 l at 500 kg/m^3 = 4 kg: capped
    assert big["capped"] and big["mass"] == 1.0
    assert np.allclose(big["inertia"], np.eye(3) * (0.2 ** 2 + 0.2 ** 2) / 12)


def test_box_resting_on_a_palm_plate_holds():
    plate = box(CUBE_C - [0, 0, CUBE_H + 0.005], [0.05, 0.05, 0.005])  # its top face touches the cube's bottom
    r = run([plate])
    for t in ("static", "squeeze", "lift"):
        assert r[t]["status"] == "ok" and r[t]["held"] and r[t]["touching"], (t, r[t])
        assert r[t]["displacement_m"] < 0.005


def test_box_with_nothing_under_it_falls():
    side = box(CUBE_C + [0.0, 0.2, 0.0], [0.005, 0.05, 0.05])  # 17 cm away
    r = run([side])
    for t in ("static", "squeeze"):
        assert r[t]["status"] == "ok" and not r[t]["held"] and not r[t]["touching"]
        assert r[t]["displacement_m"] == pytest.approx(0.5 * 9.81 * 1.0 ** 2, rel=0.02)  # free fall for 1 s
    assert not r["lift"]["held"]


def test_box_touched_only_from_above_falls():
    lid = box(CUBE_C + [0, 0, CUBE_H + 0.005], [0.05, 0.05, 0.005])
    r = run([lid])
    assert not r["static"]["held"] and not r["squeeze"]["held"] and not r["lift"]["held"]
    assert r["static"]["displacement_m"] > 1.0


def pinch(overlap: float = 2e-4):
    off = CUBE_H + 0.005 - overlap
    return [box(CUBE_C - [off, 0, 0], [0.005, 0.05, 0.05]), box(CUBE_C + [off, 0, 0], [0.005, 0.05, 0.05])]


def test_pinched_box_holds_with_friction_and_falls_without():
    held = run(pinch(), friction=1.0)
    for t in ("static", "squeeze", "lift"):
        assert held[t]["held"], (t, held[t])
    assert held["initial_gap_m"] == pytest.approx(-2e-4, abs=1e-5)
    slip = run(pinch(), friction=1e-4)
    for t in ("static", "squeeze", "lift"):
        assert slip[t]["status"] == "ok" and not slip[t]["held"], (t, slip[t])


def test_squeeze_closes_onto_a_box_held_by_light_contact_only():
    # fingers 1 mm clear of the cube: the static box falls, the 2 mm squeeze catches it
    r = run(pinch(overlap=-0.001), friction=1.0)
    assert not r["static"]["held"]
    assert r["squeeze"]["held"] and r["lift"]["held"], (r["squeeze"], r["lift"])


def test_deep_overlap_is_reported_as_exploded():
    # a plate 2.5 cm into the cube: MuJoCo pushes the cube out far faster than it could fall
    plate = box(CUBE_C - [0, 0, CUBE_H - 0.02], [0.05, 0.05, 0.005])
    r = run([plate], fingers=[False])
    assert r["static"]["status"] == "exploded" and not r["static"]["held"]
    assert "flung" in r["static"]["reason"] or "spins" in r["static"]["reason"]


def test_bad_inputs_are_statuses():
    plate = box(CUBE_C - [0, 0, CUBE_H + 0.005], [0.05, 0.05, 0.005])
    nan = plate.copy()
    nan[0, 0] = np.nan
    r = run([nan])
    assert all(r[t]["status"] == "bad_input" and not r[t]["held"] for t in ("static", "squeeze", "lift"))
    assert run([])["static"]["status"] == "bad_input"
    mp = cube_mass()
    r = simulate_grasp([plate], [True], [box(CUBE_C, [CUBE_H] * 3)], 0.0, mp["com"], mp["inertia"])
    assert r["lift"]["status"] == "bad_input"


# --- synth.physics_eval --------------------------------------------------------------------------
def _fake_sequence(hulls, obj_v, obj_f, pose=None):
    """A motion.npz-like dict: the 'body' is the hull points, one bone each (wrist.R, finger2-1.R ...)."""
    from saga.physics import grasp_bones

    bones = list(grasp_bones("R"))
    labels = ["root"] + bones
    V = np.concatenate(hulls)
    dom = np.concatenate([np.full(len(h), 1 + i) for i, h in enumerate(hulls)])  # hull i -> bones[i]
    pose = np.eye(4) if pose is None else pose
    m = {"body_vertices": V[None].astype(np.float32), "object_vertices": obj_v.astype(np.float32),
         "object_faces": obj_f.astype(np.int32), "object_pose": pose,
         "skin_indices": np.stack([dom, np.zeros_like(dom)], 1).astype(np.int32),
         "skin_weights": np.tile([0.9, 0.1], (len(V), 1)).astype(np.float32),
         "right_hand_ids": np.arange(len(V)), "left_hand_ids": np.arange(0)}
    return m, {"id": "seq_test", "object": "cube", "bone_labels": labels}, bones


def test_physics_for_sequence_rows_and_summary(tmp_path):
    from synth.physics_eval import format_physics, physics_for_sequence, summarize_physics

    v, f = box_mesh(CUBE_C, [CUBE_H] * 3)
    m, meta, bones = _fake_sequence(pinch(), v, f)
    assert bones[1].startswith("finger")  # hull 0 -> wrist (stays), hull 1 -> a finger (squeezes)
    row = physics_for_sequence(m, meta, friction=1.0, cache_dir=tmp_path)
    assert row["status"] == "ok" and row["id"] == "seq_test" and row["hand"] == "right"
    assert row["static"]["held"] and row["squeeze"]["held"] and row["lift"]["held"]
    assert row["mass_kg"] == pytest.approx(0.108) and row["n_hulls"] == 2 and not row["coacd_cached"]
    again = physics_for_sequence(m, meta, friction=0.0, cache_dir=tmp_path)
    assert again["coacd_cached"] and not again["static"]["held"]

    broken = dict(m, object_faces=np.array([[0, 1, 99]] * 4))
    nomesh = {k: x for k, x in m.items() if k != "object_vertices"}
    nanbody = dict(m, body_vertices=np.full_like(m["body_vertices"], np.nan))
    rows = [row, again]
    for bad, status in ((broken, "bad_mesh"), (nomesh, "no_mesh"), (nanbody, "bad_input"), ({}, "bad_input")):
        r = physics_for_sequence(bad, meta, cache_dir=tmp_path)
        assert r["status"] == status and r["reason"] and not r["static"]["held"], r
        rows.append(r)
    import json

    json.dumps(rows, allow_nan=False)  # rows are plain JSON
    s = summarize_physics(rows)
    assert s["all"]["n"] == 6 and s["all"]["static_hold_rate"] == pytest.approx(1 / 6)
    assert s["all"]["statuses"] == {"ok": 2, "bad_mesh": 1, "no_mesh": 1, "bad_input": 2}
    assert s["objects"]["cube"]["lift_rate"] == pytest.approx(1 / 6)
    assert s["all"]["static_displacement"]["n"] == 2 and s["friction"] == [0.0, 1.0]
    assert "cube" in format_physics(s)


def test_convex_parts_cache_matches_a_reread_mesh(tmp_path):
    from synth.physics_eval import convex_parts

    v, f = box_mesh([0, 0, 0], [0.02, 0.03, 0.04])
    parts, info = convex_parts(v, f, tmp_path)
    assert not info["cached"] and len(parts) >= 1
    assert np.allclose(np.concatenate(parts).min(0), v.min(0), atol=1e-3)
    parts2, info2 = convex_parts(v + 3e-6, f, tmp_path)  # float32 round-off of a re-read sequence
    assert info2["cached"] and len(parts2) == len(parts)
    _, info3 = convex_parts(v * 1.1, f, tmp_path)  # same topology, another mesh
    assert not info3["cached"]


def test_anny_hand_palm_up_holds_a_box_palm_down_drops_it(tmp_path):
    """Anny's right hand at rest, turned palm up with a 3 cm cube on the palm: it stays; the same
    hand turned palm down with the cube under it (touching from above): it falls."""
    import torch

    from saga.body.model import BodyParams, default_body
    from saga.physics import grasp_bones
    from synth.physics_eval import physics_for_bodies

    bm = default_body("cpu")
    with torch.no_grad():
        out = bm(BodyParams.zeros(1), full=True)
    V, J = out.vertices[0].numpy().astype(np.float64), out.joints[0].numpy().astype(np.float64)
    dom = bm.skin_weights.argmax(1).numpy()
    lab = list(bm.bone_labels)
    j = lambda n: J[lab.index(n)]  # noqa: E731
    n_palm = np.cross(j("finger2-1.R") - j("finger5-1.R"), j("finger3-1.R") - j("wrist.R"))
    n_palm /= np.linalg.norm(n_palm)  # out of the palm
    hand = np.isin(dom, [lab.index(b) for b in grasp_bones("R")])
    palm = np.isin(dom, [lab.index(f"metacarpal{k}.R") for k in (2, 3, 4)])

    for up, expect in ((n_palm, True), (-n_palm, False)):
        # rotate the body so that `up` points to +z (Rodrigues), the palm centre to 1 m height
        z = np.array([0.0, 0.0, 1.0])
        axis, c = np.cross(up, z), float(up @ z)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = np.eye(3) + K + K @ K / (1 + c)
        centre = V[palm].mean(0)
        W = (V - centre) @ R.T + [0.0, 0.0, 1.0]
        near = np.linalg.norm(W[palm][:, :2], axis=1) < 0.015
        h = 0.015
        if expect:  # cube bottom on the highest palm point under it
            cz = W[palm][near, 2].max() + h + 5e-4
        else:  # cube top against the lowest point of the palm-down hand
            cz = W[palm][near, 2].min() - h - 5e-4
        ov, of = box_mesh([0.0, 0.0, cz], [h] * 3)
        row = physics_for_bodies(W[None], dom, lab, ov, of, None, "R", 1.0, tmp_path)[0]
        assert row["status"] == "ok", row
        assert row["n_hulls"] == int(len(grasp_bones("R")))
        assert hand.sum() > 1000
        for t in ("static", "squeeze", "lift"):
            assert row[t]["held"] is expect, (expect, t, row[t])


def test_eval_grasp_physics_flag(tmp_path, monkeypatch, one_torch_thread):
    """`synth eval grasp --physics`: every method's record gets the hold / lift rates of its grasps."""
    import json

    from synth.cli import main

    monkeypatch.setenv("SAGA_CACHE", str(tmp_path / "cache"))
    js, md = tmp_path / "e.json", tmp_path / "e.md"
    argv = ["eval", "grasp", "--object", "tennis_ball", "--n", "2", "--opt-steps", "3,3,3", "--no-without",
            "--no-volume", "--no-bootstrap", "--physics", "--friction", "0.5", "--quiet", "--json", str(js),
            "--md", str(md)]
    assert main(argv) == 0
    res = json.loads(js.read_text())
    assert res["settings"]["physics"] is True and res["settings"]["friction"] == 0.5
    (rec,) = res["objects"]
    (method,) = rec["methods"].values()
    p = method["physics"]
    assert p["n"] == 2 and p["friction"] == 0.5 and 0.0 <= p["static_hold_rate"] <= 1.0
    assert len(p["per_sample"]["lift"]) == 2 and set(p["statuses"]) <= {"ok", "exploded"}
    assert "## Physics, w/ opt." in md.read_text()


def test_flat_object_parts_are_dropped():
    plate = box(CUBE_C - [0, 0, CUBE_H + 0.005], [0.05, 0.05, 0.005])
    flat = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0.01, 0.01, 0]], float) + CUBE_C
    r = run([plate], parts=[box(CUBE_C, [CUBE_H] * 3), flat])
    assert r["n_parts"] == 1 and r["parts_dropped"] == 1 and r["static"]["held"]
    assert run([plate], parts=[flat])["static"]["status"] == "bad_input"
