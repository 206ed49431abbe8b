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


def rows_from_bits(bits):
    """uint32 array `(...)` -> int32 rows `(..., 7)`, each component in `[0, ROW_HIGH[i])`."""
    comps = []
    r = bits
    for b in ROW_HIGH:
        comps.append((r % b).astype(jnp.int32))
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
