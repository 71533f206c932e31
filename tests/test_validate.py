"""Validation helpers and the exception hierarchy: every rejection path, and what is accepted."""

import numpy as np
import pytest

import physim
from physim import ConfigError, PhysimError, SimulationDiverged, _validate


def test_exception_hierarchy():
    assert issubclass(ConfigError, PhysimError) and issubclass(ConfigError, ValueError)
    assert issubclass(SimulationDiverged, PhysimError) and not issubclass(SimulationDiverged, ValueError)
    error = SimulationDiverged(12, "positions", "row 3 is nan")
    assert (error.step, error.quantity) == (12, "positions")
    assert str(error) == "simulation diverged at step 12: positions (row 3 is nan)"


@pytest.mark.parametrize("value, kwargs, expected", [
    ("1", {}, "x must be a real number (got '1')"),
    (True, {}, "x must be a real number (got True)"),
    (None, {}, "x must be a real number (got None)"),
    (float("nan"), {}, "x must be a finite number (got nan)"),
    (float("inf"), {"low": 0.0}, "x must be a finite number >= 0 (got inf)"),
    (-1.0, {"low": 0.0}, "x must be a finite number >= 0 (got -1.0)"),
    (0.0, {"low": 0.0, "low_open": True}, "x must be a finite number > 0 (got 0.0)"),
    (3.0, {"high": 2.0}, "x must be a finite number <= 2 (got 3.0)"),
    (2.0, {"low": 0.0, "high": 2.0, "high_open": True}, "x must be a finite number >= 0 and < 2 (got 2.0)"),
])
def test_number_rejects(value, kwargs, expected):
    with pytest.raises(ConfigError) as info:
        _validate.number("x", value, **kwargs)
    assert str(info.value) == expected


def test_number_accepts_numpy_scalars_and_bounds():
    assert _validate.number("x", np.float32(0.5), low=0.5, high=0.5) == 0.5
    assert type(_validate.number("x", np.int64(3))) is float
    assert _validate.positive("x", 1e-300) == 1e-300
    with pytest.raises(ConfigError, match=r"^x must be a finite number > 0 and <= 1 \(got 2\)"):
        _validate.positive("x", 2, high=1.0)


@pytest.mark.parametrize("value, kwargs, match", [
    (2.0, {}, r"^n must be an integer \(got 2.0\)"),
    (True, {}, r"^n must be an integer \(got True\)"),
    (0, {"low": 1}, r"^n must be an integer in \[1, 2\*\*63 - 1\] \(got 0\)"),
    (9, {"high": 8}, r"^n must be an integer in \[-2\*\*63, 8\] \(got 9\)"),
])
def test_integer_rejects(value, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        _validate.integer("n", value, **kwargs)


def test_integer_and_choice_accept():
    assert _validate.integer("n", np.int32(4), low=4, high=4) == 4
    assert _validate.choice("mode", "b", ("a", "b")) == "b"
    with pytest.raises(ConfigError, match=r"^mode must be one of 'a', 'b' \(got 'c'\)"):
        _validate.choice("mode", "c", ("a", "b"))
    with pytest.raises(ConfigError, match="^mode must be one of"):
        _validate.choice("mode", ["a"], ("a", "b"))  # unhashable input is still a ConfigError


@pytest.mark.parametrize("value", [[1.0, 2.0], [1.0, float("nan"), 0.0], "abc", [[1.0, 2.0, 3.0]], [1, None, 2]])
def test_vector_rejects(value):
    with pytest.raises(ConfigError, match="^wind must be 3 finite numbers"):
        _validate.vector("wind", value)


def test_vector_and_dtype_accept():
    assert _validate.vector("wind", (1, 2, 3)).dtype == np.float64
    assert _validate.dtype("dtype", "float32") == np.float32
    assert _validate.dtype("dtype", np.float64) == np.float64
    for bad in (np.int32, "float16", "nonsense", 3):
        with pytest.raises(ConfigError, match="^dtype must be float32 or float64"):
            _validate.dtype("dtype", bad)


def test_points_rejects_each_defect():
    with pytest.raises(ConfigError, match=r"^p must have dtype float32 or float64 \(got complex128\)"):
        _validate.points("p", np.zeros((2, 3), dtype=complex))
    with pytest.raises(ConfigError, match=r"^p must have shape \(N, 3\) \(got \(3,\)\)"):
        _validate.points("p", np.zeros(3))
    with pytest.raises(ConfigError, match=r"^p must have shape \(4, 3\) \(got \(2, 3\)\)"):
        _validate.points("p", np.zeros((2, 3)), rows=4)
    with pytest.raises(ConfigError, match=r"^p must have shape \(N, 2\)"):
        _validate.points("p", np.zeros((2, 3)), columns=2)
    bad = np.zeros((4, 3))
    bad[2, 1] = np.inf
    with pytest.raises(ConfigError, match=r"^p must be finite \(row 2 is \[0.0, inf, 0.0\]\)"):
        _validate.points("p", bad)
    with pytest.raises(ConfigError, match="^p must have dtype float64"):
        _validate.points("p", np.zeros((2, 3), np.float32), dtypes=(np.dtype(np.float64),))


def test_points_conversions_and_copies():
    ints = _validate.points("p", [[1, 2, 3]])
    assert ints.dtype == np.float64 and ints.flags.c_contiguous
    single = np.zeros((5, 3), np.float32)
    assert _validate.points("p", single) is single  # no copy unless needed
    assert _validate.points("p", single, copy=True) is not single
    strided = np.zeros((3, 5))[:, :3]
    assert _validate.points("p", strided).flags.c_contiguous


@pytest.mark.parametrize("n", [0, -1, 1.5, 10_000])
def test_set_num_threads_rejects(n):
    with pytest.raises(ConfigError, match="^n must be an integer"):
        physim.set_num_threads(n)


def test_set_num_threads_names_the_started_threads():
    import numba

    started = numba.config.NUMBA_NUM_THREADS
    with pytest.raises(ConfigError, match=rf"^n must be an integer in \[1, {started}\] \(got {started + 1}\); "
                                          rf"this process started {started} Numba thread\(s\) \(set NUMBA_NUM_THREADS"):
        physim.set_num_threads(started + 1)


def test_import_physim_loads_neither_numpy_nor_numba():
    import subprocess
    import sys

    script = ("import sys, physim; before = sorted({'numpy', 'numba'} & set(sys.modules)); "
              "names = (physim.DrawList.__name__, physim.FixedStepper.__name__, physim.integrate.__name__); "
              "print(before, names, 'numba' in sys.modules)")
    output = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    assert output.split() == ["[]", "('DrawList',", "'FixedStepper',", "'integrate')", "True"]


def test_unknown_attribute():
    with pytest.raises(AttributeError, match="no attribute 'nonsense'"):
        physim.nonsense  # noqa: B018
