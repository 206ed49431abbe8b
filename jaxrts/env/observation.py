"""Observations of a game from one player's point of view: the layout (channel names and indices,
defined here once so networks, wrappers and tests import it) and `observe`.

Two encodings (thesis §7.2; the channel table with its sources is `docs/OBSERVATIONS.md`):

- **standard** (Table 7.1), uint8 one-hot: the 27 planes of gym-microrts 0.6.0
  (`GameState.getMatrixObservation` one-hot encoded with `num_planes = [5, 5, 3, 8, 6]`), then
  optionally 2 terrain planes `[passable, wall]` (29, the thesis's table; its runs' parameter
  counts imply 27, so the pair can be switched off).
- **extended** (Table 7.2), float32, 73 channels: the 13 per-cell features of the thesis's
  `ai.wrapper.GameStateWrapper.getVectorObservation` (RAISocketAI's), normalised and one-hot
  encoded as its `rl_vec_env._encode_extended_obs_batch` does, then each player's resources.

Ownership is always relative to the observer: own = 1, enemy = 2, neutral (resources) = 0 for
both players. gym 0.6.0's player-1 view shows resources as "own" (spec C14); that is a bug of the
observation only, and it is not reproduced.

Padding: cells outside the true board (a map padded into a larger batch) are all zero, as in the
thesis's padded env; with `pad_as_wall=True` they read exactly like an on-board wall cell.

An optional reserved-cell channel (thesis §7.6, `ReservedPositionObs`) flags the cells reserved
by pending MOVE/PRODUCE assignments of either player: what filtered masks exclude.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrts.env import unit_words
from jaxrts.env.state import ATTACK, HARVEST, MOVE, PRODUCE, RETURN, GameParams, GameState
from jaxrts.env.units import NUM_TYPES, TYPE_NAMES

ENCODINGS = ("standard", "extended")

# ------------------------------------------------------------------------------------------------
# Standard encoding: gym-microrts 0.6.0's 27 one-hot planes, then terrain.
_DIR_NAMES = ("up", "right", "down", "left")
_ACTION_NAMES = ("none", "move", "harvest", "return", "produce", "attack")
_TYPE_LOWER = tuple(t.lower() for t in TYPE_NAMES)

STANDARD_GYM_CHANNELS = (
    tuple(f"hp_{i}" for i in ("0", "1", "2", "3", "ge4"))
    + tuple(f"resources_{i}" for i in ("0", "1", "2", "3", "ge4"))
    + ("owner_none", "owner_self", "owner_enemy")
    + ("type_empty",) + tuple(f"type_{t}" for t in _TYPE_LOWER)
    + tuple(f"action_{a}" for a in _ACTION_NAMES))
TERRAIN_CHANNELS = ("terrain_passable", "terrain_wall")
RESERVED_CHANNEL = "reserved"
STANDARD_CHANNELS = STANDARD_GYM_CHANNELS + TERRAIN_CHANNELS

# First channel of each one-hot group (standard encoding).
HP = 0
RESOURCES = 5
OWNER = 10
UNIT_TYPE = 13
ACTION = 21
TERRAIN = 27
NUM_GYM_CHANNELS = 27
# Group sizes, in order: gym's `num_planes`.
GYM_NUM_PLANES = (5, 5, 3, NUM_TYPES + 1, 6)

# ------------------------------------------------------------------------------------------------
# Extended encoding (73 channels).
_RES_THRESHOLDS = (1, 2, 3, 5, 10, 32)  # unit costs: Worker, Light/Ranged, Heavy(v2), Barracks, Base
RESOURCE_THRESHOLDS = _RES_THRESHOLDS

EXTENDED_CHANNELS = (
    ("hp",)
    + ("resources", "resources_ge1")
    + ("owner_none", "owner_self", "owner_enemy")
    + ("type_empty",) + tuple(f"type_{t}" for t in _TYPE_LOWER) + ("type_pending",)
    + tuple(f"action_{a}" for a in _ACTION_NAMES)
    + tuple(f"move_{d}" for d in ("idle",) + _DIR_NAMES)
    + tuple(f"harvest_{d}" for d in ("idle",) + _DIR_NAMES)
    + tuple(f"return_{d}" for d in ("idle",) + _DIR_NAMES)
    + tuple(f"produce_dir_{d}" for d in ("idle",) + _DIR_NAMES)
    + ("produce_type_idle",) + tuple(f"produce_type_{t}" for t in _TYPE_LOWER)
    + tuple(f"attack_{d}" for d in ("idle",) + _DIR_NAMES + ("ranged",))
    + ("eta", "eta_ge5", "eta_ge10")
    + ("terrain_passable",)
    + ("my_resources",) + tuple(f"my_resources_ge{t}" for t in _RES_THRESHOLDS)
    + ("opp_resources",) + tuple(f"opp_resources_ge{t}" for t in _RES_THRESHOLDS))

EXT_HP = 0
EXT_RESOURCES = 1
EXT_RESOURCES_GE1 = 2
EXT_OWNER = 3
EXT_UNIT_TYPE = 6  # 9: empty, 7 types, pending
EXT_ACTION = 15
EXT_MOVE_DIR = 21  # 5 each: idle, up, right, down, left
EXT_HARVEST_DIR = 26
EXT_RETURN_DIR = 31
EXT_PRODUCE_DIR = 36
EXT_PRODUCE_TYPE = 41  # 8: idle, 7 types
EXT_ATTACK_DIR = 49  # 6: idle, up, right, down, left, ranged (any non-adjacent target)
EXT_ETA = 55  # 3: eta/255, eta >= 5, eta >= 10
EXT_TERRAIN = 58  # 1 where passable
EXT_MY_RESOURCES = 59  # 7: resources/32 clipped, then >= each threshold
EXT_OPP_RESOURCES = 66
NUM_EXTENDED_CHANNELS = 73
EXT_PENDING_TYPE = 8  # value of the unit-type feature at a reserved cell
# Normalisers of the thesis's code (rl_vec_env._encode_extended_obs_batch).
HP_NORM = 10.0
RESOURCES_NORM = 40.0
ETA_NORM = 255.0
PLAYER_RESOURCES_NORM = 32.0

assert len(STANDARD_GYM_CHANNELS) == NUM_GYM_CHANNELS
assert len(EXTENDED_CHANNELS) == NUM_EXTENDED_CHANNELS
assert EXTENDED_CHANNELS[EXT_MY_RESOURCES] == "my_resources"
assert EXTENDED_CHANNELS[EXT_TERRAIN] == "terrain_passable"


def _check_encoding(encoding: str) -> None:
    if encoding not in ENCODINGS:
        raise ValueError(f"observation encoding must be one of {ENCODINGS}, got {encoding!r}")


def channel_names(encoding: str = "standard", terrain_planes: bool = True,
                  reserved_channel: bool = False) -> tuple[str, ...]:
    """The channel names of an encoding, in order. `terrain_planes` only applies to the standard
    encoding (the extended one always has its single passable plane)."""
    _check_encoding(encoding)
    if encoding == "standard":
        names = STANDARD_GYM_CHANNELS + (TERRAIN_CHANNELS if terrain_planes else ())
    else:
        names = EXTENDED_CHANNELS
    return names + ((RESERVED_CHANNEL,) if reserved_channel else ())


def num_channels(encoding: str = "standard", terrain_planes: bool = True,
                 reserved_channel: bool = False) -> int:
    """Number of channels `C` of `observe`'s output: 27 or 29 (standard), 73 (extended), +1 with
    the reserved channel."""
    return len(channel_names(encoding, terrain_planes, reserved_channel))


def reserved_cells(params: GameParams, state: GameState):
    """`(Hp*Wp,)` bool: the cells reserved by a pending MOVE or PRODUCE of either player (Java's
    `ResourceUsage` positions merged over `gs.getUnitActions()`). A stored MOVE/PRODUCE was legal
    when issued, so its position is a real on-board cell (the wrap-around of C8 only affects
    rows rejected in decode, which are never stored)."""
    from jaxrts.env.issue import pending_reservations  # the engine's own accumulator

    pos, _ = pending_reservations(params, state)
    w = params.width
    raw = pos - w  # pending_reservations returns Java's index shifted by +W
    ok = (pos >= 0) & (raw >= 0) & (raw < w * params.height)
    idx = jnp.where(ok, (raw // w) * params.padded_width + raw % w, state.occupancy.shape[0])
    return jnp.zeros(state.occupancy.shape, bool).at[idx].set(True, mode="drop")


def _cells(params: GameParams, state: GameState):
    """Per padded cell `y*Wp + x`: the unit standing there (fields gathered through the occupancy
    grid) and whether the cell is on the true board."""
    hp_, wp = params.padded_height, params.padded_width
    slot = state.occupancy.astype(jnp.int32)
    has = slot >= 0
    s = jnp.maximum(slot, 0)
    yy, xx = jnp.divmod(jnp.arange(hp_ * wp, dtype=jnp.int32), wp)
    on_board = (xx < params.width) & (yy < params.height)
    wall = params.terrain.reshape(-1) != 0
    return dict(has=has, slot=s, x=xx, y=yy, on_board=on_board, wall=wall & on_board,
                hp=jnp.where(has, state.hp[s].astype(jnp.int32), 0),
                resources=jnp.where(has, state.resources[s], 0),
                owner=jnp.where(has, state.owner[s].astype(jnp.int32), -1),
                unit_type=jnp.where(has, state.unit_type[s].astype(jnp.int32), -1),
                busy=has & state.busy[s])


def _relative_owner(owner, player):
    """0 neutral or empty, 1 the observer's, 2 the opponent's."""
    return jnp.where(owner < 0, 0, jnp.where(owner == player, 1, 2))


def _one_hot(index, size):
    """The `size` one-hot planes (each `(cells,)` bool) of an integer feature."""
    return [index == i for i in range(size)]


def _emit(planes, dtype):
    """Stack per-channel planes (each `(cells,)`: bool, or float for continuous channels) into
    `(cells, C)` of `dtype`. The bool planes are or-ed into uint32 words (elementwise, one fused
    loop) and unpacked by one broadcast shift; a direct minor-dimension stack of ~30-70 planes
    is fused by XLA:CPU into a loop that evaluates every plane's expression per element, several
    times slower."""
    num = len(planes)
    k = jnp.arange(num)
    words = []
    bit_of = []
    for i, plane in enumerate(planes):
        if plane.dtype == jnp.bool_:
            n = sum(1 for b in bit_of if b is not None)
            if n % 32 == 0:
                words.append(jnp.zeros(plane.shape, jnp.uint32))
            words[-1] = words[-1] | (plane.astype(jnp.uint32) << (n % 32))
            bit_of.append(n)
        else:
            bit_of.append(None)
    word_idx = jnp.array([0 if b is None else b // 32 for b in bit_of])
    bit = jnp.array([0 if b is None else b % 32 for b in bit_of], jnp.uint32)
    word = words[-1][:, None]
    for w in range(len(words) - 2, -1, -1):
        word = jnp.where(word_idx == w, words[w][:, None], word)
    out = ((word >> bit) & 1).astype(dtype)
    for i, plane in enumerate(planes):
        if bit_of[i] is None:
            out = jnp.where(k == i, plane.astype(dtype)[:, None], out)
    return out


def observe(params: GameParams, state: GameState, player, *, encoding: str = "standard",
            terrain_planes: bool = True, reserved_channel: bool = False,
            pad_as_wall: bool = False):
    """The `(Hp, Wp, C)` observation of `player` (0 or 1, may be traced): uint8 for the standard
    encoding, float32 for the extended one. See the module doc for the options; `C` is
    `num_channels(encoding, terrain_planes, reserved_channel)`.

    The standard encoding's first 27 planes are gym-microrts 0.6.0's `getMatrixObservation`
    one-hot (player 0's are bit-identical to Java's; player 1's too except the neutral owner).
    """
    _check_encoding(encoding)
    if encoding == "standard":
        return _observe_standard(params, state, jnp.asarray(player, jnp.int32), terrain_planes,
                                 reserved_channel, pad_as_wall)
    c = _cells(params, state)
    hp_, wp = params.padded_height, params.padded_width
    player = jnp.asarray(player, jnp.int32)
    keep = c["on_board"] | pad_as_wall  # cells that get an encoding at all (else all zero)
    wall = c["wall"] | (pad_as_wall & ~c["on_board"])
    planes = _extended_planes(params, state, c, player, wall)
    if reserved_channel:
        planes.append(reserved_cells(params, state))
    planes = [jnp.where(keep, p, jnp.zeros((), p.dtype)) for p in planes]
    out = _emit(planes, jnp.float32)
    return out.reshape(hp_, wp, out.shape[-1])


# The standard encoding from one word per cell: the cell's features as small fields, then each
# channel is one compare of one field (a single 29-wide elementwise pass over the cells' words,
# after one gather per cell, instead of a gather per feature per cell and a plane per channel).
# The per-unit fields are `unit_words`' observation word; the cell's own fields follow them.
_F_HP, _F_RES, _F_OWNER, _F_TYPE, _F_ACTION = (unit_words.F_HP, unit_words.F_RES,
                                               unit_words.F_OWNER, unit_words.F_TYPE,
                                               unit_words.F_ACTION)
_F_WALL, _F_RESERVED = unit_words.FIRST_FREE_BIT, unit_words.FIRST_FREE_BIT + 1


def _standard_specs(terrain_planes: bool, reserved_channel: bool):
    """Per channel `(shift, field mask, value)`: the channel is 1 where `(word >> shift) & mask
    == value`."""
    specs = ([(_F_HP, 7, i) for i in range(5)] + [(_F_RES, 7, i) for i in range(5)]
             + [(_F_OWNER, 3, i) for i in range(3)]
             + [(_F_TYPE, 15, i) for i in range(NUM_TYPES + 1)]
             + [(_F_ACTION, 7, i) for i in range(6)])
    if terrain_planes:
        specs += [(_F_WALL, 1, 0), (_F_WALL, 1, 1)]
    if reserved_channel:
        specs += [(_F_RESERVED, 1, 1)]
    return specs


def _observe_standard(params: GameParams, state: GameState, player, terrain_planes: bool,
                      reserved_channel: bool, pad_as_wall: bool):
    hp_, wp = params.padded_height, params.padded_width
    cells = hp_ * wp
    i32 = jnp.int32
    word = unit_words.cell_words(params, state)
    yy, xx = jnp.divmod(jnp.arange(cells, dtype=i32), wp)
    on_board = (xx < params.width) & (yy < params.height)
    wall = ((params.terrain.reshape(-1) != 0) & on_board) | (pad_as_wall & ~on_board)
    word = word | (wall.astype(i32) << _F_WALL)
    if reserved_channel:
        word = word | (reserved_cells(params, state).astype(i32) << _F_RESERVED)
    word = jnp.where(on_board | pad_as_wall, word, -1)  # -1: a cell without any encoding
    # A fusion boundary before the C-wide compare where the backend keeps one (XLA:CPU in
    # jaxlib 0.10 drops optimization barriers before fusion).
    word = jax.lax.optimization_barrier(word)
    specs = _standard_specs(terrain_planes, reserved_channel)
    shift = jnp.array([s for s, _, _ in specs], i32)
    fmask = jnp.array([m for _, m, _ in specs], i32)
    value = jnp.array([v for _, _, v in specs], i32)
    # owner_self is `player + 1`, owner_enemy `2 - player` (specs hold 1 and 2: player 0's view).
    self_or_enemy = jnp.array([0] * OWNER + [0, 1, -1] + [0] * (len(specs) - OWNER - 3), i32)
    value = value + self_or_enemy * player
    w = word[:, None]
    out = (((w >> shift) & fmask) == value) & (w >= 0)
    return out.astype(jnp.uint8).reshape(hp_, wp, len(specs))


def _extended_planes(params: GameParams, state: GameState, c, player, wall):
    """The 73 extended channels (GameStateWrapper.getVectorObservation + the thesis's encoder),
    as per-channel planes (bool, or float32 for the continuous ones)."""
    f = jnp.float32
    s = c["slot"]
    busy = c["busy"]
    atype = jnp.where(busy, state.action_type[s].astype(jnp.int32), 0)
    adir = state.action_dir[s].astype(jnp.int32)

    def dir_feature(kind):
        return jnp.where(busy & (atype == kind), adir + 1, 0)

    ptype = jnp.where(busy & (atype == PRODUCE), state.action_produce_type[s].astype(jnp.int32) + 1,
                      0)
    dx = state.action_target_x[s].astype(jnp.int32) - c["x"]
    dy = state.action_target_y[s].astype(jnp.int32) - c["y"]
    # Java: UP/RIGHT/DOWN/LEFT for an orthogonally adjacent target, else 4 ("ranged"); then +1.
    attack_loc = jnp.select([(dx == 0) & (dy == -1), (dx == 1) & (dy == 0), (dx == 0) & (dy == 1),
                             (dx == -1) & (dy == 0)], [0, 1, 2, 3], 4)
    attack = jnp.where(busy & (atype == ATTACK), attack_loc + 1, 0)
    # Remaining cycles of the pending action, clamped to a byte (Java byteClampValue + 128).
    eta = jnp.where(busy, jnp.clip(state.action_start[s] + state.action_duration[s] - state.time,
                                   0, 255), 0)
    unit_type = jnp.where(reserved_cells(params, state), EXT_PENDING_TYPE, c["unit_type"] + 1)
    planes = ([jnp.clip(c["hp"].astype(f) / HP_NORM, 0.0, 1.0),
               jnp.clip(c["resources"].astype(f) / RESOURCES_NORM, 0.0, 1.0),
               c["resources"] >= 1]
              + _one_hot(_relative_owner(c["owner"], player), 3)
              + _one_hot(unit_type, NUM_TYPES + 2)
              + _one_hot(atype, 6)
              + _one_hot(dir_feature(MOVE), 5)
              + _one_hot(dir_feature(HARVEST), 5)
              + _one_hot(dir_feature(RETURN), 5)
              + _one_hot(dir_feature(PRODUCE), 5)
              + _one_hot(ptype, NUM_TYPES + 1)
              + _one_hot(attack, 6)
              + [eta.astype(f) / ETA_NORM, eta >= 5, eta >= 10, ~wall])
    n = c["has"].shape[0]
    for p in (player, 1 - player):
        r = state.player_resources[jnp.clip(p, 0, 1)]
        planes.append(jnp.broadcast_to(jnp.clip(r.astype(f) / PLAYER_RESOURCES_NORM, 0.0, 1.0),
                                       (n,)))
        planes += [jnp.broadcast_to(r >= t, (n,)) for t in _RES_THRESHOLDS]
    return planes


__all__ = [
    "ACTION", "ENCODINGS", "EXTENDED_CHANNELS", "EXT_ACTION", "EXT_ATTACK_DIR", "EXT_ETA",
    "EXT_HARVEST_DIR", "EXT_HP", "EXT_MOVE_DIR", "EXT_MY_RESOURCES", "EXT_OPP_RESOURCES",
    "EXT_OWNER", "EXT_PENDING_TYPE", "EXT_PRODUCE_DIR", "EXT_PRODUCE_TYPE", "EXT_RESOURCES",
    "EXT_RESOURCES_GE1", "EXT_RETURN_DIR", "EXT_TERRAIN", "EXT_UNIT_TYPE", "GYM_NUM_PLANES", "HP",
    "NUM_EXTENDED_CHANNELS", "NUM_GYM_CHANNELS", "OWNER", "RESERVED_CHANNEL", "RESOURCES",
    "RESOURCE_THRESHOLDS", "STANDARD_CHANNELS", "STANDARD_GYM_CHANNELS", "TERRAIN",
    "TERRAIN_CHANNELS", "UNIT_TYPE", "channel_names", "num_channels", "observe", "reserved_cells",
]
