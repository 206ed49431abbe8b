"""`python -m jaxrts.replay SOURCE --out game.html`: a game as a self-contained HTML replay.

SOURCE is a trace (`.npz`, version 2 or the tournament's version 1), or two agents named as a
tournament config names them (a registered JAX bot, or a checkpoint directory) followed by
`--map MAP`: a fresh game, agent 1 on player 0, played by the tournament's own runner (so it is
the game that tournament would play with that seed; `--trace-out` keeps its trace).

    python -m jaxrts.replay runs/t/traces/basesWorkers8x8A/WorkerRush_vs_LightRush_g0.npz --out g.html
    python -m jaxrts.replay WorkerRush LightRush --map maps/16x16/basesWorkers16x16A.xml --out g.html
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path


def _agent_entry(name: str):
    """A tournament config's agent entry: a checkpoint directory, else a bot name."""
    p = Path(name)
    if p.is_dir():
        return {"name": p.name, "type": "checkpoint", "path": str(p)}
    return name


def fresh_game(agent0: str, agent1: str, map_path: str, *, seed: int = 0,
               max_cycles: int | None = None, sampling: str = "deterministic",
               utt_version: int = 1, trace_out=None, xla_fast_compile: bool = False):
    """Play `agent0` (player 0) against `agent1` on `map_path` through a two-game tournament
    (one per seat order, the runner's way) with traces, and return game 0's `Trace`."""
    from jaxrts.replay.trace import load_trace
    from jaxrts.tournament.config import config_from_dict, map_stem
    from jaxrts.tournament.runner import Tournament

    a, b = _agent_entry(agent0), _agent_entry(agent1)
    names = [x if isinstance(x, str) else x["name"] for x in (a, b)]
    if names[0] == names[1]:  # one agent on both seats: a tournament's names are unique
        b = {"name": names[1] + "-p1", "type": "jax", "bot": b} if isinstance(b, str) else {
            **b, "name": names[1] + "-p1"}
        names[1] += "-p1"
    for n in (agent0, agent1):
        if n.startswith("java:"):
            raise ValueError(f"{n}: Java games are played in the Java engine and record no "
                             "trace; name JAX bots or checkpoints")
    stem = map_stem(map_path)
    with tempfile.TemporaryDirectory(prefix="jaxrts-replay-") as tmp:
        raw = {"maps": [map_path], "agents": [a, b], "games_per_matchup": 2, "seed": seed,
               "sampling": sampling, "utt_version": utt_version, "output_dir": tmp,
               "save_traces": True, "xla_fast_compile": xla_fast_compile}
        if max_cycles:
            raw["max_cycles"] = {stem: int(max_cycles)}
        cfg = config_from_dict(raw, known_java=[])
        Tournament(cfg).run(progress=False)
        path = Path(tmp) / "traces" / stem / f"{names[0]}_vs_{names[1]}_g0.npz"
        if trace_out:
            Path(trace_out).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, trace_out)
        return load_trace(path)


def main(argv=None) -> int:
    from jaxrts.replay.trace import load_trace
    from jaxrts.replay.viewer import write_html

    ap = argparse.ArgumentParser(prog="python -m jaxrts.replay", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("source", nargs="+", help="a trace file, or two agents (with --map)")
    ap.add_argument("--out", required=True, help="the HTML file to write")
    ap.add_argument("--map", default=None, help="the map of a fresh game (or of a version-1 "
                                                "trace whose map cannot be found)")
    ap.add_argument("--max-cycles", type=int, default=None, help="a fresh game's cycle limit")
    ap.add_argument("--seed", type=int, default=0, help="a fresh game's tournament seed")
    ap.add_argument("--sampling", choices=("deterministic", "stochastic"),
                    default="deterministic", help="how a checkpoint samples its actions")
    ap.add_argument("--trace-out", default=None, help="also keep a fresh game's trace here")
    ap.add_argument("--xla-fast-compile", action="store_true",
                    help="a fresh game compiled with compile_options.FAST_COMPILE (a shorter "
                         "compile, a slower game: for short games)")
    ap.add_argument("--title", default=None)
    args = ap.parse_args(argv)
    try:
        if len(args.source) == 1:
            if args.trace_out or args.max_cycles:
                ap.error("--trace-out and --max-cycles are for a fresh game (two agents)")
            trace = load_trace(args.source[0], map_path=args.map)
        elif len(args.source) == 2:
            if not args.map:
                ap.error("a fresh game needs --map")
            trace = fresh_game(*args.source, args.map, seed=args.seed,
                               max_cycles=args.max_cycles, sampling=args.sampling,
                               trace_out=args.trace_out,
                               xla_fast_compile=args.xla_fast_compile)
        else:
            ap.error("SOURCE is one trace file or two agents")
    except (OSError, ValueError) as e:
        print(f"python -m jaxrts.replay: {e}", file=sys.stderr)
        return 2
    out = write_html(trace, args.out, title=args.title)
    print(f"{out}: {trace.agent_p0} vs {trace.agent_p1} on {trace.map_name}, "
          f"{trace.cycles} cycles, {trace.result}; {out.stat().st_size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
