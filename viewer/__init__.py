"""physim's optional viewer: ModernGL (OpenGL 3.3 core) + pyglet, drawing scene DrawLists only.

From Python (no window, no display: EGL offscreen)::

    import physim, viewer
    frames = viewer.render(physim.scenes.NewtonsCradle(), frames=60)   # (H, W, 3) uint8 arrays
    viewer.save_animation("cloth.gif", physim.scenes.Cloth(), frames=120)
    viewer.animate(physim.scenes.Cloth())                              # inline in Jupyter

``python -m viewer [granular|cradle|cloth]`` opens a window; ``--headless`` renders offscreen
through EGL.  The viewer imports physim for its scenes, DrawLists and FixedStepper; physim never
imports the viewer, ModernGL or pyglet.

Modules: ``offline`` (the functions above), ``camera`` (orbit camera, rays), ``renderer``
(DrawList -> one draw call per batch), ``interpolation`` (display states between physics steps),
``hud`` (text overlays), ``app`` (the window-independent Viewer: scenes, clock, keys, picking),
``window`` (pyglet front end), ``headless`` (EGL framebuffers), ``record`` (GIF/MP4),
``progress`` (the headless progress line), ``__main__`` (command line).
"""

from .offline import Animation, Camera, animate, render, save_animation

__all__ = ["Animation", "Camera", "animate", "render", "save_animation"]
