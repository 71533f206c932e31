"""Granular box: cost of one 1/60 s step (substeps included).

Goals (issue #4, 2 threads):

* the thesis's default, 2000 particles poured, ``"pbd"``, with every particle-particle contact
  the thesis lacked: at least 50x faster than its 57 ms per step, i.e. <= 1.1 ms;
* 32,768 prefilled particles settled in the box: >= 60 steps/s (<= 16.7 ms per step).

A Python re-creation of the thesis's step (one loop over particles, NumPy 3-vectors, AB2, walls,
cylinders and emitter only, no particle contacts) runs in the same session as the baseline.  The
goals are checked on the median step time (the machine is shared).

Run: ``NUMBA_NUM_THREADS=2 python -m pytest bench/test_granular.py --benchmark-only -o addopts= -s``
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from bench._common import QUICK, assert_goal
from physim.scenes.granular import Granular

FRAME = 1.0 / 60.0
THESIS_MS_2000 = 57.0


class ThesisGranular:
    """The thesis's granular step: Python loop over particles, AB2, no particle contacts."""

    def __init__(self, n_particles: int, radius: float = 0.05, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.radius = radius
        self.positions = [np.array([0.0, 3.5, 0.0]) + rng.uniform(-1.5, 1.5, 3) * np.array([1, 0.9, 1])
                          for _ in range(n_particles)]
        self.velocities = [np.zeros(3) for _ in range(n_particles)]
        self.previous_accelerations = [None] * n_particles
        self.gravity = np.array([0.0, -9.81, 0.0])
        self.cylinders = [(np.array([-1.0, 1.2, 0.0]), np.array([1.0, 1.2, 0.0])),
                          (np.array([0.0, 2.2, -0.9]), np.array([0.0, 2.2, 0.9]))]
        self.low, self.high = np.array([-2.0, 0.0, -2.0]) + radius, np.array([2.0, 4.0, 2.0]) - radius

    def step(self, dt: float) -> None:
        for i in range(len(self.positions)):
            x, v = self.positions[i], self.velocities[i]
            a = self.gravity
            previous = self.previous_accelerations[i]
            if previous is None:
                x, v = x + dt * v, v + dt * a
            else:
                x, v = x + dt * v, v + dt * (1.5 * a - 0.5 * previous)
            self.previous_accelerations[i] = a
            for a_end, b_end in self.cylinders:
                axis = b_end - a_end
                t = np.clip(np.dot(x - a_end, axis) / np.dot(axis, axis), 0.0, 1.0)
                offset = x - (a_end + t * axis)
                distance = np.linalg.norm(offset)
                if 0.0 < distance < 0.2 + self.radius:
                    normal = offset / distance
                    x = x + (0.2 + self.radius - distance) * normal
                    v = v - 1.3 * np.dot(v, normal) * normal * (np.dot(v, normal) < 0)
            clamped = np.clip(x, self.low, self.high)
            v = np.where(clamped != x, -0.3 * v, v)
            self.positions[i], self.velocities[i] = clamped, v


def pour(n_particles: int) -> tuple[Granular, float]:
    """A scene poured until every particle is out (the stream still landing); first-step seconds."""
    start = time.perf_counter()
    scene = Granular(n_particles=n_particles, emitter_rate=150.0)
    scene.step(FRAME)
    first = time.perf_counter() - start
    while scene.positions.shape[0] < n_particles:
        scene.step(FRAME)
    return scene, first


@pytest.mark.benchmark(group="granular step, 2000 particles")
def test_granular_2000_particles_pbd(benchmark):
    scene, first = pour(2000)
    print(f"\ngranular 2000 pbd: first step (cache load / compile) {first:.2f} s")
    benchmark.extra_info.update(size="N=2000", thesis_ms=THESIS_MS_2000, first_step_seconds=first)
    benchmark.pedantic(scene.step, args=(FRAME,), rounds=20 if QUICK else 120, iterations=1, warmup_rounds=1)
    median_ms = benchmark.stats.stats.median * 1e3
    print(f"granular 2000 pbd: median {median_ms:.3f} ms per 1/60 s step (goal <= 1.14 ms = 57 ms / 50)")
    assert_goal(median_ms <= THESIS_MS_2000 / 50, f"2000 particles: {median_ms:.3f} ms per step > 1.14 ms")


@pytest.mark.benchmark(group="granular step, 2000 particles")
def test_thesis_style_granular_2000_particles(benchmark):
    baseline = ThesisGranular(2000)
    benchmark.extra_info.update(size="N=2000", role="baseline", thesis_ms=THESIS_MS_2000)
    benchmark.pedantic(baseline.step, args=(FRAME,), rounds=3 if QUICK else 10, iterations=1, warmup_rounds=1)


#: Simulated seconds the 32,768 block settles before it is timed: it collapses, comes to rest
#: and falls asleep within about 5 s (98% asleep); the rest and the awake fraction at the start of
#: the timing are recorded in extra_info.
SETTLE_SECONDS = 8.0


@pytest.mark.benchmark(group="granular step, 32768 settled")
def test_granular_32768_settled(benchmark):
    n_particles = 4096 if QUICK else 32_768
    start = time.perf_counter()
    scene = Granular(n_particles=n_particles, prefill=True)
    scene.step(FRAME)
    first = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(int(SETTLE_SECONDS / FRAME)):  # let the block collapse, come to rest and sleep
        scene.step(FRAME)
    settle = time.perf_counter() - start
    awake = float(np.mean(scene.state.asleep[:n_particles] == 0))
    kinetic = scene.energy()["kinetic"] / n_particles
    benchmark.extra_info.update(size=f"N={n_particles}", first_step_seconds=first, settle_seconds=SETTLE_SECONDS,
                                settle_wall_seconds=settle, awake_fraction=awake,
                                kinetic_energy_per_particle=kinetic)
    print(f"\ngranular {n_particles}: settled {SETTLE_SECONDS:g} s in {settle:.1f} s wall, {awake:.1%} awake, "
          f"{kinetic:.2e} J per particle")
    benchmark.pedantic(scene.step, args=(FRAME,), rounds=10 if QUICK else 60, iterations=1, warmup_rounds=1)
    steps_per_second = 1.0 / benchmark.stats.stats.median
    benchmark.extra_info["steps_per_second"] = steps_per_second
    print(f"granular {n_particles} settled: {steps_per_second:.1f} steps/s (goal >= 60)")
    assert kinetic < 1e-4, f"the block is not at rest: {kinetic:.2e} J per particle"
    assert_goal(steps_per_second >= 60.0, f"32,768 settled: {steps_per_second:.1f} steps/s < 60")
