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

from .. import _validate, checkpoint
from ..draw import DrawList
from ..errors import ConfigError, SimulationDiverged


#: Byte alignment of each array in a state buffer (a cache line).
_ALIGNMENT = 64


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


def _copy_arrays(source: Any, target: Any) -> None:
    """Copy every array of the state ``source`` into the same-named array of ``target``."""
    targets = state_arrays(target)
    for name, array in state_arrays(source).items():
        np.copyto(targets[name], array)


class _StateBuffer:
    """A state dataclass whose arrays are views of one contiguous buffer, floating-point ones
    first, so the guard of :meth:`Scene.step` copies and checks it in one pass each.

    Attributes
    ----------
    state : dataclass
        The state, with every array a view of ``buffer`` (the same values as the one given).
    buffer : (bytes,) uint8
    floats : (m,) float64 or None
        The float64 arrays, one after another (the gaps between them are zero); None when the
        state also holds other floating-point arrays.
    """

    def __init__(self, state: Any) -> None:
        arrays = state_arrays(state)
        order = sorted(arrays, key=lambda name: arrays[name].dtype.kind != "f")  # stable: floats first
        offsets, end = {}, 0
        for name in order:
            offsets[name] = end
            end += -(-arrays[name].nbytes // _ALIGNMENT) * _ALIGNMENT
        self.buffer = np.zeros(end + _ALIGNMENT, dtype=np.uint8)
        start = -self.buffer.ctypes.data % _ALIGNMENT  # the first aligned byte
        self.buffer = self.buffer[start:start + end]
        views = {}
        for name in order:
            array = arrays[name]
            view = self.buffer[offsets[name]:offsets[name] + array.nbytes].view(array.dtype).reshape(array.shape)
            np.copyto(view, array)
            views[name] = view
        self.state = dataclasses.replace(state, **views)
        self._views = views
        float_kinds = {arrays[name].dtype for name in order if arrays[name].dtype.kind == "f"}
        float_end = max((offsets[n] + arrays[n].nbytes for n in order if arrays[n].dtype.kind == "f"), default=0)
        self.floats = self.buffer[:float_end].view(np.float64) if float_kinds <= {np.dtype(np.float64)} else None
        self._float_starts = [(offsets[name], name) for name in order  # an empty array starts where the next does
                              if arrays[name].dtype.kind == "f" and arrays[name].size]

    def holds(self, state: Any) -> bool:
        """Whether ``state`` still has this buffer's views as its arrays (none was replaced)."""
        return all(getattr(state, name) is view for name, view in self._views.items())

    def copy_from(self, other: "_StateBuffer") -> None:
        """This buffer's values become ``other``'s (of the same layout).

        One thread: a parallel copy saved ~20 us of the 2000 pour's ~1 MB on a quiet host and
        cost ~300 us when another process kept a core busy (its threads wait for each other)."""
        np.copyto(self.buffer, other.buffer)

    def non_finite(self) -> str | None:
        """Which array holds a NaN/Inf (and where), or None."""
        index = _first_non_finite(self.floats)
        if index < 0:
            return None
        start, name = max(entry for entry in self._float_starts if entry[0] <= 8 * index)
        return f"{name} is not finite (flat index {index - start // 8})"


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
        if self._buffer.floats is not None and self._buffer.holds(self.state):
            return self._buffer.non_finite()
        for name, array in state_arrays(self.state).items():
            if array.dtype.kind == "f":
                index = _first_non_finite(array.reshape(-1))
                if index >= 0:
                    return f"{name} is not finite (flat index {index})"
        return None

    # --- common behaviour ----------------------------------------------------------------
    def _start(self) -> None:
        """Create the initial state and the backup buffers (call at the end of __init__).

        The state's arrays become views of one buffer (``_StateBuffer``), and so do the
        backup's: the guard of :meth:`step` then copies one buffer and checks one array.
        """
        self._buffer = _StateBuffer(self._initial_state())
        self.state = self._buffer.state
        self._backup = _StateBuffer(self.state)
        self.time = 0.0
        self.steps = 0

    def step(self, dt: float) -> None:
        """Advance the scene by ``dt`` seconds (``MIN_STEP`` = 1e-9 s <= dt <= 1 s).

        Raises
        ------
        ConfigError
            If ``dt`` is out of range or the scene cannot take it (nothing has changed then).
        SimulationDiverged
            If the new state is not finite, breaks the scene's documented bound, or the step
            failed on a value it computed.  The state from before this call is restored (as it
            is after any exception inside the step), so ``scene.state`` stays readable.
        """
        dt = _validate.number("dt", dt, low=_validate.MIN_STEP, high=1.0)
        self._check_step(dt)
        if self._buffer.holds(self.state):
            self._backup.copy_from(self._buffer)
        else:  # a caller replaced a state array: copy them one by one
            _copy_arrays(self.state, self._backup.state)
        try:
            self._advance(dt)
            reason = self._divergence()
        except SimulationDiverged:
            self._restore(self._backup.state)
            raise
        except (ArithmeticError, ValueError) as error:
            # A value the step computed was unusable (a division by zero, an overflow, a
            # kernel's own check): that is a divergence, and the half-stepped state is undone.
            self._restore(self._backup.state)
            raise SimulationDiverged(self.steps, "the step failed", f"{type(error).__name__}: {error}") from error
        except BaseException:  # a bug or an interrupt: undo the half-step, then let it through
            self._restore(self._backup.state)
            raise
        if reason is not None:
            self._restore(self._backup.state)
            raise SimulationDiverged(self.steps, reason)
        self.time += dt
        self.steps += 1

    def _check_step(self, dt: float) -> None:
        """Raise ConfigError if this scene cannot take a step of ``dt`` seconds (before anything
        changes).  Default: any dt the base class accepts."""

    def _check_state(self) -> None:
        """Raise ConfigError unless ``self.state`` is one a step can start from.

        :meth:`load` calls it on the arrays read from a file, so it must check everything a
        kernel trusts: indices within their arrays, counts within capacity, flags being flags.
        The default checks what every step result satisfies: :meth:`_divergence` finds nothing
        (finite, within the scene's physical bound).  Subclasses add their index and range
        checks and call ``super()``.
        """
        reason = self._divergence()
        if reason is not None:
            raise ConfigError(f"the state is not one a step can start from: {reason}")

    def _restore(self, backup: Any) -> None:
        """Copy the state dataclass ``backup`` (of the same layout) into ``self.state``."""
        _copy_arrays(backup, self.state)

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
        """Write parameters, time and state to ``path`` (.npz), atomically.  See
        :mod:`physim.checkpoint` for the format."""
        checkpoint.write(path, self.scene_name, self.params, self.time, self.steps, state_arrays(self.state))

    @classmethod
    def load(cls, path):
        """Rebuild a scene saved by :meth:`save`; stepping it continues bit for bit.

        Nothing in the file is trusted: the header (:func:`physim.checkpoint.read`), the
        parameters (through the constructor, as strictly as a call by hand), every state array's
        dtype and shape, and its values (:meth:`_check_state`: finite, counts within capacity,
        indices inside their arrays, permutations being permutations, magnitudes within
        :mod:`physim._validate`'s limits) are checked before the scene is returned; the model
        is re-derived from the parameters, never read.

        Raises
        ------
        ConfigError
            If the file is not a checkpoint of this scene class, or any of the above fails.
        """
        saved = checkpoint.read(path)
        if saved.scene != cls.scene_name:
            raise ConfigError(f"checkpoint holds a {saved.scene!r} scene, not {cls.scene_name!r}")
        try:
            scene = cls(**saved.params)
        except TypeError as error:  # an unknown keyword
            raise ConfigError(f"checkpoint params do not fit {cls.__name__} ({error})") from None
        except ConfigError as error:
            raise ConfigError(f"checkpoint params: {error}") from None
        state = state_arrays(scene.state)
        unknown = sorted(set(saved.arrays) - set(state))
        if unknown:
            raise ConfigError(f"checkpoint has state arrays a {cls.scene_name} scene does not have: {unknown}")
        for name, array in state.items():
            stored = saved.arrays.get(name)
            if stored is None:
                raise ConfigError(f"checkpoint lacks state array {name!r}")
            if stored.shape != array.shape or stored.dtype != array.dtype:
                raise ConfigError(
                    f"checkpoint state {name!r} has shape {stored.shape} dtype {stored.dtype}; "
                    f"the scene needs {array.shape} {array.dtype}")
            np.copyto(array, stored)
        scene._check_state()
        scene.time = saved.time
        scene.steps = saved.steps
        return scene

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{type(self).__name__}({args})"
