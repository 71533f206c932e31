"""physim: vectorised NumPy/Numba real-time physics.

Integrators with measured accuracy and stability, a uniform-grid broad phase, exact narrow-phase
contacts, XPBD constraints and three scenes (granular box, Newton's cradle, cloth flag).  The
core draws nothing: scenes hand a :class:`DrawList` to any viewer.

Submodules are imported on first use, so ``import physim`` stays light (NumPy only; Numba loads
when a kernel module is first touched, and kernels compile on first call).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from .draw import DrawList
from .errors import ConfigError, PhysimError, SimulationDiverged
from .stepper import FixedStepper

__version__ = "0.1.0"

_SUBMODULES = ("integrators", "problems", "study", "grid", "collide", "constraints", "scenes",
               "checkpoint", "draw", "stepper", "errors")

__all__ = ["__version__", "set_num_threads", "integrate", "FixedStepper", "DrawList",
           "PhysimError", "ConfigError", "SimulationDiverged", *_SUBMODULES]

if TYPE_CHECKING:  # pragma: no cover
    from . import checkpoint, collide, constraints, grid, integrators, problems, scenes, study
    from .integrators import integrate


def set_num_threads(n: int) -> None:
    """Use ``n`` threads in parallel kernels (wraps ``numba.set_num_threads``).

    ``n`` must be between 1 and ``numba.config.NUMBA_NUM_THREADS`` (set that environment
    variable before start-up to allow more).  Results do not depend on ``n``.
    """
    import numba

    from . import _validate

    numba.set_num_threads(_validate.integer("n", n, low=1, high=numba.config.NUMBA_NUM_THREADS))


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    if name == "integrate":
        from .integrators import integrate

        return integrate
    raise AttributeError(f"module 'physim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
