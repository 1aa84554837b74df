"""The force-closure estimates of saga.grasp.closure: opposing contacts close, one-sided ones do not,
and their gradients slide a contact round to the side the object could leave by."""
import math

import torch

from saga.grasp import closure as C

R = 0.03  # a 3 cm ball at the origin


def ball(x):
    return x.norm(dim=-1) - R


def on_ball(*dirs):
    d = torch.nn.functional.normalize(torch.tensor(dirs, dtype=torch.float32), dim=-1)
    return (R * d)[None]  # (1, n, 3)


def test_residual_is_zero_for_opposing_contacts_and_one_for_one_sided():
    p = on_ball((1, 0, 0), (-1, 0, 0))
    c = -C.sdf_normals(ball, p)  # inward
    w = torch.ones(1, 2)
    assert float(C.closure_residual(p, c, w, torch.zeros(1, 3))) < 1e-4
    p1 = on_ball((1, 0, 0), (1, 0.2, 0))
    c1 = -C.sdf_normals(ball, p1)
    assert float(C.closure_residual(p1, c1, w, torch.zeros(1, 3))) > 0.9
    # opposing pushes on two parallel lines 2 cm apart turn the object: the torque rows see it
    q = p + torch.tensor([[[0.0, 0.0, 0.0], [0.0, 0.02, 0.0]]])
    assert float(C.closure_residual(q, c, w, torch.zeros(1, 3))) > 0.15  # 0.02 m x 1 / 0.05 m over 2 contacts


def test_margin_opposing_pinch_reads_mu_and_one_side_is_negative():
    w2 = torch.ones(1, 2)
    pinch = torch.tensor([[[1.0, 0, 0], [-1.0, 0, 0]]])
    assert abs(float(C.closure_margin(pinch, w2, mu=0.5)) - 0.5) < 0.05
    side = torch.tensor([[[1.0, 0, 0], [0.0, 1.0, 0]]])  # 90 deg apart: the object leaves between them
    assert float(C.closure_margin(side, w2, mu=0.5)) < -0.2
    ring = torch.tensor([[[math.cos(a), math.sin(a), 0.0] for a in (0.0, 2.1, 4.2)] + [[0, 0, 1.0], [0, 0, -1.0]]])
    assert float(C.closure_margin(ring, torch.ones(1, 5), mu=0.5)) > 0.8
    # a contact that is not touching (weight 0) closes nothing
    assert float(C.closure_margin(pinch, torch.tensor([[1.0, 0.0]]), mu=0.5)) < -0.8


def test_fd_normals_match_the_analytic_normals():
    p = on_ball((1, 2, 3), (-1, 0, 0.5))
    n = C.fd_normals(ball, p)
    assert torch.allclose(n, torch.nn.functional.normalize(p, dim=-1), atol=1e-3)


def _slide(energy, steps=60, lr=0.002):
    """Gradient steps on the second contact of a pair on the ball (the first fixed at +x), kept on
    the surface; -> its final direction."""
    a = on_ball((1, 0, 0))
    b = on_ball((0.3, 1, 0)).clone().requires_grad_(True)
    for _ in range(steps):
        p = torch.cat([a, b], 1)
        e = energy(p)
        g, = torch.autograd.grad(e.sum(), b)
        with torch.no_grad():
            b -= lr * g / g.norm().clamp(min=1e-9)
            b.copy_(R * torch.nn.functional.normalize(b, dim=-1))
    return torch.nn.functional.normalize(b.detach(), dim=-1)[0, 0]


def test_gradients_slide_a_contact_round_to_oppose_the_other():
    w = torch.ones(1, 2)

    def residual(p):
        return C.closure_residual(p, -C.fd_normals(ball, p), w, torch.zeros(1, 3))

    def margin(p):
        return torch.relu(0.6 - C.closure_margin(-C.fd_normals(ball, p), w, mu=0.5, temperature=0.05))

    for energy in (residual, margin):
        start = torch.nn.functional.normalize(torch.tensor([0.3, 1, 0]), dim=0)
        end = _slide(energy)
        assert float(end[0]) < float(start[0]) - 0.3, (energy.__name__, end)  # moved round towards -x
        assert float(end[0]) < -0.5, (energy.__name__, end)


def test_grasp_closure_margin_of_a_body_hand():
    """grasp_closure_margin on Anny's rest hand: no object within reach reads -1 (no contact), a ball
    touching the palm alone reads about -0.9 (one side), a ball round the whole hand (every segment
    pressing outwards on all sides) is in closure."""
    from saga.body.model import BodyParams, default_body
    from saga.grasp.parts import grasp_parts
    from saga.grasp.synthesize import grasp_closure_margin
    from saga.objgeom import ObjectGeometry

    bm = default_body("cpu")
    p = BodyParams.zeros(1)
    parts = grasp_parts()
    with torch.no_grad():
        hand = bm(p, vertex_ids=parts.rhand).vertices[0]
    palm = hand[(parts.segment_of == 15) & parts.palmar].mean(0)
    n = torch.as_tensor(parts.palm_normal, dtype=torch.float32)

    def geom(centre, radius):
        sdf = lambda x: (x - centre).norm(dim=-1) - radius  # noqa: E731 (object frame = world)
        pts = centre + radius * torch.nn.functional.normalize(torch.randn(1, 256, 3), dim=-1)
        return ObjectGeometry(pts, torch.nn.functional.normalize(pts - centre, dim=-1), sdf, torch.eye(4)[None])

    far = float(grasp_closure_margin(bm, p, geom(palm + 0.5 * n, 0.05))[0])
    palm_only = float(grasp_closure_margin(bm, p, geom(palm + 0.051 * n, 0.05))[0])
    around = float(grasp_closure_margin(bm, p, geom(hand.mean(0), 0.3))[0])
    assert far < -0.95 and -0.95 < palm_only < -0.8 and around > 0.3, (far, palm_only, around)
