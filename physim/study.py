"""Measure the integrators: work-precision sweeps and stability limits.

Both functions run the real kernels (:mod:`physim.integrators`) on the problems of
:mod:`physim.problems`; nothing here assumes what the answer should be.

*Error* is the phase-space distance to the exact solution at the end time,
``sqrt(|x - x_exact|^2 + tau^2 |v - v_exact|^2)`` with ``tau = period / (2 pi)`` so both terms are
lengths (m; rad for the pendulum, whose state is an angle).  Velocity must be part of it:
symplectic Euler's positions are second-order accurate (it is velocity Verlet shifted by half a
kick, v -> v + h/2 a(x)); only its velocities show its first order.

*Stable* means the energy does not grow: an undamped oscillator is run for ``steps`` steps
and the largest energy in the last ``window`` steps is compared with the largest in the first
``window`` steps.  A bounded (symplectic) or decaying (RK4) energy passes; any exponential
growth rate above ~1e-7 per step fails.  The limit is then found by bisection on omega*h,
which works because each method's stable set on the oscillator is an interval [0, limit].
"""

from __future__ import annotations

import math
import time
from typing import Iterable, NamedTuple, Sequence

import numpy as np

from . import _validate
from .errors import ConfigError
from .integrators import coefficients, get, integrate
from .problems import HarmonicOscillator


class WorkPrecisionRow(NamedTuple):
    """One run of a work-precision sweep."""

    method: str
    dt: float          #: step in s
    error: float       #: phase-space error at the end time, m (rad for the pendulum)
    seconds: float     #: wall-clock time of the run (compiled, best of ``repeats``), s


def phase_error(problem, x: np.ndarray, v: np.ndarray, t: float) -> float:
    """Phase-space distance of ``(x, v)`` from ``problem.exact(t)``, in the unit of x (see module docstring)."""
    exact_x, exact_v = problem.exact(t)
    tau = problem.period / (2.0 * math.pi)
    return math.sqrt(float(np.sum((x - exact_x) ** 2)) + tau * tau * float(np.sum((v - exact_v) ** 2)))


def work_precision(problem, methods: Iterable[str], dts: Sequence[float], t_end: float, *,
                   repeats: int = 3) -> list[WorkPrecisionRow]:
    """Error and cost of each method at each step size.

    Parameters
    ----------
    problem : a :mod:`physim.problems` instance
        Must provide ``initial_state()``, ``exact(t)``, ``accel``, ``args`` and ``period``.
    methods : iterable of str
        Keys of :data:`physim.integrators.METHODS`.
    dts : sequence of float
        Steps in s, each > 0 and <= t_end.
    t_end : float
        End time in s, > 0.  Each run takes ``round(t_end / dt)`` steps and is compared with
        the exact solution at the time actually reached.
    repeats : int
        Timed runs per point (the fastest counts); one untimed call compiles first.

    Returns
    -------
    list of WorkPrecisionRow
        ``(method, dt, error, seconds)`` in the order methods x dts.
    """
    methods = [get(name).name for name in methods]
    t_end = _validate.positive("t_end", t_end)
    dts = [_validate.positive("dts[]", dt, high=t_end) for dt in dts]
    if not dts:
        raise ConfigError("dts must hold at least one step size (got an empty sequence)")
    repeats = _validate.integer("repeats", repeats, low=1)
    x0, v0 = problem.initial_state()
    rows = []
    for method in methods:
        integrate(method, x0, v0, problem.accel, dts[0], 1, args=problem.args)  # compile
        for dt in dts:
            n_steps = max(1, round(t_end / dt))
            best = math.inf
            for _ in range(repeats):
                start = time.perf_counter()
                x, v = integrate(method, x0, v0, problem.accel, dt, n_steps, args=problem.args)
                best = min(best, time.perf_counter() - start)
            rows.append(WorkPrecisionRow(method, dt, phase_error(problem, x, v, n_steps * dt), best))
    return rows


def energy_drift(problem, method: str, dt: float, t_end: float) -> float:
    """Relative energy change (E_end - E0) / |E0| after ``round(t_end / dt)`` steps of ``method``.

    Parameters are as in :func:`work_precision`; ``problem.energy`` gives E (J/kg).
    """
    dt = _validate.positive("dt", dt)
    t_end = _validate.positive("t_end", t_end)
    x0, v0 = problem.initial_state()
    x, v = integrate(method, x0, v0, problem.accel, dt, max(1, round(t_end / dt)), args=problem.args)
    energy0 = float(problem.energy(x0, v0)[0])
    return (float(problem.energy(x, v)[0]) - energy0) / abs(energy0)


def energy_growth(method: str, omega: float, omega_dt: float, steps: int, window: int) -> float:
    """Largest energy in the last ``window`` steps over the largest in the first ``window`` steps.

    The run is the undamped :class:`~physim.problems.HarmonicOscillator` of angular frequency
    ``omega`` (rad/s) with step ``omega_dt / omega``; ``inf`` when the run overflowed.
    ``steps`` must be at least ``2 * window``.
    """
    integrator = get(method)
    problem = HarmonicOscillator(omega)
    omega_dt = _validate.positive("omega_dt", omega_dt)
    window = _validate.integer("window", window, low=1)
    steps = _validate.integer("steps", steps, low=2 * window)
    x, v = problem.initial_state()
    work, count = integrator.workspace(x)
    dt = omega_dt / problem.omega
    c = coefficients(dt, x.dtype)
    xs, vs = np.empty((window,) + x.shape), np.empty((window,) + x.shape)
    with np.errstate(over="ignore", invalid="ignore"):
        integrator.record(problem.accel, problem.args, x, v, 0.0, c, 1, work, count, xs, vs)
        first = float(np.max(problem.energy(xs, vs)))
        integrator.run(problem.accel, problem.args, x, v, window * dt, c, steps - 2 * window, work, count)
        integrator.record(problem.accel, problem.args, x, v, (steps - window) * dt, c, 1, work, count, xs, vs)
        last = float(np.max(problem.energy(xs, vs)))
    return last / first if math.isfinite(last) else math.inf


def stability_limit(method: str, omega: float = 1.0, *, low: float = 0.05, high: float = 4.0,
                    steps: int = 100_000, window: int = 2_000, tolerance: float = 0.01,
                    precision: float = 1e-5) -> float:
    """Largest stable omega*dt of ``method`` on an undamped oscillator (dimensionless).

    Parameters
    ----------
    method : str
        A key of :data:`physim.integrators.METHODS`.
    omega : float
        Angular frequency in rad/s, > 0 (the limit is in omega*dt, so it does not depend on it).
    low, high : float
        Search interval for omega*dt, 0 < low < high; ``high`` must be unstable.  A method
        already unstable at ``low`` (explicit Euler, AB2: unstable for every h > 0) returns 0.0.
    steps, window : int
        Run length and the size of the first and last energy windows compared (steps).
    tolerance : float
        Allowed relative rise of the windowed maximum energy, > 0.
    precision : float
        Bisection stops when the bracket is narrower than this (in omega*dt).

    Returns
    -------
    float
        The largest omega*dt found stable, within ``precision`` below the true limit.
    """
    get(method)
    omega = _validate.positive("omega", omega)
    high = _validate.positive("high", high)
    low = _validate.positive("low", low, high=high)
    window = _validate.integer("window", window, low=1)
    steps = _validate.integer("steps", steps, low=2 * window)
    tolerance = _validate.positive("tolerance", tolerance)
    precision = _validate.positive("precision", precision)

    def stable(omega_dt: float) -> bool:
        return energy_growth(method, omega, omega_dt, steps, window) <= 1.0 + tolerance

    if not stable(low):
        return 0.0
    if stable(high):
        raise ConfigError(f"high must be an unstable omega*dt for {method} (got {high:g}, which is stable)")
    while high - low > precision:
        middle = 0.5 * (low + high)
        if stable(middle):
            low = middle
        else:
            high = middle
    return low
