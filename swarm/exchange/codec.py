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

import itertools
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
        read_records(records, build=False)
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


def read_records(records: Any, build: bool = True) -> list[dict[str, Any]]:
    """Validate the ``trees`` array of a bundle; return offers ``{"tree", "fitness", ...}``
    (or, with ``build=False``, only validate and return ``[]``).

    The numeric checks run once over the concatenated arrays of all trees (a fixed handful of
    numpy calls per bundle, not per tree), so their cost hardly grows with the bundle.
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
    # one writable buffer for the int arrays and one for the float arrays of all trees
    # (bytearray: frombuffer needs no extra copy to be writable)
    join = bytearray().join
    ints = np.frombuffer(
        join([r[name]["data"] for name in ("feature", "left", "right") for r in records]), _INT
    ).reshape(3, -1)
    floats = np.frombuffer(
        join([r[name]["data"] for name in ("threshold", "counts") for r in records]), _FLOAT
    )
    feature, left, right = ints
    n_nodes = feature.shape[0]
    threshold, counts = floats[:n_nodes], floats[n_nodes:]
    _check_forest(ints, floats, n_nodes, heads)
    if not build:
        return []
    offers = []
    node = cell = 0
    for n, offer in heads:
        tree = offer["tree"]
        end = node + n
        tree["feature"] = feature[node:end]
        tree["threshold"] = threshold[node:end]
        tree["left"] = left[node:end]
        tree["right"] = right[node:end]
        width = len(tree["classes"])
        tree["counts"] = counts[cell : cell + n * width].reshape(n, width)
        node = end
        cell += n * width
        offers.append(offer)
    return offers


#: (name, dtype, itemsize, is the 2-d counts array) of each array of a tree record
_ARRAY_SPECS = tuple(
    (name, dtype, int(dtype[-1]), ndim == 2) for name, (dtype, ndim) in TREE_ARRAYS.items()
)
_LABEL_TYPES = {int, str, float}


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
    width = len(classes)
    if width > MAX_CLASSES:
        raise DecodeError("limit", f"{width} classes, over {MAX_CLASSES}")
    label_types = set(map(type, classes))  # exact types: bool (a subclass of int) is refused
    if not label_types <= _LABEL_TYPES:
        raise DecodeError("malformed", "class labels must be integers, strings or floats")
    if float in label_types and not all(map(math.isfinite, filter(_is_float, classes))):
        raise DecodeError("invalid", "class labels must be finite")
    if len(set(classes)) != width:
        raise DecodeError("invalid", "class labels must be unique")
    wire_feature = record.get("feature")
    shape = wire_feature.get("shape") if isinstance(wire_feature, dict) else None
    if not (isinstance(shape, list) and len(shape) == 1 and type(shape[0]) is int):
        raise DecodeError("malformed", "array 'feature' must have a shape [n]")
    n = shape[0]
    if not 1 <= n <= MAX_NODES:
        raise DecodeError("limit", f"a tree has 1..{MAX_NODES} nodes, got {n}")
    flat, table = [n], [n, width]
    for name, dtype, itemsize, is_table in _ARRAY_SPECS:
        wire = record.get(name)
        if not isinstance(wire, dict):
            raise DecodeError("malformed", f"array '{name}' must be a map")
        if wire.get("dtype") != dtype:
            raise DecodeError("malformed", f"array '{name}' must have dtype {dtype!r}")
        expected = table if is_table else flat
        if wire.get("shape") != expected:
            raise DecodeError("invalid", f"array '{name}' must have shape {expected}")
        data = wire.get("data")
        if type(data) is not bytes or len(data) != (n * width if is_table else n) * itemsize:
            raise DecodeError("invalid", f"array '{name}' must hold exactly {expected} {dtype}")
    tree = {"features": features, "classes": classes}
    return n, {"tree": tree, "fitness": fitness, "origin": origin, "age": age}


def _is_float(value: Any) -> bool:
    return type(value) is float


#: the number of true values: a fast C call, where ndarray.any/all go through Python wrappers
_count = np.count_nonzero
_min = np.minimum.reduce
_max = np.maximum.reduce
_isfinite = np.isfinite


def _check_forest(
    ints: np.ndarray, floats: np.ndarray, n_nodes: int, heads: list[tuple[int, dict[str, Any]]]
) -> None:
    """Every tree is a real binary tree rooted at its node 0: children after parents and inside
    the tree, one parent each, depth <= MAX_DEPTH, features in range, finite numbers.

    ``ints``: (3, N) feature, left, right of all trees' N nodes, concatenated (child indices
    local to each tree); ``floats``: the N thresholds, then all counts. Written for a small,
    fixed number of whole-array numpy calls per bundle (their fixed cost dominates): no per-tree
    loop, no gathering of the internal nodes. Each step says which rule of docs/wire.md it is.
    """
    if _count(_isfinite(floats)) != floats.shape[0]:
        if _count(_isfinite(floats[:n_nodes])) != n_nodes:
            raise DecodeError("invalid", "thresholds must be finite")
        raise DecodeError("invalid", "counts must be finite and >= 0")
    if floats.shape[0] > n_nodes and _min(floats[n_nodes:]) < 0.0:
        raise DecodeError("invalid", "counts must be finite and >= 0")
    sizes = [head[0] for head in heads]
    n_features = [len(head[1]["tree"]["features"]) for head in heads]
    n_trees = len(sizes)
    feature, children = ints[0], ints[1:]
    if _min(feature) < -1:
        raise DecodeError("invalid", "feature index out of range")
    if n_trees > 1:  # small per-tree arrays, made once (numpy calls on lists are slow)
        size = np.array(sizes)
        starts = list(itertools.accumulate(sizes, initial=0))[:-1]
        first_keys = np.array([s + t + 1 for t, s in enumerate(starts)])  # see (4) below
    if min(n_features) == max(n_features):
        out_of_range = _max(feature) >= n_features[0]
    else:
        out_of_range = _count(feature >= np.array(n_features).repeat(size))
    if out_of_range:
        raise DecodeError("invalid", "feature index out of range")
    internal = feature >= 0  # the others are leaves (feature == -1)
    n_internal = int(_count(internal))
    if 2 * n_internal != n_nodes - n_trees:
        raise DecodeError("invalid", "a tree of n nodes needs (n - 1) / 2 internal nodes")
    node = np.arange(n_nodes)  # global index of each node
    if n_trees == 1:
        start: Any = 0
        local = node
    else:
        start = np.array(starts).repeat(size)  # each node's tree's root
        local = node - start  # each node's index in its tree
    # (1) both children after their parent (c > i >= 0) at exactly the internal nodes; at a leaf
    # both are <= its index, and (2) leaves them no value but -1: there must be 2 * leaves -1s
    # (none at internal nodes, by (1))
    if _count((children > local) != internal):
        raise DecodeError("invalid", "every child index must be after its parent's and < n")
    if _count(children == -1) != 2 * (n_nodes - n_internal):
        raise DecodeError("invalid", "a leaf has feature == left == right == -1, others have none")
    # (3) children inside their tree
    if n_trees == 1:
        beyond = _max(children, axis=None) >= n_nodes
    else:
        beyond = _count(children >= size.repeat(size))
    if beyond:
        raise DecodeError("invalid", "every child index must be after its parent's and < n")
    # (4) all 2m child links distinct. With (1) and (3), tree t's links are distinct local
    # indices in 1..n_t - 1, so 2 m_t <= n_t - 1; 2m == N - trees (checked above) makes every
    # one an equality: every non-root node has exactly one parent, every tree is one tree.
    # Link keys: node c of tree t -> start_t + t + 1 + c, so a leaf's -1 goes to start_t + t,
    # the tree's "null" key, and key - (t + 1) is the node's global index.
    if n_trees == 1:
        shift: Any = 1
        nulls: Any = 0
    else:
        shift = first_keys.repeat(size)
        nulls = first_keys - 1
    keys = children + shift
    links = np.bincount(keys.ravel(), minlength=n_nodes + n_trees)
    links[nulls] = 0
    if _max(links) > 1:
        raise DecodeError("invalid", "every non-root node must have exactly one parent")
    if max(sizes) > 2 * MAX_DEPTH + 1:  # a tree of depth d has at least 2d + 1 nodes
        # by key, each node's parent, by default itself (so a root is its own parent)
        parent = np.arange(n_nodes + n_trees)
        if n_trees > 1:
            parent -= np.arange(1, n_trees + 1).repeat(size + 1)
        else:
            parent -= 1
        parent[keys] = node  # the leaves' writes land on the null keys, never read
        _check_depth(parent[local + shift], start)  # by node


def _check_depth(parent: np.ndarray, root: np.ndarray | int) -> None:
    """Depth <= MAX_DEPTH iff every node's MAX_DEPTH-th ancestor is its root (pointer doubling)."""
    ancestor = parent
    for _ in range(MAX_DEPTH.bit_length() - 1):
        ancestor = ancestor[ancestor]
    if _count(ancestor != root):
        raise DecodeError("limit", f"tree deeper than {MAX_DEPTH}")
