"""saga.geometry on analytic shapes: SDF grid accuracy, gradients, distances, contact labels."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from saga.geometry import (
    SDFGrid,
    body_contact_labels,
    contact_labels,
    marker_contact_labels,
    mesh_signed_distance,
    nearest,
    object_contact_labels,
    point_cloud_distance,
    signed_distance_to_vertices,
    vertex_normals,
)

R = 0.04


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=4, radius=R)


@pytest.fixture(scope="module")
def sphere_grid(sphere, tmp_path_factory):
    return SDFGrid.from_mesh(sphere.vertices, sphere.faces, resolution=0.003, padding=0.02,
                             cache_dir=tmp_path_factory.mktemp("sdf"))


def _shell_points(n, lo, hi, seed=0):
    g = torch.Generator().manual_seed(seed)
    d = torch.randn(1, n, 3, generator=g)
    d = d / d.norm(dim=-1, keepdim=True)
    return d * (R + torch.empty(1, n, 1).uniform_(lo, hi, generator=g))


def test_mesh_signed_distance_exact_on_sphere(sphere):
    p = _shell_points(500, -0.03, 0.05)[0].numpy()
    sd = mesh_signed_distance(sphere.vertices, sphere.faces, p)
    ref = np.linalg.norm(p, axis=1) - R
    assert np.abs(sd - ref).max() < 2e-4  # icosphere chord error only
    assert np.all(np.sign(sd[np.abs(ref) > 1e-3]) == np.sign(ref[np.abs(ref) > 1e-3]))


def test_sdf_grid_sign_and_magnitude_within_1mm(sphere_grid):
    p = _shell_points(4000, -0.02, 0.02)
    d = sphere_grid.query(p)
    ref = p.norm(dim=-1) - R
    assert d.shape == (1, 4000)
    assert (d - ref).abs().max().item() < 1e-3
    sure = ref.abs() > 1e-3
    assert torch.equal(torch.sign(d[sure]), torch.sign(ref[sure]))
    assert sphere_grid.query(torch.zeros(1, 1, 3)).item() == pytest.approx(-R, abs=1e-3)


def test_sdf_grid_outside_box_is_upper_bound_and_continuous(sphere_grid):
    p = _shell_points(1000, 0.03, 0.3, seed=1)
    d = sphere_grid.query(p)
    ref = p.norm(dim=-1) - R
    assert torch.all(d >= ref - 1e-3)  # triangle-inequality upper bound
    assert torch.all(d > 0)
    # along an axis the extrapolation is exact
    q = torch.tensor([[[0.0, 0.0, 0.2]]])
    assert sphere_grid.query(q).item() == pytest.approx(0.2 - R, abs=1e-3)


def test_sdf_grid_gradient_finite_and_outward(sphere_grid):
    p = torch.cat([_shell_points(500, -0.015, 0.015, seed=2), _shell_points(100, 0.05, 0.2, seed=3)], 1)
    g = sphere_grid.gradient(p)
    assert torch.isfinite(g).all()
    cos = torch.nn.functional.cosine_similarity(g, p, dim=-1)
    near, far = cos[:, :500], cos[:, 500:]
    assert near.min().item() > 0.95 and near.mean().item() > 0.99
    assert far.min().item() > 0.5  # outside the box: still pointing away from the object
    assert (g[:, :500].norm(dim=-1) - 1).abs().max() < 0.1  # |grad sdf| ~ 1 near the surface


def test_sdf_grid_pose_batch_and_cache(sphere, sphere_grid, tmp_path):
    pose = torch.eye(4).repeat(2, 1, 1)
    pose[1, :3, 3] = torch.tensor([1.0, 2.0, 0.5])
    pose[1, :3, :3] = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    p = _shell_points(200, -0.02, 0.02).repeat(2, 1, 1)
    world = p.clone()
    world[1] = p[1] @ pose[1, :3, :3].T + pose[1, :3, 3]
    d = sphere_grid.query(world, pose)
    assert torch.allclose(d[0], d[1], atol=1e-5)
    # pose gradient exists (the optimizers move objects/bodies)
    pose.requires_grad_(True)
    sphere_grid.query(world, pose).sum().backward()
    assert torch.isfinite(pose.grad).all()
    # cache: same mesh + params -> loaded from disk, identical values
    g1 = SDFGrid.from_mesh(sphere.vertices, sphere.faces, resolution=0.006, padding=0.01, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    g2 = SDFGrid.from_mesh(sphere.vertices, sphere.faces, resolution=0.006, padding=0.01, cache_dir=tmp_path)
    assert torch.equal(g1.values, g2.values) and g2.to("cpu").shape == g1.shape


def test_sdf_grid_box_faces_and_bad_input(tmp_path):
    box = trimesh.creation.box((0.1, 0.06, 0.04))
    g = SDFGrid.from_mesh(box.vertices, box.faces, resolution=0.004, padding=0.02, cache_dir=tmp_path)
    q = torch.tensor([[0.0, 0.0, 0.025], [0.0, 0.0, 0.015], [0.06, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert g.query(q).tolist() == pytest.approx([0.005, -0.005, 0.01, -0.02], abs=1e-3)
    with pytest.raises(ValueError, match="out of range"):
        SDFGrid.from_mesh(box.vertices, box.faces + 100, cache_dir=tmp_path)
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        g.query(torch.zeros(2, 3, 2))


def test_nearest_matches_brute_force_and_chunking():
    g = torch.Generator().manual_seed(0)
    x = torch.rand(3, 257, 3, generator=g, requires_grad=True)
    y = torch.rand(3, 1000, 3, generator=g, requires_grad=True)
    d2, idx = nearest(x, y, chunk=17, method="brute")
    full = ((x[:, :, None] - y[:, None]) ** 2).sum(-1)
    assert torch.allclose(d2, full.min(-1).values, atol=1e-6)
    assert torch.equal(idx, full.argmin(-1))
    d2b, idxb = nearest(x, y)  # k-d tree on the CPU
    assert torch.allclose(d2, d2b) and torch.equal(idx, idxb)
    assert torch.allclose(point_cloud_distance(x, y, squared=False) ** 2, d2, atol=1e-6)
    d2.sum().backward()
    assert torch.isfinite(x.grad).all() and y.grad.abs().sum() > 0
    # a batch-1 target broadcasts
    d2c, _ = nearest(x, y[:1].expand(1, -1, -1))
    assert torch.allclose(d2c[0], d2[0])
    # one shared point set (batch 1, or expanded with stride 0) is one tree: same answer as brute force
    for yy in (y[:1], y[:1].expand(3, -1, -1)):
        d2s, idxs = nearest(x, yy)
        d2r, idxr = nearest(x, y[:1].repeat(3, 1, 1), method="brute")
        assert torch.equal(idxs, idxr) and torch.allclose(d2s, d2r)


def test_vertex_normals_and_signed_distance_to_vertices(sphere):
    v = torch.tensor(sphere.vertices, dtype=torch.float32)[None].repeat(2, 1, 1)
    v[1] += torch.tensor([0.5, 0.0, 0.0])  # batched, second body translated
    f = torch.tensor(sphere.faces)
    n = vertex_normals(v, f)
    assert n.shape == v.shape
    radial = (v[0] / v[0].norm(dim=-1, keepdim=True))
    assert torch.nn.functional.cosine_similarity(n[0], radial, dim=-1).min() > 0.999
    assert torch.allclose(n[0], n[1], atol=1e-4)
    p = _shell_points(300, -0.01, 0.01, seed=4).repeat(2, 1, 1)
    p[1] += torch.tensor([0.5, 0.0, 0.0])
    sd = signed_distance_to_vertices(p, v, n)
    ref = (p[0].norm(dim=-1) - R)
    # nearest-vertex distance over-estimates the surface distance by < half an edge (~2 mm)
    sure = ref.abs() > 3e-3
    assert torch.equal(torch.sign(sd[0][sure]), torch.sign(ref[sure]))
    assert (sd[0].abs() - ref.abs()).abs().max() < 3e-3
    assert torch.allclose(sd[0], sd[1], atol=1e-5)


def test_contact_labels(sphere, sphere_grid):
    d = torch.tensor([-0.01, 0.0, 0.004, 0.006])
    assert contact_labels(d, 0.005).tolist() == [True, True, True, False]
    pts = torch.tensor([[[0.0, 0.0, R + 0.003], [0.0, 0.0, R + 0.008], [0.0, 0.0, R + 0.03]]])
    assert body_contact_labels(pts, sphere_grid).tolist() == [[True, False, False]]
    assert marker_contact_labels(pts, sphere_grid).tolist() == [[True, True, False]]
    v = torch.tensor(sphere.vertices, dtype=torch.float32)[None]
    lab = object_contact_labels(pts, v, torch.tensor(sphere.faces))
    assert lab.tolist() == [[True, False, False]]


def test_trimesh_fallback_matches_warp(monkeypatch):
    box = trimesh.creation.box((0.1, 0.06, 0.04))
    p = np.random.default_rng(0).uniform(-0.08, 0.08, (40, 3))
    fast = mesh_signed_distance(box.vertices, box.faces, p)
    monkeypatch.setenv("SAGA_NO_WARP", "1")
    slow = mesh_signed_distance(box.vertices, box.faces, p)
    assert np.allclose(fast, slow, atol=1e-5)
    with pytest.raises(ValueError, match="sign method"):
        mesh_signed_distance(box.vertices, box.faces, p, sign="bogus")
