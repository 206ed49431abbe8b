"""The learner's env batch as opponent groups, and one rollout step of all of them.

The batch of `config.num_envs` learner envs is a concatenation of groups (`config.opponent_groups`):
each bot group is a `SingleAgentEnv` with its own bot, vmapped over that group's envs only (a bot
is never computed for envs that do not play it), and the self-play group is a `SelfPlayEnv`
vmapped over `num_selfplay_envs // 2` games whose two seats are two consecutive learner envs.
The network sees one concatenated batch of observations per step; its actions are split back by
group. Every group is batched with `vmap_games` (the engine's fast loops).

Per learner env the rollout records, besides the PPO data, the running episode return, its raw
reward components, and the outcome when an episode ends (win / draw / loss from the learner's
seat), so per-group win rates and per-component returns come out of the compiled rollout.
Every env carries the run's observation wrappers (`wrap_env`: frame stack, symmetry
augmentation), and a step also returns the auxiliary heads' game targets (`aux.py`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxrts.env import env as env_lib
from jaxrts.env import maps as maps_lib
from jaxrts.env import rewards as rewards_lib
from jaxrts.env import wrappers
from jaxrts.env.batching import vmap_games
from jaxrts.train import aux as aux_lib
from jaxrts.train.config import ConfigError, OpponentGroup, TrainConfig, opponent_groups

# A bot: (policy, init) with policy(key, game_params, game_state, bot_state, player) ->
# (ActionList, bot_state) and init(game_params) -> bot_state.
Bot = tuple[Callable[..., Any], Callable[[Any], Any]]


def registry_bots() -> dict[str, Bot]:
    """`{canonical name: (policy, init)}` from `jaxrts.agents.registry` (empty if absent)."""
    from jaxrts.train.config import canonical_bot  # noqa: PLC0415

    try:
        from jaxrts.agents import registry  # noqa: PLC0415
    except ImportError:
        return {}
    out = {}
    for name, entry in getattr(registry, "BOTS", {}).items():
        canon = canonical_bot(name)
        if canon is None:
            continue
        policy, init = _bot_entry(registry, name, entry)
        out.setdefault(canon, (policy, init))
    return out


def _bot_entry(registry, name, entry) -> Bot:
    """Accept the registry's entry as `(policy, init)`, an object with `.policy`/`.init`, or a bare
    policy (then `registry.init_bot_state(name, params)` or an empty memory)."""
    if isinstance(entry, tuple) and len(entry) == 2:
        return entry
    policy = getattr(entry, "policy", entry)
    init = (getattr(entry, "init_bot_state", None) or getattr(entry, "init", None)
            or getattr(entry, "init_state", None))
    if init is None:
        fn = getattr(registry, "init_bot_state", None)
        init = (lambda p, _n=name, _f=fn: _f(_n, p)) if fn is not None else (lambda p: ())
    return policy, init


def env_config(config: TrainConfig) -> env_lib.EnvConfig:
    """The env side of a `TrainConfig` (observation encoding, masks, reward options).

    The masks are always the packed form (3 uint32 words per cell; the network unpacks them):
    the same masks, so the same training, with the rollout buffer's masks 26x smaller (at 4,096
    envs x 64 steps on 16x16, 5.2 GB of bools against 0.8 GB).

    With `--frame-stack` the reserved-cell plane is not part of each frame: `wrap_env` appends
    it once, after the stack (the thesis's wrapper order)."""
    return env_lib.EnvConfig(
        encoding="extended" if config.extended_obs else "standard",
        reserved_channel=config.reserved_obs and not config.frame_stack,
        filtered_masks=config.filtered_masks,
        packed_masks=True,
    )


def wrap_env(env, config: TrainConfig, train: bool = True):
    """The observation wrappers of `config` around a bare env, in the thesis's order (§7.6,
    `wrapper_factory.apply_env_wrappers`): `FrameStack(k)` (`--frame-stack k`), then the
    reserved-cell plane once after the stack (`--reserved-obs` with frame stacking; without it the
    env config's own plane is the same one), then `SymmetryAugmentation` (`--augment-symmetry`,
    one flip mode per env per episode; `train=False` leaves it out: evaluation plays unflipped,
    as the thesis does)."""
    if config.frame_stack:
        env = wrappers.FrameStack(env, config.frame_stack)
        if config.reserved_obs:
            env = wrappers.ReservedPositionObs(env)
    if train and config.augment_symmetry:
        env = wrappers.SymmetryAugmentation(env)
    return env


def reward_weights(config: TrainConfig) -> tuple[float, ...]:
    """The dense reward weights: `reward_weight`, else Table 7.4, with `--reward-unit-build-time`
    scaling (Light 4.0, Heavy 6.0, Ranged 5.25)."""
    w = list(config.reward_weight if config.reward_weight is not None else rewards_lib.DEFAULT_WEIGHTS)
    if config.reward_unit_build_time:
        w[rewards_lib.PRODUCE_LIGHT] = 4.0
        w[rewards_lib.PRODUCE_HEAVY] = 6.0
        w[rewards_lib.PRODUCE_RANGED] = 5.25
    return tuple(w)


def load_params(config: TrainConfig) -> env_lib.EnvParams:
    game = maps_lib.load_map(config.map, max_cycles=config.max_steps)
    return env_lib.make_params(game, env_config(config), reward_weights(config))


@struct.dataclass
class EnvStats:
    """Running per-learner-env episode accumulators (reset when an episode ends)."""

    ret: jnp.ndarray  # (B,) float32, scalar reward so far this episode
    raw: jnp.ndarray  # (B, 9) float32, raw components so far


@struct.dataclass
class StepOut:
    """What a step gives per learner env (leading axis B)."""

    reward: jnp.ndarray  # (B,)
    terminated: jnp.ndarray  # (B,) bool
    truncated: jnp.ndarray  # (B,) bool
    final_obs: Any  # Observation (B, ...)
    winner: jnp.ndarray  # (B,) int, -1 draw / not over
    seat: jnp.ndarray  # (B,) int32, the learner's seat in the step
    raw: jnp.ndarray  # (B, 9)
    length: jnp.ndarray  # (B,) int32, the episode's length so far (incl. this step)
    cost: jnp.ndarray  # (B,) float32, the cost head's reward (info["cost_reward"])
    aux: Any = None  # {name: (B, ...)} the auxiliary heads' game targets (`aux.game_targets`)


@dataclasses.dataclass(frozen=True)
class EnvBatch:
    """The static description of the learner's env batch; `reset`/`step` are pure."""

    config: TrainConfig
    groups: tuple[OpponentGroup, ...]
    envs: tuple[Any, ...]  # one env object per group
    env_cfg: env_lib.EnvConfig

    @property
    def num_envs(self) -> int:
        return sum(g.num_envs for g in self.groups)

    def group_index(self) -> np.ndarray:
        """(B,) int32: the group of each learner env (static)."""
        return np.concatenate([np.full(g.num_envs, i, np.int32) for i, g in enumerate(self.groups)])

    def _games(self, g: OpponentGroup) -> int:
        return g.num_envs // 2 if g.kind == "selfplay" else g.num_envs

    def reset(self, key, params: env_lib.EnvParams):
        keys = jax.random.split(key, len(self.groups))
        states, obs = [], []
        for g, env, k in zip(self.groups, self.envs, keys):
            o, s = vmap_games(env.reset, in_axes=(0, None))(jax.random.split(k, self._games(g)), params)
            states.append(s)
            obs.append(_flatten_seats(o) if g.kind == "selfplay" else o)
        return tuple(states), _concat(obs)

    def step(self, key, states, action, params: env_lib.EnvParams):
        """All groups one step: `action` (B, HW, 7) → (states, obs (B, ...), StepOut)."""
        keys = jax.random.split(key, len(self.groups))
        new_states, obs, outs = [], [], []
        start = 0
        for g, env, k, s in zip(self.groups, self.envs, keys, states):
            a = action[start:start + g.num_envs]
            start += g.num_envs
            n = self._games(g)
            if g.kind == "selfplay":
                a = a.reshape((n, 2) + a.shape[1:])
            o, s2, r, term, trunc, info = vmap_games(env.step, in_axes=(0, 0, 0, None))(
                jax.random.split(k, n), s, a, params)
            if g.kind == "selfplay":
                seat = jnp.tile(jnp.arange(2, dtype=jnp.int32), n)
                out = StepOut(reward=r.reshape(-1), terminated=jnp.repeat(term, 2), truncated=jnp.repeat(trunc, 2),
                              final_obs=_flatten_seats(info["final_observation"]),
                              winner=jnp.repeat(info["winner"].astype(jnp.int32), 2), seat=seat,
                              raw=info["raw_rewards"].reshape(-1, info["raw_rewards"].shape[-1]),
                              length=jnp.repeat(info["episode_length"], 2),
                              cost=info["cost_reward"].reshape(-1))
                o = _flatten_seats(o)
            else:
                out = StepOut(reward=r, terminated=term, truncated=trunc, final_obs=info["final_observation"],
                              winner=info["winner"].astype(jnp.int32), seat=info["learner_seat"].astype(jnp.int32),
                              raw=info["raw_rewards"], length=info["episode_length"],
                              cost=info["cost_reward"])
            out = out.replace(aux=self._aux_targets(g, s, info, params))
            new_states.append(s2)
            obs.append(o)
            outs.append(out)
        return tuple(new_states), _concat(obs), _concat(outs)


    def _aux_targets(self, g: OpponentGroup, prev, info, params: env_lib.EnvParams) -> dict:
        """The auxiliary game targets of a group's learner envs (`aux.batch_targets`): from the
        pre-step states `prev` (what the observations were made on), the step's issue trace,
        the learner's seats and, under augmentation, the episodes' flip modes."""
        names = aux_lib.heads(self.config)
        issued = info["step_info"].issued_type
        modes = info.get("symmetry_mode")
        if g.kind == "selfplay":
            return aux_lib.batch_targets(names, params.game, prev.game, issued, None, modes,
                                         two_seats=True)
        return aux_lib.batch_targets(names, params.game, prev.game, issued,
                                     info["learner_seat"], modes)


def _flatten_seats(tree):
    """(G, 2, ...) → (2G, ...): the two seats of each self-play game become consecutive envs."""
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), tree)


def _concat(trees):
    if len(trees) == 1:
        return trees[0]
    return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=0), *trees)


def make_env_batch(config: TrainConfig, bots: dict[str, Bot] | None = None) -> EnvBatch:
    """The env batch of `config`'s opponent groups; `bots` maps canonical names to `(policy,
    init)` (default: `jaxrts.agents.registry`)."""
    bots = registry_bots() if bots is None else bots
    cfg = env_config(config)
    groups = opponent_groups(config)
    envs = []
    for g in groups:
        if g.kind == "selfplay":
            envs.append(wrap_env(env_lib.SelfPlayEnv(cfg), config))
            continue
        if g.name not in bots:
            raise ConfigError(f"opponents: bot {g.name!r} has no JAX policy (available: "
                              f"{', '.join(sorted(bots)) or 'none'})")
        policy, init = bots[g.name]
        seat = {0: "p0", 1: "p1", "alternate": "alternate"}[g.seat]
        envs.append(wrap_env(env_lib.SingleAgentEnv(cfg, opponent=policy, seat=seat,
                                                     opponent_init=init), config))
    return EnvBatch(config=config, groups=groups, envs=tuple(envs), env_cfg=cfg)
