"""The divergence guard's cost: one PPO update with `on_nonfinite="stop"` (the default) against
the same update with `"off"` (no check), interleaved, and XLA's cost analysis of both programs.

The setting is the README's training job (U-Net, 8 channels, basesWorkers8x8A, 16 envs x 64
steps, 4 minibatches x 4 epochs). Both updates are compiled ahead of time, run once untimed,
then timed alternately (`--repeats` each); the median of each and their ratio are printed, with
the compiled programs' FLOPs and bytes accessed (`Compiled.cost_analysis()`).

    .venv/bin/python benchmarks/guard_cost.py [--repeats 10] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import jax

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from jaxrts.train import ppo  # noqa: E402
from jaxrts.train.config import TrainConfig  # noqa: E402

README_JOB = TrainConfig(map="maps/8x8/basesWorkers8x8A.xml", architecture="unet", arch_channels=8,
                         opponents="passiveAI:8,workerRushAI:4,randomBiasedAI:4", max_steps=1000,
                         num_steps=64, num_minibatches=4, update_epochs=4, learning_rate=5e-3,
                         total_timesteps=100_000)


def _cost(compiled) -> dict:
    analysis = compiled.cost_analysis()
    if isinstance(analysis, list):  # older jax: one dict per device
        analysis = analysis[0]
    return {"flops": float(analysis.get("flops", 0.0)), "bytes": float(analysis.get("bytes accessed", 0.0))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--json", default=None)
    ap.add_argument("--compile-first", choices=("stop", "off"), default="off",
                    help="which program compiles first (compile times depend on the machine's load)")
    args = ap.parse_args(argv)
    key = jax.random.PRNGKey(0)
    programs = {}
    order = ("stop", "off") if args.compile_first == "stop" else ("off", "stop")
    for mode in order:
        trainer = ppo.make_trainer(README_JOB.replace(on_nonfinite=mode))
        runner = jax.jit(trainer.init)(key)
        t0 = time.perf_counter()
        compiled = jax.jit(trainer.update).lower(runner).compile()
        programs[mode] = {"compiled": compiled, "runner": runner, "compile_s": time.perf_counter() - t0,
                          "times": [], **_cost(compiled)}
        jax.block_until_ready(compiled(runner))  # warm-up
    for _ in range(args.repeats):
        for mode in ("stop", "off"):
            p = programs[mode]
            t0 = time.perf_counter()
            jax.block_until_ready(p["compiled"](p["runner"]))
            p["times"].append(time.perf_counter() - t0)
    out = {m: {k: v for k, v in p.items() if k not in ("compiled", "runner")} for m, p in programs.items()}
    for m in out:
        out[m]["median_s"] = statistics.median(out[m]["times"])
    ratio = out["stop"]["median_s"] / out["off"]["median_s"]
    out["ratio_time"] = ratio
    out["ratio_bytes"] = out["stop"]["bytes"] / out["off"]["bytes"]
    out["ratio_flops"] = out["stop"]["flops"] / out["off"]["flops"]
    out["machine"] = f"{os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f} at the end"
    print(f"| guard | median update (s) | compile (s) | GFLOPs | GB accessed |")
    print(f"|---|---|---|---|---|")
    for m in ("off", "stop"):
        o = out[m]
        print(f"| {m} | {o['median_s']:.3f} | {o['compile_s']:.1f} | {o['flops'] / 1e9:.3f} | {o['bytes'] / 1e9:.3f} |")
    print(f"stop/off: time {ratio:.4f}, bytes {out['ratio_bytes']:.5f}, flops {out['ratio_flops']:.5f}; "
          f"{args.repeats} interleaved updates each; {out['machine']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
