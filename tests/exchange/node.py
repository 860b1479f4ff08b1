"""A test process: one mesh agent, or a hostile flooder. Run as ``python node.py ROLE ...``.

An agent prints one JSON line per thing it sees: ``{"ev": "ready"}``, ``{"ev": "joined"|"left",
"id": ...}``, ``{"ev": "tree", "sender": ..., "origin": ..., "sim": its bundle's sim time}``, one
per bundle it sends (``{"ev": "published", "sim": ...}``), and, on SIGTERM or at the end,
``{"ev": "counters", ...}``. A flooder prints ``flooding`` and ``flooded`` around its flood.
Times ``t`` are ``time.monotonic()``, one clock for every process of the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time

import numpy as np
import zenoh

from swarm.exchange.codec import MAX_MESSAGE_BYTES, encode_trees
from swarm.exchange.config import MeshConfig
from swarm.exchange.credentials import ROSTER, Identity, Roster
from swarm.exchange.mesh import Mesh
from swarm.exchange.testing import random_offers

stop = False


def say(**fields) -> None:
    print(json.dumps(fields), flush=True)


def _stop(*_) -> None:
    global stop
    stop = True


def run_agent(args: argparse.Namespace) -> None:
    config = MeshConfig(
        swarm_id=args.swarm,
        agent_id=args.id,
        mode=args.mode,
        listen=args.listen,
        connect=args.connect,
        rate_limit=args.rate,
        rate_burst=args.rate,
    )
    rng = np.random.default_rng(abs(hash(args.id)) % 2**32)
    offers = random_offers(rng, n_trees=args.trees, n_nodes=31, origin=args.id, n_samples=16)
    identity = Identity.load(f"{args.keys}/{args.id}.key")
    with Mesh(config, identity, Roster.load(f"{args.keys}/{ROSTER}")) as mesh:
        say(ev="ready", pid=os.getpid())
        next_put = time.monotonic() + args.delay
        end = time.monotonic() + args.duration
        sim = 0.0
        published = False
        while not stop and time.monotonic() < end:
            now = time.monotonic()
            if now >= next_put and (args.every > 0 or not published):
                mesh.publish_trees(offers, sim)
                say(ev="published", sim=sim, t=time.monotonic())
                published = True
                next_put = now + args.every
            sim += 0.01
            mesh.publish_clock(sim)
            for kind, agent in mesh.take_events():
                say(ev=kind, id=agent, t=time.monotonic())
            for offer in mesh.take_trees():
                say(ev="tree", sender=offer["sender"], origin=offer["origin"],
                    sim=offer["sim_time"], t=time.monotonic())
            time.sleep(0.01)
        say(ev="counters", peers=sorted(mesh.peers()), clocks=mesh.peer_clocks(),
            **mesh.counters())  # fmt: skip


def run_flood(args: argparse.Namespace) -> None:
    """Put garbage, oversized and lying messages on the swarm's keys as fast as allowed: a
    stranger without a key of the swarm."""
    conf = MeshConfig(swarm_id=args.swarm, agent_id=args.id, connect=args.connect).to_zenoh()
    rng = np.random.default_rng(7)
    valid = encode_trees(
        "someone-else", 1, 0.0, random_offers(rng, n_trees=2, n_nodes=7, n_samples=4)
    )
    big = b"\x00" * (MAX_MESSAGE_BYTES + 1)
    with zenoh.open(conf) as session:
        say(ev="ready", pid=os.getpid())
        time.sleep(args.delay)
        say(ev="flooding", t=time.monotonic())
        sent = 0
        end = time.monotonic() + args.duration
        prefix = f"swarm/{args.swarm}"
        while not stop and sent < args.count and time.monotonic() < end:
            pick = sent % 10
            if pick < 6:
                payload = rng.bytes(int(rng.integers(0, 200)))
            elif pick < 8:
                payload = bytearray(valid)
                payload[int(rng.integers(len(payload)))] ^= 0xFF
                payload = bytes(payload)
            elif pick == 8:
                payload = valid  # claims another sender: a mismatch
            else:
                payload = big if sent % 100 == 9 else rng.bytes(64)
            sender = args.id if sent % 3 else f"{args.id}{sent % 50}"  # also spoof many ids
            channel = ("trees", "clock", "pose", "bye")[(sent // 10) % 4]
            session.put(f"{prefix}/{channel}/{sender}", payload)
            sent += 1
        say(ev="flooded", sent=sent, t=time.monotonic())


def main() -> None:
    signal.signal(signal.SIGTERM, _stop)
    parser = argparse.ArgumentParser()
    parser.add_argument("role", choices=["agent", "flood"])
    parser.add_argument("--swarm", default="test")
    parser.add_argument("--id", required=True)
    parser.add_argument("--mode", default="peer")
    parser.add_argument("--listen", default="")
    parser.add_argument("--connect", default="")
    parser.add_argument("--trees", type=int, default=3)
    parser.add_argument("--every", type=float, default=0.2, help="seconds between bundles, 0: once")
    parser.add_argument("--delay", type=float, default=0.0)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--count", type=int, default=20000)
    parser.add_argument("--keys", default="", help="the swarm's credentials folder (agents)")
    args = parser.parse_args()
    (run_agent if args.role == "agent" else run_flood)(args)


if __name__ == "__main__":
    sys.exit(main())
