"""Decomposed value heads, PopArt, HL-Gauss and the multi-phase schedule in the compiled trainer
(thesis 9.3, Tables 9.2-9.3, 10.6), on the small test configuration of test_ppo.

- Blend weights (1, 0, 0) (and c_v 0 on the other heads, so they send no gradient into the
  shared encoder) give the single-head run: the same policy-gradient loss and the same shared
  parameters after two updates.
- Triple heads + PopArt + every phase schedule in one program: the scheduled values
  interpolate between the phase endpoints update by update, PopArt's statistics move and its
  rescale leaves the denormalised values unchanged.
- HL-Gauss: with the value layer zeroed the loss is the cross-entropy to a uniform prediction,
  log(255), on every minibatch; with a peaked value layer the rollout's values (which GAE uses)
  are the decoded symexp(sum p_i c_i).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.compile_options import jit
from jaxrts.nets import value_heads as vh
from jaxrts.train import ppo, schedule
from jaxrts.train.config import ConfigError, TrainConfig, validate
from tests.train.test_ppo import BOTS, SMALL

TRIPLE_100 = SMALL.replace(triple_value_heads=True, advantage_weights=(1.0, 0.0, 0.0), vf_coef_sparse=0.0,
                           vf_coef_cost=0.0)
# Two updates of 32 steps: update 0 at step 0 and update 1 at step 32, half-way through (0, 64).
PHASED = SMALL.replace(triple_value_heads=True, popart=True, phase_steps=(0, 64),
                       phase_advantage_weights=(0.6, 0.2, 0.2, 0.2, 0.4, 0.4),
                       phase_vf_coef=(0.5, 0.1, 0.2, 0.3, 0.3, 0.0), phase_shaped_weight=(1.0, 0.5),
                       phase_lr=(1e-3, 5e-4), phase_ent_coef=(0.02, 0.01))
HL = SMALL.replace(hl_gauss=True, learning_rate=0.0)


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.fixture(scope="module")
def phased():
    tr = ppo.make_trainer(PHASED, bots=BOTS)
    runner, metrics = jax.device_get(jit(tr.train, fast=True)(jax.random.PRNGKey(5)))
    return tr, runner, metrics


def test_blend_one_zero_zero_equals_single_head():
    key = jax.random.PRNGKey(3)
    single = ppo.make_trainer(SMALL, bots=BOTS)
    triple = ppo.make_trainer(TRIPLE_100, bots=BOTS)
    r1, m1 = jax.device_get(jit(single.train, fast=True)(key))
    r3, m3 = jax.device_get(jit(triple.train, fast=True)(key))
    p1, p3 = r1.params["params"], r3.params["params"]
    assert set(p3) == set(p1) | {"critic_sparse", "critic_cost"}
    for name in p1:
        for a, b in zip(_leaves(p1[name]), _leaves(p3[name])):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=name)
    for k in ("pg_loss", "v_loss", "entropy", "approx_kl"):
        np.testing.assert_allclose(m1[k], m3[k], rtol=1e-5, atol=1e-6, err_msg=k)
    np.testing.assert_array_equal(m3["advantage_weights"], [[1.0, 0.0, 0.0]] * 2)
    assert np.all(np.isfinite(m3["v_loss_sparse"])) and np.all(np.isfinite(m3["v_loss_cost"]))
    # The other heads are trained by their own losses once they have a coefficient (as the
    # phased run below shows); here they had none, so they kept their initial parameters.
    init3 = _init_params(triple, r3, key)
    for a, b in zip(_leaves(init3["critic_sparse"]), _leaves(p3["critic_sparse"])):
        np.testing.assert_array_equal(a, b)


def test_phase_values_interpolate_per_update(phased):
    _, _, m = phased
    np.testing.assert_allclose(m["advantage_weights"], [[0.6, 0.2, 0.2], [0.4, 0.3, 0.3]], rtol=1e-6)
    np.testing.assert_allclose(m["vf_coefs"], [[0.5, 0.1, 0.2], [0.4, 0.2, 0.1]], rtol=1e-6)
    np.testing.assert_allclose(m["learning_rate"], [1e-3, 7.5e-4], rtol=1e-6)
    np.testing.assert_allclose(m["ent_coef"], [0.02, 0.015], rtol=1e-6)
    dense = np.asarray(ppo.rollout_lib.reward_weights(PHASED))
    sparse = np.asarray(schedule.SPARSE_REWARD_WEIGHT)
    np.testing.assert_allclose(m["reward_weights"], [dense, 0.75 * dense + 0.25 * sparse], rtol=1e-6)


def test_popart_moves_statistics_and_preserves_values(phased):
    tr, runner, m = phased
    assert np.all(m["popart_rescale_error"] < 1e-5), m["popart_rescale_error"]
    # Eq. 9.4 from mu 0, sigma 1 with alpha 3e-4: the statistics move, a little.
    mu, sigma = np.asarray(runner.value_stats.mu), np.asarray(runner.value_stats.sigma)
    assert mu.shape == sigma.shape == (3,)
    assert np.all(sigma != 1.0) and np.all(np.abs(sigma - 1.0) < 0.05)
    np.testing.assert_array_equal(m["popart_sigma"][-1], sigma)
    # The critics of all three heads were trained (c_v > 0 at update 0).
    init = _init_params(tr, runner, jax.random.PRNGKey(5))
    for head in ("critic_shaped", "critic_sparse", "critic_cost"):
        assert any(not np.array_equal(a, b) for a, b in zip(_leaves(init[head]["hidden"]),
                                                            _leaves(runner.params["params"][head]["hidden"])))


def _init_params(tr, runner, key):
    """The network parameters `tr.init(key)` starts from, without compiling the env's reset
    (`init` draws them from the second of three keys; the network sees only the planes' shape)."""
    obs = runner.obs.replace(planes=jnp.zeros((1,) + runner.obs.planes.shape[1:], runner.obs.planes.dtype))
    k_net = jax.random.split(key, 3)[1]
    return jax.device_get(jit(tr.policy.init, fast=True)(k_net, obs))["params"]


def _set_value_layer(runner, bias):
    p = runner.params["params"]
    out = p["critic_shaped"]["out"]
    out = {"kernel": jnp.zeros_like(out["kernel"]), "bias": jnp.asarray(bias, jnp.float32)}
    params = {**runner.params, "params": {**p, "critic_shaped": {**p["critic_shaped"], "out": out}}}
    return runner.replace(params=params)


def test_hl_gauss_loss_and_decoded_value():
    tr = ppo.make_trainer(HL, bots=BOTS)
    runner = jit(tr.init, fast=True)(jax.random.PRNGKey(2))
    assert runner.params["params"]["critic_shaped"]["out"]["bias"].shape == (255,)
    update = jit(tr.update, fast=True)
    hl = vh.HLGauss()
    # A zero value layer predicts the uniform distribution: the cross-entropy to any target is
    # log(255), on every minibatch (the learning rate is 0, so the network never moves).
    _, m = update(_set_value_layer(runner, jnp.zeros(255)))
    np.testing.assert_allclose(float(m["v_loss"]), np.log(255.0), rtol=1e-5)
    # A peaked value layer: every state's value is the decoded symexp(sum_i p_i c_i), and GAE's
    # returns are built on it (the value error is taken against it).
    logits = -((hl.centers - 2.0) ** 2) / (2 * 0.5 ** 2)
    expect = float(vh.hl_gauss_value(logits, hl))
    assert 5.0 < expect < 8.0
    _, m = update(_set_value_layer(runner, logits))
    np.testing.assert_allclose(float(m["value_mean"][0]), expect, rtol=1e-5)
    assert float(m["v_loss"]) > 1.0  # the targets (returns near 0) are far from the peak at symlog 2


@pytest.mark.parametrize("changes, words", [
    (dict(phase_steps=(0, 10), phase_lr=(1e-4, 0.0), learning_rate=1e-3), ["phase_lr", "learning_rate"]),
    (dict(phase_steps=(0, 10), phase_ent_coef=(0.01, 0.0), ent_coef_end=0.0), ["phase_ent_coef", "ent_coef_end"]),
    (dict(phase_steps=(0, 10), phase_shaped_weight=(1.0, 0.1), reward_schedule="linear"),
     ["phase_shaped_weight", "reward_schedule"]),
    (dict(phase_steps=(0, 10), triple_value_heads=True, phase_advantage_weights=(0.5, 0.3, 0.2) * 2,
          advantage_weights=(0.5, 0.3, 0.2)), ["phase_advantage_weights", "advantage_weights"]),
    (dict(phase_steps=(0, 10), triple_value_heads=True, phase_vf_coef=(0.5, 0.1, 0.2) * 2, vf_coef_cost=0.3),
     ["phase_vf_coef", "vf_coef_cost"]),
    (dict(phase_steps=(0, 10), phase_vf_coef=(0.5, 0.1, 0.2) * 2), ["phase_vf_coef", "triple_value_heads"]),
    (dict(phase_steps=(0, 10), triple_value_heads=True, phase_vf_coef=(0.5, 0.1)), ["phase_vf_coef", "6 values"]),
    (dict(phase_steps=(0, 10), triple_value_heads=True, phase_advantage_weights=(0.5, 0.3, 0.3) * 2),
     ["phase_advantage_weights", "sum to 1"]),
    (dict(phase_steps=(0, 10), phase_shaped_weight=(1.0, 1.5)), ["phase_shaped_weight", "[0, 1]"]),
    (dict(phase_shaped_weight=(1.0, 0.5)), ["phase_shaped_weight", "phase_steps"]),
    (dict(triple_value_heads=True, norm_adv=False), ["triple_value_heads", "norm_adv"]),
    (dict(popart=True, hl_gauss=True), ["popart", "hl_gauss"]),
    (dict(popart_alpha=2.0), ["popart_alpha"]),
    (dict(hl_gauss_bins=0), ["hl_gauss_bins"]),
    (dict(gamma_sparse=1.5), ["gamma_sparse"]),
])
def test_contradictory_settings_refused_before_compiling(changes, words):
    with pytest.raises(ConfigError) as err:
        ppo.make_trainer(SMALL.replace(**changes), bots=BOTS)
    for word in words:
        assert word in str(err.value), (word, str(err.value))


def test_phase_values_with_defaults_validate():
    validate(PHASED, ported=frozenset(BOTS))


def test_init_from_a_popart_run_keeps_or_folds_its_statistics(phased, tmp_path):
    """`--init-from` a PopArt run: with PopArt on here too the statistics come along; without
    it they are folded into the value layers, so the shaped and cost values are the source's
    denormalised ones (the sparse head has its tanh bound only without PopArt, so it differs)."""
    from jaxrts.train import checkpoint as ck
    from jaxrts.train.config import save_config

    tr, runner, _ = phased
    run_dir = tmp_path / "src"
    save_config(PHASED, run_dir)
    ck.save(run_dir, 2, runner, PHASED)
    keep = PHASED.replace(init_from=str(run_dir))
    t_keep = ppo.make_trainer(keep, bots=BOTS)
    params, stats = ppo._init_from(keep, t_keep.policy, ppo.values_lib.head_spec(keep), t_keep.batch)
    for a, b in zip(_leaves(params), _leaves(runner.params)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(stats.sigma, runner.value_stats.sigma)
    np.testing.assert_array_equal(stats.mu, runner.value_stats.mu)
    fold = keep.replace(popart=False)
    t_fold = ppo.make_trainer(fold, bots=BOTS)
    params_f, stats_f = ppo._init_from(fold, t_fold.policy, ppo.values_lib.head_spec(fold), t_fold.batch)
    np.testing.assert_array_equal(stats_f.sigma, np.ones(3))
    np.testing.assert_array_equal(stats_f.mu, np.zeros(3))
    src = runner.value_stats.sigma * np.asarray(jax.jit(tr.policy.value)(runner.params, runner.obs)) + runner.value_stats.mu
    got = np.asarray(jax.jit(t_fold.policy.value)(params_f, runner.obs))
    np.testing.assert_allclose(got[:, [0, 2]], src[:, [0, 2]], rtol=1e-5, atol=1e-6)
