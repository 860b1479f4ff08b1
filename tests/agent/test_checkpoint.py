"""Checkpoints: versioned and checksummed files, every damage refused in one line naming the
file, atomic writes that leave no ``.tmp``, stale ``.tmp`` files cleaned when an agent starts."""

from __future__ import annotations

import hashlib
import json
import struct
import subprocess
import sys

import msgpack
import numpy as np
import pytest

from swarm.agent import checkpoint
from swarm.agent.checkpoint import CheckpointError
from swarm.agent.forest import EvolutionaryForest
from swarm.files import remove_stale, write_atomic


def learned_forest() -> EvolutionaryForest:
    rng = np.random.default_rng(0)
    X = rng.random((80, 3))
    return EvolutionaryForest(seed=3, n_trees=6, k=3).learn_many(X, (X[:, 0] > 0.5).astype(int))


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "robot0.ckpt"
    checkpoint.save(path, learned_forest().state_dict())
    return path


def test_a_saved_forest_comes_back_exactly(saved):
    assert saved.read_bytes().startswith(checkpoint.MAGIC)
    restored = checkpoint.restore(saved, EvolutionaryForest.from_state)
    X = np.random.default_rng(1).random((50, 3))
    np.testing.assert_array_equal(restored.predict_proba_many(X),
                                  learned_forest().predict_proba_many(X))
    assert list(saved.parent.iterdir()) == [saved]            # no .tmp left beside it


def _damage(data: bytes, how: str) -> bytes:
    rng = np.random.default_rng(4)
    if how == "empty":
        return b""
    if how == "cut in half":
        return data[: len(data) // 2]
    if how == "cut in the header":
        return data[:20]
    if how == "random bytes":
        return rng.bytes(len(data))
    if how == "trailing bytes":
        return data + b"\0\0"
    if how == "no header (old format)":
        return data[50:]
    flipped = bytearray(data)
    at = {"16 bytes flipped": rng.choice(np.arange(50, len(data)), 16, replace=False),
          "one bit of the digest": [30], "one bit of the length": [17],
          "the version": [9]}[how]
    for i in at:
        flipped[i] ^= 0x01 if len(at) == 1 else 0xFF
    return bytes(flipped)


@pytest.mark.parametrize("how, says", [
    ("empty", "not a swarm checkpoint"),
    ("cut in half", "truncated"),
    ("cut in the header", "truncated"),
    ("random bytes", "not a swarm checkpoint"),
    ("trailing bytes", "bytes after its payload"),
    ("no header (old format)", "not a swarm checkpoint"),
    ("16 bytes flipped", "checksum does not match"),
    ("one bit of the digest", "checksum does not match"),
    ("one bit of the length", "payload"),
    ("the version", f"format version {checkpoint.VERSION ^ 1}"),
])
def test_damage_is_refused_in_one_line_naming_the_file(saved, how, says):
    saved.write_bytes(_damage(saved.read_bytes(), how))
    with pytest.raises(CheckpointError) as refused:
        checkpoint.restore(saved, EvolutionaryForest.from_state)
    message = str(refused.value)
    assert says in message and str(saved) in message and "\n" not in message


@pytest.mark.parametrize("change, says", [
    (lambda s: {k: v for k, v in s.items() if k != "rng"}, "missing 'rng'"),
    (lambda s: {**s, "res_y": s["res_y"][:1]}, "wrong shape: cannot reshape"),
    (lambda s: {**s, "params": {**s["params"], "k": -3}}, "wrong shape: k: must be >= 1"),
    (lambda s: {**s, "trees": 7}, "wrong shape"),
])
def test_valid_msgpack_of_the_wrong_shape_is_refused(saved, change, says):
    state = checkpoint.load(saved)
    checkpoint.save(saved, change(state))
    with pytest.raises(CheckpointError, match=says):
        checkpoint.restore(saved, EvolutionaryForest.from_state)


def test_a_payload_that_is_not_a_table_is_refused(tmp_path):
    path = tmp_path / "list.ckpt"
    checkpoint.save(path, {"x": 1})
    data = path.read_bytes()
    payload = msgpack.packb([1, 2, 3])
    header = struct.pack(">8sHQ32s", checkpoint.MAGIC, checkpoint.VERSION, len(payload),
                         hashlib.blake2b(payload, digest_size=32).digest())
    assert len(header) == 50 and data.startswith(header[:10])
    path.write_bytes(header + payload)
    with pytest.raises(CheckpointError, match="a list, not a table"):
        checkpoint.load(path)


def test_a_failed_write_keeps_the_old_file_and_leaves_no_tmp(saved):
    before = saved.read_bytes()
    with pytest.raises(TypeError):                 # fails after its .tmp was opened
        write_atomic(saved, "not bytes")
    with pytest.raises(TypeError):                 # fails before: the state cannot be encoded
        checkpoint.save(saved, {"x": object()})
    (saved.parent / "sub.tmp").mkdir()             # the .tmp cannot even be made
    with pytest.raises(OSError) as failed:
        write_atomic(saved.parent / "sub", b"data")
    assert failed.value.filename == str(saved.parent / "sub")
    assert saved.read_bytes() == before
    assert sorted(p.name for p in saved.parent.iterdir()) == ["robot0.ckpt", "sub.tmp"]


def test_remove_stale_takes_only_the_prefix_given(tmp_path):
    for name in ("robot0.ckpt.tmp", "robot0.json.tmp", "robot1.ckpt.tmp", "robot0.json"):
        (tmp_path / name).write_text("x")
    gone = remove_stale(tmp_path, "robot0.")
    assert [p.name for p in gone] == ["robot0.ckpt.tmp", "robot0.json.tmp"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot0.json", "robot1.ckpt.tmp"]


def test_an_agent_cleans_its_stale_tmp_files_and_resumes(tmp_path):
    """A real `swarm agent`: a killed writer's .tmp files (its own) are gone after it ran, another
    robot's are left alone, and ``--resume`` (with a later time limit) went on from where the
    first run stopped: the same record, continued."""
    out = tmp_path / "run"
    args = [sys.executable, "-m", "swarm", "agent", "--mode", "solo", "--map", "bands",
            "--out", str(out), "--quiet"]
    subprocess.run([*args, "--time-limit", "10"], check=True, timeout=120, capture_output=True)
    first = json.loads((out / "robot0.json").read_text())
    for name in ("robot0.ckpt.tmp", "robot0.json.tmp", "robot1.ckpt.tmp"):
        (out / name).write_bytes(b"half a write")
    done = subprocess.run([*args, "--time-limit", "20", "--resume"], timeout=120,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.glob("*.tmp")) == ["robot1.ckpt.tmp"]
    assert f"at sim {first['sim_time']:.2f} s" in done.stderr
    record = json.loads((out / "robot0.json").read_text())
    assert record["resumed"] == [{"from": round(first["sim_time"], 3)}]
    assert record["sim_time"] >= 19.95 and record["samples"] > first["samples"]
    assert record["accuracy"][: len(first["accuracy"]) - 1] == first["accuracy"][:-1]
    saved = checkpoint.load(out / "robot0.ckpt")
    assert saved["forest"]["n_seen"] == record["samples"]
