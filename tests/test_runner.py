"""`synth generate` orchestration: seeds, shards, resume after kill -9, failures, workers, manifest."""
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from synth import manifest
from synth.config import GenerateConfig
from synth.runner import shard_indices

REPO = Path(__file__).resolve().parents[1]


def _env(**extra):
    env = dict(os.environ, SYNTH_JOB="tests.fake_job", PYTHONPATH=str(REPO), **extra)
    return env


def _gen(out, *args, env=None, check=True):
    cmd = [sys.executable, "-m", "synth", "generate", "--out", str(out), "--no-render", "--usd", "none",
           "--log-format", "json", *args]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env or _env(), cwd=REPO, timeout=300)
    if check and r.returncode != 0:
        raise AssertionError(f"exit {r.returncode}\n{r.stdout}\n{r.stderr}")
    return r


def _digests(out: Path) -> dict:
    return {p.parent.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((out / "sequences").glob("seq_*/motion.npz"))}


def test_shards_partition_exactly():
    for count, k, n in [(50, 1, 4), (17, 3, 5), (7, 2, 1)]:
        parts = [shard_indices(count, f"{i}/{n}", k) for i in range(n)]
        flat = sorted(x for p in parts for x in p)
        assert flat == list(range(count))
        # whole placement groups stay on one shard
        for p in parts:
            assert all((x // k) in {y // k for y in p} for x in p)


def test_manifest_tolerates_truncated_line(tmp_path):
    m = tmp_path / "manifest.jsonl"
    manifest.append(m, {"id": "a", "status": "done"})
    with open(m, "a") as f:
        f.write('{"id": "b", "sta')  # killed mid-line
    manifest.repair(m)
    manifest.append(m, {"id": "c", "status": "done"})
    assert set(manifest.latest(m)) == {"a", "c"}


@pytest.mark.slow
def test_same_seed_same_outputs_one_and_two_workers(tmp_path):
    _gen(tmp_path / "w1", "--count", "6", "--seed", "3", "--workers", "1")
    _gen(tmp_path / "w2", "--count", "6", "--seed", "3", "--workers", "2")
    d1, d2 = _digests(tmp_path / "w1"), _digests(tmp_path / "w2")
    assert len(d1) == 6 and d1 == d2
    _gen(tmp_path / "w3", "--count", "6", "--seed", "4")
    assert _digests(tmp_path / "w3") != d1
    # --only regenerates one sequence bit-identically
    _gen(tmp_path / "w1", "--count", "6", "--seed", "3", "--only", "seq_00004")
    assert _digests(tmp_path / "w1") == d1


def test_failure_is_recorded_and_batch_completes(tmp_path):
    r = _gen(tmp_path / "f", "--count", "4", env=_env(FAKE_JOB_FAIL="seq_00002"), check=False)
    assert r.returncode == 1
    latest = manifest.latest(tmp_path / "f" / "manifest.jsonl")
    assert latest["seq_00002"]["status"] == "failed"
    err = latest["seq_00002"]["error"]
    assert err["type"] == "RuntimeError" and "injected" in err["message"]
    assert (tmp_path / "f" / err["traceback_file"]).exists()
    assert all(latest[f"seq_0000{i}"]["status"] == "done" for i in (0, 1, 3))
    assert '"event": "summary"' in r.stdout


@pytest.mark.slow
def test_grasp_source_notice_is_one_line_once_per_run(tmp_path):
    from synth.models import source_notices

    notices = source_notices("auto", "linear")
    if not notices:
        pytest.skip("the shipped WholeGrasp-VAE is used by --grasp auto: nothing to announce")
    env = _env(FAKE_JOB_MODELS="1")  # the workers resolve the models as synth.job does
    cmd = [sys.executable, "-m", "synth", "generate", "--out", str(tmp_path / "txt"), "--no-render", "--usd", "none",
           "--count", "4", "--workers", "2", "--motion", "linear"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stderr.replace("\r", "\n").splitlines() if "grasps:" in ln]
    assert lines == [f"synth: {notices[0]}"] and "--grasp vae" in lines[0]
    assert "grasps:" not in r.stdout
    r = _gen(tmp_path / "json", "--count", "4", "--workers", "2", "--motion", "linear", env=env)
    events = [json.loads(ln) for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert [e["message"] for e in events if e["event"] == "notice"] == notices
    assert "grasps:" not in r.stderr


def test_kill_then_resume(tmp_path):
    out = tmp_path / "k"
    cmd = [sys.executable, "-m", "synth", "generate", "--out", str(out), "--no-render", "--usd", "none",
           "--count", "8", "--log-format", "json"]
    p = subprocess.Popen(cmd, env=_env(FAKE_JOB_DELAY="0.4"), cwd=REPO, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.time() + 60
    while time.time() < deadline and len(list((out / "sequences").glob("seq_*/DONE"))) < 3:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    done_before = _digests(out)
    assert 3 <= len(done_before) < 8
    mtimes = {s: (out / "sequences" / s / "motion.npz").stat().st_mtime_ns for s in done_before}
    _gen(out, "--count", "8", "--resume")
    after = _digests(out)
    assert len(after) == 8
    for s, d in done_before.items():  # finished work untouched
        assert after[s] == d
        assert (out / "sequences" / s / "motion.npz").stat().st_mtime_ns == mtimes[s]
    latest = manifest.latest(out / "manifest.jsonl")
    assert sorted(latest) == [f"seq_{i:05d}" for i in range(8)]
    assert all(r["status"] == "done" for r in latest.values())
    assert not list((out / "sequences").glob(".tmp-*"))


def test_resume_lists_a_sequence_committed_just_before_the_kill(tmp_path):
    """Killed between a sequence's DONE and its manifest line: --resume skips the finished sequence
    and appends its record, rebuilt from its meta.json, so the manifest lists every sequence."""
    out = tmp_path / "m"
    _gen(out, "--count", "3")
    lines = (out / "manifest.jsonl").read_text().splitlines()
    kept = [ln for ln in lines if json.loads(ln).get("id") != "seq_00001"]
    (out / "manifest.jsonl").write_text("\n".join(kept) + "\n")
    before = _digests(out)
    _gen(out, "--count", "3", "--resume")
    assert _digests(out) == before  # nothing recomputed
    latest = manifest.latest(out / "manifest.jsonl")
    assert sorted(latest) == ["seq_00000", "seq_00001", "seq_00002"]
    assert latest["seq_00001"]["status"] == "done" and latest["seq_00001"]["recovered"]
    assert latest["seq_00001"]["index"] == 1 and "recovered" not in latest["seq_00000"]


def test_resume_with_changed_config_is_refused(tmp_path):
    out = tmp_path / "c"
    _gen(out, "--count", "2", "--seed", "1")
    r = _gen(out, "--count", "2", "--seed", "2", "--resume", check=False)
    assert r.returncode != 0 and "seed: 1 -> 2" in r.stderr
    r = _gen(out, "--count", "2", "--seed", "1", check=False)
    assert r.returncode != 0 and "--resume" in r.stderr
    # render settings decide the result too: a resumed run refuses them changed, naming the keys
    r = _gen(out, "--count", "2", "--seed", "1", "--spp", "16", "--appearance", "studio", "--resume", check=False)
    assert r.returncode != 0 and "render.spp: 2 -> 16" in r.stderr and "appearance.style: 'varied' -> 'studio'" in r.stderr
    # orchestration keys may change: more sequences, other workers
    _gen(out, "--count", "3", "--seed", "1", "--workers", "1", "--resume")
    assert len(_digests(out)) == 3


def test_resume_refuses_a_config_json_without_the_tree(tmp_path):
    out = tmp_path / "old"
    _gen(out, "--count", "1")
    (out / "config.json").write_text(json.dumps({"result": {"seed": 0}, "resolved": {"seed": 0}}))
    r = _gen(out, "--count", "1", "--resume", check=False)
    assert r.returncode != 0 and "config.json: written by an older synth" in r.stderr


def test_toml_config(tmp_path):
    cfgf = tmp_path / "c.toml"
    cfgf.write_text('[generate]\ncount = 3\nseed = 9\nsamples_per_placement = 3\n')
    _gen(tmp_path / "t", "--config", str(cfgf))
    resolved = json.loads((tmp_path / "t" / "config.json").read_text())["resolved"]
    assert resolved["count"] == 3 and resolved["seed"] == 9 and resolved["samples_per_placement"] == 3
    assert len(_digests(tmp_path / "t")) == 3
    bad = tmp_path / "bad.toml"
    bad.write_text("nonsense = 1\n")
    r = _gen(tmp_path / "t2", "--config", str(bad), check=False)
    assert r.returncode != 0 and f"config file {bad}: unknown key 'nonsense'" in r.stderr


@pytest.mark.slow
def test_ray_executor_locally(tmp_path):
    pytest.importorskip("ray")
    _gen(tmp_path / "r", "--count", "3", "--executor", "ray", "--workers", "2")
    assert len(_digests(tmp_path / "r")) == 3
