"""`--init-from RUN_DIR[/checkpoints/update_N]`: start a run from another run's network.

The source is any directory `jaxrts.train.policy.load_policy` reads: a run directory holding a
`config.json` and trainer-format checkpoints (its newest is used) or one checkpoint directory
(a trainer run's, or one written in the trainer's format by another tool, e.g. behaviour
cloning). Its network is rebuilt from its own config and restored with every check the loader
makes (format, config, layout, checksums); then it must have exactly the shapes of the network
this run builds: a difference is refused before anything is compiled, naming the fields of the
two configs that change the network's shapes (`SHAPE_FIELDS`), or the parameter paths when no
listed field explains it.

Only the network is taken. The optimiser state, the envs, the PRNG key and the update counter
start afresh (update 0, so the schedules and the phase steps count from this run's own start).
PopArt's statistics: when both runs use PopArt and `init_from_popart` is on (the default), the
source's are kept; otherwise a source's statistics are folded into its value layers
(`values.fold_stats`), so the denormalised values of the network are the source's either way.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.train import checkpoint as ckpt
from jaxrts.train import values as values_lib
from jaxrts.train.config import ConfigError, TrainConfig

# Fields whose difference changes the network's parameter shapes (input channels, widths,
# heads): the ones a shape mismatch is explained by.
SHAPE_FIELDS = ("architecture", "arch_channels", "spp_critic", "autoregressive", "ar_embed_dim",
                "triple_value_heads", "hl_gauss", "hl_gauss_bins", "extended_obs", "reserved_obs",
                "filtered_masks", "frame_stack", "map", "aux_spatial", "aux_unit_count",
                "aux_contrastive", "aux_opponent_modeling")

STATS_FIELD = ".value_stats"


def _shape_spec(tree) -> list:
    return [[p, s, d] for p, s, d in ckpt.leaf_spec(tree)]


def load_network(config: TrainConfig, policy, spec: values_lib.HeadSpec, obs) -> tuple[Any, Any]:
    """`(params, value_stats)` (numpy) of `config.init_from` for this run's `policy`, checked
    against the parameters `policy.init` builds on `obs` (an abstract batch is enough)."""
    from jaxrts.train import policy as policy_lib  # noqa: PLC0415 - policy imports ppo

    src = policy_lib.load_policy(config.init_from)
    want = jax.eval_shape(policy.init, jax.random.PRNGKey(0), obs)
    got_spec, want_spec = _shape_spec(src.params), _shape_spec(want)
    if got_spec != want_spec or jax.tree.structure(src.params) != jax.tree.structure(want):
        differ = [f"{f}={getattr(src.config, f)!r} (source) != {getattr(config, f)!r} (this run)"
                  for f in SHAPE_FIELDS if getattr(src.config, f, None) != getattr(config, f, None)]
        if not differ:
            diff = [f"{a[0]} {a[1]} != {b[1]}" for a, b in zip(got_spec, want_spec) if a != b][:5]
            differ = [f"network layout: {'; '.join(diff) or 'different parameter trees'}"]
        raise ConfigError(f"init_from={config.init_from!r}: the source network has other shapes than "
                          f"this run's: {'; '.join(differ)}")
    params = jax.tree.map(np.asarray, src.params)
    src_spec = values_lib.head_spec(src.config)
    stats = values_lib.ValueStats.create(spec.num)
    if src.config.popart:
        src_stats = _load_stats(src, src_spec)
        if config.popart and config.init_from_popart:
            stats = src_stats
        else:
            params = values_lib.fold_stats(src_spec, params, src_stats)
    return jax.tree.map(np.asarray, params), jax.tree.map(np.asarray, stats)


def _load_stats(src, src_spec: values_lib.HeadSpec):
    """The source checkpoint's PopArt statistics (the RunnerState's `value_stats` leaves)."""
    from jaxrts.train import policy as policy_lib  # noqa: PLC0415

    meta = ckpt.read_meta(src.checkpoint)
    indices = [i for i, s in enumerate(meta["leaves"]) if isinstance(s, list) and s
               and isinstance(s[0], str) and s[0].startswith(STATS_FIELD + ".")]
    template = values_lib.ValueStats.create(src_spec.num)
    if len(indices) != len(jax.tree.leaves(template)):
        raise ckpt.CheckpointError(f"checkpoint {src.checkpoint}: its config has popart on but it holds "
                                   f"no {STATS_FIELD} leaves")
    return jax.tree.map(jnp.asarray, policy_lib._restore_params(src.checkpoint, indices, template))
