"""Which peers' bundles a robot hears: a radio of limited range that loses some messages, and
the fan-out that decides whom a bundle is sent to at all.

A bundle is heard when its sender was within ``comm_range`` metres of the receiver at the sim
time it was sent (both positions at that instant, so the decision does not depend on when the
bytes arrived), and then lost with probability ``loss``, drawn from a hash of the run's seed,
the sender, the receiver and the bundle's sim time (not from the wall clock, nor from the
sender's wire ``seq``, which starts at the Unix time), so a run repeats from its seed.

>>> radio = Radio(comm_range=5.0, loss=0.0, seed=1, receiver="robot0")
>>> radio.verdict("robot1", 4.0, sender_at=(3.0, 4.0), receiver_at=(0.0, 0.0))
'heard'
>>> radio.verdict("robot1", 4.0, sender_at=(3.0, 4.1), receiver_at=(0.0, 0.0))
'out_of_range'
>>> Radio(math.inf, 1.0, 1, "robot0").verdict("robot1", 4.0, None, (0.0, 0.0))
'lost'

With a :class:`Fanout` of 2 among five robots, each bundle goes to two peers, the next ones
round the ring of the roster, at offsets that move on by two every share instant:

>>> ring = Fanout(2, [f"robot{i}" for i in range(5)], share_period=2.0)
>>> [ring.receivers("robot0", t) for t in (0.0, 2.0, 4.0)]
[['robot1', 'robot2'], ['robot3', 'robot4'], ['robot1', 'robot2']]
>>> ring.sends_to("robot4", "robot1", 2.0), ring.sends_to("robot4", "robot1", 4.0)
(False, True)
"""

from __future__ import annotations

import hashlib
import math

VERDICTS = ("heard", "out_of_range", "lost", "not_sent_here")
EPSILON = 1e-6  # sim seconds: sums of control periods that should meet differ in their last bits


class Fanout:
    """Whom each bundle is sent to: ``fanout`` peers (0, or at least all the others: every one).

    Members stand on a ring in the roster's order. At share instant ``k`` (sim time over
    ``share_period``) member ``i`` sends to those at ``i + 1 + o`` for the ``fanout`` offsets
    ``o = (k * fanout + j) mod (n - 1)``: every member receives exactly ``fanout`` bundles an
    instant, and hears every other member at least once every ``ceil((n - 1) / fanout)``
    instants. Sender and receiver both compute it from the roster and the sim time alone, so
    each knows whose bundle it must wait for (docs/wire.md, Lockstep)."""

    def __init__(self, fanout: int, members: list[str] | tuple[str, ...], share_period: float
                 ) -> None:
        self.members = sorted(members)
        self.fanout, self.share_period = fanout, share_period
        self._index = {member: i for i, member in enumerate(self.members)}
        #: whether some bundles go to fewer than all the other members
        self.limits = 0 < fanout < len(self.members) - 1

    def instant(self, sim_time: float) -> int:
        """The share instant of a bundle sent at ``sim_time`` (a robot shares at the first
        control step at or past each multiple of ``share_period``)."""
        return math.floor(sim_time / self.share_period + EPSILON)

    def receivers(self, sender: str, sim_time: float) -> list[str] | None:
        """The members ``sender``'s bundle of ``sim_time`` goes to (None: every one)."""
        if not self.limits or sender not in self._index:
            return None
        n, i, k = len(self.members), self._index[sender], self.instant(sim_time)
        return [self.members[(i + 1 + (k * self.fanout + j) % (n - 1)) % n]
                for j in range(self.fanout)]

    def sends_to(self, sender: str, receiver: str, sim_time: float) -> bool:
        """Whether ``sender``'s bundle of ``sim_time`` goes to ``receiver`` (a member not on the
        roster is not limited)."""
        if not self.limits or sender not in self._index or receiver not in self._index:
            return True
        n = len(self.members)
        offset = (self._index[receiver] - self._index[sender]) % n - 1
        return (offset - self.instant(sim_time) * self.fanout) % (n - 1) < self.fanout


class Radio:
    """The range and loss of one receiver's radio (``inf`` and 0: it hears every bundle), and
    the fan-out its peers send by (None: every bundle comes to it)."""

    def __init__(self, comm_range: float, loss: float, seed: int, receiver: str,
                 fanout: Fanout | None = None) -> None:
        self.comm_range, self.loss, self.seed, self.receiver = comm_range, loss, seed, receiver
        self.fanout = fanout

    def verdict(self, sender: str, sim_time: float, sender_at: tuple[float, float] | None,
                receiver_at: tuple[float, float]) -> str:
        """``heard``, ``not_sent_here`` (the fan-out sent it to other members: a catch-up reply,
        or a replay), ``out_of_range`` (or, with a finite range, a bundle that says not where it
        was sent from) or ``lost``."""
        if self.fanout is not None and not self.fanout.sends_to(sender, self.receiver, sim_time):
            return "not_sent_here"
        if math.isfinite(self.comm_range) and (
                sender_at is None or math.dist(sender_at, receiver_at) > self.comm_range):
            return "out_of_range"
        if self.loss > 0 and self._draw(sender, sim_time) < self.loss:
            return "lost"
        return "heard"

    def _draw(self, sender: str, sim_time: float) -> float:
        """A uniform number in [0, 1) fixed by (seed, sender, receiver, the bundle's sim ms)."""
        key = f"{self.seed}/{sender}/{self.receiver}/{round(sim_time * 1000)}".encode()
        digest = hashlib.blake2b(key, digest_size=8).digest()
        return int.from_bytes(digest, "little") / 2**64
