"""physim.grid: pairs() against brute force, the build, neighbour helpers, bad input, threads."""

import textwrap

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from physim import ConfigError, grid

from _threads import output_with_threads


def brute_pairs(positions, radius):
    """O(N^2) reference with the same float64 arithmetic: |xi - xj|^2 < radius^2, i < j."""
    x = np.asarray(positions, dtype=np.float64)
    n = x.shape[0]
    rows = [np.zeros((0, 2), dtype=np.int64)]
    for start in range(0, n, 500):  # blocks of rows keep the distance matrix small
        block = x[start:start + 500]
        d2 = np.zeros((len(block), n))
        for k in range(3):  # summed in the kernel's order: x, then y, then z
            d2 = d2 + (block[:, None, k] - x[None, :, k]) ** 2
        i, j = np.nonzero(d2 < radius * radius)
        keep = start + i < j
        rows.append(np.stack([start + i[keep], j[keep]], axis=1).astype(np.int64))
    return np.concatenate(rows)


def assert_pairs_equal(positions, radius):
    result = grid.pairs(positions, radius)
    expected = brute_pairs(positions, radius)
    assert result.dtype == np.int64 and result.shape == (len(expected), 2)
    np.testing.assert_array_equal(result, expected)
    return result


@pytest.mark.parametrize("n", [0, 1, 2, 1000, 10_000])
def test_random_clouds_match_brute_force(n):
    rng = np.random.default_rng(n)
    positions = rng.random((n, 3)) * 2.0 - 1.0
    radius = 0.1 if n <= 1000 else 0.04
    result = assert_pairs_equal(positions, radius)
    if n >= 1000:
        assert len(result) > n // 10  # the case is not vacuous


def test_everything_in_one_cell():
    positions = np.random.default_rng(1).random((300, 3)) * 0.01
    result = assert_pairs_equal(positions, 1.0)
    assert len(result) == 300 * 299 // 2


def test_cell_boundaries_and_exact_distance_are_excluded():
    # points on a lattice of spacing exactly the radius: neighbours at distance == radius
    axis = np.arange(6) * 0.5
    positions = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    assert len(grid.pairs(positions, 0.5)) == 0
    # slightly larger radius: exactly the 3 * 5 * 6 * 6 lattice edges
    result = assert_pairs_equal(positions, 0.5000001)
    assert len(result) == 3 * 5 * 36


def test_duplicate_points():
    positions = np.repeat(np.random.default_rng(2).random((50, 3)), 3, axis=0)
    result = assert_pairs_equal(positions, 0.05)
    assert len(result) >= 50 * 3  # every triple of duplicates pairs up


def test_negative_and_huge_coordinates():
    rng = np.random.default_rng(3)
    positions = rng.random((2000, 3)) * 20.0 - 1e6
    positions[1000:] += 2e6  # second cloud near +1e6 m
    result = assert_pairs_equal(positions, 0.8)
    assert len(result) > 100


def test_two_clusters_far_apart_hashed_and_dense():
    rng = np.random.default_rng(4)
    radius = 0.05
    positions = rng.random((3000, 3))
    positions[1500:, 0] += 1e4 * radius  # a domain 10^4 cells wide
    assert_pairs_equal(positions, radius)
    positions[1500:] += 1e4 * radius  # 10^4 cells wide on every axis: hashed cells
    assert_pairs_equal(positions, radius)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_float32_and_float64_input(dtype):
    positions = np.random.default_rng(5).random((1500, 3)).astype(dtype)
    result = assert_pairs_equal(positions, 0.07)
    assert len(result) > 100


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(0, 60), st.just(3)),
              elements=st.floats(-100.0, 100.0, allow_nan=False, width=32)),
       st.floats(0.01, 50.0))
def test_property_pairs_match_brute_force(positions, radius):
    assert_pairs_equal(positions, radius)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 40), st.integers(0, 2**31), st.floats(0.05, 2.0))
def test_property_query_matches_brute_force(n, seed, radius):
    rng = np.random.default_rng(seed)
    positions = rng.normal(size=(n, 3))
    point = rng.normal(size=3)
    expected = np.flatnonzero(((positions - point) ** 2).sum(axis=1) < radius * radius)
    np.testing.assert_array_equal(grid.query(positions, point, radius), expected)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_positions_rejected(bad):
    positions = np.zeros((10, 3))
    positions[7, 1] = bad
    with pytest.raises(ConfigError, match="positions must be finite.*row 7"):
        grid.pairs(positions, 0.1)
    with pytest.raises(ConfigError, match="row 7"):
        grid.UniformGrid(0.1).build(positions)
    with pytest.raises(ConfigError, match="row 7"):
        grid.UniformGrid(0.1, origin=(0, 0, 0), dims=(4, 4, 4)).build(positions)


@pytest.mark.parametrize("radius", [0.0, -1.0, np.nan, np.inf, "1"])
def test_bad_radius_rejected(radius):
    with pytest.raises(ConfigError, match="radius"):
        grid.pairs(np.zeros((3, 3)), radius)


@pytest.mark.parametrize("shape", [(3,), (4, 2), (2, 3, 3), (5, 4)])
def test_wrong_shape_rejected(shape):
    with pytest.raises(ConfigError, match="shape"):
        grid.pairs(np.zeros(shape), 0.1)


def test_cell_table_too_large_for_memory_rejected():
    with pytest.raises(ConfigError, match="GiB"):
        grid.UniformGrid(0.001, origin=(0, 0, 0), dims=(100_000, 100_000, 100_000))
    with pytest.raises(ConfigError, match="GiB"):
        grid.UniformGrid(0.1, table_size=2**60)
    with pytest.raises(ConfigError, match="too small"):
        grid.pairs(np.array([[0.0, 0, 0], [1e6, 0, 0]]), 1e-9)


def test_build_counting_sort_and_no_reallocation():
    rng = np.random.default_rng(6)
    positions = rng.random((500, 3)) * 4.0
    for g in (grid.UniformGrid(0.5, origin=(0, 0, 0), dims=(8, 8, 8)), grid.UniformGrid(0.5)):
        g.build(positions)
        buffers = [a.ctypes.data for a in (g.cell_start, g.sorted_ids, g.cell_of)]
        g.build(positions[::-1].copy())
        assert buffers == [a.ctypes.data for a in (g.cell_start, g.sorted_ids, g.cell_of)]
        g.build(positions)
        # every slot range holds exactly the particles of its cell, ids ascending
        assert g.cell_start[0] == 0 and g.cell_start[-1] == 500
        assert np.all(np.diff(g.cell_start) >= 0)
        assert sorted(g.sorted_ids) == list(range(500))
        cells = np.repeat(np.arange(len(g.cell_start) - 1), np.diff(g.cell_start))
        np.testing.assert_array_equal(g.cell_of[g.sorted_ids], cells)
        for c in np.flatnonzero(np.diff(g.cell_start) > 1)[:20]:
            assert np.all(np.diff(g.sorted_ids[g.cell_start[c]:g.cell_start[c + 1]]) > 0)
    dense = grid.UniformGrid(0.5, origin=(0, 0, 0), dims=(8, 8, 8)).build(positions)
    expected = np.floor(positions / 0.5).astype(np.int64) @ np.array([64, 8, 1])
    np.testing.assert_array_equal(dense.cell_of, expected)


def test_update_of_moved_particles_equals_a_build():
    # Particles moving within their cell, one cell along any axis, far across the grid, out of
    # it (clamped into the border cells) and into crowded cells, in several rounds: the updated
    # grid must be bitwise the grid a build of the new positions gives.
    rng = np.random.default_rng(11)
    positions = rng.random((400, 3)) * 2.0
    positions[:100] = 0.5 + rng.random((100, 3)) * 0.2  # a crowded corner: long cells to shift past
    updated = grid.UniformGrid(0.25, origin=(0, 0, 0), dims=(8, 8, 8)).build(positions)
    for step in (0.01, 0.25, 3.0, 0.3):
        ids = rng.choice(400, size=60, replace=False)
        positions[ids] += rng.normal(scale=step, size=(60, 3))
        updated.update(positions, ids)
        built = grid.UniformGrid(0.25, origin=(0, 0, 0), dims=(8, 8, 8)).build(positions)
        for name in ("cell_start", "sorted_ids", "sorted_positions", "cell_of"):
            np.testing.assert_array_equal(getattr(updated, name), getattr(built, name), err_msg=name)
    with pytest.raises(ConfigError, match="dense"):
        grid.UniformGrid(0.25).build(positions).update(positions, ids)
    with pytest.raises(ConfigError, match="positions"):
        updated.update(positions[:10].copy(), ids[:1])
    positions[ids[0]] = np.nan
    with pytest.raises(ConfigError, match="finite"):
        updated.update(positions, ids[:1])


def test_permutation_and_inverse():
    rng = np.random.default_rng(7)
    positions = rng.random((300, 3))
    g = grid.UniformGrid(0.2).build(positions)
    ordered = np.empty_like(positions)
    grid.permute(positions, g.sorted_ids, ordered)
    np.testing.assert_array_equal(ordered, positions[g.sorted_ids])
    back = np.empty_like(positions)
    grid.permute(ordered, g.inverse_order(), back)
    np.testing.assert_array_equal(back, positions)


@numba.njit(cache=True)
def _count_dense(positions, radius, origin, inv_cell, dims, cell_start, sorted_ids, out):
    radius2 = radius * radius
    for i in range(positions.shape[0]):
        x, y, z = positions[i, 0], positions[i, 1], positions[i, 2]
        cx, cy, cz = grid.dense_cell(x, y, z, origin, inv_cell, dims)
        found = 0
        for row in range(grid.DENSE_NEIGHBOUR_ROWS):
            start, end = grid.dense_neighbour_range(cx, cy, cz, row, dims, cell_start)
            for slot in range(start, end):
                j = sorted_ids[slot]
                dx = positions[j, 0] - x
                dy = positions[j, 1] - y
                dz = positions[j, 2] - z
                if j != i and dx * dx + dy * dy + dz * dz < radius2:
                    found += 1
        out[i] = found


@numba.njit(cache=True)
def _count_hashed(positions, radius, origin, inv_cell, table_mask, cell_start, sorted_ids, sorted_keys, out):
    radius2 = radius * radius
    for i in range(positions.shape[0]):
        x, y, z = positions[i, 0], positions[i, 1], positions[i, 2]
        cx, cy, cz = grid.hashed_cell(x, y, z, origin, inv_cell)
        found = 0
        for neighbour in range(grid.HASHED_NEIGHBOUR_CELLS):
            start, end, key = grid.hashed_neighbour_range(cx, cy, cz, neighbour, table_mask, cell_start)
            for slot in range(start, end):
                if sorted_keys[slot] != key:
                    continue
                j = sorted_ids[slot]
                dx = positions[j, 0] - x
                dy = positions[j, 1] - y
                dz = positions[j, 2] - z
                if j != i and dx * dx + dy * dy + dz * dz < radius2:
                    found += 1
        out[i] = found


def test_neighbour_helpers_in_a_consumer_kernel():
    rng = np.random.default_rng(8)
    positions = rng.random((800, 3)) * 3.0 - 0.5  # some points outside the dense box: clamped
    radius = 0.2
    d2 = ((positions[:, None] - positions[None]) ** 2).sum(-1)
    expected = (d2 < radius * radius).sum(axis=1) - 1
    out = np.empty(800, dtype=np.int64)
    dense = grid.UniformGrid(radius, origin=(0, 0, 0), dims=(10, 10, 10)).build(positions)
    _count_dense(positions, radius, *dense.arrays, out)
    np.testing.assert_array_equal(out, expected)
    hashed = grid.UniformGrid(radius, table_size=16).build(positions)  # many cells per bucket
    out[:] = -1
    _count_hashed(positions, radius, *hashed.arrays, out)
    np.testing.assert_array_equal(out, expected)


def test_same_output_for_one_and_two_threads():
    script = textwrap.dedent("""
        import hashlib, numpy as np
        from physim import grid
        x = np.random.default_rng(9).random((30000, 3))
        a = grid.pairs(x, 0.03)
        x[15000:] += 1e3
        b = grid.pairs(x, 0.03)
        print(hashlib.sha256(a.tobytes() + b.tobytes()).hexdigest(), len(a), len(b))
    """)
    digests = []
    for threads in (1, 2):
        digests.append(output_with_threads(script, threads).split())
    assert digests[0] == digests[1]
    assert int(digests[0][1]) > 1000


def test_grid_pairs_on_a_callers_grid_with_points_outside_the_box():
    rng = np.random.default_rng(10)
    positions = rng.random((1200, 3)) * 3.0 - 1.0  # a third of the points outside the [0, 1]^3 box
    box = grid.UniformGrid(0.1001, origin=(0, 0, 0), dims=(10, 10, 10)).build(positions)
    np.testing.assert_array_equal(grid.grid_pairs(box, 0.1), brute_pairs(positions, 0.1))
    hashed = grid.UniformGrid(0.1001).build(positions)
    np.testing.assert_array_equal(grid.grid_pairs(hashed, 0.1), brute_pairs(positions, 0.1))
    with pytest.raises(ConfigError, match="radius must be <="):
        grid.grid_pairs(box, 0.1001)


def test_points_exactly_on_and_next_to_cell_boundaries():
    # cell edge 0.5 m exactly: coordinates on the boundaries, and one ulp-ish either side of them
    rng = np.random.default_rng(11)
    base = rng.integers(0, 6, size=(600, 3)) * 0.5
    offsets = rng.choice([0.0, 1e-12, -1e-12, 0.2, -0.2], size=(600, 3))
    positions = base + offsets
    box = grid.UniformGrid(0.5, origin=(0, 0, 0), dims=(6, 6, 6)).build(positions)
    radius = 0.5 / (1 + grid.CELL_MARGIN)
    result = grid.grid_pairs(box, radius)
    np.testing.assert_array_equal(result, brute_pairs(positions, radius))
    assert len(result) > 600
    assert_pairs_equal(positions, radius)
