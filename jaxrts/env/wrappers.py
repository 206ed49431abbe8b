"""Composable wrappers around the RL envs (thesis §7.6), in the gymnax 1.0 shape.

Every wrapper keeps the env API:

    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)

and works for both `SelfPlayEnv` (leading seat axis of 2) and `SingleAgentEnv`, with `params` the
env's `EnvParams` and everything jittable and vmappable (batch with `vmap_games`, as for the bare
envs). A wrapper's state is a small `flax.struct` dataclass holding the inner state as `env_state`
plus its own fields; attributes it does not have are read from the inner state, so
`state.game` and `state.learner_seat` still work through any stack of wrappers.

- `StatsRecorder(env, gamma)`: per-component raw and discounted sums of `info["raw_rewards"]`,
  the weighted and discounted returns, the length and the outcome of each episode, reported in
  `info["episode"]` (with `info["episode_done"]`) at the step that ends it.
- `FrameStack(env, k)`: the last `k` observation planes on the channel axis (newest first),
  refilled with the new episode's first planes at every reset; masks are not stacked.
- `ReservedPositionObs(env)`: one more channel flagging the cells reserved by pending MOVE and
  PRODUCE assignments of either player (`observation.reserved_cells`, what filtered masks remove).
- `SymmetryAugmentation(env)`: one flip mode per episode, drawn at reset and at every auto-reset;
  the policy sees flipped planes and masks, its actions are unflipped before the env gets them.

The thesis's order is `SymmetryAugmentation(ReservedPositionObs(FrameStack(StatsRecorder(env))))`
(its `wrapper_factory.apply_env_wrappers`); any order works. Each wrapper names its channels
(`obs_channel_names`), so `SymmetryAugmentation` finds the direction one-hots of the extended
encoding in every stacked frame.

Auto-reset: the env returns the new episode's first observation and the terminal one in
`info["final_observation"]`; every wrapper transforms both, the terminal one as part of the
episode that ended (its frames, its reservations, its flip mode).
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.env import masks as masks_lib
from jaxrts.env import observation as obs_lib
from jaxrts.env import symmetry as sym
from jaxrts.env.batching import batch_any


# ------------------------------------------------------------------------------------------------
# Base classes.

class Wrapper:
    """Holds the inner env and forwards attribute reads (`config`, `num_players`, ...) to it.
    `observe` is not forwarded: the inner env's observation is not the wrapped one."""

    _NOT_FORWARDED = ("observe",)

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        if name.startswith("_") or name in self._NOT_FORWARDED:
            raise AttributeError(f"{type(self).__name__} has no attribute {name!r}"
                                 + (" (the inner env's observation is not the wrapped one)"
                                    if name in self._NOT_FORWARDED else ""))
        return getattr(self._env, name)

    @property
    def unwrapped(self):
        """The bare env under every wrapper."""
        env = self._env
        while isinstance(env, Wrapper):
            env = env._env
        return env

    @property
    def obs_channel_names(self) -> tuple[str, ...]:
        """Names of the planes' channels as this wrapper returns them."""
        return channel_names_of(self._env)

    def reset(self, key, params):
        return self._env.reset(key, params)

    def step(self, key, state, action, params):
        return self._env.step(key, state, action, params)


def channel_names_of(env) -> tuple[str, ...]:
    """The channel names of `env`'s observation planes: a wrapper's `obs_channel_names`, or the
    bare env's `observation.channel_names` for its config."""
    if isinstance(env, Wrapper):
        return env.obs_channel_names
    cfg = env.config
    return obs_lib.channel_names(cfg.encoding, cfg.terrain_planes, cfg.reserved_channel)


class _ForwardState:
    """Mixin of the wrapper states: fields they do not have are read from `env_state`."""

    def __getattr__(self, name):
        if name.startswith("__") or name == "env_state":
            raise AttributeError(name)
        return getattr(self.env_state, name)


def _done(terminated, truncated):
    return jnp.logical_or(terminated, truncated)


def _select(cond, a, b):
    return jax.tree.map(lambda x, y: jnp.where(cond, x, y), a, b)


# ------------------------------------------------------------------------------------------------
# StatsRecorder.

@struct.dataclass
class EpisodeStats:
    """One episode's totals. `raw_return`/`discounted_raw_return` `(..., 9)`: per reward
    component (`rewards.COMPONENT_NAMES`), sum of r_{t+1} and of gamma^t r_{t+1} over the
    episode's steps t = 0, 1, ...; `return_`/`discounted_return`: the same for the weighted
    reward the env returns; `length`: steps; `outcome`: +1 win, -1 loss, 0 draw or time limit,
    from the learner's seat (single-agent) or per seat (self-play, `(2,)`)."""

    raw_return: jnp.ndarray
    discounted_raw_return: jnp.ndarray
    return_: jnp.ndarray
    discounted_return: jnp.ndarray
    length: jnp.ndarray
    outcome: jnp.ndarray


@struct.dataclass
class StatsState(_ForwardState):
    env_state: Any
    running: EpisodeStats  # the running episode's partial sums (outcome unused)
    discount: jnp.ndarray  # () float32, gamma^t for the next step
    last: EpisodeStats  # the last finished episode (zeros before the first one ends)


class StatsRecorder(Wrapper):
    """Records each episode's raw and discounted per-component reward sums, returns, length and
    outcome (thesis §7.6). `info["episode_done"]` is True at the step that ends an episode, and
    `info["episode"]` (an `EpisodeStats`) holds that episode's totals there; at other steps it
    holds the last finished episode's (zeros before the first), as gymnax's `LogWrapper` does, so
    a trainer averages `info["episode"]` where `info["episode_done"]`. Observations, rewards and
    dynamics are untouched."""

    def __init__(self, env, gamma: float = 0.99):
        super().__init__(env)
        if not 0.0 <= float(gamma) <= 1.0:
            raise ValueError(f"StatsRecorder: gamma must be in [0, 1], got {gamma!r}")
        self.gamma = float(gamma)

    def _zeros(self) -> EpisodeStats:
        two = self._env.num_players == 2
        lead = (2,) if two else ()
        f = jnp.float32
        return EpisodeStats(raw_return=jnp.zeros(lead + (9,), f),
                            discounted_raw_return=jnp.zeros(lead + (9,), f),
                            return_=jnp.zeros(lead, f), discounted_return=jnp.zeros(lead, f),
                            length=jnp.zeros((), jnp.int32), outcome=jnp.zeros(lead, jnp.int32))

    def reset(self, key, params):
        obs, state = self._env.reset(key, params)
        zeros = self._zeros()
        return obs, StatsState(env_state=state, running=zeros,
                               discount=jnp.ones((), jnp.float32), last=zeros)

    def _outcome(self, info):
        """+1 / -1 / 0 from the seat's point of view (the finished episode's seat)."""
        winner = info["winner"].astype(jnp.int32)
        seat = (jnp.arange(2, dtype=jnp.int32) if self._env.num_players == 2
                else jnp.asarray(info["learner_seat"], jnp.int32))
        return jnp.where(winner == seat, 1, jnp.where(winner >= 0, -1, 0)).astype(jnp.int32)

    def step(self, key, state: StatsState, action, params):
        obs, env_state, reward, terminated, truncated, info = self._env.step(
            key, state.env_state, action, params)
        raw = info["raw_rewards"].astype(jnp.float32)
        run, d = state.running, state.discount
        ep = EpisodeStats(raw_return=run.raw_return + raw,
                          discounted_raw_return=run.discounted_raw_return + d * raw,
                          return_=run.return_ + reward,
                          discounted_return=run.discounted_return + d * reward,
                          length=run.length + 1, outcome=self._outcome(info))
        done = _done(terminated, truncated)
        last = _select(done, ep, state.last)
        running = _select(done, self._zeros(), ep)
        discount = jnp.where(done, 1.0, d * self.gamma).astype(jnp.float32)
        info = dict(info, episode=last, episode_done=done)
        return obs, StatsState(env_state=env_state, running=running, discount=discount,
                               last=last), reward, terminated, truncated, info


# ------------------------------------------------------------------------------------------------
# FrameStack.

@struct.dataclass
class FrameStackState(_ForwardState):
    env_state: Any
    frames: jnp.ndarray  # (..., Hp, Wp, k*C): the last k planes, newest first


class FrameStack(Wrapper):
    """The last `k` observation planes stacked on the channel axis, `(..., Hp, Wp, k*C)`, newest
    first (thesis §7.6), so the current frame keeps the unstacked channel indices (the entity
    networks read their unit planes there). At reset and at every auto-reset the stack is filled with the new
    episode's first planes; `info["final_observation"]` gets the ended episode's last `k` planes.
    Masks are not stacked: they depend on the current state only."""

    def __init__(self, env, k: int):
        super().__init__(env)
        if not (isinstance(k, int) and k >= 1):
            raise ValueError(f"FrameStack: k must be an int >= 1, got {k!r}")
        self.k = k

    @property
    def obs_channel_names(self) -> tuple[str, ...]:
        inner = channel_names_of(self._env)
        return tuple(f"t-{i}/{name}" for i in range(self.k) for name in inner)

    def _fill(self, planes):
        return jnp.concatenate([planes] * self.k, axis=-1)

    def reset(self, key, params):
        obs, state = self._env.reset(key, params)
        frames = self._fill(obs.planes)
        return obs.replace(planes=frames), FrameStackState(env_state=state, frames=frames)

    def step(self, key, state: FrameStackState, action, params):
        obs, env_state, reward, terminated, truncated, info = self._env.step(
            key, state.env_state, action, params)
        c = obs.planes.shape[-1]
        older = state.frames[..., :(self.k - 1) * c]
        final = info["final_observation"]
        final_frames = jnp.concatenate([final.planes, older], axis=-1)
        frames = jnp.where(_done(terminated, truncated), self._fill(obs.planes),
                           jnp.concatenate([obs.planes, older], axis=-1))
        info = dict(info, final_observation=final.replace(planes=final_frames))
        return (obs.replace(planes=frames), FrameStackState(env_state=env_state, frames=frames),
                reward, terminated, truncated, info)


# ------------------------------------------------------------------------------------------------
# ReservedPositionObs.

@struct.dataclass
class ReservedState(_ForwardState):
    env_state: Any


class ReservedPositionObs(Wrapper):
    """One more channel, `observation.RESERVED_CHANNEL`, flagging the cells reserved by pending
    MOVE/PRODUCE assignments of either player (thesis §7.6: what filtered masks exclude, made
    visible). It is the same plane as `EnvConfig(reserved_channel=True)` puts last, added here
    after whatever the inner wrappers did (after stacking, once, as in the thesis).

    The terminal observation's channel is the terminal state's, read from
    `info["final_state"]` (the game state before the auto-reset), which the env must report."""

    def __init__(self, env):
        super().__init__(env)
        names = channel_names_of(env)
        if obs_lib.RESERVED_CHANNEL in names:
            raise ValueError("ReservedPositionObs: the observation already has a "
                             f"{obs_lib.RESERVED_CHANNEL!r} channel (EnvConfig.reserved_channel "
                             "or a second ReservedPositionObs)")

    @property
    def obs_channel_names(self) -> tuple[str, ...]:
        return channel_names_of(self._env) + (obs_lib.RESERVED_CHANNEL,)

    @staticmethod
    def _append(obs, params, game):
        planes = obs.planes
        hp, wp = planes.shape[-3], planes.shape[-2]
        cell = obs_lib.reserved_cells(params.game, game).reshape(hp, wp, 1).astype(planes.dtype)
        cell = jnp.broadcast_to(cell, planes.shape[:-1] + (1,))
        return obs.replace(planes=jnp.concatenate([planes, cell], axis=-1))

    def reset(self, key, params):
        obs, state = self._env.reset(key, params)
        return self._append(obs, params, state.game), ReservedState(env_state=state)

    def step(self, key, state: ReservedState, action, params):
        obs, env_state, reward, terminated, truncated, info = self._env.step(
            key, state.env_state, action, params)
        if "final_state" not in info:
            raise ValueError("ReservedPositionObs needs info['final_state'] (the terminal game "
                             "state, before the auto-reset) from the env it wraps, to give "
                             "info['final_observation'] the terminal reservations")
        info = dict(info, final_observation=self._append(info["final_observation"], params,
                                                         info["final_state"]))
        return (self._append(obs, params, env_state.game), ReservedState(env_state=env_state),
                reward, terminated, truncated, info)


# ------------------------------------------------------------------------------------------------
# SymmetryAugmentation.

@struct.dataclass
class SymmetryState(_ForwardState):
    env_state: Any
    mode: jnp.ndarray  # () int32, this episode's flip mode (symmetry.IDENTITY ... ROTATE_180)


class SymmetryAugmentation(Wrapper):
    """One flip mode per episode (thesis §7.6, §9.6), drawn uniformly from `modes` at reset and at
    every auto-reset and kept in the wrapper state. The policy sees the observation in the flipped
    frame (planes mirrored on the true board, direction channels permuted, masks' cells,
    direction blocks and 7x7 attack grid mirrored) and acts in that frame; its rows are unflipped
    (`symmetry.unflip_action`) before the env issues them, so the game itself never changes.

    `info["symmetry_mode"]` is the mode of the step just taken; `info["final_observation"]` is
    flipped with the ended episode's mode where an episode ended (elsewhere it is the returned
    observation, as the env's), the returned observation with the new episode's. For training
    only: evaluate unwrapped (the thesis does too)."""

    def __init__(self, env, modes: Sequence[int] = (0, 1, 2, 3)):
        super().__init__(env)
        modes = tuple(int(m) for m in modes)
        if not modes or any(not 0 <= m < sym.NUM_MODES for m in modes):
            raise ValueError(f"SymmetryAugmentation: modes must be a non-empty subset of "
                             f"0..{sym.NUM_MODES - 1} {sym.MODE_NAMES}, got {modes}")
        self.modes = modes
        self._names = channel_names_of(env)

    def _draw(self, key):
        i = jax.random.randint(key, (), 0, len(self.modes))
        return jnp.asarray(self.modes, jnp.int32)[i]

    def _flip(self, obs, mode, params):
        g = params.game
        perm = sym.obs_channel_permutation(mode, self._names)
        mask, source = sym.flip_mask(masks_lib.bool_mask(obs.action_mask), obs.source_mask, mode, g)
        if masks_lib.is_packed(obs.action_mask):
            mask = masks_lib.pack_mask(mask)
        return obs.replace(planes=sym.flip_obs(obs.planes, mode, g, perm), action_mask=mask,
                           source_mask=source)

    def reset(self, key, params):
        k_env, k_mode = jax.random.split(key)
        obs, state = self._env.reset(k_env, params)
        mode = self._draw(k_mode)
        return self._flip(obs, mode, params), SymmetryState(env_state=state, mode=mode)

    def step(self, key, state: SymmetryState, action, params):
        k_env, k_mode = jax.random.split(key)
        engine_action = sym.unflip_action(jnp.asarray(action), state.mode, params.game)
        obs, env_state, reward, terminated, truncated, info = self._env.step(
            k_env, state.env_state, engine_action, params)
        done = _done(terminated, truncated)
        mode = jnp.where(done, self._draw(k_mode), state.mode)
        flipped = self._flip(obs, mode, params)
        # The terminal observation only means something where an episode ended; elsewhere it is
        # the returned observation (the env's convention), already flipped with the same mode.
        # So the second flip (the masks' gathers are most of this wrapper's cost) only runs on
        # steps where some game of the batch ended (`batch_any` under `vmap_games`).
        final = jax.lax.cond(
            batch_any(done),
            lambda _: _select(done, self._flip(info["final_observation"], state.mode, params),
                              flipped),
            lambda _: flipped, None)
        info = dict(info, symmetry_mode=state.mode, final_observation=final)
        return (flipped, SymmetryState(env_state=env_state, mode=mode), reward, terminated,
                truncated, info)


__all__ = ["EpisodeStats", "FrameStack", "FrameStackState", "ReservedPositionObs",
           "ReservedState", "StatsRecorder", "StatsState", "SymmetryAugmentation",
           "SymmetryState", "Wrapper", "channel_names_of"]
