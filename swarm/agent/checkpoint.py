"""Save and restore a learner's state atomically, as msgpack with numpy arrays as typed binaries.

>>> import numpy as np, tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / "forest.ckpt"
>>> save(path, {"w": np.arange(3, dtype=np.int32), "name": "f"})
>>> restored = load(path)
>>> restored["w"].tolist(), restored["w"].dtype.name, restored["name"]
([0, 1, 2], 'int32', 'f')
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

_ARRAY = "__ndarray__"


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read back."""


def save(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` so that a crash mid-write leaves the previous file intact."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(msgpack.packb(state, default=_encode, use_bin_type=True))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load(path: str | Path) -> dict[str, Any]:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror}") from None
    try:
        return msgpack.unpackb(data, object_hook=_decode, raw=False, strict_map_key=False)
    except (ValueError, TypeError, msgpack.UnpackException) as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt: {exc}") from None


def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        return {_ARRAY: True, "dtype": arr.dtype.str, "shape": list(arr.shape),
                "data": arr.tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple | set | frozenset):
        return list(obj)
    raise TypeError(f"cannot checkpoint a {type(obj).__name__}")


def _decode(obj: dict) -> Any:
    if obj.get(_ARRAY) is True:
        return np.frombuffer(obj["data"], dtype=np.dtype(obj["dtype"])).reshape(obj["shape"]).copy()
    return obj
