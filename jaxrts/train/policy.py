"""A trained checkpoint as a playing policy: `load_policy(path)` and the tournament's loader.

`load_policy(path)` takes a run directory written by `jaxrts.train.trainer` (its `config.json`
and `checkpoints/update_<n>/`; the newest finished checkpoint is used) or one checkpoint
directory (`.../checkpoints/update_<n>/`, whose run directory is two levels up), rebuilds the
network exactly as `ppo.make_policy` builds it for that run's `TrainConfig` (architecture,
channel width, GELU/SPP/autoregressive/hierarchical options) on the observation the run was
trained on (`rollout.env_config`: encoding, reserved-cell channel, filtered masks; the training
map's size), and restores the network parameters and nothing else (the optimiser, env and bot
states of the `RunnerState` stay on disk: a policy does not need them, and for a large run they
are most of the bytes).

Refusals reuse `jaxrts.train.checkpoint`'s rules and raise its `CheckpointError`, naming the
file and the field, before any array is read: `meta.json` must parse and have the trainer's
format; its config must be a valid `TrainConfig`; the run's `config.json` must be one too, and
agree with the checkpoint's on every field that shapes the run (`checkpoint.config_conflicts`,
so e.g. a `config.json` of another architecture is refused); the saved leaves under `.params`
must have exactly the paths, shapes and dtypes of the rebuilt network's parameters; and every
file under `state/` must match its recorded SHA-256 (a truncated or corrupted file is refused
even when it holds no parameter: a damaged checkpoint is not trusted at all). Only then does
orbax read the parameter leaves (a partial restore), which are checked once more. Nothing is
returned half-loaded.

`LoadedPolicy.agent(deterministic)` is a tournament `JaxAgent` of kind `"rows"`: its policy
observes the game from `player`'s side with the run's env config (`env.observe_player`, what
`SingleAgentEnv` gives the learner on either seat), runs the network on that one observation
and samples its masked categorical head (`ActorCritic.act`, the function the rollout samples
with) or, when deterministic, takes its argmax, which ignores the key. The policy is
`program(net_params, key, params, state, bot_state, player)` with `data = (net_params,)` (a
frame-stacked run's agent carries its last frames as `bot_state`, `Observer`), and
`program` is one shared function per network architecture and observation (cached by their
static description), so the tournament compiles two checkpoints of one architecture once and
tells them apart by their parameters. The module registers `checkpoint_loader` with
`jaxrts.tournament.agents` when imported (the tournament imports it on demand).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxrts.env import env as env_lib
from jaxrts.env.state import AgentRows
from jaxrts.train import checkpoint as ckpt
from jaxrts.train import ppo
from jaxrts.train import rollout as rollout_lib
from jaxrts.train.config import (ARCHITECTURES, CONFIG_FILE, GRIDNET_MAP_SIZE, ConfigError,
                                 TrainConfig, from_dict, load_config, map_size)

__all__ = ["LoadedPolicy", "checkpoint_loader", "load_policy", "resolve_checkpoint"]

# The `RunnerState` field holding the network parameters: its leaves are saved under this
# tree-path prefix (`jax.tree_util.keystr`), e.g. ".params['params']['actor_out']['bias']".
PARAMS_FIELD = "params"
_PREFIX = "." + PARAMS_FIELD

# Observation-shaping options a checkpoint agent cannot reproduce from a single game state:
# refused by name rather than played with the wrong input. (A frame-stacked run's agent keeps
# its last frames in its `bot_state`: see `Observer`.)
_UNREPRODUCED = {
    "multi_map": "the network was trained on a padded map pool, not one map",
}


def _refuse(msg: str):
    raise ckpt.CheckpointError(msg)


# ------------------------------------------------------------------------------------------------
# Finding the checkpoint and its run


def resolve_checkpoint(path: str | Path) -> tuple[Path, Path | None]:
    """`(checkpoint_dir, run_dir)` for a run directory (its newest finished checkpoint) or a
    checkpoint directory (`run_dir` is then two levels up if that holds a `config.json`)."""
    path = Path(path)
    if not path.exists():
        _refuse(f"checkpoint {path}: does not exist")
    if (path / ckpt.META_FILE).is_file():
        config_file = ckpt.run_config_file(path)
        return path, (config_file.parent if config_file is not None else None)
    if (path / CONFIG_FILE).is_file():
        last = ckpt.latest(path)
        if last is None:
            _refuse(f"run {path}: no finished checkpoint under {ckpt.checkpoint_dir(path)} "
                    f"(a checkpoint directory holds {ckpt.META_FILE})")
        return last, path
    _refuse(f"checkpoint {path}: neither a run directory ({CONFIG_FILE} and checkpoints/) nor "
            f"a checkpoint directory ({ckpt.META_FILE})")


def _run_config(run_dir: Path) -> TrainConfig:
    """The run's `config.json` as a `TrainConfig`; refused (naming the file and field) when it
    does not describe a trainer run."""
    try:
        return load_config(run_dir / CONFIG_FILE)
    except ConfigError as err:
        _refuse(f"{err} (not a trainer run's {CONFIG_FILE})")


def _check_playable(config: TrainConfig, where: str) -> None:
    """The fields the rebuilt network and observation depend on, checked on the host."""
    if config.architecture not in ARCHITECTURES:
        _refuse(f"{where}: field architecture={config.architecture!r} is unknown (known: "
                f"{', '.join(ARCHITECTURES)})")
    for field, why in _UNREPRODUCED.items():
        if getattr(config, field):
            _refuse(f"{where}: field {field}={getattr(config, field)!r} is not supported by "
                    f"checkpoint agents ({why})")
    try:
        h, w = map_size(config.map)
    except ConfigError as err:
        _refuse(f"{where}: field {err}")
    if config.architecture == "gridnet" and (h, w) != GRIDNET_MAP_SIZE:
        _refuse(f"{where}: field architecture='gridnet' with map={config.map!r} ({h}x{w}); "
                "GridNet is fixed to 16x16")


# ------------------------------------------------------------------------------------------------
# The observation of a game state, with the run's frame history


@dataclasses.dataclass(frozen=True)
class Observer:
    """The network's input built from game states as training built it (`rollout.wrap_env`
    without augmentation): `env_config`'s observation of one state; with `frame_stack` k > 0 the
    last k frames' planes on the channel axis, newest first (`wrappers.FrameStack`: at a game's
    start the first frame fills the stack), then the reserved-cell plane once after the stack
    when `reserved_after` (`wrappers.ReservedPositionObs`). The frames are the agent's memory
    (`bot_state`): `first` gives it at a game's start, `observe` pushes the new state's frame."""

    env_config: env_lib.EnvConfig
    frame_stack: int = 0
    reserved_after: bool = False

    @classmethod
    def of(cls, config: TrainConfig) -> "Observer":
        return cls(rollout_lib.env_config(config), int(config.frame_stack),
                   bool(config.frame_stack and config.reserved_obs))

    def first(self, params, state, player):
        """The memory at a game starting at `state` (`()` without frame stacking)."""
        if not self.frame_stack:
            return ()
        planes = env_lib.observe_player(self.env_config, params, state, player).planes
        return jnp.concatenate([planes] * self.frame_stack, axis=-1)

    def observe(self, params, state, player, frames):
        """`(Observation, frames)`: `player`'s input at `state` given the memory `frames`."""
        obs = env_lib.observe_player(self.env_config, params, state, player)
        if not self.frame_stack:
            return obs, frames
        c = obs.planes.shape[-1]
        frames = jnp.concatenate([obs.planes, frames[..., :(self.frame_stack - 1) * c]], axis=-1)
        planes = frames
        if self.reserved_after:
            from jaxrts.env import observation as obs_lib  # noqa: PLC0415

            cell = obs_lib.reserved_cells(params, state).reshape(planes.shape[:-1] + (1,))
            planes = jnp.concatenate([planes, cell.astype(planes.dtype)], axis=-1)
        return obs.replace(planes=planes), frames


_HISTORY_INITS: dict[Observer, Callable] = {}


def _memory_init(observer: Observer) -> Callable:
    """The tournament's `init_state(params, player)`: no memory, or the frame stack of the map's
    initial state (every game starts there). One function object per observer, so agents of one
    program share a compile."""
    if not observer.frame_stack:
        return _no_memory
    if observer not in _HISTORY_INITS:
        from jaxrts.env import game as game_lib  # noqa: PLC0415

        def init_frames(params, player):
            return observer.first(params, game_lib.init(params), player)

        _HISTORY_INITS[observer] = init_frames
    return _HISTORY_INITS[observer]


# ------------------------------------------------------------------------------------------------
# The loaded policy


@dataclasses.dataclass(frozen=True)
class LoadedPolicy:
    """A trained network and the observation it was trained on.

    `params`: the network parameters (the `RunnerState.params` pytree, bit-identical to the
    saved ones); `policy`: `ppo.Policy` (the network and its hierarchical flag); `env_config`:
    what the learner saw (`rollout.env_config(config)`); `config`: the checkpoint's
    `TrainConfig`; `checkpoint`/`run_dir`/`update`: where it came from; `obs_shape`: (H, W, C)
    of the training observation."""

    config: TrainConfig
    policy: ppo.Policy
    env_config: env_lib.EnvConfig
    params: Any
    checkpoint: Path
    run_dir: Path | None
    update: int
    obs_shape: tuple[int, int, int]

    @property
    def observer(self) -> Observer:
        return Observer.of(self.config)

    def observe(self, game_params, state, player) -> env_lib.Observation:
        """`player`'s observation of `state`, as the learner saw it in training on that seat
        (frame-stacked: as at an episode's start, the frame repeated)."""
        o = self.observer
        return o.observe(game_params, state, player, o.first(game_params, state, player))[0]

    def program(self, deterministic: bool) -> Callable:
        """The shared `program(net_params, key, params, state, bot_state, player)`."""
        return _program(self.policy, self.observer, bool(deterministic))

    def act(self, key, game_params, state, player, deterministic: bool = False) -> AgentRows:
        """The agent's rows for one game state (the tournament policy with the memory of a game
        starting at `state`)."""
        memory = self.observer.first(game_params, state, player)
        rows, _ = self.program(deterministic)(self.params, key, game_params, state, memory, player)
        return rows

    def agent(self, deterministic: bool = False, name: str | None = None):
        """A tournament `JaxAgent` (kind "rows") playing this network on either seat."""
        import functools  # noqa: PLC0415

        from jaxrts.tournament.agents import JaxAgent  # noqa: PLC0415

        program = self.program(deterministic)
        if name is None:
            base = self.run_dir.name if self.run_dir is not None else self.checkpoint.name
            name = f"{base}@{self.update}"
        return JaxAgent(name=name, kind="rows", policy=functools.partial(program, self.params),
                        init_state=_memory_init(self.observer), program=program,
                        data=(self.params,),
                        deterministic=bool(deterministic))


def _no_memory(params, player):
    """A network agent keeps no memory between steps. One function object for every
    checkpoint agent: the tournament shares a compile only between agents with the same
    `init_state`."""
    return ()


_PROGRAMS: dict[tuple, Callable] = {}


def _program(policy: ppo.Policy, observer: Observer, deterministic: bool) -> Callable:
    """One program per (network, observation, sampling): same architecture and options give the
    same function object, so the tournament runner compiles it once for all such checkpoints.
    `bot_state` is the observer's memory (a frame-stacked agent's last frames, else `()`)."""
    key = (policy, observer, deterministic)
    if key in _PROGRAMS:
        return _PROGRAMS[key]

    def program(net_params, key, params, state, bot_state, player):
        obs, bot_state = observer.observe(params, state, player, bot_state)
        _check_fits(policy, net_params, obs.planes.shape, params)
        batched = jax.tree.map(lambda x: x[None], obs)
        # The keys the tournament and the Java mode hand out are typed (`wrap_key_data`);
        # training samples with raw uint32 keys. Use the raw form, so that one key gives the
        # same sample here and in the training code.
        if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
            key = jax.random.key_data(key)
        actions, _, _ = policy.act(net_params, key, batched, greedy=deterministic)
        return AgentRows(actions[0]), bot_state

    program.__qualname__ = program.__name__ = (
        f"checkpoint_policy[{policy.net.arch}{'-greedy' if deterministic else ''}]")
    _PROGRAMS[key] = program
    return program


_FITS: dict[tuple, Any] = {}


def _check_fits(policy: ppo.Policy, net_params, planes_shape, game_params) -> None:
    """Trace-time check that the network's parameters fit observations of this map's size (a
    convolutional network plays any map size; GridNet only 16x16): a clear error naming the map
    size instead of a shape failure deep inside flax."""
    shape = tuple(int(d) for d in planes_shape)
    key = (policy.net, shape)
    if key not in _FITS:
        try:
            _FITS[key] = jax.eval_shape(lambda k: policy.net.init(k, jnp.zeros((1,) + shape,
                                                                              jnp.float32)),
                                        jax.random.PRNGKey(0))
        except Exception as err:  # noqa: BLE001 - any failure means this input does not fit
            _FITS[key] = err
    want = _FITS[key]
    if isinstance(want, Exception):
        raise ValueError(f"checkpoint agent ({policy.net.arch}): the network cannot take a "
                         f"{shape[0]}x{shape[1]} map with {shape[2]} channels ({want})")
    got = [tuple(np.shape(x)) for x in jax.tree.leaves(net_params)]
    exp = [tuple(x.shape) for x in jax.tree.leaves(want)]
    if jax.tree.structure(net_params) != jax.tree.structure(want) or got != exp:
        raise ValueError(f"checkpoint agent ({policy.net.arch}): its parameters do not fit a "
                         f"{shape[0]}x{shape[1]} map with {shape[2]} channels (trained on "
                         f"another size); play it on its training map's size")


# ------------------------------------------------------------------------------------------------
# Loading


def _template(config: TrainConfig):
    """`(policy, env_config, abstract params, obs shape)` rebuilt from `config` as ppo does."""
    policy = ppo.make_policy(config)
    env_cfg = rollout_lib.env_config(config)
    env_params = rollout_lib.load_params(config)
    from jaxrts.env import game as game_lib  # noqa: PLC0415

    observer = Observer.of(config)

    def first_obs():
        state = game_lib.init(env_params.game)
        return observer.observe(env_params.game, state, 0,
                                observer.first(env_params.game, state, 0))[0]

    obs = jax.eval_shape(first_obs)
    batched = jax.tree.map(lambda s: jax.ShapeDtypeStruct((1,) + tuple(s.shape), s.dtype), obs)
    params = jax.eval_shape(policy.init, jax.random.PRNGKey(0), batched)
    return policy, env_cfg, params, tuple(int(d) for d in obs.planes.shape)


def _param_leaves(path: Path, meta: dict, template) -> list[int]:
    """Indices (in the saved state) of the network's leaves, after checking that they are
    exactly the rebuilt network's (paths, shapes, dtypes)."""
    saved = [(i, s) for i, s in enumerate(meta["leaves"])
             if isinstance(s, list) and s and isinstance(s[0], str)
             and (s[0] == _PREFIX or s[0].startswith(_PREFIX + "[") or s[0].startswith(_PREFIX + "."))]
    if not saved:
        _refuse(f"checkpoint {path}: {ckpt.META_FILE} field leaves has no network parameters "
                f"(no leaf under {_PREFIX})")
    spec = [[_PREFIX + p, shape, dtype] for p, shape, dtype in ckpt.leaf_spec(template)]
    got = [s for _, s in saved]
    if got != spec:
        diff = [f"{s[0]} {s[1]} {s[2]} (saved) != {t[1]} {t[2]} (rebuilt)"
                for s, t in zip(got, spec) if s != t][:5]
        if len(got) != len(spec):
            diff.insert(0, f"{len(got)} parameter leaves saved, {len(spec)} in the rebuilt network")
        _refuse(f"checkpoint {path}: network layout differs from the one its config builds: "
                + "; ".join(diff))
    return [i for i, _ in saved]


def _check_files(path: Path, meta: dict) -> None:
    bad = ckpt.corrupt_files(path, meta)
    if bad:
        _refuse(f"checkpoint {path}: corrupt or incomplete files: {', '.join(bad[:5])}")


def _restore_params(path: Path, indices: list[int], template):
    import orbax.checkpoint as ocp  # noqa: PLC0415

    leaves_t = jax.tree.leaves(template)
    keys = [f"{i:06d}" for i in indices]
    abstract = {k: jax.ShapeDtypeStruct(t.shape, t.dtype) for k, t in zip(keys, leaves_t)}
    args = ocp.args.PyTreeRestore(
        item=abstract, restore_args={k: ocp.RestoreArgs(restore_type=np.ndarray) for k in keys},
        partial_restore=True)
    try:
        restored = ocp.PyTreeCheckpointer().restore((path / ckpt.STATE_DIR).absolute(), args=args)
    except Exception as err:  # noqa: BLE001 - orbax raises many types for damaged data
        _refuse(f"checkpoint {path}: orbax could not read the network parameters "
                f"({type(err).__name__}: {err})")
    leaves = []
    for k, t in zip(keys, leaves_t):
        x = restored.get(k) if isinstance(restored, dict) else None
        if x is None or tuple(np.shape(x)) != tuple(t.shape) or np.dtype(x.dtype) != np.dtype(t.dtype):
            _refuse(f"checkpoint {path}: parameter leaf {k} restored with the wrong shape/dtype")
        leaves.append(jnp.asarray(x))
    return jax.tree.unflatten(jax.tree.structure(template), leaves)


def load_policy(path: str | Path) -> LoadedPolicy:
    """The trained network of a run directory (its newest checkpoint) or of one checkpoint
    directory, with the observation it was trained on. Raises `CheckpointError` (naming the file
    and field) for anything corrupt, incomplete or incompatible; see the module docstring."""
    ck_dir, run_dir = resolve_checkpoint(path)
    meta = ckpt.read_meta(ck_dir)
    try:
        config = from_dict(meta["config"])
    except (ConfigError, TypeError, AttributeError) as err:
        _refuse(f"checkpoint {ck_dir}: {ckpt.META_FILE} field config cannot be read ({err})")
    if run_dir is not None:
        run_config = _run_config(run_dir)
        conflicts = ckpt.config_conflicts(config, run_config)
        if conflicts:
            _refuse(f"{run_dir / CONFIG_FILE} does not describe the run of checkpoint {ck_dir}: "
                    + "; ".join(c.replace("(now)", f"({CONFIG_FILE})") for c in conflicts))
    _check_playable(config, f"checkpoint {ck_dir} ({ckpt.META_FILE} config)")
    ckpt.check_maps(f"checkpoint {ck_dir}", meta.get("maps"), config)
    policy, env_cfg, template, obs_shape = _template(config)
    indices = _param_leaves(ck_dir, meta, template)
    _check_files(ck_dir, meta)
    params = _restore_params(ck_dir, indices, template)
    bad = ckpt.nonfinite_leaves(params)
    if bad:
        _refuse(f"checkpoint {ck_dir}: non-finite network parameters (NaN or infinity) in leaf "
                f"{_PREFIX}{bad[0]}{f' and {len(bad) - 1} more' if len(bad) > 1 else ''}; the run "
                "diverged before this checkpoint was saved")
    return LoadedPolicy(config=config, policy=policy, env_config=env_cfg, params=params,
                        checkpoint=ck_dir, run_dir=run_dir, update=int(meta["update"]),
                        obs_shape=obs_shape)


# ------------------------------------------------------------------------------------------------
# The tournament's loader


def checkpoint_loader(path, config_dict, deterministic: bool):
    """`jaxrts.tournament.agents`' loader: a trainer run (or checkpoint) directory as a "rows"
    `JaxAgent`. A `config.json` without the `config` object a trainer run writes is not this
    loader's (None: another loader may read it); a trainer run's checkpoint that cannot be loaded
    is refused with the reason (`CheckpointError`), which the tournament reports."""
    path = Path(path)
    if not (isinstance(config_dict, dict) and isinstance(config_dict.get("config"), dict)):
        return None
    return load_policy(path).agent(deterministic=deterministic)


def _register() -> None:
    try:
        from jaxrts.tournament.agents import register_checkpoint_loader  # noqa: PLC0415
    except ImportError:  # the tournament package is optional for training
        return
    register_checkpoint_loader(checkpoint_loader)


_register()
