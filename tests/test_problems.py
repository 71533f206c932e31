"""The test problems: special functions against scipy, exact solutions against their ODEs."""

import math

import numpy as np
import pytest
from scipy import special

from physim import ConfigError, integrators
from physim.problems import HarmonicOscillator, Kepler, Pendulum, elliptic_k, jacobi_sn_cn_dn, solve_kepler

PROBLEMS = [HarmonicOscillator(2.5), Pendulum(0.8, 9.81, math.radians(170.0)), Kepler(0.5), Kepler(0.9)]


@pytest.mark.parametrize("k", [0.0, 0.1, 0.5, 0.9, math.sin(math.radians(85.0)), 0.999999])
def test_elliptic_k_matches_scipy(k):
    assert elliptic_k(k) == pytest.approx(special.ellipk(k * k), rel=1e-14)


@pytest.mark.parametrize("k", [0.0, 0.3, 0.9, 0.996])
@pytest.mark.parametrize("u", [-2.1, 0.0, 0.4, 1.7, 5.3])
def test_jacobi_functions_match_scipy(u, k):
    expected = special.ellipj(u, k * k)[:3]
    assert np.allclose(jacobi_sn_cn_dn(u, k), expected, rtol=0, atol=1e-13)


@pytest.mark.parametrize("e", [0.0, 0.1, 0.5, 0.9, 0.95])
def test_kepler_equation_residual(e):
    for mean_anomaly in np.linspace(-20.0, 20.0, 401):
        anomaly = solve_kepler(mean_anomaly, e)
        assert abs(anomaly - e * math.sin(anomaly) - mean_anomaly) < 1e-13


def _numerical_acceleration(problem, t):
    x, v = problem.initial_state()
    out = np.empty_like(x)
    position, velocity = problem.exact(t)
    problem.accel(position, velocity, t, out, *problem.args)
    return out


@pytest.mark.parametrize("problem", PROBLEMS, ids=lambda p: type(p).__name__)
def test_exact_solution_satisfies_its_ode(problem):
    """Central differences of exact(t): dx/dt = v and dv/dt = accel(x) (O(h^2) ~ 1e-8)."""
    h = 1e-5
    for t in np.linspace(0.0, 1.3 * problem.period, 7):
        x_plus, v_plus = problem.exact(t + h)
        x_minus, v_minus = problem.exact(t - h)
        x, v = problem.exact(t)
        scale = 1.0 + np.max(np.abs(_numerical_acceleration(problem, t)))
        assert np.allclose((x_plus - x_minus) / (2 * h), v, atol=1e-6 * scale)
        assert np.allclose((v_plus - v_minus) / (2 * h), _numerical_acceleration(problem, t), atol=1e-5 * scale)


@pytest.mark.parametrize("problem", PROBLEMS, ids=lambda p: type(p).__name__)
def test_exact_solution_conserves_energy_and_is_periodic(problem):
    x0, v0 = problem.initial_state()
    assert np.array_equal(problem.exact(0.0)[0], x0) or np.allclose(problem.exact(0.0)[0], x0, atol=1e-15)
    energy0 = problem.energy(x0, v0)[0]
    for t in np.linspace(0.0, 3.0 * problem.period, 31):
        x, v = problem.exact(t)
        assert problem.energy(x, v)[0] == pytest.approx(energy0, rel=1e-12, abs=1e-12)
    x, v = problem.exact(2.0 * problem.period)
    assert np.allclose(x, x0, atol=1e-12) and np.allclose(v, v0, atol=1e-11)


def test_kepler_energy_and_angular_momentum():
    kepler = Kepler(0.5)
    x0, v0 = kepler.initial_state()
    assert kepler.energy(x0, v0)[0] == pytest.approx(-0.5, rel=1e-15)  # -GM / (2a)
    for t in (0.7, 2.0, 4.4):
        x, v = kepler.exact(t)
        assert np.cross(x, v)[0, 2] == pytest.approx(math.sqrt(1 - 0.25), rel=1e-13)  # sqrt(GM a (1-e^2))
    x, _ = kepler.exact(math.pi)  # apocentre
    assert np.allclose(x, [[-1.5, 0.0, 0.0]], atol=1e-14)


def test_pendulum_period_limits():
    small = Pendulum(2.0, 9.81, 1e-4)
    assert small.period == pytest.approx(2 * math.pi * math.sqrt(2.0 / 9.81), rel=1e-8)
    # Series T = T0 (1 + theta0^2/16 + 11 theta0^4/3072 + ...) at 20 degrees.
    theta0 = math.radians(20.0)
    series = 2 * math.pi * math.sqrt(1 / 9.81) * (1 + theta0 ** 2 / 16 + 11 * theta0 ** 4 / 3072)
    assert Pendulum(1.0, 9.81, theta0).period == pytest.approx(series, rel=2e-6)
    x, v = Pendulum(1.0, 9.81, math.radians(170.0)).exact(0.5 * Pendulum(1.0, 9.81, math.radians(170.0)).period)
    assert x[0, 0] == pytest.approx(-math.radians(170.0), abs=1e-12) and abs(v[0, 0]) < 1e-10


def _crossing_time(times, values):
    """Time of the first sign change from + to - of ``values``, linearly interpolated."""
    index = np.flatnonzero((values[:-1] > 0) & (values[1:] <= 0))[0]
    fraction = values[index] / (values[index] - values[index + 1])
    return times[index] + fraction * (times[index + 1] - times[index])


def test_pendulum_period_from_simulation_at_170_degrees():
    """rk4 with h = 1 ms (T/4894): time between two successive downward zero crossings of theta."""
    pendulum = Pendulum(1.0, 9.81, math.radians(170.0))
    integrator = integrators.METHODS["rk4"]
    x, v = pendulum.initial_state()
    work, count = integrator.workspace(x)
    dt = 1e-3
    steps = int(2.2 * pendulum.period / dt)
    xs, vs = np.empty((steps,) + x.shape), np.empty((steps,) + x.shape)
    integrator.record(pendulum.accel, pendulum.args, x, v, 0.0, integrators.coefficients(dt, x.dtype), 1, work,
                      count, xs, vs)
    times = dt * np.arange(1, steps + 1)
    theta = xs[:, 0, 0]
    first = _crossing_time(times, theta)
    later = times > first + 0.5 * pendulum.period
    second = _crossing_time(times[later], theta[later])
    assert abs((second - first) - pendulum.period) / pendulum.period < 1e-4
    # The exact period itself, independently of the AGM: 4 K(sin 85 deg) sqrt(L/g) = 4.8935 s.
    assert pendulum.period == pytest.approx(4 * special.ellipk(math.sin(math.radians(85.0)) ** 2) / math.sqrt(9.81),
                                            rel=1e-14)


@pytest.mark.parametrize("build, message", [
    (lambda: HarmonicOscillator(0.0), "omega"),
    (lambda: HarmonicOscillator(float("nan")), "omega"),
    (lambda: HarmonicOscillator(-1.0), "omega"),
    (lambda: Pendulum(length=-1.0), "length"),
    (lambda: Pendulum(g=float("inf")), "g"),
    (lambda: Pendulum(theta0=0.0), "theta0"),
    (lambda: Pendulum(theta0=math.pi), "theta0"),
    (lambda: Pendulum(theta0="1"), "theta0"),
    (lambda: Kepler(-0.1), "eccentricity"),
    (lambda: Kepler(1.0), "eccentricity"),
    (lambda: HarmonicOscillator().exact(float("nan")), "t"),
    (lambda: Kepler().exact(None), "t"),
    (lambda: Pendulum().exact(float("inf")), "t"),
    (lambda: elliptic_k(1.0), "k"),
    (lambda: jacobi_sn_cn_dn(0.5, -0.1), "k"),
    (lambda: jacobi_sn_cn_dn(float("nan"), 0.5), "u"),
    (lambda: solve_kepler(1.0, 1.0), "eccentricity"),
    (lambda: solve_kepler(float("inf"), 0.5), "mean_anomaly"),
])
def test_bad_parameters_raise_config_error(build, message):
    with pytest.raises(ConfigError, match=rf"^{message} must"):
        build()
