"""Voronoi cells clipped exactly to the circle, and Lloyd's relaxation, against hand-worked geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rlhab.baseline import cell_polygons, clipped_cells, lloyd_relaxation

R = 150.0


def test_one_generator_owns_the_whole_disc():
    area, centroid = clipped_cells(np.array([[40.0, -20.0]]), R)
    assert area[0] == pytest.approx(math.pi * R * R, rel=1e-12)
    np.testing.assert_allclose(centroid[0], [0.0, 0.0], atol=1e-9)


def test_two_mirror_generators_split_the_disc_into_half_discs():
    # the centroid of a half disc lies 4R / (3 pi) from the diameter: the arc terms must be exact
    area, centroid = clipped_cells(np.array([[-20.0, 0.0], [20.0, 0.0]]), R)
    np.testing.assert_allclose(area, [math.pi * R * R / 2] * 2, rtol=1e-12)
    np.testing.assert_allclose(centroid, [[-4 * R / (3 * math.pi), 0.0], [4 * R / (3 * math.pi), 0.0]], atol=1e-9)


def test_chord_segment_matches_the_circular_segment_formula():
    # generators at x = -10 and x = 30: the bisector is the chord x = 10
    area, centroid = clipped_cells(np.array([[-10.0, 0.0], [30.0, 0.0]]), R)
    d = 10.0
    right = R * R * math.acos(d / R) - d * math.sqrt(R * R - d * d)  # circular segment beyond the chord
    cx_right = 2 * (R * R - d * d) ** 1.5 / (3 * right)  # centroid of a circular segment
    np.testing.assert_allclose(area, [math.pi * R * R - right, right], rtol=1e-12)
    assert centroid[1, 0] == pytest.approx(cx_right, rel=1e-12)
    assert centroid[1, 1] == pytest.approx(0.0, abs=1e-9)
    # the two moments cancel: the disc's centroid is the origin
    assert area[0] * centroid[0, 0] + area[1] * centroid[1, 0] == pytest.approx(0.0, abs=1e-6)


def test_four_diagonal_generators_give_quarter_discs():
    p = np.array([[50.0, 50.0], [-50.0, 50.0], [-50.0, -50.0], [50.0, -50.0]])
    area, centroid = clipped_cells(p, R)
    c = 4 * R / (3 * math.pi)
    np.testing.assert_allclose(area, [math.pi * R * R / 4] * 4, rtol=1e-12)
    np.testing.assert_allclose(centroid, np.sign(p) * c, atol=1e-9)


def test_an_interior_cell_is_a_plain_hexagon():
    # centre + six generators at radius r: the centre's cell is a regular hexagon of apothem r / 2
    r = 60.0
    ang = np.arange(6) * np.pi / 3
    p = np.concatenate([[[0.0, 0.0]], r * np.stack([np.cos(ang), np.sin(ang)], axis=-1)])
    area, centroid = clipped_cells(p, R)
    assert area[0] == pytest.approx(math.sqrt(3) / 2 * r * r, rel=1e-12)
    np.testing.assert_allclose(centroid[0], [0.0, 0.0], atol=1e-9)
    assert area.sum() == pytest.approx(math.pi * R * R, rel=1e-12)


@pytest.mark.parametrize("n", [2, 3, 5, 6, 11, 12])
def test_random_cells_tile_the_disc_and_hold_their_centroids(n):
    rng = np.random.default_rng(n)
    p = rng.uniform(-R, R, (20, n, 2))
    p = p[np.all(np.hypot(p[..., 0], p[..., 1]) <= R, axis=1)]  # configurations wholly inside
    area, centroid = clipped_cells(p, R)
    np.testing.assert_allclose(area.sum(axis=-1), math.pi * R * R, rtol=1e-10)
    assert np.all(area > 0)
    assert np.all(np.hypot(centroid[..., 0], centroid[..., 1]) <= R)
    # a convex cell contains its centroid, so the centroid's nearest generator is its own
    d = np.linalg.norm(centroid[:, :, None, :] - p[:, None, :, :], axis=-1)
    np.testing.assert_array_equal(np.argmin(d, axis=-1), np.broadcast_to(np.arange(n), d.shape[:2]))


def _ring_radius_fixed_point(radius: float) -> float:
    """Ring radius r of the centre + hexagon CVT, by bisection on its centroid condition.

    The ring generator at angle 0 owns the sector |phi| <= 30 deg minus the triangle cut off by
    the bisector x = r / 2 with the centre; its centroid must sit at x = r:
        x_c = (R^3 / 3 - r^3 / (12 sqrt 3)) / (pi R^2 / 6 - r^2 / (4 sqrt 3))
    """
    s3 = math.sqrt(3.0)

    def gap(r):
        return (radius**3 / 3 - r**3 / (12 * s3)) / (math.pi * radius**2 / 6 - r**2 / (4 * s3)) - r

    lo, hi = 0.3 * radius, 0.9 * radius
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_seven_generators_relax_to_centre_and_hexagon():
    r_star = _ring_radius_fixed_point(R)
    assert r_star / R == pytest.approx(0.6995, abs=2e-4)
    rng = np.random.default_rng(0)
    ang = np.arange(6) * np.pi / 3 + 0.4
    start = np.concatenate([[[8.0, -5.0]], 90.0 * np.stack([np.cos(ang), np.sin(ang)], axis=-1) + rng.normal(0, 6, (6, 2))])
    g = lloyd_relaxation(start, R, iterations=300)
    radii = np.hypot(g[:, 0], g[:, 1])
    assert radii[0] < 1e-3 * R
    np.testing.assert_allclose(radii[1:], r_star, rtol=1e-4)
    angles = np.sort(np.degrees(np.arctan2(g[1:, 1], g[1:, 0])) % 360.0)
    np.testing.assert_allclose(np.diff(angles), 60.0, atol=0.05)


@pytest.mark.parametrize("n", [6, 11])
def test_lloyd_keeps_generator_identity_and_batch_shape(n):
    rng = np.random.default_rng(3)
    p = rng.uniform(-100, 100, (4, n, 2))
    g = lloyd_relaxation(p, R, iterations=20)
    assert g.shape == p.shape
    for b in range(4):  # each configuration relaxes to the same bits alone as in the batch
        np.testing.assert_array_equal(lloyd_relaxation(p[b], R, iterations=20), g[b])
        np.testing.assert_array_equal(lloyd_relaxation(p[b : b + 1], R, iterations=20), g[b : b + 1])
    # one step is exactly "every generator to its cell's centroid", in generator order
    g1 = lloyd_relaxation(p, R, iterations=1)
    _, centroid = clipped_cells(p, R)
    np.testing.assert_array_equal(g1, centroid)


def test_lloyd_zero_iterations_projects_outside_points_onto_the_circle():
    p = np.array([[300.0, 0.0], [0.0, -151.0], [10.0, 20.0]])
    g = lloyd_relaxation(p, R, iterations=0)
    np.testing.assert_allclose(g, [[R, 0.0], [0.0, -R], [10.0, 20.0]], atol=1e-12)
    # a fleet entirely outside still gets one non-empty cell per balloon
    far = np.array([[400.0, 10.0], [420.0, -30.0], [390.0, 60.0]])
    assert np.all(np.isfinite(lloyd_relaxation(far, R, iterations=5)))


def test_coincident_generators_are_pulled_apart():
    g = lloyd_relaxation(np.array([[20.0, 20.0], [20.0, 20.0], [-50.0, 0.0]]), R, iterations=20)
    assert np.linalg.norm(g[0] - g[1]) > 0.2 * R


def test_lloyd_rejects_bad_input():
    with pytest.raises(ValueError):
        lloyd_relaxation(np.zeros((3, 3)), R)
    with pytest.raises(ValueError):
        lloyd_relaxation(np.zeros((3, 2)), R, iterations=-1)
    with pytest.raises(ValueError):
        lloyd_relaxation(np.array([[np.nan, 0.0]]), R)


def test_cell_outlines_match_the_exact_areas():
    rng = np.random.default_rng(5)
    p = rng.uniform(-100, 100, (6, 2))
    area, _ = clipped_cells(p, R)
    for outline, a in zip(cell_polygons(p, R, arc_step_deg=0.5), area):
        x, y = outline[:, 0], outline[:, 1]
        shoelace = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
        assert shoelace == pytest.approx(a, rel=2e-4)  # arcs sampled every 0.5 degree
