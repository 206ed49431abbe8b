"""Forward and forward+backward time per sample of the seven architectures, with XLA's FLOPs.

The analogue of Table 8.1's SPS column: each architecture on a 16x16 map (27 standard
channels, C1 = 48, one shaped value head), batch 256 by default. "forward" is the rollout call
(`act`: backbone, critic, masked sampling, log-prob and entropy); "fwd+bwd" is the gradient of a
PPO-shaped loss (log-prob and entropy of given actions, squared value error) with respect to
all parameters. FLOPs per forward come from the compiled program's `cost_analysis()` divided
by the batch. Observations are game-like random planes (about 15% of cells hold a unit, so
UECD's Transformer sees ~38 tokens of its 128 slots).

Convolutions (`--conv`): `backend` (default) uses what the networks use on this backend
(`jaxrts.nets.conv.for_backend`: im2col + matmul on CPU, XLA's convolution elsewhere); `im2col`
or `xla` force one; `both` measures each architecture with both, one after the other on the
same parameters and inputs (the same-run baseline), and adds a table of the ratios XLA / im2col
(above 1: im2col is faster) and the largest difference between the two paths' logits.
`--scan-steps K` adds a column: fwd+bwd inside a `lax.scan` of K SGD steps (each step's
gradient updates the parameters the next step reads, as PPO's minibatch loop does), per
sample and step -- XLA:CPU's convolution gradients are slow inside loops, which is why the
networks use im2col on CPU (jaxrts/nets/conv.py). "compile s" is the wall time of compiling
the forward and fwd+bwd programs (and the scan's), at XLA's default optimisation level.

    .venv/bin/python benchmarks/nets_throughput.py [--batch 256] [--repeats 5] [--archs uecd,...]
        [--conv backend|im2col|xla|both] [--scan-steps 0] [--json]

Prints one markdown table row per architecture and convolution (and a JSON line each with
--json).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from jaxrts.nets import ARCHITECTURES, conv, make_network, param_count  # noqa: E402


def game_obs(rng, b, h, w, unit_prob=0.15):
    obs = np.zeros((b, h, w, 27), np.uint8)
    t = np.where(rng.random((b, h, w)) < unit_prob, rng.integers(1, 8, (b, h, w)), 0)
    np.put_along_axis(obs, (13 + t)[..., None], 1, -1)
    own = rng.integers(1, 3, (b, h, w))
    np.put_along_axis(obs, np.where(t > 1, 10 + own, 10)[..., None], 1, -1)
    obs[..., 0] = t == 0
    obs[..., 4] = t > 0
    return obs


def timed(f, args, repeats):
    jax.block_until_ready(f(*args))  # warm-up (after compile)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        best = min(best, time.perf_counter() - t)
    return best


def flops(compiled) -> float:
    ca = compiled.cost_analysis()
    if isinstance(ca, (list, tuple)):
        ca = ca[0]
    return float(ca.get("flops", float("nan"))) if ca else float("nan")


def inputs(arch, batch, hw, seed=0):
    """The network, its parameters (the real initialiser) and a batch of game-like inputs."""
    rng = np.random.default_rng(seed)
    h, w = hw
    net = make_network(arch)
    obs = jnp.asarray(game_obs(rng, batch, h, w))
    mask = jnp.asarray(rng.random((batch, h * w, 78)) < 0.5).at[..., 0].set(True)
    source = obs[..., 11].reshape(batch, h * w).astype(bool)
    key = jax.random.PRNGKey(seed)
    params = jax.jit(net.init)(key, obs[:1])
    ret = jnp.asarray(rng.normal(size=batch), jnp.float32)
    return net, params, (obs, mask, source, key, ret)


def bench(arch, batch, hw, repeats, impl="backend", scan_steps=0, seed=0, data=None):
    """Times of `arch` with convolution `impl` ('backend': `conv.for_backend`'s choice, or
    'im2col' / 'xla'); `data` = `inputs(...)` to reuse parameters and inputs."""
    net, params, (obs, mask, source, key, ret) = data or inputs(arch, batch, hw, seed)
    h, w = hw

    def fwd(p, o, m, s, k):
        return net.apply(p, o, m, s, k, method=net.act)

    def loss(p, o, m, s, a, ret):
        out = net.apply(p, o, m, s, actions=a, method=net.act)
        return (-jnp.mean(out.log_prob) - 0.01 * jnp.mean(out.entropy)
                + 0.5 * jnp.mean((out.values["shaped"] - ret) ** 2))

    def sgd_steps(p, o, m, s, a, ret):  # `scan_steps` dependent gradient steps in one loop
        def step(p, _):
            g = jax.grad(loss)(p, o, m, s, a, ret)
            return jax.tree.map(lambda x, y: x - 1e-4 * y, p, g), None
        return lax.scan(step, p, None, length=scan_steps)[0]

    ctx = conv.forced(impl) if impl != "backend" else contextlib.nullcontext()
    with ctx:  # the convolution is chosen while the programs are traced
        t0 = time.perf_counter()
        f = jax.jit(fwd).lower(params, obs, mask, source, key).compile()
        compile_fwd = time.perf_counter() - t0
        fwd_out = f(params, obs, mask, source, key)
        actions = fwd_out.actions
        t0 = time.perf_counter()
        g = jax.jit(jax.grad(loss)).lower(params, obs, mask, source, actions, ret).compile()
        compile_bwd = time.perf_counter() - t0
        if scan_steps:
            t0 = time.perf_counter()
            sc = jax.jit(sgd_steps).lower(params, obs, mask, source, actions, ret).compile()
            compile_bwd += time.perf_counter() - t0
    t_f = timed(f, (params, obs, mask, source, key), repeats)
    t_b = timed(g, (params, obs, mask, source, actions, ret), repeats)
    r = {"arch": arch, "conv": conv_name(impl), "params": param_count(params), "batch": batch,
         "map": f"{h}x{w}",
         "fwd_us_per_sample": 1e6 * t_f / batch, "fwdbwd_us_per_sample": 1e6 * t_b / batch,
         "fwd_samples_per_s": batch / t_f, "fwdbwd_samples_per_s": batch / t_b,
         "gflops_per_fwd_sample": flops(f) / batch / 1e9,
         "gflops_per_fwdbwd_sample": flops(g) / batch / 1e9,
         "compile_s": compile_fwd + compile_bwd, "device": jax.devices()[0].device_kind,
         "logits": fwd_out.logits}
    if scan_steps:
        t_s = timed(sc, (params, obs, mask, source, actions, ret), repeats)
        r["scan_steps"] = scan_steps
        r["scan_fwdbwd_us_per_sample"] = 1e6 * t_s / (batch * scan_steps)
    return r


def conv_name(impl):
    if impl != "backend":
        return impl
    return "im2col" if conv.for_backend() is conv.conv_general_dilated else "xla"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--map", default="16x16")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--archs", default=",".join(ARCHITECTURES))
    ap.add_argument("--conv", default="backend", choices=("backend", "im2col", "xla", "both"),
                    help="the convolution: the backend's choice, one forced, or both compared")
    ap.add_argument("--scan-steps", type=int, default=0,
                    help="also time fwd+bwd inside a lax.scan of this many SGD steps")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    h, w = (int(v) for v in args.map.split("x"))
    impls = ("im2col", "xla") if args.conv == "both" else (args.conv,)
    scan = args.scan_steps
    print(f"# {jax.devices()[0].device_kind}, jax {jax.__version__}, load {os.getloadavg()}, "
          f"conv {args.conv} (backend's choice: {conv_name('backend')})")
    print("| architecture | conv | params | fwd us/sample | fwd+bwd us/sample | fwd samples/s | "
          "fwd+bwd samples/s | GFLOP/fwd sample | GFLOP/fwd+bwd sample | "
          + (f"fwd+bwd in scan of {scan} us/sample-step | " if scan else "") + "compile s |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if scan else "") + "---:|")
    ratios = []
    for arch in args.archs.split(","):
        data = inputs(arch, args.batch, (h, w))
        rows = {}
        for impl in impls:
            r = rows[impl] = bench(arch, args.batch, (h, w), args.repeats, impl, scan, data=data)
            print(f"| {arch} | {r['conv']} | {r['params']:,} | {r['fwd_us_per_sample']:.0f} | "
                  f"{r['fwdbwd_us_per_sample']:.0f} | {r['fwd_samples_per_s']:.0f} | "
                  f"{r['fwdbwd_samples_per_s']:.0f} | "
                  f"{r['gflops_per_fwd_sample']:.3f} | {r['gflops_per_fwdbwd_sample']:.3f} | "
                  + (f"{r['scan_fwdbwd_us_per_sample']:.0f} | " if scan else "")
                  + f"{r['compile_s']:.0f} |", flush=True)
            if args.json:
                print(json.dumps({k: v for k, v in r.items() if k != "logits"}), flush=True)
        if len(rows) == 2:
            a, b = rows["im2col"], rows["xla"]
            ratios.append((arch, b["fwd_us_per_sample"] / a["fwd_us_per_sample"],
                           b["fwdbwd_us_per_sample"] / a["fwdbwd_us_per_sample"],
                           b["scan_fwdbwd_us_per_sample"] / a["scan_fwdbwd_us_per_sample"]
                           if scan else None,
                           float(jnp.max(jnp.abs(a["logits"] - b["logits"])))))
    if ratios:
        print("\n| architecture | fwd xla/im2col | fwd+bwd xla/im2col | "
              + ("fwd+bwd in scan xla/im2col | " if scan else "") + "max logit difference |")
        print("|---|---:|---:|" + ("---:|" if scan else "") + "---:|")
        for arch, rf, rb, rs, d in ratios:
            print(f"| {arch} | {rf:.2f} | {rb:.2f} | " + (f"{rs:.2f} | " if scan else "")
                  + f"{d:.1e} |", flush=True)
            if args.json:
                print(json.dumps({"arch": arch, "fwd_ratio_xla_over_im2col": rf,
                                  "fwdbwd_ratio_xla_over_im2col": rb,
                                  "scan_fwdbwd_ratio_xla_over_im2col": rs,
                                  "max_logit_difference": d}), flush=True)
    print(f"# load after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
