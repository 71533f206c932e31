"""Work-precision of the cradle's integrators -> docs/img/cradle_accuracy.png.

For every method of physim.integrators and substeps per 1/60 s step swept, a 5-ball cradle with
one ball lifted 30 degrees runs for 100 impacts (about 180 s simulated).  Two panels, one curve
per integrator: cost per 1/60 s step (median wall-clock us on this machine, including the ~20 us
of Python a scene step spends on validation, backup and divergence checks) against the relative
total-energy error after 100 impacts, and against the largest angle any of the three middle balls
(which an ideal cradle never moves) reached.  "rk4" is the scene's fused cached kernel; the
others run through physim.integrators' generic kernels, sequenced from Python per substep (~10 us
each here), so their cost includes that overhead.  A run whose energy blew up
(SimulationDiverged) is left out of its curve.

Run: ``NUMBA_NUM_THREADS=2 python -m bench.chart_cradle [--quick]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from physim import SimulationDiverged  # noqa: E402
from physim.integrators import METHODS  # noqa: E402
from physim.scenes.cradle import NewtonsCradle  # noqa: E402

FRAME = 1.0 / 60.0
OUTPUT = Path(__file__).resolve().parent.parent / "docs" / "img" / "cradle_accuracy.png"


def measure(integrator: str, substeps: int, impacts: int) -> tuple[float, float, float] | None:
    """(seconds per step, |energy error|, max middle-ball angle in degrees), or None if diverged.

    The cost is the median of the per-step wall-clock times: the machine is shared, and the
    median ignores the steps another process interrupted.
    """
    scene = NewtonsCradle(n_balls=5, lifted=1, integrator=integrator, substeps=substeps)
    scene.step(FRAME)  # compile / load outside the timing
    start_energy = scene.energy()["total"]
    largest_stray = 0.0
    durations = []
    time_limit = impacts * 2.5  # s simulated; an ideal run needs ~1.83 s per impact
    try:
        while scene.state.impacts[0] < impacts and scene.time < time_limit:
            begin = time.perf_counter()
            scene.step(FRAME)
            durations.append(time.perf_counter() - begin)
            largest_stray = max(largest_stray, float(np.abs(scene.angles[1:4]).max()))
    except SimulationDiverged:
        return None
    energy_error = abs(scene.energy()["total"] / start_energy - 1.0)
    return float(np.median(durations)), energy_error, float(np.degrees(largest_stray))


def main(quick: bool = False) -> Path:
    """Sweep every integrator over substeps and write the chart; returns its path."""
    substeps_swept = [1, 4, 16] if quick else [1, 2, 4, 8, 16, 32, 64]
    impacts = 10 if quick else 100
    runs = [(name, substeps) for name in METHODS for substeps in substeps_swept]
    results: dict[str, list[tuple[int, float, float, float]]] = {name: [] for name in METHODS}
    for name, substeps in tqdm(runs, desc="cradle integrators"):
        measured = measure(name, substeps, impacts)
        if measured is not None:
            results[name].append((substeps, *measured))

    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    floor = 1e-16  # exact zeros (a stray-free run) drawn at the floor of the log axis
    for name, rows in results.items():
        if not rows:
            continue
        rows.sort()
        cost = np.array([r[1] for r in rows]) * 1e6
        left.loglog(cost, np.maximum([r[2] for r in rows], floor), "o-", label=name)
        right.loglog(cost, np.maximum([r[3] for r in rows], floor), "o-", label=name)
        for axis, values in ((left, [r[2] for r in rows]), (right, [r[3] for r in rows])):
            axis.annotate(str(rows[0][0]), (cost[0], max(values[0], floor)), fontsize=7,
                          textcoords="offset points", xytext=(-4, 4))
    left.set_xlabel("cost per 1/60 s step (us, median wall clock)")
    left.set_ylabel(f"|total energy error| after {impacts} impacts (relative)")
    left.set_title("energy kept (substeps 1..64 per step; first point labelled)")
    right.set_xlabel("cost per 1/60 s step (us, median wall clock)")
    right.set_ylabel("largest angle of a middle ball (degrees)")
    right.set_title("balls that should stay still")
    for axis in (left, right):
        axis.xaxis.set_major_locator(FixedLocator([10, 20, 50, 100, 200, 500, 1000]))
        axis.xaxis.set_major_formatter(ScalarFormatter())
        axis.xaxis.set_minor_formatter(NullFormatter())
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    figure.suptitle(f"Newton's cradle, 5 balls, 1 lifted 30 deg, {impacts} impacts"
                    + (" (quick run)" if quick else "") + "\nrk4: fused cached kernel; the others: "
                    "physim.integrators kernels sequenced from Python per substep; diverged runs left out")
    OUTPUT.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(OUTPUT, dpi=120)
    plt.close(figure)
    for name, rows in results.items():
        for substeps, cost, energy_error, stray in rows:
            print(f"{name:17s} substeps {substeps:3d}: {cost * 1e6:8.1f} us/step  energy error {energy_error:.2e}"
                  f"  stray {stray:.2e} deg")
    return OUTPUT


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer substeps and 10 impacts")
    main(parser.parse_args().quick)
