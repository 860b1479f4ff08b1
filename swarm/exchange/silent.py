"""A silent member, for tests and benchmarks: it joins a swarm as a real member, then stops ticking.

    python -m swarm.exchange.silent --swarm-id S --connect EP,EP... --keys DIR [--id rogue]
        [--freeze-at T]

It opens a :class:`~swarm.exchange.mesh.Mesh` with the key of roster member ``--id`` (its
liveliness token is there, its signed clock makes it a member), ticks the slowest clock it hears
(holding nobody back) until the swarm reaches sim ``--freeze-at`` (default 0: at once), and from
then on only keeps its session open, its clock standing still: the fault of a hung robot that
zenoh still sees alive. Each robot's lockstep should release it after ``peer_grace`` wall
seconds and record that the run lost its determinism. It stops on SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from swarm.exchange.config import MeshConfig
from swarm.exchange.credentials import Identity, Roster
from swarm.exchange.mesh import Mesh
from swarm.signals import StopFlag

SILENT = "rogue"  # the roster member whose key it holds (swarm.attack provisions this one)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarm.exchange.silent",
                                     description=__doc__.split("\n\n")[0])  # fmt: skip
    parser.add_argument("--swarm-id", required=True)
    parser.add_argument("--connect", required=True, help="the swarm's endpoints, comma-separated")
    parser.add_argument("--keys", required=True, help="the folder holding roster.json and ID.key")
    parser.add_argument("--id", default=SILENT, help="the roster member it joins as")
    parser.add_argument("--freeze-at", type=float, default=0.0, help="sim time it stops at")
    args = parser.parse_args(argv)
    keys = Path(args.keys)
    stop = StopFlag(signal.SIGTERM)
    config = MeshConfig(swarm_id=args.swarm_id, agent_id=args.id, connect=args.connect)
    with Mesh(config, Identity.load(keys / f"{args.id}.key"), Roster.load(keys / "roster.json")) \
            as mesh:
        clock = None  # its first tick is the slowest clock heard: it joins in step
        print(json.dumps({"ready": True}), flush=True)
        while not stop.sleep(0.01):
            clocks = mesh.peer_clocks()  # also answers a newcomer's token with its clock
            if not clocks:
                continue
            slowest = min(clocks.values())
            if clock is None or clock < slowest < args.freeze_at:
                clock = slowest
                mesh.publish_clock(clock)
    return 0


if __name__ == "__main__":
    sys.exit(main())
