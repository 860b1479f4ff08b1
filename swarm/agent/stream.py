"""The forest's random stream: one numpy PCG64 ``Generator``, drawn from by numpy and by the
compiled kernels in one sequence, so that moving a draw into a kernel changes no result.

The kernels draw from a copy of the generator's state (``uint64[6]``: the 128-bit state and
increment, halves high first, and the 32-bit buffer numpy keeps for its 32-bit draws) with
numpy's own algorithms (:func:`swarm.agent.kernels.uniforms` and
:func:`swarm.agent.kernels.slots`). One copy is current at a time: :attr:`Stream.numpy` and
:attr:`Stream.compiled` each bring the state over from the other first, so a run of compiled
draws costs one copy at its start and one at its end, not one per draw.

>>> from swarm.agent import kernels as K
>>> a, b = Stream(7), np.random.default_rng(7)
>>> u = np.empty(3); K.uniforms(a.compiled, u); bool((u == b.random(3)).all())
True
>>> bool((K.slots(a.compiled, 256, 4) == b.integers(0, 256, size=4)).all())
True
>>> int(a.numpy.integers(0, 9)) == int(b.integers(0, 9))
True
"""

from __future__ import annotations

import numpy as np

_HALF = (1 << 64) - 1


class Stream:
    """A seeded PCG64 stream whose draws numpy and the compiled kernels take in turn."""

    def __init__(self, seed: int | None) -> None:
        self._gen = np.random.default_rng(seed)
        self._state = np.zeros(6, dtype=np.uint64)
        self._in_kernels = False  # whether ``_state`` is the current copy

    @property
    def numpy(self) -> np.random.Generator:
        """The generator, brought up to the kernels' last draw."""
        if self._in_kernels:
            state = self._gen.bit_generator.state
            s = [int(v) for v in self._state]
            state["state"] = {"state": (s[0] << 64) | s[1], "inc": (s[2] << 64) | s[3]}
            state["has_uint32"], state["uinteger"] = s[4], s[5]
            self._gen.bit_generator.state = state
            self._in_kernels = False
        return self._gen

    @property
    def compiled(self) -> np.ndarray:
        """The state for the kernels to draw from (and advance), brought up to numpy's last
        draw."""
        if not self._in_kernels:
            state = self._gen.bit_generator.state
            s, inc = state["state"]["state"], state["state"]["inc"]
            self._state[:] = [s >> 64, s & _HALF, inc >> 64, inc & _HALF,
                              state["has_uint32"], state["uinteger"]]  # fmt: skip
            self._in_kernels = True
        return self._state
