"""Critics and the value-target machinery of thesis 9.3 / 9.7.

- `Critic`: one value head, in the form its architecture uses (GridNet: flatten -> 128 -> out;
  IMPALA: average pool -> 256 -> out; U-Net family: two stride-2 3x3 convs (64) -> average
  pool -> 64 -> out), optionally with the SPP pooling (1x1 + 2x2 + 4x4 bins, concatenated) in
  place of the average pool. Its output layer is always the Dense named `out` (1 unit, or the
  HL-Gauss bins), which is what PopArt rescales. Triple value heads (shaped / sparse / cost,
  Table 9.3) are three independent critics, as in the thesis's code.
- PopArt (Eq. 9.4-9.5): `PopArtStats` per head, `popart_update` moves the statistics and
  rescales that head's `out` layer so that the denormalised value sigma * v_norm + mu is
  unchanged for every input.
- HL-Gauss (Eq. 9.6-9.7): 255 bins uniform on [-10, 10] in symlog space, Gaussian targets of
  width 0.75, value = symexp(sum_i p_i c_i).
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxrts.nets.blocks import activation, adaptive_avg_pool, conv, dense

VALUE_HEADS = ("shaped", "sparse", "cost")
SPP_LEVELS = (1, 2, 4)


def spp(x: jax.Array, levels=SPP_LEVELS) -> jax.Array:
    """Spatial pyramid pooling: (B, H, W, C) -> (B, C * sum(l^2)), any H, W."""
    return jnp.concatenate([adaptive_avg_pool(x, l).reshape(x.shape[0], -1) for l in levels], -1)


class Critic(nn.Module):
    """One value head; `kind` is 'flatten' (GridNet), 'pool' (IMPALA) or 'conv' (U-Nets)."""

    kind: str
    out_dim: int = 1
    use_spp: bool = False
    gelu: bool = False

    @nn.compact
    def __call__(self, h):
        a = activation(self.gelu)
        if self.kind == "flatten":
            z, width = h.reshape(h.shape[0], -1), 128
        elif self.kind == "pool":
            z, width = h, 256
        elif self.kind == "conv":
            z = a(conv(64, 3, 2, name="conv_0")(h))
            z, width = a(conv(64, 3, 2, name="conv_1")(z)), 64
        else:
            raise ValueError(f"unknown critic kind {self.kind!r}")
        if self.kind != "flatten":
            z = spp(z) if self.use_spp else jnp.mean(z, axis=(1, 2))
        z = a(dense(width, name="hidden")(z))
        return dense(self.out_dim, scale=1.0, name="out")(z)


# ---------------------------------------------------------------------------------------------
# HL-Gauss
# ---------------------------------------------------------------------------------------------


@struct.dataclass
class HLGauss:
    """Bin layout of the classification value head (defaults: thesis 9.3)."""

    bins: int = struct.field(pytree_node=False, default=255)
    vmin: float = struct.field(pytree_node=False, default=-10.0)
    vmax: float = struct.field(pytree_node=False, default=10.0)
    sigma: float = struct.field(pytree_node=False, default=0.75)

    @property
    def centers(self) -> jax.Array:
        return jnp.linspace(self.vmin, self.vmax, self.bins, dtype=jnp.float32)


def symlog(x):
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def symexp(x):
    return jnp.sign(x) * jnp.expm1(jnp.abs(x))


def hl_gauss_target(returns: jax.Array, hl: HLGauss = HLGauss()) -> jax.Array:
    """Eq. 9.6: (...,) returns -> (..., bins) probabilities proportional to
    exp(-(c_i - symlog G)^2 / (2 sigma^2)), normalised."""
    y = jnp.clip(symlog(returns), hl.vmin, hl.vmax)[..., None]
    return jax.nn.softmax(-((hl.centers - y) ** 2) / (2 * hl.sigma ** 2), axis=-1)


def hl_gauss_value(logits: jax.Array, hl: HLGauss = HLGauss()) -> jax.Array:
    """Eq. 9.7: (..., bins) logits -> (...,) value symexp(sum_i softmax_i c_i)."""
    return symexp(jnp.sum(jax.nn.softmax(logits, axis=-1) * hl.centers, axis=-1))


def hl_gauss_decode_probs(probs: jax.Array, hl: HLGauss = HLGauss()) -> jax.Array:
    """Eq. 9.7 on probabilities (the inverse of `hl_gauss_target` in the round trip)."""
    return symexp(jnp.sum(probs * hl.centers, axis=-1))


def hl_gauss_loss(logits: jax.Array, returns: jax.Array, hl: HLGauss = HLGauss()) -> jax.Array:
    """Cross-entropy against the Gaussian soft targets, per sample (...,)."""
    return optax.softmax_cross_entropy(logits, jax.lax.stop_gradient(hl_gauss_target(returns, hl)))


# ---------------------------------------------------------------------------------------------
# PopArt
# ---------------------------------------------------------------------------------------------


@struct.dataclass
class PopArtStats:
    """Running mean and standard deviation of one head's value targets (start 0 and 1)."""

    mu: jax.Array
    sigma: jax.Array

    @classmethod
    def create(cls) -> "PopArtStats":
        return cls(mu=jnp.zeros((), jnp.float32), sigma=jnp.ones((), jnp.float32))


def popart_normalize(stats: PopArtStats, targets: jax.Array) -> jax.Array:
    return (targets - stats.mu) / stats.sigma


def popart_denormalize(stats: PopArtStats, v_norm: jax.Array) -> jax.Array:
    """Eq. 9.5: V = sigma * V_norm + mu."""
    return stats.sigma * v_norm + stats.mu


def popart_new_stats(stats: PopArtStats, targets: jax.Array, alpha: float = 3e-4,
                     min_sigma: float = 1e-4) -> PopArtStats:
    """Eq. 9.4: EMA of the batch mean and of the batch variance of the targets."""
    g = jnp.asarray(targets, jnp.float32)
    mean = jnp.mean(g)
    var = jnp.mean((g - mean) ** 2)
    mu = (1 - alpha) * stats.mu + alpha * mean
    s2 = (1 - alpha) * stats.sigma ** 2 + alpha * var
    return PopArtStats(mu=mu, sigma=jnp.maximum(jnp.sqrt(s2), min_sigma))


def popart_rescale_layer(layer: dict, old: PopArtStats, new: PopArtStats) -> dict:
    """Rescales a Dense's `kernel` / `bias` so sigma' (W' h + b') + mu' == sigma (W h + b) + mu
    for every h: W' = W sigma / sigma', b' = (sigma b + mu - mu') / sigma'."""
    ratio = old.sigma / new.sigma
    return {**layer, "kernel": layer["kernel"] * ratio,
            "bias": (old.sigma * layer["bias"] + old.mu - new.mu) / new.sigma}


def popart_update(params: Any, stats: PopArtStats, targets: jax.Array, head: str = "shaped",
                  alpha: float = 3e-4) -> tuple[Any, PopArtStats]:
    """One PopArt step for `head` of an `ActorCritic`'s params: new statistics from `targets`
    and the output-preserving rescale of `critic_<head>/out`. Returns (params, stats)."""
    new = popart_new_stats(stats, targets, alpha)
    p = params["params"]
    name = f"critic_{head}"
    if name not in p:
        raise KeyError(f"popart_update: params have no value head {name!r} (heads: "
                       f"{sorted(k for k in p if k.startswith('critic_'))})")
    critic = {**p[name], "out": popart_rescale_layer(p[name]["out"], stats, new)}
    return {**params, "params": {**p, name: critic}}, new
