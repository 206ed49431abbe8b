"""The im2col convolution used on CPU computes XLA's convolution (values and gradients), and the
transposed convolutions written through `nn.Conv` are exactly `nn.ConvTranspose`."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from jaxrts.nets import blocks, conv
from tests.nets.netutil import fast_jit

DN = ("NHWC", "HWIO", "NHWC")
CASES = [  # (kernel, strides, padding, lhs_dilation): every form the blocks use, plus string padding
    (3, (1, 1), ((1, 1), (1, 1)), None),
    (3, (2, 2), ((1, 1), (1, 1)), None),
    (7, (1, 1), ((3, 3), (3, 3)), None),
    (1, (1, 1), "SAME", None),
    (3, (1, 1), "VALID", None),
    (3, (1, 1), ((1, 2), (1, 2)), (2, 2)),
    (2, (1, 1), ((1, 1), (1, 1)), (2, 2)),
]


@pytest.mark.parametrize("k,strides,padding,dilation", CASES)
def test_im2col_equals_xla_convolution_and_its_gradients(k, strides, padding, dilation):
    # two inputs, odd x even and even x odd, in one program per implementation
    xs = (jax.random.normal(jax.random.PRNGKey(0), (3, 9, 8, 5)),
          jax.random.normal(jax.random.PRNGKey(2), (2, 6, 7, 5)))
    w = jax.random.normal(jax.random.PRNGKey(1), (k, k, 5, 4))
    dn = lax.conv_dimension_numbers(xs[0].shape, w.shape, DN)

    def run(f):
        def loss(xs, w):
            ys = [f(x, w, strides, padding, lhs_dilation=dilation, dimension_numbers=dn)
                  for x in xs]
            return sum(jnp.sum(jnp.sin(y)) for y in ys), ys
        (_, ys), grads = fast_jit(jax.value_and_grad(loss, argnums=(0, 1), has_aux=True))(xs, w)
        return ys, jax.tree_util.tree_leaves(grads)

    ys_ref, g_ref = run(lax.conv_general_dilated)
    ys, g = run(conv.conv_general_dilated)
    for y, y_ref in zip(ys, ys_ref):
        assert y.shape == y_ref.shape
        np.testing.assert_allclose(y, y_ref, atol=1e-4, rtol=1e-5)
    assert len(g) == len(g_ref) == 3
    for a, b in zip(g, g_ref):
        np.testing.assert_allclose(a, b, atol=1e-4, rtol=1e-5)


def test_transposed_conv_is_flax_conv_transpose():
    x = jax.random.normal(jax.random.PRNGKey(2), (2, 5, 4, 6))
    rng = np.random.default_rng(3)
    for ours, ref in [(blocks.transposed_conv(3, 3, ((1, 2), (1, 2)), name="up"),
                       nn.ConvTranspose(3, (3, 3), strides=(2, 2), padding=((1, 2), (1, 2)),
                                        kernel_init=blocks.ortho(), name="up")),
                      (blocks.transposed_conv(3, 2, ((1, 1), (1, 1)), name="up"),
                       nn.ConvTranspose(3, (2, 2), strides=(2, 2), padding="VALID",
                                        kernel_init=blocks.ortho(), name="up"))]:
        shapes = jax.eval_shape(ref.init, jax.random.PRNGKey(3), x)
        assert jax.eval_shape(ours.init, jax.random.PRNGKey(3), x) == shapes
        # random kernels and a non-zero bias (the layers' init is not under test here)
        params = jax.tree.map(lambda s: jnp.asarray(rng.standard_normal(s.shape), s.dtype), shapes)
        xla = ours.clone(conv_general_dilated=None)
        im2col = ours.clone(conv_general_dilated=conv.conv_general_dilated)
        y_ref, y_xla, y_im2col = fast_jit(
            lambda p, x: (ref.apply(p, x), xla.apply(p, x), im2col.apply(p, x)))(params, x)
        assert y_ref.shape == (2, 10, 8, 3)
        np.testing.assert_array_equal(y_xla, y_ref)  # the same XLA op
        np.testing.assert_allclose(y_im2col, y_ref, atol=1e-5, rtol=1e-5)


def test_backend_choice_and_refusals():
    assert conv.for_backend("cpu") is conv.conv_general_dilated
    assert conv.for_backend("gpu") is None and conv.for_backend("tpu") is None
    with conv.forced("xla"):
        assert conv.for_backend("cpu") is None
        with conv.forced("im2col"):
            assert conv.for_backend("gpu") is conv.conv_general_dilated
        assert conv.for_backend() is None
    assert conv.for_backend("cpu") is conv.conv_general_dilated
    with pytest.raises(ValueError, match="'cudnn'"):
        with conv.forced("cudnn"):
            pass
    x, w = jnp.zeros((1, 4, 4, 2)), jnp.zeros((3, 3, 2, 2))
    with pytest.raises(ValueError, match="NHWC/HWIO"):
        conv.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=("NCHW", "OIHW", "NCHW"))
    with pytest.raises(ValueError, match="grouped"):
        conv.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=DN, feature_group_count=2)
    with pytest.raises(ValueError, match="dilation"):
        conv.conv_general_dilated(x, w, (1, 1), "SAME", rhs_dilation=(2, 2), dimension_numbers=DN)
    with pytest.raises(ValueError, match="channels"):
        conv.conv_general_dilated(jnp.zeros((1, 4, 4, 3)), w, (1, 1), "SAME", dimension_numbers=DN)
    trace = lambda: jax.make_jaxpr(blocks.conv(4, 3).init)(jax.random.PRNGKey(0), x)
    with conv.forced("xla"):  # a module traced inside the block builds XLA's convolution
        jaxpr = trace()
    assert "conv_general_dilated" in str(jaxpr)
    jaxpr = trace()
    # outside it, the backend's: im2col (slices and a matrix product) on CPU
    assert ("conv_general_dilated" in str(jaxpr)) == (jax.default_backend() != "cpu")
