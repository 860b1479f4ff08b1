"""Which signed messages are new: a replayed message is genuine, so only its ``seq`` gives it away.

A sender's ``seq`` increases over all its messages and across its restarts (the reference mesh
starts it at the Unix time in microseconds). Per sender a receiver keeps: the last ``seq`` taken of
each of ``clock`` and ``pose`` (a newer one must be above it), the ``seq`` of its last ``bye``
(everything after must be above it) and the last ``window`` tree bundles' seqs. A bundle is new if
it is not among them and, once ``window`` are kept, not older than all of them: a bundle returned
by a catch-up query may arrive after newer messages, and is news if not seen. A bundle is a clock
tick too, so a clock older than the newest bundle taken is not new either (a genuine clock that
was sent to another member and is put again by someone else says nothing the bundle did not).

>>> fresh = Freshness()
>>> fresh.accept("r1", "clock", 5), fresh.accept("r1", "clock", 5), fresh.accept("r1", "clock", 4)
(True, False, False)
>>> fresh.accept("r1", "trees", 3), fresh.accept("r1", "trees", 3)
(True, False)
>>> fresh.accept("r1", "clock", 6), fresh.accept("r1", "trees", 8), fresh.accept("r1", "clock", 7)
(True, True, False)
>>> fresh.accept("r1", "bye", 9), fresh.accept("r1", "trees", 8), fresh.accept("r1", "pose", 10)
(True, False, True)
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

WINDOW = 64  # tree bundles' seqs remembered per sender


@dataclass
class _Sender:
    floor: int = -1  # the seq of its last bye: nothing at or below it is new
    last: dict[str, int] = field(default_factory=dict)  # clock, pose: the last seq taken
    bundles: deque[int] = field(default_factory=lambda: deque(maxlen=WINDOW))


class Freshness:
    """Replay windows of every sender heard (a roster member: their number is bounded)."""

    def __init__(self, window: int = WINDOW) -> None:
        self.window = window
        self._senders: dict[str, _Sender] = {}

    def accept(self, sender: str, kind: str, seq: int) -> bool:
        """Whether message ``seq`` of ``kind`` from ``sender`` is new; if so it is remembered."""
        state = self._senders.setdefault(sender, _Sender(bundles=deque(maxlen=self.window)))
        if seq <= state.floor:
            return False
        if kind == "trees":
            seen = state.bundles
            if seq in seen or (len(seen) == self.window and seq < min(seen)):
                return False
            seen.append(seq)
            return True
        if kind == "bye":
            if seq <= max([*state.last.values(), *state.bundles], default=-1):
                return False
            state.floor = seq
            return True
        newest_bundle = max(state.bundles, default=-1) if kind == "clock" else -1
        if seq <= state.last.get(kind, -1) or seq < newest_bundle:
            return False
        state.last[kind] = seq
        return True
