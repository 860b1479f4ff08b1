"""Knowledge exchange between robots: a versioned msgpack wire codec and a zenoh mesh.

``codec`` (wire format, ``docs/wire.md``), ``keys`` (key expressions), ``config`` (``MeshConfig``,
``local_endpoints``), ``credentials`` (members' signing keys, the roster), ``freshness`` (replays),
``inbox`` (bounded, rate-limited hand-off), ``mesh`` (``Mesh``), ``router`` (``swarm router``),
``testing`` (valid trees for tests and benchmarks). Trees are known here
only as plain data (``Tree.to_dict()``).
"""

from __future__ import annotations

from swarm.exchange.codec import WIRE_VERSION, DecodeError, Message, decode
from swarm.exchange.config import LocalEndpoints, MeshConfig, local_endpoints
from swarm.exchange.mesh import Mesh

__all__ = [
    "WIRE_VERSION",
    "DecodeError",
    "LocalEndpoints",
    "Mesh",
    "MeshConfig",
    "Message",
    "decode",
    "local_endpoints",
]
