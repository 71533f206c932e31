"""Time-stepping kernels for second-order systems x'' = a(x, v, t) over (N, 3) arrays.

Six methods, one kernel each, all advancing ``x`` and ``v`` in place by one step ``h``::

    euler             x += h v_n;            v += h a_n                       order 1, unstable
    symplectic_euler  v += h a_n;            x += h v_{n+1}                   order 1, symplectic
    verlet            x_{n+1} = 2 x_n - x_{n-1} + h^2 a_n  (Stoermer, summed) order 2, symplectic
    velocity_verlet   v += h/2 a_n; x += h v; v += h/2 a_{n+1}                order 2, symplectic
    rk4               classical Runge-Kutta on (x, v)                         order 4
    ab2               y_{n+1} = y_n + h/2 (3 f_n - f_{n-1}), first step Euler order 2, unstable

``accel(x, v, t, out, *args)`` is an ``@numba.njit`` function writing accelerations (m/s^2)
into ``out``; ``args`` is a tuple of extra arrays or scalars (a scene's model), empty for the
public ``accel(x, v, t, out)``.  Methods that reuse earlier evaluations (Verlet's displacement
x_n - x_{n-1} and a_n, velocity Verlet's a_n, AB2's f_{n-1}) keep them in a workspace made by
:meth:`Integrator.workspace`: ``work`` (K, N, 3) and ``count`` (1,) int64, the steps taken with
it.  Both are part of a scene's state (checkpoints save them); set ``count[0] = 0`` after
editing x or v by hand.  ``x``, ``v`` and ``work`` must be C-contiguous: the kernels walk them
as flat (3N,) views (one vectorised loop per stage).  The equations, orders, stability limits
and measured energy behaviour are in docs/physics/integrators.md.

Why kernels take ``accel`` as an argument: one kernel per method serves every force law.
:func:`integrate` and :meth:`Integrator.run` pass it as a first-class function of a fixed
signature (``numba.types.FunctionType``), so their kernels are compiled once per method, dtype
and signature of ``args`` and then cached on disk like every other kernel; only the force law
itself compiles in a new process when it is not cached.  (A kernel that takes the dispatcher
itself cannot be cached: its type holds that one function.)  The scenes call
:meth:`Integrator.step` with their own force kernels, compiled once per process.  Coefficients
(h, h/2, ...) come precomputed in the array's dtype, so float32 state stays float32.
"""

from __future__ import annotations

import functools
import types
from dataclasses import dataclass
from typing import Callable

import numba
import numpy as np
from numba import prange

from . import _validate
from .errors import ConfigError

# Indices into the coefficient array every kernel receives (all in the state's dtype).
_H, _HALF_H, _SIXTH_H, _H2, _THREE_HALF_H = range(5)

#: Above this many particles the kernels run their element-wise loops in parallel.
PARALLEL_THRESHOLD = 20_000


@numba.njit(cache=True)
def fill_coefficients(c, dt):
    """Write the step coefficients (h, h/2, h/6, h^2, 3h/2) of a step of ``dt`` s into ``c``
    (5,), in its dtype (each computed in float64, then rounded once): a step's way, allocating
    nothing."""
    c[_H] = dt
    c[_HALF_H] = dt / 2.0
    c[_SIXTH_H] = dt / 6.0
    c[_H2] = dt * dt
    c[_THREE_HALF_H] = 1.5 * dt


def coefficients(dt: float, dtype) -> np.ndarray:
    """The step coefficients (h, h/2, h/6, h^2, 3h/2) in ``dtype``, as a new (5,) array."""
    c = np.empty(5, dtype=dtype)
    fill_coefficients(c, dt)
    return c


# Each kernel walks the state as flat (3N,) views: one element-wise loop that LLVM vectorises.
# The (N, 3) double loop did not vectorise and ran 2-3x slower (measured on 10^6 particles).
# One view per statement: with tuple unpacking (``xf, df = x.reshape(-1), ...``) the parallel
# compiler lost track of the aliasing and dropped the writes (caught by the serial-vs-parallel test).

def _euler(accel, args, x, v, t, c, work, count):
    a = work[0]
    accel(x, v, t, a, *args)
    h = c[_H]
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    af = a.reshape(-1)
    for j in prange(xf.shape[0]):
        xf[j] += h * vf[j]
        vf[j] += h * af[j]
    count[0] += 1


def _symplectic_euler(accel, args, x, v, t, c, work, count):
    a = work[0]
    accel(x, v, t, a, *args)
    h = c[_H]
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    af = a.reshape(-1)
    for j in prange(xf.shape[0]):
        velocity = vf[j] + h * af[j]
        vf[j] = velocity
        xf[j] += h * velocity
    count[0] += 1


def _verlet(accel, args, x, v, t, c, work, count):
    # Summed form (Hairer, Lubich & Wanner, Geometric Numerical Integration, VIII.5): keep the
    # displacement d_n = x_n - x_{n-1} instead of x_{n-1}, so round-off grows like n eps instead
    # of n^2 eps (it matters in float32).  work[0] = d_n, work[1] = a_n (from the previous step).
    h, half_h, h2 = c[_H], c[_HALF_H], c[_H2]
    a = work[1]
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    df = work[0].reshape(-1)
    af = a.reshape(-1)
    if count[0] == 0:
        accel(x, v, t, a, *args)
        for j in prange(xf.shape[0]):  # d_0 = x_0 - x_{-1} from the backward Taylor step
            df[j] = h * vf[j] - half_h * h * af[j]
    for j in prange(xf.shape[0]):  # x_{n+1} = 2 x_n - x_{n-1} + h^2 a_n, as d += h^2 a; x += d
        d = df[j] + h2 * af[j]
        df[j] = d
        xf[j] += d
        # v_{n+1/2} = d_{n+1}/h: velocity-dependent forces see the half-step velocity, as in
        # velocity Verlet.
        vf[j] = d / h
    accel(x, v, t + h, a, *args)
    for j in prange(xf.shape[0]):  # v_{n+1} = v_{n+1/2} + h/2 a_{n+1}: second order
        vf[j] += half_h * af[j]
    count[0] += 1


def _velocity_verlet(accel, args, x, v, t, c, work, count):
    a = work[0]  # a_n, kept from the previous step (first same as last)
    h, half_h = c[_H], c[_HALF_H]
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    af = a.reshape(-1)
    if count[0] == 0:
        accel(x, v, t, a, *args)
    for j in prange(xf.shape[0]):
        velocity = vf[j] + half_h * af[j]
        vf[j] = velocity
        xf[j] += h * velocity
    accel(x, v, t + h, a, *args)
    for j in prange(xf.shape[0]):
        vf[j] += half_h * af[j]
    count[0] += 1


def _rk4(accel, args, x, v, t, c, work, count):
    # work: 0 stage x, 1 stage v, 2 stage a, 3 sum of x slopes, 4 sum of v slopes.
    xs, vs, a = work[0], work[1], work[2]
    h, half_h, sixth_h = c[_H], c[_HALF_H], c[_SIXTH_H]
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    xsf = xs.reshape(-1)
    vsf = vs.reshape(-1)
    af = a.reshape(-1)
    sum_x = work[3].reshape(-1)
    sum_v = work[4].reshape(-1)
    accel(x, v, t, a, *args)  # k1 = (v, a)
    for j in prange(xf.shape[0]):
        sum_x[j] = vf[j]
        sum_v[j] = af[j]
        xsf[j] = xf[j] + half_h * vf[j]
        vsf[j] = vf[j] + half_h * af[j]
    for stage in range(2):  # k2 and k3, both taken at t + h/2 and weighted 2
        accel(xs, vs, t + half_h, a, *args)
        step = half_h if stage == 0 else h
        for j in prange(xf.shape[0]):
            slope_x, slope_v = vsf[j], af[j]
            sum_x[j] += slope_x + slope_x
            sum_v[j] += slope_v + slope_v
            xsf[j] = xf[j] + step * slope_x
            vsf[j] = vf[j] + step * slope_v
    accel(xs, vs, t + h, a, *args)  # k4
    for j in prange(xf.shape[0]):
        xf[j] += sixth_h * (sum_x[j] + vsf[j])
        vf[j] += sixth_h * (sum_v[j] + af[j])
    count[0] += 1


def _ab2(accel, args, x, v, t, c, work, count):
    # work: 0 a_n, 1 v_{n-1}, 2 a_{n-1}.
    a = work[0]
    h, half_h, three_half_h = c[_H], c[_HALF_H], c[_THREE_HALF_H]
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    af = a.reshape(-1)
    previous_v = work[1].reshape(-1)
    previous_a = work[2].reshape(-1)
    accel(x, v, t, a, *args)
    if count[0] == 0:  # the thesis starts AB2 with one explicit Euler step
        for j in prange(xf.shape[0]):
            previous_v[j] = vf[j]
            previous_a[j] = af[j]
            xf[j] += h * vf[j]
            vf[j] += h * af[j]
    else:
        for j in prange(xf.shape[0]):
            vn, an = vf[j], af[j]
            xf[j] += three_half_h * vn - half_h * previous_v[j]
            vf[j] += three_half_h * an - half_h * previous_a[j]
            previous_v[j] = vn
            previous_a[j] = an
    count[0] += 1


def _symplectic_euler_uniform(x, v, acceleration, c):
    # v += h g; x += h v with g the same for every particle: one pass over x and v, no
    # acceleration array (Box2D's integrate-velocities step adds gravity the same way).
    h = c[_H]
    xf = x.reshape(-1)
    vf = v.reshape(-1)
    kick_x = h * acceleration[0]  # h g, the same product the generic kernel forms per element
    kick_y = h * acceleration[1]
    kick_z = h * acceleration[2]
    for i in prange(x.shape[0]):  # unrolled over the 3 components: 1.3x faster than a k loop
        j = 3 * i
        velocity = vf[j] + kick_x
        vf[j] = velocity
        xf[j] += h * velocity
        velocity = vf[j + 1] + kick_y
        vf[j + 1] = velocity
        xf[j + 1] += h * velocity
        velocity = vf[j + 2] + kick_z
        vf[j + 2] = velocity
        xf[j + 2] += h * velocity


def _renamed(function, name: str):
    """A copy of ``function`` called ``name``.  Numba names a cache entry after the function and
    not after its compile options, so a serial and a parallel kernel cached from one function
    would load each other's machine code: each gets its own name."""
    copy = types.FunctionType(function.__code__, function.__globals__, name, function.__defaults__,
                              function.__closure__)
    copy.__qualname__ = name
    return copy


_symplectic_euler_uniform_serial = numba.njit(cache=True)(_symplectic_euler_uniform)
_symplectic_euler_uniform_parallel = numba.njit(cache=True, parallel=True)(
    _renamed(_symplectic_euler_uniform, "_symplectic_euler_uniform_parallel"))


def symplectic_euler_uniform(x: np.ndarray, v: np.ndarray, acceleration: np.ndarray, c: np.ndarray) -> None:
    """One symplectic Euler step under a uniform acceleration, fused into a single pass.

    The generic path (``METHODS["symplectic_euler"].step`` with an ``accel`` that fills an
    (N, 3) array) writes and re-reads that array: 6 (N, 3) arrays of memory traffic per step
    instead of 4.  For a field that is the same everywhere (gravity on free particles) this
    kernel skips it; results equal the generic path's bit for bit.  No workspace is needed.

    Parameters
    ----------
    x, v : (N, 3) C-contiguous float arrays
        Positions (m) and velocities (m/s), advanced in place.
    acceleration : (3,) array in the dtype of x
        The uniform acceleration in m/s^2.
    c : array
        :func:`coefficients` for the step, in the dtype of x.
    """
    parallel = x.shape[0] >= PARALLEL_THRESHOLD
    (_symplectic_euler_uniform_parallel if parallel else _symplectic_euler_uniform_serial)(x, v, acceleration, c)


def _run(step, accel, args, x, v, t0, c, n_steps, work, count):
    """Take ``n_steps`` steps of ``step`` in one compiled loop (no Python per step)."""
    t = t0
    for n in range(n_steps):
        step(accel, args, x, v, t, c, work, count)
        t = t0 + (n + 1) * c[_H]


def _record(step, accel, args, x, v, t0, c, every, work, count, xs, vs):
    """Like :func:`_run`, storing the state after every ``every`` steps in ``xs[m]``, ``vs[m]``."""
    n = 0
    for m in range(xs.shape[0]):
        for _ in range(every):
            step(accel, args, x, v, t0 + n * c[_H], c, work, count)
            n += 1
        for i in range(x.shape[0]):
            for k in range(3):
                xs[m, i, k] = x[i, k]
                vs[m, i, k] = v[i, k]


@dataclass(frozen=True)
class Integrator:
    """One time-stepping method.

    Attributes
    ----------
    name : str
    order : int
        Global order of accuracy (error ~ h^order).
    symplectic : bool
        Preserves phase-space volume: energy error stays bounded, no secular drift.
    work_arrays : int
        K in the (K, N, 3) workspace.
    function : function
        The kernel's Python source ``step(accel, args, x, v, t, c, work, count)``.
    serial, parallel : numba dispatchers
        It compiled with and without ``parallel=True`` for any ``accel`` (once per process);
        :meth:`step` picks one by N (``PARALLEL_THRESHOLD``).
    """

    name: str
    order: int
    symplectic: bool
    work_arrays: int
    function: Callable
    serial: Callable
    parallel: Callable

    def workspace(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fresh ``(work (K, N, 3), count (1,) int64)`` for state like ``x``."""
        return np.zeros((self.work_arrays,) + x.shape, dtype=x.dtype), np.zeros(1, dtype=np.int64)

    def kernel(self, n_particles: int) -> Callable:
        """The serial or parallel compiled step for ``n_particles``."""
        return self.parallel if n_particles >= PARALLEL_THRESHOLD else self.serial

    def step(self, accel, args: tuple, x: np.ndarray, v: np.ndarray, t: float, c: np.ndarray,
             work: np.ndarray, count: np.ndarray) -> None:
        """Advance ``x``, ``v`` in place by one step with coefficients ``c`` (:func:`coefficients`)."""
        self.kernel(x.shape[0])(accel, args, x, v, t, c, work, count)

    def run(self, accel, args: tuple, x: np.ndarray, v: np.ndarray, t0: float, c: np.ndarray,
            n_steps: int, work: np.ndarray, count: np.ndarray) -> None:
        """Advance ``x``, ``v`` in place by ``n_steps`` steps in one compiled loop.

        Continues from ``work``/``count``, so consecutive calls equal one long run.  Arguments
        are not validated (this is the inner loop behind :func:`integrate`).
        """
        step, run, _ = _kernels(self, x, args)
        run(step, accel, args, x, v, t0, c, n_steps, work, count)

    def record(self, accel, args: tuple, x: np.ndarray, v: np.ndarray, t0: float, c: np.ndarray,
               every: int, work: np.ndarray, count: np.ndarray, xs: np.ndarray, vs: np.ndarray) -> None:
        """Like :meth:`run` for ``len(xs) * every`` steps, storing the state after each
        ``every`` steps into ``xs`` and ``vs`` (M, N, 3), preallocated by the caller."""
        step, _, record = _kernels(self, x, args)
        record(step, accel, args, x, v, t0, c, every, work, count, xs, vs)


def _make(name: str, function, order: int, symplectic: bool, work_arrays: int) -> Integrator:
    return Integrator(name, order, symplectic, work_arrays, function,
                      numba.njit(function), numba.njit(parallel=True)(function))


METHODS: dict[str, Integrator] = {
    "euler": _make("euler", _euler, 1, False, 1),
    "symplectic_euler": _make("symplectic_euler", _symplectic_euler, 1, True, 1),
    "verlet": _make("verlet", _verlet, 2, True, 2),
    "velocity_verlet": _make("velocity_verlet", _velocity_verlet, 2, True, 1),
    "rk4": _make("rk4", _rk4, 4, False, 5),
    "ab2": _make("ab2", _ab2, 2, False, 3),
}

#: Global order of accuracy of each method.
ORDER: dict[str, int] = {name: method.order for name, method in METHODS.items()}


@functools.lru_cache(maxsize=None)
def _compiled(name: str, parallel: bool, x_type, args_type) -> tuple[Callable, Callable, Callable]:
    """``(step, run, record)`` of method ``name`` for a force law ``accel(x, v, t, out, *args)``
    with x of Numba type ``x_type`` and args of tuple type ``args_type``; each is compiled (or
    loaded from the disk cache) here, on first use, and takes ``accel`` as a FunctionType."""
    nb = numba.types
    accel = nb.FunctionType(nb.void(x_type, x_type, nb.float64, x_type, *args_type.types))
    coefficients_type = nb.Array(x_type.dtype, 1, "C")
    history = nb.Array(x_type.dtype, 3, "C")
    count = nb.Array(nb.int64, 1, "C")
    step_signature = nb.void(accel, args_type, x_type, x_type, nb.float64, coefficients_type, history, count)
    function = METHODS[name].function
    step = numba.njit(step_signature, cache=True, parallel=parallel)(
        _renamed(function, f"{function.__name__}_{'parallel' if parallel else 'serial'}"))
    step_type = nb.FunctionType(step_signature)
    run = numba.njit(nb.void(step_type, accel, args_type, x_type, x_type, nb.float64, coefficients_type, nb.int64,
                             history, count), cache=True)(_run)
    record = numba.njit(nb.void(step_type, accel, args_type, x_type, x_type, nb.float64, coefficients_type,
                                nb.int64, history, count, history, history), cache=True)(_record)
    return step, run, record


def _kernels(integrator: "Integrator", x: np.ndarray, args: tuple, parallel: bool | None = None):
    """:func:`_compiled` for ``integrator``, the types of ``x`` and ``args``; ``parallel`` None
    picks by N (``PARALLEL_THRESHOLD``)."""
    if parallel is None:
        parallel = x.shape[0] >= PARALLEL_THRESHOLD
    return _compiled(integrator.name, bool(parallel), numba.typeof(x), numba.typeof(args))


def get(method: str) -> Integrator:
    """The :class:`Integrator` called ``method`` (ConfigError if unknown)."""
    return METHODS[_validate.choice("method", method, METHODS)]


def integrate(method: str, x0, v0, accel, dt: float, n_steps: int, t0: float = 0.0,
              args: tuple = (), parallel: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Integrate x'' = accel(x, v, t) from (x0, v0) at t0 for ``n_steps`` steps of ``dt``.

    Parameters
    ----------
    method : str
        A key of :data:`METHODS`.
    x0, v0 : (N, 3) float32 or float64 arrays
        Initial positions (m) and velocities (m/s); not modified.
    accel : numba.njit function ``accel(x, v, t, out, *args) -> None``
        Writes accelerations (m/s^2) into ``out`` (N, 3).
    dt : float
        Step in s, > 0.
    n_steps : int
        Steps to take, >= 0.
    t0 : float
        Start time in s.
    args : tuple
        Extra arguments passed to ``accel`` after ``out``.
    parallel : bool or None
        Force the parallel (True) or serial (False) kernel; None picks by N
        (``PARALLEL_THRESHOLD``).  Both give bitwise identical results.

    Returns
    -------
    x, v : (N, 3) arrays
        The state at t0 + n_steps * dt (new arrays, dtype of x0).

    Examples
    --------
    >>> import numba, numpy as np, physim
    >>> @numba.njit
    ... def spring(x, v, t, out):
    ...     out[:] = -x
    >>> x, v = physim.integrate("rk4", np.ones((1, 3)), np.zeros((1, 3)), spring, 0.01, 314)
    >>> bool(abs(x[0, 0] + 1.0) < 1e-4)   # half a period later, x = -1
    True
    """
    integrator = get(method)
    x = _validate.points("x0", x0, copy=True)
    v = _validate.points("v0", v0, rows=x.shape[0], copy=True).astype(x.dtype, copy=False)
    if not isinstance(accel, numba.core.registry.CPUDispatcher):
        raise ConfigError(f"accel must be a numba.njit function accel(x, v, t, out) (got {type(accel).__name__})")
    dt = _validate.positive("dt", dt)
    n_steps = _validate.integer("n_steps", n_steps, low=0, high=_validate.MAX_STEPS)
    t0 = _validate.number("t0", t0)
    if not isinstance(args, tuple):
        raise ConfigError(f"args must be a tuple (got {type(args).__name__})")
    if not (parallel is None or isinstance(parallel, (bool, np.bool_))):
        raise ConfigError(f"parallel must be None, True or False (got {_validate.describe(parallel)})")
    work, count = integrator.workspace(x)
    step, run, _ = _kernels(integrator, x, args, parallel)
    run(step, accel, args, x, v, t0, coefficients(dt, x.dtype), n_steps, work, count)
    return x, v
