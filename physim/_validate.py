"""Input checks shared by every public constructor and function.

Each helper returns the cleaned value or raises :class:`physim.errors.ConfigError` whose message
names the parameter, the value received and the allowed range, e.g.
``radius must be a finite number > 0 (got -1.0)``.
"""

from __future__ import annotations

import math
import numbers
from typing import Iterable, Sequence

import numpy as np

from .errors import ConfigError

FLOAT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def _describe(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def number(name: str, value: object, *, low: float | None = None, high: float | None = None,
           low_open: bool = False, high_open: bool = False) -> float:
    """Return ``value`` as a finite float within [low, high] (open ends where asked)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{name} must be a real number (got {_describe(value)})")
    result = float(value)
    bounds = []
    if low is not None:
        bounds.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        bounds.append(f"{'<' if high_open else '<='} {high:g}")
    allowed = f"a finite number {' and '.join(bounds)}".rstrip()
    if not math.isfinite(result):
        raise ConfigError(f"{name} must be {allowed} (got {_describe(value)})")
    if low is not None and (result < low or (low_open and result == low)):
        raise ConfigError(f"{name} must be {allowed} (got {_describe(value)})")
    if high is not None and (result > high or (high_open and result == high)):
        raise ConfigError(f"{name} must be {allowed} (got {_describe(value)})")
    return result


def positive(name: str, value: object, *, high: float | None = None) -> float:
    """Return ``value`` as a finite float > 0 (and <= high when given)."""
    return number(name, value, low=0.0, low_open=True, high=high)


def integer(name: str, value: object, *, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` as an int within [low, high]."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ConfigError(f"{name} must be an integer (got {_describe(value)})")
    result = int(value)
    if (low is not None and result < low) or (high is not None and result > high):
        lo = "-inf" if low is None else str(low)
        hi = "inf" if high is None else str(high)
        raise ConfigError(f"{name} must be an integer in [{lo}, {hi}] (got {result})")
    return result


def choice(name: str, value: object, options: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``options``."""
    options = tuple(options)
    if value not in options:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, options))} (got {_describe(value)})")
    return value  # type: ignore[return-value]


def vector(name: str, value: object, length: int = 3) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (length,)."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be {length} finite numbers (got {_describe(value)})") from None
    if array.shape != (length,) or not np.all(np.isfinite(array)):
        raise ConfigError(f"{name} must be {length} finite numbers (got {_describe(value)})")
    return array


def dtype(name: str, value: object) -> np.dtype:
    """Return ``value`` as float32 or float64."""
    try:
        result = np.dtype(value)  # type: ignore[arg-type]
    except TypeError:
        result = None
    if result is None or result not in FLOAT_DTYPES:  # (None == float64 dtype is True in NumPy)
        raise ConfigError(f"{name} must be float32 or float64 (got {_describe(value)})")
    return result


def points(name: str, value: object, *, columns: int = 3, dtypes: Sequence[np.dtype] = FLOAT_DTYPES,
           rows: int | None = None, copy: bool = False) -> np.ndarray:
    """Return ``value`` as a finite C-contiguous (N, columns) float array.

    float32 and float64 input keep their dtype; integer input becomes float64.  A copy is made
    only when needed (or when ``copy`` is true).
    """
    array = np.asarray(value)
    if array.dtype.kind in "iu":
        array = array.astype(np.float64)
    if array.dtype not in dtypes:
        names = " or ".join(str(d) for d in dtypes)
        raise ConfigError(f"{name} must have dtype {names} (got {array.dtype})")
    if array.ndim != 2 or array.shape[1] != columns or (rows is not None and array.shape[0] != rows):
        want = f"({'N' if rows is None else rows}, {columns})"
        raise ConfigError(f"{name} must have shape {want} (got {array.shape})")
    if not np.all(np.isfinite(array)):
        bad = int(np.argmax(~np.isfinite(array).all(axis=1)))
        raise ConfigError(f"{name} must be finite (row {bad} is {array[bad].tolist()})")
    return np.array(array, order="C", copy=True) if copy else np.ascontiguousarray(array)
