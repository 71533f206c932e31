"""Input checks shared by every public constructor, setter, step, loader and the command line.

Each helper returns the cleaned value or raises :class:`physim.errors.ConfigError` whose message
names the parameter, the value received and the allowed range, e.g.
``radius must be a finite number > 0 (got -1.0)``.  Whatever a caller passes (Python ints of any
size, NumPy scalars and arrays, nested or ragged sequences, bools, strings, None) the answer is
the cleaned value or a ConfigError: never a TypeError, an OverflowError or a RecursionError.

Limits
------
Magnitudes beyond these are refused wherever they enter, because a float64 step cannot
resolve them or no physical scene reaches them:

=====================  =========  ==========================================================
``MAX_ACCELERATION``   1e4 m/s^2  gravity (about 1000 g)
``MAX_WIND_SPEED``     1e3 m/s    mean wind of the cloth (three times the speed of sound)
``MAX_COORDINATE``     1e6 m      any position, collider centre or size
``MIN_LENGTH``         1e-4 m     the smallest radius of a particle, ball or collider, or cloth spacing
``MAX_SPEED``          1e4 m/s    a velocity set by hand (``place``) or read from a file
``MIN_STEP``           1e-9 s     the shortest ``Scene.step(dt)``
``MAX_STEPS``          2**53      the most steps one call may ask for (exact in a float64)
``MAX_HISTORY``        1e13       an integrator history entry read from a file: a velocity, or an
                                  acceleration that changes a speed by MAX_SPEED within MIN_STEP
=====================  =========  ==========================================================
"""

from __future__ import annotations

import math
import numbers
from typing import Iterable, Sequence

import numpy as np

from .errors import ConfigError

FLOAT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))

MAX_ACCELERATION = 1.0e4
MAX_WIND_SPEED = 1.0e3
MAX_COORDINATE = 1.0e6
MAX_SPEED = 1.0e4
MIN_LENGTH = 1.0e-4
MIN_STEP = 1.0e-9
MAX_STEPS = 2**53
MAX_HISTORY = MAX_SPEED / MIN_STEP
_INT64_LOW, _INT64_HIGH = -(2**63), 2**63 - 1


def describe(value: object) -> str:
    """A short description of any value (repr can fail on deep nesting or huge ints)."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        return f"an integer of {len(str(abs(value))) if value.bit_length() < 10_000 else 'over 3000'} digits"
    try:
        text = repr(value)
    except (RecursionError, ValueError):
        return f"a {type(value).__name__} too deeply nested or too large to print"
    return abbreviate(text)


def abbreviate(text: str, limit: int = 60) -> str:
    """``text`` cut to ``limit`` characters (ending in "..."), so a message never repeats a huge value."""
    return text if len(text) <= limit else text[:limit - 3] + "..."


def number(name: str, value: object, *, low: float | None = None, high: float | None = None,
           low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as a finite float within [low, high] (open ends where asked)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} must be a real number (got {describe(value)})")
    try:
        result = float(value)
    except OverflowError:  # a Python int beyond float64
        result = math.inf if value > 0 else -math.inf
    bounds = []
    if low is not None:
        bounds.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        bounds.append(f"{'<' if high_open else '<='} {high:g}")
    allowed = f"a finite number {' and '.join(bounds)}".rstrip()
    if not math.isfinite(result):
        raise ConfigError(f"{name} must be {allowed} (got {describe(value)})")
    if low is not None and (result < low or (low_open and result == low)):
        raise ConfigError(f"{name} must be {allowed} (got {describe(value)})")
    if high is not None and (result > high or (high_open and result == high)):
        raise ConfigError(f"{name} must be {allowed} (got {describe(value)})")
    return result


def positive(name: str, value: object, *, high: float | None = None) -> float:
    """Return ``value`` as a finite float > 0 (and <= high when given)."""
    return number(name, value, low=0.0, low_open=True, high=high)


def integer(name: str, value: object, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int within [low, high] (and always within int64, which kernels take)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be an integer (got {describe(value)})")
    result = int(value)
    low = _INT64_LOW if low is None else max(low, _INT64_LOW)
    high = _INT64_HIGH if high is None else min(high, _INT64_HIGH)
    if result < low or result > high:
        text = {_INT64_LOW: "-2**63", _INT64_HIGH: "2**63 - 1"}
        raise ConfigError(f"{name} must be an integer in [{text.get(low, low)}, {text.get(high, high)}] "
                          f"(got {describe(result)})")
    return result


def path(name: str, value: object):
    """Return ``value`` as a :class:`pathlib.Path`; it must be a str or an os.PathLike of str."""
    import os
    from pathlib import Path

    if isinstance(value, str) or (isinstance(value, os.PathLike) and isinstance(os.fspath(value), str)):
        return Path(value)
    raise ConfigError(f"{name} must be a file path (str or os.PathLike) (got {describe(value)})")


def flag(name: str, value: object) -> bool:
    """Return ``value`` as a bool; only True and False (Python or NumPy) are accepted."""
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigError(f"{name} must be True or False (got {describe(value)})")
    return bool(value)


def choice(name: str, value: object, options: Iterable[str]) -> str:
    """Return ``value`` if it is one of the strings ``options``."""
    options = tuple(options)
    if not isinstance(value, str) or value not in options:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, options))} (got {describe(value)})")
    return value


def _as_array(name: str, value: object, wanted: str) -> np.ndarray:
    """``np.asarray(value)``; input NumPy cannot convert (ragged, too deeply nested) is a
    ConfigError saying ``wanted``."""
    try:
        return np.asarray(value)
    except (TypeError, ValueError, OverflowError, RecursionError):
        raise ConfigError(f"{name} must be {wanted} (got {describe(value)})") from None


def _numeric_array(name: str, value: object, wanted: str) -> np.ndarray:
    """:func:`_as_array` for real numbers only: strings, bools and objects (ragged or huge-int
    input) are a ConfigError saying ``wanted``."""
    array = _as_array(name, value, wanted)
    if array.dtype.kind not in "iuf":
        raise ConfigError(f"{name} must be {wanted} (got {describe(value)})")
    return array


def vector(name: str, value: object, length: int = 3, *, max_norm: float | None = None) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (length,), of norm <= ``max_norm``."""
    wanted = f"{length} finite numbers" + ("" if max_norm is None else f" of norm <= {max_norm:g}")
    array = _numeric_array(name, value, wanted).astype(np.float64)
    if array.shape != (length,) or not np.all(np.isfinite(array)):
        raise ConfigError(f"{name} must be {wanted} (got {describe(value)})")
    with np.errstate(over="ignore"):  # the norm of (1e308, 0, 0) is inf, and refused
        norm = float(np.linalg.norm(array))
    if max_norm is not None and not norm <= max_norm:
        raise ConfigError(f"{name} must be {wanted} (got {describe(value)})")
    return array


def dtype(name: str, value: object) -> np.dtype:
    """Return ``value`` as float32 or float64."""
    try:
        result = np.dtype(value)  # type: ignore[arg-type]
    except TypeError:
        result = None
    if result is None or result not in FLOAT_DTYPES:  # (None == float64 dtype is True in NumPy)
        raise ConfigError(f"{name} must be float32 or float64 (got {describe(value)})")
    return result


def points(name: str, value: object, *, columns: int = 3, dtypes: Sequence[np.dtype] = FLOAT_DTYPES,
           rows: int | None = None, copy: bool = False, max_abs: float | None = None) -> np.ndarray:
    """Return ``value`` as a finite C-contiguous (N, columns) float array with |entries| <= max_abs.

    float32 and float64 input keep their dtype; integer input becomes float64.  A copy is made
    only when needed (or when ``copy`` is true).
    """
    names = " or ".join(str(d) for d in dtypes)
    array = _as_array(name, value, f"an (N, {columns}) array of {names}")
    if array.dtype.kind in "iu":
        array = array.astype(np.float64)
    if array.dtype not in dtypes:
        raise ConfigError(f"{name} must have dtype {names} (got {array.dtype})")
    if array.ndim != 2 or array.shape[1] != columns or (rows is not None and array.shape[0] != rows):
        want = f"({'N' if rows is None else rows}, {columns})"
        raise ConfigError(f"{name} must have shape {want} (got {array.shape})")
    if not np.all(np.isfinite(array)):
        bad = int(np.argmax(~np.isfinite(array).all(axis=1)))
        raise ConfigError(f"{name} must be finite (row {bad} is {array[bad].tolist()})")
    if max_abs is not None and array.size and not float(np.max(np.abs(array))) <= max_abs:
        bad = int(np.argmax(np.max(np.abs(array), axis=1)))
        raise ConfigError(f"{name} must have entries within +-{max_abs:g} (row {bad} is {array[bad].tolist()})")
    return np.array(array, order="C", copy=True) if copy else np.ascontiguousarray(array)


def state_values(name: str, array: np.ndarray, *, low: float | None = None, high: float | None = None,
                 allowed: Sequence[int] | None = None) -> None:
    """Check that every value of a state array lies in [low, high] (or in ``allowed``).

    For arrays read from files (checkpoints): kernels index with these values, so one out of
    range would read or write outside an array.  The message names the array, the first bad
    flat index and the range.
    """
    flat = array.reshape(-1)
    if allowed is not None:
        bad = ~np.isin(flat, np.asarray(allowed))
        wanted = f"one of {list(allowed)}"
    else:
        bad = ~np.isfinite(flat) if flat.dtype.kind == "f" else np.zeros(flat.shape, dtype=bool)
        if low is not None:
            bad |= flat < low
        if high is not None:
            bad |= flat > high
        wanted = f"in [{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}]"
    if np.any(bad):
        index = int(np.argmax(bad))
        raise ConfigError(f"{name} must hold values {wanted} (flat index {index} is {flat[index]!r})")


def permutation(name: str, array: np.ndarray) -> None:
    """Check that a 1-D int array holds each of 0 .. len - 1 once."""
    n = array.shape[0]
    state_values(name, array, low=0, high=n - 1)
    if np.unique(array).shape[0] != n:
        raise ConfigError(f"{name} must be a permutation of 0 .. {n - 1} (a value repeats)")
