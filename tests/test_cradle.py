"""Newton's cradle: k in k out, energy, momentum, collision laws, period, determinism, checkpoints."""

import math

import numpy as np
import pytest

from physim import ConfigError, SimulationDiverged
from physim.problems import Pendulum
from physim.scenes.cradle import NewtonsCradle

from _threads import output_with_threads

FRAME = 1.0 / 60.0
GRAVITY = 9.81
LENGTH = 3.2


def snapshot(scene):
    return {name: getattr(scene.state, name).copy() for name in scene.state.__dataclass_fields__}


def restore(scene, saved):
    for name, array in saved.items():
        np.copyto(getattr(scene.state, name), array)


def swing_amplitudes(scene, n_impacts):
    """Largest |angle| (degrees) of every ball between impact m and m+1, for m = 1..n_impacts."""
    amplitudes = np.zeros((n_impacts + 1, len(scene.angles)))
    while scene.state.impacts[0] <= n_impacts:
        scene.step(FRAME)
        interval = int(scene.state.impacts[0])
        if interval <= n_impacts:
            np.maximum(amplitudes[interval], np.abs(np.degrees(scene.angles)), out=amplitudes[interval])
    return amplitudes[1:]


def bracket_next_impact(scene, finest=1e-7):
    """Step up to just before the next impact; return (state before, state after) one tiny step."""
    start = int(scene.state.impacts[0])
    for dt in (FRAME, 1e-3, 1e-5, finest):
        while True:
            before = snapshot(scene)
            scene.step(dt)
            if scene.state.impacts[0] > start:
                break
        restore(scene, before)  # back to just before the impact; refine with a shorter step
    momentum_before, velocities_before = scene.momentum(), scene.velocities[:, 0].copy()
    scene.step(finest)
    assert scene.state.impacts[0] == start + 1
    return (momentum_before, velocities_before), (scene.momentum(), scene.velocities[:, 0].copy())


@pytest.mark.parametrize("n_balls, lifted", [(5, 1), (5, 2), (5, 3), (5, 4), (7, 1), (50, 1)])
def test_k_balls_in_k_balls_out(n_balls, lifted):
    scene = NewtonsCradle(n_balls=n_balls, lifted=lifted, angle_deg=30.0, restitution=1.0)
    amplitudes = swing_amplitudes(scene, 20)
    for impact, row in enumerate(amplitudes, start=1):
        # after odd impacts the far k balls swing out, after even ones the first k again
        swinging = np.arange(n_balls - lifted, n_balls) if impact % 2 else np.arange(lifted)
        still = np.setdiff1d(np.arange(n_balls), swinging)
        assert np.all(np.abs(row[swinging] - 30.0) < 0.3), (impact, row)
        assert np.all(row[still] < 0.3), (impact, row)


def test_energy_after_100_impacts():
    scene = NewtonsCradle(lifted=1, restitution=1.0)
    start = scene.energy()["total"]
    assert start == pytest.approx(3.0 * GRAVITY * LENGTH * (1 - math.cos(math.radians(30))), rel=1e-12)
    while scene.state.impacts[0] < 100:
        scene.step(FRAME)
    assert abs(scene.energy()["total"] / start - 1.0) < 1e-3


@pytest.mark.parametrize("restitution", [0.9, 0.97])
def test_kinetic_energy_falls_by_e_squared(restitution):
    # Two balls released symmetrically meet at the bottom with opposite velocities: the centre
    # of mass is at rest, so all kinetic energy is relative and an impact keeps e^2 of it.
    scene = NewtonsCradle(n_balls=2, lifted=0, restitution=restitution)
    theta0 = math.radians(30.0)
    scene.state.angles[:] = [-theta0, theta0]
    (_, before), (_, after) = bracket_next_impact(scene)
    masses = scene.model.masses
    ratio = np.sum(masses * after ** 2) / np.sum(masses * before ** 2)
    assert ratio == pytest.approx(restitution ** 2, rel=1e-2)
    # and the swing that follows keeps that energy (nothing is lost or gained apart from the impact)
    energy_after = scene.energy()["total"]
    for _ in range(60):
        scene.step(FRAME)
    assert scene.energy()["total"] == pytest.approx(energy_after, rel=1e-6)


@pytest.mark.parametrize("n_balls, lifted", [(5, 1), (5, 3)])
def test_momentum_conserved_across_each_impact(n_balls, lifted):
    scene = NewtonsCradle(n_balls=n_balls, lifted=lifted)
    for _ in range(8):
        (momentum_before, _), (momentum_after, _) = bracket_next_impact(scene)
        assert abs(momentum_after - momentum_before) <= 1e-9 * abs(momentum_before)
        assert abs(momentum_before) > 1.0  # a real impact: ~k * 3 kg * 2.9 m/s


@pytest.mark.parametrize("m1, m2", [(1.0, 3.0), (3.0, 1.0), (2.0, 5.0)])
def test_unequal_masses_elastic_velocities(m1, m2):
    scene = NewtonsCradle(n_balls=2, mass=[m1, m2], lifted=1)
    (_, before), (_, after) = bracket_next_impact(scene)
    u = before[0]
    assert before[1] == pytest.approx(0.0, abs=1e-12)
    assert u == pytest.approx(math.sqrt(2 * GRAVITY * LENGTH * (1 - math.cos(math.radians(30)))), rel=1e-6)
    assert after[0] == pytest.approx((m1 - m2) / (m1 + m2) * u, abs=1e-6)
    assert after[1] == pytest.approx(2 * m1 / (m1 + m2) * u, abs=1e-6)


def test_restitution_law_one_ball_on_one_at_rest():
    e = 0.8
    scene = NewtonsCradle(n_balls=2, lifted=1, restitution=e)
    (_, before), (_, after) = bracket_next_impact(scene)
    u = before[0]
    assert after[0] == pytest.approx((1 - e) / 2 * u, abs=1e-6)
    assert after[1] == pytest.approx((1 + e) / 2 * u, abs=1e-6)


@pytest.mark.parametrize("angle_deg", [10.0, 30.0, 60.0])
def test_free_ball_period(angle_deg):
    # physim.problems.Pendulum: T = 4 sqrt(L/g) K(sin(theta0/2)) and the exact Jacobi-function motion
    pendulum = Pendulum(length=LENGTH, g=GRAVITY, theta0=math.radians(angle_deg))
    scene = NewtonsCradle(n_balls=1, lifted=1, angle_deg=angle_deg)
    crossings = []  # upward zero crossings of the angle, linearly interpolated
    previous = scene.angles[0]
    while len(crossings) < 4:
        scene.step(FRAME)
        current = scene.angles[0]
        if previous < 0.0 <= current:
            crossings.append(scene.time - FRAME * current / (current - previous))
        previous = current
    period = (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    assert abs(period / pendulum.period - 1.0) < 1e-3
    # the whole swing, not just its period: released at -theta0, the ball is at -theta(t)
    assert -scene.angles[0] == pytest.approx(pendulum.exact(scene.time)[0][0, 0], abs=1e-6)
    if angle_deg == 60.0:  # the large-angle period is measurably longer than 2 pi sqrt(L/g)
        assert period > 1.05 * 2 * math.pi * math.sqrt(LENGTH / GRAVITY)


def test_air_damping_decays_energy_exponentially():
    # theta'' = -(g/L) sin theta - c theta': dE/dt = -c m L^2 theta'^2, on average -c E at small angles
    damping = 0.02
    scene = NewtonsCradle(n_balls=1, lifted=1, angle_deg=5.0, damping=damping)
    start = scene.energy()["total"]
    for _ in range(round(20.0 / FRAME)):
        scene.step(FRAME)
    assert scene.energy()["total"] / start == pytest.approx(math.exp(-damping * scene.time), rel=1e-2)


def test_rods_never_stretch_and_balls_never_overlap():
    scene = NewtonsCradle(n_balls=5, lifted=2, pivot_spacing=0.41)  # 1 cm gaps
    pivots = np.column_stack([scene.model.pivots, np.full(5, 3.5), np.zeros(5)])
    smallest_gap = np.inf
    for _ in range(400):
        scene.step(FRAME)
        centers = scene.positions
        assert np.allclose(np.linalg.norm(centers - pivots, axis=1), LENGTH, rtol=0, atol=1e-12)
        gaps = np.linalg.norm(np.diff(centers, axis=0), axis=1) - 0.4
        smallest_gap = min(smallest_gap, gaps.min())
    assert smallest_gap > -1e-9
    assert scene.state.impacts[0] >= 6  # gaps: the impact travels as separate binary collisions


def test_gaps_pass_the_impact_ball_to_ball():
    gap = 0.002
    scene = NewtonsCradle(n_balls=5, lifted=1, pivot_spacing=0.4 + gap)
    amplitudes = swing_amplitudes(scene, 4)
    # four binary collisions carry the velocity across the four gaps; the far ball swings out
    assert abs(amplitudes[3, 4] - 30.0) < 0.3
    # each ball that carried it stopped one gap further on and now swings with amplitude gap/L
    assert amplitudes[3, :4] == pytest.approx(math.degrees(math.asin(gap / LENGTH)), rel=1e-2)


def test_positions_velocities_and_energy_agree():
    scene = NewtonsCradle(lifted=1)
    for _ in range(30):
        scene.step(FRAME)
    masses = scene.model.masses
    kinetic = 0.5 * np.sum(masses * np.sum(scene.velocities ** 2, axis=1))
    potential = np.sum(masses * GRAVITY * (scene.positions[:, 1] - (3.5 - LENGTH)))
    energy = scene.energy()
    assert energy["kinetic"] == pytest.approx(kinetic, rel=1e-12)
    assert energy["potential"] == pytest.approx(potential, rel=1e-9)
    assert energy["total"] == pytest.approx(kinetic + potential, rel=1e-9)


def ball_energies(scene):
    """Energy of each ball on its own, J (no contact energy)."""
    theta, omega, masses = scene.angles, scene.angular_velocities, scene.model.masses
    return 0.5 * masses * LENGTH ** 2 * omega ** 2 + masses * GRAVITY * LENGTH * (1 - np.cos(theta))


def test_hertz_two_balls_exchange_velocities():
    # Any elastic central force between two equal balls exchanges their velocities.
    scene = NewtonsCradle(n_balls=2, lifted=1, contact="hertz")
    start = ball_energies(scene)[0]
    for _ in range(60):  # the impact is at a quarter period, ~0.9 s, and lasts ~0.2 ms
        scene.step(FRAME)
    energies = ball_energies(scene)
    assert energies[0] < 1e-5 * start
    assert energies[1] == pytest.approx(start, rel=1e-4)


def test_hertz_chain_spreads_a_little_and_keeps_energy():
    scene = NewtonsCradle(n_balls=5, lifted=1, contact="hertz")
    start = scene.energy()["total"]
    largest = np.zeros(5)
    for _ in range(150):  # through the first impact and the far ball's swing out
        scene.step(FRAME)
        np.maximum(largest, np.abs(np.degrees(scene.angles)), out=largest)
    assert abs(scene.energy()["total"] / start - 1.0) < 1e-3
    assert largest[4] > 25.0  # most of the energy goes out through the far ball
    assert np.all(largest[1:4] > 0.01)  # but elastic balls pass some to their neighbours


def test_fused_rk4_agrees_with_physim_integrators():
    import physim
    from physim.scenes import cradle

    model = NewtonsCradle(n_balls=3, lifted=1, damping=0.05).model
    theta = np.array([-0.5, 0.1, 0.3])
    omega = np.array([0.2, -0.1, 0.0])
    x0 = np.zeros((3, 3))
    v0 = np.zeros((3, 3))
    x0[:, 0], v0[:, 0] = theta, omega
    x, v = physim.integrate("rk4", x0, v0, cradle._generic_accel, 0.01, 100, args=model.force_args)
    stages = np.zeros((5, 3))
    for _ in range(100):
        cradle._rk4_flight(theta, omega, 0.01, theta, omega, stages, model.force_args)
    assert np.allclose(theta, x[:, 0], rtol=0, atol=1e-14)
    assert np.allclose(omega, v[:, 0], rtol=0, atol=1e-14)


def test_generic_integrator_path_k_out_and_checkpoint(tmp_path):
    scene = NewtonsCradle(lifted=2, integrator="velocity_verlet", substeps=4)
    amplitudes = swing_amplitudes(scene, 4)
    assert np.all(np.abs(amplitudes[0, 3:] - 30.0) < 0.3) and np.all(amplitudes[0, :3] < 0.3)
    path = tmp_path / "verlet.npz"
    scene.save(path)
    for _ in range(50):
        scene.step(FRAME)
    loaded = NewtonsCradle.load(path)
    for _ in range(50):
        loaded.step(FRAME)
    assert loaded.state_digest() == scene.state_digest()


def test_save_load_resume_is_bitwise(tmp_path):
    scene = NewtonsCradle(n_balls=7, lifted=3, pivot_spacing=0.405, restitution=0.95)
    for _ in range(100):
        scene.step(FRAME)
    path = tmp_path / "cradle.npz"
    scene.save(path)
    for _ in range(150):
        scene.step(FRAME)
    loaded = NewtonsCradle.load(path)
    assert loaded.steps == 100
    for _ in range(150):
        loaded.step(FRAME)
    assert loaded.state_digest() == scene.state_digest()
    assert loaded.time == scene.time


def test_rebuild_from_params_with_another_lift():
    scene = NewtonsCradle(n_balls=5, mass=[1.0, 2.0, 3.0, 4.0, 5.0], lifted=1)
    rebuilt = NewtonsCradle(**{**scene.params, "lifted": 3})
    assert rebuilt.params == {**scene.params, "lifted": 3}
    assert np.array_equal(rebuilt.angles, np.radians([-30.0, -30.0, -30.0, 0.0, 0.0]))
    assert np.array_equal(rebuilt.model.masses, scene.model.masses)
    for _ in range(100):
        rebuilt.step(FRAME)
    assert rebuilt.state.impacts[0] == 1
    rebuilt.reset()
    assert rebuilt.time == 0.0 and rebuilt.state.impacts[0] == 0
    assert np.array_equal(rebuilt.angles, np.radians([-30.0, -30.0, -30.0, 0.0, 0.0]))


_DIGEST_SCRIPT = """
from physim.scenes.cradle import NewtonsCradle
scene = NewtonsCradle(n_balls=50, lifted=3, pivot_spacing=0.401, restitution=0.97, damping=0.01)
for _ in range(300):
    scene.step(1 / 60)
print(scene.state_digest(), int(scene.state.impacts[0]))
"""


def test_deterministic_across_threads_and_runs():
    digests = []
    for threads in (1, 2, 2):
        digests.append(output_with_threads(_DIGEST_SCRIPT, threads).split())
    assert digests[0] == digests[1] == digests[2]
    assert int(digests[0][1]) > 10  # the run had impacts to disagree about


def test_divergence_guard_keeps_last_good_state():
    # Hertz contacts with one substep per 1/60 s: the stiff contact force explodes on impact.
    scene = NewtonsCradle(contact="hertz", substeps=1)
    with pytest.raises(SimulationDiverged, match="energy"):
        for _ in range(120):
            good = snapshot(scene)
            scene.step(FRAME)
    for name, array in good.items():
        assert np.array_equal(getattr(scene.state, name), array)


def test_energy_given_between_steps_is_not_divergence():
    # The viewer pulls balls by hand: a ball sent over the top of its pivot is physics, not a blow-up.
    scene = NewtonsCradle(n_balls=1, lifted=0)
    scene.angular_velocities[0] = -3.0 * math.sqrt(GRAVITY / LENGTH)  # a loop needs 2 sqrt(g/L)
    energy = scene.energy()["total"]
    lowest = 0.0
    for _ in range(120):
        scene.step(FRAME)
        lowest = min(lowest, scene.angles[0])
    assert lowest < -2.0 * math.pi  # it went over the top and round
    assert scene.energy()["total"] == pytest.approx(energy, rel=1e-6)


def test_draw_lists_frame_strings_and_balls():
    scene = NewtonsCradle(n_balls=5, lifted=1)
    drawing = scene.draw()
    assert len(drawing.spheres) == 1 and drawing.spheres[0].centers.shape == (5, 3)
    assert np.array_equal(drawing.spheres[0].centers, scene.positions)
    frame, strings = drawing.capsules
    assert frame.p0.shape == (6, 3)  # four posts, two beams
    assert strings.p0.shape == (10, 3)  # two strings per ball
    assert np.allclose(frame.p1[:4, 1], 3.5) and np.allclose(frame.p0[:4, 1], 0.0)
    low, high = drawing.bounds()
    assert low[1] == pytest.approx(-0.2 * 0.2) and high[1] > 3.5


@pytest.mark.parametrize("kwargs", [
    {"n_balls": 0}, {"n_balls": 10_001}, {"n_balls": 2.5}, {"radius": 0.0}, {"radius": float("nan")},
    {"mass": -1.0}, {"mass": [1.0, 2.0]}, {"mass": [1.0, 1.0, 1.0, 1.0, 0.0]}, {"rod_length": 0.0},
    {"pivot_spacing": 0.3}, {"pivot_height": 3.0}, {"lifted": 6}, {"lifted": -1}, {"angle_deg": 91.0},
    {"restitution": 1.1}, {"damping": -0.1}, {"integrator": "leapfrog"}, {"contact": "spring"},
    {"substeps": 0}, {"contact": "hertz", "restitution": 0.9}, {"poisson_ratio": 0.5}, {"seed": -1},
])
def test_bad_parameters(kwargs):
    with pytest.raises(ConfigError, match=next(iter(kwargs)) if "contact" not in kwargs or len(kwargs) == 1
                       else "restitution"):
        NewtonsCradle(**kwargs)
