"""A pytree packed into one buffer of 32-bit words comes back bit for bit
(phantomjam.engine.packed), on the host and inside a compiled function."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from phantomjam.engine.packed import Packing

TREE = {
    "f": np.array([1.5, -0.0, np.inf, -np.inf, np.nan, 1e-45], np.float32),  # subnormal too
    "i": np.array([[-(2**31), -1], [0, 2**31 - 1]], np.int32),
    "u": np.array([0, 2**32 - 1], np.uint32),
    "b": np.array([True, False, True]),
    "s": np.float32(3.25),
}


def _same(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()  # the very bits (NaN, −0 included)


def test_one_word_buffer_round_trips_on_the_host():
    packing = Packing.of(TREE)
    buffers = packing.pack(TREE)
    assert packing.dtypes == ("uint32",) and len(buffers) == 1
    assert buffers[0].size == 6 + 4 + 2 + 3 + 1
    _same(packing.unpack(buffers), TREE)


def test_round_trip_through_a_compiled_function():
    packing = Packing.of(TREE)

    @jax.jit
    def again(buffers):
        tree = packing.unpack(buffers)
        return packing.pack(tree, jnp)

    out = [np.asarray(b) for b in again(packing.pack(TREE))]
    _same(packing.unpack(out), TREE)


def test_other_dtypes_get_a_buffer_of_their_own():
    tree = (np.arange(3, dtype=np.int8), np.float32(2.0))
    packing = Packing.of(tree)
    assert packing.dtypes == ("uint32", "int8")
    _same(packing.unpack(packing.pack(tree)), tree)
