"""How far each origin's claims have held: a peer's trees bring their samples S_i (looks and
labels), and where this robot measured ground that looks the same, its own sample there bears
witness: the claim agrees with what it measured or not (:meth:`EvolutionaryForest.claims`). An
origin whose claims have agreed at enough witnesses, and at enough of them, is trusted: its
trees may teach ground this robot has not met, judged by their score alone. One whose claims
have not met enough witnesses yet, or have failed, gets nothing in. A liar with a valid
credential must tell the truth about the ground its victims know to be heard at all, and a lie
about that ground costs it its say.

Each witness counts once per origin, with the verdict of the latest claim it met: the same
claim sent again, or a hundred claims about one patch of ground, are one piece of evidence (a
liar that resends a claim that happened to hold would otherwise buy trust with copies).

>>> trust = Reputation(threshold=0.6, proof=10)
>>> trust.hear("r1", range(10), [True] * 9 + [False]); trust.hear("r2", range(10), [False] * 10)
>>> trust.trusts("r1"), trust.trusts("r2"), trust.trusts("r3")
(True, False, False)
>>> trust.hear("r3", [4] * 10, [True] * 10); trust.trusts("r3")  # one witness, not ten
False
>>> trust.judge("r1", range(10, 20), [True] * 5 + [False] * 5), trust.judge("r1", [7], [True])
('samples disagree', None)

Nor may its claims fail at nearly every witness of one kind of ground (the witnesses' own
labels, ``kinds``) while they hold on the rest: a liar right about the common ground and
wrong about the slow ground the robot measured has most of its witnesses with it.

>>> trust.hear("r4", range(20), [True] * 16 + [False] * 4, kinds=[1] * 16 + [0] * 4)
>>> trust.counts("r4"), trust.trusts("r4")  # 16 of 20 agree, none of the 4 of kind 0
((16, 20), False)

Its samples vouch for a tree only if the tree's own counts read them as labelled: a tree with
none, or whose counts contradict them (its samples true, its leaves lying), is not taken; nor
is one whose leaves contradict the samples there for more than a few of them (``LEAF_SLACK``),
though it reads most of them right (its leaves lying where few of its samples are).

>>> trust.examine(read=0, of=0), trust.examine(read=1, of=10), trust.examine(read=9, of=10)
('no samples', 'misreads its samples', None)
>>> trust.examine(read=87, of=100, contradicted=13), trust.examine(read=99, of=100, contradicted=1)
('misreads its samples', None)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: why a tree is refused by whom it comes from or what its samples say of it
REFUSALS = ("untrusted", "samples disagree", "no samples", "misreads its samples")
_UNSEEN = -1  # a witness an origin's claims never met
#: the share of a tree's samples that may lie in leaves whose counts say otherwise: an honest
#: tree's counts also hold samples it no longer keeps (at most 1.2% of the samples of 461
#: robots' trees on bands; a tree whose leaves lie where its samples are few, at its median, 13%)
LEAF_SLACK = 0.05
#: an origin's claims that met ``KIND_PROOF`` witnesses or more of one kind of ground (the
#: witnesses' own label) must agree at ``KIND_FLOOR`` of them, counting one more that did and one
#: more that did not. At the end of honest runs (bands with 2 and 32 robots, islands and bands
#: with 3), 1 origin of 85 fell below it at its worst kind; the same senders' trees made to lie
#: where few of their samples are, relabelled to match (the rogue's minority-relabelled), 79
KIND_PROOF = 3
KIND_FLOOR = 0.4


class Reputation:
    """Per origin: the verdict of its latest claim at each witness (a sample of this robot's, by
    serial) that its claims met."""

    def __init__(self, threshold: float = 0.6, proof: int = 5) -> None:
        self.threshold = threshold
        self.proof = proof
        self._verdicts: dict[str, np.ndarray] = {}  # int8 by witness serial: -1, 0 or 1
        self._kinds = np.zeros(0, dtype=np.int16)  # each witness's own label, by serial (-1)

    def hear(self, origin: str, witnesses: Sequence[int], agreed: Sequence[bool],
             kinds: Sequence[int] | None = None) -> None:
        """Note, for each of ``witnesses``, whether ``origin``'s claim there ``agreed``, and
        the witness's own label (``kinds``, class indices) if given."""
        witnesses = np.asarray(witnesses, dtype=np.int64)
        if not witnesses.size:
            return
        verdicts = self._verdicts[origin] = _grown(self._verdicts.get(origin), witnesses,
                                                   np.int8)
        verdicts[witnesses] = np.asarray(agreed, dtype=bool)
        if kinds is not None:
            self._kinds = _grown(self._kinds, witnesses, np.int16)
            self._kinds[witnesses] = np.asarray(kinds, dtype=np.int16)

    def counts(self, origin: str) -> tuple[int, int]:
        """The witnesses of ``origin``'s claims whose latest claim agreed, and all of them."""
        verdicts = self._verdicts.get(origin)
        if verdicts is None:
            return 0, 0
        return int((verdicts == 1).sum()), int((verdicts != _UNSEEN).sum())

    def trusts(self, origin: str) -> bool:
        """Whether ``origin``'s claims met ``proof`` witnesses at least, and agreed at enough of
        them (:meth:`_held`), and at enough of each kind of ground (``KIND_FLOOR``)."""
        return self._held(*self.counts(origin)) and self._holds_every_kind(origin)

    def _holds_every_kind(self, origin: str) -> bool:
        n = min(self._verdicts[origin].size, self._kinds.size)
        verdicts, kinds = self._verdicts[origin][:n], self._kinds[:n]
        seen = (verdicts != _UNSEEN) & (kinds >= 0)
        if not seen.any():
            return True
        kind = kinds[seen].astype(np.int64)
        met = np.bincount(kind)
        agreed = np.bincount(kind, weights=verdicts[seen] == 1)
        judged = met >= KIND_PROOF
        return bool(((agreed[judged] + 1) / (met[judged] + 2) >= KIND_FLOOR).all())

    def judge(self, origin: str, witnesses: Sequence[int], agreed: Sequence[bool],
              kinds: Sequence[int] | None = None) -> str | None:
        """Note one tree's claims for its origin (``kinds``: the witnesses' own labels); why not
        to take it ("untrusted": its origin is not trusted; "samples disagree": its own claims,
        at enough witnesses to judge by, do not hold), or None to take it."""
        self.hear(origin, witnesses, agreed, kinds)
        if not self.trusts(origin):
            return "untrusted"
        checked = len(witnesses)
        if checked >= self.proof and not self._held(int(np.count_nonzero(agreed)), checked):
            return "samples disagree"
        return None

    def examine(self, read: int, of: int, contradicted: int = 0) -> str | None:
        """Why not to take a tree whose counts read ``read`` of its ``of`` samples as labelled
        (:meth:`Tree.reads`) and contradict the samples of their leaf for ``contradicted`` of
        them (:meth:`Tree.contradicted`): "no samples" (nothing vouches for it), "misreads its
        samples" (the share read, counting one more read and one more not, below
        ``threshold``, or more than ``LEAF_SLACK`` of them contradicted); or None."""
        if of == 0:
            return "no samples"
        if (read + 1) / (of + 2) < self.threshold or contradicted > LEAF_SLACK * of:
            return "misreads its samples"
        return None

    def _held(self, agreed: int, checked: int) -> bool:
        """``proof`` witnesses at least, and the share that agreed (counting one more that did
        and one more that did not) ``threshold`` or more."""
        return checked >= self.proof and (agreed + 1) / (checked + 2) >= self.threshold

    def state(self) -> dict:
        return {"verdicts": {origin: v.copy() for origin, v in self._verdicts.items()},
                "kinds": self._kinds.copy()}

    def load_state(self, state: dict) -> None:
        self._verdicts = {str(k): np.asarray(v, dtype=np.int8).copy()
                          for k, v in state.get("verdicts", {}).items()}
        self._kinds = np.asarray(state.get("kinds", ()), dtype=np.int16).copy()


def _grown(serials: np.ndarray | None, witnesses: np.ndarray, dtype) -> np.ndarray:
    """``serials`` (-1 where unknown) long enough for ``witnesses``: grown by half again, so
    that a run's samples, not more, make it grow."""
    serials = np.zeros(0, dtype=dtype) if serials is None else serials
    if witnesses.max() < serials.size:
        return serials
    grown = np.full(max(int(witnesses.max()) + 1, serials.size * 3 // 2), _UNSEEN, dtype=dtype)
    grown[: serials.size] = serials
    return grown
