"""Test problems with exact solutions, used to measure the integrators.

Each problem is a second-order ODE x'' = a(x, v, t) on a (1, 3) state, as the integrators take
it, with its exact solution and an energy function (per unit mass, J/kg):

* :class:`HarmonicOscillator`  x'' = -omega^2 x          x(t) = x0 cos(wt) + v0/w sin(wt)
* :class:`Pendulum`            theta'' = -(g/L) sin theta  Jacobi elliptic functions; the period
                                                          T = 4 sqrt(L/g) K(sin(theta0/2)), K from
                                                          the arithmetic-geometric mean
* :class:`Kepler`              x'' = -x / |x|^3  (GM = 1, a = 1)  Kepler's equation by Newton

Why these three: the oscillator is linear, so its stability limits and energy growth factors are
known in closed form; the pendulum is nonlinear with a period that depends on the amplitude; the
Kepler orbit with e = 0.5 has accelerations varying 9x between apocentre and pericentre, where
low-order methods lose accuracy first.

The ``accel`` of each problem is a cached ``@numba.njit`` function ``accel(x, v, t, out, *args)``
with the problem's parameters in ``problem.args``, so every instance shares one compiled kernel
(integrator kernels compile once per force law; see :mod:`physim.integrators`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import _validate

__all__ = ["HarmonicOscillator", "Pendulum", "Kepler", "elliptic_k", "jacobi_sn_cn_dn",
           "solve_kepler"]


# --- special functions (no scipy at run time) -----------------------------------------------

def _agm(a: float, b: float) -> float:
    """Arithmetic-geometric mean of a and b (quadratic convergence: ~5 iterations to 1e-16)."""
    for _ in range(64):
        if abs(a - b) <= 1e-15 * a:
            break
        a, b = 0.5 * (a + b), math.sqrt(a * b)
    return a


def elliptic_k(k: float) -> float:
    """Complete elliptic integral of the first kind, K(k) = pi / (2 AGM(1, sqrt(1 - k^2))).

    Parameters
    ----------
    k : float
        Modulus, 0 <= k < 1 (not the parameter m = k^2).
    """
    k = _validate.number("k", k, low=0.0, high=1.0, high_open=True)
    return math.pi / (2.0 * _agm(1.0, math.sqrt(1.0 - k * k)))


def jacobi_sn_cn_dn(u: float, k: float) -> tuple[float, float, float]:
    """Jacobi elliptic functions sn, cn, dn of argument ``u`` and modulus ``k`` (0 <= k < 1).

    Descending Landen transformation driven by the AGM sequence (Abramowitz & Stegun 16.4):
    run the AGM of (1, k'), then recover the amplitude phi by the backward recurrence
    phi_{n-1} = (phi_n + asin(c_n / a_n sin phi_n)) / 2 from phi_N = 2^N a_N u.
    """
    u = _validate.number("u", u)
    k = _validate.number("k", k, low=0.0, high=1.0, high_open=True)
    a, b = 1.0, math.sqrt(1.0 - k * k)
    a_list, c_list = [a], [k]
    for _ in range(64):
        if abs(c_list[-1]) <= 1e-16 * a:
            break
        a, b, c = 0.5 * (a + b), math.sqrt(a * b), 0.5 * (a - b)
        a_list.append(a)
        c_list.append(c)
    n = len(a_list) - 1
    phi = (2.0 ** n) * a_list[n] * u
    for i in range(n, 0, -1):
        phi = 0.5 * (phi + math.asin(c_list[i] / a_list[i] * math.sin(phi)))
    sn, cn = math.sin(phi), math.cos(phi)
    return sn, cn, math.sqrt(1.0 - k * k * sn * sn)


def solve_kepler(mean_anomaly: float, eccentricity: float) -> float:
    """Eccentric anomaly E solving Kepler's equation E - e sin E = M, by Newton iteration.

    Starts at E = M + e sin M (good for e < 0.8, Danby's E = M + 0.85 e sign(sin M) beyond),
    stops when the update is below 1e-15 rad; converges in <= 8 steps for e <= 0.9.
    """
    mean_anomaly = _validate.number("mean_anomaly", mean_anomaly)
    e = _validate.number("eccentricity", eccentricity, low=0.0, high=1.0, high_open=True)
    m = math.remainder(mean_anomaly, 2.0 * math.pi)  # in [-pi, pi]
    anomaly = m + e * math.sin(m) if e < 0.8 else m + 0.85 * e * math.copysign(1.0, math.sin(m))
    for _ in range(50):
        update = (anomaly - e * math.sin(anomaly) - m) / (1.0 - e * math.cos(anomaly))
        anomaly -= update
        if abs(update) < 1e-15:
            break
    return anomaly + (mean_anomaly - m)


# --- force laws (module level: compiled once, cached on disk) ------------------------------

@numba.njit(cache=True)
def _spring_accel(x, v, t, out, omega_squared):
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = -omega_squared * x[i, k]


@numba.njit(cache=True)
def _pendulum_accel(x, v, t, out, g_over_length):
    # The angle theta (rad) lives in column 0; columns 1 and 2 stay at rest.
    for i in range(x.shape[0]):
        out[i, 0] = -g_over_length * np.sin(x[i, 0])
        out[i, 1] = 0.0
        out[i, 2] = 0.0


@numba.njit(cache=True)
def _gravity_accel(x, v, t, out):
    # GM = 1: a = -x / |x|^3.
    for i in range(x.shape[0]):
        r2 = x[i, 0] * x[i, 0] + x[i, 1] * x[i, 1] + x[i, 2] * x[i, 2]
        inverse_r3 = 1.0 / (r2 * np.sqrt(r2))
        for k in range(3):
            out[i, k] = -x[i, k] * inverse_r3


def _state(x: tuple[float, float, float], v: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([x], dtype=np.float64), np.array([v], dtype=np.float64)


class HarmonicOscillator:
    """Undamped oscillator x'' = -omega^2 x of one unit mass, moving along the x axis.

    It starts at x0 = 1 m, v0 = omega m/s: halfway in phase between a turning point and the
    equilibrium, so a symplectic method's bounded energy oscillation (which peaks at the turning
    points) is centred on the initial energy rather than starting at one end of it.

    Parameters
    ----------
    omega : float
        Angular frequency in rad/s, > 0.

    Attributes
    ----------
    accel : numba.njit function ``accel(x, v, t, out, omega_squared)``
    args : tuple
        ``(omega**2,)``, the extra arguments of ``accel``.
    period : float
        2 pi / omega in s.
    """

    def __init__(self, omega: float = 1.0) -> None:
        self.omega = _validate.positive("omega", omega)
        self.accel = _spring_accel
        self.args = (self.omega * self.omega,)
        self.period = 2.0 * math.pi / self.omega

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x0, v0)``, each (1, 3) float64, in m and m/s."""
        return _state((1.0, 0.0, 0.0), (self.omega, 0.0, 0.0))

    def exact(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact ``(x, v)`` at time ``t`` (s), each (1, 3)."""
        t = _validate.number("t", t)
        phase = self.omega * t
        x = math.cos(phase) + math.sin(phase)  # x0 cos + (v0/omega) sin with x0 = 1, v0 = omega
        v = self.omega * (math.cos(phase) - math.sin(phase))
        return _state((x, 0.0, 0.0), (v, 0.0, 0.0))

    def energy(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Energy per unit mass (J/kg), 0.5 (|v|^2 + omega^2 |x|^2) per row.

        ``x`` and ``v`` are (..., 3); the result has shape (...,).
        """
        x, v = np.asarray(x), np.asarray(v)
        return 0.5 * (np.sum(v * v, axis=-1) + self.args[0] * np.sum(x * x, axis=-1))


class Pendulum:
    """Nonlinear pendulum theta'' = -(g/L) sin(theta), released from rest at ``theta0``.

    The state is the angle theta (rad) in column 0 of x and the angular velocity (rad/s) in
    column 0 of v; columns 1 and 2 stay zero.  The exact motion is
    sin(theta/2) = k cd(omega0 t, k) with k = sin(theta0/2), omega0 = sqrt(g/L), and the period
    T = 4 K(k) / omega0.

    Parameters
    ----------
    length : float
        Rod length L in m, > 0.
    g : float
        Gravitational acceleration in m/s^2, > 0.
    theta0 : float
        Release angle in rad, 0 < theta0 < pi.
    """

    def __init__(self, length: float = 1.0, g: float = 9.81, theta0: float = math.radians(170.0)) -> None:
        self.length = _validate.positive("length", length)
        self.g = _validate.positive("g", g)
        self.theta0 = _validate.number("theta0", theta0, low=0.0, high=math.pi, low_open=True, high_open=True)
        self.omega0 = math.sqrt(self.g / self.length)
        self.modulus = math.sin(0.5 * self.theta0)
        self.accel = _pendulum_accel
        self.args = (self.g / self.length,)
        self.period = 4.0 * elliptic_k(self.modulus) / self.omega0

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x0, v0)``: theta0 (rad) at rest, each (1, 3) float64."""
        return _state((self.theta0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def exact(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact ``(theta, theta_dot)`` at time ``t`` (s) in column 0 of two (1, 3) arrays."""
        t = _validate.number("t", t)
        k = self.modulus
        complementary = math.sqrt(1.0 - k * k)
        sn, cn, dn = jacobi_sn_cn_dn(self.omega0 * t, k)
        theta = 2.0 * math.asin(k * cn / dn)
        # d/dt sin(theta/2) = -omega0 k k'^2 sn/dn^2 and cos(theta/2) = k'/dn give theta'.
        theta_dot = -2.0 * self.omega0 * k * complementary * sn / dn
        return _state((theta, 0.0, 0.0), (theta_dot, 0.0, 0.0))

    def energy(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Energy per unit mass (J/kg), L^2 theta'^2 / 2 + g L (1 - cos theta), per row of (..., 3)."""
        theta, theta_dot = np.asarray(x)[..., 0], np.asarray(v)[..., 0]
        return 0.5 * self.length ** 2 * theta_dot ** 2 + self.g * self.length * (1.0 - np.cos(theta))


class Kepler:
    """Kepler orbit of eccentricity e around a unit mass (GM = 1 m^3/s^2, semi-major axis 1 m).

    The body starts at pericentre (1 - e, 0, 0) m with velocity (0, sqrt((1 + e)/(1 - e)), 0)
    m/s; the period is 2 pi s and the energy -1/2 J/kg.

    Parameters
    ----------
    eccentricity : float
        0 <= e < 1 (the integrators need e <= 0.9 or so to resolve the pericentre).
    """

    def __init__(self, eccentricity: float = 0.5) -> None:
        self.eccentricity = _validate.number("eccentricity", eccentricity, low=0.0, high=0.95)
        self.accel = _gravity_accel
        self.args = ()
        self.period = 2.0 * math.pi

    def initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(x0, v0)`` at pericentre, each (1, 3) float64, in m and m/s."""
        e = self.eccentricity
        return _state((1.0 - e, 0.0, 0.0), (0.0, math.sqrt((1.0 + e) / (1.0 - e)), 0.0))

    def exact(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact ``(x, v)`` at time ``t`` (s): mean anomaly M = t, E from Kepler's equation."""
        t = _validate.number("t", t)
        e = self.eccentricity
        anomaly = solve_kepler(t, e)
        cos_e, sin_e = math.cos(anomaly), math.sin(anomaly)
        root = math.sqrt(1.0 - e * e)
        rate = 1.0 / (1.0 - e * cos_e)  # dE/dt
        return _state((cos_e - e, root * sin_e, 0.0), (-sin_e * rate, root * cos_e * rate, 0.0))

    def energy(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Energy per unit mass (J/kg), |v|^2 / 2 - 1/|x|, per row of (..., 3)."""
        x, v = np.asarray(x), np.asarray(v)
        return 0.5 * np.sum(v * v, axis=-1) - 1.0 / np.sqrt(np.sum(x * x, axis=-1))
