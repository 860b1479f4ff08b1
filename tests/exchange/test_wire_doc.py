"""docs/wire.md stays true: its hex example is what the encoder writes, its msgpack-only decoder
decodes it and agrees with the reference decoder."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from swarm.exchange import codec
from swarm.exchange.testing import random_offers

DOC = (Path(__file__).resolve().parents[2] / "docs" / "wire.md").read_text()


def hex_blocks() -> list[bytes]:
    blocks = re.findall(r"```\n([0-9a-f \n]+)```", DOC)
    return [bytes.fromhex(block.replace("\n", " ")) for block in blocks]


def outside_decoder():
    code = re.search(r"```python\n(.*?)```", DOC, re.S).group(1)
    example = hex_blocks()[0]
    namespace = {"EXAMPLE_HEX": example.hex()}
    exec(compile(code, "docs/wire.md", "exec"), namespace)  # runs the page's own asserts
    return namespace["decode_bundle"]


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
    offer = {"tree": tree, "fitness": 0.75, "origin": "r1", "age": 2}
    bundle, clock = hex_blocks()
    assert bundle == codec.encode_trees("r1", 7, 12.5, [offer]) and len(bundle) == 376
    assert clock == codec.encode_clock("r1", 8, 12.5)


def test_the_outside_decoder_agrees_with_the_reference_decoder():
    decode_bundle = outside_decoder()
    data = codec.encode_trees("r1", 1, 0.0, random_offers(np.random.default_rng(2), n_trees=4))
    theirs = decode_bundle(data)
    ours = codec.decode(data).offers
    for a, b in zip(theirs, ours, strict=True):
        assert a["left"] == b["tree"]["left"].tolist()
        assert a["counts"] == b["tree"]["counts"].ravel().tolist()
        assert a["features"] == b["tree"]["features"] and a["fitness"] == b["fitness"]
