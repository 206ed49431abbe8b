"""Where the time of one batched RL-env step goes: XLA:CPU op times from a `jax.profiler` trace,
attributed to the jaxrts source line each op was lowered from.

The step is the one `rl_env_throughput.py` times, built by its `build_rollout` (self-play or
against PassiveAI, standard encoding, masks bool or packed, a uniformly random valid action per
idle unit from `masks.random_valid_rows`). The script traces a few warm calls of a `lax.scan` of T steps, reads
the trace's per-op events (one per executed XLA op, loop iterations included), maps each op to
its source line through the compiled HLO's op metadata, and prints:

- the ops that cost the most per step, with how often they run per step (a count above 1 is a
  `while` loop's body: the engine's decode and cycle loops, the sampler's chunks);
- the time per jaxrts source file and function;
- each loop body's wall and busy time per step (ops grouped by their executions per step);
- the wall time per step under the profiler (the profiler itself adds about a third).

    python benchmarks/profile_rl_step.py                    # self-play, 1,024 envs, packed masks
    python benchmarks/profile_rl_step.py --opponent passive --envs 256 --masks bool

Numbers come from one process on whatever machine runs it; compare runs only on the same
machine and read them as shares of the step, not as throughput (rl_env_throughput.py is that).
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.rl_env_throughput import MAP, build_rollout  # noqa: E402

_SKIP_FILES = ("<string>", "batching.py", "profile_rl_step.py", "rl_env_throughput.py")


def source_tables(hlo: str):
    """`(op -> (shape, stack frame id), frame id -> [file:function:line, ...])` from the compiled
    HLO text (its FileNames / FunctionNames / FileLocations / StackFrames tables)."""
    files, funcs, locs, frames = {}, {}, {}, {}
    section = None
    for line in hlo.splitlines():
        if line in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            section = line
            continue
        if section is None or not line.strip():
            continue
        if line.startswith(("HloModule", "%", "ENTRY", " ")):
            break
        if section == "FileNames" and (m := re.match(r'(\d+) "(.*)"', line)):
            files[int(m[1])] = m[2].split("/")[-1]
        elif section == "FunctionNames" and (m := re.match(r'(\d+) "(.*)"', line)):
            funcs[int(m[1])] = m[2]
        elif section == "FileLocations" and (m := re.match(
                r"(\d+) \{file_name_id=(\d+) function_name_id=(\d+) line=(\d+)", line)):
            locs[int(m[1])] = (files[int(m[2])], funcs[int(m[3])], int(m[4]))
        elif section == "StackFrames" and (m := re.match(
                r"(\d+) \{file_location_id=(\d+) parent_frame_id=(\d+)", line)):
            frames[int(m[1])] = (int(m[2]), int(m[3]))

    def stack(frame):
        out, seen = [], set()
        while frame in frames and frame not in seen:
            seen.add(frame)
            loc, parent = frames[frame]
            f, fn, ln = locs[loc]
            if f not in _SKIP_FILES:
                out.append(f"{f}:{fn}:{ln}")
            frame = parent
        return out

    ops = {}
    for line in hlo.splitlines():
        if _CONTROL_FLOW.search(line):
            continue  # see _CONTROL_FLOW
        if m := re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = (\S+) .*stack_frame_id=(\d+)", line):
            ops[m[1]] = (m[2], stack(int(m[3])))
    return ops


# A `while`, `conditional` or `call` op's trace event spans the events of the ops it runs, so
# counting it as an op would count its body twice; its ops are counted instead.
_CONTROL_FLOW = re.compile(r"^\s*(?:ROOT )?%?[\w.\-]+ = .*? (?:while|conditional|call)\(")


def op_events(trace_dir: str, ops):
    """The trace's complete events of XLA ops (names in `ops`), and the calls' wall times."""
    path = glob.glob(f"{trace_dir}/plugins/profile/*/*.trace.json.gz")[0]
    events = [e for e in json.load(gzip.open(path))["traceEvents"] if e.get("ph") == "X"]
    calls = [e["dur"] for e in events
             if e["name"] == "ThunkExecutor::Execute (wait for completion)"]
    return [e for e in events if e["name"] in ops], calls


def report(events, ops, steps_traced: int, wall_us: float, top: int) -> str:
    count = collections.Counter(e["name"] for e in events)
    busy = collections.Counter()
    for e in events:
        busy[e["name"]] += e["dur"]
    per = steps_traced
    lines = [f"wall per step under the profiler: {wall_us / per / 1e3:.2f} ms; op time summed "
             f"over both threads: {sum(busy.values()) / per / 1e3:.2f} ms", "",
             f"top {top} ops (ms per step, executions per step, output shape, source):"]
    for name, t in busy.most_common(top):
        shape, where = ops[name]
        lines.append(f"  {t / per / 1e3:7.3f}  x{count[name] / per:5.1f}  {shape[:32]:32s}  "
                     + " < ".join(where[:2]))
    by_func = collections.Counter()
    for name, t in busy.items():
        where = ops[name][1]
        by_func[":".join(where[0].split(":")[:2]) if where else "(no source)"] += t
    lines += ["", "by innermost jaxrts function (ms per step):"]
    lines += [f"  {t / per / 1e3:7.3f}  {k}" for k, t in by_func.most_common(25)]
    # Ops that run the same number of times per step, more than once, are one loop's body.
    loops = collections.defaultdict(list)
    for name, c in count.items():
        if c / per > 1.5:
            loops[round(c / per, 1)].append(name)
    events = sorted(events, key=lambda e: e["ts"])
    lines += ["", "loop bodies (ops executed k times per step):"]
    for k, names in sorted(loops.items()):
        if len(names) < 5:
            continue
        members = set(names)
        wall, start, end = 0.0, None, None
        for e in events:
            if e["name"] in members:
                start = e["ts"] if start is None else start
                end = e["ts"] + e["dur"]
            elif start is not None and count[e["name"]] / per < 1.5:
                wall, start = wall + end - start, None
        if start is not None:
            wall += end - start
        where = collections.Counter(":".join(ops[n][1][-1].split(":")[:2]) for n in names
                                    if ops[n][1])
        lines.append(f"  x{k:5.1f}: {len(names):3d} ops, wall {wall / per / 1e3:.2f} ms, busy "
                     f"{sum(busy[n] for n in names) / per / 1e3:.2f} ms per step "
                     f"(outermost: {where.most_common(1)[0][0] if where else '?'})")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--opponent", choices=("selfplay", "passive"), default="selfplay")
    ap.add_argument("--masks", choices=("bool", "packed"), default="packed")
    ap.add_argument("--steps", type=int, default=10, help="env steps per traced call")
    ap.add_argument("--calls", type=int, default=3, help="traced calls (after warm ones)")
    ap.add_argument("--advance", type=int, default=100,
                    help="env steps played before tracing (the loops' trip counts follow the "
                         "game phase; the throughput benchmark times the steps after its first T)")
    ap.add_argument("--top", type=int, default=25)
    a = ap.parse_args(argv)
    import jax

    rollout, carry, _, _ = build_rollout(a.envs, a.opponent, "standard", a.steps, seed=0,
                                         mask_form=a.masks)
    run = jax.jit(lambda carry: rollout(*carry)[:3])
    for _ in range(max(1, -(-a.advance // a.steps))):  # compile, then play ahead
        carry = run(carry)
    jax.block_until_ready(carry)
    t = time.perf_counter()
    carry = jax.block_until_ready(run(carry))
    untraced = (time.perf_counter() - t) / a.steps
    with tempfile.TemporaryDirectory() as trace_dir:
        jax.profiler.start_trace(trace_dir)
        for _ in range(a.calls):
            carry = jax.block_until_ready(run(carry))
        jax.profiler.stop_trace()
        ops = source_tables(run.lower(carry).compile().as_text())
        events, calls = op_events(trace_dir, ops)
    print(f"{a.opponent}, {a.envs} envs, {a.masks} masks, standard encoding, {MAP}, after "
          f"{max(1, -(-a.advance // a.steps)) * a.steps} steps; one warm "
          f"call without the profiler: {untraced * 1e3:.2f} ms per step "
          f"({a.envs / untraced:,.0f} steps/s)")
    print(report(events, ops, a.calls * a.steps, sum(calls), a.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
