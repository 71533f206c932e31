"""Granular scene: containment, restitution, friction, settling, angle of repose, momentum,
DEM stability, determinism, checkpoints and parameter checks.

Every geometric check below is computed here with NumPy from the thesis's geometry (typed in
again, not read from the scene) and physim.grid.pairs, never by the scene's own measurements.
"""

from __future__ import annotations

import json
import math
import textwrap

import numpy as np
import pytest

from physim import ConfigError, SimulationDiverged
from physim.grid import pairs
from physim.scenes import Granular
from physim.scenes.granular import CONTACT_POINTS, HOLD_SLACK, RENUMBER_STEPS, Workspace, _renumber, _surrounded

from _threads import output_with_threads

DT = 1.0 / 60.0
G = 9.81
BOX_MIN = np.array([-2.0, 0.0, -2.0])
BOX_MAX = np.array([2.0, 4.0, 2.0])
CYLINDERS = [(np.array([-1.0, 1.2, 0.0]), np.array([1.0, 1.2, 0.0])),
             (np.array([0.0, 2.2, -0.9]), np.array([0.0, 2.2, 0.9]))]
CYLINDER_RADIUS = 0.2
EMITTER = np.array([0.0, 3.5, 0.0])
EMITTER_RADIUS = 0.15


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """Run the physics on one thread: results do not depend on the thread count (the
    determinism test checks that in subprocesses), and a busy machine slows parallel
    launches by orders of magnitude."""
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(threads)


def deepest_penetrations(x: np.ndarray, r: float) -> dict[str, float]:
    """Deepest penetration (m, <= 0 if none) into the walls, cylinders, emitter and other particles."""
    walls = np.maximum(BOX_MIN + r - x, x - (BOX_MAX - r)).max()
    cylinders = -np.inf
    for a, b in CYLINDERS:
        t = np.clip((x - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        distance = np.linalg.norm(x - (a + t[:, None] * (b - a)), axis=1)
        cylinders = max(cylinders, (CYLINDER_RADIUS + r - distance).max())
    emitter = (EMITTER_RADIUS + r - np.linalg.norm(x - EMITTER, axis=1)).max()
    touching = pairs(x, 2.0 * r)
    gaps = np.linalg.norm(x[touching[:, 0]] - x[touching[:, 1]], axis=1)
    particles = (2.0 * r - gaps).max() if len(touching) else 0.0
    return {"walls": float(walls), "cylinders": float(cylinders), "emitter": float(emitter),
            "particles": float(particles)}


def assert_pour_contained(n_particles: int, seconds: float) -> None:
    """Pour ``n_particles`` for ``seconds``: after every step no particle is outside the box and
    none penetrates a wall, cylinder, the emitter or another particle by more than 2% of r, and
    the neighbour row of every awake particle lists every particle it touches (the stream lands
    at up to 8 m/s, where a substep travels 1.4 skin/2)."""
    scene = Granular(n_particles=n_particles)
    r = scene.model.radius
    worst = dict.fromkeys(("walls", "cylinders", "emitter", "particles"), -np.inf)
    workspace = scene.workspace
    for _ in range(int(seconds / DT)):
        scene.step(DT)
        x = scene.positions
        assert np.all((x > BOX_MIN) & (x < BOX_MAX)), "a particle left the box"
        awake = scene.state.asleep[:x.shape[0]] == 0
        for i, j in pairs(x, 2.0 * r):
            for a, b in ((i, j), (j, i)):
                assert not awake[a] or b in workspace.neighbours[a, :workspace.neighbour_counts[a]], \
                    f"particles {a} and {b} touch but {b} is not in {a}'s neighbour row"
        for name, depth in deepest_penetrations(x, r).items():
            worst[name] = max(worst[name], depth)
    assert scene.positions.shape[0] == n_particles, "the emitter released every particle"
    for name, depth in worst.items():
        assert depth <= 0.02 * r, f"{name} penetrated by {depth / r:.2%} of the radius"


def test_pouring_600_particles_stays_contained():
    # CI size: the stream lands on both cylinders and builds a pile on the floor in 6 s.
    assert_pour_contained(600, 6.0)


@pytest.mark.slow
def test_pouring_2000_particles_for_20_seconds_stays_contained():
    assert_pour_contained(2000, 20.0)


def drop_rebound(model: str, restitution: float, **options) -> float:
    """Height (m) the lowest point of a particle dropped from 1 m above the floor bounces back to."""
    scene = Granular(n_particles=1, model=model, restitution=restitution, friction=0.0, emitter_rate=0.0,
                     **options)
    r = scene.model.radius
    scene.place([[0.5, r + 1.0, 1.0]])
    apex, bounced = 0.0, False
    for _ in range(int(1.5 / DT)):
        scene.step(DT)
        bounced = bounced or scene.velocities[0, 1] > 0.0
        if bounced:
            apex = max(apex, scene.positions[0, 1] - r)
            if scene.velocities[0, 1] < 0.0:
                break
    return apex


@pytest.mark.parametrize("restitution", [0.5, 0.9])
@pytest.mark.parametrize("model, options", [
    ("pbd", {}),
    # Coarse substeps (h = 4.2 ms, ~1.8 cm per substep at impact): a bounce timed from the end of
    # the substep instead of the impact errs by up to (1 + e) g h / 2 in velocity (-2.1% here).
    ("pbd", {"substeps": 4}),
    # A stiff spring (contact time 0.36 ms) so gravity does not act noticeably during the
    # contact, resolved by ~65 substeps: the test is of the force law, not of its resolution.
    ("dem", {"integrator": "ab2", "stiffness": 1e8, "substeps": 3000}),
])
def test_rebound_height_is_restitution_squared(model, options, restitution):
    apex = drop_rebound(model, restitution, **options)
    assert apex == pytest.approx(restitution ** 2 * 1.0, rel=0.02)


@pytest.mark.parametrize("degrees, held_in", [
    ((0.0, 120.0, 240.0), True),  # a pocket of three
    ((0.0, 180.0), True),  # a groove between two contacts on opposite sides
    ((0.0, 175.0), True),  # nearly opposite: within the slack
    ((0.0, 160.0), False),  # both on one side: it rolls off to the other
    ((0.0, 50.0, 100.0, 150.0), False),  # a perch on a flank, every contact downhill
    ((0.0, 90.0, 185.0), True),  # the widest gap 175 degrees
    ((30.0,), False),
])
def test_friction_holds_a_particle_only_if_its_contacts_leave_no_open_side(degrees, held_in):
    # The contacts' directions seen from above, turned by an arbitrary angle and scaled: a gap
    # wider than 180 + HOLD_SLACK degrees between neighbouring directions is a side to roll off to.
    angles = np.radians(np.array(degrees) + 37.0)
    points = np.zeros((1, CONTACT_POINTS, 2))
    points[0, :len(degrees)] = 0.07 * np.column_stack([np.cos(angles), np.sin(angles)])
    gaps = np.diff(np.sort(np.append(np.array(degrees) % 360.0, min(degrees) + 360.0)))
    assert (gaps.max() <= 180.0 + HOLD_SLACK) == held_in  # the table above, checked by angles
    slack = math.radians(HOLD_SLACK)
    assert _surrounded(0, points, len(degrees), -math.cos(slack), math.sin(slack)) == held_in


@pytest.mark.parametrize("model", ["pbd", "dem"])
def test_sliding_particle_stops_after_v2_over_2_mu_g(model):
    mu, speed = 0.3, 2.0
    scene = Granular(n_particles=1, model=model, friction=mu, restitution=0.0, emitter_rate=0.0)
    r = scene.model.radius
    start = np.array([-1.0, r, 1.0])
    scene.place([start], [[speed, 0.0, 0.0]])
    for _ in range(int(1.0 / DT)):  # the stop takes v / (mu g) = 0.68 s
        scene.step(DT)
    distance = scene.positions[0, 0] - start[0]
    assert abs(scene.velocities[0, 0]) < 1e-3
    assert distance == pytest.approx(speed ** 2 / (2.0 * mu * G), rel=0.03)


def settle(n_particles: int, friction: float, settle_seconds: float, stay_seconds: float):
    """A prefilled block after ``settle_seconds``, and the kinetic energy per particle (J) of
    every step of the following ``stay_seconds``."""
    scene = Granular(n_particles=n_particles, prefill=True, friction=friction)
    for _ in range(int(settle_seconds / DT)):
        scene.step(DT)
    energies = []
    for _ in range(int(stay_seconds / DT)):
        scene.step(DT)
        energies.append(scene.energy()["kinetic"] / n_particles)
    return scene, np.array(energies)


def assert_at_rest(scene, energies) -> None:
    """At rest: the kinetic energy per particle stayed below 1e-4 J in every step of the window."""
    assert energies.max() < 1e-4, f"kinetic energy per particle reached {energies.max():.3g} J"


def test_prefilled_block_of_800_comes_to_rest_and_stays():
    # CI size of the 4000-particle test below (same fact, a lower block).
    assert_at_rest(*settle(800, 0.1, 4.0, 1.0))


@pytest.mark.slow
@pytest.mark.parametrize("friction", [0.1, 0.5])
def test_prefilled_block_of_4000_comes_to_rest_and_stays(friction):
    # mu = 0.5 holds a steeper pile whose flanks could creep and avalanche for a long time:
    # the window is five seconds long to show that they do not.
    assert_at_rest(*settle(4000, friction, 5.0, 5.0))


def by_particle(scene: Granular, array: np.ndarray) -> np.ndarray:
    """The emitted particles' rows of a state array in particle order (row p: particle p), not
    in the slot order the scene renumbers every RENUMBER_STEPS steps."""
    n = scene.positions.shape[0]
    ordered = np.empty_like(array[:n])
    ordered[scene.state.ids[:n]] = array[:n]
    return ordered


def test_sleeping_pile_stays_put_and_wakes_where_a_falling_particle_hits_it():
    scene, _ = settle(800, 0.1, 4.0, 0.0)
    state, r = scene.state, scene.model.radius
    asleep = by_particle(scene, state.asleep).astype(bool)
    assert asleep.mean() > 0.5, "most of the settled pile sleeps"
    # Lift the highest particle 0.5 m straight up and let it fall back onto the sleeping pile.
    slot = int(np.argmax(scene.positions[:, 1]))
    top = int(state.ids[slot])
    state.positions[slot, 1] += 0.5
    state.velocities[slot] = 0.0
    state.asleep[slot] = 0
    state.neighbours_valid[0] = 0
    start = by_particle(scene, scene.positions)
    asleep[top] = False
    slept_throughout = asleep.copy()
    for _ in range(int(1.0 / DT)):  # followed by id: the scene may renumber the slots on the way
        scene.step(DT)
        slept_throughout &= by_particle(scene, state.asleep).astype(bool)
        depths = deepest_penetrations(scene.positions, r)
        assert max(depths.values()) <= 0.02 * r, f"penetration {depths}"
    x = by_particle(scene, scene.positions)
    woken = asleep & ~slept_throughout
    assert woken.sum() >= 3, "the particles it hit woke up"
    assert np.abs(x[woken] - start[woken]).max() > 1e-4, "and moved"
    assert np.array_equal(x[slept_throughout], start[slept_throughout]), "sleepers do not move"
    assert x[top, 1] > start[top, 1] - 0.5 - r, "it landed on the pile, not through it"


def test_renumbering_keeps_every_particle_and_orders_the_slots_in_space():
    scene = Granular(n_particles=600, prefill=True)
    scene.place(np.random.default_rng(3).permutation(scene.positions))  # the block, numbered at random
    for _ in range(RENUMBER_STEPS + 10):  # renumbered once while it settles
        scene.step(DT)
    state, n = scene.state, scene.positions.shape[0]
    assert np.array_equal(np.sort(state.ids[:n]), np.arange(n)) and not np.array_equal(state.ids[:n], np.arange(n))
    held = state.anchor_partners[:n] >= 0
    assert held.sum() > 100, "the block sticks: anchors to carry over"
    names = ("positions", "velocities", "reference_positions", "asleep", "slow_seconds", "rest_positions", "anchors")

    def partner_ids():  # the particle each anchor holds on to, -1 for a free anchor
        partners = state.anchor_partners[:n]
        return by_particle(scene, np.where(partners >= 0, state.ids[partners], -1))

    before = {name: by_particle(scene, getattr(state, name)) for name in names}
    partners_before = partner_ids()
    _renumber(state, scene.workspace)
    for name in names:  # no particle moved or changed: only the slots that hold them did
        assert np.array_equal(by_particle(scene, getattr(state, name)), before[name]), name
    assert np.array_equal(partner_ids(), partners_before), "every anchor holds on to the same particle"
    grid = scene.workspace.grid  # slots in the order of the rebuild positions' cells, x first
    cells = np.floor((state.reference_positions[:n] - grid.origin) / grid.cell_size).astype(np.int64)
    assert np.all(np.diff(cells[:, 0]) >= 0), "slabs along x"
    halves = np.array_split(state.positions[:n, 0], 2)
    assert halves[0].max() <= halves[1].min() + grid.cell_size, "each half of the slots holds one side of the box"
    for _ in range(RENUMBER_STEPS):  # and the scene steps on from the renumbered state
        scene.step(DT)
    assert max(scene.penetrations().values()) <= 0.02 * scene.model.radius


def angle_of_repose_degrees(x: np.ndarray) -> float:
    """Slope of the pile's surface: the top heights in rings around the centre, fitted linearly
    where the surface falls from 80% to 20% of its height."""
    distance = np.hypot(x[:, 0], x[:, 2])
    edges = np.arange(0.0, distance.max() + 0.1, 0.1)
    ring = np.digitize(distance, edges)
    centres, heights = [], []
    for k in np.unique(ring):
        inside = ring == k
        if inside.sum() >= 5:
            centres.append(distance[inside].mean())
            heights.append(np.percentile(x[inside, 1], 95))
    centres, heights = np.array(centres), np.array(heights)
    top, bottom = heights.max(), heights.min()
    flank = (heights < bottom + 0.8 * (top - bottom)) & (heights > bottom + 0.2 * (top - bottom))
    slope = np.polyfit(centres[flank], heights[flank], 1)[0]
    return math.degrees(math.atan(-slope))


@pytest.mark.slow
def test_angle_of_repose_rises_with_friction():
    steep = angle_of_repose_degrees(settle(4000, 0.5, 4.0, 0.0)[0].positions)
    shallow = angle_of_repose_degrees(settle(4000, 0.1, 4.0, 0.0)[0].positions)
    assert steep > shallow + 5.0, f"mu=0.5: {steep:.1f} deg, mu=0.1: {shallow:.1f} deg"


def test_dem_clouds_colliding_without_gravity_keep_momentum():
    rng = np.random.default_rng(3)
    scene = Granular(n_particles=128, model="dem", gravity=(0.0, 0.0, 0.0), emitter_rate=0.0,
                     restitution=0.5, friction=0.4)
    r = scene.model.radius
    lattice = np.array([[a, b, c] for a in range(4) for b in range(4) for c in range(4)], dtype=float) * 2.2 * r
    left = lattice + np.array([0.3, 3.0, 1.0]) + rng.uniform(-0.1 * r, 0.1 * r, lattice.shape)
    right = lattice + np.array([1.0, 3.0, 1.05]) + rng.uniform(-0.1 * r, 0.1 * r, lattice.shape)
    velocities = np.concatenate([np.tile([1.5, 0.2, 0.0], (64, 1)), np.tile([-1.0, 0.0, 0.1], (64, 1))])
    scene.place(np.concatenate([left, right]), velocities)
    initial = scene.velocities.sum(axis=0) * scene.model.mass
    collided = False
    for _ in range(30):
        scene.step(DT)
        collided = collided or len(pairs(scene.positions, 2.0 * r)) > 0
    x = scene.positions
    assert collided
    assert np.all((x > BOX_MIN + r) & (x < BOX_MAX - r)), "a particle reached a wall"
    assert deepest_penetrations(x, r)["cylinders"] < 0 and deepest_penetrations(x, r)["emitter"] < 0
    final = scene.velocities.sum(axis=0) * scene.model.mass
    assert np.linalg.norm(final - initial) <= 1e-9 * np.linalg.norm(initial)


def test_dem_substep_above_critical_time_step_is_refused():
    scene = Granular(n_particles=50, model="dem", integrator="euler", prefill=True, substeps=4)
    assert DT / 4 > scene.critical_dt == pytest.approx(math.pi * math.sqrt(scene.model.mass / 1e6))
    before = scene.state_digest()
    with pytest.raises(ConfigError, match="dt_crit"):
        scene.step(DT)
    assert scene.state_digest() == before


def test_dem_explicit_euler_below_critical_time_step_explodes_detectably():
    scene = Granular(n_particles=200, model="dem", integrator="euler", prefill=True, restitution=0.9)
    substeps = math.ceil(DT / scene.critical_dt)  # just below dt_crit: still unstable for Euler
    scene = Granular(n_particles=200, model="dem", integrator="euler", prefill=True, restitution=0.9,
                     substeps=substeps)
    with pytest.raises(SimulationDiverged):
        for _ in range(600):
            scene.step(DT)
    assert np.all(np.isfinite(scene.state.positions)), "the last good state stays readable"


@pytest.mark.parametrize("model", ["pbd", "dem"])
def test_particle_flung_beyond_the_grid_is_a_divergence_and_the_state_is_kept(model):
    # 1e30 m/s, as a blown-up step would give: the refresh's rebuild position x + h v / 2 lies
    # beyond the neighbour grid's reach; that is a divergence, not a configuration error, and
    # the state stays as it was before the step (formerly a ConfigError left it half-stepped).
    scene = Granular(n_particles=300, model=model, prefill=True)
    scene.step(DT)
    scene.state.velocities[5] = 1e30
    before = scene.state_digest()
    with pytest.raises(SimulationDiverged, match="grid"):
        scene.step(DT)
    assert scene.state_digest() == before and scene.steps == 1
    scene.state.velocities[5] = 0.0
    scene.step(DT)  # the scene goes on from the restored state
    assert scene.steps == 2 and np.all(np.isfinite(scene.state.positions))



DETERMINISM_SCRIPT = textwrap.dedent("""
    import json
    from physim.scenes import granular
    granular.PARALLEL_THRESHOLD = 0       # run the parallel kernels at every size
    digests = {}
    scene = granular.Granular(n_particles=300, emitter_rate=100.0, substeps=1, iterations=1)
    for _ in range(600):
        scene.step(1 / 60)
    digests["pbd"] = scene.state_digest()
    scene = granular.Granular(n_particles=100, model="dem", prefill=True, substeps=2, stiffness=5e3)
    for _ in range(600):
        scene.step(1 / 60)
    digests["dem"] = scene.state_digest()
    print(json.dumps(digests))
""")


def test_same_seed_gives_bitwise_same_state_for_one_and_two_threads():
    results = []
    for threads in (1, 2):
        output = output_with_threads(DETERMINISM_SCRIPT, threads)
        results.append(json.loads(output.strip().splitlines()[-1]))
    assert results[0] == results[1]


@pytest.mark.parametrize("options", [{"model": "pbd"}, {"model": "dem", "integrator": "ab2", "substeps": 20,
                                                         "stiffness": 2e5}])
def test_save_load_step_is_bitwise_continuous(tmp_path, options):
    scene = Granular(n_particles=300, emitter_rate=400.0, **options)
    for _ in range(40):
        scene.step(DT)
    scene.emitter_rate = 120.0
    path = tmp_path / "granular.npz"
    scene.save(path)
    for _ in range(40):
        scene.step(DT)
    loaded = Granular.load(path)
    assert loaded.emitter_rate == 120.0
    for _ in range(40):
        loaded.step(DT)
    assert loaded.state_digest() == scene.state_digest()
    assert loaded.steps == scene.steps and loaded.time == scene.time
    assert loaded.workspace.neighbours.shape[1] <= max(Workspace.CAPACITY, int(loaded.workspace.neighbour_counts.max()))


def test_neighbour_rows_are_the_pairs_within_the_cutoff_at_the_rebuild_positions():
    # The rows are refreshed only where particles moved past skin/2 (and scanned on waking):
    # every awake row must still hold exactly the particles closer than 2 r + skin there.
    scene = Granular(n_particles=400, emitter_rate=300.0)
    r, skin = scene.model.radius, scene.model.skin
    for step in range(150):
        scene.step(DT)
        if step % 30 != 29:
            continue
        n = scene.positions.shape[0]
        reference = scene.state.reference_positions[:n]
        distances = np.linalg.norm(reference[:, None, :] - reference[None, :, :], axis=2)
        workspace = scene.workspace
        for i in np.flatnonzero(scene.state.asleep[:n] == 0):
            expected = set(np.flatnonzero((distances[i] < 2.0 * r + skin) & (np.arange(n) != i)).tolist())
            assert set(workspace.neighbours[i, :workspace.neighbour_counts[i]].tolist()) == expected
        # the rows are as wide as the densest row needs, not one column per particle (a row
        # scanned at a new particle's parking place once listed every parked particle)
        assert workspace.neighbours.shape[1] <= max(Workspace.CAPACITY, int(workspace.neighbour_counts[:n].max()))


def test_narrow_first_neighbour_rows_widen_without_changing_the_result(monkeypatch):
    # Rows that start too narrow must widen wherever a refresh needs more columns (inside the
    # substeps and between them) and give bitwise the run of wide rows.  The particles start
    # as layers 2.6 r apart, each shifted by 1.3 r: no pair is a candidate (2.5 r) until the
    # layers land and nest into each other.
    r = 0.05
    spacing = 2.6 * r
    sides = 1.2 + np.arange(6) * spacing
    layers = [np.stack(np.meshgrid(sides + 0.5 * spacing * (k % 2), [0.1 + k * spacing],
                                   sides + 0.5 * spacing * (k % 2), indexing="ij"), -1).reshape(-1, 3)
              for k in range(9)]
    points = np.concatenate(layers)[:300]
    digests = []
    for capacity in (Workspace.CAPACITY, 2):
        monkeypatch.setattr(Workspace, "CAPACITY", capacity)
        scene = Granular(n_particles=300, radius=r, emitter_rate=0.0)
        scene.place(points)
        for _ in range(60):
            scene.step(DT)
        digests.append(scene.state_digest())
    assert scene.workspace.neighbours.shape[1] > 2
    assert digests[0] == digests[1]


def test_non_finite_state_is_named_by_its_array_even_after_an_empty_one():
    scene = Granular(n_particles=50, prefill=True)  # "pbd": the integrator history is empty
    assert scene.state.work.size == 0 and scene._divergence() is None
    scene.state.slow_seconds[7] = np.nan
    assert scene._divergence() == "slow_seconds is not finite (flat index 7)"


def test_emitter_rate_change_takes_effect_next_step():
    scene = Granular(n_particles=500, emitter_rate=60.0)
    for _ in range(60):
        scene.step(DT)
    emitted = scene.positions.shape[0]
    assert emitted == pytest.approx(60, abs=2)
    scene.emitter_rate = 0.0
    for _ in range(30):
        scene.step(DT)
    assert scene.positions.shape[0] == emitted
    scene.emitter_rate = 120.0
    for _ in range(60):
        scene.step(DT)
    assert scene.positions.shape[0] - emitted == pytest.approx(120, abs=2)


def test_prefill_is_a_jittered_block_without_overlaps():
    scene = Granular(n_particles=4000, prefill=True)
    x, r = scene.positions, scene.model.radius
    assert x.shape == (4000, 3)
    depths = deepest_penetrations(x, r)
    assert depths["walls"] < 0 and depths["cylinders"] < 0 and depths["emitter"] < 0
    assert len(pairs(x, 2.0 * r)) == 0
    assert np.ptp(x[:, 0]) < 0.8 * (BOX_MAX - BOX_MIN)[0], "a block, not the whole floor"


def test_draw_lists_box_cylinders_emitter_and_particles_coloured_by_speed():
    scene = Granular(n_particles=100, emitter_rate=600.0)
    for _ in range(20):
        scene.step(DT)
    drawing = scene.draw()
    particles = drawing.spheres[0]
    assert particles.centers.shape == (scene.positions.shape[0], 3)
    assert particles.colors.shape == particles.centers.shape
    assert np.all((particles.colors >= 0) & (particles.colors <= 1))
    speeds = np.linalg.norm(scene.velocities, axis=1)
    fastest, slowest = np.argmax(speeds), np.argmin(speeds)
    assert particles.colors[fastest, 0] > particles.colors[slowest, 0]  # redder when faster
    assert drawing.capsules[0].p0.shape == (2, 3) and np.allclose(drawing.capsules[0].radii, 0.2)
    assert np.allclose(drawing.spheres[1].centers, [EMITTER]) and drawing.boxes[0].wire
    assert np.allclose(drawing.boxes[0].min, [BOX_MIN]) and np.allclose(drawing.boxes[0].max, [BOX_MAX])


def test_energy_is_kinetic_plus_potential():
    scene = Granular(n_particles=1, emitter_rate=0.0, friction=0.0)
    r = scene.model.radius
    scene.place([[0.0, r + 0.5, 1.0]], [[1.0, 0.0, 0.0]])
    energy = scene.energy()
    mass = scene.model.mass
    assert energy["kinetic"] == pytest.approx(0.5 * mass)
    assert energy["potential"] == pytest.approx(mass * G * 0.5)
    assert energy["total"] == pytest.approx(energy["kinetic"] + energy["potential"])


@pytest.mark.parametrize("name, value", [
    ("n_particles", 0), ("n_particles", 2.5), ("radius", -0.05), ("radius", float("nan")),
    ("density", 0.0), ("emitter_rate", -1.0), ("emitter_speed", -1.0), ("restitution", 1.5),
    ("friction", -0.1), ("static_friction", -1.0), ("model", "sph"), ("integrator", "leapfrog"),
    ("substeps", 0), ("iterations", 0), ("stiffness", 0.0), ("gravity", (0.0, 1.0)), ("prefill", "yes"),
    ("seed", -1),
])
def test_bad_parameters_raise_config_error_naming_them(name, value):
    with pytest.raises(ConfigError, match=name):
        Granular(**{name: value})


def test_prefill_that_does_not_fit_and_bad_placements_raise_config_error():
    with pytest.raises(ConfigError, match="n_particles"):
        Granular(n_particles=200_000, prefill=True)
    scene = Granular(n_particles=2)
    with pytest.raises(ConfigError, match="positions"):
        scene.place([[0.0, 5.0, 0.0]])
    with pytest.raises(ConfigError, match="positions"):
        scene.place(np.zeros((3, 3)) + 1.0)
    with pytest.raises(ConfigError, match="emitter_rate"):
        scene.emitter_rate = -5.0
