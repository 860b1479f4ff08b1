"""How far each origin's claims have held: a peer's trees bring their samples S_i (looks and
labels), and where this robot measured ground that looks the same, each sample agrees with what
it measured or not (:meth:`EvolutionaryForest.claims`). An origin whose claims have agreed
often enough, on enough samples, is trusted: its trees may teach ground this robot has not met,
judged by their score alone. One whose claims have not been checked enough yet, or have failed,
gets nothing in. A liar with a valid credential must tell the truth about the ground its
victims know to be heard at all, and a lie about that ground costs it its say.

>>> trust = Reputation(threshold=0.6, proof=10)
>>> trust.hear("r1", agreed=9, checked=10); trust.hear("r2", agreed=2, checked=10)
>>> trust.trusts("r1"), trust.trusts("r2"), trust.trusts("r3")
(True, False, False)
>>> trust.judge("r1", agreed=5, checked=10), trust.judge("r1", agreed=3, checked=3)
('samples disagree', None)

Its samples vouch for a tree only if the tree's own counts read them as labelled: a tree with
none, or whose counts contradict them (its samples true, its leaves lying), is not taken.

>>> trust.examine(read=0, of=0), trust.examine(read=1, of=10), trust.examine(read=9, of=10)
('no samples', 'misreads its samples', None)
"""

from __future__ import annotations

#: why a tree is refused by whom it comes from or what its samples say of it
REFUSALS = ("untrusted", "samples disagree", "no samples", "misreads its samples")


class Reputation:
    """Per origin: its samples checked against this robot's measurements and those that agreed."""

    def __init__(self, threshold: float = 0.6, proof: int = 20) -> None:
        self.threshold = threshold
        self.proof = proof
        self._agreed: dict[str, int] = {}
        self._checked: dict[str, int] = {}

    def hear(self, origin: str, agreed: int, checked: int) -> None:
        """Count ``checked`` samples of ``origin``'s, ``agreed`` of them right."""
        self._agreed[origin] = self._agreed.get(origin, 0) + int(agreed)
        self._checked[origin] = self._checked.get(origin, 0) + int(checked)

    def trusts(self, origin: str) -> bool:
        """Whether ``origin``'s claims were checked on ``proof`` samples at least, and enough
        of them agreed (:meth:`_held`)."""
        return self._held(self._agreed.get(origin, 0), self._checked.get(origin, 0))

    def judge(self, origin: str, agreed: int, checked: int) -> str | None:
        """Count one tree's checked samples for its origin; why not to take it ("untrusted": its
        origin is not trusted; "samples disagree": its own samples, enough to judge by, do not
        hold), or None to take it."""
        self.hear(origin, agreed, checked)
        if not self.trusts(origin):
            return "untrusted"
        if checked >= self.proof and not self._held(agreed, checked):
            return "samples disagree"
        return None

    def examine(self, read: int, of: int) -> str | None:
        """Why not to take a tree whose counts read ``read`` of its ``of`` samples as labelled
        (:meth:`Tree.reads`): "no samples" (nothing vouches for it), "misreads its samples"
        (the share read, counting one more read and one more not, below ``threshold``); or
        None."""
        if of == 0:
            return "no samples"
        if (read + 1) / (of + 2) < self.threshold:
            return "misreads its samples"
        return None

    def _held(self, agreed: int, checked: int) -> bool:
        """``proof`` samples checked at least, and the share that agreed (counting one more that
        did and one more that did not) ``threshold`` or more."""
        return checked >= self.proof and (agreed + 1) / (checked + 2) >= self.threshold

    def state(self) -> dict:
        return {"agreed": dict(self._agreed), "checked": dict(self._checked)}

    def load_state(self, state: dict) -> None:
        self._agreed = {str(k): int(v) for k, v in state.get("agreed", {}).items()}
        self._checked = {str(k): int(v) for k, v in state.get("checked", {}).items()}
