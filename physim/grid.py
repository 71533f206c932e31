"""Uniform-grid broad phase: counting-sort build, neighbour loops, ``pairs()`` and ``query()``.

Space is cut into cubic cells of edge ``cell_size`` (m).  A build sorts the particle ids by cell
with a counting sort, which needs no comparisons and runs in O(N + cells)::

    cell of each particle     cell_of    [2 0 2 1 0]           (N,)
    particles per cell        counts     [2 1 2]               (C,)
    exclusive prefix sum      cell_start [0 2 3 5]             (C+1,)   cell c is
    ids in cell order         sorted_ids [1 4 3 0 2]           (N,)     sorted_ids[cell_start[c]:cell_start[c+1]]

The sort is stable (ids ascend inside a cell), so the result does not depend on the thread
count.  Two cell layouts share this scheme:

* **dense** (a bounded domain: ``origin`` (3,) m and ``dims`` (3,) cells): cell
  ``(cx, cy, cz)`` has the index ``(cx * dims[1] + cy) * dims[2] + cz``.  z runs fastest, so the
  three cells ``cz-1, cz, cz+1`` of a neighbour row are one contiguous slice of ``sorted_ids``
  and the 27 neighbour cells are visited as 9 ranges.  Points outside the box are clamped into
  the border cells; clamping keeps adjacent cells adjacent, so no neighbour is ever missed
  (only the border cells get crowded).
* **hashed** (unbounded): the integer cell coordinates are packed into a 63-bit key (21 bits
  per axis, wrapped) and hashed into a power-of-two table of buckets.  Different cells can share
  a bucket, so a neighbour loop keeps only the particles whose key (``sorted_keys``, stored
  per slot) is the cell it asked for; cells closer than 2^21 cells never share a key, so each
  neighbour is seen exactly once and a far cell that shares a key fails the distance test.

Neighbour loops inside other kernels
------------------------------------
The njit helpers below are what the granular and cloth kernels call inside their own
per-particle loops.  ``UniformGrid.arrays`` hands over the arrays in this order.  Dense grid::

    origin, inv_cell, dims, cell_start, sorted_ids = grid.arrays

    @numba.njit(parallel=True, cache=True)
    def count_neighbours(positions, radius, origin, inv_cell, dims, cell_start, sorted_ids, out):
        radius2 = radius * radius
        for i in numba.prange(positions.shape[0]):       # gather per particle: no races
            x, y, z = positions[i, 0], positions[i, 1], positions[i, 2]
            cx, cy, cz = dense_cell(x, y, z, origin, inv_cell, dims)
            found = 0
            for row in range(DENSE_NEIGHBOUR_ROWS):       # 9 rows x 3 cells = 27 cells
                start, end = dense_neighbour_range(cx, cy, cz, row, dims, cell_start)
                for slot in range(start, end):
                    j = sorted_ids[slot]
                    dx = positions[j, 0] - x
                    dy = positions[j, 1] - y
                    dz = positions[j, 2] - z
                    if j != i and dx * dx + dy * dy + dz * dz < radius2:
                        found += 1
            out[i] = found

Hashed grid (``origin, inv_cell, table_mask, cell_start, sorted_ids, sorted_keys = grid.arrays``)::

            cx, cy, cz = hashed_cell(x, y, z, origin, inv_cell)
            for neighbour in range(HASHED_NEIGHBOUR_CELLS):   # 27 cells
                start, end, key = hashed_neighbour_range(cx, cy, cz, neighbour, table_mask, cell_start)
                for slot in range(start, end):
                    if sorted_keys[slot] != key:              # another cell in the same bucket
                        continue
                    j = sorted_ids[slot]
                    ...

``cell_size`` must be at least the interaction distance; choose it slightly larger (``pairs``
uses ``radius * (1 + 1e-3)``) so that floating-point rounding of ``(x - origin) * inv_cell`` can
never put two points closer than the distance two cells apart.

Cache locality: ``grid.sorted_ids`` is also the permutation that orders particles by cell.
``permute(source, order, out)`` gathers any per-particle array into that order and
``inverse_permutation(order, out)`` gives the permutation that undoes it.

``pairs(positions, radius)`` is ``fitted_grid`` (a grid over the points' bounding box, dense when
its cell table is at most a few times N, hashed otherwise; built) followed by ``grid_pairs``
(which also works on a caller's grid): a half-stencil scan in cell order (own cell after the
particle + the forward cells) tests each pair once, counting and buffering partners per slot in
parallel; a prefix sum gives every slot its output rows; a stable radix sort on the first id
(fixed chunks in parallel) and a per-id insertion sort order the rows.  Every stage writes only
its own slots, so the output is identical for any thread count.  Below ``PARALLEL_THRESHOLD``
particles the kernels run on one thread.  The equations and the reasoning are in
docs/physics/collision.md.
"""

from __future__ import annotations

import contextlib
import math
import os

import numba
import numpy as np
from numba import prange

from . import _validate
from .errors import ConfigError

#: Row ranges a dense neighbour loop visits (3 x 3 rows of 3 z-contiguous cells).
DENSE_NEIGHBOUR_ROWS = 9
#: Cells a hashed neighbour loop visits.
HASHED_NEIGHBOUR_CELLS = 27
#: Relative margin of the cell size over the pair distance in ``pairs``: larger than
#: the rounding error of a cell coordinate below ``MAX_CELL_COORDINATE`` (about 4e-4 cells).
CELL_MARGIN = 1e-3
#: Fixed chunks of the parallel counting sort (the result does not depend on it or on threads).
SORT_CHUNKS = 2
#: Largest cell coordinate (cells from the origin) a grid accepts, 2^40.
MAX_CELL_COORDINATE = float(2**40)

#: Below this many particles the grid's kernels run on one thread: on 2 cores, waking the second
#: thread costs more than it saves (and far more on a loaded machine).
PARALLEL_THRESHOLD = 20_000

_KEY_BITS = 21
_KEY_MASK = (1 << _KEY_BITS) - 1
_HASH_MULTIPLIER = -7046029254386353131  # 0x9E3779B97F4A7C15 (Fibonacci hashing) as int64


def _memory_limit() -> int:
    """Half of the physical memory in bytes: the most one grid table may take."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 8 * 2**30


def _check_memory(name: str, entries: int, detail: str) -> None:
    needed = 8 * int(entries)
    limit = _memory_limit()
    if needed > limit:
        raise ConfigError(f"{name}: the cell table would need {needed / 2**30:.3g} GiB "
                          f"({detail}), more than the {limit / 2**30:.3g} GiB allowed "
                          "(half the physical memory); use a larger cell size or fewer cells")


@contextlib.contextmanager
def threads_for(n: int, threshold: int = PARALLEL_THRESHOLD):
    """Run the enclosed kernels on one thread when ``n < threshold`` (default PARALLEL_THRESHOLD)."""
    if n >= threshold:
        yield
        return
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(previous)


# ----------------------------------------------------------------------------------------------
# Helpers for other kernels
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def point_cell(x, y, z, origin, inv_cell):
    """Integer cell coordinates ``floor((p - origin) / cell_size)`` of a point (unbounded)."""
    return (int(math.floor((x - origin[0]) * inv_cell)),
            int(math.floor((y - origin[1]) * inv_cell)),
            int(math.floor((z - origin[2]) * inv_cell)))


@numba.njit(cache=True, inline="always")
def dense_cell(x, y, z, origin, inv_cell, dims):
    """Cell coordinates of a point in a dense grid, clamped into ``[0, dims)`` per axis."""
    cx, cy, cz = point_cell(x, y, z, origin, inv_cell)
    return (min(max(cx, 0), dims[0] - 1), min(max(cy, 0), dims[1] - 1),
            min(max(cz, 0), dims[2] - 1))


@numba.njit(cache=True, inline="always")
def dense_cell_index(cx, cy, cz, dims):
    """Linear index of dense cell ``(cx, cy, cz)`` (z fastest)."""
    return (cx * dims[1] + cy) * dims[2] + cz


@numba.njit(cache=True, inline="always")
def dense_neighbour_range(cx, cy, cz, row, dims, cell_start):
    """Slots ``[start, end)`` of ``sorted_ids`` holding neighbour row ``row`` of a dense cell.

    ``row`` in ``range(DENSE_NEIGHBOUR_ROWS)`` picks the offset ``(row // 3 - 1, row % 3 - 1)``
    in x and y; the row covers the cells ``cz-1 .. cz+1`` that lie inside the grid.  Rows outside
    the grid are empty ``(0, 0)``.
    """
    nx = cx + row // 3 - 1
    ny = cy + row % 3 - 1
    if nx < 0 or nx >= dims[0] or ny < 0 or ny >= dims[1]:
        return 0, 0
    base = (nx * dims[1] + ny) * dims[2]
    return cell_start[base + max(cz - 1, 0)], cell_start[base + min(cz + 1, dims[2] - 1) + 1]


@numba.njit(cache=True, inline="always")
def hashed_cell(x, y, z, origin, inv_cell):
    """Integer cell coordinates of a point in a hashed grid (same as ``point_cell``)."""
    return point_cell(x, y, z, origin, inv_cell)


@numba.njit(cache=True, inline="always")
def cell_key(cx, cy, cz):
    """The 63-bit key of a cell: 21 bits per axis, coordinates wrapped modulo 2^21."""
    return ((cx & _KEY_MASK) << (2 * _KEY_BITS)) | ((cy & _KEY_MASK) << _KEY_BITS) | (cz & _KEY_MASK)


@numba.njit(cache=True, inline="always")
def key_bucket(key, table_mask):
    """Bucket of a cell key in a table of ``table_mask + 1`` (a power of two) buckets."""
    mixed = key * _HASH_MULTIPLIER  # wraps modulo 2^64; the high bits mix all key bits
    return (mixed ^ (mixed >> 31)) & table_mask


@numba.njit(cache=True, inline="always")
def hashed_neighbour_range(cx, cy, cz, neighbour, table_mask, cell_start):
    """Slots ``[start, end)`` of the bucket of neighbour cell ``neighbour`` and that cell's key.

    ``neighbour`` in ``range(HASHED_NEIGHBOUR_CELLS)`` picks the offset
    ``(neighbour // 9 - 1, neighbour // 3 % 3 - 1, neighbour % 3 - 1)``.  Keep only the slots
    whose ``sorted_keys`` equal the returned key.
    """
    key = cell_key(cx + neighbour // 9 - 1, cy + neighbour // 3 % 3 - 1, cz + neighbour % 3 - 1)
    bucket = key_bucket(key, table_mask)
    return cell_start[bucket], cell_start[bucket + 1], key


# ----------------------------------------------------------------------------------------------
# Build kernels
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _usable(x, y, z, origin, inv_cell, limit):
    return (abs((x - origin[0]) * inv_cell) < limit and abs((y - origin[1]) * inv_cell) < limit
            and abs((z - origin[2]) * inv_cell) < limit)  # False for NaN and Inf too


@numba.njit(cache=True, inline="always")
def _cell_and_key(x, y, z, origin, inv_cell, dense, dims, table_mask):
    """(table index, cell key) of a point: the dense cell index (key unused), or the bucket."""
    if dense:
        cx, cy, cz = dense_cell(x, y, z, origin, inv_cell, dims)
        return dense_cell_index(cx, cy, cz, dims), 0
    cx, cy, cz = hashed_cell(x, y, z, origin, inv_cell)
    key = cell_key(cx, cy, cz)
    return key_bucket(key, table_mask), key


@numba.njit(parallel=True, cache=True)
def _counting_sort(positions, origin, inv_cell, dense, dims, table_mask, limit, cell_of, keys, cell_start,
                   chunk_start, sorted_ids, sorted_positions, sorted_keys):
    """Bin the particles and sort them by cell (stable); returns how many rows are unusable
    (non-finite or ``limit`` cells or more from the origin; nothing is sorted then).

    Fills ``cell_of`` and (hashed) ``keys`` (N,), ``cell_start`` (C+1,), ``sorted_ids`` (N,),
    ``sorted_positions`` (N, 3) and (hashed) ``sorted_keys`` (N,).  The ids are cut into
    ``chunk_start.shape[0]`` fixed chunks; each chunk counts its cells in its own row of
    ``chunk_start`` (K, C) and scatters to its own slots, in parallel.  Chunk k's part of a cell
    comes after chunk k-1's, so the result is the serial stable sort for any thread count.
    """
    n = positions.shape[0]
    n_cells = cell_start.shape[0] - 1
    chunks = chunk_start.shape[0]
    bad = 0
    for k in prange(chunks):
        row = chunk_start[k]
        row[:] = 0
        for i in range(k * n // chunks, (k + 1) * n // chunks):
            x, y, z = positions[i, 0], positions[i, 1], positions[i, 2]
            if not _usable(x, y, z, origin, inv_cell, limit):
                bad += 1
                cell_of[i] = 0
                continue
            cell, key = _cell_and_key(x, y, z, origin, inv_cell, dense, dims, table_mask)
            cell_of[i] = cell
            if not dense:
                keys[i] = key
            row[cell] += 1
    if bad:
        return bad
    total = 0
    for c in range(n_cells):  # exclusive prefix sum over (cell, chunk)
        cell_start[c] = total
        for k in range(chunks):
            count = chunk_start[k, c]
            chunk_start[k, c] = total
            total += count
    cell_start[n_cells] = total
    for k in prange(chunks):
        row = chunk_start[k]
        for i in range(k * n // chunks, (k + 1) * n // chunks):  # ascending ids inside a cell
            slot = row[cell_of[i]]
            row[cell_of[i]] = slot + 1
            sorted_ids[slot] = i
            sorted_positions[slot, 0] = positions[i, 0]
            sorted_positions[slot, 1] = positions[i, 1]
            sorted_positions[slot, 2] = positions[i, 2]
            if not dense:
                sorted_keys[slot] = keys[i]
    return 0


@numba.njit(cache=True, inline="always")
def _shift_slot(source, target, sorted_ids, sorted_positions, slot_of):
    """Move the particle in slot ``source`` to slot ``target``."""
    j = sorted_ids[source]
    sorted_ids[target] = j
    slot_of[j] = target
    for axis in range(3):
        sorted_positions[target, axis] = sorted_positions[source, axis]


@numba.njit(cache=True)
def move_dense(positions, ids, origin, inv_cell, dims, limit, cell_of, cell_start, sorted_ids, sorted_positions,
                slot_of):
    """Re-bin the particles ``ids`` of a dense grid at their new ``positions`` in place; returns
    how many are unusable (as ``_counting_sort``; the grid is then inconsistent).

    A particle leaving cell ``old`` for cell ``new`` takes its place among the ids of ``new``
    (ascending, as the stable sort puts them), the slots in between shift by one and the starts
    of the cells in between by one: O(cells and slots between old and new) per particle, no
    pass over the whole table.
    """
    for k in range(ids.shape[0]):
        i = ids[k]
        x, y, z = positions[i, 0], positions[i, 1], positions[i, 2]
        if not _usable(x, y, z, origin, inv_cell, limit):
            return 1
        cx, cy, cz = dense_cell(x, y, z, origin, inv_cell, dims)
        new = dense_cell_index(cx, cy, cz, dims)
        old = cell_of[i]
        slot = slot_of[i]
        if new != old:
            target = cell_start[new]
            while target < cell_start[new + 1] and sorted_ids[target] < i:
                target += 1
            if new > old:  # the slots after i up to the target move one down
                for q in range(slot + 1, target):
                    _shift_slot(q, q - 1, sorted_ids, sorted_positions, slot_of)
                slot = target - 1
                for c in range(old + 1, new + 1):
                    cell_start[c] -= 1
            else:  # the slots from the target up to i move one up
                for q in range(slot - 1, target - 1, -1):
                    _shift_slot(q, q + 1, sorted_ids, sorted_positions, slot_of)
                slot = target
                for c in range(new + 1, old + 1):
                    cell_start[c] += 1
            sorted_ids[slot] = i
            slot_of[i] = slot
            cell_of[i] = new
        for axis in range(3):
            sorted_positions[slot, axis] = positions[i, axis]
    return 0


@numba.njit(parallel=True, cache=True)
def permute(source, order, out):
    """Gather ``out[k] = source[order[k]]`` for a (N,) or (N, D) array (in parallel)."""
    for k in prange(order.shape[0]):
        out[k] = source[order[k]]


@numba.njit(parallel=True, cache=True)
def inverse_permutation(order, out):
    """Fill ``out`` with the inverse of permutation ``order``: ``out[order[k]] = k``."""
    for k in prange(order.shape[0]):
        out[order[k]] = k


# ----------------------------------------------------------------------------------------------
# The grid object
# ----------------------------------------------------------------------------------------------

def _power_of_two_at_least(n: int) -> int:
    return 1 << max(int(n) - 1, 0).bit_length()


class UniformGrid:
    """A uniform grid whose buffers are reused by every ``build`` with the same N.

    Parameters
    ----------
    cell_size : float
        Cell edge (m), at least the largest interaction distance of the neighbour loops.
    origin : array_like (3,), optional
        Lower corner of a bounded domain (m).  Default ``(0, 0, 0)``.
    dims : array_like of 3 ints, optional
        Cells per axis of a bounded (dense) domain.  Without ``dims`` the grid is hashed
        (unbounded).
    table_size : int, optional
        Buckets of a hashed grid (rounded up to a power of two).  Default: the power of two at
        least ``2 N``, chosen at the first build and whenever N changes.

    Attributes
    ----------
    dense : bool
        True for a bounded grid with one table entry per cell.
    origin : ndarray (3,) float64
        Grid origin (m).
    inv_cell : float
        ``1 / cell_size`` (1/m).
    dims : ndarray (3,) int64
        Cells per axis (dense grids; zeros for hashed ones).
    table_mask : int
        Buckets minus one (hashed grids; -1 for dense ones).
    cell_start : ndarray (C+1,) int64
        Slots of cell (or bucket) ``c`` are ``cell_start[c]:cell_start[c+1]``.
    sorted_ids : ndarray (N,) int64
        Particle ids in cell order: also the reorder-by-cell permutation.
    sorted_positions : ndarray (N, 3) float64
        Positions in slot order as of the last build (m): neighbour loops that read positions
        only at build time stream through this instead of jumping around ``positions``.
    sorted_keys : ndarray (N,) int64
        Cell key of each slot (hashed grids; empty for dense ones).
    cell_of : ndarray (N,) int64
        Cell index (dense) or bucket (hashed) of each particle, in id order.
    """

    def __init__(self, cell_size: float, origin=None, dims=None, table_size: int | None = None) -> None:
        self.cell_size = _validate.positive("cell_size", cell_size)
        self.inv_cell = 1.0 / self.cell_size
        self.origin = np.zeros(3) if origin is None else _validate.vector("origin", origin)
        self.dense = dims is not None
        if self.dense:
            if table_size is not None:
                raise ConfigError("table_size applies to hashed grids only: pass dims or table_size, not both")
            try:
                values = [int(d) for d in dims] if len(dims) == 3 else None
            except TypeError:
                values = None
            if values is None or any(isinstance(d, bool) for d in dims):
                raise ConfigError(f"dims must be 3 integers >= 1 (got {_validate.describe(dims)})")
            for axis, value in zip("xyz", values):
                _validate.integer(f"dims[{axis}]", value, low=1, high=int(MAX_CELL_COORDINATE))
            self.dims = np.array(values, dtype=np.int64)
            self._set_table(values[0] * values[1] * values[2], "dims",
                            f"{values[0]} x {values[1]} x {values[2]} cells")
            self.table_mask = -1
            self._fixed_table = True
        else:
            self.dims = np.zeros(3, dtype=np.int64)
            if table_size is not None:
                table_size = _validate.integer("table_size", table_size, low=1)
                self._set_table(_power_of_two_at_least(table_size), "table_size", f"{table_size} buckets")
            else:
                self._set_table(1, "table_size", "1 bucket")
            self._fixed_table = table_size is not None
        self.sorted_ids = np.zeros(0, dtype=np.int64)
        self.sorted_positions = np.zeros((0, 3))
        self.sorted_keys = np.zeros(0, dtype=np.int64)
        self.cell_of = np.zeros(0, dtype=np.int64)
        self._keys = np.zeros(0, dtype=np.int64)
        self._slot_of = np.zeros(0, dtype=np.int64)
        self._slots_known = False  # _slot_of is the inverse of sorted_ids (``update``)
        self.n_particles = 0

    def _set_table(self, size: int, name: str, detail: str) -> None:
        _check_memory(name, (SORT_CHUNKS + 1) * size + 1, detail)
        self.table_mask = size - 1
        self.cell_start = np.zeros(size + 1, dtype=np.int64)
        self._chunk_start = np.zeros((SORT_CHUNKS, size), dtype=np.int64)

    @property
    def arrays(self) -> tuple:
        """What a neighbour kernel takes, in order.

        Dense: ``(origin, inv_cell, dims, cell_start, sorted_ids)``; hashed:
        ``(origin, inv_cell, table_mask, cell_start, sorted_ids, sorted_keys)``.
        """
        if self.dense:
            return self.origin, self.inv_cell, self.dims, self.cell_start, self.sorted_ids
        return self.origin, self.inv_cell, self.table_mask, self.cell_start, self.sorted_ids, self.sorted_keys

    def _resize(self, n: int) -> None:
        if n == self.n_particles and self.sorted_ids.shape[0] == n:
            return
        self.n_particles = n
        self.sorted_ids = np.zeros(n, dtype=np.int64)
        self.sorted_positions = np.zeros((n, 3))
        self.cell_of = np.zeros(n, dtype=np.int64)
        self._slot_of = np.zeros(n, dtype=np.int64)
        if not self.dense:
            self.sorted_keys = np.zeros(n, dtype=np.int64)
            self._keys = np.zeros(n, dtype=np.int64)
            if not self._fixed_table:
                size = _power_of_two_at_least(max(2 * n, 1))
                self._set_table(size, "positions", f"a hash table of {size} buckets for {n} particles")

    def set_cell_size(self, cell_size: float) -> None:
        """Change the cell edge (m) of a hashed grid; takes effect at the next :meth:`build`.

        For neighbour searches whose radius changes from step to step (the cloth's, which grows
        with the particle speeds).  A dense grid's ``dims`` follow from its cell size, so it
        cannot change.
        """
        if self.dense:
            raise ConfigError("set_cell_size applies to hashed grids only (a dense grid's dims depend on it)")
        self.cell_size = _validate.positive("cell_size", cell_size)
        self.inv_cell = 1.0 / self.cell_size

    def build(self, positions: np.ndarray) -> "UniformGrid":
        """Sort the particles by cell (no allocation when N is unchanged).

        Parameters
        ----------
        positions : ndarray (N, 3) float32 or float64
            Particle positions (m), finite and less than 2^40 cells from the origin.

        Returns
        -------
        UniformGrid
            ``self``, for chaining.
        """
        if not isinstance(positions, np.ndarray) or positions.dtype not in _validate.FLOAT_DTYPES \
                or positions.ndim != 2 or positions.shape[1] != 3:
            positions = _validate.points("positions", positions)
        positions = np.ascontiguousarray(positions)
        self._resize(positions.shape[0])
        with threads_for(positions.shape[0]):
            bad = _counting_sort(positions, self.origin, self.inv_cell, self.dense, self.dims, self.table_mask,
                                 MAX_CELL_COORDINATE, self.cell_of, self._keys, self.cell_start, self._chunk_start,
                                 self.sorted_ids, self.sorted_positions, self.sorted_keys)
        self._slots_known = False
        if bad:
            _raise_bad_positions(positions, self.origin, self.inv_cell)
        return self

    def update(self, positions: np.ndarray, ids: np.ndarray) -> "UniformGrid":
        """Re-bin only the particles ``ids`` after their positions changed (dense grids).

        Afterwards every array is bitwise what :meth:`build` of ``positions`` gives, provided
        the other rows of ``positions`` are those of the last build or update.  Costs
        O(cells and slots between each particle's old and new cell) instead of a pass over all
        cells: for a few particles that moved a cell or less, far cheaper than a build.

        Parameters
        ----------
        positions : ndarray (N, 3) float64
            All positions (m), the same N as the last build, C-contiguous.
        ids : ndarray (M,) int64
            The particles whose rows changed (each at most once).

        Returns
        -------
        UniformGrid
            ``self``, for chaining.
        """
        if positions.shape != (self.n_particles, 3) or not positions.flags.c_contiguous:
            raise ConfigError(f"positions must be the C-contiguous ({self.n_particles}, 3) array of the last "
                              f"build (got shape {positions.shape})")
        bad = move_dense(positions, ids, *self.update_arrays)
        if bad:
            self._slots_known = False
            _raise_bad_positions(positions, self.origin, self.inv_cell)
        return self

    @property
    def update_arrays(self) -> tuple:
        """What ``move_dense(positions, ids, *grid.update_arrays)`` takes: :meth:`update` inside a
        kernel (dense grids), for kernels that refresh the grid themselves between their passes.

        ``(origin, inv_cell, dims, limit, cell_of, cell_start, sorted_ids, sorted_positions,
        slot_of)``.  ``move_dense`` returns nonzero for unusable positions; the grid is then
        inconsistent and must be built again (:meth:`build` raises the ConfigError).
        """
        if not self.dense:
            raise ConfigError("update applies to dense grids only (a build sorts a hashed grid)")
        if not self._slots_known:
            inverse_permutation(self.sorted_ids, self._slot_of)
            self._slots_known = True
        return (self.origin, self.inv_cell, self.dims, MAX_CELL_COORDINATE, self.cell_of, self.cell_start,
                self.sorted_ids, self.sorted_positions, self._slot_of)

    def inverse_order(self, out: np.ndarray | None = None) -> np.ndarray:
        """The permutation undoing ``sorted_ids``: ``out[sorted_ids[k]] = k`` (N,) int64."""
        if out is None:
            out = np.empty(self.n_particles, dtype=np.int64)
        inverse_permutation(self.sorted_ids, out)
        return out


def _raise_bad_positions(positions: np.ndarray, origin: np.ndarray, inv_cell: float) -> None:
    finite = np.isfinite(positions).all(axis=1)
    if not finite.all():
        row = int(np.argmin(finite))
        raise ConfigError(f"positions must be finite (row {row} is {positions[row].tolist()})")
    cells = np.abs((positions.astype(np.float64) - origin) * inv_cell).max(axis=1)
    row = int(np.argmax(cells))
    raise ConfigError(f"positions must lie within {MAX_CELL_COORDINATE:.3g} cells of the grid origin "
                      f"(row {row} is {positions[row].tolist()}, {cells[row]:.3g} cells away); "
                      "use a larger cell size")


# ----------------------------------------------------------------------------------------------
# pairs() and query()
# ----------------------------------------------------------------------------------------------

#: Partners the first scan of ``pairs`` keeps per slot (slots with more are scanned again).
PAIR_BUFFER = 4


@numba.njit(cache=True, inline="always")
def _row_partners(x, y, z, start, end, sorted_positions, radius2, sorted_ids, out, offset, capacity, found):
    """Append the ids of slots ``[start, end)`` closer than the radius; returns the new count."""
    for t in range(start, end):
        dx = sorted_positions[t, 0] - x
        dy = sorted_positions[t, 1] - y
        dz = sorted_positions[t, 2] - z
        if dx * dx + dy * dy + dz * dz < radius2:
            if found < capacity:
                out[offset + found] = sorted_ids[t]
            found += 1
    return found


@numba.njit(cache=True, inline="always")
def _slot_partners(s, sorted_positions, radius2, origin, inv_cell, dense, dims, table_mask, cell_start,
                   sorted_ids, sorted_keys, out, offset, capacity):
    """Ids of the partners of slot ``s`` on the half stencil; the first ``capacity`` are written
    to ``out[offset:]``; returns how many there are.

    The pair of slots (s, t) is tested from the lower slot when both share a cell, and otherwise
    from the cell whose offset to the other is lexicographically positive: exactly once.
    """
    x, y, z = sorted_positions[s, 0], sorted_positions[s, 1], sorted_positions[s, 2]
    found = 0
    if dense:
        cx, cy, cz = dense_cell(x, y, z, origin, inv_cell, dims)
        for row in range(4, DENSE_NEIGHBOUR_ROWS):  # row 4 is (0, 0), rows 5..8 the forward ones
            start, end = dense_neighbour_range(cx, cy, cz, row, dims, cell_start)
            found = _row_partners(x, y, z, s + 1 if row == 4 else start, end, sorted_positions, radius2,
                                  sorted_ids, out, offset, capacity, found)
    else:
        cx, cy, cz = hashed_cell(x, y, z, origin, inv_cell)
        for neighbour in range(13, HASHED_NEIGHBOUR_CELLS):  # own cell, then the 13 forward cells
            start, end, key = hashed_neighbour_range(cx, cy, cz, neighbour, table_mask, cell_start)
            for t in range(s + 1 if neighbour == 13 else start, end):
                if sorted_keys[t] != key:
                    continue
                dx = sorted_positions[t, 0] - x
                dy = sorted_positions[t, 1] - y
                dz = sorted_positions[t, 2] - z
                if dx * dx + dy * dy + dz * dz < radius2:
                    if found < capacity:
                        out[offset + found] = sorted_ids[t]
                    found += 1
    return found


@numba.njit(parallel=True, cache=True)
def _scan_pairs_hashed(sorted_positions, radius2, origin, inv_cell, dense, dims, table_mask, cell_start,
                       sorted_ids, sorted_keys, counts, buffer):
    """Count every slot's partners; keep up to ``PAIR_BUFFER`` of them in ``buffer`` (N * PAIR_BUFFER,)."""
    capacity = buffer.shape[0] // max(sorted_positions.shape[0], 1)
    for s in prange(sorted_positions.shape[0]):
        counts[s] = _slot_partners(s, sorted_positions, radius2, origin, inv_cell, dense, dims, table_mask,
                                   cell_start, sorted_ids, sorted_keys, buffer, s * capacity, capacity)


@numba.njit(parallel=True, cache=True)
def _scan_pairs_dense(sorted_positions, radius2, origin, inv_cell, dense, dims, table_mask, cell_start,
                      sorted_ids, sorted_keys, counts, buffer):
    """The dense version of ``_scan_pairs_hashed``, cell by cell: the five half-stencil rows
    ((0,0) from the next slot on, (0,+1), (+1,-1), (+1,0), (+1,+1)) are looked up once per cell,
    not once per particle, and x slabs run in parallel."""
    capacity = buffer.shape[0] // max(sorted_positions.shape[0], 1)
    d0, d1, d2 = dims[0], dims[1], dims[2]
    for cx in prange(d0):
        for cy in range(d1):
            base = (cx * d1 + cy) * d2  # first cell of row (cx, cy)
            ahead = base + d1 * d2  # first cell of row (cx + 1, cy)
            for cz in range(d2):
                first, last = cell_start[base + cz], cell_start[base + cz + 1]
                if first == last:
                    continue
                low, high = max(cz - 1, 0), min(cz + 1, d2 - 1) + 1
                own_end = cell_start[base + high]
                a0 = a1 = b0 = b1 = c0 = c1 = e0 = e1 = 0
                if cy + 1 < d1:
                    a0, a1 = cell_start[base + d2 + low], cell_start[base + d2 + high]
                if cx + 1 < d0:
                    if cy > 0:
                        b0, b1 = cell_start[ahead - d2 + low], cell_start[ahead - d2 + high]
                    c0, c1 = cell_start[ahead + low], cell_start[ahead + high]
                    if cy + 1 < d1:
                        e0, e1 = cell_start[ahead + d2 + low], cell_start[ahead + d2 + high]
                for s in range(first, last):
                    x, y, z = sorted_positions[s, 0], sorted_positions[s, 1], sorted_positions[s, 2]
                    offset = s * capacity
                    found = _row_partners(x, y, z, s + 1, own_end, sorted_positions, radius2, sorted_ids,
                                          buffer, offset, capacity, 0)
                    found = _row_partners(x, y, z, a0, a1, sorted_positions, radius2, sorted_ids, buffer, offset,
                                          capacity, found)
                    found = _row_partners(x, y, z, b0, b1, sorted_positions, radius2, sorted_ids, buffer, offset,
                                          capacity, found)
                    found = _row_partners(x, y, z, c0, c1, sorted_positions, radius2, sorted_ids, buffer, offset,
                                          capacity, found)
                    counts[s] = _row_partners(x, y, z, e0, e1, sorted_positions, radius2, sorted_ids, buffer,
                                              offset, capacity, found)


@numba.njit(parallel=True, cache=True)
def _bounds(positions, chunk_bounds):
    """Per-axis min and max of ``positions`` (N >= 1) in float64 and how many rows are not finite.

    ``chunk_bounds`` (K, 6) holds each fixed chunk's (min, max); min/max are exact, so the result is
    the same for any thread count.
    """
    n, chunks = positions.shape[0], chunk_bounds.shape[0]
    bad = 0
    for k in prange(chunks):
        lx = ly = lz = math.inf
        hx = hy = hz = -math.inf
        for i in range(k * n // chunks, (k + 1) * n // chunks):
            x, y, z = float(positions[i, 0]), float(positions[i, 1]), float(positions[i, 2])
            if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                bad += 1
                continue
            lx, ly, lz = min(lx, x), min(ly, y), min(lz, z)
            hx, hy, hz = max(hx, x), max(hy, y), max(hz, z)
        chunk_bounds[k, 0], chunk_bounds[k, 1], chunk_bounds[k, 2] = lx, ly, lz
        chunk_bounds[k, 3], chunk_bounds[k, 4], chunk_bounds[k, 5] = hx, hy, hz
    return bad


@numba.njit(parallel=True, cache=True)
def _gather_rows(sorted_positions, radius2, origin, inv_cell, dense, dims, table_mask, cell_start, sorted_ids,
                 sorted_keys, counts, buffer, offsets, rows):
    """Lay the pairs out in slot order as rows (min id, max id); crowded slots are scanned again."""
    capacity = buffer.shape[0] // max(sorted_positions.shape[0], 1)
    for s in prange(sorted_positions.shape[0]):
        source, start = buffer, s * capacity
        if counts[s] > capacity:  # the overflow partners go to column 1 first, then get sorted out
            _slot_partners(s, sorted_positions, radius2, origin, inv_cell, dense, dims, table_mask, cell_start,
                           sorted_ids, sorted_keys, rows[:, 1], offsets[s], counts[s])
            source, start = rows[:, 1], offsets[s]
        a = sorted_ids[s]
        for m in range(counts[s]):
            b = source[start + m]
            rows[offsets[s] + m, 0] = min(a, b)
            rows[offsets[s] + m, 1] = max(a, b)


@numba.njit(cache=True)
def _exclusive_prefix_sum(counts, offsets):
    """``offsets[k] = sum(counts[:k])``; returns the total."""
    total = 0
    for k in range(counts.shape[0]):
        offsets[k] = total
        total += counts[k]
    return total


#: Bits per pass of the radix sort of the pair rows (2^10 counters stay in L1 cache).
RADIX_BITS = 10


@numba.njit(parallel=True, cache=True)
def _radix_pass(source, target, shift, chunk_counts):
    """One stable pass of the row sort on digit ``(first >> shift) & (2^RADIX_BITS - 1)``.

    Fixed chunks of rows count digits in their own row of ``chunk_counts`` (K, 2^RADIX_BITS) and
    scatter in parallel, chunk k's rows of a digit after chunk k-1's: the serial stable order.
    """
    m_rows, chunks = source.shape[0], chunk_counts.shape[0]
    mask = chunk_counts.shape[1] - 1
    for k in prange(chunks):
        row = chunk_counts[k]
        row[:] = 0
        for m in range(k * m_rows // chunks, (k + 1) * m_rows // chunks):
            row[(source[m, 0] >> shift) & mask] += 1
    total = 0
    for digit in range(mask + 1):
        for k in range(chunks):
            count = chunk_counts[k, digit]
            chunk_counts[k, digit] = total
            total += count
    for k in prange(chunks):
        row = chunk_counts[k]
        for m in range(k * m_rows // chunks, (k + 1) * m_rows // chunks):
            digit = (source[m, 0] >> shift) & mask
            target[row[digit], 0] = source[m, 0]
            target[row[digit], 1] = source[m, 1]
            row[digit] += 1


@numba.njit(parallel=True, cache=True)
def _sort_seconds(rows, chunks):
    """Insertion-sort the second ids inside each run of equal first ids (runs are a few rows);
    fixed chunks of rows, each starting at a run boundary, run in parallel."""
    m_rows = rows.shape[0]
    for k in prange(chunks):
        start, end = k * m_rows // chunks, (k + 1) * m_rows // chunks
        while 0 < start < m_rows and rows[start, 0] == rows[start - 1, 0]:
            start += 1  # the run that straddles the boundary belongs to the previous chunk
        while 0 < end < m_rows and rows[end, 0] == rows[end - 1, 0]:
            end += 1
        for m in range(start + 1, end):
            first, second = rows[m, 0], rows[m, 1]
            j = m - 1
            while j >= start and rows[j, 0] == first and rows[j, 1] > second:
                rows[j + 1, 1] = rows[j, 1]
                j -= 1
            rows[j + 1, 1] = second


def _sort_rows(rows: np.ndarray, n_particles: int) -> np.ndarray:
    """Sort pair rows (first < n_particles) lexicographically; returns the sorted array.

    LSD radix sort on the first id, ``RADIX_BITS`` per pass: a pass reads the rows in order and
    appends them to 2^RADIX_BITS buckets, so its writes stream (a counting sort on the whole id
    would scatter every row to a random place in memory).  Stable, so the rows of one first id
    keep their scan order; ``_sort_seconds`` then orders their second ids.
    """
    n_particles = max(n_particles, 1)
    spare = np.empty_like(rows)
    chunk_counts = np.empty((SORT_CHUNKS, 1 << RADIX_BITS), dtype=np.int64)
    shift = 0
    while shift == 0 or (n_particles - 1) >> shift:
        _radix_pass(rows, spare, shift, chunk_counts)
        rows, spare = spare, rows
        shift += RADIX_BITS
    _sort_seconds(rows, SORT_CHUNKS)
    return rows


def fitted_grid(positions, cell_size: float) -> UniformGrid:
    """A grid over the bounding box of ``positions``, built: dense when its table has at most
    ``4 N + 4096`` cells, hashed otherwise (so memory stays O(N) for sparse clouds).

    Parameters
    ----------
    positions : ndarray (N, 3) float32 or float64
        Points (m), finite.
    cell_size : float
        Cell edge (m), > 0.
    """
    positions = _checked_positions(positions)
    cell_size = _validate.positive("cell_size", cell_size)
    chunk_bounds = np.empty((16, 6))
    with threads_for(positions.shape[0]):
        if positions.shape[0] == 0 or _bounds(positions, chunk_bounds):
            _validate.points("positions", positions)  # raises, naming the first bad row
            chunk_bounds[:] = 0.0
    low, high = chunk_bounds[:, :3].min(axis=0), chunk_bounds[:, 3:].max(axis=0)
    spans = (high - low) / cell_size
    if spans.max() >= MAX_CELL_COORDINATE:
        raise ConfigError(f"positions span {spans.max():.3g} cells of {cell_size:.3g} m, more than "
                          f"{MAX_CELL_COORDINATE:.3g}: the radius is too small for this domain")
    dims = np.floor(spans).astype(np.int64) + 1
    if float(dims[0]) * float(dims[1]) * float(dims[2]) <= 4 * positions.shape[0] + 4096:
        grid = UniformGrid(cell_size, origin=low, dims=dims)
    else:
        grid = UniformGrid(cell_size, origin=low)
    return grid.build(positions)


def _checked_positions(positions) -> np.ndarray:
    """(N, 3) float32/float64 C-contiguous; finiteness is checked by the kernels that read it."""
    if not isinstance(positions, np.ndarray) or positions.dtype not in _validate.FLOAT_DTYPES \
            or positions.ndim != 2 or positions.shape[1] != 3:
        positions = _validate.points("positions", positions)
    return np.ascontiguousarray(positions)


def grid_pairs(grid: UniformGrid, radius: float) -> np.ndarray:
    """All pairs closer than ``radius`` among the particles of a built grid (see ``pairs``).

    Reads ``grid.sorted_positions``, the positions at the last build.  Needs
    ``grid.cell_size >= radius * (1 + CELL_MARGIN)``.
    """
    radius = _validate.positive("radius", radius)
    if radius * (1.0 + CELL_MARGIN) > grid.cell_size:
        raise ConfigError(f"radius must be <= cell_size / (1 + {CELL_MARGIN:g}) = "
                          f"{grid.cell_size / (1.0 + CELL_MARGIN):.6g} m for this grid (got {_validate.describe(radius)})")
    n = grid.n_particles
    counts = np.empty(n, dtype=np.int64)
    buffer = np.empty(n * PAIR_BUFFER, dtype=np.int64)
    scan = (grid.sorted_positions, radius * radius, grid.origin, grid.inv_cell, grid.dense, grid.dims,
            grid.table_mask, grid.cell_start, grid.sorted_ids, grid.sorted_keys, counts, buffer)
    with threads_for(n):
        if n:
            (_scan_pairs_dense if grid.dense else _scan_pairs_hashed)(*scan)
        offsets = np.empty(n, dtype=np.int64)
        rows = np.empty((_exclusive_prefix_sum(counts, offsets), 2), dtype=np.int64)
        _gather_rows(*scan, offsets, rows)
        return _sort_rows(rows, n)


def pairs(positions, radius: float) -> np.ndarray:
    """All pairs of points closer than ``radius``: ``|x_i - x_j| < radius``.

    ``fitted_grid`` (build) then ``grid_pairs`` (scan) with cells of ``radius * (1 + CELL_MARGIN)``.

    Parameters
    ----------
    positions : array_like (N, 3) float32 or float64
        Points (m), finite.  Distances are computed in float64 from the given values.
    radius : float
        Pair distance (m), > 0.  Pairs at exactly ``radius`` are excluded.

    Returns
    -------
    ndarray (M, 2) int64
        Each pair once as ``(i, j)`` with ``i < j``; rows sorted lexicographically.  The same
        array for any thread count.
    """
    positions = _checked_positions(positions)
    radius = _validate.positive("radius", radius)
    return grid_pairs(fitted_grid(positions, radius * (1.0 + CELL_MARGIN)), radius)


@numba.njit(parallel=True, cache=True)
def _within(positions, px, py, pz, radius2, inside):
    for i in prange(positions.shape[0]):
        dx = positions[i, 0] - px
        dy = positions[i, 1] - py
        dz = positions[i, 2] - pz
        inside[i] = dx * dx + dy * dy + dz * dz < radius2


def query(positions, point, radius: float) -> np.ndarray:
    """Indices of the points closer than ``radius`` to ``point``: ``|x_i - point| < radius``.

    One query touches every point once either way, so this is a parallel scan (building a grid
    would cost more than it saves); kernels that query many points use the neighbour helpers.

    Parameters
    ----------
    positions : array_like (N, 3) float32 or float64
        Points (m), finite.
    point : array_like (3,)
        Query centre (m), finite.
    radius : float
        Query distance (m), > 0.

    Returns
    -------
    ndarray (K,) int64
        Ascending indices.
    """
    positions = _validate.points("positions", positions)
    point = _validate.vector("point", point)
    radius = _validate.positive("radius", radius)
    inside = np.empty(positions.shape[0], dtype=np.bool_)
    with threads_for(positions.shape[0]):
        _within(positions.astype(np.float64, copy=False), point[0], point[1], point[2], radius * radius, inside)
    return np.flatnonzero(inside).astype(np.int64)
