"""The value side of the PPO update (thesis 9.3): decomposed heads, PopArt and HL-Gauss.

With `--triple-value-heads` the network has three critics (Table 9.3), each on its own reward
stream with its own gamma / lambda and value-loss coefficient c_v:

- shaped: the env's scalar reward, the weighted sum of the 9 raw components (Table 7.4, the
  weights of this update's reward schedule), gamma 0.99 / lambda 0.95, c_v 0.5;
- sparse: the raw win/draw/loss component in {-1, 0, 1}, unweighted (`gamma_sparse`,
  `gae_lambda_sparse`, `vf_coef_sparse`); the network's sparse head is tanh-bounded unless
  PopArt is on;
- cost: `info["cost_reward"]`, the change of the normalised military score (`gamma_cost`, ...).

Each head gets its own GAE pass (`gae.gae`) on its own rewards; the policy gradient uses the
blend of Eq. 9.3, each head's advantage z-scored per minibatch (the same statistics as the
single-head normalisation, `losses.normalize_advantages`) and weighted by `advantage_weights`
(or the phase schedule). Without triple heads there is one head, "shaped", and everything below
reduces to the baseline's computation.

PopArt (Eq. 9.4-9.5, `--popart`): the critics predict normalised values; the rollout
denormalises them (sigma * v + mu) with the runner's statistics, so GAE runs on denormalised
values. After GAE the statistics of every head move towards the batch's returns (EMA with
`popart_alpha`) and each head's last layer is rescaled so that its denormalised output is
unchanged for every input (`nets.value_heads.popart_update`); the value loss is then taken in
the new normalised space (targets and the old values normalised with the new statistics).

HL-Gauss (Eq. 9.6-9.7, `--hl-gauss`): each critic outputs `hl_gauss_bins` logits; its value
(for GAE, and what the rollout stores) is the decoded symexp(sum p_i c_i), and its value loss is
the cross-entropy against the Gaussian soft target of the return (sigma 0.75 over 255 bins on
[-10, 10] in symlog space). The cross-entropy has no value clipping (a clipped cross-entropy
has no meaning) and no factor 1/2.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp
from flax import struct

from jaxrts.nets import value_heads as vh
from jaxrts.train import gae as gae_lib
from jaxrts.train import losses
from jaxrts.train.config import TrainConfig

TRIPLE = ("shaped", "sparse", "cost")


@dataclasses.dataclass(frozen=True)
class HeadSpec:
    """The value heads of a run, in network order, with their GAE parameters."""

    names: tuple[str, ...]
    gammas: tuple[float, ...]
    lambdas: tuple[float, ...]
    popart: bool
    popart_alpha: float
    hl_gauss: bool
    hl_bins: int

    @property
    def num(self) -> int:
        return len(self.names)

    @property
    def hl(self) -> vh.HLGauss:
        return vh.HLGauss(bins=self.hl_bins)


def head_spec(config: TrainConfig) -> HeadSpec:
    if config.triple_value_heads:
        names = TRIPLE
        gammas = (config.gamma, config.gamma_sparse, config.gamma_cost)
        lambdas = (config.gae_lambda, config.gae_lambda_sparse, config.gae_lambda_cost)
    else:
        names, gammas, lambdas = ("shaped",), (config.gamma,), (config.gae_lambda,)
    return HeadSpec(names=names, gammas=gammas, lambdas=lambdas, popart=config.popart,
                    popart_alpha=config.popart_alpha, hl_gauss=config.hl_gauss,
                    hl_bins=config.hl_gauss_bins)


# ---------------------------------------------------------------------------------------------
# PopArt statistics (part of the RunnerState, so resume and vmapped seeds carry them)


@struct.dataclass
class ValueStats:
    """PopArt's running mean / std of each head's returns, (H,) each (mu 0, sigma 1 without
    PopArt, where they are never moved)."""

    mu: jnp.ndarray
    sigma: jnp.ndarray

    @classmethod
    def create(cls, num_heads: int) -> "ValueStats":
        return cls(mu=jnp.zeros((num_heads,), jnp.float32), sigma=jnp.ones((num_heads,), jnp.float32))


def denormalize(spec: HeadSpec, stats: ValueStats, values):
    """Network values (..., H) -> the values GAE uses: sigma * v + mu under PopArt, else v."""
    return stats.sigma * values + stats.mu if spec.popart else values


def normalize(spec: HeadSpec, stats: ValueStats, values):
    return (values - stats.mu) / stats.sigma if spec.popart else values


def popart_step(spec: HeadSpec, params, stats: ValueStats, returns) -> tuple[Any, ValueStats]:
    """Eq. 9.4 per head on `returns` (..., H) and the output-preserving rescale of each head's
    `critic_<head>/out` layer. Identity without PopArt."""
    if not spec.popart:
        return params, stats
    mus, sigmas = [], []
    flat = returns.reshape(-1, spec.num)
    for i, name in enumerate(spec.names):
        old = vh.PopArtStats(mu=stats.mu[i], sigma=stats.sigma[i])
        params, new = vh.popart_update(params, old, flat[:, i], head=name, alpha=spec.popart_alpha)
        mus.append(new.mu)
        sigmas.append(new.sigma)
    return params, ValueStats(mu=jnp.stack(mus), sigma=jnp.stack(sigmas))


def fold_stats(spec: HeadSpec, params, stats: ValueStats):
    """Params whose *unnormalised* outputs equal the denormalised values of (params, stats):
    each head's out layer absorbs sigma and mu (the rescale to mu 0, sigma 1)."""
    unit = ValueStats.create(spec.num)
    p = params["params"]
    for i, name in enumerate(spec.names):
        old = vh.PopArtStats(mu=stats.mu[i], sigma=stats.sigma[i])
        new = vh.PopArtStats(mu=unit.mu[i], sigma=unit.sigma[i])
        p = {**p, f"critic_{name}": {**p[f"critic_{name}"],
                                     "out": vh.popart_rescale_layer(p[f"critic_{name}"]["out"], old, new)}}
    return {**params, "params": p}


# ---------------------------------------------------------------------------------------------
# Rewards, GAE, blend


def head_rewards(spec: HeadSpec, reward, raw, cost):
    """(B, H) per-head rewards of one step: shaped = the env's weighted reward, sparse = the raw
    win/draw/loss component (index 0 of `rewards.COMPONENT_NAMES`), cost = the cost reward."""
    streams = {"shaped": reward, "sparse": raw[..., 0], "cost": cost}
    return jnp.stack([streams[n] for n in spec.names], axis=-1)


def head_gae(spec: HeadSpec, rewards, values, terminated, truncated, last_value, final_values,
             bootstrap_truncated: bool):
    """`(advantages, returns)` (T, B, H): one GAE pass per head with its own gamma / lambda."""
    advs, rets = [], []
    for i in range(spec.num):
        a, r = gae_lib.gae(rewards[..., i], values[..., i], terminated, truncated, last_value[..., i],
                           spec.gammas[i], spec.lambdas[i], final_values=final_values[..., i],
                           bootstrap_truncated=bootstrap_truncated)
        advs.append(a)
        rets.append(r)
    return jnp.stack(advs, -1), jnp.stack(rets, -1)


def blend_advantages(spec: HeadSpec, adv, weights, mask=None, normalize_adv: bool = True):
    """The policy-gradient advantage of a minibatch from per-head advantages (N, H).

    One head: the baseline's per-minibatch normalisation (when `normalize_adv`). Several: Eq.
    9.3, `sum_h w_h * z(A_h)` with each z-score over the minibatch (`mask`: PAE's kept steps
    define the statistics)."""
    if spec.num == 1:
        a = adv[..., 0]
        return losses.normalize_advantages(a, mask) if normalize_adv else a
    z = jnp.stack([losses.normalize_advantages(adv[..., i], mask) for i in range(spec.num)], -1)
    return jnp.sum(z * weights, axis=-1)


# ---------------------------------------------------------------------------------------------
# Value losses


def head_value_losses(spec: HeadSpec, values, value_logits, old_values, returns, stats: ValueStats,
                      clip_coef: float, clip: bool):
    """Per-head value losses (H,) of a minibatch.

    `values` (N, H): the network's outputs now (normalised under PopArt); `value_logits`
    {head: (N, bins)} under HL-Gauss; `old_values` / `returns` (N, H) denormalised (the
    rollout's values and the GAE returns), normalised here with `stats` (PopArt's new
    statistics) so that loss and prediction share one space."""
    out = []
    for i, name in enumerate(spec.names):
        if spec.hl_gauss:
            out.append(jnp.mean(vh.hl_gauss_loss(value_logits[name], returns[:, i], spec.hl)))
            continue
        v_old = normalize(spec, stats, old_values)[:, i] if spec.popart else old_values[:, i]
        ret = normalize(spec, stats, returns)[:, i] if spec.popart else returns[:, i]
        out.append(losses.value_loss(values[:, i], v_old, ret, clip_coef, clip))
    return jnp.stack(out)


def rescale_error(spec: HeadSpec, before, after):
    """max |V_after - V_before| / max(1, |V_before|) over a batch of denormalised values: how far
    PopArt's rescale moved them (0 up to float rounding)."""
    return jnp.max(jnp.abs(after - before) / jnp.maximum(1.0, jnp.abs(before)))


def head_values(spec: HeadSpec, out_values: dict):
    """The network's {head: (B,)} values as (B, H) in head order."""
    return jnp.stack([out_values[n] for n in spec.names], axis=-1)


__all__ = ["HeadSpec", "ValueStats", "blend_advantages", "denormalize", "fold_stats", "head_gae",
           "head_rewards", "head_spec", "head_value_losses", "head_values", "normalize", "popart_step",
           "rescale_error"]

