"""jaxrts.nets: the seven architectures of the thesis (ch. 8) and their heads (ch. 9), in Flax.

Public API (what the training code uses):
- `make_network(name, **options) -> ActorCritic`, `ARCHITECTURES`, `count_params`,
  `init_params`;
- `ActorCritic.__call__(obs) -> NetOutput` and `ActorCritic.act(obs, mask, source, key |
  actions) -> PolicyOutput`;
- policy: `heads.sample / mode / log_prob_entropy / hierarchical_weights`;
- values: `PopArtStats`, `popart_update`, `popart_denormalize`, `hl_gauss_loss`,
  `hl_gauss_target`, `hl_gauss_value`;
- aux losses: `ownership_loss`, `unit_count_loss`, `info_nce_loss`, `focal_loss`.
"""

from jaxrts.nets import heads
from jaxrts.nets.actor_critic import ActorCritic, NetOutput, PolicyOutput
from jaxrts.nets.aux_heads import (AUX_HEADS, focal_loss, info_nce_loss, ownership_loss,
                                   unit_count_loss)
from jaxrts.nets.heads import hierarchical_weights, log_prob_entropy, mode, sample
from jaxrts.nets.registry import (ARCHITECTURES, TABLE_8_1_PARAMS, count_params, init_params,
                                  make_network, param_count)
from jaxrts.nets.value_heads import (VALUE_HEADS, HLGauss, PopArtStats, hl_gauss_loss,
                                     hl_gauss_target, hl_gauss_value, popart_denormalize,
                                     popart_new_stats, popart_normalize, popart_update)

__all__ = [
    "ARCHITECTURES", "AUX_HEADS", "ActorCritic", "HLGauss", "NetOutput", "PolicyOutput",
    "PopArtStats", "TABLE_8_1_PARAMS", "VALUE_HEADS", "count_params", "focal_loss", "heads",
    "hierarchical_weights", "hl_gauss_loss", "hl_gauss_target", "hl_gauss_value",
    "info_nce_loss", "init_params", "log_prob_entropy", "make_network", "mode",
    "ownership_loss", "param_count", "popart_denormalize", "popart_new_stats",
    "popart_normalize", "popart_update", "sample", "unit_count_loss",
]
