"""The forest's random stream: draws taken in the compiled kernels and by numpy, in any order,
are numpy's own PCG64 draws in the same order."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.agent import kernels as K
from swarm.agent.stream import Stream


@pytest.mark.parametrize("seed", [0, 1, 2**40 + 3])
def test_compiled_and_numpy_draws_interleaved_are_numpys_stream(seed):
    stream, numpy_only = Stream(seed), np.random.default_rng(seed)
    choose = np.random.default_rng(100 + seed)
    for _ in range(300):
        what = int(choose.integers(0, 4))
        if what == 0:
            out = np.empty((int(choose.integers(1, 5)), 20))
            K.uniforms(stream.compiled, out)
            assert np.array_equal(out, numpy_only.random(out.shape))
        elif what == 1:  # bounds of every kind: tiny, odd, a power of two, above 2**31
            R = [2, 3, 7, 256, 1000, 2**20 + 3, 2**31 + 11][int(choose.integers(0, 7))]
            n = int(choose.integers(0, 8))
            assert np.array_equal(K.slots(stream.compiled, R, n), numpy_only.integers(0, R, n))
        elif what == 2:  # numpy's 32-bit draws keep half of a 64-bit one for the next
            assert int(stream.numpy.integers(0, 13)) == int(numpy_only.integers(0, 13))
        else:
            assert np.array_equal(stream.numpy.random(3), numpy_only.random(3))
    assert stream.numpy.bit_generator.state == numpy_only.bit_generator.state
