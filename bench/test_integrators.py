"""Integrator benchmarks: one symplectic-Euler step of 10^6 particles under uniform gravity.

Rows (same session, ``NUMBA_NUM_THREADS=2`` in ``make bench``'s first run):

* ``numpy``: the baseline ``v += g*dt; x += v*dt`` on the same (N, 3) float64 arrays;
* ``physim``: ``METHODS["symplectic_euler"].step`` with an ``accel`` that fills the (N, 3)
  acceleration array (the generic path every scene uses: accel writes, then the update loop),
  once with a parallel accel and once with a serial one;
* ``physim symplectic_euler_uniform``: the fused kernel for a uniform field (no acceleration
  array, one pass over x and v; bitwise the generic result);
* ``x.copy()``: the memory-bandwidth reference.

Each row carries its effective bandwidth (bytes the algorithm reads + writes, per second) in
``extra_info``.  The goal, >= 2x faster than NumPy, is asserted in the 2-thread run for the
fused kernel, on the median ratio of back-to-back (numpy, physim) pairs, which a shared
machine's changing load distorts less than a ratio of two separately measured means (both are
reported).  Why not on the generic path: measured at 2 threads it was 3.8x NumPy in a quieter
moment (standalone script, best of 20) but 0.9-1.7x with ~7 other busy processes on the 2 cores, where the extra
pass that writes and re-reads the acceleration array and the wait for the slower thread weigh
most; the fused kernel measured 3.5-4.1x there.  Compile time of every kernel with a cold Numba
cache is measured in a fresh subprocess and printed (the warm start: bench/test_startup.py).

Bytes per step (N particles, 24 bytes per (3,) float64 row):
  numpy   v += g dt (read v, write v), v dt (read v, write a temporary), x += t (read x and t,
          write x): 7 x 24 N
  physim  accel writes a; the loop reads a, v, x and writes v, x: 6 x 24 N
  fused   read v, x, write v, x: 4 x 24 N
  copy    read x, write the copy: 2 x 24 N
"""

from __future__ import annotations

import time

import numba
import numpy as np
import pytest
from numba import prange

from bench._common import QUICK, assert_goal, run_script
from physim.integrators import METHODS, coefficients, symplectic_euler_uniform

N = 10 ** 5 if QUICK else 10 ** 6
DT = 1.0 / 60.0
GRAVITY = np.array([0.0, -9.81, 0.0])
GROUP = "integrators: one symplectic Euler step under uniform gravity"
ROW_BYTES = 24
MEASURED: dict[str, float] = {}  # mean seconds per row, for the ratio and the bandwidth columns


@numba.njit(cache=True)
def gravity_serial(x, v, t, out, gravity):
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = gravity[k]


@numba.njit(cache=True, parallel=True)
def gravity_parallel(x, v, t, out, gravity):
    for i in prange(x.shape[0]):
        for k in range(3):
            out[i, k] = gravity[k]


@pytest.fixture
def state():
    rng = np.random.default_rng(0)
    return rng.standard_normal((N, 3)), rng.standard_normal((N, 3))


def _record(benchmark, name: str, bytes_moved: int) -> float:
    seconds = benchmark.stats.stats.mean
    MEASURED[name] = seconds
    benchmark.extra_info["size"] = f"N={N}"
    benchmark.extra_info["bandwidth_GBps"] = round(bytes_moved / seconds / 1e9, 2)
    print(f"\n{name}: {seconds * 1e3:.3f} ms, {bytes_moved / seconds / 1e9:.1f} GB/s effective "
          f"({numba.get_num_threads()} threads)")
    return seconds


def test_copy_bandwidth_reference(benchmark, state):
    x, _ = state
    benchmark.group = "integrators: memory bandwidth reference"
    benchmark.extra_info["role"] = "baseline"
    benchmark.pedantic(x.copy, rounds=30, iterations=1, warmup_rounds=2)
    _record(benchmark, "copy", 2 * ROW_BYTES * N)


def _numpy_step(x, v):
    v += GRAVITY * DT
    x += v * DT


def test_numpy_baseline(benchmark, state):
    x, v = state
    benchmark.group = GROUP
    benchmark.extra_info["role"] = "baseline"
    benchmark.pedantic(_numpy_step, args=(x, v), rounds=30, iterations=1, warmup_rounds=2)
    _record(benchmark, "numpy", 7 * ROW_BYTES * N)


def _interleaved_ratio(step, x, v, rounds: int = 40) -> float:
    """Median over rounds of (numpy time / physim time), the two timed back to back.

    On a shared machine the load changes from second to second; timing the pair together makes
    each ratio see the same load, which the ratio of two separately measured means does not.
    """
    ratios = []
    for _ in range(rounds):
        start = time.perf_counter()
        _numpy_step(x, v)
        middle = time.perf_counter()
        step()
        ratios.append((middle - start) / (time.perf_counter() - middle))
    return float(np.median(ratios))


@pytest.mark.parametrize("accel", [gravity_parallel, gravity_serial], ids=["parallel_accel", "serial_accel"])
def test_physim_symplectic_euler(benchmark, state, accel):
    """The generic path; its ratio to numpy is reported, the goal is checked on the fused kernel."""
    x, v = state
    integrator = METHODS["symplectic_euler"]
    work, count = integrator.workspace(x)
    c = coefficients(DT, x.dtype)
    args = (GRAVITY,)
    benchmark.group = GROUP
    benchmark.pedantic(integrator.step, args=(accel, args, x, v, 0.0, c, work, count), rounds=30,
                       iterations=1, warmup_rounds=2)  # the warm-up rounds compile
    seconds = _record(benchmark, f"physim {accel.__name__}", 6 * ROW_BYTES * N)
    if "copy" in MEASURED:
        benchmark.extra_info["copy_bandwidth_GBps"] = round(2 * ROW_BYTES * N / MEASURED["copy"] / 1e9, 2)
    ratio = _interleaved_ratio(lambda: integrator.step(accel, args, x, v, 0.0, c, work, count), x, v)
    benchmark.extra_info["speedup_vs_numpy_interleaved"] = round(ratio, 2)
    means = f", {MEASURED['numpy'] / seconds:.2f}x from the means" if "numpy" in MEASURED else ""
    print(f"physim {accel.__name__} is {ratio:.2f}x faster than numpy (median of interleaved pairs{means})")


def test_physim_symplectic_euler_uniform(benchmark, state):
    """The fused uniform-field kernel (one pass over x and v): the goal, >= 2x numpy."""
    x, v = state
    c = coefficients(DT, x.dtype)
    benchmark.group = GROUP
    benchmark.pedantic(symplectic_euler_uniform, args=(x, v, GRAVITY, c), rounds=30, iterations=1, warmup_rounds=2)
    seconds = _record(benchmark, "physim symplectic_euler_uniform", 4 * ROW_BYTES * N)
    ratio = _interleaved_ratio(lambda: symplectic_euler_uniform(x, v, GRAVITY, c), x, v)
    benchmark.extra_info["speedup_vs_numpy_interleaved"] = round(ratio, 2)
    means = f", {MEASURED['numpy'] / seconds:.2f}x from the means" if "numpy" in MEASURED else ""
    print(f"physim symplectic_euler_uniform is {ratio:.2f}x faster than numpy (median of interleaved pairs{means})")
    assert_goal(ratio >= 2.0, f"symplectic Euler step only {ratio:.2f}x faster than numpy (goal 2x)")


COMPILE_SCRIPT = """
import json, time
import numpy as np
from physim import integrate
from physim.integrators import METHODS
from physim.problems import HarmonicOscillator
problem = HarmonicOscillator(1.0)
x0, v0 = problem.initial_state()
seconds = {}
for parallel in (False, True):
    for method in METHODS:
        start = time.perf_counter()
        integrate(method, x0, v0, problem.accel, 0.01, 1, args=problem.args, parallel=parallel)
        first = time.perf_counter() - start
        start = time.perf_counter()
        integrate(method, x0, v0, problem.accel, 0.01, 1, args=problem.args, parallel=parallel)
        seconds[f"{method}{'_parallel' if parallel else ''}"] = round(first - (time.perf_counter() - start), 3)
print(json.dumps(seconds))
"""

def test_compile_time_cold_cache(benchmark):
    """First-call compile seconds of each kernel in a fresh process with an empty Numba cache."""
    benchmark.group = "integrators: compile and import"
    results = {}

    def compile_all():
        results.update(run_script(COMPILE_SCRIPT, empty_cache=True))

    benchmark.pedantic(compile_all, rounds=1, iterations=1, warmup_rounds=0)
    benchmark.extra_info["size"] = "6 methods, serial + parallel"
    benchmark.extra_info["compile_seconds"] = results
    print("\ncold-cache compile seconds:", results, f"total {sum(results.values()):.1f} s")
