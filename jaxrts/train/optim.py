"""The optimiser: global-norm gradient clipping, then Adam at the scheduled learning rate.

Table 9.1: max gradient norm 0.5, learning rate 2.5e-4 annealed linearly to 0 by update (see
`schedule.optimizer_learning_rate`: optax counts minibatch steps, the schedule is per update).
Adam's epsilon is 1e-5 as in the thesis's (CleanRL-derived) code. The clipped norm is the norm of
the whole gradient pytree, as torch's `clip_grad_norm_` computes it.
"""

from __future__ import annotations

import optax

from jaxrts.train import schedule
from jaxrts.train.config import TrainConfig


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    return optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm),
        optax.adam(learning_rate=schedule.optimizer_learning_rate(config), eps=config.adam_eps),
    )
