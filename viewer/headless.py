"""Offscreen rendering through EGL (Mesa llvmpipe works): no display, no window, no pyglet.

``python -m viewer cloth --headless --frames 120 --out out/`` renders frame k after k physics
steps of 1/60 s (frame 0 is the initial state), so runs are reproducible whatever the machine's
speed, and writes ``out/<scene>_0000.png`` onwards (and an animation with ``--record``).
"""

from __future__ import annotations

from pathlib import Path

import moderngl

from .app import Viewer, read_image
from .record import Recorder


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
        return read_image(self.framebuffer, self.size)


def render_frames(viewer: Viewer, offscreen: Offscreen, frames: int, out_dir: str | Path | None,
                  record: str | Path | None = None, hud: bool = True) -> list[Path]:
    """Render ``frames`` frames of the viewer's scene, one physics step apart.

    Returns the PNG paths written into ``out_dir`` (none when ``out_dir`` is None).
    """
    paths = []
    recorder = Recorder(record, offscreen.size) if record else None
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
    for frame in range(frames):
        if frame:
            viewer.update(viewer.stepper.dt)
            viewer.alpha = 1.0  # one whole step per frame: show the state just computed
        viewer.render(offscreen.framebuffer, offscreen.size, hud=hud)
        if out_dir is None and recorder is None:
            continue
        image = offscreen.image()
        if out_dir is not None:
            path = Path(out_dir) / f"{viewer.scene_name}_{frame:04d}.png"
            image.save(path)
            paths.append(path)
        if recorder is not None:
            recorder.add(image)
    if recorder is not None:
        paths.append(recorder.close())
    return paths
