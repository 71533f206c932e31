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

    def frame(self, low: np.ndarray, high: np.ndarray, aspect: float = 16 / 9) -> None:
        """Aim at the centre of the box [low, high], just far enough back that all eight corners
        are in view at the current yaw and pitch (``aspect`` = width / height)."""
        low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
        self.target = 0.5 * (low + high)
        self.distance = 1.0
        view = self.view()
        right, up, backward = view[0, :3], view[1, :3], view[2, :3]
        tan_vertical = math.tan(math.radians(self.fov_deg) / 2.0)
        tan_horizontal = tan_vertical * aspect
        corners = np.array([[x, y, z] for x in (low[0], high[0]) for y in (low[1], high[1])
                            for z in (low[2], high[2])]) - self.target
        # A corner at offset c is in view from distance d when |c.right| <= (d - c.backward) tan_h
        # and |c.up| <= (d - c.backward) tan_v (the camera sits at target + d * backward).
        towards = corners @ backward
        needed = towards + np.maximum(np.abs(corners @ right) / tan_horizontal, np.abs(corners @ up) / tan_vertical)
        self.distance = max(1.2 * float(np.max(needed)), 1e-3)  # room for the scene to move

    def ray(self, x_pixels: float, y_pixels: float, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """World ray (origin (3,), unit direction (3,)) through a window pixel (origin bottom-left)."""
        ndc_x = 2.0 * x_pixels / width - 1.0
        ndc_y = 2.0 * y_pixels / height - 1.0
        tan_half = math.tan(math.radians(self.fov_deg) / 2.0)
        view = self.view()
        direction_view = np.array([ndc_x * tan_half * width / height, ndc_y * tan_half, -1.0])
        direction = view[:3, :3].T @ direction_view
        return self.eye, direction / np.linalg.norm(direction)
