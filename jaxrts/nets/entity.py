"""The Entity Transformer (thesis 8.3): one token per unit, a 2-layer Transformer, scatter back.

Static shapes: a game has a variable number of units, the network a fixed number of token
slots (`max_tokens`, default 128 as in the thesis's code). The units of each observation fill
the slots in row-major cell order (the order of PyTorch's `nonzero`, which the thesis's code
uses); units beyond `max_tokens` get no token; unused slots are padding, masked as attention
keys and contributing nothing to the scatter. All of it is cumsum / gather / scatter-add over
cells, so it jits, vmaps and costs O(H W + max_tokens^2).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.nets.blocks import TransformerLayer, activation, dense


@struct.dataclass
class Tokens:
    """Entity tokens of a batch: `x` (B, K, d_model), `valid` (B, K) bool, and the unit's cell
    `row`, `col` (B, K) int32 in input-map coordinates (0 where not valid)."""

    x: jax.Array
    valid: jax.Array
    row: jax.Array
    col: jax.Array


def unit_cells(obs: jax.Array, unit_channels: tuple[int, ...]) -> jax.Array:
    """(B, H, W) bool: a player's unit stands in the cell iff one of its unit-type planes is set
    (see `jaxrts.nets.layout`); planes above 0.5 count as set, for uint8 and float inputs."""
    if max(unit_channels) >= obs.shape[-1]:
        raise ValueError(f"unit_channels {unit_channels} out of range for an observation with "
                         f"{obs.shape[-1]} channels")
    return jnp.any(obs[..., jnp.asarray(unit_channels)] > 0.5, axis=-1)


def select_slots(units: jax.Array, max_tokens: int) -> tuple[jax.Array, jax.Array]:
    """Which cell fills each token slot: `cells` (B, K) int32 and `valid` (B, K), the units of
    `units` (B, H*W) in row-major order, the first `max_tokens` of them."""
    b, n = units.shape
    rank = jnp.cumsum(units, axis=1, dtype=jnp.int32) - 1
    slot = jnp.where(units & (rank < max_tokens), rank, max_tokens)
    cells = jnp.full((b, max_tokens + 1), n, jnp.int32)
    cells = cells.at[jnp.arange(b)[:, None], slot].set(
        jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32), (b, n)), mode="drop")[:, :max_tokens]
    valid = cells < n
    return jnp.where(valid, cells, 0), valid


def scatter_add(grid: jax.Array, deltas: jax.Array, tokens: Tokens, stride: int) -> jax.Array:
    """Adds each valid token's `deltas` (B, K, C) into `grid` (B, Hg, Wg, C) at the unit's cell
    divided by `stride` (the grid's down-sampling factor). Units that fall in one grid cell are
    summed (PyTorch's `index_add_` in the thesis: permutation-invariant, nothing averaged)."""
    b, hg, wg, c = grid.shape
    r = jnp.minimum(tokens.row // stride, hg - 1)
    q = jnp.minimum(tokens.col // stride, wg - 1)
    idx = jnp.where(tokens.valid, r * wg + q, hg * wg)
    flat = grid.reshape(b, hg * wg, c)
    flat = flat.at[jnp.arange(b)[:, None], idx].add(deltas.astype(flat.dtype), mode="drop")
    return flat.reshape(b, hg, wg, c)


class EntityTransformer(nn.Module):
    """Builds the tokens and runs the Transformer.

    Token = [raw observation planes of the cell (C), CNN features of the cell (F), row / H,
    col / W] -> Dense(d_model) -> act, then `layers` post-norm Transformer layers (4 heads,
    feed-forward 256) with every unit attending to every unit (no ownership mask), padding
    slots masked. `raw` (B, H, W, C) and `features` (B, H, W, F) share the map's resolution;
    H and W are the map as given (a padded multi-map batch normalises by the padded size, as
    the thesis's padded environment does)."""

    max_tokens: int = 128
    d_model: int = 128
    heads: int = 4
    layers: int = 2
    d_ff: int = 256
    gelu: bool = False

    @nn.compact
    def __call__(self, raw, features, units) -> Tokens:
        b, h, w, c = raw.shape
        cells, valid = select_slots(units.reshape(b, h * w), self.max_tokens)
        take = lambda t: jnp.take_along_axis(t.reshape(b, h * w, t.shape[-1]), cells[..., None], 1)
        row, col = cells // w, cells % w
        pos = jnp.stack([row / h, col / w], axis=-1).astype(raw.dtype)
        tok = jnp.concatenate([take(raw), take(features).astype(raw.dtype), pos], axis=-1)
        tok = jnp.where(valid[..., None], tok, 0.0)
        x = activation(self.gelu)(dense(self.d_model, name="projection")(tok))
        for i in range(self.layers):
            x = TransformerLayer(self.d_model, self.heads, self.d_ff, name=f"layer_{i}")(x, valid)
        return Tokens(x=x, valid=valid, row=jnp.where(valid, row, 0), col=jnp.where(valid, col, 0))


class ScatterProjection(nn.Module):
    """Dense(d_model -> channels) -> act, then `scatter_add` into a grid of that width."""

    channels: int
    gelu: bool = False

    @nn.compact
    def __call__(self, grid, tokens: Tokens, stride: int):
        deltas = activation(self.gelu)(dense(self.channels, name="proj")(tokens.x))
        return scatter_add(grid, deltas, tokens, stride)
