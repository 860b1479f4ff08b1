"""Save and restore a robot's state (its forest, world and loop): msgpack with numpy arrays as
typed binaries, behind a versioned, checksummed header, written atomically
(:func:`swarm.files.write_atomic`).

A file is ``MAGIC``, the format version, the payload's length and its BLAKE2b-256 digest, then
the payload. Anything else (cut short, bit-flipped, another version, valid msgpack of the wrong
shape) is refused with a :class:`CheckpointError` of one line naming the file, never loaded.

>>> import numpy as np, tempfile, pathlib
>>> path = pathlib.Path(tempfile.mkdtemp()) / "robot0.ckpt"
>>> save(path, {"w": np.arange(3, dtype=np.int32), "name": "f"})
>>> restored = load(path)
>>> restored["w"].tolist(), restored["w"].dtype.name, restored["name"]
([0, 1, 2], 'int32', 'f')
>>> data = bytearray(path.read_bytes()); data[-1] ^= 0xFF; _ = path.write_bytes(data)
>>> load(path)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
swarm.agent.checkpoint.CheckpointError: checkpoint .../robot0.ckpt is corrupt: its checksum ...
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import msgpack
import numpy as np

from swarm.files import write_atomic

MAGIC = b"SWARMCKP"
VERSION = 4      # 2: a whole robot (forest, world, loop); 3: and where it was at each share;
#                  4: trust by witness (swarm.agent.reputation)
_HEADER = struct.Struct(">8sHQ32s")      # magic, version, payload bytes, blake2b-256 of payload
_ARRAY = "__ndarray__"
_INT = "__int__"                         # an int beyond 64 bits (a generator's state), as text

T = TypeVar("T")


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read back: the message is one line naming the file."""


def robot_path(out_dir: str | Path, robot: int) -> Path:
    """Where robot ``robot`` of a run keeps its checkpoint (all it needs to go on)."""
    return Path(out_dir) / f"robot{robot}.ckpt"


def save(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` so that a crash mid-write leaves the previous file intact."""
    payload = msgpack.packb(state, default=_encode, use_bin_type=True)
    digest = hashlib.blake2b(payload, digest_size=32).digest()
    write_atomic(path, _HEADER.pack(MAGIC, VERSION, len(payload), digest) + payload)


def load(path: str | Path) -> dict[str, Any]:
    """The state saved at ``path``, once its header, length and checksum are proven."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {path} does not exist") from None
    except OSError as exc:
        raise CheckpointError(f"cannot read checkpoint {path}: {exc.strerror}") from None
    payload = _payload(path, data)
    try:
        state = msgpack.unpackb(payload, object_hook=_decode, raw=False, strict_map_key=False)
    except (ValueError, TypeError, KeyError, msgpack.UnpackException) as exc:
        raise CheckpointError(f"checkpoint {path} is corrupt: {exc}") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} has the wrong shape: "
                              f"a {type(state).__name__}, not a table")
    return state


def restore(path: str | Path, build: Callable[[dict[str, Any]], T]) -> T:
    """``build(load(path))``; a state that does not fit ``build`` (a key missing, an array of
    the wrong size) is a :class:`CheckpointError` too."""
    state = load(path)
    try:
        return build(state)
    except KeyError as exc:
        raise CheckpointError(f"checkpoint {path} has the wrong shape: "
                              f"missing {exc.args[0]!r}") from None
    except (TypeError, ValueError, IndexError, AttributeError) as exc:
        raise CheckpointError(f"checkpoint {path} has the wrong shape: {exc}") from None


def _payload(path: str | Path, data: bytes) -> bytes:
    """The payload of a checkpoint file's bytes, or the one-line reason it is refused."""
    if not data.startswith(MAGIC):
        raise CheckpointError(f"checkpoint {path} is not a swarm checkpoint "
                              f"(no {MAGIC.decode()} header)")
    if len(data) < _HEADER.size:
        raise CheckpointError(f"checkpoint {path} is truncated: {len(data)} bytes, "
                              f"shorter than its header")
    _, version, length, digest = _HEADER.unpack_from(data)
    if version != VERSION:
        raise CheckpointError(f"checkpoint {path} is format version {version}; "
                              f"this swarm reads version {VERSION}")
    payload = data[_HEADER.size:]
    if len(payload) < length:
        raise CheckpointError(f"checkpoint {path} is truncated: {len(payload)} of {length} "
                              f"payload bytes")
    if len(payload) > length:
        raise CheckpointError(f"checkpoint {path} is corrupt: {len(payload) - length} bytes "
                              f"after its payload")
    if hashlib.blake2b(payload, digest_size=32).digest() != digest:
        raise CheckpointError(f"checkpoint {path} is corrupt: its checksum does not match "
                              f"its contents")
    return payload


def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        return {_ARRAY: True, "dtype": arr.dtype.str, "shape": list(arr.shape),
                "data": arr.tobytes()}
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple | set | frozenset):
        return list(obj)
    if isinstance(obj, int):
        return {_INT: str(obj)}
    raise TypeError(f"cannot checkpoint a {type(obj).__name__}")


def _decode(obj: dict) -> Any:
    if obj.get(_ARRAY) is True:
        return np.frombuffer(obj["data"], dtype=np.dtype(obj["dtype"])).reshape(obj["shape"]).copy()
    if set(obj) == {_INT}:
        return int(obj[_INT])
    return obj
