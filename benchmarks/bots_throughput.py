"""Bot-vs-bot throughput: the JAX scripted bots in the JAX engine against the Java bots in the
Java engine (gym-microrts 0.6.0 jar through JPype), same bots, same map, same run.

One "cycle" is one game advanced by one cycle: both bots choose (`getAction`), both lists are
issued, one `cycle()`. cycles/s = games x cycles per second.

JAX: `runner.rollout` (a `lax.scan` of T cycles over `vmap_games` of `num_envs` games with
automatic reset of the game and both bot tables), jitted once per `num_envs`; reported are the
compile time (first call minus a warm call) and the median of `--repeats` warm calls, all from
the map's initial state (every game of a batch is the same deterministic game, so the window
covers the same game phases for every `num_envs`). T is `--cycles`, reduced to
`--work // num_envs` (at least `--min-cycles`) for big batches: the window is then the opening of
the game, which the table states.

Java: `tests.Experimenter`'s loop (`bot0.getAction`, `bot1.getAction`, `issueSafe` x2, `cycle`)
on one `rts.GameState`, reloaded from the map at game over or the cap, for `--java-cycles` cycles
after `--java-warmup` untimed ones (JIT warm-up); the Python↔Java calls are inside the timed loop
(5 per cycle, as the oracle's `step_bots` makes them).

    python benchmarks/bots_throughput.py --quick          # smoke run
    python benchmarks/bots_throughput.py                  # the run in docs/BENCHMARKS.md
    python benchmarks/bots_throughput.py --coac           # CoacAI vs CoacAI, 1/256/1024 games
    python benchmarks/bots_throughput.py --bots mayari LightRush --envs 1 256 1024
                                                          # Mayari's bot loop (issue 26)
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def jax_run(map_path, bot0, bot1, num_envs, cycles, repeats):
    import jax

    from jaxrts.agents import registry, runner
    from jaxrts.env.maps import load_map

    params = load_map(map_path)
    # A deterministic bot travels as its BotSpec; a bot with its own memory (CoacAI) as its
    # registry entry, closed over (runner.rollout takes either).
    b0, b1 = (registry.get_bot(b) for b in (bot0, bot1))
    s0, s1 = (b.spec if b.spec is not None else b for b in (b0, b1))
    fn = jax.jit(lambda params, key: runner.rollout(params, s0, s1, num_envs=num_envs,
                                                     num_cycles=cycles, key=key))
    key = jax.random.PRNGKey(0)
    t0 = time.perf_counter()
    out = fn(params, key)
    jax.block_until_ready(out)
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(params, key)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    t = statistics.median(times)
    return dict(num_envs=num_envs, cycles=cycles, compile_s=first - t, run_s=t,
                cps=num_envs * cycles / t, finished=int(out.finished), wins0=int(out.wins0),
                wins1=int(out.wins1))


def java_bot(name, utt):
    """The Java bot `name` (the oracle's list, else the registry's Java class built with the
    game's unit-type table, e.g. Mayari's `mayariBot.mayari`)."""
    import jpype

    from jaxrts.agents import registry
    from jaxrts.validation import oracle

    try:
        return oracle.make_bot(name, utt)
    except ValueError:
        return jpype.JClass(registry.get_bot(name).java_class)(utt)


def java_run(map_path, bot0, bot1, cycles, warmup, cap):
    from jaxrts.validation import oracle
    from jaxrts.validation.java import start_jvm

    start_jvm()
    J = oracle.java_classes()
    oracle.silence_java_output()
    g = oracle.JavaGame(map_path)
    b0, b1 = java_bot(bot0, g.utt), java_bot(bot1, g.utt)
    gs = g.gs
    games = wins0 = 0

    def run(n):
        nonlocal gs, b0, b1, games, wins0
        for _ in range(n):
            pa0 = b0.getAction(0, gs)
            pa1 = b1.getAction(1, gs)
            gs.issueSafe(pa0)
            gs.issueSafe(pa1)
            over = gs.cycle()
            if over or gs.getTime() >= cap:
                games += 1
                wins0 += int(gs.winner()) == 0
                g.reset()
                gs = g.gs
                b0, b1 = java_bot(bot0, g.utt), java_bot(bot1, g.utt)

    run(warmup)
    games = wins0 = 0
    t0 = time.perf_counter()
    run(cycles)
    t = time.perf_counter() - t0
    del J
    return dict(cycles=cycles, run_s=t, cps=cycles / t, finished=games, wins0=wins0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="maps/16x16/basesWorkers16x16A.xml")
    ap.add_argument("--bots", nargs=2, default=["WorkerRush", "LightRush"])
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 256, 4096])
    ap.add_argument("--cycles", type=int, default=700)
    ap.add_argument("--work", type=int, default=256 * 700)
    ap.add_argument("--min-cycles", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--java-cycles", type=int, default=3000)
    ap.add_argument("--java-warmup", type=int, default=2000)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--coac", action="store_true",
                    help="CoacAI's bot loop: CoacAI vs CoacAI at 1, 256 and 1024 games")
    args = ap.parse_args()
    if args.coac:
        args.bots, args.envs = ["CoacAI", "CoacAI"], [1, 256, 1024]
    if args.quick:
        args.envs, args.cycles, args.work, args.repeats = [1, 16], 100, 1600, 1
        args.java_cycles, args.java_warmup = 500, 200
    import jax

    from jaxrts.env.maps import load_map, map_max_cycles

    cap = map_max_cycles(Path(args.map).stem)
    load = os.getloadavg()
    print(f"bots {args.bots[0]} vs {args.bots[1]} on {Path(args.map).stem} (cap {cap}); "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, jax "
          f"{jax.__version__} on {jax.devices()[0].platform}; load before "
          f"{load[0]:.1f}/{load[1]:.1f}/{load[2]:.1f}")
    rows = []
    j = java_run(args.map, *args.bots, args.java_cycles, args.java_warmup, cap)
    print(f"java: {j['cycles']} cycles in {j['run_s']:.2f}s = {j['cps']:.0f} cycles/s "
          f"({j['finished']} games finished, {j['wins0']} won by player 0)", flush=True)
    for n in args.envs:
        cycles = max(args.min_cycles, min(args.cycles, args.work // n))
        r = jax_run(args.map, *args.bots, n, cycles, args.repeats)
        rows.append(r)
        print(f"jax num_envs={n}: {cycles} cycles, compile {r['compile_s']:.1f}s, run "
              f"{r['run_s']:.2f}s = {r['cps']:.0f} cycles/s ({r['cps'] / j['cps']:.2f}x Java; "
              f"{r['finished']} games finished, {r['wins0']} won by player 0)", flush=True)
    load = os.getloadavg()
    print(f"load after {load[0]:.1f}/{load[1]:.1f}/{load[2]:.1f}")
    print("\n| engine | num_envs | cycles timed | compile s | cycles/s | vs Java |")
    print("|---|---|---|---|---|---|")
    print(f"| Java (JPype) | 1 | {j['cycles']} | - | {j['cps']:.0f} | 1.00x |")
    for r in rows:
        print(f"| JAX | {r['num_envs']} | {r['cycles']} | {r['compile_s']:.0f} | "
              f"{r['cps']:.0f} | {r['cps'] / j['cps']:.2f}x |")


if __name__ == "__main__":
    main()
