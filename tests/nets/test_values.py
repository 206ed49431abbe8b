"""Value heads: PopArt's output-preserving rescale, HL-Gauss, SPP / adaptive pooling.

The costlier tests compute their arrays in one `fast_jit` program (eager ops compile one by
one at the default optimisation level; see `tests.nets.netutil`)."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.nets import value_heads as vh
from jaxrts.nets.blocks import adaptive_avg_pool
from tests.nets.netutil import fast_jit, fill


ALPHAS = (0.5, 0.3, 3e-4)


def test_popart_rescale_leaves_denormalised_values_unchanged():
    critic = vh.Critic("conv")
    cp = fill(jax.eval_shape(critic.init, jax.random.PRNGKey(0),
                             jax.ShapeDtypeStruct((4, 8, 8, 48), jnp.float32)))

    @fast_jit
    def run(key, cp):
        h = jax.random.normal(key, (4, 8, 8, 48))
        params = {"params": {"critic_shaped": cp["params"], "critic_cost": cp["params"]}}
        apply = lambda p: critic.apply({"params": p["params"]["critic_shaped"]}, h)[:, 0]
        stats = vh.PopArtStats.create()
        before = vh.popart_denormalize(stats, apply(params))
        steps = []
        # targets on a very different scale, with a large alpha so the statistics move a lot
        for i, alpha in enumerate(ALPHAS):
            targets = 100.0 * jax.random.normal(jax.random.PRNGKey(10 + i), (256,)) + 40.0
            params, new = vh.popart_update(params, stats, targets, "shaped", alpha)
            steps.append((stats.mu, new.mu, vh.popart_denormalize(new, apply(params))))
            stats = new
        return params, before, steps

    params, before, steps = run(jax.random.PRNGKey(1), cp)
    for old_mu, new_mu, after in steps:
        assert abs(float(new_mu) - float(old_mu)) > 1e-3
        np.testing.assert_allclose(after, before, rtol=1e-5, atol=1e-5)
    # the rescale did change the output layer, and only the named head's
    assert not np.allclose(params["params"]["critic_shaped"]["out"]["kernel"],
                           cp["params"]["out"]["kernel"])
    np.testing.assert_array_equal(params["params"]["critic_cost"]["out"]["kernel"],
                                  cp["params"]["out"]["kernel"])
    np.testing.assert_array_equal(params["params"]["critic_shaped"]["hidden"]["kernel"],
                                  cp["params"]["hidden"]["kernel"])


def test_popart_statistics_follow_eq_9_4():
    s = vh.PopArtStats.create()
    g = jnp.array([1.0, 3.0, 5.0, 7.0])
    new = vh.popart_new_stats(s, g, alpha=0.25)
    assert np.isclose(new.mu, 0.75 * 0 + 0.25 * 4.0)
    assert np.isclose(new.sigma ** 2, 0.75 * 1 + 0.25 * 5.0)
    np.testing.assert_allclose(vh.popart_normalize(new, vh.popart_denormalize(new, g)), g,
                               rtol=1e-6)


def test_hl_gauss_round_trip_and_loss():
    hl = vh.HLGauss()
    assert hl.bins == 255 and hl.sigma == 0.75
    returns = jnp.array([-500.0, -20.0, -1.5, -0.1, 0.0, 0.3, 1.0, 7.0, 99.0, 800.0])

    @fast_jit
    def run(returns):
        probs = vh.hl_gauss_target(returns)
        # logits equal to the log-target decode to the same value, and minimise the loss
        logits = jnp.log(probs + 1e-30)
        return (probs, vh.hl_gauss_decode_probs(probs), vh.hl_gauss_value(logits),
                vh.hl_gauss_loss(logits, returns),
                vh.hl_gauss_loss(jnp.roll(logits, 5, axis=-1), returns), hl.centers)

    probs, decoded, value, best, worse, c = (np.asarray(x) for x in run(returns))
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(decoded, returns, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(value, returns, rtol=1e-4, atol=1e-4)
    assert np.all(worse > best)
    # Eq. 9.6: the target is a Gaussian of width 0.75 around symlog(G)
    y = np.sign(7.0) * np.log1p(7.0)
    p = np.exp(-((c - y) ** 2) / (2 * 0.75 ** 2))
    np.testing.assert_allclose(probs[7], p / p.sum(), rtol=1e-4, atol=1e-7)


def test_adaptive_pool_matches_pytorch_bins():
    x = jnp.arange(5 * 3, dtype=jnp.float32).reshape(1, 5, 3, 1)
    got = np.asarray(adaptive_avg_pool(x, 2))[0, :, :, 0]
    xs = np.asarray(x)[0, :, :, 0]
    # PyTorch: rows [0,3) and [2,5); cols [0,2) and [1,3)
    want = np.array([[xs[0:3, 0:2].mean(), xs[0:3, 1:3].mean()],
                     [xs[2:5, 0:2].mean(), xs[2:5, 1:3].mean()]])
    np.testing.assert_allclose(got, want, rtol=1e-6)
    # smaller than the output: bins repeat cells
    small = adaptive_avg_pool(jnp.ones((1, 2, 2, 3)), 4)
    assert small.shape == (1, 4, 4, 3) and np.allclose(small, 1.0)


def test_spp_critic_has_21_bins_per_channel_on_any_map():
    critic = vh.Critic("conv", use_spp=True)
    p = fill(jax.eval_shape(critic.init, jax.random.PRNGKey(0),
                            jax.ShapeDtypeStruct((1, 16, 16, 48), jnp.float32)))

    @fast_jit
    def run(key, p):
        zs = [vh.spp(jax.random.normal(key, shape)) for shape in ((2, 9, 8, 48), (2, 32, 32, 48))]
        return zs, critic.apply(p, jnp.ones((3, 9, 8, 48)))

    zs, out = run(jax.random.PRNGKey(0), p)
    assert [z.shape for z in zs] == [(2, 48 * 21)] * 2
    assert p["params"]["hidden"]["kernel"].shape == (64 * 21, 64)
    assert out.shape == (3, 1) and np.isfinite(out).all()
