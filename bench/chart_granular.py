"""Charts of the granular scene: docs/img/granular_scaling.png and granular_accuracy.png.

* scaling: milliseconds per 1/60 s step (substeps included) against N for both contact models,
  on a prefilled block 0.5 s after release (its jitter gaps closed, the particles in contact).  Above 32,768
  particles the radius shrinks as N^(-1/3) so the block still fits the thesis's box (and "dem"
  takes (0.05 m / r)^1.5 times more substeps, keeping omega h of its contacts).
* accuracy: cost against error while substeps (and PBD iterations) are swept, one curve per
  model and integrator: the deepest overlap during a 600-particle pour (m), and the relative
  drift of the total energy of an elastic (e = 1), frictionless prefilled block over 1 s.

Run: ``NUMBA_NUM_THREADS=2 python -m bench.chart_granular [--quick]``
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tqdm import tqdm  # noqa: E402

from physim import SimulationDiverged  # noqa: E402
from physim.scenes.granular import Granular  # noqa: E402

FRAME = 1.0 / 60.0
OUT = Path(__file__).resolve().parent.parent / "docs" / "img"
DEM_INTEGRATORS = ("ab2", "symplectic_euler", "velocity_verlet", "rk4")


def step_ms(scene: Granular, steps: int) -> float:
    """Median wall-clock ms of ``steps`` steps after one warm-up step (the median, because on a
    shared machine a parallel step now and then waits ~100 ms for a descheduled thread)."""
    scene.step(FRAME)
    times = []
    for _ in range(steps):
        start = time.perf_counter()
        scene.step(FRAME)
        times.append(time.perf_counter() - start)
    return float(np.median(times)) * 1e3


def scaling(quick: bool) -> None:
    sizes = [1000, 2000, 4000] if quick else [1000, 2000, 4000, 8000, 16_000, 32_768, 65_536, 131_072]
    figure, axes = plt.subplots(figsize=(6.4, 4.4))
    for model, work in (("pbd", 10_000 if quick else 40_000), ("dem", 4_000 if quick else 12_000)):
        times = []
        for n in tqdm(sizes, desc=f"scaling {model}"):
            radius = 0.05 * min(1.0, (32_768 / n) ** (1.0 / 3.0))
            steps = max(2, min(10, work // n))  # fewer steps at large N: the sweep ends in minutes
            # dem: keep omega h = sqrt(2 k / m) h of the default 0.05 m particles (m ~ r^3), or
            # AB2 turns unstable on the lighter particles
            substeps = None if model == "pbd" else math.ceil(50 * (0.05 / radius) ** 1.5 - 1e-9)
            scene = Granular(n_particles=n, radius=radius, prefill=True, model=model, substeps=substeps)
            try:
                for _ in range(3 if quick else 30):  # 0.5 s: the block's gaps close, the contacts form
                    scene.step(FRAME)
                times.append(step_ms(scene, steps))
            except SimulationDiverged as error:  # drawn as a gap in the curve, and said
                tqdm.write(f"{model}, N = {n}: {error}")
                times.append(float("nan"))
        label = "pbd (6 substeps, 2 iterations)" if model == "pbd" else "dem, ab2 (50 substeps, 100 at 131k)"
        axes.loglog(sizes, times, "o-", label=label)
    axes.axhline(1000.0 / 60.0, color="k", linestyle=":", label="60 steps/s")
    axes.set_xlabel("particles N")
    axes.set_ylabel("ms per 1/60 s step (substeps included)")
    axes.set_title("Granular box: cost per step, prefilled block 0.5 s after release")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(OUT / "granular_scaling.png", dpi=120)
    plt.close(figure)


def pour_penetration(options: dict, seconds: float) -> tuple[float, float]:
    """(ms per step, deepest overlap in m) of a 600-particle pour."""
    scene = Granular(n_particles=600, emitter_rate=200.0, **options)
    scene.step(FRAME)
    deepest, spent = 0.0, 0.0
    for _ in range(int(seconds / FRAME)):
        start = time.perf_counter()
        try:
            scene.step(FRAME)
        except SimulationDiverged:
            return float("nan"), float("nan")
        spent += time.perf_counter() - start
        deepest = max(deepest, max(scene.penetrations().values()))
    return spent / int(seconds / FRAME) * 1e3, deepest


def energy_drift(options: dict, seconds: float) -> tuple[float, float]:
    """(ms per step, |E(T) - E(0)| / E(0)) of an elastic frictionless prefilled block."""
    scene = Granular(n_particles=500, prefill=True, restitution=1.0, friction=0.0, **options)
    initial = scene.energy()["total"]
    start = time.perf_counter()
    for _ in range(int(seconds / FRAME)):
        try:
            scene.step(FRAME)
        except SimulationDiverged:  # e.g. AB2 on undamped contacts: drawn as a gap in the curve
            return float("nan"), float("nan")
    cost = (time.perf_counter() - start) / int(seconds / FRAME) * 1e3
    return cost, abs(scene.energy()["total"] - initial) / initial


def accuracy(quick: bool) -> None:
    seconds = 1.0 if quick else 2.0
    curves = {"pbd, iterations 2": [{"substeps": s, "iterations": 2}
                                    for s in ((2, 6) if quick else (2, 4, 6, 8, 16))],
              "pbd, substeps 6": [{"substeps": 6, "iterations": i} for i in ((1, 4) if quick else (1, 2, 4, 8))]}
    for integrator in DEM_INTEGRATORS:
        curves[f"dem, {integrator}"] = [{"model": "dem", "integrator": integrator, "substeps": s}
                                        for s in ((25, 100) if quick else (25, 50, 100, 200))]
    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.4))
    for label, sweep in tqdm(curves.items(), desc="accuracy"):
        points = [pour_penetration(options, seconds) for options in sweep]
        left.loglog([p[1] for p in points], [p[0] for p in points], "o-", label=label)
        points = [energy_drift(options, 1.0) for options in sweep]
        right.loglog([max(p[1], 1e-16) for p in points], [p[0] for p in points], "o-", label=label)
    left.set_xlabel("deepest overlap during a 600-particle pour (m)")
    left.set_ylabel("ms per 1/60 s step")
    left.axvline(0.02 * 0.05, color="k", linestyle=":", label="2% of the radius")
    right.set_xlabel("|E(1 s) - E(0)| / E(0), elastic frictionless block (500 particles)")
    right.set_ylabel("ms per 1/60 s step")
    for axes in (left, right):
        axes.grid(True, which="both", alpha=0.3)
    left.legend(fontsize=7)
    figure.suptitle("Granular box: cost against accuracy (substeps / iterations swept)")
    figure.tight_layout()
    figure.savefig(OUT / "granular_accuracy.png", dpi=120)
    plt.close(figure)


def main(quick: bool = False) -> None:
    """Write both charts into docs/img/."""
    OUT.mkdir(parents=True, exist_ok=True)
    scaling(quick)
    accuracy(quick)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes and short sweeps")
    main(parser.parse_args().quick)
