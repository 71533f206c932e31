"""Write rendered frames to an animation: GIF through Pillow, MP4 through imageio-ffmpeg.

GIF frames are palette-quantised as they arrive (one byte per pixel) and written at the end;
MP4 frames stream to ffmpeg, so long recordings need little memory.
"""

from __future__ import annotations

from pathlib import Path

from PIL import Image

from physim.errors import ConfigError


class Recorder:
    """Collect frames of one size and write them to ``path`` (.gif or .mp4) at ``fps``."""

    def __init__(self, path: str | Path, size: tuple[int, int], fps: float = 60.0) -> None:
        self.path, self.size, self.fps = Path(path), size, fps
        suffix = self.path.suffix.lower()
        if suffix not in (".gif", ".mp4"):
            raise ConfigError(f"record must end in .gif or .mp4 (got {str(path)!r})")
        self.frames: list[Image.Image] = []
        self.writer = None
        if suffix == ".mp4":
            try:
                import imageio_ffmpeg
            except ImportError:
                raise ConfigError("record: .mp4 needs the imageio-ffmpeg package "
                                  "(pip install imageio-ffmpeg); use a .gif path instead") from None
            self.writer = imageio_ffmpeg.write_frames(str(self.path), size, fps=fps, macro_block_size=1)
            self.writer.send(None)

    def add(self, image: Image.Image) -> None:
        """Append one RGB frame (scaled to the recording's size if the window was resized)."""
        if image.size != self.size:
            image = image.resize(self.size)
        if self.writer is not None:
            self.writer.send(image.tobytes())
        else:
            self.frames.append(image.quantize(colors=256, method=Image.Quantize.MEDIANCUT))

    def close(self) -> Path:
        """Finish the file and return its path."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.writer is not None:
            self.writer.close()
        elif self.frames:
            duration_ms = round(1000.0 / self.fps)
            self.frames[0].save(self.path, save_all=True, append_images=self.frames[1:],
                                duration=duration_ms, loop=0, optimize=False)
        return self.path
