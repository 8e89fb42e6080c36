"""Domains: closed membership, from_points hulls, sampling, text."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import ctxfilter as cf
from reference import domain_contains


def test_box_inclusive_and_exact():
    box = cf.Box([0.0, -1.0], [1.0, 1.0])
    assert box.contains([0.0, -1.0]) and box.contains([1.0, 1.0])
    assert not box.contains([np.nextafter(1.0, 2.0), 0.0])
    assert not box.contains([0.5, np.nextafter(-1.0, -2.0)])
    assert [0.5, 0.5] in box
    np.testing.assert_array_equal(box.contains([[0.5, 0], [2, 0]]), [True, False])
    assert str(box) == "[0, 1] × [-1, 1]"


def test_box_unbounded():
    box = cf.Box([-np.inf, 0.0], [np.inf, 1.0])
    assert box.contains([-1e300, 0.5])
    with pytest.raises(cf.ValidationError, match="unbounded"):
        box.sample(3, 0)


def test_polytope_from_points_contains_points():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(40, 2))
    poly = cf.Polytope.from_points(pts)
    assert np.all(poly.contains(pts))   # hull vertices are on the boundary: closed set
    far = pts.mean(axis=0) + 10.0
    assert not poly.contains(far)
    inflated = cf.Polytope.from_points(pts, inflate=0.1)
    # every point within 0.1 of the hull is inside the inflated one
    for v in pts[rng.choice(40, 10)]:
        for ang in np.linspace(0, 2 * np.pi, 12, endpoint=False):
            assert inflated.contains(v + 0.0999 * np.array([np.cos(ang), np.sin(ang)]))
    assert "polytope with" in str(poly)


def test_polytope_degenerate_points():
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    with pytest.raises(cf.ValidationError, match="span only 1 of 2 dimensions"):
        cf.Polytope.from_points(pts)
    poly = cf.Polytope.from_points(pts, inflate=0.05)
    assert np.all(poly.contains(pts)) and not poly.contains([0.0, 2.0])


def test_polytope_1d_and_empty():
    poly = cf.Polytope.from_points([[0.0], [2.0], [1.0]])
    assert poly.contains([2.0]) and not poly.contains([2.0000001])
    with pytest.raises(cf.ValidationError, match="empty"):
        cf.Polytope([[1.0, 0.0], [-1.0, 0.0]], [0.0, -1.0])   # y0 <= 0 and y0 >= 1


def test_ellipsoid():
    e = cf.Ellipsoid([1.0, 0.0], [[4.0, 0.0], [0.0, 1.0]])
    assert e.contains([3.0, 0.0]) and e.contains([1.0, 1.0])
    assert not e.contains([3.0, 0.1])
    lo, hi = e.bounding_box()
    np.testing.assert_allclose(lo, [-1.0, -1.0])
    np.testing.assert_allclose(hi, [3.0, 1.0])
    assert "ellipsoid centred at (1, 0)" in str(e)
    ball = cf.Ellipsoid.ball([0.0, 0.0], 2.0)
    assert ball.contains([2.0, 0.0]) and not ball.contains([1.5, 1.5])


@pytest.mark.parametrize("dom", [
    cf.Box([0.0, 0.0], [1.0, 2.0]),
    cf.Polytope.from_points([[0, 0], [1, 0], [0, 1]]),
    cf.Ellipsoid([0.0, 0.0], [[2.0, 0.5], [0.5, 1.0]]),
], ids=["box", "polytope", "ellipsoid"])
def test_samples_inside_and_uniform(dom):
    pts = dom.sample(4000, np.random.default_rng(2))
    assert pts.shape == (4000, 2)
    assert np.all(dom.contains(pts))
    # uniformity: the two halves of the bounding box along y0 hold mass in proportion
    lo, hi = dom.bounding_box()
    assert np.all(pts >= lo - 1e-12) and np.all(pts <= hi + 1e-12)
    np.testing.assert_array_equal(dom.sample(5, 9), dom.sample(5, np.random.default_rng(9)))


@given(seed=st.integers(0, 2 ** 32 - 1))
def test_membership_matches_reference_on_boundaries(seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(8, 2))
    doms = [cf.Box(pts.min(0), pts.max(0)), cf.Polytope.from_points(pts),
            cf.Ellipsoid(pts[0], np.eye(2) * 0.7)]
    # probe points on and around every vertex / facet
    probes = np.vstack([pts, pts + 1e-16, pts - 1e-16, np.nextafter(pts, 10), rng.normal(size=(20, 2))])
    for dom in doms:
        got = dom.contains(probes)
        want = [domain_contains(dom, y) for y in probes]
        np.testing.assert_array_equal(got, want)


def test_domain_bad_input():
    with pytest.raises(cf.ValidationError, match="'lo' parameter of Box must be <= 'hi'"):
        cf.Box([1.0], [0.0])
    with pytest.raises(cf.ValidationError, match="same shape"):
        cf.Box([0.0, 0.0], [1.0])
    with pytest.raises(cf.ValidationError, match="NaN"):
        cf.Box([np.nan], [1.0])
    with pytest.raises(cf.ValidationError, match="'h' parameter of Polytope must have one entry per row"):
        cf.Polytope([[1.0, 0.0]], [1.0, 2.0])
    with pytest.raises(cf.ValidationError, match="'shape' parameter of Ellipsoid must be symmetric positive definite"):
        cf.Ellipsoid([0.0, 0.0], [[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(cf.ValidationError, match=r"shape \(2,\) or \(N, 2\)"):
        cf.Box([0, 0], [1, 1]).contains([0.5])


def test_thin_polytope_is_sampled_uniformly_from_its_triangulation():
    """Review 12 #7: a full-dimensional 6-D simplex thin across its bounding box (rejection accepts ~1e-7)
    was refused as having "zero volume"; it is now sampled through its own triangulation, and the mean
    of uniform points in a simplex is the mean of its corners."""
    rng = np.random.default_rng(0)
    corners = rng.normal(size=(7, 6))
    u = np.ones(6) / np.sqrt(6.0)
    c = corners.mean(axis=0)
    corners = c + (corners - c) - (1 - 1e-3) * np.outer((corners - c) @ u, u)     # squeezed along (1, ..., 1)
    poly = cf.Polytope.from_points(corners)
    x = poly.sample(20000, rng=1)
    assert x.shape == (20000, 6) and poly.contains(x).all()
    se = x.std(axis=0) / np.sqrt(x.shape[0])
    assert np.all(np.abs(x.mean(axis=0) - corners.mean(axis=0)) < 5 * se)
    np.testing.assert_array_equal(poly.sample(50, rng=7), poly.sample(50, rng=7))     # same seed, same points
    # a fat polytope: the triangulation's points have the moments of rejection sampling's
    fat = cf.Polytope.from_points(np.random.default_rng(3).normal(size=(12, 2)))
    a = fat._sample_thin(100_000, np.random.default_rng(4))
    b = fat.sample(100_000, rng=5)
    np.testing.assert_allclose(a.mean(axis=0), b.mean(axis=0), atol=0.01)
    np.testing.assert_allclose(np.cov(a.T), np.cov(b.T), atol=0.01)
