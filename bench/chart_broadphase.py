"""Broad-phase scaling -> docs/img/broadphase_scaling.png.

Seconds per call against N (log-log) for ``physim.grid.pairs`` (build included), SciPy's
``cKDTree(x).query_pairs(r, output_type="ndarray")`` (build included) and an O(N^2) brute force
(a serial Numba double loop over all pairs; up to N = 2x10^4).  Same clouds as
bench/test_broadphase.py: spheres of radius 0.01 m at packing fraction 0.3, pair distance
0.02 m, unsorted.  Each point is the best of a few calls (the machine is shared).  The title
names the threading layer and ``OMP_WAIT_POLICY``: on a machine with more runnable processes than
cores, OpenMP's default spin-waiting makes every parallel region wait for a descheduled thread
(measured here: 200 ms instead of 4 ms per call at N = 3x10^4); ``OMP_WAIT_POLICY=PASSIVE``
avoids that.

Run: ``NUMBA_NUM_THREADS=2 python -m bench.chart_broadphase [--quick]``
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numba  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from tqdm import tqdm  # noqa: E402

from bench.test_broadphase import PAIR_DISTANCE, cloud  # noqa: E402
from physim import grid  # noqa: E402

OUTPUT = Path(__file__).resolve().parent.parent / "docs" / "img" / "broadphase_scaling.png"
BRUTE_FORCE_LIMIT = 20_000


@numba.njit(cache=True, inline="always")
def _close(positions, i, j, radius2):
    dx = positions[j, 0] - positions[i, 0]
    dy = positions[j, 1] - positions[i, 1]
    dz = positions[j, 2] - positions[i, 2]
    return dx * dx + dy * dy + dz * dz < radius2


@numba.njit(cache=True)
def brute_force_pairs(positions, radius):
    """All pairs closer than ``radius`` by testing every pair: count, then fill."""
    n = positions.shape[0]
    radius2 = radius * radius
    total = 0
    for i in range(n):
        for j in range(i + 1, n):
            total += _close(positions, i, j, radius2)
    rows = np.empty((total, 2), dtype=np.int64)
    m = 0
    for i in range(n):
        for j in range(i + 1, n):
            if _close(positions, i, j, radius2):
                rows[m, 0], rows[m, 1] = i, j
                m += 1
    return rows


def best_seconds(function, *args, budget: float = 1.0) -> float:
    """Best of 3 to 5 calls (no more once ``budget`` seconds are spent)."""
    best, spent = math.inf, 0.0
    for call in range(5):
        start = time.perf_counter()
        function(*args)
        elapsed = time.perf_counter() - start
        best, spent = min(best, elapsed), spent + elapsed
        if call >= 2 and spent > budget:
            break
    return best


def main(quick: bool = False) -> Path:
    sizes = [1_000, 3_000, 10_000, 20_000] if quick else [1_000, 3_000, 10_000, 20_000, 100_000, 300_000, 1_000_000]
    grid.pairs(cloud(100), PAIR_DISTANCE)  # load or compile the kernels outside the timing
    brute_force_pairs(cloud(100), PAIR_DISTANCE)
    rows = {"physim.grid.pairs": [], "cKDTree.query_pairs": [], "brute force O(N$^2$)": []}
    for n in tqdm(sizes, desc="broad phase sizes"):
        positions = cloud(n)
        rows["physim.grid.pairs"].append(best_seconds(grid.pairs, positions, PAIR_DISTANCE))
        rows["cKDTree.query_pairs"].append(best_seconds(
            lambda x: cKDTree(x).query_pairs(PAIR_DISTANCE, output_type="ndarray"), positions))
        if n <= BRUTE_FORCE_LIMIT:
            rows["brute force O(N$^2$)"].append(best_seconds(brute_force_pairs, positions, PAIR_DISTANCE))
    figure, axes = plt.subplots(figsize=(7, 4.5))
    for (label, seconds), marker in zip(rows.items(), "osd"):
        axes.loglog(sizes[:len(seconds)], seconds, marker=marker, label=label)
    axes.set_xlabel("spheres N (radius 0.01 m, packing fraction 0.3)")
    axes.set_ylabel("seconds per call (build included)")
    policy = os.environ.get("OMP_WAIT_POLICY", "default")
    axes.set_title(f"All pairs closer than {PAIR_DISTANCE} m: {numba.get_num_threads()} thread(s), "
                   f"{numba.threading_layer()} layer, OMP_WAIT_POLICY={policy}", fontsize=10)
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    figure.tight_layout()
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(OUTPUT, dpi=120)
    plt.close(figure)
    for label, seconds in rows.items():
        print(label, " ".join(f"{n}:{s * 1e3:.2f}ms" for n, s in zip(sizes, seconds)))
    return OUTPUT


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="sizes up to 2x10^4 only")
    main(quick=parser.parse_args().quick)
