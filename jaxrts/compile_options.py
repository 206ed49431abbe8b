"""XLA compile settings, in one place for the trainer, the tournament and the tests.

`FAST_COMPILE` trades run time for compile time: XLA's backend optimisation level 0, the
classic (non-fusion-emitter) CPU code generator, and the LLVM module compiled in one piece
(splitting it for parallel code generation costs more than it saves on 2 cores). A PPO chunk
of the small test configuration (8x8, 8-channel U-Net, 4 envs x 8 steps) compiles in 17
CPU-seconds instead of 53 on this 2-core CPU (without the split setting), and its steps run
slower. It suits smoke runs and tests whose programs run for seconds; real training wants the
default. The results are as deterministic as the default's (same program, same bits), but not
necessarily the same bits as the default's: the two compilers may order floating-point
operations differently."""

from __future__ import annotations

import jax

FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False,
                "xla_cpu_parallel_codegen_split_count": 1}


def jit(fun, fast: bool = False, **kwargs):
    """`jax.jit(fun, **kwargs)`, with `FAST_COMPILE` when `fast`."""
    return jax.jit(fun, compiler_options=FAST_COMPILE if fast else None, **kwargs)
