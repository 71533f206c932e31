"""physim.collide: hand-computed contacts, degenerate cases, properties, CCD, bounding volumes."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from physim import collide

coordinate = st.floats(-3.0, 3.0, allow_nan=False)
point3 = st.tuples(coordinate, coordinate, coordinate)
radius = st.floats(0.05, 1.5)


def assert_close(actual, expected, tol=1e-12):
    np.testing.assert_allclose(np.asarray(actual, dtype=float), np.asarray(expected, dtype=float), atol=tol, rtol=0)


# ---------------------------------------------------------------- hand-computed cases

def test_sphere_sphere():
    hit, normal, depth, point = collide.contact_sphere_sphere((0, 0, 0), 1.0, (1.5, 0, 0), 1.0)
    assert hit and depth == pytest.approx(0.5)
    assert_close(normal, (-1, 0, 0))
    assert_close(point, (0.5, 0, 0))
    hit, normal, depth, _ = collide.contact_sphere_sphere((0, 3, 4), 1.0, (0, 0, 0), 1.0)
    assert not hit and depth == pytest.approx(-3.0)
    assert_close(normal, (0, 0.6, 0.8))
    hit, normal, depth, _ = collide.contact_sphere_sphere((1, 1, 1), 0.3, (1, 1, 1), 0.2)  # coincident
    assert hit and depth == pytest.approx(0.5)
    assert_close(normal, (0, 1, 0))


def test_sphere_plane():
    s = 1 / math.sqrt(2)
    hit, normal, depth, point = collide.contact_sphere_plane((1, 1, 0), 1.5, (0, 0, 0), (s, s, 0))
    assert hit and depth == pytest.approx(1.5 - math.sqrt(2))
    assert_close(normal, (s, s, 0))
    assert_close(point, (0, 0, 0), 1e-15)
    hit, _, depth, point = collide.contact_sphere_plane((2, 0.5, 3), 0.5, (0, 0, 0), (0, 1, 0))  # on surface
    assert not hit and depth == 0.0
    assert_close(point, (2, 0, 3))
    hit, _, depth, _ = collide.contact_sphere_plane((0, -2, 0), 0.5, (0, 0, 0), (0, 1, 0))  # behind
    assert hit and depth == pytest.approx(2.5)


def test_sphere_capsule():
    hit, normal, depth, point = collide.contact_sphere_capsule((0.3, 0.5, 0), 0.4, (-1, 0, 0), (1, 0, 0), 0.2)
    assert hit and depth == pytest.approx(0.1)
    assert_close(normal, (0, 1, 0))
    assert_close(point, (0.3, 0.2, 0))
    # beyond end a of the segment: the closest point is a itself, 5 m away
    hit, normal, depth, point = collide.contact_sphere_capsule((3, 0, 4), 1.0, (0, 0, 0), (0, 0, -1), 0.5)
    assert not hit and depth == pytest.approx(1.5 - 5.0)
    assert_close(normal, (0.6, 0, 0.8))
    assert_close(point, (0.3, 0, 0.4))
    # zero-length capsule is a sphere
    hit, normal, depth, point = collide.contact_sphere_capsule((0, 0, 0.5), 0.2, (0, 0, 0), (0, 0, 0), 0.4)
    assert hit and depth == pytest.approx(0.1)
    assert_close(normal, (0, 0, 1))
    assert_close(point, (0, 0, 0.4))
    # centre exactly on the axis: a unit normal perpendicular to it
    hit, normal, depth, _ = collide.contact_sphere_capsule((0.5, 0, 0), 0.1, (0, 0, 0), (1, 0, 0), 0.2)
    assert hit and depth == pytest.approx(0.3)
    assert normal[0] == 0.0 and math.hypot(*normal) == pytest.approx(1.0)
    hit, normal, _, _ = collide.contact_sphere_capsule((0, 0, 0), 0.1, (0, 0, 0), (0, 0, 0), 0.2)
    assert hit
    assert_close(normal, (0, 1, 0))


def test_sphere_in_aabb_container():
    low, high = (0, 0, 0), (2, 3, 4)
    hit, normal, depth, point = collide.contact_sphere_in_aabb((0.05, 1.5, 2), 0.1, low, high)  # one wall
    assert hit and depth == pytest.approx(0.05)
    assert_close(normal, (1, 0, 0))
    assert_close(point, (0, 1.5, 2), 1e-15)
    # a corner: three walls at once, each component its own penetration
    hit, normal, depth, point = collide.contact_sphere_in_aabb((1.95, 0.02, 3.99), 0.1, low, high)
    correction = np.array(normal) * depth
    assert hit
    assert_close(correction, (-0.05, 0.08, -0.09))
    # the box centre: apart from every wall; nearest walls are the x walls at 1 - 0.1 = 0.9
    hit, normal, depth, _ = collide.contact_sphere_in_aabb((1, 1.5, 2), 0.1, low, high)
    assert not hit and depth == pytest.approx(-0.9) and abs(normal[0]) == 1.0
    # exactly touching a wall
    hit, _, depth, _ = collide.contact_sphere_in_aabb((1, 2.5, 2), 0.5, low, high)
    assert not hit and depth == pytest.approx(0.0, abs=1e-15)
    # outside the container entirely: pulled back in
    hit, normal, depth, _ = collide.contact_sphere_in_aabb((1, 1.5, 10), 0.5, low, high)
    assert hit and depth == pytest.approx(6.5)
    assert_close(normal, (0, 0, -1))


def test_sphere_outside_aabb():
    low, high = (-1, -1, -1), (1, 1, 1)
    hit, normal, depth, point = collide.contact_sphere_aabb((1.2, 0.5, 0), 0.3, low, high)  # face
    assert hit and depth == pytest.approx(0.1)
    assert_close(normal, (1, 0, 0))
    assert_close(point, (1, 0.5, 0))
    hit, normal, depth, point = collide.contact_sphere_aabb((2, 2, 2), 1.0, low, high)  # corner
    assert not hit and depth == pytest.approx(1 - math.sqrt(3))
    assert_close(normal, np.ones(3) / math.sqrt(3))
    assert_close(point, (1, 1, 1))
    hit, normal, depth, point = collide.contact_sphere_aabb((0, 0, 0), 0.5, low, high)  # box centre
    assert hit and depth == pytest.approx(1.5)
    assert_close(normal, (-1, 0, 0))
    assert_close(point, (-1, 0, 0))
    hit, normal, depth, _ = collide.contact_sphere_aabb((0.2, 0.9, 0), 0.5, low, high)  # inside, near +y
    assert hit and depth == pytest.approx(0.6)
    assert_close(normal, (0, 1, 0))
    hit, _, depth, _ = collide.contact_sphere_aabb((0, 1.5, 0), 0.5, low, high)  # centre exactly on surface+r
    assert not hit and depth == pytest.approx(0.0, abs=1e-15)


def test_sphere_obb_rotated_45_degrees():
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    axes = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    # the box's local +x axis points along (1,1)/sqrt2; a sphere 1.1 out along it, half extent 1
    center = (1.1 * c, 1.1 * s, 0.0)
    hit, normal, depth, point = collide.contact_sphere_obb(center, 0.2, (0, 0, 0), axes, (1.0, 0.5, 0.5))
    assert hit and depth == pytest.approx(0.1)
    assert_close(normal, (c, s, 0))
    assert_close(point, (c, s, 0))
    hit, _, depth, _ = collide.contact_sphere_obb((1.2, 0, 0), 0.1, (0, 0, 0), axes, (1.0, 0.5, 0.5))
    # (1.2, 0) in local frame is (0.8485, -0.8485): outside the y half extent 0.5 by 0.3485
    assert not hit and depth == pytest.approx(0.1 - (1.2 * c - 0.5))


def test_closest_point_triangle_regions():
    a, b, c = (0.0, 0, 0), (2.0, 0, 0), (0.0, 2, 0)
    cases = [
        ((0.5, 0.5, 1.0), (0.5, 0.5, 0), (0.5, 0.25, 0.25)),  # face
        ((-1, -1, 0), a, (1, 0, 0)),  # vertex a
        ((3, -1, 0), b, (0, 1, 0)),  # vertex b
        ((-0.5, 3, 2), c, (0, 0, 1)),  # vertex c
        ((1, -2, 0), (1, 0, 0), (0.5, 0.5, 0)),  # edge ab
        ((-2, 1, 0), (0, 1, 0), (0.5, 0, 0.5)),  # edge ac
        ((2, 2, 0), (1, 1, 0), (0, 0.5, 0.5)),  # edge bc
        ((1, 0, 0), (1, 0, 0), (0.5, 0.5, 0)),  # point on an edge
        ((2, 0, 0), b, (0, 1, 0)),  # point on a vertex
    ]
    for p, expected_point, expected_weights in cases:
        point, weights = collide.closest_point_triangle(p, a, b, c)
        assert_close(point, expected_point, 1e-14)
        assert_close(weights, expected_weights, 1e-14)
    assert collide.point_triangle_distance((0.5, 0.5, -3), a, b, c) == pytest.approx(3.0)
    assert collide.point_triangle_distance((2, 2, 0), a, b, c) == pytest.approx(math.sqrt(2))
    # degenerate: collinear vertices are a segment
    point, _ = collide.closest_point_triangle((1, 1, 0), (0, 0, 0), (1, 0, 0), (2, 0, 0))
    assert_close(point, (1, 0, 0), 1e-14)


def test_bounding_volumes():
    points = np.array([[0.0, 1, 2], [-1, 5, 0], [3, -2, 1]])
    low, high = collide.aabb_points(points)
    assert low == (-1, -2, 0) and high == (3, 5, 2)
    low, high = collide.aabb_capsule((0, 0, 0), (1, -2, 3), 0.5)
    assert low == (-0.5, -2.5, -0.5) and high == (1.5, 0.5, 3.5)
    assert collide.aabb_sphere((1, 2, 3), 1.0) == ((0, 1, 2), (2, 3, 4))
    assert collide.aabb_merge((0, 0, 0), (1, 1, 1), (-1, 0.5, 2), (0.5, 3, 4)) == ((-1, 0, 0), (1, 3, 4))
    assert collide.aabb_overlap((0, 0, 0), (1, 1, 1), (1, 0, 0), (2, 1, 1))  # touching
    assert not collide.aabb_overlap((0, 0, 0), (1, 1, 1), (1.01, 0, 0), (2, 1, 1))
    assert not collide.aabb_overlap((0, 0, 0), (1, 1, 1), (0, 0, -3), (1, 1, -1.5))


# ---------------------------------------------------------------- properties

def _check_resolution(contact, center, r, *shape):
    hit, normal, depth, _ = contact(center, r, *shape)
    assert hit == (depth > 0)
    assert math.isclose(math.hypot(*normal), 1.0, rel_tol=1e-12)
    if hit:
        moved = tuple(c + depth * n for c, n in zip(center, normal))
        _, _, after, _ = contact(moved, r, *shape)
        assert abs(after) < 1e-9 * (1 + depth)


@settings(max_examples=200, deadline=None)
@given(point3, radius, point3, radius)
def test_property_sphere_sphere(center, r, other, other_r):
    distance = math.dist(center, other)
    _, _, depth, _ = collide.contact_sphere_sphere(center, r, other, other_r)
    assert depth == pytest.approx(r + other_r - distance, abs=1e-12)
    _check_resolution(collide.contact_sphere_sphere, center, r, other, other_r)


@settings(max_examples=200, deadline=None)
@given(point3, radius, point3, point3, radius)
def test_property_sphere_capsule(center, r, a, b, capsule_r):
    t = np.linspace(0, 1, 2001)[:, None]
    samples = np.array(a) + t * (np.array(b) - np.array(a))
    distance = np.sqrt(((samples - center) ** 2).sum(axis=1)).min()
    _, _, depth, _ = collide.contact_sphere_capsule(center, r, a, b, capsule_r)
    assert r + capsule_r - distance <= depth + 1e-12  # exact min is <= any sampled distance
    assert depth <= r + capsule_r - distance + 3e-3 * (1 + math.dist(a, b))
    _check_resolution(collide.contact_sphere_capsule, center, r, a, b, capsule_r)


@settings(max_examples=200, deadline=None)
@given(point3, radius, point3, st.tuples(*[st.floats(0.1, 2.0)] * 3))
def test_property_sphere_aabb_and_container(center, r, low, size):
    high = tuple(lo + s for lo, s in zip(low, size))
    _check_resolution(collide.contact_sphere_aabb, center, r, low, high)
    inside = all(lo < c < hi for c, lo, hi in zip(center, low, high))
    closest = np.clip(center, low, high)
    gap = math.dist(center, closest)
    hit, _, depth, _ = collide.contact_sphere_aabb(center, r, low, high)
    if not inside:
        assert depth == pytest.approx(r - gap, abs=1e-12)
    wide = tuple(lo - 2 * r for lo in low), tuple(hi + 2 * r for hi in high)
    _check_resolution(collide.contact_sphere_in_aabb, center, r, *wide)


@settings(max_examples=100, deadline=None)
@given(point3, radius, point3, point3, st.floats(0.0, 2 * math.pi), st.tuples(*[st.floats(0.1, 2.0)] * 3))
def test_property_sphere_plane_and_obb(center, r, plane_point, direction, angle, half_extents):
    length = math.hypot(*direction)
    if length < 1e-3:
        direction, length = (0.0, 1.0, 0.0), 1.0
    normal = tuple(d / length for d in direction)
    _, _, depth, _ = collide.contact_sphere_plane(center, r, plane_point, normal)
    assert depth == pytest.approx(r - np.dot(np.subtract(center, plane_point), normal), abs=1e-12)
    _check_resolution(collide.contact_sphere_plane, center, r, plane_point, normal)
    c, s = math.cos(angle), math.sin(angle)
    axes = np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])  # rotated about y
    _check_resolution(collide.contact_sphere_obb, center, r, plane_point, axes, half_extents)
    # depth from the distance to the box, computed in the box frame with NumPy
    local = axes @ np.subtract(center, plane_point)
    h = np.array(half_extents)
    outside = np.linalg.norm(local - np.clip(local, -h, h))
    expected = r - outside if outside > 0 else r + np.min(h - np.abs(local))
    _, _, depth, _ = collide.contact_sphere_obb(center, r, plane_point, axes, half_extents)
    assert depth == pytest.approx(expected, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(point3, point3, point3, point3)
def test_property_closest_point_triangle(p, a, b, c):
    point, weights = collide.closest_point_triangle(p, a, b, c)
    assert min(weights) >= 0 and sum(weights) == pytest.approx(1.0)
    assert_close(point, np.array(weights) @ np.array([a, b, c]), 1e-9)
    # no point of a fine barycentric sample of the triangle is closer
    u, v = np.meshgrid(np.linspace(0, 1, 41), np.linspace(0, 1, 41))
    keep = u + v <= 1
    samples = (1 - u[keep] - v[keep])[:, None] * a + u[keep][:, None] * np.array(b) + v[keep][:, None] * np.array(c)
    assert math.dist(p, point) <= np.sqrt(((samples - p) ** 2).sum(axis=1)).min() + 1e-9


# ---------------------------------------------------------------- continuous collision

def test_fast_particle_does_not_tunnel_through_thin_wall():
    dt, speed, r = 1 / 60, 100.0, 0.01
    start, wall_low, wall_high = (0.0, 0.0, 0.0), (1.0, -1.0, -1.0), (1.01, 1.0, 1.0)
    end = (speed * dt, 0.0, 0.0)  # 1.67 m: both ends clear of the 1 cm wall, no static overlap
    assert not collide.contact_sphere_aabb(end, r, wall_low, wall_high)[0]
    hit, t, normal = collide.toi_sphere_aabb(start, (speed, 0, 0), r, dt, wall_low, wall_high)
    assert hit and abs(t - (1.0 - r) / speed) < 1e-9
    assert_close(normal, (-1, 0, 0))
    hit, t, normal = collide.toi_sphere_plane(start, (speed, 0, 0), r, dt, (1.0, 0, 0), (-1.0, 0, 0))
    assert hit and abs(t - (1.0 - r) / speed) < 1e-9
    hit, t, _ = collide.toi_sphere_aabb(start, (-speed, 0, 0), r, dt, wall_low, wall_high)  # moving away
    assert not hit and t == math.inf


def test_toi_capsule_analytic():
    # falling onto a horizontal capsule: touches when the gap to the axis is r + R
    hit, t, normal = collide.toi_sphere_capsule((0.3, 2.0, 0), (0, -7.0, 0), 0.1, 1.0, (-1, 0, 0), (1, 0, 0), 0.2)
    assert hit and abs(t - (2.0 - 0.3) / 7.0) < 1e-9
    assert_close(normal, (0, 1, 0), 1e-9)
    # hitting the end cap head-on along the axis
    hit, t, normal = collide.toi_sphere_capsule((5.0, 0, 0), (-3.0, 0, 0), 0.1, 2.0, (-1, 0, 0), (1, 0, 0), 0.2)
    assert hit and abs(t - (5.0 - 1.3) / 3.0) < 1e-9
    assert_close(normal, (1, 0, 0), 1e-9)
    # oblique hit on the end cap: solve |c0 + t v - b| = r + R
    c0, v, b, rr = np.array([3.0, 0.5, 0.2]), np.array([-2.0, -0.4, -0.15]), np.array([1.0, 0, 0]), 0.3
    qa, qb, qc = v @ v, 2 * v @ (c0 - b), (c0 - b) @ (c0 - b) - rr ** 2
    expected = (-qb - math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    hit, t, _ = collide.toi_sphere_capsule(c0, v, 0.1, 5.0, (-1, 0, 0), b, 0.2)
    assert hit and abs(t - expected) < 1e-9
    # too slow to arrive within dt; zero-length capsule behaves as a sphere
    assert not collide.toi_sphere_capsule((0.3, 2.0, 0), (0, -1.0, 0), 0.1, 1.0, (-1, 0, 0), (1, 0, 0), 0.2)[0]
    hit, t, _ = collide.toi_sphere_capsule((0, 3.0, 0), (0, -1.0, 0), 0.5, 5.0, (0, 0, 0), (0, 0, 0), 0.5)
    assert hit and abs(t - 2.0) < 1e-9


def test_toi_aabb_edge_and_corner_are_rounded():
    low, high = (-1, -1, -1), (1, 1, 1)
    # diagonal approach in the xy plane hits the z edge at (1, 1): sqrt(2) - r m at sqrt(2) m/s
    hit, t, normal = collide.toi_sphere_aabb((2, 2, 0), (-1, -1, 0), 0.1, 10.0, low, high)
    assert hit and abs(t - (math.sqrt(2) - 0.1) / math.sqrt(2)) < 1e-9
    assert_close(normal, (1 / math.sqrt(2), 1 / math.sqrt(2), 0), 1e-9)
    # passing the slab-expanded corner region but missing the rounded corner
    hit, _, _ = collide.toi_sphere_aabb((1.09, 1.09, 5), (0, 0, -1), 0.1, 10.0, low, high)
    assert not hit
    hit, t, _ = collide.toi_sphere_aabb((1.05, 1.05, 5), (0, 0, -1), 0.1, 10.0, low, high)
    assert hit and abs(t - (4.0 - math.sqrt(0.01 - 2 * 0.05 ** 2))) < 1e-9


@settings(max_examples=80, deadline=None)
@given(point3, point3, radius, st.floats(0.1, 2.0))
def test_property_toi_is_first_touch(center, velocity, r, dt):
    low, high = (-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)
    hit, t, _ = collide.toi_sphere_aabb(center, velocity, r, dt, low, high)
    times = np.linspace(0, dt, 200)
    depths = [collide.contact_sphere_aabb(np.add(center, s * np.array(velocity)), r, low, high)[2] for s in times]
    if not hit:
        assert max(depths) <= 1e-9
    else:
        assert 0 <= t <= dt
        _, _, depth_at_t, _ = collide.contact_sphere_aabb(np.add(center, t * np.array(velocity)), r, low, high)
        assert t == 0 or abs(depth_at_t) < 1e-9
        assert all(d <= 1e-9 for s, d in zip(times, depths) if s < t - 1e-12)
