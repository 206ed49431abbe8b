"""Shared helpers of the network tests: cheap parameters and game-like observations.

Compiling is most of these tests' time on a 2-core CI runner, so they (1) compile with
`FAST`: XLA's backend optimisation level 0, without the CPU backend's MLIR fusion emitters, and
the LLVM module compiled as one piece (the same program, optimised less, emitted by the older
elemental emitters: fine for correctness tests, never for benchmarks). Measured on UECD's
vmapped `act` at 16x16, 2026-12-15 under load: the fusion emitters off cut its compile by
40-50% and its gradient program's from 15.5 to 10.5 CPU seconds (while
`xla_llvm_disable_expensive_passes` changed nothing); `xla_cpu_parallel_codegen_split_count`
1 instead of the default split into pieces for parallel codegen (module cloning and bitcode
round trips that buy nothing on 2 shared cores) cut UECD's forward compile from 3.3-4.3 to
2.2-2.9 CPU seconds with the im2col convolution and from 0.85-1.0 to 0.57-0.94 with XLA's
(load 6.5). They (2) run every computation inside `fast_jit` (eager JAX compiles each
primitive alone at the default, slow optimisation level: the eager head tests took 3x longer),
and (3) fill parameters from `jax.eval_shape` with fan-in-scaled normal draws made by NumPy on
the host (`fill`), instead of running the orthogonal initialiser (whose QR decompositions take
longer to compile than the network; inside the autoregressive head's test program they were
half its compile) or a jitted filler (one compile of some 150 random draws per architecture,
20-35 s); `test_shapes` checks the real initialiser once."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.compile_options import FAST_COMPILE, jit

FAST = FAST_COMPILE


def fast_jit(f, **kw):
    return jit(f, fast=True, **kw)


def random_params(net, obs_shape, seed=0):
    """Parameters of `net` for observations of `obs_shape`, drawn by `fill`."""
    obs = jax.ShapeDtypeStruct(obs_shape, jnp.float32)
    return fill(jax.eval_shape(net.init, jax.random.PRNGKey(0), obs), seed)


def fill(shapes, seed=0):
    """Arrays for a tree of parameter shapes (`jax.eval_shape` of an `init`): ones for
    LayerNorm scales, small normal biases and 1-D leaves, fan-in-scaled normal kernels (so
    activations keep their scale through the deep U-Nets); drawn by NumPy, deterministically
    from `seed`."""
    leaves, tree = jax.tree_util.tree_flatten_with_path(shapes)
    rng = np.random.default_rng(seed)
    out = []
    for path, leaf in leaves:
        name = str(path[-1])
        if "scale" in name:
            x = np.ones(leaf.shape)
        elif "bias" in name or leaf.ndim < 2:
            x = 0.01 * rng.standard_normal(leaf.shape)
        else:
            x = rng.standard_normal(leaf.shape) / math.sqrt(math.prod(leaf.shape[:-1]))
        out.append(jnp.asarray(x, leaf.dtype))
    return jax.tree_util.tree_unflatten(tree, out)


def game_obs(rng: np.random.Generator, batch, h, w, c=27, map_hw=None, unit_prob=0.15):
    """Standard-encoding-like planes: a random unit type per cell (mostly empty), one-hot hp,
    resources, owner and action planes; cells outside `map_hw` (a padded map) are zero."""
    obs = np.zeros((batch, h, w, c), np.uint8)
    mh, mw = map_hw or (h, w)
    for b in range(batch):
        for y in range(mh):
            for x in range(mw):
                t = rng.integers(1, 8) if rng.random() < unit_prob else 0
                obs[b, y, x, 13 + t] = 1
                if t:
                    obs[b, y, x, rng.integers(1, 5)] = 1
                    obs[b, y, x, 5 + rng.integers(0, 5)] = 1
                    obs[b, y, x, 10 + (0 if t == 1 else rng.integers(1, 3))] = 1
                    obs[b, y, x, 21 + rng.integers(0, 6)] = 1
                else:
                    obs[b, y, x, [0, 5, 10, 21]] = 1
    return obs


def masks_for(obs, rng: np.random.Generator):
    """A random action mask with every component non-empty, and the source mask = own units
    (owner plane 11) of the real map cells."""
    b, h, w, _ = obs.shape
    m = rng.random((b, h * w, 78)) < 0.5
    for off in (0, 6, 10, 14, 18, 22, 29):
        m[..., off] = True
    source = obs[..., 11].reshape(b, h * w).astype(bool)
    return m, source
