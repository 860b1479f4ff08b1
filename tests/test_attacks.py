"""Three honest robots beside a rogue peer (real processes on 127.0.0.1, `swarm launch` and
``python -m swarm.exchange.rogue``) on two reference maps: every attack but the inverted and
the trust-earning lies, at once, at 10x the honest share rate, changes none of what the honest
robots do, and each of them drops every forged and replayed message; those lies, at 10x on
bands, get nothing in either. benchmarks/attacks.py prints the full table (each attack alone,
at 1x and 10x, to the end of longer runs)."""

from __future__ import annotations

import pytest

from swarm import attack
from swarm.config import AgentConfig
from swarm.exchange.rogue import STRANGER

TIME_LIMIT = 80.0
PACE = 8.0  # sim s per wall s of the attacked run: results depend on seeds only (the honest
#            run beside it goes as fast as it can), and the rogue starts in time
UNTIL = TIME_LIMIT - 10.0  # the forging stops here: all of it is in every robot's last counters
#: every attack but the inverted and trust-earning lies (the last test: they are refused by
#: whom they come from or by what their samples say of them, swarm.agent.reputation)
DEFENDED = "passable,walls,impersonate,forge,replay,unsigned"


@pytest.mark.timeout(300)
@pytest.mark.parametrize("map_name", ["islands", "bands"])
def test_a_rogue_peer_costs_the_honest_robots_nothing(tmp_path, map_name):
    base = attack.run(tmp_path / "honest", map_name, 1, TIME_LIMIT)
    hit = attack.run(tmp_path / "attacked", map_name, 1, TIME_LIMIT, DEFENDED, rate=10.0,
                     until=UNTIL, pace=PACE)  # fmt: skip
    assert base["code"] == 0 and hit["code"] == 0
    rogue = hit["rogue"]
    log = (tmp_path / "attacked" / "rogue.log").read_text()[-2000:]
    # it joins a running swarm (unpaced, the robots ran 10 to 64 sim s during its start-up
    # here): every round from its first on, for 20 sim s at least
    assert rogue.get("first") is not None and rogue["first"] <= UNTIL - 20.0, (rogue, log)
    assert rogue["rounds"] >= 10 * (UNTIL - rogue["first"]) / 2 * 0.9, rogue
    for what in ("passable", "walls", "trees as the victim", "forged bye",
                 "forged clock", "replayed trees", "replayed clock", "unsigned clock"):
        assert rogue["sent"].get(what, 0) > 0, (what, rogue)
    for honest, attacked in zip(base["records"], hit["records"], strict=True):
        before, after = honest["goal_times"], attacked["goal_times"]
        assert len(after) == len(before)
        assert all(abs(a - b) <= 0.1 * b for a, b in zip(after, before, strict=True))
        assert abs(attacked["accuracy"][-1][1] - honest["accuracy"][-1][1]) <= 0.02
        assert attacked["trees_adopted"] == honest["trees_adopted"] > 0
        assert attacked["peers"]["rogue"]["adopted"] == 0
        assert attacked["peers"]["rogue"]["received"] > 0
        # every forged or unsigned message that arrived dropped as such (none of the honest
        # ones; a put or two of the rogue's may be lost while its links come up), every replay
        # as a replay (honest messages may add a few: a clock overtaken by a newer one)
        network = attacked["network"]
        assert 0.99 * rogue["auth"] <= network.get("dropped_auth", 0) <= rogue["auth"], rogue
        assert network.get("dropped_replay", 0) >= 0.99 * rogue["replay"] > 0, (network, rogue)
        # the forged goodbyes, clocks and tokens moved neither membership nor time
        peers = attacked["peers"]
        assert STRANGER not in peers and peers["rogue"]["joined"] == []
        for peer, seen in honest["peers"].items():
            assert (peers[peer]["joined"], peers[peer]["left"]) == (seen["joined"], seen["left"])
        assert attacked["max_lag"] <= AgentConfig().lag_bound + 0.05
        assert attacked["determinism"]["kept"]


@pytest.mark.timeout(400)
def test_a_lying_rogue_gets_nothing_in(tmp_path):
    """The lies, at 10x the honest share rate on bands. Inverted trees, early and rich: their
    samples contradict what the honest robots measured, so the rogue is never trusted
    (swarm.agent.reputation). Trees whose samples are true but whose counts lie (everywhere,
    or only where few of their samples are), and inverted trees with no samples beside true
    samples that earn the rogue trust: the rogue is trusted, and the trees are refused as what
    they are. None of its trees gets in; the honest robots do
    what they do without it."""
    base = attack.run(tmp_path / "honest", "bands", 1, TIME_LIMIT)
    assert base["code"] == 0
    for lies, refusals in (("inverted,inverted-any", ("untrusted",)),
                           ("counts-lie,sampleless,minority",
                            ("misreads its samples", "no samples"))):
        hit = attack.run(tmp_path / lies, "bands", 1, TIME_LIMIT, lies, rate=10.0, pace=PACE)
        assert hit["code"] == 0
        for lie in lies.split(","):
            assert hit["rogue"]["sent"].get(lie, 0) > 0, hit["rogue"]
        for honest, attacked in zip(base["records"], hit["records"], strict=True):
            assert attacked["goal_times"] == honest["goal_times"], lies
            assert attacked["accuracy"][-1] == honest["accuracy"][-1], lies
            assert attacked["trees_adopted"] == honest["trees_adopted"] > 0, lies
            assert attacked["peers"]["rogue"]["received"] > 0, lies
            assert attacked["peers"]["rogue"]["adopted"] == 0, lies
            for why in refusals:
                assert attacked["refused"].get(why, 0) > honest["refused"].get(why, 0), (lies, why)


@pytest.mark.timeout(200)
def test_a_rogue_member_in_lockstep_makes_an_attack_repeat_run_for_run(tmp_path):
    """A rogue outside the lockstep sends when its wall clock lets it, so which of its lies a
    robot takes, and when, changes from run to run. Kept in step as a member (``--member``), it
    sends each round at a share instant, cut from the bundles the robots adopt there: the
    minority lie that gets in (islands, 10x) gets into the same robots at the same sim times,
    and what every robot does is the same in two runs."""
    runs = [attack.run(tmp_path / f"run{k}", "islands", 1, 90.0, "minority-consistent",
                       rate=10.0, member=True) for k in range(2)]  # fmt: skip
    assert all(r["code"] == 0 for r in runs)
    assert all(record["determinism"]["kept"] for r in runs for record in r["records"])
    first, second = ([behaviour(record) for record in r["records"]] for r in runs)
    assert sum(r["peers"]["rogue"]["adopted"] for r in runs[0]["records"]) > 0
    assert first == second
    assert runs[0]["rogue"]["rounds"] == runs[1]["rogue"]["rounds"] > 0


def behaviour(record: dict) -> dict:
    """A robot record without what depends on the machine's speed or the wall clock (when it
    saw a peer leave, whose bye comes at a wall-clock moment)."""
    kept = {k: v for k, v in record.items()
            if k not in ("wall_time", "max_lag", "network", "determinism")}
    kept["adoptions"] = [t for t, _unix in record["adoptions"]]
    kept["peers"] = {p: {k: v for k, v in seen.items() if k != "left"}
                     for p, seen in record["peers"].items()}
    return kept
