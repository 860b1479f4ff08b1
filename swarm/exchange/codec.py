"""The wire format: versioned msgpack messages carrying tree bundles, poses, clock ticks, goodbyes.

Every message is a msgpack map ``{"v": 4, "k": kind, "from": agent_id, "seq": int, "t": sim_time,
..., "sig": signature}``, its last entry the sender's Ed25519 signature of all the bytes before the
signature's own 64 (:func:`signed_part`; the keys are :mod:`swarm.exchange.credentials`'s).
A tree bundle is columnar: each node array of all its trees travels as one little-endian msgpack
binary (the trees' nodes one after another), beside per-tree columns (node count, fitness,
origin, age, sample count, and indices into tables of feature-name lists and class-label lists);
the trees' training samples travel the same way, all rows in one binary and all labels in another.
``docs/wire.md`` is the full specification.

Decoding treats every byte as untrusted: size caps are checked before anything is allocated, every
tree is validated (indices in range, a real tree, finite thresholds and samples, sample labels in
range, bounded depth) by a fixed handful of numpy calls over the whole bundle, and any failure
raises :class:`DecodeError` with a machine-readable ``reason``; nothing else escapes
:func:`decode`.

>>> import numpy as np
>>> leaf = {"features": ["r"], "classes": [0, 1], "feature": np.array([-1], np.int32),
...         "threshold": np.zeros(1), "left": np.array([-1], np.int32),
...         "right": np.array([-1], np.int32), "counts": np.array([[3.0, 1.0]])}
>>> offer = {"tree": leaf, "fitness": 0.8, "origin": "r1", "age": 2}
>>> data = encode_trees("r1", 7, 12.5, [offer], sign=lambda body: b"s" * 64)
>>> body, signature = signed_part(data)
>>> signature == b"s" * 64 and data == body + signature
True
>>> msg = decode(data)
>>> msg.kind, msg.sender, msg.seq, msg.sim_time, msg.offers[0]["fitness"]
('trees', 'r1', 7, 12.5, 0.8)
>>> decode(b"\\x81\\xa1v\\x01")
Traceback (most recent call last):
...
swarm.exchange.codec.DecodeError: [version] unsupported wire version 1
"""

from __future__ import annotations

import hashlib
import itertools
import math
import operator
from collections.abc import Callable, Container
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from swarm.exchange.keys import CHANNELS

WIRE_VERSION = 4
KINDS = CHANNELS  # a message's kind is the channel it travels on (keys.py is their one home)
#: the signature entry that ends a signed message: key "sig" (fixstr 3), bin 8 of 64 bytes
SIG_ENTRY = b"\xa3sig\xc4\x40"
SIG_BYTES = 64
Signer = Callable[[bytes], bytes]  # the bytes before the signature -> the 64-byte signature

# Limits. Every one is part of the wire specification (docs/wire.md).
MAX_MESSAGE_BYTES = 1 << 20  # 1 MiB
MAX_TREES = 64  # trees per bundle
MAX_NODES = 4096  # nodes per tree
MAX_DEPTH = 64  # edges from the root to the deepest leaf (a power of two: see _check_depth)
MAX_FEATURES = 1024  # feature names per tree
MAX_CLASSES = 256  # class labels per tree (so a sample's label index fits a uint8)
MAX_SAMPLES = 1024  # training samples per tree
MAX_STR = 256  # UTF-8 bytes of any string (ids, feature names, labels)
MAX_MAP = 32  # entries of any map
MAX_SEQ = (1 << 63) - 1

_ARRAY_LEN = max(MAX_TREES, MAX_FEATURES, MAX_CLASSES)
_INT = "<i4"
_FLOAT = "<f8"
_INT_BYTES, _FLOAT_BYTES = int(_INT[-1]), int(_FLOAT[-1])
#: name -> dtype of each node array of a bundle: one msgpack bin holding all trees' nodes
TREE_ARRAYS = {
    "feature": _INT,
    "threshold": _FLOAT,
    "left": _INT,
    "right": _INT,
    "counts": _FLOAT,
}
#: name -> dtype of the sample binaries: all trees' sample rows (row-major), all their labels
SAMPLE_ARRAYS = {"sample_x": "<f4", "sample_y": "u1"}
_ARRAYS = {**TREE_ARRAYS, **SAMPLE_ARRAYS}
#: the bundle's per-tree columns (msgpack arrays with one item per tree)
TREE_COLUMNS = ("nodes", "fitness", "origin", "age", "feature_set", "class_set", "samples")
assert MAX_DEPTH & (MAX_DEPTH - 1) == 0


class DecodeError(ValueError):
    """Raised for any message that is not a valid message of our wire format.

    ``reason`` is a short code: ``too_large`` (message over the size cap), ``malformed`` (not
    msgpack, wrong types, missing fields), ``version`` (unknown wire version), ``kind`` (unknown
    message kind), ``limit`` (a count, length or depth over its cap), ``invalid`` (a tree that is
    not a valid tree: indices out of range, not a tree, non-finite numbers, wrong lengths).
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
    #: trees: offers ``{"tree", "fitness", "origin", "age", "samples", "sender"}``
    offers: list[dict[str, Any]] = field(default_factory=list)
    #: pose: ``(x, y, yaw)``
    pose: tuple[float, float, float] | None = None
    #: clock: the sim time of the sender's latest tree bundle (None: it has sent none)
    bundle: float | None = None
    #: trees: ``(x, y)``, where the sender was when it sent them (optional on the wire)
    at: tuple[float, float] | None = None


# ----------------------------------------------------------------------------------------- encode


def _header(kind: str, sender: str, seq: int, sim_time: float) -> dict[str, Any]:
    return {"v": WIRE_VERSION, "k": kind, "from": sender, "seq": int(seq), "t": float(sim_time)}


def _pack(message: dict[str, Any], sign: Signer | None) -> bytes:
    """The message's bytes; with ``sign``, a last entry ``sig`` holds the signature of the bytes
    before it (without, the message carries no credential: a mesh drops it)."""
    if sign is not None:
        message["sig"] = bytes(SIG_BYTES)  # a placeholder of the signature's length
    data = msgpack.packb(message, use_bin_type=True)
    if len(data) > MAX_MESSAGE_BYTES:
        raise ValueError(f"message of {len(data)} bytes is over the {MAX_MESSAGE_BYTES} byte cap")
    if sign is None:
        return data
    body = data[:-SIG_BYTES]
    signature = sign(body)
    if len(signature) != SIG_BYTES:
        raise ValueError(f"a signature has {SIG_BYTES} bytes, got {len(signature)}")
    return body + signature


def signed_part(data: bytes) -> tuple[bytes, bytes] | None:
    """``(the signed bytes, the signature)`` of a message that ends in a ``sig`` entry, else None.

    Only the tail is looked at (nothing is parsed), so a receiver can check the sender before
    decoding anything: a signature that verifies is the sender's, whatever the bytes hold."""
    tail = len(SIG_ENTRY) + SIG_BYTES
    if len(data) <= tail or data[-tail:-SIG_BYTES] != SIG_ENTRY:
        return None
    return data[:-SIG_BYTES], data[-SIG_BYTES:]


def _plain_label(label: Any) -> int | str | float:
    if isinstance(label, np.generic):
        label = label.item()
    if isinstance(label, bool) or not isinstance(label, int | str | float):
        raise ValueError(f"class label {label!r} is not an int, str or float")
    return label


def _sample_arrays(offer: dict[str, Any], n_features: int, width: int) -> tuple[Any, Any]:
    """An offer's samples as flat ``<f4`` rows and ``u1`` labels, or ``(None, None)``."""
    samples = offer.get("samples")
    if samples is None:
        return None, None
    x = np.asarray(samples["x"], dtype=SAMPLE_ARRAYS["sample_x"])
    y = np.asarray(samples["y"])
    if y.ndim != 1 or x.shape != (y.shape[0], n_features):
        raise ValueError(f"samples need x of shape (n, {n_features}) and y of shape (n,)")
    if y.size and (y.dtype.kind not in "iu" or y.min() < 0 or y.max() >= width):
        raise ValueError(f"sample labels must be integer indices into the {width} classes")
    return x.ravel(), y.astype(SAMPLE_ARRAYS["sample_y"])


def bundle_fields(
    offers: list[dict[str, Any]],
) -> tuple[dict[str, Any], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The tree fields of a bundle message (not yet validated: see :func:`read_bundle`), and the
    arrays its binaries hold: ``ints`` (3, N) feature, left, right of all N nodes, ``floats``
    the N thresholds, then all counts, and all sample rows ``x`` (flat) and labels ``y``."""
    trees = [offer["tree"] for offer in offers]
    nodes = [len(tree["feature"]) for tree in trees]
    name_sets, label_sets, feature_set, class_set, counts, rows, xs, ys = _per_tree(
        offers, trees, nodes
    )
    join = np.concatenate
    x = join([np.empty(0, SAMPLE_ARRAYS["sample_x"]), *xs])
    y = join([np.empty(0, SAMPLE_ARRAYS["sample_y"]), *ys])
    ints = join([t[k] for k in ("feature", "left", "right") for t in trees], dtype=_INT)
    floats = join([*(t["threshold"] for t in trees), *counts], dtype=_FLOAT)
    if ints.ndim != 1 or floats.ndim != 1:
        raise ValueError("a tree's feature, threshold, left and right must be 1-d arrays")
    ints = ints.reshape(3, -1)
    fields = {
        "nodes": nodes,
        "fitness": [float(offer["fitness"]) for offer in offers],
        "origin": [str(offer["origin"]) for offer in offers],
        "age": [int(offer["age"]) for offer in offers],
        "feature_set": feature_set,
        "class_set": class_set,
        "samples": rows,
        "feature_sets": [[str(name) for name in names] for names in name_sets],
        "class_sets": [[_plain_label(label) for label in key[0]] for key in label_sets],
        "feature": ints[0].tobytes(),
        "threshold": floats[: ints.shape[1]].tobytes(),
        "left": ints[1].tobytes(),
        "right": ints[2].tobytes(),
        "counts": floats[ints.shape[1] :].tobytes(),
        "sample_x": x.tobytes(),
        "sample_y": y.tobytes(),
    }
    return fields, ints, floats, x, y


def _per_tree(offers: list[dict[str, Any]], trees: list[dict[str, Any]], nodes: list[int]) -> tuple:
    """The tables of distinct feature-name lists and class-label lists, then per tree: its
    indices into them, its flat counts, its sample count (-1: none) and its sample arrays."""
    name_sets: dict[tuple[Any, ...], int] = {}
    label_sets: dict[tuple[Any, ...], int] = {}
    feature_set, class_set, counts, rows, xs, ys = [], [], [], [], [], []
    for offer, tree, n in zip(offers, trees, nodes, strict=True):
        if not len(tree["threshold"]) == len(tree["left"]) == len(tree["right"]) == n:
            raise ValueError("a tree's feature, threshold, left and right need one length")
        feature_set.append(name_sets.setdefault(tuple(tree["features"]), len(name_sets)))
        labels = tuple(tree["classes"])  # keyed with types: 1, 1.0 and True stay apart
        class_set.append(label_sets.setdefault((labels, *map(type, labels)), len(label_sets)))
        flat = np.ravel(tree["counts"])
        if flat.size != n * len(labels):
            raise ValueError(f"counts of {flat.size} values for {n} nodes x {len(labels)} classes")
        counts.append(flat)
        x, y = _sample_arrays(offer, len(tree["features"]), len(labels))
        rows.append(-1 if y is None else y.shape[0])
        if y is not None:
            xs.append(x)
            ys.append(y)
    return name_sets, label_sets, feature_set, class_set, counts, rows, xs, ys


def encode_trees(
    sender: str, seq: int, sim_time: float, offers: list[dict[str, Any]],
    sign: Signer | None = None, at: tuple[float, float] | None = None,
) -> bytes:
    """A tree bundle of 1..MAX_TREES offers {"tree": Tree.to_dict(), "fitness", "origin", "age",
    "samples"}; "samples" (optional) is None or {"x": (n, features) floats, "y": (n,) indices
    into the tree's classes}. ``sign``: see :func:`_pack`. ``at``: the sender's ``(x, y)`` now,
    by which a receiver's radio decides whether it heard the bundle."""
    if not 1 <= len(offers) <= MAX_TREES:
        raise ValueError(f"a bundle holds 1..{MAX_TREES} trees, got {len(offers)}")
    fields, ints, floats, x, y = bundle_fields(offers)
    try:  # the receiver's rules, applied at the sender so that a bad tree fails here
        nodes, widths, n_features, rows = _read_columns(fields)
        _check_forest(ints, floats, nodes, n_features)
        _check_samples(x, y, widths, rows)
    except DecodeError as exc:
        raise ValueError(f"cannot encode trees: {exc}") from None
    message = _header("trees", sender, seq, sim_time)
    if at is not None:
        message["at"] = [float(at[0]), float(at[1])]
    message.update(fields)
    return _pack(message, sign)


def encode_pose(
    sender: str, seq: int, sim_time: float, x: float, y: float, yaw: float,
    sign: Signer | None = None,
) -> bytes:  # fmt: skip
    message = _header("pose", sender, seq, sim_time)
    message.update(x=float(x), y=float(y), yaw=float(yaw))
    return _pack(message, sign)


def encode_clock(
    sender: str, seq: int, sim_time: float, sign: Signer | None = None,
    bundle: float | None = None,
) -> bytes:  # fmt: skip
    """A clock tick; ``bundle``: the sim time of the sender's latest tree bundle, if any (a
    receiver counts the tick only once it holds that bundle)."""
    message = _header("clock", sender, seq, sim_time)
    if bundle is not None:
        message["b"] = float(bundle)
    return _pack(message, sign)


def encode_bye(sender: str, seq: int, sim_time: float, sign: Signer | None = None) -> bytes:
    return _pack(_header("bye", sender, seq, sim_time), sign)


# ----------------------------------------------------------------------------------------- decode


def _refuse_ext(code: int, data: bytes) -> Any:
    raise DecodeError("malformed", f"msgpack extension type {code} is not allowed")


def decode(data: bytes | bytearray | memoryview, known: Container[str] = ()) -> Message:
    """Decode and validate one message; raises :class:`DecodeError` and nothing else.

    ``known``: keys (:func:`tree_key`) of trees the receiver has judged already. A bundle whose
    trees are all known is read only as far as the keys need (header, per-tree columns, node
    features and thresholds): its offers come with "tree" and "samples" None."""
    try:
        return _decode(data, known)
    except DecodeError:
        raise
    except Exception as exc:  # anything msgpack or numpy raises on hostile bytes
        raise DecodeError("malformed", f"{type(exc).__name__}: {exc}") from None


def _decode(data: bytes | bytearray | memoryview, known: Container[str]) -> Message:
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
        return Message(kind, sender, seq, sim_time, offers=read_bundle(message, sender, known),
                       at=_position(message))
    if kind == "pose":
        pose = (_number(message, "x"), _number(message, "y"), _number(message, "yaw"))
        return Message(kind, sender, seq, sim_time, pose=pose)
    if kind == "clock" and "b" in message:
        return Message(kind, sender, seq, sim_time, bundle=_number(message, "b"))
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


def _position(message: dict[str, Any]) -> tuple[float, float] | None:
    """A bundle's optional ``at``: two finite numbers, x and y in metres."""
    if "at" not in message:
        return None
    at = message["at"]
    if not isinstance(at, list) or len(at) != 2:
        raise DecodeError("malformed", "'at' must be an array of two finite numbers")
    return _number({"x": at[0]}, "x"), _number({"y": at[1]}, "y")


def tree_key(feature: bytes, threshold: bytes, features: list[str]) -> str:
    """Identity of a tree's structure, from its node features (``<i4``) and thresholds (``<f8``)
    as they travel, and its feature names: the same splits are the same knowledge."""
    digest = hashlib.blake2b(digest_size=16)
    digest.update(feature)
    digest.update(threshold)
    digest.update(repr(features).encode())
    return digest.hexdigest()


def read_bundle(
    message: dict[str, Any], sender: str, known: Container[str] = ()
) -> list[dict[str, Any]]:
    """Validate the tree fields of an unpacked bundle; return its offers ``{"tree", "fitness",
    "origin", "age", "samples", "sender", "key"}``, their arrays views of one writable buffer
    per bundle ("samples": None, or ``{"x": (n, features) float32, "y": (n,) uint8}``). If
    every tree's key is in ``known``, nothing more is read: "tree" and "samples" are None."""
    nodes, widths, n_features, rows = _read_columns(message)
    feature_sets, class_sets = message["feature_sets"], message["class_sets"]
    names = [feature_sets[i] for i in message["feature_set"]]
    keys = _tree_keys(message, nodes, names)
    columns = [message[name] for name in ("fitness", "origin", "age")]
    offers = [{"tree": None, "fitness": float(fitness), "origin": origin, "age": age,
               "samples": None, "sender": sender, "key": key}
              for key, fitness, origin, age in zip(keys, *columns, strict=True)]
    if all(key in known for key in keys):
        return offers
    ints, floats, x, y = _read_arrays(message, nodes, widths, n_features, rows)
    _check_forest(ints, floats, nodes, n_features)
    _check_samples(x, y, widths, rows)
    feature, left, right = ints
    n_nodes = feature.shape[0]
    threshold, counts = floats[:n_nodes], floats[n_nodes:]
    node = cell = row = value = 0
    for offer, n, width, m, r, features, labels in zip(
        offers, nodes, widths, n_features, rows, names, message["class_set"], strict=True
    ):
        end, cells = node + n, cell + n * width
        if r >= 0:
            offer["samples"] = {"x": x[value : value + r * m].reshape(r, m),
                                "y": y[row : row + r]}
            row, value = row + r, value + r * m
        offer["tree"] = {
            "features": list(features),
            "classes": list(class_sets[labels]),
            "feature": feature[node:end],
            "threshold": threshold[node:end],
            "left": left[node:end],
            "right": right[node:end],
            "counts": counts[cell:cells].reshape(n, width),
        }
        node, cell = end, cells
    return offers


def _tree_keys(message: dict[str, Any], nodes: list[int], names: list[list[str]]) -> list[str]:
    """Each tree's :func:`tree_key`, from slices of the bundle's feature and threshold bytes."""
    n_nodes = sum(nodes)
    feature, threshold = (_binary(message, name, n_nodes) for name in ("feature", "threshold"))
    keys, start = [], 0
    for n, features in zip(nodes, names, strict=True):
        end = start + n
        keys.append(tree_key(feature[_INT_BYTES * start : _INT_BYTES * end],
                             threshold[_FLOAT_BYTES * start : _FLOAT_BYTES * end], features))
        start = end
    return keys


def _binary(message: dict[str, Any], name: str, items: int) -> bytes:
    """The binary ``name``, checked to hold exactly ``items`` of its dtype."""
    data, dtype = message.get(name), _ARRAYS[name]
    if type(data) is not bytes:
        raise DecodeError("malformed", f"'{name}' must be a binary")
    if len(data) != items * int(dtype[-1]):
        raise DecodeError("invalid", f"'{name}' must hold exactly {items} {dtype}")
    return data


_NUMBER = {int, float}
_LABEL_TYPES = {int, str, float}


def _column(message: dict[str, Any], name: str, count: int, types: set[type]) -> list[Any]:
    """The per-tree column ``name``: an array of ``count`` items of exactly these ``types``
    (exact types: bool, a subclass of int, is refused)."""
    column = message.get(name)
    if not isinstance(column, list) or not set(map(type, column)) <= types:
        raise DecodeError("malformed", f"'{name}' must be an array of {sorted(map(str, types))}")
    if len(column) != count:
        raise DecodeError("invalid", f"'{name}' has {len(column)} items for {count} trees")
    return column


def _table(
    message: dict[str, Any], name: str, count: int, cap: int, types: set[type]
) -> list[list[Any]]:
    """A table of 1..``count`` arrays, each of at most ``cap`` unique items of these types."""
    table = message.get(name)
    if not isinstance(table, list) or not table or not set(map(type, table)) <= {list}:
        raise DecodeError("malformed", f"'{name}' must be a non-empty array of arrays")
    if len(table) > count:
        raise DecodeError("limit", f"{len(table)} entries of '{name}' for {count} trees")
    for items in table:
        if not set(map(type, items)) <= types:
            raise DecodeError(
                "malformed", f"the items of '{name}' must be {sorted(map(str, types))}"
            )
        if len(items) > cap:
            raise DecodeError("limit", f"{len(items)} items in an entry of '{name}', over {cap}")
        if len(set(items)) != len(items):
            raise DecodeError("invalid", f"the items of each entry of '{name}' must be unique")
    return table


def _read_columns(message: dict[str, Any]) -> tuple[list[int], list[int], list[int], list[int]]:
    """Check a bundle's per-tree columns and tables; return each tree's node count, class count,
    feature count and sample count (-1: no samples)."""
    nodes = message.get("nodes")
    if not isinstance(nodes, list) or not nodes or set(map(type, nodes)) != {int}:
        raise DecodeError("malformed", "a tree bundle needs a non-empty 'nodes' array of integers")
    count = len(nodes)
    if count > MAX_TREES:
        raise DecodeError("limit", f"{count} trees in a bundle, over {MAX_TREES}")
    if min(nodes) < 1 or max(nodes) > MAX_NODES:
        raise DecodeError("limit", f"a tree has 1..{MAX_NODES} nodes")
    fitness = _column(message, "fitness", count, _NUMBER)
    if not all(map(math.isfinite, fitness)):
        raise DecodeError("malformed", "'fitness' must be finite numbers")
    if not all(_column(message, "origin", count, {str})):
        raise DecodeError("malformed", "'origin' must be non-empty strings")
    age = _column(message, "age", count, {int})
    if min(age) < 0 or max(age) > MAX_SEQ:
        raise DecodeError("malformed", f"'age' must be integers in [0, {MAX_SEQ}]")
    names = _table(message, "feature_sets", count, MAX_FEATURES, {str})
    labels = _table(message, "class_sets", count, MAX_CLASSES, _LABEL_TYPES)
    floats = [x for x in itertools.chain.from_iterable(labels) if type(x) is float]
    if not all(map(math.isfinite, floats)):
        raise DecodeError("invalid", "class labels must be finite")
    n_features = _lengths(message, "feature_set", count, names)
    widths = _lengths(message, "class_set", count, labels)
    rows = _column(message, "samples", count, {int})
    if min(rows) < -1:
        raise DecodeError("invalid", "'samples' must be -1 (none) or a sample count")
    if max(rows) > MAX_SAMPLES:
        raise DecodeError("limit", f"a tree has at most {MAX_SAMPLES} samples")
    return nodes, widths, n_features, rows


def _lengths(message: dict[str, Any], name: str, count: int, table: list[list[Any]]) -> list[int]:
    """Check the column ``name`` of indices into ``table``; return the lengths they select."""
    index = _column(message, name, count, {int})
    if min(index) < 0 or max(index) >= len(table):
        raise DecodeError("invalid", f"'{name}' indices must be in [0, {len(table)})")
    sizes = list(map(len, table))
    return [sizes[i] for i in index]


def _read_arrays(
    message: dict[str, Any],
    nodes: list[int],
    widths: list[int],
    n_features: list[int],
    rows: list[int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The node and sample arrays of all trees, checked for length: ``ints`` (3, N) feature,
    left, right, ``floats`` the N thresholds then all counts, the flat sample rows ``x`` and
    their labels ``y``, in one writable buffer."""
    n_nodes = sum(nodes)
    n_cells = sum(map(operator.mul, nodes, widths))
    n_rows = sum(r for r in rows if r > 0)
    n_values = sum(r * m for r, m in zip(rows, n_features, strict=True) if r > 0)
    parts = [  # widest items first, so that each array starts aligned
        _binary(message, name, items)
        for name, items in (
            ("threshold", n_nodes),
            ("counts", n_cells),
            ("feature", n_nodes),
            ("left", n_nodes),
            ("right", n_nodes),
            ("sample_x", n_values),
            ("sample_y", n_rows),
        )
    ]
    buffer = bytearray().join(parts)  # writable, so frombuffer needs no further copy
    n_floats = n_nodes + n_cells
    floats = np.frombuffer(buffer, _FLOAT, n_floats)
    offset = 8 * n_floats
    ints = np.frombuffer(buffer, _INT, 3 * n_nodes, offset=offset).reshape(3, n_nodes)
    offset += 12 * n_nodes
    x = np.frombuffer(buffer, SAMPLE_ARRAYS["sample_x"], n_values, offset=offset)
    y = np.frombuffer(buffer, SAMPLE_ARRAYS["sample_y"], n_rows, offset=offset + 4 * n_values)
    return ints, floats, x, y


#: the number of true values: a fast C call, where ndarray.any/all go through Python wrappers
_count = np.count_nonzero
_min = np.minimum.reduce
_max = np.maximum.reduce
_isfinite = np.isfinite


def _check_samples(x: np.ndarray, y: np.ndarray, widths: list[int], rows: list[int]) -> None:
    """Sample values finite; each label an index into its tree's classes."""
    if _count(_isfinite(x)) != x.shape[0]:
        raise DecodeError("invalid", "sample values must be finite")
    if not y.shape[0]:
        return
    if min(widths) == max(widths):
        out_of_range = _max(y) >= widths[0]
    else:
        out_of_range = _count(y >= np.repeat(widths, [max(r, 0) for r in rows]))
    if out_of_range:
        raise DecodeError("invalid", "a sample label must index its tree's classes")


def _check_forest(
    ints: np.ndarray, floats: np.ndarray, sizes: list[int], n_features: list[int]
) -> None:
    """Every tree is a real binary tree rooted at its node 0: children after parents and inside
    the tree, one parent each, depth <= MAX_DEPTH, features in range, finite numbers.

    ``ints``: (3, N) feature, left, right of all trees' N nodes, concatenated (child indices
    local to each tree); ``floats``: the N thresholds, then all counts; ``sizes`` and
    ``n_features``: each tree's node count and feature count. Written for a small, fixed number
    of whole-array numpy calls per bundle (their fixed cost dominates): no per-tree loop, no
    gathering of the internal nodes. Each step says which rule of docs/wire.md it is.
    """
    n_nodes, n_trees = ints.shape[1], len(sizes)
    _check_numbers(floats, n_nodes)
    feature, children = ints[0], ints[1:]
    # small per-tree arrays, made once (numpy calls on lists are slow)
    size = np.array(sizes) if n_trees > 1 else None
    _check_features(feature, n_features, size)
    internal = feature >= 0  # the others are leaves (feature == -1)
    n_internal = int(_count(internal))
    if 2 * n_internal != n_nodes - n_trees:
        raise DecodeError("invalid", "a tree of n nodes needs (n - 1) / 2 internal nodes")
    start, local, shift, nulls = _layout(sizes, size, n_nodes)
    _check_children(children, local, internal, n_nodes - n_internal, size)
    # (4) all 2m child links distinct. With (1) and (3), tree t's links are distinct local
    # indices in 1..n_t - 1, so 2 m_t <= n_t - 1; 2m == N - trees (checked above) makes every
    # one an equality: every non-root node has exactly one parent, every tree is one tree.
    keys = children + shift
    links = np.bincount(keys.ravel(), minlength=n_nodes + n_trees)
    links[nulls] = 0
    if _max(links) > 1:
        raise DecodeError("invalid", "every non-root node must have exactly one parent")
    if max(sizes) > 2 * MAX_DEPTH + 1:  # a tree of depth d has at least 2d + 1 nodes
        _check_depth(_parents(keys, size, n_nodes, n_trees)[local + shift], start)  # by node


def _check_numbers(floats: np.ndarray, n_nodes: int) -> None:
    """Thresholds finite; counts finite and >= 0."""
    if _count(_isfinite(floats)) != floats.shape[0]:
        if _count(_isfinite(floats[:n_nodes])) != n_nodes:
            raise DecodeError("invalid", "thresholds must be finite")
        raise DecodeError("invalid", "counts must be finite and >= 0")
    if floats.shape[0] > n_nodes and _min(floats[n_nodes:]) < 0.0:
        raise DecodeError("invalid", "counts must be finite and >= 0")


def _check_features(feature: np.ndarray, n_features: list[int], size: np.ndarray | None) -> None:
    """Each node's feature -1 (a leaf) or an index into its tree's features."""
    if _min(feature) < -1:
        raise DecodeError("invalid", "feature index out of range")
    if min(n_features) == max(n_features):
        out_of_range = _max(feature) >= n_features[0]
    else:
        out_of_range = _count(feature >= np.array(n_features).repeat(size))
    if out_of_range:
        raise DecodeError("invalid", "feature index out of range")


def _layout(sizes: list[int], size: np.ndarray | None, n_nodes: int) -> tuple[Any, Any, Any, Any]:
    """Per node its tree's root and its index in its tree, then the link keys' shift per node
    and each tree's null key. Link keys: node c of tree t -> start_t + t + 1 + c, so a leaf's -1
    goes to start_t + t, the tree's "null" key, and key - (t + 1) is the node's global index."""
    node = np.arange(n_nodes)  # global index of each node
    if size is None:
        return 0, node, 1, 0
    starts = list(itertools.accumulate(sizes, initial=0))[:-1]
    first_keys = np.array([s + t + 1 for t, s in enumerate(starts)])
    start = np.array(starts).repeat(size)  # each node's tree's root
    return start, node - start, first_keys.repeat(size), first_keys - 1


def _check_children(
    children: np.ndarray, local: np.ndarray, internal: np.ndarray, n_leaves: int,
    size: np.ndarray | None,
) -> None:  # fmt: skip
    """Rules (1) to (3): children after their parent, -1 exactly at leaves, inside their tree."""
    # (1) both children after their parent (c > i >= 0) at exactly the internal nodes; at a leaf
    # both are <= its index, and (2) leaves them no value but -1: there must be 2 * leaves -1s
    # (none at internal nodes, by (1))
    if _count((children > local) != internal):
        raise DecodeError("invalid", "every child index must be after its parent's and < n")
    if _count(children == -1) != 2 * n_leaves:
        raise DecodeError("invalid", "a leaf has feature == left == right == -1, others have none")
    # (3) children inside their tree
    if size is None:
        beyond = _max(children, axis=None) >= local.shape[0]
    else:
        beyond = _count(children >= size.repeat(size))
    if beyond:
        raise DecodeError("invalid", "every child index must be after its parent's and < n")


def _parents(keys: np.ndarray, size: np.ndarray | None, n_nodes: int, n_trees: int) -> np.ndarray:
    """By link key, each node's parent, by default itself (so a root is its own parent)."""
    parent = np.arange(n_nodes + n_trees)
    if size is not None:
        parent -= np.arange(1, n_trees + 1).repeat(size + 1)
    else:
        parent -= 1
    node = np.arange(n_nodes)
    parent[keys[0]] = node  # the leaves' writes land on the null keys, never read
    parent[keys[1]] = node  # (two 1-d writes: faster than one broadcast write)
    return parent


def _check_depth(parent: np.ndarray, root: np.ndarray | int) -> None:
    """Depth <= MAX_DEPTH iff every node's MAX_DEPTH-th ancestor is its root (pointer doubling)."""
    ancestor = parent
    for _ in range(MAX_DEPTH.bit_length() - 1):
        ancestor = ancestor[ancestor]
    if _count(ancestor != root):
        raise DecodeError("limit", f"tree deeper than {MAX_DEPTH}")
