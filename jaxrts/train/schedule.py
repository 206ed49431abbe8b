"""Hyperparameter schedules as pure functions of the update index (or of environment steps).

The thesis anneals the learning rate (2.5e-4 → 0) and the entropy coefficient (0.01 → 0.001)
linearly over training (Table 9.1), the way CleanRL does: update `u` (0-based) of `U` uses
`start + (end - start) * u / U`, so the first update uses the start value and the end value is
approached, never reached, at the last update. The multi-phase scheduler of Figure 9.3 holds
plateau values and interpolates between them over given step windows; with `--phase-steps` it
drives the learning rate, entropy, shaped-reward weight, advantage blend weights and value-loss
coefficients (each `--phase-*` given replaces that quantity's constant or linear annealing), and
the dense→sparse reward weights (`--reward-schedule linear`) are the same shape with one window.
Phase steps are this run's environment steps (`update * batch_size`; a fine-tuning run starts at 0).

All functions accept Python numbers or traced JAX scalars, so they run inside `jit`/`scan` (the
update index is a traced loop counter there) and on the host alike.
"""

from __future__ import annotations

from typing import Callable, Sequence

import jax.numpy as jnp

from jaxrts.train.config import TrainConfig

Schedule = Callable[[jnp.ndarray], jnp.ndarray]


def linear(start: float, end: float, num_updates: int) -> Schedule:
    """`u ↦ start + (end - start) * clip(u / num_updates, 0, 1)`, u the 0-based update index."""
    if num_updates < 1:
        raise ValueError(f"linear schedule: num_updates must be >= 1, got {num_updates}")

    def schedule(update):
        frac = jnp.clip(jnp.asarray(update, jnp.float32) / num_updates, 0.0, 1.0)
        return jnp.float32(start) + (jnp.float32(end) - jnp.float32(start)) * frac

    return schedule


def constant(value: float) -> Schedule:
    return lambda update: jnp.float32(value) + 0.0 * jnp.asarray(update, jnp.float32)


def piecewise(values: Sequence[float], boundaries: Sequence[float]) -> Schedule:
    """Figure 9.3's multi-phase schedule of `x` (usually environment steps).

    `values = [v1, ..., vN]`, `boundaries = [s1, e1, ..., s_{N-1}, e_{N-1}]` strictly increasing:
    the value is v1 until s1, moves linearly to v2 by e1, holds v2 until s2, and so on; after the
    last window it is vN."""
    values = [float(v) for v in values]
    boundaries = [float(b) for b in boundaries]
    if len(boundaries) != 2 * (len(values) - 1):
        raise ValueError(f"piecewise schedule: {len(values)} values need {2 * (len(values) - 1)} "
                         f"boundaries, got {len(boundaries)}")
    if any(a >= b for a, b in zip(boundaries, boundaries[1:])):
        raise ValueError(f"piecewise schedule: boundaries must be strictly increasing, got {boundaries}")

    def schedule(x):
        x = jnp.asarray(x, jnp.float32)
        out = jnp.float32(values[0])
        # Each window adds its step v_{i+1} - v_i, ramped over [s_i, e_i]; windows do not overlap,
        # so the sum is the plateau value outside windows and the interpolation inside one.
        for i in range(len(values) - 1):
            s, e = boundaries[2 * i], boundaries[2 * i + 1]
            ramp = jnp.clip((x - s) / (e - s), 0.0, 1.0)
            out = out + (values[i + 1] - values[i]) * ramp
        return out

    return schedule


def learning_rate(config: TrainConfig) -> Schedule:
    """Learning rate as a function of the update index."""
    if config.phase_steps is not None and config.phase_lr is not None:
        steps = piecewise(config.phase_lr, config.phase_steps)
        return lambda update: steps(jnp.asarray(update, jnp.float32) * config.batch_size)
    if config.anneal_lr:
        return linear(config.learning_rate, config.learning_rate_end, config.num_updates)
    return constant(config.learning_rate)


def optimizer_learning_rate(config: TrainConfig) -> Schedule:
    """The learning rate as a function of optax's step count: every update takes
    `update_epochs * num_minibatches` optimiser steps, all at that update's rate."""
    by_update = learning_rate(config)
    steps_per_update = config.update_epochs * config.num_minibatches
    return lambda count: by_update(jnp.asarray(count, jnp.int32) // steps_per_update)


def entropy_coef(config: TrainConfig) -> Schedule:
    """Entropy coefficient β as a function of the update index (linear ent_coef → ent_coef_end)."""
    if config.phase_steps is not None and config.phase_ent_coef is not None:
        steps = piecewise(config.phase_ent_coef, config.phase_steps)
        return lambda update: steps(jnp.asarray(update, jnp.float32) * config.batch_size)
    return linear(config.ent_coef, config.ent_coef_end, config.num_updates)


# The sparse end point of the dense→sparse transition (section 9.3): win/loss only, weight 10.
SPARSE_REWARD_WEIGHT = (10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def reward_weights(config: TrainConfig, dense: Sequence[float], sparse: Sequence[float] = SPARSE_REWARD_WEIGHT,
                   win_loss_index: int = 0) -> Schedule:
    """Reward weight vector as a function of the update index.

    Without `--reward-schedule` it is `dense` throughout; with `linear` it moves from `dense` to
    `sparse` between `reward_schedule_start` and `reward_schedule_end` (fractions of training).
    `sparse` defaults to the thesis's `[10, 0, ..., 0]` with the win/loss weight at
    `win_loss_index` (the env's component order decides where it is)."""
    dense = jnp.asarray(dense, jnp.float32)
    sparse = jnp.asarray(sparse, jnp.float32)
    if sparse.shape != dense.shape:
        raise ValueError(f"reward_weights: dense {dense.shape} and sparse {sparse.shape} differ in shape")
    if win_loss_index != 0:
        sparse = jnp.roll(sparse, win_loss_index)
    if config.phase_shaped_weight is not None:
        shaped = by_steps(config, config.phase_shaped_weight)
        return lambda update: (lambda w: w * dense + (1.0 - w) * sparse)(shaped(update))
    if config.reward_schedule == "none":
        return lambda update: dense + 0.0 * jnp.asarray(update, jnp.float32)
    ramp = piecewise([0.0, 1.0], [config.reward_schedule_start * config.num_updates,
                                  config.reward_schedule_end * config.num_updates])

    def schedule(update):
        a = ramp(update)
        return (1.0 - a) * dense + a * sparse

    return schedule


# ---------------------------------------------------------------------------------------------
# The multi-phase schedule of the other quantities Table 9.2 says it moves


def by_steps(config: TrainConfig, values: Sequence[float]) -> Schedule:
    """`piecewise(values, phase_steps)` as a function of the update index: update u has done
    `u * batch_size` environment steps of this run (a fine-tuning run counts from its own 0)."""
    steps = piecewise(values, config.phase_steps)
    return lambda update: steps(jnp.asarray(update, jnp.float32) * config.batch_size)


def _vector_by_steps(config: TrainConfig, flat: Sequence[float], width: int) -> Schedule:
    """Per-phase vectors of `width` values (flattened, one vector per phase endpoint), each
    component interpolated as `by_steps`: update index -> (width,) float32."""
    parts = [by_steps(config, [flat[p * width + i] for p in range(len(flat) // width)]) for i in range(width)]
    return lambda update: jnp.stack([f(update) for f in parts])


def advantage_weights(config: TrainConfig, default: Sequence[float] = (0.5, 0.3, 0.2)) -> Schedule:
    """The blend weights (shaped, sparse, cost) of Eq. 9.3 per update: `phase_advantage_weights`
    interpolated over the phases, else `advantage_weights` (default Table 9.3's 0.5 / 0.3 / 0.2)."""
    if config.phase_advantage_weights is not None:
        return _vector_by_steps(config, config.phase_advantage_weights, 3)
    w = jnp.asarray(config.advantage_weights if config.advantage_weights is not None else default, jnp.float32)
    return lambda update: w + 0.0 * jnp.asarray(update, jnp.float32)


def value_coefs(config: TrainConfig) -> Schedule:
    """The value-loss coefficients (shaped, sparse, cost) per update: `phase_vf_coef`
    interpolated over the phases, else `vf_coef` / `vf_coef_sparse` / `vf_coef_cost`."""
    if config.phase_vf_coef is not None:
        return _vector_by_steps(config, config.phase_vf_coef, 3)
    c = jnp.asarray((config.vf_coef, config.vf_coef_sparse, config.vf_coef_cost), jnp.float32)
    return lambda update: c + 0.0 * jnp.asarray(update, jnp.float32)
