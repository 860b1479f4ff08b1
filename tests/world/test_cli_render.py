from __future__ import annotations

import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from swarm.cli import main
from swarm.world.maps import MAP_NAMES, load_map
from swarm.world.render import map_image, png_bytes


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
    assert (w, h) == (80 * 4 * 2 + 4, 80 * 4)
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
    assert _png_size(out.read_bytes()) == (80 * 6 * 2 + 4, 80 * 6)
    bad = subprocess.run(
        [str(exe), "map", "show", "nowhere"], capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and "bands" in bad.stderr
    assert "Traceback" not in bad.stderr
