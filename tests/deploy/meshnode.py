"""One Mesh as a zenoh client, for the partition tests: ``python meshnode.py CONFIG SWARM ID
[--publish-when FILE]``; its key and the roster are the testbed's, in ``keys/`` beside CONFIG.
Prints JSON lines with unix times: ``ready``, ``joined``/``left`` (id), ``published``, ``tree``
(sender, origin). Runs until SIGTERM."""

from __future__ import annotations

import json
import signal
import sys
import time
from pathlib import Path

import numpy as np

from swarm.exchange.config import MeshConfig
from swarm.exchange.credentials import ROSTER, Identity, Roster
from swarm.exchange.mesh import Mesh
from swarm.exchange.testing import random_offers

stop = False


def say(**fields) -> None:  # only the main thread prints
    print(json.dumps({"t": round(time.time(), 3), **fields}), flush=True)


def main(argv: list[str]) -> int:
    def on_term(*_) -> None:
        global stop
        stop = True

    signal.signal(signal.SIGTERM, on_term)
    config_file, swarm_id, agent_id = argv[:3]
    trigger = Path(argv[4]) if len(argv) > 4 and argv[3] == "--publish-when" else None
    config = MeshConfig(swarm_id=swarm_id, agent_id=agent_id, mode="client",
                        config_file=config_file)
    offers = random_offers(np.random.default_rng(1), n_trees=2, n_nodes=7, origin=agent_id)
    keys = Path(config_file).parent / "keys"
    identity, roster = Identity.load(keys / f"{agent_id}.key"), Roster.load(keys / ROSTER)
    with Mesh(config, identity, roster) as mesh:
        say(ev="ready")
        sim = 0.0
        while not stop:
            if trigger is not None and trigger.exists():
                mesh.publish_trees(offers, sim)  # once: a peer cut off now can only get it
                trigger = None                    # through the best-bundle query on rejoin
                say(ev="published")
            sim += 0.01
            mesh.publish_clock(sim)
            for kind, agent in mesh.take_events():
                say(ev=kind, id=agent)
            for offer in mesh.take_trees():
                say(ev="tree", sender=offer["sender"], origin=offer["origin"])
            time.sleep(0.01)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
