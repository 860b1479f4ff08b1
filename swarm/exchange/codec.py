"""The wire format: versioned msgpack messages carrying tree bundles, poses, clock ticks, goodbyes.

Every message is a msgpack map ``{"v": 1, "k": kind, "from": agent_id, "seq": int, "t": sim_time,
...}``; a tree travels as its parallel arrays (msgpack binaries with a stated little-endian dtype
and shape). ``docs/wire.md`` is the full specification.

Decoding treats every byte as untrusted: size caps are checked before anything is allocated, every
tree is validated (indices in range, a real tree, finite thresholds, bounded depth) and any failure
raises :class:`DecodeError` with a machine-readable ``reason``; nothing else escapes :func:`decode`.

>>> import numpy as np
>>> leaf = {"features": ["r"], "classes": [0, 1], "feature": np.array([-1], np.int32),
...         "threshold": np.zeros(1), "left": np.array([-1], np.int32),
...         "right": np.array([-1], np.int32), "counts": np.array([[3.0, 1.0]])}
>>> data = encode_trees("r1", 7, 12.5, [{"tree": leaf, "fitness": 0.8, "origin": "r1", "age": 2}])
>>> msg = decode(data)
>>> msg.kind, msg.sender, msg.seq, msg.sim_time, msg.offers[0]["fitness"]
('trees', 'r1', 7, 12.5, 0.8)
>>> decode(b"\\x81\\xa1v\\x09")
Traceback (most recent call last):
...
swarm.exchange.codec.DecodeError: [version] unsupported wire version 9
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

WIRE_VERSION = 1
KINDS = ("trees", "pose", "clock", "bye")

# Limits. Every one is part of the wire specification (docs/wire.md).
MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB
MAX_TREES = 64  # trees per bundle
MAX_NODES = 4096  # nodes per tree
MAX_DEPTH = 64  # edges from the root to the deepest leaf (a power of two: see _check_depth)
MAX_FEATURES = 1024  # feature names per tree
MAX_CLASSES = 256  # class labels per tree
MAX_STR = 256  # UTF-8 bytes of any string (ids, feature names, labels, dtype)
MAX_MAP = 32  # entries of any map
MAX_SEQ = (1 << 63) - 1

_ARRAY_LEN = max(MAX_TREES, MAX_FEATURES, MAX_CLASSES)
_INT = "<i4"
_FLOAT = "<f8"
#: name -> (dtype, ndim) of each array of a tree on the wire
TREE_ARRAYS = {
    "feature": (_INT, 1),
    "threshold": (_FLOAT, 1),
    "left": (_INT, 1),
    "right": (_INT, 1),
    "counts": (_FLOAT, 2),
}
assert MAX_DEPTH & (MAX_DEPTH - 1) == 0


class DecodeError(ValueError):
    """Raised for any message that is not a valid message of our wire format.

    ``reason`` is a short code: ``too_large`` (message over the size cap), ``malformed`` (not
    msgpack, wrong types, missing fields), ``version`` (unknown wire version), ``kind`` (unknown
    message kind), ``limit`` (a count, length or depth over its cap), ``invalid`` (a tree that is
    not a valid tree: indices out of range, not a tree, non-finite numbers).
    """

    REASONS = ("too_large", "malformed", "version", "kind", "limit", "invalid")

    def __init__(self, reason: str, text: str) -> None:
        super().__init__(f"[{reason}] {text}")
        self.reason = reason
        self.text = text


@dataclass(frozen=True)
class Message:
    """A decoded, validated message."""

    kind: str
    sender: str
    seq: int
    sim_time: float
    #: trees: offers ``{"tree", "fitness", "origin", "age", "sender"}``
    offers: list[dict[str, Any]] = field(default_factory=list)
    #: pose: ``(x, y, yaw)``
    pose: tuple[float, float, float] | None = None


# ----------------------------------------------------------------------------------------- encode


def _header(kind: str, sender: str, seq: int, sim_time: float) -> dict[str, Any]:
    return {"v": WIRE_VERSION, "k": kind, "from": sender, "seq": int(seq), "t": float(sim_time)}


def _pack(message: dict[str, Any]) -> bytes:
    data = msgpack.packb(message, use_bin_type=True)
    if len(data) > MAX_MESSAGE_BYTES:
        raise ValueError(f"message of {len(data)} bytes is over the {MAX_MESSAGE_BYTES} byte cap")
    return data


def _wire_array(values: Any, dtype: str, ndim: int) -> dict[str, Any]:
    array = np.ascontiguousarray(values, dtype=dtype)
    if array.ndim != ndim:
        raise ValueError(f"expected a {ndim}-d array, got shape {array.shape}")
    return {"dtype": dtype, "shape": list(array.shape), "data": array.tobytes()}


def tree_record(offer: dict[str, Any]) -> dict[str, Any]:
    """The wire record of one tree offer (not yet validated: see :func:`read_records`)."""
    tree = offer["tree"]
    record: dict[str, Any] = {
        "fitness": float(offer["fitness"]),
        "origin": str(offer["origin"]),
        "age": int(offer["age"]),
        "features": [str(name) for name in tree["features"]],
        "classes": [_plain_label(label) for label in tree["classes"]],
    }
    for name, (dtype, ndim) in TREE_ARRAYS.items():
        values = tree[name]
        if name == "counts":
            n = len(tree["feature"])
            values = np.asarray(values, dtype=np.float64).reshape(n, len(record["classes"]))
        record[name] = _wire_array(values, dtype, ndim)
    return record


def _plain_label(label: Any) -> int | str | float:
    if isinstance(label, np.generic):
        label = label.item()
    if isinstance(label, bool) or not isinstance(label, int | str | float):
        raise ValueError(f"class label {label!r} is not an int, str or float")
    return label


def encode_trees(sender: str, seq: int, sim_time: float, offers: list[dict[str, Any]]) -> bytes:
    """A tree bundle of 1..MAX_TREES offers {"tree": Tree.to_dict(), "fitness", "origin", "age"}."""
    if not 1 <= len(offers) <= MAX_TREES:
        raise ValueError(f"a bundle holds 1..{MAX_TREES} trees, got {len(offers)}")
    message = _header("trees", sender, seq, sim_time)
    message["trees"] = records = [tree_record(offer) for offer in offers]
    try:  # the receiver's rules, applied at the sender so that a bad tree fails here
        read_records(records)
    except DecodeError as exc:
        raise ValueError(f"cannot encode trees: {exc}") from None
    return _pack(message)


def encode_pose(sender: str, seq: int, sim_time: float, x: float, y: float, yaw: float) -> bytes:
    message = _header("pose", sender, seq, sim_time)
    message.update(x=float(x), y=float(y), yaw=float(yaw))
    return _pack(message)


def encode_clock(sender: str, seq: int, sim_time: float) -> bytes:
    return _pack(_header("clock", sender, seq, sim_time))


def encode_bye(sender: str, seq: int, sim_time: float) -> bytes:
    return _pack(_header("bye", sender, seq, sim_time))


# ----------------------------------------------------------------------------------------- decode


def _refuse_ext(code: int, data: bytes) -> Any:
    raise DecodeError("malformed", f"msgpack extension type {code} is not allowed")


def decode(data: bytes | bytearray | memoryview) -> Message:
    """Decode and validate one message; raises :class:`DecodeError` and nothing else."""
    try:
        return _decode(data)
    except DecodeError:
        raise
    except Exception as exc:  # anything msgpack or numpy raises on hostile bytes
        raise DecodeError("malformed", f"{type(exc).__name__}: {exc}") from None


def _decode(data: bytes | bytearray | memoryview) -> Message:
    if not isinstance(data, bytes | bytearray | memoryview):
        raise DecodeError("malformed", f"expected bytes, got {type(data).__name__}")
    size = len(data)
    if size > MAX_MESSAGE_BYTES:
        raise DecodeError("too_large", f"message of {size} bytes is over {MAX_MESSAGE_BYTES}")
    try:
        message = msgpack.unpackb(
            data,
            raw=False,
            strict_map_key=True,
            use_list=True,
            ext_hook=_refuse_ext,
            max_bin_len=size,
            max_str_len=MAX_STR,
            max_array_len=_ARRAY_LEN,
            max_map_len=MAX_MAP,
            max_ext_len=0,
        )
    except DecodeError:
        raise
    except ValueError as exc:
        # msgpack reports every exceeded max_*_len as a ValueError naming the limit
        reason = "limit" if "exceeds max" in str(exc) else "malformed"
        raise DecodeError(reason, f"msgpack: {exc}") from None
    except Exception as exc:
        raise DecodeError("malformed", f"msgpack: {type(exc).__name__}: {exc}") from None
    if not isinstance(message, dict):
        raise DecodeError("malformed", f"a message is a map, got {type(message).__name__}")
    version = message.get("v")
    if version != WIRE_VERSION or isinstance(version, bool):
        raise DecodeError("version", f"unsupported wire version {version!r}")
    kind = message.get("k")
    if kind not in KINDS:
        raise DecodeError("kind", f"unknown message kind {kind!r}")
    sender = _string(message, "from")
    seq = _integer(message, "seq", 0, MAX_SEQ)
    sim_time = _number(message, "t")
    if kind == "trees":
        offers = read_records(message.get("trees"))
        for offer in offers:
            offer["sender"] = sender
        return Message(kind, sender, seq, sim_time, offers=offers)
    if kind == "pose":
        pose = (_number(message, "x"), _number(message, "y"), _number(message, "yaw"))
        return Message(kind, sender, seq, sim_time, pose=pose)
    return Message(kind, sender, seq, sim_time)


def _string(container: dict[str, Any], name: str) -> str:
    value = container.get(name)
    if not isinstance(value, str) or not value:
        raise DecodeError("malformed", f"'{name}' must be a non-empty string")
    return value


def _integer(container: dict[str, Any], name: str, low: int, high: int) -> int:
    value = container.get(name)
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise DecodeError("malformed", f"'{name}' must be an integer in [{low}, {high}]")
    return value


def _number(container: dict[str, Any], name: str) -> float:
    value = container.get(name)
    if not isinstance(value, float | int) or isinstance(value, bool) or not math.isfinite(value):
        raise DecodeError("malformed", f"'{name}' must be a finite number")
    return float(value)


def read_records(records: Any) -> list[dict[str, Any]]:
    """Validate the ``trees`` array of a bundle; return offers ``{"tree", "fitness", ...}``.

    The numeric checks run once over the concatenated arrays of all trees (a handful of numpy
    calls per bundle, not per tree): decode time is dominated by msgpack, not by validation.
    """
    if not isinstance(records, list) or not records:
        raise DecodeError("malformed", "a tree bundle needs a non-empty 'trees' array")
    if len(records) > MAX_TREES:
        raise DecodeError("limit", f"{len(records)} trees in a bundle, over {MAX_TREES}")
    heads = []
    for i, record in enumerate(records):
        try:
            heads.append(_read_head(record))
        except DecodeError as exc:
            raise DecodeError(exc.reason, f"tree {i}: {exc.text}") from None
    sizes = np.array([head[0] for head in heads], dtype=np.intp)
    n_features = np.array([len(head[1]["tree"]["features"]) for head in heads], dtype=np.intp)
    arrays = {
        name: np.frombuffer(b"".join(r[name]["data"] for r in records), dtype=dtype).astype(
            dtype[1:]
        )
        for name, (dtype, _) in TREE_ARRAYS.items()
    }
    _check_forest(arrays, sizes, n_features)
    offers = []
    node = cell = 0
    for n, head in zip(sizes.tolist(), heads, strict=True):
        offer = head[1]
        tree = offer["tree"]
        for name in ("feature", "threshold", "left", "right"):
            tree[name] = arrays[name][node : node + n]
        width = len(tree["classes"])
        tree["counts"] = arrays["counts"][cell : cell + n * width].reshape(n, width)
        node += n
        cell += n * width
        offers.append(offer)
    return offers


def _read_head(record: Any) -> tuple[int, dict[str, Any]]:
    """Check a tree record's scalars, names and array headers; return (nodes, offer sans arrays)."""
    if not isinstance(record, dict):
        raise DecodeError("malformed", "a tree record is a map")
    fitness = _number(record, "fitness")
    origin = _string(record, "origin")
    age = _integer(record, "age", 0, MAX_SEQ)
    features = record.get("features")
    if not isinstance(features, list) or not set(map(type, features)) <= {str}:
        raise DecodeError("malformed", "'features' must be an array of strings")
    if len(features) > MAX_FEATURES:
        raise DecodeError("limit", f"{len(features)} features, over {MAX_FEATURES}")
    if len(set(features)) != len(features):
        raise DecodeError("invalid", "feature names must be unique")
    classes = record.get("classes")
    if not isinstance(classes, list):
        raise DecodeError("malformed", "'classes' must be an array")
    if len(classes) > MAX_CLASSES:
        raise DecodeError("limit", f"{len(classes)} classes, over {MAX_CLASSES}")
    label_types = set(map(type, classes))  # exact types: bool (a subclass of int) is refused
    if not label_types <= {int, str, float}:
        raise DecodeError("malformed", "class labels must be integers, strings or floats")
    if float in label_types and not all(map(math.isfinite, filter(_is_float, classes))):
        raise DecodeError("invalid", "class labels must be finite")
    if len(set(classes)) != len(classes):
        raise DecodeError("invalid", "class labels must be unique")
    wire_feature = record.get("feature")
    shape = wire_feature.get("shape") if isinstance(wire_feature, dict) else None
    if not (isinstance(shape, list) and len(shape) == 1 and isinstance(shape[0], int)):
        raise DecodeError("malformed", "array 'feature' must have a shape [n]")
    n = shape[0]
    if not 1 <= n <= MAX_NODES:
        raise DecodeError("limit", f"a tree has 1..{MAX_NODES} nodes, got {n}")
    for name, (dtype, ndim) in TREE_ARRAYS.items():
        expected = [n, len(classes)] if ndim == 2 else [n]
        wire = record.get(name)
        if not isinstance(wire, dict):
            raise DecodeError("malformed", f"array '{name}' must be a map")
        if wire.get("dtype") != dtype:
            raise DecodeError("malformed", f"array '{name}' must have dtype {dtype!r}")
        if wire.get("shape") != expected:
            raise DecodeError("invalid", f"array '{name}' must have shape {expected}")
        data = wire.get("data")
        if not isinstance(data, bytes) or len(data) != n * (expected[-1] if ndim == 2 else 1) * int(
            dtype[-1]
        ):
            raise DecodeError("invalid", f"array '{name}' must hold exactly {expected} {dtype}")
    tree = {"features": features, "classes": classes}
    return n, {"tree": tree, "fitness": fitness, "origin": origin, "age": age}


def _is_float(value: Any) -> bool:
    return type(value) is float


#: the number of true values: a fast C call, where ndarray.any/all go through Python wrappers
_count = np.count_nonzero


def _check_forest(arrays: dict[str, np.ndarray], sizes: np.ndarray, n_features: np.ndarray) -> None:
    """Every tree is a real binary tree rooted at its node 0: children after parents and inside
    the tree, one parent each, depth <= MAX_DEPTH, features in range, finite numbers.

    Written for few numpy calls per bundle (their fixed cost dominates on small bundles).
    """
    if _count(~np.isfinite(arrays["threshold"])):
        raise DecodeError("invalid", "thresholds must be finite")
    counts = arrays["counts"]
    if counts.size and (_count(~np.isfinite(counts)) or np.minimum.reduce(counts) < 0.0):
        raise DecodeError("invalid", "counts must be finite and >= 0")
    feature, left, right = arrays["feature"], arrays["left"], arrays["right"]
    n_trees = sizes.shape[0]
    starts = np.cumsum(sizes) - sizes  # global index of each tree's root
    tree_of = np.repeat(np.arange(n_trees), sizes)
    leaf = feature == -1
    # a leaf has left == right == -1 (-1 & x == -1 only for x == -1); internal nodes' children
    # are checked to be > their parent's index >= 0 below, so they are never -1
    if _count((left & right)[leaf] != -1):
        raise DecodeError("invalid", "a leaf has feature == left == right == -1, others have none")
    if np.minimum.reduce(feature) < -1 or _count(feature >= n_features[tree_of]):
        raise DecodeError("invalid", "feature index out of range")
    internal = np.flatnonzero(~leaf)
    owner = tree_of[internal]
    if _count(2 * np.bincount(owner, minlength=n_trees) != sizes - 1):
        raise DecodeError("invalid", "a tree of n nodes needs (n - 1) / 2 internal nodes")
    if internal.size == 0:
        return
    local = internal - starts[owner]
    owners = np.concatenate((owner, owner))
    children = np.concatenate((left[internal], right[internal]))
    parents = np.concatenate((local, local))
    if _count(children <= parents) or _count(children >= sizes[owners]):
        raise DecodeError("invalid", "every child index must be after its parent's and < n")
    # n - 1 child links, all distinct, none a root (local index >= 1): exactly one parent each
    children += starts[owners]
    if np.maximum.reduce(np.bincount(children)) > 1:
        raise DecodeError("invalid", "every non-root node must have exactly one parent")
    if np.maximum.reduce(sizes) > 2 * MAX_DEPTH + 1:  # a tree of depth d has at least 2d + 1 nodes
        parent = np.arange(feature.shape[0])  # a root is its own parent
        parent[children] = np.concatenate((internal, internal))
        _check_depth(parent, starts[tree_of])


def _check_depth(parent: np.ndarray, root: np.ndarray) -> None:
    """Depth <= MAX_DEPTH iff every node's MAX_DEPTH-th ancestor is its root (pointer doubling)."""
    ancestor = parent
    for _ in range(MAX_DEPTH.bit_length() - 1):
        ancestor = ancestor[ancestor]
    if _count(ancestor != root):
        raise DecodeError("limit", f"tree deeper than {MAX_DEPTH}")
