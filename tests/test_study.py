"""study: stability limits against their closed forms, work-precision rows, input checks."""

import math

import numpy as np
import pytest

from physim import ConfigError
from physim.problems import HarmonicOscillator, Kepler
from physim.study import energy_drift, energy_growth, phase_error, stability_limit, work_precision


@pytest.mark.parametrize("method, limit", [("symplectic_euler", 2.0), ("verlet", 2.0), ("velocity_verlet", 2.0),
                                           ("rk4", 2.0 * math.sqrt(2.0))])
def test_stability_limit_matches_theory(method, limit):
    """Leapfrog-type methods: |trace| of the step matrix, 2 - (omega h)^2, reaches -2 at omega h = 2.
    RK4: |R(iy)|^2 = 1 - y^6/72 + y^8/576 exceeds 1 beyond y = 2 sqrt(2)."""
    measured = stability_limit(method, omega=3.0)
    assert abs(measured - limit) <= 0.01 * limit
    assert measured == pytest.approx(limit, abs=1e-4)  # measured: 1.99999, 2.82842


@pytest.mark.parametrize("method", ["euler", "ab2"])
def test_euler_and_ab2_have_no_stable_step(method):
    assert stability_limit(method) == 0.0
    for omega_dt in (0.05, 0.1, 0.2, 0.5, 1.0, 1.9):
        assert energy_growth(method, 1.0, omega_dt, 20_000, 1_000) > 1.02


def test_energy_growth_is_bounded_below_the_limit_and_explodes_above():
    assert energy_growth("velocity_verlet", 1.0, 1.99, 20_000, 1_000) == pytest.approx(1.0, abs=1e-3)
    assert energy_growth("velocity_verlet", 1.0, 2.01, 20_000, 1_000) > 1e10
    assert energy_growth("rk4", 1.0, 2.8, 20_000, 1_000) < 1.0  # RK4 dissipates below its limit


def test_work_precision_rows():
    kepler = Kepler(0.5)
    dts = [0.02, 0.01, 0.005]
    rows = work_precision(kepler, ["rk4", "verlet"], dts, 2.0, repeats=2)
    assert [(row.method, row.dt) for row in rows] == [(m, dt) for m in ("rk4", "verlet") for dt in dts]
    assert all(row.seconds > 0 for row in rows)
    errors = {m: [row.error for row in rows if row.method == m] for m in ("rk4", "verlet")}
    assert all(np.diff(errors["rk4"]) < 0) and all(np.diff(errors["verlet"]) < 0)
    assert errors["rk4"][-1] < errors["verlet"][-1] / 100


def test_phase_error_weighs_velocity_by_the_period():
    oscillator = HarmonicOscillator(2.0)  # tau = 0.5 s
    x, v = oscillator.exact(0.3)
    assert phase_error(oscillator, x + [[0.0, 3e-3, 4e-3]], v, 0.3) == pytest.approx(5e-3, rel=1e-12)
    assert phase_error(oscillator, x, v + [[1e-2, 0.0, 0.0]], 0.3) == pytest.approx(5e-3, rel=1e-12)


@pytest.mark.parametrize("call, message", [
    (lambda: stability_limit("midpoint"), "method"),
    (lambda: stability_limit("rk4", omega=-1.0), "omega"),
    (lambda: stability_limit("rk4", low=float("nan")), "low"),
    (lambda: stability_limit("rk4", low=5.0), "low"),
    (lambda: stability_limit("rk4", high=0.0), "high"),
    (lambda: stability_limit("rk4", high=2.5), "high"),  # stable there: not a bracket
    (lambda: stability_limit("rk4", window=0), "window"),
    (lambda: stability_limit("rk4", steps=100, window=100), "steps"),
    (lambda: stability_limit("rk4", tolerance=-0.1), "tolerance"),
    (lambda: stability_limit("rk4", precision=0.0), "precision"),
    (lambda: work_precision(Kepler(), ["rk4"], [0.01], -1.0), "t_end"),
    (lambda: work_precision(Kepler(), ["rk4"], [], 1.0), "dts"),
    (lambda: work_precision(Kepler(), ["rk4"], [float("nan")], 1.0), r"dts\[\]"),
    (lambda: work_precision(Kepler(), ["rk4"], [2.0], 1.0), r"dts\[\]"),
    (lambda: work_precision(Kepler(), ["leapfrog"], [0.1], 1.0), "method"),
    (lambda: work_precision(Kepler(), ["rk4"], [0.1], 1.0, repeats=0), "repeats"),
    (lambda: energy_growth("rk4", 1.0, -0.1, 100, 10), "omega_dt"),
    (lambda: energy_growth("rk4", 0.0, 0.1, 100, 10), "omega"),
    (lambda: energy_growth("rk4", 1.0, 0.1, 100, 0), "window"),
    (lambda: energy_growth("rk4", 1.0, 0.1, 19, 10), "steps"),
    (lambda: energy_drift(Kepler(), "rk4", 0.0, 1.0), "dt"),
    (lambda: energy_drift(Kepler(), "rk4", 0.1, float("nan")), "t_end"),
])
def test_bad_arguments_raise_config_error(call, message):
    with pytest.raises(ConfigError, match=rf"^{message} must"):
        call()


def test_energy_drift_of_euler_is_its_amplification():
    oscillator = HarmonicOscillator(1.0)
    n = round(3.0 / 0.05)
    assert energy_drift(oscillator, "euler", 0.05, 3.0) == pytest.approx(1.0025 ** n - 1.0, rel=1e-10)
    assert abs(energy_drift(oscillator, "velocity_verlet", 0.05, 3.0)) < 0.05 ** 2 / 4
