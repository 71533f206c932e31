"""The Scene protocol every scene follows (granular, cradle, cloth).

A scene is three things (after Brax's ``System``/``State`` split):

* ``model``  a frozen dataclass of what no step changes (masses, radii, constraint indices,
  obstacle shapes), built once by the scene's builder function;
* ``state``  a dataclass whose fields are all NumPy arrays (positions, velocities, solver
  history, emitter counters ...); a step changes these in place and nothing else;
* a module-level ``step(model, state, dt)`` that runs the kernels.

The :class:`Scene` class is the thin, validated wrapper.  It keeps simulated time, guards every
step against divergence (the state before a failing step is restored and stays readable), and
saves/loads checkpoints generically from ``params`` and the state arrays, so a subclass only
supplies the builder, the step and the scene-specific views (``energy()``, ``draw()``).

Randomness during a step must be counter-based or keep its generator state inside ``state``;
otherwise a resumed run could not match an uninterrupted one bit for bit.
"""

from __future__ import annotations

import abc
import dataclasses
import hashlib
from typing import Any, ClassVar

import numba
import numpy as np

from .. import _validate
from ..draw import DrawList
from ..errors import SimulationDiverged


@numba.njit(cache=True)
def _first_non_finite(flat):
    """Index of the first NaN/Inf in a 1-D array, or -1."""
    finite = True
    for i in range(flat.shape[0]):  # branch-free, so it vectorises: x - x is 0 unless x is NaN/Inf
        finite &= flat[i] - flat[i] == 0.0
    if finite:
        return -1
    for i in range(flat.shape[0]):
        if not np.isfinite(flat[i]):
            return i
    return -1


def state_arrays(state: Any) -> dict[str, np.ndarray]:
    """The named arrays of a state dataclass, in field order."""
    return {f.name: getattr(state, f.name) for f in dataclasses.fields(state)}


class Scene(abc.ABC):
    """Common protocol of physim's scenes.

    Subclasses set ``scene_name``, store their validated constructor arguments in
    ``self.params`` (JSON-serialisable values only: they go into checkpoints), build
    ``self.model`` and implement :meth:`_initial_state`, :meth:`_advance`, :meth:`energy`
    and :meth:`draw`; then call :meth:`_start`.

    Attributes
    ----------
    time : float
        Simulated seconds since construction or :meth:`reset`.
    steps : int
        Calls of :meth:`step` completed.
    """

    scene_name: ClassVar[str] = "scene"
    params: dict[str, Any]
    model: Any
    state: Any

    # --- subclass interface ------------------------------------------------------------
    @abc.abstractmethod
    def _initial_state(self) -> Any:
        """A fresh state dataclass (all fields NumPy arrays) for time 0."""

    @abc.abstractmethod
    def _advance(self, dt: float) -> None:
        """Advance ``self.state`` in place by ``dt`` seconds (sub-stepping as configured)."""

    @abc.abstractmethod
    def energy(self) -> dict[str, float]:
        """Energies in J: ``{"kinetic": ..., "potential": ..., "total": ...}``."""

    @abc.abstractmethod
    def draw(self) -> DrawList:
        """The batches a viewer draws for the current state."""

    def _divergence(self) -> str | None:
        """Why the state just computed is unusable, or None.  Default: any NaN/Inf.

        Subclasses add cheap physical bounds (e.g. a speed limit) and call ``super()``.
        """
        for name, array in state_arrays(self.state).items():
            if array.dtype.kind == "f":
                index = _first_non_finite(array.reshape(-1))
                if index >= 0:
                    return f"{name} is not finite (flat index {index})"
        return None

    # --- common behaviour ----------------------------------------------------------------
    def _start(self) -> None:
        """Create the initial state and the backup buffers (call at the end of __init__)."""
        self.state = self._initial_state()
        self._backup = dataclasses.replace(self.state, **{k: v.copy() for k, v in state_arrays(self.state).items()})
        self.time = 0.0
        self.steps = 0

    def step(self, dt: float) -> None:
        """Advance the scene by ``dt`` seconds (0 < dt <= 1 s).

        Raises
        ------
        SimulationDiverged
            If the new state is not finite or breaks the scene's documented bound.  The
            state from before this call is restored, so ``scene.state`` stays readable.
        """
        dt = _validate.positive("dt", dt, high=1.0)
        current = state_arrays(self.state)
        backup = state_arrays(self._backup)
        for name, array in current.items():
            np.copyto(backup[name], array)
        try:
            self._advance(dt)
            reason = self._divergence()
        except SimulationDiverged:
            self._restore(backup)
            raise
        if reason is not None:
            self._restore(backup)
            raise SimulationDiverged(self.steps, reason)
        self.time += dt
        self.steps += 1

    def _restore(self, backup: dict[str, np.ndarray]) -> None:
        for name, array in state_arrays(self.state).items():
            np.copyto(array, backup[name])

    def reset(self) -> None:
        """Return to the initial state at time 0."""
        self._start()

    def state_digest(self) -> str:
        """SHA-256 over every state array's bytes (determinism checks)."""
        digest = hashlib.sha256()
        for name, array in state_arrays(self.state).items():
            digest.update(name.encode())
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()

    def save(self, path) -> None:
        """Write parameters, time and state to ``path`` (.npz).  See :mod:`physim.checkpoint`."""
        from ..checkpoint import save_scene

        save_scene(self, path)

    @classmethod
    def load(cls, path):
        """Rebuild a scene saved by :meth:`save`; stepping it continues bit for bit."""
        from ..checkpoint import load_scene

        return load_scene(cls, path)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"
