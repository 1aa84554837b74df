"""--device: refused in one line where the machine cannot run it; on a CUDA GPU the optimizers' pieces
and a whole sequence run there (tests marked `cuda`, skipped without one)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

REPO = Path(__file__).resolve().parents[1]


def test_check_device_accepts_cpu_and_refuses_the_rest_in_one_line(monkeypatch):
    from synth.config import check_device

    assert check_device("cpu") == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for bad, why in (("cuda", "CUDA is not available"), ("cuda:1", "CUDA is not available"),
                     ("tpu", "not a torch device"), ("meta", "only cpu and cuda")):
        with pytest.raises(ValueError, match=why) as e:
            check_device(bad)
        assert "\n" not in str(e.value)


def test_generate_without_cuda_exits_with_one_line(monkeypatch, tmp_path):
    from synth.cli import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit) as e:
        main(["generate", "--device", "cuda", "--count", "1", "--out", str(tmp_path / "run")])
    msg = str(e.value.code)
    assert msg.startswith("synth generate: --device cuda: CUDA is not available") and "\n" not in msg
    assert not (tmp_path / "run").exists()  # refused before anything is written


def test_workers_default_to_the_usable_cores():
    import os

    from synth.config import GenerateConfig, cpu_cores

    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert cpu_cores() == n and GenerateConfig().workers == n


@pytest.mark.cuda
def test_body_model_and_geometry_on_cuda_match_the_cpu():
    from saga.body import BodyModel, BodyParams
    from saga.geometry import nearest
    from saga.objgeom import ObjectGeometry

    g = torch.Generator().manual_seed(0)
    p = BodyParams.zeros(3)
    p.body_pose = 0.2 * torch.randn(3, 35, 3, generator=g)
    p.right_hand = 0.2 * torch.randn(3, 19, 3, generator=g)
    ids = torch.arange(0, 13718, 7)
    cpu, gpu = BodyModel("cpu"), BodyModel("cuda")
    a = cpu(p, vertex_ids=ids)
    b = gpu(p.to("cuda"), vertex_ids=ids.cuda())
    assert torch.allclose(a.vertices, b.vertices.cpu(), atol=1e-4)
    assert torch.allclose(a.joints, b.joints.cpu(), atol=1e-4)
    # the CPU k-d tree search on CUDA tensors gives CUDA indices
    d2, idx = nearest(b.vertices[:, :50], b.vertices[:, 50:], method="kdtree")
    assert idx.device.type == "cuda"
    d = torch.randn(256, 3, generator=g)
    d = d / d.norm(dim=1, keepdim=True)
    geom = ObjectGeometry.from_object(0.05 * d.numpy(), d.numpy(), lambda q: q.norm(dim=-1) - 0.05,
                                      np.eye(4, dtype=np.float32)[None], np.array([[[-1, -1, 0], [1, 1, 0.5]]]),
                                      device="cuda")
    q = torch.randn(2, 10, 3, device="cuda")
    assert torch.allclose(geom.query(q), q.norm(dim=-1) - 0.05, atol=1e-6)
    assert geom.support_sdf(q).device.type == "cuda"


@pytest.mark.cuda
@pytest.mark.slow
def test_generate_a_sequence_on_cuda(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "synth", "generate", "--device", "cuda", "--objects", "builtin",
                        "--count", "1", "--preset", "fast", "--usd", "none", "--no-render", "--workers", "1",
                        "--out", str(out)], capture_output=True, text=True, cwd=REPO, timeout=1500)
    assert r.returncode == 0, r.stderr[-3000:]
    z = np.load(next((out / "sequences").glob("*/motion.npz")))
    assert np.isfinite(z["body_vertices"]).all()
