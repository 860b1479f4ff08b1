"""Key expressions of one swarm: every key lives under ``swarm/<swarm_id>/``, so swarms never mix.

>>> Keys("demo", "r1").trees
'swarm/demo/trees/r1'
>>> Keys("demo", "r1").all_of("alive")
'swarm/demo/alive/*'
>>> Keys.agent_of("swarm/demo/pose/r2")
'r2'
>>> Keys("demo", "r1").to("r2", "trees"), Keys("demo", "r2").inbox("trees")
('swarm/demo/to/r2/trees/r1', 'swarm/demo/to/r2/trees/*')
"""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "swarm"
#: Channels a message travels on, one per message kind (the codec's ``KINDS`` are these); each
#: agent puts on ``swarm/<swarm_id>/<channel>/<agent_id>``.
CHANNELS = ("trees", "pose", "clock", "bye")
TREES = "trees"
ALIVE = "alive"  # liveliness tokens (membership)
BEST = "best"  # queryables answering with the agent's current best bundle
TO = "to"  # swarm/<swarm_id>/to/<receiver>/<channel>/<sender>: sent to one member only

MAX_ID_LEN = 64
_FORBIDDEN = set("*$/#?")


def validate_id(value: str, what: str = "id") -> str:
    """Return ``value`` if it is a safe key chunk, else raise ValueError.

    An id is 1..64 printable characters without whitespace, none of ``* $ / # ?``, and does not
    start with ``@`` (zenoh's verbatim chunks).

    >>> validate_id("robot-0")
    'robot-0'
    >>> validate_id("a/b")
    Traceback (most recent call last):
    ...
    ValueError: id 'a/b' may not contain any of '*$/#?'
    """
    if not isinstance(value, str) or not value:
        raise ValueError(f"{what} must be a non-empty string, got {value!r}")
    if len(value) > MAX_ID_LEN:
        raise ValueError(f"{what} {value!r} is longer than {MAX_ID_LEN} characters")
    if _FORBIDDEN & set(value):
        raise ValueError(f"{what} {value!r} may not contain any of '*$/#?'")
    if not value.isprintable() or any(ch.isspace() for ch in value):
        raise ValueError(f"{what} {value!r} may not contain whitespace or control characters")
    if value.startswith("@"):
        raise ValueError(f"{what} {value!r} may not start with '@'")
    return value


@dataclass(frozen=True)
class Keys:
    """The key expressions one agent of one swarm uses."""

    swarm_id: str
    agent_id: str

    def __post_init__(self) -> None:
        validate_id(self.swarm_id, "swarm_id")
        validate_id(self.agent_id, "agent_id")

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.swarm_id}"

    def own(self, channel: str) -> str:
        """This agent's concrete key on ``channel``."""
        return f"{self.prefix}/{channel}/{self.agent_id}"

    def of(self, channel: str, agent_id: str) -> str:
        return f"{self.prefix}/{channel}/{validate_id(agent_id, 'agent_id')}"

    def all_of(self, channel: str) -> str:
        """Wildcard over every agent's key on ``channel``."""
        return f"{self.prefix}/{channel}/*"

    def to(self, receiver: str, channel: str) -> str:
        """This agent's key on ``channel`` for a message to ``receiver`` alone."""
        return f"{self.prefix}/{TO}/{validate_id(receiver, 'agent_id')}/{channel}/{self.agent_id}"

    def inbox(self, channel: str) -> str:
        """Wildcard over every agent's messages on ``channel`` to this agent alone."""
        return f"{self.prefix}/{TO}/{self.agent_id}/{channel}/*"

    @property
    def trees(self) -> str:
        return self.own("trees")

    @property
    def pose(self) -> str:
        return self.own("pose")

    @property
    def clock(self) -> str:
        return self.own("clock")

    @property
    def bye(self) -> str:
        return self.own("bye")

    @property
    def alive(self) -> str:
        return self.own(ALIVE)

    @property
    def best(self) -> str:
        return self.own(BEST)

    @staticmethod
    def agent_of(key: str) -> str:
        """The agent id of a concrete key (its last chunk)."""
        return key.rsplit("/", 1)[-1]

    @staticmethod
    def channel_of(key: str) -> str:
        """The channel of a concrete key (its second-to-last chunk)."""
        parts = key.split("/")
        return parts[-2] if len(parts) >= 2 else ""
