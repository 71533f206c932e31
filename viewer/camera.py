"""Orbit camera: view/projection matrices and cursor rays, in plain NumPy (no GL).

The camera circles a target point at a distance, at a yaw (about +y) and a pitch (above the
horizon).  Left-drag orbits, right-drag pans the target in the view plane, the scroll wheel
scales the distance, and :meth:`OrbitCamera.frame` fits an axis-aligned box into view.
Matrices are column-vector convention (``clip = projection @ view @ world``) and are uploaded
transposed-free as column-major bytes (``matrix.T.tobytes()``).
"""

from __future__ import annotations

import math

import numpy as np


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL perspective projection (4, 4) for a vertical field of view in degrees."""
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    return np.array([
        [f / aspect, 0.0, 0.0, 0.0],
        [0.0, f, 0.0, 0.0],
        [0.0, 0.0, (far + near) / (near - far), 2.0 * far * near / (near - far)],
        [0.0, 0.0, -1.0, 0.0],
    ])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """World-to-view matrix (4, 4) of a camera at ``eye`` looking at ``target``."""
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    right = right / np.linalg.norm(right)
    true_up = np.cross(right, forward)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = right, true_up, -forward
    view[:3, 3] = -view[:3, :3] @ eye
    return view


class OrbitCamera:
    """A camera orbiting ``target``.

    Parameters
    ----------
    target : (3,) array, m
    distance : float, m
    yaw_deg, pitch_deg : float, degrees
        Azimuth about +y and elevation above the horizontal plane.
    fov_deg : float
        Vertical field of view.
    """

    PITCH_LIMIT = 89.0

    def __init__(self, target=(0.0, 1.0, 0.0), distance: float = 8.0, yaw_deg: float = 30.0,
                 pitch_deg: float = 20.0, fov_deg: float = 45.0) -> None:
        self.target = np.asarray(target, dtype=np.float64).copy()
        self.distance = float(distance)
        self.yaw_deg = float(yaw_deg)
        self.pitch_deg = float(pitch_deg)
        self.fov_deg = float(fov_deg)

    @property
    def eye(self) -> np.ndarray:
        """Camera position (3,), m."""
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        offset = np.array([math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)])
        return self.target + self.distance * offset

    def view(self) -> np.ndarray:
        """World-to-view matrix (4, 4)."""
        return look_at(self.eye, self.target, np.array([0.0, 1.0, 0.0]))

    def projection(self, aspect: float) -> np.ndarray:
        """Perspective matrix (4, 4) with near/far planes scaled to the orbit distance."""
        return perspective(self.fov_deg, aspect, 0.01 * self.distance, 100.0 * self.distance)

    def orbit(self, dx_pixels: float, dy_pixels: float) -> None:
        """Rotate by a mouse drag (0.3 degrees per pixel)."""
        self.yaw_deg -= 0.3 * dx_pixels
        self.pitch_deg = min(max(self.pitch_deg - 0.3 * dy_pixels, -self.PITCH_LIMIT), self.PITCH_LIMIT)

    def pan(self, dx_pixels: float, dy_pixels: float, height_pixels: int) -> None:
        """Move the target in the view plane so the scene follows the cursor."""
        view = self.view()
        right, up = view[0, :3], view[1, :3]
        metres_per_pixel = 2.0 * self.distance * math.tan(math.radians(self.fov_deg) / 2.0) / max(height_pixels, 1)
        self.target -= metres_per_pixel * (dx_pixels * right + dy_pixels * up)

    def zoom(self, clicks: float) -> None:
        """Scale the distance by 0.9 per scroll click towards the target."""
        self.distance = min(max(self.distance * 0.9 ** clicks, 1e-3), 1e4)

    def frame(self, low: np.ndarray, high: np.ndarray, aspect: float = 16 / 9,
              region: tuple[float, float, float, float] = (-1.0, -1.0, 1.0, 1.0)) -> None:
        """Keep the yaw and pitch; move the target and the distance so that all eight corners
        of the box [low, high] (m) are in view, just far enough back, inside ``region``.

        Parameters
        ----------
        low, high : (3,) arrays, m
        aspect : float
            Frame width / height.
        region : (x0, y0, x1, y1)
            The part of the frame the box must fit in, in normalised device coordinates
            (-1 .. 1, y up): the whole frame by default, less where a text panel sits.  The box
            fills 1/1.2 of it about its centre, leaving room for the scene to move.
        """
        low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
        centre = 0.5 * (low + high)
        view = self.view()
        right, up, backward = view[0, :3], view[1, :3], view[2, :3]
        tan_vertical = math.tan(math.radians(self.fov_deg) / 2.0)
        corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1])
                            for z in (low[2], high[2])]) - centre
        towards = corners @ backward
        x0, y0, x1, y1 = (float(value) for value in region)
        middle, half = np.array([x0 + x1, y0 + y1]) / 2.0, np.array([x1 - x0, y1 - y0]) / 2.4
        # Seen from target = centre + shift * axis at distance d (eye = target + d * backward), a
        # corner c lies at NDC (c.axis - shift) / ((d - c.backward) tan) along each screen axis,
        # which must be within [lo, hi]: shift >= c.axis - hi tan (d - c.backward) and
        # shift <= c.axis - lo tan (d - c.backward) for every corner.  Both bounds are linear in
        # d and the gap between them grows with d, so the least d has a closed form.
        distances, bounds = [], []
        for axis, tan, centre_ndc, half_ndc in ((right, tan_vertical * aspect, middle[0], half[0]),
                                                (up, tan_vertical, middle[1], half[1])):
            along = corners @ axis
            lo, hi = centre_ndc - half_ndc, centre_ndc + half_ndc
            top, bottom = along + hi * tan * towards, along + lo * tan * towards
            distances.append((np.max(top) - np.min(bottom)) / ((hi - lo) * tan))
            bounds.append((np.max(top), np.min(bottom), lo * tan, hi * tan))
        # The corners also stay in front of the camera (and of its near plane).
        self.distance = max(float(max(distances)), float(np.max(towards)) * 1.02 + 1e-3, 1e-3)
        shifts = [0.5 * ((top - hi_tan * self.distance) + (bottom - lo_tan * self.distance))
                  for top, bottom, lo_tan, hi_tan in bounds]
        self.target = centre + shifts[0] * right + shifts[1] * up

    def ray(self, x_pixels: float, y_pixels: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """World ray (origin (3,), unit direction (3,)) through a window pixel (origin bottom-left)."""
        ndc_x = 2.0 * x_pixels / width - 1.0
        ndc_y = 2.0 * y_pixels / height - 1.0
        tan_half = math.tan(math.radians(self.fov_deg) / 2.0)
        view = self.view()
        direction_view = np.array([ndc_x * tan_half * width / height, ndc_y * tan_half, -1.0])
        direction = view[:3, :3].T @ direction_view
        return self.eye, direction / np.linalg.norm(direction)
