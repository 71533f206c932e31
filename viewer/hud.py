"""On-screen text (HUD, help, start-up message): Pillow draws it, one textured quad shows it.

Text is rasterised on the CPU only when it changes and uploaded into a texture that is re-created
only when it must grow, so the HUD costs one draw call and works the same in a window and in an
offscreen EGL context (pyglet's own text renderer would need pyglet's GL context).  The HUD's
first line (time and step) changes every frame and the others seldom, so each line's glyphs are
kept and only new lines are rasterised: glyph rendering is most of a panel's cost.
"""

from __future__ import annotations

import moderngl
from PIL import Image, ImageDraw, ImageFont

FONT_SIZE = 15
LINE_SPACING = 4
PADDING = 8
COLUMN_GAP = 18
MARGIN = 10  # pixels between a corner panel and the frame's edges
TEXT_COLOR = (240, 240, 240, 255)
PANEL_COLOR = (20, 22, 28, 170)
CACHED_CELLS = 64  # rasterised cells kept per panel


class TextPanel:
    """A block of text on a translucent dark panel, anchored to a corner of the frame."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self.font = ImageFont.load_default(size=FONT_SIZE)
        self.text = None
        self.texture: moderngl.Texture | None = None
        self.size = (0, 0)
        self._cells: dict[str, tuple[float, Image.Image]] = {}

    def _cell(self, text: str) -> tuple[float, Image.Image]:
        """(width in pixels, glyphs on a transparent image) of one cell of text."""
        if text not in self._cells:
            if len(self._cells) >= CACHED_CELLS:
                self._cells.clear()
            width = self.font.getlength(text)
            image = Image.new("RGBA", (int(width) + 2, FONT_SIZE + LINE_SPACING), (0, 0, 0, 0))
            ImageDraw.Draw(image).text((0, 0), text, font=self.font, fill=TEXT_COLOR)
            self._cells[text] = (width, image)
        return self._cells[text]

    def set_text(self, text: str) -> None:
        """Rasterise ``text`` unless it is already shown.  Tabs separate aligned columns."""
        if text == self.text:
            return
        self.text = text
        rows = [line.split("\t") for line in text.split("\n")]
        columns = max(len(row) for row in rows)
        widths = [max((self._cell(row[k])[0] for row in rows if len(row) > k), default=0.0)
                  for k in range(columns)]
        starts = [PADDING + sum(widths[:k]) + COLUMN_GAP * k for k in range(columns)]
        line_height = FONT_SIZE + LINE_SPACING
        size = (int(starts[-1] + widths[-1]) + PADDING, len(rows) * line_height + 2 * PADDING - LINE_SPACING)
        image = Image.new("RGBA", size, PANEL_COLOR)
        for number, row in enumerate(rows):
            for k, cell in enumerate(row):
                image.alpha_composite(self._cell(cell)[1], (int(starts[k]), PADDING + number * line_height))
        if self.texture is None or self.texture.size[0] < size[0] or self.texture.size[1] < size[1]:
            if self.texture is not None:
                self.texture.release()
            self.texture = self.ctx.texture((max(size[0], 64), max(size[1], 32)), 4)
            self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        canvas = Image.new("RGBA", self.texture.size, (0, 0, 0, 0))
        canvas.paste(image, (0, 0))
        self.texture.write(canvas.tobytes())
        self.size = size

    def box(self, frame_size: tuple[int, int], corner: str) -> tuple[int, int, int, int]:
        """The panel's pixels (left, top, right, bottom), counted from the frame's top-left,
        at ``corner`` ('top-left', 'top-right' or 'center') of a frame of ``frame_size`` pixels."""
        width, height = frame_size
        if corner == "top-left":
            left, top = MARGIN, MARGIN
        elif corner == "top-right":
            left, top = width - MARGIN - self.size[0], MARGIN
        else:
            left, top = (width - self.size[0]) // 2, (height - self.size[1]) // 2
        return left, top, left + self.size[0], top + self.size[1]

    def rectangle(self, frame_size: tuple[int, int], corner: str) -> tuple[float, float, float, float]:
        """NDC rectangle (x0, y0, x1, y1) putting the whole texture (the panel at its top-left,
        transparent beyond) at ``corner`` of a frame of ``frame_size`` pixels (see :meth:`box`)."""
        width, height = frame_size
        left, top, _, _ = self.box(frame_size, corner)
        texture_width, texture_height = self.texture.size
        x0, y1 = left, height - top
        x1, y0 = x0 + texture_width, y1 - texture_height
        return (2 * x0 / width - 1, 2 * y0 / height - 1, 2 * x1 / width - 1, 2 * y1 / height - 1)
