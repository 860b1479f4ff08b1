"""Screenshots of a page (the rerun web viewer) in headless Chromium, as a person would see it.

Playwright from pip drives the system's Chromium (Debian's ``chromium`` package) through its
``executable_path``; it never downloads a browser of its own. The viewer draws with WebGL, which
headless Chromium only renders with its software renderer (SwiftShader), hence the flags.
Needs ``pip install -e '.[test]'`` (playwright, pillow).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from collections.abc import Callable
from io import BytesIO
from pathlib import Path

import numpy as np

CHROMIUM_FLAGS = [
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader",   # WebGL without a GPU
    "--no-sandbox",                                             # we run as root in CI
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--no-first-run", "--disable-quic",      # no calls to hosts that this machine cannot reach
]
POLL = 2.0                  # wall seconds between screenshots while waiting for the page


def chromium() -> str | None:
    """The system's Chromium, if installed."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(url: str, out: Path, size: tuple[int, int] = (1600, 1000),
               ready: Callable[[np.ndarray], bool] = lambda pixels: True,
               timeout: float = 150.0, settle: float = 4.0) -> tuple[np.ndarray, float]:
    """Open ``url`` and take screenshots until ``ready(pixels)`` (H x W x 3 uint8) holds or
    ``timeout`` wall seconds pass; the last one is written to ``out``. ``settle``: seconds to
    wait once ready for the last frames to draw, and then take one more (0: keep the ready one).
    Returns the pixels and the seconds it took."""
    from PIL import Image
    from playwright.sync_api import TimeoutError as PageTimeout
    from playwright.sync_api import sync_playwright

    exe = chromium()
    if exe is None:
        raise RuntimeError("no chromium found: apt-get install chromium")
    started = time.monotonic()
    deadline = started + timeout
    with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
        browser = p.chromium.launch_persistent_context(
            profile, executable_path=exe, headless=True, args=CHROMIUM_FLAGS,
            viewport={"width": size[0], "height": size[1]})
        try:
            page = browser.new_page()
            page.goto(url, timeout=timeout * 1000)

            def shot() -> np.ndarray | None:
                """The page now, or None if drawing it took past the deadline (a busy machine
                draws the viewer slowly in software)."""
                try:
                    png = page.screenshot(timeout=max(1.0, deadline - time.monotonic()) * 1000)
                except PageTimeout:
                    return None
                return np.asarray(Image.open(BytesIO(png)).convert("RGB"))

            pixels = shot()
            while (pixels is None or not ready(pixels)) and time.monotonic() < deadline:
                page.wait_for_timeout(POLL * 1000)
                pixels = shot()
            if settle > 0:
                page.wait_for_timeout(settle * 1000)
                deadline = time.monotonic() + timeout    # the last one may take its time too
                pixels = shot()
        finally:
            browser.close()
    if pixels is None:
        raise RuntimeError(f"the page {url} did not draw in {timeout:.0f} s")
    Image.fromarray(pixels).save(out)
    return pixels, time.monotonic() - started


def colour_pixels(pixels: np.ndarray, colour: np.ndarray, tolerance: int = 40) -> int:
    """How many pixels are within ``tolerance`` (per channel) of ``colour``."""
    diff = np.abs(pixels[..., :3].astype(int) - np.asarray(colour, dtype=int)[:3])
    return int(np.all(diff <= tolerance, axis=-1).sum())


# Where the views of swarm.view.blueprint lie in a screenshot, as shares of its width and height
# (rerun's top bar and time panel take the rest): the map on the upper left, the six plots in
# three rows of two on the upper right. Each plot's legend sits in its lower right corner.
MAP_REGION = (0.03, 0.47, 0.07, 0.66)            # x0, x1, y0, y1
PLOTS_REGION = (0.50, 1.00, 0.04, 0.73)
PLOT_ROWS, PLOT_COLUMNS = 3, 2
PLOT_INSIDE = (0.08, 0.60, 0.15, 0.90)           # of each plot: left of its legend, under title
MIN_LINE = 0.05                                  # of the width: a drawn way, not a mark
MIN_CURVE = 10         # pixels of a robot's colour that make its curve: robots that share trees
#                        have close mean fitness, and the first robot's curve, drawn under the
#                        others', once showed 27 px (a curve that is not drawn shows none)
THIN = 0.0025          # of the width: erosions that wipe out a way (4 px at 1600) but no dot


def _crop(pixels: np.ndarray, region: tuple[float, float, float, float]) -> np.ndarray:
    h, w = pixels.shape[:2]
    x0, x1, y0, y1 = region
    return pixels[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w)]


def _longest_stroke(mask: np.ndarray, thin: int) -> float:
    """The diagonal in pixels of the largest connected patch of the thin parts of ``mask``:
    lines stay, filled marks (goals, the pose arrow's head) go, and text falls apart in letters."""
    from scipy import ndimage

    opened = ndimage.binary_dilation(ndimage.binary_erosion(mask, iterations=thin),
                                     iterations=thin)
    labels, _ = ndimage.label(mask & ~opened, structure=np.ones((3, 3)))
    boxes = ndimage.find_objects(labels)
    return max((float(np.hypot(b[0].stop - b[0].start, b[1].stop - b[1].start)) for b in boxes),
               default=0.0)


def robots_missing(pixels: np.ndarray, colours: list[np.ndarray]) -> list[str]:
    """What a screenshot of the layout fails to show: for each robot colour, a drawn way on the
    map, and a curve in every plot. Empty when everything is there."""
    problems = []
    the_map = _crop(pixels, MAP_REGION)
    h, w = _crop(pixels, PLOTS_REGION).shape[:2]
    cells = [_crop(_crop(pixels, PLOTS_REGION)[r * h // PLOT_ROWS : (r + 1) * h // PLOT_ROWS,
                                               c * w // PLOT_COLUMNS : (c + 1) * w // PLOT_COLUMNS],
                   PLOT_INSIDE)
             for r in range(PLOT_ROWS) for c in range(PLOT_COLUMNS)]
    for robot, colour in enumerate(colours):
        near = np.all(np.abs(the_map.astype(int) - colour.astype(int)) <= 40, axis=-1)
        stroke = _longest_stroke(near, max(1, round(THIN * pixels.shape[1])))
        if stroke < MIN_LINE * pixels.shape[1]:
            problems.append(f"robot{robot}: no way drawn on the map (longest stroke {stroke:.0f} "
                            f"px of {near.sum()} px in its colour)")
        for k, cell in enumerate(cells):
            count = colour_pixels(cell, colour)
            if count < MIN_CURVE:
                problems.append(f"robot{robot}: no curve in plot {k + 1} ({count} px)")
    return problems
