"""Files the swarm writes: atomically and durably, and their folders checked before a run starts.

Every record, checkpoint and summary goes through :func:`write_atomic`: a reader (or a resumed
run) sees the previous file or the new one, never a torn one, and a crash or a full disk leaves no
``.tmp`` behind. :func:`check_folder` and :func:`check_target` turn a path that cannot be written
into one readable line before any work starts, instead of a failure at the end of a run.

>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> write_atomic(folder / "a.json", b"{}")
>>> (folder / "a.json").read_bytes(), sorted(p.name for p in folder.iterdir())
(b'{}', ['a.json'])
>>> check_folder(folder / "a.json" / "sub")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
swarm.files.PathError: cannot make folder .../a.json/sub: Not a directory
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

TMP_SUFFIX = ".tmp"


class PathError(ValueError):
    """A path the swarm cannot write: the message is one readable line naming it."""


def write_atomic(path: str | Path, data: bytes) -> None:
    """Replace ``path`` by ``data``: written to ``path.tmp``, fsync'ed, renamed over ``path``,
    and the folder fsync'ed so that the rename itself survives a power cut.

    On any failure (a full disk, say) the ``.tmp`` is removed and the error names ``path``."""
    path = Path(path)
    tmp = path.with_name(path.name + TMP_SUFFIX)
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise
    _fsync_folder(path.parent)


def _fsync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def remove_stale(folder: str | Path, prefix: str) -> list[Path]:
    """Delete the ``prefix*.tmp`` files a killed writer left in ``folder``; returns them."""
    stale = sorted(Path(folder).glob(f"{prefix}*{TMP_SUFFIX}"))
    for path in stale:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
    return stale


def check_folder(folder: str | Path) -> Path:
    """Make ``folder`` (and its parents) and prove a file can be created in it."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise PathError(f"cannot make folder {folder}: a file is in the way") from None
    except OSError as exc:
        raise PathError(f"cannot make folder {folder}: {exc.strerror}") from None
    probe = folder / f".swarm-probe-{os.getpid()}{TMP_SUFFIX}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise PathError(f"cannot write in {folder}: {exc.strerror}") from None
    return folder


def check_target(path: str | Path) -> Path:
    """Make sure a file can be written at ``path`` (its folder made and writable, the path not a
    folder) before the work that produces it starts."""
    path = Path(path)
    if path.is_dir():
        raise PathError(f"cannot write {path}: it is a folder")
    try:
        check_folder(path.parent)
    except PathError as exc:
        raise PathError(f"cannot write {path}: {exc}") from None
    return path
