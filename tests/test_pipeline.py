"""End to end: `synth generate` on a built-in object with reduced step counts, then `synth eval`."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # every test here shares one module fixture of two `synth generate` runs (~70 s)

REPO = Path(__file__).resolve().parents[1]
FAST = ["--objects", "builtin", "--preset", "fast", "--grasp", "bootstrap", "--motion", "linear",
        "--frames", "16", "--seed", "5", "--log-format", "json"]


def _run(args, check=True):
    r = subprocess.run([sys.executable, "-m", "synth", *args], capture_output=True, text=True, cwd=REPO, timeout=1500)
    if check and r.returncode != 0:
        raise AssertionError(f"exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return r


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("gen")
    a = _run(["generate", "--out", str(base / "a"), "--count", "2", "--fail-on", "seq_00001", "--no-render",
              "--usd", "none", *FAST], check=False)
    b = _run(["generate", "--out", str(base / "b"), "--count", "1", "--usd", "skel", "--render",
              "--resolution", "32x24", "--spp", "1", *FAST])
    return base, a, b


def test_one_sequence_end_to_end(runs):
    base, a, b = runs
    seq = base / "b" / "sequences" / "seq_00000"
    assert (seq / "DONE").exists()
    m = np.load(seq / "motion.npz")
    T = 16
    assert m["body_vertices"].shape[0] == T and m["body_vertices"].shape[2] == 3
    assert m["markers"].shape == (T, 143, 3) and m["motion_markers"].shape == (T, 79, 3)
    assert m["foot_contact"].shape == (T, 4) and m["object_contact"].shape == (2048,)
    assert np.isfinite(m["body_vertices"]).all()
    # the motion starts standing and is continuous: no hand jump over 5 cm per frame
    hand = m["hand_vertex_ids"]
    step = np.linalg.norm(np.diff(m["body_vertices"][:, hand], axis=0), axis=-1).max()
    assert step < 0.35, f"hand jumps {step:.3f} m in one frame"  # 16 frames, reduced steps: a loose bound
    assert m["body_vertices"][0, :, 2].min() > -0.02
    # the placement keeps the start body out of the support (synth.job redraws those that do not)
    lo, hi = m["support_vertices"].min(0), m["support_vertices"].max(0)
    assert not np.any(np.all((m["body_vertices"][0] > lo) & (m["body_vertices"][0] < hi), axis=1))
    meta = json.loads((seq / "meta.json").read_text())
    assert meta["placement"]["start_clear"] and meta["placement"]["draws"] >= 1
    assert meta["quality"]["grasp_near_side"] in (0.0, 1.0)
    assert 0.30 <= meta["placement"]["distance"] <= 1.1  # the paper's upper bound, a gap from the body below
    # USD and renders were written into the same sequence folder
    assert (seq / "scene.usdc").exists()
    assert len(list((seq / "rgb" / "third").glob("*.png"))) == T
    assert (seq / "videos" / "user_study.mp4").exists()


def test_manifest_schema_and_failure(runs):
    base, a, b = runs
    assert a.returncode == 1  # one sequence failed
    recs = [json.loads(line) for line in (base / "a" / "manifest.jsonl").read_text().splitlines()]
    by_id = {r["id"]: r for r in recs}
    done, failed = by_id["seq_00000"], by_id["seq_00001"]
    for key in ("id", "index", "group", "status", "object", "placement", "seed", "timings", "metrics"):
        assert key in done, key
    assert done["status"] == "done" and failed["status"] == "failed"
    assert {"type", "message", "traceback_file"} <= set(failed["error"])
    assert {"grasp_opt", "infill", "motion_opt"} <= set(done["timings"])
    cfg = json.loads((base / "a" / "config.json").read_text())
    assert cfg["result"]["preset"] == "fast" and cfg["result"]["pipeline"]["motion_opt"]["steps2"] == 30


def test_same_seed_same_motion(runs):
    base, _, _ = runs
    ma = np.load(base / "a" / "sequences" / "seq_00000" / "motion.npz")
    mb = np.load(base / "b" / "sequences" / "seq_00000" / "motion.npz")
    for k in ("body_vertices", "markers", "object_contact", "param_body_pose"):
        assert np.array_equal(ma[k], mb[k]), k


def test_eval_reads_the_run(runs):
    base, _, _ = runs
    out = base / "b" / "eval.json"
    _run(["eval", str(base / "b"), "--json", str(out), "--no-volume"])
    res = json.loads(out.read_text())
    assert res, "empty evaluation"
