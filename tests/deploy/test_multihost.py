"""A swarm over several hosts (network namespaces) through a zenoh router with TLS, user/password
login and an access-control list, as deploy/ ships it; strangers kept out; a partition healed.

Figures (times, rejoin delays) are printed: run with ``-s`` to see them.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

ENDED = ("finished", "time_limit")


def figures(**values: object) -> None:
    print("\nFIGURES " + json.dumps(values), flush=True)


@pytest.mark.timeout(700)
def test_trial_across_three_hosts_matches_one_host(testbed, tmp_path):
    started = time.monotonic()
    testbed.up(agents=2, map="bands", seed=1, time_limit=60)
    testbed.wait(300)
    across = time.monotonic() - started
    records = testbed.records()
    assert sorted(records) == [0, 1]
    for r in records.values():
        assert r["status"] in ENDED and r["trees_received"] > 0, r
        assert r["determinism"]["kept"]

    started = time.monotonic()
    out = tmp_path / "one-host"
    subprocess.run([sys.executable, "-m", "swarm", "launch", "-n", "2", "--map", "bands",
                    "--mode", "exchange", "--seed", "1", "--time-limit", "60", "--out", str(out),
                    "--quiet"], check=True, capture_output=True, timeout=300)
    one_host = time.monotonic() - started
    local = {i: json.loads((out / f"robot{i}.json").read_text()) for i in (0, 1)}
    figures(trial="bands seed 1, 2 robots, 60 sim s", across_hosts_wall=round(across, 1),
            one_host_wall=round(one_host, 1),
            agent_wall={i: round(records[i]["wall_time"], 1) for i in records},
            agent_wall_one_host={i: round(local[i]["wall_time"], 1) for i in local})
    for i in (0, 1):  # results depend on seeds, not on the network between the robots
        assert records[i]["goal_times"] == local[i]["goal_times"]
        assert records[i]["trees_adopted"] == local[i]["trees_adopted"]


@pytest.mark.timeout(900)
def test_32_robots_on_4_hosts_through_2_linked_routers(testbed):
    """Four agent hosts of 8 robots each, hosts 0 and 2 on one router, 1 and 3 on the other,
    the routers linked: every robot becomes a member of every other's swarm across the link,
    trees cross it, and every robot ends its run."""
    started = time.monotonic()
    testbed.up(agents=4, robots_per_host=8, routers=2, map="bands", seed=1, time_limit=8)
    testbed.wait(800)
    records = testbed.records()
    assert sorted(records) == list(range(32))
    everyone = {f"robot{i}" for i in range(32)}
    router_of = {f"robot{i}": (i // 8) % 2 for i in range(32)}
    crossed = 0
    for i, r in records.items():
        assert r["status"] in ENDED and r["sim_time"] >= 8.0 - 1e-6, r["status"]
        assert set(r["peers"]) == everyone - {f"robot{i}"}, sorted(r["peers"])
        crossed += sum(seen["received"] for peer, seen in r["peers"].items()
                       if router_of[peer] != router_of[f"robot{i}"])
    assert crossed > 0, "no tree crossed the link between the routers"
    figures(trial="bands seed 1, 32 robots on 4 hosts, 2 routers, 8 sim s",
            wall=round(time.monotonic() - started, 1), trees_across_routers=crossed,
            released=sum(e["event"] == "released" for r in records.values()
                         for e in r["determinism"]["events"]),
            agent_wall_max=round(max(r["wall_time"] for r in records.values()), 1))


@pytest.mark.timeout(400)
def test_strangers_cannot_reach_the_swarm(testbed):
    testbed.up(agents=2, map="bands", seed=1, time_limit=120)
    cfg = testbed.client_config
    watcher = testbed.python(0, "observer.py", cfg, "lab")  # the swarm's own login
    watcher.wait_for("open", 15)
    refused = {
        "wrong password": ['transport/auth/usrpwd/password="wrong"'],
        "no credentials": ["transport/auth/usrpwd/user=null",
                           "transport/auth/usrpwd/password=null"],
        "no CA": ["transport/link/tls/root_ca_certificate=null"],
        "plain tcp": ['connect/endpoints=["tcp/10.77.0.1:7447"]'],
    }
    tries = {name: testbed.python(1, "observer.py", cfg, "lab",
                                  "--put", "robot9", *[a for s in sets for a in ("--set", s)])
             for name, sets in refused.items()}
    # a valid login that the access-control list gives no rights in the swarm's key space
    stranger_pw = next(line.split(":", 1)[1] for line in
                       (testbed.state / "etc" / "credentials.txt").read_text().splitlines()
                       if line.startswith("stranger:"))
    guest = testbed.python(2, "observer.py", cfg, "lab", "--put", "robot9",
                           "--set", 'transport/auth/usrpwd/user="stranger"',
                           "--set", f'transport/auth/usrpwd/password="{stranger_pw}"')
    for name, child in tries.items():
        assert child.popen.wait(20) == 3, name
        assert child.find("refused") and not child.find("put"), name
    # the stranger did get in (its login is valid) and did try: 20 bundles put
    guest.wait_for("open", 15)
    guest.wait_for("put", 15, n=20)
    testbed.wait(300)  # 120 sim s: over 60 wall s beside busy processes
    assert watcher.find("trees", agent="robot0") and watcher.find("trees", agent="robot1")
    assert not watcher.find("trees", agent="robot9"), "a stranger's trees reached the swarm"
    assert not watcher.find("joined", agent="robot9")
    # the guest sees nothing of the swarm either: no members, no trees
    assert not guest.find("joined") and not guest.find("trees")
    for r in testbed.records().values():
        assert r["status"] in ENDED and r["trees_adopted"] > 0


@pytest.mark.timeout(120)
def test_partition_the_cut_agent_carries_on_and_catches_up(testbed):
    """Paced at 10 sim s per wall s, so that the network's wall-time delays (a lease, a reconnect)
    fit well inside the run; every check is on the agents' own sim-time records."""
    testbed.up(agents=2, map="corridor", seed=2, time_limit=300, agent_args="--pace 10")
    watcher = testbed.python(0, "observer.py", testbed.client_config, "lab")
    watcher.wait_for("joined", 20, agent="robot1")
    testbed.wait_sim_time(1, 10.0, 30)
    cut = testbed.link(2, up=False)                   # robot1's host loses its link
    left = watcher.wait_for("left", 10, after=cut, agent="robot1")["t"]
    left_at = {0: testbed.wait_membership(0, "left", "robot1", 20),
               1: testbed.wait_membership(1, "left", "robot0", 20)}
    for i in (0, 1):  # both carry on alone, neither waits for the other's clock
        testbed.wait_sim_time(i, left_at[i] + 20, 20)
    heal = testbed.link(2, up=True)
    rejoined = watcher.wait_for("joined", 15, after=heal, agent="robot1")["t"]
    back_at = {0: testbed.wait_membership(0, "joined", "robot1", 20, after=left_at[0]),
               1: testbed.wait_membership(1, "joined", "robot0", 20, after=left_at[1])}
    testbed.wait(90)
    records = testbed.records()
    for r in records.values():  # a partition loses determinism, but nobody waited for a clock
        assert r["status"] in ENDED, r
        assert not [e for e in r["determinism"]["events"] if "stood" in e["why"]], r
    seen = records[1]["peers"]["robot0"]
    figures(link_down_to_left=round(left - cut, 2), heal_to_rejoin=round(rejoined - heal, 2),
            left_at=left_at, back_at=back_at, robot1_saw_robot0=seen,
            adoptions_robot1=[a[0] for a in records[1]["adoptions"]],
            goal_times={i: r["goal_times"] for i, r in records.items()})
    assert left - cut < 5.0, "membership 'left' should follow a cut within a few seconds"
    # robot0 left robot1 at the cut, and again only if it finished first (its goodbye)
    finished = records[0]["goal_times"][-1]
    assert seen["left"][0] == left_at[1] and seen["joined"][-1] == back_at[1], seen
    assert all(t >= finished for t in seen["left"][1:]) and len(seen["left"]) <= 2, seen
    # after the heal robot1 took in trees that robot0 grew while it was cut off
    assert seen["last_offer"] > left_at[0], seen
    assert any(t > back_at[1] for t, _ in records[1]["adoptions"]), records[1]["adoptions"]


@pytest.mark.timeout(60)
def test_best_bundle_query_after_heal(testbed):
    """A bundle published while a peer is cut off reaches it after the heal by the catch-up query
    (it is never put again)."""
    testbed.up(agents=2, start="router", extra_ids="a,b")
    cfg = testbed.client_config
    trigger = testbed.state / "publish-now"
    a = testbed.python(1, "meshnode.py", cfg, "lab", "a", "--publish-when", str(trigger))
    b = testbed.python(2, "meshnode.py", cfg, "lab", "b")
    b.wait_for("joined", 20, id="a")
    a.wait_for("joined", 20, id="b")
    cut = testbed.link(2, up=False)
    b_left = b.wait_for("left", 10, after=cut, id="a")["t"]   # the cut side's own view
    a_left = a.wait_for("left", 10, after=cut, id="b")["t"]
    trigger.touch()
    a.wait_for("published", 10)
    time.sleep(1.0)
    assert not b.find("tree", sender="a")
    heal = testbed.link(2, up=True)
    rejoined = b.wait_for("joined", 15, after=heal, id="a")["t"]
    got = b.wait_for("tree", 10, after=heal, sender="a")["t"]
    figures(cut_side_left=round(b_left - cut, 2), other_side_left=round(a_left - cut, 2),
            heal_to_rejoin=round(rejoined - heal, 2), heal_to_tree=round(got - heal, 2))
    assert b_left - cut < 5.0 and a_left - cut < 5.0
