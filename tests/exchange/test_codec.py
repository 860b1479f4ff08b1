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
from swarm.exchange.testing import random_offers, random_samples, random_tree

RNG = np.random.default_rng(42)
ARRAYS = {**codec.TREE_ARRAYS, **codec.SAMPLE_ARRAYS}


def offer(tree=None, **extra):
    return {"tree": tree or random_tree(RNG, 21), "fitness": 0.5, "origin": "r0", "age": 3, **extra}


def raw_bundle(*trees, **header):
    """An unvalidated bundle message (a dict) to tamper with, then pack(); 6 samples per tree."""
    message = {"v": codec.WIRE_VERSION, "k": "trees", "from": "r0", "seq": 1, "t": 0.0, **header}
    trees = trees or [random_tree(RNG, 21)]
    offers = [offer(t, samples=random_samples(RNG, t, 6)) for t in trees]
    message.update(codec.bundle_fields(offers)[0])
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
    offers = random_offers(RNG, n_trees=5, n_nodes=51, origin="r9", n_samples=7)
    offers[1]["samples"] = None
    offers[2]["samples"] = random_samples(RNG, offers[2]["tree"], 0)
    del offers[3]["samples"]  # the same as None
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
        if sent.get("samples") is None:
            assert got["samples"] is None
            continue
        for name, dtype in [("x", np.float32), ("y", np.uint8)]:
            array = got["samples"][name]
            assert array.dtype == dtype and array.flags.writeable
            np.testing.assert_array_equal(array, sent["samples"][name])
    assert got["samples"]["x"].shape == (7, 8) and offers[2]["samples"]["x"].shape == (0, 8)


def test_a_trees_key_names_its_splits_and_nothing_else():
    a = random_tree(RNG, 21)
    recounted = {**a, "counts": a["counts"] * 2 + 1}  # other leaf counts, the same splits
    moved = {**a, "threshold": a["threshold"] + 0.5}
    renamed = {**a, "features": [name + "'" for name in a["features"]]}
    offers = [offer(a, samples=random_samples(RNG, a, 6)), offer(recounted), offer(moved),
              offer(renamed)]
    keys = [o["key"] for o in decode(codec.encode_trees("r1", 0, 0.0, offers)).offers]
    assert keys[0] == keys[1] and len({keys[0], keys[2], keys[3]}) == 3
    again = decode(codec.encode_trees("r2", 9, 4.0, [offer(moved), {**offer(a), "age": 7}]))
    assert [o["key"] for o in again.offers] == [keys[2], keys[0]]  # wherever it travels


def test_a_bundle_of_known_trees_is_read_only_as_far_as_their_keys():
    message = raw_bundle(random_tree(RNG, 21), random_tree(RNG, 9))
    keys = [o["key"] for o in decode(pack(message)).offers]
    set_array(message, "left", np.zeros(30))  # no longer trees
    assert reason_of(pack(message)) == "invalid"
    got = decode(pack(message), known=set(keys))
    assert got.kind == "trees" and [o["key"] for o in got.offers] == keys
    assert all(o["tree"] is None and o["samples"] is None for o in got.offers)
    assert [(o["fitness"], o["origin"], o["age"], o["sender"]) for o in got.offers] == [
        (0.5, "r0", 3, "r0")] * 2
    with pytest.raises(DecodeError, match="child"):  # one tree not known: all are checked
        decode(pack(message), known={keys[0]})
    message["threshold"] = message["threshold"][:-8]  # what the keys are read from is checked
    with pytest.raises(DecodeError, match="threshold"):
        decode(pack(message), known=set(keys))


def test_samples_of_trees_with_different_features_and_classes():
    a, b = random_tree(RNG, 7, n_features=3, n_classes=2), random_tree(RNG, 9, n_classes=5)
    offers = [
        offer(a, samples=random_samples(RNG, a, 4)),
        offer(b, samples=random_samples(RNG, b, 9)),
    ]
    got = decode(codec.encode_trees("r1", 0, 0.0, offers)).offers
    for sent, back in zip(offers, got, strict=True):
        np.testing.assert_array_equal(back["samples"]["x"], sent["samples"]["x"])
        np.testing.assert_array_equal(back["samples"]["y"], sent["samples"]["y"])
    message = raw_bundle(a, b)
    labels = get_array(message, "sample_y")
    labels[1] = 4  # a class of tree b, not of tree a
    set_array(message, "sample_y", labels)
    assert reason_of(pack(message)) == "invalid"


@pytest.mark.parametrize(
    "samples, match",
    [
        ({"x": np.zeros((3, 7)), "y": np.zeros(3, int)}, "shape"),
        ({"x": np.zeros((3, 8)), "y": np.zeros(2, int)}, "shape"),
        ({"x": np.zeros((3, 8)), "y": np.array([0, 4, 1])}, "indices"),
        ({"x": np.zeros((3, 8)), "y": np.array([0, -1, 1])}, "indices"),
        ({"x": np.zeros((3, 8)), "y": np.array([0.0, 1.0, 1.0])}, "indices"),
        ({"x": np.full((3, 8), np.nan), "y": np.zeros(3, int)}, "finite"),
        ({"x": np.zeros((1025, 8)), "y": np.zeros(1025, int)}, "1024"),
    ],
)
def test_encoder_refuses_bad_samples(samples, match):
    with pytest.raises(ValueError, match=match):
        codec.encode_trees("r1", 0, 0.0, [offer(random_tree(RNG, 5), samples=samples)])


def test_most_samples_allowed_pass():
    tree = random_tree(RNG, 5, n_features=5)
    samples = random_samples(RNG, tree, codec.MAX_SAMPLES)
    got = decode(codec.encode_trees("r1", 0, 0.0, [offer(tree, samples=samples)])).offers[0]
    assert got["samples"]["x"].shape == (codec.MAX_SAMPLES, 5)


def test_trees_with_different_names_and_labels_share_tables_but_not_lists():
    a, b = random_tree(RNG, 7, n_features=3, n_classes=2), random_tree(RNG, 9, n_classes=3)
    b["classes"] = ["x", "y", "z"]
    c = random_tree(RNG, 5, n_features=3, n_classes=2)
    data = codec.encode_trees("r1", 0, 0.0, [offer(a), offer(b), offer(c)])
    message = msgpack.unpackb(data)
    assert message["feature_set"] == [0, 1, 0] and message["class_set"] == [0, 1, 0]
    assert len(message["feature_sets"]) == len(message["class_sets"]) == 2
    got = [o["tree"] for o in decode(data).offers]
    for sent, tree in zip((a, b, c), got, strict=True):
        assert tree["classes"] == sent["classes"] and tree["features"] == sent["features"]
        np.testing.assert_array_equal(tree["counts"], sent["counts"])
    assert got[0]["features"] is not got[2]["features"]  # one list per tree, as callers expect


def test_labels_equal_in_value_but_not_in_type_stay_apart():
    a, b = random_tree(RNG, 3, n_classes=2), random_tree(RNG, 3, n_classes=2)
    a["classes"], b["classes"] = [0, 1], [0.0, 1.0]
    got = decode(codec.encode_trees("r1", 0, 0.0, [offer(a), offer(b)])).offers
    assert [type(o["tree"]["classes"][0]) for o in got] == [int, float]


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


def test_oversized_sample_column_is_refused_before_reading_the_binaries():
    tree = random_tree(RNG, 3, n_features=1)
    message = raw_bundle(tree)
    message["samples"] = [codec.MAX_SAMPLES + 1]
    message["sample_x"] = b"\0" * 4 * (codec.MAX_SAMPLES + 1)
    message["sample_y"] = b"\0" * (codec.MAX_SAMPLES + 1)
    assert reason_of(pack(message)) == "limit"


def test_pose_clock_and_goodbye_round_trip():
    pose = decode(codec.encode_pose("r2", 5, 1.5, 1.0, -2.0, 0.25))
    assert (pose.kind, pose.sender, pose.seq, pose.pose) == ("pose", "r2", 5, (1.0, -2.0, 0.25))
    clock = decode(codec.encode_clock("r2", 6, 99.0))
    assert (clock.kind, clock.sim_time, clock.offers, clock.pose) == ("clock", 99.0, [], None)
    assert decode(codec.encode_bye("r2", 7, 100.0)).kind == "bye"


def test_a_bundle_says_where_it_was_sent_from_or_not():
    offers = [{"tree": random_tree(RNG, 5), "fitness": 0.5, "origin": "r1", "age": 1}]
    assert decode(codec.encode_trees("r1", 1, 2.0, offers)).at is None
    assert decode(codec.encode_trees("r1", 1, 2.0, offers, at=(1.5, -3))).at == (1.5, -3.0)
    for bad in ([1.0], [1.0, float("nan")], [1.0, "x"], "here", [True, 1.0]):
        message = raw_bundle()
        message["at"] = bad
        assert reason_of(pack(message)) == "malformed", bad


def test_unknown_fields_are_ignored_for_forward_compatibility():
    message = raw_bundle()
    message["extra"] = [1, 2]
    assert decode(pack(message)).kind == "trees"


def test_versions_1_to_3_are_refused():
    v1 = bytes.fromhex("86a17601a16ba5747265657391")  # a version-1 bundle's first bytes
    for version in (1, 2, 3):
        header = {"v": version, "k": "trees", "from": "r0", "seq": 1, "t": 0.0}
        assert reason_of(pack(header)) == "version"
    v3 = raw_bundle(v=3)  # a whole unsigned bundle, samples and all
    assert reason_of(pack(v3)) == "version"
    assert reason_of(v1) in {"version", "malformed"}


def test_a_signed_message_ends_in_its_signature_of_all_the_bytes_before():
    signed = []

    def sign(body: bytes) -> bytes:
        signed.append(body)
        return bytes(range(64))

    offers = random_offers(RNG, n_trees=2, n_nodes=7, n_samples=3)
    for data in (codec.encode_trees("r1", 1, 2.0, offers, sign), codec.encode_clock("r1", 2, 3.0,
                 sign), codec.encode_pose("r1", 3, 1.0, 0, 0, 0, sign),
                 codec.encode_bye("r1", 4, 5.0, sign)):  # fmt: skip
        body, signature = codec.signed_part(data)
        assert body == signed.pop(0) and signature == bytes(range(64)) and data == body + signature
        assert msgpack.unpackb(data)["sig"] == signature  # its last entry, a 64-byte bin
        assert decode(data).sender == "r1"
    unsigned = codec.encode_clock("r1", 2, 3.0)
    assert codec.signed_part(unsigned) is None and "sig" not in msgpack.unpackb(unsigned)
    assert codec.signed_part(codec.encode_clock("r1", 2, 3.0, sign)[:-1]) is None
    with pytest.raises(ValueError, match="64 bytes"):
        codec.encode_clock("r1", 2, 3.0, lambda body: b"short")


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
    message["origin"] = ["o" * (codec.MAX_STR + 1)]
    assert reason_of(pack(message)) == "limit"


def test_too_many_features_and_classes():
    message = raw_bundle()
    message["feature_sets"] = [[f"f{i}" for i in range(codec.MAX_FEATURES + 1)]]
    assert reason_of(pack(message)) == "limit"
    message = raw_bundle()
    message["class_sets"] = [list(range(codec.MAX_CLASSES + 1))]
    assert reason_of(pack(message)) == "limit"


def test_more_table_entries_than_trees():
    message = raw_bundle()
    message["feature_sets"] = message["feature_sets"] * 2
    assert reason_of(pack(message)) == "limit"


def test_oversized_array_header_allocates_nothing():
    # an array header claiming 2**32 - 1 items, in a 6-byte message
    assert reason_of(b"\xdd\xff\xff\xff\xff\x00") == "limit"
    assert reason_of(b"\xc6\xff\xff\xff\xff\x00") in {"limit", "malformed"}  # bin 4 GiB


# ------------------------------------------------------------------------------------- validation


def tampered(mutate) -> str:
    message = raw_bundle(random_tree(RNG, 21))
    mutate(message)
    return reason_of(pack(message))


def set_array(message, name, array):
    message[name] = np.asarray(array, dtype=ARRAYS[name]).tobytes()


def get_array(message, name):
    return np.frombuffer(message[name], dtype=ARRAYS[name]).copy()


def with_array(name, change):
    def mutate(message):
        array = get_array(message, name)
        change(array)
        set_array(message, name, array)

    return mutate


def put(**fields):
    return lambda m: m.update(fields)


CASES = {
    "version_1": (put(v=1), "version"),
    "version_2": (put(v=2), "version"),
    "version_3": (put(v=3), "version"),
    "version_5": (put(v=5), "version"),
    "version_bool": (put(v=True), "version"),
    "no_version": (lambda m: m.pop("v"), "version"),
    "kind": (put(k="weather"), "kind"),
    "no_sender": (lambda m: m.pop("from"), "malformed"),
    "negative_seq": (put(seq=-1), "malformed"),
    "nan_time": (put(t=float("nan")), "malformed"),
    "no_trees": (put(nodes=[]), "malformed"),
    "no_nodes": (lambda m: m.pop("nodes"), "malformed"),
    "nodes_not_ints": (put(nodes=["21"]), "malformed"),
    "nodes_bool": (put(nodes=[True]), "malformed"),
    "zero_nodes": (put(nodes=[0]), "limit"),
    "nodes_mismatch": (put(nodes=[19]), "invalid"),
    "two_trees_claimed": (put(nodes=[11, 10]), "invalid"),
    "inf_fitness": (put(fitness=[float("inf")]), "malformed"),
    "fitness_not_array": (put(fitness=0.5), "malformed"),
    "fitness_missing_item": (put(fitness=[]), "invalid"),
    "fitness_extra_item": (put(fitness=[0.5, 0.5]), "invalid"),
    "empty_origin": (put(origin=[""]), "malformed"),
    "origin_not_str": (put(origin=[7]), "malformed"),
    "negative_age": (put(age=[-1]), "malformed"),
    "age_too_big": (put(age=[1 << 63]), "malformed"),
    "age_float": (put(age=[1.0]), "malformed"),
    "feature_names_not_str": (put(feature_sets=[[1, 2]]), "malformed"),
    "feature_sets_not_nested": (put(feature_sets=["a", "b"]), "malformed"),
    "no_feature_sets": (put(feature_sets=[]), "malformed"),
    "duplicate_features": (put(feature_sets=[["a"] * 8]), "invalid"),
    "feature_set_out_of_range": (put(feature_set=[1]), "invalid"),
    "feature_set_negative": (put(feature_set=[-1]), "invalid"),
    "class_set_out_of_range": (put(class_set=[1]), "invalid"),
    "class_set_bool": (put(class_set=[False]), "malformed"),
    "duplicate_classes": (put(class_sets=[[1, 1, 2, 3]]), "invalid"),
    "equal_int_and_float_classes": (put(class_sets=[[1, 1.0, 2, 3]]), "invalid"),
    "bool_class": (put(class_sets=[[True, 2, 3, 4]]), "malformed"),
    "nan_class": (put(class_sets=[[float("nan"), 2, 3, 4]]), "invalid"),
    "unhashable_class": (put(class_sets=[[[1], 2, 3, 4]]), "malformed"),
    "array_not_bin": (put(right=b"1234".decode()), "malformed"),
    "array_as_list": (put(left=[1, 2]), "malformed"),
    "no_counts": (lambda m: m.pop("counts"), "malformed"),
    "short_data": (lambda m: m.update(threshold=m["threshold"][:-8]), "invalid"),
    "long_data": (lambda m: m.update(feature=m["feature"] + b"\0\0\0\0"), "invalid"),
    "counts_width": (put(class_sets=[[0, 1, 2]]), "invalid"),
    "nan_threshold": (with_array("threshold", lambda a: a.__setitem__(3, np.nan)), "invalid"),
    "inf_threshold": (with_array("threshold", lambda a: a.__setitem__(0, np.inf)), "invalid"),
    "negative_count": (with_array("counts", lambda a: a.__setitem__(5, -1.0)), "invalid"),
    "nan_count": (with_array("counts", lambda a: a.__setitem__(5, np.nan)), "invalid"),
    "inf_count": (with_array("counts", lambda a: a.__setitem__(5, np.inf)), "invalid"),
    "feature_out_of_range": (with_array("feature", lambda a: a.__setitem__(0, 8)), "invalid"),
    "feature_below_minus_one": (with_array("feature", lambda a: a.__setitem__(0, -2)), "invalid"),
    "leaf_with_feature": (with_array("feature", lambda a: a.__setitem__(-1, 0)), "invalid"),
    "child_out_of_range": (with_array("left", lambda a: a.__setitem__(0, 21)), "invalid"),
    "child_negative": (with_array("left", lambda a: a.__setitem__(0, -5)), "invalid"),
    "child_before_parent": (
        lambda m: with_array("right", lambda a: a.__setitem__(a[0], 0))(m),
        "invalid",
    ),
    "cycle_to_self": (with_array("left", lambda a: a.__setitem__(0, 0)), "invalid"),
    "no_samples_column": (lambda m: m.pop("samples"), "malformed"),
    "samples_not_array": (put(samples=6), "malformed"),
    "samples_bool": (put(samples=[True]), "malformed"),
    "samples_none_item": (put(samples=[None]), "malformed"),
    "samples_extra_item": (put(samples=[6, 6]), "invalid"),
    "samples_below_minus_one": (put(samples=[-2]), "invalid"),
    "samples_over_cap": (put(samples=[codec.MAX_SAMPLES + 1]), "limit"),
    "samples_count_mismatch": (put(samples=[5]), "invalid"),
    "samples_absent_but_sent": (put(samples=[-1]), "invalid"),
    "samples_zero_but_sent": (put(samples=[0]), "invalid"),
    "no_sample_x": (lambda m: m.pop("sample_x"), "malformed"),
    "sample_y_not_bin": (put(sample_y=[0, 1]), "malformed"),
    "short_sample_x": (lambda m: m.update(sample_x=m["sample_x"][:-4]), "invalid"),
    "truncated_sample_x": (lambda m: m.update(sample_x=m["sample_x"][:-1]), "invalid"),
    "long_sample_y": (lambda m: m.update(sample_y=m["sample_y"] + b"\0"), "invalid"),
    "sample_x_as_float64": (
        lambda m: m.update(sample_x=get_array(m, "sample_x").astype("<f8").tobytes()),
        "invalid",
    ),
    "sample_features_mismatch": (put(feature_sets=[["a", "b"]]), "invalid"),
    "nan_sample": (with_array("sample_x", lambda a: a.__setitem__(7, np.nan)), "invalid"),
    "inf_sample": (with_array("sample_x", lambda a: a.__setitem__(0, -np.inf)), "invalid"),
    "label_out_of_range": (with_array("sample_y", lambda a: a.__setitem__(5, 4)), "invalid"),
    "label_far_out": (with_array("sample_y", lambda a: a.__setitem__(0, 255)), "invalid"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_rule_is_enforced_with_its_reason(case):
    mutate, reason = CASES[case]
    assert tampered(mutate) == reason


def test_two_parents_for_one_node():
    def mutate(message):
        left, right = get_array(message, "left"), get_array(message, "right")
        right[0] = left[0]  # node 0 points twice at the same child; one node loses its parent
        set_array(message, "right", right)

    assert tampered(mutate) == "invalid"


def test_shared_child_between_two_internal_nodes():
    def mutate(message):
        left = get_array(message, "left")
        internal = np.flatnonzero(left != -1)
        a, b = internal[-2], internal[-1]
        if left[a] > b:  # keep children after parents so only the sharing rule is broken
            left[b] = left[a]
        else:
            left[a] = left[b]
        set_array(message, "left", left)

    assert tampered(mutate) == "invalid"


def test_child_index_inside_the_bundle_but_outside_its_tree():
    # tree 0's root points at a node index that is valid only in the concatenated arrays
    message = raw_bundle(random_tree(RNG, 5), random_tree(RNG, 5))
    left = get_array(message, "left")
    left[0] = 6
    set_array(message, "left", left)
    assert reason_of(pack(message)) == "invalid"


def test_feature_range_is_per_tree():
    # tree 1 has 3 features, tree 0 has 8: index 5 is fine in tree 0 only
    small = random_tree(RNG, 5, n_features=3)
    message = raw_bundle(random_tree(RNG, 5), small)
    feature = get_array(message, "feature")
    feature[5 + int(np.flatnonzero(small["feature"] >= 0)[0])] = 5
    set_array(message, "feature", feature)
    assert reason_of(pack(message)) == "invalid"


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
    codec.encode_trees("r1", 1, 1.0, random_offers(RNG, n_trees=3, n_nodes=15, n_samples=5)),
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
    if data.draw(st.booleans()):
        name = data.draw(st.sampled_from(sorted(ARRAYS)))
        array = get_array(message, name)
        index = data.draw(st.integers(0, array.size - 1))
        kind = array.dtype.kind
        values = {"i": st.integers(-3, 40), "u": st.integers(0, 255)}.get(kind)
        if values is None:
            values = st.floats(width=8 * array.dtype.itemsize)
        array[index] = data.draw(values)
        set_array(message, name, array)
    else:  # a column or table item replaced by any small value
        name = data.draw(st.sampled_from([*codec.TREE_COLUMNS, "feature_sets", "class_sets"]))
        items = message[name]
        value = st.one_of(
            st.none(), st.booleans(), st.integers(-2, 5), st.floats(), st.text(max_size=3),
            st.lists(st.integers(-1, 3), max_size=3),
        )  # fmt: skip
        if data.draw(st.booleans()) or not items:
            items.append(data.draw(value))
        else:
            items[data.draw(st.integers(0, len(items) - 1))] = data.draw(value)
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
