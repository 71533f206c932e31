"""Charts of the integrators: work-precision on the oscillator and on Kepler, and stability.

Writes docs/img/work_precision_oscillator.png, docs/img/work_precision_kepler.png and
docs/img/stability.png.  ``python -m bench.chart_integrators [--quick]`` (``make bench`` runs it).

Work-precision: each method at a range of steps over 10 periods; x is the wall-clock time of
the compiled run (one body, so it measures the per-step cost of the method), y the phase-space
error at the end (:func:`physim.study.phase_error`).  Stability: the energy growth over a run of
the undamped oscillator (:func:`physim.study.energy_growth`) against omega*h, with the limits
that :func:`physim.study.stability_limit` measures.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from physim.integrators import METHODS  # noqa: E402
from physim.problems import HarmonicOscillator, Kepler  # noqa: E402
from physim.study import energy_growth, stability_limit, work_precision  # noqa: E402

IMAGES = Path(__file__).resolve().parent.parent / "docs" / "img"
STYLE = {"euler": "C3", "symplectic_euler": "C1", "verlet": "C2", "velocity_verlet": "C9", "rk4": "C0", "ab2": "C4"}
MARKERS = {"euler": "o", "symplectic_euler": "s", "verlet": "^", "velocity_verlet": "v", "rk4": "D", "ab2": "x"}


def chart_work_precision(problem, title: str, path: Path, dts: np.ndarray, periods: float) -> None:
    """Error (log) against seconds (log), one line per method."""
    figure, axes = plt.subplots(figsize=(7, 5))
    for method in tqdm(METHODS, desc=f"work-precision {path.stem}"):
        rows = work_precision(problem, [method], list(dts), periods * problem.period)
        axes.loglog([row.seconds for row in rows], [max(row.error, 1e-16) for row in rows],
                    marker=MARKERS[method], color=STYLE[method], label=method)
    axes.set_xlabel("wall-clock time of the run (s)")
    axes.set_ylabel("phase-space error at the end (m)")
    axes.set_title(f"{title}: {periods:g} periods, dt = {dts.max():.2g} ... {dts.min():.2g} s")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def growth_rate(method: str, omega_dt: float) -> float:
    """Energy growth in decades per step on the oscillator at ``omega_dt``.

    Measured over 20 000 steps, or over fewer when the energy overflows (explicit Euler gains a
    factor 1 + (omega h)^2 per step) or underflows float64 first: the rate is comparable.
    """
    for steps in (20_000, 2_000, 200, 50):
        window = steps // 20
        ratio = energy_growth(method, 1.0, omega_dt, steps, window)
        if 0.0 < ratio < math.inf:
            return math.log10(ratio) / (steps - window)
    return math.inf


def chart_stability(path: Path, omega_dts: np.ndarray) -> dict[str, float]:
    """Energy growth rate against omega*h for each method, with the measured limits marked."""
    limits = {}
    figure, axes = plt.subplots(figsize=(7, 5))
    for method in tqdm(METHODS, desc="stability"):
        rates = [growth_rate(method, y) for y in omega_dts]
        limits[method] = stability_limit(method)
        label = f"{method} (limit {limits[method]:.4f})"
        axes.plot(omega_dts, rates, marker=MARKERS[method], markersize=3, color=STYLE[method], label=label)
        if limits[method] > 0:
            axes.axvline(limits[method], color=STYLE[method], linestyle=":", linewidth=1)
    axes.set_yscale("symlog", linthresh=1e-9)
    axes.axhline(0.0, color="k", linewidth=0.8)
    axes.set_xlabel("omega * h (dimensionless)")
    axes.set_ylabel("energy growth rate (decades per step; < 0 decays)")
    axes.set_title("Undamped oscillator: measured stability (theory: 2 and 2 sqrt 2 = 2.828)")
    axes.grid(True, which="both", alpha=0.3)
    axes.legend(fontsize=8, loc="lower right")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return limits


def main(quick: bool = False) -> None:
    """Write the three PNGs into docs/img/ (``quick``: coarser sweeps)."""
    IMAGES.mkdir(parents=True, exist_ok=True)
    points = 6 if quick else 14
    dts = np.logspace(-1.3, -4.0, points)  # 0.05 s ... 1e-4 s: 1e3 ... 6e5 steps over 10 periods
    chart_work_precision(HarmonicOscillator(1.0), "Harmonic oscillator", IMAGES / "work_precision_oscillator.png",
                         dts, 10.0)
    chart_work_precision(Kepler(0.5), "Kepler orbit e = 0.5", IMAGES / "work_precision_kepler.png",
                         np.logspace(-2.0, -4.3, points), 10.0)
    omega_dts = np.linspace(0.05, 3.5, 24 if quick else 70)
    limits = chart_stability(IMAGES / "stability.png", omega_dts)
    print("stability limits (omega*h):", {m: round(v, 5) for m, v in limits.items()},
          f"(theory: 2 and 2 sqrt 2 = {2 * math.sqrt(2):.5f})")
    for name in ("work_precision_oscillator", "work_precision_kepler", "stability"):
        print(f"wrote {IMAGES / name}.png")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="coarser sweeps (smoke run)")
    main(parser.parse_args().quick)
