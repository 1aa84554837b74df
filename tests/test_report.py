"""`synth report` on a tiny fake run directory (no pipeline run): files, tables, images, failures."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from synth import manifest
from synth.cli import main as cli_main
from synth.report import build_report

T = 5


def _motion(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    body = trimesh.creation.icosphere(subdivisions=1, radius=0.3)  # 42 vertices stand in for Anny's 13718
    v0 = np.asarray(body.vertices) + [0, 0, 0.3]
    walk = np.linspace(0, 0.2, T)[:, None, None] * np.array([1.0, 0, 0])
    bv = (v0[None] + walk).astype(np.float32)  # (T, V, 3)
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    ov = (np.asarray(box.vertices) + [0.2 + 0.3 + 0.05, 0, 0.3]).astype(np.float32)  # touches the last frame
    pts = (rng.uniform(-0.05, 0.05, (64, 3)) + [0.55, 0, 0.3]).astype(np.float32)
    V = bv.shape[1]
    ids = np.arange(V)
    return dict(
        fps=np.float32(30), body_vertices=bv, body_faces=np.asarray(body.faces, np.int32),
        joints=bv[:, :4].copy(), markers=bv[:, :6].copy(), motion_markers=bv[:, :6].copy(),
        object_vertices=ov, object_faces=np.asarray(box.faces, np.int32), object_pose=np.eye(4),
        object_points=pts, object_normals=np.tile([0, 0, 1.0], (64, 1)).astype(np.float32),
        object_contact=rng.uniform(0, 1, 64).astype(np.float32),
        body_contact=rng.uniform(0, 1, (T, V)).astype(np.float16),
        foot_contact=np.zeros((T, 4), np.float32),
        left_heel_ids=ids[:3], right_heel_ids=ids[3:6], left_toe_ids=ids[6:9], right_toe_ids=ids[9:12],
        right_hand_ids=ids[20:30], left_hand_ids=ids[30:40], hand_vertex_ids=ids[20:40],
    )


def _fake_run(root: Path, n_done: int = 2, renders: bool = True) -> Path:
    out = root / "run"
    (out / "sequences").mkdir(parents=True)
    (out / "config.json").write_text(json.dumps({"resolved": {"objects": "builtin", "count": n_done + 1,
                                                              "preset": "fast", "render": {"spp": 2}}}))
    (out / "summary.json").write_text(json.dumps({"done": n_done, "failed": 1, "wall_s": 12.5,
                                                  "mean_stage_s": {"grasp_opt": 1.0, "motion_opt": 2.0}}))
    man = out / "manifest.jsonl"
    objects = ["banana", "mug", "banana"]
    for i in range(n_done):
        sid = f"seq_{i:05d}"
        d = out / "sequences" / sid
        d.mkdir()
        np.savez_compressed(d / "motion.npz", **_motion(i))
        (d / "meta.json").write_text(json.dumps({"id": sid, "object": objects[i], "group": f"g{i:05d}"}))
        (d / "DONE").write_text("x\n")
        if renders and i == 0:
            import matplotlib.pyplot as plt

            for cam in ("third", "first"):
                (d / "rgb" / cam).mkdir(parents=True)
                for t in range(T):
                    plt.imsave(d / "rgb" / cam / f"{t:04d}.png", np.full((6, 8, 3), t / T))
            (d / "contact").mkdir()
            plt.imsave(d / "contact" / "0000.png", np.ones((6, 6, 3)) * 0.5)
            (d / "appearance.json").write_text(json.dumps({"style": "varied"}))
        manifest.append(man, {"id": sid, "index": i, "group": i, "status": "done", "object": objects[i],
                              "timings": {"load": 0.5, "grasp_opt": 1.0 + i, "motion_opt": 2.0, "write": 0.1},
                              "metrics": {"last_contact": 1.0, "last_penetration_cm": 0.1 * i,
                                          "max_hand_step_cm": 3.0 + i, "min_body_z_cm": 0.0,
                                          "last_feet_height_cm": 1.0}})
    fid = f"seq_{n_done:05d}"
    (out / "errors").mkdir()
    (out / "errors" / f"{fid}.txt").write_text("Traceback ...\nValueError: no reachable grasp\n")
    manifest.append(man, {"id": fid, "index": n_done, "group": n_done, "status": "failed",
                          "error": {"type": "ValueError", "message": "no reachable grasp",
                                    "traceback_file": f"errors/{fid}.txt"}})
    return out


def _image_refs(run: Path) -> tuple[list[str], list[str]]:
    html = (run / "report.html").read_text()
    md = (run / "report.md").read_text()
    return re.findall(r'<img src="([^"]+)"', html), re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)


def test_report_tiny_run(tmp_path):
    run = _fake_run(tmp_path)
    res = build_report(run)
    assert res["html"].is_file() and res["md"].is_file()
    html_imgs, md_imgs = _image_refs(run)
    assert html_imgs and html_imgs == md_imgs
    for ref in html_imgs:  # relative, inside the run, and real PNGs (the gallery a JPEG)
        assert not Path(ref).is_absolute()
        p = run / ref
        magic = b"\xff\xd8\xff" if ref.endswith(".jpg") else b"\x89PNG\r\n\x1a\n"
        assert p.is_file() and p.read_bytes()[:len(magic)] == magic, ref
    names = {Path(r).name for r in html_imgs}
    assert {"metric_histograms.png", "per_object.png", "stage_timings.png", "contact_maps.png",
            "frames_seq_00000.png", "frames_seq_00001.png", "contact_render_seq_00000.png"} <= names
    md = (run / "report.md").read_text()
    html = (run / "report.html").read_text()
    # the metric table, ours beside the paper (paper values from synth.evaluate)
    assert "| metric | ours | paper |" in md
    assert re.search(r"\| Contact ratio \| [0-9.]+ \| 0\.94 \|", md)
    assert re.search(r"\| Non-collision \| [0-9.]+ \| 0\.9743 \|", md)
    assert "<th>paper</th>" in html and "0.94" in html
    # the failure with its error
    assert "seq_00002" in md and "ValueError" in md and "no reachable grasp" in md
    assert "no reachable grasp" in html and "errors/seq_00002.txt" in html
    # per-object rows (the failed record has no object and no finished group-mate: "?")
    assert re.search(r"\| banana \| 1 \| 1 \| 1 \|", md) and re.search(r"\| mug \| 1 \| 1 \| 1 \|", md)
    assert re.search(r"\| \? \| 1 \| 0 \| 0 \|", md)
    # the evaluation was computed and cached
    ev = json.loads((run / "eval.json").read_text())
    assert ev["num_evaluated"] == 2 and res["eval"]["metrics"]["contact_ratio"] == ev["metrics"]["contact_ratio"]


def test_report_zero_done(tmp_path):
    run = _fake_run(tmp_path, n_done=0)
    res = build_report(run)
    md = res["md"].read_text()
    assert "No sequence finished" in md and "no reachable grasp" in md
    assert "| Contact ratio | n/a | 0.94 |" in md
    html_imgs, _ = _image_refs(run)
    assert all((run / r).is_file() for r in html_imgs)


def test_report_cli(tmp_path, capsys):
    run = _fake_run(tmp_path, n_done=1, renders=False)
    assert cli_main(["report", str(run), "--quiet", "--no-volume"]) == 0
    assert (run / "report.html").is_file() and (run / "report" / "frames_seq_00000.png").is_file()
    assert cli_main(["report", str(tmp_path / "nope")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_report_shows_a_gallery_of_varied_renders(tmp_path):
    from synth.report import build_report

    res = build_report(_fake_run(tmp_path))
    assert "## Gallery" in res["md"].read_text()
    assert any(p.name == "gallery.jpg" for p in res["images"])
