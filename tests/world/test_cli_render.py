from __future__ import annotations

import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from swarm.cli import main
from swarm.world.font import text_mask
from swarm.world.maps import MAP_NAMES, load_map
from swarm.world.render import (
    GAP,
    KP_GREY,
    MARGIN,
    ROBOT_COLOURS,
    kp_grey,
    map_image,
    png_bytes,
)


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_png_round_trip_pixels():
    img = map_image(load_map("corridor"), scale=1)
    data = png_bytes(img)
    w, h = _png_size(data)
    assert (h, w) == img.shape[:2]
    idat = data[data.index(b"IDAT") + 4 : data.index(b"IEND") - 8]
    raw = np.frombuffer(zlib.decompress(idat), dtype=np.uint8).reshape(h, 1 + 3 * w)
    assert np.array_equal(raw[:, 1:].reshape(h, w, 3), img)


def test_kp_greys_are_the_papers_at_the_classes_and_monotone_between():
    assert [int(kp_grey(kp)) for kp in KP_GREY] == list(KP_GREY.values())
    greys = kp_grey(np.linspace(0.0, 1.0, 101)).astype(int)
    assert np.all(np.diff(greys) >= 0) and greys[0] == 0 and greys[-1] == 255


def _panel_top(img: np.ndarray, width: int) -> int:
    """The first row of the passability panel: black all across (the map's rim of rock)."""
    panel = img[:, MARGIN + width + GAP : MARGIN + 2 * width + GAP]
    return int(np.argmax(np.all(panel == 0, axis=(1, 2))))


def test_the_picture_has_titles_panels_and_a_legend_of_greys_robots_and_scale():
    m = load_map("bands")
    scale = 4
    img = map_image(m, scale=scale)
    side = 80 * scale
    top = _panel_top(img, side)
    assert top > 7 * 2                                      # a title above the panels
    right = img[top : top + side, MARGIN + side + GAP : MARGIN + 2 * side + GAP]
    truth = np.repeat(np.repeat(kp_grey(m.kp)[::-1], scale, axis=0), scale, axis=1)
    same = np.all(right == truth[..., None], axis=2)        # but for the robots' marks
    assert np.mean(same) > 0.95
    legend = img[top + side :]
    for colour in ROBOT_COLOURS:                            # one swatch per robot start
        assert np.all(legend == colour, axis=2).sum() >= 25, colour
    for level in KP_GREY.values():
        assert np.all(legend == level, axis=2).sum() >= 25, level
    # the scale bar: 10 m is 20 cells, so 80 black pixels in a row
    black_runs = [np.diff(np.flatnonzero(np.diff(np.r_[0, np.all(row == 0, axis=1), 0])))[::2]
                  for row in legend]
    assert max((run.max() for run in black_runs if run.size), default=0) == 10 / 0.5 * scale
    title = img[:top, MARGIN : MARGIN + side]
    mask = text_mask("TERRAIN AS SEEN", 2)
    dark = np.all(title == 0, axis=2)
    rows = np.flatnonzero(dark.any(axis=1))
    assert dark[rows[0] : rows[0] + mask.shape[0], : mask.shape[1]].tolist() == mask.tolist()


def test_map_list(capsys):
    assert main(["map", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    for name in MAP_NAMES:
        assert any(line.split()[0] == name and len(line.split()) > 2 for line in out)


@pytest.mark.parametrize("name", [*MAP_NAMES, "random:3"])
def test_map_show_writes_png(tmp_path, capsys, name):
    out = tmp_path / "map.png"
    assert main(["map", "show", name, "--out", str(out), "--scale", "4"]) == 0
    w, h = _png_size(out.read_bytes())
    assert w == 80 * 4 * 2 + GAP + 2 * MARGIN and h > 80 * 4
    assert str(out) in capsys.readouterr().out


def test_map_show_unknown_is_one_line(tmp_path, capsys):
    assert main(["map", "show", "atlantis", "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("swarm: error:")
    for name in MAP_NAMES:
        assert name in err
    assert not (tmp_path / "x.png").exists()


def test_map_show_unwritable(tmp_path, capsys):
    assert main(["map", "show", "bands", "--out", str(tmp_path / "no" / "x.png")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_swarm_command_subprocess(tmp_path):
    exe = Path(sys.executable).with_name("swarm")
    out = tmp_path / "bands.png"
    ok = subprocess.run(
        [str(exe), "map", "show", "bands", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert ok.returncode == 0, ok.stderr
    assert _png_size(out.read_bytes())[0] == 80 * 6 * 2 + GAP + 2 * MARGIN
    bad = subprocess.run(
        [str(exe), "map", "show", "nowhere"], capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "bands" in bad.stderr
    assert "Traceback" not in bad.stderr
