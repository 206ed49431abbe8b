"""`ActorCritic`: one backbone of Table 8.1 with its actor, critic(s) and auxiliary heads.

    net = make_network("uecd", value_heads=("shaped", "sparse", "cost"), aux=("opponent",))
    params = net.init(key, obs)                        # obs (B, H, W, C), uint8 or float
    out = net.apply(params, obs)                       # NetOutput: logits, values, aux
    pol = net.apply(params, obs, mask, source, key, method=net.act)   # sample (rollout)
    pol = net.apply(params, obs, mask, source, actions=a, method=net.act)  # evaluate (PPO)

`obs` is `(B, H, W, C)`; a map of any size works for every architecture but GridNet (16x16),
including padded multi-map batches (padded cells are zero planes and have no source cells).
The per-cell logits, masks and actions are flattened as `y * W + x`, the env's cell order.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.env.masks import bool_mask
from jaxrts.nets import heads
from jaxrts.nets.aux_heads import AUX_HEADS, AUX_MODULES
from jaxrts.nets.backbones import GridNetBackbone, ImpalaBackbone, UNetBackbone
from jaxrts.nets.blocks import activation, conv, deconv3, pad_to_multiple
from jaxrts.nets.layout import default_unit_channels
from jaxrts.nets.value_heads import VALUE_HEADS, Critic, HLGauss, hl_gauss_value

# name -> (backbone factory(cfg), critic kind, actor projection: 'deconv' | 'conv')
ARCH_SPECS: dict[str, tuple[Any, str, str]] = {
    "gridnet": (lambda m: GridNetBackbone(m.gelu), "flatten", "deconv"),
    "impala": (lambda m: ImpalaBackbone(m.gelu), "pool", "deconv"),
    "unet": (lambda m: UNetBackbone(m.channels, "se", gelu=m.gelu), "conv", "conv"),
    "impala_entity": (lambda m: ImpalaBackbone(m.gelu, entity=True, max_tokens=m.max_tokens),
                      "pool", "deconv"),
    "unet_entity": (lambda m: UNetBackbone(m.channels, "se", entity=True,
                                           max_tokens=m.max_tokens, gelu=m.gelu), "conv", "conv"),
    "unet_entity_cbam": (lambda m: UNetBackbone(m.channels, "cbam", entity=True,
                                                max_tokens=m.max_tokens, gelu=m.gelu),
                         "conv", "conv"),
    "uecd": (lambda m: UNetBackbone(m.channels, "cbam", (2, 3, 4), (3, 2), entity=True,
                                    attention=True, max_tokens=m.max_tokens, gelu=m.gelu),
             "conv", "conv"),
}


@struct.dataclass
class NetOutput:
    """`logits` (B, HW, 78) unmasked per-cell logits (None for the autoregressive head, whose
    logits depend on the actions: see `act`); `features` (B, HW, D) the actor's per-cell
    pre-projection features (autoregressive only, else None); `values` {head: (B,)} (normalised
    values under PopArt, tanh-bounded for 'sparse' otherwise); `value_logits` {head: (B, 255)}
    under HL-Gauss, else {}; `aux` {name: prediction}; `hidden` the critic's input features."""

    logits: Any
    features: Any
    values: dict
    value_logits: dict
    aux: dict
    hidden: jax.Array


@struct.dataclass
class PolicyOutput:
    """`actions` (B, HW, 7) int32; `log_prob`, `entropy` (B,) summed over source cells (and
    gated by Eq. 9.2 when hierarchical); `logits` (B, HW, 78) the unmasked logits that produced
    them; plus the forward pass's values / value_logits / aux."""

    actions: jax.Array
    log_prob: jax.Array
    entropy: jax.Array
    logits: jax.Array
    values: dict
    value_logits: dict
    aux: dict


class ActorCritic(nn.Module):
    """Options (all static): `arch` (a key of `ARCH_SPECS`), `channels` C1 of the U-Nets (48),
    `gelu`, `max_tokens` of the entity Transformer (128), `value_heads` (a subset of
    shaped / sparse / cost, in that order), `hl_gauss` (255-bin classification critics),
    `popart` (values are PopArt-normalised; no tanh on 'sparse'), `spp` (SPP critic pooling),
    `autoregressive` (Eq. 9.1 head, embeddings `ar_embed`), `aux` (names from `AUX_HEADS`),
    `unit_channels` (the unit-type planes that make entity tokens; default from the channel
    count, see `jaxrts.nets.layout`)."""

    arch: str = "uecd"
    channels: int = 48
    gelu: bool = False
    max_tokens: int = 128
    value_heads: tuple[str, ...] = ("shaped",)
    hl_gauss: bool = False
    popart: bool = False
    spp: bool = False
    autoregressive: bool = False
    ar_embed: int = 8
    aux: tuple[str, ...] = ()
    unit_channels: tuple[int, ...] | None = None

    def setup(self):
        if self.arch not in ARCH_SPECS:
            raise ValueError(f"unknown architecture {self.arch!r}; known: {sorted(ARCH_SPECS)}")
        bad = [h for h in self.value_heads if h not in VALUE_HEADS]
        if bad or not self.value_heads or len(set(self.value_heads)) != len(self.value_heads):
            raise ValueError(f"value_heads={self.value_heads!r}: expected distinct names from "
                             f"{VALUE_HEADS}")
        bad = [a for a in self.aux if a not in AUX_HEADS]
        if bad:
            raise ValueError(f"aux={self.aux!r}: unknown heads {bad}; known: {AUX_HEADS}")
        if self.hl_gauss and self.popart:
            raise ValueError("hl_gauss and popart are incompatible (thesis 10.3): pick one")
        make, self.critic_kind, self.projection = ARCH_SPECS[self.arch]
        self.backbone = make(self)
        self.hl = HLGauss()
        out_dim = self.hl.bins if self.hl_gauss else 1
        self.critics = {h: Critic(self.critic_kind, out_dim, self.spp, self.gelu,
                                  name=f"critic_{h}") for h in self.value_heads}
        self.aux_heads = {a: AUX_MODULES[a](self.gelu, name=f"aux_{a}") for a in self.aux}
        if self.autoregressive:
            self.ar_head = heads.AutoregressiveHead(self.ar_embed, name="ar_head")
            if self.projection == "deconv":
                self.ar_features = deconv3(32, name="ar_features")
        elif self.projection == "deconv":
            self.actor_out = deconv3(heads.NUM_LOGITS, name="actor_out")
        else:
            self.actor_out = conv(heads.NUM_LOGITS, 3, scale=0.01, name="actor_out")

    def _check(self, obs):
        if obs.ndim != 4:
            raise ValueError(f"observations must be (B, H, W, C); got shape {obs.shape}")
        return obs.astype(jnp.float32)

    def __call__(self, obs) -> NetOutput:
        x = self._check(obs)
        b, h, w, c = x.shape
        units = self.unit_channels or default_unit_channels(c)
        xp = x if self.arch == "gridnet" else pad_to_multiple(x, self.backbone.stride)
        out = self.backbone(xp, units)
        hidden = out.hidden[:, :h, :w] if self.projection == "conv" else out.hidden
        logits = features = None
        if self.autoregressive:
            f = (hidden if self.projection == "conv" else
                 activation(self.gelu)(self.ar_features(out.trunk))[:, :h, :w])
            features = f.reshape(b, h * w, f.shape[-1])
            if self.is_initializing():  # create the head's parameters during `init`
                self.ar_head(features, jnp.zeros((b, h * w, len(heads.NVEC)), jnp.int32))
        else:
            logits = self.actor_out(out.trunk)[:, :h, :w].reshape(b, h * w, heads.NUM_LOGITS)
        values, value_logits = {}, {}
        for name, critic in self.critics.items():
            o = critic(hidden)
            if self.hl_gauss:
                value_logits[name] = o
                v = hl_gauss_value(o, self.hl)
            else:
                v = o[:, 0]
            values[name] = jnp.tanh(v) if (name == "sparse" and not self.popart) else v
        aux = {}
        for name, head in self.aux_heads.items():
            p = head(hidden)
            if p.ndim == 4 and p.shape[1:3] != (h, w):
                hp, wp = xp.shape[1:3]
                p = jax.image.resize(p, (b, hp, wp, p.shape[-1]), "bilinear")[:, :h, :w]
            aux[name] = p
        return NetOutput(logits=logits, features=features, values=values,
                         value_logits=value_logits, aux=aux, hidden=hidden)

    def act(self, obs, action_mask, source_mask, key=None, actions=None, greedy: bool = False,
            hierarchical: bool = False) -> PolicyOutput:
        """Sample (`key`), take the greedy action (`greedy=True`), or evaluate given `actions`
        (B, HW, 7); `action_mask` (B, HW, 78) bool or packed (B, HW, 3) uint32, and `source_mask`
        (B, HW), as the env gives them."""
        action_mask = bool_mask(action_mask)
        out = self(obs)
        if actions is None and key is None and not greedy:
            raise ValueError("act: pass `key` to sample, `actions` to evaluate, or greedy=True")
        if self.autoregressive:
            if actions is None:
                actions, logits = self.ar_head.sample(
                    key if key is not None else jax.random.PRNGKey(0), out.features,
                    action_mask, greedy)
            else:
                logits = self.ar_head(out.features, actions)
        else:
            logits = out.logits
            if actions is None:
                actions = (heads.mode(logits, action_mask) if greedy else
                           heads.sample(key, logits, action_mask))
        lp, ent = heads.log_prob_entropy(logits, action_mask, actions, source_mask, hierarchical)
        return PolicyOutput(actions=actions.astype(jnp.int32), log_prob=lp, entropy=ent,
                            logits=logits, values=out.values, value_logits=out.value_logits,
                            aux=out.aux)
