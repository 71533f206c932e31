"""Granular scene: the thesis's particle box, with real particle contacts, friction and a pile.

Geometry (the thesis's, SI units)::

        y
        ^   emitter sphere r = 0.15 at (0, 3.5, 0): particles leave its lower half
      4 +---------------------------+
        |           (e)             |        box: AABB -2..2 x 0..4 x -2..2 (container)
        |     ====[cyl z]====       |  2.2   cylinder (0, 2.2, -0.9)-(0, 2.2, 0.9), r = 0.2
        |  =======[cyl x]=======    |  1.2   cylinder (-1, 1.2, 0)-(1, 1.2, 0),  r = 0.2
      0 +---------------------------+--> x

Every step runs one pipeline, all of it in Numba kernels::

    "pbd", every RENUMBER_STEPS steps: renumber the particles in space order (``_renumber``)
    emit (counter-based jitter)            -> new particles on the emitter's lower half
    list the awake particles ("pbd": sleepers are skipped by every pass)
    per substep h = dt / substeps:
        "pbd": wake the sleepers a moving particle may touch in this substep
        neighbour list still valid?        -> else refresh the rows of the particles past skin/2
        "pbd": predict -> mobility -> Jacobi contact projection x iterations -> v = dx/h
               -> velocity pass -> rebound positions
        "dem": one step of a physim.integrators kernel with the spring-dashpot force law
    "pbd": Gauss-Seidel post-stabilisation of the overlaps an impact left (> 1% of r)
    "pbd": sleep: particles still for 0.5 s fall asleep, sleepers next to a stirring one wake

Why sleeping (as Box2D's, per particle).  A settled pile should cost nothing: a particle slower
than SLEEP_SPEED and within SLEEP_DISTANCE of where it came to rest for SLEEP_SECONDS, touching
only particles as still or asleep, stops taking part (immovable, zero velocity) until a moving
particle may touch it or a touching one stirs.  Waking is serial in a fixed order, so the
results stay independent of the thread count.

Why a Verlet neighbour list, refreshed per particle.  Contacts are searched among the pairs
closer than ``2 r + skin`` at their rebuild positions (``neighbours`` (N, K),
``neighbour_counts``); a pair not listed cannot touch while both particles have moved less than
``skin / 2`` from theirs.  Each particle has its own rebuild position (state): when one may
pass skin/2 (in a pour, the falling stream in every substep), only those particles get new
rebuild positions, and only their rows and the rows they leave or enter are scanned again.
Every row is a function of the rebuild positions alone (the pairs within the cutoff there, in
grid order), so the refreshed list is bitwise the one a full scan gives, and a checkpoint
reproduces it.

Why Jacobi with gathering.  Each particle sums the corrections of all its contacts (reading
only the previous iterate, one buffer) and writes only its own row of the other buffer, so the
kernels run in parallel with no races and give bitwise the same result for any thread count.
Corrections between particles are shared by mobility (``_count_contacts``, mass scaling) and
averaged (``min(1, RELAXATION / contacts)``, Macklin et al. 2014); the static obstacles (walls,
cylinders, emitter) are then projected exactly per particle in the same pass.

Why anchored static friction.  A sticking particle pair keeps the relative position where it
began sticking (``state.anchors``, up to ANCHORS per particle) and static friction pulls it
back there.  Friction measured from the start of each substep instead (Mueller et al. 2020)
lets the Jacobi passes' small residual slip of every substep add up into a creep that never
stops; from the anchor the residual is a fixed small offset, as the resting overlap is in the
normal direction, and a pile comes to rest and sleeps.  The particles do not rotate, so a
particle on fewer than two supports, or whose contacts leave it an open side to roll off to,
gets no particle friction: it slides off as a sphere would roll off (HOLDING_SUPPORTS,
HOLD_SLACK).

Why Gauss-Seidel for the post-stabilisation only.  It runs over the few particles an impact
left overlapping, serially in a fixed order (the same for any thread count), where Gauss-Seidel
resolves an overlap at once; the substeps' Jacobi passes run over the whole pile in parallel.

Inactive particles (not emitted yet) are parked far outside the box, in a grid cell no particle
in the box ever visits, so the grid and every buffer keep one size for the whole run.

See docs/physics/granular.md for the equations, the stability limits and the measurements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import prange

from .. import _validate
from ..collide import contact_sphere_capsule, contact_sphere_in_aabb, contact_sphere_sphere
from ..draw import Boxes, Capsules, DrawList, Spheres
from ..errors import ConfigError, SimulationDiverged
from ..grid import (CELL_MARGIN, DENSE_NEIGHBOUR_ROWS, UniformGrid, threads_for, dense_cell,
                    dense_neighbour_range, inverse_permutation, move_dense)
from ..integrators import METHODS, fill_coefficients
from .base import Scene

#: The thesis's box (m).
BOX_MIN = (-2.0, 0.0, -2.0)
BOX_MAX = (2.0, 4.0, 2.0)
#: The two horizontal cylinders (capsules): end points (m) and radius (m).
CAPSULE_ENDS = (((-1.0, 1.2, 0.0), (1.0, 1.2, 0.0)), ((0.0, 2.2, -0.9), (0.0, 2.2, 0.9)))
CAPSULE_RADIUS = 0.2
#: The spherical emitter (m).
EMITTER_CENTER = (0.0, 3.5, 0.0)
EMITTER_RADIUS = 0.15

MODELS = ("pbd", "dem")
#: Substeps per step when not given: PBD is stable at 1/60 s with a few, DEM must resolve
#: every contact (about ten substeps per contact duration with the default stiffness).  PBD's 6
#: keep the 20 s pour's deepest overlap at ~1% of r and the rebounds within 0.1% of e^2 h
#: (``_rebound_speed``); 8 cost a third more (docs/physics/granular.md, "Cost and accuracy").
DEFAULT_SUBSTEPS = {"pbd": 6, "dem": 50}
#: Jacobi over-relaxation of the averaged particle-particle corrections (Macklin et al. 2014).
RELAXATION = 1.5
#: Verlet-list skin as a fraction of the radius: pairs closer than (2 + SKIN) r are candidates.
SKIN = 0.5
#: A refresh with more than one mover in FULL_SCAN_MOVERS awake particles scans every awake row
#: (in parallel, the same rows) instead of the movers' and their neighbours' (serially): the
#: serial refresh scans each row at most once, so it costs at most about as much as a full scan
#: on one thread, and a mover of a sparse stream costs only a few row scans (the 2000 pour, ~85
#: movers in ~1200 awake per substep: 30 us per refresh against 270 us for a full scan).
FULL_SCAN_MOVERS = 2
#: ``Workspace.fits`` after a refresh inside the substeps (``_pbd_run``) that needs wider rows,
#: or met a rebuild position the grid cannot hold (0: a woken row needs wider rows; 1: fits).
WIDER_ROWS, UNUSABLE = -1, -2
#: Smallest particle radius (m).  The dense neighbour grid spans the box with cells of
#: (2 + SKIN) r (1 + CELL_MARGIN): 164^3 cells at 1 cm (the process grows by ~100 MB), and
#: 8x as many for each halving of r (5 mm: ~1 GB and 3 s to build, 2 mm: 12 GB and 40 s).
MIN_RADIUS = 0.01
#: Largest density (kg/m^3, four times osmium's) and DEM spring constant (N/m): beyond them the
#: energies of a full box leave what float64 sums resolve, and the DEM substep would be ~1 ns.
MAX_DENSITY = 1.0e5
#: Smallest density (kg/m^3, a thousandth of air's): a lighter grain's 1/m leaves float64's
#: resolution of a contact's shares.
MIN_DENSITY = 1.0e-3
MAX_STIFFNESS = 1.0e12
#: Gap (fraction of the radius) between a new particle and the emitter / its lattice neighbours.
GAP = 0.1
#: A step whose kinetic + gravitational energy exceeds this multiple of the energy the
#: particles entered with is diverged: both contact models only dissipate (up to PBD's
#: overlap resolution and DEM's integration error), runaway growth crosses it within steps.
ENERGY_BOUND = 2.0
#: Mass scaling of the Jacobi shares (``_count_contacts``): an obstacle contact weighs as much
#: as eight particle contacts, so a particle landing on a wall takes ~9/10 of the overlap.
OBSTACLE_WEIGHT = 8
#: ... and of a particle one diameter lower than another, as much as this many of the upper
#: one (shock propagation): without it the Jacobi passes' resting compression grew by ~0.3% of r
#: per layer of load, 8% of r under the 27 layers of a 32,768-particle pile, which the
#: post-stabilisation fought every step (the pile never came to rest); with it the deepest
#: overlap of a settled 4000-particle pile is 0.7% of r.
HEIGHT_RATIO = 4.0
#: Post-stabilisation of PBD: at the end of a step, position-only passes (at most
#: MAX_STABILIZATION) until no particle overlap exceeds STABILIZATION_TOLERANCE r.
STABILIZATION_TOLERANCE = 0.01
#: ... which moves an overlapping pair apart until it overlaps by this fraction of the
#: tolerance (not all the way, see ``_stabilize``).
STABILIZATION_TARGET = 0.99
MAX_STABILIZATION = 16
#: ... and their serial work is capped at about this many sweeps over the particles: a tall
#: pile's resting compression under its own weight (above 1% of r at the bottom of 25 layers)
#: is left to the substeps instead of a serial pass over the whole pile every step.
STABILIZATION_VISITS = 4
#: Below this many awake particles a step runs on one thread: a parallel launch costs more
#: than the work.  Results do not depend on the thread count either way.  (The 2000 pour, ~500
#: awake, at 2 threads on a quiet machine: 1.85 ms per step from 200 on, 2.35 ms at 1000.)
PARALLEL_THRESHOLD = 200
#: Steps between two renumberings of the particles in space order ("pbd", ``_renumber``; the
#: particles emitted in between are appended in emission order).  With the neighbour-list
#: rebuild it needs, one adds ~1 ms to its step in the 2000 pour; it is skipped while fewer
#: than PARALLEL_THRESHOLD particles are awake (one thread then runs the step).
RENUMBER_STEPS = 30
#: Sleeping ("pbd", as Box2D's): a particle slower than SLEEP_SPEED radii per second for
#: SLEEP_SECONDS falls asleep (0.01 m/s, a kinetic energy of 6.5e-5 J at the default radius and
#: density): it stops moving and acts as an immovable particle until a moving particle comes
#: within reach of touching it in the coming substep, which wakes it.
SLEEP_SPEED = 0.2
SLEEP_DISTANCE = 0.01
SLEEP_SECONDS = 0.5
#: A woken sleeper (it was still for SLEEP_SECONDS before) that stays still for this long falls
#: asleep again: two steps at 60 Hz, so it is awake at the end of the step that woke it.  From
#: zero (and with an island rule that also held awake every still particle touching one still
#: for less than SLEEP_SECONDS, see ``_fall_asleep``), every particle a landing one came near
#: stayed awake for 0.5 s or more: ~1240 of the 2000 pour's particles were awake while ~250
#: moved, now ~600.
REST_CONFIRMATION = 0.02
#: Static-friction anchors per particle ("pbd"): the particle contacts that remember where they
#: began sticking.  Twelve equal spheres can touch one (the kissing number), but a settling
#: 4000-particle block never used more than 9 at once (8 in 0.08% of its particle-steps, 9
#: once); a contact that finds no free anchor uses the substep's relative displacement instead.
ANCHORS = 8
#: A particle takes part in particle friction only while it rests on at least this many
#: supports (particles below it, or obstacles); with fewer its particle contacts are
#: frictionless (``UNHELD``).  The particles do not rotate: friction would hold one on a single
#: support like a block on a slope, where a sphere rolls off whatever the friction (a stream
#: landing on a cylinder's crest stacked into a column up to the emitter, and particles on a
#: single support at the foot of a pile crept for seconds until they tumbled off).  On two or
#: more supports it can sit in a groove or pocket, where friction holds a sphere too ...
HOLDING_SUPPORTS = 2
#: ... but only if its contacts hold it in: seen from above, the directions from its centre to
#: its contact points (particles and obstacles) leave no gap wider than 180 + HOLD_SLACK
#: degrees, or one of them is straight below it (``_surrounded``).  Otherwise it would roll off
#: to the open side: a particle on a flank resting on two supports, both on its downhill side,
#: was held by friction until a neighbour stirred, then fell (seconds after the pile seemed at
#: rest; docs/physics/granular.md, "Rolling").  The slack keeps a particle in a groove
#: between two contacts on nearly opposite sides.
HOLD_SLACK = 10.0
#: Contact points the test keeps per particle (a particle with more touches them all around:
#: equal spheres have at most 12 contacts, plus the obstacles).
CONTACT_POINTS = 12
#: A contact point within 0.6 degrees of straight below the centre (sin^2 = 1e-4) holds it alone.
STRAIGHT_BELOW = 1e-4
#: ``anchor_slots`` mark of the contacts of a particle without particle friction.
UNHELD = -2
#: Obstacle contacts per particle: the container, the two cylinders, the emitter.
_CONTAINER, _EMITTER = 0, 3
N_OBSTACLES = 4
#: Random stream ids of the counter-based emitter jitter.
_STREAM_AZIMUTH, _STREAM_POLAR = 0, 1
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


@dataclass(frozen=True)
class GranularModel:
    """What no step changes.

    Attributes
    ----------
    n_particles : int
        Particle slots N.
    radius : float
        Particle radius r (m).
    mass : float
        Particle mass m = density 4/3 pi r^3 (kg).
    contact_model : str
        ``"pbd"`` or ``"dem"``.
    integrator : str
        Time-stepping method of ``"dem"`` (a key of :data:`physim.integrators.METHODS`).
    substeps, iterations : int
        Substeps per step; Jacobi iterations per substep (``"pbd"``).
    restitution : float
        Coefficient of restitution e of every contact, in [0, 1].
    friction, static_friction : float
        Coulomb coefficients mu_k (sliding) and mu_s (sticking), >= 0.
    gravity : ndarray (3,)
        m/s^2.
    box_min, box_max : ndarray (3,)
        The container (m).
    capsules : ndarray (2, 7)
        Rows ``(ax, ay, az, bx, by, bz, radius)`` of the cylinders (m).
    emitter_center : ndarray (3,)
        m.
    emitter_radius : float
        m.
    emitter_speed : float
        Speed of new particles along the emitter's outward normal (m/s).
    stiffness : float
        DEM normal spring constant k (N/m).
    pair_damping, wall_damping : float
        DEM normal dashpots c = 2 zeta sqrt(m_eff k) (N s/m) for m_eff = m/2 and m.
    pair_tangential, wall_tangential : float
        DEM tangential viscosities below the Coulomb cap, 2 sqrt(m_eff k) (N s/m).
    critical_dt : float
        DEM critical substep dt_crit = pi sqrt(m / k) (s), the contact duration of a particle
        on a wall without damping; a longer substep steps over whole contacts.
    skin : float
        Verlet-list skin (m).
    emitter_slots : int
        Directions the emitter cycles through, spaced at least one diameter apart.
    potential_offset : float
        max over the reachable box of g . x (m^2/s^2): the potential m (offset - g . x) >= 0.
    seed : int
    """

    n_particles: int
    radius: float
    mass: float
    contact_model: str
    integrator: str
    substeps: int
    iterations: int
    restitution: float
    friction: float
    static_friction: float
    gravity: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    capsules: np.ndarray
    emitter_center: np.ndarray
    emitter_radius: float
    emitter_speed: float
    stiffness: float
    pair_damping: float
    wall_damping: float
    pair_tangential: float
    wall_tangential: float
    critical_dt: float
    skin: float
    emitter_slots: int
    potential_offset: float
    seed: int


@dataclass
class GranularState:
    """The arrays a step changes (all saved by checkpoints).

    Attributes
    ----------
    positions, velocities : (N, 3) float64
        m and m/s; rows >= ``active[0]`` are parked slots not emitted yet.
    active : (1,) int64
        Particles emitted so far.
    emitter_rate : (1,) float64
        Particles per second (settable between steps, e.g. by the viewer).
    emitter_debt : (1,) float64
        Particles owed by the emitter (the fraction not emitted yet, or a blocked burst).
    energy_budget : (1,) float64
        Kinetic + gravitational energy the particles entered with (J), for the divergence bound.
    reference_positions : (N, 3) float64
        Positions at the last neighbour-list rebuild (m).
    neighbours_valid : (1,) int64
        1 while the list built at ``reference_positions`` is usable.
    work : (K, N, 3) float64 and integrator_steps (1,) int64
        The DEM integrator's history (K = 0 for PBD).
    asleep : (N,) int64
        1 for a sleeping particle ("pbd"): it does not move until woken.
    slow_seconds : (N,) float64
        How long each awake particle has been still (s, ``_fall_asleep``).
    rest_positions : (N, 3) float64
        Where each particle's stillness began (m).
    anchor_partners : (N, ANCHORS) int64
        The particles j that particle i sticks to ("pbd"; -1: a free anchor).
    anchors : (N, ANCHORS, 3) float64
        x_i - x_j where each of those contacts began sticking (m): static friction holds the
        pair's relative tangential position there (``_update_anchors``).
    ids : (N,) int64
        The particle each slot holds: its number in emission order (or in ``place``'s rows).
        Every array here is in slot order, and the slots are renumbered in space order every
        RENUMBER_STEPS steps ("pbd", ``_renumber``).
    steps_since_renumbering : (1,) int64
    """

    positions: np.ndarray
    velocities: np.ndarray
    active: np.ndarray
    emitter_rate: np.ndarray
    emitter_debt: np.ndarray
    energy_budget: np.ndarray
    reference_positions: np.ndarray
    neighbours_valid: np.ndarray
    work: np.ndarray
    integrator_steps: np.ndarray
    asleep: np.ndarray
    slow_seconds: np.ndarray
    rest_positions: np.ndarray
    anchor_partners: np.ndarray
    anchors: np.ndarray
    ids: np.ndarray
    steps_since_renumbering: np.ndarray


class Workspace:
    """Scratch buffers of the step (not state: a step overwrites them before reading).

    Attributes
    ----------
    grid : UniformGrid
        Dense grid of cell ``(2 + SKIN) r`` over the box plus two cells on every side.
    neighbours : (N, K) int64, neighbour_counts : (N,) int64
        Verlet list: the candidates of particle i are ``neighbours[i, :neighbour_counts[i]]``.
    pair_lambda : (N, K) float64
        Normal correction of each candidate contact in the current substep (m).
    anchor_slots : (N, K) int64
        The anchor (column of ``state.anchors``) of each candidate touching at the predicted
        positions in the current substep, -1 for none, UNHELD for every candidate of a particle
        without particle friction (``_update_anchors``).
    obstacles : tuple
        ``obstacle_args(model)``, built once rather than every step.
    obstacle_lambda : (N, 4) float64
        The same for the container, the two cylinders and the emitter.
    previous, pre_velocities : (N, 3) float64
        x and v at the start of the substep (after gravity).
    contact_points : (N, CONTACT_POINTS, 2) float64
        The horizontal parts of the directions from each particle to its contact points in the
        current substep (``_update_anchors``).
    positions_next, velocities_next : (N, 3) float64
        The other buffers of the Jacobi passes.
    mobility : (N,) float64
        Relative inverse mass of each particle in the current substep (``_count_contacts``).
    depths : (N,) float64
        Deepest particle overlap of each awake particle at the end of the substeps (m, ``_stabilize``).
    members : (N,) int64
        The particles taking part in the post-stabilisation.
    awake : (N,) int64, awake_count : (1,) int64
        The awake particles (ids ``awake[:awake_count[0]]``), which the "pbd" kernels loop over.
    listed : (N,) int64, epoch : (1,) int64
        ``listed[i] == epoch[0]`` when row i of the list is of the latest build: a rebuild scans
        the awake particles only, a particle's row is scanned when it wakes.
    fits : (1,) int64
        0 when a woken particle has more candidates than ``neighbours`` has columns.
    movers : (N,) int64, touched : (N,) int64
        A refresh's particles past skin/2, and the marks of the rows it must scan again.
    built : bool
        The list matches ``state.reference_positions``.
    coefficients : (5,) float64
        The "dem" integrator's step coefficients of the substep (``fill_coefficients``).
    bounds : (threads + 1,) int64
        The parts of ``awake`` the threads of a pass take (``_balance``).
    """

    #: Initial candidates per particle; a dense pile has about 15 within (2 + SKIN) r.
    CAPACITY = 24

    def __init__(self, model: GranularModel) -> None:
        n = model.n_particles
        cell = (2.0 * model.radius + model.skin) * (1.0 + CELL_MARGIN)
        # Two spare cells around the box: the parked slots all clamp into the corner cell, which
        # no neighbour loop of a particle in the box (or slightly out of it) ever visits.
        dims = np.ceil((model.box_max - model.box_min) / cell).astype(np.int64) + 4
        self.grid = UniformGrid(cell, origin=model.box_min - 2.0 * cell, dims=dims)
        self.neighbour_counts = np.zeros(n, dtype=np.int64)
        self.resize(self.CAPACITY)
        self.obstacles = obstacle_args(model)
        #: Squared list cutoff (2 r + skin)^2 (m^2) and squared wake speed (m^2/s^2), from the model.
        self.cutoff2 = (2.0 * model.radius + model.skin) ** 2
        self.wake_speed2 = (SLEEP_SPEED * model.radius) ** 2
        self.obstacle_lambda = np.zeros((n, N_OBSTACLES), dtype=np.float64)
        self.previous = np.zeros((n, 3), dtype=np.float64)
        self.pre_velocities = np.zeros((n, 3), dtype=np.float64)
        self.contact_points = np.zeros((n, CONTACT_POINTS, 2), dtype=np.float64)
        self.positions_next = np.zeros((n, 3), dtype=np.float64)
        self.velocities_next = np.zeros((n, 3), dtype=np.float64)
        self.mobility = np.zeros(n, dtype=np.float64)
        self.members = np.zeros(n, dtype=np.int64)
        self.depths = np.zeros(n, dtype=np.float64)
        self.awake = np.zeros(n, dtype=np.int64)
        self.awake_count = np.zeros(1, dtype=np.int64)
        self.listed = np.zeros(n, dtype=np.int64)
        self.epoch = np.zeros(1, dtype=np.int64)
        self.fits = np.ones(1, dtype=np.int64)
        self.movers = np.zeros(n, dtype=np.int64)
        self.touched = np.zeros(n, dtype=np.int64)
        self.built = False
        self.coefficients = np.zeros(5, dtype=np.float64)
        self.bounds = np.zeros(numba.config.NUMBA_NUM_THREADS + 1, dtype=np.int64)

    def resize(self, capacity: int) -> None:
        """Make room for ``capacity`` candidates per particle (the list must be rebuilt)."""
        n = self.neighbour_counts.shape[0]
        self.neighbours = np.zeros((n, capacity), dtype=np.int64)
        self.pair_lambda = np.zeros((n, capacity), dtype=np.float64)
        self.anchor_slots = np.full((n, capacity), -1, dtype=np.int64)


# ----------------------------------------------------------------------------------------------
# Counter-based random numbers (splitmix64): the emitter's jitter is a pure function of
# (seed, particle index, stream), so no generator state exists to save.
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _uniform(seed, counter, stream):
    """A uniform double in [0, 1) from splitmix64 of (seed, counter, stream)."""
    z = (np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15)) ^ (np.uint64(counter) * np.uint64(4) + np.uint64(stream))
    z = z + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True)
def _emitter_direction(index, slots, seed):
    """Outward unit normal of emission ``index``: Fibonacci slot ``index % slots`` on the lower
    half of the emitter, jittered by up to a fifth of the slot spacing (counter-based)."""
    slot = index % slots
    height = -(slot + 0.5) / slots  # uniform in -y: equal areas of the hemisphere
    spacing = math.sqrt(2.0 * math.pi / slots)  # angular slot spacing on a unit hemisphere
    height = min(max(height + 0.2 * spacing * (_uniform(seed, index, _STREAM_POLAR) - 0.5), -1.0), -0.05)
    azimuth = slot * _GOLDEN_ANGLE + 0.2 * spacing * (_uniform(seed, index, _STREAM_AZIMUTH) - 0.5)
    ring = math.sqrt(1.0 - height * height)
    return ring * math.cos(azimuth), height, ring * math.sin(azimuth)


@numba.njit(cache=True)
def _emit(positions, velocities, reference, active, debt, rate, dt, radius, mass, center, emitter_radius,
          speed, slots, seed, gravity, potential_offset, budget):
    """Emit ``rate * dt`` particles (plus any debt) at the emitter; return how many.

    A new particle waits while one of the last ``slots`` emitted particles is closer than
    (2 + GAP) r to its spawn point, so the emitter never creates overlaps.  Its rebuild
    position (``reference``) is its spawn point, not the parking place: a list built at the
    parking place would list every parked particle (and widened the rows to N - 1); its first
    refresh gives it its row (``_mark_movers``).
    """
    n = positions.shape[0]
    debt[0] = min(debt[0] + rate * dt, float(slots))  # a blocked emitter does not store a burst
    shell = emitter_radius + radius * (1.0 + GAP)
    clearance2 = (radius * (2.0 + GAP)) ** 2
    emitted = 0
    while debt[0] >= 1.0 and active[0] < n:
        q = active[0]
        dx, dy, dz = _emitter_direction(q, slots, seed)
        px, py, pz = center[0] + shell * dx, center[1] + shell * dy, center[2] + shell * dz
        for p in range(max(q - slots, 0), q):
            ex, ey, ez = positions[p, 0] - px, positions[p, 1] - py, positions[p, 2] - pz
            if ex * ex + ey * ey + ez * ez < clearance2:
                return emitted
        positions[q, 0], positions[q, 1], positions[q, 2] = px, py, pz
        reference[q, 0], reference[q, 1], reference[q, 2] = px, py, pz
        velocities[q, 0], velocities[q, 1], velocities[q, 2] = speed * dx, speed * dy, speed * dz
        budget[0] += mass * (0.5 * speed * speed + potential_offset
                             - (gravity[0] * px + gravity[1] * py + gravity[2] * pz))
        active[0] = q + 1
        debt[0] -= 1.0
        emitted += 1
    return emitted


# ----------------------------------------------------------------------------------------------
# Neighbour list (Verlet list over the dense grid of physim.grid)
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _scan_row(i, x, y, z, cutoff2, origin, inv_cell, dims, cell_start, sorted_ids, sorted_positions, neighbours,
              counts):
    """Write the candidates j != i closer than sqrt(cutoff2) to (x, y, z) into row i of
    ``neighbours`` (in grid order, at most K) and their number into ``counts[i]`` (which may
    exceed K)."""
    capacity = neighbours.shape[1]
    cx, cy, cz = dense_cell(x, y, z, origin, inv_cell, dims)
    found = 0
    for row in range(DENSE_NEIGHBOUR_ROWS):
        first, last = dense_neighbour_range(cx, cy, cz, row, dims, cell_start)
        for slot in range(first, last):
            dx = sorted_positions[slot, 0] - x
            dy = sorted_positions[slot, 1] - y
            dz = sorted_positions[slot, 2] - z
            if dx * dx + dy * dy + dz * dz < cutoff2 and sorted_ids[slot] != i:
                if found < capacity:
                    neighbours[i, found] = sorted_ids[slot]
                found += 1
    counts[i] = found


@numba.njit(parallel=True, cache=True)
def _scan_neighbours(n, cutoff2, origin, inv_cell, dims, cell_start, sorted_ids, sorted_positions, neighbours,
                     counts, asleep, listed, epoch):
    """Scan the rows of the awake particles i < n (``_scan_row``) and mark them ``listed``.

    The loop runs over the particles in cell order and reads the grid's cell-sorted copy of
    the positions, so the candidates of consecutive particles lie in the same cache lines.
    """
    for slot_i in prange(sorted_ids.shape[0]):
        i = sorted_ids[slot_i]
        if i >= n or asleep[i]:
            continue
        _scan_row(i, sorted_positions[slot_i, 0], sorted_positions[slot_i, 1], sorted_positions[slot_i, 2],
                  cutoff2, origin, inv_cell, dims, cell_start, sorted_ids, sorted_positions, neighbours, counts)
        listed[i] = epoch


@numba.njit(cache=True, inline="always")
def _skin_travel(i, x, v, reference, h):
    """How far (m) particle i may be from its rebuild position during a substep of ``h`` s: the
    farther end of its path x .. x + h v (a segment lies in any ball holding its ends)."""
    dx, dy, dz = x[i, 0] - reference[i, 0], x[i, 1] - reference[i, 1], x[i, 2] - reference[i, 2]
    ex, ey, ez = dx + h * v[i, 0], dy + h * v[i, 1], dz + h * v[i, 2]
    return math.sqrt(max(dx * dx + dy * dy + dz * dz, ex * ex + ey * ey + ez * ez))


@numba.njit(cache=True)
def _needs_rebuild(x, v, reference, awake, count, h, half_skin):
    """True if an awake particle may move more than ``half_skin`` from its rebuild position this
    substep (sleeping ones do not move).  The newest first: in a pour they are the falling stream."""
    for k in range(count - 1, -1, -1):
        if _skin_travel(awake[k], x, v, reference, h) > half_skin:
            return True
    return False


@numba.njit(cache=True, inline="always")
def _touch_row(i, neighbours, counts, touched):
    """Mark 1 in ``touched`` the untouched particles that row i lists."""
    for slot in range(min(counts[i], neighbours.shape[1])):
        j = neighbours[i, slot]
        if touched[j] == 0:
            touched[j] = 1


@numba.njit(cache=True)
def _refresh_rows(reference, n, asleep, movers, moved, touched, listed, epoch, cutoff2, origin, inv_cell, dims,
                  cell_start, sorted_ids, sorted_positions, neighbours, counts):
    """Second half of a refresh (the grid holds the new rebuild positions): scan the movers'
    rows and every awake row a mover left or entered; carry the other rows over.

    ``movers[:moved]`` (returned by ``_mark_movers``) are the particles whose rebuild position
    changed; ``touched`` marks the rows that listed a mover before.  Every row is a function of
    the rebuild positions alone (the pairs closer than the cutoff there, in grid order), so a
    row no mover left or entered is the row a full scan would give: the result is bitwise that
    of a full rebuild.  Sleepers' touched rows become stale (scanned when they wake).  Returns
    the most candidates a scanned row has (more than the columns: the rows must widen).
    """
    most = 0
    for k in range(moved):
        m = movers[k]
        _scan_row(m, reference[m, 0], reference[m, 1], reference[m, 2], cutoff2, origin, inv_cell, dims,
                  cell_start, sorted_ids, sorted_positions, neighbours, counts)
        listed[m] = epoch
        most = max(most, counts[m])
        _touch_row(m, neighbours, counts, touched)
    for i in range(n):
        if touched[i] == 1 and not asleep[i]:
            _scan_row(i, reference[i, 0], reference[i, 1], reference[i, 2], cutoff2, origin, inv_cell, dims,
                      cell_start, sorted_ids, sorted_positions, neighbours, counts)
            listed[i] = epoch
            most = max(most, counts[i])
        elif touched[i] == 0 and listed[i] == epoch - 1:
            listed[i] = epoch
        touched[i] = 0
    return most


@numba.njit(cache=True)
def _mark_movers(x, v, reference, awake, count, h, half_skin, movers, touched, neighbours, counts, listed, epoch):
    """First half of a refresh: every awake particle that may move past skin/2 this substep
    (``_needs_rebuild``'s test), or has no row of the current list (one just emitted), becomes a
    mover: its rebuild position becomes the middle of its path x .. x + h v, ``touched`` marks it
    2 and the rows its old (valid) row lists 1.  Returns the movers.

    The middle, not x: the path then stays within h |v| / 2 of it, inside skin/2 up to
    skin / h (9 m/s at the defaults; the fall from the emitter reaches 8.4 m/s), where from x
    a particle faster than skin / 2h (6 m/s) would leave the skin within its first substep
    and could pass a partner the list does not hold."""
    moved = 0
    for k in range(count):
        i = awake[k]
        listed_now = listed[i] == epoch
        if listed_now and _skin_travel(i, x, v, reference, h) <= half_skin:
            continue
        movers[moved] = i
        moved += 1
        touched[i] = 2
        if listed_now:
            _touch_row(i, neighbours, counts, touched)
        for axis in range(3):
            reference[i, axis] = x[i, axis] + 0.5 * h * v[i, axis]
    return moved


@numba.njit(cache=True)
def _refresh(x, v, reference, awake, count, n, asleep, h, half_skin, movers, touched, neighbours, counts, listed,
             epoch, cutoff2, origin, inv_cell, dims, limit, cell_of, cell_start, sorted_ids, sorted_positions,
             slot_of):
    """Give the particles that may pass skin/2 in the coming substep of ``h`` s new rebuild
    positions (``_mark_movers``), move them in the grid (``physim.grid.move_dense``) and scan
    again only the rows that change (``_refresh_rows``; every awake row when more than one
    particle in FULL_SCAN_MOVERS moves, in parallel): in a pour the falling stream moves past
    skin/2 in every substep, the pile does not.  Returns 1 when the list is valid, WIDER_ROWS
    when a scanned row has more candidates than ``neighbours`` has columns (widen, rescan every
    awake row), UNUSABLE for a rebuild position the grid cannot hold (the grid must be built).
    """
    moved = _mark_movers(x, v, reference, awake, count, h, half_skin, movers, touched, neighbours, counts, listed,
                         epoch[0])
    if move_dense(reference, movers[:moved], origin, inv_cell, dims, limit, cell_of, cell_start, sorted_ids,
                  sorted_positions, slot_of):
        return UNUSABLE
    epoch[0] += 1
    if moved * FULL_SCAN_MOVERS > count:  # a collapsing pile: the parallel scan of every row is cheaper
        touched[:n] = 0
        _scan_neighbours(n, cutoff2, origin, inv_cell, dims, cell_start, sorted_ids, sorted_positions, neighbours,
                         counts, asleep, listed, epoch[0])
        most = counts[:n].max() if n else 0
    else:
        most = _refresh_rows(reference, n, asleep, movers, moved, touched, listed, epoch[0], cutoff2, origin,
                             inv_cell, dims, cell_start, sorted_ids, sorted_positions, neighbours, counts)
    return WIDER_ROWS if most > neighbours.shape[1] else 1


class _Escaped(Exception):
    """A rebuild position the neighbour grid cannot hold (``Granular`` raises SimulationDiverged)."""


def _mend_list(state: GranularState, workspace: Workspace, status: int) -> None:
    """Act on a refresh that did not give a valid list (``_refresh``'s status).

    WIDER_ROWS: rescan every awake row, widening the rows.  UNUSABLE: raise ``_Escaped``
    naming the particle whose rebuild position the grid cannot hold.  The positions a refresh
    gives are x + h v / 2 of particles inside the box, so only a diverging step produces one
    (more than ~1e12 cells from the grid's origin); the grid must then be built again.
    """
    if status == WIDER_ROWS:
        _scan_awake_rows(state, workspace, workspace.grid)  # rare growth: rescan every awake row, wider
        return
    workspace.built = False
    try:
        workspace.grid.build(state.reference_positions)  # names the position in its ConfigError
    except ConfigError as error:
        raise _Escaped(str(error)) from None
    raise _Escaped("a rebuild position the grid could not place")  # build and update test alike


def _refresh_neighbours(model: GranularModel, state: GranularState, workspace: Workspace, h: float) -> None:
    """``_refresh`` from Python (after an emission, and for "dem" between its substeps)."""
    w = workspace
    status = _refresh(state.positions, state.velocities, state.reference_positions, w.awake, int(w.awake_count[0]),
                      int(state.active[0]), state.asleep, h, 0.5 * model.skin, w.movers, w.touched, w.neighbours,
                      w.neighbour_counts, w.listed, w.epoch, w.cutoff2, *w.grid.update_arrays)
    if status != 1:
        _mend_list(state, w, status)
    state.neighbours_valid[0] = 1


def _scan_awake_rows(state: GranularState, workspace: Workspace, grid) -> None:
    """Scan every awake particle's row on ``grid``, built at the rebuild positions, under a new
    epoch (every other row goes stale), widening the rows if a denser pile needs it."""
    n = int(state.active[0])
    workspace.epoch[0] += 1
    scan = (n, workspace.cutoff2, *grid.arrays, grid.sorted_positions)
    _scan_neighbours(*scan, workspace.neighbours, workspace.neighbour_counts, state.asleep, workspace.listed,
                     workspace.epoch[0])
    most = int(workspace.neighbour_counts[:n].max()) if n else 0
    if most > workspace.neighbours.shape[1]:  # rare growth: a denser pile than ever before
        workspace.resize(most)
        _scan_neighbours(*scan, workspace.neighbours, workspace.neighbour_counts, state.asleep,
                         workspace.listed, workspace.epoch[0])


def _rebuild_neighbours(state: GranularState, workspace: Workspace) -> None:
    """Scan every awake particle's row at the rebuild positions (widening the rows if needed)."""
    _scan_awake_rows(state, workspace, workspace.grid.build(state.reference_positions))
    state.neighbours_valid[0] = 1
    workspace.fits[0] = 1
    workspace.built = True


# ----------------------------------------------------------------------------------------------
# Obstacles: the container, the two cylinders, the emitter (narrow phase from physim.collide)
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _near_obstacle(k, x, y, z, radius, box_min, box_max, capsules, emitter_center, emitter_radius):
    """Cheap reject: False when the particle certainly does not touch obstacle ``k``."""
    if k == _CONTAINER:  # | and & instead of or / and: one unpredictable branch, not six
        return ((x - radius <= box_min[0]) | (x + radius >= box_max[0]) | (y - radius <= box_min[1])
                | (y + radius >= box_max[1]) | (z - radius <= box_min[2]) | (z + radius >= box_max[2]))
    if k == _EMITTER:
        dx, dy, dz = x - emitter_center[0], y - emitter_center[1], z - emitter_center[2]
        reach = emitter_radius + radius
        return dx * dx + dy * dy + dz * dz < reach * reach
    c = 7 * (k - 1)  # the capsule's row (ax, ay, az, bx, by, bz, radius) in the flat tuple
    reach = capsules[c + 6] + radius  # the capsule's bounding box grown by the particle radius
    return ((min(capsules[c], capsules[c + 3]) - reach < x) & (x < max(capsules[c], capsules[c + 3]) + reach)
            & (min(capsules[c + 1], capsules[c + 4]) - reach < y) & (y < max(capsules[c + 1], capsules[c + 4]) + reach)
            & (min(capsules[c + 2], capsules[c + 5]) - reach < z) & (z < max(capsules[c + 2], capsules[c + 5]) + reach))


@numba.njit(cache=True, inline="always")
def _obstacle_contact(k, x, y, z, radius, box_min, box_max, capsules, emitter_center, emitter_radius):
    """Contact (hit, normal, depth) of a particle with obstacle ``k`` (container, cylinders, emitter).

    ``box_min``, ``box_max``, ``emitter_center`` are 3-tuples: no array views in parallel loops.
    """
    center = (x, y, z)
    if k == _CONTAINER:
        hit, normal, depth, _ = contact_sphere_in_aabb(center, radius, box_min, box_max)
    elif k == _EMITTER:
        hit, normal, depth, _ = contact_sphere_sphere(center, radius, emitter_center, emitter_radius)
    else:
        c = 7 * (k - 1)
        hit, normal, depth, _ = contact_sphere_capsule(
            center, radius, (capsules[c], capsules[c + 1], capsules[c + 2]),
            (capsules[c + 3], capsules[c + 4], capsules[c + 5]), capsules[c + 6])
    return hit, normal, depth


@numba.njit(parallel=True, cache=True)
def _obstacle_depths(x, n, radius, box_min, box_max, capsules, emitter_center, emitter_radius, out):
    """Penetration depth (m, 0 when apart) of every particle into each obstacle: out (n, 4)."""
    for i in prange(n):
        for k in range(N_OBSTACLES):
            hit, _, depth = _obstacle_contact(k, x[i, 0], x[i, 1], x[i, 2], radius, box_min, box_max,
                                              capsules, emitter_center, emitter_radius)
            out[i, k] = depth if hit else 0.0


# ----------------------------------------------------------------------------------------------
# PBD kernels (Mueller et al. 2020 "Detailed rigid body simulation with XPBD": substeps, one
# contact projection with static friction, then a velocity pass for dynamic friction and
# restitution; Jacobi averaging and mass scaling after Macklin et al. 2014 "Unified particle
# physics").  Every kernel reads one buffer and writes another (or only its own rows), so each
# particle's arithmetic is the same for any thread count and any split of the loop.
# ----------------------------------------------------------------------------------------------

#: The work of a particle in a pass besides its candidates, in candidates (``_balance``).
PARTICLE_WORK = 2


@numba.njit(cache=True)
def _balance(awake, count, neighbour_counts, bounds, parts):
    """Split ``awake[:count]`` into ``parts`` (the threads) of about equal work; returns the
    part bounds ``bounds[:parts + 1]`` (part p is ``awake[bounds[p]:bounds[p + 1]]``).

    A pass over a particle costs about its candidates plus PARTICLE_WORK, and it varies: the
    awake list ascends by id, and the older half of it (in the pile) has ~1.7x the candidates
    and ~2x the contacts of the newer half (landing and falling), so prange's equal split kept
    one thread busy ~64% of each pass.  Only the split changes: every particle's arithmetic,
    and so every bit, is the same for any thread count.
    """
    total = 0
    for k in range(count):
        total += neighbour_counts[awake[k]] + PARTICLE_WORK
    bounds[0] = 0
    part = 1
    done = 0
    for k in range(count):
        done += neighbour_counts[awake[k]] + PARTICLE_WORK
        while part < parts and done * parts >= part * total:
            bounds[part] = k + 1
            part += 1
    for rest in range(part, parts + 1):
        bounds[rest] = count
    return bounds[:parts + 1]


@numba.njit(parallel=True, cache=True)
def _predict(x, velocity_source, previous, pre_velocities, awake, bounds, gravity, h):
    """The symplectic Euler prediction of the awake particles: the velocity v = v_source + h g
    into ``pre_velocities``, x into ``previous``, x += h v.  (The last Jacobi pass writes the
    velocities, the first one starts the lambdas.)"""
    for part in prange(bounds.shape[0] - 1):  # one balanced part per thread (_balance)
        for k in range(bounds[part], bounds[part + 1]):
            i = awake[k]
            for axis in range(3):
                velocity = velocity_source[i, axis] + h * gravity[axis]
                pre_velocities[i, axis] = velocity
                previous[i, axis] = x[i, axis]
                x[i, axis] += h * velocity


@numba.njit(cache=True)
def _horizontal_basis(up):
    """Two orthonormal vectors perpendicular to the unit vector ``up``, the axes a contact
    point's direction is seen from above in (zeros for a zero ``up``, no gravity: every contact
    point then counts as straight below, as friction held every particle on two contacts)."""
    if up[0] == 0.0 and up[1] == 0.0 and up[2] == 0.0:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    # cross up with the coordinate axis least aligned with it
    if abs(up[0]) <= abs(up[1]) and abs(up[0]) <= abs(up[2]):
        fx, fy, fz = 0.0, up[2], -up[1]
    elif abs(up[1]) <= abs(up[2]):
        fx, fy, fz = -up[2], 0.0, up[0]
    else:
        fx, fy, fz = up[1], -up[0], 0.0
    length = math.sqrt(fx * fx + fy * fy + fz * fz)
    fx, fy, fz = fx / length, fy / length, fz / length
    return (fx, fy, fz), (up[1] * fz - up[2] * fy, up[2] * fx - up[0] * fz, up[0] * fy - up[1] * fx)


@numba.njit(cache=True, inline="always")
def _surrounded(i, points, count, turn_cos, turn_sin):
    """Whether the directions ``points[i, :count]`` (seen from above: the horizontal parts of
    the directions from particle i's centre to its contact points, (N, CONTACT_POINTS, 2))
    leave no gap wider than 180 + HOLD_SLACK degrees around it.  More than CONTACT_POINTS: True.

    Not surrounded means every point lies within 180 - HOLD_SLACK degrees counterclockwise of
    the most clockwise one, a: p_a x p_k >= 0 and p_k x q_a > 0, where q_a is p_a turned by
    180 - HOLD_SLACK degrees (``turn_cos``, ``turn_sin``).  Points within a half-plane are
    ordered clockwise, so one pass that keeps the more clockwise point finds a; for points
    all around, the a it ends with fails the test as any would.
    """
    if count > points.shape[1]:
        return True
    ax, ay = points[i, 0, 0], points[i, 0, 1]
    for k in range(1, count):
        kx, ky = points[i, k, 0], points[i, k, 1]
        if ax * ky - ay * kx < 0.0:  # k is clockwise of a
            ax, ay = kx, ky
    qx, qy = turn_cos * ax - turn_sin * ay, turn_sin * ax + turn_cos * ay
    for k in range(count):
        kx, ky = points[i, k, 0], points[i, k, 1]
        if ax * ky - ay * kx < 0.0 or kx * qy - ky * qx <= 0.0:  # (a itself passes)
            return True
    return False


@numba.njit(cache=True, inline="always")
def _update_anchors(i, x, previous, neighbours, neighbour_counts, anchor_partners, anchors, anchor_slots,
                    supports, below, points, up, flat_x, flat_y, turn_cos, turn_sin, diameter2):
    """Particle i's static-friction anchors at the predicted positions; returns its particle
    contacts (``supports``: its obstacle contacts, whose contact points ``points[i, :supports]``
    holds, ``below``: one of them is straight below; the particle contacts' points are added).

    A particle on fewer than HOLDING_SUPPORTS supports (obstacles, and particles not above
    it: every particle without gravity), or whose contacts do not hold it in (``_surrounded``),
    keeps no anchors and its candidates are marked UNHELD (frictionless).  Otherwise an anchor
    whose partner no longer touches i is freed,
    and a touching candidate without one takes a free anchor at x_i - x_j of the start of the
    substep (so in its first substep it acts as the substep's relative displacement, as in
    Mueller et al. 2020).  ``anchor_slots[i]`` gets each candidate's anchor (-1: not touching,
    or no anchor free).  Writes row i only.
    """
    contacts = 0
    obstacles = supports
    for slot in range(neighbour_counts[i]):
        j = neighbours[i, slot]
        rx, ry, rz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
        distance2 = rx * rx + ry * ry + rz * rz
        if distance2 < diameter2:
            if contacts + obstacles < points.shape[1]:
                first = -(rx * flat_x[0] + ry * flat_x[1] + rz * flat_x[2])
                second = -(rx * flat_y[0] + ry * flat_y[1] + rz * flat_y[2])
                points[i, contacts + obstacles, 0], points[i, contacts + obstacles, 1] = first, second
                below |= first * first + second * second <= STRAIGHT_BELOW * distance2
            contacts += 1
            supports += rx * up[0] + ry * up[1] + rz * up[2] >= 0.0  # j not above i
    held_in = below or _surrounded(i, points, contacts + obstacles, turn_cos, turn_sin)
    if supports < HOLDING_SUPPORTS or not held_in:
        for a in range(ANCHORS):
            anchor_partners[i, a] = -1
        for slot in range(neighbour_counts[i]):
            anchor_slots[i, slot] = UNHELD
        return contacts
    for a in range(ANCHORS):
        j = anchor_partners[i, a]
        if j >= 0:
            rx, ry, rz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
            if rx * rx + ry * ry + rz * rz >= diameter2:
                anchor_partners[i, a] = -1
    for slot in range(neighbour_counts[i]):
        j = neighbours[i, slot]
        rx, ry, rz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
        found = -1
        if rx * rx + ry * ry + rz * rz < diameter2:
            free = -1
            for a in range(ANCHORS):
                if anchor_partners[i, a] == j:
                    found = a
                    break
                if free < 0 and anchor_partners[i, a] < 0:
                    free = a
            if found < 0 and free >= 0:
                found = free
                anchor_partners[i, free] = j
                for axis in range(3):
                    anchors[i, free, axis] = previous[i, axis] - previous[j, axis]
        anchor_slots[i, slot] = found
    return contacts


@numba.njit(parallel=True, cache=True)
def _count_contacts(x, previous, awake, bounds, neighbours, neighbour_counts, anchor_partners, anchors,
                    anchor_slots, contact_points, mobility, up, flat_x, flat_y, height_scale, radius, box_min,
                    box_max, capsules, emitter_center, emitter_radius):
    """The mobility (relative inverse mass) of every particle at the predicted positions:
    exp(height_scale * height) / (max(c, 1) + OBSTACLE_WEIGHT s) for c particle and s obstacle
    contacts, the height (m) along ``up`` (the unit vector against gravity); and the
    static-friction anchors of its particle contacts (``_update_anchors``; ``flat_x``,
    ``flat_y``: ``_horizontal_basis(up)``).

    Mass scaling for stacking (after Macklin et al. 2014, section 5.2): in a pair correction a
    particle held by many others or pressed against an obstacle acts heavier and moves less
    than a free one hitting it, like shock propagation, so one pass removes most of an impact's
    overlap.  The height factor (HEIGHT_RATIO per diameter) makes the lower particle of a pair
    heavier: the correction goes mostly to the upper one, so the weight of the layers above
    does not press the lower ones down and the resting compression does not grow with the
    depth in the pile.  The exponent is capped at 700 (no overflow; only the ratio of two
    touching particles' mobilities matters).  Sleeping particles keep mobility 0 (immovable,
    ``_fall_asleep``).
    """
    diameter2 = 4.0 * radius * radius
    turn_cos, turn_sin = -math.cos(math.radians(HOLD_SLACK)), math.sin(math.radians(HOLD_SLACK))
    for part in prange(bounds.shape[0] - 1):  # one balanced part per thread (_balance)
        for k in range(bounds[part], bounds[part + 1]):
            i = awake[k]
            supports = np.int64(0)  # not a literal 0: one compilation of _update_anchors, not two
            below = np.bool_(False)  # a contact point straight below the centre
            for o in range(N_OBSTACLES):
                if _near_obstacle(o, x[i, 0], x[i, 1], x[i, 2], radius, box_min, box_max, capsules,
                                  emitter_center, emitter_radius):
                    hit, normal, _ = _obstacle_contact(o, x[i, 0], x[i, 1], x[i, 2], radius, box_min, box_max,
                                                       capsules, emitter_center, emitter_radius)
                    if hit:  # its contact point is r along -normal (N_OBSTACLES < CONTACT_POINTS)
                        first = -(normal[0] * flat_x[0] + normal[1] * flat_x[1] + normal[2] * flat_x[2])
                        second = -(normal[0] * flat_y[0] + normal[1] * flat_y[1] + normal[2] * flat_y[2])
                        contact_points[i, supports, 0], contact_points[i, supports, 1] = first, second
                        below |= first * first + second * second <= STRAIGHT_BELOW
                        supports += 1
            contacts = _update_anchors(i, x, previous, neighbours, neighbour_counts, anchor_partners, anchors,
                                       anchor_slots, supports, below, contact_points, up, flat_x, flat_y, turn_cos,
                                       turn_sin, diameter2)
            lift = min(height_scale * (x[i, 0] * up[0] + x[i, 1] * up[1] + x[i, 2] * up[2]), 700.0)
            mobility[i] = math.exp(lift) / (max(contacts, 1) + OBSTACLE_WEIGHT * supports)


@numba.njit(cache=True, inline="always")
def _pair_contact(x, xi, j, radius, diameter2):
    """Contact (hit, normal, depth) of the particle at ``xi`` with particle j (equal radii).

    The normal is (x_i - x_j) / |x_i - x_j| (+y for coincident centres, as
    physim.collide.contact_sphere_sphere), computed so that the pair (j, i) gets exactly the
    negated normal and the same depth: the DEM forces are bitwise antisymmetric.  It is written
    out instead of calling contact_sphere_sphere because this is the innermost loop of every
    pass: the squared distance rejects apart candidates before any square root, and the general
    function's rescaling against under- and overflow is not needed for distances below 2 r.
    """
    rx, ry, rz = xi[0] - x[j, 0], xi[1] - x[j, 1], xi[2] - x[j, 2]
    distance2 = rx * rx + ry * ry + rz * rz
    if distance2 >= diameter2:
        return False, (0.0, 0.0, 0.0), 0.0
    if distance2 == 0.0:
        return True, (0.0, 1.0, 0.0), 2.0 * radius
    distance = math.sqrt(distance2)
    inverse = 1.0 / distance
    return True, (rx * inverse, ry * inverse, rz * inverse), 2.0 * radius - distance


@numba.njit(parallel=True, cache=True)
def _project(x, x_next, previous, v, awake, bounds, neighbours, neighbour_counts, pair_lambda, obstacle_lambda,
             anchors, anchor_slots, mobility, radius, static_friction, box_min, box_max, capsules,
             emitter_center, emitter_radius, inv_h, first_pass, update_velocities):
    """One Jacobi pass from ``x`` into ``x_next``: each particle gathers its share of every
    overlap plus static friction, then is projected out of every obstacle exactly, with static
    friction too.

    Static friction between particles holds the pair's relative tangential position at its
    anchor (x_i - x_j where it began sticking) while the tangential offset from it is below
    mu_s * lambda; beyond, the pair slips: the anchor moves to the start of the substep, so the
    offset is the substep's relative displacement (which the next pass may stick again), and
    the velocity pass applies the dynamic friction.  A persistent anchor is what makes the
    friction static: the Jacobi passes leave a small residual offset each substep, which
    restarted from zero every substep accumulates into a creep (a mu = 0.5 block's leaning
    columns collapsed after 1.5 s that way) but measured from the anchor stays a fixed small
    offset, like the resting overlap of the normal direction.  A particle on fewer than
    HOLDING_SUPPORTS supports has no particle friction (``UNHELD``).  Obstacle contacts are
    exact per pass, so they cancel the substep's tangential displacement.  The lambdas sum the
    corrections of the substep's passes: the ``first_pass`` sets them (0 for a candidate not
    touching), the others add to them.  With ``update_velocities`` also v = (x_next - x_previous) / h."""
    diameter2 = 4.0 * radius * radius
    for part in prange(bounds.shape[0] - 1):  # one balanced part per thread (_balance)
        for k in range(bounds[part], bounds[part + 1]):
            i = awake[k]
            xi = (x[i, 0], x[i, 1], x[i, 2])
            mobility_i = mobility[i]
            sx = sy = sz = 0.0
            found = 0
            for slot in range(neighbour_counts[i]):
                j = neighbours[i, slot]
                hit, normal, depth = _pair_contact(x, xi, j, radius, diameter2)
                if not hit:
                    if first_pass:
                        pair_lambda[i, slot] = 0.0
                    continue
                nx, ny, nz = normal
                lam = depth if first_pass else pair_lambda[i, slot] + depth
                pair_lambda[i, slot] = lam
                share = mobility_i / (mobility_i + mobility[j])
                sx += share * depth * nx
                sy += share * depth * ny
                sz += share * depth * nz
                found += 1
                # relative position from the anchor (or the start of the substep), tangential part
                a = anchor_slots[i, slot]
                if a == UNHELD:
                    continue
                if a >= 0:
                    ux = (xi[0] - x[j, 0]) - anchors[i, a, 0]
                    uy = (xi[1] - x[j, 1]) - anchors[i, a, 1]
                    uz = (xi[2] - x[j, 2]) - anchors[i, a, 2]
                else:
                    ux = (xi[0] - previous[i, 0]) - (x[j, 0] - previous[j, 0])
                    uy = (xi[1] - previous[i, 1]) - (x[j, 1] - previous[j, 1])
                    uz = (xi[2] - previous[i, 2]) - (x[j, 2] - previous[j, 2])
                un = ux * nx + uy * ny + uz * nz
                tx, ty, tz = ux - un * nx, uy - un * ny, uz - un * nz
                if tx * tx + ty * ty + tz * tz < (static_friction * lam) ** 2:
                    sx -= share * tx
                    sy -= share * ty
                    sz -= share * tz
                elif a >= 0:  # slipping: restart from the substep's relative displacement
                    for axis in range(3):
                        anchors[i, a, axis] = previous[i, axis] - previous[j, axis]
            scale = min(1.0, RELAXATION / found) if found > 0 else 0.0
            px, py, pz = xi[0] + scale * sx, xi[1] + scale * sy, xi[2] + scale * sz
            if first_pass:
                for o in range(N_OBSTACLES):
                    obstacle_lambda[i, o] = 0.0
            for o in range(N_OBSTACLES):
                if not _near_obstacle(o, px, py, pz, radius, box_min, box_max, capsules, emitter_center,
                                      emitter_radius):
                    continue
                hit, normal, depth = _obstacle_contact(o, px, py, pz, radius, box_min, box_max, capsules,
                                                       emitter_center, emitter_radius)
                if not hit:
                    continue
                nx, ny, nz = normal
                px, py, pz = px + depth * nx, py + depth * ny, pz + depth * nz
                lam = obstacle_lambda[i, o] + depth
                obstacle_lambda[i, o] = lam
                ux, uy, uz = px - previous[i, 0], py - previous[i, 1], pz - previous[i, 2]
                un = ux * nx + uy * ny + uz * nz
                tx, ty, tz = ux - un * nx, uy - un * ny, uz - un * nz
                if tx * tx + ty * ty + tz * tz < (static_friction * lam) ** 2:
                    px, py, pz = px - tx, py - ty, pz - tz
            x_next[i, 0], x_next[i, 1], x_next[i, 2] = px, py, pz
            if update_velocities:
                v[i, 0] = (px - previous[i, 0]) * inv_h
                v[i, 1] = (py - previous[i, 1]) * inv_h
                v[i, 2] = (pz - previous[i, 2]) * inv_h


@numba.njit(cache=True, inline="always")
def _contact_velocity_change(nx, ny, nz, vx, vy, vz, pre_normal, lam, h, restitution, friction, rest_speed,
                             normal_gravity):
    """Velocity change (normal part, friction part) of a contact that was active this substep.

    Friction: remove up to mu_k * lambda / h of the tangential velocity (the Coulomb impulse of
    the normal force lambda / h^2 over h).  Restitution: set the normal velocity to -e times the
    normal velocity at the time of impact, with e = 0 below ``rest_speed`` = 2 |g| h so resting
    contacts do not bounce.  ``normal_gravity`` (m/s^2) is the normal part of the contact's
    relative acceleration in free flight: 0 for a pair (both fall alike), g . n for an
    obstacle, whose impact time within the substep then matters (``_rebound_speed``).
    """
    vn = vx * nx + vy * ny + vz * nz
    tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
    tangential = math.sqrt(tx * tx + ty * ty + tz * tz)
    fx = fy = fz = 0.0
    if tangential > 0.0:
        scale = -min(friction * lam / h, tangential) / tangential
        fx, fy, fz = scale * tx, scale * ty, scale * tz
    target = 0.0
    if -pre_normal > rest_speed:
        target = max(_rebound_speed(pre_normal, lam, h, restitution, normal_gravity), 0.0)
    return (target - vn) * nx, (target - vn) * ny, (target - vn) * nz, fx, fy, fz


@numba.njit(cache=True, inline="always")
def _rebound_speed(pre_normal, lam, h, restitution, normal_gravity):
    """Normal velocity (m/s) after a bounce, timed as the symplectic Euler velocities are.

    The prediction's velocity ``pre_normal`` is the free flight's at the middle of the substep
    (symplectic Euler is the leapfrog scheme with the velocities at half steps), and the
    predicted position is ``lam`` (m) past the surface.  With a normal acceleration a (m/s^2),
    the flight crossed the surface a time s before the end of the substep, where
    a s^2 / 2 + b s = lam with b = -(pre_normal + a h / 2) (the speed at the end); it arrived
    at u = pre_normal + a (h/2 - s) and leaves at -e u, which the middle of the substep, the
    time the velocity stands for, sees as -e u + a (s - h/2).  Taking -e pre_normal instead
    errs by (1 + e) a (h/2 - s): rebounds from drops of 0.7 m and 1 m with e = 0.3 to 0.9 were
    -2.9% to +2.3% off e^2 h at 4-12 substeps, now within 0.13%.  For a = 0 (a pair) it is
    -e pre_normal exactly.  (Only a particle touching no other particle gets a = g . n: the
    estimate of s needs the free flight, and in a pile the obstacle's lambda holds the pushes
    of the particles above.)
    """
    if normal_gravity == 0.0:
        return -restitution * pre_normal
    b = -(pre_normal + 0.5 * normal_gravity * h)
    s = min(2.0 * lam / (b + math.sqrt(max(b * b + 2.0 * normal_gravity * lam, 0.0))), h)
    impact = pre_normal + normal_gravity * (0.5 * h - s)
    return -restitution * impact + normal_gravity * (s - 0.5 * h)


@numba.njit(parallel=True, cache=True)
def _solve_velocities(x, v, v_next, pre_velocities, awake, bounds, neighbours, neighbour_counts, pair_lambda,
                      obstacle_lambda, anchor_slots, mobility, gravity, radius, h, restitution, friction, rest_speed,
                      box_min, box_max, capsules, emitter_center, emitter_radius):
    """Jacobi velocity pass from ``v`` into ``v_next`` over the contacts active in this substep.

    Both particles of a contact take the same shares as in the position pass, and the sum is
    averaged like the positions (summed friction changes of several contacts overshoot and
    make a resting pile jitter); then every obstacle contact is applied exactly.  The contacts
    of a particle on fewer than HOLDING_SUPPORTS supports have no friction (``UNHELD``).
    """
    diameter2 = 4.0 * radius * radius
    for part in prange(bounds.shape[0] - 1):  # one balanced part per thread (_balance)
        for k in range(bounds[part], bounds[part + 1]):
            i = awake[k]
            xi = (x[i, 0], x[i, 1], x[i, 2])
            mobility_i = mobility[i]
            ax = ay = az = 0.0
            found = 0
            for slot in range(neighbour_counts[i]):
                lam = pair_lambda[i, slot]
                if lam <= 0.0:
                    continue
                j = neighbours[i, slot]
                _, normal, _ = _pair_contact(x, xi, j, radius, diameter2)
                nx, ny, nz = normal
                pre_normal = ((pre_velocities[i, 0] - pre_velocities[j, 0]) * nx
                              + (pre_velocities[i, 1] - pre_velocities[j, 1]) * ny
                              + (pre_velocities[i, 2] - pre_velocities[j, 2]) * nz)
                dnx, dny, dnz, dfx, dfy, dfz = _contact_velocity_change(
                    nx, ny, nz, v[i, 0] - v[j, 0], v[i, 1] - v[j, 1], v[i, 2] - v[j, 2], pre_normal, lam, h,
                    restitution, 0.0 if anchor_slots[i, slot] == UNHELD else friction, rest_speed, 0.0)
                share = mobility_i / (mobility_i + mobility[j])
                ax += share * (dnx + dfx)
                ay += share * (dny + dfy)
                az += share * (dnz + dfz)
                found += 1
            scale = min(1.0, RELAXATION / found) if found > 0 else 0.0
            wx, wy, wz = v[i, 0] + scale * ax, v[i, 1] + scale * ay, v[i, 2] + scale * az
            for o in range(N_OBSTACLES):
                lam = obstacle_lambda[i, o]
                if lam <= 0.0:
                    continue
                _, normal, _ = _obstacle_contact(o, xi[0], xi[1], xi[2], radius, box_min, box_max,
                                                 capsules, emitter_center, emitter_radius)
                nx, ny, nz = normal
                pre_normal = pre_velocities[i, 0] * nx + pre_velocities[i, 1] * ny + pre_velocities[i, 2] * nz
                # touching no particle, it flew freely into the obstacle: its bounce is timed (_rebound_speed)
                fall = gravity[0] * nx + gravity[1] * ny + gravity[2] * nz if found == 0 else 0.0
                dnx, dny, dnz, dfx, dfy, dfz = _contact_velocity_change(
                    nx, ny, nz, wx, wy, wz, pre_normal, lam, h, restitution, friction, rest_speed, fall)
                wx, wy, wz = wx + dnx + dfx, wy + dny + dfy, wz + dnz + dfz
            v_next[i, 0], v_next[i, 1], v_next[i, 2] = wx, wy, wz


@numba.njit(parallel=True, cache=True)
def _rebound_positions(x, pre_velocities, awake, bounds, obstacle_lambda, radius, restitution, rest_speed, box_min,
                       box_max, capsules, emitter_center, emitter_radius):
    """Move every particle that bounced off an obstacle in this substep by e lambda along the
    normal: where it would be had it hit at the exact time of impact and left at e times its
    speed (a particle arriving at speed u, lambda = u h - gap deep, is e lambda out at the end
    of the substep).  Without it the rebound loses up to e u h of height per bounce."""
    for part in prange(bounds.shape[0] - 1):  # one balanced part per thread (_balance)
        for k in range(bounds[part], bounds[part + 1]):
            i = awake[k]
            for o in range(N_OBSTACLES):
                lam = obstacle_lambda[i, o]
                if lam <= 0.0:
                    continue
                _, normal, _ = _obstacle_contact(o, x[i, 0], x[i, 1], x[i, 2], radius, box_min, box_max,
                                                 capsules, emitter_center, emitter_radius)
                pre_normal = (pre_velocities[i, 0] * normal[0] + pre_velocities[i, 1] * normal[1]
                              + pre_velocities[i, 2] * normal[2])
                if -pre_normal > rest_speed:
                    for axis in range(3):
                        x[i, axis] += restitution * lam * normal[axis]


@numba.njit(cache=True)
def _copy_rows(source, target, awake, count):
    """target[i] = source[i] for the awake particles i of (N, 3) arrays."""
    for k in range(count):
        i = awake[k]
        for axis in range(3):
            target[i, axis] = source[i, axis]


@numba.njit(cache=True, inline="always")
def _rest(i, x, v, x_next, v_next, previous, pre_velocities, mobility):
    """Make particle i rest in every buffer: zero velocities, x_next = x_previous = x, mobility 0."""
    for axis in range(3):
        v[i, axis] = 0.0
        v_next[i, axis] = 0.0
        pre_velocities[i, axis] = 0.0
        x_next[i, axis] = x[i, axis]
        previous[i, axis] = x[i, axis]
    mobility[i] = 0.0


@numba.njit(cache=True)
def _list_awake(x, v, x_next, v_next, previous, pre_velocities, mobility, n, asleep, awake, awake_count):
    """List the awake particles (ascending ids) and rest the sleeping ones in every buffer (the
    scratch buffers are not state: after a load or an undone step they hold other values)."""
    count = 0
    for i in range(n):
        if asleep[i]:
            _rest(i, x, v, x_next, v_next, previous, pre_velocities, mobility)
        else:
            awake[count] = i
            count += 1
    awake_count[0] = count
    return count


@numba.njit(cache=True, inline="always")
def _wake_near(i, reach, x, awake, awake_count, asleep, slow_seconds, neighbours, neighbour_counts, listed, epoch,
               reference, cutoff2, origin, inv_cell, dims, cell_start, sorted_ids, sorted_positions):
    """Wake the sleeping candidates of particle i closer than ``reach`` (m): append them to
    ``awake`` and give each its row of the list, scanned at its rebuild position as a full
    rebuild would have.  A woken particle has been still for SLEEP_SECONDS: it needs only
    REST_CONFIRMATION more to sleep again (a push that moves it restarts its count at zero).
    Returns False if a woken row has more candidates than columns."""
    fits = True
    for slot in range(neighbour_counts[i]):
        j = neighbours[i, slot]
        if not asleep[j]:
            continue
        dx, dy, dz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
        if dx * dx + dy * dy + dz * dz >= reach * reach:
            continue
        asleep[j] = 0
        slow_seconds[j] = SLEEP_SECONDS - REST_CONFIRMATION
        awake[awake_count[0]] = j
        awake_count[0] += 1
        if listed[j] != epoch:
            _scan_row(j, reference[j, 0], reference[j, 1], reference[j, 2], cutoff2, origin, inv_cell, dims,
                      cell_start, sorted_ids, sorted_positions, neighbours, neighbour_counts)
            listed[j] = epoch
            fits = fits and neighbour_counts[j] <= neighbours.shape[1]
    return fits


@numba.njit(cache=True)
def _wake(x, v, awake, awake_count, asleep, slow_seconds, neighbours, neighbour_counts, listed, epoch, reference,
          cutoff2, origin, inv_cell, dims, cell_start, sorted_ids, sorted_positions, radius, h, wake_speed2):
    """Wake every sleeping particle a moving one (faster than the sleep speed) may touch in this
    substep: closer than 2 r + 2 h |v|.  Serial, in the order of ``awake`` (the same for any
    thread count); returns False if a woken particle's row needs more columns."""
    fits = True
    for k in range(awake_count[0]):
        i = awake[k]
        speed2 = v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        if speed2 > wake_speed2:
            fits &= _wake_near(i, 2.0 * radius + 2.0 * h * math.sqrt(speed2), x, awake, awake_count, asleep,
                               slow_seconds, neighbours, neighbour_counts, listed, epoch, reference, cutoff2, origin,
                               inv_cell, dims, cell_start, sorted_ids, sorted_positions)
    return fits


@numba.njit(cache=True)
def _fall_asleep(x, v, x_next, v_next, previous, pre_velocities, mobility, awake, awake_count, asleep, slow_seconds,
                 rest_positions, neighbours, neighbour_counts, listed, epoch, reference, cutoff2, origin, inv_cell,
                 dims, cell_start, sorted_ids, sorted_positions, radius, dt, sleep_speed2, sleep_distance,
                 sleep_seconds):
    """End of a step: count how long each awake particle has been still, put the long-still ones
    to sleep, wake the sleepers next to those that stirred; returns False if a woken row needs
    more columns.

    Still: slower than the sleep speed and within ``sleep_distance`` (m) of where its stillness
    began (``rest_positions``), so a slow creep does not count.  A particle that was not still
    wakes every sleeper it touches (closer than 2 r + 2 sleep_distance): a support that creeps
    away wakes what it held, as a Box2D island wakes as a whole.  A particle still for
    ``sleep_seconds`` falls asleep if every awake particle it touches was still in this step (a
    local island: no sleeper is left touching a moving particle; a neighbour that is still but
    not for as long does not push it, and wakes it as soon as it stirs).
    """
    count = awake_count[0]
    touching = 2.0 * radius + 2.0 * sleep_distance
    fits = True
    for k in range(count):
        i = awake[k]
        dx = x[i, 0] - rest_positions[i, 0]
        dy = x[i, 1] - rest_positions[i, 1]
        dz = x[i, 2] - rest_positions[i, 2]
        if (v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2] < sleep_speed2
                and dx * dx + dy * dy + dz * dz < sleep_distance * sleep_distance):
            slow_seconds[i] += dt
        else:
            slow_seconds[i] = 0.0
            for axis in range(3):
                rest_positions[i, axis] = x[i, axis]
            fits &= _wake_near(i, touching, x, awake, awake_count, asleep, slow_seconds, neighbours,
                               neighbour_counts, listed, epoch, reference, cutoff2, origin, inv_cell, dims,
                               cell_start, sorted_ids, sorted_positions)
    for k in range(count):
        i = awake[k]
        if slow_seconds[i] < sleep_seconds:
            continue
        still = True
        for slot in range(neighbour_counts[i]):
            j = neighbours[i, slot]
            if asleep[j] or slow_seconds[j] > 0.0:  # asleep, or still in this step
                continue
            dx, dy, dz = x[i, 0] - x[j, 0], x[i, 1] - x[j, 1], x[i, 2] - x[j, 2]
            if dx * dx + dy * dy + dz * dz < touching * touching:
                still = False
                break
        if still:
            asleep[i] = 1
            _rest(i, x, v, x_next, v_next, previous, pre_velocities, mobility)
    return fits


@numba.njit(cache=True)
def _pbd_substeps(x, v, x_next, v_next, previous, pre_velocities, mobility, depths, members, obstacle_lambda,
                  neighbours, neighbour_counts, pair_lambda, anchor_partners, anchors, anchor_slots,
                  contact_points, reference, awake, awake_count, asleep, slow_seconds, listed, epoch, fits, cutoff2,
                  origin, inv_cell, dims, cell_start, sorted_ids, sorted_positions, gravity, radius, restitution,
                  friction, static_friction, box_min, box_max, capsules, emitter_center, emitter_radius, h,
                  iterations, first, substeps, half_skin, fresh_list, sleep_speed2, sleepers, bounds, threads):
    """Run substeps ``first..substeps-1`` over the awake particles; return the first one that
    needs a new neighbour list (``fits[0]`` = 0 when it needs wider rows).

    Each substep first wakes the sleeping particles a moving one may touch (``_wake``; not
    needed while none sleeps).  The Jacobi passes alternate between ``x`` and ``x_next`` (the
    velocity pass writes ``v_next``, which the next prediction reads); the results always end in
    ``x`` and ``v``.
    """
    g = math.sqrt(gravity[0] ** 2 + gravity[1] ** 2 + gravity[2] ** 2)
    up = (-gravity[0] / g, -gravity[1] / g, -gravity[2] / g) if g > 0.0 else (0.0, 0.0, 0.0)
    flat_x, flat_y = _horizontal_basis(up)
    height_scale = math.log(HEIGHT_RATIO) / (2.0 * radius)
    rest_speed = 2.0 * g * h
    pending = False  # the latest velocities are in v_next
    for s in range(first, substeps):
        velocity = v_next if pending else v
        if sleepers and not _wake(x, velocity, awake, awake_count, asleep, slow_seconds, neighbours,
                                  neighbour_counts, listed, epoch, reference, cutoff2, origin, inv_cell, dims,
                                  cell_start, sorted_ids, sorted_positions, radius, h, sleep_speed2):
            fits[0] = 0
        count = awake_count[0]
        if fits[0] == 0 or (not (fresh_list and s == first)
                            and _needs_rebuild(x, velocity, reference, awake, count, h, half_skin)):
            if pending:
                _copy_rows(v_next, v, awake, count)
            return s
        parts = _balance(awake, count, neighbour_counts, bounds, threads)
        _predict(x, velocity, previous, pre_velocities, awake, parts, gravity, h)
        _count_contacts(x, previous, awake, parts, neighbours, neighbour_counts, anchor_partners, anchors,
                        anchor_slots, contact_points, mobility, up, flat_x, flat_y, height_scale, radius, box_min,
                        box_max, capsules, emitter_center, emitter_radius)
        source, target = x, x_next
        for iteration in range(iterations):
            _project(source, target, previous, v, awake, parts, neighbours, neighbour_counts, pair_lambda,
                     obstacle_lambda, anchors, anchor_slots, mobility, radius, static_friction, box_min, box_max,
                     capsules, emitter_center, emitter_radius, 1.0 / h, iteration == 0, iteration == iterations - 1)
            source, target = target, source
        if iterations % 2 == 1:
            _copy_rows(x_next, x, awake, count)
        _solve_velocities(x, v, v_next, pre_velocities, awake, parts, neighbours, neighbour_counts, pair_lambda,
                          obstacle_lambda, anchor_slots, mobility, gravity, radius, h, restitution, friction,
                          rest_speed, box_min, box_max, capsules, emitter_center, emitter_radius)
        if restitution > 0.0:
            _rebound_positions(x, pre_velocities, awake, parts, obstacle_lambda, radius, restitution, rest_speed,
                               box_min, box_max, capsules, emitter_center, emitter_radius)
        pending = True
    count = awake_count[0]
    if pending:
        _copy_rows(v_next, v, awake, count)
    _stabilize(x, awake, count, asleep, depths, members, neighbours, neighbour_counts, mobility, radius, box_min,
               box_max, capsules, emitter_center, emitter_radius, bounds, threads)
    return substeps


@numba.njit(cache=True)
def _pbd_run(x, v, x_next, v_next, previous, pre_velocities, mobility, depths, members, obstacle_lambda,
             neighbours, neighbour_counts, pair_lambda, anchor_partners, anchors, anchor_slots, contact_points,
             reference, awake, awake_count, asleep, slow_seconds, listed, epoch, fits, movers, touched, n, cutoff2,
             origin, inv_cell, dims, limit, cell_of, cell_start, sorted_ids, sorted_positions, slot_of, gravity, radius,
             restitution, friction, static_friction, box_min, box_max, capsules, emitter_center, emitter_radius, h,
             iterations, first, substeps, half_skin, fresh_list, sleep_speed2, bounds, threads):
    """Run substeps ``first..substeps-1`` (``_pbd_substeps``), refreshing the neighbour list
    in between (``_refresh``) without returning to Python: in a pour the stream needs a refresh
    in every substep, and each return cost ~15 us of call overhead.  Returns the substeps done;
    fewer than ``substeps`` with ``fits[0]`` = 0 (a woken row is wider than the list: rebuild),
    WIDER_ROWS (a refreshed row is: widen and rescan every awake row) or UNUSABLE (a rebuild
    position the grid cannot hold).
    """
    done = first
    fresh = fresh_list
    while True:
        done = _pbd_substeps(x, v, x_next, v_next, previous, pre_velocities, mobility, depths, members,
                             obstacle_lambda, neighbours, neighbour_counts, pair_lambda, anchor_partners, anchors,
                             anchor_slots, contact_points, reference, awake, awake_count, asleep, slow_seconds,
                             listed, epoch[0], fits, cutoff2, origin, inv_cell, dims, cell_start, sorted_ids,
                             sorted_positions, gravity, radius, restitution, friction, static_friction, box_min,
                             box_max, capsules, emitter_center, emitter_radius, h, iterations, done, substeps,
                             half_skin, fresh, sleep_speed2, awake_count[0] < n, bounds, threads)
        if done == substeps or fits[0] == 0:
            return done
        status = _refresh(x, v, reference, awake, awake_count[0], n, asleep, h, half_skin, movers, touched,
                          neighbours, neighbour_counts, listed, epoch, cutoff2, origin, inv_cell, dims, limit,
                          cell_of, cell_start, sorted_ids, sorted_positions, slot_of)
        if status != 1:
            fits[0] = status
            return done
        fresh = True  # the first substep runs on it even if a particle is faster than skin/h


@numba.njit(parallel=True, cache=True)
def _pair_depths(x, awake, bounds, neighbours, neighbour_counts, radius, depths):
    """Deepest particle overlap of every awake particle (m, 0 if none) into ``depths``."""
    diameter2 = 4.0 * radius * radius
    for part in prange(bounds.shape[0] - 1):  # one balanced part per thread (_balance)
        for k in range(bounds[part], bounds[part + 1]):
            i = awake[k]
            xi = (x[i, 0], x[i, 1], x[i, 2])
            deepest = 0.0
            for slot in range(neighbour_counts[i]):
                hit, _, depth = _pair_contact(x, xi, neighbours[i, slot], radius, diameter2)
                if hit:
                    deepest = max(deepest, depth)
            depths[i] = deepest


@numba.njit(cache=True, inline="always")
def _push_out_of_obstacles(x, i, radius, box_min, box_max, capsules, emitter_center, emitter_radius):
    """Project particle i out of every obstacle (no friction)."""
    for k in range(N_OBSTACLES):
        if _near_obstacle(k, x[i, 0], x[i, 1], x[i, 2], radius, box_min, box_max, capsules, emitter_center,
                          emitter_radius):
            hit, normal, depth = _obstacle_contact(k, x[i, 0], x[i, 1], x[i, 2], radius, box_min, box_max,
                                                   capsules, emitter_center, emitter_radius)
            if hit:
                for axis in range(3):
                    x[i, axis] += depth * normal[axis]


@numba.njit(cache=True)
def _stabilize(x, awake, count, asleep, depths, members, neighbours, neighbour_counts, mobility, radius, box_min,
               box_max, capsules, emitter_center, emitter_radius, bounds, threads):
    """Post-stabilisation (as Box2D's position correction): remove every particle overlap deeper
    than STABILIZATION_TOLERANCE r by position-only Gauss-Seidel passes, without friction
    (at most MAX_STABILIZATION passes, and no pass begun after the members visited add up to
    STABILIZATION_VISITS times the awake particles); return the passes run.

    Velocities stay as solved, so no kinetic energy is injected.  One parallel pass measures
    every awake particle's overlaps; only the particles with an overlap deeper than the
    tolerance take part (``members``), joined by every awake particle they push, so a pass costs
    as much as the impacts that left overlaps, not the whole pile.  A sleeping particle is
    immovable here too (mobility 0: the awake one moves by the whole depth).  The passes run
    serially in member order (the same for any thread count), which lets Gauss-Seidel resolve
    each overlap at once: a pair moves apart until it overlaps by 0.99 of the tolerance, shared
    by mobility.  Not further: the substeps hold the bottom of a pile compressed by more than
    the tolerance, and a pair pushed all the way apart is compressed again by the next step, a
    breathing that kept a settled pile creeping (pushed to half the tolerance, 92% of a
    4000-particle mu = 0.5 pile was still awake after 8 s; to 0.99 of it, 4%).  They stop at
    the first pass that moves nothing, so every overlap is then verified to be at most the
    tolerance.
    """
    parts = _balance(awake, count, neighbour_counts, bounds, threads)
    _pair_depths(x, awake, parts, neighbours, neighbour_counts, radius, depths)
    tolerance = STABILIZATION_TOLERANCE * radius
    members_count = 0
    for k in range(count):
        i = awake[k]
        if depths[i] > tolerance:
            members[members_count] = i
            members_count += 1
    if members_count == 0:
        return 0
    for k in range(count):
        depths[awake[k]] = -1.0  # marks non-members from now on
    for k in range(members_count):
        depths[members[k]] = 0.0
    diameter2 = 4.0 * radius * radius
    passes = 0
    visits = 0
    while passes < MAX_STABILIZATION and visits <= STABILIZATION_VISITS * count:
        passes += 1
        visits += members_count
        moved = False
        k = 0
        while k < members_count:  # members joining during the pass are visited in the same pass
            i = members[k]
            k += 1
            for slot in range(neighbour_counts[i]):
                j = neighbours[i, slot]
                hit, normal, depth = _pair_contact(x, (x[i, 0], x[i, 1], x[i, 2]), j, radius, diameter2)
                if not hit or depth <= tolerance:
                    continue
                moved = True
                share = mobility[i] / (mobility[i] + mobility[j])
                excess = depth - STABILIZATION_TARGET * tolerance
                for axis in range(3):
                    x[i, axis] += share * excess * normal[axis]
                    x[j, axis] -= (1.0 - share) * excess * normal[axis]
                if asleep[j]:
                    continue
                _push_out_of_obstacles(x, j, radius, box_min, box_max, capsules, emitter_center, emitter_radius)
                if depths[j] < 0.0:
                    depths[j] = 0.0
                    members[members_count] = j
                    members_count += 1
            _push_out_of_obstacles(x, i, radius, box_min, box_max, capsules, emitter_center, emitter_radius)
        if not moved:
            break
    return passes


# ----------------------------------------------------------------------------------------------
# DEM force law (linear spring-dashpot normal force, Coulomb-capped viscous tangential force)
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True, inline="always")
def _dem_force(nx, ny, nz, depth, vx, vy, vz, stiffness, damping, tangential_viscosity, friction):
    """Force (N) on the particle of a contact with unit normal n (towards it), overlap ``depth``
    and relative velocity v: F = (k depth - c v_n) n - min(gamma |v_t|, mu F_n) v_t / |v_t|."""
    vn = vx * nx + vy * ny + vz * nz
    normal_force = stiffness * depth - damping * vn
    fx, fy, fz = normal_force * nx, normal_force * ny, normal_force * nz
    tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
    tangential = math.sqrt(tx * tx + ty * ty + tz * tz)
    if tangential > 0.0:
        scale = -min(tangential_viscosity * tangential, friction * max(normal_force, 0.0)) / tangential
        fx += scale * tx
        fy += scale * ty
        fz += scale * tz
    return fx, fy, fz


@numba.njit(parallel=True, cache=True)
def dem_accelerations(x, v, t, out, neighbours, neighbour_counts, radius, inv_mass, gravity, stiffness, pair_damping,
                      wall_damping, pair_tangential, wall_tangential, friction, box_min, box_max,
                      capsules, emitter_center, emitter_radius):
    """Accelerations (m/s^2) of the DEM model: gravity plus every contact force over m.

    The ``accel(x, v, t, out, *args)`` of :mod:`physim.integrators`.  ``x``, ``v`` (n, 3) are the
    active particles; each one gathers its own forces from the Verlet list (``neighbours``),
    and the pair force is computed bitwise antisymmetrically (n_ji = -n_ij, v_ji = -v_ij), so
    the total momentum changes only by rounding.
    """
    diameter2 = 4.0 * radius * radius
    for i in prange(x.shape[0]):
        xi = (x[i, 0], x[i, 1], x[i, 2])
        fx = fy = fz = 0.0
        for slot in range(neighbour_counts[i]):
            j = neighbours[i, slot]
            hit, normal, depth = _pair_contact(x, xi, j, radius, diameter2)
            if not hit:
                continue
            cx, cy, cz = _dem_force(normal[0], normal[1], normal[2], depth, v[i, 0] - v[j, 0],
                                    v[i, 1] - v[j, 1], v[i, 2] - v[j, 2], stiffness, pair_damping,
                                    pair_tangential, friction)
            fx += cx
            fy += cy
            fz += cz
        for k in range(N_OBSTACLES):
            if not _near_obstacle(k, xi[0], xi[1], xi[2], radius, box_min, box_max, capsules,
                                  emitter_center, emitter_radius):
                continue
            hit, normal, depth = _obstacle_contact(k, xi[0], xi[1], xi[2], radius, box_min, box_max,
                                                   capsules, emitter_center, emitter_radius)
            if hit:
                cx, cy, cz = _dem_force(normal[0], normal[1], normal[2], depth, v[i, 0], v[i, 1], v[i, 2],
                                        stiffness, wall_damping, wall_tangential, friction)
                fx += cx
                fy += cy
                fz += cz
        out[i, 0] = gravity[0] + inv_mass * fx
        out[i, 1] = gravity[1] + inv_mass * fy
        out[i, 2] = gravity[2] + inv_mass * fz


@numba.njit
def _dem_substeps(kernel, accel, args, x, v, c, work, integrator_steps, reference, awake, h, first, substeps,
                  half_skin, fresh_list):
    """Run integrator substeps ``first..substeps-1``; return the first needing a new list.

    Not cached: it takes the integrator kernel as an argument (see physim.integrators).  No
    particle sleeps in "dem" (``awake`` lists all of them).
    """
    n = x.shape[0]
    for s in range(first, substeps):
        if not (fresh_list and s == first) and _needs_rebuild(x, v, reference, awake, n, h, half_skin):
            return s
        kernel(accel, args, x, v, 0.0, c, work, integrator_steps)
    return substeps


# ----------------------------------------------------------------------------------------------
# Measurements
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _energies(x, v, n, mass, gravity, potential_offset):
    """(kinetic, gravitational) energy of the first n particles (J), summed serially."""
    kinetic = 0.0
    potential = 0.0
    for i in range(n):
        kinetic += v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2]
        potential += potential_offset - (gravity[0] * x[i, 0] + gravity[1] * x[i, 1] + gravity[2] * x[i, 2])
    return 0.5 * mass * kinetic, mass * potential


# ----------------------------------------------------------------------------------------------
# Builder
# ----------------------------------------------------------------------------------------------

def _restitution_damping_ratio(restitution: float) -> float:
    """zeta of a linear spring-dashpot whose coefficient of restitution is e:
    e = exp(-zeta pi / sqrt(1 - zeta^2))  <=>  zeta = -ln e / sqrt(pi^2 + ln^2 e)."""
    if restitution <= 0.0:
        return 1.0
    log_e = math.log(restitution)
    return -log_e / math.sqrt(math.pi ** 2 + log_e ** 2)


def build_granular(n_particles: int = 2000, radius: float = 0.05, density: float = 2500.0,
                   restitution: float = 0.3, friction: float = 0.5, static_friction: float | None = None,
                   model: str = "pbd", integrator: str = "ab2", substeps: int | None = None,
                   iterations: int = 2, stiffness: float = 1.0e6, emitter_speed: float = 1.0,
                   gravity=(0.0, -9.81, 0.0), seed: int = 0) -> GranularModel:
    """Validate the parameters and build the frozen :class:`GranularModel` (see :class:`Granular`)."""
    n_particles = _validate.integer("n_particles", n_particles, low=1, high=10_000_000)
    radius = _validate.number("radius", radius, low=MIN_RADIUS, high=0.5)
    density = _validate.number("density", density, low=MIN_DENSITY, high=MAX_DENSITY)
    restitution = _validate.number("restitution", restitution, low=0.0, high=1.0)
    friction = _validate.number("friction", friction, low=0.0, high=10.0)
    static_friction = friction if static_friction is None else _validate.number(
        "static_friction", static_friction, low=0.0, high=10.0)
    model = _validate.choice("model", model, MODELS)
    integrator = _validate.choice("integrator", integrator, METHODS)
    substeps = DEFAULT_SUBSTEPS[model] if substeps is None else _validate.integer(
        "substeps", substeps, low=1, high=100_000)
    iterations = _validate.integer("iterations", iterations, low=1, high=1000)
    stiffness = _validate.positive("stiffness", stiffness, high=MAX_STIFFNESS)
    emitter_speed = _validate.number("emitter_speed", emitter_speed, low=0.0, high=100.0)
    gravity = _validate.vector("gravity", gravity, max_norm=_validate.MAX_ACCELERATION)
    seed = _validate.integer("seed", seed, low=0, high=2**63 - 1)

    mass = density * 4.0 / 3.0 * math.pi * radius ** 3
    zeta = _restitution_damping_ratio(restitution)
    pair_critical = 2.0 * math.sqrt(0.5 * mass * stiffness)
    wall_critical = 2.0 * math.sqrt(mass * stiffness)
    box_min, box_max = np.array(BOX_MIN), np.array(BOX_MAX)
    corners = np.array([[a, b, c] for a in (box_min[0] + radius, box_max[0] - radius)
                        for b in (box_min[1] + radius, box_max[1] - radius)
                        for c in (box_min[2] + radius, box_max[2] - radius)])
    shell = EMITTER_RADIUS + radius * (1.0 + GAP)
    slots = max(1, int(2.0 * math.pi * shell ** 2 / (radius * (2.0 + GAP)) ** 2 * 0.8))
    capsules = np.array([[*a, *b, CAPSULE_RADIUS] for a, b in CAPSULE_ENDS])
    return GranularModel(
        n_particles=n_particles, radius=radius, mass=mass, contact_model=model, integrator=integrator,
        substeps=substeps, iterations=iterations, restitution=restitution, friction=friction,
        static_friction=static_friction, gravity=gravity, box_min=box_min, box_max=box_max,
        capsules=capsules, emitter_center=np.array(EMITTER_CENTER), emitter_radius=EMITTER_RADIUS,
        emitter_speed=emitter_speed, stiffness=stiffness, pair_damping=zeta * pair_critical,
        wall_damping=zeta * wall_critical, pair_tangential=pair_critical, wall_tangential=wall_critical,
        critical_dt=math.pi * math.sqrt(mass / stiffness), skin=SKIN * radius, emitter_slots=slots,
        potential_offset=float(np.max(corners @ gravity)), seed=seed)


def obstacle_args(model: GranularModel) -> tuple:
    """``(box_min, box_max, capsules, emitter_center, emitter_radius)`` as the kernels take them:
    3-tuples of floats, the capsule rows ``(ax, ay, az, bx, by, bz, radius)`` flattened into one
    14-tuple, a float.  Tuples, not arrays: Numba keeps them in registers, which makes the
    per-particle obstacle tests ~6x cheaper than reading the (2, 7) array."""
    return (tuple(float(c) for c in model.box_min), tuple(float(c) for c in model.box_max),
            tuple(float(c) for c in model.capsules.ravel()),
            tuple(float(c) for c in model.emitter_center), float(model.emitter_radius))


def _clear_of_obstacles(model: GranularModel, points: np.ndarray, clearance: float) -> np.ndarray:
    """Mask of the points at least ``clearance`` (m) from both cylinders and the emitter."""
    depths = np.zeros((points.shape[0], N_OBSTACLES))
    _obstacle_depths(points, points.shape[0], clearance, *obstacle_args(model), depths)
    return np.all(depths[:, 1:] <= 0.0, axis=1)


def prefill_positions(model: GranularModel) -> np.ndarray:
    """A jittered block of N particles standing on the floor, centred in the box.

    Square layers of spacing (2 + 2 GAP) r, each shifted horizontally by a random offset of up
    to half a spacing per axis, with jitter of +-GAP/2 r per axis, so no two particles touch.
    The shifts make the particles of a layer land at random places on the one below: without
    them the block is a stack of vertical columns, which static friction holds up as they are
    (the particles do not roll) instead of letting them collapse into a pile.  The footprint
    is the smallest centred square whose layers below the lowest cylinder hold N particles (at
    most the whole floor less the room for the shifts, then layers continue upwards around the
    obstacles).

    Raises
    ------
    ConfigError
        If N particles do not fit into the box.
    """
    r = model.radius
    spacing = r * (2.0 + 2.0 * GAP)
    inner_min = model.box_min + r * (1.0 + GAP)
    inner_max = model.box_max - r * (1.0 + GAP)
    across = int(math.floor(min(inner_max[0] - inner_min[0], inner_max[2] - inner_min[2]) / spacing))
    lowest_obstacle = min(model.capsules[:, 1].min() - model.capsules[:, 6].max(),
                          model.emitter_center[1] - model.emitter_radius)
    layers_below = max(1, int(math.floor((lowest_obstacle - r - inner_min[1]) / spacing)) + 1)
    side = min(across, int(math.ceil(math.sqrt(model.n_particles / layers_below))))
    layers = int(math.floor((inner_max[1] - inner_min[1]) / spacing)) + 1
    offsets = (np.arange(side) - 0.5 * (side - 1)) * spacing
    centre = 0.5 * (model.box_min + model.box_max)
    gx, gy, gz = np.meshgrid(centre[0] + offsets, inner_min[1] + np.arange(layers) * spacing,
                             centre[2] + offsets, indexing="ij")
    rng = np.random.default_rng(model.seed)
    shifts = rng.uniform(-0.5 * spacing, 0.5 * spacing, size=(2, 1, layers, 1))
    gx, gz = gx + shifts[0], gz + shifts[1]
    order = np.lexsort((gz.ravel(), gx.ravel(), gy.ravel()))  # layer by layer from the floor
    sites = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)[order]
    sites = sites[_clear_of_obstacles(model, sites, r * (1.0 + GAP))]
    if sites.shape[0] < model.n_particles:
        raise ConfigError(f"n_particles must be at most {sites.shape[0]} to prefill the box with "
                          f"radius {r:g} m (got {model.n_particles})")
    jitter = rng.uniform(-0.5 * GAP * r, 0.5 * GAP * r, size=(model.n_particles, 3))
    return np.ascontiguousarray(sites[:model.n_particles] + jitter)


def parking_positions(model: GranularModel, n: int) -> np.ndarray:
    """Where the not-yet-emitted slots wait: 10 m below the box's lower corner (m)."""
    return np.tile(model.box_min - 10.0, (n, 1))


# ----------------------------------------------------------------------------------------------
# The step
# ----------------------------------------------------------------------------------------------

def _renumber(state: GranularState, workspace: Workspace) -> None:
    """Renumber the emitted particles in the order of their rebuild positions' grid cells
    (slabs along x, then y, then z; ties in slot order), so that the particles each thread's
    part of the awake list holds lie together in space and in memory.

    Split by emission order, half the awake particles' candidates were in the other thread's
    part: reading the rows the other core had just written cost the 2000 pour ~10% of a step
    at 2 threads (1.47 against 1.34 ms).  Every state array is permuted (``ids`` says which
    particle a slot holds), the anchors' partners are mapped to their new slots, and the
    neighbour list is rebuilt, so the result is a function of the state alone (checkpoints
    reproduce it).
    """
    n = int(state.active[0])
    grid = workspace.grid
    if not workspace.built:  # after a load, an undone step or ``place``: the grid may be of older positions
        grid.build(state.reference_positions)
    # The neighbour grid holds the rebuild positions sorted by cell (x slowest), ties in slot
    # order; the parked slots >= n sit in a corner cell.
    order = grid.sorted_ids[grid.sorted_ids < n]
    slot_of = np.empty(n, dtype=np.int64)
    inverse_permutation(order, slot_of)
    for array in (state.positions, state.velocities, state.reference_positions, state.asleep, state.slow_seconds,
                  state.rest_positions, state.anchors, state.anchor_partners, state.ids):
        array[:n] = array[order]
    partners = state.anchor_partners[:n]
    held = partners >= 0
    partners[held] = slot_of[partners[held]]
    state.neighbours_valid[0] = 0
    workspace.built = False


def check_dt(model: GranularModel, dt: float) -> None:
    """Raise ConfigError if the ``"dem"`` substep dt / substeps exceeds ``model.critical_dt``."""
    h = dt / model.substeps
    if model.contact_model == "dem" and h > model.critical_dt:
        raise ConfigError(
            f"dt: the substep dt/substeps = {h:.3g} s exceeds the DEM critical time step dt_crit = pi sqrt(m/k) "
            f"= {model.critical_dt:.3g} s (m = {model.mass:.3g} kg, k = {model.stiffness:.3g} N/m); "
            f"use substeps >= {math.ceil(dt / model.critical_dt)}")


def step(model: GranularModel, state: GranularState, dt: float, workspace: Workspace) -> None:
    """Advance ``state`` by ``dt`` seconds: emit, then ``model.substeps`` substeps.

    Raises
    ------
    ConfigError
        For ``"dem"`` when the substep dt / substeps exceeds ``model.critical_dt`` (nothing
        is changed then).
    _Escaped
        When a particle's rebuild position is beyond the grid's reach (only a diverging step
        flings one that far; the state is then half-stepped: ``Granular.step`` restores it).
    """
    check_dt(model, dt)
    h = dt / model.substeps
    if state.neighbours_valid[0] and (not workspace.built or workspace.fits[0] == 0):
        # The last step ended with a valid list at the rebuild positions, but the workspace has
        # lost it (a load, an undone step) or a woken row outgrew it.  Rebuild it before the
        # emission, as the uninterrupted run has it: the new particles then get their first rows
        # from the refresh, as movers at x + h v / 2 (``_mark_movers``).  A rebuild after the
        # emission would list them at their spawn points, and reference_positions (then every
        # array) would differ from the uninterrupted run's.
        _rebuild_neighbours(state, workspace)
    if model.contact_model == "pbd":
        state.steps_since_renumbering[0] += 1
        if state.steps_since_renumbering[0] >= RENUMBER_STEPS:
            state.steps_since_renumbering[0] = 0
            active = int(state.active[0])
            if active - int(state.asleep[:active].sum()) >= PARALLEL_THRESHOLD:
                _renumber(state, workspace)
    emitted = _emit(state.positions, state.velocities, state.reference_positions, state.active, state.emitter_debt,
                    float(state.emitter_rate[0]), dt, model.radius, model.mass, model.emitter_center,
                    model.emitter_radius, model.emitter_speed, model.emitter_slots, model.seed,
                    model.gravity, model.potential_offset, state.energy_budget)
    if emitted:
        state.neighbours_valid[0] = 0
        state.integrator_steps[0] = 0  # the multistep history restarts (new particles have none)
    n = int(state.active[0])
    w = workspace
    count = _list_awake(state.positions, state.velocities, w.positions_next, w.velocities_next, w.previous,
                        w.pre_velocities, w.mobility, n, state.asleep, w.awake, w.awake_count)
    if count == 0:
        return
    half_skin = 0.5 * model.skin
    done = 0
    fresh = False
    with threads_for(count, PARALLEL_THRESHOLD):  # few awake: one thread, see PARALLEL_THRESHOLD
        while done < model.substeps:
            if not workspace.built or workspace.fits[0] == 0:
                # a new scene, ``place``, a renumbering, or a woken row wider than the list
                _rebuild_neighbours(state, workspace)
            if state.neighbours_valid[0] == 0:
                _refresh_neighbours(model, state, workspace, h)
                fresh = True  # the first substep runs on it even if a particle is faster than skin/h
            done = _run_substeps(model, state, workspace, n, h, done, half_skin, fresh)
            fresh = False
            if workspace.fits[0] < 0:  # a refresh inside the "pbd" substeps gave WIDER_ROWS or UNUSABLE
                _mend_list(state, workspace, int(workspace.fits[0]))
                workspace.fits[0] = 1
                fresh = True
            elif done < model.substeps and workspace.fits[0]:
                state.neighbours_valid[0] = 0
        if model.contact_model == "pbd":
            grid = w.grid
            w.fits[0] = _fall_asleep(
                state.positions, state.velocities, w.positions_next, w.velocities_next, w.previous,
                w.pre_velocities, w.mobility, w.awake, w.awake_count, state.asleep, state.slow_seconds,
                state.rest_positions, w.neighbours, w.neighbour_counts, w.listed, w.epoch[0],
                state.reference_positions, w.cutoff2, *grid.arrays,
                grid.sorted_positions, model.radius, dt, w.wake_speed2,
                SLEEP_DISTANCE * model.radius, SLEEP_SECONDS)


def _run_substeps(model, state, workspace, n, h, first, half_skin, fresh) -> int:
    x, v = state.positions, state.velocities
    w = workspace
    if model.contact_model == "pbd":
        grid = w.grid
        return _pbd_run(x, v, w.positions_next, w.velocities_next, w.previous, w.pre_velocities, w.mobility,
                        w.depths, w.members, w.obstacle_lambda, w.neighbours, w.neighbour_counts, w.pair_lambda,
                        state.anchor_partners, state.anchors, w.anchor_slots, w.contact_points,
                        state.reference_positions, w.awake,
                        w.awake_count, state.asleep, state.slow_seconds, w.listed, w.epoch, w.fits, w.movers,
                        w.touched, n, w.cutoff2, *grid.update_arrays,
                        model.gravity, model.radius, model.restitution, model.friction, model.static_friction,
                        *w.obstacles, h, model.iterations, first, model.substeps, half_skin, fresh,
                        w.wake_speed2, w.bounds, numba.get_num_threads())
    method = METHODS[model.integrator]
    args = (w.neighbours, w.neighbour_counts, model.radius, 1.0 / model.mass, model.gravity, model.stiffness,
            model.pair_damping, model.wall_damping, model.pair_tangential, model.wall_tangential,
            model.friction, *w.obstacles)
    # The first K n rows of the flat history as (K, n, 3): contiguous, as the kernels need.  Its
    # layout changes when n does, which is harmless: every emission restarts the history.
    work = state.work.reshape(-1)[: state.work.shape[0] * n * 3].reshape(state.work.shape[0], n, 3)
    fill_coefficients(w.coefficients, h)
    return _dem_substeps(method.kernel(n), dem_accelerations, args, x[:n], v[:n], w.coefficients,
                         work, state.integrator_steps, state.reference_positions, w.awake, h, first,
                         model.substeps, half_skin, fresh)


# ----------------------------------------------------------------------------------------------
# The scene
# ----------------------------------------------------------------------------------------------

class Granular(Scene):
    """The thesis's granular box: particles poured from a spherical emitter (or prefilled) onto
    two cylinders and the floor, colliding with each other, with friction and restitution.

    Parameters
    ----------
    n_particles : int
        Particle slots N (default 2000).  They are emitted over time, or all placed at once
        with ``prefill``.
    radius : float
        Particle radius r (m, default 0.05; MIN_RADIUS = 0.01 to 0.5).
    density : float
        kg/m^3 (default 2500, glass; MIN_DENSITY = 1e-3 to MAX_DENSITY = 1e5); the mass is
        density 4/3 pi r^3 (1.31 kg by default).
    emitter_rate : float
        Particles per second the emitter releases (default 150).  Settable between steps via
        :attr:`emitter_rate`; kept in the state, so checkpoints carry it.
    emitter_speed : float
        Initial speed along the emitter's outward normal (m/s, default 1).
    restitution : float
        Coefficient of restitution e in [0, 1] of every contact (default 0.3).
    friction : float
        Coulomb coefficient mu of sliding friction (default 0.5).
    static_friction : float or None
        Coulomb coefficient of sticking friction mu_s (default: ``friction``).
    model : {"pbd", "dem"}
        ``"pbd"``: position-based contact projection (stable at 1/60 s with a few substeps,
        default).  ``"dem"``: spring-dashpot forces through ``integrator``.
    integrator : str
        The :mod:`physim.integrators` method of ``"dem"`` (default ``"ab2"``, the thesis's).
        ``"pbd"`` always predicts with symplectic Euler, which its projection is built on.
    substeps : int or None
        Substeps per step (default 6 for pbd, 50 for dem).  For dem the substep must not
        exceed ``critical_dt`` = pi sqrt(m/k): :meth:`step` raises ConfigError otherwise.
    iterations : int
        Jacobi iterations per substep (pbd, default 2).
    stiffness : float
        DEM normal spring constant k (N/m, default 1e6: dt_crit = 3.6 ms at the default mass;
        at most MAX_STIFFNESS = 1e12).
    gravity : 3 floats
        m/s^2 (default (0, -9.81, 0)), of norm <= 1e4.
    prefill : bool
        Start with all particles as a jittered block on the floor instead of pouring.
    seed : int
        Seeds the prefill jitter and the emitter's counter-based jitter.

    Attributes
    ----------
    model : GranularModel
    state : GranularState
    critical_dt : float
        The DEM critical substep (s).
    """

    scene_name = "granular"

    def __init__(self, n_particles: int = 2000, radius: float = 0.05, density: float = 2500.0,
                 emitter_rate: float = 150.0, emitter_speed: float = 1.0, restitution: float = 0.3,
                 friction: float = 0.5, static_friction: float | None = None, model: str = "pbd",
                 integrator: str = "ab2", substeps: int | None = None, iterations: int = 2,
                 stiffness: float = 1.0e6, gravity=(0.0, -9.81, 0.0), prefill: bool = False,
                 seed: int = 0) -> None:
        self.model = build_granular(n_particles=n_particles, radius=radius, density=density,
                                    restitution=restitution, friction=friction,
                                    static_friction=static_friction, model=model, integrator=integrator,
                                    substeps=substeps, iterations=iterations, stiffness=stiffness,
                                    emitter_speed=emitter_speed, gravity=gravity, seed=seed)
        self._initial_rate = _validate.number("emitter_rate", emitter_rate, low=0.0, high=1.0e6)
        self._prefill = _validate.flag("prefill", prefill)
        m = self.model
        self.params = {
            "n_particles": m.n_particles, "radius": m.radius, "density": float(density),
            "emitter_rate": self._initial_rate, "emitter_speed": m.emitter_speed,
            "restitution": m.restitution, "friction": m.friction, "static_friction": m.static_friction,
            "model": m.contact_model, "integrator": m.integrator, "substeps": m.substeps,
            "iterations": m.iterations, "stiffness": m.stiffness, "gravity": m.gravity.tolist(),
            "prefill": self._prefill, "seed": m.seed,
        }
        self.workspace = Workspace(m)
        self._start()

    # --- Scene interface ----------------------------------------------------------------------
    def _initial_state(self) -> GranularState:
        m = self.model
        n = m.n_particles
        positions = parking_positions(m, n)
        active = 0
        if self._prefill:
            positions = prefill_positions(m)
            active = n
        work_arrays = METHODS[m.integrator].work_arrays if m.contact_model == "dem" else 0
        state = GranularState(
            positions=positions, velocities=np.zeros((n, 3)), active=np.array([active], dtype=np.int64),
            emitter_rate=np.array([self._initial_rate]), emitter_debt=np.zeros(1), energy_budget=np.zeros(1),
            reference_positions=positions.copy(), neighbours_valid=np.zeros(1, dtype=np.int64),
            work=np.zeros((work_arrays, n, 3)), integrator_steps=np.zeros(1, dtype=np.int64),
            asleep=np.zeros(n, dtype=np.int64), slow_seconds=np.zeros(n), rest_positions=positions.copy(),
            anchor_partners=np.full((n, ANCHORS), -1, dtype=np.int64), anchors=np.zeros((n, ANCHORS, 3)),
            ids=np.arange(n, dtype=np.int64), steps_since_renumbering=np.zeros(1, dtype=np.int64))
        kinetic, potential = _energies(state.positions, state.velocities, active, m.mass, m.gravity,
                                       m.potential_offset)
        state.energy_budget[0] = kinetic + potential
        self.workspace.built = False
        return state

    def _advance(self, dt: float) -> None:
        try:
            step(self.model, self.state, dt, self.workspace)
        except _Escaped as escaped:  # the base class restores the state from before the step
            raise SimulationDiverged(self.steps, "a particle left the neighbour grid's reach", str(escaped)) from None

    def _check_step(self, dt: float) -> None:
        check_dt(self.model, dt)

    def _check_state(self) -> None:
        """The counts, flags, indices and the particle numbering of a state read from a file,
        the emitted particles inside the box (grown by one radius: contacts overlap a little; a
        "dem" rest position may stay parked) and the parked slots where :func:`parking_positions`
        puts them; then the base checks."""
        m, st = self.model, self.state
        n_total = m.n_particles
        check = _validate.state_values
        check("state/active", st.active, low=0, high=n_total)
        n = int(st.active[0])
        check("state/emitter_rate", st.emitter_rate, low=0.0, high=1.0e6)
        check("state/emitter_debt", st.emitter_debt, low=0.0, high=float(m.emitter_slots))
        check("state/neighbours_valid", st.neighbours_valid, allowed=(0, 1))
        check("state/integrator_steps", st.integrator_steps, low=0, high=_validate.MAX_STEPS if st.work.shape[0] else 0)
        check("state/asleep", st.asleep, allowed=(0, 1))
        check("state/slow_seconds", st.slow_seconds, low=0.0, high=_validate.MAX_STEPS)
        check("state/anchor_partners", st.anchor_partners[:n], low=-1, high=n - 1)
        check("state/anchor_partners", st.anchor_partners[n:], allowed=(-1,))
        if np.any(st.anchor_partners[:n] == np.arange(n)[:, None]):
            raise ConfigError("state/anchor_partners must not hold a particle as its own partner")
        check("state/anchors", st.anchors, low=-2.0 * m.radius * (1.0 + SKIN), high=2.0 * m.radius * (1.0 + SKIN))
        _validate.permutation("state/ids", st.ids)
        check("state/steps_since_renumbering", st.steps_since_renumbering, low=0, high=RENUMBER_STEPS)
        low, high = m.box_min - m.radius, m.box_max + m.radius
        parked = parking_positions(m, 1)[0]
        for name in ("positions", "reference_positions", "rest_positions"):
            rows = getattr(st, name)
            inside = np.all((rows[:n] >= low) & (rows[:n] <= high), axis=1)
            if name == "rest_positions":  # "dem" does not sleep: its rest positions stay parked
                inside |= np.all(rows[:n] == parked, axis=1)
            if not np.all(inside):
                k = int(np.argmin(inside))
                raise ConfigError(f"state/{name}: emitted particle {k} at {rows[k].tolist()} lies outside the box "
                                  f"{m.box_min.tolist()} .. {m.box_max.tolist()} grown by one radius")
            if np.any(rows[n:] != parked):
                raise ConfigError(f"state/{name}: the slots from active = {n} on must be parked at {parked.tolist()}")
        check("state/velocities", st.velocities[:n], low=-_validate.MAX_SPEED, high=_validate.MAX_SPEED)
        check("state/velocities", st.velocities[n:], allowed=(0,))
        check("state/work", st.work, low=-_validate.MAX_HISTORY, high=_validate.MAX_HISTORY)
        # The budget is kinetic + gravitational energy at entry: each particle at most
        # MAX_SPEED fast and a box diagonal above, or one radius below, its lowest centre.
        weight = n_total * m.mass * float(np.linalg.norm(m.gravity))
        most = n_total * m.mass * 0.5 * _validate.MAX_SPEED ** 2 + weight * float(np.linalg.norm(m.box_max - m.box_min))
        check("state/energy_budget", st.energy_budget, low=-weight * m.radius, high=most)
        super()._check_state()

    def _restore(self, backup) -> None:
        """Undo a failed step; the neighbour list is rebuilt from the restored state."""
        super()._restore(backup)
        self.workspace.built = False

    def _divergence(self) -> str | None:
        """Non-finite values, or kinetic + gravitational energy above ENERGY_BOUND (2) times the
        energy the particles entered with plus the energy of lifting each by one radius.

        Both contact models only remove energy (restitution <= 1, friction); a numerical
        instability grows it exponentially and crosses the bound within a few steps.
        """
        reason = super()._divergence()
        if reason is not None:
            return reason
        m = self.model
        n = int(self.state.active[0])
        kinetic, potential = _energies(self.state.positions, self.state.velocities, n, m.mass, m.gravity,
                                       m.potential_offset)
        slack = n * m.mass * float(np.linalg.norm(m.gravity)) * m.radius
        # A negative budget only means particles entered overlapping a wall (below the lowest
        # reachable centre); pushed out they are back at >= 0, which the slack covers.
        bound = ENERGY_BOUND * max(float(self.state.energy_budget[0]), 0.0) + slack
        if kinetic + potential > bound:
            return (f"kinetic + gravitational energy {kinetic + potential:.6g} J exceeds the bound "
                    f"{bound:.6g} J ({ENERGY_BOUND:g} x the {self.state.energy_budget[0]:.6g} J the "
                    "particles entered with, plus one radius of lift each)")
        return None

    def energy(self) -> dict[str, float]:
        """Energies in J: kinetic, potential (gravity above the lowest reachable centre, plus the
        DEM springs' 1/2 k overlap^2), total; also ``gravitational`` and ``elastic`` alone."""
        m = self.model
        n = int(self.state.active[0])
        kinetic, gravitational = _energies(self.state.positions, self.state.velocities, n, m.mass,
                                           m.gravity, m.potential_offset)
        elastic = 0.0
        if m.contact_model == "dem":
            pair, obstacle = self._overlaps()
            elastic = 0.5 * m.stiffness * (float(np.sum(pair ** 2)) + float(np.sum(obstacle ** 2)))
        potential = gravitational + elastic
        return {"kinetic": kinetic, "potential": potential, "total": kinetic + potential,
                "gravitational": gravitational, "elastic": elastic}

    def draw(self) -> DrawList:
        """The box (wire), the two cylinders, the emitter, and the particles coloured by speed
        (blue at rest to red at the speed of a fall through the whole box)."""
        m = self.model
        speed = np.linalg.norm(self.velocities, axis=1)
        fastest = math.sqrt(2.0 * max(float(np.linalg.norm(m.gravity)), 1e-9) * float(m.box_max[1] - m.box_min[1]))
        ratio = np.clip(speed / fastest, 0.0, 1.0)[:, None]
        slow, fast = np.array([0.15, 0.35, 0.9]), np.array([0.95, 0.25, 0.1])
        colors = slow + ratio * (fast - slow)
        return DrawList(
            spheres=[Spheres(self.positions, m.radius, colors),
                     Spheres(m.emitter_center[None, :], np.array([m.emitter_radius]), np.array([[0.7, 0.7, 0.7]]))],
            capsules=[Capsules(m.capsules[:, 0:3], m.capsules[:, 3:6], m.capsules[:, 6])],
            boxes=[Boxes(m.box_min[None, :], m.box_max[None, :], wire=True)])

    # --- Granular specifics -------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """(n, 3) view of the emitted particles' positions (m), in slot order: row k is particle
        ``state.ids[k]`` ("pbd" renumbers the slots in space order every RENUMBER_STEPS steps)."""
        return self.state.positions[: int(self.state.active[0])]

    @property
    def velocities(self) -> np.ndarray:
        """(n, 3) view of the emitted particles' velocities (m/s), in slot order (``positions``)."""
        return self.state.velocities[: int(self.state.active[0])]

    @property
    def critical_dt(self) -> float:
        """The DEM critical substep pi sqrt(m/k) (s)."""
        return self.model.critical_dt

    @property
    def emitter_rate(self) -> float:
        """Particles per second; setting it takes effect at the next step."""
        return float(self.state.emitter_rate[0])

    @emitter_rate.setter
    def emitter_rate(self, value: float) -> None:
        self.state.emitter_rate[0] = _validate.number("emitter_rate", value, low=0.0, high=1.0e6)

    def place(self, positions, velocities=None) -> None:
        """Replace the particles by ``positions`` (n, 3) m and ``velocities`` (n, 3) m/s, n <= N.

        The remaining slots stay free for the emitter.  Positions must lie in the box; the
        integrator history and the neighbour list restart, and the energy budget of the
        divergence bound becomes the new particles' energy.
        """
        m = self.model
        positions = _validate.points("positions", positions)
        n = positions.shape[0]
        if n > m.n_particles:
            raise ConfigError(f"positions must have at most n_particles = {m.n_particles} rows (got {n})")
        velocities = np.zeros((n, 3)) if velocities is None else _validate.points(
            "velocities", velocities, rows=n, max_abs=_validate.MAX_SPEED)
        if np.any(positions < m.box_min) or np.any(positions > m.box_max):
            raise ConfigError(f"positions must lie inside the box {m.box_min.tolist()} .. {m.box_max.tolist()}")
        state = self.state
        state.positions[:] = parking_positions(m, m.n_particles)
        state.positions[:n] = positions
        state.velocities[:] = 0.0
        state.velocities[:n] = velocities
        state.active[0] = n
        state.work[:] = 0.0
        state.integrator_steps[0] = 0
        state.neighbours_valid[0] = 0
        state.asleep[:] = 0
        state.slow_seconds[:] = 0.0
        state.rest_positions[:] = state.positions
        state.anchor_partners[:] = -1
        state.anchors[:] = 0.0
        state.ids[:] = np.arange(m.n_particles)
        state.steps_since_renumbering[0] = 0
        np.copyto(state.reference_positions, state.positions)
        self.workspace.built = False
        kinetic, potential = _energies(state.positions, state.velocities, n, m.mass, m.gravity,
                                       m.potential_offset)
        state.energy_budget[0] = kinetic + potential

    def penetrations(self) -> dict[str, float]:
        """Deepest overlap (m, 0 if none) between particles and of particles into the walls
        (outside the box), the cylinders and the emitter, at the current state."""
        pair, obstacle = self._overlaps()
        deepest = obstacle.max(axis=0) if obstacle.shape[0] else np.zeros(N_OBSTACLES)
        return {"particles": float(pair.max()) if pair.size else 0.0, "walls": float(deepest[_CONTAINER]),
                "cylinders": float(deepest[1:_EMITTER].max()), "emitter": float(deepest[_EMITTER])}

    def _overlaps(self) -> tuple[np.ndarray, np.ndarray]:
        """Overlap (m) of every touching particle pair (M,) and of each particle with each
        obstacle (n, 4), from a fresh physim.grid.pairs search."""
        from ..grid import pairs

        m = self.model
        x = self.positions
        touching = pairs(x, 2.0 * m.radius) if x.shape[0] > 1 else np.zeros((0, 2), dtype=np.int64)
        pair = 2.0 * m.radius - np.linalg.norm(x[touching[:, 0]] - x[touching[:, 1]], axis=1)
        obstacle = np.zeros((x.shape[0], N_OBSTACLES))
        _obstacle_depths(x, x.shape[0], m.radius, *obstacle_args(m), obstacle)
        return pair, obstacle
