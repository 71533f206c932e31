"""physim: vectorised NumPy/Numba real-time physics.

Integrators with measured accuracy and stability, a uniform-grid broad phase, exact narrow-phase
contacts, XPBD constraints and three scenes (granular box, Newton's cradle, cloth flag).  The
core draws nothing: scenes hand a :class:`DrawList` to any viewer.

Submodules and the names they define are imported on first use, so ``import physim`` loads
neither NumPy nor Numba: NumPy comes with the first name that needs it, Numba with the first
kernel module, and each kernel is loaded from Numba's on-disk cache (compiled, the first time)
when it is first called.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from .errors import ConfigError, PhysimError, SimulationDiverged

__version__ = "0.1.0"

_SUBMODULES = ("integrators", "problems", "study", "grid", "collide", "constraints", "scenes",
               "checkpoint", "draw", "stepper", "errors")

#: Public names defined in a submodule (imported with it, on first use: they need NumPy).
_LAZY_NAMES = {"integrate": "integrators", "FixedStepper": "stepper", "DrawList": "draw"}

__all__ = ["__version__", "set_num_threads", "integrate", "FixedStepper", "DrawList",
           "PhysimError", "ConfigError", "SimulationDiverged", *_SUBMODULES]

if TYPE_CHECKING:  # pragma: no cover
    from . import checkpoint, collide, constraints, draw, grid, integrators, problems, scenes, stepper, study
    from .draw import DrawList
    from .integrators import integrate
    from .stepper import FixedStepper


def set_num_threads(n: int) -> None:
    """Use ``n`` threads in parallel kernels (wraps ``numba.set_num_threads``).

    Parameters
    ----------
    n : int
        From 1 to ``numba.config.NUMBA_NUM_THREADS``, the threads Numba started with (the
        environment variable ``NUMBA_NUM_THREADS`` before the first ``import physim`` sets it;
        by default every core).  Results do not depend on ``n``.

    Raises
    ------
    ConfigError
        If ``n`` is not an integer in [1, ``numba.config.NUMBA_NUM_THREADS``].
    """
    import numba

    from . import _validate

    started = numba.config.NUMBA_NUM_THREADS
    try:
        threads = _validate.integer("n", n, low=1, high=started)
    except ConfigError as error:
        raise ConfigError(f"{error}; this process started {started} Numba thread(s) (set NUMBA_NUM_THREADS "
                          "before start-up to allow more)") from None
    numba.set_num_threads(threads)


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    if name in _LAZY_NAMES:
        return getattr(importlib.import_module(f".{_LAZY_NAMES[name]}", __name__), name)
    raise AttributeError(f"module 'physim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
