"""``swarm router``: a zenoh router (a Python session in router mode) that clients connect to.

zenohd is not in the pip wheel; a session opened with ``mode = "router"`` routes for its clients
and peers. Runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import json
import signal
import sys
from collections.abc import Sequence

import zenoh

from swarm.exchange.config import check_endpoint, session_config
from swarm.signals import StopFlag

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def router_config(listen: Sequence[str] = (), config_file: str | None = None) -> zenoh.Config:
    """Router mode; ``listen`` endpoints (default ``tcp/127.0.0.1:7447`` without a file).

    With ``config_file`` (a zenoh json5 file) that file is the base and only the mode and the
    given ``listen`` endpoints are set over it; without, multicast scouting is off.
    """
    if config_file is None:
        listen = list(listen) or [DEFAULT_LISTEN]
    return session_config("router", [check_endpoint(e, "listen") for e in listen],
                          config_file=config_file)


def run_router(listen: Sequence[str] = (), config_file: str | None = None) -> int:
    """Run a router until SIGINT/SIGTERM; prints one ready line."""
    conf = router_config(listen, config_file)
    endpoints = " ".join(json.loads(conf.get_json("listen/endpoints") or "null") or ["(defaults)"])
    stop = StopFlag(signal.SIGINT, signal.SIGTERM)
    try:
        with zenoh.open(conf) as session:
            print(f"swarm router {session.info.zid()} listening on {endpoints}", flush=True)
            while not stop.sleep(0.2):
                pass
    finally:
        stop.restore()
    print("swarm router stopped", file=sys.stderr, flush=True)
    return 0
