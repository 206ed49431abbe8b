"""Building blocks shared by the seven architectures (thesis ch. 8, Appendix D).

Every block works on NHWC float arrays (Flax's layout; the thesis's PyTorch code is NCHW, which
only changes where the channel axis is, not the maths). Layer widths, kernel sizes and
reduction ratios follow the thesis's public code (mathisdelsart/microrts-drl-uecd,
`microrts_agent/architectures/`), written up layer by layer in `docs/ARCHITECTURES.md`:

- weights use the PPO orthogonal initialisation (gain sqrt 2 for hidden layers, 0.01 for the
  actor's output, 1 for the critic's output), biases start at zero; the attention gates' MLPs
  and the CBAM 7x7 conv have no bias, as in the thesis's code;
- `act` is the one switch between ReLU and GELU (thesis 9.7): every encoder / decoder / head
  activation goes through it, so `gelu=True` changes all of them at once.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxrts.nets import conv as conv_lib

SQRT2 = math.sqrt(2.0)

Activation = Callable[[jax.Array], jax.Array]


def activation(gelu: bool) -> Activation:
    """ReLU, or the exact (erf) GELU of Eq. 9.11 when `gelu` (PyTorch's `nn.GELU()` default)."""
    if gelu:
        return lambda x: nn.gelu(x, approximate=False)
    return nn.relu


def ortho(scale: float = SQRT2):
    """Orthogonal kernel initialiser with the given gain (PPO's `layer_init`)."""
    return nn.initializers.orthogonal(scale)


def conv(features: int, kernel: int, stride: int = 1, *, scale: float = SQRT2, bias: bool = True,
         name: str | None = None) -> nn.Conv:
    """A 'same'-padded k x k convolution (padding k//2), as PyTorch's `Conv2d(.., padding=k//2)`:
    with stride 2 an even input of size n gives exactly n/2, which the internal pad-to-stride of
    every backbone guarantees."""
    p = kernel // 2
    return nn.Conv(features, (kernel, kernel), strides=(stride, stride), padding=((p, p), (p, p)),
                   use_bias=bias, kernel_init=ortho(scale), bias_init=nn.initializers.zeros,
                   conv_general_dilated=conv_lib.for_backend(), name=name)


def dense(features: int, *, scale: float = SQRT2, bias: bool = True, name: str | None = None
          ) -> nn.Dense:
    return nn.Dense(features, use_bias=bias, kernel_init=ortho(scale),
                    bias_init=nn.initializers.zeros, name=name)


def transposed_conv(features: int, kernel: int, padding, *, scale: float = SQRT2,
                    name: str | None = None) -> nn.Conv:
    """A stride-2 transposed convolution written as what `nn.ConvTranspose` computes (a
    convolution over the input dilated by 2, `lax.conv_transpose` without kernel transpose):
    the same op and parameters (`kernel` (k, k, in, out), `bias`), but through `nn.Conv`, so it
    takes the backend's convolution (`conv.for_backend`)."""
    return nn.Conv(features, (kernel, kernel), strides=(1, 1), padding=padding, input_dilation=(2, 2),
                   kernel_init=ortho(scale), bias_init=nn.initializers.zeros,
                   conv_general_dilated=conv_lib.for_backend(), name=name)


def deconv3(features: int, *, scale: float = SQRT2, name: str | None = None) -> nn.Conv:
    """PyTorch's `ConvTranspose2d(k=3, stride=2, padding=1, output_padding=1)`: exactly doubles
    the spatial size (the explicit padding (k-1-p, k-1-p+output_padding) = (1, 2) on the dilated
    input is the same operation)."""
    return transposed_conv(features, 3, ((1, 2), (1, 2)), scale=scale, name=name)


def deconv2(features: int, *, name: str | None = None) -> nn.Conv:
    """PyTorch's `ConvTranspose2d(k=2, stride=2)`: the U-Net up-sampling, exactly doubling
    (`nn.ConvTranspose`'s "VALID" padding of a 2x2 kernel is (1, 1) on the dilated input)."""
    return transposed_conv(features, 2, ((1, 1), (1, 1)), name=name)


def max_pool_3s2(x: jax.Array) -> jax.Array:
    """PyTorch's `MaxPool2d(3, stride=2, padding=1)` (padding with -inf): halves an even size."""
    return nn.max_pool(x, (3, 3), strides=(2, 2), padding=((1, 1), (1, 1)))


def pad_to_multiple(x: jax.Array, multiple: int) -> jax.Array:
    """Zero-pads the H and W axes of `(B, H, W, C)` at the bottom/right up to a multiple of the
    backbone's total stride, so odd maps (9x8, 15x14) halve exactly at every stage. Zero is what
    a padded map cell looks like in the observation, so the padding adds no information; the
    outputs are cropped back to (H, W)."""
    h, w = x.shape[-3], x.shape[-2]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph == 0 and pw == 0:
        return x
    pad = [(0, 0)] * (x.ndim - 3) + [(0, ph), (0, pw), (0, 0)]
    return jnp.pad(x, pad)


def adaptive_avg_pool(x: jax.Array, out: int) -> jax.Array:
    """PyTorch's `AdaptiveAvgPool2d(out)` on `(B, H, W, C)` -> `(B, out, out, C)`: bin i covers
    rows floor(i*H/out) .. ceil((i+1)*H/out) (bins overlap or repeat when H is not a multiple,
    or is smaller than `out`). Built as a static averaging matrix, so any map size works."""
    def matrix(n: int):
        m = [[0.0] * n for _ in range(out)]
        for i in range(out):
            lo, hi = (i * n) // out, -((-(i + 1) * n) // out)
            for j in range(lo, hi):
                m[i][j] = 1.0 / (hi - lo)
        return jnp.asarray(m, x.dtype)

    mh, mw = matrix(x.shape[-3]), matrix(x.shape[-2])
    return jnp.einsum("ih,jw,...hwc->...ijc", mh, mw, x)


# ---------------------------------------------------------------------------------------------
# Residual blocks
# ---------------------------------------------------------------------------------------------


class ResBlock(nn.Module):
    """IMPALA pre-activation residual block: act -> conv3 -> act -> conv3, plus the input."""

    channels: int
    gelu: bool = False

    @nn.compact
    def __call__(self, x):
        a = activation(self.gelu)
        y = conv(self.channels, 3)(a(x))
        y = conv(self.channels, 3)(a(y))
        return x + y


class ChannelGate(nn.Module):
    """Squeeze-and-excitation channel gate (SE, or CBAM's channel attention with `use_max`).

    SE (U-Net, U-Net-Entity): sigmoid(fc2(act(fc1(avgpool)))). CBAM: the same shared MLP on the
    average- and the max-pooled vectors, summed before the sigmoid. Reduction ratio 16,
    bias-free, as in the thesis. The hidden activation follows the GELU switch in both (the
    thesis's code hard-wires ReLU in the CBAM MLP; the issue asks the switch to cover every
    encoder/decoder activation, and this is one)."""

    channels: int
    reduction: int = 16
    use_max: bool = False
    gelu: bool = False

    @nn.compact
    def __call__(self, x):
        hidden = max(self.channels // self.reduction, 1)
        fc1 = nn.Dense(hidden, use_bias=False, name="fc1")
        fc2 = nn.Dense(self.channels, use_bias=False, name="fc2")
        a = activation(self.gelu)
        avg = jnp.mean(x, axis=(-3, -2))
        z = fc2(a(fc1(avg)))
        if self.use_max:
            z = z + fc2(a(fc1(jnp.max(x, axis=(-3, -2)))))
        return x * jax.nn.sigmoid(z)[..., None, None, :]


class SpatialGate(nn.Module):
    """CBAM spatial attention: channel-wise mean and max, a bias-free 7x7 conv, a sigmoid; one
    weight per map cell in [0, 1] (98 parameters)."""

    kernel: int = 7

    @nn.compact
    def __call__(self, x):
        s = jnp.concatenate([jnp.mean(x, -1, keepdims=True), jnp.max(x, -1, keepdims=True)], -1)
        p = self.kernel // 2
        w = nn.Conv(1, (self.kernel, self.kernel), padding=((p, p), (p, p)), use_bias=False,
                    conv_general_dilated=conv_lib.for_backend(), name="conv")(s)
        return x * jax.nn.sigmoid(w)


class SEResBlock(nn.Module):
    """U-Net residual block: conv3 -> act -> conv3 -> SE gate -> act(out + x)."""

    channels: int
    reduction: int = 16
    gelu: bool = False

    @nn.compact
    def __call__(self, x):
        a = activation(self.gelu)
        y = a(conv(self.channels, 3)(x))
        y = conv(self.channels, 3)(y)
        y = ChannelGate(self.channels, self.reduction, use_max=False, gelu=self.gelu)(y)
        return a(y + x)


class CBAMResBlock(nn.Module):
    """CBAM residual block (Fig. 8.1): conv3 -> act -> conv3 -> channel gate (avg+max) ->
    spatial gate (7x7) -> act(out + x)."""

    channels: int
    reduction: int = 16
    gelu: bool = False

    @nn.compact
    def __call__(self, x):
        a = activation(self.gelu)
        y = a(conv(self.channels, 3)(x))
        y = conv(self.channels, 3)(y)
        y = ChannelGate(self.channels, self.reduction, use_max=True, gelu=self.gelu)(y)
        y = SpatialGate()(y)
        return a(y + x)


def stage(block: str, channels: int, n: int, gelu: bool, name: str) -> Sequence[nn.Module]:
    cls = {"se": SEResBlock, "cbam": CBAMResBlock}[block]
    return [cls(channels, gelu=gelu, name=f"{name}_{i}") for i in range(n)]


# ---------------------------------------------------------------------------------------------
# Attention
# ---------------------------------------------------------------------------------------------


def _mha(q, k, v, heads: int, key_mask=None):
    """Scaled dot-product attention over (..., N, D) tokens split into `heads`; `key_mask`
    (..., N) True where a key may be attended to."""
    *lead, n, d = q.shape
    hd = d // heads

    def split(t):
        return t.reshape(*lead, t.shape[-2], heads, hd)

    q, k, v = split(q), split(k), split(v)
    logits = jnp.einsum("...qhd,...khd->...hqk", q, k) / math.sqrt(hd)
    if key_mask is not None:
        logits = jnp.where(key_mask[..., None, None, :], logits, -1e9)
    w = jax.nn.softmax(logits, axis=-1)
    out = jnp.einsum("...hqk,...khd->...qhd", w, v)
    return out.reshape(*lead, n, d)


class SpatialSelfAttention(nn.Module):
    """UECD's bottleneck self-attention (thesis 8.4): every bottleneck cell is a token of width
    C3 = 4 C1; pre-LayerNorm, one fused QKV projection, 4 heads, output projection, residual."""

    channels: int
    heads: int = 4

    @nn.compact
    def __call__(self, x):
        if self.channels % self.heads:
            raise ValueError(f"SpatialSelfAttention: channels={self.channels} is not divisible "
                             f"by heads={self.heads}")
        *lead, h, w, c = x.shape
        t = x.reshape(*lead, h * w, c)
        qkv = dense(3 * c, name="qkv")(nn.LayerNorm(epsilon=1e-5, name="norm")(t))
        q, k, v = jnp.split(qkv, 3, axis=-1)
        out = dense(c, name="proj")(_mha(q, k, v, self.heads))
        return (t + out).reshape(*lead, h, w, c)


class TransformerLayer(nn.Module):
    """PyTorch's `nn.TransformerEncoderLayer(d_model, nhead, d_ff, dropout=0)` as the thesis uses
    it: post-norm (x = LN(x + MHA(x)); x = LN(x + FF(x))), ReLU feed-forward of width `d_ff`,
    padding tokens masked out as keys. The feed-forward keeps ReLU under `--gelu`, as in the
    thesis's code (the switch covers the convolutional encoder/decoder)."""

    d_model: int = 128
    heads: int = 4
    d_ff: int = 256

    @nn.compact
    def __call__(self, x, valid):
        init = nn.initializers.xavier_uniform()
        qkv = nn.Dense(3 * self.d_model, kernel_init=init, name="in_proj")(x)
        q, k, v = jnp.split(qkv, 3, axis=-1)
        att = nn.Dense(self.d_model, name="out_proj")(_mha(q, k, v, self.heads, valid))
        x = nn.LayerNorm(epsilon=1e-5, name="norm1")(x + att)
        ff = nn.Dense(self.d_model, name="linear2")(nn.relu(nn.Dense(self.d_ff, name="linear1")(x)))
        return nn.LayerNorm(epsilon=1e-5, name="norm2")(x + ff)
