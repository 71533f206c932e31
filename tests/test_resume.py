"""Bitwise resume of every scene and model: save at several steps, load, step on, and the state
digest must be the uninterrupted run's at every step after the save point.

Each case takes one uninterrupted run, saving checkpoints on the way and recording the digest
after every step, then resumes every checkpoint for a few steps.  The save points include 0, 1
and a few steps, and points just before or after an internal event the resumed steps cross: a
burst of the emitter, the "pbd" renumbering every RENUMBER_STEPS steps, sleepers, the neighbour
list's rebuild positions moving, a sheet landing (the springs integrator's history restarts),
a cradle impact.  The single-save-point tests in test_granular.py, test_cloth.py and
test_cradle.py check the other things a loaded scene carries (a changed emitter rate, time).
"""

from __future__ import annotations

import numpy as np
import pytest

from physim.scenes import Cloth, Granular, NewtonsCradle
from physim.scenes.granular import RENUMBER_STEPS

FRAME = 1.0 / 60.0


def resume_everywhere(make, save_points, resume_steps, folder):
    """Run ``make()`` uninterrupted for ``max(save_points) + resume_steps`` frames, saving at
    each save point, then load every checkpoint and step it ``resume_steps`` frames.

    Asserts that each loaded scene starts at the saved step with the saved digest, that its
    digest after every resumed step is the uninterrupted run's after the same number of steps,
    and that the state changed.  Returns ``{save point: (saved state arrays, resumed scene)}``
    for the checks of the events the resumed steps cross.
    """
    scene = make()
    total = max(save_points) + resume_steps
    digests = [scene.state_digest()]
    saved = {}
    for step in range(total):
        if step in save_points:
            scene.save(folder / f"at{step}.npz")
            saved[step] = {name: array.copy() for name, array in vars(scene.state).items()}
        scene.step(FRAME)
        digests.append(scene.state_digest())
    results = {}
    for point in save_points:
        loaded = type(scene).load(folder / f"at{point}.npz")
        assert loaded.steps == point and loaded.state_digest() == digests[point]
        resumed = []
        for _ in range(resume_steps):
            loaded.step(FRAME)
            resumed.append(loaded.state_digest())
        for offset, (got, want) in enumerate(zip(resumed, digests[point + 1:])):
            assert got == want, f"saved at step {point}: differs after {offset + 1} resumed steps"
        assert resumed[-1] != digests[point], f"saved at step {point}: the state did not change"
        results[point] = (saved[point], loaded)
    return results


def moved_rebuild_positions(saved, scene):
    """Rebuild positions of the neighbour list that changed since the save (a list refresh)."""
    return int(np.any(saved["reference_positions"] != scene.state.reference_positions, axis=1).sum())


def renumbered(saved, scene):
    """Whether the "pbd" renumbering permuted the slots since the save."""
    n = int(saved["active"][0])
    return not np.array_equal(saved["ids"][:n], scene.state.ids[:n])


# ----------------------------------------------------------------------------------------------
# Granular
# ----------------------------------------------------------------------------------------------

def test_granular_pbd_pour_resumes_bitwise_across_bursts_and_the_renumbering(tmp_path):
    # seed 7 at 500/s: the emitter is blocked (debt 19) before the bursts of steps 62 and 66;
    # the renumbering of step 90 is the first with 200 awake (PARALLEL_THRESHOLD).
    results = resume_everywhere(lambda: Granular(n_particles=300, emitter_rate=500.0, seed=7),
                                (0, 1, 5, 61, 88), 8, tmp_path)
    saved, scene = results[61]
    assert saved["emitter_debt"][0] > 10.0 and scene.state.active[0] - saved["active"][0] > 10  # a burst
    for point in (1, 5, 61, 88):
        assert moved_rebuild_positions(*results[point]) > 0
    assert 88 < 3 * RENUMBER_STEPS <= 88 + 8
    assert renumbered(*results[88]) and not renumbered(*results[61])


def test_granular_pbd_prefill_resumes_bitwise_across_renumberings_with_sleepers(tmp_path):
    results = resume_everywhere(lambda: Granular(n_particles=300, prefill=True, seed=7), (0, 1, 5, 28, 58), 8,
                                tmp_path)
    assert renumbered(*results[28]) and renumbered(*results[58]) and not renumbered(*results[5])
    saved, scene = results[58]
    assert saved["asleep"].sum() > 0 and scene.state.asleep.sum() > 0  # the sleepers' rows are not scanned
    assert moved_rebuild_positions(*results[28]) > 0


def test_granular_dem_pour_resumes_bitwise_when_the_next_step_emits(tmp_path):
    # Saved at step 61 the next step emits: the loaded scene rebuilt its list after the emission
    # and kept the new particles' rebuild positions at their spawn points, where the
    # uninterrupted run's refresh moves them (reference_positions then everything differed).
    results = resume_everywhere(lambda: Granular(model="dem", n_particles=300, seed=7, emitter_rate=500.0),
                                (0, 1, 5, 61), 8, tmp_path)
    saved, scene = results[61]
    assert saved["neighbours_valid"][0] == 1 and saved["integrator_steps"][0] > 0  # a list and an AB2 history
    assert scene.state.active[0] > saved["active"][0]
    for point in (1, 5, 61):
        assert moved_rebuild_positions(*results[point]) > 0


def test_granular_dem_prefill_resumes_bitwise_across_list_refreshes(tmp_path):
    # The block starts to slump at step 4: the refreshes move rebuild positions from then on.
    results = resume_everywhere(lambda: Granular(model="dem", n_particles=300, prefill=True, seed=7),
                                (0, 1, 3, 20), 8, tmp_path)
    for point in (0, 3, 20):
        assert moved_rebuild_positions(*results[point]) > 0


# ----------------------------------------------------------------------------------------------
# Cloth: a small sheet dropped from 0.4 m lands on the ground at step ~15
# ----------------------------------------------------------------------------------------------

SHEET = dict(nx=8, ny=8, layout="sheet", pinned=None, sheet_height=0.4)


@pytest.mark.parametrize("kwargs", [{}, {"model": "springs"}, {"model": "springs", "integrator": "ab2"}],
                         ids=["xpbd", "springs-symplectic_euler", "springs-ab2"])
def test_cloth_resumes_bitwise_across_the_landing(tmp_path, kwargs):
    results = resume_everywhere(lambda: Cloth(**SHEET, **kwargs), (0, 1, 5, 13), 8, tmp_path)
    saved, scene = results[13]
    assert saved["positions"][:, 1].min() > 0.15 and scene.positions[:, 1].min() < 0.1  # it landed
    if kwargs:
        # the contacts restart the integrator's history: the resumed run crossed the restart
        assert saved["count"][0] > 0 and scene.state.count[0] == 0


# ----------------------------------------------------------------------------------------------
# Newton's cradle: the lifted ball strikes at step 55
# ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("integrator", ["rk4", "ab2"])
def test_cradle_resumes_bitwise_across_the_first_impact(tmp_path, integrator):
    results = resume_everywhere(lambda: NewtonsCradle(integrator=integrator), (0, 1, 5, 53, 60), 10, tmp_path)
    saved, scene = results[53]
    assert saved["impacts"][0] == 0 and scene.state.impacts[0] > 0
    saved, scene = results[60]
    assert saved["impacts"][0] > 0
    if integrator == "ab2":
        assert saved["history_count"].max() > 0  # a multistep history to carry
