"""What the agent needs from the network, declared here so that the agent never imports zenoh.

Trees cross as plain data: a *tree offer* is a dict
``{"tree": Tree.to_dict(), "fitness": float, "origin": str, "age": int, "samples": S}`` with ``S``
the tree's samples ``{"x": (n, features) float32 looks, "y": (n,) indices into the tree's
classes}`` or None; received offers also
carry ``"sender"`` (the agent id they came from), ``"sim_time"`` (the sender's sim time when it
published them) and ``"at"`` (the sender's ``(x, y)`` then, or None).
``swarm.exchange.mesh.Mesh`` satisfies this protocol. :class:`Lockstep` keeps a robot's sim time
in step with its peers over it.
"""

from __future__ import annotations

import time as wallclock
from collections.abc import Callable
from typing import Any, Protocol

RETICK_WALL = 0.05  # wall seconds between repeats of its clock while it waits for peers


class Gossip(Protocol):
    """The small interface the agent loop uses to share with its peers."""

    agent_id: str

    def publish_trees(self, offers: list[dict[str, Any]], sim_time: float,
                      at: tuple[float, float] | None = None) -> None:
        """Send this agent's fittest trees, from where it is (``at``), to every peer (kept for
        late joiners' queries)."""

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


class Lockstep:
    """Sim time kept in step with the live peers, over a :class:`Gossip`.

    The robot ticks its clock every ``clock_period`` sim seconds, never runs more than
    ``lag_bound`` ahead of the slowest live peer, and meets every live peer at each share instant
    (:meth:`meet`), so that what it adopts and when depends on seeds, not machine speed. A peer
    that leaves stops counting; one that stays but does not advance for ``peer_wait`` wall
    seconds is waited for no longer (counted in ``peer_waits``). ``on_change(peer, "joined" |
    "left", t)`` hears of every change of membership; ``stopped()`` ends any wait.
    """

    def __init__(
        self,
        gossip: Gossip,
        lag_bound: float,
        clock_period: float,
        peer_wait: float,
        on_change: Callable[[str, str, float], None] = lambda peer, change, t: None,
        stopped: Callable[[], bool] = lambda: False,
    ) -> None:
        self.gossip = gossip
        self.lag_bound = lag_bound
        self.clock_period = clock_period
        self.peer_wait = peer_wait
        self.on_change = on_change
        self.stopped = stopped
        self.members: set[str] = set()
        self.max_lag = 0.0      # sim seconds it was ever ahead of the slowest peer heard
        self.peer_waits = 0     # waits given up after peer_wait
        self._next_tick = 0.0

    def join(self, expect_peers: int, timeout: float) -> None:
        """Wait (at most ``timeout`` wall seconds) until ``expect_peers`` peers are alive."""
        deadline = wallclock.monotonic() + timeout
        while (len(self.gossip.peers()) < expect_peers and wallclock.monotonic() < deadline
               and not self.stopped()):
            wallclock.sleep(0.01)

    def advance(self, t: float, step: float) -> None:
        """Before stepping from ``t`` by ``step``: tick when due, and wait while the step would
        take it more than ``lag_bound`` ahead of the slowest live peer."""
        if t >= self._next_tick:
            self.gossip.publish_clock(t)
            self._next_tick += self.clock_period
        ahead = t + step - self.lag_bound
        self._wait_until(lambda clocks: all(c >= ahead for c in clocks), t)

    def meet(self, t: float) -> None:
        """A share instant: tell the peers it is at ``t`` and wait until every live one is."""
        self.gossip.publish_clock(t)
        self._wait_until(lambda clocks: all(c >= t for c in clocks), t)

    def _wait_until(self, ready: Callable[[list[float]], bool], t: float) -> None:
        """Block until ``ready(clocks of the live peers)``; a peer that leaves stops counting.

        While waiting it repeats its own clock (``t``): a peer that joined or came back since the
        last tick would otherwise never hear it, and each would wait for the other."""
        deadline = None
        next_tick = wallclock.monotonic() + RETICK_WALL
        while True:
            clocks = self.gossip.peer_clocks()
            members = self.gossip.peers()
            if members != self.members:
                self._membership_changed(members, t)
            # a member not heard yet (just joined or back) holds this one back, but has no lag
            live = [clocks.get(p, 0.0) for p in members]
            heard = [clocks[p] for p in members if p in clocks]
            if heard:
                self.max_lag = max(self.max_lag, t - min(heard))
            if ready(live) or self.stopped():
                return
            now = wallclock.monotonic()
            deadline = deadline or now + self.peer_wait
            if now > deadline:
                self.peer_waits += 1
                return
            if now >= next_tick:
                self.gossip.publish_clock(t)
                next_tick = now + RETICK_WALL
            wallclock.sleep(0.0005)

    def _membership_changed(self, members: set[str], t: float) -> None:
        for change, peers in (("joined", members - self.members),
                              ("left", self.members - members)):
            for peer in sorted(peers):
                self.on_change(peer, change, t)
        self.members = set(members)
