"""Placement sampling (paper ranges, 10,000 draws), supports and phenotypes."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from scenes.objects import load_builtin
from scenes.placement import PHENOTYPE_NAMES, PHENOTYPE_RANGES, make_support, sample_phenotype, sample_placement

N = 10_000


@pytest.fixture(scope="module")
def objs():
    return {o.id: o for o in load_builtin(ids=["mug", "frying_pan", "tennis_ball", "cereal_box"])}


@pytest.fixture(scope="module")
def draws(objs):
    rng = np.random.default_rng(123)
    return [sample_placement(rng, objs["mug"], support=None) for _ in range(N)]


def test_paper_ranges_over_10000_draws(draws):
    h = np.array([p.height for p in draws])
    yaw = np.array([p.yaw for p in draws])
    d = np.array([p.distance for p in draws])
    b = np.degrees([p.bearing for p in draws])
    assert h.min() >= 0.5 and h.max() <= 1.7
    assert yaw.min() >= 0 and yaw.max() < 2 * np.pi
    assert d.min() >= 0.05 and d.max() <= 1.1
    assert b.min() >= -60 and b.max() <= 60
    # uniform in each (KS test at a level that a broken range or distribution fails)
    assert stats.kstest(h, stats.uniform(0.5, 1.2).cdf).pvalue > 1e-3
    assert stats.kstest(yaw, stats.uniform(0, 2 * np.pi).cdf).pvalue > 1e-3
    assert stats.kstest(d, stats.uniform(0.05, 1.05).cdf).pvalue > 1e-3
    assert stats.kstest(b, stats.uniform(-60, 120).cdf).pvalue > 1e-3
    # the ranges are actually covered
    assert h.min() < 0.52 and h.max() > 1.68 and d.min() < 0.07 and d.max() > 1.08


def test_positions_are_in_front_of_the_body(draws):
    pos = np.array([p.position for p in draws])
    T = np.array([p.transform for p in draws])
    np.testing.assert_allclose(T[:, :3, 3], pos)
    horiz = np.linalg.norm(pos[:, :2], axis=1)
    np.testing.assert_allclose(horiz, [p.distance for p in draws], atol=1e-9)
    np.testing.assert_allclose(pos[:, 2], [p.height for p in draws])
    # default facing -y: angle to -y within 60 deg, and every object on the -y side
    cos = -pos[:, 1] / horiz
    assert cos.min() >= np.cos(np.radians(60)) - 1e-9
    assert (pos[:, 1] < 0).all()
    # both sides are used (bearing sign = counter-clockwise about z from the facing)
    b = np.array([p.bearing for p in draws])
    assert np.all(np.sign(pos[np.abs(b) > 0.01, 0]) == np.sign(b[np.abs(b) > 0.01]))
    # rotation is a pure yaw
    R = T[:, :3, :3]
    np.testing.assert_allclose(R[:, 2], np.tile([0, 0, 1.0], (N, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1, atol=1e-12)


def test_facing_and_start_parameters(objs):
    rng = np.random.default_rng(0)
    ps = [sample_placement(rng, objs["mug"], start_xy=(2.0, 1.0), facing=(1.0, 0.0), support=None) for _ in range(500)]
    rel = np.array([p.position[:2] for p in ps]) - [2.0, 1.0]
    ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
    assert np.abs(ang).max() <= 60 + 1e-9
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), [p.distance for p in ps], atol=1e-9)


def test_reproducible(objs):
    a = sample_placement(np.random.default_rng(7), objs["frying_pan"])
    b = sample_placement(np.random.default_rng(7), objs["frying_pan"])
    c = sample_placement(np.random.default_rng(8), objs["frying_pan"])
    np.testing.assert_array_equal(a.transform, b.transform)
    np.testing.assert_array_equal(a.support.mesh.vertices, b.support.mesh.vertices)
    assert not np.array_equal(a.transform, c.transform)
    assert a.to_json() == b.to_json()


@pytest.mark.parametrize("kind", ["pedestal", "table"])
def test_support_under_object(objs, kind):
    rng = np.random.default_rng(1)
    for oid, obj in objs.items():
        for _ in range(25):
            p = sample_placement(rng, obj, support=kind)
            v = obj.vertices.astype(np.float64) @ p.transform[:3, :3].T + p.transform[:3, 3]
            low = v[:, 2].min()
            assert low == pytest.approx(p.height - obj.height_offset, abs=1e-6)
            s = p.support
            sw = s.world_mesh()
            assert s.kind == kind and sw.is_watertight and sw.volume > 0
            assert sw.bounds[1, 2] == pytest.approx(s.top_z) and s.top_z == pytest.approx(low - 0.002)
            assert sw.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)  # stands on the ground
            # its top covers the object's footprint
            assert np.all(sw.bounds[0, :2] <= v[:, :2].min(0)) and np.all(sw.bounds[1, :2] >= v[:, :2].max(0))
            if kind == "pedestal":  # sized to the object, not a slab
                size = sw.extents[:2]
                assert np.all(size <= np.maximum(np.ptp(v[:, :2], 0) + 0.04 + 1e-9, 0.08))


def test_support_near_start_flag(objs):
    rng = np.random.default_rng(3)
    ps = [sample_placement(rng, objs["mug"], support="pedestal") for _ in range(300)]
    for p in ps:
        if p.distance < 0.15:
            assert p.support_near_start
        if p.distance > 0.6:
            assert not p.support_near_start


def test_make_support_errors():
    with pytest.raises(ValueError, match="too close to the ground"):
        make_support(np.zeros((4, 2)), 0.0)
    with pytest.raises(ValueError, match="unknown support kind"):
        make_support(np.zeros((4, 2)), 0.5, kind="sofa")


def test_phenotype_sampler():
    rng = np.random.default_rng(0)
    P = np.stack([sample_phenotype(rng) for _ in range(2000)])
    assert P.shape == (2000, 6) and P.dtype == np.float32
    assert list(PHENOTYPE_NAMES) == ["gender", "age", "muscle", "weight", "height", "proportions"]
    for i, k in enumerate(PHENOTYPE_NAMES):
        lo, hi = PHENOTYPE_RANGES[k]
        assert P[:, i].min() >= lo and P[:, i].max() <= hi
        assert P[:, i].std() > 0.1 * (hi - lo)
    # adults only: Anny age anchors linspace(-1/3, 1, 5) put "young" at 2/3, "child" at 1/3
    assert P[:, 1].min() > 0.6
    np.testing.assert_array_equal(sample_phenotype(np.random.default_rng(5)), sample_phenotype(np.random.default_rng(5)))


def test_flat_objects_overhang_their_pedestal():
    import numpy as np

    from scenes.objects import load_builtin
    from scenes.placement import sample_placement

    plate = load_builtin(ids=["plate"])[0]
    pl = sample_placement(np.random.default_rng(0), plate, support="pedestal")
    sup = pl.support.world_mesh().bounds
    obj_xy = plate.vertices[:, :2] @ pl.transform[:2, :2].T + pl.transform[:2, 3]
    # the rim reaches beyond the pedestal on every side, so fingers fit under it
    assert (obj_xy.min(0) < sup[0, :2] - 0.02).all() and (obj_xy.max(0) > sup[1, :2] + 0.02).all()
    assert abs(sup[1, 2] - (pl.height - plate.height_offset)) < 0.01  # still right under the object


def test_keep_clear_redraws_placements_that_stand_in_the_start_body(objs):
    # a slab of points where the body stands, reaching 0.5 m forward (-y): objects and supports
    # closer than that must be redrawn
    g = np.stack(np.meshgrid(np.linspace(-0.3, 0.3, 7), np.linspace(-0.5, 0.2, 8), np.linspace(0, 1.8, 10)), -1)
    pts = g.reshape(-1, 3)
    plain = [sample_placement(np.random.default_rng(s), objs["mug"]) for s in range(40)]
    clear = [sample_placement(np.random.default_rng(s), objs["mug"], keep_clear=pts) for s in range(40)]
    redrawn = 0
    for a, b in zip(plain, clear):
        assert b.start_clear
        lo, hi = b.support.world_mesh().bounds
        assert not np.any(np.all((pts >= lo - 0.02) & (pts <= hi + 0.02), axis=1))
        if b.draws == 1:  # a first draw that was clear is the plain draw, unchanged
            np.testing.assert_array_equal(a.transform, b.transform)
        else:
            redrawn += 1
    assert redrawn > 5  # the default range reaches into the slab often
    # nowhere to go: the last draw comes back flagged
    everywhere = np.stack(np.meshgrid(*[np.linspace(-1.5, 1.5, 61)] * 2, np.linspace(0, 2, 21)), -1).reshape(-1, 3)
    p = sample_placement(np.random.default_rng(0), objs["mug"], keep_clear=everywhere, max_draws=3)
    assert not p.start_clear and p.draws == 3 and p.to_json()["start_clear"] is False
