"""The scenes: one module each, all following :class:`physim.scenes.base.Scene`.

Scene classes load on first use so importing this package compiles nothing.
"""

from __future__ import annotations

import importlib

from .base import Scene

_SCENES = {"Granular": "granular", "NewtonsCradle": "cradle", "Cloth": "cloth"}

#: Command-line / viewer names of the scenes -> class names.
BY_NAME = {"granular": "Granular", "cradle": "NewtonsCradle", "cloth": "Cloth"}

__all__ = ["Scene", "BY_NAME", "get", *_SCENES]


def __getattr__(name: str):
    if name in _SCENES:
        return getattr(importlib.import_module(f".{_SCENES[name]}", __name__), name)
    raise AttributeError(f"module 'physim.scenes' has no attribute {name!r}")


def get(scene_name: str):
    """The scene class for a short name: 'granular', 'cradle' or 'cloth'."""
    from .. import _validate

    return globals()["__getattr__"](BY_NAME[_validate.choice("scene", scene_name, BY_NAME)])
