"""Rendering from Python, without a window: frames as arrays, animation files, notebook display.

::

    import physim, viewer
    frames = viewer.render(physim.scenes.NewtonsCradle(), frames=60, size=(640, 360))
    viewer.save_animation("cloth.gif", physim.scenes.Cloth(), frames=120)
    viewer.animate(physim.scenes.Cloth(), frames=60)     # shows itself in Jupyter

Frame k is the scene after k steps of ``dt`` (frame 0 is the state it was given); the scene is
stepped in place.  Rendering goes through one EGL context (Mesa's llvmpipe renders on the CPU),
created at the first call and kept for the process, and uses nothing of the scene but
``draw()``, ``step(dt)``, ``time`` and ``steps``.
"""

from __future__ import annotations

import base64
import dataclasses
import io
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from PIL import Image

from physim import _validate
from physim.errors import ConfigError

from .camera import OrbitCamera
from .record import Recorder, checked_fps, checked_path

DEFAULT_SIZE = (1280, 720)
MAX_SIDE = 8192  # pixels: within every OpenGL 3.3 implementation's renderbuffer limit


@dataclasses.dataclass(frozen=True)
class Camera:
    """Where the camera looks from: it orbits ``target`` at ``distance``.

    Parameters
    ----------
    target : (3,) sequence of float, m
        The point at the centre of the frame.
    distance : float, m
        From the target to the eye, 1e-3 .. 1e6.
    yaw_deg : float, degrees
        Azimuth of the eye about +y, measured from +z towards +x (any finite angle).
    pitch_deg : float, degrees
        Elevation of the eye above the target's horizontal plane, -89 .. 89.
    fov_deg : float, degrees
        Vertical field of view, 1 .. 170.
    """

    target: tuple[float, float, float] = (0.0, 1.0, 0.0)
    distance: float = 8.0
    yaw_deg: float = 30.0
    pitch_deg: float = 20.0
    fov_deg: float = 45.0

    def __post_init__(self) -> None:
        target = _validate.vector("camera target", self.target, max_norm=_validate.MAX_COORDINATE)
        object.__setattr__(self, "target", tuple(float(value) for value in target))
        object.__setattr__(self, "distance", _validate.number("camera distance", self.distance, low=1e-3, high=1e6))
        object.__setattr__(self, "yaw_deg", _validate.number("camera yaw_deg", self.yaw_deg, low=-1e6, high=1e6))
        object.__setattr__(self, "pitch_deg", _validate.number("camera pitch_deg", self.pitch_deg,
                                                               low=-OrbitCamera.PITCH_LIMIT,
                                                               high=OrbitCamera.PITCH_LIMIT))
        object.__setattr__(self, "fov_deg", _validate.number("camera fov_deg", self.fov_deg, low=1.0, high=170.0))

    def orbit_camera(self) -> OrbitCamera:
        return OrbitCamera(self.target, self.distance, self.yaw_deg, self.pitch_deg, self.fov_deg)


def _camera(value) -> Camera | None:
    """``camera`` as a :class:`Camera` (None stays None: frame the scene automatically)."""
    if value is None or isinstance(value, Camera):
        return value
    if isinstance(value, dict):
        fields = [field.name for field in dataclasses.fields(Camera)]
        unknown = [key for key in value if key not in fields]
        if unknown:
            raise ConfigError(f"camera: unknown key {_validate.describe(unknown[0])}; "
                              f"valid: {', '.join(fields)}")
        return Camera(**value)
    raise ConfigError(f"camera must be None, a viewer.Camera or a dict with keys target, distance, "
                      f"yaw_deg, pitch_deg, fov_deg (got {_validate.describe(value)})")


def _size(value) -> tuple[int, int]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigError(f"size must be (width, height) in pixels (got {_validate.describe(value)})")
    return tuple(_validate.integer(f"size {axis}", side, low=16, high=MAX_SIDE)
                 for axis, side in zip(("width", "height"), value))


def _check_scene(scene) -> None:
    for attribute in ("draw", "step"):
        if not callable(getattr(scene, attribute, None)):
            raise ConfigError(f"scene must be a physim scene with step(dt) and draw() "
                              f"(got {_validate.describe(scene)})")


class _Renderer:
    """The process's one EGL context, one Viewer (its shaders and GPU buffers are reused) and
    the offscreen framebuffer of the last size asked for; created at first use."""

    def __init__(self) -> None:
        from .app import Viewer
        from .headless import create_context

        self.ctx = create_context()
        self.viewer = Viewer(self.ctx, log=lambda text: None, interactive=False)
        self.offscreen = None

    def framebuffer(self, size: tuple[int, int]):
        from .headless import Offscreen

        if self.offscreen is None or self.offscreen.size != size:
            if self.offscreen is not None:
                self.offscreen.release()
            self.offscreen = Offscreen(self.ctx, size)
        return self.offscreen


_RENDERER: _Renderer | None = None


def _renderer() -> _Renderer:
    global _RENDERER
    if _RENDERER is None:
        _RENDERER = _Renderer()
    return _RENDERER


def frames_of(scene, frames: int, size=DEFAULT_SIZE, camera=None, hud: bool = False,
              dt: float = 1.0 / 60.0) -> Iterator[np.ndarray]:
    """Yield the frames :func:`render` returns, one at a time, stepping ``scene`` in between.

    Nothing is checked or stepped until the first frame is asked for; the frames share the
    renderer, so consume one iterator before starting another.
    """
    frames = _validate.integer("frames", frames, low=1, high=_validate.MAX_STEPS)
    size = _size(size)
    camera = _camera(camera)
    hud = _validate.flag("hud", hud)
    dt = _validate.number("dt", dt, low=_validate.MIN_STEP, high=1e3)
    _check_scene(scene)
    renderer = _renderer()
    viewer, offscreen = renderer.viewer, renderer.framebuffer(size)
    viewer.frame_size, viewer.reserve_hud = size, hud and camera is None
    viewer.show(scene, getattr(scene, "scene_name", type(scene).__name__))
    if camera is not None:
        viewer.camera = camera.orbit_camera()
    for number in range(frames):
        if number:
            viewer.step(dt)
        viewer.render(offscreen.framebuffer, size, hud=hud)
        yield offscreen.pixels()


def render(scene, frames: int = 1, size=DEFAULT_SIZE, camera=None, hud: bool = False,
           dt: float = 1.0 / 60.0) -> list[np.ndarray]:
    """Render ``frames`` frames of ``scene`` offscreen (no window, no display).

    Parameters
    ----------
    scene : physim scene
        Any object with ``step(dt)`` and ``draw()`` (and ``time``, ``steps`` for the HUD): the
        presets, a World, a scene of one's own.  It is stepped in place: afterwards it is
        ``frames - 1`` steps further on.
    frames : int
        At least 1.  Frame k shows the scene after k steps of ``dt``; frame 0 the state given.
    size : (width, height), pixels
        16 .. 8192 each.
    camera : None, Camera or dict
        None frames the scene's first DrawList (``DrawList.bounds()`` without floor slabs, with
        room for it to move, and beside or below the HUD when there is one); otherwise a
        :class:`Camera` or a dict of its fields (target m, distance m, yaw_deg, pitch_deg,
        fov_deg), fixed for all frames.
    hud : bool
        Draw the text panel (top left): scene, simulated time (s) and step of the state drawn,
        and what is drawn.  It holds no timings, so the pixels do not depend on the machine.
    dt : float, s
        Simulated time between frames (>= 1e-9).

    Returns
    -------
    list of (height, width, 3) uint8 arrays
        RGB, top row first.

    Raises
    ------
    ConfigError
        A parameter out of range (the message names it).
    SimulationDiverged
        From the scene's step; the frames before are lost, the scene keeps its last good state.
    """
    return list(frames_of(scene, frames, size, camera, hud, dt))


def _frame_source(scene_or_frames, frames, size, camera, hud, dt) -> Iterable[np.ndarray]:
    if isinstance(scene_or_frames, Animation):
        return scene_or_frames.frames
    if callable(getattr(scene_or_frames, "draw", None)):
        return frames_of(scene_or_frames, frames, size, camera, hud, dt)
    if isinstance(scene_or_frames, np.ndarray) or not isinstance(scene_or_frames, Iterable):
        raise ConfigError("scene_or_frames must be a physim scene, a viewer.Animation or a sequence of "
                          f"(H, W, 3) uint8 arrays (got {_validate.describe(scene_or_frames)})")
    return scene_or_frames


def save_animation(path, scene_or_frames, frames: int = 120, size=DEFAULT_SIZE, fps: float = 60.0,
                   camera=None, hud: bool = False, dt: float = 1.0 / 60.0, name: str = "path") -> Path:
    """Write an animation file: GIF or animated PNG (Pillow), or MP4 (imageio-ffmpeg, an
    optional extra).

    Parameters
    ----------
    path : str or Path
        Ends in ``.gif``, ``.png`` or ``.mp4``; its folder is created.  GIF and PNG loop and use
        one palette chosen for the clip, with unchanged pixels left transparent (see
        :mod:`viewer.record`).  Their delays add up to within half a tick of n / fps after any n
        frames; a GIF's tick is a centisecond (2, 2, 1, ... at 60 fps, and browsers slow delays
        under 2 cs down), a PNG's a millisecond (17, 16, 17, ...).
    scene_or_frames : physim scene, Animation or iterable of (H, W, 3) uint8 arrays
        A scene is rendered as :func:`render` does (``frames``, ``size``, ``camera``, ``hud``,
        ``dt`` apply to it only, and it is stepped in place); frames are written as given.
    frames, size, camera, hud, dt
        As in :func:`render`, for a scene.
    fps : float
        Frames per second of the file: 0 < fps <= 100 for GIF and PNG, <= 1000 for MP4.
    name : str
        The parameter named in error messages (the command line passes ``--record``).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ConfigError
        A bad suffix, fps or parameter, or ``.mp4`` without imageio-ffmpeg installed (the
        message says what to install); checked before any frame is rendered (an odd size for
        ``.mp4``, once the first frame gives the size).
    """
    path = checked_path(path, name)
    checked_fps(fps, path.suffix.lower())
    source = _frame_source(scene_or_frames, frames, size, camera, hud, dt)
    recorder = None
    for frame in source:
        frame = _checked_frame(frame)
        if recorder is None:
            recorder = Recorder(path, (frame.shape[1], frame.shape[0]), fps, name=name)
        recorder.add(frame)
    if recorder is None:
        raise ConfigError("scene_or_frames holds no frames")
    return recorder.close()


def _checked_frame(frame) -> np.ndarray:
    if not isinstance(frame, np.ndarray) or frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ConfigError(f"frames must be (H, W, 3) uint8 arrays (got {_validate.describe(frame)})")
    return frame


class Animation:
    """Rendered frames that show themselves in Jupyter (no IPython needed to make one).

    A notebook cell ending in an Animation shows it inline: one frame as a PNG
    (``_repr_png_``), several as a looping animated PNG in an ``<img>`` (``_repr_html_``),
    whose millisecond delays browsers play at the right speed (they slow a 60 fps GIF down).

    Parameters
    ----------
    frames : list of (H, W, 3) uint8 arrays
    fps : float
        Frames per second when played or saved (0 < fps <= 100).
    """

    def __init__(self, frames: list[np.ndarray], fps: float = 60.0) -> None:
        self.frames = [_checked_frame(frame) for frame in frames]
        if not self.frames:
            raise ConfigError("frames must hold at least one frame")
        if any(frame.shape != self.frames[0].shape for frame in self.frames):
            raise ConfigError("frames must all have the same shape")
        self.fps = _validate.positive("fps", fps, high=100.0)

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index):
        return self.frames[index]

    @property
    def seconds(self) -> float:
        """Playing time, s."""
        return len(self.frames) / self.fps

    def save(self, path) -> Path:
        """Write the frames to ``path`` (.gif, .png or .mp4) at the animation's fps."""
        return save_animation(path, self.frames, fps=self.fps)

    def encode(self, file_format: str = ".png") -> bytes:
        """The animation as the bytes of a ".gif" or an (animated) ".png" file."""
        buffer = io.BytesIO()
        recorder = Recorder(buffer, (self.frames[0].shape[1], self.frames[0].shape[0]), self.fps,
                            name="file_format", file_format=file_format)
        for frame in self.frames:
            recorder.add(frame)
        recorder.close()
        return buffer.getvalue()

    def png(self, index: int = 0) -> bytes:
        """Frame ``index`` as the bytes of a PNG file."""
        buffer = io.BytesIO()
        Image.fromarray(self.frames[index]).save(buffer, format="PNG")
        return buffer.getvalue()

    def _repr_png_(self) -> bytes | None:
        return self.png() if len(self.frames) == 1 else None

    def _repr_html_(self) -> str:
        height, width = self.frames[0].shape[:2]
        data = self.png() if len(self.frames) == 1 else self.encode(".png")
        encoded = base64.b64encode(data).decode("ascii")
        return f'<img src="data:image/png;base64,{encoded}" width="{width}" height="{height}"/>'


def animate(scene, frames: int = 120, size=(640, 360), camera=None, hud: bool = False,
            dt: float = 1.0 / 60.0, fps: float = 60.0) -> Animation:
    """Render ``frames`` frames of ``scene`` (as :func:`render`, stepped in place) into an
    :class:`Animation` played at ``fps``; the default size suits a notebook."""
    return Animation(render(scene, frames, size, camera, hud, dt), fps)
