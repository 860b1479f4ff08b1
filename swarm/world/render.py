"""Pictures of maps as PNG files, with numpy and zlib only.

The picture has two panels side by side: on the left the terrain as it looks (each cell's mean
colour), on the right the true passability in the paper's greys (Kp 1 white, 0.5 light grey, 0.1
dark grey, 0 black). On both, each robot's start is a filled square and its goals are rings, in
one colour per robot. North (+y) is up.

>>> from swarm.world.maps import load_map
>>> img = map_image(load_map("bands"), scale=2)
>>> img.shape, img.dtype
((160, 324, 3), dtype('uint8'))
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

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
GAP = 4


def _upscale(img: np.ndarray, scale: int) -> np.ndarray:
    return np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)


def _marks(panel: np.ndarray, m: Map, scale: int) -> None:
    """Draw starts (filled squares) and goals (rings) onto a panel (rows flipped, +y up)."""
    rows = m.shape[0]
    h, w = panel.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]

    def pix(x: float, y: float) -> tuple[float, float]:
        col = (x - m.origin[0]) / m.cell_size * scale
        row = (rows - (y - m.origin[1]) / m.cell_size) * scale
        return row, col

    radius = max(2.0, 1.2 * scale)
    for i, (start, goals) in enumerate(zip(m.task.starts, m.task.goals, strict=True)):
        colour = ROBOT_COLOURS[i % len(ROBOT_COLOURS)]
        r, c = pix(start[0], start[1])
        panel[(np.abs(yy - r) <= radius) & (np.abs(xx - c) <= radius)] = colour
        for gx, gy in goals:
            r, c = pix(gx, gy)
            d = np.hypot(yy - r, xx - c)
            panel[(d <= radius + 1.5) & (d >= radius - 0.5)] = colour
            panel[d < radius - 0.5] = 0


def map_image(m: Map, scale: int = 6) -> np.ndarray:
    """The picture of ``m`` as an (H, W, 3) uint8 array, ``scale`` pixels per cell."""
    looks = np.clip(m.appearance[..., :3] * 255, 0, 255).astype(np.uint8)
    greys = np.zeros(m.shape, dtype=np.uint8)
    for kp, g in KP_GREY.items():
        greys[m.kp == kp] = g
    left = _upscale(looks[::-1], scale)
    right = _upscale(np.repeat(greys[::-1, :, None], 3, axis=2), scale)
    for panel in (left, right):
        _marks(panel, m, scale)
    gap = np.full((left.shape[0], GAP, 3), 255, dtype=np.uint8)
    return np.concatenate([left, gap, right], axis=1)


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
