"""Pictures of maps as PNG files, with numpy and zlib only.

Two panels side by side, each under its title: on the left the terrain as it looks (each cell's
mean colour), on the right the true passability in the paper's greys (Kp 1 white, 0.5 light grey,
0.1 dark grey, 0 black). On both, each robot's start is a filled square and its goals are rings,
in one colour per robot. North (+y) is up. Below them a legend names the greys, the markers and
the robots' colours, and a scale bar gives metres.

>>> from swarm.world.maps import load_map
>>> img = map_image(load_map("bands"), scale=2)
>>> img.shape[1], img.dtype
(344, dtype('uint8'))
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from swarm.world.font import HEIGHT as FONT_HEIGHT
from swarm.world.font import text_mask, text_width
from swarm.world.maps import Map

KP_GREY = {1.0: 255, 0.5: 180, 0.1: 90, 0.0: 0}
ROBOT_COLOURS = np.array(
    [
        [230, 25, 75],
        [60, 120, 255],
        [255, 225, 25],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [0, 160, 90],
    ],
    dtype=np.uint8,
)
GAP = 4             # pixels between the two panels
MARGIN = 10         # white border around everything, and space between legend items
BLACK = np.zeros(3, dtype=np.uint8)
SCALE_BARS_M = (1, 2, 5, 10, 20, 50, 100)


def kp_grey(kp: np.ndarray) -> np.ndarray:
    """Grey level of passability: the paper's greys at the classes, linear between them (so that
    an expected Kp, as a robot believes it, has a grey on the same scale)."""
    levels = sorted(KP_GREY)
    greys = np.interp(np.asarray(kp, dtype=float), levels, [KP_GREY[k] for k in levels])
    return greys.round().astype(np.uint8)


def robot_colour(robot: int) -> np.ndarray:
    """The RGB colour of robot ``robot`` (the palette repeats after eight)."""
    return ROBOT_COLOURS[robot % len(ROBOT_COLOURS)]


def _upscale(img: np.ndarray, scale: int) -> np.ndarray:
    return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)


def _square(img: np.ndarray, r: float, c: float, radius: float, colour: np.ndarray) -> None:
    """A start: a filled square centred on pixel (r, c)."""
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    img[(np.abs(yy - r) <= radius) & (np.abs(xx - c) <= radius)] = colour


def _ring(img: np.ndarray, r: float, c: float, radius: float, colour: np.ndarray) -> None:
    """A goal: a ring in ``colour`` around a black dot, centred on pixel (r, c)."""
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    d = np.hypot(yy - r, xx - c)
    img[(d <= radius + 1.5) & (d >= radius - 0.5)] = colour
    img[d < radius - 0.5] = 0


def _marker_radius(scale: int) -> float:
    return max(2.0, 1.2 * scale)


def _marks(panel: np.ndarray, m: Map, scale: int) -> None:
    """Draw starts (filled squares) and goals (rings) onto a panel (rows flipped, +y up)."""
    rows = m.shape[0]

    def pix(x: float, y: float) -> tuple[float, float]:
        col = (x - m.origin[0]) / m.cell_size * scale
        row = (rows - (y - m.origin[1]) / m.cell_size) * scale
        return row, col

    radius = _marker_radius(scale)
    for i, (start, goals) in enumerate(zip(m.task.starts, m.task.goals, strict=True)):
        colour = robot_colour(i)
        _square(panel, *pix(start[0], start[1]), radius, colour)
        for gx, gy in goals:
            _ring(panel, *pix(gx, gy), radius, colour)


def _panels(m: Map, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """The terrain panel and the passability panel, with the robots' marks."""
    looks = np.clip(m.appearance[..., :3] * 255, 0, 255).astype(np.uint8)
    left = _upscale(looks[::-1], scale)
    right = _upscale(np.repeat(kp_grey(m.kp)[::-1, :, None], 3, axis=2), scale)
    for panel in (left, right):
        _marks(panel, m, scale)
    return left, right


class _Canvas:
    """A white picture that grows downwards as lines of text and icons are added."""

    def __init__(self, width: int, text_scale: int) -> None:
        self.width = width
        self.ts = text_scale
        self.line = FONT_HEIGHT * text_scale + 6       # height of a line of the legend
        self.img = np.full((0, width, 3), 255, dtype=np.uint8)
        self.x = self.y = 0

    def new_line(self, gap: int = 0) -> None:
        self.y = self.img.shape[0] + gap
        self.x = MARGIN
        self._grow(self.y + self.line)

    def _grow(self, height: int) -> None:
        if height > self.img.shape[0]:
            extra = np.full((height - self.img.shape[0], self.width, 3), 255, dtype=np.uint8)
            self.img = np.concatenate([self.img, extra])

    def text(self, text: str) -> None:
        mask = text_mask(text, self.ts)
        self._wrap(mask.shape[1])
        top = self.y + (self.line - mask.shape[0]) // 2
        self.img[top : top + mask.shape[0], self.x : self.x + mask.shape[1]][mask] = BLACK
        self.x += mask.shape[1] + MARGIN

    def item(self, icon: np.ndarray, text: str) -> None:
        """An icon and its label, kept together on one line."""
        self._wrap(icon.shape[1] + 4 + text_width(text, self.ts))
        top = self.y + (self.line - icon.shape[0]) // 2
        self.img[top : top + icon.shape[0], self.x : self.x + icon.shape[1]] = icon
        self.x += icon.shape[1] + 4
        self.text(text)
        self.x += MARGIN

    def _wrap(self, width: int) -> None:
        if self.x + width > self.width - MARGIN and self.x > MARGIN:
            self.new_line()

    def paste(self, img: np.ndarray, x: int) -> None:
        """``img`` below everything so far, its left edge at ``x``."""
        top = self.img.shape[0]
        self._grow(top + img.shape[0])
        self.img[top:, x : x + img.shape[1]] = img


def _icon(size: int, draw) -> np.ndarray:
    icon = np.full((size, size, 3), 255, dtype=np.uint8)
    draw(icon, (size - 1) / 2)
    return icon


def _legend(canvas: _Canvas, m: Map, scale: int) -> None:
    """Greys of passability, the markers, the robots' colours, a scale bar."""
    size = FONT_HEIGHT * canvas.ts + 2
    radius = min(_marker_radius(scale), size / 2 - 2)
    canvas.new_line(MARGIN // 2)
    canvas.text("PASSABILITY:")
    for kp, grey in KP_GREY.items():
        swatch = np.zeros((size, size, 3), dtype=np.uint8)
        swatch[1:-1, 1:-1] = grey
        canvas.item(swatch, f"KP {kp:g}" + (" (WALL)" if kp == 0 else ""))
    canvas.new_line()
    canvas.item(_icon(size, lambda img, c: _square(img, c, c, radius, BLACK)), "START")
    canvas.item(_icon(size, lambda img, c: _ring(img, c, c, radius, np.array([90, 90, 90]))),
                "GOAL")
    for i in range(len(m.task.starts)):
        canvas.item(_icon(size, lambda img, c, i=i: _square(img, c, c, radius, robot_colour(i))),
                    f"ROBOT {i}")
    canvas.new_line()
    metres = _scale_bar_length(m)
    length = int(round(metres / m.cell_size * scale))
    bar = np.full((size, length, 3), 255, dtype=np.uint8)
    bar[size // 2 - 1 : size // 2 + 2] = BLACK
    bar[:, :2] = bar[:, -2:] = BLACK
    canvas.item(bar, f"{metres} M")
    canvas.text("NORTH IS UP")
    canvas.new_line(MARGIN // 2)


def _scale_bar_length(m: Map) -> int:
    """The longest round length in metres up to a quarter of the map's width."""
    width = m.shape[1] * m.cell_size
    return max([s for s in SCALE_BARS_M if s <= width / 4] or [SCALE_BARS_M[0]])


def map_image(m: Map, scale: int = 6) -> np.ndarray:
    """The picture of ``m`` as an (H, W, 3) uint8 array, ``scale`` pixels per cell."""
    left, right = _panels(m, scale)
    width = left.shape[1] + GAP + right.shape[1] + 2 * MARGIN
    canvas = _Canvas(width, text_scale=2 if scale >= 4 else 1)
    canvas.new_line(MARGIN // 2)
    canvas.text("TERRAIN AS SEEN")
    canvas.x = MARGIN + left.shape[1] + GAP
    canvas.text("TRUE PASSABILITY")
    canvas.paste(left, MARGIN)
    canvas.img[-right.shape[0] :, MARGIN + left.shape[1] + GAP : width - MARGIN] = right
    _legend(canvas, m, scale)
    return canvas.img


def png_bytes(img: np.ndarray) -> bytes:
    """Encode an (H, W, 3) uint8 image as PNG."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    h, w, _ = img.shape
    raw = np.concatenate([np.zeros((h, 1), dtype=np.uint8), img.reshape(h, w * 3)], axis=1)

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
        + chunk(b"IEND", b"")
    )


def write_png(m: Map, path: str | Path, scale: int = 6) -> Path:
    """Write the picture of ``m`` to ``path``; returns the path."""
    path = Path(path)
    path.write_bytes(png_bytes(map_image(m, scale)))
    return path
