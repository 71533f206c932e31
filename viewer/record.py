"""Write rendered frames to an animation: GIF through Pillow, MP4 through imageio-ffmpeg.

GIF
    Frame delays are whole centiseconds, so 1/60 s cannot be stored as such: delay k is
    ``round(100 (k + 1) / fps) - round(100 k / fps)`` cs (2, 2, 1, 2, 2, 1, ... at 60 fps), and
    the first n frames end within half a centisecond of n / fps seconds.  Every frame uses one
    palette of 255 colours chosen from frames spread over the whole clip, without dithering, so
    a pixel that did not change keeps its palette index; those pixels are written as the 256th
    (transparent) index and the frame is cropped to the box that changed, which the GIF's LZW
    code then stores in a few bytes.  Frames are kept zlib-compressed until the clip ends (the
    palette needs them all), a few hundred kB each at 1280x720.
MP4
    Frames stream to ffmpeg (H.264) as they arrive.
"""

from __future__ import annotations

import zlib
from pathlib import Path
from typing import BinaryIO

import numpy as np
from PIL import Image

from physim import _validate
from physim.errors import ConfigError

#: The command that installs what ``.mp4`` needs.
MP4_INSTALL = 'pip install imageio-ffmpeg   (or: pip install -e ".[viewer,video]")'
PALETTE_COLOURS = 255  # the 256th index is the transparent "unchanged" one
PALETTE_SAMPLES = 8  # frames (spread over the clip) the palette is chosen from


def gif_delays(frames: int, fps: float) -> list[int]:
    """GIF delays in centiseconds for ``frames`` frames at ``fps``: the first k frames together
    last ``round(100 k / fps)`` cs, so the clip never drifts by half a centisecond or more."""
    ends = np.round(100.0 * np.arange(frames + 1) / fps).astype(np.int64)
    return np.diff(ends).tolist()


def checked_path(path: object, name: str = "path") -> Path:
    """``path`` as a Path ending in .gif or .mp4; for .mp4, imageio-ffmpeg must be installed.

    Raises ConfigError naming ``name`` (and for .mp4 the command that installs the package)."""
    path = _validate.path(name, path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ConfigError(f"{name} must end in .gif or .mp4 (got {_validate.describe(str(path))})")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ConfigError(f"{name}: writing .mp4 needs the imageio-ffmpeg package, which is not "
                              f"installed: {MP4_INSTALL}; or write a .gif") from None
    return path


class Recorder:
    """Collect RGB frames of one size and write them to ``path`` (.gif or .mp4) at ``fps``.

    Parameters
    ----------
    path : str or Path or binary file
        Ends in ``.gif`` or ``.mp4``; a binary file object (e.g. ``io.BytesIO``) receives a GIF.
    size : (width, height), pixels
    fps : float
        Frames per second: 0 < fps <= 100 for GIF (a GIF delay is at least one centisecond),
        <= 1000 for MP4.
    name : str
        The parameter named in error messages (``path``, ``--record``).
    """

    def __init__(self, path: str | Path | BinaryIO, size: tuple[int, int], fps: float = 60.0,
                 name: str = "path") -> None:
        self.size, self.name = (int(size[0]), int(size[1])), name
        self.target = path if hasattr(path, "write") else checked_path(path, name)
        suffix = ".gif" if hasattr(path, "write") else self.target.suffix.lower()
        self.fps = _validate.positive("fps", fps, high=100.0 if suffix == ".gif" else 1000.0)
        self.frames: list[bytes] = []
        self.writer = None
        if suffix == ".mp4":
            import imageio_ffmpeg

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
        """A P image whose palette is the 255 colours chosen from frames spread over the clip."""
        picks = np.unique(np.linspace(0, len(self.frames) - 1, PALETTE_SAMPLES).round().astype(int))
        sample = np.concatenate([self._frame(k)[::2, ::2] for k in picks])
        return Image.fromarray(sample).quantize(PALETTE_COLOURS, method=Image.Quantize.MEDIANCUT,
                                                dither=Image.Dither.NONE)

    def _write_gif(self) -> None:
        chooser = self._palette()
        colours = chooser.getpalette()[: 3 * PALETTE_COLOURS]
        transparent = len(colours) // 3  # one index past the chosen colours: never a pixel's
        palette = colours + [255, 0, 255]
        images, shown = [], None
        for number in range(len(self.frames)):
            indices = np.asarray(Image.fromarray(self._frame(number)).quantize(palette=chooser,
                                                                                dither=Image.Dither.NONE))
            written = indices if shown is None else np.where(indices == shown, transparent, indices)
            shown = indices
            image = Image.frombytes("P", self.size, written.astype(np.uint8).tobytes())
            image.putpalette(palette)
            images.append(image)
        delays = [10 * cs for cs in gif_delays(len(images), self.fps)]  # Pillow takes ms
        # disposal 1 keeps each frame under the next, so transparent pixels show the one before.
        images[0].save(self.target, format="GIF", save_all=True, append_images=images[1:], duration=delays,
                       loop=0, disposal=1, transparency=transparent, optimize=False)

    def close(self) -> Path | BinaryIO:
        """Finish the file and return its path (or the file object given)."""
        if self.writer is not None:
            self.writer.close()
        elif self.frames:
            if not hasattr(self.target, "write"):
                self.target.parent.mkdir(parents=True, exist_ok=True)
            self._write_gif()
        return self.target
