"""Which peers' bundles a robot hears: a radio of limited range that loses some messages.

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
"""

from __future__ import annotations

import hashlib
import math

VERDICTS = ("heard", "out_of_range", "lost")


class Radio:
    """The range and loss of one receiver's radio (``inf`` and 0: it hears every bundle)."""

    def __init__(self, comm_range: float, loss: float, seed: int, receiver: str) -> None:
        self.comm_range, self.loss, self.seed, self.receiver = comm_range, loss, seed, receiver

    def verdict(self, sender: str, sim_time: float, sender_at: tuple[float, float] | None,
                receiver_at: tuple[float, float]) -> str:
        """``heard``, ``out_of_range`` (or, with a finite range, a bundle that says not where it
        was sent from) or ``lost``."""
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
