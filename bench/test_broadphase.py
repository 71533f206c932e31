"""Broad phase: ``physim.grid.pairs`` against ``scipy.spatial.cKDTree.query_pairs``.

Both get the same unsorted cloud and include their build (grid: bounds, cells, counting sort;
cKDTree: the tree) in the timing.  N spheres of radius 0.01 m fill a cube at packing fraction
0.3; a pair is two centres closer than r = 2 * radius = 0.02 m.  The pair sets are asserted
equal.  Goal (issue #3, 2 threads): physim at least 6x faster than cKDTree at N = 10^5 and 10^6.
The build/scan split of ``pairs`` (``fitted_grid`` vs ``grid_pairs``) is printed and stored in
``extra_info``.

Run: ``NUMBA_NUM_THREADS=2 python -m pytest bench/test_broadphase.py --benchmark-only -o addopts= -s``
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.spatial import cKDTree

from bench._common import QUICK, assert_goal
from physim import grid

SPHERE_RADIUS = 0.01
PAIR_DISTANCE = 2 * SPHERE_RADIUS
PACKING_FRACTION = 0.3
SIZES = [10_000, 30_000] if QUICK else [10_000, 100_000, 1_000_000]
GOAL_RATIO, GOAL_FROM = 6.0, 100_000
ROUNDS = {10_000: 30, 30_000: 15, 100_000: 10, 1_000_000: 5}

_kdtree_seconds: dict[int, float] = {}


def cloud(n: int, seed: int = 0) -> np.ndarray:
    """``n`` uniform random centres (m) in the cube holding them at the packing fraction."""
    side = (n * 4.0 / 3.0 * math.pi * SPHERE_RADIUS ** 3 / PACKING_FRACTION) ** (1.0 / 3.0)
    return np.random.default_rng(seed).random((n, 3)) * side


def kdtree_pairs(positions: np.ndarray) -> np.ndarray:
    return cKDTree(positions).query_pairs(PAIR_DISTANCE, output_type="ndarray")


def sorted_rows(rows: np.ndarray) -> np.ndarray:
    rows = np.sort(rows, axis=1)
    return rows[np.lexsort((rows[:, 1], rows[:, 0]))]


def best_of(function, *args, repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function(*args)
        best = min(best, time.perf_counter() - start)
    return best


@pytest.mark.parametrize("n", SIZES)
def test_ckdtree_pairs(benchmark, n):
    benchmark.group = f"broad phase pairs, N={n}"
    positions = cloud(n)
    benchmark.extra_info.update(size=f"N={n}", role="peer", pair_distance_m=PAIR_DISTANCE)
    found = benchmark.pedantic(kdtree_pairs, args=(positions,), rounds=ROUNDS[n], warmup_rounds=1)
    assert len(found) > n // 2  # ~1.2 pairs per sphere at this packing fraction
    _kdtree_seconds[n] = benchmark.stats.stats.median


@pytest.mark.parametrize("n", SIZES)
def test_grid_pairs(benchmark, n):
    benchmark.group = f"broad phase pairs, N={n}"
    start = time.perf_counter()
    grid.pairs(cloud(1000, seed=1), PAIR_DISTANCE)
    first_call = time.perf_counter() - start
    print(f"\ngrid.pairs: first call (kernel cache load / compile) {first_call:.3f} s")
    positions = cloud(n)
    found = benchmark.pedantic(grid.pairs, args=(positions, PAIR_DISTANCE), rounds=ROUNDS[n], warmup_rounds=1)
    np.testing.assert_array_equal(found, sorted_rows(kdtree_pairs(positions)))
    cell_size = PAIR_DISTANCE * (1.0 + grid.CELL_MARGIN)
    build = best_of(grid.fitted_grid, positions, cell_size)
    built = grid.fitted_grid(positions, cell_size)
    scan = best_of(grid.grid_pairs, built, PAIR_DISTANCE)
    seconds = benchmark.stats.stats.median
    kdtree = _kdtree_seconds.get(n) or best_of(kdtree_pairs, positions)
    ratio = kdtree / seconds
    benchmark.extra_info.update(size=f"N={n}", pairs=len(found), build_seconds=build, scan_seconds=scan,
                                kdtree_seconds=kdtree, speedup_vs_kdtree=ratio, first_call_seconds=first_call)
    print(f"grid.pairs N={n}: {seconds * 1e3:.2f} ms (build {build * 1e3:.2f} ms + scan {scan * 1e3:.2f} ms, "
          f"{len(found)} pairs); cKDTree {kdtree * 1e3:.2f} ms; {ratio:.1f}x")
    if n >= GOAL_FROM:
        assert_goal(ratio >= GOAL_RATIO, f"N={n}: grid.pairs only {ratio:.1f}x faster than cKDTree (goal 6x)")
