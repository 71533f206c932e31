"""Cloth flag: XPBD or spring cloth blown by gusty wind, pinned to a pole above the ground.

The thesis's flag solved its constraints in Python loops, pushed it with a uniform wind
acceleration and let the cloth pass through itself.  Here compiled kernels run the "small
steps" XPBD scheme (Macklin et al. 2019)::

    per 4 substeps:  neighbour lists for self-collision (uniform grid, physim.grid)
                     wind forces per triangle   -> gathered per vertex, held for 4 substeps
    per substep h:   predict  v += h (g + f / m),  x_prev = x,  x += h v
                     solve    shear and bend constraints: bands of rows at once, then their seams
                     solve    stretch: every row of the grid, then every column, each at once
                     tethers  no particle farther from its nearest pin than at rest
                     separate particles closer than the thickness (self-collision, friction)
                     project out of ground, pole and colliders (friction)
                     velocity v = (x - x_prev) / h

Solving each row and column of stretch constraints as one tridiagonal system carries the pole's
reaction along the whole flag in one substep, where one constraint at a time needed 40 substeps
per frame to keep the wind-loaded edges near the pole within 1%; 8 now keep them within 0.5%.
Every parallel part writes only its own items (it gathers per particle, per triangle, per band
of constraints or per chain), so the result is bitwise the same for any thread count; the xpbd
frame is one parallel region whose workers share out every phase (physim.workshare).
``model="springs"`` keeps the same topology as damped springs (ke, kd) integrated by any method
of :mod:`physim.integrators` to show where each explicit method becomes unstable; its forces run
row by row over the grid's six spring families, in blocks of whole rows (:func:`_springs_rows`).

Layout (SI, y up): ``layout="flag"`` hangs the grid in the x-y plane from the pole (a capsule
on the y axis standing on the ground y = 0), columns along +x, rows downward from
``pole_height``; ``layout="sheet"`` lays it in the x-z plane at ``sheet_height``, centred over
the origin.  ``pinned="pole"`` pins the column at the pole, ``"corners"`` the two corners of the
first row, ``None`` nothing.

Self-collision (after Ten Minute Physics 15): particles are kept at least ``thickness`` apart.
The thickness is below the shortest rest length, so no pair of neighbours in the mesh starts
inside it and no exclusion list is needed; above ``0.71 * spacing`` it also closes the hole in
the middle of every quad.  Particle speeds are limited to ``0.2 * thickness / h`` so that no
particle moves more than a fifth of the thickness per substep and cannot tunnel through a layer;
neighbour lists are found every NEIGHBOUR_REFRESH substeps within the thickness plus the largest
distance two particles can close meanwhile, and grow rather than drop a neighbour.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numba import prange

from .. import _validate, constraints, integrators, workshare
from ..draw import Boxes, Capsules, DrawList, Mesh, Spheres
from ..collide import contact_sphere_aabb, contact_sphere_capsule, contact_sphere_sphere
from ..errors import ConfigError
from ..grid import CELL_MARGIN, UniformGrid, cell_key, key_bucket
from .base import Scene

#: Particles from which the kernels run their loops in parallel (below, thread start-up costs more).
PARALLEL_THRESHOLD = 4096
#: Room for neighbours per particle in the self-collision lists at first; they grow when more are found.
INITIAL_NEIGHBOURS = 32
#: XPBD substeps between two self-collision neighbour searches: each search covers the distance two
#: particles can close in that many speed-limited substeps (0.4 thickness per substep).
NEIGHBOUR_REFRESH = 4
#: XPBD substeps the wind forces are held for (computed on the first): they change on the time scale
#: of the flapping and the gusts (~1 s), far above 4 substeps; a divisor of NEIGHBOUR_REFRESH, so
#: the refreshes fall on the same substeps with and without self-collision (docs/physics/cloth.md).
WIND_REFRESH = 4
#: Divergence bounds: no cloth here moves this fast (m/s) or stretches an edge this much (relative).
MAX_SPEED = 500.0
MAX_STRAIN = 10.0
#: Speed limit per substep under self-collision, as a fraction of thickness / h.
SPEED_LIMIT_FRACTION = 0.2

KINDS = ("stretch", "shear", "bend")
MODELS = ("xpbd", "springs")
LAYOUTS = ("flag", "sheet")
PINS = ("pole", "corners", None)
#: Substeps per step: xpbd (the stretch solved along rows and columns at once) keeps the default
#: flag below 0.5% stretch with 8; the springs keep the 40 of their stability study (docs/physics/cloth.md).
DEFAULT_SUBSTEPS = {"xpbd": 8, "springs": 40}
# Gusts: G(s) = sum a_k sin(2 pi f r_k s + phi_k) / sum a_k with these ratios r_k and weights a_k.
_GUST_RATIOS = np.array([1.0, 1.93, 3.71])
_GUST_WEIGHTS = np.array([1.0, 0.6, 0.35])


# ----------------------------------------------------------------------------------------------
# Topology
# ----------------------------------------------------------------------------------------------

def grid_topology(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constraints and triangles of an nx x ny particle grid (index ``row * nx + column``).

    Returns
    -------
    pairs : ndarray (M, 2) int64
        Stretch (grid edges), shear (both diagonals of every cell), bend (every second particle
        along rows and columns), in that order.
    kinds : ndarray (M,) int64
        0 stretch, 1 shear, 2 bend.
    triangles : ndarray (T, 3) int64
        Two per cell, counter-clockwise seen from +z (flag) or +y (sheet).
    """
    index = np.arange(nx * ny, dtype=np.int64).reshape(ny, nx)

    def join(a, b):
        return np.stack([a.ravel(), b.ravel()], axis=1)

    groups = [
        [join(index[:, :-1], index[:, 1:]), join(index[:-1, :], index[1:, :])],
        [join(index[:-1, :-1], index[1:, 1:]), join(index[:-1, 1:], index[1:, :-1])],
        [join(index[:, :-2], index[:, 2:]), join(index[:-2, :], index[2:, :])],
    ]
    pairs = np.concatenate([p for group in groups for p in group]).reshape(-1, 2)
    kinds = np.concatenate([np.full(sum(len(p) for p in group), kind, dtype=np.int64)
                            for kind, group in enumerate(groups)])
    a, b = index[:-1, :-1].ravel(), index[:-1, 1:].ravel()
    c, d = index[1:, :-1].ravel(), index[1:, 1:].ravel()
    # the two triangles of a cell one after the other, cells in row order: a range of triangles is
    # then a band of rows (what one worker of the xpbd frame takes)
    triangles = np.stack([np.stack([a, c, b], axis=1), np.stack([b, c, d], axis=1)], axis=1).reshape(-1, 3)
    return pairs, kinds, np.ascontiguousarray(triangles)


def _vertex_triangles(triangles: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of each vertex in compressed rows: ``start`` (N+1,), ``triangle`` (3T,)."""
    flat = triangles.reshape(-1)
    order = np.argsort(flat, kind="stable")
    start = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=n), out=start[1:])
    return start, (order // 3).astype(np.int64)


# ----------------------------------------------------------------------------------------------
# Parallel loops
#
# Every stage is a plain kernel over an index range (``*_range``).  The xpbd frame shares the
# ranges of all its stages out between the workers of one parallel region (:func:`xpbd_frame`);
# elsewhere a parallel wrapper splits the range into ``chunks`` parts, one per thread (the thread
# count, passed in from Python: a kernel that asked Numba for it could not be cached), and with
# ``chunks == 1`` (below PARALLEL_THRESHOLD particles) runs it on the calling thread: starting
# threads costs microseconds per loop, more than a small cloth's loop takes.  Items of one range
# never write to the same memory, so the result does not depend on how the range is split.
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def _chunk(start, end, chunk, chunks):
    """Bounds of chunk ``chunk`` of ``chunks`` equal parts of ``[start, end)``."""
    size = end - start
    return start + size * chunk // chunks, start + size * (chunk + 1) // chunks


# ----------------------------------------------------------------------------------------------
# Contacts with the ground and static shapes (a particle is a sphere of radius ``margin``)
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def _push_out(x, previous, i, depth, normal, friction):
    """Move particle i out by ``depth`` along ``normal``; Coulomb friction on its substep slip."""
    nx, ny, nz = normal
    x[i, 0] += depth * nx
    x[i, 1] += depth * ny
    x[i, 2] += depth * nz
    mx = x[i, 0] - previous[i, 0]
    my = x[i, 1] - previous[i, 1]
    mz = x[i, 2] - previous[i, 2]
    along = mx * nx + my * ny + mz * nz
    tx, ty, tz = mx - along * nx, my - along * ny, mz - along * nz
    slip = math.sqrt(tx * tx + ty * ty + tz * tz)
    if slip == 0.0:
        return
    # static friction holds the particle while the slip is below mu * depth, else takes mu * depth off it
    removed = 1.0 if slip <= friction * depth else friction * depth / slip
    x[i, 0] -= removed * tx
    x[i, 1] -= removed * ty
    x[i, 2] -= removed * tz


@numba.njit(cache=True, error_model="numpy")
def _collide_range(start, end, x, previous, inv_mass, margin, friction, ground, ground_height, spheres,
                   capsules, boxes, touched):
    # One loop over the particles per shape, each first rejecting a particle by the shape's bounding
    # box grown by the margin, held in scalars: these loops run every substep, and the narrow-phase
    # call (with its tuples) only for the few particles near a shape.  A particle meets the shapes
    # in the same order as in one loop over shapes per particle (its pushes touch only itself), so
    # the result is the same; with the bounds out of the particle loop it is 1.8x faster.
    first, last = np.uint64(start), np.uint64(end)  # unsigned: no negative-index wraparound
    if ground:
        floor = ground_height + margin
        for i in range(first, last):
            if inv_mass[i] != 0.0 and x[i, 1] < floor:
                _push_out(x, previous, i, floor - x[i, 1], (0.0, 1.0, 0.0), friction)
                touched[i] = 1
    for k in range(capsules.shape[0]):
        a = (capsules[k, 0], capsules[k, 1], capsules[k, 2])
        b = (capsules[k, 3], capsules[k, 4], capsules[k, 5])
        radius = capsules[k, 6]
        grown = radius + margin
        low_x, high_x = min(a[0], b[0]) - grown, max(a[0], b[0]) + grown
        low_y, high_y = min(a[1], b[1]) - grown, max(a[1], b[1]) + grown
        low_z, high_z = min(a[2], b[2]) - grown, max(a[2], b[2]) + grown
        for i in range(first, last):
            if inv_mass[i] == 0.0 or not (low_x < x[i, 0] < high_x and low_y < x[i, 1] < high_y
                                          and low_z < x[i, 2] < high_z):
                continue
            hit, normal, depth, _ = contact_sphere_capsule((x[i, 0], x[i, 1], x[i, 2]), margin, a, b, radius)
            if hit:
                _push_out(x, previous, i, depth, normal, friction)
                touched[i] = 1
    for k in range(spheres.shape[0]):
        center = (spheres[k, 0], spheres[k, 1], spheres[k, 2])
        radius = spheres[k, 3]
        grown = radius + margin
        for i in range(first, last):
            if inv_mass[i] == 0.0 or not (abs(x[i, 0] - center[0]) < grown and abs(x[i, 1] - center[1]) < grown
                                          and abs(x[i, 2] - center[2]) < grown):
                continue
            hit, normal, depth, _ = contact_sphere_sphere((x[i, 0], x[i, 1], x[i, 2]), margin, center, radius)
            if hit:
                _push_out(x, previous, i, depth, normal, friction)
                touched[i] = 1
    for k in range(boxes.shape[0]):
        low = (boxes[k, 0], boxes[k, 1], boxes[k, 2])
        high = (boxes[k, 3], boxes[k, 4], boxes[k, 5])
        low_x, low_y, low_z = low[0] - margin, low[1] - margin, low[2] - margin
        high_x, high_y, high_z = high[0] + margin, high[1] + margin, high[2] + margin
        for i in range(first, last):
            if inv_mass[i] == 0.0 or not (low_x < x[i, 0] < high_x and low_y < x[i, 1] < high_y
                                          and low_z < x[i, 2] < high_z):
                continue
            hit, normal, depth, _ = contact_sphere_aabb((x[i, 0], x[i, 1], x[i, 2]), margin, low, high)
            if hit:
                _push_out(x, previous, i, depth, normal, friction)
                touched[i] = 1


@numba.njit(cache=True, error_model="numpy", parallel=True)
def collide(x, previous, inv_mass, margin, friction, ground, ground_height, spheres, capsules, boxes,
            touched, chunks):
    """Project particles out of the ground (y = ground_height), the pole and the colliders.

    Parameters
    ----------
    x : (N, 3) positions (m), corrected in place.
    previous : (N, 3) positions at the start of the substep (m), for friction.
    margin : float
        Particle radius (m): half the cloth thickness.
    capsules : (K, 7) capsules (a, b, radius), the pole among them; spheres (S, 4) (centre, radius);
        boxes (B, 6) (min, max).
    touched : (N,) uint8, set to 1 for every particle moved.
    """
    n = x.shape[0]
    if chunks > 1:
        for chunk in prange(chunks):
            start, end = _chunk(0, n, chunk, chunks)
            _collide_range(start, end, x, previous, inv_mass, margin, friction, ground, ground_height,
                           spheres, capsules, boxes, touched)
    else:
        _collide_range(0, n, x, previous, inv_mass, margin, friction, ground, ground_height, spheres,
                       capsules, boxes, touched)


# ----------------------------------------------------------------------------------------------
# Self-collision
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def _neighbours_range(start, end, radius2, origin, inv_cell, table_mask, cell_start, sorted_ids, sorted_keys,
                      sorted_positions, neighbours, counts):
    # Cells are at least twice the radius, so the ball around a particle lies in the 2 x 2 x 2
    # cells on the side of its cell where it lies (the lower or upper neighbour along each axis):
    # 8 bucket lookups instead of the 27 of cells one radius wide, for about as many candidates.
    # The loop runs over the slots in cell order and reads the candidates' positions from the
    # grid's sorted copy (consecutive particles scan the same buckets, every read is sequential),
    # and keeps a candidate without a branch: 1.3x faster than in id order through ``x`` with
    # branches (7.3 -> 5.6 ms per search at 128 x 128, 1 thread); the lists come out the same.
    # The candidate loop runs on unsigned indices into flat rows: Numba then drops the negative-index
    # wraparound of every access and the row-stride multiplication (31 instead of 45 instructions
    # per candidate, the search 1.3x faster; the lists are the same).
    last = np.uint64(neighbours.shape[1] - 1)
    flat = sorted_positions.reshape(sorted_positions.size)
    for s in range(start, end):
        i = sorted_ids[s]
        row = neighbours[i]
        own = np.uint64(s)
        xi, yi, zi = sorted_positions[s, 0], sorted_positions[s, 1], sorted_positions[s, 2]
        fx = (xi - origin[0]) * inv_cell
        fy = (yi - origin[1]) * inv_cell
        fz = (zi - origin[2]) * inv_cell
        cx, cy, cz = int(math.floor(fx)), int(math.floor(fy)), int(math.floor(fz))
        lx = cx - 1 if fx - cx < 0.5 else cx
        ly = cy - 1 if fy - cy < 0.5 else cy
        lz = cz - 1 if fz - cz < 0.5 else cz
        found = np.uint64(0)
        for corner in range(8):
            key = cell_key(lx + (corner >> 2), ly + ((corner >> 1) & 1), lz + (corner & 1))
            bucket = key_bucket(key, table_mask)
            for slot in range(np.uint64(cell_start[bucket]), np.uint64(cell_start[bucket + 1])):
                at = np.uint64(3) * slot
                dx = flat[at] - xi
                dy = flat[at + np.uint64(1)] - yi
                dz = flat[at + np.uint64(2)] - zi
                # write every candidate at the next free place and keep it if it counts: which of
                # the ~6 candidates per neighbour count is unpredictable, a misprediction as a branch
                row[min(found, last)] = sorted_ids[slot]
                found += np.uint64((sorted_keys[slot] == key) & (slot != own) & (dx * dx + dy * dy + dz * dz < radius2))
        counts[i] = found


@numba.njit(cache=True, error_model="numpy", parallel=True)
def find_neighbours(radius, origin, inv_cell, table_mask, cell_start, sorted_ids, sorted_keys, sorted_positions,
                    neighbours, counts, chunks):
    """Count in ``counts[i]`` the particles closer than ``radius`` (m) to particle i and list them in
    ``neighbours[i]`` (N, K) as far as they fit (all of them when ``counts.max() <= K``).

    Takes the arrays of a hashed :class:`physim.grid.UniformGrid` just built on the positions,
    with cells of at least twice ``radius``, and its ``sorted_positions``.
    :class:`NeighbourLists` grows K and searches again when they did not fit.
    """
    n = sorted_ids.shape[0]
    radius2 = radius * radius
    if chunks <= 1:
        _neighbours_range(0, n, radius2, origin, inv_cell, table_mask, cell_start, sorted_ids, sorted_keys,
                          sorted_positions, neighbours, counts)
        return
    for chunk in prange(chunks):
        start, end = _chunk(0, n, chunk, chunks)
        _neighbours_range(start, end, radius2, origin, inv_cell, table_mask, cell_start, sorted_ids, sorted_keys,
                          sorted_positions, neighbours, counts)


class NeighbourLists:
    """Self-collision neighbour lists that never drop a neighbour: they grow instead.

    Attributes
    ----------
    neighbours : ndarray (N, K) int64
        ``neighbours[i, :counts[i]]`` are the particles found near i at the last :meth:`find`.
    counts : ndarray (N,) int64
    grid : UniformGrid
        The hashed broad phase, its cell set to the search radius.
    """

    def __init__(self, n_particles: int, cell_size: float) -> None:
        # 8 buckets per particle: a hashed neighbour loop then scans few slots of other cells (at
        # 2 per particle it scanned 2.5x as many slots as it kept; the search ran 1.45x slower)
        self.grid = UniformGrid(cell_size, table_size=8 * n_particles)
        self.neighbours = np.zeros((n_particles, INITIAL_NEIGHBOURS), dtype=np.int64)
        self.counts = np.zeros(n_particles, dtype=np.int64)

    def find(self, positions: np.ndarray, radius: float, chunks: int) -> None:
        """List every particle closer than ``radius`` (m) to each particle of ``positions`` (N, 3).

        When some particle has more neighbours than K, K grows to a quarter above the largest
        count and the search runs again, so the lists are always complete (the buffer only
        grows, so this allocates only a few times in a run).
        """
        grid = self.grid
        grid.set_cell_size(2.0 * radius * (1.0 + CELL_MARGIN))
        grid.build(positions)
        find_neighbours(radius, *grid.arrays, grid.sorted_positions, self.neighbours, self.counts, chunks)
        largest = int(self.counts.max(initial=0))
        if largest > self.neighbours.shape[1]:
            self.neighbours = np.zeros((positions.shape[0], largest + largest // 4 + 1), dtype=np.int64)
            find_neighbours(radius, *grid.arrays, grid.sorted_positions, self.neighbours, self.counts, chunks)


@numba.njit(cache=True, error_model="numpy")
def _separate_range(start, end, x, previous, inv_mass, neighbours, counts, thickness, friction, corrections):
    # unsigned indices: Numba then drops the negative-index wraparound of every access (and the
    # flat positions the row-stride multiplication), as in physim.constraints._project_range
    thickness2 = thickness * thickness
    flat = x.reshape(x.size)
    before = previous.reshape(previous.size)
    one, two = np.uint64(1), np.uint64(2)
    for i in range(np.uint64(start), np.uint64(end)):
        corrections[i, 0] = 0.0
        corrections[i, 1] = 0.0
        corrections[i, 2] = 0.0
        wi = inv_mass[i]
        if wi == 0.0:
            continue
        a = np.uint64(3) * i
        xi, yi, zi = flat[a], flat[a + one], flat[a + two]
        mx, my, mz = xi - before[a], yi - before[a + one], zi - before[a + two]  # i's substep motion
        row = neighbours[i]
        contacts = 0
        sx, sy, sz = 0.0, 0.0, 0.0
        for n in range(np.uint64(counts[i])):
            j = np.uint64(row[n])
            b = np.uint64(3) * j
            dx = xi - flat[b]
            dy = yi - flat[b + one]
            dz = zi - flat[b + two]
            distance2 = dx * dx + dy * dy + dz * dz
            if distance2 >= thickness2 or distance2 == 0.0:
                continue
            distance = math.sqrt(distance2)
            share = wi / (wi + inv_mass[j])  # i's part of the separation (1/2 for equal masses)
            push = share * (thickness - distance) / distance
            # friction: i moves toward the mean substep motion of the pair
            slip = friction * share
            sx += push * dx + slip * ((flat[b] - before[b]) - mx)
            sy += push * dy + slip * ((flat[b + one] - before[b + one]) - my)
            sz += push * dz + slip * ((flat[b + two] - before[b + two]) - mz)
            contacts += 1
        if contacts > 0:  # Jacobi average: several contacts pushing alike do not overshoot
            corrections[i, 0] = sx / contacts
            corrections[i, 1] = sy / contacts
            corrections[i, 2] = sz / contacts


@numba.njit(cache=True, error_model="numpy")
def _apply_range(start, end, x, corrections, touched):
    for i in range(np.uint64(start), np.uint64(end)):  # unsigned: no negative-index wraparound
        if corrections[i, 0] != 0.0 or corrections[i, 1] != 0.0 or corrections[i, 2] != 0.0:
            x[i, 0] += corrections[i, 0]
            x[i, 1] += corrections[i, 1]
            x[i, 2] += corrections[i, 2]
            touched[i] = 1


@numba.njit(cache=True, error_model="numpy", parallel=True)
def separate(x, previous, inv_mass, neighbours, counts, thickness, friction, corrections, touched, chunks):
    """Push apart every listed pair closer than ``thickness`` (m): Jacobi, gather then apply.

    Each particle takes its share (by inverse mass) of each overlap, averaged over its contacts,
    and moves toward the mean substep motion of the pair by ``friction`` (0 slides, 1 sticks).
    """
    n = x.shape[0]
    if chunks > 1:
        for chunk in prange(chunks):
            start, end = _chunk(0, n, chunk, chunks)
            _separate_range(start, end, x, previous, inv_mass, neighbours, counts, thickness, friction,
                            corrections)
        for chunk in prange(chunks):
            start, end = _chunk(0, n, chunk, chunks)
            _apply_range(start, end, x, corrections, touched)
    else:
        _separate_range(0, n, x, previous, inv_mass, neighbours, counts, thickness, friction, corrections)
        _apply_range(0, n, x, corrections, touched)


# ----------------------------------------------------------------------------------------------
# Wind
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def gusty_wind(wind, time, air, ratios, weights, phases):
    """The wind (m/s) at ``time`` s: the mean ``wind`` (3,) with gusts along and across it.

    ``G_r(t) = sum_k a_k sin(2 pi f r_k t + phi_rk) / sum_k a_k`` in [-1, 1] for two sets of
    phases r; the wind is ``(1 + s G_0) w + s |w| G_1 e / 2`` with ``s`` the gust strength, ``f``
    the gust frequency and ``e`` the horizontal direction across the wind.
    """
    strength, frequency = air[3], air[4]
    wx, wy, wz = wind[0], wind[1], wind[2]
    speed = math.sqrt(wx * wx + wy * wy + wz * wz)
    if strength == 0.0 or speed == 0.0:
        return wx, wy, wz
    along = 0.0
    across = 0.0
    norm = 0.0
    for k in range(ratios.shape[0]):
        angle = 2.0 * math.pi * frequency * ratios[k] * time
        along += weights[k] * math.sin(angle + phases[0, k])
        across += weights[k] * math.sin(angle + phases[1, k])
        norm += weights[k]
    gain = 1.0 + strength * along / norm
    sideways = 0.5 * strength * speed * across / norm
    hx, hz = wz, -wx  # y x w: horizontal and normal to the wind (x if the wind is vertical)
    horizontal = math.sqrt(hx * hx + hz * hz)
    if horizontal > 0.0:
        hx, hz = hx / horizontal, hz / horizontal
    else:
        hx, hz = 1.0, 0.0
    return gain * wx + sideways * hx, gain * wy, gain * wz + sideways * hz


@numba.njit(cache=True, error_model="numpy")
def _triangle_forces_range(start, end, x, v, triangles, wx, wy, wz, air, out):
    density, drag, lift = air[0], air[1], air[2]
    for t in range(np.uint64(start), np.uint64(end)):  # unsigned: no negative-index wraparound
        a, b, c = np.uint64(triangles[t, 0]), np.uint64(triangles[t, 1]), np.uint64(triangles[t, 2])
        e1x, e1y, e1z = x[b, 0] - x[a, 0], x[b, 1] - x[a, 1], x[b, 2] - x[a, 2]
        e2x, e2y, e2z = x[c, 0] - x[a, 0], x[c, 1] - x[a, 1], x[c, 2] - x[a, 2]
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        # N = (nx, ny, nz) is the unnormalised normal, |N| = 2A
        n2 = nx * nx + ny * ny + nz * nz
        if n2 == 0.0:
            out[t, 0] = 0.0
            out[t, 1] = 0.0
            out[t, 2] = 0.0
            continue
        # air velocity relative to the triangle
        ux = wx - (v[a, 0] + v[b, 0] + v[c, 0]) * (1.0 / 3.0)
        uy = wy - (v[a, 1] + v[b, 1] + v[c, 1]) * (1.0 / 3.0)
        uz = wz - (v[a, 2] + v[b, 2] + v[c, 2]) * (1.0 / 3.0)
        flux = ux * nx + uy * ny + uz * nz  # u . N = 2A (u . n)
        # drag, a third for each vertex: 1/2 rho Cd A (u.n)|u.n| n / 3 = rho Cd (u.N)|u.N| N / (12 |N|^2):
        # no square root
        f = density * drag * (1.0 / 12.0) * flux * abs(flux) / n2
        fx, fy, fz = f * nx, f * ny, f * nz
        u2 = ux * ux + uy * uy + uz * uz
        if lift != 0.0 and u2 > 0.0:
            # lift: 1/2 rho Cl A |u|^2 cos(theta) (n - cos(theta) u_hat): across the flow, 0 edge-on and face-on
            twice_area = math.sqrt(n2)
            nx, ny, nz = nx / twice_area, ny / twice_area, nz / twice_area
            inv_u = 1.0 / math.sqrt(u2)
            cosine = flux / twice_area * inv_u
            g = density * twice_area * (1.0 / 12.0) * lift * u2 * cosine
            fx += g * (nx - cosine * ux * inv_u)
            fy += g * (ny - cosine * uy * inv_u)
            fz += g * (nz - cosine * uz * inv_u)
        out[t, 0] = fx
        out[t, 1] = fy
        out[t, 2] = fz


@numba.njit(cache=True, error_model="numpy")
def _gather_wind_range(start, end, triangle_forces, vertex_triangle_start, vertex_triangles, out):
    for i in range(np.uint64(start), np.uint64(end)):  # unsigned: no negative-index wraparound
        fx, fy, fz = 0.0, 0.0, 0.0
        for e in range(np.uint64(vertex_triangle_start[i]), np.uint64(vertex_triangle_start[i + np.uint64(1)])):
            t = np.uint64(vertex_triangles[e])
            fx += triangle_forces[t, 0]
            fy += triangle_forces[t, 1]
            fz += triangle_forces[t, 2]
        out[i, 0] = fx
        out[i, 1] = fy
        out[i, 2] = fz


@numba.njit(cache=True, error_model="numpy", parallel=True)
def triangle_wind_forces(x, v, triangles, wx, wy, wz, air, out, chunks):
    """A third of each triangle's aerodynamic force, ``out`` (T, 3) in N: what each vertex receives.

    ``air`` = (density kg/m^3, drag coefficient, lift coefficient, ...); (wx, wy, wz) the wind, m/s.
    """
    n = triangles.shape[0]
    if chunks > 1:
        for chunk in prange(chunks):
            start, end = _chunk(0, n, chunk, chunks)
            _triangle_forces_range(start, end, x, v, triangles, wx, wy, wz, air, out)
    else:
        _triangle_forces_range(0, n, x, v, triangles, wx, wy, wz, air, out)


@numba.njit(cache=True, error_model="numpy", parallel=True)
def gather_wind(triangle_forces, vertex_triangle_start, vertex_triangles, out, chunks):
    """The aerodynamic force on every vertex, ``out`` (N, 3) in N: the sum of the thirds
    ``triangle_forces`` (T, 3) of :func:`triangle_wind_forces` of its triangles."""
    n = out.shape[0]
    if chunks > 1:
        for chunk in prange(chunks):
            start, end = _chunk(0, n, chunk, chunks)
            _gather_wind_range(start, end, triangle_forces, vertex_triangle_start, vertex_triangles, out)
    else:
        _gather_wind_range(0, n, triangle_forces, vertex_triangle_start, vertex_triangles, out)


@numba.njit(cache=True, error_model="numpy")
def wind_forces(x, v, t, wind, air, gust_ratios, gust_weights, gust_phases, triangles, vertex_triangle_start,
                vertex_triangles, triangle_forces, vertex_forces, chunks):
    """The aerodynamic force ``vertex_forces`` (N, 3) in N on every vertex at time ``t`` (s):
    :func:`gusty_wind`, :func:`triangle_wind_forces` into ``triangle_forces`` (T, 3), :func:`gather_wind`."""
    wx, wy, wz = gusty_wind(wind, t, air, gust_ratios, gust_weights, gust_phases)
    triangle_wind_forces(x, v, triangles, wx, wy, wz, air, triangle_forces, chunks)
    gather_wind(triangle_forces, vertex_triangle_start, vertex_triangles, vertex_forces, chunks)


# ----------------------------------------------------------------------------------------------
# XPBD frame
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def _predict_range(start, end, x, v, previous, forces, inv_mass, gravity, h, decay, speed_limit, touched):
    for i in range(np.uint64(start), np.uint64(end)):  # unsigned: no negative-index wraparound
        previous[i, 0] = x[i, 0]
        previous[i, 1] = x[i, 1]
        previous[i, 2] = x[i, 2]
        touched[i] = 0
        w = inv_mass[i]
        if w == 0.0:
            continue
        vx = decay * (v[i, 0] + h * (gravity[0] + w * forces[i, 0]))
        vy = decay * (v[i, 1] + h * (gravity[1] + w * forces[i, 1]))
        vz = decay * (v[i, 2] + h * (gravity[2] + w * forces[i, 2]))
        if speed_limit > 0.0:
            speed = math.sqrt(vx * vx + vy * vy + vz * vz)
            if speed > speed_limit:
                scale = speed_limit / speed
                vx, vy, vz = vx * scale, vy * scale, vz * scale
        x[i, 0] += h * vx
        x[i, 1] += h * vy
        x[i, 2] += h * vz


@numba.njit(cache=True, error_model="numpy")
def _velocities_range(start, end, x, v, previous, inv_mass, inverse_h):
    for i in range(np.uint64(start), np.uint64(end)):  # unsigned: no negative-index wraparound
        if inv_mass[i] != 0.0:
            v[i, 0] = (x[i, 0] - previous[i, 0]) * inverse_h
            v[i, 1] = (x[i, 1] - previous[i, 1]) * inverse_h
            v[i, 2] = (x[i, 2] - previous[i, 2]) * inverse_h


@numba.njit(cache=True, error_model="numpy")
def _finish_range(start, end, x, v, previous, inv_mass, inverse_h, margin, friction, ground, ground_height,
                  spheres, capsules, boxes, touched):
    """Collide with the static shapes, then take the velocities from the substep displacement."""
    _collide_range(start, end, x, previous, inv_mass, margin, friction, ground, ground_height, spheres, capsules,
                   boxes, touched)
    _velocities_range(start, end, x, v, previous, inv_mass, inverse_h)


@numba.njit(cache=True, error_model="numpy")
def _take(counters, phase, worker, turn, parts, start, end):
    """Whether a worker takes the part it tries on its ``turn``-th try in ``phase`` (its own first),
    and that part's range of ``[start, end)``."""
    part = (worker + turn) % parts
    low, high = _chunk(start, end, part, parts)
    return workshare.claim(counters, phase, part, parts), low, high


@numba.njit(cache=True, error_model="numpy")
def _next_phase(counters, phase, parts):
    """Wait until every part of ``phase`` is done; the next phase."""
    workshare.wait(counters, phase, parts)
    return phase + 1


@numba.njit(cache=True, error_model="numpy")
def _xpbd_worker(worker, x, v, wind, clock, h, substeps, decay, speed_limit, parts, counters, inv_mass, gravity,
                 pairs, rest_lengths, shares, group_starts, band_rows, chain_particles, chain_starts,
                 chain_rest_lengths, chain_compliance, chain_batch_starts, chain_scratch, anchors, anchor_lengths,
                 triangles, vertex_triangle_start, vertex_triangles, air, gust_ratios, gust_weights, gust_phases,
                 self_collision, neighbours, counts, thickness, self_friction, margin, friction, ground,
                 ground_height, spheres, capsules, boxes, previous, triangle_forces, vertex_forces, corrections,
                 touched):
    """Worker ``worker`` of ``parts`` of :func:`xpbd_frame`: all its phases, in order."""
    inverse_h = 1.0 / h
    inverse_h2 = inverse_h * inverse_h
    aero = air[0] > 0.0
    n = x.shape[0]
    n_triangles = triangles.shape[0]
    # Plain int64 where a literal would do: Numba compiles a callee once per argument type, and a
    # literal 0, the prange index (uint64) and an int64 are three types (three compilations).
    phase, zero = np.int64(0), np.int64(0)
    for step in range(substeps):
        refresh = aero and step % WIND_REFRESH == 0
        if refresh:
            wx, wy, wz = gusty_wind(wind, clock[0] + step * h, air, gust_ratios, gust_weights, gust_phases)
            for turn in range(parts):
                taken, low, high = _take(counters, phase, worker, turn, parts, zero, n_triangles)
                if taken:
                    _triangle_forces_range(low, high, x, v, triangles, wx, wy, wz, air, triangle_forces)
                    workshare.finish(counters, phase, parts)
            phase = _next_phase(counters, phase, parts)
            for turn in range(parts):
                taken, low, high = _take(counters, phase, worker, turn, parts, zero, n)
                if taken:
                    _gather_wind_range(low, high, triangle_forces, vertex_triangle_start, vertex_triangles,
                                       vertex_forces)
                    workshare.finish(counters, phase, parts)
            phase = _next_phase(counters, phase, parts)
        if step == 0 or refresh:  # else the previous substep's last phase predicted
            for turn in range(parts):
                taken, low, high = _take(counters, phase, worker, turn, parts, zero, n)
                if taken:
                    _predict_range(low, high, x, v, previous, vertex_forces, inv_mass, gravity, h, decay,
                                   speed_limit, touched)
                    workshare.finish(counters, phase, parts)
            phase = _next_phase(counters, phase, parts)
        # shear and bend of a band of rows (one serial pass), then the band's row chains: all bands at
        # once; then the seams between bands, then the columns
        bands = group_starts.shape[0] // 2
        rows = chain_batch_starts[0]
        for turn in range(parts):
            taken, low, high = _take(counters, phase, worker, turn, parts, zero, bands)
            if taken:
                for band in range(low, high):
                    constraints._project_range(group_starts[band], group_starts[band + 1], x, pairs, rest_lengths,
                                               shares)
                    constraints._solve_chain_range(rows + band_rows[band], rows + band_rows[band + 1], x, inv_mass,
                                                   chain_particles, chain_starts, chain_rest_lengths,
                                                   chain_compliance, inverse_h2, chain_scratch)
                workshare.finish(counters, phase, parts)
        phase = _next_phase(counters, phase, parts)
        for turn in range(parts):
            taken, low, high = _take(counters, phase, worker, turn, parts, bands, 2 * bands - 1)
            if taken:
                constraints._project_range(group_starts[low], group_starts[high], x, pairs, rest_lengths, shares)
                workshare.finish(counters, phase, parts)
        phase = _next_phase(counters, phase, parts)
        for b in range(1, chain_batch_starts.shape[0] - 1):
            for turn in range(parts):
                taken, low, high = _take(counters, phase, worker, turn, parts, chain_batch_starts[b],
                                         chain_batch_starts[b + 1])
                if taken:
                    constraints._solve_chain_range(low, high, x, inv_mass, chain_particles, chain_starts,
                                                   chain_rest_lengths, chain_compliance, inverse_h2,
                                                   chain_scratch)
                    workshare.finish(counters, phase, parts)
            phase = _next_phase(counters, phase, parts)
        if self_collision:
            for turn in range(parts):
                taken, low, high = _take(counters, phase, worker, turn, parts, zero, n)
                if taken:
                    constraints._tether_range(low, high, x, anchors, anchor_lengths)
                    workshare.finish(counters, phase, parts)
            phase = _next_phase(counters, phase, parts)
            for turn in range(parts):
                taken, low, high = _take(counters, phase, worker, turn, parts, zero, n)
                if taken:
                    _separate_range(low, high, x, previous, inv_mass, neighbours, counts, thickness,
                                    self_friction, corrections)
                    workshare.finish(counters, phase, parts)
            phase = _next_phase(counters, phase, parts)
        # each particle alone: tethers (or the self-collision corrections), the static shapes,
        # the velocity, and the next substep's prediction if its forces are held
        predict_next = step + 1 < substeps and not (aero and (step + 1) % WIND_REFRESH == 0)
        for turn in range(parts):
            taken, low, high = _take(counters, phase, worker, turn, parts, zero, n)
            if taken:
                if self_collision:
                    _apply_range(low, high, x, corrections, touched)
                else:
                    constraints._tether_range(low, high, x, anchors, anchor_lengths)
                _finish_range(low, high, x, v, previous, inv_mass, inverse_h, margin, friction, ground,
                              ground_height, spheres, capsules, boxes, touched)
                if predict_next:
                    _predict_range(low, high, x, v, previous, vertex_forces, inv_mass, gravity, h, decay,
                                   speed_limit, touched)
                workshare.finish(counters, phase, parts)
        phase = _next_phase(counters, phase, parts)


@numba.njit(cache=True, error_model="numpy", parallel=True)
def xpbd_frame(x, v, wind, clock, h, substeps, decay, speed_limit, parts, counters, inv_mass, gravity, pairs,
               rest_lengths, shares, group_starts, band_rows, chain_particles, chain_starts, chain_rest_lengths,
               chain_compliance, chain_batch_starts, chain_scratch, anchors, anchor_lengths, triangles,
               vertex_triangle_start, vertex_triangles, air, gust_ratios, gust_weights, gust_phases, self_collision,
               neighbours, counts, thickness, self_friction, margin, friction, ground, ground_height, spheres,
               capsules, boxes, previous, triangle_forces, vertex_forces, corrections, touched):
    """Advance positions ``x`` and velocities ``v`` (N, 3) by ``substeps`` XPBD substeps of ``h`` s.

    ``decay`` = exp(-linear_damping h); ``speed_limit`` (m/s) caps particle speeds (0: none);
    ``clock`` (1,) s is the gust time and advances by substeps h; ``shares`` are the constraints'
    :func:`physim.constraints.weights` for h.  The wind forces are computed on every
    WIND_REFRESH-th substep of the call and held in between.  The last five arrays are scratch
    (``vertex_forces`` must be zero when the air density is).

    The frame is one parallel region of ``parts`` workers (:mod:`physim.workshare`; ``counters``
    at least :func:`frame_phases` * (parts + 1) int64), or with ``parts`` 1 a plain call.  Every
    phase (the wind's two passes, predict, the bands of rows (``group_starts``: shear and bend,
    then the rows' chains from ``band_rows``), the seams between bands, the column chains,
    tethers, self-collision, the static shapes and the velocities) is split into ``parts`` ranges
    of items that write disjoint data, so the result is bitwise the same for any ``parts``.  The
    ranges are bands of rows of the grid, so each worker keeps to its own rows (only the columns
    cross them).  The per-particle end of a substep and the next substep's prediction share a
    phase unless the wind is refreshed in between.  The chains' batch 0 must be the rows, in order.
    """
    for k in range(counters.shape[0]):  # a loop: ``counters[:] = 0`` would start a parallel region
        counters[k] = 0
    if parts > 1:
        for worker in prange(parts):
            _xpbd_worker(np.int64(worker), x, v, wind, clock, h, substeps, decay, speed_limit, parts, counters,
                         inv_mass, gravity, pairs, rest_lengths, shares, group_starts, band_rows, chain_particles,
                         chain_starts, chain_rest_lengths, chain_compliance, chain_batch_starts, chain_scratch,
                         anchors, anchor_lengths, triangles, vertex_triangle_start, vertex_triangles, air,
                         gust_ratios, gust_weights, gust_phases, self_collision, neighbours, counts, thickness,
                         self_friction, margin, friction, ground, ground_height, spheres, capsules, boxes, previous,
                         triangle_forces, vertex_forces, corrections, touched)
    else:  # no parallel region: its threads need not wake
        _xpbd_worker(np.int64(0), x, v, wind, clock, h, substeps, decay, speed_limit, parts, counters, inv_mass,
                     gravity, pairs, rest_lengths, shares, group_starts, band_rows, chain_particles, chain_starts,
                     chain_rest_lengths, chain_compliance, chain_batch_starts, chain_scratch, anchors,
                     anchor_lengths, triangles, vertex_triangle_start, vertex_triangles, air, gust_ratios,
                     gust_weights, gust_phases, self_collision, neighbours, counts, thickness, self_friction,
                     margin, friction, ground, ground_height, spheres, capsules, boxes, previous, triangle_forces,
                     vertex_forces, corrections, touched)
    clock[0] += substeps * h


def frame_phases(substeps: int, batches: int, self_collision: bool) -> int:
    """An upper bound on the phases of one :func:`xpbd_frame` call of ``substeps`` substeps."""
    per_substep = 3 + batches + (2 if self_collision else 0)
    return substeps * per_substep + 2 * (-(-substeps // WIND_REFRESH))


# ----------------------------------------------------------------------------------------------
# Springs model
# ----------------------------------------------------------------------------------------------

#: The grid's six spring families, as (row step, column step, kind) from a spring's first particle
#: to its second (the springs of :func:`grid_topology`): stretch along rows and along columns, the
#: two shears, bend along rows and along columns.
SPRING_FAMILIES = np.array([[0, 1, 0], [1, 0, 0], [1, 1, 1], [1, -1, 1], [0, 2, 2], [2, 0, 2]], dtype=np.int64)
#: The largest row step of a family: a row's forces are complete once the rows up to it are done.
FAMILY_ROWS = 2


def family_rest_lengths(spacing: float) -> np.ndarray:
    """Rest length (m) of the springs of each family, (6,): the grid's spacing times the length of
    the family's step (every spring of a family is a translate of the others)."""
    return spacing * np.hypot(SPRING_FAMILIES[:, 0], SPRING_FAMILIES[:, 1])


@numba.njit(cache=True, error_model="numpy")
def _to_columns(x, v, columns):
    """Copy positions and velocities (N, 3) into ``columns`` (6, N): x, y, z, vx, vy, vz rows."""
    n = x.shape[0]
    for i in range(n):
        for axis in range(3):
            columns[axis, i] = x[i, axis]
            columns[3 + axis, i] = v[i, axis]


# Inlined by Numba, not left to LLVM's cost model: each of the six calls in _springs_rows then
# runs with its family's offsets as constants.
@numba.njit(cache=True, error_model="numpy", inline="always")
def _family_row(columns, totals, family, row, nx, ny, rest, stiffness, damping):
    """Add the forces of the springs of ``family`` that start in ``row`` to the force totals of
    their two ends: ``totals`` (4, 3, nx) holds rows ``r`` at ``r % 3`` (a ring of three rows,
    enough because no spring spans more than FAMILY_ROWS rows) and scratch at 3.

    A spring within one row shares an end with the next spring, so its forces go through the
    scratch row first, in three loops the compiler vectorises (the (6, N) columns make every access
    a unit stride).  A spring between two rows adds to both at once: one scalar loop, which
    measured faster than the three vector loops.  Either way a total receives one term per family
    and row, so its terms come in the same order whatever the loop shape.
    """
    row_step, column_step, kind = SPRING_FAMILIES[family, 0], SPRING_FAMILIES[family, 1], SPRING_FAMILIES[family, 2]
    if row + row_step >= ny:
        return
    first = max(0, -column_step)  # the column of the first spring's first end
    start = row * nx + first
    count = nx - abs(column_step)
    offset = row_step * nx + column_step
    k, c = stiffness[kind], damping[kind]
    mine, theirs, scratch = totals[row % 3], totals[(row + row_step) % 3], totals[3]
    for t in range(count):
        i = start + t
        j = i + offset
        dx, dy, dz = columns[0, i] - columns[0, j], columns[1, i] - columns[1, j], columns[2, i] - columns[2, j]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        inverse = 1.0 / length if length > 0.0 else 0.0
        dx, dy, dz = dx * inverse, dy * inverse, dz * inverse
        rate = dx * (columns[3, i] - columns[3, j]) + dy * (columns[4, i] - columns[4, j]) + \
            dz * (columns[5, i] - columns[5, j])
        f = k * (length - rest[family]) + c * rate  # Hooke plus dashpot; -f on i, +f on j
        if row_step == 0:
            scratch[0, t] = f * dx
            scratch[1, t] = f * dy
            scratch[2, t] = f * dz
        else:
            mine[0, first + t] -= f * dx
            mine[1, first + t] -= f * dy
            mine[2, first + t] -= f * dz
            theirs[0, first + column_step + t] += f * dx
            theirs[1, first + column_step + t] += f * dy
            theirs[2, first + column_step + t] += f * dz
    if row_step == 0:
        for t in range(count):
            mine[0, first + t] -= scratch[0, t]
            mine[1, first + t] -= scratch[1, t]
            mine[2, first + t] -= scratch[2, t]
        for t in range(count):
            mine[0, first + column_step + t] += scratch[0, t]
            mine[1, first + column_step + t] += scratch[1, t]
            mine[2, first + column_step + t] += scratch[2, t]


@numba.njit(cache=True, error_model="numpy")
def _start_totals(totals, vertex_forces, row, nx, ny):
    """Start the ring slot of ``row`` (see :func:`_family_row`) from the row's wind forces."""
    if row < ny:
        slot = totals[row % 3]
        for column in range(nx):
            slot[0, column] = vertex_forces[row * nx + column, 0]
            slot[1, column] = vertex_forces[row * nx + column, 1]
            slot[2, column] = vertex_forces[row * nx + column, 2]


@numba.njit(cache=True, error_model="numpy")
def _springs_rows(row_start, row_end, nx, ny, columns, next_columns, x, v, previous, acceleration, h, integrate,
                  write_rows, contacts, touched, inv_mass, gravity, linear_damping, rest, stiffness, damping,
                  totals, vertex_forces):
    """Accelerations ``acceleration`` (N, 3) of the particles in rows ``row_start:row_end``; with
    ``integrate`` also their symplectic Euler step of ``h`` s.

    Rows in order, the six families of each row in order: a particle's total is complete once its
    own row is done (the springs ending at it start at most FAMILY_ROWS rows before), and it is
    stepped right away, so the totals need only a ring of three rows, ``totals`` (4, 3, nx), that
    stays in the L1 cache.  The springs reaching in from the FAMILY_ROWS rows before are computed
    here again, so no two parallel parts write one place.  Every total starts from the wind force
    ``vertex_forces`` (N, 3) (:func:`gather_wind`; zero without air), then adds the springs in one
    fixed order, whatever the parts, so the result does not depend on the thread count.  The step
    reads ``columns`` (another part reads them too) and writes the new state into
    ``next_columns``, and with ``write_rows`` also into ``x``, ``v`` (N, 3); ``acceleration`` is
    written only with ``write_rows``.  With ``contacts`` it keeps the old positions in
    ``previous`` and clears ``touched``.  It is the arithmetic of ``physim.integrators``'
    symplectic Euler kernel, component by component.
    """
    first = max(row_start - FAMILY_ROWS, 0)
    _start_totals(totals, vertex_forces, first, nx, ny)
    _start_totals(totals, vertex_forces, first + 1, nx, ny)
    for row in range(first, row_end):
        _start_totals(totals, vertex_forces, row + 2, nx, ny)  # the slot of row - 1, stepped already
        # one call per family, so each inlined copy has constant offsets (1.15x faster than a loop)
        _family_row(columns, totals, 0, row, nx, ny, rest, stiffness, damping)
        _family_row(columns, totals, 1, row, nx, ny, rest, stiffness, damping)
        _family_row(columns, totals, 2, row, nx, ny, rest, stiffness, damping)
        _family_row(columns, totals, 3, row, nx, ny, rest, stiffness, damping)
        _family_row(columns, totals, 4, row, nx, ny, rest, stiffness, damping)
        _family_row(columns, totals, 5, row, nx, ny, rest, stiffness, damping)
        if row < row_start:
            continue
        total = totals[row % 3]
        for column in range(nx):
            i = row * nx + column
            w = inv_mass[i]
            u0, u1, u2 = columns[3, i], columns[4, i], columns[5, i]
            if w != 0.0:
                a0 = gravity[0] + w * total[0, column] - linear_damping * u0
                a1 = gravity[1] + w * total[1, column] - linear_damping * u1
                a2 = gravity[2] + w * total[2, column] - linear_damping * u2
            else:
                a0, a1, a2 = 0.0, 0.0, 0.0
            if write_rows:
                acceleration[i, 0] = a0
                acceleration[i, 1] = a1
                acceleration[i, 2] = a2
            if integrate:
                if contacts:
                    previous[i, 0] = columns[0, i]
                    previous[i, 1] = columns[1, i]
                    previous[i, 2] = columns[2, i]
                    touched[i] = 0
                u0 += h * a0
                u1 += h * a1
                u2 += h * a2
                p0, p1, p2 = columns[0, i] + h * u0, columns[1, i] + h * u1, columns[2, i] + h * u2
                next_columns[0, i] = p0
                next_columns[1, i] = p1
                next_columns[2, i] = p2
                next_columns[3, i] = u0
                next_columns[4, i] = u1
                next_columns[5, i] = u2
                if write_rows:
                    x[i, 0] = p0
                    x[i, 1] = p1
                    x[i, 2] = p2
                    v[i, 0] = u0
                    v[i, 1] = u1
                    v[i, 2] = u2


@numba.njit(cache=True, error_model="numpy", parallel=True)
def _spring_pass(nx, ny, columns, next_columns, x, v, previous, acceleration, h, integrate, write_rows, contacts,
                 touched, inv_mass, gravity, linear_damping, rest, stiffness, damping, totals, vertex_forces,
                 chunks):
    """:func:`_springs_rows` over all rows, in ``chunks`` parallel parts of whole rows: one parallel loop."""
    if chunks > 1:
        for chunk in prange(chunks):
            row_start, row_end = _chunk(0, ny, chunk, chunks)
            _springs_rows(row_start, row_end, nx, ny, columns, next_columns, x, v, previous, acceleration, h,
                          integrate, write_rows, contacts, touched, inv_mass, gravity, linear_damping, rest,
                          stiffness, damping, totals[chunk], vertex_forces)
    else:
        _springs_rows(0, ny, nx, ny, columns, next_columns, x, v, previous, acceleration, h, integrate, write_rows,
                      contacts, touched, inv_mass, gravity, linear_damping, rest, stiffness, damping, totals[0],
                      vertex_forces)


@numba.njit(cache=True, error_model="numpy")
def spring_accelerations(x, v, t, out, nx, ny, rest, stiffness, damping, inv_mass, gravity, linear_damping,
                         triangles, vertex_triangle_start, vertex_triangles, wind, air, gust_ratios, gust_weights,
                         gust_phases, columns, totals, triangle_forces, vertex_forces, touched, chunks):
    """Accelerations ``out`` (N, 3) in m/s^2 of the spring cloth: springs, wind, gravity, linear drag.

    The ``accel(x, v, t, out, *args)`` of :mod:`physim.integrators`: :func:`_spring_pass` without
    the step (``vertex_forces`` must be zero when the air density is).
    """
    if air[0] > 0.0:
        wind_forces(x, v, t, wind, air, gust_ratios, gust_weights, gust_phases, triangles, vertex_triangle_start,
                    vertex_triangles, triangle_forces, vertex_forces, chunks)
    _to_columns(x, v, columns)
    _spring_pass(nx, ny, columns, columns, x, v, x, out, 0.0, False, True, False, touched, inv_mass, gravity,
                 linear_damping, rest, stiffness, damping, totals, vertex_forces, chunks)


@numba.njit(cache=True, error_model="numpy")
def _start_substep(x, previous, touched):
    for i in range(x.shape[0]):
        for axis in range(3):
            previous[i, axis] = x[i, axis]
        touched[i] = 0


@numba.njit(cache=True, error_model="numpy")
def _contact_velocities(x, v, previous, touched, inverse_h):
    """Velocity of every particle a correction moved, from its substep displacement; how many."""
    moved = 0
    for i in range(x.shape[0]):
        if touched[i]:
            moved += 1
            for axis in range(3):
                v[i, axis] = (x[i, axis] - previous[i, axis]) * inverse_h
    return moved


@numba.njit(cache=True, error_model="numpy")
def _substep_contacts(x, v, previous, inv_mass, h, count, self_collision, neighbours, counts, thickness,
                      self_friction, margin, friction, ground, ground_height, spheres, capsules, boxes,
                      corrections, touched, chunks):
    """The contact passes after one springs-model integrator step: self-collision, then the colliders.

    A particle a correction moved gets the velocity of its corrected displacement, and the
    integrator's history restarts (``count[0] = 0``) so that multistep methods stay consistent.
    (Inlined: as a called function it made the fused frame 1.6x slower.)
    """
    if self_collision:
        separate(x, previous, inv_mass, neighbours, counts, thickness, self_friction, corrections, touched, chunks)
    collide(x, previous, inv_mass, margin, friction, ground, ground_height, spheres, capsules, boxes, touched,
            chunks)
    if _contact_velocities(x, v, previous, touched, 1.0 / h) > 0:
        count[0] = 0


def _springs_frame(step, accel, args, x, v, t0, c, substeps, work, count, chunks, inv_mass,
                   self_collision, neighbours, counts, thickness, self_friction,
                   margin, friction, ground, ground_height, spheres, capsules, boxes,
                   previous, corrections, touched):
    """``substeps`` integrator steps, each followed by the contact passes (:func:`_substep_contacts`)."""
    h = c[0]
    for n in range(substeps):
        _start_substep(x, previous, touched)
        step(accel, args, x, v, t0 + n * h, c, work, count)
        _substep_contacts(x, v, previous, inv_mass, h, count, self_collision, neighbours, counts, thickness,
                          self_friction, margin, friction, ground, ground_height, spheres, capsules, boxes,
                          corrections, touched, chunks)


# Not cached: it takes the integrator kernel as an argument (see physim.integrators).
springs_frame = numba.njit(error_model="numpy")(_springs_frame)


@numba.njit(cache=True, error_model="numpy")
def symplectic_springs_frame(x, v, t0, c, substeps, work, count, chunks, nx, ny, inv_mass, gravity,
                             linear_damping, rest, stiffness, damping, triangles, vertex_triangle_start,
                             vertex_triangles, wind, air, gust_ratios, gust_weights, gust_phases, states, totals,
                             triangle_forces, vertex_forces, self_collision, neighbours, counts, thickness,
                             self_friction, margin, friction, ground, ground_height, spheres, capsules, boxes,
                             previous, corrections, touched):
    """``substeps`` symplectic Euler steps of the spring cloth, one parallel loop per step.

    The same arithmetic, in the same order, as :func:`springs_frame` with the
    ``symplectic_euler`` kernel of :mod:`physim.integrators` and :func:`spring_accelerations`, so
    the state (``x``, ``v``, ``work[0]`` = the last accelerations, ``count``) comes out bit for
    bit the same (tested).  But per step one loop computes the forces and steps every particle
    (the integrator interface needs a copy into columns, the forces into ``work[0]``, the step
    reading them back and the start positions copied for the contacts).  The state lives in the
    two (6, N) ``states``, which swap roles every step (a part still reads the old state of its
    neighbour rows); only the contacts, which correct ``x`` and ``v``, need a copy back into
    columns.  The contact passes (and, with wind, the triangle forces) run only when there is
    something to compute.
    """
    h = c[0]
    aero = air[0] > 0.0
    contacts = self_collision or ground or spheres.shape[0] + capsules.shape[0] + boxes.shape[0] > 0
    acceleration = work[0]
    now, later = states[0], states[1]
    _to_columns(x, v, now)
    for step in range(substeps):
        if aero:
            wind_forces(x, v, t0 + step * h, wind, air, gust_ratios, gust_weights, gust_phases, triangles,
                        vertex_triangle_start, vertex_triangles, triangle_forces, vertex_forces, chunks)
        # x, v and the accelerations as rows only when read: by the contacts, the wind or the caller
        write_rows = contacts or aero or step == substeps - 1
        _spring_pass(nx, ny, now, later, x, v, previous, acceleration, h, True, write_rows, contacts, touched,
                     inv_mass, gravity, linear_damping, rest, stiffness, damping, totals, vertex_forces,
                     chunks)
        count[0] += 1
        if contacts:
            _substep_contacts(x, v, previous, inv_mass, h, count, self_collision, neighbours, counts, thickness,
                              self_friction, margin, friction, ground, ground_height, spheres, capsules, boxes,
                              corrections, touched, chunks)
            _to_columns(x, v, later)
        now, later = later, now


# ----------------------------------------------------------------------------------------------
# Diagnostics and drawing
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, error_model="numpy")
def vertex_normals(x, triangles, vertex_triangle_start, vertex_triangles, out):
    """Unit normals ``out`` (N, 3) per vertex: the area-weighted mean of its triangles' normals."""
    for i in range(x.shape[0]):
        sx, sy, sz = 0.0, 0.0, 0.0
        for e in range(vertex_triangle_start[i], vertex_triangle_start[i + 1]):
            t = vertex_triangles[e]
            a, b, c = triangles[t, 0], triangles[t, 1], triangles[t, 2]
            e1x, e1y, e1z = x[b, 0] - x[a, 0], x[b, 1] - x[a, 1], x[b, 2] - x[a, 2]
            e2x, e2y, e2z = x[c, 0] - x[a, 0], x[c, 1] - x[a, 1], x[c, 2] - x[a, 2]
            sx += e1y * e2z - e1z * e2y  # the cross product's length is twice the area
            sy += e1z * e2x - e1x * e2z
            sz += e1x * e2y - e1y * e2x
        norm = math.sqrt(sx * sx + sy * sy + sz * sz)
        if norm > 0.0:
            out[i, 0], out[i, 1], out[i, 2] = sx / norm, sy / norm, sz / norm
        else:
            out[i, 0], out[i, 1], out[i, 2] = 0.0, 0.0, 1.0


@numba.njit(cache=True, error_model="numpy")
def _max_speed(v):
    fastest = 0.0
    for i in range(v.shape[0]):
        fastest = max(fastest, v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
    return math.sqrt(fastest)


@numba.njit(cache=True, error_model="numpy")
def _has_overstretched_edge(x, nx, ny, factor, spacing):
    """Whether an edge of the grid (row or column neighbours, rest length ``spacing`` m) is longer
    than ``factor`` times its rest length (squared lengths: no root).

    It runs after every step, so it is one branch-free pass per row the compiler vectorises
    (2.4x faster than a search over every constraint for the first one)."""
    flat = x.reshape(x.size)
    limit = factor * spacing
    limit2 = limit * limit
    over = False
    for r in range(ny):
        row = 3 * r * nx
        for k in range(row, row + 3 * (nx - 1), 3):  # along the row: k = 3 i, i and i + 1
            dx, dy, dz = flat[k] - flat[k + 3], flat[k + 1] - flat[k + 4], flat[k + 2] - flat[k + 5]
            over |= dx * dx + dy * dy + dz * dz > limit2
        if r + 1 < ny:
            step = 3 * nx
            for k in range(row, row + 3 * nx, 3):  # down the column: i and i + nx
                dx = flat[k] - flat[k + step]
                dy = flat[k + 1] - flat[k + 1 + step]
                dz = flat[k + 2] - flat[k + 2 + step]
                over |= dx * dx + dy * dy + dz * dz > limit2
    return over


@numba.njit(cache=True, error_model="numpy")
def _elastic_energy(x, pairs, rest_lengths, stiffness):
    energy = 0.0
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        dx, dy, dz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
        stretch = math.sqrt(dx * dx + dy * dy + dz * dz) - rest_lengths[k]
        energy += 0.5 * stiffness[k] * stretch * stretch
    return energy


# ----------------------------------------------------------------------------------------------
# Model, state, builder, step
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ClothModel:
    """What no step changes (plus scratch buffers every step overwrites before reading).

    Attributes
    ----------
    nx, ny : int
        Particles per row and per column.
    mass, inv_mass : ndarray (N,)
        Particle masses (kg) and inverse masses (1/kg, 0 pinned).
    rest_positions : ndarray (N, 3)
        Initial positions (m).
    pairs, rest_lengths, compliance : arrays
        Distance constraints (:class:`physim.constraints.DistanceConstraints`).  xpbd: the shear
        and bend constraints in the groups of :func:`_band_groups`, then the stretch constraints
        (solved as ``chains``); springs: all of them sorted by particle.
    group_starts : ndarray (G+1,) int64
        xpbd: shear and bend group g is ``pairs[group_starts[g]:group_starts[g+1]]``: first the
        bands of rows, then the seams between them (springs: one group).
    band_rows : ndarray (bands+1,) int64
        The first row of each band (:func:`_band_groups`).
    chains : physim.constraints.Chains
        xpbd: the stretch constraints as the rows of the grid (one batch) and its columns (the
        other), each chain solved at once; springs: none.
    chain_scratch : ndarray (P, 5)
        Work buffer of the chain solve.
    kinds : ndarray (M,) int8
        0 stretch, 1 shear, 2 bend.
    anchors, anchor_lengths : ndarray (N,)
        Tether of each particle to its nearest pin and its length (m), xpbd only
        (:func:`physim.constraints.tethers`; -1 without a pin).
    stiffness, damping : ndarray (3,)
        Spring constants (N/m) and dashpots (N s/m) of the springs model, per kind.
    family_rest : ndarray (6,)
        Rest length (m) of the springs of each :data:`SPRING_FAMILIES` family (springs model).
    triangles : ndarray (T, 3) int64
    vertex_triangle_start, vertex_triangles : arrays
        Triangles of each vertex, compressed rows.
    gravity : ndarray (3,)
        m/s^2.
    air : ndarray (5,)
        Air density (kg/m^3), drag and lift coefficients, gust strength (relative), gust frequency (Hz).
    gust_ratios, gust_weights : ndarray (3,)
    gust_phases : ndarray (2, 3)
        Frequency ratios, weights and random phases (from ``seed``) of the gust signal.
    spheres, capsules, boxes : ndarrays (S, 4), (K, 7), (B, 6)
        Static shapes: spheres as (centre, radius), capsules as (a, b, radius) with the pole first
        when there is one, boxes as (min, max), m.
    ground : bool
    ground_height, friction, margin : float
        Ground plane height (m), Coulomb friction coefficient, particle contact radius (m).
    self_collision : bool
    thickness, self_friction : float
        Least distance between particles (m) and friction between layers (0..1).
    model, integrator : str
    substeps : int
    linear_damping : float
        1/s.
    parallel : bool
        Run the kernels' loops in parallel (N >= ``PARALLEL_THRESHOLD``).
    neighbour_lists : NeighbourLists
        Self-collision neighbours (searched every step, or every NEIGHBOUR_REFRESH xpbd substeps).
    shares, shares_substep : ndarray (M, 2), (1,)
        xpbd: the constraints' correction shares (:func:`physim.constraints.weights`) for the
        substep ``shares_substep[0]`` (s), recomputed when a step uses another substep.
    previous, triangle_forces, vertex_forces, corrections, normals, touched
        Scratch buffers.
    step_coefficients : ndarray (5,)
        Scratch: the springs model's integrator coefficients of the substep
        (:func:`physim.integrators.fill_coefficients`).
    spring_states, force_rows : ndarrays (2, 6, N), (threads, 4, 3, nx)
        The springs model's scratch: the state as columns, and each parallel part's ring of
        three rows of force totals plus a row of spring forces (see :func:`_family_row`).
    counters : ndarray int64
        xpbd: the work-sharing counters of :func:`xpbd_frame` for up to NUMBA_NUM_THREADS workers.
    workers : physim.workshare.WorkerCount
        xpbd: runs :func:`xpbd_frame` on one worker or on all threads, whichever is faster here.
    """

    nx: int
    ny: int
    mass: np.ndarray
    inv_mass: np.ndarray
    rest_positions: np.ndarray
    pairs: np.ndarray
    rest_lengths: np.ndarray
    compliance: np.ndarray
    group_starts: np.ndarray
    band_rows: np.ndarray
    chains: constraints.Chains
    chain_scratch: np.ndarray
    kinds: np.ndarray
    anchors: np.ndarray
    anchor_lengths: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    family_rest: np.ndarray
    triangles: np.ndarray
    vertex_triangle_start: np.ndarray
    vertex_triangles: np.ndarray
    gravity: np.ndarray
    air: np.ndarray
    gust_ratios: np.ndarray
    gust_weights: np.ndarray
    gust_phases: np.ndarray
    spheres: np.ndarray
    capsules: np.ndarray
    boxes: np.ndarray
    ground: bool
    ground_height: float
    friction: float
    margin: float
    self_collision: bool
    thickness: float
    self_friction: float
    model: str
    integrator: str
    substeps: int
    linear_damping: float
    parallel: bool
    previous: np.ndarray
    triangle_forces: np.ndarray
    vertex_forces: np.ndarray
    shares: np.ndarray
    shares_substep: np.ndarray
    corrections: np.ndarray
    spring_states: np.ndarray
    force_rows: np.ndarray
    counters: np.ndarray
    workers: workshare.WorkerCount
    normals: np.ndarray
    neighbour_lists: NeighbourLists
    touched: np.ndarray
    step_coefficients: np.ndarray

    @property
    def n_particles(self) -> int:
        return self.inv_mass.shape[0]


@dataclass
class ClothState:
    """What a step changes.

    Attributes
    ----------
    positions, velocities : ndarray (N, 3)
        m and m/s.
    wind : ndarray (3,)
        Mean wind velocity (m/s); may be changed between steps.
    clock : ndarray (1,)
        Gust time (s).
    work : ndarray (K, N, 3)
        Integrator workspace of the springs model (K = 0 for xpbd).
    count : ndarray (1,) int64
        Steps taken with ``work``.
    """

    positions: np.ndarray
    velocities: np.ndarray
    wind: np.ndarray
    clock: np.ndarray
    work: np.ndarray
    count: np.ndarray


def _band_groups(coloured: constraints.DistanceConstraints, nx: int,
                 ny: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Order the coloured shear and bend constraints by groups the xpbd frame solves in parallel.

    The rows split into ``bands`` bands (2 per 32 rows, at least 2 from 4 rows on: a number that
    depends on the grid only, so the bits do not depend on the thread count).  A constraint
    between two rows of one band belongs to the band; one that crosses from a band into the next
    (shear and bend reach one and two rows) to the seam between them.  Bands share no particle,
    nor do seams (the bands are thicker than four rows), so the bands run at once, each one
    serial Gauss-Seidel pass colour by colour followed by its rows' chains, then the seams: two
    phases of the frame instead of one per colour and one for the rows, and each worker works in
    its own rows.

    Returns the order (into ``coloured``'s constraints), the group starts (2 bands - 1 groups)
    and each band's first row (bands + 1,).
    """
    bands = 1 if ny < 4 else 2 * max(1, ny // 32)
    colour = np.repeat(np.arange(coloured.n_colours), np.diff(coloured.colour_starts))
    band = (coloured.pairs // nx) * bands // ny
    low, high = band.min(axis=1), band.max(axis=1)
    group = np.where(low == high, low, bands + low)
    grouping = np.lexsort((coloured.pairs.min(axis=1), colour, group))
    group_starts = np.zeros(2 * bands, dtype=np.int64)
    np.cumsum(np.bincount(group, minlength=2 * bands - 1), out=group_starts[1:])
    band_rows = np.searchsorted(np.arange(ny) * bands // ny, np.arange(bands + 1)).astype(np.int64)
    return grouping, group_starts, band_rows


def build_cloth(params: dict[str, Any]) -> tuple[ClothModel, ClothState]:
    """The model and initial state for validated :class:`Cloth` parameters (see there)."""
    p = params
    nx, ny, spacing = p["nx"], p["ny"], p["spacing"]
    n = nx * ny
    rows, columns = np.divmod(np.arange(n), nx)
    positions = np.zeros((n, 3))
    if p["layout"] == "flag":
        positions[:, 0] = p["pole_radius"] + 0.5 * p["thickness"] + columns * spacing
        positions[:, 1] = p["pole_height"] - rows * spacing
    else:
        positions[:, 0] = (columns - 0.5 * (nx - 1)) * spacing
        positions[:, 1] = p["sheet_height"]
        positions[:, 2] = (rows - 0.5 * (ny - 1)) * spacing
    mass = np.full(n, p["areal_density"] * spacing * spacing)
    inv_mass = 1.0 / mass
    if p["pinned"] == "pole":
        inv_mass[columns == 0] = 0.0
    elif p["pinned"] == "corners":
        inv_mass[(rows == 0) & ((columns == 0) | (columns == nx - 1))] = 0.0

    pairs, kinds, triangles = grid_topology(nx, ny)
    rest = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    alpha = np.asarray(p["compliance"])[kinds]
    stretch = kinds == KINDS.index("stretch")
    if p["model"] == "xpbd":
        # the stretch constraints run as row and column chains, each solved at once (solve_chains);
        # they follow the coloured shear and bend constraints in ``pairs``, outside every colour
        index = np.arange(n).reshape(ny, nx)
        rows_and_columns = [list(index)] + ([list(index.T)] if ny >= 2 else [])
        chains = constraints.chains(rows_and_columns, positions,
                                    [[p["compliance"][0]] * len(batch) for batch in rows_and_columns])
        coloured = constraints.build(pairs[~stretch], rest[~stretch], alpha[~stretch], n)
        grouping, group_starts, band_rows = _band_groups(coloured, nx, ny)
        order = np.concatenate([np.flatnonzero(~stretch)[coloured.order[grouping]], np.flatnonzero(stretch)])
    else:
        chains = constraints.chains([], positions)
        order = constraints.build(pairs, rest, alpha, n).order
        group_starts = np.array([0, pairs.shape[0]], dtype=np.int64)
        band_rows = np.array([0, ny], dtype=np.int64)
    springs = p["model"] == "springs"
    kinds = kinds[order].astype(np.int8)
    triangle_start, vertex_triangles = _vertex_triangles(triangles, n)
    anchors, anchor_lengths = constraints.tethers(positions, inv_mass)
    rng = np.random.default_rng(p["seed"])

    shapes = {"sphere": [], "capsule": [], "box": []}
    for collider in p["colliders"]:
        kind = collider["type"]
        if kind == "sphere":
            shapes[kind].append([*collider["center"], collider["radius"]])
        elif kind == "capsule":
            shapes[kind].append([*collider["p0"], *collider["p1"], collider["radius"]])
        else:
            shapes[kind].append([*collider["min"], *collider["max"]])
    if p["pinned"] == "pole":
        shapes["capsule"].insert(0, [0.0, 0.0, 0.0, 0.0, p["pole_height"], 0.0, p["pole_radius"]])

    model_name = p["model"]
    integrator = integrators.get(p["integrator"])
    m = pairs.shape[0]
    model = ClothModel(
        nx=nx, ny=ny, mass=mass, inv_mass=inv_mass, rest_positions=positions.copy(),
        pairs=np.ascontiguousarray(pairs[order]), rest_lengths=rest[order], compliance=alpha[order],
        group_starts=group_starts, band_rows=band_rows, chains=chains, chain_scratch=chains.scratch(), kinds=kinds,
        anchors=anchors, anchor_lengths=anchor_lengths,
        stiffness=np.asarray(p["stiffness"], dtype=np.float64), damping=np.asarray(p["damping"], dtype=np.float64),
        family_rest=family_rest_lengths(spacing),
        triangles=triangles, vertex_triangle_start=triangle_start, vertex_triangles=vertex_triangles,
        gravity=np.asarray(p["gravity"], dtype=np.float64),
        air=np.array([p["air_density"], p["drag_coefficient"], p["lift_coefficient"], p["gust_strength"],
                      p["gust_frequency"]]),
        gust_ratios=_GUST_RATIOS.copy(), gust_weights=_GUST_WEIGHTS.copy(),
        gust_phases=rng.uniform(0.0, 2.0 * np.pi, size=(2, _GUST_RATIOS.shape[0])),
        spheres=np.array(shapes["sphere"], dtype=np.float64).reshape(-1, 4),
        capsules=np.array(shapes["capsule"], dtype=np.float64).reshape(-1, 7),
        boxes=np.array(shapes["box"], dtype=np.float64).reshape(-1, 6),
        ground=p["ground"], ground_height=0.0, friction=p["friction"], margin=0.5 * p["thickness"],
        self_collision=p["self_collision"], thickness=p["thickness"], self_friction=p["self_friction"],
        model=model_name, integrator=integrator.name, substeps=p["substeps"],
        linear_damping=p["linear_damping"], parallel=n >= PARALLEL_THRESHOLD,
        previous=np.zeros((n, 3)), triangle_forces=np.zeros((triangles.shape[0], 3)), vertex_forces=np.zeros((n, 3)),
        shares=np.zeros((m, 2)), shares_substep=np.zeros(1), corrections=np.zeros((n, 3)),
        spring_states=np.zeros((2, 6, n) if springs else (2, 6, 0)),
        force_rows=np.zeros((numba.config.NUMBA_NUM_THREADS, 4, 3, nx)),
        counters=np.zeros(frame_phases(p["substeps"], chains.batch_starts.shape[0] - 1,
                                       p["self_collision"]) * (numba.config.NUMBA_NUM_THREADS + 1)
                          if p["model"] == "xpbd" else 0, dtype=np.int64),
        workers=workshare.WorkerCount(),
        normals=np.zeros((n, 3)),
        neighbour_lists=NeighbourLists(n, p["thickness"]),
        touched=np.zeros(n, dtype=np.uint8),
        step_coefficients=np.zeros(5),
    )
    velocities = np.zeros((n, 3))
    if model_name == "springs":
        work, count = integrator.workspace(positions)
    else:
        work, count = np.zeros((0, n, 3)), np.zeros(1, dtype=np.int64)
    state = ClothState(positions=positions, velocities=velocities, wind=np.asarray(p["wind"], dtype=np.float64),
                       clock=np.zeros(1), work=work, count=count)
    return model, state


def _search_radius(model: ClothModel, state: ClothState, span: float, speed_cap: float) -> float:
    """Self-collision search radius (m) for the next ``span`` s: the thickness plus the distance two
    particles can close, from 1.5 x the largest speed plus g span, at most ``speed_cap`` (m/s)."""
    speed_bound = min(1.5 * _max_speed(state.velocities) + float(np.linalg.norm(model.gravity)) * span, speed_cap)
    return model.thickness + 2.0 * speed_bound * span


def step(model: ClothModel, state: ClothState, dt: float) -> None:
    """Advance ``state`` by ``dt`` seconds in ``model.substeps`` substeps (in place)."""
    chunks = numba.get_num_threads() if model.parallel else 1
    lists = model.neighbour_lists
    chains = model.chains
    h = dt / model.substeps
    if model.model == "xpbd":
        if model.shares_substep[0] != h:
            constraints.weights(model.inv_mass, model.pairs, model.compliance, 1.0 / (h * h), model.shares)
            model.shares_substep[0] = h
        # with self-collision the speed limit bounds how far particles close per substep, so the
        # neighbours are searched every NEIGHBOUR_REFRESH substeps within a few thicknesses
        speed_limit = SPEED_LIMIT_FRACTION * model.thickness / h if model.self_collision else 0.0
        block = NEIGHBOUR_REFRESH if model.self_collision else model.substeps
        parts = model.workers.parts(numba.get_num_threads())
        start = time.perf_counter()
        for first in range(0, model.substeps, block):
            substeps = min(block, model.substeps - first)
            if model.self_collision:
                lists.find(state.positions, _search_radius(model, state, substeps * h, speed_limit), chunks)
            xpbd_frame(state.positions, state.velocities, state.wind, state.clock, h, substeps,
                       math.exp(-model.linear_damping * h), speed_limit, parts, model.counters,
                       model.inv_mass, model.gravity, model.pairs, model.rest_lengths, model.shares,
                       model.group_starts, model.band_rows, chains.particles, chains.starts, chains.rest_lengths,
                       chains.compliance, chains.batch_starts, model.chain_scratch, model.anchors,
                       model.anchor_lengths, model.triangles,
                       model.vertex_triangle_start, model.vertex_triangles,
                       model.air, model.gust_ratios, model.gust_weights, model.gust_phases,
                       model.self_collision, lists.neighbours, lists.counts, model.thickness,
                       model.self_friction, model.margin, model.friction, model.ground, model.ground_height,
                       model.spheres, model.capsules, model.boxes,
                       model.previous, model.triangle_forces, model.vertex_forces, model.corrections,
                       model.touched)
        model.workers.record(time.perf_counter() - start)
        return
    if model.self_collision:
        lists.find(state.positions, _search_radius(model, state, dt, math.inf), chunks)
    if model.integrator == "symplectic_euler":
        integrators.fill_coefficients(model.step_coefficients, h)
        symplectic_springs_frame(state.positions, state.velocities, state.clock[0],
                                 model.step_coefficients, model.substeps, state.work,
                                 state.count, chunks, model.nx, model.ny, model.inv_mass, model.gravity,
                                 model.linear_damping, model.family_rest, model.stiffness, model.damping,
                                 model.triangles, model.vertex_triangle_start, model.vertex_triangles, state.wind,
                                 model.air, model.gust_ratios, model.gust_weights, model.gust_phases,
                                 model.spring_states, model.force_rows, model.triangle_forces,
                                 model.vertex_forces, model.self_collision, lists.neighbours, lists.counts,
                                 model.thickness, model.self_friction, model.margin, model.friction, model.ground,
                                 model.ground_height, model.spheres, model.capsules, model.boxes, model.previous,
                                 model.corrections, model.touched)
    else:
        generic_springs_frame(model, state, h, chunks)
    state.clock[0] += dt


def spring_arguments(model: ClothModel, state: ClothState, chunks: int) -> tuple:
    """The ``args`` of :func:`spring_accelerations` for this cloth (the springs model)."""
    return (model.nx, model.ny, model.family_rest, model.stiffness, model.damping, model.inv_mass, model.gravity,
            model.linear_damping, model.triangles, model.vertex_triangle_start, model.vertex_triangles, state.wind,
            model.air, model.gust_ratios, model.gust_weights, model.gust_phases, model.spring_states[0],
            model.force_rows, model.triangle_forces, model.vertex_forces, model.touched,
            chunks)


def generic_springs_frame(model: ClothModel, state: ClothState, h: float, chunks: int) -> None:
    """``model.substeps`` steps of ``h`` s of the springs model through the integrator interface.

    Every method of :mod:`physim.integrators` goes this way (``accel`` = :func:`spring_accelerations`);
    :func:`step` sends symplectic Euler to its fused kernel instead, which gives the same bits.
    Does not advance the gust clock.
    """
    integrator = integrators.METHODS[model.integrator]
    integrators.fill_coefficients(model.step_coefficients, h)
    springs_frame(integrator.kernel(model.n_particles), spring_accelerations, spring_arguments(model, state, chunks),
                  state.positions, state.velocities, state.clock[0], model.step_coefficients,
                  model.substeps, state.work, state.count, chunks, model.inv_mass,
                  model.self_collision, model.neighbour_lists.neighbours, model.neighbour_lists.counts, model.thickness,
                  model.self_friction, model.margin, model.friction, model.ground, model.ground_height,
                  model.spheres, model.capsules, model.boxes, model.previous, model.corrections,
                  model.touched)


# ----------------------------------------------------------------------------------------------
# Parameters
# ----------------------------------------------------------------------------------------------

#: Smallest positive compliance (m/N) accepted; below it the stored elastic energy 1/2 C^2 / alpha
#: overflows for rounding-sized C.  0 stays allowed (an inextensible constraint).
MIN_COMPLIANCE = 1e-12


def _compliance(value: object) -> list[float]:
    """Compliances [stretch, shear, bend] in m/N: each 0 or at least MIN_COMPLIANCE."""
    compliance = _per_kind("compliance", value)
    for kind, alpha in zip(KINDS, compliance):
        if 0.0 < alpha < MIN_COMPLIANCE:
            raise ConfigError(f"compliance ({kind}) must be 0 (inextensible) or >= {MIN_COMPLIANCE:g} m/N "
                              f"(got {alpha:g})")
    return compliance


def _per_kind(name: str, value: object, *, low: float = 0.0) -> list[float]:
    """A number or [stretch, shear, bend] as a list of three floats >= low."""
    if isinstance(value, (list, tuple, np.ndarray)):
        if len(value) != 3:
            raise ConfigError(f"{name} must be one number or [stretch, shear, bend] (got {_validate.describe(value)})")
        return [_validate.number(f"{name}[{kind}]", item, low=low) for kind, item in zip(KINDS, value)]
    number = _validate.number(name, value, low=low)
    return [number, number, number]


def _point(name: str, value: object, max_norm: float = _validate.MAX_COORDINATE) -> list[float]:
    return [float(c) for c in _validate.vector(name, value, max_norm=max_norm)]


def _colliders(value: object) -> list[dict]:
    if isinstance(value, dict) or not isinstance(value, (list, tuple)):
        raise ConfigError(f"colliders must be a list of dicts (got {type(value).__name__})")
    cleaned = []
    for k, collider in enumerate(value):
        name = f"colliders[{k}]"
        if not isinstance(collider, dict):
            raise ConfigError(f"{name} must be a dict with a 'type' (got {_validate.describe(collider)})")
        kind = _validate.choice(f"{name}['type']", collider.get("type"), ("sphere", "capsule", "box"))
        keys = {"sphere": ("center", "radius"), "capsule": ("p0", "p1", "radius"), "box": ("min", "max")}[kind]
        unknown = set(collider) - set(keys) - {"type"}
        missing = set(keys) - set(collider)
        if unknown or missing:
            raise ConfigError(f"{name}: a {kind} takes exactly {', '.join(keys)} (missing {sorted(missing)}, "
                              f"unknown {sorted(unknown)})")
        item: dict[str, Any] = {"type": kind}
        for key in keys:
            if key == "radius":
                item[key] = _validate.number(f"{name}['radius']", collider[key], low=_validate.MIN_LENGTH,
                                             high=_validate.MAX_COORDINATE)
            else:
                item[key] = _point(f"{name}[{key!r}]", collider[key])
        if kind == "box" and any(lo >= hi for lo, hi in zip(item["min"], item["max"])):
            raise ConfigError(f"{name}: box min must be below max on every axis (got {item['min']}, {item['max']})")
        cleaned.append(item)
    return cleaned


class Cloth(Scene):
    """A cloth grid pinned to a pole, blown by gusty wind, with ground, colliders and self-collision.

    Parameters (SI units)
    ---------------------
    nx, ny : int
        Particles per row (along the flag, +x) and per column (down the pole); 1..1024, nx >= 2.
    spacing : float
        Rest distance of neighbouring particles (m, 1e-4 to 100).
    areal_density : float
        kg/m^2 (1e-6 to 1e3); each particle weighs ``areal_density * spacing^2``.
    model : {"xpbd", "springs"}
        XPBD distance constraints (default) or damped springs integrated by ``integrator``.
    integrator : str
        A method of :data:`physim.integrators.METHODS` (springs model only).
    substeps : int or None
        Substeps per :meth:`step`; default 8 (xpbd) or 40 (springs).
    compliance : float or [stretch, shear, bend]
        XPBD compliance (m/N), >= 0; 0 is inextensible.  Default [0, 1e-4, 1e-2].
    stiffness, damping : float or [stretch, shear, bend]
        Spring constant (N/m) and dashpot (N s/m) of the springs model.
    linear_damping : float
        Velocity decay rate (1/s) of every particle (air drag on a rope without triangles).
    wind : (3,) m/s
        Mean wind, of norm <= 1e3; ``scene.wind`` changes it between steps.
    gust_strength : float
        Relative gust amplitude (0 steady .. 2).
    gust_frequency : float
        Base gust frequency (Hz).
    air_density, drag_coefficient, lift_coefficient : float
        kg/m^3 and the dimensionless coefficients of the per-triangle aerodynamic force; air
        density 0 switches the wind off entirely.
    layout : {"flag", "sheet"}
        Vertical flag at the pole or horizontal sheet at ``sheet_height`` over the origin.
    pinned : {"pole", "corners", None}
        Pin the column at the pole (the pole exists only then), the first row's two corners, or nothing.
    pole_radius, pole_height : float
        The pole capsule from (0, 0, 0) to (0, pole_height, 0) (m).
    sheet_height : float
        Height of the sheet layout (m).
    ground : bool
        A ground plane at y = 0.
    friction : float
        Coulomb coefficient of contacts with ground, pole and colliders (0..10).
    colliders : list of dict
        ``{"type": "sphere", "center": [x, y, z], "radius": r}``,
        ``{"type": "capsule", "p0": [...], "p1": [...], "radius": r}``,
        ``{"type": "box", "min": [...], "max": [...]}`` (m).
    self_collision : bool
        Keep particles ``thickness`` apart (uniform grid broad phase).
    thickness : float or None
        Cloth thickness (m), below the spacing; default 0.8 * spacing.  Half of it is the
        contact margin against ground, pole and colliders.
    self_friction : float
        Friction between layers (0 slides .. 1 sticks).
    gravity : (3,) m/s^2
        Of norm <= 1e4.
    seed : int
        Seeds the gust phases.

    Attributes
    ----------
    positions, velocities : ndarray (N, 3)
        Views of the state (m, m/s).
    triangles : ndarray (T, 3) int64
    wind : ndarray (3,)
        Mean wind (m/s), settable; takes effect on the next step and is saved in checkpoints.
    """

    scene_name = "cloth"

    def __init__(self, nx: int = 20, ny: int = 12, spacing: float = 0.2, areal_density: float = 0.2,
                 model: str = "xpbd", integrator: str = "symplectic_euler", substeps: int | None = None,
                 compliance: Any = (0.0, 1e-4, 1e-2), stiffness: Any = 1000.0, damping: Any = 1.0,
                 linear_damping: float = 0.0, wind: Any = (4.0, 0.0, 2.5), gust_strength: float = 0.5,
                 gust_frequency: float = 0.5, air_density: float = 1.2, drag_coefficient: float = 1.0,
                 lift_coefficient: float = 0.0, layout: str = "flag", pinned: str | None = "pole",
                 pole_radius: float = 0.05, pole_height: float = 4.0, sheet_height: float = 1.0,
                 ground: bool = True, friction: float = 0.5, colliders: Any = (), self_collision: bool = True,
                 thickness: float | None = None, self_friction: float = 0.3, gravity: Any = (0.0, -9.81, 0.0),
                 seed: int = 0) -> None:
        nx = _validate.integer("nx", nx, low=2, high=1024)
        ny = _validate.integer("ny", ny, low=1, high=1024)
        spacing = _validate.number("spacing", spacing, low=_validate.MIN_LENGTH, high=100.0)
        model = _validate.choice("model", model, MODELS)
        layout = _validate.choice("layout", layout, LAYOUTS)
        if not (pinned is None or isinstance(pinned, str)) or pinned not in PINS:
            raise ConfigError(f"pinned must be 'pole', 'corners' or None (got {_validate.describe(pinned)})")
        if pinned == "pole" and layout != "flag":
            raise ConfigError("pinned='pole' needs layout='flag' (the flag hangs from the pole)")
        thickness = 0.8 * spacing if thickness is None else _validate.positive("thickness", thickness)
        if thickness >= spacing:
            raise ConfigError(f"thickness must be below the shortest rest length, the spacing {spacing:g} m "
                              f"(got {thickness:g})")
        substeps = DEFAULT_SUBSTEPS[model] if substeps is None else substeps
        ground = _validate.flag("ground", ground)
        self_collision = _validate.flag("self_collision", self_collision)
        pole_height = _validate.positive("pole_height", pole_height, high=1000.0)
        if layout == "flag" and ground and pole_height - (ny - 1) * spacing <= 0.5 * thickness:
            raise ConfigError(f"pole_height must exceed the flag's height {(ny - 1) * spacing:g} m plus half the "
                              f"thickness so the flag starts above the ground (got {pole_height:g})")
        self.params = {
            "nx": nx, "ny": ny, "spacing": spacing,
            "areal_density": _validate.number("areal_density", areal_density, low=1e-6, high=1e3),
            "model": model,
            "integrator": _validate.choice("integrator", integrator, integrators.METHODS),
            "substeps": _validate.integer("substeps", substeps, low=1, high=10_000),
            "compliance": _compliance(compliance),
            "stiffness": _per_kind("stiffness", stiffness),
            "damping": _per_kind("damping", damping),
            "linear_damping": _validate.number("linear_damping", linear_damping, low=0.0, high=1e3),
            "wind": _point("wind", wind, _validate.MAX_WIND_SPEED),
            "gust_strength": _validate.number("gust_strength", gust_strength, low=0.0, high=2.0),
            "gust_frequency": _validate.number("gust_frequency", gust_frequency, low=0.0, high=100.0),
            "air_density": _validate.number("air_density", air_density, low=0.0, high=1e4),
            "drag_coefficient": _validate.number("drag_coefficient", drag_coefficient, low=0.0, high=100.0),
            "lift_coefficient": _validate.number("lift_coefficient", lift_coefficient, low=-100.0, high=100.0),
            "layout": layout, "pinned": pinned,
            "pole_radius": _validate.positive("pole_radius", pole_radius, high=100.0),
            "pole_height": pole_height,
            "sheet_height": _validate.number("sheet_height", sheet_height, low=-1e4, high=1e4),
            "ground": bool(ground),
            "friction": _validate.number("friction", friction, low=0.0, high=10.0),
            "colliders": _colliders(colliders),
            "self_collision": bool(self_collision), "thickness": thickness,
            "self_friction": _validate.number("self_friction", self_friction, low=0.0, high=1.0),
            "gravity": _point("gravity", gravity, _validate.MAX_ACCELERATION),
            "seed": _validate.integer("seed", seed, low=0),
        }
        self.model, self._initial = build_cloth(self.params)
        self._start()

    # --- Scene interface ---------------------------------------------------------------------
    def _initial_state(self) -> ClothState:
        initial = self._initial
        return ClothState(**{name: array.copy() for name, array in vars(initial).items()})

    def _advance(self, dt: float) -> None:
        step(self.model, self.state, dt)

    def _divergence(self) -> str | None:
        """Non-finite state, a particle faster than MAX_SPEED (500 m/s) or an edge stretched MAX_STRAIN (10x).

        No cloth scene moves at hundreds of m/s; an unstable explicit integrator passes the bound
        within a few steps because its error grows geometrically.
        """
        reason = super()._divergence()
        if reason is not None:
            return reason
        speed = _max_speed(self.state.velocities)
        if speed > MAX_SPEED:
            return f"a particle moves at {speed:.3g} m/s, above {MAX_SPEED:g} m/s"
        m, x = self.model, self.state.positions
        if _has_overstretched_edge(x, m.nx, m.ny, 1.0 + MAX_STRAIN, self.params["spacing"]):
            grid = x.reshape(m.ny, m.nx, 3)
            longest = max(np.linalg.norm(np.diff(grid, axis=axis), axis=2).max() for axis in (0, 1))
            return f"an edge is stretched {longest / self.params['spacing'] - 1.0:.3g} times its rest length"
        return None

    def _check_state(self) -> None:
        """Positions within MAX_COORDINATE, the wind within MAX_WIND_SPEED, the gust clock and the
        springs' integrator history of a state read from a file; then the base checks (finite,
        no particle above MAX_SPEED, no edge overstretched)."""
        st = self.state
        check = _validate.state_values
        check("state/positions", st.positions, low=-_validate.MAX_COORDINATE, high=_validate.MAX_COORDINATE)
        with np.errstate(over="ignore"):
            wind_speed = float(np.linalg.norm(st.wind))
        if not wind_speed <= _validate.MAX_WIND_SPEED:
            raise ConfigError(f"state/wind must have a norm <= {_validate.MAX_WIND_SPEED:g} m/s (got {st.wind.tolist()})")
        check("state/clock", st.clock, low=0.0, high=_validate.MAX_STEPS)
        check("state/work", st.work, low=-_validate.MAX_HISTORY, high=_validate.MAX_HISTORY)
        check("state/count", st.count, low=0, high=_validate.MAX_STEPS if st.work.shape[0] else 0)
        super()._check_state()

    def energy(self) -> dict[str, float]:
        """Kinetic, potential (gravity + elastic) and total energy in J.

        Elastic energy is 1/2 k C^2 per spring, or 1/2 C^2 / alpha per XPBD constraint with
        alpha > 0 (an inextensible constraint stores none).
        """
        m = self.model
        kinetic = 0.5 * float(np.sum(m.mass * np.einsum("ij,ij->i", self.state.velocities, self.state.velocities)))
        gravity = -float(np.sum(m.mass * (self.state.positions @ m.gravity)))
        if m.model == "springs":
            stiffness = m.stiffness[m.kinds]
        else:
            stiffness = np.divide(1.0, m.compliance, out=np.zeros_like(m.compliance), where=m.compliance > 0.0)
        potential = gravity + _elastic_energy(self.state.positions, m.pairs, m.rest_lengths, stiffness)
        return {"kinetic": kinetic, "potential": potential, "total": kinetic + potential}

    def draw(self) -> DrawList:
        """The cloth mesh with per-vertex normals, the pole, the colliders and the ground."""
        m = self.model
        vertex_normals(self.state.positions, m.triangles, m.vertex_triangle_start, m.vertex_triangles, m.normals)
        drawing = DrawList(meshes=[Mesh(self.state.positions, m.triangles, m.normals, color=(0.8, 0.15, 0.1),
                                        double_sided=True)])
        if len(m.capsules):
            drawing.capsules.append(Capsules(m.capsules[:, 0:3], m.capsules[:, 3:6], m.capsules[:, 6].copy()))
        if len(m.spheres):
            drawing.spheres.append(Spheres(m.spheres[:, :3], m.spheres[:, 3].copy()))
        if len(m.boxes):
            drawing.boxes.append(Boxes(m.boxes[:, :3], m.boxes[:, 3:]))
        if m.ground:
            low, high = self.state.positions.min(axis=0), self.state.positions.max(axis=0)
            extent = max(float(np.max(high - low)), 1.0) + 2.0
            centre = 0.5 * (low + high)
            drawing.boxes.append(Boxes(np.array([[centre[0] - extent, m.ground_height - 0.02, centre[2] - extent]]),
                                       np.array([[centre[0] + extent, m.ground_height, centre[2] + extent]]),
                                       colors=np.array([[0.45, 0.5, 0.45]])))
        return drawing

    # --- views -------------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """Particle positions (N, 3), m (a view of the state)."""
        return self.state.positions

    @property
    def velocities(self) -> np.ndarray:
        """Particle velocities (N, 3), m/s (a view of the state)."""
        return self.state.velocities

    @property
    def triangles(self) -> np.ndarray:
        """Mesh triangles (T, 3), counter-clockwise seen from the front."""
        return self.model.triangles

    @property
    def wind(self) -> np.ndarray:
        """Mean wind velocity (3,), m/s (a read-only copy; assign to change it)."""
        return self.state.wind.copy()

    @wind.setter
    def wind(self, value) -> None:
        np.copyto(self.state.wind, _validate.vector("wind", value, max_norm=_validate.MAX_WIND_SPEED))
