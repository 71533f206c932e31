"""The six integrators: measured order, energy behaviour, dtype, determinism, workspace."""

import math

import numba
import numpy as np
import pytest

import physim
from physim import ConfigError, integrators
from physim.integrators import METHODS, ORDER, PARALLEL_THRESHOLD, coefficients, symplectic_euler_uniform
from physim.problems import HarmonicOscillator, Kepler
from physim.study import work_precision

#: Steps per method order, in the asymptotic range (errors 1e-2 .. 1e-10, above round-off).
OSCILLATOR_DTS = {1: [2e-3, 1e-3, 5e-4, 2.5e-4], 2: [8e-3, 4e-3, 2e-3, 1e-3], 4: [4e-2, 2e-2, 1e-2, 5e-3]}
KEPLER_DTS = {1: [1e-4, 5e-5, 2.5e-5, 1.25e-5], 2: [4e-3, 2e-3, 1e-3, 5e-4], 4: [2e-2, 1e-2, 5e-3, 2.5e-3]}


def test_registry_lists_the_six_methods_with_their_orders():
    assert ORDER == {"euler": 1, "symplectic_euler": 1, "verlet": 2, "velocity_verlet": 2, "rk4": 4, "ab2": 2}
    assert set(METHODS) == set(ORDER)


@pytest.mark.parametrize("method", list(METHODS))
@pytest.mark.parametrize("problem, dts", [(HarmonicOscillator(1.0), OSCILLATOR_DTS), (Kepler(0.5), KEPLER_DTS)],
                         ids=["oscillator", "kepler_e0.5"])
def test_convergence_order(method, problem, dts):
    """Log-log slope of the phase-space error at t = 1.25 periods vs dt is the method's order.

    1.25 and not a whole or half period: there symplectic Euler's O(h) velocity offset
    h/2 a(x) cancels between start and end on the oscillator, faking second order.
    """
    steps = dts[ORDER[method]]
    rows = work_precision(problem, [method], steps, 1.25 * problem.period, repeats=1)
    errors = [row.error for row in rows]
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert abs(slope - ORDER[method]) <= 0.15, (slope, errors)
    assert errors[-1] < 1e-2  # in the asymptotic range, not a slope of garbage


def _energy_windows(method, omega_dt, periods, window_periods):
    """Relative energy error max|E/E0 - 1| over the first and last windows of a long run."""
    problem = HarmonicOscillator(1.0)
    integrator = METHODS[method]
    x, v = problem.initial_state()
    energy0 = problem.energy(x, v)[0]
    work, count = integrator.workspace(x)
    c = coefficients(omega_dt, x.dtype)
    window = round(window_periods * problem.period / omega_dt)
    total = round(periods * problem.period / omega_dt)
    xs, vs = np.empty((window,) + x.shape), np.empty((window,) + x.shape)
    integrator.record(problem.accel, problem.args, x, v, 0.0, c, 1, work, count, xs, vs)
    first = np.max(np.abs(problem.energy(xs, vs) / energy0 - 1.0))
    integrator.run(problem.accel, problem.args, x, v, window * omega_dt, c, total - 2 * window, work, count)
    integrator.record(problem.accel, problem.args, x, v, (total - window) * omega_dt, c, 1, work, count, xs, vs)
    last = np.max(np.abs(problem.energy(xs, vs) / energy0 - 1.0))
    return first, last, problem.energy(xs[-1], vs[-1])[0] / energy0, total


@pytest.mark.parametrize("method", ["symplectic_euler", "verlet", "velocity_verlet"])
def test_symplectic_methods_have_no_secular_energy_drift_over_1e5_periods(method):
    """omega*h = 0.1, 6.28e6 steps.  Measured: symplectic Euler max|dE/E| = 0.0952 in both
    windows (the bounded O(h) oscillation), both Verlets 1.2531e-3 (= (omega h)^2 / 8 for this
    start halfway between turning point and equilibrium); last/first = 1.000000 to 8 digits."""
    first, last, _, _ = _energy_windows(method, 0.1, 100_000, 1000)
    assert last <= 1.1 * first
    if method != "symplectic_euler":
        assert last < 2e-3
        assert first == pytest.approx(0.1 ** 2 / 8, rel=0.01)  # the modified-energy amplitude


def test_rk4_energy_decays_slowly_by_its_amplification_factor():
    """RK4's |R(i y)|^2 = 1 - y^6/72 + y^8/576 per step: at y = 0.1 the energy falls by 8.7e-7 per
    period, 8.35 % over 1e5 periods (measured E/E0 = 0.91653 at the end)."""
    _, _, ratio, total = _energy_windows("rk4", 0.1, 100_000, 1)
    y = 0.1
    assert ratio == pytest.approx((1 - y ** 6 / 72 + y ** 8 / 576) ** total, rel=1e-3)
    assert 0.9 < ratio < 0.93


def test_explicit_euler_energy_grows_without_bound():
    """On the oscillator each Euler step multiplies the energy by exactly 1 + (omega h)^2:
    at omega*h = 0.1 that is x1.868 per period, x5.2e27 after 100 periods."""
    problem = HarmonicOscillator(1.0)
    x0, v0 = problem.initial_state()
    energy0 = problem.energy(x0, v0)[0]
    for periods in (1, 10, 100):
        n = round(periods * problem.period / 0.1)
        x, v = physim.integrate("euler", x0, v0, problem.accel, 0.1, n, args=problem.args)
        assert problem.energy(x, v)[0] / energy0 == pytest.approx(1.01 ** n, rel=1e-9)
    assert 1.01 ** (2 * math.pi / 0.1) == pytest.approx(1.868, abs=1e-3)


def test_ab2_energy_grows_at_its_principal_root_rate():
    """AB2 on y' = i omega y has characteristic polynomial z^2 - (1 + 3/2 q) z + q/2, q = i omega h;
    its principal root has |z| > 1 for every h > 0.  Measured at omega*h = 0.1 (least-squares
    slope of log E over 200 periods, which averages the in-period wobble): energy x1.00321 per
    period (+0.321 % per period), matching |z|^(2 * 2 pi / 0.1)."""
    problem = HarmonicOscillator(1.0)
    integrator = METHODS["ab2"]
    x, v = problem.initial_state()
    work, count = integrator.workspace(x)
    steps = round(200 * problem.period / 0.1)
    xs, vs = np.empty((steps,) + x.shape), np.empty((steps,) + x.shape)
    integrator.record(problem.accel, problem.args, x, v, 0.0, coefficients(0.1, x.dtype), 1, work, count, xs, vs)
    growth_per_step = np.polyfit(np.arange(steps), np.log(problem.energy(xs, vs)[:, 0]), 1)[0]
    measured = math.exp(growth_per_step * problem.period / 0.1)
    q = 0.1j
    principal = max(abs(root) for root in np.roots([1.0, -(1 + 1.5 * q), 0.5 * q]))
    assert measured == pytest.approx(principal ** (2 * problem.period / 0.1), abs=2e-6)
    assert measured == pytest.approx(1.00321, abs=1e-5)


@numba.njit(cache=True)
def _damped_springs(x, v, t, out, stiffness, damping):
    # A velocity- and time-dependent force, so every code path of the kernels is exercised.
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = -stiffness * x[i, k] - damping * v[i, k] + 0.1 * np.sin(t + k)


@pytest.mark.parametrize("method", list(METHODS))
def test_serial_and_parallel_kernels_are_bitwise_identical(method):
    rng = np.random.default_rng(7)
    x0, v0 = rng.standard_normal((2000, 3)), rng.standard_normal((2000, 3))
    args = (4.0, 0.3)
    serial = physim.integrate(method, x0, v0, _damped_springs, 0.01, 50, args=args, parallel=False)
    parallel = physim.integrate(method, x0, v0, _damped_springs, 0.01, 50, args=args, parallel=True)
    assert np.array_equal(serial[0], parallel[0]) and np.array_equal(serial[1], parallel[1])
    assert not np.array_equal(serial[0], x0)


@pytest.mark.parametrize("method", list(METHODS))
def test_float32_state_stays_float32(method):
    problem = HarmonicOscillator(1.0)
    x0, v0 = problem.initial_state()
    x32, v32 = physim.integrate(method, x0.astype(np.float32), v0.astype(np.float32), problem.accel, 1e-3,
                                1000, args=problem.args)
    x64, v64 = physim.integrate(method, x0, v0, problem.accel, 1e-3, 1000, args=problem.args)
    assert x32.dtype == np.float32 and v32.dtype == np.float32
    # float32 rounding only (measured <= 1.5e-6; the two-term Verlet x_{n-1} form was off by 2e-3)
    assert np.allclose(x32, x64, rtol=0, atol=1e-5) and np.allclose(v32, v64, rtol=0, atol=1e-5)


def test_coefficients_are_in_the_state_dtype():
    c = coefficients(0.1, np.float32)
    assert c.dtype == np.float32
    assert np.allclose(c, [0.1, 0.05, 0.1 / 6, 0.01, 0.15], rtol=1e-7)


def test_ab2_starts_with_one_euler_step_then_uses_the_two_step_formula():
    problem = HarmonicOscillator(1.0)
    x0, v0 = problem.initial_state()
    h = 0.05
    assert all(np.array_equal(a, b) for a, b in zip(
        physim.integrate("ab2", x0, v0, problem.accel, h, 1, args=problem.args),
        physim.integrate("euler", x0, v0, problem.accel, h, 1, args=problem.args)))
    x1, v1 = x0 + h * v0, v0 - h * x0
    x2 = x1 + h / 2 * (3 * v1 - v0)
    v2 = v1 + h / 2 * (3 * -x1 - -x0)
    x, v = physim.integrate("ab2", x0, v0, problem.accel, h, 2, args=problem.args)
    assert np.allclose(x, x2, rtol=1e-15, atol=1e-16) and np.allclose(v, v2, rtol=1e-15, atol=1e-16)


def test_position_verlet_matches_velocity_verlet():
    """Stoermer-Verlet and velocity Verlet are the same map in exact arithmetic."""
    kepler = Kepler(0.5)
    x0, v0 = kepler.initial_state()
    a = physim.integrate("verlet", x0, v0, kepler.accel, 1e-3, 5000)
    b = physim.integrate("velocity_verlet", x0, v0, kepler.accel, 1e-3, 5000)
    assert np.allclose(a[0], b[0], atol=1e-10) and np.allclose(a[1], b[1], atol=1e-9)


@pytest.mark.parametrize("method", list(METHODS))
def test_split_runs_equal_one_run_and_inputs_are_untouched(method):
    """The workspace carries the history: run(n) twice is bitwise run(2n)."""
    rng = np.random.default_rng(3)
    x0, v0 = rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    x0_copy, v0_copy = x0.copy(), v0.copy()
    args = (4.0, 0.3)
    whole = physim.integrate(method, x0, v0, _damped_springs, 0.01, 40, args=args)
    assert np.array_equal(x0, x0_copy) and np.array_equal(v0, v0_copy)
    integrator = METHODS[method]
    x, v = x0.copy(), v0.copy()
    work, count = integrator.workspace(x)
    c = coefficients(0.01, x.dtype)
    integrator.run(_damped_springs, args, x, v, 0.0, c, 20, work, count)
    integrator.run(_damped_springs, args, x, v, 20 * c[0], c, 20, work, count)
    assert count[0] == 40
    assert np.array_equal(x, whole[0]) and np.array_equal(v, whole[1])


def test_zero_steps_returns_a_copy_of_the_initial_state():
    problem = HarmonicOscillator(1.0)
    x0, v0 = problem.initial_state()
    x, v = physim.integrate("rk4", x0, v0, problem.accel, 0.1, 0, args=problem.args)
    assert np.array_equal(x, x0) and x is not x0


def _python_accel(x, v, t, out):
    out[:] = -x


@pytest.mark.parametrize("change, message", [
    ({"method": "leapfrog"}, "method"),
    ({"x0": np.full((2, 3), np.nan)}, "x0"),
    ({"x0": np.zeros((2, 2))}, "x0"),
    ({"x0": np.zeros((2, 3), dtype=np.complex128)}, "x0"),
    ({"v0": np.zeros((3, 3))}, "v0"),
    ({"v0": np.array([[0.0, np.inf, 0.0]] * 2)}, "v0"),
    ({"accel": _python_accel}, "accel"),
    ({"dt": 0.0}, "dt"),
    ({"dt": -0.1}, "dt"),
    ({"dt": float("nan")}, "dt"),
    ({"n_steps": -1}, "n_steps"),
    ({"n_steps": 2.5}, "n_steps"),
    ({"t0": float("inf")}, "t0"),
    ({"args": [1.0]}, "args"),
    ({"parallel": "yes"}, "parallel"),
])
def test_integrate_rejects_bad_input(change, message):
    x0, v0 = np.ones((2, 3)), np.zeros((2, 3))
    call = {"method": "rk4", "x0": x0, "v0": v0, "accel": _damped_springs, "dt": 0.01, "n_steps": 3,
            "t0": 0.0, "args": (1.0, 0.0), "parallel": None}
    call.update(change)
    with pytest.raises(ConfigError, match=rf"^{message} must"):
        physim.integrate(**call)


def test_get_rejects_unknown_method():
    with pytest.raises(ConfigError, match="method must be one of"):
        integrators.get("midpoint")


@numba.njit(cache=True)
def _uniform(x, v, t, out, acceleration):
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = acceleration[k]


@pytest.mark.parametrize("n", [7, PARALLEL_THRESHOLD])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_fused_uniform_step_equals_the_generic_step(n, dtype):
    """Same bits as METHODS["symplectic_euler"] with an accel filling g (serial and parallel N)."""
    rng = np.random.default_rng(1)
    x, v = rng.standard_normal((n, 3)).astype(dtype), rng.standard_normal((n, 3)).astype(dtype)
    gravity = np.array([0.5, -9.81, 0.0], dtype=dtype)
    c = coefficients(0.01, dtype)
    fused_x, fused_v = x.copy(), v.copy()
    integrator = METHODS["symplectic_euler"]
    work, count = integrator.workspace(x)
    for _ in range(5):
        integrator.step(_uniform, (gravity,), x, v, 0.0, c, work, count)
        symplectic_euler_uniform(fused_x, fused_v, gravity, c)
    assert fused_x.dtype == dtype
    assert np.array_equal(fused_x, x) and np.array_equal(fused_v, v)


def test_serial_and_parallel_uniform_kernels_cache_their_own_code(tmp_path):
    """Numba keys a cache entry by the function, not by parallel=True: the fused kernel's two
    compilations must be two entries, or the second to run would load the first's code."""
    import os
    import subprocess
    import sys

    code = """
import numpy as np
from physim import integrators as i
x, v = np.zeros((8, 3)), np.zeros((8, 3))
g, c = np.array([0.0, -9.81, 0.0]), i.coefficients(0.01, np.float64)
i._symplectic_euler_uniform_serial(x, v, g, c)
i._symplectic_euler_uniform_parallel(x, v, g, c)
print(sum(i._symplectic_euler_uniform_parallel.stats.cache_hits.values()),
      sum(i._symplectic_euler_uniform_parallel.stats.cache_misses.values()))
"""
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=environment)
    assert out.stdout.split() == ["0", "1"]  # compiled, not loaded from the serial kernel's entry
    assert len(list(tmp_path.rglob("*_symplectic_euler_uniform*.nbi"))) == 2


def test_integrate_loads_its_kernels_from_the_disk_cache_in_a_new_process(tmp_path):
    """The force law reaches integrate's kernels as a FunctionType, so a second process loads
    the step and run kernels from the cache instead of compiling them again."""
    import os
    import subprocess
    import sys

    (tmp_path / "force.py").write_text(
        "import numba\n\n@numba.njit(cache=True)\ndef spring(x, v, t, out):\n    out[:] = -x\n")
    code = """
import numpy as np, numba, physim
from physim import integrators
from force import spring
x, v = physim.integrate("rk4", np.ones((1, 3)), np.zeros((1, 3)), spring, 0.01, 314)
step, run, _ = integrators._kernels(integrators.METHODS["rk4"], x, ())
print(sum(step.stats.cache_misses.values()) + sum(run.stats.cache_misses.values()),
      sum(step.stats.cache_hits.values()) + sum(run.stats.cache_hits.values()), repr(float(x[0, 0])))
"""
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env=environment).stdout.split() for _ in range(2)]
    assert runs[0][:2] == ["2", "0"]  # the first process compiles step and run
    assert runs[1][:2] == ["0", "2"]  # the second loads both
    assert runs[0][2] == runs[1][2] and abs(float(runs[0][2]) + 1.0) < 1e-4  # x(pi) = -1, the same bits
