"""Keys, MeshConfig, local endpoint plans and the inbox, in one process (no network)."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from swarm.exchange import codec
from swarm.exchange.config import (
    FIRST_LISTEN_PORT,
    LOCALHOST,
    MeshConfig,
    _ephemeral_low,
    free_ports,
    local_endpoints,
)
from swarm.exchange.inbox import Inbox
from swarm.exchange.keys import Keys, validate_id
from swarm.exchange.testing import random_offers


@pytest.mark.parametrize(
    "bad", ["", "a*b", "a$", "a/b", "#x", "what?", "a b", "\x00", "@x", "x" * 65]
)
def test_ids_that_would_break_key_expressions_are_refused(bad):
    with pytest.raises(ValueError):
        validate_id(bad)
    with pytest.raises(ValueError):
        MeshConfig(swarm_id=bad)
    with pytest.raises(ValueError):
        Keys("s", bad)


def test_keys_of_one_swarm():
    keys = Keys("s1", "r1")
    assert [keys.trees, keys.pose, keys.clock, keys.bye] == [
        f"swarm/s1/{channel}/r1" for channel in ("trees", "pose", "clock", "bye")
    ]
    assert (keys.alive, keys.best, keys.all_of("best")) == (
        "swarm/s1/alive/r1", "swarm/s1/best/r1", "swarm/s1/best/*")  # fmt: skip
    assert Keys.channel_of(keys.pose) == "pose" and Keys.agent_of(keys.pose) == "r1"


def zenoh_json(config: MeshConfig, path: str):
    return json.loads(config.to_zenoh().get_json(path))


def test_peer_defaults_are_loopback_without_multicast_or_shared_memory():
    config = MeshConfig(swarm_id="s", agent_id="a")
    assert zenoh_json(config, "mode") == "peer"
    assert zenoh_json(config, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert zenoh_json(config, "scouting/multicast/enabled") is False
    assert zenoh_json(config, "transport/shared_memory/enabled") is False


def test_client_mode_and_comma_separated_endpoints():
    config = MeshConfig(mode="client", connect="tcp/127.0.0.1:7447,tcp/127.0.0.1:7448")
    assert config.connect == ("tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448")
    assert zenoh_json(config, "mode") == "client"
    assert zenoh_json(config, "connect/endpoints") == list(config.connect)
    with pytest.raises(ValueError, match="client"):
        MeshConfig(mode="client")
    with pytest.raises(ValueError, match="does not listen"):
        MeshConfig(mode="client", connect=["tcp/127.0.0.1:1"], listen=["tcp/127.0.0.1:2"])
    with pytest.raises(ValueError, match="mode"):
        MeshConfig(mode="router")


def test_users_zenoh_file_is_the_base(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ // a user file\n scouting: { multicast: { enabled: true } },'
                    ' listen: { endpoints: ["tcp/127.0.0.1:7999"] } }')  # fmt: skip
    config = MeshConfig(config_file=str(path))
    assert zenoh_json(config, "scouting/multicast/enabled") is True
    assert zenoh_json(config, "listen/endpoints") == ["tcp/127.0.0.1:7999"]
    assert zenoh_json(config, "mode") == "peer"


def test_missing_endpoints_may_be_none_or_empty_strings():
    assert MeshConfig(listen=None, connect="").listen == () == MeshConfig(connect=None).connect


def test_config_round_trips_through_a_dict():
    config = MeshConfig(swarm_id="s", agent_id="a", connect=["tcp/127.0.0.1:1"], rate_limit=5.0)
    assert MeshConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="unknown"):
        MeshConfig.from_dict({"swarm": "x"})


def test_local_endpoints_make_a_full_mesh_of_distinct_free_ports():
    plan = local_endpoints(4)
    listens = [p.listen for p in plan]
    assert len(set(listens)) == 4 and all(u.startswith("tcp/127.0.0.1:") for u in listens)
    for p in plan:
        assert sorted(p.connect) == sorted(set(listens) - {p.listen})


def test_free_ports_lie_below_the_ephemeral_range_where_no_outgoing_connection_takes_them():
    low = _ephemeral_low()
    ports = free_ports(16)
    assert len(set(ports)) == 16
    assert all(FIRST_LISTEN_PORT <= port < low for port in ports)
    with socket.socket() as taken:  # a port in use is not handed out
        taken.bind((LOCALHOST, ports[0]))
        for _ in range(50):
            assert ports[0] not in free_ports(4)


def test_free_ports_say_so_when_the_range_has_too_few(monkeypatch):
    import swarm.exchange.config as exchange_config

    monkeypatch.setattr(exchange_config, "_ephemeral_low", lambda: FIRST_LISTEN_PORT + 3)
    assert len(set(free_ports(2))) == 2  # two of the three ports from FIRST_LISTEN_PORT
    with pytest.raises(OSError, match="fewer than 4 free TCP ports"):
        free_ports(4)


def test_inbox_drops_oldest_and_counts():
    box = Inbox(size=3, rate=1e9, burst=1e9, max_bytes=100)
    for i in range(5):
        box.offer("clock", "r1", bytes([i]))
    assert box.counters() == {"received": 5, "dropped_queue_full": 2, "queued": 3}
    assert [data for _, _, data in box.drain()] == [b"\x02", b"\x03", b"\x04"]
    assert box.counters() == {"received": 5, "dropped_queue_full": 2, "queued": 0}


def test_inbox_byte_cap_and_size_check_before_copy():
    box = Inbox(size=100, rate=1e9, burst=1e9, max_bytes=10, max_queued_bytes=25)
    for _ in range(4):
        box.offer("trees", "r1", b"x" * 10)
    assert len(box.drain()) == 2 and box.counters()["dropped_queue_full"] == 2

    def never():
        raise AssertionError("the payload of an oversized message must not be read")

    assert not box.offer("trees", "r1", never, size=11)
    assert box.counters()["dropped_too_large"] == 1


def test_token_bucket_per_sender_refills_over_time():
    now = [0.0]
    box = Inbox(size=100, rate=10.0, burst=2, max_bytes=100, clock=lambda: now[0])
    assert [box.offer("clock", "a", b"x") for _ in range(3)] == [True, True, False]
    assert box.offer("clock", "b", b"x")  # another sender has its own bucket
    now[0] = 0.1  # one token back after 1/rate seconds
    assert [box.offer("clock", "a", b"x") for _ in range(2)] == [True, False]
    assert box.counters()["dropped_rate"] == 2


def test_inbox_wait_wakes_on_offer():
    box = Inbox(size=2, rate=1e9, burst=1e9, max_bytes=10)
    assert not box.wait(0.01)
    box.offer("clock", "a", b"x")
    assert box.wait(0.01)
    box.drain()
    assert not box.wait(0.0)


def test_trees_of_the_agent_cross_the_wire_unchanged():
    tree_mod = pytest.importorskip("swarm.agent.tree")
    rng = np.random.default_rng(5)
    X = rng.normal(size=(400, 4))
    y = np.where(X[:, 0] + X[:, 1] > 0, "go", "stop")
    tree = tree_mod.Tree.fit(X, y, features=["r", "g", "b", "t"])
    offer = {"tree": tree.to_dict(), "fitness": 0.9, "origin": "r1", "age": 1}
    got = codec.decode(codec.encode_trees("r1", 0, 0.0, [offer])).offers[0]
    back = tree_mod.Tree.from_dict(got["tree"])
    np.testing.assert_array_equal(back.predict_proba(X), tree.predict_proba(X))
    np.testing.assert_array_equal(back.predict(X), tree.predict(X))


def test_random_offers_are_valid():
    codec.encode_trees("r1", 0, 0.0, random_offers(np.random.default_rng(1), n_trees=64))
