"""Convolution as patches times a matrix (im2col), for XLA:CPU inside loops.

On XLA:CPU (jax 0.10.2) the gradient of a convolution is several times to tens of times slower
inside a `while` loop (`lax.scan`, `fori_loop`) than outside one: a 2-layer 3x3 conv's gradient
takes 10 ms on its own and 977 ms for 8 of them in a `lax.scan` (2-core CPU), where PPO's
minibatch loop and the trainer's chunk of updates put every gradient. The forward pass is not
affected, and matrix products are not: the same gradient written as slices of the padded input
(the patches) times the reshaped kernel runs in 93 ms for 8 in a scan.

`conv_general_dilated` is that formulation, with `lax.conv_general_dilated`'s signature for the
2-D NHWC / HWIO case Flax's `nn.Conv` uses (strides, explicit or string padding, input
dilation for transposed convolutions); it computes the same sums as XLA's convolution, in
another order (results agree to float rounding, ~1e-6). `for_backend` picks it on CPU and
XLA's own convolution elsewhere (GPU convolutions are fast in loops and im2col costs memory);
`forced("xla")` / `forced("im2col")` overrides that choice for the modules traced inside it (a
benchmark that measures both on one machine, a test that needs XLA's op).
"""

from __future__ import annotations

import contextlib
from typing import Callable, Iterator, Sequence

import jax
import jax.numpy as jnp
from jax import lax

NHWC = (0, 3, 1, 2)  # lhs/out spec of ConvDimensionNumbers for ("NHWC", "HWIO", "NHWC")
HWIO = (3, 2, 0, 1)


def _check_dimension_numbers(dimension_numbers) -> None:
    if dimension_numbers is None:
        raise ValueError("im2col conv: dimension_numbers are required (NHWC, HWIO, NHWC)")
    if isinstance(dimension_numbers, tuple) and all(isinstance(d, str) for d in dimension_numbers):
        ok = tuple(dimension_numbers) == ("NHWC", "HWIO", "NHWC")
    else:
        ok = (tuple(dimension_numbers.lhs_spec) == NHWC and tuple(dimension_numbers.rhs_spec) == HWIO
              and tuple(dimension_numbers.out_spec) == NHWC)
    if not ok:
        raise ValueError(f"im2col conv: only NHWC/HWIO/NHWC is implemented, got {dimension_numbers}")


def conv_general_dilated(lhs, rhs, window_strides: Sequence[int], padding, lhs_dilation=None,
                         rhs_dilation=None, dimension_numbers=None, feature_group_count: int = 1,
                         batch_group_count: int = 1, precision=None, preferred_element_type=None):
    """`lax.conv_general_dilated` for 2-D NHWC inputs and HWIO kernels, as im2col + matmul."""
    _check_dimension_numbers(dimension_numbers)
    if lhs.ndim != 4 or rhs.ndim != 4:
        raise ValueError(f"im2col conv: 2-D convolutions only, got lhs {lhs.shape} and rhs {rhs.shape}")
    if feature_group_count != 1 or batch_group_count != 1:
        raise ValueError("im2col conv: grouped convolutions are not implemented")
    if rhs_dilation is not None and tuple(rhs_dilation) != (1, 1):
        raise ValueError(f"im2col conv: kernel dilation {tuple(rhs_dilation)} is not implemented")
    kh, kw, cin, cout = rhs.shape
    if lhs.shape[-1] != cin:
        raise ValueError(f"im2col conv: input has {lhs.shape[-1]} channels, kernel expects {cin}")
    zero = jnp.zeros((), lhs.dtype)
    x = lhs
    if lhs_dilation is not None and tuple(lhs_dilation) != (1, 1):
        dh, dw = lhs_dilation
        x = lax.pad(x, zero, [(0, 0, 0), (0, 0, dh - 1), (0, 0, dw - 1), (0, 0, 0)])
    sh, sw = window_strides
    if isinstance(padding, str):
        padding = lax.padtype_to_pads(x.shape[1:3], (kh, kw), (sh, sw), padding)
    (pt, pb), (pl, pr) = padding
    x = lax.pad(x, zero, [(0, 0, 0), (pt, pb, 0), (pl, pr, 0), (0, 0, 0)])
    b, h, w, _ = x.shape
    oh, ow = (h - kh) // sh + 1, (w - kw) // sw + 1
    # Patch channels in (kernel row, kernel column, input channel) order: the kernel's own
    # (kh, kw, cin) order, so the kernel reshapes to (kh*kw*cin, cout) without a transpose.
    cols = [lax.slice(x, (0, i, j, 0), (b, i + sh * (oh - 1) + 1, j + sw * (ow - 1) + 1, cin), (1, sh, sw, 1))
            for i in range(kh) for j in range(kw)]
    patches = jnp.concatenate(cols, axis=-1) if len(cols) > 1 else cols[0]
    out = lax.dot_general(patches, rhs.reshape(kh * kw * cin, cout), (((3,), (0,)), ((), ())),
                          precision=precision, preferred_element_type=preferred_element_type)
    return out


IMPLEMENTATIONS = ("im2col", "xla")
_forced: list[str] = []  # the innermost `forced(...)` block's choice last


def for_backend(backend: str | None = None) -> Callable | None:
    """The convolution `nn.Conv` should use on `backend` (default: JAX's default backend):
    `conv_general_dilated` (im2col) on CPU, None (XLA's convolution) elsewhere; inside a
    `forced(impl)` block, `impl`'s whatever the backend."""
    if _forced:
        return conv_general_dilated if _forced[-1] == "im2col" else None
    backend = jax.default_backend() if backend is None else backend
    return conv_general_dilated if backend == "cpu" else None


@contextlib.contextmanager
def forced(impl: str) -> Iterator[None]:
    """Within the block, `for_backend` answers `impl` ('im2col' or 'xla'). The choice is made
    when a module is traced (Flax builds its `nn.Conv`s in `init` / `apply`), so a function must
    be traced (jitted, lowered) inside the block; one traced before keeps its convolution."""
    if impl not in IMPLEMENTATIONS:
        raise ValueError(f"conv implementation {impl!r}: expected one of {IMPLEMENTATIONS}")
    _forced.append(impl)
    try:
        yield
    finally:
        _forced.pop()
