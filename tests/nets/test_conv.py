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
    x = jax.random.normal(jax.random.PRNGKey(0), (3, 9, 8, 5))
    w = jax.random.normal(jax.random.PRNGKey(1), (k, k, 5, 4))
    dn = lax.conv_dimension_numbers(x.shape, w.shape, DN)

    def run(f):
        def loss(x, w):
            y = f(x, w, strides, padding, lhs_dilation=dilation, dimension_numbers=dn)
            return jnp.sum(jnp.sin(y)), y
        (_, y), grads = fast_jit(jax.value_and_grad(loss, argnums=(0, 1), has_aux=True))(x, w)
        return y, grads

    y_ref, g_ref = run(lax.conv_general_dilated)
    y, g = run(conv.conv_general_dilated)
    assert y.shape == y_ref.shape
    np.testing.assert_allclose(y, y_ref, atol=1e-4, rtol=1e-5)
    for a, b in zip(g, g_ref):
        np.testing.assert_allclose(a, b, atol=1e-4, rtol=1e-5)


def test_transposed_conv_is_flax_conv_transpose():
    x = jax.random.normal(jax.random.PRNGKey(2), (2, 5, 4, 6))
    for ours, ref, pad in [(blocks.transposed_conv(3, 3, ((1, 2), (1, 2)), name="up"),
                            nn.ConvTranspose(3, (3, 3), strides=(2, 2), padding=((1, 2), (1, 2)),
                                             kernel_init=blocks.ortho(), name="up"), None),
                           (blocks.transposed_conv(3, 2, ((1, 1), (1, 1)), name="up"),
                            nn.ConvTranspose(3, (2, 2), strides=(2, 2), padding="VALID",
                                             kernel_init=blocks.ortho(), name="up"), None)]:
        params = ref.init(jax.random.PRNGKey(3), x)
        assert jax.tree.map(jnp.shape, ours.init(jax.random.PRNGKey(3), x)) == jax.tree.map(jnp.shape, params)
        params = jax.tree.map(lambda p: p + 0.1, params)  # a non-zero bias too
        y_ref = ref.apply(params, x)
        assert y_ref.shape == (2, 10, 8, 3)
        xla = ours.clone(conv_general_dilated=None)
        np.testing.assert_array_equal(xla.apply(params, x), y_ref)  # the same XLA op
        im2col = ours.clone(conv_general_dilated=conv.conv_general_dilated)
        np.testing.assert_allclose(im2col.apply(params, x), y_ref, atol=1e-5, rtol=1e-5)


def test_backend_choice_and_refusals():
    assert conv.for_backend("cpu") is conv.conv_general_dilated
    assert conv.for_backend("gpu") is None and conv.for_backend("tpu") is None
    x, w = jnp.zeros((1, 4, 4, 2)), jnp.zeros((3, 3, 2, 2))
    with pytest.raises(ValueError, match="NHWC/HWIO"):
        conv.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=("NCHW", "OIHW", "NCHW"))
    with pytest.raises(ValueError, match="grouped"):
        conv.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=DN, feature_group_count=2)
    with pytest.raises(ValueError, match="dilation"):
        conv.conv_general_dilated(x, w, (1, 1), "SAME", rhs_dilation=(2, 2), dimension_numbers=DN)
    with pytest.raises(ValueError, match="channels"):
        conv.conv_general_dilated(jnp.zeros((1, 4, 4, 3)), w, (1, 1), "SAME", dimension_numbers=DN)
