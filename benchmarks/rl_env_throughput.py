"""Full RL-env throughput: step + observation + action masks + a random valid action, jaxrts
against gym-microrts 0.6.0's Java clients doing the same with numpy, in the same run.

Per env step, both sides: the acting player's masks are read, a uniformly random *valid* action
is drawn for every idle unit (every component uniform among the options its mask allows, at
source cells only), the env is stepped, and the next observation (gym's 27 one-hot planes, or
jaxrts' standard 29 / extended 73) and masks are produced.

- JAX: `SelfPlayEnv` (both seats act: two observations and two mask sets per game) and
  `SingleAgentEnv` against PassiveAI, batched with `batching.vmap_games`, a `lax.scan` of T steps
  in one jit, the actions drawn by `masks.random_valid_rows` inside it (its uint32 per cell from
  `sampling.hash_bits`, seeded per step). Encodings: standard
  (27 gym planes + 2 terrain planes) and extended (73).
- Java (one JVM, JIT warmed first): `JNIGridnetVecClient` as gym's `MicroRTSGridModeVecEnv`
  drives it (`getMasks(0)` to numpy, rows sampled in numpy, packed to `JArray`s, `gameStep`,
  the observations one-hot encoded as `vec_env._encode_obs` does) and
  `JNIGridnetSharedMemVecClient` as `MicroRTSGridModeSharedMemVecEnv` does (masks, actions and
  observations in shared buffers: `getMasks(0)`, rows sampled into the action buffer, `gameStep`).
  Self-play (2 gym envs per game) and bot envs against PassiveAI.

Each JAX configuration runs on 1 device and on 2 (`--devices`): on a CPU a JAX process sees one
device whose ops XLA splits over the cores, but the engine's sequential loops (decode, cycle,
sampler chunks) run small ops on one core at a time; with one host device per core
(`XLA_FLAGS=--xla_force_host_platform_device_count=2`) the games are split between two
programs that run side by side (`jax.shard_map`, each device's share of the games running the
single-device program). The Java clients run as gym-microrts runs them (Java threads = 0).

One "step" is one game advanced one cycle. Ratios are against the best Java client measured in
the same run on the same opponent kind.

    python benchmarks/rl_env_throughput.py --quick           # smoke run (~2 min)
    python benchmarks/rl_env_throughput.py --out-md docs/bench_rl_env.md   # full (~8 min)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.env_throughput import (JavaEnv, cpu_model, git_rev, java_version,  # noqa: E402
                                       peak_rss_mib)

MAP = "maps/16x16/basesWorkers16x16A.xml"
MAX_STEPS = 2000
# Segments of the 78 per-cell mask entries: type, 4 directions, produce type, attack offset.
SEGMENTS = ((0, 6), (6, 10), (10, 14), (14, 18), (18, 22), (22, 29), (29, 78))


def sample_valid_np(rng, mask, source):
    """`(..., cells, 7)` int32 rows: at the source cells only (`source` `(..., cells)` bool),
    per component uniform among the allowed options (argmax of uniform noise over the allowed
    bits; 0 where none is allowed); 0 elsewhere. Like the JAX sampler it touches only the
    source cells' mask rows, so neither side pays for the cells without an idle unit."""
    import numpy as np

    out = np.zeros(mask.shape[:-1] + (len(SEGMENTS),), np.int32)
    idx = np.nonzero(source)
    rows = mask[idx]
    noise = rng.random(rows.shape, dtype=np.float32)
    noise = np.where(rows != 0, noise, -1.0)
    out[idx] = np.stack([noise[:, a:b].argmax(-1) for a, b in SEGMENTS], -1)
    return out


class JavaRLEnv(JavaEnv):
    """A Java vec client stepped with masked random actions, observations converted as gym does."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        np = self.np
        self.num_planes = [5, 5, 3, 8, 6]
        self.prefix = np.cumsum([0] + self.num_planes)

    def _encode_obs(self, obs):
        np = self.np
        obs = obs.reshape(len(obs), -1).clip(0, np.array([self.num_planes]).T - 1)
        planes = np.zeros((self.cells, self.prefix[-1]), dtype=np.int32)
        idx = np.arange(self.cells)
        planes[idx, obs[0]] = 1
        for i in range(1, len(self.num_planes)):
            planes[idx, obs[i] + self.prefix[i]] = 1
        return planes.reshape(self.h, self.w, -1)

    def step(self):
        np, JArray, JInt = self.np, self.JArray, self.JInt
        if self.kind == "vec":
            action_mask = np.array(self.client.getMasks(0))
            source = action_mask[:, :, :, 0].reshape(self.num_envs, -1)
            mask = action_mask[:, :, :, 1:].reshape(self.num_envs, self.cells, -1)
            actions = sample_valid_np(self.rng, mask, source == 1)
            actions = np.concatenate((self.source_idx, actions), 2)[np.where(source == 1)]
            counts = source.sum(1)
            java_actions = [None] * len(counts)
            idx = 0
            for env, count in enumerate(counts):
                rows = [None] * count
                for i in range(count):
                    rows[i] = JArray(JInt)(actions[idx])
                    idx += 1
                java_actions[env] = JArray(JArray(JInt))(rows)
            responses = self.client.gameStep(JArray(JArray(JArray(JInt)))(java_actions),
                                             self.zeros)
            obs = np.array([self._encode_obs(np.array(o)) for o in responses.observation])
        else:
            self.client.getMasks(0)
            # The shared buffer has no source column: an idle own unit always has its NONE bit.
            self.actions[...] = sample_valid_np(self.rng, self.action_mask,
                                                self.action_mask[..., 0] != 0)
            responses = self.client.gameStep(self.zeros)
            obs = self.obs
        reward, done = np.array(responses.reward), np.array(responses.done)
        return obs, reward, done


# --------------------------------------------------------------------------------------------

def run_subprocess(argv, timeout, log, devices: int = 1):
    """Run this script as a worker in a fresh process (with `devices` host devices); returns the
    JSON records it printed (lines starting '@@'), plus an error record if it failed or timed
    out."""
    import subprocess

    env = jax_device_env(devices)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    try:
        proc = subprocess.run([sys.executable, str(Path(__file__).resolve())] + argv, cwd=REPO,
                              env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return [{"error": f"timed out after {timeout:.0f}s"}]
    records = [json.loads(line[2:]) for line in proc.stdout.splitlines() if line.startswith("@@")]
    for rec in records:
        log(rec)
    if proc.returncode != 0:
        records.append({"error": f"exit code {proc.returncode}",
                        "stderr_tail": proc.stderr[-2000:]})
        log(records[-1])
    return records


def build_rollout(num_envs: int, opponent: str, encoding: str, steps: int, seed: int,
                  capacity: str = "economic", mask_form: str = "bool", devices: int = 1):
    """The measured program: `(run, (states, obs, key), game_params, config)` with
    `run(states, obs, key) -> (states, obs, key, episodes ended, slot overflows)` a `lax.scan` of
    `steps` env steps of `num_envs` games, each acting player's rows drawn by
    `masks.random_valid_rows` from its observation's masks (also used by profile_rl_step.py).

    `devices > 1`: the games are split evenly over the first `devices` local devices with
    `jax.shard_map`, each running the same scan on its share (on a CPU, one host device per
    core: `XLA_FLAGS=--xla_force_host_platform_device_count=N`, see `jax_device_env`); `key`
    then holds one key per device."""
    import jax
    import jax.numpy as jnp

    from jaxrts.env import env as env_lib
    from jaxrts.env import masks as masks_lib
    from jaxrts.env import sampling
    from jaxrts.env.batching import vmap_games
    from jaxrts.env.maps import load_map

    game_params = load_map(REPO / MAP, max_cycles=MAX_STEPS,
                           max_units=None if capacity == "cells" else capacity)
    config = env_lib.EnvConfig(encoding=encoding, packed_masks=mask_form == "packed")
    params = env_lib.make_params(game_params, config)
    if opponent == "selfplay":
        env = env_lib.SelfPlayEnv(config)
    else:
        from jaxrts.agents import registry

        bot = registry.get_bot("passiveAI")
        env = env_lib.SingleAgentEnv(config, opponent=bot.policy, opponent_init=bot.init_bot_state)

    def act(bits, obs):
        # `bits`: one uint32 per cell from `sampling.hash_bits` (a counter hash, the counterpart
        # of numpy's PCG64 on the Java side; Threefry for every cell would cost more than the
        # engine's step on this CPU, as in benchmarks/env_throughput.py).
        return masks_lib.random_valid_rows(None, obs.action_mask, obs.source_mask, bits)

    reset = vmap_games(env.reset, in_axes=(0, None))
    step = vmap_games(env.step, in_axes=(0, 0, 0, None))
    # The sampler's loop over source-cell chunks takes the batch's largest trip count through
    # `vmap_games`' named axis (a plain vmap would select its carry per iteration); it takes
    # both seats of a self-play observation at once.
    sample = vmap_games(act)

    def run(states, obs, key):
        def body(carry, _):
            states, obs, key, ends, overflow = carry
            key, ka, ks = jax.random.split(key, 3)
            n = obs.source_mask.shape[0]  # this shard's games (all of them on one device)
            lead = (n, 2) if opponent == "selfplay" else (n,)
            cells = obs.source_mask.shape[-1]
            bits = sampling.hash_bits(jax.random.bits(ka, (), jnp.uint32), lead + (cells,))
            rows = sample(bits, obs)
            obs, states, _, term, trunc, info = step(jax.random.split(ks, n), states,
                                                     rows, params)
            overflow = overflow + jnp.sum(info["step_info"].slot_overflow)
            return (states, obs, key, ends + jnp.sum(term | trunc), overflow), None

        (states, obs, key, ends, overflow), _ = jax.lax.scan(
            body, (states, obs, key, jnp.int32(0), jnp.int32(0)), None, length=steps)
        return states, obs, key, ends, overflow

    key = jax.random.PRNGKey(seed)
    obs, states = reset(jax.random.split(key, num_envs), params)
    if devices == 1:
        return run, (states, obs, key), game_params, config
    sharded, put = _over_devices(run, devices)
    return sharded, put((states, obs, jax.random.split(key, devices))), game_params, config


def jax_device_env(devices: int) -> dict:
    """Environment variables for a JAX process with `devices` host (CPU) devices."""
    env = dict(os.environ)
    if devices > 1:
        flag = f"--xla_force_host_platform_device_count={devices}"
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + flag).strip()
    return env


def _over_devices(run, devices: int):
    """`(run over devices, put)`: `run` on `devices` shards of the games (leading axis of the
    states and observations), one key per shard, the episode and overflow counts summed over
    the shards; `put` places a `(states, obs, keys)` carry's shards on their devices."""
    import jax
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    if jax.local_device_count() < devices:
        raise ValueError(f"devices={devices} but JAX sees {jax.local_device_count()} local "
                         f"device(s); on a CPU start the process with "
                         f"XLA_FLAGS=--xla_force_host_platform_device_count={devices}")
    mesh = jax.make_mesh((devices,), ("dev",), devices=jax.local_devices()[:devices])

    def shard(states, obs, keys):
        states, obs, key, ends, overflow = run(states, obs, keys[0])
        return states, obs, key[None], jax.lax.psum(ends, "dev"), jax.lax.psum(overflow, "dev")

    # check_vma=False: the engine's batch_max reduces over the inner vmap axis only.
    sharded = jax.shard_map(shard, mesh=mesh, in_specs=(P("dev"), P("dev"), P("dev")),
                            out_specs=(P("dev"), P("dev"), P("dev"), P(), P()), check_vma=False)
    return sharded, lambda carry: jax.device_put(carry, NamedSharding(mesh, P("dev")))


def jax_worker(num_envs: int, opponent: str, encoding: str, steps: int, repeats: int,
               seed: int, capacity: str = "economic", mask_form: str = "bool",
               devices: int = 1) -> dict:
    import jax

    run, (states, obs, key), game_params, config = build_rollout(
        num_envs, opponent, encoding, steps, seed, capacity, mask_form, devices)
    jitted = jax.jit(run, donate_argnums=(0, 1))
    t = time.perf_counter()
    compiled = jitted.lower(states, obs, key).compile()
    compile_s = time.perf_counter() - t
    states, obs, key, ends, overflow = compiled(states, obs, key)
    jax.block_until_ready(ends)
    total_ends, total_overflow = int(ends), int(overflow)
    times = []
    while len(times) < repeats:
        t = time.perf_counter()
        states, obs, key, ends, overflow = compiled(states, obs, key)
        jax.block_until_ready((states, obs, ends))
        times.append(time.perf_counter() - t)
        total_ends, total_overflow = total_ends + int(ends), total_overflow + int(overflow)
    best = min(times)
    return {"side": "jax", "num_envs": num_envs, "opponent": opponent, "encoding": encoding,
            "channels": config.num_channels, "masks": mask_form, "steps": steps,
            "devices": devices,
            "compile_s": compile_s,
            "capacity": capacity, "slots": game_params.num_slots,
            "episodes_ended": total_ends, "slot_overflow": total_overflow,
            "call_s_min": best, "call_s_all": times, "steps_per_s": num_envs * steps / best,
            "peak_rss_mib": peak_rss_mib()}


def java_worker(envs, steps, warmup, seed, emit):
    from jaxrts.validation.java import start_jvm

    root = start_jvm()
    import jpype

    System = jpype.JClass("java.lang.System")
    PrintStream = jpype.JClass("java.io.PrintStream")
    System.setOut(PrintStream(jpype.JClass("java.io.OutputStream").nullOutputStream()))
    for kind in ("vec", "shared"):  # JIT warm-up
        for opponent in ("selfplay", "passive"):
            e = JavaRLEnv(kind, opponent, 16, MAP, root, seed)
            for _ in range(300):
                e.step()
            e.close()
    for kind in ("vec", "shared"):
        for opponent in ("selfplay", "passive"):
            for n in envs:
                rec = {"side": "java", "client": kind, "opponent": opponent, "num_envs": n,
                       "steps": steps}
                try:
                    e = JavaRLEnv(kind, opponent, n, MAP, root, seed)
                    for _ in range(warmup):
                        e.step()
                    t = time.perf_counter()
                    for _ in range(steps):
                        e.step()
                    el = time.perf_counter() - t
                    rec.update(steps_per_s=n * steps / el, elapsed_s=el)
                    e.close()
                except Exception as ex:  # noqa: BLE001
                    rec["error"] = f"{ex.__class__.__name__}: {ex}"
                emit(rec)
                System.gc()


def write_report(path: Path, header: dict, jax_recs, java_recs) -> str:
    lines = [f"### RL-env throughput (issue 3): step + obs + masks + random valid action, "
             f"basesWorkers16x16A",
             "",
             f"Machine: {header['cpu']}, {header['cores']} cores; load before the run "
             f"{header['load']}; jaxrts {header['git']}; {header['java']}; "
             f"command `{header['command']}`.",
             ""]
    best_java = {}
    for r in java_recs:
        if "steps_per_s" in r:
            best_java[r["opponent"]] = max(best_java.get(r["opponent"], 0), r["steps_per_s"])
    lines += ["| engine | client / encoding | opponent | num_envs | devices | steps/s "
              "| vs best Java |",
              "|---|---|---|---:|---:|---:|---:|"]
    for r in java_recs:
        rate = r.get("steps_per_s")
        lines.append(f"| Java (pass {r.get('pass', 1)}) | {r['client']} | {r['opponent']} | "
                     f"{r['num_envs']} | 1 JVM | "
                     + (f"{rate:,.0f} | {rate / best_java[r['opponent']]:.2f}x |" if rate
                        else f"error: {r.get('error', '?')[:60]} | |"))
    # The extended encoding is compared with the standard one of the same masks, packed masks
    # with bool ones of the same encoding, on the same opponent, batch and device count.
    rates = {}
    for r in jax_recs:
        if "steps_per_s" in r:
            rates[(r["encoding"], r["masks"], r["opponent"], r["num_envs"],
                   r.get("devices", 1))] = r["steps_per_s"]
    for r in jax_recs:
        rate = r.get("steps_per_s")
        if not rate:
            lines.append(f"| jaxrts | {r.get('encoding')} | {r.get('opponent')} | "
                         f"{r.get('num_envs')} | {r.get('devices', '')} | "
                         f"error: {str(r.get('error'))[:60]} | |")
            continue
        ratio = rate / best_java[r["opponent"]] if r["opponent"] in best_java else float("nan")
        extra = ""
        rest = (r["opponent"], r["num_envs"], r.get("devices", 1))
        if r["encoding"] != "standard" and ("standard", r["masks"]) + rest in rates:
            extra = f" ({rate / rates[('standard', r['masks']) + rest]:.2f}x standard)"
        elif r["masks"] != "bool" and (r["encoding"], "bool") + rest in rates:
            extra = f" ({rate / rates[(r['encoding'], 'bool') + rest]:.2f}x bool masks)"
        lines.append(f"| jaxrts | {r['encoding']} ({r['channels']} ch), {r['masks']} masks{extra} | "
                     f"{r['opponent']} | {r['num_envs']} | {r.get('devices', 1)} | {rate:,.0f} | "
                     f"{ratio:.1f}x |")
    caps = sorted({(r.get("capacity"), r.get("slots")) for r in jax_recs if "steps_per_s" in r})
    overflow = sum(r.get("slot_overflow", 0) for r in jax_recs if "steps_per_s" in r)
    lines += ["", "JAX slot table: " + ", ".join(f"{c} ({n} slots)" for c, n in caps)
              + f"; slot overflows over every JAX call: {overflow} (must be 0)."]
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small smoke run")
    ap.add_argument("--jax-envs", default="64,1024,4096")
    ap.add_argument("--extended-envs", default="",
                    help="num_envs for the extended encoding (default: --jax-envs)")
    ap.add_argument("--java-envs", default="16,64")
    ap.add_argument("--opponents", default="selfplay,passive")
    ap.add_argument("--encodings", default="standard,extended")
    ap.add_argument("--mask-forms", default="bool,packed",
                    help="Observation.action_mask forms: bool (78 per cell) and/or packed "
                         "(EnvConfig.packed_masks: 3 uint32 per cell)")
    ap.add_argument("--devices", default="1,2",
                    help="JAX device counts to run each configuration with (host devices on a "
                         "CPU: the games split evenly over them, see build_rollout)")
    ap.add_argument("--steps", type=int, default=0, help="JAX steps per call (default: by size)")
    ap.add_argument("--java-steps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--capacity", default="economic", choices=("economic", "cells"),
                    help="JAX slot table: maps.economic_capacity (exact for masked agent rows "
                         "and PassiveAI: no player's resources go negative; slot_overflow is "
                         "counted and reported) or one slot per cell")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out-md", default="")
    ap.add_argument("--worker", default="", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)

    def emit(rec):
        print("@@" + json.dumps(rec), flush=True)

    if a.worker:
        spec = json.loads(a.worker)
        if spec["side"] == "java":
            java_worker(spec["envs"], spec["steps"], spec["warmup"], a.seed, emit)
        else:
            emit(jax_worker(spec["num_envs"], spec["opponent"], spec["encoding"], spec["steps"],
                            spec["repeats"], a.seed, spec.get("capacity", "economic"),
                            spec.get("masks", "bool"), spec.get("devices", 1)))
        return 0

    if a.quick:
        a.jax_envs, a.java_envs, a.java_steps, a.repeats, a.devices = "64", "16", 100, 2, "1"
    jax_envs = [int(x) for x in a.jax_envs.split(",") if x]
    java_envs = [int(x) for x in a.java_envs.split(",") if x]
    header = {"cpu": cpu_model(), "cores": os.cpu_count(), "load": os.getloadavg(),
              "git": git_rev(), "java": java_version(),
              "command": "python benchmarks/rl_env_throughput.py " + " ".join(argv or sys.argv[1:])}
    log = lambda r: print(json.dumps(r), file=sys.stderr, flush=True)
    java_spec = ["--worker", json.dumps({"side": "java", "envs": java_envs,
                                         "steps": a.java_steps, "warmup": 50})]
    java_recs = run_subprocess(java_spec, 1800, log)
    jax_recs = []
    for opponent in a.opponents.split(","):
        for encoding in a.encodings.split(","):
            ext_envs = [int(x) for x in a.extended_envs.split(",") if x] or jax_envs
            for form in a.mask_forms.split(","):
                for n in (jax_envs if encoding == "standard" else ext_envs):
                    for d in [int(x) for x in a.devices.split(",") if x]:
                        if n % d:
                            continue
                        steps = a.steps or max(8, min(256, 16384 // n))
                        jax_recs += run_subprocess(["--worker", json.dumps({
                            "side": "jax", "num_envs": n, "opponent": opponent,
                            "encoding": encoding, "masks": form, "steps": steps,
                            "repeats": a.repeats, "capacity": a.capacity, "devices": d})],
                            1800, log, devices=d)
    # The Java clients again after the JAX runs: the VM's speed drifts over minutes, and the
    # ratios are taken against the best Java rate of either pass.
    for rec in run_subprocess(java_spec, 1800, log):
        rec["pass"] = 2
        java_recs.append(rec)
    out = Path(a.out_md) if a.out_md else Path("/tmp/rl_env_throughput.md")
    print(write_report(out, header, [r for r in jax_recs if r.get("side") == "jax" or "error" in r],
                       [r for r in java_recs if r.get("side") == "java"]))
    (out.with_suffix(".json")).write_text(json.dumps({"header": header, "jax": jax_recs,
                                                      "java": java_recs}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
