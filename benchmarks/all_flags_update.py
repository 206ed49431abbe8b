"""Every Table 9.2 mechanism the compiled trainer implements, on at once, against the baseline:
UECD on basesWorkers16x16A, compile time and update time of one PPO update each.

The all-flags program turns on the value side (triple heads + PopArt), the four auxiliary
losses, symmetry augmentation, a frame stack of 4, the phase schedule, MCW, PAE, the extended
observation, filtered masks, the reserved-cell plane, GELU, SPP, the hierarchical mask and the
reward's build-time scaling; the league's mechanisms (issue 21) are not implemented yet. The
shape is small (`--envs` bot envs x `--num-steps` steps) so that both programs compile on a
2-core CPU in minutes; compile time is the one-off cost, the update time what a run pays.

    .venv/bin/python benchmarks/all_flags_update.py [--envs 4] [--num-steps 4] [--repeats 3]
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

ALL_FLAGS = dict(triple_value_heads=True, popart=True, aux_spatial=True, aux_unit_count=True,
                 aux_contrastive=True, aux_opponent_modeling=True, augment_symmetry=True, frame_stack=4,
                 prioritized_sampling=True, pae_keep=0.5, extended_obs=True, filtered_masks=True,
                 reserved_obs=True, gelu=True, spp_critic=True, hierarchical_mask=True,
                 reward_unit_build_time=True, phase_steps=(16, 32), phase_shaped_weight=(1.0, 0.1))


def measure(config: TrainConfig, repeats: int) -> dict:
    trainer = ppo.make_trainer(config)
    runner = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    t0 = time.perf_counter()
    compiled = jax.jit(trainer.update).lower(runner).compile()
    compile_s = time.perf_counter() - t0
    runner, _ = jax.block_until_ready(compiled(runner))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        runner, metrics = jax.block_until_ready(compiled(runner))
        times.append(time.perf_counter() - t0)
    return {"compile_s": compile_s, "update_s": statistics.median(times), "times": times,
            "loss": float(metrics["loss"]), "params": int(sum(x.size for x in jax.tree.leaves(runner.params)))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--num-steps", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    base = TrainConfig(architecture="uecd", map="maps/16x16/basesWorkers16x16A.xml",
                       opponents=f"workerRushAI:{args.envs}", num_steps=args.num_steps, num_minibatches=2,
                       update_epochs=1, total_timesteps=64 * args.envs * args.num_steps, final_eval_games=0)
    out = {"baseline": measure(base, args.repeats)}
    out["all_flags"] = measure(base.replace(**ALL_FLAGS, ent_coef=0.01, learning_rate=2.5e-4), args.repeats)
    out["machine"] = f"{os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f} at the end"
    print("| program | compile (s) | median update (s) | parameters | loss |")
    print("|---|---:|---:|---:|---:|")
    for name in ("baseline", "all_flags"):
        o = out[name]
        print(f"| {name} | {o['compile_s']:.1f} | {o['update_s']:.3f} | {o['params']:,} | {o['loss']:.4f} |")
    print(f"all/base: compile {out['all_flags']['compile_s'] / out['baseline']['compile_s']:.2f}x, update "
          f"{out['all_flags']['update_s'] / out['baseline']['update_s']:.2f}x; {args.envs} envs x {args.num_steps} "
          f"steps; {out['machine']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
