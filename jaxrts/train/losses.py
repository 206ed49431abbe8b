"""The PPO objective's terms (Eq. 3.16–3.20, 9.8–9.9) as pure functions of flat minibatch arrays.

Losses are written to be *minimised*: the total is

    loss = pg_loss - beta * entropy + c_v * v_loss

with `pg_loss = E[w_t * max(-rho_t A_t, -clip(rho_t, 1-eps, 1+eps) A_t)]` (the negated clipped
surrogate, Eq. 3.16; `w_t` the MCW weights of Eq. 9.9, 1 without MCW) and `v_loss` the clipped
value loss of Eq. 3.19 with the conventional factor 1/2 that the thesis's code (and CleanRL, whose
c_v = 0.5 Table 9.1 inherits) applies: `v_loss = 0.5 * E[max((V - R)^2, (V~ - R)^2)]`,
`V~ = V_old + clip(V - V_old, -eps, eps)`.

Advantages are normalised per minibatch (Table 9.1) with the sample standard deviation (ddof 1,
torch's `std`, as the thesis's code) plus 1e-8.
"""

from __future__ import annotations

import jax.numpy as jnp

ADV_EPS = 1e-8


def normalize_advantages(adv, mask=None):
    """`(adv - mean) / (std + 1e-8)` over the minibatch (sample std, ddof 1).

    With `mask` (bool, same shape) only the masked-in entries define the statistics (PAE zeroes
    the others afterwards)."""
    adv = jnp.asarray(adv, jnp.float32)
    if mask is None:
        n = adv.size
        mean = jnp.mean(adv)
        var = jnp.sum((adv - mean) ** 2) / jnp.maximum(n - 1, 1)
    else:
        m = jnp.asarray(mask, jnp.float32)
        n = jnp.sum(m)
        mean = jnp.sum(adv * m) / jnp.maximum(n, 1.0)
        var = jnp.sum(m * (adv - mean) ** 2) / jnp.maximum(n - 1.0, 1.0)
    return (adv - mean) / (jnp.sqrt(var) + ADV_EPS)


def policy_loss(logp_new, logp_old, advantages, clip_coef, weights=None):
    """Clipped surrogate (Eq. 3.16), negated for minimisation. Returns `(loss, stats)` with
    stats `approx_kl` (the k3 estimator E[(rho - 1) - log rho]) and `clip_fraction`
    (share of |rho - 1| > eps); `weights` are per-transition MCW weights (mean 1)."""
    log_ratio = logp_new - logp_old
    ratio = jnp.exp(log_ratio)
    unclipped = -advantages * ratio
    clipped = -advantages * jnp.clip(ratio, 1.0 - clip_coef, 1.0 + clip_coef)
    per_sample = jnp.maximum(unclipped, clipped)
    if weights is not None:
        per_sample = per_sample * weights
    stats = {
        "approx_kl": jnp.mean((ratio - 1.0) - log_ratio),
        "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > clip_coef).astype(jnp.float32)),
    }
    return jnp.mean(per_sample), stats


def value_loss(v_new, v_old, returns, clip_coef, clip: bool = True):
    """Eq. 3.19 with the factor 1/2: `0.5 * E[max((V-R)^2, (V_old + clip(V-V_old, ±eps) - R)^2)]`;
    without `clip`, `0.5 * E[(V-R)^2]`."""
    unclipped = (v_new - returns) ** 2
    if not clip:
        return 0.5 * jnp.mean(unclipped)
    v_clipped = v_old + jnp.clip(v_new - v_old, -clip_coef, clip_coef)
    return 0.5 * jnp.mean(jnp.maximum(unclipped, (v_clipped - returns) ** 2))


def ppo_loss(logp_new, logp_old, advantages, entropy, v_new, v_old, returns, *, clip_coef,
             ent_coef, vf_coef, clip_vloss: bool = True, weights=None):
    """Total loss (Eq. 3.17 / 9.9, minimised) and its terms."""
    pg, stats = policy_loss(logp_new, logp_old, advantages, clip_coef, weights)
    v = value_loss(v_new, v_old, returns, clip_coef, clip_vloss)
    ent = jnp.mean(entropy)
    total = pg - ent_coef * ent + vf_coef * v
    return total, {"pg_loss": pg, "v_loss": v, "entropy": ent, **stats}


def explained_variance(values, returns):
    """`1 - Var(R - V) / Var(R)` (0 when the returns do not vary): how much of the return the
    critic explains."""
    var_r = jnp.var(returns)
    return jnp.where(var_r > 1e-8, 1.0 - jnp.var(returns - values) / jnp.maximum(var_r, 1e-8), 0.0)


def mcw_weights(win_rates, group):
    """MCW (Eq. 9.8): transition weights `1 - |WR_k - 0.5|` of each transition's opponent group
    `group` (int array, any shape; `win_rates` (K,)), renormalised to mean 1 over the rollout."""
    w = 1.0 - jnp.abs(jnp.asarray(win_rates, jnp.float32) - 0.5)
    per = w[group]
    return per / jnp.mean(per)
