"""MotionFill-VAE: representation, networks, losses, training, world-frame infilling, shipped weights."""
from __future__ import annotations

import json
import math

import numpy as np

import pytest
import torch

from saga.losses import robust_kl
from saga.motion import representation as rep
from saga.motion.localfill import LocalMotionFill
from saga.motion.motionfill import MotionFill, MotionFillConfig, infill_world, prepare, shipped_weights_path
from saga.motion.trajfill import TrajFill

torch.set_num_threads(1)
T = 61
SMALL = MotionFillConfig(frames=T, traj_latent=32, local_latent=16)


@pytest.fixture(scope="module")
def windows():
    from saga.motion.train import synthetic_windows

    return synthetic_windows(6, T, seed=3)


def test_shapes(windows):
    m, c = windows
    b = prepare(m, c)
    assert b["traj"].shape == (6, T + 1, 4) and b["straight"].shape == (6, T + 1, 4)
    assert b["local"].shape == (6, T, 79, 3) and b["vel"].shape == (6, T, 3)
    model = MotionFill(SMALL)
    img, cimg = model.images(b["local"], c, b["vel"])
    assert img.shape == (6, 4, 3 * 79 + 4, T) and cimg.shape == img.shape
    mk, logits, mu, lv = model.local(img, cimg)
    assert mk.shape == (6, 237, T) and logits.shape == (6, 4, T) and mu.shape == (6, 16)
    tr, mu, lv = model.traj(b["traj"], b["straight"])
    assert tr.shape == (6, T + 1, 4) and mu.shape == (6, 32)
    out = model.infill(m[:, 0], m[:, -1], torch.Generator().manual_seed(0))
    assert out["markers"].shape == (6, T, 79, 3) and out["foot_contact"].shape == (6, T, 4)
    assert torch.all((out["foot_contact"] >= 0) & (out["foot_contact"] <= 1))
    L = model.losses(b, "joint")
    assert set(L) >= {"traj", "traj_vel", "kl_traj", "local", "local_vel", "contact", "kl_local", "total"}
    assert torch.isfinite(L["total"])


def test_canonical_frame(windows):
    m, _ = windows
    r0 = rep.root_from_markers(m[:, 0])
    assert torch.allclose(r0, torch.tensor([0.0, 0.0, 1.0, 0.0]).expand_as(r0), atol=1e-5)
    # a rotated + shifted copy canonicalizes to the same windows
    R = rep.rotz(torch.tensor(0.7))
    w = m @ R.T + torch.tensor([1.0, -2.0, 0.0])
    assert torch.allclose(rep.canonicalize(w), m, atol=1e-4)


def test_condition_image_hides_inbetween(windows):
    m, c = windows
    b = prepare(m, c)
    model = MotionFill(SMALL)
    model.norm.fit(b["local"], b["vel"])
    img, cimg = model.images(b["local"], c, b["vel"])
    assert torch.all(cimg[:, 0, :, 1:-1] == 0)
    assert torch.all(cimg[:, 0, -4:] == 0)  # foot contacts are never given
    assert torch.equal(cimg[:, 0, :237, [0, -1]], img[:, 0, :237, [0, -1]])
    assert torch.equal(cimg[:, 1:], img[:, 1:])  # the trajectory channels are the condition
    # changing an in-between frame changes I but not I_c, hence not the decoder's output
    m2 = m.clone()
    m2[:, 30] += 0.3
    b2 = prepare(m2, c)
    img2, cimg2 = model.images(b2["local"], c, b2["vel"])
    assert not torch.allclose(img2[:, 0], img[:, 0])
    z = torch.randn(6, SMALL.local_latent)
    model.eval()
    a1 = model.local.decode(z, cimg)[0]
    # velocities use the pelvis only; shifting all markers of frame 30 moves the pelvis too, so compare
    # with the condition built from the unchanged trajectory
    cimg2[:, 1:] = cimg[:, 1:]
    assert torch.allclose(model.local.decode(z, cimg2)[0], a1)


def test_trajectory_from_velocity_is_exact(windows):
    m, _ = windows
    traj = rep.extend_trajectory(rep.root_from_markers(m))
    v = rep.local_velocity(traj)
    back = rep.integrate_velocity(traj[:, 0], v)
    assert torch.allclose(back, traj, atol=1e-5)
    # and on an arbitrary spinning trajectory (angles beyond +-pi)
    g = torch.linspace(0, 4 * math.pi, 50)[None]
    tr = torch.stack([torch.cos(g) * 2, torch.sin(g * 0.5), torch.cos(g), torch.sin(g)], -1)
    assert torch.allclose(rep.integrate_velocity(tr[:, 0], rep.local_velocity(tr)), tr, atol=1e-4)
    # local <-> global markers
    assert torch.allclose(rep.to_global(rep.to_local(m, traj), traj), m, atol=1e-5)


def test_straight_trajectory_and_trajfill_keep_the_ends():
    g0 = torch.tensor([[0.0, 0.0, 1.0, 0.0]])
    gT = torch.tensor([[1.0, 2.0, 0.0, 1.0]])
    s = rep.straight_trajectory(g0, gT, T)
    assert torch.allclose(s[:, 0], g0) and torch.allclose(s[:, T - 1], gT, atol=1e-6)
    assert torch.allclose(s[:, T, :2] - s[:, T - 1, :2], (gT - g0)[:, :2] / (T - 1), atol=1e-6)  # extrapolated
    assert torch.allclose(s[..., 2:].norm(dim=-1), torch.ones(1, T + 1))  # unit headings
    # the heading turns at a constant rate along the shorter arc, also for a ~180 deg turn
    # (a component-wise lerp of (cos, sin) flips there in one frame)
    for turn in (0.5 * np.pi, 0.99 * np.pi, -0.99 * np.pi, 1.01 * np.pi):
        gT2 = torch.tensor([[1.0, 2.0, np.cos(turn), np.sin(turn)]], dtype=torch.float32)
        steps = rep.wrap_angle(rep.angle(rep.straight_trajectory(g0, gT2, T)).diff(dim=1))
        expect = float(np.arctan2(np.sin(turn), np.cos(turn))) / (T - 1)
        assert torch.allclose(steps, torch.full_like(steps, expect), atol=1e-4)
    tf = TrajFill(T, 32)
    with torch.no_grad():
        for p in tf.parameters():
            p.normal_(0, 0.1)
    out = tf.sample(s, torch.Generator().manual_seed(0))
    assert torch.allclose(out[:, 0], g0) and torch.allclose(out[:, T - 1], gT, atol=1e-6)
    assert not torch.allclose(out, s)


def test_robust_kl():
    mu, lv = torch.zeros(4, 8), torch.zeros(4, 8)
    assert float(robust_kl(mu, lv)) == pytest.approx(0.0, abs=1e-7)
    k = 0.5 * (9.0 * 8)  # mu = 3 in all 8 dims
    assert float(robust_kl(torch.full((4, 8), 3.0), lv)) == pytest.approx(math.sqrt(k * k + 1) - 1, rel=1e-5)


@pytest.mark.slow
def test_tiny_overfit(windows, tmp_path):
    from saga.motion.train import TrainConfig, train

    m, c = windows
    data = {"train": {"markers": m[:2], "contact": c[:2]}, "val": None}
    cfg = TrainConfig(budgets={"traj": 60, "local": 60, "joint": 60, "cnnae": 60},
                      max_epochs={"traj": 80, "local": 1, "joint": 1, "cnnae": 1}, batch_size=4, lr=3e-3,
                      mirror=False)
    res = train(data, tmp_path, SMALL, cfg, log=lambda s: None)
    h = res["history"]
    hs = [x["train"] for x in h if x["stage"] == "traj"]
    assert hs[-1] < 0.5 * hs[0], (hs[0], hs[-1])
    assert {x["stage"] for x in h} == {"traj", "local", "joint", "cnnae"}
    model = MotionFill.load(tmp_path / "motionfill.pt")
    out = model.infill(m[:2, 0], m[:2, -1], torch.Generator().manual_seed(0))
    assert torch.isfinite(out["markers"]).all()
    assert (tmp_path / "loss_curves.png").stat().st_size > 1000 and (tmp_path / "cnnae.pt").is_file()
    assert json.loads((tmp_path / "motionfill.json").read_text())["sha256"]
    # resuming a finished run trains nothing more
    res2 = train(data, tmp_path, SMALL, cfg, log=lambda s: None)
    assert len(res2["history"]) == len(h)


def test_local_cvae_overfits_two_images():
    torch.manual_seed(0)
    net = LocalMotionFill(T, latent=8, widths=(8, 16, 32, 32))
    img = torch.randn(2, 4, 241, T) * 0.1 + torch.sin(torch.linspace(0, 3, T))
    cimg = img.clone()
    cimg[:, 0, :, 1:-1] = 0
    target = img[:, 0, :237]
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    losses = []
    for _ in range(40):
        mk, logits, mu, lv = net(img, cimg)
        loss = (mk - target).abs().mean() + 1e-3 * robust_kl(mu, lv)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert losses[-1] < 0.75 * losses[0], (losses[0], losses[-1])


def _pose(yaw: float, xy=(0.5, -1.0)):
    from saga.body.model import BodyParams
    from saga.body.rotations import matrix_to_rot6d

    p = BodyParams.zeros(1)
    R = rep.rotz(torch.tensor(yaw))
    return p.replace(global_orient=matrix_to_rot6d(R)[None] if matrix_to_rot6d(R).dim() == 1 else matrix_to_rot6d(R),
                     transl=torch.tensor([[xy[0], xy[1], 0.95]]))


def test_infill_world_exact_endpoints():
    from saga.body.markers import load_marker_set
    from saga.body.model import default_body

    bm = default_body("cpu")
    ids = torch.as_tensor(load_marker_set("motion79").vertex_ids)
    start, end = _pose(0.3), _pose(1.2, (1.5, 0.2))
    with torch.no_grad():
        m0 = bm(start, marker_ids=ids).markers[0]
        mT = bm(end, marker_ids=ids).markers
    model = MotionFill(SMALL).eval()
    out = infill_world(model, bm, start, end, m0, mT, T=T, seed=1)
    assert out["markers"].shape == (1, T, 79, 3) and out["foot_contact"].shape == (1, T, 4)
    assert torch.equal(out["markers"][0, 0], m0) and torch.equal(out["markers"][0, -1], mT[0])
    assert torch.isfinite(out["markers"]).all()
    # the in-between frames are mapped back to the world: the untrained model is near-linear, so the
    # middle frame lies between the two ends in the ground plane
    mid = out["markers"][0, T // 2].mean(0)
    assert torch.allclose(mid[:2], 0.5 * (m0.mean(0) + mT[0].mean(0))[:2], atol=0.15)
    # same seed, same motion; other T served by resampling
    again = infill_world(model, bm, start, end, m0, mT, T=T, seed=1)
    assert torch.equal(again["markers"], out["markers"])
    short = infill_world(model, bm, start, end, m0, mT, T=31, seed=1)
    assert short["markers"].shape == (1, 31, 79, 3) and torch.equal(short["markers"][0, -1], mT[0])


def test_infill_turns_without_a_flip():
    """A start and an end 175 deg apart in heading (any object yaw is sampled): the shipped model's
    trajectory turns over the clip instead of flipping mid-way (the straight trajectory's lerp of
    (cos, sin), the paper's Gamma-bar, flips the root up to 125 deg in one frame; as the base it gives
    41-160 deg steps for these 5 seeds)."""
    from saga.body.markers import load_marker_set
    from saga.body.model import default_body

    bm = default_body("cpu")
    ids = torch.as_tensor(load_marker_set("motion79").vertex_ids)
    start, end = _pose(0.0, (0.0, 0.0)), _pose(0.97 * math.pi, (0.6, -0.8))
    with torch.no_grad():
        m0, mT = bm(start, marker_ids=ids).markers, bm(end, marker_ids=ids).markers
    model = MotionFill.load(shipped_weights_path()).eval()
    R, o = rep.canonical_transform(m0)
    c0, cT = rep.to_canonical(m0, R, o), rep.to_canonical(mT, R, o)
    for seed in range(5):
        traj = model.infill(c0, cT, generator=torch.Generator().manual_seed(seed))["traj"][0]
        step = rep.wrap_angle(rep.angle(traj).diff()).abs()
        assert float(step.max()) < math.radians(30), (seed, math.degrees(float(step.max())))


def test_load_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pt"):
        MotionFill.load(tmp_path / "nope.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.pt"):
        MotionFill.load(bad)
    model = MotionFill(SMALL)
    p = tmp_path / "w.pt"
    model.save(p)
    assert MotionFill.load(p).config.traj_latent == 32
    with open(p, "r+b") as f:  # corrupt one byte: the checksum catches it
        f.seek(200)
        b = f.read(1)
        f.seek(200)
        f.write(bytes([b[0] ^ 0xFF]))
    with pytest.raises(ValueError, match="sha256"):
        MotionFill.load(p)


@pytest.mark.skipif(not shipped_weights_path().is_file(), reason="no shipped MotionFill-VAE weights")
def test_shipped_weights(windows):
    import time

    model = MotionFill.load(shipped_weights_path())
    m, _ = windows
    model.infill(m[:1, 0], m[:1, -1])
    g = torch.Generator().manual_seed(0)
    t0 = time.perf_counter()
    out = model.infill(m[:1, 0].expand(10, -1, -1), m[:1, -1].expand(10, -1, -1), g)
    dt = time.perf_counter() - t0
    assert torch.isfinite(out["markers"]).all() and torch.isfinite(out["foot_contact"]).all()
    assert dt < 3.0  # 10 motions take 0.02-0.03 s on an idle core (docs/benchmarks/motionfill.md); 3 s allows a loaded box
    # samples differ (the latent matters) yet stay near the start/end span
    spread = (out["markers"][:, T // 2] - out["markers"][:, T // 2].mean(0)).norm(dim=-1).mean()
    assert spread > 1e-3
    assert (out["markers"][..., 2] > -0.3).all() and (out["markers"][..., 2] < 2.5).all()


def test_cli_train_motion_kl_weight(windows, tmp_path):
    """`synth train motion --kl/--kl-traj` set both lambda_KL in the trained model's config (a 1-epoch run);
    without them the shipped recipe's 3 and 1."""
    import numpy as np

    from synth.cli import main

    m, c = windows
    d = tmp_path / "win"
    d.mkdir()
    np.savez(d / "windows_00000.npz", markers=m.numpy(), foot_contact=c.numpy())
    out = tmp_path / "run"
    argv = ["train", "motion", "--data", str(d), "--out", str(out), "--epochs", "1,1,1,1",
            "--minutes", "1,1,1,1", "--no-mirror"]
    assert main(argv + ["--kl", "7.5", "--kl-traj", "2"]) == 0
    w = MotionFill.load(out / "motionfill.pt").config.loss_weights
    assert w["kl"] == 7.5 and w["kl_traj"] == 2.0
    assert main(argv[:5] + [str(tmp_path / "run2")] + argv[6:]) == 0
    cfg = MotionFill.load(tmp_path / "run2" / "motionfill.pt").config
    assert cfg.loss_weights["kl"] == 3.0 and cfg.loss_weights["kl_traj"] == 1.0 and cfg.traj_basis == 16


def test_trajfill_sine_modes_keep_the_ends_and_old_configs_load_per_state():
    tf = TrajFill(T, 32, basis=16)
    with torch.no_grad():
        for p in tf.parameters():
            p.normal_(0, 0.1)
    g0, gT = torch.tensor([[0.0, 0.0, 1.0, 0.0]]), torch.tensor([[1.0, 2.0, 0.0, 1.0]])
    s = rep.straight_trajectory(g0, gT, T)
    out = tf.sample(s, torch.Generator().manual_seed(0))
    assert torch.allclose(out[:, 0], g0) and torch.allclose(out[:, T - 1], gT, atol=1e-6)
    d = (out - s)[0]  # (T+1, 4): a sum of the 16 sine modes (no content above 4 Hz over 2 s)
    coef = torch.linalg.lstsq(tf.modes, d).solution
    assert float((tf.modes @ coef - d).abs().max()) < 1e-4 * float(d.abs().max())
    assert torch.allclose(tf.modes.norm(dim=0), torch.ones(16))
    # weights saved before the option: their config has no traj_basis -> the appendix's per-state output
    legacy = SMALL.to_dict()
    legacy.pop("traj_basis")
    assert MotionFillConfig.from_dict(legacy).traj_basis == 0
    assert MotionFill(MotionFillConfig.from_dict(legacy)).traj.out.out_features == 4 * (T + 1)


def test_blend_ends_meets_the_given_ends_without_a_jump():
    """The network's own end frames miss the given poses; overwriting them made a jump on the first
    and last transition. blend_ends meets them exactly and spreads the offset over 20 frames."""
    import torch

    from saga.motion.motionfill import blend_ends

    T, N = 61, 5
    t = torch.arange(T, dtype=torch.float32)[None, :, None, None]
    raw = torch.zeros(1, T, N, 3) + t * torch.tensor([0.0, -0.02, 0.0])  # walking 2 cm per frame
    m0 = raw[:, 0] + torch.tensor([0.12, 0.0, 0.0])  # the network missed the start by 12 cm
    mT = raw[:, -1] + torch.tensor([0.0, 0.0, -0.08])  # and the end by 8 cm
    out = blend_ends(raw, m0, mT)
    assert torch.equal(out[:, 0], m0) and torch.equal(out[:, -1], mT)
    pinned = raw.clone()
    pinned[:, 0], pinned[:, -1] = m0, mT
    step = lambda x: (x[:, 1:] - x[:, :-1]).norm(dim=-1).max()  # noqa: E731
    assert step(pinned) > 0.1  # the old way: a 12 cm jump
    assert step(out) < 0.02 + 0.12 * 1.875 / 20 + 1e-4  # the walk plus the quintic ramp's peak speed
    assert torch.allclose(out[:, 20:41], raw[:, 20:41])  # the middle is the network's
