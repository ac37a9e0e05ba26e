"""A pytree as one flat buffer of 32-bit words, and back.

Calling a compiled function costs about a microsecond per array argument (and as much again per
array it returns); a session's parameters and state are ≈ 110 small arrays, so a step called one
at a time (the live tick) spent more on passing them than on the physics. Packed, they travel as
one buffer each way: every 32-bit leaf (float32, int32, uint32) as its bits, every bool as a
word 0 or 1 (so a value comes back exactly), and any other dtype in a buffer of its own; the
compiled function slices and bit-casts them apart again (static slices and bitcasts: free after
compilation).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

WORD = "uint32"


def _in_words(dtype: str) -> bool:
    return dtype == "bool" or np.dtype(dtype).itemsize == 4


@dataclasses.dataclass(frozen=True)
class Packing:
    """How a pytree of arrays lies in one buffer of 32-bit words (and one per other dtype;
    hashable: a compile key)."""

    treedef: Any
    dtypes: tuple[str, ...]  # the buffers' dtypes: "uint32" (the words) first, then any other
    # (buffer, offset, size, shape, the leaf's dtype) of every leaf
    leaves: tuple[tuple[int, int, int, tuple[int, ...], str], ...]

    @classmethod
    def of(cls, tree) -> Packing:
        flat, treedef = jax.tree.flatten(tree)
        dtypes: list[str] = [WORD]
        sizes: list[int] = [0]
        leaves = []
        for x in flat:
            name = np.asarray(x).dtype.name
            buffer = WORD if _in_words(name) else name
            if buffer not in dtypes:
                dtypes.append(buffer)
                sizes.append(0)
            b = dtypes.index(buffer)
            shape = tuple(np.shape(x))
            size = math.prod(shape)
            leaves.append((b, sizes[b], size, shape, name))
            sizes[b] += size
        return cls(treedef, tuple(dtypes), tuple(leaves))

    def pack(self, tree, xp=np) -> tuple:
        """The buffers of ``tree`` (numpy by default; ``xp=jax.numpy`` inside a traced
        function)."""
        flat = jax.tree.leaves(tree)
        parts: list[list] = [[] for _ in self.dtypes]
        for x, (b, _, _, _, dtype) in zip(flat, self.leaves, strict=True):
            v = xp.reshape(xp.asarray(x, dtype=dtype), (-1,))
            if b == 0:
                v = _to_words(v, dtype, xp)
            parts[b].append(v)
        return tuple(
            xp.concatenate(p) if p else xp.zeros(0, dtype=d)
            for p, d in zip(parts, self.dtypes, strict=True)
        )

    def unpack(self, buffers):
        """The pytree again, from buffers as :meth:`pack` made them (numpy or traced)."""
        flat = []
        for b, offset, size, shape, dtype in self.leaves:
            v = buffers[b][offset : offset + size]
            if b == 0:
                v = _from_words(v, dtype)
            flat.append(v.reshape(shape))
        return jax.tree.unflatten(self.treedef, flat)


def _to_words(v, dtype: str, xp):
    if dtype == "bool":
        return v.astype(WORD)
    if xp is np:
        return np.ascontiguousarray(v).view(WORD)
    return jax.lax.bitcast_convert_type(v, jnp.uint32)


def _from_words(v, dtype: str):
    if dtype == "bool":
        return v != 0
    if isinstance(v, np.ndarray):
        return v.view(dtype)
    return jax.lax.bitcast_convert_type(v, jnp.dtype(dtype))
