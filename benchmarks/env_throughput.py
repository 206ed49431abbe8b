"""Env-step throughput of jaxrts against the gym-microrts 0.6.0 Java engine.

Both sides play the same kind of game: uniformly random GridNet rows (7 components per cell,
drawn in the component ranges 6,4,4,4,4,7,49, not masked) for every cell of each acting player;
the engine decodes and validates them exactly as Java's `JNIAI` does, so most rows become no-ops
or invalid actions and only the legal ones are played. Games auto-reset at game over or after
2000 cycles (gym's `max_steps`, passed to jaxrts as `max_cycles=2000` on both maps).

One "env step" below is one game advanced by one cycle (both players' actions issued, one
`cycle()`); steps/s = games x cycles per second. A gym self-play vec env counts each game twice
(one env per player), so gym's own "env steps/s" for a self-play row is twice the number here.

JAX side (`--jax-envs`, `--jax-capacity`): one jitted function runs a `lax.scan` of T cycles
(T = min(`--steps`, max(`--jax-min-steps`, `--jax-work` // num_envs))) over
`batching.vmap_games(game.step_and_reset)` of `num_envs` games (a `jax.vmap` with the engine's
named games axis, so its while loops run to the batch maximum without per-iteration carry
selects), drawing both players' rows inside the jit (one uint32 per cell, from the counter
hash `sampling.hash_bits` or, in the `-threefry` variant, `jax.random.bits`; decoded in mixed
radix by `sampling.rows_from_bits` into int8 rows). Each slot capacity is its own setting:
`cells` (`load_map(..., max_units=None)`, one slot per cell) and `economic`
(`max_units="economic"`, `maps.economic_capacity`: 118 instead of 256 slots on
basesWorkers16x16A, 56 instead of 64 on basesWorkers8x8A; exact whenever no player's resources
go negative, as with agent rows); `StepInfo.slot_overflow` is summed over the run and must be 0.
Each setting runs in a fresh subprocess so that its compile time and peak RSS are its own.
Reported: lower+compile time, the steady-state time of a warm call (median of at least
`--jax-repeats` calls, and at least `--jax-min-time` s of them, after one untimed call),
steps/s, the process's peak RSS (`resource.getrusage`), the compiled executable's
`memory_analysis()`, on a GPU the device allocator's peak, and the summed slot overflows.

Java side (`--java-envs`): the 0.6.0 jar through JPype, with gym's two vectorised clients, each
in self-play (`num_envs` games = 2*num_envs gym envs) and against `PassiveAI` (`num_envs` gym envs):
- `JNIGridnetVecClient` driven as `vec_env.MicroRTSGridModeVecEnv` does: `getMasks(0)` converted to
  numpy, the source-unit mask used to keep only the rows of cells holding an idle own unit, those
  rows (cell index prepended) packed into nested `JArray`s, `gameStep`, reward and done to numpy;
- `JNIGridnetSharedMemVecClient` driven as `MicroRTSGridModeSharedMemVecEnv` does: the rows written
  into the shared action buffer, `gameStep`, reward and done to numpy (`getMasks` is not called:
  random rows need no mask; the `shared+masks` variant adds the `getMasks(0)` call a masked
  policy makes).
The numpy generation of the rows is inside the timed loop. The observation is built in Java by
every `gameStep` (the clients always do it) but is not converted in Python for the
non-shared client (it is free in the shared buffer). The JVM's JIT is warmed up once on every
client kind and opponent, then each setting runs `--java-warmup` untimed steps and `--steps`
timed steps. A game-phase run (`--phase-envs` games, one whole episode timed in 4 windows) shows
how each engine's speed changes over a game.

    python benchmarks/env_throughput.py --quick --out /tmp/b.md   # smoke run (1-2 min)
    python benchmarks/env_throughput.py --out docs/BENCHMARKS.md  # full run (~10 min, 2 cores)
    bash benchmarks/gpu_suite.sh                                  # JAX only, GPU, big batches
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import resource
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))  # jaxrts from this checkout, installed or not
DEFAULT_MAPS = ("maps/8x8/basesWorkers8x8A.xml", "maps/16x16/basesWorkers16x16A.xml")
DEFAULT_JAX_ENVS = (1, 64, 256, 1024, 4096)
DEFAULT_JAVA_ENVS = (1, 16, 64, 256)
MAX_STEPS = 2000  # gym's max_steps; the JAX games get the same cycle limit
# The JAX settings' variants: the slot table's capacity (`load_map`'s `max_units`) and the
# generator of the random rows (`hash`: `sampling.hash_bits`, a counter hash, the counterpart of
# the numpy PCG64 stream the Java rows come from; `threefry`: `jax.random.bits`, Threefry-2x32,
# which costs more than the engine's step itself on CPU).
CAPACITIES = {"cells": (None, "hash"), "economic": ("economic", "hash"),
              "economic-threefry": ("economic", "threefry")}


# --------------------------------------------------------------------------------------------
# Machine and versions
# --------------------------------------------------------------------------------------------

def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def java_version() -> str:
    try:
        p = subprocess.run(["java", "-version"], capture_output=True, text=True, timeout=30)
        return (p.stderr or p.stdout).splitlines()[0].strip()
    except Exception as e:  # noqa: BLE001
        return f"unavailable ({e.__class__.__name__})"


def pkg_version(name: str) -> str:
    try:
        from importlib.metadata import version

        return version(name)
    except Exception:  # noqa: BLE001
        return "not installed"


def git_rev() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True,
                             text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return (rev + (" (with uncommitted changes)" if dirty else "")) if rev else "unknown"
    except Exception:  # noqa: BLE001
        return "unknown"


def peak_rss_mib() -> float:
    # ru_maxrss is in KiB on Linux.
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --------------------------------------------------------------------------------------------
# JAX worker (runs in its own process)
# --------------------------------------------------------------------------------------------

def jax_worker(map_path: str, num_envs: int, steps: int, repeats: int, seed: int,
               min_time: float = 1.0, phase_calls: int = 0, capacity: str = "cells") -> dict:
    """One JAX setting. With `phase_calls > 0`, time that many consecutive calls from the games'
    first cycle instead (the game-phase run) and report each call's rate. `capacity` is a key of
    `CAPACITIES` (the slot table's size, `load_map`'s `max_units`)."""
    t_import = time.perf_counter()
    import jax
    import jax.numpy as jnp

    from jaxrts.env import game
    from jaxrts.env.batching import vmap_games
    from jaxrts.env.maps import load_map
    from jaxrts.env.sampling import hash_bits, rows_from_bits
    from jaxrts.env.state import AgentRows

    max_units, rng = CAPACITIES[capacity]
    params = load_map(map_path, max_cycles=MAX_STEPS, max_units=max_units)
    cells = params.padded_height * params.padded_width
    dev = jax.devices()[0]
    step = vmap_games(game.step_and_reset, in_axes=(None, 0, 0, 0))
    init = vmap_games(lambda _: game.init(params))

    def run(params, states, key):
        def body(carry, _):
            states, key, counts = carry
            key, sub = jax.random.split(key)
            if rng == "hash":
                bits = hash_bits(jax.random.bits(sub, (), jnp.uint32), (2, num_envs, cells))
            else:
                bits = jax.random.bits(sub, (2, num_envs, cells), jnp.uint32)
            rows = rows_from_bits(bits)
            states, info = step(params, states, AgentRows(rows[0]), AgentRows(rows[1]))
            # Games ended, ended by game over, produces that found no free slot (game-cycles).
            counts = counts + jnp.stack([
                jnp.sum(info.terminated | info.truncated, dtype=jnp.int32),
                jnp.sum(info.terminated, dtype=jnp.int32),
                jnp.sum(info.slot_overflow, dtype=jnp.int32)])
            return (states, key, counts), None

        (states, key, counts), _ = jax.lax.scan(
            body, (states, key, jnp.zeros((3,), jnp.int32)), None, length=steps)
        return states, key, counts

    states = init(jnp.arange(num_envs))
    key = jax.random.PRNGKey(seed)
    jax.block_until_ready((params, states, key))
    setup_s = time.perf_counter() - t_import

    jitted = jax.jit(run, donate_argnums=(1,))
    t0 = time.perf_counter()
    lowered = jitted.lower(params, states, key)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()

    mem = {}
    try:
        ma = compiled.memory_analysis()
        if ma is not None:
            for field in ("temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes",
                          "alias_size_in_bytes", "generated_code_size_in_bytes"):
                v = getattr(ma, field, None)
                if v is not None:
                    mem[field] = int(v)
    except Exception as e:  # noqa: BLE001
        mem["error"] = f"{e.__class__.__name__}: {e}"

    ident = {"map": Path(map_path).stem, "num_envs": num_envs, "capacity": capacity,
             "num_slots": params.num_slots, "device": f"{dev.platform}:{dev.device_kind}"}
    if phase_calls > 0:
        # One untimed call on a throw-away batch (first execution), then fresh games.
        jax.block_until_ready(compiled(params, states, key))
        states = init(jnp.arange(num_envs))
        segments = []
        overflow = 0
        for i in range(phase_calls):
            t = time.perf_counter()
            states, key, counts = compiled(params, states, key)
            jax.block_until_ready((states, key, counts))
            segments.append({"from": i * steps, "to": (i + 1) * steps,
                             "steps_per_s": num_envs * steps / (time.perf_counter() - t)})
            overflow += int(counts[2])
        return dict(ident, side="jax-phase", segment_steps=steps, segments=segments,
                    slot_overflow=overflow)

    # First call: untimed (first execution allocates buffers, pages in code).
    t3 = time.perf_counter()
    states, key, counts = compiled(params, states, key)
    jax.block_until_ready((states, key, counts))
    first_call_s = time.perf_counter() - t3

    totals = [int(c) for c in counts]
    times = []
    while len(times) < max(1, repeats) or sum(times) < min_time:
        t = time.perf_counter()
        states, key, counts = compiled(params, states, key)
        jax.block_until_ready((states, key, counts))
        times.append(time.perf_counter() - t)
        totals = [a + int(c) for a, c in zip(totals, counts)]

    call_s = statistics.median(times)
    device_peak = None
    try:
        stats = dev.memory_stats()
        if stats and "peak_bytes_in_use" in stats:
            device_peak = int(stats["peak_bytes_in_use"])
    except Exception:  # noqa: BLE001
        pass
    return dict(
        ident, side="jax", steps=steps,
        repeats=len(times), setup_s=setup_s, lower_s=t1 - t0, compile_s=t2 - t1,
        first_call_s=first_call_s, call_s=call_s, call_s_min=min(times),
        call_s_max=max(times), steps_per_s=num_envs * steps / call_s,
        episodes_finished=totals[0], episodes_game_over=totals[1], slot_overflow=totals[2],
        cycles_per_game=steps * (1 + len(times)), peak_rss_mib=peak_rss_mib(),
        memory_analysis=mem, device_peak_bytes=device_peak, jax=jax.__version__,
    )


# --------------------------------------------------------------------------------------------
# Java worker (one process for every Java setting: one JVM, JIT warmed once)
# --------------------------------------------------------------------------------------------

class JavaEnv:
    """One vec client of the 0.6.0 jar, stepped with random rows as vec_env.py drives it."""

    def __init__(self, kind: str, opponent: str, num_games: int, map_path: str, root: Path,
                 seed: int, masks: bool = False):
        import jpype
        import numpy as np
        from jpype.types import JArray, JInt

        from ai.core import AI
        from ai.rewardfunction import (AttackRewardFunction, ProduceBuildingRewardFunction,
                                       ProduceCombatUnitRewardFunction, ProduceWorkerRewardFunction,
                                       ResourceGatherRewardFunction, RewardFunctionInterface,
                                       WinLossRewardFunction)
        from rts.units import UnitTypeTable

        from jaxrts.env.sampling import rows_from_bits_np

        self.np, self.JArray, self.JInt, self.jpype = np, JArray, JInt, jpype
        self.rows_from_bits_np = rows_from_bits_np
        self.kind, self.opponent, self.masks = kind, opponent, masks
        self.rng = np.random.default_rng(seed)
        import xml.etree.ElementTree as ET

        xml_root = ET.parse(root / map_path).getroot()
        self.h, self.w = int(xml_root.get("height")), int(xml_root.get("width"))
        self.cells = self.h * self.w
        utt = UnitTypeTable()
        rfs = JArray(RewardFunctionInterface)([
            WinLossRewardFunction(), ResourceGatherRewardFunction(), ProduceWorkerRewardFunction(),
            ProduceBuildingRewardFunction(), AttackRewardFunction(),
            ProduceCombatUnitRewardFunction()])
        if opponent == "selfplay":
            n_self, n_bot, ais = 2 * num_games, 0, []
        else:
            from ai import PassiveAI

            n_self, n_bot, ais = 0, num_games, [PassiveAI() for _ in range(num_games)]
        self.num_envs = n_self + n_bot
        self.zeros = [0] * self.num_envs
        if kind == "vec":
            from ts import JNIGridnetVecClient

            self.client = JNIGridnetVecClient(n_self, n_bot, MAX_STEPS, rfs, str(root),
                                              [map_path] * self.num_envs, JArray(AI)(ais), utt,
                                              False)
            self.source_idx = np.tile(np.arange(self.cells), (self.num_envs, 1))[..., None]
            self.bits_shape = (self.num_envs, self.cells)
        elif kind == "shared":
            from java.nio import ByteOrder
            from jpype.nio import convertToDirectBuffer
            from rts import GameState
            from ts import JNIGridnetSharedMemVecClient

            self._keep = []

            def buffer(nints):
                c = bytearray(nints * 4)
                self._keep.append(c)
                jb = convertToDirectBuffer(c).order(ByteOrder.nativeOrder()).asIntBuffer()
                return jb, np.asarray(jb, order="C")

            planes = int(GameState.numFeaturePlanes)
            dims = [6, 4, 4, 4, 4, len(utt.getUnitTypes()), (utt.getMaxAttackRange() * 2 + 1) ** 2]
            obs_j, obs_np = buffer(self.num_envs * self.cells * planes)
            mask_j, mask_np = buffer(self.num_envs * self.cells * sum(dims))
            act_j, act_np = buffer(self.num_envs * self.cells * len(dims))
            self.obs = obs_np.reshape(self.num_envs, self.h, self.w, planes)
            self.action_mask = mask_np.reshape(self.num_envs, self.cells, sum(dims))
            self.actions = act_np.reshape(self.num_envs, self.cells, len(dims))
            self.client = JNIGridnetSharedMemVecClient(n_self, n_bot, MAX_STEPS, rfs, str(root),
                                                       map_path, JArray(AI)(ais), utt, False,
                                                       obs_j, mask_j, act_j, 0)
            self.bits_shape = (self.num_envs, self.cells)
        else:
            raise ValueError(kind)
        self.client.reset(self.zeros)
        self.episodes = self.game_overs = 0

    def _bits(self):
        return self.rng.integers(0, 2 ** 32, size=self.bits_shape, dtype=self.np.uint32)

    def step(self):
        np, JArray, JInt = self.np, self.JArray, self.JInt
        if self.kind == "vec":
            # vec_env.get_action_mask
            action_mask = np.array(self.client.getMasks(0))
            source_unit_mask = action_mask[:, :, :, 0].reshape(self.num_envs, -1)
            _ = action_mask[:, :, :, 1:].reshape(self.num_envs, self.cells, -1)
            # vec_env.step_async
            actions = self.rows_from_bits_np(self._bits())
            actions = np.concatenate((self.source_idx, actions), 2)
            actions = actions[np.where(source_unit_mask == 1)]
            counts = source_unit_mask.sum(1)
            java_actions = [None] * len(counts)
            idx = 0
            for env, count in enumerate(counts):
                rows = [None] * count
                for i in range(count):
                    rows[i] = JArray(JInt)(actions[idx])
                    idx += 1
                java_actions[env] = JArray(JArray(JInt))(rows)
            java_actions = JArray(JArray(JArray(JInt)))(java_actions)
            # vec_env.step_wait (without converting the observation)
            responses = self.client.gameStep(java_actions, self.zeros)
        else:
            if self.masks:
                self.client.getMasks(0)
            self.rows_from_bits_np(self._bits(), out=self.actions)
            responses = self.client.gameStep(self.zeros)
        reward, done = np.array(responses.reward), np.array(responses.done)
        # Games that ended (a self-play pair resets together: count player 0's env only);
        # WinLoss is +-1 at game over and 0 when the step limit ends the game.
        ended = done[::2, 0] if self.opponent == "selfplay" else done[:, 0]
        win_loss = reward[::2, 0] if self.opponent == "selfplay" else reward[:, 0]
        self.episodes += int(ended.sum())
        self.game_overs += int((ended & (win_loss != 0)).sum())
        return reward, done

    def close(self):
        try:
            self.client.close()
        except Exception:  # noqa: BLE001
            pass


def java_settings(maps, envs, kinds):
    for map_path in maps:
        for kind, masks in kinds:
            for opponent in ("selfplay", "passive"):
                for n in envs:
                    yield map_path, kind, masks, opponent, n


def java_worker(maps, envs, steps, warmup, jit_warmup, kinds, seed, emit, phase_envs=0,
                phase_steps=0) -> None:
    # The row decoder lives in a jax module: importing it loads jax (and its CPU client) into
    # this process too; its RSS before the JVM starts is reported with the warm-up.
    from jaxrts.env.sampling import rows_from_bits_np  # noqa: F401
    from jaxrts.validation.java import start_jvm

    rss_before_jvm = peak_rss_mib()
    root = start_jvm()
    import jpype

    # Silence Java's stdout (some bots print); keep stderr.
    System = jpype.JClass("java.lang.System")
    PrintStream = jpype.JClass("java.io.PrintStream")
    System.setOut(PrintStream(jpype.JClass("java.io.OutputStream").nullOutputStream()))
    Runtime = jpype.JClass("java.lang.Runtime").getRuntime()

    # JIT warm-up: 16 games of every client kind and opponent (self-play and bot envs run
    # different Java classes) on every map.
    t0 = time.perf_counter()
    for kind, masks in dict.fromkeys(kinds):
        for opponent in ("selfplay", "passive"):
            for map_path in maps:
                env = JavaEnv(kind, opponent, 16, map_path, root, seed, masks)
                for _ in range(jit_warmup):
                    env.step()
                env.close()
    emit({"side": "java-warmup", "seconds": time.perf_counter() - t0, "steps": jit_warmup,
          "rss_before_jvm_mib": rss_before_jvm})

    for map_path, kind, masks, opponent, n in java_settings(maps, envs, kinds):
        rec = {"side": "java", "map": Path(map_path).stem, "client": kind, "masks": masks,
               "opponent": opponent, "num_envs": n, "steps": steps, "warmup": warmup}
        try:
            t = time.perf_counter()
            env = JavaEnv(kind, opponent, n, map_path, root, seed, masks)
            rec["setup_s"] = time.perf_counter() - t
            rec["gym_envs"] = env.num_envs
            for _ in range(warmup):
                env.step()
            env.episodes = env.game_overs = 0
            t = time.perf_counter()
            for _ in range(steps):
                env.step()
            elapsed = time.perf_counter() - t
            rec.update(elapsed_s=elapsed, step_ms=1000 * elapsed / steps,
                       steps_per_s=n * steps / elapsed, episodes_finished=env.episodes,
                       episodes_game_over=env.game_overs)
            env.close()
        except Exception as e:  # noqa: BLE001
            rec["error"] = f"{e.__class__.__name__}: {e}"
        rec["peak_rss_mib"] = peak_rss_mib()
        rec["jvm_heap_used_mib"] = (Runtime.totalMemory() - Runtime.freeMemory()) / 2 ** 20
        emit(rec)
        # Let the next client start from a collected heap.
        System.gc()

    # Game-phase dependence: the Java cost grows with the number of units, so time one whole
    # episode (the games of one client start together) in segments.
    if phase_envs > 0 and phase_steps > 0:
        seg_len = max(1, phase_steps // 4)
        for map_path in maps:
            for kind, masks in kinds:
                rec = {"side": "java-phase", "map": Path(map_path).stem, "client": kind,
                       "masks": masks, "opponent": "selfplay", "num_envs": phase_envs,
                       "segment_steps": seg_len, "segments": []}
                try:
                    env = JavaEnv(kind, "selfplay", phase_envs, map_path, root, seed, masks)
                    for start in range(0, phase_steps, seg_len):
                        n_seg = min(seg_len, phase_steps - start)
                        t = time.perf_counter()
                        for _ in range(n_seg):
                            env.step()
                        el = time.perf_counter() - t
                        rec["segments"].append({"from": start, "to": start + n_seg,
                                                "steps_per_s": phase_envs * n_seg / el})
                    rec["episodes_finished"] = env.episodes
                    env.close()
                except Exception as e:  # noqa: BLE001
                    rec["error"] = f"{e.__class__.__name__}: {e}"
                emit(rec)
                System.gc()


# --------------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------------

def run_subprocess(argv, timeout, log):
    """Run this script as a worker; returns the JSON records it printed (lines starting '@@')."""
    cmd = [sys.executable, str(Path(__file__).resolve())] + argv
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    records = []
    try:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    except OSError as e:
        return [{"error": f"could not start worker: {e}"}]
    deadline = time.monotonic() + timeout
    import selectors
    import threading

    err_lines = []

    def drain_err():
        for line in proc.stderr:
            err_lines.append(line)

    th = threading.Thread(target=drain_err, daemon=True)
    th.start()
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    timed_out = False
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            timed_out = True
            proc.kill()
            break
        if not sel.select(timeout=min(remaining, 5.0)):
            if proc.poll() is not None:
                break
            continue
        line = proc.stdout.readline()
        if not line:
            break
        if line.startswith("@@"):
            rec = json.loads(line[2:])
            records.append(rec)
            log(rec)
    proc.wait()
    th.join(timeout=5)
    if timed_out or proc.returncode != 0:
        tail = "".join(err_lines[-15:]).strip()
        what = f"timed out after {timeout:.0f}s" if timed_out else f"exit code {proc.returncode}"
        records.append({"error": what, "stderr_tail": tail[-2000:]})
    return records


def fmt_rate(x):
    if x is None:
        return "–"
    if x >= 1e6:
        return f"{x / 1e6:.2f}M"
    if x >= 1e4:
        return f"{x / 1e3:.0f}k"
    if x >= 1e3:
        return f"{x / 1e3:.1f}k"
    return f"{x:.0f}"


def fmt_bytes(b):
    if b is None:
        return "–"
    if b >= 2 ** 30:
        return f"{b / 2 ** 30:.2f} GiB"
    return f"{b / 2 ** 20:.1f} MiB"


def short_error(rec):
    err = rec.get("error", "")
    tail = rec.get("stderr_tail", "")
    if err.startswith("skipped"):
        return "skipped (time budget)"
    for key in ("RESOURCE_EXHAUSTED", "Out of memory", "MemoryError", "Killed"):
        if key in tail or key in err:
            return f"failed: {key}"
    return f"failed: {err}"[:80]


CLIENT_LABEL = {
    ("vec", False): "JNIGridnetVecClient",
    ("shared", False): "JNIGridnetSharedMemVecClient",
    ("shared", True): "JNIGridnetSharedMemVecClient + getMasks",
}
OPP_LABEL = {"selfplay": "self-play", "passive": "vs PassiveAI"}


def ok(r):
    return "error" not in r and "steps_per_s" in r


def cap_of(r) -> str:
    return r.get("capacity", "cells")


def write_report(path: Path, header: dict, jax_recs, jax_phase, java_recs, java_extra,
                 args_cmd, maps, title: str, total_s: float):
    L = []
    add = L.append
    wu = java_extra.get("warmup")
    caps = list(dict.fromkeys(cap_of(r) for r in jax_recs + jax_phase))

    def slots(stem, c):
        return next((r["num_slots"] for r in jax_recs + jax_phase
                     if r.get("map") == stem and cap_of(r) == c and "num_slots" in r), None)

    def jax_label(stem, c, first=False):
        n = slots(stem, c)
        return f"N={'?' if n is None else n}{' slots' if first else ''}, {c}"

    overflowed = [r for r in jax_recs + jax_phase if r.get("slot_overflow")]
    add(f"# {title}")
    add("")
    add(f"Generated by `benchmarks/env_throughput.py` on {header['date']} in "
        f"{total_s / 60:.1f} min of wall time, with (from the repository root):")
    add("")
    add(f"    {args_cmd}")
    add("")
    if overflowed:
        add("> **WARNING: SLOT OVERFLOW.** A produce found no free slot and created nothing "
            "(`StepInfo.slot_overflow`, counted in game-cycles) in: " + "; ".join(
                f"{r['map']} {cap_of(r)} ({r.get('num_slots', '?')} slots) "
                f"num_envs={r['num_envs']}"
                + (" (game-phase run)" if r.get("side") == "jax-phase" else "")
                + f": {r['slot_overflow']}" for r in overflowed)
            + ". Those games did not follow the Java rules. This must not happen with agent "
            "rows (see `maps.economic_capacity`): it is a bug, and these rows' numbers are not "
            "valid.")
        add("")
    add("## Machine and versions")
    add("")
    add(f"- CPU: {header['cpu']}, {header['cores']} logical cores (`os.cpu_count()`); load "
        f"average {header['load']} at the start, {header.get('load_end', '?')} at the end "
        "(1, 5, 15 min; other jobs may share the machine)")
    if header.get("jax_device"):
        add(f"- JAX device: {header['jax_device']}")
    add(f"- Python {header['python']}, jax {header['jax']}, jaxlib {header['jaxlib']}, numpy "
        f"{header['numpy']}" + (f", jpype1 {header['jpype']}" if java_recs else ""))
    if java_recs:
        add(f"- Java: {header['java']}; the gym-microrts 0.6.0 sdist's `microrts.jar`")
    add(f"- jaxrts commit {header['git']}")
    add("")
    add("## What is measured")
    add("")
    add("Every row plays games fed uniformly random GridNet rows (7 components per cell, drawn in "
        "the ranges 6,4,4,4,4,7,49, not masked) for each acting player; both engines decode and "
        "validate them the same way (most rows become no-ops or invalid actions, so units "
        "mostly stand, and most games run to the cycle limit). Games auto-reset at game over or "
        f"after {MAX_STEPS} cycles (gym's `max_steps`; jaxrts gets `max_cycles={MAX_STEPS}`). "
        "**steps/s = games x cycles per second**: one step is one game advanced one cycle with "
        "both players' actions issued. `num_envs` is the number of concurrent games; a gym "
        "self-play vec env holds two gym envs per game (one per player), so gym's own env-step "
        "count for a self-play row is twice the number here.")
    add("")
    add("- **JAX, self-play**: one jitted function = `lax.scan` of T cycles over "
        "`vmap_games(game.step_and_reset)` of `num_envs` games (`jaxrts.env.batching."
        "vmap_games`: a `jax.vmap` with the engine's named games axis, over which the engine's "
        "while loops take their trip count, so every game's loops run to the batch's largest "
        "count, masked, without the per-iteration carry selects of a plain `vmap`), both "
        "players' rows drawn inside the jit (one uint32 per cell, decoded in mixed radix by "
        "`jaxrts.env.sampling.rows_from_bits` into int8 rows; the uint32s come from "
        "`sampling.hash_bits`, a counter hash seeded by one `jax.random.bits` per step, except "
        "in the `-threefry` variant, which draws every one with `jax.random.bits`). steps/s = num_envs x T "
        "/ median wall time of the timed warm calls (after one untimed call; at least "
        "`--jax-repeats` calls and at least `--jax-min-time` seconds of them). It advances the "
        "game state only: no observation, action mask or reward is computed (the `StepInfo` "
        "that rewards would be computed from is produced). Each setting runs in a fresh "
        "process; compile = `jit(...).lower()` + `.compile()`.")
    add("- **JAX slot capacity** (`--jax-capacity`; each its own column and rows): the size N "
        "of the engine's unit table, which every cycle works through in full. `cells`: "
        "`load_map(..., max_units=None)`, the default, one slot per cell (N = 64 on 8x8, 256 on "
        "16x16), which can never overflow. `economic`: `load_map(..., max_units=\"economic\")`, "
        "N = `maps.economic_capacity` (units at the start + every resource a player can ever "
        "spend / the cheapest unit's cost, capped by the cells), exact whenever no player's "
        "resources go negative, which holds for agent rows (the decoder and validity keep each "
        "player's pending produce costs within its resources) and for cost-checking bots. A "
        "produce that finds no free slot would raise `StepInfo.slot_overflow` and create "
        "nothing; the details tables sum it over every cycle a row ran (untimed call "
        "included), and it must be 0. `economic-threefry`: the economic table with the rows' "
        "bits drawn by Threefry-2x32 (`jax.random.bits`), which on CPU costs more than the "
        "engine's step; the Java rows come from numpy's PCG64, the counterpart of the hash.")
    if java_recs:
        add("- **Java `JNIGridnetVecClient`**: the loop of gym's `MicroRTSGridModeVecEnv`: "
            "`getMasks(0)` converted to numpy, the rows of the cells whose source-unit mask is 1 "
            "(cell index prepended) packed into nested `JArray`s, `gameStep`, reward and done to "
            "numpy. Inside `gameStep` Java also builds each env's observation and evaluates the 6 "
            "reward functions; the observation is not converted on the Python side.")
        add("- **Java `JNIGridnetSharedMemVecClient`** (Java threads = 0, as gym sets it): the "
            "loop of `MicroRTSGridModeSharedMemVecEnv`: rows for every cell written into the "
            "shared action buffer, `gameStep` (Java writes the one-hot observation into the "
            "shared buffer and evaluates the 6 reward functions), reward and done to numpy. "
            "Random rows need no mask, so `getMasks` is not called; the `+ getMasks` columns "
            "add the `getMasks(0)` call a masked policy makes every step (Java writes all masks "
            "into the shared buffer).")
        add("- Java self-play: `num_selfplay_envs = 2 x num_envs`, both players random. vs "
            "PassiveAI: `num_bot_envs = num_envs`, player 0 random, player 1 `PassiveAI` (issues "
            "nothing; only one player's rows are decoded, so these rows are cheaper than self-play "
            "and not like-for-like with the JAX rows). The numpy generation of the rows "
            "(`jaxrts.env.sampling.rows_from_bits_np`) is inside the timed loop; per-step wall "
            "time includes all the Python work.")
    if wu:
        add(f"- Java timing: the JVM's JIT is warmed up once ({wu['steps']} steps of 16 games per "
            f"client kind, opponent and map, {wu['seconds']:.0f} s); each setting then builds a "
            "fresh client, runs its own untimed warm-up steps and times a fixed number of "
            "steps (both in the detail table). All Java rows run in one process, one thread "
            "driving Java (JAX's XLA CPU backend uses every core).")
        add("- The Java cost grows with the number of units on the board, so a Java row "
            "depends on the window of cycles it times (the game-phase table shows a whole "
            "episode).")
    add("- The JAX engine works on fixed-size arrays (every slot, every cycle); only its while "
        "loops' trip counts (the largest over the batch, through `vmap_games`' named axis) "
        "follow the state. The timed calls of a JAX row cover the cycles after its first T (all "
        "games of a row start together); the game-phase table times a whole episode.")
    rss_java = ""
    if java_recs:
        rss_java = ("; one process for all Java rows (JVM + Python), so that value is cumulative"
                    + (f", and it includes the {wu['rss_before_jvm_mib']:.0f} MiB the process "
                       "held before the JVM started (Python, numpy and jax, which the row "
                       "decoder's module imports)" if wu and wu.get("rss_before_jvm_mib")
                       else ""))
    add("- Peak RSS: `resource.getrusage(RUSAGE_SELF).ru_maxrss` of the process that ran the "
        "row (host memory): a fresh process per JAX row" + rss_java + ". XLA temp / "
        "args: the compiled executable's `memory_analysis()` (scratch and argument bytes, on "
        "the device). Device peak: the device allocator's `peak_bytes_in_use` (GPU only).")
    add("- Noise: other jobs may run on the machine, and their load changes during a run (see "
        "the load averages above), so single rows can be off by tens of percent; read the "
        "tables for orders of magnitude and trends, and rerun before trusting a small "
        "difference.")
    add("")

    java_cols = []
    for kind, masks in (("vec", False), ("shared", False), ("shared", True)):
        for opp in ("selfplay", "passive"):
            if any(r.get("client") == kind and r.get("masks") == masks and
                   r.get("opponent") == opp for r in java_recs):
                java_cols.append((kind, masks, opp))
    best = {}
    for m in maps:
        stem = Path(m).stem
        jr = {(r["num_envs"], cap_of(r)): r for r in jax_recs if r.get("map") == stem}
        jcaps = [c for c in caps if any(k[1] == c for k in jr)]
        vr = [r for r in java_recs if r.get("map") == stem]
        if not jr and not vr:
            continue
        add(f"## {stem}")
        add("")
        add("Steps/s (games x cycles per second) for every setting; `–`: not run. JAX columns: "
            "N = the slot table's capacity.")
        add("")
        cols = [f"JAX self-play ({jax_label(stem, c, i == 0)})" for i, c in enumerate(jcaps)] + [
            f"Java {CLIENT_LABEL[(k, mk)]} {OPP_LABEL[o]}" for k, mk, o in java_cols]
        add("| num_envs (games) | " + " | ".join(cols) + " |")
        add("|---:|" + "---:|" * len(cols))
        envs = sorted({k[0] for k in jr} | {r["num_envs"] for r in vr})
        b = best.setdefault(stem, {})
        for n in envs:
            cells = []
            for c in jcaps:
                r = jr.get((n, c))
                cells.append("–" if r is None else (fmt_rate(r["steps_per_s"]) if ok(r)
                                                    else short_error(r)))
                if r is not None and ok(r) and r["steps_per_s"] > b.get(("jax", c), (0,))[0]:
                    b[("jax", c)] = (r["steps_per_s"], f"num_envs={n}")
            for k, mk, o in java_cols:
                r = next((r for r in vr if r["num_envs"] == n and r["client"] == k and
                          r["masks"] == mk and r["opponent"] == o), None)
                cells.append("–" if r is None else (fmt_rate(r["steps_per_s"]) if ok(r)
                                                    else short_error(r)))
                if r is not None and ok(r):
                    key = "java_self" if o == "selfplay" else "java_any"
                    label = f"{CLIENT_LABEL[(k, mk)]} {OPP_LABEL[o]}, num_envs={n}"
                    for kk in {key, "java_any"}:
                        if r["steps_per_s"] > b.get(kk, (0,))[0]:
                            b[kk] = (r["steps_per_s"], label)
            add(f"| {n} | " + " | ".join(cells) + " |")
        add("")
        if jr:
            add(f"JAX details ({stem}):")
            add("")
            add("| num_envs | capacity | slots | T | steps/s | warm call (median; min–max) | "
                "lower + compile | first call | peak RSS | XLA temp | XLA args | device peak | "
                "cycles per game | games ended (by game over) | slot overflows |")
            add("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
            for n, c in sorted(jr, key=lambda k: (k[0], caps.index(k[1]))):
                r = jr[(n, c)]
                head = f"| {n} | {c} | {r.get('num_slots', slots(stem, c) or '?')} |"
                if not ok(r):
                    add(f"{head} {r.get('steps', '')} | {short_error(r)} |" + " |" * 10)
                    continue
                mem = r.get("memory_analysis") or {}
                ov = r.get("slot_overflow")
                ov = "?" if ov is None else (f"**{ov} (WARNING)**" if ov else "0")
                add(f"{head} {r['steps']} | {fmt_rate(r['steps_per_s'])} | {r['call_s']:.3f} s "
                    f"(x{r['repeats']}; {r['call_s_min']:.3f}–{r['call_s_max']:.3f}) | "
                    f"{r['lower_s']:.1f} + {r['compile_s']:.1f} s | {r['first_call_s']:.2f} s | "
                    f"{r['peak_rss_mib']:.0f} MiB | {fmt_bytes(mem.get('temp_size_in_bytes'))} | "
                    f"{fmt_bytes(mem.get('argument_size_in_bytes'))} | "
                    f"{fmt_bytes(r.get('device_peak_bytes'))} | {r['cycles_per_game']} | "
                    f"{r['episodes_finished']} ({r['episodes_game_over']}) | {ov} |")
            add("")
            bad = [r for r in jr.values() if r.get("slot_overflow")]
            if bad:
                add(f"**WARNING: slot overflow in {len(bad)} JAX row(s) above: those games lost "
                    "produces for want of a free slot and did not follow the Java rules.**")
                add("")
        if vr:
            add(f"Java details ({stem}):")
            add("")
            add("| client | opponent | num_envs (games) | gym envs | steps/s | ms per step | "
                "warm-up + timed steps | games ended in the timed steps (by game over) | "
                "process peak RSS |")
            add("|---|---|---:|---:|---:|---:|---:|---:|---:|")
            for r in vr:
                head = (f"| {CLIENT_LABEL[(r['client'], r['masks'])]} | "
                        f"{OPP_LABEL[r['opponent']]} | {r['num_envs']} | {r.get('gym_envs', '')} |")
                if not ok(r):
                    add(f"{head} {short_error(r)} | | | | |")
                    continue
                add(f"{head} {fmt_rate(r['steps_per_s'])} | {r['step_ms']:.2f} | "
                    f"{r['warmup']} + {r['steps']} | {r['episodes_finished']} "
                    f"({r['episodes_game_over']}) | "
                    f"{r['peak_rss_mib']:.0f} MiB |")
            add("")
        ph = [r for r in jax_phase + java_extra.get("phase", []) if r.get("map") == stem]
        if ph:
            segs = max((r.get("segments", []) for r in ph), key=len)
            add(f"Game-phase dependence ({stem}, self-play, {ph[0]['num_envs']} games started "
                "together at cycle 0, steps/s in each window of cycles; JAX: one compiled call "
                "per window, compile excluded; Java: a fresh client after the JIT warm-up):")
            add("")
            add("| engine | " + " | ".join(f"cycles {sg['from']}–{sg['to']}" for sg in segs)
                + " |")
            add("|---|" + "---:|" * len(segs))
            for r in ph:
                vals = [fmt_rate(sg["steps_per_s"]) for sg in r.get("segments", [])]
                vals += [short_error(r) if "error" in r else "–"] * (len(segs) - len(vals))
                if r["side"] == "jax-phase":
                    name = f"JAX ({jax_label(stem, cap_of(r))})"
                    if r.get("slot_overflow"):
                        name += f" **{r['slot_overflow']} slot overflows (WARNING)**"
                else:
                    name = f"Java {CLIENT_LABEL[(r['client'], r['masks'])]}"
                add(f"| {name} | " + " | ".join(vals) + " |")
            add("")

    cell = lambda v: f"{fmt_rate(v[0])} ({v[1]})" if v else "–"  # noqa: E731
    ratio = lambda a, c: f"{a[0] / c[0]:.2f}x" if a and c else "–"  # noqa: E731
    if any(best.values()) and not java_recs:
        add("## Best setting per map")
        add("")
        add("The best JAX row of each slot capacity.")
        add("")
        add("| map | capacity (slots) | JAX best |")
        add("|---|---|---|")
        for m in maps:
            stem = Path(m).stem
            for c in caps:
                v = best.get(stem, {}).get(("jax", c))
                add(f"| {stem} | {c} ({slots(stem, c) or '?'}) | "
                    + (f"{fmt_rate(v[0])} steps/s ({v[1]})" if v else "–") + " |")
        add("")
    if any(best.values()) and java_recs:
        add("## Best settings and ratio")
        add("")
        add("Each side's best row per map, JAX once per slot capacity (each capacity's best "
            "setting, with its own ratios). The like-for-like ratio is JAX self-play over Java "
            "self-play (both players' random rows decoded and issued); the last column uses "
            "Java's best row of any kind, including vs PassiveAI where only one player acts.")
        add("")
        add("| map | JAX capacity (slots) | JAX best | Java best self-play | JAX / Java "
            "(self-play) | Java best (any) | JAX / Java (any) |")
        add("|---|---|---|---|---:|---|---:|")
        for m in maps:
            stem = Path(m).stem
            b = best.get(stem, {})
            js, ja = b.get("java_self"), b.get("java_any")
            for c in caps or ["–"]:
                jx = b.get(("jax", c))
                add(f"| {stem} | {c} ({slots(stem, c) or '?'}) | {cell(jx)} | {cell(js)} | "
                    f"{ratio(jx, js)} | {cell(ja)} | {ratio(jx, ja)} |")
        add("")
    failures = [r for r in jax_recs + java_recs + java_extra.get("errors", [])
                + java_extra.get("phase", []) if "error" in r]
    if failures:
        add("## Failed or skipped settings")
        add("")
        for r in failures:
            what = {k: r.get(k) for k in ("side", "map", "capacity", "client", "opponent",
                                          "num_envs")
                    if r.get(k) is not None}
            add(f"- {what}: {r.get('error')}")
            last = (r.get("stderr_tail") or "").strip().splitlines()[-1:]
            if last:
                add(f"  (last stderr line: `{last[0][:300]}`)")
        add("")
    if java_recs:
        add("GPU numbers (JAX only, batches up to 65536 games): `bash benchmarks/gpu_suite.sh` "
            "writes `docs/BENCHMARKS_GPU.md` (or `$OUT/BENCHMARKS_GPU.md`).")
        add("")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(L) + "\n")


def parse_ints(s: str):
    return tuple(int(x) for x in s.replace(" ", "").split(",") if x)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="tiny smoke run (small batches, few steps); overrides the size defaults")
    p.add_argument("--out", default=None, help="markdown report to write (default: none, "
                   "print the records only); e.g. docs/BENCHMARKS.md")
    p.add_argument("--json", default=None, help="also write the raw records as JSON here")
    side = p.add_mutually_exclusive_group()
    side.add_argument("--jax-only", action="store_true", help="skip the Java rows")
    side.add_argument("--java-only", action="store_true", help="skip the JAX rows")
    p.add_argument("--maps", default=",".join(DEFAULT_MAPS),
                   help="comma-separated map paths (relative to maps/' parent, as in the sdist)")
    p.add_argument("--jax-envs", default=None, help="comma-separated num_envs for JAX "
                   f"(default {','.join(map(str, DEFAULT_JAX_ENVS))})")
    p.add_argument("--java-envs", default=None, help="comma-separated num_envs (games) for Java "
                   f"(default {','.join(map(str, DEFAULT_JAVA_ENVS))})")
    p.add_argument("--steps", type=int, default=None,
                   help="Java: timed steps per setting; JAX: the most cycles per jitted call "
                   "(default 500; --quick 20)")
    p.add_argument("--jax-work", type=int, default=None,
                   help="JAX: env steps per jitted call; the scan length is T = min(--steps, "
                   "max(--jax-min-steps, jax_work // num_envs)) (default 100000; --quick 2000)")
    p.add_argument("--jax-min-steps", type=int, default=10, help="JAX: the least T")
    p.add_argument("--jax-capacity", default=",".join(CAPACITIES),
                   help="JAX: comma-separated slot capacities, each run as its own setting: "
                   "cells (load_map(..., max_units=None), one slot per cell), economic "
                   "(max_units='economic', maps.economic_capacity), economic-threefry (the "
                   "economic table, rows' bits from jax.random.bits instead of the counter "
                   "hash sampling.hash_bits) (default %(default)s)")
    p.add_argument("--jax-repeats", type=int, default=3,
                   help="JAX: timed warm calls per setting (after one untimed call)")
    p.add_argument("--jax-min-time", type=float, default=1.0,
                   help="JAX: keep making timed calls until they add up to this many seconds")
    p.add_argument("--jax-timeout", type=float, default=900, help="JAX: seconds per setting")
    p.add_argument("--interleave", action="store_true",
                   help="JAX: run the settings num_envs-major (each num_envs on every map, in "
                   "the order given) instead of map-major; with --budget-s, list the most "
                   "wanted num_envs first")
    p.add_argument("--budget-s", type=float, default=None,
                   help="JAX: skip the settings not started within this many seconds of the "
                   "start, and cut a running one off at the budget's end (+60 s)")
    p.add_argument("--java-warmup", type=int, default=None,
                   help="Java: untimed steps per setting before timing (default 100; --quick 10)")
    p.add_argument("--java-jit-warmup", type=int, default=None,
                   help="Java: steps of the one-off JIT warm-up (16 games per client kind, "
                   "opponent and map) (default 300; --quick 30)")
    p.add_argument("--java-clients", default="vec,shared,shared+masks",
                   help="Java client variants: vec, shared, shared+masks")
    p.add_argument("--phase-envs", type=int, default=16,
                   help="games of the game-phase runs (JAX and each Java client: one fresh batch "
                   "of self-play games timed from cycle 0 in 4 windows; 0 to skip)")
    p.add_argument("--phase-steps", type=int, default=None,
                   help=f"cycles of the game-phase runs (default {MAX_STEPS}, one whole episode; "
                   "--quick 100)")
    p.add_argument("--title", default="Env throughput: jaxrts vs the Java engine")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--_worker", choices=("jax", "java"), help=argparse.SUPPRESS)
    p.add_argument("--_num-envs", type=int, help=argparse.SUPPRESS)
    p.add_argument("--_jax-steps", type=int, help=argparse.SUPPRESS)
    p.add_argument("--_phase-calls", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--_capacity", default="cells", choices=tuple(CAPACITIES),
                   help=argparse.SUPPRESS)
    args = p.parse_args(argv)

    maps = tuple(m for m in args.maps.split(",") if m)
    q = args.quick
    steps = args.steps if args.steps is not None else (20 if q else 500)
    jax_work = args.jax_work if args.jax_work is not None else (2000 if q else 100_000)
    jax_envs = parse_ints(args.jax_envs) if args.jax_envs else ((1, 64) if q else DEFAULT_JAX_ENVS)
    java_envs = (parse_ints(args.java_envs) if args.java_envs
                 else ((1, 16) if q else DEFAULT_JAVA_ENVS))
    java_warmup = args.java_warmup if args.java_warmup is not None else (10 if q else 100)
    jit_warmup = args.java_jit_warmup if args.java_jit_warmup is not None else (30 if q else 300)
    phase_steps = args.phase_steps if args.phase_steps is not None else (100 if q else MAX_STEPS)
    kinds = []
    for k in args.java_clients.split(","):
        k = k.strip()
        if k == "vec":
            kinds.append(("vec", False))
        elif k == "shared":
            kinds.append(("shared", False))
        elif k == "shared+masks":
            kinds.append(("shared", True))
        elif k:
            p.error(f"unknown Java client {k!r}")
    capacities = tuple(dict.fromkeys(c.strip() for c in args.jax_capacity.split(",")
                                     if c.strip()))
    for c in capacities:
        if c not in CAPACITIES:
            p.error(f"unknown --jax-capacity {c!r} (choose from {', '.join(CAPACITIES)})")
    if not capacities:
        p.error("--jax-capacity: give at least one capacity")
    if any(n < 1 for n in jax_envs + java_envs) or steps < 1:
        p.error("num_envs and --steps must be >= 1")

    def emit(rec):
        print("@@" + json.dumps(rec), flush=True)

    if args._worker == "jax":
        emit(jax_worker(maps[0], args._num_envs, args._jax_steps, args.jax_repeats, args.seed,
                        args.jax_min_time, args._phase_calls, args._capacity))
        return 0
    if args._worker == "java":
        java_worker(maps, java_envs, steps, java_warmup, jit_warmup, kinds, args.seed, emit,
                    args.phase_envs, phase_steps)
        return 0

    t_start = time.monotonic()
    cmd = "python " + " ".join(shlex.quote(a) for a in
                               ([str(Path(sys.argv[0]))] + (argv if argv is not None
                                                            else sys.argv[1:])))
    header = {
        "date": _dt.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "cpu": cpu_model(), "cores": os.cpu_count(),
        "load": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "python": platform.python_version(), "jax": pkg_version("jax"),
        "jaxlib": pkg_version("jaxlib"), "numpy": pkg_version("numpy"),
        "jpype": pkg_version("jpype1"), "java": "", "git": git_rev(),
    }

    def log(rec):
        show = {k: v for k, v in rec.items() if k not in ("stderr_tail", "memory_analysis")}
        for k, v in show.items():
            if isinstance(v, float):
                show[k] = round(v, 4)
        print(json.dumps(show), file=sys.stderr, flush=True)

    for extra in ("jax-cuda12-plugin", "jax-cuda13-plugin"):
        if pkg_version(extra) != "not installed":
            header["jaxlib"] += f", {extra} {pkg_version(extra)}"

    jax_recs, jax_phase, java_recs = [], [], []
    java_extra = {"warmup": None, "phase": [], "errors": []}
    if not args.java_only:
        deadline = None if args.budget_s is None else t_start + args.budget_s
        # The capacities of one (map, num_envs) run back to back, so that they see the same load.
        if args.interleave:
            order = [(m, n, c) for n in jax_envs for m in maps for c in capacities]
        else:
            order = [(m, n, c) for m in maps for n in jax_envs for c in capacities]
        for m, n, c in order:
            t_n = min(steps, max(args.jax_min_steps, jax_work // n))
            base = {"side": "jax", "map": Path(m).stem, "num_envs": n, "capacity": c,
                    "steps": t_n}
            timeout = args.jax_timeout
            if deadline is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    rec = dict(base, error=f"skipped: the {args.budget_s:.0f} s budget "
                               "was spent")
                    log(rec)
                    jax_recs.append(rec)
                    continue
                timeout = min(timeout, left + 60)
            recs = run_subprocess(["--_worker", "jax", "--maps", m, "--_num-envs", str(n),
                                   "--_jax-steps", str(t_n), "--jax-repeats",
                                   str(args.jax_repeats), "--jax-min-time",
                                   str(args.jax_min_time), "--_capacity", c,
                                   "--seed", str(args.seed)],
                                  timeout, log)
            good = [r for r in recs if r.get("side") == "jax"]
            if good:
                jax_recs.extend(good)
            else:
                err = dict(recs[-1] if recs else {"error": "no output"}, **base)
                log(err)
                jax_recs.append(err)
        if args.phase_envs > 0 and phase_steps >= 4:
            for m, c in [(m, c) for m in maps for c in capacities]:
                timeout = args.jax_timeout
                if deadline is not None:
                    if time.monotonic() > deadline:
                        break
                    timeout = min(timeout, deadline - time.monotonic() + 60)
                recs = run_subprocess(["--_worker", "jax", "--maps", m, "--_num-envs",
                                       str(args.phase_envs), "--_jax-steps",
                                       str(phase_steps // 4), "--_phase-calls", "4",
                                       "--_capacity", c, "--seed", str(args.seed)],
                                      timeout, log)
                jax_phase.extend(r for r in recs if r.get("side") == "jax-phase")
        overflowed = [r for r in jax_recs + jax_phase if r.get("slot_overflow")]
        for r in overflowed:
            print(f"WARNING: slot overflow in a JAX run: {r['map']}, capacity {r['capacity']} "
                  f"({r['num_slots']} slots), num_envs={r['num_envs']}: {r['slot_overflow']} "
                  "produces found no free slot", file=sys.stderr)
        header["jax_device"] = next((r["device"] for r in jax_recs if "device" in r), None)
    if not args.jax_only:
        header["java"] = java_version()
        recs = run_subprocess(["--_worker", "java", "--maps", ",".join(maps), "--java-envs",
                               ",".join(map(str, java_envs)), "--steps", str(steps),
                               "--java-warmup", str(java_warmup), "--java-jit-warmup",
                               str(jit_warmup), "--java-clients", args.java_clients,
                               "--phase-envs", str(args.phase_envs),
                               "--phase-steps", str(phase_steps), "--seed", str(args.seed)],
                              3600, log)
        for r in recs:
            side = r.get("side")
            if side == "java":
                java_recs.append(r)
            elif side == "java-warmup":
                java_extra["warmup"] = r
            elif side == "java-phase":
                java_extra["phase"].append(r)
            else:
                java_extra["errors"].append(r)
    total = time.monotonic() - t_start
    print(f"total {total:.0f} s", file=sys.stderr)
    if args.json:
        Path(args.json).write_text(json.dumps({"header": header, "jax": jax_recs,
                                               "jax_phase": jax_phase, "java": java_recs,
                                               **java_extra}, indent=1))
    if args.out:
        header["load_end"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
        write_report(Path(args.out), header, jax_recs, jax_phase, java_recs, java_extra, cmd,
                     maps, args.title, total)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
