"""Writing files safely: atomic replacement, and checking that a folder takes new files."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import BinaryIO, Callable


def write_atomically(path: Path, write: Callable[[BinaryIO], object]) -> None:
    """Call ``write(stream)`` on a temporary file beside ``path``, then rename it to ``path``.

    A crash or a failed write never leaves a half-written ``path`` (the old file, if any, stays
    whole) nor the temporary file.
    """
    handle, temporary = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def check_writable(folder: Path, prefix: str) -> None:
    """Create and remove a file named ``prefix``... in ``folder``; OSError if the folder refuses it."""
    handle, probe = tempfile.mkstemp(prefix=prefix, suffix=".probe", dir=folder)
    os.close(handle)
    os.unlink(probe)

