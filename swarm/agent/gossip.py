"""What the agent needs from the network, declared here so that the agent never imports zenoh.

Trees cross as plain data: a *tree offer* is a dict
``{"tree": Tree.to_dict(), "fitness": float, "origin": str, "age": int, "samples": S}`` with ``S``
the tree's samples ``{"x": (n, features) float32 looks, "y": (n,) indices into the tree's
classes}`` or None; received offers also
carry ``"sender"`` (the agent id they came from) and ``"sim_time"`` (the sender's sim time when it
published them). ``swarm.exchange.mesh.Mesh`` satisfies this protocol.
"""

from __future__ import annotations

from typing import Any, Protocol


class Gossip(Protocol):
    """The small interface the agent loop uses to share with its peers."""

    agent_id: str

    def publish_trees(self, offers: list[dict[str, Any]], sim_time: float) -> None:
        """Send this agent's fittest trees to every peer (kept for late joiners' queries)."""

    def take_trees(self) -> list[dict[str, Any]]:
        """Tree offers decoded and validated since the last call, oldest first."""

    def publish_clock(self, sim_time: float) -> None:
        """Tell peers how far this agent's simulation has run."""

    def peer_clocks(self) -> dict[str, float]:
        """Last sim time heard from each *live* peer (a peer that left is not in it)."""

    def publish_pose(self, sim_time: float, x: float, y: float, yaw: float) -> None:
        """Share this robot's pose (for other robots' viewers)."""

    def peers(self) -> set[str]:
        """Ids of the peers alive now."""

    def counters(self) -> dict[str, int]:
        """Inbound message counters by reason (received, decoded, dropped_*)."""

    def close(self) -> None:
        """Say goodbye and release the session."""
