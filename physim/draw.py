"""What a scene hands a viewer: plain arrays grouped into batches.

The core draws nothing (as in Box2D and pymunk): ``scene.draw()`` fills a :class:`DrawList`
and any front end (``viewer/``, matplotlib, an exporter) turns each batch into one draw call.
Arrays may be views of the scene's state; a viewer must copy what it keeps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Spheres:
    """A batch of spheres.

    Attributes
    ----------
    centers : (N, 3) float array, m
    radii : (N,) float array or float, m
    colors : (N, 3) float array of RGB in [0, 1], or None for the viewer's default
    """

    centers: np.ndarray
    radii: np.ndarray | float
    colors: np.ndarray | None = None


@dataclass
class Capsules:
    """A batch of capsules (cylinders with hemispherical caps) from ``p0[i]`` to ``p1[i]``.

    Attributes
    ----------
    p0, p1 : (M, 3) float arrays, m
    radii : (M,) float array or float, m
    colors : (M, 3) float array or None
    """

    p0: np.ndarray
    p1: np.ndarray
    radii: np.ndarray | float
    colors: np.ndarray | None = None


@dataclass
class Boxes:
    """Axis-aligned boxes, solid or as a wire frame.

    Attributes
    ----------
    min, max : (K, 3) float arrays, m
    wire : bool
        Draw the twelve edges only (a container) instead of solid faces.
    colors : (K, 3) float array or None
    """

    min: np.ndarray
    max: np.ndarray
    wire: bool = False
    colors: np.ndarray | None = None


@dataclass
class Mesh:
    """A triangle mesh.

    Attributes
    ----------
    vertices : (V, 3) float array, m
    triangles : (T, 3) int array of vertex indices, counter-clockwise seen from the front
    normals : (V, 3) float array of unit vertex normals, or None (the viewer computes flat ones)
    color : (3,) RGB in [0, 1] or None
    double_sided : bool
        Light both faces (cloth).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray | None = None
    color: tuple[float, float, float] | None = None
    double_sided: bool = False


@dataclass
class DrawList:
    """Every batch a scene wants drawn this frame."""

    spheres: list[Spheres] = field(default_factory=list)
    capsules: list[Capsules] = field(default_factory=list)
    boxes: list[Boxes] = field(default_factory=list)
    meshes: list[Mesh] = field(default_factory=list)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds (min (3,), max (3,)) of everything in the list, in m.

        Used by viewers to frame the scene.  An empty list gives a unit box at the origin.
        """
        lows: list[np.ndarray] = []
        highs: list[np.ndarray] = []
        for batch in self.spheres:
            if len(batch.centers):
                radius = np.max(batch.radii)
                lows.append(batch.centers.min(axis=0) - radius)
                highs.append(batch.centers.max(axis=0) + radius)
        for batch in self.capsules:
            if len(batch.p0):
                radius = np.max(batch.radii)
                ends = np.concatenate([batch.p0, batch.p1])
                lows.append(ends.min(axis=0) - radius)
                highs.append(ends.max(axis=0) + radius)
        for batch in self.boxes:
            if len(batch.min):
                lows.append(batch.min.min(axis=0))
                highs.append(batch.max.max(axis=0))
        for batch in self.meshes:
            if len(batch.vertices):
                lows.append(batch.vertices.min(axis=0))
                highs.append(batch.vertices.max(axis=0))
        if not lows:
            return np.zeros(3), np.ones(3)
        return np.min(lows, axis=0), np.max(highs, axis=0)
