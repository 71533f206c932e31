"""physim's optional viewer: ModernGL (OpenGL 3.3 core) + pyglet, drawing scene DrawLists only.

``python -m viewer [granular|cradle|cloth]`` opens a window; ``--headless`` renders offscreen
through EGL.  The viewer imports physim for its scenes, DrawLists and FixedStepper; physim never
imports the viewer, ModernGL or pyglet.

Modules: ``camera`` (orbit camera, rays), ``renderer`` (DrawList -> one draw call per batch),
``interpolation`` (display states between physics steps), ``hud`` (text overlays), ``app``
(the window-independent Viewer: scenes, clock, keys, picking), ``window`` (pyglet front end),
``headless`` (EGL front end), ``record`` (GIF/MP4), ``__main__`` (command line).
"""
