"""Write rendered frames to an animation: GIF or animated PNG through Pillow, MP4 through
imageio-ffmpeg (an optional extra).

GIF (``.gif``)
    Frame delays are whole centiseconds, so 1/60 s cannot be stored as such: delay k is
    ``round(100 (k + 1) / fps) - round(100 k / fps)`` cs (2, 2, 1, 2, 2, 1, ... at 60 fps), and
    the first n frames end within half a centisecond of n / fps seconds.  Web browsers show
    delays under 2 cs as 10 cs, so there a 60 fps GIF runs slow; an animated PNG does not.
Animated PNG (``.png``)
    Delays in milliseconds (17, 16, 17, ... at 60 fps, the same rounding), shown as written by
    browsers; usually smaller than the GIF of the same frames.
GIF and PNG frames
    One palette of 255 colours chosen from frames spread over the whole clip, without
    dithering, so that a pixel that did not change keeps its palette index.  A pixel whose
    colour is within ``TOLERANCE`` (of 255, per channel) of the colour shown there is written
    as the 256th, transparent, index, which keeps the one shown, and each frame is cropped to
    the box that changed: the compressor stores the transparent runs in a few bytes.  (The
    tolerance is what makes a flag whose shading shifts slightly everywhere, every frame, fit in
    3 MB for two seconds at 1280x720; a shown colour is never more than ``TOLERANCE`` from the
    palette's nearest one, and faint traces of that size can stay where a soft shadow moved
    over the ground.)  Frames are kept zlib-compressed until the clip ends, because the
    palette needs them all: a few hundred kB each at 1280x720.
MP4 (``.mp4``)
    Frames stream to ffmpeg (H.264) as they arrive.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np
from PIL import Image, PngImagePlugin

from physim import _validate
from physim.errors import ConfigError

FORMATS = (".gif", ".png", ".mp4")
#: What to install for ``.mp4``.
MP4_INSTALL = 'pip install imageio-ffmpeg   (or: pip install -e ".[viewer,video]")'
PALETTE_COLOURS = 255  # the 256th index is the transparent "unchanged" one
PALETTE_SAMPLES = 8  # frames (spread over the clip) the palette is chosen from
TOLERANCE = 8  # of 255, per channel: a colour change this small leaves the shown pixel as it is


def delays(frames: int, fps: float, ticks_per_second: int) -> list[int]:
    """Frame delays in whole ticks (100 per second for GIF, 1000 for PNG) for ``frames`` frames
    at ``fps``: the first k frames together last ``round(ticks_per_second k / fps)`` ticks, so
    the clip never drifts from k / fps by half a tick or more."""
    ends = np.round(ticks_per_second * np.arange(frames + 1) / fps).astype(np.int64)
    return np.diff(ends).tolist()


def checked_path(path: object, name: str = "path") -> Path:
    """``path`` as a Path ending in .gif, .png or .mp4; for .mp4, imageio-ffmpeg must be
    installed.  Raises ConfigError naming ``name`` (for .mp4, with the command that installs it)."""
    path = _validate.path(name, path)
    if path.suffix.lower() not in FORMATS:
        raise ConfigError(f"{name} must end in {', '.join(FORMATS)} (got {_validate.describe(str(path))})")
    if path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ConfigError(f"{name}: writing .mp4 needs the imageio-ffmpeg package, which is not "
                              f"installed: {MP4_INSTALL}; or write a .gif or .png") from None
    return path


def checked_fps(fps: object, file_format: str) -> float:
    """``fps`` as a float in (0, 100] for ".gif" and ".png" (a GIF delay is at least one
    centisecond), in (0, 1000] for ".mp4"; otherwise ConfigError naming ``fps``."""
    return _validate.positive("fps", fps, high=1000.0 if file_format == ".mp4" else 100.0)


class Recorder:
    """Collect RGB frames of one size and write them to ``path`` at ``fps``.

    Parameters
    ----------
    path : str or Path or binary file
        Ends in ``.gif``, ``.png`` (animated) or ``.mp4``; a binary file object (e.g.
        ``io.BytesIO``) receives the ``file_format`` given.
    size : (width, height), pixels
    fps : float
        Frames per second: 0 < fps <= 100 for GIF and PNG (a GIF delay is at least one
        centisecond), <= 1000 for MP4.
    name : str
        The parameter named in error messages (``path``, ``--record``).
    file_format : str, optional
        ".gif" or ".png" for a file object (ignored for a path, whose suffix says it).
    """

    def __init__(self, path: str | Path | BinaryIO, size: tuple[int, int], fps: float = 60.0,
                 name: str = "path", file_format: str = ".gif") -> None:
        self.size = (int(size[0]), int(size[1]))
        if hasattr(path, "write"):
            self.target, self.format = path, _validate.choice("file_format", file_format, FORMATS[:2])
        else:
            self.target = checked_path(path, name)
            self.format = self.target.suffix.lower()
        self.fps = checked_fps(fps, self.format)
        self.frames: list[bytes] = []
        self.writer = None
        if self.format == ".mp4":
            import imageio_ffmpeg

            if self.size[0] % 2 or self.size[1] % 2:
                raise ConfigError(f"{name}: .mp4 (H.264) needs an even width and height "
                                  f"(got {self.size[0]}x{self.size[1]})")

            self.target.parent.mkdir(parents=True, exist_ok=True)
            self.writer = imageio_ffmpeg.write_frames(str(self.target), self.size, fps=self.fps, macro_block_size=1)
            self.writer.send(None)

    def add(self, frame: np.ndarray | Image.Image) -> None:
        """Append one RGB frame: an (H, W, 3) uint8 array or a Pillow image (resized to the
        recording's size if a window was resized meanwhile)."""
        if isinstance(frame, Image.Image):
            image = frame.convert("RGB")
            if image.size != self.size:
                image = image.resize(self.size)
            frame = np.asarray(image)
        if frame.shape != (self.size[1], self.size[0], 3) or frame.dtype != np.uint8:
            raise ConfigError(f"frames must be ({self.size[1]}, {self.size[0]}, 3) uint8 arrays like the "
                              f"first (got {frame.dtype} {frame.shape})")
        data = np.ascontiguousarray(frame).tobytes()
        if self.writer is not None:
            self.writer.send(data)
        else:
            self.frames.append(zlib.compress(data, 1))

    def _frame(self, number: int) -> np.ndarray:
        width, height = self.size
        return np.frombuffer(zlib.decompress(self.frames[number]), dtype=np.uint8).reshape(height, width, 3)

    def _palette(self) -> Image.Image:
        """A P image whose palette holds the (at most 255) colours chosen from frames spread
        over the clip; quantising with it never gives an index past them."""
        picks = np.unique(np.linspace(0, len(self.frames) - 1, PALETTE_SAMPLES).round().astype(int))
        sample = np.concatenate([self._frame(k)[::2, ::2] for k in picks])
        return Image.fromarray(sample).quantize(PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT,
                                                dither=Image.Dither.NONE)

    def _palette_frames(self, chooser: Image.Image, transparent: int):
        """The frames as P images: each pixel the chosen palette's nearest colour, or
        ``transparent`` where that is within TOLERANCE of the colour already shown."""
        colours = np.asarray(chooser.getpalette()[: 3 * transparent], dtype=np.int16).reshape(-1, 3)
        palette = colours.ravel().tolist() + [255, 0, 255]
        shown = None
        for number in range(len(self.frames)):
            image = Image.fromarray(self._frame(number)).quantize(palette=chooser, dither=Image.Dither.NONE)
            indices = np.asarray(image)
            if shown is None:
                written, shown = indices, indices.copy()
            else:
                changed = np.abs(colours[indices] - colours[shown]).max(axis=2) > TOLERANCE
                written = np.where(changed, indices, transparent).astype(np.uint8)
                shown[changed] = indices[changed]
            frame = Image.frombytes("P", self.size, np.ascontiguousarray(written).tobytes())
            frame.putpalette(palette)
            yield frame

    def _write_palette_frames(self) -> None:
        chooser = self._palette()
        transparent = len(chooser.getpalette()) // 3  # one index past the chosen colours
        frames = self._palette_frames(chooser, transparent)
        first = next(frames)
        # Each frame stays under the next (GIF disposal 1, PNG "none" + "over"), so a
        # transparent pixel shows the one before.
        if self.format == ".gif":
            options = dict(format="GIF", duration=[10 * cs for cs in delays(len(self.frames), self.fps, 100)],
                           disposal=1, optimize=False)
        else:
            options = dict(format="PNG", duration=delays(len(self.frames), self.fps, 1000),
                           disposal=PngImagePlugin.Disposal.OP_NONE, blend=PngImagePlugin.Blend.OP_OVER)
            frames = list(frames)  # Pillow's PNG writer reads them twice
        first.save(self.target, save_all=True, append_images=frames, loop=0, transparency=transparent, **options)

    def close(self) -> Path | BinaryIO:
        """Finish the file and return its path (or the file object given)."""
        if self.writer is not None:
            self.writer.close()
        elif self.frames:
            if not hasattr(self.target, "write"):
                self.target.parent.mkdir(parents=True, exist_ok=True)
            self._write_palette_frames()
        return self.target
