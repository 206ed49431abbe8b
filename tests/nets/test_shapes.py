"""Every architecture runs jitted and vmapped on the map sizes the thesis uses, and gradients
reach every parameter.

Every architecture but GridNet, with every head on (triple values, all four auxiliary heads),
runs on 8x8, 9x8, 15x14, 16x16, 24x24 and a padded 32x32 batch (a 16x16 map padded with zero
cells beside a full 32x32 map); GridNet on 16x16 (its critic is fixed to 16x16). Parameters are
shared by all map sizes (no weight depends on H or W). Every run is vmapped over a leading axis
of two batches of two and jitted.

One size per network (9x8, odd, so the internal pad-to-stride and crop-back are differentiated
too; 16x16 for GridNet) runs as the gradient program: `jax.grad(.., has_aux=True)` of a loss
over the vmapped `act` (sampling under a random mask) returns the rollout output too, whose
shapes, finiteness and sampled components (all valid) are checked; this program runs the
convolution training uses on CPU (`jaxrts.nets.conv.for_backend`: im2col), forward and
backward. IMPALA and UECD run it with the other head options on as well (the autoregressive
actor: IMPALA's features from a parallel stride-2 transposed conv as in the thesis's code,
UECD's the decoder output; HL-Gauss critics with SPP pooling), so their gradients are checked
too; the standard actor projections they replace are the same layers as in IMPALA-Entity
(transposed conv) and the other U-Nets (3x3 conv), whose gradients are checked.

The other sizes run the forward pass (`__call__`: logits, values, auxiliary outputs; shapes and
finiteness) with XLA's own convolution (`conv.forced("xla")`). Compiling is most of this file's
CI time and XLA's convolution compiles about 4x faster than im2col's slices (UECD's forward:
0.6 against 2.5 CPU s); test_conv checks that the im2col convolution computes XLA's (values and
gradients) for every kernel, stride, padding and dilation the blocks use, and the training tests
train through it. The sampling head works per cell (its shapes depend on H*W only) and is
checked at the gradient size and in test_heads. Merging several sizes into one program is no
cheaper: five IMPALA sizes in one module compiled in 6.3 CPU s, five modules in about 4 (0.8
each).

The gradient check mixes every output with random weights (a plain sum could cancel: a
softmax sums to a constant) and runs with GELU, so that a leaf can only get an all-zero
gradient by being disconnected, not by a dead ReLU of the random test weights (the SE gate of
a 48-channel block has 3 hidden units). The GELU network is the same module with the same
parameters."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.nets import AUX_HEADS, conv, heads, make_network, param_count
from tests.nets.netutil import FAST, fast_jit, game_obs, masks_for, random_params

ALL_SIZES = [((8, 8), None), ((9, 8), None), ((15, 14), None), ((16, 16), None),
             ((24, 24), None), ((32, 32), (16, 16))]
ARCHS = ["impala", "unet", "impala_entity", "unet_entity", "unet_entity_cbam", "uecd"]
FULL = dict(value_heads=("shaped", "sparse", "cost"), aux=AUX_HEADS)
VARIANT = dict(autoregressive=True, hl_gauss=True, spp=True)  # the other head options
GRADIENT_OPTIONS = {a: dict(FULL, **(VARIANT if a in ("impala", "uecd") else {})) for a in ARCHS}
GRADIENT_SIZE = (9, 8)


def batch(rng, hw, map_hw):
    h, w = hw
    obs = np.stack([np.concatenate([game_obs(rng, 1, h, w), game_obs(rng, 1, h, w, map_hw=map_hw)])
                    for _ in range(2)])
    mask, source = zip(*[masks_for(o, rng) for o in obs])
    keys = rng.integers(0, 2**32, (2, 2), dtype=np.uint32)  # two raw PRNG keys, no eager op
    return (jnp.asarray(obs), jnp.asarray(np.stack(mask)), jnp.asarray(np.stack(source)),
            jnp.asarray(keys))


def vmapped_act(net):
    return jax.vmap(lambda p, o, m, s, k: net.apply(p, o, m, s, k, method=net.act),
                    in_axes=(None, 0, 0, 0, 0))


def check_heads(net, out, hw):
    """Values and auxiliary outputs of a vmapped (2, 2)-batch of `hw` maps."""
    h, w = hw
    assert set(out.values) == set(net.value_heads)
    for v in out.values.values():
        assert v.shape == (2, 2) and np.isfinite(v).all()
    assert set(out.value_logits) == (set(net.value_heads) if net.hl_gauss else set())
    for v in out.value_logits.values():
        assert v.shape == (2, 2, 255) and np.isfinite(v).all()
    assert set(out.aux) == set(net.aux)
    for name, a in out.aux.items():
        assert a.shape[:2] == (2, 2) and np.isfinite(a).all()
        if name in ("ownership", "opponent"):
            assert a.shape[2:4] == (h, w)


def check_rollout(net, out, mask, hw):
    """Shapes, finiteness and validity of a vmapped `act` output on a (2, 2)-batch of `hw` maps."""
    h, w = hw
    assert out.actions.shape == (2, 2, h * w, 7)
    assert out.log_prob.shape == out.entropy.shape == (2, 2)
    assert np.isfinite(out.log_prob).all() and np.isfinite(out.entropy).all()
    check_heads(net, out, hw)
    a, m = np.asarray(out.actions), np.asarray(mask)
    for k, off in enumerate(heads.OFFSETS[:-1]):
        assert np.take_along_axis(m, off + a[..., k:k + 1], -1).all()


def forward_case(net, params, hw, map_hw, rng):
    """The vmapped, jitted forward pass on a (2, 2)-batch of `hw` maps, with XLA's convolution;
    checks the per-cell logits (finite, and the padded map's padded cells too), values and
    auxiliary outputs."""
    obs = batch(rng, hw, map_hw)[0]
    with conv.forced("xla"):
        out = fast_jit(jax.vmap(lambda p, o: net.apply(p, o), in_axes=(None, 0)))(params, obs)
    h, w = hw
    assert out.logits.shape == (2, 2, h * w, heads.NUM_LOGITS)
    assert np.isfinite(out.logits).all()
    check_heads(net, out, hw)
    return out


def gradient_case(net, params, hw, rng):
    """The gradient of a random mix of every output of the vmapped `act` on `hw` maps, and
    the rollout output of the same program (checked by `check_rollout`), with the backend's
    convolution (im2col on CPU). Returns the parameter leaves whose gradient is all zero, and
    the rollout output."""
    obs, mask, source, keys = batch(rng, hw, None)
    act = vmapped_act(net)

    def loss(p):
        out = act(p, obs, mask, source, keys)
        terms = [out.log_prob, out.entropy, *out.values.values(), *out.value_logits.values(),
                 *out.aux.values()]
        total = 0.0
        for i, t in enumerate(terms):
            total = total + jnp.sum(jax.random.normal(jax.random.PRNGKey(100 + i), t.shape) * t)
        return total / len(terms), out

    grads, out = fast_jit(jax.grad(loss, has_aux=True))(params)
    check_rollout(net, out, mask, hw)
    flat = jax.tree_util.tree_flatten_with_path(grads)[0]
    assert len(flat) > 10
    assert len(flat) == len(jax.tree_util.tree_leaves(params))
    return [jax.tree_util.keystr(path) for path, g in flat if not np.any(np.asarray(g))], out


@pytest.mark.parametrize("arch", ARCHS)
def test_every_map_size_and_gradients(arch):
    rng = np.random.default_rng(0)
    options = GRADIENT_OPTIONS[arch]
    gnet = make_network(arch, gelu=True, **options)
    gparams = random_params(gnet, (1, 8, 8, 27))
    if options.get("autoregressive"):
        assert "ar_head" in gparams["params"] and "actor_out" not in gparams["params"]
    dead, _ = gradient_case(gnet, gparams, GRADIENT_SIZE, rng)
    assert dead == []
    net = make_network(arch, **FULL)
    params = gparams if options == FULL else random_params(net, (1, 8, 8, 27))
    for hw, map_hw in ALL_SIZES:
        if hw != GRADIENT_SIZE:
            forward_case(net, params, hw, map_hw, rng)


def test_gridnet_on_16x16_and_a_clear_error_elsewhere():
    net = make_network("gridnet", **FULL)
    params = random_params(net, (1, 16, 16, 27))
    dead, _ = gradient_case(make_network("gridnet", gelu=True, **FULL), params, (16, 16),
                            np.random.default_rng(1))
    assert dead == []
    with pytest.raises(ValueError, match="16x16"):
        net.apply(params, jnp.zeros((1, 8, 8, 27)))


def test_uint8_and_float_inputs_agree():
    net = make_network("impala_entity")
    params = random_params(net, (1, 8, 8, 27))
    obs = game_obs(np.random.default_rng(2), 2, 8, 8)
    f = fast_jit(lambda p, o: net.apply(p, o))
    a, b = f(params, jnp.asarray(obs)), f(params, jnp.asarray(obs, jnp.float32))
    np.testing.assert_allclose(a.logits, b.logits, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(a.values["shaped"], b.values["shaped"], rtol=1e-6, atol=1e-6)
    with pytest.raises(ValueError, match=r"\(B, H, W, C\)"):
        net.apply(params, jnp.zeros((8, 8, 27)))


def test_real_initialiser_is_orthogonal():
    net = make_network("impala")
    params = jax.jit(net.init, compiler_options=FAST)(jax.random.PRNGKey(0),
                                                       jnp.zeros((1, 8, 8, 27)))
    p = params["params"]
    k = np.asarray(p["critic_shaped"]["hidden"]["kernel"])  # (128, 256), gain sqrt 2
    np.testing.assert_allclose(k @ k.T, 2.0 * np.eye(128), atol=1e-4)
    out = np.asarray(p["critic_shaped"]["out"]["kernel"])  # (256, 1), gain 1
    np.testing.assert_allclose(out.T @ out, [[1.0]], atol=1e-5)
    assert not np.any(np.asarray(p["critic_shaped"]["out"]["bias"]))
    assert param_count(params) == 1_023_279
