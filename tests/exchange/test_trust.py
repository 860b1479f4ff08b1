"""Only a member can speak for itself: real zenoh sessions on 127.0.0.1, two meshes and a forger
(a raw zenoh session that puts whatever it likes and declares tokens under any id)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable

import numpy as np
import pytest
import zenoh

from swarm.exchange import codec
from swarm.exchange.config import MeshConfig, local_endpoints
from swarm.exchange.credentials import Identity, generate
from swarm.exchange.mesh import Mesh
from swarm.exchange.testing import random_offers

pytestmark = pytest.mark.timeout(60)
SWARM = "trust"


def until(condition: Callable[[], object], what: str, timeout: float = 10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        result = condition()
        if result:
            return result
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def swarm():
    """Meshes ``a`` and ``b`` (members), the roster's key of ``rogue`` (a member that lies) and a
    raw zenoh session connected to both, with everything it hears recorded by key."""
    plan = local_endpoints(3)
    roster, keys = generate(["a", "b", "rogue"])
    meshes = [Mesh(MeshConfig(swarm_id=SWARM, agent_id=i, listen=[p.listen], connect=p.connect),
                   keys[i], roster) for i, p in zip("ab", plan, strict=False)]  # fmt: skip
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps([plan[2].listen]))
    conf.insert_json5("connect/endpoints", json.dumps(plan[2].connect))
    forger = zenoh.open(conf)
    heard: dict[str, list[bytes]] = {}
    sub = forger.declare_subscriber(
        f"swarm/{SWARM}/**", lambda s: heard.setdefault(str(s.key_expr), []).append(
            s.payload.to_bytes()))  # fmt: skip
    a, b = meshes
    until(lambda: [a.peers(), b.peers()] == [{"b"}, {"a"}], "a and b to count each other")
    yield a, b, keys["rogue"], forger, heard
    sub.undeclare()
    forger.close()
    for mesh in meshes:
        mesh.close()


def signer(key: Identity) -> Callable[[bytes], bytes]:
    return lambda body: key.sign(f"swarm/{SWARM}/".encode() + body)


def test_forged_and_replayed_messages_are_dropped_and_counted_never_applied(swarm):
    a, b, rogue, forger, heard = swarm
    offers = random_offers(np.random.default_rng(0), n_trees=2, n_nodes=7, origin="b")
    b.publish_trees(offers, 4.0)
    b.publish_clock(4.0)
    trees_of_b, clock_of_b = (f"swarm/{SWARM}/{ch}/b" for ch in ("trees", "clock"))
    until(lambda: a.peer_clocks().get("b") == 4.0 and heard.get(trees_of_b), "b's messages")
    assert [o["sender"] for o in a.take_trees()] == ["b", "b"]
    lie = [{**offer, "origin": "b"} for offer in offers]
    seq = time.time_ns() // 1000 + 10**9  # newer than anything b sent
    forged = {  # key -> payload: each claims to be b, or a stranger, without b's key
        clock_of_b: [codec.encode_clock("b", seq, 1e6),  # no credential at all
                     codec.encode_clock("b", seq, 1e6, signer(rogue))],  # the wrong member's key
        f"swarm/{SWARM}/bye/b": [codec.encode_bye("b", seq, 5.0, signer(rogue))],
        trees_of_b: [codec.encode_trees("b", seq, 5.0, lie, signer(rogue))],
        # the rogue's own key and key, but trees that claim to be b's
        f"swarm/{SWARM}/trees/rogue": [codec.encode_trees("rogue", seq, 5.0, lie, signer(rogue))],
        f"swarm/{SWARM}/clock/mallory": [codec.encode_clock(  # not on the roster
            "mallory", seq, 1e6, signer(Identity.generate("mallory")))],
        f"swarm/{SWARM}/pose/b": [codec.encode_pose("b", seq, 5.0, 9.0, 9.0, 0.0)],
    }
    replayed = {trees_of_b: heard[trees_of_b][-1:], clock_of_b: heard[clock_of_b][-1:]}
    for sent in (forged, replayed):
        for key, payloads in sent.items():
            for payload in payloads:
                forger.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    n_forged, n_replayed = (sum(map(len, sent.values())) for sent in (forged, replayed))
    taken = []

    def dropped() -> bool:
        taken.extend(a.take_trees())  # bundles wait undecoded until taken
        counts = a.counters()
        return (counts.get("dropped_auth", 0) >= n_forged
                and counts.get("dropped_replay", 0) >= n_replayed)  # fmt: skip

    until(dropped, "the drops")
    b.publish_clock(6.0)  # b's own next message still goes through
    until(lambda: a.peer_clocks().get("b") == 6.0, "b's next clock")
    counts = a.counters()
    # (a replay may be counted twice: zenoh may hand a peer's put on by another path too)
    assert counts["dropped_auth"] == n_forged and counts["dropped_replay"] >= n_replayed, counts
    assert a.peers() == {"b"} and taken == [] and a.take_trees() == [] and a.peer_poses() == {}
    assert not [e for e in a.take_events() if e[0] == "left"]


def test_a_token_without_a_signed_message_makes_no_member_and_keeps_none(swarm):
    a, b, _, forger, _ = swarm
    tokens = [forger.liveliness().declare_token(f"swarm/{SWARM}/alive/{i}")
              for i in ("mallory", "rogue", "b")]  # fmt: skip
    a.take_events()
    time.sleep(0.5)
    assert a.peers() == {"b"}  # neither a stranger nor a silent member counts
    b.close()  # a signed goodbye: b leaves at once, though a token under its id remains
    until(lambda: "b" not in a.peers(), "b to leave")
    time.sleep(0.3)
    assert a.peers() == set() and a.peer_clocks() == {}
    assert a.take_events() == [("left", "b")]
    for token in tokens:
        token.undeclare()
