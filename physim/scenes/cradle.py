"""Newton's cradle: k balls in, k balls out, energy kept.

Model: each ball is a pendulum with one angle in the swing plane (x along the row, y up)::

        pivot_i = (P_i, H, 0)          P_i = (i - (N-1)/2) * pivot_spacing
           |\\
           | \\ L (rod, never stretches: it is not a degree of freedom)
           |  \\
           |   O  ball i at (P_i + L sin theta_i, H - L cos theta_i, 0),  radius r, mass m_i

so a rod cannot stretch or drift, and free flight is ``theta'' = -(g/L) sin theta - c theta'``
for every ball on its own (``c`` = ``damping``, 1/s).  Balls only ever touch their neighbours.

Contacts (``contact="impulse"``, the default): rigid balls, resolved by *event-driven ordering
in time* plus *sequential pairwise exchange along touching chains*.  Each substep of length h

1. resolves every touching, approaching neighbour pair at the current time (see below);
2. integrates all balls freely over the rest of the substep into trial arrays;
3. finds the earliest time at which a separated pair closes its gap (bisection on the cubic
   Hermite interpolant of each ball's angle over the trial; only a graze that opens and closes
   within one substep, an overlap of order a h^2, could go unseen);
4. if there is one, integrates everything only up to that time and goes back to 1 (the pair is
   now touching); otherwise the trial becomes the state.

Step 1 sweeps the pairs forwards, then backwards, again and again, giving each touching pair
that approaches a binary impulse J = -(1 + e) v_n / w along the line of centres, until no pair
approaches.  Why this and not a simultaneous (Jacobi/LCP) solve: a touching chain of rigid balls
is the limit of a chain with vanishing gaps, in which the impact travels as a sequence of binary
collisions, ball after ball.  For equal masses and e = 1 a binary collision swaps the two
velocities, so the sweeps are a bubble sort of the velocities along the chain and end in the
same sorted state whatever the order: (u, u, 0, 0, 0) -> (0, 0, 0, u, u), exactly k out.  A
simultaneous solve of the same contacts instead spreads the momentum over the whole chain (the
"lump" the thesis saw).  Alternating sweep directions keep mirror-image set-ups mirror-image and
carry a hit from either side through the chain in one pass.  Event ordering in time (steps 2-4)
is what keeps it exact when there are gaps: the balls meet at the true contact configuration,
so no overlap ever needs a position correction (which would add or remove energy); an impulse
changes velocities only, and with e = 1 it keeps kinetic energy exactly.

``contact="hertz"`` replaces the impulses by a force k delta^(3/2) between overlapping
neighbours (Hertz's law for two steel spheres, k = 4/3 E* sqrt(r/2)); real balls are not rigid,
so the wave disperses and the other balls move a little, as in a real cradle.  The contact lasts
~2e-4 s, hence the default of 2000 substeps per 1/60 s step.  It is elastic (``restitution``
must be 1).

Integrators: the default ``integrator="rk4"`` uses this module's own fused RK4 kernel on the
angle arrays, compiled with ``cache=True``.  physim.integrators' generic kernels take the force
law as a function argument, which Numba cannot cache, so they would cost ~1-6 s of compilation
(measured on this shared 2-core machine) in every process that opens a cradle; the viewer wants
a warm start well under 3 s, so the default path must come from the on-disk cache (measured:
0.3-0.9 s from import to the first step).  The fused kernel is the same RK4 tableau in the same
arithmetic order (a test checks it agrees with ``physim.integrators`` to rounding).  Any other
method of :data:`physim.integrators.METHODS` runs through the generic kernels for accuracy
comparisons, sequenced from Python per substep and event; their history (Verlet's x_{n-1},
AB2's f_{n-1}) is restarted after every impulse and whenever the step length changes, since it
is invalid across a velocity jump.

All kernels are serial: one ball's work is a handful of flops, so 10,000 balls take well under
a millisecond per substep on one core, and the event loop is inherently sequential.  Results are
therefore bitwise identical for any thread count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from .. import _validate
from .. import integrators as _integrators
from ..draw import Capsules, DrawList, Spheres
from ..errors import ConfigError
from .base import Scene

#: Contact models of :class:`NewtonsCradle`.
CONTACTS = ("impulse", "hertz")

#: Default substeps per step for each contact model.
DEFAULT_SUBSTEPS = {"impulse": 2, "hertz": 2000}

_STEEL_YOUNGS_MODULUS = 200e9  # Pa
_STEEL_POISSON_RATIO = 0.3

# Balls closer than this fraction of the contact distance count as touching: far above the
# rounding of resting neighbours (~1e-16), far below any gap a user would configure.
_TOUCH_FRACTION = 1e-9
# Approach speeds (fractions of sqrt(g L)) below which a touching pair is left alone (rounding
# that would otherwise bounce back and forth along a long chain) and above which a resolution
# counts as an impact.
_RESOLVE_FRACTION = 1e-12
_IMPACT_FRACTION = 1e-6
# Sweeps over a touching chain before giving up (the rest is resolved at the next substep).
_MAX_SWEEPS_PER_BALL = 8
_BISECTIONS = 60


# --- kernels ---------------------------------------------------------------------------------
@numba.njit(cache=True)
def _pair_geometry(theta_i, theta_j, pivot_distance, length):
    """Centre offset (dx, dy) from ball i to ball j and its length, m."""
    dx = pivot_distance + length * (math.sin(theta_j) - math.sin(theta_i))
    dy = length * (math.cos(theta_i) - math.cos(theta_j))
    return dx, dy, math.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True)
def _angular_acceleration(theta, omega, out, gravity_over_length, damping, length, pivots,
                          inverse_inertia, hertz_stiffness, contact_distance):
    """theta'' (rad/s^2) of every ball into ``out``: gravity, air damping, Hertz contacts."""
    n = theta.shape[0]
    for i in range(n):
        out[i] = -gravity_over_length * math.sin(theta[i]) - damping * omega[i]
    if hertz_stiffness > 0.0:
        for i in range(n - 1):
            dx, dy, distance = _pair_geometry(theta[i], theta[i + 1], pivots[i + 1] - pivots[i], length)
            overlap = contact_distance - distance
            if overlap > 0.0:
                # F = k delta^1.5 pushes j along n and i against it; torque = F n . dp/dtheta.
                force = hertz_stiffness * overlap * math.sqrt(overlap) / distance
                torque_j = force * length * (dx * math.cos(theta[i + 1]) + dy * math.sin(theta[i + 1]))
                torque_i = -force * length * (dx * math.cos(theta[i]) + dy * math.sin(theta[i]))
                out[i] += torque_i * inverse_inertia[i]
                out[i + 1] += torque_j * inverse_inertia[i + 1]


@numba.njit(cache=True)
def _generic_accel(x, v, t, out, gravity_over_length, damping, length, pivots, inverse_inertia,
                   hertz_stiffness, contact_distance):
    """The cradle's force law for physim.integrators: x[:, 0] = theta, v[:, 0] = theta'."""
    out[:, 1:] = 0.0
    _angular_acceleration(x[:, 0], v[:, 0], out[:, 0], gravity_over_length, damping, length, pivots,
                          inverse_inertia, hertz_stiffness, contact_distance)


@numba.njit(cache=True)
def _rk4_flight(theta0, omega0, h, theta1, omega1, stages, force_args):
    """One classical RK4 step of length h from (theta0, omega0) into (theta1, omega1).

    Same tableau and arithmetic order as physim.integrators' rk4; ``stages`` is (5, N) scratch.
    ``theta1`` may be ``theta0`` (in place).
    """
    theta_s, omega_s, a, sum_theta, sum_omega = stages[0], stages[1], stages[2], stages[3], stages[4]
    half_h, sixth_h = h / 2.0, h / 6.0
    n = theta0.shape[0]
    _angular_acceleration(theta0, omega0, a, *force_args)
    for i in range(n):
        sum_theta[i] = omega0[i]
        sum_omega[i] = a[i]
        theta_s[i] = theta0[i] + half_h * omega0[i]
        omega_s[i] = omega0[i] + half_h * a[i]
    for stage in range(2):
        _angular_acceleration(theta_s, omega_s, a, *force_args)
        step = half_h if stage == 0 else h
        for i in range(n):
            slope = omega_s[i]
            sum_theta[i] += slope + slope
            sum_omega[i] += a[i] + a[i]
            theta_s[i] = theta0[i] + step * slope
            omega_s[i] = omega0[i] + step * a[i]
    _angular_acceleration(theta_s, omega_s, a, *force_args)
    for i in range(n):
        theta1[i] = theta0[i] + sixth_h * (sum_theta[i] + omega_s[i])
        omega1[i] = omega0[i] + sixth_h * (sum_omega[i] + a[i])


@numba.njit(cache=True)
def _resolve_contacts(theta, omega, forced_pair, pivots, length, contact_distance, inverse_mass,
                      restitution, touch_tolerance, resolve_speed, impact_speed):
    """Sequential binary impulses along touching chains until no touching pair approaches.

    A pair (i, i+1) takes part when its gap is below ``touch_tolerance`` (or it is
    ``forced_pair``, the pair whose contact event was just reached) and its normal velocity
    v_n < -``resolve_speed``.  Impulse along n: J = -(1+e) v_n / w with
    w = (n.t_i)^2/m_i + (n.t_j)^2/m_j and t the ball's unit tangent (the rod takes the rest).
    Returns True if some pair approached faster than ``impact_speed`` (m/s): an impact, not
    rounding.
    """
    n = theta.shape[0]
    impact = False
    max_sweeps = _MAX_SWEEPS_PER_BALL * n + 16
    for sweep in range(max_sweeps):
        changed = False
        for k in range(n - 1):
            i = k if sweep % 2 == 0 else n - 2 - k
            j = i + 1
            dx, dy, distance = _pair_geometry(theta[i], theta[j], pivots[j] - pivots[i], length)
            if distance - contact_distance > touch_tolerance and i != forced_pair:
                continue
            nx, ny = dx / distance, dy / distance
            along_i = nx * math.cos(theta[i]) + ny * math.sin(theta[i])  # n . t_i
            along_j = nx * math.cos(theta[j]) + ny * math.sin(theta[j])
            normal_velocity = length * (omega[j] * along_j - omega[i] * along_i)
            if normal_velocity >= -resolve_speed:
                continue
            w = along_i * along_i * inverse_mass[i] + along_j * along_j * inverse_mass[j]
            if w <= 0.0:
                continue
            impulse = -(1.0 + restitution) * normal_velocity / w
            omega[i] -= impulse * along_i * inverse_mass[i] / length
            omega[j] += impulse * along_j * inverse_mass[j] / length
            changed = True
            if -normal_velocity > impact_speed:
                impact = True
        if not changed:
            break
    return impact


@numba.njit(cache=True)
def _hermite(theta0, omega0, theta1, omega1, h, s):
    """Cubic Hermite interpolant of an angle at fraction s of a step of length h."""
    s2 = s * s
    s3 = s2 * s
    return ((2.0 * s3 - 3.0 * s2 + 1.0) * theta0 + (s3 - 2.0 * s2 + s) * h * omega0
            + (-2.0 * s3 + 3.0 * s2) * theta1 + (s3 - s2) * h * omega1)


@numba.njit(cache=True)
def _earliest_contact(theta0, omega0, theta1, omega1, h, pivots, length, contact_distance,
                      touch_tolerance):
    """Earliest time in (0, h] at which a separated neighbour pair closes its gap.

    Returns (time s, pair index i) or (-1, -1).  Pairs already touching at the start were
    resolved there and are skipped.
    """
    n = theta0.shape[0]
    best_time = -1.0
    best_pair = -1
    for i in range(n - 1):
        distance_pivots = pivots[i + 1] - pivots[i]
        gap_start = _pair_geometry(theta0[i], theta0[i + 1], distance_pivots, length)[2] - contact_distance
        if gap_start <= touch_tolerance:
            continue
        gap_end = _pair_geometry(theta1[i], theta1[i + 1], distance_pivots, length)[2] - contact_distance
        if gap_end > 0.0:
            continue
        low, high = 0.0, 1.0  # gap(low) > 0 >= gap(high)
        for _ in range(_BISECTIONS):
            middle = 0.5 * (low + high)
            a = _hermite(theta0[i], omega0[i], theta1[i], omega1[i], h, middle)
            b = _hermite(theta0[i + 1], omega0[i + 1], theta1[i + 1], omega1[i + 1], h, middle)
            if _pair_geometry(a, b, distance_pivots, length)[2] - contact_distance > 0.0:
                low = middle
            else:
                high = middle
        time = high * h
        if best_pair < 0 or time < best_time:
            best_time, best_pair = time, i
    return best_time, best_pair


@numba.njit(cache=True)
def _advance_rk4(theta, omega, impacts, dt, substeps, trial_theta, trial_omega, stages, force_args,
                 use_impulses, pivots, length, contact_distance, inverse_mass, restitution,
                 touch_tolerance, resolve_speed, impact_speed, max_events):
    """``substeps`` substeps of the default (fused RK4) path; see the module docstring."""
    h = dt / substeps
    for _ in range(substeps):
        if not use_impulses:
            _rk4_flight(theta, omega, h, theta, omega, stages, force_args)
            continue
        remaining = h
        forced = np.int64(-1)  # not a literal: one compilation of _resolve_contacts, not two
        for event in range(max_events + 1):
            if _resolve_contacts(theta, omega, forced, pivots, length, contact_distance, inverse_mass,
                                 restitution, touch_tolerance, resolve_speed, impact_speed):
                impacts[0] += 1
            _rk4_flight(theta, omega, remaining, trial_theta, trial_omega, stages, force_args)
            time, forced = _earliest_contact(theta, omega, trial_theta, trial_omega, remaining, pivots,
                                             length, contact_distance, touch_tolerance)
            if forced < 0 or event == max_events:
                theta[:] = trial_theta
                omega[:] = trial_omega
                break
            _rk4_flight(theta, omega, time, theta, omega, stages, force_args)
            remaining -= time


def _generic_flight(kernel, force_args, x, v, h, c, history, history_count, history_step):
    """One step of a physim.integrators kernel over the (N, 3) form of the angles."""
    if history_step[0] != h:  # multistep history belongs to another step length
        history_count[0] = 0
        history_step[0] = h
    _integrators.fill_coefficients(c, h)
    kernel(_generic_accel, force_args, x, v, 0.0, c, history, history_count)


def _advance_generic(model: CradleModel, state: CradleState, dt: float, scratch: CradleScratch) -> None:
    """The event loop of :func:`_advance_rk4` with a physim.integrators method.

    Python sequences the kernels here (per substep and contact event, never per ball): a
    compiled loop that takes the integrator kernel as an argument cannot be cached, and
    compiling it with everything it calls took ~20 s on a loaded 2-core machine, against
    ~3 s for the integrator kernel alone.  This path serves accuracy comparisons; the default
    rk4 path is the compiled :func:`_advance_rk4`.
    """
    kernel = _integrators.METHODS[model.integrator].kernel(state.angles.shape[0])
    x, v, trial_x, trial_v = scratch.x, scratch.v, scratch.trial_x, scratch.trial_v
    theta, omega, trial_theta, trial_omega = x[:, 0], v[:, 0], trial_x[:, 0], trial_v[:, 0]
    history, count = state.history, state.history_count
    trial_history, trial_count = scratch.trial_history, scratch.trial_count
    c = scratch.coefficients
    contact_distance = 2.0 * model.radius
    theta[:] = state.angles
    omega[:] = state.angular_velocities
    h = dt / model.substeps
    for _ in range(model.substeps):
        if model.contact != "impulse":
            _generic_flight(kernel, model.force_args, x, v, h, c, history, count, state.history_step)
            continue
        remaining = h
        forced = -1
        for event in range(model.max_events + 1):
            if _resolve_contacts(theta, omega, forced, model.pivots, model.length, contact_distance,
                                 model.inverse_mass, model.restitution, model.touch_tolerance,
                                 model.resolve_speed, model.impact_speed):
                state.impacts[0] += 1
                count[0] = 0  # velocities jumped: the history is void
            np.copyto(trial_x, x)
            np.copyto(trial_v, v)
            np.copyto(trial_history, history)
            trial_count[0] = count[0]
            _generic_flight(kernel, model.force_args, trial_x, trial_v, remaining, c, trial_history,
                            trial_count, state.history_step)
            time, forced = _earliest_contact(theta, omega, trial_theta, trial_omega, remaining, model.pivots,
                                             model.length, contact_distance, model.touch_tolerance)
            if forced < 0 or event == model.max_events:
                np.copyto(x, trial_x)
                np.copyto(v, trial_v)
                np.copyto(history, trial_history)
                count[0] = trial_count[0]
                break
            _generic_flight(kernel, model.force_args, x, v, time, c, history, count, state.history_step)
            remaining -= time
    state.angles[:] = theta
    state.angular_velocities[:] = omega


@numba.njit(cache=True)
def _energies(theta, omega, masses, length, gravity, pivots, hertz_stiffness, contact_distance):
    """(kinetic, potential) in J; potential is zero with every ball at rest at the bottom."""
    kinetic = 0.0
    potential = 0.0
    for i in range(theta.shape[0]):
        kinetic += 0.5 * masses[i] * length * length * omega[i] * omega[i]
        potential += masses[i] * gravity * length * (1.0 - math.cos(theta[i]))
    if hertz_stiffness > 0.0:
        for i in range(theta.shape[0] - 1):
            distance = _pair_geometry(theta[i], theta[i + 1], pivots[i + 1] - pivots[i], length)[2]
            overlap = contact_distance - distance
            if overlap > 0.0:
                potential += 0.4 * hertz_stiffness * overlap * overlap * math.sqrt(overlap)
    return kinetic, potential


@numba.njit(cache=True)
def _cartesian(theta, omega, pivots, pivot_height, length, positions, velocities):
    """Ball centres (m) and velocities (m/s), (N, 3), from the angles."""
    for i in range(theta.shape[0]):
        sine, cosine = math.sin(theta[i]), math.cos(theta[i])
        positions[i, 0] = pivots[i] + length * sine
        positions[i, 1] = pivot_height - length * cosine
        positions[i, 2] = 0.0
        velocities[i, 0] = length * omega[i] * cosine
        velocities[i, 1] = length * omega[i] * sine
        velocities[i, 2] = 0.0


# --- model, state, step ----------------------------------------------------------------------
@dataclass(frozen=True)
class CradleModel:
    """What no step changes.

    Attributes
    ----------
    masses, inverse_mass : (N,) float64, kg and 1/kg
    pivots : (N,) float64
        Pivot x coordinates, m (the pivots sit at height ``pivot_height`` on z = 0).
    radius, length, pivot_height, gravity : float
        Ball radius (m), rod length pivot-to-centre (m), pivot height (m), g (m/s^2).
    damping : float
        Air damping rate c in theta'' = ... - c theta', 1/s.
    restitution : float
        Coefficient of restitution of the impulse contacts.
    contact : str
        "impulse" or "hertz".
    hertz_stiffness : float
        k in F = k delta^1.5 (N/m^1.5), 0 with impulse contacts.
    integrator : str
        A key of physim.integrators.METHODS ("rk4" runs the fused cached kernel).
    substeps : int
        Substeps per call of ``step``.
    touch_tolerance, resolve_speed, impact_speed : float
        Gap (m) under which balls count as touching; approach speeds (m/s) below which a touching
        pair is rounding noise, and above which its resolution counts as an impact.
    max_events : int
        Contact events handled in time order per substep before the rest wait for the next one.
    energy_slack : float
        J; the rounding allowance of :meth:`NewtonsCradle._divergence` (1e-9 sum m g L).
    force_args : tuple
        The force law's extra arguments for :func:`_angular_acceleration`.
    """

    masses: np.ndarray
    inverse_mass: np.ndarray
    pivots: np.ndarray
    radius: float
    length: float
    pivot_height: float
    gravity: float
    damping: float
    restitution: float
    contact: str
    hertz_stiffness: float
    integrator: str
    substeps: int
    touch_tolerance: float
    resolve_speed: float
    impact_speed: float
    max_events: int
    energy_slack: float
    force_args: tuple


@dataclass
class CradleState:
    """What a step changes (all NumPy arrays).

    Attributes
    ----------
    angles : (N,) float64
        theta_i, rad, 0 hanging straight down, positive towards +x.
    angular_velocities : (N,) float64
        theta_i', rad/s.
    impacts : (1,) int64
        Contact events with an approach faster than ``model.impact_speed`` so far.
    history : (K, N, 3) float64
        Workspace of a multistep physim.integrators method (K = 0 for the fused rk4).
    history_count, history_step : (1,) int64 and (1,) float64
        Steps taken with ``history`` and the step length (s) it belongs to.  Set
        ``history_count[0] = 0`` after editing angles or velocities by hand (as for
        physim.integrators workspaces); the default rk4 keeps no history.
    """

    angles: np.ndarray
    angular_velocities: np.ndarray
    impacts: np.ndarray
    history: np.ndarray
    history_count: np.ndarray
    history_step: np.ndarray


@dataclass(frozen=True)
class CradleScratch:
    """Buffers a step overwrites and nothing keeps between steps (preallocated once)."""

    trial_angles: np.ndarray
    trial_velocities: np.ndarray
    stages: np.ndarray
    x: np.ndarray
    v: np.ndarray
    trial_x: np.ndarray
    trial_v: np.ndarray
    coefficients: np.ndarray
    trial_history: np.ndarray
    trial_count: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray


def make_scratch(model: CradleModel) -> CradleScratch:
    """Fresh step buffers for ``model``."""
    n = model.masses.shape[0]
    work_arrays = 0 if model.integrator == "rk4" else _integrators.METHODS[model.integrator].work_arrays
    return CradleScratch(np.zeros(n), np.zeros(n), np.zeros((5, n)), np.zeros((n, 3)), np.zeros((n, 3)),
                         np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(5), np.zeros((work_arrays, n, 3)),
                         np.zeros(1, dtype=np.int64), np.zeros((n, 3)), np.zeros((n, 3)))


def step(model: CradleModel, state: CradleState, dt: float, scratch: CradleScratch) -> None:
    """Advance ``state`` in place by ``dt`` seconds in ``model.substeps`` substeps."""
    if model.integrator == "rk4":
        _advance_rk4(state.angles, state.angular_velocities, state.impacts, dt, model.substeps,
                     scratch.trial_angles, scratch.trial_velocities, scratch.stages, model.force_args,
                     model.contact == "impulse", model.pivots, model.length, 2.0 * model.radius,
                     model.inverse_mass, model.restitution, model.touch_tolerance, model.resolve_speed,
                     model.impact_speed, model.max_events)
    else:
        _advance_generic(model, state, dt, scratch)


def hertz_stiffness(radius: float, youngs_modulus: float, poisson_ratio: float) -> float:
    """k (N/m^1.5) of F = k delta^1.5 for two equal spheres of ``radius`` m.

    k = 4/3 E* sqrt(R*), with E* = E / (2 (1 - nu^2)) and R* = radius / 2.
    """
    effective_modulus = youngs_modulus / (2.0 * (1.0 - poisson_ratio * poisson_ratio))
    return 4.0 / 3.0 * effective_modulus * math.sqrt(radius / 2.0)


def build_cradle(n_balls: int = 5, radius: float = 0.2, mass=3.0, rod_length: float = 3.2,
                 pivot_spacing: float | None = None, pivot_height: float = 3.5, lifted: int = 1,
                 angle_deg: float = 30.0, restitution: float = 1.0, damping: float = 0.0,
                 gravity: float = 9.81, integrator: str = "rk4", substeps: int | None = None,
                 contact: str = "impulse", youngs_modulus: float = _STEEL_YOUNGS_MODULUS,
                 poisson_ratio: float = _STEEL_POISSON_RATIO, seed: int = 0):
    """Validate the parameters and build (params, model, initial state).

    Shared by :class:`NewtonsCradle`, the tests and the benchmarks.  See
    :class:`NewtonsCradle` for the parameters.
    """
    n_balls = _validate.integer("n_balls", n_balls, low=1, high=10_000)
    radius = _validate.number("radius", radius, low=_validate.MIN_LENGTH, high=100.0)
    if isinstance(mass, (list, tuple, np.ndarray)):
        if isinstance(mass, np.ndarray) and mass.ndim != 1:
            raise ConfigError(f"mass must be one number or a list of n_balls={n_balls} numbers (got shape {mass.shape})")
        masses = np.array([_validate.number(f"mass[{k}]", m, low=1e-6, high=1e6) for k, m in enumerate(list(mass))])
        if masses.shape != (n_balls,):
            raise ConfigError(f"mass must be one number or a list of n_balls={n_balls} numbers "
                              f"(got {masses.shape[0]})")
        mass_param = masses.tolist()
    else:
        mass_param = _validate.number("mass", mass, low=1e-6, high=1e6)
        masses = np.full(n_balls, mass_param)
    rod_length = _validate.positive("rod_length", rod_length, high=1000.0)
    if pivot_spacing is None:
        spacing = 2.0 * radius
    else:
        spacing = _validate.number("pivot_spacing", pivot_spacing, low=2.0 * radius, high=1000.0)
    pivot_height = _validate.number("pivot_height", pivot_height, low=rod_length + radius, high=1e4)
    lifted = _validate.integer("lifted", lifted, low=0, high=n_balls)
    angle_deg = _validate.number("angle_deg", angle_deg, low=0.0, high=90.0)
    restitution = _validate.number("restitution", restitution, low=0.0, high=1.0)
    damping = _validate.number("damping", damping, low=0.0, high=100.0)
    gravity = _validate.positive("gravity", gravity, high=1000.0)
    integrator = _validate.choice("integrator", integrator, _integrators.METHODS)
    contact = _validate.choice("contact", contact, CONTACTS)
    if substeps is not None:
        substeps = _validate.integer("substeps", substeps, low=1, high=100_000)
    youngs_modulus = _validate.positive("youngs_modulus", youngs_modulus, high=1e13)
    poisson_ratio = _validate.number("poisson_ratio", poisson_ratio, low=0.0, high=0.5, high_open=True)
    seed = _validate.integer("seed", seed, low=0)
    if contact == "hertz" and restitution != 1.0:
        raise ConfigError(f"restitution must be 1.0 with contact='hertz' (elastic Hertz law) (got {restitution})")

    params = dict(n_balls=n_balls, radius=radius, mass=mass_param, rod_length=rod_length,
                  pivot_spacing=None if pivot_spacing is None else spacing, pivot_height=pivot_height,
                  lifted=lifted, angle_deg=angle_deg, restitution=restitution, damping=damping,
                  gravity=gravity, integrator=integrator, substeps=substeps, contact=contact,
                  youngs_modulus=youngs_modulus, poisson_ratio=poisson_ratio, seed=seed)
    pivots = (np.arange(n_balls) - (n_balls - 1) / 2.0) * spacing
    inverse_mass = 1.0 / masses
    stiffness = hertz_stiffness(radius, youngs_modulus, poisson_ratio) if contact == "hertz" else 0.0
    force_args = (gravity / rod_length, damping, rod_length, pivots, inverse_mass / (rod_length * rod_length),
                  stiffness, 2.0 * radius)
    model = CradleModel(
        masses=masses, inverse_mass=inverse_mass, pivots=pivots, radius=radius, length=rod_length,
        pivot_height=pivot_height, gravity=gravity, damping=damping, restitution=restitution, contact=contact,
        hertz_stiffness=stiffness, integrator=integrator,
        substeps=DEFAULT_SUBSTEPS[contact] if substeps is None else substeps,
        touch_tolerance=_TOUCH_FRACTION * 2.0 * radius,
        resolve_speed=_RESOLVE_FRACTION * math.sqrt(gravity * rod_length),
        impact_speed=_IMPACT_FRACTION * math.sqrt(gravity * rod_length), max_events=2 * n_balls + 16,
        energy_slack=1e-9 * float(np.sum(masses * gravity * rod_length)), force_args=force_args)
    angles = np.zeros(n_balls)
    angles[:lifted] = -math.radians(angle_deg)  # the first k balls, pulled out towards -x
    work_arrays = 0 if integrator == "rk4" else _integrators.METHODS[integrator].work_arrays
    state = CradleState(angles=angles, angular_velocities=np.zeros(n_balls), impacts=np.zeros(1, dtype=np.int64),
                        history=np.zeros((work_arrays, n_balls, 3)), history_count=np.zeros(1, dtype=np.int64),
                        history_step=np.zeros(1))
    return params, model, state


class NewtonsCradle(Scene):
    """A Newton's cradle of ``n_balls`` steel balls on rods: lift k, k come out.

    Parameters
    ----------
    n_balls : int
        Balls, 1..10,000.
    radius : float
        Ball radius, m (default 0.2).
    mass : float or list of float
        Mass of every ball or of each ball (n_balls values), kg (default 3; 1e-6 to 1e6).
    rod_length : float
        Pivot to ball centre, m (default 3.2).
    pivot_spacing : float or None
        Distance between neighbouring pivots, m, >= 2 radius; None means 2 radius (the balls touch
        at rest); larger leaves gaps.
    pivot_height : float
        Height of the pivot line above the ground, m (default 3.5).
    lifted : int
        Balls pulled out at the start (the first ``lifted`` balls, towards -x), 0..n_balls.
    angle_deg : float
        Their release angle from the vertical, degrees, 0..90.
    restitution : float
        Coefficient of restitution e of the impulse contacts, 0..1 (1 ideal, 0.9-0.99 realistic).
    damping : float
        Air damping rate c, 1/s (theta'' = -(g/L) sin theta - c theta'), default 0.
    gravity : float
        g, m/s^2.
    integrator : str
        A key of :data:`physim.integrators.METHODS`; "rk4" (default) uses the cached fused kernel.
    substeps : int or None
        Substeps per :meth:`step`; None picks 2 for impulse contacts, 2000 for Hertz contacts.
    contact : str
        "impulse" (rigid balls, exact exchange) or "hertz" (elastic balls, force k delta^1.5).
    youngs_modulus, poisson_ratio : float
        Material of the Hertz contact, Pa and dimensionless (default steel, 200 GPa and 0.3).
    seed : int
        Recorded with the scene's parameters like every scene's; the cradle draws no random numbers.

    Attributes
    ----------
    angles, angular_velocities : (N,) arrays, rad and rad/s (views of the state)
    positions, velocities : (N, 3) arrays, m and m/s (recomputed on access)
    """

    scene_name = "cradle"

    def __init__(self, n_balls: int = 5, radius: float = 0.2, mass=3.0, rod_length: float = 3.2,
                 pivot_spacing: float | None = None, pivot_height: float = 3.5, lifted: int = 1,
                 angle_deg: float = 30.0, restitution: float = 1.0, damping: float = 0.0,
                 gravity: float = 9.81, integrator: str = "rk4", substeps: int | None = None,
                 contact: str = "impulse", youngs_modulus: float = _STEEL_YOUNGS_MODULUS,
                 poisson_ratio: float = _STEEL_POISSON_RATIO, seed: int = 0) -> None:
        self.params, self.model, self._initial = build_cradle(
            n_balls, radius, mass, rod_length, pivot_spacing, pivot_height, lifted, angle_deg, restitution,
            damping, gravity, integrator, substeps, contact, youngs_modulus, poisson_ratio, seed)
        self._scratch = make_scratch(self.model)
        self._start()

    def _initial_state(self) -> CradleState:
        initial = self._initial
        return CradleState(**{name: getattr(initial, name).copy() for name in initial.__dataclass_fields__})

    def _advance(self, dt: float) -> None:
        self._energy_before = self.energy()["total"]
        step(self.model, self.state, dt, self._scratch)

    @property
    def angles(self) -> np.ndarray:
        """(N,) ball angles from the vertical, rad (a view of the state)."""
        return self.state.angles

    @property
    def angular_velocities(self) -> np.ndarray:
        """(N,) angular velocities, rad/s (a view of the state)."""
        return self.state.angular_velocities

    def _update_cartesian(self) -> None:
        model = self.model
        _cartesian(self.state.angles, self.state.angular_velocities, model.pivots, model.pivot_height,
                   model.length, self._scratch.positions, self._scratch.velocities)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) ball centres, m (recomputed from the angles; copy what you keep)."""
        self._update_cartesian()
        return self._scratch.positions

    @property
    def velocities(self) -> np.ndarray:
        """(N, 3) ball velocities, m/s (recomputed from the angles; copy what you keep)."""
        self._update_cartesian()
        return self._scratch.velocities

    def energy(self) -> dict[str, float]:
        """Kinetic, potential (zero at rest, includes Hertz elastic energy) and total, J."""
        model = self.model
        kinetic, potential = _energies(self.state.angles, self.state.angular_velocities, model.masses,
                                       model.length, model.gravity, model.pivots, model.hertz_stiffness,
                                       2.0 * model.radius)
        return {"kinetic": kinetic, "potential": potential, "total": kinetic + potential}

    def momentum(self) -> float:
        """Horizontal (x) momentum of the balls, kg m/s."""
        return float(np.dot(self.model.masses, self.velocities[:, 0]))

    def _divergence(self) -> str | None:
        """Non-finite state, or a step that raised the total energy by more than 1 %.

        With e <= 1, damping >= 0 and nothing doing work on the balls during a step, the total
        energy can only fall.  A rise beyond 1 % of it (plus ``model.energy_slack`` for
        rounding at rest) is a numerical blow-up: an unstable integrator step or Hertz contacts
        with too few substeps.  Energy given between steps (the viewer pulling a ball) is not.
        """
        reason = super()._divergence()
        if reason is not None:
            return reason
        before = self._energy_before
        after = self.energy()["total"]
        if after > 1.01 * before + self.model.energy_slack:
            return f"total energy rose from {before:.6g} J to {after:.6g} J in one step"
        return None

    def _check_state(self) -> None:
        """Counts and the multistep history's bookkeeping of a state read from a file, angles
        and angular velocities within physical reach; then the finite check (the energy-rise
        bound compares two steps, so it has nothing to say about one state)."""
        st = self.state
        check = _validate.state_values
        check("state/angles", st.angles, low=-_validate.MAX_COORDINATE, high=_validate.MAX_COORDINATE)
        reach = _validate.MAX_SPEED / self.model.length  # rad/s of a ball at MAX_SPEED
        check("state/angular_velocities", st.angular_velocities, low=-reach, high=reach)
        check("state/impacts", st.impacts, low=0, high=_validate.MAX_STEPS)
        check("state/history_count", st.history_count, low=0, high=_validate.MAX_STEPS if st.history.shape[0] else 0)
        check("state/history_step", st.history_step, low=0.0, high=1.0)
        check("state/history", st.history, low=-_validate.MAX_HISTORY, high=_validate.MAX_HISTORY)
        reason = Scene._divergence(self)
        if reason is not None:
            raise ConfigError(f"the state is not one a step can start from: {reason}")

    def draw(self) -> DrawList:
        """Frame (posts and two beams), the two strings of each ball, and the balls."""
        model = self.model
        centers = self.positions
        half_width = 0.35 * model.length  # the two beams, z = +-half_width: V strings keep the plane
        x_low = model.pivots[0] - 2.0 * model.radius
        x_high = model.pivots[-1] + 2.0 * model.radius
        frame_radius = 0.2 * model.radius
        top = model.pivot_height
        posts_p0 = np.array([[x, 0.0, z] for x in (x_low, x_high) for z in (-half_width, half_width)])
        posts_p1 = posts_p0 + np.array([0.0, top, 0.0])
        beams_p0 = np.array([[x_low, top, -half_width], [x_low, top, half_width]])
        beams_p1 = np.array([[x_high, top, -half_width], [x_high, top, half_width]])
        n = centers.shape[0]
        string_tops = np.empty((2 * n, 3))
        string_tops[:, 0] = np.tile(model.pivots, 2)
        string_tops[:, 1] = top
        string_tops[:n, 2] = -half_width
        string_tops[n:, 2] = half_width
        frame_color = np.array([0.35, 0.3, 0.25])
        return DrawList(
            spheres=[Spheres(centers.copy(), model.radius, np.tile([0.78, 0.8, 0.83], (n, 1)))],
            capsules=[
                Capsules(np.concatenate([posts_p0, beams_p0]), np.concatenate([posts_p1, beams_p1]), frame_radius,
                         np.tile(frame_color, (6, 1))),
                Capsules(string_tops, np.concatenate([centers, centers]), 0.02 * model.radius,
                         np.tile([0.9, 0.9, 0.85], (2 * n, 1))),
            ],
        )
