"""The policy head: masked factored categorical, hierarchical masking, autoregressive head.

Each test computes its arrays in one `fast_jit` program (see `tests.nets.netutil`: eager ops
compile one by one at the default optimisation level, which was most of this file's time)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.nets import heads
from tests.nets.netutil import fast_jit, fill

N_CELLS = 32


def random_mask(key, shape=(N_CELLS,)):
    """A random 78-entry mask per cell with at least one valid entry in every component."""
    m = jax.random.bernoulli(key, 0.4, shape + (heads.NUM_LOGITS,))
    first = jnp.zeros(heads.NUM_LOGITS, bool).at[jnp.asarray(heads.OFFSETS[:-1])].set(True)
    parts = heads.split(m)
    fixed = [jnp.where(p.any(-1, keepdims=True), p, heads.split(jnp.broadcast_to(first, m.shape))[k])
             for k, p in enumerate(parts)]
    return jnp.concatenate(fixed, -1)


def manual_log_softmax(logits, mask):
    out = np.zeros_like(logits)
    for a, b in zip(heads.OFFSETS[:-1], heads.OFFSETS[1:]):
        l = np.where(mask[..., a:b], logits[..., a:b], -np.inf)
        out[..., a:b] = l - np.log(np.sum(np.exp(l - l.max(-1, keepdims=True)), -1,
                                          keepdims=True)) - l.max(-1, keepdims=True)
    return out


def test_masked_entries_have_probability_exactly_zero_and_no_gradient():
    @fast_jit
    def run(key):
        k1, k2 = jax.random.split(key)
        logits = 3.0 * jax.random.normal(k1, (N_CELLS, heads.NUM_LOGITS))
        mask = random_mask(k2)
        probs = jnp.concatenate([d.probs for d in heads.distributions(logits, mask)], -1)
        acts = heads.mode(logits, mask)
        g = jax.grad(lambda l: sum(heads.log_prob_entropy(l, mask, acts,
                                                          jnp.ones(N_CELLS, bool))))(logits)
        return mask, probs, g

    mask, probs, g = (np.asarray(x) for x in run(jax.random.PRNGKey(0)))
    assert np.all(probs[~mask] == 0.0)
    assert np.allclose(probs[mask].sum(), N_CELLS * 7, rtol=0, atol=1e-3)
    # the gradient of log-prob and entropy never reaches an invalid logit
    assert np.all(g[~mask] == 0.0)


def test_masked_entries_are_never_sampled():
    @fast_jit
    def run(key):
        k1, k2, k3 = jax.random.split(key, 3)
        # invalid logits much larger than valid ones: masking must still win
        mask = random_mask(k2)
        logits = jnp.where(mask, 0.0, 50.0) + jax.random.normal(k1, (N_CELLS, heads.NUM_LOGITS))
        samples = jax.vmap(lambda k: heads.sample(k, logits, mask))(jax.random.split(k3, 2000))
        return mask, samples  # (2000, cells, 7)

    m, s = (np.asarray(x) for x in run(jax.random.PRNGKey(1)))
    for k, off in enumerate(heads.OFFSETS[:-1]):
        valid = np.take_along_axis(m[None, :, off:heads.OFFSETS[k + 1]].repeat(len(s), 0),
                                   s[..., k:k + 1], -1)
        assert valid.all(), f"component {heads.COMPONENTS[k]} sampled an invalid entry"
    # and every valid entry of a small component does get sampled (the sampler is not greedy)
    for cell in range(4):
        valid_types = set(np.flatnonzero(m[cell, :6]))
        assert set(np.unique(s[:, cell, 0])) == valid_types


def test_log_prob_and_entropy_sum_over_source_cells_only():
    @fast_jit
    def run(key):
        k1, k2, k3, k4 = jax.random.split(key, 4)
        logits = jax.random.normal(k1, (2, N_CELLS, heads.NUM_LOGITS))
        mask = random_mask(k2, (2, N_CELLS))
        acts = heads.sample(k3, logits, mask)
        source = jax.random.bernoulli(k4, 0.3, (2, N_CELLS))
        # changing logits of non-source cells must change nothing
        noisy = jnp.where(source[..., None], logits, logits + 5.0)
        return (logits, mask, acts, source, heads.log_prob_entropy(logits, mask, acts, source),
                heads.log_prob_entropy(noisy, mask, acts, source))

    logits, mask, acts, source, (lp, ent), (lp2, ent2) = run(jax.random.PRNGKey(2))
    ls = manual_log_softmax(np.asarray(logits, np.float64), np.asarray(mask))
    a, src = np.asarray(acts), np.asarray(source)
    want_lp = np.zeros(2)
    want_ent = np.zeros(2)
    for b in range(2):
        for c in range(N_CELLS):
            if not src[b, c]:
                continue
            for k, off in enumerate(heads.OFFSETS[:-1]):
                want_lp[b] += ls[b, c, off + a[b, c, k]]
                seg = ls[b, c, off:heads.OFFSETS[k + 1]]
                p = np.exp(seg)
                want_ent[b] -= np.sum(p[p > 0] * seg[p > 0])
    np.testing.assert_allclose(lp, want_lp, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(ent, want_ent, rtol=1e-5, atol=1e-4)
    np.testing.assert_array_equal(lp, lp2)
    np.testing.assert_array_equal(ent, ent2)


# Figure 9.2: rows = chosen action type, columns = the 7 sub-actions credited.
FIGURE_9_2 = {
    0: (1, 0, 0, 0, 0, 0, 0),  # NOOP
    1: (1, 1, 0, 0, 0, 0, 0),  # MOVE: move direction
    2: (1, 0, 1, 0, 0, 0, 0),  # HARVEST: harvest direction
    3: (1, 0, 0, 1, 0, 0, 0),  # RETURN: return direction
    4: (1, 0, 0, 0, 1, 1, 0),  # PRODUCE: produce direction and unit type
    5: (1, 0, 0, 0, 0, 0, 1),  # ATTACK: attack target
}


def test_hierarchical_mask_is_figure_9_2():
    got = fast_jit(heads.hierarchical_weights)(jnp.arange(6))
    np.testing.assert_array_equal(got, np.array([FIGURE_9_2[t] for t in range(6)]))


def test_hierarchical_log_prob_zeroes_the_inactive_terms():
    @fast_jit
    def run(key):
        k1, k2 = jax.random.split(key)
        logits = jax.random.normal(k1, (N_CELLS, heads.NUM_LOGITS))
        mask = jnp.ones((N_CELLS, heads.NUM_LOGITS), bool)
        acts = heads.sample(k2, logits, mask).at[:, 0].set(jnp.arange(N_CELLS) % 6)
        source = jnp.ones(N_CELLS, bool)
        return (acts, heads.component_log_prob_entropy(logits, mask, acts),
                heads.log_prob_entropy(logits, mask, acts, source, hierarchical=True),
                heads.log_prob_entropy(logits, mask, acts, source, hierarchical=False))

    acts, (comp_lp, comp_ent), (lp, ent), (lp_flat, _) = run(jax.random.PRNGKey(3))
    w = np.array([FIGURE_9_2[int(t)] for t in np.asarray(acts[:, 0])])
    assert w.sum(0).tolist() != [N_CELLS] * 7  # some terms are gated off
    np.testing.assert_allclose(lp, np.sum(np.asarray(comp_lp) * w), rtol=1e-6)
    np.testing.assert_allclose(ent, np.sum(np.asarray(comp_ent) * w), rtol=1e-6)
    assert float(lp_flat) < float(lp)  # the masked terms were negative log-probs


def test_mode_is_the_best_valid_entry():
    @fast_jit
    def run(key):
        k1, k2 = jax.random.split(key)
        mask = random_mask(k2)
        logits = jnp.where(mask, 0.0, 50.0) + jax.random.normal(k1, (N_CELLS, heads.NUM_LOGITS))
        return mask, logits, heads.mode(logits, mask)

    mask, logits, got = run(jax.random.PRNGKey(4))
    ls = manual_log_softmax(np.asarray(logits, np.float64), np.asarray(mask))
    want = np.stack([np.argmax(ls[:, a:b], -1) for a, b in
                     zip(heads.OFFSETS[:-1], heads.OFFSETS[1:])], -1)
    np.testing.assert_array_equal(got, want)


def test_autoregressive_head_conditions_on_earlier_components():
    head = heads.AutoregressiveHead()
    # NumPy-drawn parameters (the orthogonal initialiser's QR steps would dominate the compile)
    params = fill(jax.eval_shape(head.init, jax.random.PRNGKey(0),
                                 jax.ShapeDtypeStruct((N_CELLS, 16), jnp.float32),
                                 jnp.zeros((N_CELLS, 7), jnp.int32)))

    @fast_jit
    def run(key, params):
        k1, k2, k4 = jax.random.split(key, 3)
        f = jax.random.normal(k1, (N_CELLS, 16))
        mask = random_mask(k2)
        acts, logits = head.apply(params, k4, f, mask, method=head.sample)
        forced = head.apply(params, f, acts)
        other = acts.at[:, 0].set((acts[:, 0] + 1) % 6)
        changed = head.apply(params, f, other)
        many = jax.vmap(lambda k: head.apply(params, k, f, mask, method=head.sample)[0])(
            jax.random.split(k4, 500))
        greedy, _ = head.apply(params, k4, f, mask, True, method=head.sample)
        return mask, acts, logits, forced, changed, many, greedy

    mask, acts, logits, forced, changed, many, greedy = run(jax.random.PRNGKey(5), params)
    # Eq. 9.1 widths: head k reads the features plus k embeddings of size 8
    for k in range(7):
        assert params["params"][f"head_{k}"]["kernel"].shape == (16 + 8 * k, heads.NVEC[k])
    # the sampled logits are the teacher-forced logits of the sampled actions
    np.testing.assert_allclose(forced, logits, rtol=1e-5, atol=1e-5)
    # component k's logits depend on the earlier choices (here: the type)
    assert np.array_equal(changed[:, :6], logits[:, :6])
    assert not np.allclose(changed[:, 6:], logits[:, 6:])
    # never an invalid sample, over many keys
    m = np.asarray(mask)
    for k, off in enumerate(heads.OFFSETS[:-1]):
        idx = off + np.asarray(many[..., k])
        assert np.take_along_axis(np.broadcast_to(m, (500,) + m.shape), idx[..., None], -1).all()
    mode0 = np.argmax(np.where(m[:, :6], np.asarray(logits)[:, :6], -np.inf), -1)
    np.testing.assert_array_equal(greedy[:, 0], mode0)


def test_split_rejects_wrong_width():
    with pytest.raises(ValueError, match="78"):
        heads.split(jnp.zeros((3, 77)))


def test_act_takes_packed_masks():
    """`ActorCritic.act` with the env's packed masks (`EnvConfig(packed_masks=True)`) samples,
    scores and takes the greedy action exactly as with the bool masks."""
    from jaxrts.env.masks import pack_mask
    from jaxrts.nets import make_network
    from tests.nets.netutil import game_obs, masks_for, random_params

    rng = np.random.default_rng(4)
    obs = game_obs(rng, 2, 8, 8)
    mask, source = masks_for(obs, rng)
    net = make_network("unet", channels=8)
    params = random_params(net, (1, 8, 8, 27))

    @fast_jit
    def run(params, obs, mask, source, key):
        out = []
        for m in (mask, pack_mask(mask)):
            s = net.apply(params, obs, m, source, key, method=net.act)
            g = net.apply(params, obs, m, source, greedy=True, method=net.act)
            out.append((s.actions, s.log_prob, s.entropy, g.actions))
        return out

    bools, packed = run(params, jnp.asarray(obs), jnp.asarray(mask), jnp.asarray(source),
                        jax.random.PRNGKey(0))
    for a, b in zip(bools, packed):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert np.asarray(source).any()
