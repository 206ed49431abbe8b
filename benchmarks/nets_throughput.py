"""Forward and forward+backward time per sample of the seven architectures, with XLA's FLOPs.

The analogue of Table 8.1's SPS column: each architecture on a 16x16 map (27 standard
channels, C1 = 48, one shaped value head), batch 256 by default. "forward" is the rollout call
(`act`: backbone, critic, masked sampling, log-prob and entropy); "fwd+bwd" is the gradient of a
PPO-shaped loss (log-prob and entropy of given actions, squared value error) with respect to
all parameters. FLOPs per forward come from the compiled program's `cost_analysis()` divided
by the batch. Observations are game-like random planes (about 15% of cells hold a unit, so
UECD's Transformer sees ~38 tokens of its 128 slots).

    .venv/bin/python benchmarks/nets_throughput.py [--batch 256] [--repeats 5] [--archs uecd,...]

Prints one markdown table row per architecture (and a JSON line with --json).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from jaxrts.nets import ARCHITECTURES, make_network, param_count  # noqa: E402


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


def bench(arch, batch, hw, repeats, seed=0):
    rng = np.random.default_rng(seed)
    h, w = hw
    net = make_network(arch)
    obs = jnp.asarray(game_obs(rng, batch, h, w))
    mask = jnp.asarray(rng.random((batch, h * w, 78)) < 0.5).at[..., 0].set(True)
    source = obs[..., 11].reshape(batch, h * w).astype(bool)
    key = jax.random.PRNGKey(seed)
    params = jax.jit(net.init)(key, obs[:1])

    def fwd(p, o, m, s, k):
        return net.apply(p, o, m, s, k, method=net.act)

    def loss(p, o, m, s, a, ret):
        out = net.apply(p, o, m, s, actions=a, method=net.act)
        return (-jnp.mean(out.log_prob) - 0.01 * jnp.mean(out.entropy)
                + 0.5 * jnp.mean((out.values["shaped"] - ret) ** 2))

    t0 = time.perf_counter()
    f = jax.jit(fwd).lower(params, obs, mask, source, key).compile()
    compile_fwd = time.perf_counter() - t0
    actions = f(params, obs, mask, source, key).actions
    ret = jnp.asarray(rng.normal(size=batch), jnp.float32)
    t0 = time.perf_counter()
    g = jax.jit(jax.grad(loss)).lower(params, obs, mask, source, actions, ret).compile()
    compile_bwd = time.perf_counter() - t0
    t_f = timed(f, (params, obs, mask, source, key), repeats)
    t_b = timed(g, (params, obs, mask, source, actions, ret), repeats)
    return {"arch": arch, "params": param_count(params), "batch": batch, "map": f"{h}x{w}",
            "fwd_us_per_sample": 1e6 * t_f / batch, "fwdbwd_us_per_sample": 1e6 * t_b / batch,
            "fwd_samples_per_s": batch / t_f, "fwdbwd_samples_per_s": batch / t_b,
            "gflops_per_fwd_sample": flops(f) / batch / 1e9,
            "gflops_per_fwdbwd_sample": flops(g) / batch / 1e9,
            "compile_s": compile_fwd + compile_bwd, "device": jax.devices()[0].device_kind}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--map", default="16x16")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--archs", default=",".join(ARCHITECTURES))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    h, w = (int(v) for v in args.map.split("x"))
    print(f"# {jax.devices()[0].device_kind}, jax {jax.__version__}, load {os.getloadavg()}")
    print("| architecture | params | fwd us/sample | fwd+bwd us/sample | fwd samples/s | "
          "GFLOP/fwd sample | GFLOP/fwd+bwd sample | compile s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for arch in args.archs.split(","):
        r = bench(arch, args.batch, (h, w), args.repeats)
        print(f"| {arch} | {r['params']:,} | {r['fwd_us_per_sample']:.0f} | "
              f"{r['fwdbwd_us_per_sample']:.0f} | {r['fwd_samples_per_s']:.0f} | "
              f"{r['gflops_per_fwd_sample']:.3f} | {r['gflops_per_fwdbwd_sample']:.3f} | "
              f"{r['compile_s']:.0f} |", flush=True)
        if args.json:
            print(json.dumps(r), flush=True)
    print(f"# load after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
