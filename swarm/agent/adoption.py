"""How much say each origin gets: at most ``per_share`` adopted trees per origin per share
instant, so that a member that sends trees faster than its share (a flood of lies, say) gets no
more into the forest than one that shares honestly. An honest robot sends one bundle of
``share_trees`` trees a share period, so it never meets the quota.

>>> quota = AdoptionQuota(per_share=1)
>>> quota.allows("r1", 2.0)
True
>>> quota.spend("r1", 2.0)
>>> quota.allows("r1", 2.0), quota.allows("r2", 2.0), quota.allows("r1", 4.0)
(False, True, True)
"""

from __future__ import annotations


class AdoptionQuota:
    """Trees adopted per origin at the current share instant."""

    def __init__(self, per_share: int = 1) -> None:
        self.per_share = per_share
        self._instant: float | None = None
        self._spent: dict[str, int] = {}

    def allows(self, origin: str, t: float) -> bool:
        """Whether a tree of ``origin`` may still be adopted at share instant ``t``."""
        if t != self._instant:
            self._instant, self._spent = t, {}
        return self._spent.get(origin, 0) < self.per_share

    def state(self) -> dict:
        """The current instant and what was spent in it (for a checkpoint)."""
        return {"instant": self._instant, "spent": dict(self._spent)}

    def load_state(self, state: dict) -> None:
        instant = state["instant"]
        self._instant = None if instant is None else float(instant)
        self._spent = {str(k): int(v) for k, v in state["spent"].items()}

    def spend(self, origin: str, t: float) -> None:
        """Count a tree of ``origin`` adopted at ``t``."""
        self.allows(origin, t)
        self._spent[origin] = self._spent.get(origin, 0) + 1
