"""The work-sharing region: every part of every phase runs once, after the phase before."""

import math

import numba
import numpy as np
import pytest
from numba import prange

from physim import workshare


@numba.njit(parallel=True)
def _phased_sums(values, counters, parts):
    """values[p, i] = values[p-1, i] + values[p-1, i+1 mod n]: each phase reads the parts of others."""
    n = values.shape[1]
    for worker in prange(parts):
        for phase in range(1, values.shape[0]):
            for turn in range(parts):
                part = (worker + turn) % parts
                if workshare.claim(counters, phase, part, parts):
                    if part == 0:  # a slow part: a worker that did not wait would read stale values
                        spin = 0.0
                        for k in range(3000):
                            spin = math.sqrt(spin + k)
                        if spin < 0.0:
                            values[phase, 0] = -1
                    for i in range(n * part // parts, n * (part + 1) // parts):
                        values[phase, i] = (values[phase - 1, i] + values[phase - 1, (i + 1) % n]) % 1000003
                    workshare.finish(counters, phase, parts)
            workshare.wait(counters, phase, parts)


@pytest.mark.parametrize("parts", [1, 2, 3, 5])
def test_every_part_runs_once_after_the_phase_before(parts):
    phases, n = 300, 97
    rng = np.random.default_rng(parts)
    values = np.zeros((phases, n), dtype=np.int64)
    values[0] = rng.integers(0, 1000, n)
    expected = values.copy()
    for phase in range(1, phases):
        expected[phase] = (expected[phase - 1] + np.roll(expected[phase - 1], -1)) % 1000003
    counters = np.zeros(phases * (parts + 1) + 1, dtype=np.int64)
    _phased_sums(values, counters, parts)
    assert np.array_equal(values, expected)
    slots = counters[:-1].reshape(phases, parts + 1)[1:]
    assert np.all(slots[:, parts] == parts)  # each phase counted every part done, once
    assert np.all(slots[:, :parts] >= 1)  # and every part was claimed (by one worker; the others saw it taken)


class _Clock:
    """Call times of a machine where one worker takes ``serial`` s and all threads ``parallel`` s,
    and the first call on all threads after calls on one worker ``wake`` s more (the threads had
    gone to sleep)."""

    def __init__(self, serial, parallel, wake=0.0):
        self.serial, self.parallel, self.wake = serial, parallel, wake
        self.last = 2


def _run(workers, clock, frames, threads=2):
    chosen = []
    for _ in range(frames):
        parts = workers.parts(threads)
        chosen.append(parts)
        woken = parts == 2 and clock.last == 1
        workers.record(clock.serial if parts == 1 else clock.parallel + (clock.wake if woken else 0.0))
        clock.last = parts
    return chosen


def _probe_starts(chosen, probed):
    """Where runs of the choice ``probed`` begin."""
    return [k for k in range(1, len(chosen)) if chosen[k] == probed and chosen[k - 1] != probed]


def test_worker_count_keeps_the_faster_choice_and_probes_the_other_less_often_while_it_loses():
    workers, clock = workshare.WorkerCount(), _Clock(serial=0.7e-3, parallel=0.5e-3, wake=2e-3)
    chosen = _run(workers, clock, 600)
    late = chosen[100:]
    assert late.count(2) > 0.95 * len(late)  # all threads: faster here, though waking them costs 2 ms
    assert late.count(1) >= workshare.WorkerCount.WINDOW  # the other choice is still timed now and then
    clock.parallel = 15e-3  # the machine gets busy: sharing now stalls
    chosen = _run(workers, clock, 3000)
    assert chosen[10:20] == [1] * 10  # it notices within a window
    assert chosen[-2000:].count(1) > 0.99 * 2000
    gaps = np.diff(_probe_starts(chosen, 2))
    assert gaps[-1] >= 8 * gaps[0]  # the losing probe comes ever more rarely
    clock.parallel = 0.4e-3  # quiet again: back to all threads after the next probe
    chosen = _run(workers, clock, 2 * workshare.WorkerCount.MAX_PROBE_INTERVAL)
    assert chosen[-100:].count(2) > 90
    assert _run(workshare.WorkerCount(), clock, 50, threads=1) == [1] * 50
