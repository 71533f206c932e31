"""Narrow phase: one small ``@njit`` function per shape pair, plus swept-sphere CCD and AABBs.

Every function takes scalars and 3-vectors and returns scalars and tuples, so hot kernels call
them per contact without any heap allocation.  A 3-vector argument is anything indexable as
``v[0], v[1], v[2]``: a tuple of floats or a row of an array (``positions[i]``); each distinct
argument type compiles once.  Arithmetic is float64 whatever the input dtype.

Convention (all ``contact_sphere_*`` functions)
-----------------------------------------------
::

    hit, (nx, ny, nz), depth, (px, py, pz) = contact_sphere_<shape>(center, radius, <shape>...)

* ``normal`` is a unit vector pointing **from the other shape towards the sphere**: the direction
  in which to push the sphere out.
* ``depth`` is signed (m): the penetration ``> 0`` when the shapes overlap, minus the gap
  ``< 0`` when they are apart.  ``hit`` is ``depth > 0`` (touching is not a contact).
  Moving the sphere centre by ``depth * normal`` leaves the shapes exactly touching.
* ``point`` is the closest point of the other shape's surface to the sphere centre (m), the
  contact point (for the container: the sphere's deepest point after the correction).
* Degenerate cases (centre exactly on a segment, at a box centre, coincident spheres) return a
  deterministic normal, documented per function; nothing divides by zero.

Swept-sphere time of impact (``toi_sphere_*``)
----------------------------------------------
::

    hit, t, (nx, ny, nz) = toi_sphere_<shape>(center, velocity, radius, dt, <shape>...)

The sphere moves as ``center + s * velocity`` for ``s`` in ``[0, dt]`` (s).  ``t`` is the
earliest time it touches the shape (``0`` if it overlaps already, ``inf`` on a miss) and
``normal`` the contact normal at that time (same direction convention).  The sweep is a ray
against the shape grown by the sphere radius (a Minkowski sum: plane -> offset plane, capsule ->
fatter capsule, box -> rounded box), solved in closed form, so a 100 m/s particle cannot
tunnel through a 1 cm wall at dt = 1/60 s.

Bounding volumes
----------------
An AABB is a pair of tuples ``(low, high)`` (m): ``aabb_points``, ``aabb_sphere``,
``aabb_capsule``, ``aabb_merge``, ``aabb_overlap`` (closed boxes: touching overlaps).
"""

from __future__ import annotations

import math

import numba

INF = math.inf


# ----------------------------------------------------------------------------------------------
# Vector helpers on 3-tuples (inlined: no calls, no allocation)
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _v(p):
    return float(p[0]), float(p[1]), float(p[2])


@numba.njit(cache=True, inline="always")
def _sub(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


@numba.njit(cache=True, inline="always")
def _add_scaled(a, s, b):
    return a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]


@numba.njit(cache=True, inline="always")
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@numba.njit(cache=True, inline="always")
def _length_direction(d):
    """``|d|`` and ``d / |d|`` (zeros for d = 0), scaled first so tiny or huge d stay exact."""
    largest = max(abs(d[0]), abs(d[1]), abs(d[2]))
    if largest == 0.0:
        return 0.0, (0.0, 0.0, 0.0)
    x, y, z = d[0] / largest, d[1] / largest, d[2] / largest
    norm = math.sqrt(x * x + y * y + z * z)
    return largest * norm, (x / norm, y / norm, z / norm)


@numba.njit(cache=True, inline="always")
def _clamp(x, low, high):
    return min(max(x, low), high)


@numba.njit(cache=True, inline="always")
def _any_perpendicular(axis):
    """A unit vector perpendicular to ``axis`` (or +y if ``axis`` is zero)."""
    length, (ax, ay, az) = _length_direction(axis)
    if length == 0.0:
        return 0.0, 1.0, 0.0
    # cross with the coordinate axis least aligned with ``axis``
    if abs(ax) <= abs(ay) and abs(ax) <= abs(az):
        px, py, pz = 0.0, az, -ay
    elif abs(ay) <= abs(az):
        px, py, pz = -az, 0.0, ax
    else:
        px, py, pz = ay, -ax, 0.0
    norm = math.sqrt(px * px + py * py + pz * pz)
    return px / norm, py / norm, pz / norm


@numba.njit(cache=True)
def closest_point_segment(p, a, b):
    """Closest point of segment ``a-b`` to ``p`` and its parameter ``s`` in [0, 1] (a if a == b)."""
    p, a, b = _v(p), _v(a), _v(b)
    ab = _sub(b, a)
    length2 = _dot(ab, ab)
    s = 0.0 if length2 == 0.0 else _clamp(_dot(_sub(p, a), ab) / length2, 0.0, 1.0)
    return _add_scaled(a, s, ab), s


# ----------------------------------------------------------------------------------------------
# Contacts
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def contact_sphere_sphere(center, radius, other_center, other_radius):
    """Contact of sphere (center, radius) with sphere (other_center, other_radius).

    Parameters are centres (3,) in m and radii in m.  The normal points from the other centre to
    this one; coincident centres use +y.  ``point`` is on the other sphere's surface.
    """
    c, other = _v(center), _v(other_center)
    distance, normal = _length_direction(_sub(c, other))
    if distance == 0.0:
        normal = (0.0, 1.0, 0.0)
    r = float(other_radius)
    depth = float(radius) + r - distance
    return depth > 0.0, normal, depth, _add_scaled(other, r, normal)


@numba.njit(cache=True)
def contact_sphere_plane(center, radius, plane_point, plane_normal):
    """Contact of a sphere with the solid half-space behind a plane.

    ``plane_normal`` (3,) is the unit outward normal (the free side); ``plane_point`` (3,) m any
    point of the plane.  A centre behind the plane still gets the plane normal and a depth
    larger than the radius.
    """
    center, point, normal = _v(center), _v(plane_point), _v(plane_normal)
    distance = _dot(_sub(center, point), normal)
    depth = float(radius) - distance
    return depth > 0.0, normal, depth, _add_scaled(center, -distance, normal)


@numba.njit(cache=True)
def contact_sphere_capsule(center, radius, a, b, capsule_radius):
    """Contact of a sphere with a capsule (segment ``a-b`` (3,) m, radius m).

    A zero-length capsule is a sphere.  A centre on the axis (within rounding: 1e-13 of the
    capsule's size) uses a fixed unit vector perpendicular to the axis (+y for a zero-length
    capsule), so the correction never points along the axis.
    """
    c, a, b = _v(center), _v(a), _v(b)
    closest, s = closest_point_segment(c, a, b)
    axis = _sub(b, a)
    d = _sub(c, closest)
    if 0.0 < s < 1.0:  # beside the body: keep only the part perpendicular to the axis
        d = _add_scaled(d, -_dot(d, axis) / _dot(axis, axis), axis)
    distance, normal = _length_direction(d)
    if distance <= 1e-13 * (_length_direction(axis)[0] + _length_direction(_sub(c, a))[0]):
        normal = _any_perpendicular(axis)
    r = float(capsule_radius)
    depth = float(radius) + r - distance
    return depth > 0.0, normal, depth, _add_scaled(closest, r, normal)


@numba.njit(cache=True, inline="always")
def _wall_axis(c, low, high, r):
    """Correction along one axis and the clearances to the two walls (negative = penetrating)."""
    lo, hi = low + r, high - r
    if lo > hi:
        lo = hi = 0.5 * (low + high)
    return _clamp(c, lo, hi) - c, c - lo, hi - c


@numba.njit(cache=True)
def contact_sphere_in_aabb(center, radius, box_min, box_max):
    """Contact of a sphere kept inside an axis-aligned box container (all six walls).

    The correction ``depth * normal`` is ``clamp(center, box_min + r, box_max - r) - center``:
    it resolves every wall at once (in a corner each component is one wall's penetration, so a
    solver can treat the walls axis by axis).  When apart, ``depth`` is minus the gap to the
    nearest wall and ``normal`` that wall's inward normal.  ``point`` is the sphere point that
    touches the walls after the correction.  The box must be wider than the sphere's diameter on
    every axis (otherwise the correction centres the sphere on that axis).
    """
    c, low, high = _v(center), _v(box_min), _v(box_max)
    r = float(radius)
    dx, below_x, above_x = _wall_axis(c[0], low[0], high[0], r)
    dy, below_y, above_y = _wall_axis(c[1], low[1], high[1], r)
    dz, below_z, above_z = _wall_axis(c[2], low[2], high[2], r)
    depth, normal = _length_direction((dx, dy, dz))
    if depth > 0.0:
        return True, normal, depth, _add_scaled((c[0] + dx, c[1] + dy, c[2] + dz), -r, normal)
    gap = min(below_x, above_x, below_y, above_y, below_z, above_z)
    if gap == below_x:  # ties resolved x before y before z, min wall before max wall
        normal = (1.0, 0.0, 0.0)
    elif gap == above_x:
        normal = (-1.0, 0.0, 0.0)
    elif gap == below_y:
        normal = (0.0, 1.0, 0.0)
    elif gap == above_y:
        normal = (0.0, -1.0, 0.0)
    elif gap == below_z:
        normal = (0.0, 0.0, 1.0)
    else:
        normal = (0.0, 0.0, -1.0)
    return False, normal, -gap, _add_scaled(c, -r, normal)


@numba.njit(cache=True)
def contact_sphere_aabb(center, radius, box_min, box_max):
    """Contact of a sphere with a solid axis-aligned box (the sphere outside it).

    A centre inside the box (or on its surface) is pushed out through the nearest face (ties: x before y before z,
    the min face before the max face), so the box centre of a cube exits through -x.
    """
    c, low, high = _v(center), _v(box_min), _v(box_max)
    closest = (_clamp(c[0], low[0], high[0]), _clamp(c[1], low[1], high[1]), _clamp(c[2], low[2], high[2]))
    distance, normal = _length_direction(_sub(c, closest))
    if distance > 0.0:  # outside (a centre on the surface takes the face branch below)
        depth = float(radius) - distance
        return depth > 0.0, normal, depth, closest
    best, axis, sign = INF, 0, -1.0
    for k in range(3):
        if c[k] - low[k] < best:
            best, axis, sign = c[k] - low[k], k, -1.0
        if high[k] - c[k] < best:
            best, axis, sign = high[k] - c[k], k, 1.0
    normal = (sign if axis == 0 else 0.0, sign if axis == 1 else 0.0, sign if axis == 2 else 0.0)
    return True, normal, float(radius) + best, _add_scaled(c, best, normal)


@numba.njit(cache=True)
def contact_sphere_obb(center, radius, box_center, axes, half_extents):
    """Contact of a sphere with a solid oriented box.

    Parameters
    ----------
    box_center : (3,) m
    axes : (3, 3)
        Rows are the box's orthonormal local axes in world coordinates.
    half_extents : (3,) m
        Half sizes along those axes.
    """
    d = _sub(_v(center), _v(box_center))
    u0, u1, u2 = _v(axes[0]), _v(axes[1]), _v(axes[2])
    local = (_dot(d, u0), _dot(d, u1), _dot(d, u2))
    h = _v(half_extents)
    hit, n, depth, p = contact_sphere_aabb(local, radius, (-h[0], -h[1], -h[2]), h)
    normal = (n[0] * u0[0] + n[1] * u1[0] + n[2] * u2[0], n[0] * u0[1] + n[1] * u1[1] + n[2] * u2[1],
              n[0] * u0[2] + n[1] * u1[2] + n[2] * u2[2])
    bc = _v(box_center)
    point = (bc[0] + p[0] * u0[0] + p[1] * u1[0] + p[2] * u2[0], bc[1] + p[0] * u0[1] + p[1] * u1[1] + p[2] * u2[1],
             bc[2] + p[0] * u0[2] + p[1] * u1[2] + p[2] * u2[2])
    return hit, normal, depth, point


@numba.njit(cache=True)
def _closest_point_edges(p, a, b, c):
    """Closest point of the three edges of a degenerate triangle and its weights."""
    best, weights, point = INF, (1.0, 0.0, 0.0), a
    for edge in range(3):
        e0, e1 = (a, b) if edge == 0 else ((b, c) if edge == 1 else (c, a))
        q, s = closest_point_segment(p, e0, e1)
        dq = _sub(p, q)
        if _dot(dq, dq) < best:
            best, point = _dot(dq, dq), q
            weights = (1.0 - s, s, 0.0) if edge == 0 else ((0.0, 1.0 - s, s) if edge == 1 else (s, 0.0, 1.0 - s))
    return point, weights


@numba.njit(cache=True)
def closest_point_triangle(p, a, b, c):
    """Closest point of triangle ``abc`` to ``p`` and its barycentric weights (u, v, w).

    The point is ``u a + v b + w c`` with ``u + v + w = 1`` and all weights >= 0 (Voronoi regions
    of the vertices, edges and face, Ericson, Real-Time Collision Detection 5.1.5).  A degenerate
    (zero-area) triangle falls back to its closest edge.
    """
    p, a, b, c = _v(p), _v(a), _v(b), _v(c)
    ab, ac, ap = _sub(b, a), _sub(c, a), _sub(p, a)
    bc = _sub(c, b)
    if _dot(ab, ab) == 0.0 or _dot(ac, ac) == 0.0 or _dot(bc, bc) == 0.0:
        return _closest_point_edges(p, a, b, c)  # two vertices coincide: a segment or a point
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    if d1 <= 0.0 and d2 <= 0.0:
        return a, (1.0, 0.0, 0.0)
    bp = _sub(p, b)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    if d3 >= 0.0 and d4 <= d3:
        return b, (0.0, 1.0, 0.0)
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        s = d1 / (d1 - d3)
        return _add_scaled(a, s, ab), (1.0 - s, s, 0.0)
    cp = _sub(p, c)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    if d6 >= 0.0 and d5 <= d6:
        return c, (0.0, 0.0, 1.0)
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        s = d2 / (d2 - d6)
        return _add_scaled(a, s, ac), (1.0 - s, 0.0, s)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        s = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return _add_scaled(b, s, _sub(c, b)), (0.0, 1.0 - s, s)
    total = va + vb + vc
    if total <= 0.0:  # zero area (collinear vertices): the best of the three edges
        return _closest_point_edges(p, a, b, c)
    v = vb / total  # inside the face va, vb, vc > 0: every weight is >= 0, even after rounding
    w = vc / total
    return (a[0] + ab[0] * v + ac[0] * w, a[1] + ab[1] * v + ac[1] * w, a[2] + ab[2] * v + ac[2] * w), \
        (va / total, v, w)


@numba.njit(cache=True)
def point_triangle_distance(p, a, b, c):
    """Distance (m) from ``p`` to triangle ``abc``."""
    q, _ = closest_point_triangle(p, a, b, c)
    d = _sub(_v(p), q)
    return math.sqrt(_dot(d, d))


# ----------------------------------------------------------------------------------------------
# Swept sphere (continuous collision)
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _ray_sphere(origin, direction, center, radius):
    """Earliest s >= 0 with |origin + s direction - center| = radius, or inf."""
    oc = _sub(origin, center)
    a = _dot(direction, direction)
    b = _dot(oc, direction)
    c = _dot(oc, oc) - radius * radius
    h = b * b - a * c
    if h < 0.0 or b >= 0.0:  # no real root, or not approaching (covers no motion)
        return INF
    s = c / (-b + math.sqrt(h))  # the smaller root in the cancellation-free form
    return s if s >= 0.0 else INF


@numba.njit(cache=True)
def _ray_capsule(origin, direction, a, b, radius):
    """Earliest s >= 0 when the ray enters capsule a-b of ``radius`` (origin outside), or inf."""
    ba, oa = _sub(b, a), _sub(origin, a)
    baba, bard, baoa = _dot(ba, ba), _dot(ba, direction), _dot(ba, oa)
    rdoa, oaoa, dd = _dot(direction, oa), _dot(oa, oa), _dot(direction, direction)
    best = INF
    qa = baba * dd - bard * bard
    if qa > 0.0:  # the cylinder body (excluded for zero length or motion along the axis)
        qb = baba * rdoa - baoa * bard
        qc = baba * oaoa - baoa * baoa - radius * radius * baba
        h = qb * qb - qa * qc
        if h >= 0.0 and qb < 0.0:  # approaching the axis: -qb + sqrt(h) > 0
            s = qc / (-qb + math.sqrt(h))
            y = baoa + s * bard
            if s >= 0.0 and 0.0 <= y <= baba:
                best = s
    return min(best, _ray_sphere(origin, direction, a, radius), _ray_sphere(origin, direction, b, radius))


@numba.njit(cache=True)
def toi_sphere_plane(center, velocity, radius, dt, plane_point, plane_normal):
    """Time of impact (s) of a sphere moving at ``velocity`` (m/s) with a solid half-space."""
    c, v, normal = _v(center), _v(velocity), _v(plane_normal)
    gap = _dot(_sub(c, _v(plane_point)), normal) - float(radius)
    if gap <= 0.0:
        return True, 0.0, normal
    approach = _dot(v, normal)
    if approach >= 0.0:
        return False, INF, normal
    t = gap / -approach
    return t <= dt, (t if t <= dt else INF), normal


@numba.njit(cache=True)
def toi_sphere_capsule(center, velocity, radius, dt, a, b, capsule_radius):
    """Time of impact (s) of a moving sphere with a capsule (segment a-b, radius, m)."""
    c, v, a, b = _v(center), _v(velocity), _v(a), _v(b)
    hit, normal, _, _ = contact_sphere_capsule(c, radius, a, b, capsule_radius)
    if hit:
        return True, 0.0, normal
    t = _ray_capsule(c, v, a, b, float(radius) + float(capsule_radius))
    if t > dt:
        return False, INF, normal
    _, normal, _, _ = contact_sphere_capsule(_add_scaled(c, t, v), radius, a, b, capsule_radius)
    return True, t, normal


@numba.njit(cache=True, inline="always")
def _box_edge(edge, low, high):
    """End points of box edge ``edge`` in range(12): 4 edges along each axis."""
    axis = edge // 4
    first = low[(axis + 1) % 3] if edge % 2 == 0 else high[(axis + 1) % 3]
    second = low[(axis + 2) % 3] if (edge // 2) % 2 == 0 else high[(axis + 2) % 3]
    if axis == 0:
        return (low[0], first, second), (high[0], first, second)
    if axis == 1:
        return (second, low[1], first), (second, high[1], first)
    return (first, second, low[2]), (first, second, high[2])


@numba.njit(cache=True)
def toi_sphere_aabb(center, velocity, radius, dt, box_min, box_max):
    """Time of impact (s) of a moving sphere with a solid axis-aligned box.

    Slab test against the box grown by the radius; if the entry point lies beyond the original
    box on two or more axes it is on a rounded edge or corner, solved exactly as a ray against the
    12 edge capsules.
    """
    c, v, low, high = _v(center), _v(velocity), _v(box_min), _v(box_max)
    r = float(radius)
    hit, normal, _, _ = contact_sphere_aabb(c, r, low, high)
    if hit:
        return True, 0.0, normal
    enter, leave = 0.0, INF
    for k in range(3):
        lo, hi = low[k] - r, high[k] + r
        if v[k] == 0.0:
            if c[k] < lo or c[k] > hi:
                return False, INF, normal
            continue
        t0, t1 = (lo - c[k]) / v[k], (hi - c[k]) / v[k]
        if t0 > t1:
            t0, t1 = t1, t0
        enter, leave = max(enter, t0), min(leave, t1)
    if enter > leave or enter > dt:
        return False, INF, normal
    q = _add_scaled(c, enter, v)
    outside = 0
    for k in range(3):
        if q[k] < low[k] or q[k] > high[k]:
            outside += 1
    t = enter
    if outside >= 2:
        t = INF
        for edge in range(12):
            e0, e1 = _box_edge(edge, low, high)
            t = min(t, _ray_capsule(c, v, e0, e1, r))
        if t > dt:
            return False, INF, normal
    _, normal, _, _ = contact_sphere_aabb(_add_scaled(c, t, v), r, low, high)
    return True, t, normal


# ----------------------------------------------------------------------------------------------
# Bounding volumes
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def aabb_points(points):
    """AABB ``(low, high)`` of an (N, 3) array of points (m); N >= 1."""
    lx = ly = lz = INF
    hx = hy = hz = -INF
    for i in range(points.shape[0]):
        x, y, z = float(points[i, 0]), float(points[i, 1]), float(points[i, 2])
        lx, ly, lz = min(lx, x), min(ly, y), min(lz, z)
        hx, hy, hz = max(hx, x), max(hy, y), max(hz, z)
    return (lx, ly, lz), (hx, hy, hz)


@numba.njit(cache=True)
def aabb_sphere(center, radius):
    """AABB of a sphere."""
    c, r = _v(center), float(radius)
    return (c[0] - r, c[1] - r, c[2] - r), (c[0] + r, c[1] + r, c[2] + r)


@numba.njit(cache=True)
def aabb_capsule(a, b, radius):
    """AABB of a capsule (segment a-b, radius)."""
    a, b, r = _v(a), _v(b), float(radius)
    return ((min(a[0], b[0]) - r, min(a[1], b[1]) - r, min(a[2], b[2]) - r),
            (max(a[0], b[0]) + r, max(a[1], b[1]) + r, max(a[2], b[2]) + r))


@numba.njit(cache=True)
def aabb_merge(low_a, high_a, low_b, high_b):
    """Smallest AABB holding both boxes."""
    return ((min(low_a[0], low_b[0]), min(low_a[1], low_b[1]), min(low_a[2], low_b[2])),
            (max(high_a[0], high_b[0]), max(high_a[1], high_b[1]), max(high_a[2], high_b[2])))


@numba.njit(cache=True)
def aabb_overlap(low_a, high_a, low_b, high_b):
    """True if the closed boxes intersect (touching counts)."""
    return (low_a[0] <= high_b[0] and low_b[0] <= high_a[0] and low_a[1] <= high_b[1]
            and low_b[1] <= high_a[1] and low_a[2] <= high_b[2] and low_b[2] <= high_a[2])
