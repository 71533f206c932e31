"""XPBD distance constraints: graph colouring at build time, coloured in-place solve passes.

A distance constraint ``C = |x_i - x_j| - L`` between particles i and j is solved by XPBD
(Macklin, Mueller and Chentanez 2016) with the compliance term that keeps the stiffness
independent of the step::

    alpha_tilde = alpha / h^2                    alpha: compliance (m/N), h: substep (s)
    dlambda     = -C / (w_i + w_j + alpha_tilde)  w: inverse masses (1/kg)
    x_i += w_i dlambda n,   x_j -= w_j dlambda n  n = (x_i - x_j) / |x_i - x_j|

Cloth uses the "small steps" scheme (Macklin et al. 2019): one pass per substep and many
substeps instead of many iterations, so the Lagrange multiplier starts at zero in every pass
and need not be stored.  ``alpha = 0`` gives a rigid (PBD) constraint.

Why colouring
-------------
A Gauss-Seidel pass writes both particles of each constraint, so two constraints that share a
particle cannot run at the same time.  :func:`build` colours the constraint graph greedily
(each constraint takes the lowest colour that neither of its particles has used yet) and sorts
the constraints by colour::

    colour 0  | colour 1  | colour 2 ...        colour_starts = [0, m0, m0 + m1, ...]
    no two constraints of one colour share a particle

Inside a colour every constraint touches its own two particles only, so the colour runs as one
parallel loop, in place, with no atomics; the colours run one after the other.  The order of
the writes inside a colour cannot change the result, so the solve gives the same bits for any
thread count.  A cloth grid needs 12 colours (each particle has 12 constraints), the least
possible.

Chains solved at once
---------------------
One constraint at a time, a correction travels a few constraints per pass, so a long taut chain
(a row of a cloth hanging from its pole) keeps a stretch that only many passes or small substeps
remove.  :func:`solve_chains` instead solves all links of a chain together: their multipliers
satisfy the linearised XPBD system ``(J W J^T + alpha~ I) dlambda = -C``, tridiagonal for a
chain, by the Thomas algorithm in O(links) (Deul et al. 2018 do the same for rods).  Disjoint
chains form a batch that runs in parallel; the cloth's rows are one batch, its columns another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import prange

from . import _validate
from .errors import ConfigError


@dataclass(frozen=True)
class DistanceConstraints:
    """Distance constraints sorted by colour.

    Attributes
    ----------
    pairs : ndarray (M, 2) int64
        Particle indices of each constraint.
    rest_lengths : ndarray (M,) float64
        Rest length L (m).
    compliance : ndarray (M,) float64
        Compliance alpha (m/N), >= 0.
    colour_starts : ndarray (C+1,) int64
        Constraints of colour c are ``colour_starts[c]:colour_starts[c+1]``.
    order : ndarray (M,) int64
        Position of each constraint in the input: ``pairs == input_pairs[order]``, so callers
        can sort their own per-constraint data the same way.
    """

    pairs: np.ndarray
    rest_lengths: np.ndarray
    compliance: np.ndarray
    colour_starts: np.ndarray
    order: np.ndarray

    @property
    def n_colours(self) -> int:
        """Number of independent batches."""
        return self.colour_starts.shape[0] - 1


@numba.njit(cache=True, error_model="numpy")
def _greedy_colours(pairs, n_particles, words, colours):
    """Lowest free colour per constraint; ``used`` keeps one bit per colour and particle."""
    used = np.zeros((n_particles, words), dtype=np.uint64)
    n_colours = 0
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        for word in range(words):
            free = ~(used[i, word] | used[j, word])
            if free != 0:
                bit = 0
                while (free >> np.uint64(bit)) & np.uint64(1) == 0:
                    bit += 1
                mask = np.uint64(1) << np.uint64(bit)
                used[i, word] |= mask
                used[j, word] |= mask
                colours[k] = word * 64 + bit
                n_colours = max(n_colours, colours[k] + 1)
                break
    return n_colours


def colour(pairs: np.ndarray, n_particles: int) -> np.ndarray:
    """Greedy colouring of a constraint graph.

    Parameters
    ----------
    pairs : ndarray (M, 2) int
        Particle indices of each constraint, in ``[0, n_particles)``, ``i != j``.
    n_particles : int

    Returns
    -------
    ndarray (M,) int64
        Colour of each constraint; constraints of one colour share no particle.  At most
        ``2 d - 1`` colours for a largest particle degree ``d``.
    """
    pairs = np.ascontiguousarray(pairs, dtype=np.int64)
    degree = np.bincount(pairs.reshape(-1), minlength=n_particles).max(initial=0)
    words = max(1, (2 * int(degree) - 1) // 64 + 1)
    colours = np.zeros(pairs.shape[0], dtype=np.int64)
    _greedy_colours(pairs, n_particles, words, colours)
    return colours


def build(pairs, rest_lengths, compliance, n_particles: int) -> DistanceConstraints:
    """Colour distance constraints into independent batches and sort them by colour.

    Parameters
    ----------
    pairs : array_like (M, 2) int
        Particle indices; each row two different particles in ``[0, n_particles)``.
    rest_lengths : array_like (M,)
        Rest lengths (m), > 0.
    compliance : array_like (M,) or float
        Compliance alpha (m/N), >= 0 (inverse stiffness; 0 is rigid).
    n_particles : int

    Returns
    -------
    DistanceConstraints
    """
    n_particles = _validate.integer("n_particles", n_particles, low=1)
    pairs = np.asarray(pairs)
    if pairs.ndim != 2 or pairs.shape[1] != 2 or pairs.dtype.kind not in "iu":
        raise ConfigError(f"pairs must be an (M, 2) integer array (got shape {pairs.shape}, dtype {pairs.dtype})")
    pairs = pairs.astype(np.int64)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n_particles or np.any(pairs[:, 0] == pairs[:, 1])):
        raise ConfigError(f"pairs must hold two different particle indices in [0, {n_particles}) per row")
    m = pairs.shape[0]
    rest = np.broadcast_to(np.asarray(rest_lengths, dtype=np.float64), (m,)).copy()
    alpha = np.broadcast_to(np.asarray(compliance, dtype=np.float64), (m,)).copy()
    if not np.all(np.isfinite(rest)) or np.any(rest <= 0.0):
        raise ConfigError("rest_lengths must be finite and > 0")
    if not np.all(np.isfinite(alpha)) or np.any(alpha < 0.0):
        raise ConfigError("compliance must be finite and >= 0 (m/N)")
    colours = colour(pairs, n_particles)
    # within a colour by the lower particle index: the constraints of a colour are independent, so
    # their order leaves the result the same, and in index order each part of a colour split
    # between threads works on its own stretch of the particles (no cache lines move between cores)
    order = np.lexsort((pairs.min(axis=1), colours))
    counts = np.bincount(colours, minlength=1)
    colour_starts = np.zeros(counts.shape[0] + 1, dtype=np.int64)
    np.cumsum(counts, out=colour_starts[1:])
    return DistanceConstraints(np.ascontiguousarray(pairs[order]), rest[order], alpha[order], colour_starts,
                               order.astype(np.int64))


@numba.njit(cache=True, error_model="numpy")
def weights(inv_mass, pairs, compliance, inverse_h2, out):
    """Each constraint's correction shares ``out`` (M, 2): w_i / (w_i + w_j + alpha~), w_j / (...).

    They depend on the substep only through alpha~ = alpha / h^2, so a run with a fixed substep
    computes them once and :func:`project` reads two numbers per constraint instead of two
    inverse masses and a compliance (and divides once less).  Both are 0 when the constraint
    cannot move (both particles pinned, alpha = 0).
    """
    for k in range(pairs.shape[0]):
        wi = inv_mass[pairs[k, 0]]
        wj = inv_mass[pairs[k, 1]]
        denominator = wi + wj + compliance[k] * inverse_h2
        inverse = 1.0 / denominator if denominator > 0.0 else 0.0
        out[k, 0] = wi * inverse
        out[k, 1] = wj * inverse


@numba.njit(cache=True, error_model="numpy")
def _move_apart(flat, a, b, si, sj, dx, dy, dz):
    """x_i += si d, x_j -= sj d: the two particles' corrections along d, on the flat positions
    ``flat`` (3N,) with ``a`` = 3 i and ``b`` = 3 j as unsigned integers (see :func:`_project_range`)."""
    flat[a] += si * dx
    flat[a + np.uint64(1)] += si * dy
    flat[a + np.uint64(2)] += si * dz
    flat[b] -= sj * dx
    flat[b + np.uint64(1)] -= sj * dy
    flat[b + np.uint64(2)] -= sj * dz


@numba.njit(cache=True, error_model="numpy")
def _offset(index):
    """3 index as an unsigned integer: the first coordinate of a particle in flat (3N,) positions."""
    return np.uint64(3) * np.uint64(index)


@numba.njit(cache=True, error_model="numpy")
def _project_range(start, end, x, pairs, rest_lengths, shares):
    # Unsigned indices into the flat positions: Numba then drops the negative-index wraparound of
    # every access and the row-stride multiplication (1.2x faster; the same arithmetic, the same bits).
    flat = x.reshape(x.size)
    for k in range(np.uint64(start), np.uint64(end)):
        a = _offset(pairs[k, 0])
        b = _offset(pairs[k, 1])
        dx = flat[a] - flat[b]
        dy = flat[a + np.uint64(1)] - flat[b + np.uint64(1)]
        dz = flat[a + np.uint64(2)] - flat[b + np.uint64(2)]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        # dlambda w / |d| = (L / |d| - 1) w / (w_i + w_j + alpha~): the corrections along d = x_i - x_j
        scale = rest_lengths[k] / length - 1.0 if length > 0.0 else 0.0
        _move_apart(flat, a, b, scale * shares[k, 0], scale * shares[k, 1], dx, dy, dz)


@numba.njit(cache=True, error_model="numpy", parallel=True)
def project(x, pairs, rest_lengths, shares, colour_starts, chunks):
    """One XPBD pass over every constraint, colour by colour, in place.

    Parameters
    ----------
    x : ndarray (N, 3)
        Predicted positions (m), corrected in place.
    pairs, rest_lengths, colour_starts
        The arrays of a :class:`DistanceConstraints`.
    shares : ndarray (M, 2)
        The correction shares of :func:`weights` for the substep.
    chunks : int
        Split each colour into this many parallel parts, one per thread; 1 runs serially (pays
        above a few thousand constraints).  The result is the same either way, since no two
        constraints of a colour share a particle.
    """
    for c in range(colour_starts.shape[0] - 1):
        start, end = colour_starts[c], colour_starts[c + 1]
        if chunks > 1:
            for chunk in prange(chunks):
                _project_range(start + (end - start) * chunk // chunks, start + (end - start) * (chunk + 1) // chunks,
                               x, pairs, rest_lengths, shares)
        else:
            _project_range(start, end, x, pairs, rest_lengths, shares)


def solve(x, inv_mass, pairs, rest_lengths, compliance, colour_starts, inverse_h2, chunks):
    """One XPBD pass (:func:`project`) with the shares of :func:`weights` for ``inverse_h2`` = 1/h^2.

    ``inv_mass`` (N,) in 1/kg (0 pins a particle), ``compliance`` (M,) in m/N; the other
    arguments as for :func:`project`.  Allocates the shares: for a single pass, not a step loop.
    """
    shares = np.empty((pairs.shape[0], 2))
    weights(inv_mass, pairs, compliance, inverse_h2, shares)
    project(x, pairs, rest_lengths, shares, colour_starts, chunks)


@numba.njit(cache=True, error_model="numpy")
def max_strain(x, pairs, rest_lengths):
    """Largest relative stretch ``(|x_i - x_j| - L) / L`` over the constraints (negative if all are compressed)."""
    worst = -np.inf
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        dx = x[i, 0] - x[j, 0]
        dy = x[i, 1] - x[j, 1]
        dz = x[i, 2] - x[j, 2]
        worst = max(worst, np.sqrt(dx * dx + dy * dy + dz * dz) / rest_lengths[k] - 1.0)
    return worst


@numba.njit(cache=True, error_model="numpy")
def _tether_range(start, end, x, anchors, lengths):
    for i in range(np.uint64(start), np.uint64(end)):  # unsigned: no negative-index wraparound
        if anchors[i] < 0:
            continue
        a = np.uint64(anchors[i])
        dx = x[i, 0] - x[a, 0]
        dy = x[i, 1] - x[a, 1]
        dz = x[i, 2] - x[a, 2]
        distance = math.sqrt(dx * dx + dy * dy + dz * dz)
        if distance > lengths[i]:  # slack tethers do nothing
            scale = lengths[i] / distance
            x[i, 0] = x[a, 0] + scale * dx
            x[i, 1] = x[a, 1] + scale * dy
            x[i, 2] = x[a, 2] + scale * dz


@numba.njit(cache=True, error_model="numpy", parallel=True)
def solve_tethers(x, anchors, lengths, chunks):
    """Long-range attachments (Kim, Chentanez and Mueller 2012), in place.

    Particle i may be at most ``lengths[i]`` (m) from its pinned anchor ``anchors[i]`` (-1: no
    tether).  A pinned anchor never moves, so every tether is independent of the others and one
    pass enforces them all exactly: the stretch that Gauss-Seidel would need many passes to pull
    out of a long chain hanging from its pins cannot build up.

    Parameters
    ----------
    x : ndarray (N, 3)
        Positions (m), corrected in place.
    anchors : ndarray (N,) int64
        A pinned particle per particle, or -1.
    lengths : ndarray (N,)
        Rest distance to the anchor (m).
    chunks : int
        Parallel parts (1: serial).
    """
    n = x.shape[0]
    if chunks > 1:
        for chunk in prange(chunks):
            _tether_range(n * chunk // chunks, n * (chunk + 1) // chunks, x, anchors, lengths)
    else:
        _tether_range(0, n, x, anchors, lengths)


def tethers(rest_positions: np.ndarray, inv_mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Anchor each free particle to its nearest pinned particle in the rest shape.

    Returns ``anchors`` (N,) int64 (-1 for pinned particles, and for all when none is pinned) and
    ``lengths`` (N,) m, the rest distances.
    """
    n = rest_positions.shape[0]
    pinned = np.flatnonzero(inv_mass == 0.0)
    anchors = np.full(n, -1, dtype=np.int64)
    lengths = np.zeros(n)
    if pinned.size == 0:
        return anchors, lengths
    free = np.flatnonzero(inv_mass > 0.0)
    for block in np.array_split(free, max(1, free.size * pinned.size // 4_000_000 + 1)):
        distances = np.linalg.norm(rest_positions[block, None, :] - rest_positions[None, pinned, :], axis=2)
        nearest = np.argmin(distances, axis=1)
        anchors[block] = pinned[nearest]
        lengths[block] = distances[np.arange(block.size), nearest]
    return anchors, lengths


@dataclass(frozen=True)
class Chains:
    """Chains of distance constraints, each solved exactly (linearised) by one tridiagonal solve.

    Chain c runs through ``particles[starts[c]:starts[c+1]]``; link e joins ``particles[e]`` and
    ``particles[e + 1]`` with rest length ``rest_lengths[e]`` and compliance ``compliance[e]``
    (the last entry of each chain has no link).  The chains ``batch_starts[b]:batch_starts[b+1]``
    share no particle, so a batch runs in parallel, in place.

    Attributes
    ----------
    particles : ndarray (P,) int64
    starts : ndarray (C+1,) int64
    rest_lengths, compliance : ndarray (P,) float64
        m and m/N.
    batch_starts : ndarray (B+1,) int64
    """

    particles: np.ndarray
    starts: np.ndarray
    rest_lengths: np.ndarray
    compliance: np.ndarray
    batch_starts: np.ndarray

    def scratch(self) -> np.ndarray:
        """The (P, 5) buffer :func:`solve_chains` works in."""
        return np.zeros((self.particles.shape[0], 5))


def chains(paths: list[list[np.ndarray]], positions: np.ndarray, compliance: list[list[float]] | None = None) -> Chains:
    """Chains from particle paths, grouped in batches of disjoint chains.

    Parameters
    ----------
    paths : list of batches, each a list of int arrays
        The particles of each chain in order (at least 2); the chains of one batch share no particle.
    positions : ndarray (N, 3)
        Rest positions (m): the rest length of every link.
    compliance : list of batches of floats, optional
        Compliance (m/N) of every link of each chain, default 0.
    """
    particles, starts, rest, alpha, batch_starts = [], [0], [], [], [0]
    for b, batch in enumerate(paths):
        members = np.concatenate(batch) if batch else np.zeros(0, dtype=np.int64)
        if np.unique(members).size != members.size:
            raise ConfigError(f"chains of batch {b} share a particle")
        for c, path in enumerate(batch):
            path = np.asarray(path, dtype=np.int64)
            if path.size < 2:
                raise ConfigError(f"chain {c} of batch {b} needs at least 2 particles (got {path.size})")
            particles.append(path)
            starts.append(starts[-1] + path.size)
            links = np.linalg.norm(positions[path[1:]] - positions[path[:-1]], axis=1)
            rest.append(np.append(links, 1.0))
            alpha.append(np.full(path.size, 0.0 if compliance is None else compliance[b][c]))
        batch_starts.append(batch_starts[-1] + len(batch))
    cat = (lambda items, dtype: np.concatenate(items).astype(dtype) if items else np.zeros(0, dtype=dtype))
    return Chains(cat(particles, np.int64), np.array(starts, dtype=np.int64), cat(rest, np.float64),
                  cat(alpha, np.float64), np.array(batch_starts, dtype=np.int64))


@numba.njit(cache=True, error_model="numpy")
def _solve_chain(first, last, x, inv_mass, particles, rest_lengths, compliance, inverse_h2, scratch):
    """XPBD on all links of the chain ``particles[first:last]`` at once (Thomas algorithm).

    The links' multipliers solve the tridiagonal system (J W J^T + alpha~) dlambda = -C, with
    diagonal w_a + w_b + alpha~ per link and -w_s n_e . n_(e+1) between two links sharing particle
    s; then x_a += w_a n_e dlambda_e, x_b -= w_b n_e dlambda_e.  The forward elimination keeps the
    previous link in registers (as a loop over ``scratch`` it ran 1.3x slower) and stores, per
    link, n_e in ``scratch[e, :3]``, the factor c'_(e-1) that couples it to the link before in
    ``scratch[e, 3]`` and d'_e in ``scratch[e, 4]``.
    """
    end = last - 1  # links first .. end - 1
    px, py, pz = 0.0, 0.0, 0.0  # n of the previous link (0: no coupling for the first)
    previous_inverse_pivot = 0.0
    previous_rhs = 0.0
    for e in range(first, end):
        i, j = particles[e], particles[e + 1]
        dx = x[i, 0] - x[j, 0]
        dy = x[i, 1] - x[j, 1]
        dz = x[i, 2] - x[j, 2]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        inverse = 1.0 / length if length > 0.0 else 0.0
        nx, ny, nz = dx * inverse, dy * inverse, dz * inverse
        wi = inv_mass[i]
        pivot = wi + inv_mass[j] + compliance[e] * inverse_h2
        rhs = (rest_lengths[e] - length) if length > 0.0 else 0.0  # -C
        coupling = -wi * (px * nx + py * ny + pz * nz)  # through the particle i shared with the link before
        factor = coupling * previous_inverse_pivot
        pivot -= coupling * factor
        rhs -= coupling * previous_rhs
        inverse_pivot = 1.0 / pivot if pivot > 0.0 else 0.0  # 0: both ends pinned and rigid
        previous_rhs = rhs * inverse_pivot
        scratch[e, 0], scratch[e, 1], scratch[e, 2] = nx, ny, nz
        scratch[e, 3] = factor
        scratch[e, 4] = previous_rhs
        previous_inverse_pivot = inverse_pivot
        px, py, pz = nx, ny, nz
    multiplier = 0.0
    next_factor = 0.0
    flat = x.reshape(x.size)
    for e in range(end - 1, first - 1, -1):
        multiplier = scratch[e, 4] - next_factor * multiplier  # dlambda_e = d'_e - c'_e dlambda_(e+1)
        next_factor = scratch[e, 3]
        i, j = particles[e], particles[e + 1]
        _move_apart(flat, _offset(i), _offset(j), inv_mass[i] * multiplier, inv_mass[j] * multiplier,
                    scratch[e, 0], scratch[e, 1], scratch[e, 2])


@numba.njit(cache=True, error_model="numpy")
def _solve_chain_range(first_chain, end_chain, x, inv_mass, particles, starts, rest_lengths, compliance,
                       inverse_h2, scratch):
    for chain in range(first_chain, end_chain):
        _solve_chain(starts[chain], starts[chain + 1], x, inv_mass, particles, rest_lengths, compliance, inverse_h2,
                     scratch)


@numba.njit(cache=True, error_model="numpy", parallel=True)
def solve_chains(x, inv_mass, particles, starts, rest_lengths, compliance, batch_starts, inverse_h2, scratch,
                 chunks):
    """One XPBD pass over chains of constraints, each chain solved at once, batch by batch, in place.

    Parameters
    ----------
    x : ndarray (N, 3)
        Predicted positions (m), corrected in place.
    inv_mass : ndarray (N,)
        Inverse masses (1/kg); 0 pins a particle.
    particles, starts, rest_lengths, compliance, batch_starts
        The arrays of a :class:`Chains`.
    inverse_h2 : float
        1 / h^2 (1/s^2).
    scratch : ndarray (P, 5)
        Work buffer (:meth:`Chains.scratch`).
    chunks : int
        Parallel parts per batch (1: serial); the chains of a batch are independent, so the result
        is the same for any value.
    """
    for b in range(batch_starts.shape[0] - 1):
        low, high = batch_starts[b], batch_starts[b + 1]
        if chunks > 1:
            for chunk in prange(chunks):
                _solve_chain_range(low + (high - low) * chunk // chunks, low + (high - low) * (chunk + 1) // chunks,
                                   x, inv_mass, particles, starts, rest_lengths, compliance, inverse_h2, scratch)
        else:
            _solve_chain_range(low, high, x, inv_mass, particles, starts, rest_lengths, compliance, inverse_h2,
                               scratch)
