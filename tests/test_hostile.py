"""Hostile input: the acceptance tests of the "Hostile input" issue.

Contract
--------
A. Every public constructor, live setter, ``Scene.step(dt)``, ``Granular.place``,
   ``SceneClass.load(path)``, ``FixedStepper(...)``/``advance(...)``, ``physim.integrate``,
   ``physim.set_num_threads`` and ``physim.grid.pairs`` answers bad input with
   ``physim.ConfigError`` whose message names the parameter: never TypeError, OverflowError,
   RecursionError, ZeroDivisionError, a Numba TypingError, a crash or a hang.  Valid NumPy
   scalars and valid values are accepted.
B. Stated limits of physically absurd magnitudes (see ``LIMITS_REJECTED``).
C. Every step is guarded: an exception inside a step restores the state from before it, and
   non-finite results are ``SimulationDiverged``, never ``ConfigError`` from inside the step.
D. Model-choice strings are strings (a NumPy array holding one is not).

The matrix ``test_hostile_value`` crosses every (entry point, parameter) with every value of
``HOSTILE`` (each its own test id, so the failing inputs can be counted);
``test_generated_hostile_values`` crosses the same (entry point, parameter) pairs with values
hypothesis generates (huge integers, non-finite and out-of-range floats, text, odd NumPy
scalars, nested lists).  The oracle ``verdict`` classifies each value for each parameter's
documented range: "bad" (must be a ConfigError naming the parameter), "ok" (must be accepted)
or "maybe" (in range but extreme, e.g. 5e-324 for a positive float: accepted, or a ConfigError
naming the parameter, and nothing else).  test_fuzz.py covers ordinary out-of-range values;
checkpoints are tests/test_checkpoint_hostile.py.
"""

from __future__ import annotations

import contextlib
import math
import numbers

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import physim
from physim import ConfigError, FixedStepper, SimulationDiverged
from physim import grid as _grid
from physim.scenes import Cloth, Granular, NewtonsCradle

DT = 1.0 / 60.0


# ----------------------------------------------------------------------------------------------
# Hostile values (by label: test ids and hypothesis reports show the label, never the value; the
# deep list has no repr)
# ----------------------------------------------------------------------------------------------

def _deep_list(depth: int) -> list:
    value: list = [1.0]
    for _ in range(depth):
        value = [value]
    return value


DEEP = _deep_list(100_000)

HOSTILE = {
    "int_1e400": 10**400,
    "int_-1e400": -10**400,
    "nan": math.nan,
    "inf": math.inf,
    "-inf": -math.inf,
    "5e-324": 5e-324,
    "1e308": 1e308,
    "-1e308": -1e308,
    "True": True,
    "False": False,
    "str_abc": "abc",
    "str_1.0": "1.0",
    "None": None,
    "f32_nan": np.float32("nan"),
    "i8_-1": np.int8(-1),
    "c128_1j": np.complex128(1j),
    "np_bool": np.bool_(True),
    "array_2": np.array([1.0, 2.0]),
    "array_str": np.array(["pbd"]),
    "ragged": [1, [2], 3, 4, 5],
    "deep_100000": DEEP,
    "list_2": [1.0, 2.0],
    "list_4": [1.0, 2.0, 3.0, 4.0],
    "list_empty": [],
    "dict": {"a": 1},
    "vec_1e308": [1e308, 0.0, 0.0],
    "vec_nan": [math.nan, 0.0, 0.0],
    "vec_int_1e400": [10**400, 0, 0],
    "vec_str": ["a", "b", "c"],
    "vec_none": [None, None, None],
    "vec_bool": [True, False, True],
}


# ----------------------------------------------------------------------------------------------
# Parameter kinds and the oracle
# ----------------------------------------------------------------------------------------------

class Real:
    """A finite real number in [low, high] (open ends where asked); None allowed if ``none``."""

    def __init__(self, low=None, high=None, *, low_open=False, high_open=False, none=False, gap=None):
        self.low, self.high, self.low_open, self.high_open, self.none = low, high, low_open, high_open, none
        self.gap = gap  # values in (0, gap) are rejected (Cloth's compliance)


class Int:
    """An integer (not a bool, not a float) in [low, high]."""

    def __init__(self, low=None, high=None, *, none=False):
        self.low, self.high, self.none = low, high, none


class Vec:
    """Three finite numbers (not bools), each of magnitude <= limit (gravity 1e4, wind 1e3)."""

    def __init__(self, limit: float):
        self.limit = limit


class Choice:
    def __init__(self, options, *, none=False):
        self.options, self.none = tuple(options), none


class Flag:
    """True or False (Python or NumPy bool)."""


class PerKind:
    """One number, or [stretch, shear, bend] (Cloth's compliance, stiffness, damping)."""

    def __init__(self, real: Real):
        self.real = real


class Mass:
    """One number or a list of n numbers (NewtonsCradle's mass)."""

    def __init__(self, real: Real, n: int):
        self.real, self.n = real, n


class Colliders:
    """A list of collider dicts; the empty list is valid."""


class Points:
    """An (N, 3) array of finite numbers."""

    def __init__(self, *, none=False):
        self.none = none


class Opaque:
    """Something no hostile value is (a path, a callable, an njit function, a tuple)."""


def _is_bool(value) -> bool:
    return isinstance(value, (bool, np.bool_))


def _real_verdict(spec: Real, value) -> str:
    if value is None:
        return "ok" if spec.none else "bad"
    if _is_bool(value) or not isinstance(value, numbers.Real):
        return "bad"
    try:
        number = float(value)
    except OverflowError:
        return "bad"
    if not math.isfinite(number):
        return "bad"
    if spec.low is not None and (number < spec.low or (spec.low_open and number == spec.low)):
        return "bad"
    if spec.high is not None and (number > spec.high or (spec.high_open and number == spec.high)):
        return "bad"
    if spec.gap is not None and 0.0 < number < spec.gap:
        return "bad"
    return "maybe"  # in range, but hostile values in range are extremes (5e-324, 1e308)


def _int_verdict(spec: Int, value) -> str:
    if value is None:
        return "ok" if spec.none else "bad"
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        return "bad"
    number = int(value)
    if (spec.low is not None and number < spec.low) or (spec.high is not None and number > spec.high):
        return "bad"
    return "maybe"


def _flat_list(value, length=None) -> bool:
    """A list/tuple/1-D array of scalars (no nested sequences), of ``length`` items if given."""
    if isinstance(value, np.ndarray):
        return value.ndim == 1 and (length is None or value.shape[0] == length)
    if not isinstance(value, (list, tuple)):
        return False
    if length is not None and len(value) != length:
        return False
    return not any(isinstance(item, (list, tuple, dict, np.ndarray)) for item in value)


def verdict(spec, value) -> str:
    """ "bad", "ok" or "maybe" for ``value`` given to a parameter of kind ``spec``."""
    if isinstance(spec, Real):
        return _real_verdict(spec, value)
    if isinstance(spec, Int):
        return _int_verdict(spec, value)
    if isinstance(spec, Choice):
        if value is None:
            return "ok" if spec.none else "bad"
        return "ok" if isinstance(value, str) and value in spec.options else "bad"
    if isinstance(spec, Flag):
        return "ok" if _is_bool(value) else "bad"
    if isinstance(spec, PerKind):
        if _flat_list(value):
            if len(value) != 3:
                return "bad"
            verdicts = [_real_verdict(spec.real, item) if item is not None else "bad" for item in list(value)]
            return "bad" if "bad" in verdicts else "maybe"
        if isinstance(value, (list, tuple, dict, np.ndarray)):
            return "bad"
        return "bad" if value is None else _real_verdict(spec.real, value)
    if isinstance(spec, Mass):
        if isinstance(value, (list, tuple, dict, np.ndarray)):
            if not _flat_list(value, spec.n):
                return "bad"
            verdicts = [_real_verdict(spec.real, item) if item is not None else "bad" for item in list(value)]
            return "bad" if "bad" in verdicts else "maybe"
        return "bad" if value is None else _real_verdict(spec.real, value)
    if isinstance(spec, Colliders):
        return "ok" if isinstance(value, (list, tuple)) and len(value) == 0 else "bad"
    if isinstance(spec, Points):
        if value is None:
            return "ok" if spec.none else "bad"
        return "bad"  # no hostile value is an (N, 3) array of finite numbers
    if isinstance(spec, Vec):
        if not _flat_list(value, 3):
            return "bad"
        component = Real(-spec.limit, spec.limit)
        return "bad" if any(item is None or _real_verdict(component, item) == "bad" for item in list(value)) \
            else "maybe"
    if isinstance(spec, Opaque):
        return "bad"
    raise AssertionError(f"unknown spec {spec!r}")


# ----------------------------------------------------------------------------------------------
# Entry points and their parameters (ranges at the base arguments each entry point uses)
# ----------------------------------------------------------------------------------------------

GRANULAR_BASE = {"n_particles": 50}
GRANULAR_SPECS = {
    "n_particles": Int(1, 10_000_000), "radius": Real(0.01, 0.5), "density": Real(0.0, 1e5, low_open=True),
    "emitter_rate": Real(0.0, 1e6), "emitter_speed": Real(0.0, 100.0), "restitution": Real(0.0, 1.0),
    "friction": Real(0.0, 10.0), "static_friction": Real(0.0, 10.0, none=True),
    "model": Choice(("pbd", "dem")), "integrator": Choice(physim.integrators.METHODS),
    "substeps": Int(1, 100_000, none=True), "iterations": Int(1, 1000),
    "stiffness": Real(0.0, None, low_open=True), "gravity": Vec(1e4), "prefill": Flag(),
    "seed": Int(0, 2**63 - 1),
}

CLOTH_BASE = {"nx": 4, "ny": 3}  # spacing 0.2, thickness 0.16: pole_height > 2 * 0.2 + 0.08
CLOTH_SPECS = {
    "nx": Int(2, 1024), "ny": Int(1, 20),  # ny > 20: the flag is taller than the pole
    "spacing": Real(1e-4, 100.0),
    "areal_density": Real(0.0, 1e3, low_open=True), "model": Choice(("xpbd", "springs")),
    "integrator": Choice(physim.integrators.METHODS), "substeps": Int(1, 10_000, none=True),
    "compliance": PerKind(Real(0.0, None, gap=1e-12)), "stiffness": PerKind(Real(0.0, None)),
    "damping": PerKind(Real(0.0, None)), "linear_damping": Real(0.0, 1e3), "wind": Vec(1e3),
    "gust_strength": Real(0.0, 2.0), "gust_frequency": Real(0.0, 100.0), "air_density": Real(0.0, 1e4),
    "drag_coefficient": Real(0.0, 100.0), "lift_coefficient": Real(-100.0, 100.0),
    "layout": Choice(("flag", "sheet")), "pinned": Choice(("pole", "corners"), none=True),
    "pole_radius": Real(0.0, 100.0, low_open=True), "pole_height": Real(0.48, 1000.0, low_open=True),
    "sheet_height": Real(-1e4, 1e4), "ground": Flag(), "friction": Real(0.0, 10.0), "colliders": Colliders(),
    "self_collision": Flag(), "thickness": Real(0.0, 0.2, low_open=True, high_open=True, none=True),
    "self_friction": Real(0.0, 1.0), "gravity": Vec(1e4), "seed": Int(0, None),
}

CRADLE_BASE: dict = {}  # 5 balls of radius 0.2 on rods of 3.2 m below pivots at 3.5 m
CRADLE_SPECS = {
    "n_balls": Int(1, 10_000), "radius": Real(0.0, 0.3, low_open=True),
    "mass": Mass(Real(0.0, 1e6, low_open=True), 5), "rod_length": Real(0.0, 3.3, low_open=True),
    "pivot_spacing": Real(0.4, 1000.0, none=True), "pivot_height": Real(3.4, 1e4), "lifted": Int(0, 5),
    "angle_deg": Real(0.0, 90.0), "restitution": Real(0.0, 1.0), "damping": Real(0.0, 100.0),
    "gravity": Real(0.0, 1e4, low_open=True), "integrator": Choice(physim.integrators.METHODS),
    "substeps": Int(1, 100_000, none=True), "contact": Choice(("impulse", "hertz")),
    "youngs_modulus": Real(0.0, 1e13, low_open=True), "poisson_ratio": Real(0.0, 0.5, high_open=True),
    "seed": Int(0, None),
}


@numba.njit(cache=True)
def spring(x, v, t, out):
    out[:] = -x


INTEGRATE_BASE = {"method": "symplectic_euler", "x0": np.ones((2, 3)), "v0": np.zeros((2, 3)),
                  "accel": spring, "dt": 0.01, "n_steps": 2}
INTEGRATE_SPECS = {
    "method": Choice(physim.integrators.METHODS), "x0": Points(), "v0": Points(), "accel": Opaque(),
    "dt": Real(0.0, None, low_open=True), "n_steps": Int(0, 2**53), "t0": Real(None, None), "args": Opaque(),
    "parallel": Choice((), none=True),  # None, True, False: see _parallel_verdict
}

class TooManySteps(Exception):
    """physim.integrate went on to run more than MAX_RUN_STEPS steps (it accepted n_steps)."""


MAX_RUN_STEPS = 10_000


@contextlib.contextmanager
def no_long_runs():
    """Stop physim.integrate from running an accepted absurd n_steps (10**20 would hang the tests):
    the compiled loop raises TooManySteps instead of starting more than MAX_RUN_STEPS steps."""
    real = physim.integrators._kernels

    def guarded_kernels(*arguments, **keywords):
        step, run, record = real(*arguments, **keywords)

        def guarded(step, accel, args, x, v, t0, c, n_steps, work, count):
            if not 0 <= n_steps <= MAX_RUN_STEPS:
                raise TooManySteps(f"integrate started a run of n_steps={n_steps!r}")
            return run(step, accel, args, x, v, t0, c, n_steps, work, count)

        return step, guarded, record

    physim.integrators._kernels = guarded_kernels
    try:
        yield
    finally:
        physim.integrators._kernels = real


_SCENES: dict = {}


def shared_scene(kind: str):
    """One small scene of each kind, stepped once (warm), shared by the tests that must not change it."""
    if kind not in _SCENES:
        scene = {"Granular": lambda: Granular(n_particles=20), "Cloth": lambda: Cloth(nx=4, ny=3),
                 "NewtonsCradle": lambda: NewtonsCradle()}[kind]()
        scene.step(DT)
        _SCENES[kind] = scene
    return _SCENES[kind]


class Call:
    """One call of an entry point with ``value`` for parameter ``name``.

    ``run()`` performs it; ``unchanged()`` asserts that a rejected call left no trace;
    ``accepted()`` checks what an accepted call must leave behind.
    """

    scene = None

    def __init__(self, entry: str, name: str, value) -> None:
        self.entry, self.name, self.value = entry, name, value

    def run(self):
        entry, name, value = self.entry, self.name, self.value
        if entry in ("Granular", "Cloth", "NewtonsCradle"):
            cls = {"Granular": Granular, "Cloth": Cloth, "NewtonsCradle": NewtonsCradle}[entry]
            base = {"Granular": GRANULAR_BASE, "Cloth": CLOTH_BASE, "NewtonsCradle": CRADLE_BASE}[entry]
            return cls(**{**base, name: value})
        if entry.endswith(".step"):
            self.scene = shared_scene(entry.split(".")[0])
            self._before = (self.scene.state_digest(), self.scene.steps, self.scene.time)
            return self.scene.step(value)
        if entry == "Granular.emitter_rate":
            self.scene = shared_scene("Granular")
            self._rate = self.scene.emitter_rate
            self._before = (self.scene.state_digest(), self.scene.steps, self.scene.time)
            self.scene.emitter_rate = value
            return None
        if entry == "Cloth.wind":
            self.scene = shared_scene("Cloth")
            self._before = (self.scene.state_digest(), self.scene.steps, self.scene.time)
            self.scene.wind = value
            return None
        if entry == "Granular.place":
            self.scene = shared_scene("Granular")
            self._before = (self.scene.state_digest(), self.scene.steps, self.scene.time)
            arguments = {"positions": [[0.0, 1.0, 0.0]], "velocities": None, name: value}
            return self.scene.place(**arguments)
        if entry.endswith(".load"):
            cls = {"Granular": Granular, "Cloth": Cloth, "NewtonsCradle": NewtonsCradle}[entry.split(".")[0]]
            return cls.load(value)
        if entry == "FixedStepper":
            return FixedStepper(**{name: value})
        if entry == "FixedStepper.advance":
            self.stepper = FixedStepper(dt=0.01, max_steps_per_frame=8)
            self.calls = []
            arguments = {"elapsed_seconds": 0.05, "step_fn": self.calls.append, name: value}
            return self.stepper.advance(**arguments)
        if entry == "integrate":
            with no_long_runs():
                return physim.integrate(**{**INTEGRATE_BASE, name: value})
        if entry == "set_num_threads":
            try:
                return physim.set_num_threads(value)
            finally:
                numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        if entry == "grid.pairs":
            arguments = {"positions": np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [1.0, 1.0, 1.0]]),
                         "radius": 0.1, name: value}
            return _grid.pairs(**arguments)
        raise AssertionError(entry)

    def unchanged(self) -> None:
        if self.scene is not None:
            after = (self.scene.state_digest(), self.scene.steps, self.scene.time)
            assert after == self._before, f"the rejected {self.entry}({self.name}=...) changed the scene"

    def accepted(self, result) -> None:
        if self.entry == "Granular.emitter_rate":
            self.scene.emitter_rate = self._rate
        if self.entry == "FixedStepper.advance":
            assert 0.0 <= result < 1.0, f"alpha {result!r} outside [0, 1)"
            assert math.isfinite(self.stepper.accumulator) and 0.0 <= self.stepper.accumulator < self.stepper.dt
            assert len(self.calls) <= self.stepper.max_steps_per_frame


ENTRY_SPECS: dict[str, dict] = {
    "Granular": GRANULAR_SPECS,
    "Cloth": CLOTH_SPECS,
    "NewtonsCradle": CRADLE_SPECS,
    "Granular.step": {"dt": Real(1e-9, 1.0)},
    "Cloth.step": {"dt": Real(1e-9, 1.0)},
    "NewtonsCradle.step": {"dt": Real(1e-9, 1.0)},
    "Granular.emitter_rate": {"emitter_rate": Real(0.0, 1e6)},
    "Cloth.wind": {"wind": Vec(1e3)},
    "Granular.place": {"positions": Points(), "velocities": Points(none=True)},
    "Granular.load": {"path": Opaque()},
    "Cloth.load": {"path": Opaque()},
    "NewtonsCradle.load": {"path": Opaque()},
    "FixedStepper": {"dt": Real(0.0, 10.0, low_open=True), "max_steps_per_frame": Int(1, 1000)},
    "FixedStepper.advance": {"elapsed_seconds": Real(0.0, None), "step_fn": Opaque()},
    "integrate": INTEGRATE_SPECS,
    "set_num_threads": {"n": Int(1, numba.config.NUMBA_NUM_THREADS)},
    "grid.pairs": {"positions": Points(), "radius": Real(0.0, None, low_open=True)},
}
ENTRY_PARAMS = [(entry, name) for entry, specs in ENTRY_SPECS.items() for name in specs]


def expected(entry: str, name: str, value) -> str:
    if (entry, name) == ("integrate", "parallel"):  # None, True or False (an integer 0 or 1 may pass)
        if value is None or _is_bool(value):
            return "ok"
        return "maybe" if isinstance(value, numbers.Integral) and int(value) in (0, 1) else "bad"
    if (entry, name) == ("integrate", "n_steps") and _int_verdict(Int(10_000, 2**53), value) == "maybe":
        return "skip"  # valid, but too many steps to run here
    if entry.endswith(".load") and isinstance(value, str):
        return "bad"  # no such file (the tests run where no file "abc" exists)
    return verdict(ENTRY_SPECS[entry][name], value)


def check(entry: str, name: str, value, label: str) -> None:
    """The contract for one input: see the module docstring."""
    want = expected(entry, name, value)
    call = Call(entry, name, value)
    try:
        result = call.run()
    except ConfigError as error:
        message = str(error)
        assert want != "ok", f"{entry}: the valid {name}={label} was rejected: {message}"
        assert name in message, f"{entry}: the ConfigError for {name}={label} does not name {name!r}: {message}"
        call.unchanged()
        return
    except Exception as error:  # noqa: BLE001 - the point: nothing but ConfigError
        pytest.fail(f"{entry}({name}={label}) raised {type(error).__name__} instead of a ConfigError "
                    f"naming {name!r}: {str(error)[:200]}", pytrace=False)
    assert want != "bad", f"{entry} accepted {name}={label}"
    call.accepted(result)


MATRIX = [pytest.param(entry, name, label, id=f"{entry}-{name}-{label}")
          for entry, name in ENTRY_PARAMS for label in HOSTILE]


@pytest.mark.parametrize("entry, name, label", MATRIX)
def test_hostile_value(entry, name, label):
    check(entry, name, HOSTILE[label], label)


def test_matrix_covers_every_parameter():
    """The matrix names every constructor parameter (a new parameter must be added here)."""
    import inspect

    for entry, cls in (("Granular", Granular), ("Cloth", Cloth), ("NewtonsCradle", NewtonsCradle)):
        names = [p for p in inspect.signature(cls).parameters]
        assert sorted(names) == sorted(ENTRY_SPECS[entry]), entry
    assert sorted(inspect.signature(physim.integrate).parameters) == sorted(INTEGRATE_SPECS)


# --- generated values (hypothesis) ----------------------------------------------------------

_NUMPY_SCALARS = [np.float16, np.float32, np.float64, np.int8, np.int16, np.int32, np.int64, np.uint8,
                  np.uint64, np.complex64, np.complex128, np.bool_]


@st.composite
def numpy_scalars(draw):
    kind = draw(st.sampled_from(_NUMPY_SCALARS))
    if kind is np.bool_:
        return np.bool_(draw(st.booleans()))
    if np.issubdtype(kind, np.integer):
        info = np.iinfo(kind)
        return kind(draw(st.sampled_from([info.min, info.max, 0, -1 if info.min < 0 else 1])))
    if np.issubdtype(kind, np.complexfloating):
        return kind(complex(draw(st.floats(-10, 10)), draw(st.floats(-10, 10).filter(lambda y: y != 0))))
    info = np.finfo(kind)
    return kind(draw(st.sampled_from([np.nan, np.inf, -np.inf, float(info.max), -float(info.max),
                                      float(info.tiny), float(info.smallest_subnormal)])))


def nested(depth: int) -> list:
    return _deep_list(depth)


HOSTILE_GENERATED = st.one_of(
    st.sampled_from(sorted(HOSTILE)).map(lambda label: ("list:" + label, HOSTILE[label])),
    st.integers(min_value=2**63, max_value=10**500).map(lambda n: (f"int 2**{n.bit_length() - 1}+", n)),
    st.integers(min_value=2**63, max_value=10**500).map(lambda n: (f"int -2**{n.bit_length() - 1}-", -n)),
    st.one_of(st.floats(min_value=1e4), st.floats(max_value=-1e4),
              st.sampled_from([math.nan, 5e-324, -5e-324, 1e-300, 1e-10])).map(lambda x: (f"float {x!r}", x)),
    st.text(max_size=8).map(lambda s: (f"text {s!r}", s)),
    st.binary(max_size=4).map(lambda b: (f"bytes {b!r}", b)),
    numpy_scalars().map(lambda x: (f"numpy {type(x).__name__}({x!r})", x)),
    st.integers(1, 3000).map(lambda d: (f"nested list of depth {d}", nested(d))),
    st.lists(st.one_of(st.floats(allow_nan=True), st.none(), st.text(max_size=2)), max_size=6)
    .map(lambda items: (f"list {items!r}", items)),
)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(target=st.sampled_from(ENTRY_PARAMS), labelled=HOSTILE_GENERATED)
def test_generated_hostile_values(target, labelled):
    entry, name = target
    label, value = labelled
    assume(expected(entry, name, value) != "skip")
    check(entry, name, value, label)


# ----------------------------------------------------------------------------------------------
# A (continued): valid NumPy scalars and values are accepted
# ----------------------------------------------------------------------------------------------

def test_numpy_scalars_are_accepted_and_the_scene_saves(tmp_path):
    box = Granular(n_particles=np.int64(30), radius=np.float64(0.05), density=np.float32(2500.0),
                   restitution=np.float64(0.3), substeps=np.int32(4), gravity=np.array([0.0, -9.81, 0.0]),
                   prefill=np.bool_(True), seed=np.uint8(3))
    box.step(np.float64(DT))
    box.emitter_rate = np.float64(10.0)
    box.save(tmp_path / "box.npz")  # params stay JSON-serialisable
    again = Granular.load(tmp_path / "box.npz")
    box.step(DT)
    again.step(DT)
    assert again.state_digest() == box.state_digest()

    cloth = Cloth(nx=np.int64(4), ny=np.int64(3), spacing=np.float64(0.2), compliance=np.array([0.0, 1e-4, 1e-2]),
                  wind=np.array([1.0, 0.0, 0.0]), substeps=np.int64(4))
    cloth.wind = np.array([2.0, 0.0, 0.0], dtype=np.float32)
    cloth.step(np.float32(DT))
    cloth.save(tmp_path / "cloth.npz")
    assert np.array_equal(Cloth.load(tmp_path / "cloth.npz").wind, [2.0, 0.0, 0.0])

    cradle = NewtonsCradle(n_balls=np.int64(5), mass=np.array([1.0, 2.0, 3.0, 4.0, 5.0]), lifted=np.int8(2),
                           gravity=np.float64(9.81))
    cradle.step(np.float64(DT))
    cradle.save(tmp_path / "cradle.npz")
    assert NewtonsCradle.load(tmp_path / "cradle.npz").params["mass"] == [1.0, 2.0, 3.0, 4.0, 5.0]


def test_numpy_scalars_are_accepted_by_the_functions():
    stepper = FixedStepper(dt=np.float64(0.01), max_steps_per_frame=np.int64(4))
    calls = []
    alpha = stepper.advance(np.float32(0.025), calls.append)
    assert len(calls) == 2 and 0.0 <= alpha < 1.0
    x, v = physim.integrate("symplectic_euler", np.ones((2, 3)), np.zeros((2, 3)), spring, np.float64(0.01),
                            np.int64(5), t0=np.float32(0.0))
    assert np.all(x < 1.0) and np.all(np.isfinite(v))
    x0, _ = physim.integrate("rk4", np.ones((2, 3)), np.zeros((2, 3)), spring, 0.01, 0)
    assert np.array_equal(x0, np.ones((2, 3)))  # n_steps = 0 is valid
    try:
        physim.set_num_threads(np.int64(1))
        assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    pairs = _grid.pairs(np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]), np.float64(0.1))
    assert pairs.tolist() == [[0, 1]]


# ----------------------------------------------------------------------------------------------
# B: stated limits of absurd magnitudes
# ----------------------------------------------------------------------------------------------

def _sphere(center, radius):
    return [{"type": "sphere", "center": center, "radius": radius}]


LIMITS_REJECTED = [
    ("granular_gravity_1e5", lambda: Granular(n_particles=10, gravity=(0.0, -1e5, 0.0)), "gravity"),
    ("granular_gravity_x_2e4", lambda: Granular(n_particles=10, gravity=(2e4, 0.0, 0.0)), "gravity"),
    ("cloth_gravity_2e4", lambda: Cloth(**CLOTH_BASE, gravity=(0.0, -2e4, 0.0)), "gravity"),
    ("cradle_gravity_2e4", lambda: NewtonsCradle(gravity=2e4), "gravity"),
    ("cloth_wind_2e3", lambda: Cloth(**CLOTH_BASE, wind=(2e3, 0.0, 0.0)), "wind"),
    ("cloth_wind_z_1e4", lambda: Cloth(**CLOTH_BASE, wind=(0.0, 0.0, -1e4)), "wind"),
    ("granular_density_2e5", lambda: Granular(n_particles=10, density=2e5), "density"),
    ("granular_density_1e300", lambda: Granular(n_particles=10, density=1e300), "density"),
    ("cradle_mass_2e6", lambda: NewtonsCradle(mass=2e6), "mass"),
    ("cradle_mass_list_2e6", lambda: NewtonsCradle(mass=[1.0, 1.0, 1.0, 1.0, 2e6]), "mass"),
    ("cloth_areal_density_2e3", lambda: Cloth(**CLOTH_BASE, areal_density=2e3), "areal_density"),
    ("cloth_areal_density_1e300", lambda: Cloth(**CLOTH_BASE, areal_density=1e300), "areal_density"),
    ("sphere_radius_2e6", lambda: Cloth(**CLOTH_BASE, colliders=_sphere([0.0, 0.0, 0.0], 2e6)), "colliders+radius"),
    ("sphere_center_2e6", lambda: Cloth(**CLOTH_BASE, colliders=_sphere([2e6, 0.0, 0.0], 0.5)), "colliders+center"),
    ("sphere_center_1e300", lambda: Cloth(**CLOTH_BASE, colliders=_sphere([0.0, 1e300, 0.0], 0.5)), "colliders+center"),
    ("capsule_p1_2e6", lambda: Cloth(**CLOTH_BASE, colliders=[
        {"type": "capsule", "p0": [0.0, 0.0, 1.0], "p1": [0.0, -2e6, 1.0], "radius": 0.1}]), "colliders+p1"),
    ("capsule_radius_1e7", lambda: Cloth(**CLOTH_BASE, colliders=[
        {"type": "capsule", "p0": [0.0, 0.0, 1.0], "p1": [1.0, 0.0, 1.0], "radius": 1e7}]), "colliders+radius"),
    ("box_max_2e6", lambda: Cloth(**CLOTH_BASE, colliders=[
        {"type": "box", "min": [-1.0, -1.0, -1.0], "max": [1.0, 1.0, 2e6]}]), "colliders+max"),
    ("box_min_2e6", lambda: Cloth(**CLOTH_BASE, colliders=[
        {"type": "box", "min": [-2e6, -1.0, -1.0], "max": [1.0, 1.0, 1.0]}]), "colliders+min"),
    ("cloth_spacing_1e-300", lambda: Cloth(spacing=1e-300), "spacing"),
    ("cloth_spacing_5e-324", lambda: Cloth(spacing=5e-324), "spacing"),
    ("cloth_spacing_5e-5", lambda: Cloth(spacing=5e-5), "spacing"),
    ("integrate_n_steps_1e20", lambda: physim.integrate(**{**INTEGRATE_BASE, "n_steps": 10**20}), "n_steps"),
    ("integrate_n_steps_2**53+1", lambda: physim.integrate(**{**INTEGRATE_BASE, "n_steps": 2**53 + 1}),
     "n_steps"),
]


@pytest.mark.parametrize("make, name", [pytest.param(make, name, id=case) for case, make, name in LIMITS_REJECTED])
def test_absurd_magnitudes_are_rejected(make, name):
    with pytest.raises(ConfigError) as info, no_long_runs():
        make()
    for part in name.split("+"):  # a collider's error names the parameter and the field
        assert part in str(info.value), part
    if name == "spacing":
        assert "rest_lengths" not in str(info.value)  # blame the parameter, not a derived array


LIMITS_ACCEPTED = [
    ("granular_gravity_1e4", lambda: Granular(n_particles=10, gravity=(0.0, -1e4, 0.0))),
    ("granular_density_1e5", lambda: Granular(n_particles=10, density=1e5)),
    ("cloth_gravity_1e4", lambda: Cloth(**CLOTH_BASE, gravity=(0.0, -1e4, 0.0))),
    ("cloth_wind_1e3", lambda: Cloth(**CLOTH_BASE, wind=(1e3, 0.0, 0.0))),
    ("cloth_areal_density_1e3", lambda: Cloth(**CLOTH_BASE, areal_density=1e3)),
    ("cloth_spacing_1e-4", lambda: Cloth(**CLOTH_BASE, spacing=1e-4)),
    ("sphere_radius_1e6", lambda: Cloth(**CLOTH_BASE, colliders=_sphere([0.0, -1e6, 0.0], 1e6))),
    ("sphere_center_1e6", lambda: Cloth(**CLOTH_BASE, colliders=_sphere([1e6, 0.0, 0.0], 1.0))),
    ("cradle_mass_1e6", lambda: NewtonsCradle(mass=1e6)),
    ("cradle_mass_list_1e6", lambda: NewtonsCradle(mass=[1.0, 1e6, 1.0, 1.0, 1.0])),
]


@pytest.mark.parametrize("make", [pytest.param(make, id=case) for case, make in LIMITS_ACCEPTED])
def test_magnitudes_at_the_limits_are_accepted(make):
    scene = make()
    assert scene.steps == 0 and scene.state_digest()


@pytest.mark.parametrize("kind", ["Granular", "Cloth", "NewtonsCradle"])
@pytest.mark.parametrize("dt", [5e-324, 1e-300, 1e-10, 1.5, 1e308])
def test_step_outside_its_range_is_rejected_and_changes_nothing(kind, dt):
    scene = shared_scene(kind)
    before = (scene.state_digest(), scene.steps, scene.time)
    with pytest.raises(ConfigError, match="dt"):
        scene.step(dt)
    assert (scene.state_digest(), scene.steps, scene.time) == before


def test_step_at_the_ends_of_its_range_is_accepted():
    cradle = NewtonsCradle(lifted=2)
    cradle.step(1e-9)
    cradle.step(1.0)
    assert cradle.steps == 2 and math.isclose(cradle.time, 1.0 + 1e-9)


def test_a_huge_frame_time_does_not_poison_the_stepper():
    stepper = FixedStepper(dt=DT, max_steps_per_frame=8)
    calls = []
    alpha = stepper.advance(1e308, calls.append)
    assert 0.0 <= alpha < 1.0
    assert math.isfinite(stepper.accumulator) and 0.0 <= stepper.accumulator < stepper.dt
    assert 1 <= len(calls) <= 8 and all(dt == stepper.dt for dt in calls)
    assert not math.isnan(stepper.dropped_seconds)
    calls.clear()
    alpha = stepper.advance(stepper.dt, calls.append)
    assert len(calls) == 1 and 0.0 <= alpha < 1.0
    assert math.isfinite(stepper.accumulator) and 0.0 <= stepper.accumulator < stepper.dt


@pytest.mark.parametrize("elapsed", [1e300, 1e30, 1e18])
def test_large_frame_times_keep_the_stepper_sane(elapsed):
    stepper = FixedStepper(dt=0.01, max_steps_per_frame=3)
    calls = []
    alpha = stepper.advance(elapsed, calls.append)
    assert len(calls) <= 3 and 0.0 <= alpha < 1.0
    assert math.isfinite(stepper.accumulator) and 0.0 <= stepper.accumulator < stepper.dt
    calls.clear()
    stepper.advance(0.01, calls.append)
    assert len(calls) == 1


def test_a_tiny_stepper_dt_is_rejected_or_sane():
    try:
        stepper = FixedStepper(dt=5e-324, max_steps_per_frame=8)
    except ConfigError as error:
        assert "dt" in str(error)
        return
    calls = []
    alpha = stepper.advance(1.0, calls.append)
    assert len(calls) <= 8 and 0.0 <= alpha < 1.0
    assert math.isfinite(stepper.accumulator) and 0.0 <= stepper.accumulator < stepper.dt


# ----------------------------------------------------------------------------------------------
# C: every step is guarded
# ----------------------------------------------------------------------------------------------

def test_wind_at_the_limit_constructs_and_steps_or_diverges_cleanly():
    flag = Cloth(**CLOTH_BASE, wind=(1e3, 0.0, 0.0))
    before = flag.state_digest()
    try:
        flag.step(DT)
    except SimulationDiverged:
        assert flag.state_digest() == before and flag.steps == 0
    else:
        assert flag.steps == 1 and np.all(np.isfinite(flag.positions))


@pytest.mark.parametrize("wind", [(1e4, 0.0, 0.0), (0.0, -2e3, 0.0), (1e308, 0.0, 0.0)])
def test_a_huge_live_wind_is_rejected_by_the_setter(wind):
    flag = shared_scene("Cloth")
    before = (flag.state_digest(), flag.wind.tolist())
    with pytest.raises(ConfigError, match="wind"):
        flag.wind = wind
    assert (flag.state_digest(), flag.wind.tolist()) == before


def test_a_live_wind_at_the_limit_is_accepted():
    flag = Cloth(**CLOTH_BASE)
    flag.wind = (1e3, 0.0, 0.0)
    assert flag.wind.tolist() == [1e3, 0.0, 0.0]


def test_a_hand_written_absurd_wind_diverges_and_the_scene_recovers():
    flag = Cloth(nx=8, ny=6)
    flag.step(DT)
    flag.state.wind[:] = 1e308
    before = (flag.state_digest(), flag.steps, flag.time)
    with pytest.raises(SimulationDiverged):
        flag.step(DT)
    assert (flag.state_digest(), flag.steps, flag.time) == before
    flag.state.wind[:] = (4.0, 0.0, 2.5)
    flag.step(DT)
    assert flag.steps == 2 and np.all(np.isfinite(flag.positions))


def _hand_edits():
    def granular_velocity(box):
        box.state.velocities[0] = 1e308

    def cradle_velocity(cradle):
        cradle.state.angular_velocities[:] = 1e308

    def cloth_velocity(flag):
        flag.state.velocities[3] = (1e308, -1e308, 1e308)

    return [pytest.param(lambda: Granular(n_particles=20, prefill=True), granular_velocity, id="granular-velocity"),
            pytest.param(lambda: NewtonsCradle(lifted=2), cradle_velocity, id="cradle-angular_velocity"),
            pytest.param(lambda: Cloth(**CLOTH_BASE), cloth_velocity, id="cloth-velocity")]


@pytest.mark.parametrize("make, edit", _hand_edits())
def test_a_hand_written_absurd_state_diverges_without_a_config_error(make, edit):
    scene = make()
    scene.step(DT)
    edit(scene)
    before = (scene.state_digest(), scene.steps, scene.time)
    with pytest.raises(SimulationDiverged):
        scene.step(DT)
    assert (scene.state_digest(), scene.steps, scene.time) == before


@pytest.mark.parametrize("make", [pytest.param(lambda: Granular(n_particles=20, prefill=True), id="granular"),
                                  pytest.param(lambda: Granular(n_particles=20, model="dem"), id="granular-dem"),
                                  pytest.param(lambda: Cloth(**CLOTH_BASE), id="cloth"),
                                  pytest.param(lambda: NewtonsCradle(lifted=2), id="cradle")])
def test_an_exception_inside_a_step_restores_the_state(make):
    scene = make()
    scene.step(DT)
    before = (scene.state_digest(), scene.steps, scene.time)
    real_advance = scene._advance

    def failing(dt):
        real_advance(dt)  # the state has moved on ...
        raise RuntimeError("injected failure inside the step")  # ... and then the step fails

    scene._advance = failing
    with pytest.raises(Exception):  # noqa: B017 - any exception: the state must be restored
        scene.step(DT)
    assert (scene.state_digest(), scene.steps, scene.time) == before
    del scene._advance
    scene.step(DT)
    assert scene.steps == before[1] + 1


def test_a_particle_placed_in_the_floor_does_not_diverge_falsely():
    box = Granular(n_particles=10, emitter_rate=0)
    box.place([[0.0, 0.02, 0.0]])
    for _ in range(20):
        box.step(DT)  # today: SimulationDiverged (the energy bound goes negative)
    assert box.steps == 20 and np.all(np.isfinite(box.positions))
    assert box.positions.shape == (1, 3) and box.positions[0, 1] >= 0.0


def test_a_particle_placed_at_rest_on_the_floor_stays_there():
    box = Granular(n_particles=10, emitter_rate=0)
    box.place([[0.5, 0.05, 0.5]])
    for _ in range(20):
        box.step(DT)
    assert np.all(np.isfinite(box.state.positions)) and np.all(np.isfinite(box.state.velocities))
    np.testing.assert_allclose(box.positions, [[0.5, 0.05, 0.5]], atol=2e-3)


# ----------------------------------------------------------------------------------------------
# D: model-choice strings
# ----------------------------------------------------------------------------------------------

CHOICES = [
    ("granular_model", lambda: Granular(n_particles=10, model=np.array(["pbd"])), "model"),
    ("granular_model_0d", lambda: Granular(n_particles=10, model=np.array("pbd")), "model"),
    ("granular_integrator", lambda: Granular(n_particles=10, model="dem", integrator=np.array(["ab2"])),
     "integrator"),
    ("cloth_pinned", lambda: Cloth(**CLOTH_BASE, pinned=np.array(["pole"])), "pinned"),
    ("cloth_pinned_list", lambda: Cloth(**CLOTH_BASE, pinned=["pole"]), "pinned"),
    ("cloth_model", lambda: Cloth(**CLOTH_BASE, model=np.array(["xpbd"])), "model"),
    ("cloth_layout", lambda: Cloth(**CLOTH_BASE, layout=np.array(["flag"])), "layout"),
    ("cradle_contact", lambda: NewtonsCradle(contact=np.array(["impulse"])), "contact"),
    ("cradle_integrator", lambda: NewtonsCradle(integrator=np.array(["rk4"])), "integrator"),
    ("cradle_mass_ragged", lambda: NewtonsCradle(mass=[1, [2], 3, 4, 5]), "mass"),
    ("cradle_mass_nested", lambda: NewtonsCradle(mass=[[1, 2, 3, 4, 5]]), "mass"),
    ("integrate_method", lambda: physim.integrate(**{**INTEGRATE_BASE, "method": np.array(["rk4"])}), "method"),
]


@pytest.mark.parametrize("make, name", [pytest.param(make, name, id=case) for case, make, name in CHOICES])
def test_a_choice_must_be_a_plain_string(make, name):
    with pytest.raises(ConfigError) as info:
        make()
    assert name in str(info.value)


def test_choice_strings_of_numpy_type_are_accepted_and_save(tmp_path):
    """np.str_ is a str: accepted, and the saved params are plain JSON."""
    flag = Cloth(**CLOTH_BASE, pinned=np.str_("corners"), layout=np.str_("sheet"))
    flag.save(tmp_path / "flag.npz")
    assert Cloth.load(tmp_path / "flag.npz").params["pinned"] == "corners"
