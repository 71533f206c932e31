"""Work sharing inside one parallel region: phases split into parts that threads claim.

A Numba ``prange`` loop costs ~1.8 us to start on 2 threads here, and the cloth's frame has ~40
dependent phases (bands of constraints, chain batches, per-particle passes): one parallel loop
per phase spends more on starting threads than the phases save.  Instead one loop over ``parts`` workers
runs the whole frame, and in every phase each worker claims parts with an atomic counter::

    for worker in prange(parts):
        for each phase p:
            for j in range(parts):
                part = (worker + j) % parts          # its own part first, then the others
                if claim(counters, p, part, parts):
                    ... work on part of the phase ...
                    finish(counters, p, parts)
            wait(counters, p, parts)                  # every part of phase p is done

A worker waits only for parts another worker has claimed and is working on; a part nobody has
claimed yet it takes itself.  So the region cannot deadlock when a thread starts late or never
(one thread runs every part in turn), and since the parts of a phase write disjoint data the
result is bitwise the same whoever runs which part.  ``counters`` (phases * (parts + 1),) int64
must be zero when the region starts.  The atomics are LLVM's (``atomicrmw add`` with sequential
consistency, and an acquire load): the finish publishes a part's writes to the worker that sees
the count, and the compiler cannot hoist the load out of the waiting loop.  A worker that has
waited SPINS_BEFORE_YIELD loops yields its core on every further loop.

Sharing work this finely pays only while every worker has a core the moment it is needed.  On a
machine with more busy threads than cores, or on a virtual machine whose host is busy (this one,
at times), a worker may be off its core for milliseconds: the cloth's 1/60 s frame then took
12-20 ms instead of 0.5 ms.  :class:`WorkerCount` therefore times the region's calls and runs
them on one worker or on all, whichever ran faster lately; the result is the same either way.
"""

from __future__ import annotations

import math
import statistics
from collections import deque

import numba
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

#: Waiting loops (~20 to 100 us; a short phase on a quiet machine waits well under 1 us) after
#: which a waiting worker gives its core away on every further loop: the worker it waits for may
#: be waiting for a core.
SPINS_BEFORE_YIELD = 20000


@intrinsic
def _fetch_add(typingctx, array, index, value):
    """``array[index] += value`` atomically; returns the value before (int64 arrays)."""
    signature = types.int64(array, types.intp, types.int64)

    def codegen(context, builder, sig, args):
        pointer = _pointer(context, builder, sig.args[0], args[0], args[1])
        return builder.atomic_rmw("add", pointer, args[2], "seq_cst")

    return signature, codegen


@intrinsic
def _load_acquire(typingctx, array, index):
    """``array[index]`` read with acquire ordering (int64 arrays)."""
    signature = types.int64(array, types.intp)

    def codegen(context, builder, sig, args):
        return builder.load_atomic(_pointer(context, builder, sig.args[0], args[0], args[1]), "acquire", 8)

    return signature, codegen


@intrinsic
def _yield_core(typingctx):
    """POSIX ``sched_yield()``: let another thread run on this core."""
    signature = types.int32()

    def codegen(context, builder, sig, args):
        function = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(32), []), "sched_yield")
        return builder.call(function, [])

    return signature, codegen


def _pointer(context, builder, array_type, array, index):
    structure = context.make_array(array_type)(context, builder, array)
    return cgutils.get_item_pointer(context, builder, array_type, structure, [index])


@numba.njit(cache=True)
def claim(counters, phase, part, parts):
    """True for the one caller that takes ``part`` of ``phase`` (of ``parts`` parts)."""
    return _fetch_add(counters, phase * (parts + 1) + part, 1) == 0


@numba.njit(cache=True)
def finish(counters, phase, parts):
    """Count one claimed part of ``phase`` as done (after its writes)."""
    _fetch_add(counters, phase * (parts + 1) + parts, 1)


@numba.njit(cache=True)
def wait(counters, phase, parts):
    """Return once all ``parts`` parts of ``phase`` are done."""
    done = phase * (parts + 1) + parts
    spins = 0
    while _load_acquire(counters, done) < parts:
        spins += 1
        if spins >= SPINS_BEFORE_YIELD:
            _yield_core()



class WorkerCount:
    """Run a work-sharing region on one worker or on all threads, whichever ran faster lately.

    Each choice keeps the medians of its last WINDOW timed calls.  The first call after the
    choice changes is not timed: it pays for waking the threads (or for compiling).  The faster
    choice runs; every ``interval`` calls, or at once when the running choice's median grows past
    the other's, the other choice runs WINDOW + 1 calls afresh (a probe) and takes over if its
    median is lower.  The interval starts at PROBE_INTERVAL calls and doubles, up to
    MAX_PROBE_INTERVAL, while probes lose.  ``chosen`` counts the calls run on one worker and on
    all threads.
    """

    WINDOW = 5
    PROBE_INTERVAL = 30
    MAX_PROBE_INTERVAL = 1920

    def __init__(self) -> None:
        self._recent = (deque(maxlen=self.WINDOW), deque(maxlen=self.WINDOW))  # one worker, all threads
        self._best = 1
        self._choice = 1
        self._previous = -1
        self._timed = False
        self._probe_left = 0
        self._calls = 0
        self._interval = self.PROBE_INTERVAL
        self.chosen = [0, 0]

    def _median(self, choice: int) -> float:
        recent = self._recent[choice]
        return statistics.median(recent) if len(recent) == self.WINDOW else math.inf

    def parts(self, threads: int) -> int:
        """The workers for the next call with ``threads`` threads available."""
        if threads == 1:
            self._choice, self._timed = 0, False
            self.chosen[0] += 1
            return 1
        best, other = self._best, 1 - self._best
        if self._probe_left == 0 and len(self._recent[best]) == self.WINDOW:
            if (len(self._recent[other]) < self.WINDOW or self._calls >= self._interval
                    or self._median(best) > self._median(other)):
                self._probe_left = self.WINDOW + 1
                self._recent[other].clear()
                self._calls = 0
        if self._probe_left > 0:
            choice = other
        else:
            choice = best
            self._calls += 1
        self._timed = choice == self._previous
        self._previous = self._choice = choice
        self.chosen[choice] += 1
        return threads if choice else 1

    def record(self, seconds: float) -> None:
        """The wall time (s) of the call just made with :meth:`parts`' answer."""
        if self._timed:
            self._recent[self._choice].append(seconds)
        if self._probe_left > 0:
            self._probe_left -= 1
            if self._probe_left == 0:
                if self._median(1 - self._best) < self._median(self._best):
                    self._best = 1 - self._best
                    self._interval = self.PROBE_INTERVAL
                else:
                    self._interval = min(2 * self._interval, self.MAX_PROBE_INTERVAL)
