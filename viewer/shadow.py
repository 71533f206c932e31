"""Soft ground shadows from a coverage grid computed on the CPU (NumPy), not a GPU pass.

On a software rasteriser (Mesa llvmpipe) the cost of a frame is the number of primitives, not
pixels: a shadow-map or splat pass would draw every particle twice.  Instead each frame projects
what the DrawList holds along the light onto the ground plane and bins it into a coarse grid
(``np.bincount``)::

    ground point  q = p.xz - L.xz * (p.y - ground_y) / L.y         (L: unit vector to the light)
    coverage[c]  += area the item covers / cell area, weakened with height (a growing penumbra)
    shadow        = 0.6 * (1 - exp(-coverage))                      (saturates, never black)

Spheres add pi r^2, a mesh vertex its share of the mesh area, a capsule samples along its axis;
items wider than a cell spread over a disc of samples, so a shadow has its caster's size.  A 1-2-1
blur and the texture's linear filtering make the edge soft.  The ground shader multiplies its
colour by ``1 - shadow``.
"""

from __future__ import annotations

import numpy as np

from physim.draw import DrawList

RESOLUTION = 256
DARKNESS = 0.6
MAX_CAPSULE_SAMPLES = 64


def _triangle_area(vertices: np.ndarray, triangles: np.ndarray) -> float:
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    return 0.5 * float(np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


class GroundShadow:
    """The shadow grid over the ground square ``[x0, x0 + size] x [z0, z0 + size]`` at ``ground_y``.

    Parameters
    ----------
    light_direction : (3,) unit vector towards the light (y > 0)
    """

    def __init__(self, light_direction: np.ndarray) -> None:
        self.light = np.asarray(light_direction, dtype=np.float64)
        self.grid = np.zeros((RESOLUTION, RESOLUTION), dtype=np.float32)
        self._mesh_areas: dict[tuple, float] = {}  # per mesh topology, m^2
        self.place(0.0, -5.0, -5.0, 10.0)

    def place(self, ground_y: float, x0: float, z0: float, size: float) -> None:
        """Where the ground square lies (m); called for every new scene."""
        self.ground_y, self.origin, self.size = ground_y, np.array([x0, z0]), size
        self._mesh_areas = {}
        self.cell_area = (size / RESOLUTION) ** 2

    def _add(self, coverage: np.ndarray, points: np.ndarray, area: np.ndarray | float, radius: float) -> None:
        """Bin items of ``area`` (m^2) at ``points`` (N, 3); items wider than a cell (footprint
        ``radius``, m) are spread over a disc of sample points so their shadow has their size."""
        points = np.asarray(points, dtype=np.float64)
        area = np.broadcast_to(np.asarray(area, dtype=np.float64), (len(points),))
        cell = self.size / RESOLUTION
        if radius > 1.5 * cell:
            steps = min(int(radius / cell), 6)
            grid = np.arange(-steps, steps + 1) / steps
            u, v = np.meshgrid(grid, grid)
            disc = np.stack([u.ravel(), v.ravel()], 1)
            disc = disc[np.sum(disc ** 2, axis=1) <= 1.0] * radius
            offsets = np.zeros((len(disc), 3))
            offsets[:, [0, 2]] = disc
            points = (points[:, None, :] + offsets[None, :, :]).reshape(-1, 3)
            area = np.repeat(area / len(disc), len(disc))
        height = np.maximum(points[:, 1] - self.ground_y, 0.0)
        flat = points[:, [0, 2]] - np.outer(height / self.light[1], self.light[[0, 2]])
        cells = np.floor((flat - self.origin) * (RESOLUTION / self.size)).astype(np.int64)
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < RESOLUTION) & (cells[:, 1] >= 0) & (cells[:, 1] < RESOLUTION)
        weight = area[inside] / self.cell_area / (1.0 + 0.7 * height[inside])
        coverage += np.bincount(cells[inside, 1] * RESOLUTION + cells[inside, 0], weights=weight,
                                minlength=RESOLUTION * RESOLUTION)

    def update(self, drawlist: DrawList) -> np.ndarray:
        """Recompute and return the shadow grid (RESOLUTION, RESOLUTION) float32, rows along z."""
        coverage = np.zeros(RESOLUTION * RESOLUTION)
        cell = self.size / RESOLUTION
        for batch in drawlist.spheres:
            if len(batch.centers):
                radii = np.asarray(batch.radii, dtype=np.float64)
                self._add(coverage, batch.centers, np.pi * radii ** 2, float(np.max(radii)))
        for batch in drawlist.capsules:
            if len(batch.p0):
                p0, p1 = np.asarray(batch.p0, np.float64), np.asarray(batch.p1, np.float64)
                radii = np.broadcast_to(np.asarray(batch.radii, np.float64), (len(p0),))
                radius = float(np.max(radii))
                longest = float(np.max(np.linalg.norm(p1 - p0, axis=1)))
                samples = int(min(max(longest / max(radius, cell), 1.0), MAX_CAPSULE_SAMPLES))
                t = (np.arange(samples) + 0.5) / samples
                points = (p0[:, None, :] + t[None, :, None] * (p1 - p0)[:, None, :]).reshape(-1, 3)
                lengths = np.linalg.norm(p1 - p0, axis=1) + 2.0 * radii
                self._add(coverage, points, np.repeat(2.0 * radii * lengths / samples, samples), radius)
        for index, batch in enumerate(drawlist.meshes):
            if len(batch.vertices):
                # A mesh's area is taken once per topology (cloth does not stretch).
                key = (index, batch.triangles.shape, len(batch.vertices))
                if key not in self._mesh_areas:
                    self._mesh_areas[key] = _triangle_area(np.asarray(batch.vertices, np.float64),
                                                           np.asarray(batch.triangles))
                self._add(coverage, batch.vertices, self._mesh_areas[key] / len(batch.vertices), 0.0)
        grid = coverage.reshape(RESOLUTION, RESOLUTION)
        grid = 0.25 * (np.roll(grid, 1, 0) + 2.0 * grid + np.roll(grid, -1, 0))
        grid = 0.25 * (np.roll(grid, 1, 1) + 2.0 * grid + np.roll(grid, -1, 1))
        self.grid[:] = DARKNESS * (1.0 - np.exp(-grid))
        return self.grid
