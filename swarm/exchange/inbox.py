"""The bounded hand-off from zenoh's threads to the agent loop, with per-sender rate limits.

Callbacks only do :meth:`Inbox.offer` (a size check, the sender's signature, a token-bucket check
and an append); the agent's loop drains and decodes. When the queue is full the oldest message
goes.

>>> box = Inbox(size=2, rate=100.0, burst=2, max_bytes=10)
>>> [box.offer("clock", "r1", b"x") for _ in range(3)]
[True, True, False]
>>> box.offer("clock", "r2", b"y" * 11)
False
>>> [item[1] for item in box.drain()], box.counters()["dropped_rate"]
(['r1', 'r1'], 1)
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from collections.abc import Callable


class TokenBucket:
    """``rate`` tokens a second, at most ``burst`` saved up; a message costs one."""

    __slots__ = ("rate", "burst", "tokens", "stamp")

    def __init__(self, rate: float, burst: float, now: float) -> None:
        self.rate, self.burst, self.tokens, self.stamp = rate, burst, burst, now

    def take(self, now: float) -> bool:
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class Inbox:
    """A drop-oldest queue of raw messages ``(channel, sender, bytes)`` and counters by reason.

    At most ``size`` messages and ``max_queued_bytes`` bytes wait; a message over ``max_bytes`` is
    refused before its bytes are copied out of zenoh; each sender gets ``rate`` messages a second
    with bursts of ``burst`` (rate state is kept for the last ``max_senders`` senders).
    """

    def __init__(
        self,
        size: int,
        rate: float,
        burst: float,
        max_bytes: int,
        max_queued_bytes: int = 64 << 20,
        max_senders: int = 1024,
        clock: Callable[[], float] = time.monotonic,
        authentic: Callable[[str, bytes], bool] | None = None,
    ) -> None:
        self.size, self.rate, self.burst, self.max_bytes = size, rate, burst, max_bytes
        self.max_senders = max_senders
        self.max_queued_bytes = max(max_queued_bytes, max_bytes)
        self.authentic = authentic
        self._queued_bytes = 0
        self._clock = clock
        self._queue: deque[tuple[str, str, bytes]] = deque()
        self._buckets: dict[str, TokenBucket] = {}
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._nonempty = threading.Event()

    def offer(
        self, channel: str, sender: str, payload: bytes | Callable[[], bytes], size: int = -1
    ):
        """Queue one message; ``payload`` may be a function that makes the bytes (after checks).

        A message that ``authentic(sender, bytes)`` refuses is dropped before it costs its sender
        any rate: a forger cannot use up a member's share. Returns whether it was queued. Never
        blocks beyond a short lock.
        """
        if size < 0:
            size = len(payload)  # type: ignore[arg-type]
        if size > self.max_bytes:
            self._refuse("dropped_too_large")
            return False
        data = bytes(payload() if callable(payload) else payload)
        if self.authentic is not None and not self.authentic(sender, data):
            self._refuse("dropped_auth")
            return False
        with self._lock:
            self._counts["received"] += 1
            bucket = self._buckets.get(sender)
            now = self._clock()
            if bucket is None:
                if len(self._buckets) >= self.max_senders:  # forget the longest-known sender
                    del self._buckets[next(iter(self._buckets))]
                bucket = self._buckets[sender] = TokenBucket(self.rate, self.burst, now)
            if not bucket.take(now):
                self._counts["dropped_rate"] += 1
                return False
            while self._queue and (
                len(self._queue) >= self.size
                or self._queued_bytes + len(data) > self.max_queued_bytes
            ):
                self._queued_bytes -= len(self._queue.popleft()[2])
                self._counts["dropped_queue_full"] += 1
            self._queue.append((channel, sender, data))
            self._queued_bytes += len(data)
            self._nonempty.set()
        return True

    def drain(self) -> list[tuple[str, str, bytes]]:
        """Everything queued, oldest first."""
        with self._lock:
            items = list(self._queue)
            self._queue.clear()
            self._queued_bytes = 0
            self._nonempty.clear()
        return items

    def wait(self, timeout: float | None) -> bool:
        """Block until something is queued (True) or ``timeout`` seconds pass (False)."""
        return self._nonempty.wait(timeout)

    def _refuse(self, reason: str) -> None:
        """Count a message received and refused, at once: a snapshot of the counters never sees
        a message received and not yet refused or queued."""
        with self._lock:
            self._counts["received"] += 1
            self._counts[reason] += 1

    def count(self, reason: str, n: int = 1) -> None:
        with self._lock:
            self._counts[reason] += n

    def forget(self, sender: str) -> None:
        """Drop a sender's rate state (it left)."""
        with self._lock:
            self._buckets.pop(sender, None)

    def counters(self) -> dict[str, int]:
        """Counts by reason, and ``queued``: messages received and waiting here (so received is
        always queued + drained + the drops)."""
        with self._lock:
            return {**self._counts, "queued": len(self._queue)}
