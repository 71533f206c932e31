"""The interactive front end: a pyglet window with a ModernGL context driving a Viewer.

pyglet supplies the window, the OpenGL 3.3 core context, vsync and input events; everything
else (physics clock, camera, keys, drawing) lives in :class:`viewer.app.Viewer`.  The first
frame shows the kernel-compilation notice, and the scene is built on the next clock tick, so
the window is never blank while Numba compiles.
"""

from __future__ import annotations

import ctypes
import textwrap
import time

import moderngl
import numpy as np
from PIL import Image

from .app import COMPILE_NOTICE, Viewer
from .record import Recorder


def read_window(_framebuffer, size: tuple[int, int]) -> Image.Image:
    """The window's back buffer as an RGB image, read through pyglet's GL bindings.

    (ModernGL's ``Framebuffer.read`` selects a colour attachment, which the default framebuffer
    has not: the pixels come back right but GL_INVALID_OPERATION is left for pyglet to trip on.)
    """
    from pyglet import gl

    width, height = size
    pixels = np.empty((height, width, 3), dtype=np.uint8)
    gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
    gl.glReadPixels(0, 0, width, height, gl.GL_RGB, gl.GL_UNSIGNED_BYTE,
                    pixels.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte)))
    return Image.fromarray(pixels[::-1])


def run_window(scene_name: str, size: tuple[int, int], scene_options: dict, record: str | None = None) -> None:
    """Open the viewer window on ``scene_name`` and run until it is closed."""
    import pyglet
    import pyglet.window  # raises NoSuchDisplayException when there is no display
    from pyglet.window import key, mouse

    config = pyglet.gl.Config(major_version=3, minor_version=3, forward_compatible=True,
                              double_buffer=True, depth_size=24)
    window = pyglet.window.Window(*size, caption="physim viewer", resizable=True, vsync=True, config=config)
    ctx = moderngl.create_context()
    viewer = Viewer(ctx, scene_options, frame_size=window.get_framebuffer_size())
    viewer.frame_reader = read_window
    recorder = Recorder(record, window.get_framebuffer_size()) if record else None
    clock = {"last": time.perf_counter(), "loaded": False}
    names = {key._1: "1", key._2: "2", key._3: "3", key.R: "r", key.SPACE: "space", key.P: "p",
             key.N: "n", key.PERIOD: ".", key.H: "h", key.PLUS: "+", key.EQUAL: "+",
             key.NUM_ADD: "+", key.MINUS: "-", key.NUM_SUBTRACT: "-", key.S: "s", key.F: "f"}
    buttons = {mouse.LEFT: "left", mouse.RIGHT: "right"}

    def framebuffer_size():
        return window.get_framebuffer_size()

    def load(_dt):
        viewer.load_scene(scene_name)
        clock["loaded"], clock["last"] = True, time.perf_counter()

    @window.event
    def on_draw():
        screen = ctx.screen
        if not clock["loaded"]:
            viewer.render_message(screen, framebuffer_size(), textwrap.fill(COMPILE_NOTICE, 60))
            return
        now = time.perf_counter()
        viewer.update(min(now - clock["last"], 0.25))
        clock["last"] = now
        viewer.render(screen, framebuffer_size())
        if recorder is not None:
            recorder.add(read_window(screen, framebuffer_size()))

    @window.event
    def on_key_press(symbol, modifiers):
        if symbol in names:
            viewer.key(names[symbol])
        elif symbol == key.ESCAPE:
            window.close()

    @window.event
    def on_mouse_press(x, y, button, modifiers):
        scale = framebuffer_size()[0] / window.width
        viewer.mouse_press(x * scale, y * scale, buttons.get(button, ""), bool(modifiers & key.MOD_CTRL),
                           framebuffer_size())

    @window.event
    def on_mouse_drag(x, y, dx, dy, button, modifiers):
        scale = framebuffer_size()[0] / window.width
        viewer.mouse_drag(x * scale, y * scale, dx, dy, buttons.get(button, ""), framebuffer_size())

    @window.event
    def on_mouse_release(x, y, button, modifiers):
        viewer.mouse_release()

    @window.event
    def on_mouse_scroll(x, y, scroll_x, scroll_y):
        viewer.scroll(scroll_y)

    pyglet.clock.schedule_once(load, 0.1)
    pyglet.clock.schedule(lambda dt: None)  # keep redrawing as fast as vsync allows
    pyglet.app.run(1 / 120)
    if recorder is not None:
        print(f"viewer: wrote {recorder.close()}")
