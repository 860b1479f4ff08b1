"""A zenoh client that watches a swarm's membership and tree bundles, as JSON lines with wall times.

    python observer.py CONFIG.json5 SWARM_ID [--put AGENT] [--set PATH=JSON]...

Prints ``{"t": unix time, "ev": "open"|"joined"|"left"|"trees", "agent": id}`` lines. With
``--put AGENT`` it also publishes a valid tree bundle as AGENT every 0.2 s (a stranger trying to
feed the swarm) and prints ``{"ev": "put", "n": count}``. ``--set`` changes the config (e.g.
``transport/auth/usrpwd/password="wrong"``). If the session cannot open it prints
``{"ev": "refused", "error": ...}`` and exits 3.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time

import numpy as np
import zenoh

from swarm.exchange import codec
from swarm.exchange.testing import random_offers

_print = threading.Lock()  # zenoh's threads and ours print: one whole line at a time


def emit(**fields) -> None:
    with _print:
        print(json.dumps({"t": round(time.time(), 3), **fields}), flush=True)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("config")
    parser.add_argument("swarm_id")
    parser.add_argument("--put", dest="put_as")
    parser.add_argument("--set", action="append", default=[])
    args = parser.parse_args(argv)
    put_as = args.put_as
    conf = zenoh.Config.from_file(args.config)
    for item in args.set:
        path, value = item.split("=", 1)
        conf.insert_json5(path, value)
    conf.insert_json5("connect/timeout_ms", "3000")
    conf.insert_json5("connect/exit_on_failure", "true")
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        emit(ev="refused", error=str(exc)[:200])
        return 3
    emit(ev="open")
    stop = threading.Event()

    def on_alive(sample: zenoh.Sample) -> None:
        agent = str(sample.key_expr).rsplit("/", 1)[-1]
        emit(ev="joined" if sample.kind == zenoh.SampleKind.PUT else "left", agent=agent)

    def on_trees(sample: zenoh.Sample) -> None:
        emit(ev="trees", agent=str(sample.key_expr).rsplit("/", 1)[-1])

    base = f"swarm/{args.swarm_id}"
    session.liveliness().declare_subscriber(f"{base}/alive/*", on_alive, history=True)
    session.declare_subscriber(f"{base}/trees/*", on_trees, allowed_origin=zenoh.Locality.REMOTE)
    try:
        n, rng = 0, np.random.default_rng(0)
        while not stop.wait(0.2):
            if put_as:
                offers = random_offers(rng, n_trees=3, n_nodes=7, origin=put_as)
                session.put(f"{base}/trees/{put_as}", codec.encode_trees(put_as, n, 1.0, offers))
                n += 1
                emit(ev="put", n=n)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
