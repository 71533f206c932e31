"""Newton's cradle: cost of one 1/60 s step at 50 and 10,000 balls.

Goals (issue #5, 2 threads): 50 balls at least 100x faster than the thesis's 6.5 ms per step
(<= 65 us), and 10,000 balls at >= 60 steps per second.  A Python re-creation of the thesis's
cradle step (Verlet, rod projection, pairwise impulses with position correction, one 3-vector
per ball) runs in the same session as the baseline, so the ratio is measured on this machine too.
The goals are checked on the median step time: the machine is shared, and the mean mostly
measures how often another process took the core.

Run: ``NUMBA_NUM_THREADS=2 python -m pytest bench/test_cradle.py --benchmark-only -o addopts= -s``
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from bench._common import QUICK, assert_goal
from physim.scenes.cradle import NewtonsCradle

FRAME = 1.0 / 60.0
THESIS_MS_50 = 6.5


class ThesisCradle:
    """The thesis's cradle step: Python loop over balls, NumPy 3-vectors, e = 0.98."""

    def __init__(self, n_balls: int, radius: float = 0.2, rod_length: float = 3.2, angle_deg: float = 30.0):
        self.radius, self.length = radius, rod_length
        self.pivots = [np.array([(i - (n_balls - 1) / 2) * 2 * radius, 3.5, 0.0]) for i in range(n_balls)]
        self.positions = [pivot - np.array([0.0, rod_length, 0.0]) for pivot in self.pivots]
        theta = np.radians(angle_deg)
        self.positions[0] = self.pivots[0] + rod_length * np.array([-np.sin(theta), -np.cos(theta), 0.0])
        self.previous = [p.copy() for p in self.positions]
        self.gravity = np.array([0.0, -9.81, 0.0])

    def step(self, dt: float) -> None:
        for i, pivot in enumerate(self.pivots):
            current = self.positions[i]
            new = 2.0 * current - self.previous[i] + self.gravity * dt * dt  # Verlet
            rod = new - pivot
            new = pivot + rod * (self.length / np.linalg.norm(rod))  # rod projection
            self.previous[i], self.positions[i] = current, new
        for i in range(len(self.positions) - 1):  # pairwise impulse + position correction
            a, b = self.positions[i], self.positions[i + 1]
            offset = b - a
            distance = np.linalg.norm(offset)
            if distance < 2 * self.radius:
                normal = offset / distance
                push = 0.5 * (2 * self.radius - distance) * normal
                self.positions[i], self.positions[i + 1] = a - push, b + push
                va = (a - self.previous[i]) / dt
                vb = (b - self.previous[i + 1]) / dt
                relative = np.dot(vb - va, normal)
                if relative < 0:
                    impulse = -(1 + 0.98) * relative / 2 * normal
                    self.previous[i] = self.positions[i] - (va - impulse) * dt
                    self.previous[i + 1] = self.positions[i + 1] - (vb + impulse) * dt


def first_step_seconds(n_balls: int) -> tuple[NewtonsCradle, float]:
    """Build a cradle and time its first step (kernel cache load or compilation)."""
    start = time.perf_counter()
    scene = NewtonsCradle(n_balls=n_balls, lifted=1)
    scene.step(FRAME)
    return scene, time.perf_counter() - start


@pytest.mark.benchmark(group="cradle step, 50 balls")
def test_cradle_50_balls(benchmark):
    scene, compile_seconds = first_step_seconds(50)
    print(f"\ncradle 50 balls: first step (cache load / compile) {compile_seconds:.3f} s")
    benchmark.extra_info.update(size="N=50", thesis_ms=THESIS_MS_50, first_step_seconds=compile_seconds)
    benchmark.pedantic(scene.step, args=(FRAME,), rounds=20 if QUICK else 200, iterations=10, warmup_rounds=1)
    median_us = benchmark.stats.stats.median * 1e6
    print(f"cradle 50 balls: median {median_us:.1f} us, mean {benchmark.stats.stats.mean * 1e6:.1f} us "
          "per 1/60 s step (goal <= 65 us)")
    assert_goal(median_us <= THESIS_MS_50 * 1e3 / 100, f"50 balls: {median_us:.1f} us per step > 65 us")


@pytest.mark.benchmark(group="cradle step, 50 balls")
def test_thesis_style_cradle_50_balls(benchmark):
    baseline = ThesisCradle(50)
    benchmark.extra_info.update(size="N=50", role="baseline", thesis_ms=THESIS_MS_50)
    benchmark.pedantic(baseline.step, args=(FRAME,), rounds=5 if QUICK else 30, iterations=1, warmup_rounds=1)


@pytest.mark.benchmark(group="cradle step, 10000 balls")
def test_cradle_10000_balls(benchmark):
    n_balls = 1000 if QUICK else 10_000
    scene, compile_seconds = first_step_seconds(n_balls)
    for _ in range(60):  # through the first impact, so the timed steps include events
        scene.step(FRAME)
    benchmark.extra_info.update(size=f"N={n_balls}", first_step_seconds=compile_seconds)
    benchmark.pedantic(scene.step, args=(FRAME,), rounds=10 if QUICK else 60, iterations=1, warmup_rounds=1)
    steps_per_second = 1.0 / benchmark.stats.stats.median
    benchmark.extra_info["steps_per_second"] = steps_per_second
    print(f"\ncradle {n_balls} balls: {steps_per_second:.0f} steps/s (goal >= 60)")
    assert_goal(steps_per_second >= 60.0, f"10,000 balls: {steps_per_second:.1f} steps/s < 60")
