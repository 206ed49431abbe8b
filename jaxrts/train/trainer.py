"""The host loop: compiled chunks of PPO updates, then logging, evaluation and checkpoints.

`run(config)` trains `config.num_updates` updates in chunks of `updates_per_chunk` (one compiled
`lax.scan` each; at most two chunk lengths are ever compiled). After each chunk the host logs the
chunk's metrics (TensorBoard + console), evaluates when due, and checkpoints the whole
`RunnerState`. Evaluation draws its keys from the seed and the update count, never from the
training key, so evaluating (or not) never changes training, and `--resume` continues from the
latest checkpoint so that an interrupted and resumed run is bit-identical to an uninterrupted one.

Evaluation follows the thesis protocol (section 10.1): `eval_games` games per opponent during
training and `final_eval_games` at the end, half with the learner as P0 and half as P1, each game
played to its end (win, loss, or the cycle cap), stochastic sampling unless `eval_deterministic`.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
import weakref
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.compile_options import jit
from jaxrts.env import env as env_lib
from jaxrts.train import checkpoint as ckpt
from jaxrts.train import ppo
from jaxrts.train import rollout as rollout_lib
from jaxrts.train.config import ConfigError, OpponentGroup, TrainConfig, eval_bots, save_config
from jaxrts.train.logging import RunLogger, summarize

HISTORY_FILE = "history.json"
FINAL_EVAL_FILE = "final_eval.json"


class DivergenceError(RuntimeError):
    """The divergence guard stopped the run (`on_nonfinite="stop"`); the message names the
    update, the step, the first non-finite term and the checkpoint of the last finite state."""


# ---------------------------------------------------------------------------------------------
# Evaluation


def make_evaluator(trainer: ppo.Trainer, bots: dict, names: tuple[str, ...], num_games: int,
                   greedy: bool = False):
    """`evaluate(params, key) -> {bot: {"wins", "draws", "losses", "games"}}` for `num_games`
    games per bot (half per seat), all bots in one compiled loop that runs until every game has
    ended once."""
    if num_games % 2 or num_games <= 0:
        raise ConfigError(f"evaluation needs an even, positive number of games, got {num_games}")
    groups, envs = [], []
    cfg = trainer.batch.env_cfg
    for name in names:
        if name not in bots:
            raise ConfigError(f"eval_bots: {name!r} has no JAX policy (available: {', '.join(sorted(bots))})")
        policy, init = bots[name]
        for seat in (0, 1):
            groups.append(OpponentGroup("bot", name, num_games // 2, seat))
            # The run's observation wrappers (frame stack), without augmentation (§7.6).
            envs.append(rollout_lib.wrap_env(env_lib.SingleAgentEnv(
                cfg, opponent=policy, seat=f"p{seat}", opponent_init=init), trainer.config, train=False))
    batch = rollout_lib.EnvBatch(config=trainer.config, groups=tuple(groups), envs=tuple(envs), env_cfg=cfg)
    env_params = trainer.env_params
    policy = trainer.policy
    n_envs = batch.num_envs
    max_steps = int(env_params.game.max_cycles) + 2

    def evaluate(params, key):
        k_reset, key = jax.random.split(key)
        states, obs = batch.reset(k_reset, env_params)

        def cond(c):
            return (~jnp.all(c[2])) & (c[5] < max_steps)

        def body(c):
            states, obs, finished, outcome, key, t = c
            key, k_act, k_env = jax.random.split(key, 3)
            action, _, _ = policy.act(params, k_act, obs, greedy=greedy)
            states, obs, out = batch.step(k_env, states, action, env_params)
            done = out.terminated | out.truncated
            result = jnp.where(out.winner == out.seat, 1, jnp.where(out.winner < 0, 0, -1)).astype(jnp.int8)
            outcome = jnp.where(done & ~finished, result, outcome)
            return states, obs, finished | done, outcome, key, t + 1

        init = (states, obs, jnp.zeros(n_envs, bool), jnp.zeros(n_envs, jnp.int8), key, jnp.int32(0))
        _, _, finished, outcome, _, _ = jax.lax.while_loop(cond, body, init)
        return finished, outcome

    evaluate_jit = jit(evaluate, trainer.config.xla_fast_compile)
    gi = batch.group_index()

    def run_eval(params, key) -> dict:
        finished, outcome = jax.device_get(evaluate_jit(params, key))
        if not finished.all():
            raise RuntimeError(f"evaluation: {int((~finished).sum())} games did not end within {max_steps} steps")
        out = {}
        for name in names:
            sel = np.isin(gi, [i for i, g in enumerate(groups) if g.name == name])
            o = outcome[sel]
            out[name] = {"wins": int((o == 1).sum()), "draws": int((o == 0).sum()),
                         "losses": int((o == -1).sum()), "games": int(sel.sum())}
        return out

    return run_eval


def render_replay(trainer: ppo.Trainer, params, bots: dict, bot: str, path, seat: int = 0, key=None,
                  greedy: bool = False, fps: float = 10.0, trace_path=None) -> dict:
    """Play one evaluation game (learner on `seat` against `bot`) and write it as a GIF.

    The game runs for the map's cycle cap inside one `lax.scan` recording every pre-step state;
    the frames are those up to the step that ended the game (the env resets right after it, so
    the last frame is the board one cycle before the end). Returns the outcome. `trace_path`:
    also the game as a version-2 replay trace (`jaxrts.replay`, docs/REPLAYS.md)."""
    from jaxrts.env import render  # noqa: PLC0415
    from jaxrts.replay import record  # noqa: PLC0415

    policy_fn, init = bots[bot]
    env = rollout_lib.wrap_env(env_lib.SingleAgentEnv(trainer.batch.env_cfg, opponent=policy_fn, seat=f"p{seat}",
                                                      opponent_init=init), trainer.config, train=False)
    env_params = trainer.env_params
    steps = int(env_params.game.max_cycles) + 1
    key = jax.random.PRNGKey(0) if key is None else key

    def play(params, key):
        k0, key = jax.random.split(key)
        obs, state = env.reset(k0, env_params)

        def step(c, k):
            obs, state = c
            k_act, k_env = jax.random.split(k)
            batched = jax.tree.map(lambda x: x[None], obs)
            action, _, _ = trainer.policy.act(params, k_act, batched, greedy=greedy)
            rec = (record.env_step_record(env, k_env, state, action[0], env_params, seat)
                   if trace_path else None)
            obs2, state2, _, term, trunc, info = env.step(k_env, state, action[0], env_params)
            return (obs2, state2), (state.game, term | trunc, info["winner"], rec,
                                    info["final_state"] if trace_path else None)

        _, out = jax.lax.scan(step, (obs, state), jax.random.split(key, steps))
        return out

    games, done, winner, inputs, finals = jax.device_get(
        jit(play, trainer.config.xla_fast_compile)(params, key))
    end = int(np.argmax(done)) if done.any() else steps - 1
    seq = render.frames(games)[: end + 1]
    frames = render.save_gif(seq, env_params.game, path, fps=fps)
    w = int(winner[end]) if done.any() else -1
    if trace_path:
        names = ("learner", bot) if seat == 0 else (bot, "learner")
        record.save_env_game(trace_path, env_params.game, inputs, finals, end + 1, names, w,
                             {"map": Path(trainer.config.map).stem,
                              "terminated": bool(done.any() and (w >= 0 or end + 1 < steps - 1))})
    return {"frames": frames, "length": end + 1, "winner": w,
            "result": "win" if w == seat else ("draw" if w < 0 else "loss")}


def win_rates(results: dict) -> dict[str, float]:
    return {name: r["wins"] / r["games"] for name, r in results.items()}


# ---------------------------------------------------------------------------------------------
# The run


@dataclasses.dataclass
class RunResult:
    run_dir: Path
    runner: Any
    history: list[dict]
    final_eval: dict | None
    trainer: ppo.Trainer
    seeds: list["RunResult"] | None = None
    """With `num_seeds > 1`: one result per seed (its run directory `seed_<value>/`, its own
    runner, history and final evaluation); the top-level `runner` is the stacked one."""


def _eval_key(config: TrainConfig, update: int):
    # Evaluation keys depend on (seed, update) only: evaluating never touches the training key.
    return jax.random.fold_in(jax.random.PRNGKey(config.seed ^ 0x5EED), update)


def run(config: TrainConfig, bots: dict | None = None, policy: ppo.Policy | None = None,
        stream=sys.stdout, tensorboard: bool = True, max_chunks: int | None = None,
        final_eval: bool = True, trainer: ppo.Trainer | None = None) -> RunResult:
    """Train (or, with `config.resume`, continue) the run `config.run_dir/config.exp_name`.

    `max_chunks` stops after that many chunks (as if interrupted; the checkpoint is written);
    `final_eval=False` skips the end-of-training evaluation. `trainer`: the `RunResult.trainer`
    of an earlier run in this process whose config differs from `config` only in
    `checkpoint.RESUME_FREE_FIELDS` (e.g. the interrupted run being resumed); its traced and
    compiled programs are reused instead of built again."""
    if config.num_seeds != 1:
        return run_seeds(config, bots=bots, policy=policy, stream=stream, tensorboard=tensorboard,
                         max_chunks=max_chunks, final_eval=final_eval, trainer=trainer)
    bots = rollout_lib.registry_bots() if bots is None else bots
    if trainer is None:
        trainer = ppo.make_trainer(config, policy=policy, bots=bots)
    else:
        conflicts = _trainer_conflicts(trainer.config, config)
        if conflicts:
            raise ConfigError("run(trainer=...): the trainer was built for another computation: "
                              + "; ".join(conflicts))
    run_dir = Path(config.run_dir) / config.exp_name
    key = jax.random.PRNGKey(config.seed)
    history: list[dict] = []
    if config.total_timesteps % config.batch_size and stream is not None:
        sys.stderr.write(f"warning: total_timesteps={config.total_timesteps} is not a multiple of the batch "
                         f"num_envs*num_steps = {config.batch_size}: {config.num_updates} updates = "
                         f"{config.num_updates * config.batch_size} steps will run\n")
    if config.resume:
        template = jax.eval_shape(trainer.init, key)
        runner, meta, notes = ckpt.restore_latest(run_dir, template, config)
        for note in notes:
            if stream is not None:
                stream.write(note + "\n")
        history = list(meta["host"].get("history", []))
    else:
        if ckpt.list_checkpoints(run_dir, all_dirs=True):
            raise ConfigError(f"run directory {run_dir} already has checkpoints: pass --resume to continue "
                              "it or choose another exp_name")
        runner = jit(trainer.init, config.xla_fast_compile)(key)
    save_config(config, run_dir)
    logger = RunLogger(run_dir, config.num_updates * config.batch_size, enabled=tensorboard, stream=stream)
    group_names = [f"{g.name}" if g.kind == "bot" else "selfplay" for g in trainer.batch.groups]
    names = eval_bots(config)
    evaluator = (make_evaluator(trainer, bots, names, config.eval_games, config.eval_deterministic)
                 if config.eval_interval and config.eval_games else None)
    chunks: dict[int, Any] = {}
    update = int(runner.update)
    done_chunks = 0
    try:
        while update < config.num_updates and (max_chunks is None or done_chunks < max_chunks):
            n = min(config.updates_per_chunk, config.num_updates - update)
            if n not in chunks:
                chunks[n] = jit(trainer.update_chunk, config.xla_fast_compile, static_argnums=1)
            t0 = time.time()
            start = update
            runner, metrics = chunks[n](runner, n)
            metrics = jax.device_get(metrics)
            elapsed = time.time() - t0
            guard = jax.device_get(runner.guard)
            if int(guard.diverged_at) > 0:
                _stop_diverged(run_dir, runner, config, metrics, start, history, group_names, logger)
            update += n
            done_chunks += 1
            scalars = summarize(metrics, group_names)
            if config.on_nonfinite == "skip":
                scalars["guard/skipped_updates"] = float(guard.skipped)
            if evaluator is not None and (update % config.eval_interval < n or update == config.num_updates):
                res = evaluator(runner.params, _eval_key(config, update))
                scalars.update({f"eval/{k}": v for k, v in win_rates(res).items()})
            step = update * config.batch_size
            logger.log(step, scalars, sps_steps=n * config.batch_size, elapsed=elapsed)
            history.append({"update": update, "step": step, **scalars})
            ckpt.save(run_dir, update, runner, config, host={"history": history})
            (run_dir / HISTORY_FILE).write_text(json.dumps(history, indent=1))
        final = None
        if final_eval and update >= config.num_updates and config.final_eval_games:
            final_evaluator = (evaluator if evaluator is not None and config.final_eval_games == config.eval_games
                               else make_evaluator(trainer, bots, names, config.final_eval_games,
                                                   config.eval_deterministic))
            final = final_evaluator(runner.params, _eval_key(config, -1 & 0x7FFFFFFF))
            (run_dir / FINAL_EVAL_FILE).write_text(json.dumps(final, indent=1))
            if stream is not None:
                stream.write("final evaluation: " + ", ".join(
                    f"{k} {v['wins']}/{v['games']} won" for k, v in final.items()) + "\n")
        if config.replay_gif and update >= config.num_updates:
            replay = render_replay(trainer, runner.params, bots, names[0], config.replay_gif,
                                   seat=0, key=_eval_key(config, -2 & 0x7FFFFFFF),
                                   greedy=config.eval_deterministic,
                                   trace_path=run_dir / "replays" / f"final_vs_{names[0]}.npz")
            if stream is not None:
                stream.write(f"replay: {config.replay_gif} ({replay['frames']} frames, {replay['result']} "
                             f"vs {names[0]} in {replay['length']} steps)\n")
    finally:
        logger.close()
    return RunResult(run_dir=run_dir, runner=runner, history=history, final_eval=final, trainer=trainer)


# Fields the compiled programs do not depend on beyond checkpoint.RESUME_FREE_FIELDS: the seed
# enters only as the PRNG key argument, and the number of seeds only in the host loop.
TRAINER_FREE_FIELDS = frozenset({"seed", "num_seeds"})


def _trainer_conflicts(built: TrainConfig, config: TrainConfig) -> list[str]:
    return [c for c in ckpt.config_conflicts(built, config) if c.split(":", 1)[0] not in TRAINER_FREE_FIELDS]


def seed_config(config: TrainConfig, index: int) -> TrainConfig:
    """Seed `index` of a `num_seeds` run as a single-seed run of its own: seed `seed + index`,
    run directory `run_dir/exp_name/seed_<seed + index>/` (so it can be evaluated, loaded by the
    tournament or resumed alone like any run)."""
    value = config.seed + index
    return config.replace(seed=value, num_seeds=1, exp_name=f"{config.exp_name}/seed_{value}")


# The vmapped chunk programs per trainer (keyed by its update_chunk), so that the runs of one
# trainer in a process (an interrupted run and its resumption) trace and compile them once.
_SEED_CHUNKS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _seed_chunk(trainer: ppo.Trainer, n: int, fast: bool):
    table = _SEED_CHUNKS.setdefault(trainer.update_chunk, {})
    if (n, fast) not in table:
        table[(n, fast)] = jit(jax.vmap(lambda r: trainer.update_chunk(r, n)), fast)
    return table[(n, fast)]


def run_seeds(config: TrainConfig, bots: dict | None = None, policy: ppo.Policy | None = None,
              stream=sys.stdout, tensorboard: bool = True, max_chunks: int | None = None,
              final_eval: bool = True, trainer: ppo.Trainer | None = None) -> RunResult:
    """`--num-seeds N`: the N seeds' updates vmapped in one compiled chunk, and per seed what a
    single-seed run does after each chunk (TensorBoard scalars, evaluation, checkpoint, history),
    in `run_dir/exp_name/seed_<value>/` (`seed_config`). Seed s starts from exactly the state
    its single-seed run starts from (`init` of key `seed + s`); the vmapped updates then match
    the single-seed runs up to float rounding (vmapped sums may round differently). `--resume`
    restores every seed's newest checkpoint, which must all be after the same update."""
    n_seeds = config.num_seeds
    if config.replay_gif:
        raise ConfigError(f"replay_gif with num_seeds={n_seeds}: render one seed's run "
                          "(`run_dir/exp_name/seed_<value>`) instead")
    bots = rollout_lib.registry_bots() if bots is None else bots
    if trainer is None:
        trainer = ppo.make_trainer(config, policy=policy, bots=bots)
    elif _trainer_conflicts(trainer.config, config):
        raise ConfigError("run(trainer=...): the trainer was built for another computation: "
                          + "; ".join(_trainer_conflicts(trainer.config, config)))
    seeds = [seed_config(config, i) for i in range(n_seeds)]
    dirs = [Path(c.run_dir) / c.exp_name for c in seeds]
    top = Path(config.run_dir) / config.exp_name
    histories: list[list[dict]] = [[] for _ in seeds]
    if config.resume:
        template = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
        runners = []
        for i, (c, d) in enumerate(zip(seeds, dirs)):
            r, meta, notes = ckpt.restore_latest(d, template, c)
            for note in notes:
                if stream is not None:
                    stream.write(f"{d.name}: {note}\n")
            runners.append(r)
            histories[i] = list(meta["host"].get("history", []))
        updates = sorted({int(r.update) for r in runners})
        if len(updates) != 1:
            raise ckpt.CheckpointError(f"--resume: the seeds' newest checkpoints are after different updates "
                                       f"({', '.join(f'{d.name}: {int(r.update)}' for d, r in zip(dirs, runners))})")
    else:
        busy = [str(d) for d in dirs if ckpt.list_checkpoints(d, all_dirs=True)]
        if busy:
            raise ConfigError(f"run directories {', '.join(busy)} already have checkpoints: pass --resume to "
                              "continue them or choose another exp_name")
        init = jit(trainer.init, config.xla_fast_compile)
        runners = [init(jax.random.PRNGKey(c.seed)) for c in seeds]
    runner = jax.tree.map(lambda *xs: jnp.stack(xs), *runners)
    save_config(config, top)
    for c, d in zip(seeds, dirs):
        save_config(c, d)
    loggers = [RunLogger(d, config.num_updates * config.batch_size, enabled=tensorboard,
                         stream=stream if i == 0 else None) for i, d in enumerate(dirs)]
    group_names = [f"{g.name}" if g.kind == "bot" else "selfplay" for g in trainer.batch.groups]
    names = eval_bots(config)
    evaluator = (make_evaluator(trainer, bots, names, config.eval_games, config.eval_deterministic)
                 if config.eval_interval and config.eval_games else None)
    chunks: dict[int, Any] = {}
    update = int(jax.device_get(runner.update)[0])
    done_chunks = 0
    seed_of = lambda tree, i: jax.tree.map(lambda x: x[i], tree)  # noqa: E731
    diverged: dict[int, str] = {}  # seed index -> the guard's report; such a seed is frozen
    try:
        while update < config.num_updates and (max_chunks is None or done_chunks < max_chunks):
            n = min(config.updates_per_chunk, config.num_updates - update)
            if n not in chunks:
                chunks[n] = _seed_chunk(trainer, n, config.xla_fast_compile)
            t0 = time.time()
            runner, metrics = chunks[n](runner)
            metrics = jax.device_get(metrics)
            elapsed = time.time() - t0
            update += n
            done_chunks += 1
            step = update * config.batch_size
            for i, (c, d) in enumerate(zip(seeds, dirs)):
                if i in diverged:
                    continue
                r_i = seed_of(runner, i)
                if int(r_i.guard.diverged_at) > 0:  # frozen by the guard; the others go on
                    try:
                        _stop_diverged(d, r_i, c, seed_of(metrics, i), update - n, histories[i],
                                       group_names, loggers[i])
                    except DivergenceError as err:
                        diverged[i] = f"{d.name}: {err}"
                        if stream is not None:
                            stream.write(f"diverged: {diverged[i]}\n")
                    continue
                scalars = summarize(seed_of(metrics, i), group_names)
                if evaluator is not None and (update % config.eval_interval < n or update == config.num_updates):
                    res = evaluator(r_i.params, _eval_key(c, update))
                    scalars.update({f"eval/{k}": v for k, v in win_rates(res).items()})
                loggers[i].log(step, scalars, sps_steps=n * config.batch_size * n_seeds, elapsed=elapsed)
                histories[i].append({"update": update, "step": step, **scalars})
                ckpt.save(d, update, r_i, c, host={"history": histories[i]})
                (d / HISTORY_FILE).write_text(json.dumps(histories[i], indent=1))
        finals: list[dict | None] = [None] * n_seeds
        if final_eval and update >= config.num_updates and config.final_eval_games:
            final_evaluator = (evaluator if evaluator is not None and config.final_eval_games == config.eval_games
                               else make_evaluator(trainer, bots, names, config.final_eval_games,
                                                   config.eval_deterministic))
            for i, (c, d) in enumerate(zip(seeds, dirs)):
                if i in diverged:
                    continue
                finals[i] = final_evaluator(seed_of(runner, i).params, _eval_key(c, -1 & 0x7FFFFFFF))
                (d / FINAL_EVAL_FILE).write_text(json.dumps(finals[i], indent=1))
                if stream is not None:
                    stream.write(f"final evaluation ({d.name}): " + ", ".join(
                        f"{k} {v['wins']}/{v['games']} won" for k, v in finals[i].items()) + "\n")
    finally:
        for lg in loggers:
            lg.close()
    if diverged:
        raise DivergenceError(f"{len(diverged)} of {n_seeds} seeds diverged (the others trained to "
                              "the end): " + "; ".join(diverged[i] for i in sorted(diverged)))
    per_seed = [RunResult(run_dir=d, runner=seed_of(runner, i), history=histories[i], final_eval=finals[i],
                          trainer=trainer) for i, d in enumerate(dirs)]
    return RunResult(run_dir=top, runner=runner, history=[], final_eval=None, trainer=trainer, seeds=per_seed)


def _stop_diverged(run_dir: Path, runner, config: TrainConfig, metrics: dict, start: int,
                   history: list, group_names: list, logger) -> None:
    """Log the chunk's finite updates, save the last finite state under its own update number,
    and raise `DivergenceError`."""
    from jaxrts.train import guard as guard_lib  # noqa: PLC0415

    guard = jax.device_get(runner.guard)
    failed = int(guard.diverged_at)
    good = failed - 1 - start  # finite updates of this chunk before the failing one
    if good > 0:
        part = jax.tree.map(lambda x: x[:good], metrics)
        scalars = summarize(part, group_names)
        logger.log(int(runner.update) * config.batch_size, scalars)
        history.append({"update": int(runner.update), "step": int(runner.update) * config.batch_size, **scalars})
    at = {k: float(np.asarray(v)[failed - 1 - start]) for k, v in metrics.items()
          if np.ndim(v) == 1 and len(v) > failed - 1 - start}
    last = int(runner.update)
    path = ckpt.save(run_dir, last, runner, config, host={"history": history})
    (run_dir / HISTORY_FILE).write_text(json.dumps(history, indent=1))
    raise DivergenceError(
        f"update {failed} (steps {(failed - 1) * config.batch_size}-{failed * config.batch_size}) has a "
        f"non-finite {guard_lib.describe(guard, at)}; the run stopped (on_nonfinite='stop') and the last "
        f"finite state, after update {last}, is saved as {path}")


# Exit codes of the command line: a refused config, map or checkpoint; a run the guard stopped.
EXIT_USAGE = 2
EXIT_DIVERGED = 3


def main(argv=None) -> int:
    """`python -m jaxrts.train.trainer --exp-name x --map ... --opponents ...` (see TrainConfig).

    A refused config, map or checkpoint is one `error:` line and exit code 2, a run the
    divergence guard stopped exit code 3, as `python -m jaxrts` and the tournament do;
    `--debug` (not a config field) shows the traceback instead."""
    from jaxrts.env.maps import MapError  # noqa: PLC0415
    from jaxrts.train.config import parse_cli  # noqa: PLC0415

    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    args = [a for a in args if a != "--debug"]
    try:
        config = parse_cli(args)
        result = run(config)
    except (ConfigError, ckpt.CheckpointError, MapError, DivergenceError) as err:
        if debug:
            raise
        sys.stderr.write(f"error: {err}\n")
        return EXIT_DIVERGED if isinstance(err, DivergenceError) else EXIT_USAGE
    for r in result.seeds or [result]:
        print(f"run directory: {r.run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
