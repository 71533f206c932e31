"""Checkpoint files: a scene's parameters, clock and state arrays (.npz, ``allow_pickle=False``).

This module is plain file I/O and knows no scene: :meth:`physim.scenes.base.Scene.save` and
``Scene.load`` combine it with a scene's state.  A checkpoint holds::

    format_version   int, CHECKPOINT_VERSION
    scene            the scene's ``scene_name``
    params           the constructor arguments as JSON
    time, steps      simulated seconds and steps taken
    state/<field>    every array of the scene's state

:func:`read` checks the header's types and values and that the file is an .npz of plain arrays;
the arrays' shapes, dtypes and values are the scene's to check.  :func:`write` writes a
temporary file in the same folder and renames it, so a crash or a failed save never leaves a
half-written checkpoint.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _files, _validate
from .errors import ConfigError

CHECKPOINT_VERSION = 1
_STATE_PREFIX = "state/"


@dataclass(frozen=True)
class Checkpoint:
    """The contents of a checkpoint file.

    Attributes
    ----------
    scene : str
        The ``scene_name`` of the scene class that wrote it.
    params : dict
        Its constructor arguments (from JSON).
    time : float
        Simulated seconds (>= 0).
    steps : int
        Steps taken (0 .. 2**53).
    arrays : dict of str -> ndarray
        The state arrays by field name.
    """

    scene: str
    params: dict
    time: float
    steps: int
    arrays: dict


def write(path, scene: str, params: dict, time: float, steps: int, arrays: dict) -> None:
    """Write a checkpoint to ``path`` atomically (temporary file, then rename)."""
    path = _validate.path("path", path)
    try:
        params_json = json.dumps(params, sort_keys=True)
    except TypeError as error:
        raise ConfigError(f"scene params must be JSON-serialisable to save ({error})") from None
    contents = {
        "format_version": np.array(CHECKPOINT_VERSION, dtype=np.int64),
        "scene": np.array(scene),
        "params": np.array(params_json),
        "time": np.array(time, dtype=np.float64),
        "steps": np.array(steps, dtype=np.int64),
    }
    for name, array in arrays.items():
        contents[_STATE_PREFIX + name] = array
    _files.write_atomically(path, lambda stream: np.savez(stream, **contents))


def _scalar(contents: dict, key: str, kinds: str, what: str):
    """The 0-d array ``contents[key]`` as a Python scalar, if its dtype kind is in ``kinds``."""
    value = contents[key]
    if value.shape != () or value.dtype.kind not in kinds:
        raise ConfigError(f"checkpoint {key} must be {what} (got shape {value.shape}, dtype {value.dtype})")
    return value.item()


def _read(path: Path) -> dict[str, np.ndarray]:
    """Every array of the .npz at ``path``; anything else (a .npy, random bytes, an empty or
    truncated file, pickled objects) is a ConfigError."""
    try:
        archive = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise ConfigError(f"checkpoint path {str(path)!r} does not exist") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, MemoryError) as error:
        raise ConfigError(f"checkpoint {str(path)!r} is corrupt or truncated ({error})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ConfigError(f"checkpoint {str(path)!r} is a single array (.npy), not a physim checkpoint (.npz)")
    try:
        with archive:
            return {name: archive[name] for name in archive.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, MemoryError, NotImplementedError) as error:
        raise ConfigError(f"checkpoint {str(path)!r} is corrupt or truncated ({error})") from None


def read(path) -> Checkpoint:
    """Read the checkpoint at ``path``.

    Nothing in the file is trusted: a missing file, anything but an .npz of plain arrays (a
    .npy, random bytes, an empty or truncated file, pickled objects), a missing header entry or
    one of the wrong type, params that are not a JSON object, a negative or non-finite time and
    a step count outside 0 .. 2**53 are each a ConfigError.

    Raises
    ------
    ConfigError
        With the reason the file cannot be a checkpoint.
    """
    path = _validate.path("path", path)
    contents = _read(path)
    for key in ("format_version", "scene", "params", "time", "steps"):
        if key not in contents:
            raise ConfigError(f"checkpoint {str(path)!r} lacks {key!r}: not a physim checkpoint")
    version = _scalar(contents, "format_version", "iu", "an integer")
    if version != CHECKPOINT_VERSION:
        raise ConfigError(f"checkpoint format_version is {version}; this physim reads version {CHECKPOINT_VERSION}")
    scene = _scalar(contents, "scene", "U", "a string")
    try:
        params = json.loads(_scalar(contents, "params", "U", "a JSON string"))
    except (ValueError, RecursionError) as error:  # JSONDecodeError is a ValueError, as is a 5000-digit int
        raise ConfigError(f"checkpoint params are not valid JSON ({type(error).__name__}: {error})") from None
    if not isinstance(params, dict):
        raise ConfigError(f"checkpoint params must be a JSON object (got {type(params).__name__})")
    time = _validate.number("checkpoint time", _scalar(contents, "time", "f", "a float"), low=0.0)
    steps = _validate.integer("checkpoint steps", _scalar(contents, "steps", "iu", "an integer"),
                              low=0, high=_validate.MAX_STEPS)
    arrays = {name[len(_STATE_PREFIX):]: array for name, array in contents.items() if name.startswith(_STATE_PREFIX)}
    return Checkpoint(scene, params, time, steps, arrays)
