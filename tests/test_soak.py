"""Soak runs: each default scene for 60 simulated seconds and for 10 minutes (marked slow).

At the end: no divergence (a step would have raised), energy within the scene's bound, and the
scene's geometric promise still kept (containment, no pass-through, rods of fixed length).
"""

import numpy as np
import pytest

from physim.scenes import NewtonsCradle

DT = 1.0 / 60.0
DURATIONS = [pytest.param(60.0, id="60s"), pytest.param(600.0, id="10min", marks=pytest.mark.slow)]


def run(scene, seconds):
    for _ in range(int(round(seconds / DT))):
        scene.step(DT)
    return scene


@pytest.mark.parametrize("seconds", DURATIONS)
def test_cradle_soak(seconds):
    cradle = NewtonsCradle()
    start = cradle.energy()["total"]
    run(cradle, seconds)
    assert abs(cradle.energy()["total"] - start) <= 1e-3 * start  # e = 1: energy kept
    model = cradle.model
    count = len(model.pivots)
    pivots = np.column_stack([model.pivots, np.full(count, model.pivot_height), np.zeros(count)])
    rods = np.linalg.norm(cradle.positions - pivots, axis=1)
    np.testing.assert_allclose(rods, model.length, rtol=1e-12)  # rods never stretch
    gaps = np.diff(cradle.positions[:, 0])
    assert np.all(gaps >= 2 * cradle.model.radius * (1 - 1e-6))  # balls never pass into each other


@pytest.mark.parametrize("seconds", DURATIONS)
def test_granular_soak(seconds):
    from physim.scenes import Granular

    box = run(Granular(), seconds)  # the thesis's default: 2000 particles poured from the emitter
    radius = box.model.radius
    active = box.positions[: int(box.state.active[0])]
    assert len(active) == 2000  # the emitter has delivered every particle
    low, high = np.asarray(box.model.box_min), np.asarray(box.model.box_max)
    assert np.all(active >= low + radius * 0.98) and np.all(active <= high - radius * 0.98)
    assert max(box.penetrations().values()) <= 0.02 * radius
    # poured and settled: the pile is at rest, far from the energy it entered with
    assert box.energy()["kinetic"] / len(active) < 1e-3
