"""docs/wire.md stays true: its hex example is what the encoder writes, its msgpack-only decoder
decodes it and agrees with the reference decoder, on what it accepts and on what it refuses."""

from __future__ import annotations

import re
from pathlib import Path

import msgpack
import numpy as np
import pytest

from swarm.exchange import codec
from swarm.exchange.credentials import Identity, Roster
from swarm.exchange.testing import random_offers, random_samples, random_tree

DOC = (Path(__file__).resolve().parents[2] / "docs" / "wire.md").read_text()


def hex_blocks() -> list[bytes]:
    blocks = re.findall(r"```\n([0-9a-f \n]+)```", DOC)
    return [bytes.fromhex(block.replace("\n", " ")) for block in blocks]


def outside_code() -> dict:
    """The page's Python blocks (the msgpack-only decoder, then the signature check), run in
    order in one namespace: their own asserts run too."""
    namespace = {"EXAMPLE_HEX": hex_blocks()[0].hex()}
    for code in re.findall(r"```python\n(.*?)```", DOC, re.S):
        exec(compile(code, "docs/wire.md", "exec"), namespace)
    return namespace


def outside_decoder():
    return outside_code()["decode_bundle"]


#: the example key of the page (RFC 8032's first test key) and the swarm it signs for
EXAMPLE_KEY = Identity.from_seed(
    "r1", bytes.fromhex("9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60")
)


def example_sign(body: bytes) -> bytes:
    return EXAMPLE_KEY.sign(b"swarm/lab/" + body)


def test_the_hex_examples_are_what_the_encoder_writes():
    tree = {
        "features": ["hue"],
        "classes": [0, 1],
        "feature": np.array([0, -1, -1], np.int32),
        "threshold": np.array([0.5, 0.0, 0.0]),
        "left": np.array([1, -1, -1], np.int32),
        "right": np.array([2, -1, -1], np.int32),
        "counts": np.array([[3.0, 2.0], [3.0, 0.0], [0.0, 2.0]]),
    }
    samples = {"x": np.array([[0.25], [0.75]]), "y": np.array([0, 1])}
    offer = {"tree": tree, "fitness": 0.75, "origin": "r1", "age": 2, "samples": samples}
    bundle, clock = hex_blocks()
    assert bundle == codec.encode_trees("r1", 7, 12.5, [offer], example_sign)
    assert len(bundle) == 407 and f"{len(bundle)} bytes" in DOC
    assert clock == codec.encode_clock("r1", 8, 12.5, example_sign) and len(clock) == 106
    public = re.search(r"whose public key is `([0-9a-f]{64})`", DOC).group(1)
    assert bytes.fromhex(public) == EXAMPLE_KEY.public_key


def test_the_outside_signature_check_agrees_with_the_reference_mesh():
    signed_by = outside_code()["signed_by"]
    roster = Roster({"r1": EXAMPLE_KEY.public_key})
    for data in hex_blocks():
        body, signature = codec.signed_part(data)
        assert roster.verify("r1", signature, b"swarm/lab/" + body)
        assert signed_by(data, "lab", EXAMPLE_KEY.public_key)
    unsigned = codec.encode_clock("r1", 8, 12.5)
    assert codec.signed_part(unsigned) is None
    assert not signed_by(unsigned, "lab", EXAMPLE_KEY.public_key)


def test_the_outside_decoder_agrees_with_the_reference_decoder():
    decode_bundle = outside_decoder()
    rng = np.random.default_rng(2)
    offers = random_offers(rng, n_trees=4, n_samples=6)
    offers[2]["samples"] = None
    offers[3]["samples"] = random_samples(rng, offers[3]["tree"], 0)
    other = random_tree(np.random.default_rng(3), 9, n_features=3, n_classes=2)
    other["classes"] = ["rock", "sand"]
    samples = random_samples(rng, other, 5)
    offers.insert(1, {"tree": other, "fitness": 0.5, "origin": "r7", "age": 9, "samples": samples})
    data = codec.encode_trees("r1", 1, 0.0, offers)
    theirs = decode_bundle(data)
    ours = codec.decode(data).offers
    for a, b in zip(theirs, ours, strict=True):
        for name in ("feature", "threshold", "left", "right"):
            assert a[name] == b["tree"][name].tolist()
        assert a["counts"] == b["tree"]["counts"].ravel().tolist()
        assert a["features"] == b["tree"]["features"] and a["classes"] == b["tree"]["classes"]
        assert (a["fitness"], a["origin"], a["age"]) == (b["fitness"], b["origin"], b["age"])
        if b["samples"] is None:
            assert a["samples"] is None
        else:
            assert a["samples"]["x"] == b["samples"]["x"].tolist()
            assert a["samples"]["y"] == b["samples"]["y"].tolist()
    assert sum(o["samples"] is None for o in theirs) == 1


def test_the_outside_decoder_refuses_what_breaks_a_rule():
    decode_bundle = outside_decoder()
    good = msgpack.unpackb(hex_blocks()[0])
    for change in (
        {"v": 1},
        {"v": 2},
        {"v": 3},
        {"nodes": [4]},
        {"samples": [3]},
        {"samples": [-1]},
        {"sample_y": b"\x00\x02"},  # class 2 of 2
        {"sample_x": good["sample_x"][:4] + b"\x00\x00\xc0\x7f"},  # NaN
        {"class_set": [1]},
        {"left": good["right"]},
        {"threshold": good["threshold"][:-8] + b"\x00" * 6 + b"\xf0\x7f"},  # the last: inf
    ):
        bad = msgpack.packb({**good, **change})
        with pytest.raises(ValueError):
            decode_bundle(bad)
        with pytest.raises(codec.DecodeError):  # as the reference decoder does
            codec.decode(bad)
