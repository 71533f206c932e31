"""Fixed time step with an accumulator (Gaffer on Games, "Fix your timestep").

Wall-clock frame times vary; physics must not.  The stepper accumulates real elapsed time and
runs whole steps of ``dt``; what is left over (less than one step) becomes the interpolation
factor ``alpha`` a renderer uses to blend the previous and the current state::

    accumulator += elapsed
    while accumulator >= dt and steps < max_steps_per_frame:  step(dt); accumulator -= dt
    alpha = accumulator / dt                                    # in [0, 1)

``max_steps_per_frame`` caps the work per frame: when the simulation cannot keep up, time is
dropped instead of queueing ever more steps (the "spiral of death").
"""

from __future__ import annotations

import math
from typing import Callable

from . import _validate
from .errors import ConfigError


class FixedStepper:
    """Run a step function at a fixed rate from variable frame times.

    Parameters
    ----------
    dt : float
        Step length in s (default 1/60).
    max_steps_per_frame : int
        Most steps one :meth:`advance` call runs (1..1000).  Time beyond that is discarded and
        counted in :attr:`dropped_seconds`.

    Examples
    --------
    >>> stepper = FixedStepper(0.01)
    >>> calls = []
    >>> alpha = stepper.advance(0.025, calls.append)
    >>> len(calls), round(alpha, 6)
    (2, 0.5)
    """

    def __init__(self, dt: float = 1.0 / 60.0, max_steps_per_frame: int = 8) -> None:
        self.dt = _validate.positive("dt", dt, high=10.0)
        self.max_steps_per_frame = _validate.integer("max_steps_per_frame", max_steps_per_frame, low=1, high=1000)
        self.accumulator = 0.0
        self.total_steps = 0
        self.dropped_seconds = 0.0

    def advance(self, elapsed_seconds: float, step_fn: Callable[[float], object]) -> float:
        """Add ``elapsed_seconds`` of real time, run the whole steps due, return alpha in [0, 1).

        ``step_fn(dt)`` is called once per step.  Any finite ``elapsed_seconds >= 0`` is taken:
        what exceeds ``max_steps_per_frame`` steps is dropped, and the accumulator keeps less
        than one step.
        """
        elapsed = _validate.number("elapsed_seconds", elapsed_seconds, low=0.0)
        if not callable(step_fn):
            raise ConfigError(f"step_fn must be a callable step_fn(dt) (got {_validate.describe(step_fn)})")
        self.accumulator += elapsed
        steps = 0
        while self.accumulator >= self.dt and steps < self.max_steps_per_frame:
            step_fn(self.dt)
            self.accumulator -= self.dt
            steps += 1
        self.total_steps += steps
        if self.accumulator >= self.dt:
            # Clamped: keep only the fraction of a step (fmod is exact, whatever the backlog's
            # size), drop the rest.  A remainder within 1e-9 steps of a whole step is a whole
            # step lost to rounding (0.96 s / 0.01 s = 95.999...): it is dropped too.
            remainder = math.fmod(self.accumulator, self.dt)
            if remainder > self.dt * (1.0 - 1e-9):
                remainder = 0.0
            self.dropped_seconds += self.accumulator - remainder
            self.accumulator = remainder
        return min(max(self.accumulator / self.dt, 0.0), 1.0 - 1e-12)

    def reset(self) -> None:
        """Forget accumulated time."""
        self.accumulator = 0.0
        self.total_steps = 0
        self.dropped_seconds = 0.0
