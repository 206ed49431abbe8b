"""The seven backbones of Table 8.1 (thesis ch. 8; widths from the thesis's public code).

A backbone maps observations `(B, H, W, C)` (float) to a `BackboneOut`:
- `hidden`: what the critic and the auxiliary heads read (GridNet / IMPALA: the bottleneck;
  the U-Net family: the decoder's full-resolution output, C1 channels);
- `trunk`: the actor's input to its final projection (GridNet / IMPALA: the last-but-one
  transposed-conv stage at H/2 x W/2, 32 channels, projected by a stride-2 transposed conv;
  the U-Net family: `hidden` itself, projected by a 3x3 conv).
Every backbone but GridNet pads the map internally to its total stride (8 for IMPALA, 4 for
the U-Nets) and the caller crops back, so any map size works, odd ones included. GridNet keeps
the thesis's fixed 16x16 critic (its flatten needs a 1x1 bottleneck).
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.nets.blocks import (ResBlock, SpatialSelfAttention, activation, conv, deconv2,
                                deconv3, max_pool_3s2, stage)
from jaxrts.nets.entity import EntityTransformer, ScatterProjection, unit_cells


@struct.dataclass
class BackboneOut:
    hidden: jax.Array
    trunk: jax.Array


class GridNetBackbone(nn.Module):
    """GridNet (Huang et al. 2021 as in gym-microrts): 4 x [conv3 -> maxpool/2 -> act] with
    32-64-128-256 channels down to 1x1 at 16x16; actor: transposed convs 128-64-32 (then the
    final one to 78 logits)."""

    gelu: bool = False
    stride = 16

    @nn.compact
    def __call__(self, x, unit_channels=None):
        if x.shape[1:3] != (16, 16):
            raise ValueError(f"GridNet's critic flattens a 1x1x256 bottleneck and so needs 16x16 "
                             f"maps (thesis 8.2); got {x.shape[1]}x{x.shape[2]}")
        a = activation(self.gelu)
        h = x
        for i, f in enumerate((32, 64, 128, 256)):
            h = max_pool_3s2(conv(f, 3, name=f"enc_{i}")(h))
            if i < 3:
                h = a(h)
        t = h
        for i, f in enumerate((128, 64, 32)):
            t = a(deconv3(f, name=f"dec_{i}")(t))
        return BackboneOut(hidden=h, trunk=t)


class ImpalaBackbone(nn.Module):
    """IMPALA-CNN: 3 x [conv3 -> maxpool/2 -> 2 ResBlocks] with 32-64-128 channels (H/8), a
    final act; actor: transposed convs 64-32 (then the final one to 78 logits).

    `entity=True` is IMPALA-CNN-Entity: a parallel full-resolution CNN (2 x conv3, 64 channels)
    gives the tokens' CNN features, and the Transformer's tokens are projected to 128 channels
    and scattered into the H/8 bottleneck only."""

    gelu: bool = False
    entity: bool = False
    max_tokens: int = 128
    stride = 8

    @nn.compact
    def __call__(self, x, unit_channels=None):
        a = activation(self.gelu)
        h0, w0 = x.shape[1:3]
        h = x
        for i, f in enumerate((32, 64, 128)):
            h = max_pool_3s2(conv(f, 3, name=f"conv_{i}")(h))
            h = ResBlock(f, self.gelu, name=f"res_{i}_0")(h)
            h = ResBlock(f, self.gelu, name=f"res_{i}_1")(h)
        h = a(h)
        if self.entity:
            raw = x[:, :h0, :w0]
            full = a(conv(64, 3, name="fullres_0")(x))
            full = a(conv(64, 3, name="fullres_1")(full))[:, :h0, :w0]
            tokens = EntityTransformer(self.max_tokens, gelu=self.gelu, name="entity")(
                raw, full, unit_cells(raw, unit_channels))
            h = ScatterProjection(128, self.gelu, name="scatter_bot")(h, tokens, 8)
        t = h
        for i, f in enumerate((64, 32)):
            t = a(deconv3(f, name=f"dec_{i}")(t))
        return BackboneOut(hidden=h, trunk=t)


class UNetBackbone(nn.Module):
    """The U-Net family at widths C1 / 2C1 / 4C1 (H, H/2, H/4).

    Encoder: conv3(C1) + act, stage 1 blocks (= skip1), conv3 stride 2 (2C1) + act, stage 2
    blocks (= skip2), conv3 stride 2 (4C1) + act, bottleneck blocks [+ 4-head spatial
    self-attention]. Optional Entity Transformer: tokens from the raw planes + skip1, projected
    to 4C1 and 2C1 and scattered (summed) into the bottleneck and skip2. Decoder: transposed
    conv k2 s2 (2C1) + act, + skip2, fuse-1 blocks, transposed conv k2 s2 (C1) + act, + skip1,
    fuse-2 blocks. Blocks are SE-ResBlocks ('se') or CBAM-ResBlocks ('cbam'), reduction 16.

    U-Net: se, (2,2,2)/(2,2); U-Net-Entity: + entity; U-Net-Entity-CBAM: cbam; UECD: cbam,
    (2,3,4)/(3,2), bottleneck attention."""

    channels: int = 48
    block: str = "se"
    enc_blocks: tuple[int, int, int] = (2, 2, 2)
    dec_blocks: tuple[int, int] = (2, 2)
    entity: bool = False
    attention: bool = False
    max_tokens: int = 128
    gelu: bool = False
    stride = 4

    @nn.compact
    def __call__(self, x, unit_channels=None):
        a = activation(self.gelu)
        h0, w0 = x.shape[1:3]
        c1, c2, c3 = self.channels, 2 * self.channels, 4 * self.channels
        s1 = a(conv(c1, 3, name="input_proj")(x))
        for blk in stage(self.block, c1, self.enc_blocks[0], self.gelu, "stage1"):
            s1 = blk(s1)
        s2 = a(conv(c2, 3, 2, name="down1")(s1))
        for blk in stage(self.block, c2, self.enc_blocks[1], self.gelu, "stage2"):
            s2 = blk(s2)
        bot = a(conv(c3, 3, 2, name="down2")(s2))
        for blk in stage(self.block, c3, self.enc_blocks[2], self.gelu, "bottleneck"):
            bot = blk(bot)
        if self.attention:
            bot = SpatialSelfAttention(c3, 4, name="bottleneck_attention")(bot)
        if self.entity:
            raw = x[:, :h0, :w0]
            tokens = EntityTransformer(self.max_tokens, gelu=self.gelu, name="entity")(
                raw, s1[:, :h0, :w0], unit_cells(raw, unit_channels))
            bot = ScatterProjection(c3, self.gelu, name="scatter_bot")(bot, tokens, 4)
            s2 = ScatterProjection(c2, self.gelu, name="scatter_s2")(s2, tokens, 2)
        y = a(deconv2(c2, name="up1")(bot)) + s2
        for blk in stage(self.block, c2, self.dec_blocks[0], self.gelu, "fuse1"):
            y = blk(y)
        y = a(deconv2(c1, name="up2")(y)) + s1
        for blk in stage(self.block, c1, self.dec_blocks[1], self.gelu, "fuse2"):
            y = blk(y)
        return BackboneOut(hidden=y, trunk=y)
