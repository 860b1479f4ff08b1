"""Stopping on a signal without a deadlock: a handler that only sets a flag.

Python runs a signal handler in the main thread between two bytecodes. A handler that calls
``threading.Event.set`` can run while the main thread is inside ``Event.wait`` on the same event,
holding its lock: ``set`` then waits for that lock forever. CI caught the rogue peer in just that
state on SIGTERM (the stack in its log: ``Condition.wait`` -> ``_acquire_restore`` -> the handler
-> ``Event.set`` -> ``__enter__``). A :class:`StopFlag` is set with a plain assignment, and the
loop that reads it sleeps with :func:`time.sleep`, which holds no lock.

>>> import os
>>> flag = StopFlag(signal.SIGUSR2)
>>> flag.raised, flag.sleep(0.0)
(False, False)
>>> os.kill(os.getpid(), signal.SIGUSR2)
>>> flag.sleep(0.0)
True
>>> flag.restore()
"""

from __future__ import annotations

import signal
import time


class StopFlag:
    """Set when one of ``signums`` arrives (their handlers, from the main thread)."""

    def __init__(self, *signums: int) -> None:
        self.raised = False
        self._previous = {s: signal.signal(s, self._raise) for s in signums}

    def _raise(self, signum, frame) -> None:
        self.raised = True

    def sleep(self, seconds: float) -> bool:
        """Sleep ``seconds``; whether a stop was asked for."""
        time.sleep(seconds)
        return self.raised

    def restore(self) -> None:
        """Put back the handlers there were before."""
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
