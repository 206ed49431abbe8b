"""MicroRTS as RL environments in the gymnax 1.0 shape: self-play and learner-vs-opponent.

Both envs are stateless objects holding only static configuration (`EnvConfig`); everything
that changes lives in the state pytree and everything per map in `EnvParams`, so a batch can mix
maps of one padded size (`jaxrts.env.maps.stack_params` + a vmap over params). The API:

    params = env.default_params  # or make_params(load_map(...), config)
    obs, state = env.reset(key, params)
    obs, state, reward, terminated, truncated, info = env.step(key, state, action, params)
    env.observation_space(params), env.action_space(params)  # gymnasium spaces: shapes, dtypes

`step` resets finished games itself; the observation it returns is then the new game's first one
and `info["final_observation"]` holds the terminal one (the value a truncated episode bootstraps
from), `info["final_state"]` the game state it was observed on (the post-cycle state, before
the reset; equal to the new state on steps that end nothing). `info["raw_rewards"]` holds the 9
reward components of each acting player, `info["cost_reward"]` the cost head's reward (the change
of the military score, `rewards.cost_reward`). For speed, batch with
`jaxrts.env.batching.vmap_games` rather than a plain `jax.vmap`: the results are identical, but the
engine's loops then run to the batch's longest instead of selecting whole states per iteration.

Issue order (docs/FIDELITY.md): player 0 is issued first, whoever sits there. Both players decide
on the pre-issue state; in self-play player 1's rows are decoded on the state holding player 0's
assignments (Java's `JNIGridnetClientSelfPlay`); a bot's list is issued as given after player 0
(Java's bot env, which only ever puts the agent on player 0 — here the learner may sit on either).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, Callable

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxrts.env import game as game_lib
from jaxrts.env import masks as masks_lib
from jaxrts.env import observation as obs_lib
from jaxrts.env import rewards as rewards_lib
from jaxrts.env.batching import batch_any
from jaxrts.env.rules import ROW_HIGH, check_action, check_rows
from jaxrts.env.state import ROW_LEN, AgentRows, GameParams, GameState

SEAT_MODES = ("p0", "p1", "alternate")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """What the learner sees and is rewarded for (static: changing it recompiles).

    `encoding`: "standard" (gym-microrts' 27 one-hot planes, plus the 2 terrain planes unless
    `terrain_planes=False`) or "extended" (73 channels); `reserved_channel` adds the cells
    reserved by in-progress actions; `pad_as_wall` marks padded cells as walls instead of zeros.
    `filtered_masks`: exclude destinations reserved by in-progress actions and produces the player
    cannot afford on top of pending costs (thesis §7.3). `packed_masks`: `Observation.action_mask`
    as 3 uint32 words per cell instead of 78 bools (`masks.unpack_mask` gives the bool form; the
    networks and wrappers accept either), 26x less memory to write, carry and store in a
    rollout buffer. `reward`: component options and weights.
    """

    encoding: str = "standard"
    terrain_planes: bool = True
    reserved_channel: bool = False
    pad_as_wall: bool = False
    filtered_masks: bool = False
    packed_masks: bool = False
    reward: rewards_lib.RewardConfig = dataclasses.field(default_factory=rewards_lib.RewardConfig)
    check_rows: bool = False
    """Debug: report GridNet row components out of range (`rules.check_rows`) from inside the
    jit, as a `RowRangeWarning` per step naming the first bad cell and component. Off by default:
    out-of-range values keep Java's semantics (docs/FIDELITY.md) and cost nothing to check."""

    def __post_init__(self):
        if self.encoding not in ("standard", "extended"):
            raise ValueError(f"EnvConfig.encoding must be 'standard' or 'extended', "
                             f"got {self.encoding!r}")

    @property
    def num_channels(self) -> int:
        return obs_lib.num_channels(self.encoding, self.terrain_planes, self.reserved_channel)


@struct.dataclass
class EnvParams:
    """Per-map data (the engine's `GameParams`) and the reward weights, both traced, so one
    compiled step serves a batch of maps and weight vectors."""

    game: GameParams
    reward_weights: jnp.ndarray  # (9,) float32


def make_params(game: GameParams, config: EnvConfig | None = None, reward_weights=None) -> EnvParams:
    """`EnvParams` for a loaded map (or a `stack_params` batch of maps: the weights are then
    repeated per map), with `config`'s reward weights unless given."""
    config = config or EnvConfig()
    w = config.reward.weights if reward_weights is None else reward_weights
    w = jnp.asarray(w, jnp.float32)
    k = len(rewards_lib.COMPONENT_NAMES)
    if w.shape != (k,):
        raise ValueError(f"reward_weights must have shape ({k},), got {w.shape}")
    return EnvParams(game=game, reward_weights=jnp.broadcast_to(w, jnp.shape(game.width) + (k,)))


@struct.dataclass
class Observation:
    """What a policy needs: the planes and the masks that go with them. Cells are `y*Wp + x`."""

    planes: jnp.ndarray  # (Hp, Wp, C)
    action_mask: jnp.ndarray  # (Hp*Wp, 78) bool, or (Hp*Wp, 3) uint32 with `packed_masks`
    source_mask: jnp.ndarray  # (Hp*Wp,) bool


def observe_player(config: EnvConfig, params: GameParams, state: GameState, player) -> Observation:
    """One player's `Observation` of `state` under `config`."""
    planes = obs_lib.observe(params, state, player, encoding=config.encoding,
                             terrain_planes=config.terrain_planes,
                             reserved_channel=config.reserved_channel,
                             pad_as_wall=config.pad_as_wall)
    cell_mask, source = masks_lib.action_masks(params, state, player,
                                               filtered=config.filtered_masks,
                                               packed=config.packed_masks)
    return Observation(planes=planes, action_mask=cell_mask, source_mask=source)


class RowRangeWarning(UserWarning):
    """`EnvConfig(check_rows=True)`: a step's action had components out of range."""


def _report_rows(rows) -> None:
    try:
        check_rows(rows)
    except ValueError as err:
        warnings.warn(f"env.step: {err}", RowRangeWarning, stacklevel=2)


def _check_rows(action, params: GameParams, lead: tuple[int, ...], debug: bool = False):
    """The env's action at its door, checked at trace time on static shapes and dtypes: GridNet
    rows `lead + (cells, 7)` of an integer dtype, as an array, a nested list or `AgentRows`. A
    wrong shape or a non-integer dtype (a float or NaN action would be truncated or become a
    no-op) is a ValueError naming the expected and the given (`rules.check_action`)."""
    if isinstance(action, AgentRows):
        action = action.rows
    elif isinstance(action, (list, tuple)):
        action = jnp.asarray(action)
    if not hasattr(action, "shape") or not hasattr(action, "dtype"):
        raise TypeError(f"action: expected GridNet rows (an integer array of shape "
                        f"{lead + (params.padded_height * params.padded_width, ROW_LEN)}), got "
                        f"{type(action).__name__}")
    check_action(params, AgentRows(action), "action", lead=lead)
    if debug:
        jax.debug.callback(_report_rows, action)
    # Integer rows go to the engine as they are (int8 rows are a quarter of int32's memory).
    return jnp.asarray(action)


def _select(done, a, b):
    return jax.tree.map(lambda x, y: jnp.where(done, x, y), a, b)


DEFAULT_MAP = "maps/16x16/basesWorkers16x16A.xml"


class _EnvSpaces:
    """gymnax's `Environment` extras for both envs: `default_params` and the spaces of one env's
    observation and action for given params (gymnasium spaces: shapes, dtypes and bounds; a
    valid action depends on the masks, so sample one with `masks.random_valid_rows`, not the
    action space)."""

    num_players: int
    config: EnvConfig

    @property
    def default_params(self) -> EnvParams:
        """basesWorkers16x16A, the thesis's main map (Table 6.1's cycle cap), with the config's
        reward weights."""
        from jaxrts.env.maps import load_map

        return make_params(load_map(DEFAULT_MAP), self.config)

    def _lead(self) -> tuple[int, ...]:
        return (2,) if self.num_players == 2 else ()

    def observation_space(self, params: EnvParams) -> gymnasium.spaces.Dict:
        """The `Observation` fields' spaces (a leading 2 in self-play): the planes (uint8 one-hot,
        or float32 for the extended encoding), the cell masks (bool, or 3 uint32 words per cell
        with `packed_masks`) and the source mask."""
        g = params.game
        lead, cells = self._lead(), g.padded_height * g.padded_width
        grid = lead + (g.padded_height, g.padded_width, self.config.num_channels)
        planes = (gymnasium.spaces.Box(0, 1, grid, np.uint8) if self.config.encoding == "standard"
                  else gymnasium.spaces.Box(-np.inf, np.inf, grid, np.float32))
        words = lead + (cells, masks_lib.PACKED_WORDS)
        mask = (gymnasium.spaces.Box(0, 2**32 - 1, words, np.uint32) if self.config.packed_masks
                else gymnasium.spaces.Box(0, 1, lead + (cells, masks_lib.MASK_LEN), np.bool_))
        return gymnasium.spaces.Dict({"planes": planes, "action_mask": mask,
                                      "source_mask": gymnasium.spaces.Box(0, 1, lead + (cells,),
                                                                          np.bool_)})

    def action_space(self, params: EnvParams) -> gymnasium.spaces.MultiDiscrete:
        """GridNet rows: per cell the 7 components' option counts (a leading 2 in self-play)."""
        g = params.game
        shape = self._lead() + (g.padded_height * g.padded_width, ROW_LEN)
        return gymnasium.spaces.MultiDiscrete(np.broadcast_to(np.asarray(ROW_HIGH), shape).copy())


@struct.dataclass
class SelfPlayState:
    game: GameState
    episode_length: jnp.ndarray  # () int32, steps of the running episode


class SelfPlayEnv(_EnvSpaces):
    """Two seats, both acting (the learner plays both, or two policies share one env).
    Observations, actions, rewards and `raw_rewards` have a leading axis of 2 (player 0 first)."""

    num_players = 2

    def __init__(self, config: EnvConfig | None = None):
        self.config = config or EnvConfig()

    def observe(self, params: EnvParams, game: GameState) -> Observation:
        # A vmap over the (traced) player writes both views straight into their stacked layout;
        # observing each player and stacking the two copied every plane and mask once more,
        # which cost more than computing them (12.8 vs 5.0 ms for 1,024 games).
        return jax.vmap(lambda p: observe_player(self.config, params.game, game, p))(
            jnp.arange(2, dtype=jnp.int32))

    def reset(self, key, params: EnvParams):
        del key  # the initial state of a map is fixed
        game = game_lib.init(params.game)
        return self.observe(params, game), SelfPlayState(game=game,
                                                          episode_length=jnp.zeros((), jnp.int32))

    def step(self, key, state: SelfPlayState, action, params: EnvParams):
        del key  # the engine is deterministic
        action = _check_rows(action, params.game, (2,), self.config.check_rows)
        prev = state.game
        game, step_info = game_lib.step_self_play(params.game, prev, action)
        raw = jnp.stack([rewards_lib.reward_components(params.game, prev, game, step_info, p,
                                                       self.config.reward) for p in (0, 1)])
        reward = raw @ params.reward_weights
        done = step_info.terminated | step_info.truncated
        final_obs = self.observe(params, game)
        length = state.episode_length + 1
        game_end = game
        game, obs = _auto_reset(params, game, final_obs, done, self.observe)
        cost = jnp.stack([rewards_lib.cost_reward(params.game, prev, game_end, p,
                                                  state.episode_length == 0) for p in (0, 1)])
        info = {"raw_rewards": raw, "cost_reward": cost, "final_observation": final_obs,
                "final_state": game_end, "winner": step_info.winner, "episode_length": length,
                "step_info": step_info}
        new_state = SelfPlayState(game=game, episode_length=jnp.where(done, 0, length))
        return obs, new_state, reward, step_info.terminated, step_info.truncated, info


def _auto_reset(params: EnvParams, game: GameState, final_obs, done, observe):
    """The new game's state and first observation where `done`. The reset observation is only
    computed when some game of the batch ended (`batch_any` under `vmap_games`)."""
    fresh = game_lib.init(params.game)

    def reset(_):
        return _select(done, fresh, game), _select(done, observe(params, fresh), final_obs)

    return jax.lax.cond(batch_any(done), reset, lambda _: (game, final_obs), None)


# An opponent: (key, game_params, game_state, opp_state, player) -> (AgentRows | ActionList, opp_state).
Opponent = Callable[[Any, GameParams, GameState, Any, Any], tuple[Any, Any]]


@struct.dataclass
class SingleAgentState:
    game: GameState
    learner_seat: jnp.ndarray  # () int32, 0 or 1 this episode
    opponent_state: Any
    episode_length: jnp.ndarray  # () int32


class SingleAgentEnv(_EnvSpaces):
    """The learner on one seat against `opponent`, a pure policy (a scripted bot of
    `jaxrts.agents` or a frozen network) whose memory travels in the env state.

    `seat`: "p0", "p1", or "alternate" (the seat flips each episode; the first seat is drawn from
    the reset key, so a batch starts about half on each side). `opponent_init(game_params)` gives
    the opponent's initial memory at every episode start (default: none).
    """

    num_players = 1

    def __init__(self, config: EnvConfig | None = None, opponent: Opponent | None = None,
                 seat: str = "p0", opponent_init: Callable[[GameParams], Any] | None = None):
        if opponent is None:
            raise ValueError("SingleAgentEnv needs an opponent policy "
                             "(key, game_params, game_state, opp_state, player) -> (action, opp_state)")
        if seat not in SEAT_MODES:
            raise ValueError(f"SingleAgentEnv.seat must be one of {SEAT_MODES}, got {seat!r}")
        self.config = config or EnvConfig()
        self.opponent = opponent
        self.seat = seat
        self.opponent_init = opponent_init or (lambda game_params: ())

    def observe(self, params: EnvParams, game: GameState, seat) -> Observation:
        return observe_player(self.config, params.game, game, seat)

    def _first_seat(self, key):
        if self.seat == "alternate":
            return jax.random.bernoulli(key).astype(jnp.int32)
        return jnp.asarray(0 if self.seat == "p0" else 1, jnp.int32)

    def reset(self, key, params: EnvParams):
        game = game_lib.init(params.game)
        seat = self._first_seat(key)
        state = SingleAgentState(game=game, learner_seat=seat,
                                 opponent_state=self.opponent_init(params.game),
                                 episode_length=jnp.zeros((), jnp.int32))
        return self.observe(params, game, seat), state

    def _seat(self, state: SingleAgentState):
        """The learner's seat this step: a Python int for a fixed seat (static, so the step
        issues and observes for known players), the state's traced seat when it alternates."""
        if self.seat == "alternate":
            return state.learner_seat
        return 0 if self.seat == "p0" else 1

    def step(self, key, state: SingleAgentState, action, params: EnvParams):
        action = _check_rows(action, params.game, (), self.config.check_rows)
        seat = self._seat(state)
        prev = state.game
        opp_action, opp_state = self.opponent(key, params.game, prev, state.opponent_state,
                                              1 - seat)
        game, step_info = game_lib.step_seated(params.game, prev, AgentRows(action), opp_action,
                                               seat)
        raw = rewards_lib.reward_components(params.game, prev, game, step_info, seat,
                                            self.config.reward)
        reward = raw @ params.reward_weights
        done = step_info.terminated | step_info.truncated
        final_obs = self.observe(params, game, seat)
        length = state.episode_length + 1
        fixed = self.seat != "alternate"
        next_seat = state.learner_seat if fixed else jnp.where(done, 1 - seat, seat)
        game_end = game
        game, obs = _auto_reset(params, game, final_obs, done,
                                lambda p, g: self.observe(p, g, seat if fixed else next_seat))
        opp_state = _select(done, self.opponent_init(params.game), opp_state)
        info = {"raw_rewards": raw, "final_observation": final_obs, "final_state": game_end,
                "cost_reward": rewards_lib.cost_reward(params.game, prev, game_end, seat,
                                                       state.episode_length == 0),
                "winner": step_info.winner, "learner_seat": state.learner_seat,
                "episode_length": length,
                "step_info": step_info}
        new_state = SingleAgentState(game=game, learner_seat=next_seat, opponent_state=opp_state,
                                     episode_length=jnp.where(done, 0, length))
        return obs, new_state, reward, step_info.terminated, step_info.truncated, info
