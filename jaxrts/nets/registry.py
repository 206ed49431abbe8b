"""One registry: architecture name -> configured `ActorCritic` (Table 8.1's seven networks).

The names are the thesis code's registry keys, plus the short `uecd` for
U-Net-Entity-CBAM-Deep. `TABLE_8_1_PARAMS` holds the parameter counts the thesis reports at
C1 = 48 for a 27-channel input (the width its deltas imply; see docs/ARCHITECTURES.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrts.nets.actor_critic import ARCH_SPECS, ActorCritic

ALIASES = {"unet_entity_cbam_deep": "uecd", "u-net-entity-cbam-deep": "uecd",
           "impala-cnn": "impala", "impala_cnn": "impala", "u-net": "unet",
           "impala-cnn-entity": "impala_entity", "u-net-entity": "unet_entity",
           "u-net-entity-cbam": "unet_entity_cbam"}

ARCHITECTURES: tuple[str, ...] = ("gridnet", "impala", "unet", "impala_entity", "unet_entity",
                                  "unet_entity_cbam", "uecd")

TABLE_8_1_PARAMS: dict[str, int] = {
    "gridnet": 838_000, "impala": 1_020_000, "unet": 2_590_000, "impala_entity": 1_370_000,
    "unet_entity": 2_900_000, "unet_entity_cbam": 2_900_000, "uecd": 4_720_000}


def canonical_name(name: str) -> str:
    key = name.lower()
    key = ALIASES.get(key, key)
    if key not in ARCH_SPECS:
        raise ValueError(f"unknown architecture {name!r}; known: {list(ARCHITECTURES)} "
                         f"(aliases: {sorted(ALIASES)})")
    return key


def make_network(name: str, **options) -> ActorCritic:
    """The `ActorCritic` for architecture `name` with `options` (see `ActorCritic`)."""
    return ActorCritic(arch=canonical_name(name), **options)


def init_params(net: ActorCritic, key: jax.Array, obs_shape: tuple[int, ...]):
    """Parameters for observations of shape (B, H, W, C) (B may be 1)."""
    return net.init(key, jnp.zeros(obs_shape, jnp.float32))


def param_count(params) -> int:
    return int(sum(x.size for x in jax.tree_util.tree_leaves(params)))


def count_params(name: str, obs_shape=(1, 16, 16, 27), **options) -> int:
    """Parameter count of an architecture without running it (abstract init)."""
    net = make_network(name, **options)
    shapes = jax.eval_shape(lambda k: init_params(net, k, obs_shape), jax.random.PRNGKey(0))
    return param_count(shapes)
