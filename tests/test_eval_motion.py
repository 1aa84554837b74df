"""`synth eval motion` on a raw folder of ASF/AMC and BVH recordings (retargeted and windowed as
`synth data mocap`), and on the window dataset that run leaves behind."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "motion"
needs_data = pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data/motion not present")


def _recordings(root: Path) -> Path:
    """A tiny user tree, linked in place from ../shared: one CMU ASF/AMC clip and one cgspeed BVH."""
    cmu = root / "rec" / "cmu" / "02"
    cmu.mkdir(parents=True)
    (cmu / "02.asf").symlink_to(SHARED / "cmu/asfamc/02/02.asf")
    (cmu / "02_01.amc").symlink_to(SHARED / "cmu/asfamc/02/02_01.amc")
    (root / "rec" / "bvh").mkdir()
    (root / "rec" / "bvh" / "131_01.bvh").symlink_to(SHARED / "cmu/bvh/131_01.bvh")
    return root / "rec"


def _cli(monkeypatch, *argv) -> int:
    from synth.cli import main

    monkeypatch.setattr(sys, "argv", list(sys.argv))  # main() rewrites sys.argv
    return main(["eval", "motion", *argv])


def _finite_table(res: dict) -> None:
    for setting in ("local", "traj+local"):
        assert set(res[setting]) == {"linear", "cnnae", "MotionFill-VAE"}
        for metrics in res[setting].values():
            for k in ("ADE", "skating", "PSKL-J(pred,gt)", "PSKL-J(gt,pred)"):
                assert math.isfinite(metrics[k]), (setting, k, metrics)
    assert math.isfinite(res["gt"]["skating"])


@needs_data
def test_eval_motion_on_raw_recordings(tmp_path, monkeypatch, capsys):
    rec = _recordings(tmp_path)
    out, win = tmp_path / "res.json", tmp_path / "windows"
    # 70 frames at 30 fps per clip, stride 30: windows start at 0 and 9 -> 2 per clip
    rc = _cli(monkeypatch, "--mocap", str(rec), "--max-frames", "70", "--stride", "30", "--samples", "2",
              "--json", str(out), "--windows-out", str(win), "--quiet")
    assert rc == 0, capsys.readouterr().err
    res = json.loads(out.read_text())
    assert res["source"]["kind"] == "raw recordings" and res["split"] == "all"  # own recordings: every window
    assert res["source"]["clips"] == ["bvh/131_01", "cmu/02/02_01"]
    assert res["windows"] == 4 and res["frames"] == 61 and res["samples"] == 2
    _finite_table(res)
    assert res["local"]["linear"]["ADE"] > 0  # walking is not a straight line of markers
    assert res["source"]["retarget_summary"]["marker_err_mean_m"] < 0.01
    assert "| local | MotionFill-VAE |" in capsys.readouterr().out

    # the kept windows are a window dataset: evaluating it gives the same numbers
    from saga.data.dataset import MocapWindows

    assert len(MocapWindows(win, split=None)) == 4
    out2 = tmp_path / "res2.json"
    assert _cli(monkeypatch, "--mocap", str(win), "--split", "all", "--samples", "2", "--json", str(out2)) == 0
    res2 = json.loads(out2.read_text())
    assert res2["source"]["kind"] == "window dataset" and res2["windows"] == 4
    for setting in ("local", "traj+local"):
        for m in ("linear", "cnnae", "MotionFill-VAE"):
            assert res2[setting][m]["ADE"] == pytest.approx(res[setting][m]["ADE"], rel=1e-5)


@needs_data
def test_eval_motion_raw_amc_without_asf(tmp_path, monkeypatch, capsys):
    d = tmp_path / "rec"
    d.mkdir()
    (d / "02_01.amc").symlink_to(SHARED / "cmu/asfamc/02/02_01.amc")
    assert _cli(monkeypatch, "--mocap", str(d), "--quiet") == 2
    assert "no ASF skeleton found" in capsys.readouterr().err


def test_raw_recordings_detection(tmp_path, monkeypatch, capsys):
    from synth.eval_motion import is_raw_recordings

    (tmp_path / "a" / "deep").mkdir(parents=True)
    (tmp_path / "a" / "deep" / "x.BVH").write_text("HIERARCHY\n")
    assert is_raw_recordings(tmp_path / "a")
    (tmp_path / "a" / "index.json").write_text("{}")  # a built window dataset, whatever else it holds
    assert not is_raw_recordings(tmp_path / "a")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "w.npz").write_bytes(b"")
    assert not is_raw_recordings(tmp_path / "b")
    assert _cli(monkeypatch, "--mocap", str(tmp_path / "missing")) == 2
    assert "no such folder" in capsys.readouterr().err


def test_diversity_and_heading_step_metrics():
    """Known answers: two samples 0.3 m apart everywhere; a root turning 2 deg per frame."""
    import numpy as np
    import torch

    from saga.motion import representation as rep
    from saga.motion.baselines import heading_step_deg, sample_diversity

    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 1, 61, 79, 3)).astype(np.float32)
    preds = np.concatenate([a, a + np.array([0.3, 0.0, 0.0], np.float32)], 1)  # (W=3, S=2, T, N, 3)
    assert sample_diversity(preds) == pytest.approx(0.3, rel=1e-5)
    assert sample_diversity(np.concatenate([a, a], 1)) == 0.0
    m0 = rng.normal(scale=0.2, size=(79, 3)).astype(np.float32)
    g = np.radians(2.0) * np.arange(61)
    R = rep.rotz(torch.as_tensor(g, dtype=torch.float32)).numpy()  # (T, 3, 3)
    motion = np.einsum("tij,nj->tni", R, m0)[None]
    assert heading_step_deg(motion) == pytest.approx(2.0, abs=1e-3)
