"""Auxiliary heads of Table 9.4 and their losses (thesis 9.5).

The heads read the same `hidden` features as the critic (the U-Nets' full-resolution decoder
output; GridNet / IMPALA's bottleneck, whose spatial predictions are resized bilinearly to the
map, as the thesis's code does with `F.interpolate`):
- `ownership`: 1x1 conv (hidden/2) -> act -> 1x1 conv -> (B, H, W, 2) logits [own, enemy];
  binary cross-entropy per cell;
- `unit_count`: average pool -> 64 -> act -> 12 = 6 unit types x 2 players; MSE;
- `contrastive`: average pool -> 128 -> act -> 128, l2-normalised; InfoNCE (temperature 0.1)
  with the same game's next-step embedding as the positive and the batch's others as negatives;
- `opponent`: 3x3 conv (hidden/2) -> act -> 1x1 conv -> (B, H, W, 6) action-type logits;
  focal cross-entropy (gamma 2) over the enemy cells only.
Widths follow the thesis's code (`features/auxiliary_heads.py`). The loss coefficients
(0.1, 0.1, 0.05, 0.05) belong to the training config.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from jaxrts.nets.blocks import activation, conv, dense

AUX_HEADS = ("ownership", "unit_count", "contrastive", "opponent")
NUM_UNIT_COUNTS = 12
NUM_OPPONENT_CLASSES = 6
CONTRASTIVE_DIM = 128


class OwnershipHead(nn.Module):
    gelu: bool = False

    @nn.compact
    def __call__(self, h):
        z = activation(self.gelu)(conv(max(h.shape[-1] // 2, 1), 1, name="conv_0")(h))
        return conv(2, 1, scale=0.01, name="conv_1")(z)


class UnitCountHead(nn.Module):
    gelu: bool = False

    @nn.compact
    def __call__(self, h):
        z = activation(self.gelu)(dense(64, name="hidden")(jnp.mean(h, axis=(1, 2))))
        return dense(NUM_UNIT_COUNTS, scale=0.01, name="out")(z)


class ContrastiveHead(nn.Module):
    gelu: bool = False

    @nn.compact
    def __call__(self, h):
        z = activation(self.gelu)(dense(CONTRASTIVE_DIM, name="hidden")(jnp.mean(h, axis=(1, 2))))
        z = dense(CONTRASTIVE_DIM, scale=0.01, name="out")(z)
        return l2_normalize(z)


class OpponentActionHead(nn.Module):
    gelu: bool = False

    @nn.compact
    def __call__(self, h):
        z = activation(self.gelu)(conv(max(h.shape[-1] // 2, 1), 3, name="conv_0")(h))
        return conv(NUM_OPPONENT_CLASSES, 1, scale=0.01, name="conv_1")(z)


AUX_MODULES = {"ownership": OwnershipHead, "unit_count": UnitCountHead,
               "contrastive": ContrastiveHead, "opponent": OpponentActionHead}


def l2_normalize(z: jax.Array, eps: float = 1e-12) -> jax.Array:
    return z / jnp.maximum(jnp.linalg.norm(z, axis=-1, keepdims=True), eps)


def ownership_loss(logits: jax.Array, target: jax.Array, cell_mask: jax.Array | None = None
                   ) -> jax.Array:
    """Mean per-cell binary cross-entropy; `target` (B, H, W, 2) in {0, 1}; `cell_mask`
    (B, H, W) restricts the mean to real (not padded) cells."""
    bce = optax.sigmoid_binary_cross_entropy(logits, target.astype(logits.dtype))
    if cell_mask is None:
        return jnp.mean(bce)
    m = cell_mask.astype(bce.dtype)[..., None]
    return jnp.sum(bce * m) / jnp.maximum(jnp.sum(m) * bce.shape[-1], 1.0)


def unit_count_loss(pred: jax.Array, target: jax.Array) -> jax.Array:
    """MSE on the 12-vector [own Base..Ranged, enemy Base..Ranged]."""
    return jnp.mean((pred - target.astype(pred.dtype)) ** 2)


def info_nce_loss(anchor: jax.Array, positive: jax.Array, temperature: float = 0.1,
                  mask: jax.Array | None = None) -> jax.Array:
    """InfoNCE: row i of `anchor` (B, D) must pick row i of `positive` among all B rows
    (cosine similarities / temperature, cross-entropy on the diagonal). `mask` (B,) bool keeps
    only some rows as anchors (all B positives stay candidates): the mean over those rows."""
    a, p = l2_normalize(anchor), l2_normalize(positive)
    logits = a @ p.T / temperature
    ce = optax.softmax_cross_entropy_with_integer_labels(logits, jnp.arange(a.shape[0]))
    if mask is None:
        return jnp.mean(ce)
    m = mask.astype(ce.dtype)
    return jnp.sum(ce * m) / jnp.maximum(jnp.sum(m), 1.0)


def focal_loss(logits: jax.Array, target: jax.Array, mask: jax.Array, gamma: float = 2.0
               ) -> jax.Array:
    """Focal cross-entropy (1 - p_t)^gamma * CE averaged over the cells where `mask` (the
    enemy units' cells); the focal weight is not differentiated, as in the thesis's code."""
    ce = optax.softmax_cross_entropy_with_integer_labels(logits, target)
    p_t = jnp.exp(-jax.lax.stop_gradient(ce))
    m = mask.astype(ce.dtype)
    return jnp.sum((1.0 - p_t) ** gamma * ce * m) / jnp.maximum(jnp.sum(m), 1.0)
