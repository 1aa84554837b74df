"""GraspMotion-Opt's planted-foot labels (saga.motion_opt.stance_labels)."""
import pytest
import torch

from saga.motion_opt import MotionOptConfig, stance_labels, stances

T, FPS = 61, 30.0


def _glide(speed: float, T: int = T) -> torch.Tensor:
    """Both feet carried forward (-y) at `speed` m/s, 20 cm apart: a gliding fit, no steps."""
    t = torch.arange(T, dtype=torch.float32) / FPS
    c = torch.zeros(T, 2, 3)
    c[:, :, 1] = -speed * t[:, None]
    c[:, 0, 0], c[:, 1, 0] = 0.1, -0.1
    return c


def _check_support(planted: torch.Tensor):
    assert planted.dtype == torch.bool and planted.shape == (T, 2)
    assert planted.any(1).all(), "a frame without a support foot"
    # every transition keeps one foot planted at both of its frames (support changes via double support)
    assert (planted[:-1] & planted[1:]).any(1).all(), "support switched L <-> R without double support"


def _stances(planted: torch.Tensor, side: int) -> list[tuple[int, int]]:
    out, start = [], None
    for t, m in enumerate(planted[:, side].tolist() + [False]):
        if m and start is None:
            start = t
        elif not m and start is not None:
            out.append((start, t))
            start = None
    return out


def test_gliding_fit_gets_alternating_steps():
    cfg = MotionOptConfig()
    c = _glide(0.75)
    low = torch.full((T, 2), 0.01)
    p = torch.full((T, 4), 0.2)  # the predicted contacts say nothing is planted
    planted = stance_labels(c, low, p, FPS, cfg)
    _check_support(planted)
    single = planted[:, 0] ^ planted[:, 1]
    assert single.float().mean() > 0.7  # walking: mostly single support
    for side in (0, 1):
        stances = _stances(planted, side)
        assert len(stances) >= 2, "the body travels 1.5 m: each foot must step"
        for a, b in stances:  # the body never carries a planted foot much beyond stance_reach
            drift = (c[b - 1, side, :2] - c[a, side, :2]).norm()
            assert drift <= cfg.stance_reach + 0.75 / FPS + 1e-6


def test_standing_body_keeps_both_feet_planted():
    planted = stance_labels(_glide(0.0), torch.full((T, 2), 0.0), torch.full((T, 4), 0.9), FPS, MotionOptConfig())
    assert planted.all()


def test_lifted_fast_foot_is_the_swing_foot():
    cfg = MotionOptConfig()
    c = _glide(0.0)
    low = torch.zeros(T, 2)
    # frames 20-40: the right foot lifts 10 cm and moves at 1 m/s, the left stays
    c[20:41, 1, 1] = -torch.arange(21, dtype=torch.float32) / FPS
    c[41:, 1, 1] = c[40, 1, 1]
    low[22:39, 1] = 0.10
    planted = stance_labels(c, low, torch.full((T, 4), 0.5), FPS, cfg)
    _check_support(planted)
    assert planted[:, 0].all()
    assert not planted[25:36, 1].any() and planted[:15, 1].all() and planted[-10:, 1].all()


def test_foot_fixed_apart_by_both_ends_must_step():
    """The start pose and the grasp put the left foot 15 cm apart: it cannot stay planted throughout,
    even though the body barely moves and the VAE says both feet are in contact."""
    c = _glide(0.0)
    c[:, 0, 1] = -0.15 * torch.arange(T) / (T - 1)  # a slow creep (4.5 mm/s), well within stance_reach
    planted = stance_labels(c, torch.zeros(T, 2), torch.full((T, 4), 0.9), FPS, MotionOptConfig())
    _check_support(planted)
    assert not planted[:, 0].all()


def test_stances_index_the_planted_runs():
    p = torch.tensor([[1, 0], [1, 1], [0, 1], [0, 1], [1, 1], [1, 0]], dtype=torch.bool)
    frame, stance, side = stances(p)
    assert frame.tolist() == [0, 1, 4, 5, 1, 2, 3, 4]
    assert stance.tolist() == [0, 0, 1, 1, 2, 2, 2, 2] and side.tolist() == [0, 0, 1]


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="centroid"):
        stance_labels(torch.zeros(T, 3), torch.zeros(T, 2), torch.zeros(T, 4), FPS, MotionOptConfig())
    with pytest.raises(ValueError, match="contact"):
        stance_labels(torch.zeros(T, 2, 3), torch.zeros(T, 2), torch.zeros(T, 2), FPS, MotionOptConfig())


def test_initial_motion_slerps_a_half_turn():
    """The start/end interpolation that GraspMotion-Opt starts from turns the root at a constant rate,
    also when the two are ~180 deg apart (a lerp of 6D rotations degenerates there)."""
    import math

    from saga.body.model import BodyParams
    from saga.body.rotations import matrix_to_rot6d, rot6d_to_matrix, yaw_matrix
    from saga.motion_opt import _lerp_params

    a = BodyParams.zeros(1)
    b = a.replace(global_orient=matrix_to_rot6d(yaw_matrix(torch.tensor([0.98 * math.pi]))),
                  transl=torch.tensor([[1.0, 0.0, 0.0]]))
    p = _lerp_params(a, b, 31)
    R = rot6d_to_matrix(p.global_orient)  # (31, 3, 3)
    assert torch.allclose(R[0], torch.eye(3), atol=1e-6) and torch.allclose(R[-1], rot6d_to_matrix(b.global_orient)[0], atol=1e-5)
    rel = R[:-1].transpose(1, 2) @ R[1:]
    step = torch.arccos(((rel.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1))
    assert torch.allclose(step, torch.full_like(step, 0.98 * math.pi / 30), atol=1e-3)
    assert torch.allclose(p.transl[15], torch.tensor([0.5, 0.0, 0.0]))


# ------------------------------------------------------------------ GraspMotion-Opt, reduced steps
def _sphere(center, r=0.05, n=256):
    from saga.objgeom import ObjectGeometry

    g = torch.Generator().manual_seed(0)
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    pose = torch.eye(4)
    pose[:3, 3] = torch.tensor(center)
    return ObjectGeometry(points=(d * r + pose[:3, 3])[None], normals=d[None], pose=pose[None],
                          sdf=lambda q: q.norm(dim=-1) - r, height=float(center[2]))


def _glide_inputs(distance: float, obj, n: int = 31):
    """Inputs of a 1 s approach whose target markers glide `distance` m forward (no steps), with all
    predicted contacts 0 -> (bm, start, end, MotionOptInputs, vertex sets)."""
    from saga.body import BodyModel
    from saga.body.markers import load_marker_set, load_vertex_sets
    from saga.body.poses import start_pose
    from saga.motion.linear import linear_infill
    from saga.motion_opt import MotionOptInputs

    torch.set_num_threads(1)
    torch.manual_seed(0)
    bm = BodyModel()
    ids = torch.as_tensor(load_marker_set("motion79").vertex_ids)
    start = start_pose(bm, "relaxed")
    end = start.replace(transl=start.transl + torch.tensor([[0.0, -distance, 0.0]]))
    with torch.no_grad():
        m0, mT = bm(start, marker_ids=ids).markers[0], bm(end, marker_ids=ids).markers[0]
    vsets = {k: torch.as_tensor(v) for k, v in load_vertex_sets().items()}
    inp = MotionOptInputs(markers=linear_infill(m0, mT, n)["markers"], marker_ids=ids,
                          foot_contact=torch.zeros(n, 4), start=start, end=end, obj=obj,
                          object_contact=torch.zeros(256), vertex_sets=vsets, fps=FPS)
    return bm, start, end, inp, vsets


@pytest.fixture(scope="module")
def glide_run():
    """The 40 cm glide through GraspMotion-Opt with reduced steps."""
    from saga.motion_opt import GraspMotionOpt

    bm, start, end, inp, vsets = _glide_inputs(0.4, _sphere((0.25, -0.75, 1.0)))
    params, info = GraspMotionOpt(bm, MotionOptConfig(steps1=30, steps2=90)).run(inp)
    with torch.no_grad():
        v = bm(params, full=True).vertices
    return bm, start, end, params, info, v, vsets


def test_motion_opt_keeps_the_ends_and_plants_a_foot(glide_run):
    from saga.metrics import foot_skating_ratio

    bm, start, end, params, info, v, vsets = glide_run
    assert torch.equal(params.transl[0], start.transl[0]) and torch.equal(params.transl[-1], end.transl[0])
    assert torch.equal(params.body_pose[-1], end.body_pose[0])
    planted = torch.as_tensor(info["planted"])
    assert planted.shape == (v.shape[0], 2)
    assert (planted[:-1] & planted[1:]).any(1).all()
    heels = [v[:, vsets["left_heel"]].mean(1), v[:, vsets["right_heel"]].mean(1)]
    # the gliding target would skate on every transition; the recovered body keeps a support heel
    assert foot_skating_ratio(heels[0].numpy(), heels[1].numpy(), FPS) <= 0.15
    # the feet stay on the ground (no hovering glide, no flight phase)
    feet = torch.cat([vsets["left_foot"], vsets["right_foot"]])
    assert v[:, feet, 2].min(1).values.abs().max() < 0.02
    assert float(v[:, feet, 2].min()) > -0.005  # no foot through the floor (a YCB run had a heel 4.9 cm under it)


def test_motion_opt_has_no_hand_jumps(glide_run):
    *_, v, vsets = glide_run
    hand = torch.cat([vsets["right_hand"], vsets["left_hand"]])
    assert (v[1:, hand] - v[:-1, hand]).norm(dim=-1).max() <= 0.05


def test_hand_step_penalty_is_stiff_just_under_the_target():
    """The soft hinge starts at max_hand_step; above hand_barrier_step (under the 5 cm target) a
    stiff one joins: at 5 cm the pull back is over 25x the soft hinge's alone."""
    from dataclasses import replace

    from saga.motion_opt import hand_step_penalty

    cfg = MotionOptConfig()
    assert cfg.max_hand_step < cfg.hand_barrier_step < 0.05

    def grad_at(step, c=cfg):
        dh = torch.tensor([[[step, 0.0, 0.0]]], requires_grad=True)
        hand_step_penalty(dh, c).backward()
        return float(dh.grad[0, 0, 0])

    assert grad_at(cfg.max_hand_step - 0.001) == 0.0
    assert grad_at(cfg.hand_barrier_step - 0.001) == grad_at(cfg.hand_barrier_step - 0.001, replace(cfg, w_hand_barrier=0.0)) > 0
    assert grad_at(0.05) > 25 * grad_at(0.05, replace(cfg, w_hand_barrier=0.0))
    # off in the first part of stage 2 (barrier_from): on from step 0, its gradient spikes inflate Adam's
    # second moments and the feet stop converging (YCB skating 0.019 -> 0.099)
    assert 0.0 < cfg.barrier_from < 1.0
    dh = torch.tensor([[[0.05, 0.0, 0.0]]])
    assert hand_step_penalty(dh, cfg, barrier=False) == hand_step_penalty(dh, replace(cfg, w_hand_barrier=0.0))


@pytest.mark.slow
def test_motion_opt_keeps_the_body_out_of_the_support():
    """A pedestal beside the path clips the torso of the straight glide; GraspMotion-Opt's support
    term on the body moves it out (the YCB run had legs and torsos walking through pedestals)."""
    from saga.motion_opt import GraspMotionOpt, _lerp_params
    from saga.objgeom import aabb_sdf

    obj = _sphere((0.25, -0.95, 1.0))
    bm, start, end, inp, _ = _glide_inputs(0.6, obj)
    x0, y0 = float(start.transl[0, 0]), float(start.transl[0, 1])
    c, h = torch.tensor([x0 + 0.22, y0 - 0.3, 1.1]), torch.tensor([0.06, 0.06, 0.12])
    obj.support_box = torch.stack([c - h, c + h])[None]

    def depth(params):
        with torch.no_grad():
            v = bm(params, full=True).vertices
        return float((-aabb_sdf(v, obj.support_box[0])).max())

    assert depth(_lerp_params(start, end, 31)) > 0.04  # the straight glide goes 4+ cm into it
    # the default step counts: at 20 + 60 steps the result sat at the 2 cm edge (1.4 cm, then 2.8 cm
    # after a float-level change in the kinematics); converged it is under 1 cm
    params, info = GraspMotionOpt(bm, MotionOptConfig()).run(inp)
    assert "support" in info["losses"]["stage2"][-1]
    assert depth(params) < 0.01


def test_smooth_basis_is_zero_at_the_fixed_ends_and_cannot_jitter():
    import numpy as np

    from saga.motion.basis import smooth_basis

    B = smooth_basis(61, 4)
    assert B.shape == (61, 18)
    assert B[0].abs().max() == 0 and B[-1].abs().max() == 0
    # a slow sine (one period over the 2 s) is represented almost exactly ...
    t = torch.arange(61, dtype=torch.float64)
    slow = torch.sin(2 * torch.pi * t / 60)
    c = torch.linalg.lstsq(B.double(), slow[:, None]).solution
    assert float(((B.double() @ c).squeeze() - slow).norm() / slow.norm()) < 1e-3
    # ... while every basis function carries almost no power at frame rate (above 7.5 Hz at 30 fps)
    F = np.abs(np.fft.rfft(B.double().numpy(), axis=0)) ** 2
    assert F[15:].sum() / F.sum() < 1e-3
    free = smooth_basis(61, 4, fixed_ends=False)
    assert torch.allclose(free.sum(1), torch.ones(61), atol=1e-6)  # a partition of unity


def _swings(planted: torch.Tensor, side: int) -> list[int]:
    """Lengths of the unplanted runs of one side that start and end inside the motion."""
    out, start = [], None
    for t, m in enumerate(planted[:, side].tolist()):
        if not m and start is None:
            start = t
        elif m and start is not None:
            out.append(t - start)
            start = None
    return out


def test_min_swing_keeps_every_foot_in_the_air_long_enough():
    """A fit whose right foot darts 20 cm forward in 4 frames gets a 4-5 frame swing from the plain
    program; with min_swing = 8 the swing lasts 8 frames or more and the support rules still hold."""
    from dataclasses import replace

    c = _glide(0.0)
    c[20:, 1, 1] -= torch.tensor(torch.linspace(0.05, 0.2, 4).tolist() + [0.2] * (T - 24))
    low = torch.full((T, 2), 0.01)
    p = torch.full((T, 4), 0.5)
    short = stance_labels(c, low, p, FPS, replace(MotionOptConfig(), min_swing=1))
    assert 0 < min(_swings(short, 1)) < 8
    planted = stance_labels(c, low, p, FPS, replace(MotionOptConfig(), min_swing=8))
    _check_support(planted)
    swings = _swings(planted, 0) + _swings(planted, 1)
    assert swings and min(swings) >= 8


def test_support_dp_with_min_swing_1_is_the_unconstrained_program():
    """The min-swing states reduce to the plain support program at min_swing = 1 (one frame in the
    air is always allowed): brute force over all support sequences of a short motion."""
    import itertools

    import numpy as np

    from saga.motion_opt import _support_dp

    rng = np.random.default_rng(0)
    Tn = 7
    for _ in range(5):
        k = rng.normal(size=(Tn, 2))
        xy = np.zeros((Tn, 2, 2))
        best, arg = np.inf, None
        for seq in itertools.product(range(3), repeat=Tn):  # 0 L, 1 R, 2 LR
            pl = np.array([(s != 1, s != 0) for s in seq])
            if any(seq[t] != seq[t + 1] and 2 not in (seq[t], seq[t + 1]) for t in range(Tn - 1)):
                continue  # L <-> R only through double support
            cost = (k * pl).sum() + 2.0 * sum(seq[t] != seq[t + 1] for t in range(Tn - 1))
            if cost < best:
                best, arg = cost, pl
        got = _support_dp(k, xy, 2.0, 0.25, 1)
        assert np.isclose((k * got).sum() + 2.0 * np.abs(np.diff(got.astype(int), axis=0)).any(1).sum(), best)


def test_swing_plan_runs_from_stance_to_stance():
    from saga.motion_opt import swing_plan

    T = 20
    planted = torch.ones(T, 2, dtype=torch.bool)
    planted[5:12, 0] = False  # a left swing between the left stances 0 and 1
    planted[15:, 1] = False  # a right swing cut by the last (fixed) frame
    t, side, e0, e1 = swing_plan(planted)
    assert t.tolist() == [5, 6, 7, 8, 9, 10, 11, 15, 16, 17, 18, 19]
    assert side.tolist() == [0] * 7 + [1] * 5
    # stances: left 0, left 1, right 2; then first frame left/right (3, 4), last frame left/right (5, 6)
    assert e0.tolist() == [0] * 7 + [2] * 5 and e1.tolist() == [1] * 7 + [6] * 5


def test_swing_path_penalty_pulls_a_sideways_swing_onto_its_step_line():
    from saga.motion_opt import swing_path_penalty, swing_plan

    T = 20
    planted = torch.ones(T, 2, dtype=torch.bool)
    planted[5:12, 0] = False
    plan = swing_plan(planted)
    cfg = MotionOptConfig(w_swing=1e4)
    stance_cen = torch.tensor([[0.0, 0.0], [0.5, 0.0], [0.2, 0.3]])  # left lifts at x=0, lands at x=0.5
    cen = torch.zeros(T, 2, 2)
    cen[:, 1] = torch.tensor([0.2, 0.3])
    cen[12:, 0, 0] = 0.5
    cen[5:12, 0, 0] = torch.linspace(0.05, 0.45, 7)  # on the line, at any pace: free
    assert float(swing_path_penalty(cen, stance_cen, plan, cfg)) == 0.0
    off = cen.clone()
    off[5:12, 0, 1] = 0.02  # 2 cm sideways: inside the tolerance
    assert float(swing_path_penalty(off, stance_cen, plan, cfg)) == 0.0
    off[5:12, 0, 1] = 0.2  # 20 cm sideways (a foot swung round a table leg)
    off.requires_grad_(True)
    e = swing_path_penalty(off, stance_cen, plan, cfg)
    e.backward()
    assert abs(float(e) - 1e4 * 7 * 0.17 ** 2) < 1e-2
    assert torch.all(off.grad[5:12, 0, 1] > 0)  # descent moves it back towards y = 0
    assert torch.all(off.grad[5:12, 0, 0] == 0)  # progress along the line is free
    assert torch.all(off.grad[:5] == 0) and torch.all(off.grad[12:] == 0)  # stances are not pulled
    still = cen.clone()
    stance_cen2 = stance_cen.clone()
    stance_cen2[1] = stance_cen2[0]  # a foot that lands where it lifted: any distance counts
    still[5:12, 0] = torch.tensor([0.1, 0.0])
    assert float(swing_path_penalty(still, stance_cen2, plan, cfg)) > 0
