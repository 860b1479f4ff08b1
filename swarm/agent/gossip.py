"""What the agent needs from the network, declared here so that the agent never imports zenoh.

Trees cross as plain data: a *tree offer* is a dict
``{"tree": Tree.to_dict(), "fitness": float, "origin": str, "age": int, "samples": S}`` with ``S``
the tree's samples ``{"x": (n, features) float32 looks, "y": (n,) indices into the tree's
classes}`` or None; received offers also
carry ``"sender"`` (the agent id they came from), ``"sim_time"`` (the sender's sim time when it
published them), ``"at"`` (the sender's ``(x, y)`` then, or None) and ``"key"`` (the identity of
the tree's structure, computed by the receiver); one whose key the agent named in
:meth:`Gossip.skip_trees` may come with ``"tree"`` and ``"samples"`` None.
``swarm.exchange.mesh.Mesh`` satisfies this protocol. :class:`Lockstep` keeps a robot's sim time
in step with its peers over it.
"""

from __future__ import annotations

import time as wallclock
from collections.abc import Callable, Container
from typing import Any, Protocol

from swarm.agent.radio import EPSILON, Fanout

RETICK_WALL = 1.0  # wall seconds before its first repeat of its clock while it waits (a safety
#                    net: the mesh answers a newcomer's token with its clock at once); each
#                    later repeat of the same wait comes twice as long after, at most
RETICK_MAX = 8.0  # wall seconds apart (at 64 robots, repeats once a second were most messages)
LOOK_WALL = 0.01  # at most this many wall seconds between looks at the peers while it waits
#                   with no message arriving (a peer's token going wakes no one)


class Gossip(Protocol):
    """The small interface the agent loop uses to share with its peers."""

    agent_id: str

    def publish_trees(self, offers: list[dict[str, Any]], sim_time: float,
                      at: tuple[float, float] | None = None, to: list[str] | None = None) -> None:
        """Send this agent's fittest trees, from where it is (``at``), to the members ``to``
        (None: every peer; kept for late joiners' queries). The bundle tells them ``sim_time``
        as a clock tick would."""

    def roster(self) -> list[str]:
        """Every member of the swarm (this agent too), sorted."""

    def expect_bundles(self, sent_here: Callable[[str, float], bool]) -> None:
        """Which peers' bundles are sent to this agent: ``sent_here(sender, sim_time)``."""

    def take_trees(self) -> list[dict[str, Any]]:
        """Tree offers decoded and validated since the last call, oldest first."""

    def skip_trees(self, keys: Container[str]) -> None:
        """Trees whose keys are in ``keys`` (a container the agent keeps adding to) need not be
        decoded: the agent has judged them already."""

    def publish_clock(self, sim_time: float, to: list[str] | None = None) -> None:
        """Tell the members ``to`` (None: every peer) how far this agent's simulation has run."""

    def peer_clocks(self) -> dict[str, float]:
        """Last sim time heard from each *live* peer (a peer that left is not in it)."""

    def publish_pose(self, sim_time: float, x: float, y: float, yaw: float) -> None:
        """Share this robot's pose (for other robots' viewers)."""

    def peers(self) -> set[str]:
        """Ids of the peers alive now."""

    def wait(self, timeout: float | None = None) -> bool:
        """Block until a message arrives (True) or ``timeout`` wall seconds pass (False)."""

    def counters(self) -> dict[str, int]:
        """Inbound message counters by reason (received, decoded, dropped_*)."""

    def close(self) -> None:
        """Say goodbye and release the session."""


class Lockstep:
    """Sim time kept in step with the live peers, over a :class:`Gossip`.

    The robot ticks its clock every ``clock_period`` sim seconds, never runs more than
    ``lag_bound`` ahead of the slowest peer it holds to, and meets every one at each share
    instant (:meth:`meet`), so that what it adopts and when depends on seeds, not machine speed.
    A peer that leaves stops counting. One that stays but whose clock stands still for
    ``peer_grace`` wall seconds while it holds this robot back (``startup_grace`` while it has not
    moved once since it was first heard: starting a robot is slow) is *released*: it holds nothing
    back until its clock is within ``lag_bound`` again, and the run has lost its determinism
    (:attr:`events` say which peer, when and why). A peer first heard more than ``lag_bound``
    behind (one that came back) is released the same way, so that it catches up without
    stalling the others. With a ``fanout``, from a share instant until the next it holds only
    to the peers whose bundle of that instant comes to it (a peer whose bundle went elsewhere
    has nothing this robot must wait for; before its first share instant it holds to every
    peer), and sends its clock only to those its own bundle of the instant goes to. The step
    into the next instant waits for no one: those peers have moved on to send to others, and
    the meeting at the instant waits for the peers whose bundles of it come here.
    ``on_change(peer, "joined" | "left", t)`` hears of every change of membership;
    ``stopped()`` ends any wait.
    """

    def __init__(
        self,
        gossip: Gossip,
        lag_bound: float,
        clock_period: float,
        peer_grace: float,
        startup_grace: float = 0.0,
        on_change: Callable[[str, str, float], None] = lambda peer, change, t: None,
        stopped: Callable[[], bool] = lambda: False,
        fanout: Fanout | None = None,
    ) -> None:
        self.gossip = gossip
        self.lag_bound = lag_bound
        self.clock_period = clock_period
        self.peer_grace = peer_grace
        self.startup_grace = max(startup_grace, peer_grace)
        self._started: set[str] = set()  # peers whose clock moved since first heard
        self.on_change = on_change
        self.stopped = stopped
        self.fanout = fanout
        self.members: set[str] = set()
        self.max_lag = 0.0      # sim seconds it ever stepped to ahead of the slowest peer held to
        self.events: list[dict[str, Any]] = []  # peers released and back, in order
        self._released: set[str] = set()
        self._moved: dict[str, tuple[float | None, float]] = {}  # peer: (clock, wall when set)
        self._polled = wallclock.monotonic()  # when it last looked at its peers' clocks
        self._next_tick = 0.0
        self._met: float | None = None  # the share instant it last met its peers at

    def state(self) -> dict[str, Any]:
        """What a resumed robot takes up again (wall-clock watches start afresh)."""
        return {"members": sorted(self.members), "max_lag": self.max_lag,
                "events": list(self.events), "next_tick": self._next_tick, "met": self._met}

    def load_state(self, saved: dict[str, Any]) -> None:
        self.members = set(saved["members"])
        self.max_lag = float(saved["max_lag"])
        self.events = [dict(e) for e in saved["events"]]
        self._next_tick = float(saved["next_tick"])
        self._met = saved.get("met")

    @property
    def deterministic(self) -> bool:
        """Whether every peer was held to all along (no release: the run depends on seeds)."""
        return not any(e["event"] == "released" for e in self.events)

    def join(self, expect_peers: int, timeout: float) -> None:
        """Wait (at most ``timeout`` wall seconds) until ``expect_peers`` peers are alive."""
        deadline = wallclock.monotonic() + timeout
        while (len(self.gossip.peers()) < expect_peers and wallclock.monotonic() < deadline
               and not self.stopped()):
            wallclock.sleep(0.01)

    def advance(self, t: float, step: float) -> None:
        """Before stepping from ``t`` by ``step``: tick when due, and wait while the step would
        take it more than ``lag_bound`` ahead of the slowest peer held to."""
        if t >= self._next_tick:
            self._tick(t)
        if self._limited and self.fanout.instant(t + step) > self.fanout.instant(self._met):
            return  # into the next share instant: meet() there waits for that instant's senders
        ahead = t + step - self.lag_bound - EPSILON
        self._wait_until(lambda clock: clock >= ahead, t, t + step, self._met)

    def meet(self, t: float, told: bool = False) -> None:
        """A share instant: tell the peers it is at ``t`` (unless ``told``: the bundle it just
        sent at ``t`` said so) and wait until every one held is."""
        self._met = t
        if told:
            self._next_tick_after(t)
        else:
            self._tick(t)
        self._wait_until(lambda clock: clock >= t - EPSILON, t, t, t)

    def _tick(self, t: float) -> None:
        """Publish the clock, and set the next tick on the ``clock_period`` grid after ``t``."""
        self._publish_clock(t)
        self._next_tick_after(t)

    @property
    def _limited(self) -> bool:
        """Whether it holds to some peers only: a fan-out that limits, and an instant met."""
        return self.fanout is not None and self.fanout.limits and self._met is not None

    def _publish_clock(self, t: float) -> None:
        """To the peers that hold to it (every one, without a fan-out or before it first met)."""
        self.gossip.publish_clock(
            t, to=self.fanout.receivers(self.gossip.agent_id, self._met) if self._limited
            else None)

    def _next_tick_after(self, t: float) -> None:
        while self._next_tick <= t:
            self._next_tick += self.clock_period

    def _wait_until(self, ready: Callable[[float], bool], t: float, to: float,
                    instant: float | None) -> None:
        """Block until every peer held to at share ``instant`` (None: every peer) has a clock
        that is ``ready`` for the robot at ``t`` to step to ``to``; a peer that leaves or is
        released stops counting, and a member not heard yet holds it back (as 0). (With a
        fan-out, a clock counted may be instants old while it waits: how far ahead it got is
        measured when it steps on.)

        While waiting it repeats its own clock (``t``), after ``RETICK_WALL`` and then backing
        off: a peer that joined or came back since the last tick would otherwise never hear it,
        and each would wait for the other."""
        limited = instant is not None and self._limited
        me = self.gossip.agent_id
        retick = RETICK_WALL
        began = wallclock.monotonic()  # a peer held back for less than this wait is not late
        next_tick = began + retick
        while True:
            clocks = self.gossip.peer_clocks()
            members = self.gossip.peers()
            if members != self.members:
                self._membership_changed(members, t)
            now = wallclock.monotonic()
            self._watch(clocks, t, now)
            held = [p for p in sorted(members) if p not in self._released
                    and (not limited or self.fanout.sends_to(p, me, instant))]
            waiting_for = [p for p in held if not ready(clocks.get(p, 0.0))]
            if not waiting_for or self.stopped():
                heard = [clocks[p] for p in held if p in clocks]
                if heard:
                    self.max_lag = max(self.max_lag, to - min(heard))
                return
            for peer in waiting_for:
                grace = self.peer_grace if peer in self._started else self.startup_grace
                if now - max(self._moved[peer][1], began) > grace:
                    self._release(peer, t, f"its clock stood at {clocks.get(peer)} for "
                                           f"{grace:g} wall s")
            if now >= next_tick:
                self._publish_clock(t)
                retick = min(2 * retick, RETICK_MAX)
                next_tick = now + retick
            # woken by a message, not a poll (32 robots that slept 0.5 ms a look starved
            # each other of CPU)
            self.gossip.wait(LOOK_WALL)

    def _watch(self, clocks: dict[str, float], t: float, now: float) -> None:
        """Note when each member's clock last moved; release one first heard far behind, and
        hold to a released one again once it is within ``lag_bound``. After a pause of its own
        (stopped, or starved of CPU) longer than the grace, every clock counts as just moved: it
        was this robot that stood still."""
        if now - self._polled > self.peer_grace:
            self._moved = {peer: (clock, now) for peer, (clock, _) in self._moved.items()}
        self._polled = now
        for peer in self.members:
            clock = clocks.get(peer)
            seen = self._moved.get(peer)
            if seen is not None and seen[0] == clock:
                continue
            self._moved[peer] = (clock, now)
            if seen is not None and seen[0] is not None:
                self._started.add(peer)
            if clock is None:
                continue
            behind = clock < t - self.lag_bound
            if peer in self._released and not behind:
                self._released.discard(peer)
                self._note("held", peer, t, f"its clock is back at {clock:g}")
            elif behind and (seen is None or seen[0] is None) and peer not in self._released:
                self._release(peer, t, f"first heard at {clock:g}, more than the lag bound behind")

    def _release(self, peer: str, t: float, why: str) -> None:
        self._released.add(peer)
        self._note("released", peer, t, why)

    def _note(self, event: str, peer: str, t: float, why: str) -> None:
        self.events.append({"t": round(t, 3), "peer": peer, "event": event, "why": why})

    def _membership_changed(self, members: set[str], t: float) -> None:
        for change, peers in (("joined", members - self.members),
                              ("left", self.members - members)):
            for peer in sorted(peers):
                self.on_change(peer, change, t)
                if change == "left":
                    self._moved.pop(peer, None)
                    self._started.discard(peer)
                    self._released.discard(peer)
        self.members = set(members)
