"""Cloth: cost of one 1/60 s frame, and the springs model against NVIDIA Warp and Taichi on CPU.

Goals (issue #6, 2 threads):

* 40x40 flag, xpbd, no self-collision: <= 0.5 ms per frame (the thesis: 419 ms on this machine);
* 128x128 flag, xpbd, self-collision on, default substeps: >= 60 frames per second;
* the problem of Warp's ``examples/benchmarks/benchmark_cloth.py`` (dim x dim particles 0.1 m
  apart, stretch, shear and bend springs ke = 1000 N/m, kd = 10 N s/m, 0.1 kg each, the two
  corners of the first row pinned, 16 semi-implicit Euler substeps per 1/60 s frame, no ground)
  at dim 32, 64, 128: physim's ``model="springs"`` at least 2x faster than Warp's CPU back end at
  128.  Warp and Taichi (the ``peers`` extra) run the same problem in the same session when they
  are installed, with kernels written here after the ones Warp ships: per spring a Hooke plus
  dashpot force scattered with atomics, then per particle a semi-implicit Euler step (float32,
  as there).  physim runs float64 and adds each spring's force to both its ends row by row, one
  block of rows per thread (no atomics).

The goals are checked on the median frame time (the machine is shared).  Run:
``NUMBA_NUM_THREADS=2 python -m pytest bench/test_cloth.py --benchmark-only -o addopts= -s``
"""

from __future__ import annotations

import time

import numba
import numpy as np
import pytest

from bench._common import QUICK, assert_goal
from physim.scenes import Cloth
from physim.scenes.cloth import grid_topology

FRAME = 1.0 / 60.0
THESIS_MS_40 = 419.0
WARP_SUBSTEPS = 16
WARP_DIMS = (32,) if QUICK else (32, 64, 128)


def first_frame(**kwargs) -> tuple[Cloth, float]:
    """Build a cloth and time its first frame (kernel cache load or compilation)."""
    start = time.perf_counter()
    scene = Cloth(**kwargs)
    scene.step(FRAME)
    return scene, time.perf_counter() - start


@pytest.mark.benchmark(group="cloth frame, 40x40 xpbd")
def test_flag_40x40_xpbd(benchmark):
    scene, compile_seconds = first_frame(nx=40, ny=40, spacing=0.1, pole_height=5.0, self_collision=False)
    for _ in range(30):  # let the flag unfold into the wind first
        scene.step(FRAME)
    print(f"\ncloth 40x40 xpbd: first frame (cache load / compile) {compile_seconds:.3f} s")
    benchmark.extra_info.update(size="40x40", substeps=scene.params["substeps"], thesis_ms=THESIS_MS_40,
                                first_step_seconds=compile_seconds)
    before = list(scene.model.workers.chosen)
    benchmark.pedantic(scene.step, args=(FRAME,), rounds=20 if QUICK else 200, iterations=1, warmup_rounds=1)
    one, shared = (after - start for after, start in zip(scene.model.workers.chosen, before))
    benchmark.extra_info.update(frames_on_all_threads=shared / (one + shared))
    median_ms = benchmark.stats.stats.median * 1e3
    print(f"cloth 40x40 xpbd: median {median_ms:.3f} ms per frame ({scene.params['substeps']} substeps; "
          f"goal <= 0.5 ms; thesis {THESIS_MS_40:g} ms, {THESIS_MS_40 / median_ms:.0f}x); "
          f"{shared / (one + shared):.0%} of the frames shared by {numba.get_num_threads()} threads")
    assert_goal(median_ms <= 0.5, f"40x40 xpbd: {median_ms:.3f} ms per frame > 0.5 ms")


@pytest.mark.benchmark(group="cloth frame, 128x128 xpbd + self-collision")
def test_flag_128x128_self_collision(benchmark):
    n = 48 if QUICK else 128
    scene, compile_seconds = first_frame(nx=n, ny=n, spacing=3.8 / (n - 1), pole_height=5.0)
    for _ in range(30):
        scene.step(FRAME)
    print(f"\ncloth {n}x{n} xpbd + self-collision: first frame {compile_seconds:.3f} s")
    benchmark.extra_info.update(size=f"{n}x{n}", substeps=scene.params["substeps"],
                                first_step_seconds=compile_seconds)
    benchmark.pedantic(scene.step, args=(FRAME,), rounds=5 if QUICK else 40, iterations=1, warmup_rounds=1)
    fps = 1.0 / benchmark.stats.stats.median
    print(f"cloth {n}x{n} xpbd + self-collision: median {1e3 / fps:.2f} ms per frame, {fps:.1f} frames/s "
          "(goal >= 60)")
    assert_goal(fps >= 60.0, f"128x128 with self-collision: {fps:.1f} frames/s < 60")


# ----------------------------------------------------------------------------------------------
# Warp's cloth benchmark problem
# ----------------------------------------------------------------------------------------------

def warp_problem(dim: int) -> Cloth:
    """physim's springs model on Warp's problem (see the module docstring)."""
    return Cloth(nx=dim, ny=dim, spacing=0.1, areal_density=10.0, model="springs", integrator="symplectic_euler",
                 substeps=WARP_SUBSTEPS, stiffness=1000.0, damping=10.0, layout="sheet", pinned="corners",
                 ground=False, air_density=0.0, self_collision=False)


def warp_arrays(dim: int):
    """The same particles and springs as float32 arrays for the peers: x, inv_mass, pairs, rest."""
    scene = warp_problem(dim)
    pairs, _, _ = grid_topology(dim, dim)
    x = scene.positions.astype(np.float32)
    rest = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1).astype(np.float32)
    return x, scene.model.inv_mass.astype(np.float32), pairs.astype(np.int32), rest


_PHYSIM_MS: dict[int, float] = {}
_PEER_MS: dict[tuple[str, int], float] = {}


@pytest.mark.parametrize("dim", WARP_DIMS)
@pytest.mark.benchmark(group="cloth springs, Warp's problem")
def test_warp_problem_physim(benchmark, dim):
    start = time.perf_counter()
    scene = warp_problem(dim)
    scene.step(FRAME)
    compile_seconds = time.perf_counter() - start
    print(f"\nphysim springs dim {dim}: first frame (compile) {compile_seconds:.3f} s")
    benchmark.extra_info.update(size=f"{dim}x{dim}", substeps=WARP_SUBSTEPS, first_step_seconds=compile_seconds)
    benchmark.pedantic(scene.step, args=(FRAME,), rounds=10 if QUICK else 60, iterations=1, warmup_rounds=1)
    _PHYSIM_MS[dim] = benchmark.stats.stats.median * 1e3
    print(f"physim springs dim {dim}: median {_PHYSIM_MS[dim]:.3f} ms per frame")


def _warp_runner(dim: int):
    wp = pytest.importorskip("warp")
    wp.config.quiet = True
    wp.init()

    @wp.kernel
    def spring_forces(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), pairs: wp.array(dtype=int),
                      rest: wp.array(dtype=float), ke: float, kd: float, f: wp.array(dtype=wp.vec3)):
        k = wp.tid()
        i = pairs[2 * k]
        j = pairs[2 * k + 1]
        d = x[i] - x[j]
        length = wp.length(d)
        direction = d / length
        force = direction * (ke * (length - rest[k]) + kd * wp.dot(direction, v[i] - v[j]))
        wp.atomic_sub(f, i, force)
        wp.atomic_add(f, j, force)

    @wp.kernel
    def integrate(x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), f: wp.array(dtype=wp.vec3),
                  w: wp.array(dtype=float), h: float):
        i = wp.tid()
        g = wp.vec3(0.0, 0.0, 0.0)
        if w[i] > 0.0:
            g = wp.vec3(0.0, -9.81, 0.0)
        v1 = v[i] + (f[i] * w[i] + g) * h
        x[i] = x[i] + v1 * h
        v[i] = v1
        f[i] = wp.vec3(0.0, 0.0, 0.0)

    x0, inv_mass, pairs, rest = warp_arrays(dim)
    device = "cpu"
    x = wp.array(x0, dtype=wp.vec3, device=device)
    v = wp.zeros(len(x0), dtype=wp.vec3, device=device)
    f = wp.zeros(len(x0), dtype=wp.vec3, device=device)
    w = wp.array(inv_mass, dtype=float, device=device)
    flat_pairs = wp.array(pairs.reshape(-1), dtype=int, device=device)
    rest_lengths = wp.array(rest, dtype=float, device=device)
    h = FRAME / WARP_SUBSTEPS

    def frame():
        for _ in range(WARP_SUBSTEPS):
            wp.launch(spring_forces, dim=len(rest), inputs=[x, v, flat_pairs, rest_lengths, 1000.0, 10.0, f],
                      device=device)
            wp.launch(integrate, dim=len(x0), inputs=[x, v, f, w, h], device=device)
        return x.numpy()

    return frame


def _taichi_runner(dim: int):
    ti = pytest.importorskip("taichi")
    ti.init(arch=ti.cpu, default_fp=ti.f32, log_level=ti.ERROR)
    x0, inv_mass, pairs, rest = warp_arrays(dim)
    n, m = len(x0), len(rest)
    x = ti.Vector.field(3, dtype=ti.f32, shape=n)
    v = ti.Vector.field(3, dtype=ti.f32, shape=n)
    f = ti.Vector.field(3, dtype=ti.f32, shape=n)
    w = ti.field(ti.f32, shape=n)
    ends = ti.field(ti.i32, shape=2 * m)
    rest_lengths = ti.field(ti.f32, shape=m)
    x.from_numpy(x0)
    w.from_numpy(inv_mass)
    ends.from_numpy(pairs.reshape(-1))
    rest_lengths.from_numpy(rest)

    @ti.kernel
    def spring_forces():
        for k in range(m):
            i, j = ends[2 * k], ends[2 * k + 1]
            d = x[i] - x[j]
            length = d.norm()
            direction = d / length
            force = direction * (1000.0 * (length - rest_lengths[k]) + 10.0 * direction.dot(v[i] - v[j]))
            f[i] -= force
            f[j] += force

    step_size = ti.field(ti.f32, shape=())  # a field: this module's string annotations would hide ti.f32
    step_size[None] = FRAME / WARP_SUBSTEPS

    @ti.kernel
    def integrate():
        h = step_size[None]
        for i in range(n):
            g = ti.Vector([0.0, 0.0, 0.0])
            if w[i] > 0.0:
                g = ti.Vector([0.0, -9.81, 0.0])
            v1 = v[i] + (f[i] * w[i] + g) * h
            x[i] += v1 * h
            v[i] = v1
            f[i] = ti.Vector([0.0, 0.0, 0.0])

    def frame():
        for _ in range(WARP_SUBSTEPS):
            spring_forces()
            integrate()
        return x.to_numpy()

    return frame


@pytest.mark.parametrize("dim", WARP_DIMS)
@pytest.mark.parametrize("peer", ["warp", "taichi"])
@pytest.mark.benchmark(group="cloth springs, Warp's problem")
def test_warp_problem_peer(benchmark, peer, dim):
    start = time.perf_counter()
    frame = (_warp_runner if peer == "warp" else _taichi_runner)(dim)
    frame()
    compile_seconds = time.perf_counter() - start
    print(f"\n{peer} cpu dim {dim}: first frame (compile) {compile_seconds:.3f} s")
    benchmark.extra_info.update(size=f"{dim}x{dim}", role="peer", substeps=WARP_SUBSTEPS,
                                first_step_seconds=compile_seconds)
    benchmark.pedantic(frame, rounds=10 if QUICK else 60, iterations=1, warmup_rounds=1)
    _PEER_MS[(peer, dim)] = benchmark.stats.stats.median * 1e3
    print(f"{peer} cpu dim {dim}: median {_PEER_MS[(peer, dim)]:.3f} ms per frame")
    if dim in _PHYSIM_MS:
        ratio = _PEER_MS[(peer, dim)] / _PHYSIM_MS[dim]
        benchmark.extra_info["peer_over_physim"] = ratio
        print(f"{peer} / physim at dim {dim}: {ratio:.2f}x")
        if peer == "warp" and dim == 128:
            assert_goal(ratio >= 2.0, f"physim springs only {ratio:.2f}x faster than Warp CPU at 128 (goal 2x)")
