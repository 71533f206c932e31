"""Conservative occlusion culling of sphere batches on the CPU, before anything reaches the GPU.

A settled granular pile is tens of particles deep, but the camera sees only its outer layers.
On a software rasteriser every fragment costs, and an impostor that writes its own depth cannot
be rejected early, so drawing the hidden particles costs many times the visible ones.  This
module rasterises the spheres into a coarse screen grid of tiles (about a third of a sphere's
screen radius; one Numba pass over the spheres) and drops every sphere that is certainly hidden::

    occluders  each sphere marks the tiles lying wholly inside its screen disc with its centre's
               view depth; every pixel there shows a surface at most that deep (front hemisphere)
    hidden     sphere i is hidden when every tile its (enlarged) screen square touches already
               holds an occluder nearer than its own nearest point, depth_i - r_i

Both tests are conservative (occluder discs shrunk, query squares enlarged), so a sphere that
could show a single pixel is kept: culling changes which primitives are drawn, not the image.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def visible_spheres(centers, radii, view, pixels_per_unit, width, height, tile, keep):
    """Mark in ``keep`` (N,) bool the spheres that may be visible; return how many.

    Parameters
    ----------
    centers : (N, 3) float32 world positions, m; radii : (N,) float32, m
    view : (4, 4) float64 world-to-view matrix
    pixels_per_unit : float, pixels per metre at unit view depth (P[1,1] * height / 2)
    width, height : int, frame size in pixels; tile : int, tile size in pixels
    """
    n = centers.shape[0]
    tiles_x = (width + tile - 1) // tile
    tiles_y = (height + tile - 1) // tile
    nearest = np.full((tiles_y, tiles_x), np.inf)
    screen = np.empty((n, 4))  # x, y (pixels), view depth, screen radius (pixels)
    for i in range(n):
        x, y, z = centers[i, 0], centers[i, 1], centers[i, 2]
        vx = view[0, 0] * x + view[0, 1] * y + view[0, 2] * z + view[0, 3]
        vy = view[1, 0] * x + view[1, 1] * y + view[1, 2] * z + view[1, 3]
        depth = -(view[2, 0] * x + view[2, 1] * y + view[2, 2] * z + view[2, 3])
        screen[i, 2] = depth
        if depth <= 2.0 * radii[i]:
            screen[i, 3] = -1.0  # at or behind the camera: never culled, never an occluder
            continue
        scale = pixels_per_unit / depth
        screen[i, 0] = 0.5 * width + vx * scale
        screen[i, 1] = 0.5 * height + vy * scale
        screen[i, 3] = radii[i] * scale
        # Occluder: tiles whose four corners lie inside the disc shrunk by 10 %.
        inner = 0.9 * screen[i, 3]
        x0 = max(int((screen[i, 0] - inner) / tile), 0)
        x1 = min(int((screen[i, 0] + inner) / tile), tiles_x - 1)
        y0 = max(int((screen[i, 1] - inner) / tile), 0)
        y1 = min(int((screen[i, 1] + inner) / tile), tiles_y - 1)
        for ty in range(y0, y1 + 1):
            dy = max(abs(ty * tile - screen[i, 1]), abs((ty + 1) * tile - screen[i, 1]))
            for tx in range(x0, x1 + 1):
                dx = max(abs(tx * tile - screen[i, 0]), abs((tx + 1) * tile - screen[i, 0]))
                if dx * dx + dy * dy <= inner * inner and depth < nearest[ty, tx]:
                    nearest[ty, tx] = depth
    count = 0
    for i in range(n):
        keep[i] = True
        if screen[i, 3] > 0.0:
            front = screen[i, 2] - radii[i]
            outer = 1.25 * screen[i, 3] + 1.0  # the perspective silhouette is a little wider
            x0 = int(math.floor((screen[i, 0] - outer) / tile))
            x1 = int(math.floor((screen[i, 0] + outer) / tile))
            y0 = int(math.floor((screen[i, 1] - outer) / tile))
            y1 = int(math.floor((screen[i, 1] + outer) / tile))
            hidden = x1 >= 0 and y1 >= 0 and x0 < tiles_x and y0 < tiles_y
            for ty in range(max(y0, 0), min(y1, tiles_y - 1) + 1):
                for tx in range(max(x0, 0), min(x1, tiles_x - 1) + 1):
                    if nearest[ty, tx] >= front:
                        hidden = False
                        break
                if not hidden:
                    break
            keep[i] = not hidden
        if keep[i]:
            count += 1
    return count
