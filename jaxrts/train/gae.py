"""Generalised Advantage Estimation (Eq. 3.13) with terminations and truncations, and PAE.

Rollout convention (time-major, `(T, ...)` arrays, any trailing batch shape):
- `values[t]` is V(s_t) of the observation the policy acted on at step t;
- `rewards[t]`, `terminated[t]`, `truncated[t]` come from the env step that followed action t
  (the episode ended after step t: by a win/loss/draw, or by hitting the cycle cap);
- the env auto-resets, so after a done step `values[t+1]` is the value of the *next episode's*
  first observation and must not be bootstrapped from;
- `last_value` is V of the observation after the last step (the bootstrap of an unfinished
  segment), `final_values[t]` V(info["final_observation"]) of step t (used only for truncations).

TD residual and recursion, with d_t = terminated_t or truncated_t:

    delta_t = r_t + gamma * (1 - d_t) * V_next_t + gamma * b * truncated_t * (1 - terminated_t) * Vfinal_t - V_t
    A_t     = delta_t + gamma * lambda * (1 - d_t) * A_{t+1}

with V_next_t = values[t+1] (last_value at t = T-1) and b = 1 only with `bootstrap_truncated`.
By default a timeout is a terminal step without bootstrap, as in the thesis's code (gym-microrts
reports the cap as `done`); the flag bootstraps it from the terminal observation's value instead.
Returns (the value targets, Eq. 3.18) are `A + V`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(rewards, values, terminated, truncated, last_value, gamma, gae_lambda,
        final_values=None, bootstrap_truncated: bool = False):
    """`(advantages, returns)`, both shaped like `rewards`, by a reverse `lax.scan` over time."""
    rewards = jnp.asarray(rewards, jnp.float32)
    values = jnp.asarray(values, jnp.float32)
    if values.shape != rewards.shape:
        raise ValueError(f"gae: values {values.shape} and rewards {rewards.shape} differ in shape")
    term = jnp.asarray(terminated, jnp.bool_)
    trunc = jnp.asarray(truncated, jnp.bool_)
    done = (term | trunc).astype(jnp.float32)
    next_values = jnp.concatenate([values[1:], jnp.asarray(last_value, jnp.float32)[None]], axis=0)
    bootstrap = gamma * (1.0 - done) * next_values
    if bootstrap_truncated:
        if final_values is None:
            raise ValueError("gae: bootstrap_truncated needs final_values (V of info['final_observation'])")
        final_values = jnp.asarray(final_values, jnp.float32)
        bootstrap = bootstrap + gamma * (trunc & ~term).astype(jnp.float32) * final_values
    deltas = rewards + bootstrap - values
    decay = gamma * gae_lambda * (1.0 - done)

    def step(next_adv, xs):
        delta, k = xs
        adv = delta + k * next_adv
        return adv, adv

    _, advantages = jax.lax.scan(step, jnp.zeros_like(rewards[0]), (deltas, decay), reverse=True)
    return advantages, advantages + values


def pae_mask(terminated, truncated, cutoff: int):
    """PAE (section 9.3): which steps keep their advantage. `(T, ...)` bool.

    In an env's segment (its T steps of this rollout) with no terminal step, only the first
    `cutoff = floor(kappa*T)` steps keep their advantage; a segment containing a terminal step
    (terminated or truncated) keeps all of them. The value loss ignores this mask."""
    done = jnp.asarray(terminated, jnp.bool_) | jnp.asarray(truncated, jnp.bool_)
    t = jnp.arange(done.shape[0]).reshape((-1,) + (1,) * (done.ndim - 1))
    complete = jnp.any(done, axis=0, keepdims=True)
    return complete | (t < cutoff)
