"""The wire codec: round trips, and every cap and validation rule of docs/wire.md."""

from __future__ import annotations

import copy

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.exchange import codec
from swarm.exchange.codec import DecodeError, decode
from swarm.exchange.testing import random_offers, random_tree

RNG = np.random.default_rng(42)


def offer(tree=None, **extra):
    return {"tree": tree or random_tree(RNG, 21), "fitness": 0.5, "origin": "r0", "age": 3, **extra}


def raw_bundle(*trees, **header):
    """An unvalidated bundle message (a dict) to tamper with, then pack()."""
    message = {"v": 1, "k": "trees", "from": "r0", "seq": 1, "t": 0.0, **header}
    message["trees"] = [codec.tree_record(offer(t)) for t in (trees or [random_tree(RNG, 21)])]
    return message


def pack(message) -> bytes:
    return msgpack.packb(message, use_bin_type=True)


def reason_of(data: bytes) -> str:
    with pytest.raises(DecodeError) as info:
        decode(data)
    return info.value.reason


def chain(depth: int) -> dict:
    """A tree whose deepest leaf is ``depth`` edges below the root (2 * depth + 1 nodes)."""
    n = 2 * depth + 1
    left = np.full(n, -1, np.int32)
    right = np.full(n, -1, np.int32)
    internal = np.arange(0, n - 1, 2)
    left[internal] = internal + 1
    right[internal] = internal + 2
    feature = np.where(left == -1, -1, 0).astype(np.int32)
    return {
        "features": ["a"],
        "classes": [0, 1],
        "feature": feature,
        "threshold": np.zeros(n),
        "left": left,
        "right": right,
        "counts": np.ones((n, 2)),
    }


# ------------------------------------------------------------------------------------ round trips


def test_tree_bundle_round_trip_keeps_arrays_types_and_metadata():
    offers = random_offers(RNG, n_trees=5, n_nodes=51, origin="r9")
    message = decode(codec.encode_trees("r1", 12, 3.25, offers))
    assert (message.kind, message.sender, message.seq, message.sim_time) == (
        "trees",
        "r1",
        12,
        3.25,
    )
    assert len(message.offers) == 5
    for sent, got in zip(offers, message.offers, strict=True):
        assert got["sender"] == "r1" and got["origin"] == "r9"
        assert got["fitness"] == sent["fitness"] and got["age"] == sent["age"]
        for name in ("features", "classes"):
            assert got["tree"][name] == sent["tree"][name]
        for name, dtype in [("feature", np.int32), ("left", np.int32), ("right", np.int32),
                            ("threshold", np.float64), ("counts", np.float64)]:  # fmt: skip
            array = got["tree"][name]
            assert array.dtype == dtype and array.flags.writeable
            np.testing.assert_array_equal(array, sent["tree"][name])


@pytest.mark.parametrize("classes", [["rock", "sand"], [0.1, 0.5], [-3, "mixed"], []])
def test_labels_of_any_plain_type_and_a_classless_leaf(classes):
    tree = {
        "features": [],
        "classes": classes,
        "feature": np.array([-1], np.int32),
        "threshold": np.array([0.0]),
        "left": np.array([-1], np.int32),
        "right": np.array([-1], np.int32),
        "counts": np.ones((1, len(classes))),
    }
    got = decode(codec.encode_trees("r1", 0, 0.0, [offer(tree)])).offers[0]["tree"]
    assert got["classes"] == classes and got["counts"].shape == (1, len(classes))


def test_numpy_labels_and_non_native_arrays_are_accepted_by_the_encoder():
    tree = random_tree(RNG, 5)
    tree["classes"] = [np.int64(c) for c in tree["classes"]]
    tree["left"] = tree["left"].astype(">i8")
    tree["counts"] = tree["counts"].ravel()  # flat counts are reshaped to (n, classes)
    got = decode(codec.encode_trees("r1", 0, 0.0, [offer(tree)])).offers[0]["tree"]
    np.testing.assert_array_equal(got["left"], tree["left"])


def test_deepest_allowed_tree_passes():
    decode(codec.encode_trees("r1", 0, 0.0, [offer(chain(codec.MAX_DEPTH))]))


def test_pose_clock_and_goodbye_round_trip():
    pose = decode(codec.encode_pose("r2", 5, 1.5, 1.0, -2.0, 0.25))
    assert (pose.kind, pose.sender, pose.seq, pose.pose) == ("pose", "r2", 5, (1.0, -2.0, 0.25))
    clock = decode(codec.encode_clock("r2", 6, 99.0))
    assert (clock.kind, clock.sim_time, clock.offers, clock.pose) == ("clock", 99.0, [], None)
    assert decode(codec.encode_bye("r2", 7, 100.0)).kind == "bye"


def test_unknown_fields_are_ignored_for_forward_compatibility():
    message = raw_bundle()
    message["extra"] = [1, 2]
    message["trees"][0]["note"] = "x"
    assert decode(pack(message)).kind == "trees"


def test_encoder_refuses_what_the_decoder_would():
    bad = random_tree(RNG, 5)
    bad["threshold"][0] = np.nan
    with pytest.raises(ValueError, match="threshold"):
        codec.encode_trees("r1", 0, 0.0, [offer(bad)])
    with pytest.raises(ValueError, match="1..64"):
        codec.encode_trees("r1", 0, 0.0, [])
    with pytest.raises(ValueError, match="over the"):
        codec.encode_trees("r1", 0, 0.0, random_offers(RNG, n_trees=64, n_nodes=4095))


# ------------------------------------------------------------------------------------------- caps


def test_message_over_size_cap_is_too_large_before_parsing():
    assert reason_of(b"\x00" * (codec.MAX_MESSAGE_BYTES + 1)) == "too_large"


def test_too_many_trees():
    tree = random_tree(RNG, 1)
    assert reason_of(pack(raw_bundle(*[tree] * (codec.MAX_TREES + 1)))) == "limit"


def test_too_many_nodes():
    big = random_tree(RNG, codec.MAX_NODES + 1)
    assert reason_of(pack(raw_bundle(big))) == "limit"


def test_too_deep():
    assert reason_of(pack(raw_bundle(chain(codec.MAX_DEPTH + 1)))) == "limit"


def test_string_too_long():
    message = raw_bundle()
    message["trees"][0]["origin"] = "o" * (codec.MAX_STR + 1)
    assert reason_of(pack(message)) == "limit"


def test_too_many_features_and_classes():
    message = raw_bundle()
    message["trees"][0]["features"] = [f"f{i}" for i in range(codec.MAX_FEATURES + 1)]
    assert reason_of(pack(message)) == "limit"
    message = raw_bundle()
    message["trees"][0]["classes"] = list(range(codec.MAX_CLASSES + 1))
    assert reason_of(pack(message)) == "limit"


def test_oversized_array_header_allocates_nothing():
    # an array header claiming 2**32 - 1 items, in a 6-byte message
    assert reason_of(b"\xdd\xff\xff\xff\xff\x00") == "limit"
    assert reason_of(b"\xc6\xff\xff\xff\xff\x00") in {"limit", "malformed"}  # bin 4 GiB


# ------------------------------------------------------------------------------------- validation


def tampered(mutate) -> str:
    message = raw_bundle(random_tree(RNG, 21))
    mutate(message, message["trees"][0])
    return reason_of(pack(message))


def set_array(record, name, array):
    dtype = codec.TREE_ARRAYS[name][0]
    record[name]["data"] = np.asarray(array, dtype=dtype).tobytes()


def get_array(record, name):
    dtype = codec.TREE_ARRAYS[name][0]
    return np.frombuffer(record[name]["data"], dtype=dtype).copy()


def with_array(name, change):
    def mutate(_, record):
        array = get_array(record, name)
        change(array)
        set_array(record, name, array)

    return mutate


def first_internal(record) -> int:
    return int(np.flatnonzero(get_array(record, "left") != -1)[0])


CASES = {
    "version": (lambda m, r: m.update(v=2), "version"),
    "version_bool": (lambda m, r: m.update(v=True), "version"),
    "no_version": (lambda m, r: m.pop("v"), "version"),
    "kind": (lambda m, r: m.update(k="weather"), "kind"),
    "no_sender": (lambda m, r: m.pop("from"), "malformed"),
    "negative_seq": (lambda m, r: m.update(seq=-1), "malformed"),
    "nan_time": (lambda m, r: m.update(t=float("nan")), "malformed"),
    "no_trees": (lambda m, r: m.update(trees=[]), "malformed"),
    "tree_not_map": (lambda m, r: m["trees"].append(3), "malformed"),
    "inf_fitness": (lambda m, r: r.update(fitness=float("inf")), "malformed"),
    "negative_age": (lambda m, r: r.update(age=-1), "malformed"),
    "feature_names_not_str": (lambda m, r: r.update(features=[1, 2]), "malformed"),
    "duplicate_features": (lambda m, r: r.update(features=["a"] * len(r["features"])), "invalid"),
    "duplicate_classes": (lambda m, r: r.update(classes=[1, 1, 2, 3]), "invalid"),
    "bool_class": (lambda m, r: r.update(classes=[True, 2, 3, 4]), "malformed"),
    "nan_class": (lambda m, r: r.update(classes=[float("nan"), 2, 3, 4]), "invalid"),
    "wrong_dtype": (lambda m, r: r["left"].update(dtype="<i8"), "malformed"),
    "big_endian": (lambda m, r: r["threshold"].update(dtype=">f8"), "malformed"),
    "array_not_map": (lambda m, r: r.update(right=b"1234"), "malformed"),
    "short_data": (lambda m, r: r["threshold"].update(data=r["threshold"]["data"][:-8]), "invalid"),
    "shape_mismatch": (lambda m, r: r["right"].update(shape=[20]), "invalid"),
    "counts_width": (lambda m, r: r["counts"].update(shape=[21, 3]), "invalid"),
    "nan_threshold": (with_array("threshold", lambda a: a.__setitem__(3, np.nan)), "invalid"),
    "inf_threshold": (with_array("threshold", lambda a: a.__setitem__(0, np.inf)), "invalid"),
    "negative_count": (with_array("counts", lambda a: a.__setitem__(5, -1.0)), "invalid"),
    "nan_count": (with_array("counts", lambda a: a.__setitem__(5, np.nan)), "invalid"),
    "feature_out_of_range": (with_array("feature", lambda a: a.__setitem__(0, 8)), "invalid"),
    "feature_below_minus_one": (with_array("feature", lambda a: a.__setitem__(0, -2)), "invalid"),
    "leaf_with_feature": (with_array("feature", lambda a: a.__setitem__(-1, 0)), "invalid"),
    "child_out_of_range": (with_array("left", lambda a: a.__setitem__(0, 21)), "invalid"),
    "child_negative": (with_array("left", lambda a: a.__setitem__(0, -5)), "invalid"),
    "child_before_parent": (
        lambda m, r: with_array("right", lambda a: a.__setitem__(a[0], 0))(m, r),
        "invalid",
    ),
    "cycle_to_self": (with_array("left", lambda a: a.__setitem__(0, 0)), "invalid"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_rule_is_enforced_with_its_reason(case):
    mutate, reason = CASES[case]
    assert tampered(mutate) == reason


def test_two_parents_for_one_node():
    def mutate(_, record):
        left, right = get_array(record, "left"), get_array(record, "right")
        right[0] = left[0]  # node 0 points twice at the same child; one node loses its parent
        set_array(record, "right", right)

    assert tampered(mutate) == "invalid"


def test_shared_child_between_two_internal_nodes():
    def mutate(_, record):
        left = get_array(record, "left")
        internal = np.flatnonzero(left != -1)
        a, b = internal[-2], internal[-1]
        if left[a] > b:  # keep children after parents so only the sharing rule is broken
            left[b] = left[a]
        else:
            left[a] = left[b]
        set_array(record, "left", left)

    assert tampered(mutate) == "invalid"


@pytest.mark.parametrize(
    "data",
    [b"", b"\xc1", b"\x93\x01\x02\x03", b"\xc7\x01\x05x", b"\x81\x01\x02", pack([1, 2]), b"\xa1"],
)
def test_garbage_is_refused(data):
    assert reason_of(data) in {"malformed", "version", "limit"}  # limit: ext types have max len 0


def test_non_bytes_input_is_refused_with_the_named_error():
    with pytest.raises(DecodeError):
        decode("not bytes")  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------- fuzz

VALID = [
    codec.encode_trees("r1", 1, 1.0, random_offers(RNG, n_trees=3, n_nodes=15)),
    codec.encode_pose("r1", 2, 1.0, 0.0, 1.0, 2.0),
    codec.encode_clock("r1", 3, 4.0),
]


def decode_or_named_error(data: bytes) -> None:
    try:
        decode(data)
    except DecodeError as exc:
        assert exc.reason in DecodeError.REASONS


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=2048))
def test_fuzz_random_bytes(data):
    decode_or_named_error(data)


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.sampled_from(VALID),
    st.lists(st.tuples(st.integers(0, 1 << 20), st.integers(0, 255)), min_size=1, max_size=8),
    st.integers(0, 3),
)
def test_fuzz_mutated_messages(data, edits, mode):
    buffer = bytearray(data)
    for position, value in edits:
        index = position % len(buffer)
        if mode == 0:
            buffer[index] = value
        elif mode == 1:
            buffer.insert(index, value)
        elif mode == 2:
            del buffer[index]
        else:
            buffer = buffer[:index]
        if not buffer:
            break
    decode_or_named_error(bytes(buffer))


@settings(max_examples=200, deadline=None)
@given(st.data())
def test_fuzz_structured_tampering(data):
    """Random edits to decoded fields (not bytes) still only ever give the named error."""
    message = copy.deepcopy(msgpack.unpackb(VALID[0]))
    record = message["trees"][data.draw(st.integers(0, 2))]
    name = data.draw(st.sampled_from(sorted(codec.TREE_ARRAYS)))
    array = get_array(record, name)
    index = data.draw(st.integers(0, array.size - 1))
    array[index] = data.draw(st.integers(-3, 40) if array.dtype.kind == "i" else st.floats())
    set_array(record, name, array)
    decode_or_named_error(pack(message))


def reference_tree_ok(tree) -> bool:
    """docs/wire.md's tree rules, node by node in plain Python (the vectorized checks' oracle)."""
    feature, left, right = (list(map(int, tree[k])) for k in ("feature", "left", "right"))
    n, parents = len(feature), [0] * len(feature)
    for i in range(n):
        if feature[i] == -1:
            if left[i] != -1 or right[i] != -1:
                return False
            continue
        if not 0 <= feature[i] < len(tree["features"]):
            return False
        for c in (left[i], right[i]):
            if not i < c < n:
                return False
            parents[c] += 1
    if parents[0] != 0 or any(p != 1 for p in parents[1:]):
        return False
    depth = [0] * n
    for i in range(n):
        if feature[i] != -1:
            depth[left[i]] = depth[right[i]] = depth[i] + 1
    return max(depth) <= codec.MAX_DEPTH


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_vectorized_checks_agree_with_the_reference(data):
    """Multi-tree bundles with random edits to the structure arrays: decode accepts exactly the
    bundles whose every tree the plain-Python reference accepts."""
    sizes = data.draw(st.lists(st.sampled_from([1, 3, 7, 21, 131]), min_size=1, max_size=4))
    trees = [random_tree(RNG, n) for n in sizes]
    if data.draw(st.booleans()):
        trees.append(chain(codec.MAX_DEPTH + data.draw(st.integers(0, 1))))
    for _ in range(data.draw(st.integers(0, 2))):
        tree = trees[data.draw(st.integers(0, len(trees) - 1))]
        name = data.draw(st.sampled_from(["feature", "left", "right"]))
        array = np.array(tree[name], np.int32)
        array[data.draw(st.integers(0, array.size - 1))] = data.draw(st.integers(-2, 140))
        tree[name] = array
    expected = all(map(reference_tree_ok, trees))
    message = raw_bundle(*trees)
    if expected:
        assert len(decode(pack(message)).offers) == len(trees)
    else:
        assert reason_of(pack(message)) in {"invalid", "limit"}
