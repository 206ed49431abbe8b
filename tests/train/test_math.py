"""The PPO math against hand-worked numbers and independent numpy loops: GAE (terminations,
truncations, both bootstrap modes), PAE, advantage normalisation, the clipped policy and value
losses, MCW weights, schedules and the optimiser."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxrts.train import gae as G
from jaxrts.train import losses as L
from jaxrts.train import optim, schedule
from jaxrts.train.config import TrainConfig


# --------------------------------------------------------------------------------------------
# GAE


def test_gae_hand_worked_three_steps():
    # One env, T=3, gamma=0.9, lambda=0.5, no episode end.
    r = np.array([1.0, 0.0, 2.0])
    v = np.array([0.5, 1.0, 1.5])
    last = 2.0
    adv, ret = G.gae(r[:, None], v[:, None], np.zeros((3, 1), bool), np.zeros((3, 1), bool),
                     np.array([last]), 0.9, 0.5)
    # delta_2 = 2 + 0.9*2 - 1.5 = 2.3 ; delta_1 = 0 + 0.9*1.5 - 1 = 0.35 ; delta_0 = 1 + 0.9*1 - 0.5 = 1.4
    # A_2 = 2.3 ; A_1 = 0.35 + 0.45*2.3 = 1.385 ; A_0 = 1.4 + 0.45*1.385 = 2.02325
    np.testing.assert_allclose(np.asarray(adv[:, 0]), [2.02325, 1.385, 2.3], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret[:, 0]), [2.52325, 2.385, 3.8], rtol=1e-6)


def test_gae_hand_worked_termination_and_truncation():
    # T=3: the episode terminates after step 0 (reward 1), a new one times out after step 2.
    r = np.array([[1.0], [0.0], [0.5]])
    v = np.array([[0.2], [0.4], [0.6]])
    term = np.array([[True], [False], [False]])
    trunc = np.array([[False], [False], [True]])
    final = np.array([[9.0], [9.0], [3.0]])  # V(final obs); only step 2's is used, only with the flag
    last = np.array([7.0])  # value after the reset: never used here (step 2 is done)
    g, lam = 0.9, 0.5
    adv, _ = G.gae(r, v, term, trunc, last, g, lam, final_values=final)
    # Default: a timeout is terminal. A_2 = 0.5 - 0.6 = -0.1 ; A_1 = 0 + 0.9*0.6 - 0.4 + 0.45*A_2
    # = 0.14 - 0.045 = 0.095 ; A_0 = 1 - 0.2 = 0.8 (terminated: no bootstrap, chain cut).
    np.testing.assert_allclose(np.asarray(adv[:, 0]), [0.8, 0.095, -0.1], rtol=1e-6, atol=1e-7)
    adv_b, _ = G.gae(r, v, term, trunc, last, g, lam, final_values=final, bootstrap_truncated=True)
    # Bootstrapped: A_2 = 0.5 + 0.9*3 - 0.6 = 2.6 ; A_1 = 0.14 + 0.45*2.6 = 1.31 ; A_0 unchanged.
    np.testing.assert_allclose(np.asarray(adv_b[:, 0]), [0.8, 1.31, 2.6], rtol=1e-6)
    with pytest.raises(ValueError, match="final_values"):
        G.gae(r, v, term, trunc, last, g, lam, bootstrap_truncated=True)


def _gae_reference(r, v, term, trunc, last, final, gamma, lam, bootstrap):
    """Forward definition of Eq. 3.13: A_t = sum_k (gamma*lambda)^k delta_{t+k} up to the
    episode's end, computed per env with explicit loops (no recursion shared with the code)."""
    T, N = r.shape
    adv = np.zeros((T, N))
    for n in range(N):
        delta = np.zeros(T)
        for t in range(T):
            done = term[t, n] or trunc[t, n]
            nxt = last[n] if t == T - 1 else v[t + 1, n]
            boot = 0.0 if done else gamma * nxt
            if bootstrap and trunc[t, n] and not term[t, n]:
                boot = gamma * final[t, n]
            delta[t] = r[t, n] + boot - v[t, n]
        for t in range(T):
            total, k = 0.0, 0
            while t + k < T:
                total += (gamma * lam) ** k * delta[t + k]
                if term[t + k, n] or trunc[t + k, n]:
                    break
                k += 1
            adv[t, n] = total
    return adv


@pytest.mark.parametrize("bootstrap", [False, True])
def test_gae_matches_forward_sum(bootstrap):
    rng = np.random.default_rng(0)
    T, N = 17, 5
    r = rng.normal(size=(T, N))
    v = rng.normal(size=(T, N))
    term = rng.random((T, N)) < 0.1
    trunc = (rng.random((T, N)) < 0.1) & ~term
    trunc[3, 2] = term[3, 2] = True  # both at once: a termination wins (no bootstrap)
    final = rng.normal(size=(T, N))
    last = rng.normal(size=N)
    ref = _gae_reference(r, v, term, trunc, last, final, 0.99, 0.95, bootstrap)
    adv, ret = jax.jit(G.gae, static_argnums=(5, 6, 8))(r, v, term, trunc, last, 0.99, 0.95, final, bootstrap)
    np.testing.assert_allclose(np.asarray(adv), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(ret), ref + v, rtol=1e-5, atol=1e-5)


def test_gae_lambda_limits():
    rng = np.random.default_rng(1)
    T = 6
    r, v = rng.normal(size=(T,)), rng.normal(size=(T,))
    z = np.zeros(T, bool)
    last = np.float32(0.3)
    # lambda = 0: the one-step TD residual (Eq. 3.12).
    a0, _ = G.gae(r, v, z, z, last, 0.9, 0.0)
    nxt = np.append(v[1:], last)
    np.testing.assert_allclose(np.asarray(a0), r + 0.9 * nxt - v, rtol=1e-5, atol=1e-6)
    # lambda = 1: Monte Carlo return with bootstrap, minus V.
    a1, _ = G.gae(r, v, z, z, last, 0.9, 1.0)
    mc = np.array([sum(0.9 ** k * r[t + k] for k in range(T - t)) + 0.9 ** (T - t) * last for t in range(T)])
    np.testing.assert_allclose(np.asarray(a1), mc - v, rtol=1e-5, atol=1e-5)


def test_pae_mask():
    term = np.zeros((5, 3), bool)
    trunc = np.zeros((5, 3), bool)
    term[1, 1] = True  # env 1's segment has a terminal step: kept in full
    trunc[4, 2] = True  # env 2's ends by timeout at the last step: kept in full
    m = np.asarray(G.pae_mask(term, trunc, cutoff=3))
    np.testing.assert_array_equal(m[:, 0], [True, True, True, False, False])
    assert m[:, 1].all() and m[:, 2].all()


# --------------------------------------------------------------------------------------------
# Losses


def test_normalize_advantages():
    a = np.array([1.0, 2.0, 3.0, 6.0])
    # mean 3, sample variance (4 + 1 + 0 + 9) / 3 = 14/3
    expect = (a - 3.0) / (math.sqrt(14 / 3) + 1e-8)
    np.testing.assert_allclose(np.asarray(L.normalize_advantages(a)), expect, rtol=1e-6)
    m = np.array([True, True, True, False])
    # masked-in stats: mean 2, sample var 1
    np.testing.assert_allclose(np.asarray(L.normalize_advantages(a, m)), (a - 2.0) / (1.0 + 1e-8), rtol=1e-6)


def test_policy_loss_hand_worked():
    eps = 0.1
    ratio = np.array([1.5, 0.5, 1.05, 0.8])
    adv = np.array([2.0, 1.0, -1.0, -3.0])
    logp_old = np.zeros(4)
    logp_new = np.log(ratio)
    # per sample max(-A rho, -A clip(rho)): [max(-3, -2.2), max(-0.5, -0.9), max(1.05, 1.05), max(2.4, 2.7)]
    per = np.array([-2.2, -0.5, 1.05, 2.7])
    loss, stats = L.policy_loss(logp_new, logp_old, adv, eps)
    np.testing.assert_allclose(float(loss), per.mean(), rtol=1e-6)
    np.testing.assert_allclose(float(stats["clip_fraction"]), 0.75)  # 1.5, 0.5, 0.8 are outside
    kl = np.mean((ratio - 1) - np.log(ratio))
    np.testing.assert_allclose(float(stats["approx_kl"]), kl, rtol=1e-6)
    w = np.array([2.0, 0.0, 1.0, 1.0])
    wl, _ = L.policy_loss(logp_new, logp_old, adv, eps, weights=w)
    np.testing.assert_allclose(float(wl), (per * w).mean(), rtol=1e-6)


def test_policy_loss_gradient_vanishes_when_clipped():
    # rho > 1+eps with A > 0: no incentive to push further (zero gradient); rho < 1-eps with A > 0:
    # the unclipped term is active and the gradient is -A*rho.
    def f(logp):
        return L.policy_loss(logp, jnp.zeros(1), jnp.array([1.0]), 0.1)[0]
    assert float(jax.grad(f)(jnp.log(jnp.array([1.5])))[0]) == 0.0
    np.testing.assert_allclose(float(jax.grad(f)(jnp.log(jnp.array([0.5])))[0]), -0.5, rtol=1e-6)


def test_value_loss_hand_worked():
    eps = 0.1
    v_new = np.array([1.0, 0.0, 2.05])
    v_old = np.array([0.5, 0.2, 2.0])
    ret = np.array([0.0, 1.0, 3.0])
    # clipped predictions: 0.6, 0.1, 2.05; squared errors unclipped [1, 1, 0.9025], clipped
    # [0.36, 0.81, 0.9025]; max -> [1, 1, 0.9025]
    np.testing.assert_allclose(float(L.value_loss(v_new, v_old, ret, eps)), 0.5 * np.mean([1, 1, 0.9025]),
                               rtol=1e-6)
    v_new2 = np.array([0.7])  # moved toward the target past the clip: the clipped error is larger
    # unclipped (0.7-0)^2 = 0.49, clipped (0.6-0)^2 = 0.36 -> 0.49 ; other direction:
    v_new3, v_old3, ret3 = np.array([0.0]), np.array([0.5]), np.array([0.0])
    # unclipped 0, clipped (0.4)^2 = 0.16 -> 0.16 (pessimistic)
    np.testing.assert_allclose(float(L.value_loss(v_new2, v_old[:1], ret[:1], eps)), 0.5 * 0.49, rtol=1e-6)
    np.testing.assert_allclose(float(L.value_loss(v_new3, v_old3, ret3, eps)), 0.5 * 0.16, rtol=1e-6)
    np.testing.assert_allclose(float(L.value_loss(v_new3, v_old3, ret3, eps, clip=False)), 0.0)


def test_ppo_loss_combines_terms():
    lp_new, lp_old = jnp.array([0.1, -0.2]), jnp.array([0.0, 0.0])
    adv, ent = jnp.array([1.0, -1.0]), jnp.array([2.0, 4.0])
    v_new, v_old, ret = jnp.array([1.0, 2.0]), jnp.array([1.0, 2.0]), jnp.array([0.0, 0.0])
    total, terms = L.ppo_loss(lp_new, lp_old, adv, ent, v_new, v_old, ret, clip_coef=0.2, ent_coef=0.01,
                              vf_coef=0.5)
    pg = L.policy_loss(lp_new, lp_old, adv, 0.2)[0]
    np.testing.assert_allclose(float(total), float(pg) - 0.01 * 3.0 + 0.5 * 0.5 * 2.5, rtol=1e-6)
    assert float(terms["entropy"]) == 3.0


def test_explained_variance_and_mcw():
    ret = jnp.array([1.0, 2.0, 3.0, 4.0])
    assert float(L.explained_variance(ret, ret)) == 1.0
    assert abs(float(L.explained_variance(jnp.full(4, 2.5), ret))) < 1e-6
    assert float(L.explained_variance(jnp.zeros(4), jnp.ones(4))) == 0.0
    # WR 0.5 -> 1.0, WR 1.0 -> 0.5, WR 0.2 -> 0.7; transitions of groups [0, 1, 2, 0]
    w = L.mcw_weights(jnp.array([0.5, 1.0, 0.2]), jnp.array([0, 1, 2, 0]))
    raw = np.array([1.0, 0.5, 0.7, 1.0])
    np.testing.assert_allclose(np.asarray(w), raw / raw.mean(), rtol=1e-6)


# --------------------------------------------------------------------------------------------
# Schedules and the optimiser


def test_linear_schedule_by_update():
    s = schedule.linear(2.5e-4, 0.0, 4)
    np.testing.assert_allclose([float(s(u)) for u in range(5)], [2.5e-4, 1.875e-4, 1.25e-4, 0.625e-4, 0.0],
                               rtol=1e-6)
    e = schedule.linear(0.01, 0.001, 3)
    np.testing.assert_allclose([float(e(u)) for u in (0, 1, 2, 10)], [0.01, 0.007, 0.004, 0.001], rtol=1e-5)
    with pytest.raises(ValueError):
        schedule.linear(1.0, 0.0, 0)


def test_piecewise_schedule():
    s = schedule.piecewise([1.0, 3.0, 0.0], [10, 20, 30, 40])
    xs = [0, 10, 15, 20, 25, 30, 35, 40, 100]
    np.testing.assert_allclose([float(s(x)) for x in xs], [1, 1, 2, 3, 3, 3, 1.5, 0, 0], rtol=1e-6)
    with pytest.raises(ValueError):
        schedule.piecewise([1.0, 2.0], [10])
    with pytest.raises(ValueError):
        schedule.piecewise([1.0, 2.0], [10, 5])


def _small(**kw):
    base = dict(opponents="workerRushAI:2", num_steps=4, num_minibatches=2, update_epochs=3,
                total_timesteps=8 * 4)  # batch 8, 4 updates, 6 optimiser steps per update
    base.update(kw)
    return TrainConfig(**base)


def test_config_schedules():
    c = _small()
    lr = schedule.learning_rate(c)
    np.testing.assert_allclose([float(lr(u)) for u in range(4)], [2.5e-4, 1.875e-4, 1.25e-4, 0.625e-4], rtol=1e-6)
    opt_lr = schedule.optimizer_learning_rate(c)
    np.testing.assert_allclose([float(opt_lr(k)) for k in (0, 5, 6, 11, 12, 23)],
                               [2.5e-4, 2.5e-4, 1.875e-4, 1.875e-4, 1.25e-4, 0.625e-4], rtol=1e-6)
    assert float(schedule.learning_rate(_small(anneal_lr=False))(3)) == pytest.approx(2.5e-4)
    ent = schedule.entropy_coef(c)
    np.testing.assert_allclose([float(ent(u)) for u in range(4)], [0.01, 0.00775, 0.0055, 0.00325], rtol=1e-5)
    # Phases are in environment steps: update u has done u * batch_size (8) steps.
    ph = _small(phase_steps=(8, 24), phase_lr=(1e-3, 1e-4), phase_ent_coef=(0.02, 0.0))
    np.testing.assert_allclose([float(schedule.learning_rate(ph)(u)) for u in range(4)],
                               [1e-3, 1e-3, 5.5e-4, 1e-4], rtol=1e-5)
    np.testing.assert_allclose([float(schedule.entropy_coef(ph)(u)) for u in range(4)],
                               [0.02, 0.02, 0.01, 0.0], rtol=1e-5, atol=1e-9)


def test_reward_weight_schedule():
    dense = [10.0, 1.0, 1.0, 4.0, 4.0, 4.0, 0.1, 0.1, 1.0]
    flat = schedule.reward_weights(_small(), dense)
    np.testing.assert_allclose(np.asarray(flat(3)), dense)
    c = _small(total_timesteps=8 * 10, reward_schedule="linear")  # 10 updates, ramp over updates 3..7
    s = schedule.reward_weights(c, dense)
    np.testing.assert_allclose(np.asarray(s(3)), dense, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s(5)), 0.5 * np.array(dense) + 0.5 * np.array(schedule.SPARSE_REWARD_WEIGHT),
                               rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s(9)), schedule.SPARSE_REWARD_WEIGHT, rtol=1e-6)


def test_optimizer_clips_then_adam_with_schedule():
    c = _small(max_grad_norm=0.5)
    tx = optim.make_optimizer(c)
    params = {"a": jnp.array([1.0, -2.0]), "b": jnp.array(0.5)}
    grads = [{"a": jnp.array([3.0, 4.0]), "b": jnp.array(0.0)},  # norm 5 -> scaled by 0.1
             {"a": jnp.array([0.1, 0.0]), "b": jnp.array(0.2)}]  # norm < 0.5 -> unchanged
    grads += [grads[1]] * 5  # 7 steps: the 7th is update 1's first, at the annealed rate
    state = tx.init(params)
    p = params
    # numpy Adam reference (b1 0.9, b2 0.999, eps 1e-5, bias-corrected), on clipped gradients.
    flat = lambda t: np.concatenate([np.ravel(t["a"]), np.ravel(t["b"])])
    x = flat(params).astype(np.float64)
    m = np.zeros_like(x)
    v = np.zeros_like(x)
    for k, g in enumerate(grads):
        upd, state = tx.update(g, state, p)
        p = optax.apply_updates(p, upd)
        gn = flat(g).astype(np.float64)
        gn = gn * min(1.0, 0.5 / np.linalg.norm(gn))
        m = 0.9 * m + 0.1 * gn
        v = 0.999 * v + 0.001 * gn ** 2
        mh, vh = m / (1 - 0.9 ** (k + 1)), v / (1 - 0.999 ** (k + 1))
        lr = 2.5e-4 * (1 - (k // 6) / 4)
        x = x - lr * mh / (np.sqrt(vh) + 1e-5)
        np.testing.assert_allclose(flat(p), x, rtol=1e-5, atol=1e-7)
