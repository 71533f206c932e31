"""Save and load a scene's parameters and state (.npz, ``allow_pickle=False``).

A checkpoint holds::

    format_version   int, CHECKPOINT_VERSION
    scene            the scene's ``scene_name``
    params           the constructor arguments as JSON
    time, steps      simulated seconds and steps taken
    state/<field>    every array of the scene's state

Loading rebuilds the scene from ``params`` (so the model is re-derived, not trusted from disk)
and copies the state arrays in after checking their shapes and dtypes: stepping a loaded scene
gives bitwise the same states as never having stopped.  A save writes a temporary file in the
same folder and renames it, so a crash or a failed save never leaves a half-written checkpoint.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from . import _validate
from .errors import ConfigError

CHECKPOINT_VERSION = 1
_STATE_PREFIX = "state/"


def save_scene(scene, path) -> None:
    """Write ``scene`` to ``path`` atomically (temporary file, then rename)."""
    from .scenes.base import state_arrays

    path = _validate.path("path", path)
    try:
        params_json = json.dumps(scene.params, sort_keys=True)
    except TypeError as error:
        raise ConfigError(f"scene params must be JSON-serialisable to save ({error})") from None
    arrays = {
        "format_version": np.array(CHECKPOINT_VERSION, dtype=np.int64),
        "scene": np.array(scene.scene_name),
        "params": np.array(params_json),
        "time": np.array(scene.time, dtype=np.float64),
        "steps": np.array(scene.steps, dtype=np.int64),
    }
    for name, array in state_arrays(scene.state).items():
        arrays[_STATE_PREFIX + name] = array
    folder = path.parent if str(path.parent) else Path(".")
    handle, temporary = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(handle, "wb") as stream:
            np.savez(stream, **arrays)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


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


def load_scene(scene_class, path):
    """Rebuild a ``scene_class`` from a checkpoint written by :func:`save_scene`.

    Nothing in the file is trusted: the header's types, the parameters (through the scene's
    constructor, as strictly as a call by hand), every state array's dtype and shape, and its
    values (``Scene._check_state``: finite, counts within capacity, indices inside their
    arrays, permutations being permutations, magnitudes within :mod:`physim._validate`'s
    limits) are checked before the scene is returned.

    Raises
    ------
    ConfigError
        The file is missing, truncated or corrupt, of another format version or another
        scene, or its arrays do not fit the scene its parameters describe.
    """
    from .scenes.base import state_arrays

    path = _validate.path("path", path)
    contents = _read(path)
    for key in ("format_version", "scene", "params", "time", "steps"):
        if key not in contents:
            raise ConfigError(f"checkpoint {str(path)!r} lacks {key!r}: not a physim checkpoint")
    version = _scalar(contents, "format_version", "iu", "an integer")
    if version != CHECKPOINT_VERSION:
        raise ConfigError(f"checkpoint format_version is {version}; this physim reads version {CHECKPOINT_VERSION}")
    scene_name = _scalar(contents, "scene", "U", "a string")
    if scene_name != scene_class.scene_name:
        raise ConfigError(f"checkpoint holds a {scene_name!r} scene, not {scene_class.scene_name!r}")
    try:
        params = json.loads(_scalar(contents, "params", "U", "a JSON string"))
    except (ValueError, RecursionError) as error:  # JSONDecodeError is a ValueError, as is a 5000-digit int
        raise ConfigError(f"checkpoint params are not valid JSON ({type(error).__name__}: {error})") from None
    if not isinstance(params, dict):
        raise ConfigError(f"checkpoint params must be a JSON object (got {type(params).__name__})")
    time = _validate.number("checkpoint time", _scalar(contents, "time", "f", "a float"), low=0.0)
    steps = _validate.integer("checkpoint steps", _scalar(contents, "steps", "iu", "an integer"),
                              low=0, high=_validate.MAX_STEPS)
    try:
        scene = scene_class(**params)
    except TypeError as error:  # an unknown keyword
        raise ConfigError(f"checkpoint params do not fit {scene_class.__name__} ({error})") from None
    except ConfigError as error:
        raise ConfigError(f"checkpoint params: {error}") from None
    state = state_arrays(scene.state)
    unknown = sorted(set(name[len(_STATE_PREFIX):] for name in contents if name.startswith(_STATE_PREFIX)) - set(state))
    if unknown:
        raise ConfigError(f"checkpoint has state arrays a {scene_class.scene_name} scene does not have: {unknown}")
    for name, array in state.items():
        stored = contents.get(_STATE_PREFIX + name)
        if stored is None:
            raise ConfigError(f"checkpoint lacks state array {name!r}")
        if stored.shape != array.shape or stored.dtype != array.dtype:
            raise ConfigError(
                f"checkpoint state {name!r} has shape {stored.shape} dtype {stored.dtype}; "
                f"the scene needs {array.shape} {array.dtype}")
        np.copyto(array, stored)
    scene._check_state()
    scene.time = time
    scene.steps = steps
    return scene
