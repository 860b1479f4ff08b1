"""The fan-out: whom each bundle is sent to, agreed by sender and receiver from the roster."""

from __future__ import annotations

import math

import pytest

from swarm.agent.radio import Fanout, Radio


@pytest.mark.parametrize("n", [2, 3, 5, 9, 16, 33])
@pytest.mark.parametrize("fanout", [0, 1, 3, 8])
def test_every_member_gets_fanout_bundles_an_instant_and_hears_everyone_in_turn(n, fanout):
    members = [f"robot{i}" for i in range(n)]
    ring = Fanout(fanout, list(reversed(members)), share_period=2.0)
    per_instant = n - 1 if fanout == 0 or fanout >= n - 1 else fanout
    turns = math.ceil((n - 1) / per_instant)
    last_heard = {(s, r): None for s in members for r in members if s != r}
    for k in range(3 * turns):
        t = 2.0 * k + (0.5 if k % 2 else 0.0)  # between instants: the instant before counts
        got = {r: 0 for r in members}
        for sender in members:
            receivers = ring.receivers(sender, t)
            assert (receivers is None) == (per_instant == n - 1)
            to = [r for r in members if r != sender] if receivers is None else receivers
            assert len(set(to)) == len(to) == per_instant and sender not in to
            for receiver in members:
                if receiver != sender:
                    assert ring.sends_to(sender, receiver, t) == (receiver in to)
            for receiver in to:
                got[receiver] += 1
                gap = None if last_heard[sender, receiver] is None else k - last_heard[
                    sender, receiver]
                assert gap is None or gap <= turns
                last_heard[sender, receiver] = k
        assert set(got.values()) == {per_instant}
    assert all(k is not None for k in last_heard.values())


def test_a_bundle_the_fanout_sent_elsewhere_is_not_heard():
    ring = Fanout(1, ["a", "b", "c"], share_period=2.0)
    radio = Radio(math.inf, 0.0, seed=1, receiver="c", fanout=ring)
    assert ring.receivers("a", 0.0) == ["b"] and ring.receivers("a", 2.0) == ["c"]
    assert radio.verdict("a", 0.0, None, (0.0, 0.0)) == "not_sent_here"
    assert radio.verdict("a", 2.0, None, (0.0, 0.0)) == "heard"
    assert radio.verdict("outsider", 0.0, None, (0.0, 0.0)) == "heard"  # not on the roster
