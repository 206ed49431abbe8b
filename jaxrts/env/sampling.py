"""Uniformly random GridNet rows, for smoke runs and benchmarks (not a policy: the masks and the
masked samplers belong to the RL interface).

One uint32 per cell is decoded in mixed radix into the 7 components, which is several times
cheaper than drawing each component: 2**32 is not a multiple of the product of the radices
(526,848), so each component is off uniform by at most 1 part in 8,152.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.env.rules import ROW_HIGH
from jaxrts.env.state import AgentRows


def rows_from_bits(bits, dtype=jnp.int8):
    """uint32 array `(...)` -> rows `(..., 7)`, each component in `[0, ROW_HIGH[i])`. int8 by
    default: every component fits (the largest radix is 49), and a batch of int8 rows is a quarter
    of the memory an int32 batch moves through every step."""
    comps = []
    r = bits
    for b in ROW_HIGH:
        comps.append((r % b).astype(dtype))
        r = r // b
    return jnp.stack(comps, axis=-1)


def rows_from_bits_np(bits, out=None):
    """numpy twin of `rows_from_bits`; writes into `out` (..., 7) int32 if given."""
    if out is None:
        out = np.empty(bits.shape + (len(ROW_HIGH),), np.int32)
    r = bits
    for i, b in enumerate(ROW_HIGH):
        out[..., i] = r % b
        r = r // b
    return out


def uniform_rows(key, num_cells: int) -> AgentRows:
    """Uniformly random (unmasked) rows for `num_cells` cells: the engine decodes and validates
    them exactly as Java does, so most become invalid actions or dropped rows."""
    return AgentRows(rows_from_bits(jax.random.bits(key, (num_cells,), jnp.uint32)))


def hash_bits(seed, shape):
    """Uniform uint32 `shape` from a counter-based integer hash of `(seed, index)`: the cells'
    indices mixed with a per-call uint32 `seed` by Wellons' `lowbias32` (a bijection of uint32,
    so distinct counters never collide within a call).

    Over ten times cheaper than `jax.random.bits` (Threefry-2x32) on CPU (0.3 vs 4.9 ms for
    2 x 1024 x 256 uint32, measured under load), which
    otherwise dominates a batched step fed fresh random rows. It plays the part numpy's PCG64
    plays for the Java side of the benchmarks: statistically uniform input, not a generator for
    research (policies sample with `jax.random`). Advance `seed` every call, e.g. with the step
    counter: `seed` and `seed + 1` give unrelated streams after the mixing."""
    seed = jnp.asarray(seed, jnp.uint32)
    size = int(np.prod(shape)) if len(shape) else 1
    x = jnp.arange(size, dtype=jnp.uint32).reshape(shape)
    x = x + _lowbias32(seed * jnp.uint32(0x9E3779B9) + jnp.uint32(0x7F4A7C15)) * jnp.uint32(size | 1)
    return _lowbias32(_lowbias32(x) ^ seed)


def _lowbias32(x):
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x7FEB352D)
    x = x ^ (x >> 15)
    x = x * jnp.uint32(0x846CA68B)
    return x ^ (x >> 16)
