"""End-to-end PPO training throughput: env + opponents + network + update, in steps per second.

One measurement is one PPO update of the compiled trainer (`ppo.make_trainer(...).update`): a
rollout of `num_steps` steps of `num_envs` games (the learner's network acting for every env,
each opponent group stepping its own bot), GAE, and `update_epochs` x `num_minibatches`
gradient steps. Steps/s = num_envs * num_steps / (wall time of that update), the unit of the
thesis's 2,688 (GridNet) and 1,176 (UECD) steps/s (Table 8.1, a GPU). The update is compiled
ahead of time (the compile time is reported apart), optionally run once untimed (`--warmup`),
then timed `--repeats` times (best kept).

The opponents keep the proportions of the default stand-in mix (WorkerRush, RangedRush,
LightRush, HeavyRush, RandomBiasedAI as 7:4:7:4:2), scaled to `num_envs`.

    .venv/bin/python benchmarks/train_throughput.py [--archs gridnet,uecd] [--envs 24,256]
        [--num-steps 8] [--repeats 2] [--json out.json]

On this 2-core CPU a UECD update over 256 envs takes minutes, so the rollout is short
(`--num-steps 8` by default; the thesis uses 512 on a GPU): rollout and update costs both scale
with num_envs * num_steps, so the ratio is what a longer rollout would give, less the fixed
per-update overhead.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from jaxrts.train import ppo  # noqa: E402
from jaxrts.train.config import TrainConfig  # noqa: E402

MAP = "maps/16x16/basesWorkers16x16A.xml"
STAND_IN = (("workerRushAI", 7), ("rangedRushAI", 4), ("lightRushAI", 7), ("heavyRushAI", 4),
            ("randomBiasedAI", 2))
THESIS_SPS = {"gridnet": 2688, "uecd": 1176}


def scaled_mix(num_envs: int) -> str:
    """The stand-in mix's proportions over `num_envs` envs (largest remainders, every bot >= 1)."""
    total = sum(n for _, n in STAND_IN)
    exact = [num_envs * n / total for _, n in STAND_IN]
    counts = [max(1, int(x)) for x in exact]
    order = sorted(range(len(exact)), key=lambda i: exact[i] - int(exact[i]), reverse=True)
    i = 0
    while sum(counts) < num_envs:
        counts[order[i % len(order)]] += 1
        i += 1
    while sum(counts) > num_envs:
        j = max(range(len(counts)), key=lambda k: counts[k])
        counts[j] -= 1
    return ",".join(f"{name}:{c}" for (name, _), c in zip(STAND_IN, counts))


def bench(arch: str, num_envs: int, num_steps: int, minibatches: int, repeats: int, warmup: bool) -> dict:
    config = TrainConfig(exp_name="bench", map=MAP, architecture=arch, opponents=scaled_mix(num_envs),
                         num_steps=num_steps, num_minibatches=minibatches,
                         total_timesteps=num_envs * num_steps)
    trainer = ppo.make_trainer(config)
    runner = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    jax.block_until_ready(runner)
    t0 = time.perf_counter()
    update = jax.jit(trainer.update).lower(runner).compile()
    compile_s = time.perf_counter() - t0
    if warmup:
        runner, _ = update(runner)
        jax.block_until_ready(runner)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        runner, metrics = update(runner)
        jax.block_until_ready((runner, metrics))
        best = min(best, time.perf_counter() - t)
    steps = num_envs * num_steps
    return {"arch": arch, "num_envs": num_envs, "num_steps": num_steps, "steps_per_update": steps,
            "update_epochs": config.update_epochs, "num_minibatches": minibatches,
            "opponents": config.opponents, "update_s": best, "sps": steps / best,
            "compile_s": compile_s, "thesis_sps": THESIS_SPS.get(arch)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--archs", default="gridnet,uecd")
    ap.add_argument("--envs", default="24,256")
    ap.add_argument("--num-steps", type=int, default=8)
    ap.add_argument("--num-minibatches", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--warmup", action="store_true", help="run one untimed update after compiling")
    ap.add_argument("--json", default=None, help="also write the records to this file")
    args = ap.parse_args(argv)
    header = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
              "backend": jax.default_backend(), "jax": jax.__version__,
              "load_start": os.getloadavg()[0]}
    print(f"# {header}", flush=True)
    print("| architecture | num_envs | steps/update | update s | steps/s | thesis steps/s (GPU) | compile s |")
    print("|---|---:|---:|---:|---:|---:|---:|", flush=True)
    records = []
    for arch in args.archs.split(","):
        for n in (int(x) for x in args.envs.split(",")):
            r = bench(arch, n, args.num_steps, args.num_minibatches, args.repeats, args.warmup)
            records.append(r)
            print(f"| {arch} | {n} | {r['steps_per_update']} | {r['update_s']:.2f} | {r['sps']:.0f} | "
                  f"{r['thesis_sps']} | {r['compile_s']:.0f} |", flush=True)
    header["load_end"] = os.getloadavg()[0]
    print(f"# load at end {header['load_end']:.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"header": header, "records": records}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
