"""XPBD distance constraints: colouring, the compliance term, tethers, thread independence."""

import numpy as np
import pytest

from physim import ConfigError, constraints
from physim.scenes.cloth import grid_topology


def grid_constraints(nx, ny, compliance=0.0):
    pairs, _, _ = grid_topology(nx, ny)
    rows, columns = np.divmod(np.arange(nx * ny), nx)
    positions = np.stack([columns * 0.1, -rows * 0.1, np.zeros(nx * ny)], axis=1)
    rest = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    return positions, constraints.build(pairs, rest, compliance, nx * ny)


def test_colours_are_independent_batches_and_a_grid_needs_twelve():
    _, built = grid_constraints(17, 11)
    # every interior particle has 4 stretch + 4 shear + 4 bend constraints: 12 colours is the least possible
    assert built.n_colours == 12
    for c in range(built.n_colours):
        members = built.pairs[built.colour_starts[c]:built.colour_starts[c + 1]].reshape(-1)
        assert np.unique(members).size == members.size, f"colour {c} shares a particle"
    assert built.colour_starts[-1] == built.pairs.shape[0]


def test_build_keeps_every_constraint_and_reports_the_order():
    pairs = np.array([[0, 1], [1, 2], [2, 3], [0, 3]])
    built = constraints.build(pairs, [1.0, 2.0, 3.0, 4.0], 0.0, 4)
    np.testing.assert_array_equal(built.pairs, pairs[built.order])
    np.testing.assert_array_equal(built.rest_lengths, np.array([1.0, 2.0, 3.0, 4.0])[built.order])
    assert built.n_colours == 2  # a 4-cycle is bipartite in its edges


@pytest.mark.parametrize("compliance", [0.0, 1e-3, 1e-1])
def test_one_pass_applies_the_xpbd_compliance_term(compliance):
    # two unit masses 1.5 m apart, rest 1 m: dlambda = -C / (w1 + w2 + alpha / h^2)
    x = np.array([[0.0, 0.0, 0.0], [1.5, 0.0, 0.0]])
    built = constraints.build(np.array([[0, 1]]), 1.0, compliance, 2)
    h = 0.01
    constraints.solve(x, np.ones(2), built.pairs, built.rest_lengths, built.compliance, built.colour_starts,
                      1.0 / h**2, 1)
    alpha_tilde = compliance / h**2
    expected_length = 1.5 - 0.5 * 2.0 / (2.0 + alpha_tilde)
    assert x[1, 0] - x[0, 0] == pytest.approx(expected_length, rel=1e-12)
    assert x[0, 0] + x[1, 0] == pytest.approx(1.5, abs=1e-12)  # equal masses: the centre does not move


def test_pinned_particle_does_not_move_and_the_free_one_takes_all():
    x = np.array([[0.0, 0.0, 0.0], [0.0, -2.0, 0.0]])
    built = constraints.build(np.array([[0, 1]]), 1.0, 0.0, 2)
    constraints.solve(x, np.array([0.0, 1.0]), built.pairs, built.rest_lengths, built.compliance,
                      built.colour_starts, 1e4, 1)
    np.testing.assert_allclose(x, [[0.0, 0.0, 0.0], [0.0, -1.0, 0.0]], atol=1e-15)


def test_repeated_passes_restore_a_crumpled_grid():
    positions, built = grid_constraints(8, 8)
    rng = np.random.default_rng(3)
    x = positions + rng.normal(scale=0.01, size=positions.shape)
    x[:, 2] = 0.0  # in-plane: the flat grid is the only state that meets every constraint
    for _ in range(2000):
        constraints.solve(x, np.ones(64), built.pairs, built.rest_lengths, built.compliance, built.colour_starts,
                          1e4, 1)
    lengths = np.linalg.norm(x[built.pairs[:, 0]] - x[built.pairs[:, 1]], axis=1)
    np.testing.assert_allclose(lengths, built.rest_lengths, rtol=1e-6)
    assert abs(constraints.max_strain(x, built.pairs, built.rest_lengths)) < 1e-6


def test_parallel_chunks_give_the_same_bits_as_serial():
    positions, built = grid_constraints(40, 30, compliance=1e-4)
    rng = np.random.default_rng(1)
    start = positions + rng.normal(scale=0.01, size=positions.shape)
    inv_mass = rng.uniform(0.5, 2.0, size=positions.shape[0])
    inv_mass[:3] = 0.0
    results = []
    for chunks in (1, 2, 7):
        x = start.copy()
        for _ in range(5):
            constraints.solve(x, inv_mass, built.pairs, built.rest_lengths, built.compliance,
                              built.colour_starts, 3.6e5, chunks)
        results.append(x)
    assert np.array_equal(results[0], results[1]) and np.array_equal(results[0], results[2])


def test_tethers_pull_only_overstretched_particles_back_to_their_length():
    rest = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    inv_mass = np.array([0.0, 1.0, 1.0, 0.0])
    anchors, lengths = constraints.tethers(rest, inv_mass)
    np.testing.assert_array_equal(anchors, [-1, 0, 0, -1])  # particle 2 is nearer pin 0 (2 m) than pin 3 (3 m)
    np.testing.assert_allclose(lengths[1:3], [1.0, 2.0])
    x = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 1.0, 0.0], [5.0, 0.0, 0.0]])
    constraints.solve_tethers(x, anchors, lengths, 1)
    np.testing.assert_allclose(x[1], [0.0, 1.0, 0.0])  # 3 m away, pulled back to 1 m along its direction
    np.testing.assert_allclose(x[2], [0.0, 1.0, 0.0])  # 1 m away with a 2 m tether: slack, untouched


@pytest.mark.parametrize("pairs, rest, compliance", [
    (np.array([[0, 0]]), 1.0, 0.0),          # a particle with itself
    (np.array([[0, 5]]), 1.0, 0.0),          # index out of range
    (np.array([0, 1]), 1.0, 0.0),            # not (M, 2)
    (np.array([[0, 1]]), -1.0, 0.0),         # negative rest length
    (np.array([[0, 1]]), 1.0, -1e-3),        # negative compliance
    (np.array([[0, 1]]), 1.0, np.nan),       # non-finite compliance
])
def test_bad_constraints_raise_config_error(pairs, rest, compliance):
    with pytest.raises(ConfigError):
        constraints.build(pairs, rest, compliance, 3)


# ----------------------------------------------------------------------------------------------
# Chains: all links of a chain solved at once
# ----------------------------------------------------------------------------------------------

def solve_chains_once(x, inv_mass, built, inverse_h2, chunks=1):
    constraints.solve_chains(x, inv_mass, built.particles, built.starts, built.rest_lengths, built.compliance,
                             built.batch_starts, inverse_h2, built.scratch(), chunks)


def test_a_chain_pass_is_the_linearised_xpbd_solve_of_all_its_links_at_once():
    # the multipliers must solve (J W J^T + alpha~) dlambda = -C for the whole chain, here set up
    # densely with numpy from the definition of the constraint gradients
    rng = np.random.default_rng(4)
    n = 9
    rest_positions = np.stack([np.arange(n) * 0.1, np.zeros(n), np.zeros(n)], axis=1)
    x = rest_positions + rng.normal(scale=0.02, size=(n, 3))
    inv_mass = rng.uniform(0.5, 2.0, size=n)
    inv_mass[0] = 0.0
    alpha, inverse_h2 = 1e-3, 1e3
    built = constraints.chains([[np.arange(n)]], rest_positions, [[alpha]])
    jacobian = np.zeros((n - 1, 3 * n))
    violation = np.zeros(n - 1)
    for e in range(n - 1):
        d = x[e] - x[e + 1]
        jacobian[e, 3 * e:3 * e + 3] = d / np.linalg.norm(d)
        jacobian[e, 3 * e + 3:3 * e + 6] = -d / np.linalg.norm(d)
        violation[e] = np.linalg.norm(d) - 0.1
    w = np.repeat(inv_mass, 3)
    dlambda = np.linalg.solve(jacobian @ (w[:, None] * jacobian.T) + alpha * inverse_h2 * np.eye(n - 1), -violation)
    expected = x + (w * (jacobian.T @ dlambda)).reshape(n, 3)
    solve_chains_once(x, inv_mass, built, inverse_h2)
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-13)


def test_a_straight_stretched_chain_is_restored_exactly_in_one_pass():
    # along a line the constraints are linear, so the one solve is exact: Gauss-Seidel would take
    # many passes to carry the correction down a 30-link chain
    n = 31
    rest_positions = np.stack([np.arange(n) * 0.1, np.zeros(n), np.zeros(n)], axis=1)
    x = rest_positions * 1.2
    inv_mass = np.ones(n)
    inv_mass[0] = 0.0
    solve_chains_once(x, inv_mass, constraints.chains([[np.arange(n)]], rest_positions), 1e4)
    np.testing.assert_allclose(np.diff(x[:, 0]), 0.1, rtol=1e-12)
    assert x[0, 0] == 0.0  # the pinned end stays


def test_chains_pinned_at_both_ends_and_rigid_links_between_pins_are_solved_without_nan():
    rest_positions = np.stack([np.arange(5) * 1.0, np.zeros(5), np.zeros(5)], axis=1)
    x = rest_positions.copy()
    x[2, 1] = 0.5  # the middle particle lifted: both its links stretched
    inv_mass = np.array([0.0, 0.0, 1.0, 0.0, 0.0])  # link 0-1 joins two pins
    solve_chains_once(x, inv_mass, constraints.chains([[np.arange(5)]], rest_positions), 1e4)
    assert np.all(np.isfinite(x))
    np.testing.assert_array_equal(x[[0, 1, 3, 4]], rest_positions[[0, 1, 3, 4]])
    assert x[2, 1] < 0.25 and x[2, 0] == pytest.approx(2.0, abs=1e-12)  # pulled back down symmetrically


def test_chain_batches_give_the_same_bits_for_any_split_and_reject_shared_particles():
    positions, _ = grid_constraints(20, 15)
    index = np.arange(300).reshape(15, 20)
    built = constraints.chains([list(index), list(index.T)], positions)
    rng = np.random.default_rng(2)
    start = positions + rng.normal(scale=0.01, size=positions.shape)
    inv_mass = rng.uniform(0.5, 2.0, size=300)
    inv_mass[index[:, 0]] = 0.0
    results = []
    for chunks in (1, 2, 7):
        x = start.copy()
        for _ in range(3):
            solve_chains_once(x, inv_mass, built, 3.6e5, chunks)
        results.append(x)
    assert np.array_equal(results[0], results[1]) and np.array_equal(results[0], results[2])
    with pytest.raises(ConfigError):
        constraints.chains([[index[0], index[:, 0]]], positions)  # a row and a column share particle 0
    with pytest.raises(ConfigError):
        constraints.chains([[index[0, :1]]], positions)  # one particle is no chain
