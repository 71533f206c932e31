"""Cloth accuracy and stability charts -> docs/img/cloth_accuracy.png, docs/img/cloth_stability.png.

cloth_accuracy.png, two panels, one curve per model/integrator, substeps per 1/60 s frame swept
(and, for xpbd, the shear/bend compliance scaled by 0.1 and 10 at the default substeps):

* left: cost per frame (median wall-clock ms on this machine) against the largest edge stretch
  of the default flag (20 x 12, gravity and gusty wind, self-collision on) over seconds 2-5;
* right: the same cost against the catenary error of a rope (41 particles, 2.5 m long, ends
  2 m apart) after 8 s of damped settling, as a fraction of the span.

The springs model uses ke = 1000 N/m, kd = 1 N s/m on both scenes; a run that diverged
(SimulationDiverged) is left out of its curve.

cloth_stability.png: the largest stable substep (s) against the spring stiffness (N/m) per
integrator, on the lightly damped 8 x 8 sheet of the tests (two corners pinned, 0.1 kg
particles, kd = 1 N s/m): the fewest substeps per 1/60 s frame that run 2 s without
SimulationDiverged.  xpbd, whose stiffness is 1 / compliance, is stable with one substep per
frame at every stiffness tried, compliance 0 included (plotted at 1/60 s).

Run: ``NUMBA_NUM_THREADS=2 python -m bench.chart_cloth [--quick]``
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from physim import SimulationDiverged  # noqa: E402
from physim.scenes import Cloth  # noqa: E402
from physim.scenes.cloth import KINDS  # noqa: E402

FRAME = 1.0 / 60.0
IMAGES = Path(__file__).resolve().parent.parent / "docs" / "img"
SPRING_METHODS = ("euler", "symplectic_euler", "verlet", "velocity_verlet", "rk4", "ab2")


def _stretch(scene: Cloth) -> float:
    model, x = scene.model, scene.positions
    edges = model.pairs[model.kinds == KINDS.index("stretch")]
    return float(np.max(np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1) / scene.params["spacing"] - 1.0))


def _timed_run(scene: Cloth, frames: int, after=None) -> float:
    """Median seconds per frame over ``frames`` frames; ``after(frame)`` is called after each."""
    scene.step(FRAME)  # compile / load outside the timing
    durations = []
    for frame in range(frames):
        begin = time.perf_counter()
        scene.step(FRAME)
        durations.append(time.perf_counter() - begin)
        if after is not None:
            after(frame)
    return float(np.median(durations))


def flag_strain(frames: int, **kwargs) -> tuple[float, float] | None:
    """(ms per frame, largest stretch after the first 2 s) of the default flag, or None if diverged."""
    scene = Cloth(**kwargs)
    worst = [0.0]

    def record(frame):
        if frame >= 120:
            worst[0] = max(worst[0], _stretch(scene))

    try:
        seconds = _timed_run(scene, frames, record)
    except SimulationDiverged:
        return None
    return 1e3 * seconds, worst[0]


def catenary_error(frames: int, **kwargs) -> tuple[float, float] | None:
    """(ms per frame, max deviation / span) of the rope after ``frames`` frames, or None."""
    length, n = 2.5, 41
    rope = Cloth(nx=n, ny=1, spacing=length / (n - 1), layout="sheet", pinned="corners", ground=False,
                 air_density=0.0, linear_damping=3.0, self_collision=False, sheet_height=2.0, **kwargs)
    rope.positions[:, 0] = np.linspace(-1.0, 1.0, n)
    try:
        seconds = _timed_run(rope, frames)
    except SimulationDiverged:
        return None
    low, high = 1e-3, 1e3
    for _ in range(200):  # 2 a sinh(1 / a) = length
        a = math.sqrt(low * high)
        low, high = (a, high) if 2.0 * a * math.sinh(1.0 / a) > length else (low, a)
    x, y = rope.positions[:, 0], rope.positions[:, 1]
    return 1e3 * seconds, float(np.max(np.abs(y - (2.0 + a * np.cosh(x / a) - a * np.cosh(1.0 / a)))) / 2.0)


def accuracy_chart(quick: bool) -> Path:
    substeps = (5, 10, 20) if quick else (2, 3, 5, 8, 10, 20, 40, 80, 160)
    flag_frames, rope_frames = (180, 240) if quick else (300, 480)
    curves = {"xpbd": {}}
    curves.update({f"springs {m}": {"model": "springs", "integrator": m} for m in ("symplectic_euler", "rk4")})
    springs = {"stiffness": 1000.0, "damping": 1.0}
    rope_compliance = [0.0, 0.0, 1e3]  # a rope has no bending stiffness
    results = {name: ([], []) for name in curves}
    jobs = [(name, n) for name in curves for n in substeps]
    for name, n in tqdm(jobs, desc="cloth accuracy"):
        extra = dict(curves[name], substeps=n)
        flag = flag_strain(flag_frames, **extra, **(springs if "springs" in name else {}))
        rope_extra = dict(extra, **(springs if "springs" in name else {"compliance": rope_compliance}))
        rope = catenary_error(rope_frames, **rope_extra)
        if flag is not None:
            results[name][0].append(flag)
        if rope is not None:
            results[name][1].append(rope)
    compliance_points = []
    for scale in tqdm((0.1, 10.0), desc="xpbd compliance"):
        flag = flag_strain(flag_frames, compliance=[0.0, 1e-4 * scale, 1e-2 * scale])
        if flag is not None:
            compliance_points.append((scale, flag))

    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 4.8))
    for name, (flag_points, rope_points) in results.items():
        if flag_points:
            cost, strain = np.array(flag_points).T
            left.plot(strain * 100, cost, "o-", label=name)
        if rope_points:
            cost, error = np.array(rope_points).T
            right.plot(error * 100, cost, "o-", label=name)
    for scale, (cost, strain) in compliance_points:
        left.plot(strain * 100, cost, "k^")
        left.annotate(f"xpbd, compliance x{scale:g}", (strain * 100, cost), textcoords="offset points",
                      xytext=(4, 4), fontsize=8)
    left.axvline(1.0, color="grey", linestyle=":", label="1% (test bound)")
    right.axvline(1.0, color="grey", linestyle=":", label="1% of the span (test bound)")
    left.set(xscale="log", yscale="log", xlabel="largest edge stretch of the default flag, seconds 2-5 (%)",
             ylabel="cost per 1/60 s frame (ms)", title="Flag: strain vs cost (substeps swept)")
    right.set(xscale="log", yscale="log", xlabel="largest deviation from the catenary (% of the 2 m span)",
              ylabel="cost per 1/60 s frame (ms)", title="Rope: catenary error vs cost (substeps swept)")
    for axis in (left, right):
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8)
    figure.suptitle("Cloth accuracy against cost (points: 2 .. 160 substeps per frame)")
    figure.tight_layout()
    path = IMAGES / "cloth_accuracy.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def _stable(substeps: int, **kwargs) -> bool:
    scene = Cloth(nx=8, ny=8, spacing=0.1, areal_density=10.0, substeps=substeps, layout="sheet",
                  pinned="corners", ground=False, air_density=0.0, self_collision=False, **kwargs)
    try:
        for _ in range(120):
            scene.step(FRAME)
    except SimulationDiverged:
        return False
    return True


def stability_chart(quick: bool) -> Path:
    stiffnesses = (100.0, 1000.0, 10000.0) if quick else (100.0, 300.0, 1000.0, 3000.0, 10000.0, 30000.0)
    candidates = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512)
    largest = {method: [] for method in SPRING_METHODS}
    for method, stiffness in tqdm([(m, k) for m in SPRING_METHODS for k in stiffnesses], desc="cloth stability"):
        needed = next((n for n in candidates if _stable(n, model="springs", integrator=method, stiffness=stiffness,
                                                          damping=1.0)), None)
        largest[method].append(FRAME / needed if needed else np.nan)
    xpbd = [FRAME if _stable(1, compliance=1.0 / k) else np.nan for k in stiffnesses]
    rigid = _stable(1, compliance=0.0)

    figure, axis = plt.subplots(figsize=(7.5, 5))
    for method in SPRING_METHODS:
        axis.plot(stiffnesses, largest[method], "o-", label=f"springs, {method}")
    axis.plot(stiffnesses, xpbd, "k^--", label="xpbd (stable at 1 substep, the largest tried)")
    if rigid:
        axis.annotate("xpbd compliance 0: stable at 1 substep", (stiffnesses[-1], FRAME), textcoords="offset points",
                      xytext=(-190, 8), fontsize=8)
    axis.set(xscale="log", yscale="log", xlabel="spring stiffness ke (N/m); xpbd: 1 / compliance",
             ylabel="largest stable substep (s)",
             title="Largest stable substep, 8x8 sheet, 0.1 kg particles, kd = 1 N s/m")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    path = IMAGES / "cloth_stability.png"
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def main(quick: bool = False) -> None:
    IMAGES.mkdir(parents=True, exist_ok=True)
    for path in (stability_chart(quick), accuracy_chart(quick)):
        print(f"wrote {path}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer points, shorter runs")
    main(parser.parse_args().quick)
