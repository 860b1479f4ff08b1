"""The mesh between real processes on 127.0.0.1: exchange, membership, late joiners, isolation,
hostile input, and client mode through `swarm router`."""

from __future__ import annotations

import contextlib
import inspect
import signal
import time

import numpy as np
import pytest

from swarm.agent.gossip import Gossip
from swarm.exchange.config import MeshConfig, free_ports, local_endpoints
from swarm.exchange.credentials import generate
from swarm.exchange.mesh import Mesh
from swarm.exchange.testing import random_offers

pytestmark = pytest.mark.timeout(60)


def ready(proc):
    return proc.events("ready")


def origins_seen(proc) -> set[str]:
    return {e["origin"] for e in proc.events("tree")}


def joined(proc) -> set[str]:
    return {e["id"] for e in proc.events("joined")}


def start_agents(spawn, ids, swarm="test", **options):
    plan = local_endpoints(len(ids))
    return [
        spawn("agent", id=agent, swarm=swarm, listen=p.listen, connect=p.connect, **options)
        for agent, p in zip(ids, plan, strict=True)
    ]


def test_three_processes_exchange_bundles_and_membership(spawn):
    ids = ["a", "b", "c"]
    procs = start_agents(spawn, ids)
    for proc, me in zip(procs, ids, strict=True):
        others = set(ids) - {me}
        proc.wait_for(lambda p, o=others: o <= origins_seen(p), 20, f"{me} to get {others}' trees")
        proc.wait_for(lambda p, o=others: o <= joined(p), 5, f"{me} to see {others} join")
        assert me not in origins_seen(proc)
    for proc in procs:
        proc.signal(signal.SIGTERM)
    for proc in procs:
        final = proc.wait_for(lambda p: p.events("counters"), 10, "counters")[0]
        assert final["decoded"] > 0 and final.get("dropped_malformed", 0) == 0, final


def test_sigkilled_peer_is_left_within_a_second_and_its_clock_stops_counting(spawn):
    a, b = start_agents(spawn, ["a", "b"])
    for proc, other in ((a, "b"), (b, "a")):
        proc.wait_for(lambda p, o=other: o in joined(p), 20, f"{other} to join")
    b.signal(signal.SIGKILL)
    killed = time.monotonic()
    left = a.wait_for(lambda p: [e for e in p.events("left") if e["id"] == "b"], 5, "b to leave")
    assert left[0]["t"] - killed < 1.0
    a.signal(signal.SIGTERM)
    final = a.wait_for(lambda p: p.events("counters"), 10, "counters")[0]
    assert final["peers"] == [] and final["clocks"] == {}


def test_late_joiner_gets_the_best_bundles_through_the_queryable(spawn):
    plan = local_endpoints(3)
    early = [
        spawn("agent", id=i, listen=p.listen, connect=p.connect, every=0)  # publish once only
        for i, p in zip(["a", "b"], plan[:2], strict=True)
    ]
    for proc, other in ((early[0], "b"), (early[1], "a")):
        proc.wait_for(lambda p, o=other: o in joined(p), 20, f"{other} to join")
    time.sleep(0.5)  # both have published their one bundle by now, long before c exists
    late = spawn("agent", id="c", listen=plan[2].listen, connect=plan[2].connect, every=0)
    late.wait_for(ready, 20, "c ready")
    ready_at = late.events("ready")
    # a peer's first tree can come with its first signed word, which makes it a member: the node
    # prints the join on its next turn, after the tree
    got = late.wait_for(lambda p: {"a", "b"} <= origins_seen(p) and p.events("joined"), 5,
                        "trees and a join")
    assert ready_at and got
    # it was caught up at once: within a second of its session being ready
    assert max(e["t"] for e in late.events("tree")) - late.events("joined")[0]["t"] < 1.0


def test_two_swarms_on_one_network_never_mix(spawn):
    plan = local_endpoints(4)  # all four are connected to each other
    names = [("red", "a"), ("red", "b"), ("blue", "a"), ("blue", "c")]
    procs = [
        spawn("agent", swarm=s, id=i, listen=p.listen, connect=p.connect)
        for (s, i), p in zip(names, plan, strict=True)
    ]
    red_a, red_b, blue_a, blue_c = procs
    red_a.wait_for(lambda p: "b" in origins_seen(p), 20, "red a to hear red b")
    blue_a.wait_for(lambda p: "c" in origins_seen(p), 20, "blue a to hear blue c")
    red_b.wait_for(lambda p: "a" in origins_seen(p), 20, "red b to hear red a")
    time.sleep(1.0)
    assert origins_seen(red_a) == {"b"} and joined(red_a) == {"b"}
    assert origins_seen(red_b) == {"a"} and joined(red_b) == {"a"}
    assert origins_seen(blue_a) == {"c"} and joined(blue_a) == {"c"}
    assert "b" not in joined(blue_c) and "b" not in origins_seen(blue_c)


def test_hostile_flood_neither_crashes_nor_stalls_a_receiver(spawn):
    plan = local_endpoints(3)
    victim = spawn("agent", id="v", listen=plan[0].listen, connect=plan[0].connect, every=0.1)
    good = spawn("agent", id="g", listen=plan[1].listen, connect=plan[1].connect, every=0.1)
    victim.wait_for(lambda p: "g" in origins_seen(p), 20, "the good peer's trees")
    hostile = spawn("flood", id="h", connect=[plan[0].listen], duration=3, count=30000, delay=0.3)
    hostile.wait_for(ready, 20, "the flooder")
    began = hostile.wait_for(lambda p: p.events("flooding"), 20, "the flood to start")[0]["t"]
    flooded = hostile.wait_for(lambda p: p.events("flooded"), 20, "the flood to end")[0]
    # the good peer's bundles sent while the flood went on, by their sim time: did they arrive?
    sent = {e["sim"]: e["t"] for e in good.events("published") if began <= e["t"] <= flooded["t"]}
    assert flooded["sent"] > 1000 and len(sent) >= 3, (flooded, sent)

    def arrived(p) -> dict[float, float]:
        return {e["sim"]: e["t"] for e in reversed(p.events("tree"))
                if e["sender"] == "g" and e["sim"] in sent}

    # until a bundle the good peer sent after the flood has arrived: those of the flood had
    # their chance; at least half of them must have come, soon after they were sent
    last = max(sent)
    victim.wait_for(lambda p: any(e["sender"] == "g" and e["sim"] > last
                                  for e in p.events("tree")), 10, "a bundle after the flood")
    delays = sorted(t - sent[sim] for sim, t in arrived(victim).items())
    print(f"\nFIGURES flood: {flooded['sent']} messages in {flooded['t'] - began:.2f} s; "
          f"{len(delays)} of the {len(sent)} good bundles sent meanwhile arrived, "
          f"median {delays[len(delays) // 2]:.3f} s, at most {delays[-1]:.3f} s after sending")
    assert 2 * len(delays) >= len(sent), "the flood cost most of the good peer's bundles"
    assert delays[len(delays) // 2] < 1.0, "the flood stalled the good peer's bundles"
    time.sleep(0.5)
    assert victim.popen.poll() is None and good.popen.poll() is None
    victim.signal(signal.SIGTERM)
    final = victim.wait_for(lambda p: p.events("counters"), 15, "victim counters")[0]
    assert final["peers"] == ["g"]  # the flood's lying goodbyes removed nobody real
    # nothing it sent is signed by a member: all that arrived of it is refused before decoding
    # or rate (zenoh may drop some of a flood on the way); everything else is the good peer's
    refused = final.get("dropped_auth", 0) + final.get("dropped_too_large", 0)
    members = final.get("decoded", 0) + final.get("dropped_replay", 0) + final["pending"]
    assert refused + members == final["received"] and refused > 0.5 * flooded["sent"], final
    assert final.get("dropped_too_large", 0) > 0 and final.get("dropped_auth", 0) > 1000, final
    # (a replay: the good peer's bundle both put and returned by the victim's query)
    assert not {k for k in final if k.startswith("dropped_")} - {
        "dropped_auth", "dropped_too_large", "dropped_replay"}, final


def test_client_meshes_exchange_through_swarm_router(spawn):
    (port,) = free_ports(1)
    router = spawn.router(port)
    router.wait_for(lambda p: any("listening" in str(x) for x in p.lines), 20, "router ready")
    endpoint = f"tcp/127.0.0.1:{port}"
    a = spawn("agent", id="a", mode="client", connect=endpoint)
    b = spawn("agent", id="b", mode="client", connect=endpoint)
    a.wait_for(lambda p: "b" in origins_seen(p), 20, "a to get b's trees via the router")
    b.wait_for(lambda p: "a" in origins_seen(p), 20, "b to get a's trees via the router")
    assert router.stop() == 0  # SIGTERM ends it cleanly


# ------------------------------------------------------------------------------------ in-process


def test_mesh_satisfies_the_gossip_protocol():
    members = [n for n, v in vars(Gossip).items() if callable(v) and not n.startswith("_")]
    assert members and "agent_id" in Gossip.__annotations__
    for name in members:
        mine = inspect.signature(getattr(Mesh, name))
        theirs = inspect.signature(getattr(Gossip, name))
        assert list(mine.parameters) == list(theirs.parameters), name
    roster, keys = generate(["solo"])
    with Mesh(MeshConfig(swarm_id="conformance", agent_id="solo"), keys["solo"], roster) as mesh:
        gossip: Gossip = mesh
        offers = random_offers(np.random.default_rng(0), n_trees=2, n_nodes=5)
        gossip.publish_trees(offers, 1.0)
        gossip.publish_clock(1.0)
        gossip.publish_pose(1.0, 0.0, 0.0, 0.0)
        assert gossip.take_trees() == [] and gossip.peer_clocks() == {} and gossip.peers() == set()
        assert gossip.counters()["received"] == 0 and mesh.take_events() == []
        assert mesh.peer_poses() == {} and gossip.agent_id == "solo"
    mesh.close()  # idempotent


def test_two_meshes_in_one_process_see_each_other_and_goodbye_removes_at_once():
    plan = local_endpoints(2)
    configs = [MeshConfig(swarm_id="inproc", agent_id=i, listen=[p.listen], connect=p.connect)
               for i, p in zip("ab", plan, strict=True)]  # fmt: skip
    roster, keys = generate("ab")
    with Mesh(configs[0], keys["a"], roster) as a:
        b = Mesh(configs[1], keys["b"], roster)
        deadline = time.monotonic() + 10
        # each counts the other once it has verified a signed message of it (its clock, repeated
        # when it sees the other's token, in any call)
        while [a.peers(), b.peers()] != [{"b"}, {"a"}] and time.monotonic() < deadline:
            time.sleep(0.01)
        b.publish_pose(2.0, 1.0, 2.0, 0.5)
        b.publish_clock(2.0)
        # the pose may be dropped under congestion and the clock never is, so they need not
        # arrive in the order sent: wait for both (b's clock is there from its join, at 0)
        both = lambda: "b" in a.peer_poses() and a.peer_clocks().get("b") == 2.0  # noqa: E731
        while not both() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert a.peer_poses()["b"] == (2.0, 1.0, 2.0, 0.5) and a.peer_clocks() == {"b": 2.0}
        assert a.take_events() == [("joined", "b")]
        b.close()
        while "b" in a.peers() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert a.take_events() == [("left", "b")] and a.peer_clocks() == {}


def test_a_clock_counts_only_once_the_bundle_it_names_is_here():
    plan = local_endpoints(2)
    configs = [MeshConfig(swarm_id="named", agent_id=i, listen=[p.listen], connect=p.connect)
               for i, p in zip("ab", plan, strict=True)]  # fmt: skip
    roster, keys = generate("ab")
    with Mesh(configs[0], keys["a"], roster) as a, Mesh(configs[1], keys["b"], roster) as b:
        deadline = time.monotonic() + 10
        while [a.peers(), b.peers()] != [{"b"}, {"a"}] and time.monotonic() < deadline:
            time.sleep(0.01)
        b.publish_clock(1.0)  # names no bundle: counts at once
        while a.peer_clocks().get("b") != 1.0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert a.peer_clocks() == {"b": 1.0}
        offers = random_offers(np.random.default_rng(0), n_trees=1, n_nodes=5, origin="b")
        b.publish_trees(offers, 2.0)
        b.publish_clock(2.5)  # names the bundle of 2.0
        while a.peer_clocks().get("b") != 2.5 and time.monotonic() < deadline:
            time.sleep(0.01)
        # counted, so the bundle is here (decoded, waiting for take_trees)
        assert [o["sim_time"] for o in a.take_trees()] == [2.0]
        b._best_time = 4.0  # a tick naming a bundle that never comes: a's clock of b stays
        b.publish_clock(4.5)
        b.publish_pose(4.5, 0.0, 0.0, 0.0)  # sent after the clock, so heard after it
        while "b" not in a.peer_poses() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert a.peer_clocks() == {"b": 2.5}
        b.publish_trees(offers, 4.0)
        while a.peer_clocks().get("b") != 4.5 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert a.peer_clocks() == {"b": 4.5}


@contextlib.contextmanager
def met_pair(swarm_id: str):
    """Meshes a and b that are members of each other (b's first signed word, a clock at 0), and
    a deadline 10 wall s from their start."""
    plan = local_endpoints(2)
    configs = [MeshConfig(swarm_id=swarm_id, agent_id=i, listen=[p.listen],
                          connect=p.connect) for i, p in zip("ab", plan, strict=True)]
    roster, keys = generate("ab")
    with Mesh(configs[0], keys["a"], roster) as a, Mesh(configs[1], keys["b"], roster) as b:
        deadline = time.monotonic() + 10
        b.publish_clock(0.0)
        while [a.peers(), b.peers()] != [{"b"}, {"a"}] and time.monotonic() < deadline:
            time.sleep(0.01)
        yield a, b, deadline


def test_trees_the_receiver_names_as_judged_come_undecoded_and_still_tick():
    with met_pair("judged") as (a, b, deadline):
        judged: set[str] = set()
        a.skip_trees(judged)  # read as it changes
        offers = random_offers(np.random.default_rng(0), n_trees=2, n_nodes=5, origin="b",
                                n_samples=3)
        taken: list = []
        for sent_at in (2.0, 4.0):
            b.publish_trees(offers, sent_at)
            while a.peer_clocks().get("b") != sent_at and time.monotonic() < deadline:
                time.sleep(0.01)
            taken.append(a.take_trees())
            judged.update(o["key"] for o in taken[-1])
        first, second = taken
        assert [o["sim_time"] for o in second] == [4.0, 4.0] and a.peer_clocks() == {"b": 4.0}
        assert [o["key"] for o in second] == [o["key"] for o in first] and len(judged) == 2
        assert all(o["tree"] is not None and o["samples"] is not None for o in first)
        assert all(o["tree"] is None and o["samples"] is None for o in second)


def test_a_bundle_is_a_tick_of_its_own_time_and_an_older_one_moves_no_clock():
    with met_pair("bundletick") as (a, b, deadline):
        offers = random_offers(np.random.default_rng(0), n_trees=1, n_nodes=5, origin="b")
        b.publish_trees(offers, 2.0)  # no clock after it: the bundle says b is at 2.0
        while a.peer_clocks().get("b") != 2.0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert a.peer_clocks() == {"b": 2.0} and a.take_trees() != []
        b.publish_clock(6.0)
        b.publish_trees(offers, 4.0)  # after its clock of 6.0: b is at 6.0 still
        taken: list = []
        while not taken and time.monotonic() < deadline:
            taken = a.take_trees()
            time.sleep(0.01)
        assert [o["sim_time"] for o in taken] == [4.0] and a.peer_clocks() == {"b": 6.0}


def test_a_bundle_sent_to_some_members_reaches_only_them_and_the_others_count_its_tick():
    """The fan-out: b's bundle goes to a alone; c, told that it is not sent to it, counts the
    clock that names it at once instead of waiting for a bundle that never comes; a clock to a
    alone reaches a alone."""
    plan = local_endpoints(3)
    configs = [MeshConfig(swarm_id="fanout", agent_id=i, listen=[p.listen], connect=p.connect)
               for i, p in zip("abc", plan, strict=True)]  # fmt: skip
    roster, keys = generate("abc")
    with contextlib.ExitStack() as stack:
        a, b, c = (stack.enter_context(Mesh(cfg, keys[cfg.agent_id], roster)) for cfg in configs)
        assert b.roster() == ["a", "b", "c"]
        deadline = time.monotonic() + 10
        for mesh in (a, b, c):
            mesh.publish_clock(0.0)
        while [m.peers() for m in (a, b, c)] != [{"b", "c"}, {"a", "c"}, {"a", "b"}]:
            assert time.monotonic() < deadline, "the three never met"
            time.sleep(0.01)
        # c's catch-up queries (sent as it met each peer) reach b before a clock c sends after
        # them (one link, in order): once b counts that clock, no reply can carry what b sends
        c.peers()
        c.publish_clock(0.5)
        while b.peer_clocks().get("c") != 0.5:
            assert time.monotonic() < deadline, "b never heard c's clock"
            time.sleep(0.01)
        c.expect_bundles(lambda sender, sim_time: sender != "b")
        offers = random_offers(np.random.default_rng(0), n_trees=1, n_nodes=5, origin="b")
        b.publish_trees(offers, 2.0, to=["a"])
        b.publish_clock(2.5)  # names the bundle of 2.0
        while not (a.peer_clocks().get("b") == c.peer_clocks().get("b") == 2.5):
            assert time.monotonic() < deadline, (a.peer_clocks(), c.peer_clocks())
            time.sleep(0.01)
        assert [o["sim_time"] for o in a.take_trees()] == [2.0]
        assert c.take_trees() == []
        b.publish_clock(3.0, to=["a"])
        b.publish_pose(3.0, 0.0, 0.0, 0.0)  # to every peer, after the clock
        while not ("b" in a.peer_poses() and "b" in c.peer_poses()):
            assert time.monotonic() < deadline, "the pose never came"
            time.sleep(0.01)
        assert a.peer_clocks()["b"] == 3.0 and c.peer_clocks()["b"] == 2.5
