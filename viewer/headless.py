"""Offscreen rendering through EGL (Mesa llvmpipe works): no display, no window, no pyglet.

``python -m viewer cloth --headless --frames 120 --out out/`` renders frame k after k physics
steps of 1/60 s (frame 0 is the initial state), so runs are reproducible whatever the machine's
speed; :mod:`viewer.offline` is the Python side of the same.
"""

from __future__ import annotations

import moderngl
import numpy as np

from .app import read_image, read_pixels


def create_context() -> moderngl.Context:
    """A standalone OpenGL 3.3 core context on EGL."""
    return moderngl.create_standalone_context(backend="egl", require=330)


class Offscreen:
    """A colour + depth framebuffer of ``size`` (width, height) pixels in ``ctx``."""

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int]) -> None:
        self.size = size
        self.framebuffer = ctx.framebuffer(color_attachments=[ctx.renderbuffer(size, 4)],
                                           depth_attachment=ctx.depth_renderbuffer(size))

    def image(self):
        """The frame as a Pillow RGB image."""
        return read_image(self.framebuffer, self.size)

    def pixels(self) -> np.ndarray:
        """The frame as a (height, width, 3) uint8 RGB array, top row first."""
        return read_pixels(self.framebuffer, self.size)

    def release(self) -> None:
        for attachment in (*self.framebuffer.color_attachments, self.framebuffer.depth_attachment):
            attachment.release()
        self.framebuffer.release()
