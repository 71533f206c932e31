"""Blend two physics states for display: ``shown = previous + alpha * (current - previous)``.

Physics runs at a fixed 60 Hz while frames arrive whenever the display wants them; drawing the
latest state would judder, so the frame shows the state ``alpha`` of a step past the previous
one (``alpha`` from :class:`physim.FixedStepper`).  Snapshots copy the DrawList's moving arrays
(a scene may hand out views of its state) as float32, the GPU's format.  A batch whose size
changed between the two (an emitter added particles) blends its common rows and shows the new
rows as they are.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from physim.draw import DrawList

#: Per batch kind, the fields that move and are blended; the others are taken from ``current``.
MOVING_FIELDS = {"spheres": ("centers",), "capsules": ("p0", "p1"), "boxes": ("min", "max"),
                 "meshes": ("vertices", "normals")}


def snapshot(drawlist: DrawList) -> DrawList:
    """A copy of ``drawlist`` whose moving arrays are owned float32 arrays."""
    copied = {}
    for kind, fields in MOVING_FIELDS.items():
        copied[kind] = [
            dataclasses.replace(batch, **{name: np.array(getattr(batch, name), dtype=np.float32)
                                          for name in fields if getattr(batch, name) is not None})
            for batch in getattr(drawlist, kind)
        ]
    return DrawList(**copied)


def _blend(previous: np.ndarray, current: np.ndarray, alpha: float) -> np.ndarray:
    rows = min(len(previous), len(current))
    shown = current.copy()
    shown[:rows] = previous[:rows] + np.float32(alpha) * (current[:rows] - previous[:rows])
    return shown


def interpolate(previous: DrawList, current: DrawList, alpha: float) -> DrawList:
    """The DrawList ``alpha`` (0..1) of the way from ``previous`` to ``current``.

    Batches are matched by kind and position in their list; when the lists differ in length
    (a scene switched its batches) ``current`` is returned as it is.
    """
    blended = {}
    for kind, fields in MOVING_FIELDS.items():
        before, after = getattr(previous, kind), getattr(current, kind)
        if len(before) != len(after):
            return current
        batches = []
        for old, new in zip(before, after):
            changes = {}
            for name in fields:
                a, b = getattr(old, name), getattr(new, name)
                if a is not None and b is not None and a.shape[1:] == b.shape[1:]:
                    changes[name] = _blend(a, b, alpha)
            batches.append(dataclasses.replace(new, **changes))
        blended[kind] = batches
    return DrawList(**blended)
