"""How a mesh connects: :class:`MeshConfig`, its zenoh configuration, and local endpoint plans.

>>> cfg = MeshConfig(swarm_id="demo", agent_id="r1", listen=["tcp/127.0.0.1:7450"])
>>> cfg.mode, cfg.listen
('peer', ('tcp/127.0.0.1:7450',))
>>> plan = local_endpoints(3, base_port=7450)
>>> plan[1].listen, plan[1].connect
('tcp/127.0.0.1:7451', ['tcp/127.0.0.1:7450', 'tcp/127.0.0.1:7452'])
"""

from __future__ import annotations

import json
import random
import re
import socket
from collections.abc import Mapping, Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import zenoh

from swarm.exchange.keys import validate_id

MODES = ("peer", "client")
LOCALHOST = "127.0.0.1"
FIRST_LISTEN_PORT = 20000  # listening ports are drawn from here up to the ephemeral range


@dataclass(frozen=True)
class MeshConfig:
    """One agent's view of the network.

    ``mode`` "peer" (default) listens on ``listen`` (default ``tcp/127.0.0.1:0``, loopback only)
    and connects to ``connect``; "client" connects to the routers in ``connect``. Multicast
    scouting is off unless ``config_file`` (a user's zenoh json5 file) is given: then that file is
    the base and only ``mode`` and non-empty ``listen``/``connect`` are set over it.
    Inbound: a queue of at most ``queue_size`` messages and ``queue_bytes`` bytes (drop-oldest)
    and, per sender, a token bucket of ``rate_limit`` messages/s with bursts of ``rate_burst``;
    at most ``tree_queue`` tree bundles wait undecoded for ``take_trees`` (full: the oldest of the
    sender with the most goes).
    ``extra`` sets any other zenoh option last (json5 path -> value).
    """

    swarm_id: str = "default"
    agent_id: str = "agent"
    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    config_file: str | None = None
    queue_size: int = 1024
    queue_bytes: int = 64 << 20
    tree_queue: int = 64
    rate_limit: float = 1000.0
    rate_burst: float = 500.0
    query_timeout: float = 2.0
    extra: dict[str, Any] = field(default_factory=dict)  # zenoh json5 path -> value, set last

    def __post_init__(self) -> None:
        validate_id(self.swarm_id, "swarm_id")
        validate_id(self.agent_id, "agent_id")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        for name in ("listen", "connect"):
            value = getattr(self, name) or ()
            if isinstance(value, str):
                value = [part for part in value.split(",") if part]
            object.__setattr__(self, name, tuple(check_endpoint(str(v), name) for v in value))
        if self.mode == "client" and self.listen:
            raise ValueError("a client does not listen: give routers in 'connect' instead")
        if self.mode == "client" and not self.connect and self.config_file is None:
            raise ValueError("a client needs at least one router endpoint in 'connect'")
        if (
            self.queue_size < 1
            or self.queue_bytes < 1
            or self.rate_limit <= 0
            or self.rate_burst < 1
        ):
            raise ValueError("queue sizes, rate_limit and rate_burst must be positive")
        if self.query_timeout <= 0:
            raise ValueError("query_timeout must be positive")

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["listen"], data["connect"] = list(self.listen), list(self.connect)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MeshConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown mesh config keys: {sorted(unknown)}")
        return cls(**data)

    def to_zenoh(self) -> zenoh.Config:
        """The zenoh session configuration this config stands for."""
        listen = list(self.listen)
        if not listen and self.mode == "peer" and self.config_file is None:
            listen = [f"tcp/{LOCALHOST}:0"]
        return session_config(self.mode, listen, self.connect, self.config_file, self.extra)


def session_config(
    mode: str,
    listen: Sequence[str] = (),
    connect: Sequence[str] = (),
    config_file: str | None = None,
    extra: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """A zenoh configuration (every session's and router's): ``config_file`` (zenoh json5) as the
    base, or without one multicast scouting off and zenoh's shared-memory transport off; then
    the mode, the endpoints and ``extra`` (``{"json/path": value}``) over it.

    Shared memory carries nothing of ours (it needs payloads allocated from its pool; ours are
    bytes), yet each session maps its segments and runs its tasks: at 32 agents on 2 cores it
    cost about 100 MB of memory an agent and a sixth of the swarm's speed."""
    if config_file is not None:
        conf = zenoh.Config.from_file(config_file)
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("transport/shared_memory/enabled", "false")
    conf.insert_json5("mode", json.dumps(mode))
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    for path, value in (extra or {}).items():
        conf.insert_json5(path, json.dumps(value))
    return conf


_ENDPOINT = re.compile(r"[a-z][a-z0-9-]*/\S+")
_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?")


def check_endpoint(endpoint: str, what: str = "endpoint") -> str:
    """Return ``endpoint`` if it has zenoh's form ``<protocol>/<address>[?...][#...]``, else raise
    ValueError (zenoh itself would say so with Rust source paths, and only when a session opens).

    >>> check_endpoint("tcp/127.0.0.1:7447")
    'tcp/127.0.0.1:7447'
    >>> check_endpoint("garbage", "connect")
    Traceback (most recent call last):
    ...
    ValueError: connect endpoint 'garbage' is not <protocol>/<address> (e.g. tcp/127.0.0.1:7447)
    """
    if not _ENDPOINT.fullmatch(endpoint):
        raise ValueError(f"{what} endpoint {endpoint!r} is not <protocol>/<address> "
                         f"(e.g. tcp/127.0.0.1:7447)")
    return endpoint


def zenoh_reason(exc: Exception) -> str:
    """A zenoh error as one line: its message, without the Rust source locations it carries.

    >>> zenoh_reason(Exception('Json5Err(Message { msg: "bad port at /x/endpoint.rs:615." }) '
    ...                        'at /x/config.rs:86.'))
    'bad port'
    """
    text = str(exc)
    inner = re.search(r'msg: "(.*?)"', text)
    text = _RUST_LOCATION.sub("", inner.group(1) if inner else text)
    return " ".join(text.split()).rstrip(".")


@dataclass(frozen=True)
class LocalEndpoints:
    """One agent's part of a localhost full mesh: where it listens, whom it connects to."""

    listen: str
    connect: list[str]


def free_ports(n: int, host: str = LOCALHOST) -> list[int]:
    """``n`` distinct TCP ports free on ``host`` right now (bound, read, released together).

    They are drawn below the kernel's ephemeral range: a port the kernel handed out (bind to 0)
    is free only until the process that asked binds it, and meanwhile any outgoing connection on
    the machine (another swarm's zenoh dialling its peers, say) may take it as its source port.
    """
    low = min(_ephemeral_low(), 65536) - 1
    draw = random.SystemRandom()
    ports: list[int] = []
    with ExitStack() as stack:
        for _ in range(100 * n + 1000):
            if len(ports) == n:
                break
            port = draw.randint(FIRST_LISTEN_PORT, low) if low > FIRST_LISTEN_PORT else 0
            sock = stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_STREAM))
            try:
                sock.bind((host, port))
            except OSError:
                continue  # in use: draw again
            if sock.getsockname()[1] not in ports:
                ports.append(sock.getsockname()[1])
    if len(ports) < n:
        raise OSError(f"fewer than {n} free TCP ports on {host} from {FIRST_LISTEN_PORT} to {low}")
    return ports


def _ephemeral_low(path: str = "/proc/sys/net/ipv4/ip_local_port_range") -> int:
    """The first port of the kernel's ephemeral range (Linux; IANA's 49152 elsewhere)."""
    try:
        with open(path) as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 49152


def local_endpoints(n: int, base_port: int | None = None) -> list[LocalEndpoints]:
    """Endpoints for ``n`` peers on this machine, each reaching every other.

    Agent ``i`` listens on its own loopback port and connects to all the others' (zenoh keeps one
    session per pair and retries connections to peers that are not up yet). Ports are
    ``base_port + i`` or, without ``base_port``, ports free now.
    """
    if n < 1:
        raise ValueError("need at least one agent")
    ports = free_ports(n) if base_port is None else [base_port + i for i in range(n)]
    urls = [f"tcp/{LOCALHOST}:{port}" for port in ports]
    return [LocalEndpoints(url, [u for u in urls if u != url]) for url in urls]
