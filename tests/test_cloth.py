"""Cloth scene: statics, strain, self-collision, contacts, stability, determinism, checkpoints."""

import math

import numba
import numpy as np
import pytest

from physim import ConfigError, SimulationDiverged, grid
from physim.scenes import Cloth
from physim.scenes.cloth import KINDS

from _threads import output_with_threads

FRAME = 1.0 / 60.0


def stretch_strain(scene):
    """Largest relative stretch of the grid edges (stretch constraints), from the positions."""
    model, x = scene.model, scene.positions
    edges = model.pairs[model.kinds == KINDS.index("stretch")]
    lengths = np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)
    return float(np.max(lengths / scene.params["spacing"] - 1.0))


# ----------------------------------------------------------------------------------------------
# Statics
# ----------------------------------------------------------------------------------------------

def catenary_parameter(length, half_span):
    """a with 2 a sinh(half_span / a) = length, by bisection (the rope is longer than the span)."""
    low, high = 1e-3, 1e3
    for _ in range(200):
        a = math.sqrt(low * high)
        if 2.0 * a * math.sinh(half_span / a) > length:
            low = a
        else:
            high = a
    return a


def test_rope_pinned_at_both_ends_hangs_as_the_catenary_of_its_length():
    length, n = 2.5, 41
    rope = Cloth(nx=n, ny=1, spacing=length / (n - 1), layout="sheet", pinned="corners", ground=False,
                 air_density=0.0, compliance=[0.0, 0.0, 1e3], linear_damping=3.0, self_collision=False,
                 sheet_height=2.0)
    rope.positions[:, 0] = np.linspace(-1.0, 1.0, n)  # ends 2 m apart, the rope 0.5 m longer than the span
    for _ in range(480):
        rope.step(FRAME)
    a = catenary_parameter(length, 1.0)
    x, y = rope.positions[:, 0], rope.positions[:, 1]
    expected = 2.0 + a * np.cosh(x / a) - a * np.cosh(1.0 / a)
    assert 2.0 - y.min() > 0.5  # it really sags (about 0.6 m)
    assert np.max(np.abs(y - expected)) < 0.01 * 2.0
    assert np.max(np.abs(rope.positions[:, 2])) < 1e-9  # stays in its plane


# ----------------------------------------------------------------------------------------------
# The default flag: strain, contacts, soak
# ----------------------------------------------------------------------------------------------

def assert_outside_pole_and_above_ground(scene):
    free = scene.model.inv_mass > 0.0
    x = scene.positions[free]
    assert x[:, 1].min() >= 0.0, "a vertex is below the ground"
    radial = np.hypot(x[:, 0], x[:, 2])
    inside = (radial < scene.params["pole_radius"]) & (x[:, 1] <= scene.params["pole_height"])
    assert not inside.any(), "a vertex is inside the pole"


def test_default_flag_flaps_without_stretching_or_entering_pole_and_ground():
    flag = Cloth()
    tip = flag.params["nx"] - 1  # top row, free end
    tip_z = []
    for frame in range(600):
        flag.step(FRAME)
        assert_outside_pole_and_above_ground(flag)
        tip_z.append(flag.positions[tip, 2])
    assert flag.time == pytest.approx(10.0)
    assert stretch_strain(flag) < 0.01
    # it flaps: the free corner keeps swinging across the wind by tens of centimetres
    late = np.array(tip_z[300:])
    assert late.max() - late.min() > 0.2
    assert np.count_nonzero(np.diff(np.sign(late - late.mean()))) >= 4


def soak(seconds):
    flag = Cloth()
    strains, kinetic = [], []
    for frame in range(int(round(seconds * 60))):
        flag.step(FRAME)
        if frame % 15 == 0:
            strains.append(stretch_strain(flag))
            kinetic.append(flag.energy()["kinetic"])
    assert all(np.isfinite(flag.state.positions).ravel())
    assert_outside_pole_and_above_ground(flag)
    strains, kinetic = np.array(strains), np.array(kinetic)
    tenth = len(strains) // 10
    # bounded energy: the wind keeps feeding it, the drag takes it out; no growth after the start
    assert kinetic[-tenth:].max() < 3.0 * kinetic[tenth:2 * tenth].max()
    # no creep: the stretch late in the run is no larger than early on
    assert np.median(strains[-tenth:]) < 1.5 * np.median(strains[tenth:2 * tenth]) + 1e-3
    assert np.median(strains[-tenth:]) < 0.01


def test_flapping_soak_one_minute():  # the CI-sized soak (issue: 60 s in CI, 10 min marked slow)
    soak(60.0)


@pytest.mark.slow
def test_flapping_soak_ten_minutes():
    soak(600.0)


def test_wind_is_settable_takes_effect_next_step_and_is_saved(tmp_path):
    calm = Cloth(wind=[0.0, 0.0, 0.0], gust_strength=0.0)
    windy = Cloth(wind=[0.0, 0.0, 0.0], gust_strength=0.0)
    windy.wind = [0.0, 0.0, 8.0]
    for _ in range(30):
        calm.step(FRAME)
        windy.step(FRAME)
    # the wind along +z blows the flag over to +z; without it the flag hangs in its plane
    assert windy.positions[:, 2].mean() > 0.5
    assert abs(calm.positions[:, 2].mean()) < 1e-6
    windy.save(tmp_path / "windy.npz")
    np.testing.assert_array_equal(Cloth.load(tmp_path / "windy.npz").wind, [0.0, 0.0, 8.0])
    with pytest.raises(ConfigError):
        windy.wind = [1.0, float("nan"), 0.0]


# ----------------------------------------------------------------------------------------------
# Self-collision
# ----------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _orientation(p, a, b, c):
    """det(b - a, c - a, p - a): zero when p lies in the plane of abc."""
    e1 = b - a
    e2 = c - a
    d = p - a
    return (e1[1] * e2[2] - e1[2] * e2[1]) * d[0] + (e1[2] * e2[0] - e1[0] * e2[2]) * d[1] + \
        (e1[0] * e2[1] - e1[1] * e2[0]) * d[2]


@numba.njit(cache=True)
def _inside(p, a, b, c):
    """Is p (in the plane of abc) inside the triangle, by the signs of the three sub-areas?"""
    n = np.cross(b - a, c - a)
    u = np.dot(np.cross(c - b, p - b), n)
    v = np.dot(np.cross(a - c, p - c), n)
    w = np.dot(np.cross(b - a, p - a), n)
    return (u >= 0.0 and v >= 0.0 and w >= 0.0) or (u <= 0.0 and v <= 0.0 and w <= 0.0)


@numba.njit(cache=True)
def count_crossings(before, after, triangles, samples):
    """Vertices that pass through a triangle they are not part of while every point moves linearly
    from ``before`` to ``after``: a sign change of the orientation with the vertex inside."""
    crossings = 0
    for t in range(triangles.shape[0]):
        ia, ib, ic = triangles[t, 0], triangles[t, 1], triangles[t, 2]
        low = np.minimum(np.minimum(np.minimum(before[ia], before[ib]), np.minimum(before[ic], after[ia])),
                         np.minimum(after[ib], after[ic]))
        high = np.maximum(np.maximum(np.maximum(before[ia], before[ib]), np.maximum(before[ic], after[ia])),
                          np.maximum(after[ib], after[ic]))
        for i in range(before.shape[0]):
            if i == ia or i == ib or i == ic:
                continue
            p0, p1 = before[i], after[i]
            if (min(p0[0], p1[0]) > high[0] or max(p0[0], p1[0]) < low[0] or min(p0[1], p1[1]) > high[1]
                    or max(p0[1], p1[1]) < low[1] or min(p0[2], p1[2]) > high[2] or max(p0[2], p1[2]) < low[2]):
                continue
            previous = _orientation(p0, before[ia], before[ib], before[ic])
            for k in range(1, samples + 1):
                s = k / samples
                p = p0 + s * (p1 - p0)
                a = before[ia] + s * (after[ia] - before[ia])
                b = before[ib] + s * (after[ib] - before[ib])
                c = before[ic] + s * (after[ic] - before[ic])
                current = _orientation(p, a, b, c)
                if (previous < 0.0) != (current < 0.0):
                    # bisect the sign change down to the crossing time, then test the triangle there
                    lo, hi = s - 1.0 / samples, s
                    for _ in range(40):
                        mid = 0.5 * (lo + hi)
                        value = _orientation(p0 + mid * (p1 - p0), before[ia] + mid * (after[ia] - before[ia]),
                                             before[ib] + mid * (after[ib] - before[ib]),
                                             before[ic] + mid * (after[ic] - before[ic]))
                        if (value < 0.0) == (previous < 0.0):
                            lo = mid
                        else:
                            hi = mid
                    mid = 0.5 * (lo + hi)
                    if _inside(p0 + mid * (p1 - p0), before[ia] + mid * (after[ia] - before[ia]),
                               before[ib] + mid * (after[ib] - before[ib]),
                               before[ic] + mid * (after[ic] - before[ic])):
                        crossings += 1
                previous = current
    return crossings


def test_crossing_check_sees_a_vertex_pass_through_a_triangle():
    triangle = np.array([[0, 1, 2]])
    before = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.2, 0.2, 0.5]])
    through = before.copy()
    through[3, 2] = -0.5
    beside = before.copy()
    beside[3] = [0.9, 0.9, -0.5]  # crosses the plane outside the triangle
    assert count_crossings(before, through, triangle, 8) == 1
    assert count_crossings(before, beside, triangle, 8) == 0


def drop_over_sphere(nx, frames, **extra):
    return Cloth(nx=nx, ny=nx, spacing=0.05, layout="sheet", pinned=None, sheet_height=0.75, air_density=0.0,
                 colliders=[{"type": "sphere", "center": [0.0, 0.3, 0.0], "radius": 0.3}], **extra)


def test_cloth_dropped_over_a_sphere_folds_without_passing_through_itself():
    sheet = drop_over_sphere(40, 0)
    thickness = sheet.params["thickness"]
    before = sheet.positions.copy()
    crossings = 0
    for _ in range(75):
        sheet.step(FRAME)
        crossings += count_crossings(before, sheet.positions, sheet.triangles, 8)
        before[:] = sheet.positions
    x = sheet.positions
    assert crossings == 0
    # it folded: the rim lies on the ground while the middle rests on the sphere
    assert x[:, 1].min() < 0.05 and x[:, 1].max() > 0.55
    near = grid.pairs(x, 0.8 * thickness)
    connected = {tuple(sorted(p)) for p in sheet.model.pairs.tolist()}
    far_apart = [tuple(p) for p in near.tolist() if tuple(p) not in connected]
    assert not far_apart, f"{len(far_apart)} non-adjacent pairs closer than 0.8 thickness"
    centre_distance = np.linalg.norm(x - [0.0, 0.3, 0.0], axis=1)
    assert centre_distance.min() >= 0.3


def test_neighbour_lists_grow_so_that_no_neighbour_is_ever_dropped():
    from physim.scenes.cloth import INITIAL_NEIGHBOURS, NeighbourLists

    x = np.random.default_rng(1).uniform(0.0, 0.3, size=(500, 3))  # ~80 points within 0.1 m of each
    lists = NeighbourLists(500, 0.05)
    lists.find(x, 0.1, 1)
    assert lists.counts.max() > INITIAL_NEIGHBOURS
    found = {(min(i, int(j)), max(i, int(j))) for i in range(500) for j in lists.neighbours[i, :lists.counts[i]]}
    assert found == {tuple(p) for p in grid.pairs(x, 0.1).tolist()}
    assert lists.counts.sum() == 2 * len(found)  # each pair in both lists, once


def test_colliders_keep_every_vertex_out_of_boxes_and_capsules():
    sheet = Cloth(nx=12, ny=12, spacing=0.1, layout="sheet", pinned=None, sheet_height=1.0, air_density=0.0,
                  colliders=[{"type": "box", "min": [-0.3, 0.0, -0.3], "max": [0.0, 0.5, 0.3]},
                             {"type": "capsule", "p0": [0.1, 0.3, -0.5], "p1": [0.4, 0.3, 0.5], "radius": 0.1}])
    for _ in range(90):
        sheet.step(FRAME)
        x = sheet.positions
        in_box = np.all((x > [-0.3, 0.0, -0.3]) & (x < [0.0, 0.5, 0.3]), axis=1)
        axis = np.array([0.3, 0.0, 1.0])
        s = np.clip(((x - [0.1, 0.3, -0.5]) @ axis) / (axis @ axis), 0.0, 1.0)
        capsule_distance = np.linalg.norm(x - ([0.1, 0.3, -0.5] + s[:, None] * axis), axis=1)
        assert not in_box.any() and capsule_distance.min() >= 0.1
    assert x[:, 1].max() > 0.45  # it rests on top of the shapes


# ----------------------------------------------------------------------------------------------
# Stability study (springs) and divergence
# ----------------------------------------------------------------------------------------------

def spring_sheet(integrator, substeps, stiffness=1000.0):
    """A small, lightly damped version of Warp's cloth benchmark: springs ke, kd = 1 N s/m, 0.1 kg
    particles 0.1 m apart, two corners pinned, falling from horizontal."""
    return Cloth(nx=8, ny=8, spacing=0.1, areal_density=10.0, model="springs", integrator=integrator,
                 substeps=substeps, stiffness=stiffness, damping=1.0, layout="sheet", pinned="corners",
                 ground=False, air_density=0.0, self_collision=False)


@pytest.mark.parametrize("threads", [1, 2])
def test_spring_accelerations_are_hooke_plus_dashpot_on_every_grid_spring(threads):
    """The row-by-row force pass against a plain per-spring sum over the grid's pairs."""
    from physim.scenes.cloth import grid_topology, spring_accelerations, spring_arguments

    stiffness, damping = [1000.0, 300.0, 50.0], [10.0, 3.0, 0.5]  # per kind: different on purpose
    cloth = Cloth(nx=64, ny=40, spacing=0.1, areal_density=10.0, model="springs", stiffness=stiffness,
                  damping=damping, layout="sheet", pinned="corners", ground=False, air_density=0.0,
                  self_collision=False)
    rest_positions = cloth.positions.copy()
    rng = np.random.default_rng(3)
    x = rest_positions + rng.normal(0.0, 0.01, rest_positions.shape)  # every spring stretched or compressed
    v = rng.normal(0.0, 0.5, rest_positions.shape)
    out = np.zeros_like(x)
    spring_accelerations(x, v, 0.0, out, *spring_arguments(cloth.model, cloth.state, threads))  # threads parts

    pairs, kinds, _ = grid_topology(64, 40)
    i, j = pairs[:, 0], pairs[:, 1]
    d = x[i] - x[j]
    length = np.linalg.norm(d, axis=1)
    n = d / length[:, None]
    rest = np.linalg.norm(rest_positions[i] - rest_positions[j], axis=1)
    f = np.asarray(stiffness)[kinds] * (length - rest) + np.asarray(damping)[kinds] * np.einsum(
        "ij,ij->i", n, v[i] - v[j])
    force = np.zeros_like(x)
    np.add.at(force, j, f[:, None] * n)
    np.add.at(force, i, -f[:, None] * n)
    inv_mass = cloth.model.inv_mass
    expected = np.where(inv_mass[:, None] > 0.0, cloth.model.gravity + inv_mass[:, None] * force, 0.0)
    np.testing.assert_allclose(out, expected, rtol=0.0, atol=1e-9 * np.abs(expected).max())
    assert np.abs(expected).max() > 100.0  # the springs dominate gravity: the check has teeth


def stable(integrator, substeps, stiffness=1000.0, frames=120):
    """Two seconds without SimulationDiverged."""
    scene = spring_sheet(integrator, substeps, stiffness)
    try:
        for _ in range(frames):
            scene.step(FRAME)
    except SimulationDiverged:
        return False
    return True


def fewest_stable_substeps(integrator, candidates=(1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128)):
    return next(n for n in candidates if stable(integrator, n))


def test_explicit_euler_needs_the_smallest_substep_and_xpbd_is_stable_at_any_stiffness():
    needed = {method: fewest_stable_substeps(method) for method in
              ("euler", "symplectic_euler", "verlet", "velocity_verlet", "rk4", "ab2")}
    others = {method: n for method, n in needed.items() if method != "euler"}
    assert needed["euler"] > max(others.values()), needed
    for compliance in (0.0, 1e-6, 1e-4, 1e-2):  # from rigid to soft, one substep per frame
        sheet = Cloth(nx=8, ny=8, spacing=0.1, areal_density=10.0, substeps=1, compliance=compliance,
                      layout="sheet", pinned="corners", ground=False, air_density=0.0, self_collision=False)
        for _ in range(120):
            sheet.step(FRAME)
        assert np.all(np.isfinite(sheet.positions)) and np.abs(sheet.velocities).max() < 20.0


@pytest.mark.parametrize("axis", [0, 1])
def test_the_guard_flags_a_grid_edge_stretched_beyond_ten_times_its_rest_length(axis):
    flag = Cloth(nx=6, ny=5)
    grid = flag.positions.reshape(5, 6, 3).copy()
    spacing = flag.params["spacing"]
    assert flag._divergence() is None
    # move the particles past row/column 2 away, so the edges between 2 and 3 have length s (1 + strain)
    for strain, flagged in ((9.5, False), (10.5, True)):
        moved = grid.copy()
        if axis == 0:
            moved[3:, :, 1] -= strain * spacing
        else:
            moved[:, 3:, 0] += strain * spacing
        flag.positions[:] = moved.reshape(-1, 3)
        reason = flag._divergence()
        assert (reason is not None) == flagged, reason
        if flagged:
            assert "stretched 10.5 times" in reason


def test_a_diverging_run_raises_and_keeps_the_last_good_state():
    scene = spring_sheet("euler", 1)
    with pytest.raises(SimulationDiverged) as caught:
        for _ in range(600):
            scene.step(FRAME)
    assert caught.value.step == scene.steps
    assert np.all(np.isfinite(scene.positions)) and np.all(np.isfinite(scene.velocities))


# ----------------------------------------------------------------------------------------------
# Determinism, checkpoints, drawing, parameters
# ----------------------------------------------------------------------------------------------

DIGEST_SCRIPT = """
from physim.scenes import Cloth
sheet = Cloth(nx=64, ny=64, spacing=0.04, layout="sheet", pinned=None, sheet_height=0.7, substeps=20,
              colliders=[{"type": "sphere", "center": [0.0, 0.3, 0.0], "radius": 0.3}])
for _ in range(24):
    sheet.step(1.0 / 60.0)
print(sheet.state_digest())
"""


def test_same_bits_with_one_and_two_threads_self_collision_on():
    from physim.scenes.cloth import PARALLEL_THRESHOLD

    assert 64 * 64 >= PARALLEL_THRESHOLD  # the parallel kernels run
    digests = []
    for threads in (1, 2):
        digests.append(output_with_threads(DIGEST_SCRIPT, threads).strip())
    assert digests[0] == digests[1] and len(digests[0]) == 64


FLAG_SCRIPT = """
from physim.scenes import Cloth
flag = Cloth(nx=40, ny=40, spacing=0.1, pole_height=5.0, self_collision=False)
for _ in range(90):
    flag.step(1.0 / 60.0)
print(flag.state_digest())
"""


def test_default_flag_gives_the_same_bits_for_one_two_and_three_threads():
    # the 40x40 flag's frame shares its phases between the threads (physim.workshare); three
    # threads on two cores also make workers wait for cores
    digests = [output_with_threads(FLAG_SCRIPT, threads).strip() for threads in (1, 2, 3)]
    assert digests[0] == digests[1] == digests[2] and len(digests[0]) == 64


class _Alternating:
    """Run every second frame on one worker, the others on all threads."""

    def __init__(self):
        self.frames = 0

    def parts(self, threads):
        self.frames += 1
        return 1 if self.frames % 2 else threads

    def record(self, seconds):
        pass


def test_the_flag_gives_the_same_bits_when_frames_switch_between_one_worker_and_all():
    assert numba.get_num_threads() >= 2  # else every frame runs on one worker
    flags = [Cloth(nx=24, ny=24, spacing=0.1, pole_height=3.0) for _ in range(2)]
    object.__setattr__(flags[1].model, "workers", _Alternating())
    for _ in range(40):
        for flag in flags:
            flag.step(FRAME)
    assert flags[0].state_digest() == flags[1].state_digest()


# with contacts and wind the state is written as rows every substep, without them only at the end
@pytest.mark.parametrize("substeps, contacts", [(16, True), (15, False)])
def test_fused_symplectic_springs_frame_gives_the_bits_of_the_generic_integrator_path(substeps, contacts):
    from physim.scenes.cloth import PARALLEL_THRESHOLD, generic_springs_frame

    kwargs = dict(nx=64, ny=64, spacing=0.05, areal_density=40.0, model="springs", integrator="symplectic_euler",
                  substeps=substeps, layout="sheet", pinned="corners", sheet_height=0.4)
    if contacts:
        kwargs.update(wind=[3.0, -2.0, 1.0], colliders=[{"type": "sphere", "center": [0.3, 0.1, 0.0], "radius": 0.2}])
    else:
        kwargs.update(ground=False, air_density=0.0, self_collision=False)
    fused, generic = Cloth(**kwargs), Cloth(**kwargs)
    assert fused.model.n_particles >= PARALLEL_THRESHOLD
    threads = numba.get_num_threads()
    try:
        for _ in range(12):
            numba.set_num_threads(1)
            fused.step(FRAME)  # one thread, fused kernel
            numba.set_num_threads(threads)
            generic_springs_frame(generic.model, generic.state, FRAME / substeps, threads)  # all threads, generic
            generic.state.clock[0] += FRAME
    finally:
        numba.set_num_threads(threads)
    if contacts:
        assert fused.state.count[0] == 0  # the contacts ran: wind, sphere and ground all touched the sheet
        assert fused.positions[:, 1].min() < 0.3
    else:
        assert fused.state.count[0] == 12 * substeps  # nothing restarted the integrator
        assert fused.positions[:, 1].min() < 0.4 - 0.1  # the sheet fell and sagged
    for name, array in vars(fused.state).items():
        np.testing.assert_array_equal(array, getattr(generic.state, name), err_msg=name)


@pytest.mark.parametrize("kwargs", [{}, {"model": "springs", "integrator": "verlet", "self_collision": False}])
def test_save_load_step_is_bitwise_the_continuous_run(tmp_path, kwargs):
    scene = Cloth(**kwargs)
    for _ in range(20):
        scene.step(FRAME)
    scene.save(tmp_path / "cloth.npz")
    for _ in range(10):
        scene.step(FRAME)
    resumed = Cloth.load(tmp_path / "cloth.npz")
    for _ in range(10):
        resumed.step(FRAME)
    assert resumed.state_digest() == scene.state_digest()
    assert resumed.steps == scene.steps and resumed.time == pytest.approx(scene.time)


def test_draw_hands_over_one_mesh_with_unit_normals_the_pole_and_the_ground():
    flag = Cloth()
    flag.step(FRAME)
    drawing = flag.draw()
    (mesh,) = drawing.meshes
    assert mesh.vertices.shape == (240, 3) and mesh.triangles.shape == (2 * 19 * 11, 3)
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
    # a flat flag in the x-y plane, counter-clockwise from +z: normals along +z at the start
    still = Cloth(air_density=0.0)
    assert np.all(still.draw().meshes[0].normals[:, 2] > 0.999)
    (pole,) = drawing.capsules
    np.testing.assert_allclose(pole.p1[0], [0.0, 4.0, 0.0])
    assert any(box.max[0, 1] == 0.0 for box in drawing.boxes)  # the ground's top face at y = 0


def test_energy_adds_up_and_gravity_potential_falls_as_a_sheet_drops():
    sheet = Cloth(nx=6, ny=6, layout="sheet", pinned=None, air_density=0.0, self_collision=False)
    start = sheet.energy()
    for _ in range(10):
        sheet.step(FRAME)
    later = sheet.energy()
    assert later["total"] == pytest.approx(later["kinetic"] + later["potential"])
    mass = 36 * sheet.params["areal_density"] * sheet.params["spacing"] ** 2
    drop = sheet.positions[0, 1] - sheet.params["sheet_height"]
    assert later["potential"] - start["potential"] == pytest.approx(mass * 9.81 * drop, rel=1e-9)
    assert later["kinetic"] == pytest.approx(-mass * 9.81 * drop, rel=0.02)  # free fall: no loss yet


@pytest.mark.parametrize("kwargs", [
    {"nx": 1}, {"ny": 0}, {"spacing": -0.1}, {"spacing": float("nan")}, {"model": "fem"},
    {"integrator": "leapfrog"}, {"substeps": 0}, {"compliance": -1.0}, {"compliance": [0.0, 1.0]},
    {"stiffness": [1.0, -1.0, 1.0]}, {"wind": [1.0, 2.0]}, {"gust_strength": 3.0}, {"air_density": -1.0},
    {"layout": "tube"}, {"pinned": "top"}, {"pinned": "pole", "layout": "sheet"}, {"pole_height": 1.0},
    {"thickness": 0.25}, {"friction": -0.1}, {"self_friction": 1.5}, {"colliders": {"type": "sphere"}},
    {"colliders": [{"type": "cone"}]}, {"colliders": [{"type": "sphere", "center": [0, 0, 0]}]},
    {"colliders": [{"type": "box", "min": [0, 0, 0], "max": [1, -1, 1]}]}, {"ground": "yes"}, {"seed": -1},
])
def test_bad_parameters_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        Cloth(**kwargs)
