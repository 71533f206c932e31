"""Exceptions raised by physim.

``ConfigError`` is raised for bad input before anything runs; it subclasses ``ValueError`` so
code that already catches ``ValueError`` keeps working.  ``SimulationDiverged`` is raised by a
step whose result is non-finite or whose energy passed a documented bound; the scene's state is
left as it was before that step.
"""

from __future__ import annotations


class PhysimError(Exception):
    """Base class of every exception physim raises on purpose."""


class ConfigError(PhysimError, ValueError):
    """A parameter is out of its allowed range, of the wrong shape or dtype, or not finite.

    The message names the parameter, the value received and what is allowed.
    """


class SimulationDiverged(PhysimError):
    """A step produced NaN/Inf or runaway energy.

    Attributes
    ----------
    step : int
        Index of the failing step (the number of steps completed before it).
    quantity : str
        What diverged, e.g. ``"positions"`` or ``"kinetic energy"``.
    """

    def __init__(self, step: int, quantity: str, detail: str = "") -> None:
        self.step = int(step)
        self.quantity = str(quantity)
        message = f"simulation diverged at step {self.step}: {self.quantity}"
        if detail:
            message += f" ({detail})"
        super().__init__(message)
