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

from .errors import ConfigError

CHECKPOINT_VERSION = 1
_STATE_PREFIX = "state/"


def save_scene(scene, path) -> None:
    """Write ``scene`` to ``path`` atomically (temporary file, then rename)."""
    from .scenes.base import state_arrays

    path = Path(path)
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


def load_scene(scene_class, path):
    """Rebuild a ``scene_class`` from a checkpoint written by :func:`save_scene`.

    Raises
    ------
    ConfigError
        The file is missing, truncated or corrupt, of another format version or another
        scene, or its arrays do not fit the scene its parameters describe.
    """
    from .scenes.base import state_arrays

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            contents = {name: archive[name] for name in archive.files}
    except FileNotFoundError:
        raise ConfigError(f"checkpoint {str(path)!r} does not exist") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        raise ConfigError(f"checkpoint {str(path)!r} is corrupt or truncated ({error})") from None
    for key in ("format_version", "scene", "params", "time", "steps"):
        if key not in contents:
            raise ConfigError(f"checkpoint {str(path)!r} lacks {key!r}: not a physim checkpoint")
    version = int(contents["format_version"])
    if version != CHECKPOINT_VERSION:
        raise ConfigError(f"checkpoint format_version is {version}; this physim reads version {CHECKPOINT_VERSION}")
    scene_name = str(contents["scene"])
    if scene_name != scene_class.scene_name:
        raise ConfigError(f"checkpoint holds a {scene_name!r} scene, not {scene_class.scene_name!r}")
    try:
        params = json.loads(str(contents["params"]))
    except json.JSONDecodeError as error:
        raise ConfigError(f"checkpoint params are not valid JSON ({error})") from None
    try:
        scene = scene_class(**params)
    except TypeError as error:
        raise ConfigError(f"checkpoint params do not fit {scene_class.__name__} ({error})") from None
    for name, array in state_arrays(scene.state).items():
        stored = contents.get(_STATE_PREFIX + name)
        if stored is None:
            raise ConfigError(f"checkpoint lacks state array {name!r}")
        if stored.shape != array.shape or stored.dtype != array.dtype:
            raise ConfigError(
                f"checkpoint state {name!r} has shape {stored.shape} dtype {stored.dtype}; "
                f"the scene needs {array.shape} {array.dtype}")
        np.copyto(array, stored)
    scene.time = float(contents["time"])
    scene.steps = int(contents["steps"])
    return scene
