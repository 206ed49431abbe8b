"""The four flip symmetries of the board, applied to observations, masks, actions and game states.

Modes (thesis §7.6, §9.6): 0 identity, 1 horizontal flip (`x -> W-1-x`), 2 vertical flip
(`y -> H-1-y`), 3 both (the 180° rotation). Bit 0 of the mode flips x, bit 1 flips y, so
`mode` may be a traced integer (one mode per episode, drawn inside a jitted rollout) and every
function here is one gather, never a Python branch.

A flip acts on the TRUE board (`GameParams.width/height`): on a map padded to `(Hp, Wp)` only the
`W x H` region moves, the padding stays bottom/right where the engine and the masks expect it.
Every flip is an involution, so "unflip" is the same map; `unflip_action` exists to say which way
an action travels.

What moves under a flip:
- cells (the planes' and masks' cell axes, the occupancy grid, unit and attack-target
  coordinates);
- directions: RIGHT <-> LEFT when x flips, UP <-> DOWN when y flips — in the four direction
  components of an action row and of the mask (move, harvest, return, produce) and in a pending
  assignment's direction;
- the 7x7 attack grid: offset `(dx, dy)` becomes `(-dx, dy)`, `(dx, -dy)` or `(-dx, -dy)`;
- direction-bearing observation channels (the extended encoding's direction one-hots), through
  a channel permutation given by the observation layout (`channel_permutation`).

Why the engine is equivariant only where decode and execution order do not matter: Java decodes
rows in cell order `y*W + x` and executes ready actions in insertion order, and both orders change
under a flip. See docs/FIDELITY.md, "Symmetry and wrappers".
"""

from __future__ import annotations

from typing import Sequence

import jax.numpy as jnp
import numpy as np

from jaxrts.env.state import (ATTACK, ATTACK_WINDOW, HARVEST, MOVE, NUM_DIRS, PRODUCE, RETURN,
                              GameParams, GameState)

IDENTITY, HORIZONTAL, VERTICAL, ROTATE_180 = range(4)
NUM_MODES = 4
MODE_NAMES = ("identity", "horizontal", "vertical", "rotate180")

# Layout of the 78 per-cell mask entries (gym-microrts 0.6.0): 6 types, 4 x 4 directions,
# 7 produce types, 49 attack offsets.
_MASK_TYPE = slice(0, 6)
_MASK_DIR_STARTS = (6, 10, 14, 18)  # move, harvest, return, produce directions
_MASK_PTYPE = slice(22, 29)
_MASK_ATTACK_START = 29
MASK_LEN = 78
# Components of a GridNet row that hold a direction, and the one that holds an attack index.
_ROW_DIR_COLS = (1, 2, 3, 4)
_ROW_ATTACK_COL = 6


def _flips(mode):
    """(flip x?, flip y?) of a mode, for Python ints or traced arrays."""
    mode = jnp.asarray(mode, jnp.int32)
    return (mode & 1) == 1, (mode & 2) == 2


def _np_flips(mode: int):
    return bool(mode & 1), bool(mode & 2)


def _check_mode(mode):
    if isinstance(mode, (int, np.integer)) and not 0 <= int(mode) < NUM_MODES:
        raise ValueError(f"symmetry mode must be 0..{NUM_MODES - 1} "
                         f"({', '.join(MODE_NAMES)}), got {mode}")


def _dir_table() -> np.ndarray:
    """`DIR_PERM[mode, d]`: direction `d` (UP, RIGHT, DOWN, LEFT) seen in the flipped frame."""
    table = np.zeros((NUM_MODES, NUM_DIRS), np.int32)
    for mode in range(NUM_MODES):
        fx, fy = _np_flips(mode)
        for d in range(NUM_DIRS):
            swap = {1: 3, 3: 1} if fx else {}
            swap.update({0: 2, 2: 0} if fy else {})
            table[mode, d] = swap.get(d, d)
    return table


def _attack_table() -> np.ndarray:
    """`ATTACK_PERM[mode, k]`: attack index `k = (3+dy)*7 + (3+dx)` in the flipped frame."""
    half = ATTACK_WINDOW // 2
    table = np.zeros((NUM_MODES, ATTACK_WINDOW * ATTACK_WINDOW), np.int32)
    for mode in range(NUM_MODES):
        fx, fy = _np_flips(mode)
        for k in range(ATTACK_WINDOW * ATTACK_WINDOW):
            dy, dx = k // ATTACK_WINDOW - half, k % ATTACK_WINDOW - half
            dx, dy = (-dx if fx else dx), (-dy if fy else dy)
            table[mode, k] = (half + dy) * ATTACK_WINDOW + (half + dx)
    return table


def _mask_table(dirs: np.ndarray, attack: np.ndarray) -> np.ndarray:
    """`MASK_PERM[mode, j]`: where mask entry `j` goes in the flipped frame (an involution, so
    also where entry `j` of the flipped mask comes from)."""
    table = np.tile(np.arange(MASK_LEN, dtype=np.int32), (NUM_MODES, 1))
    for mode in range(NUM_MODES):
        for start in _MASK_DIR_STARTS:
            table[mode, start:start + NUM_DIRS] = start + dirs[mode]
        table[mode, _MASK_ATTACK_START:] = _MASK_ATTACK_START + attack[mode]
    return table


DIR_PERM = _dir_table()
ATTACK_PERM = _attack_table()
MASK_PERM = _mask_table(DIR_PERM, ATTACK_PERM)
# Every table is an involution (flipping twice is the identity); checked once at import.
for _t in (DIR_PERM, ATTACK_PERM, MASK_PERM):
    assert all((_t[m][_t[m]] == np.arange(_t.shape[1])).all() for m in range(NUM_MODES))


def flip_xy(mode, params: GameParams, x, y):
    """Board coordinates in the flipped frame. The map is linear (`W-1-x`), so it also carries
    off-board coordinates consistently (an attack offset stays the same offset, mirrored)."""
    fx, fy = _flips(mode)
    w = params.width.astype(jnp.int32)
    h = params.height.astype(jnp.int32)
    x32 = jnp.asarray(x).astype(jnp.int32)
    y32 = jnp.asarray(y).astype(jnp.int32)
    nx = jnp.where(fx, w - 1 - x32, x32)
    ny = jnp.where(fy, h - 1 - y32, y32)
    return nx.astype(jnp.asarray(x).dtype), ny.astype(jnp.asarray(y).dtype)


def cell_permutation(mode, params: GameParams):
    """`(Hp*Wp,)` int32: the flipped cell of each padded cell `y*Wp + x`. Cells of the true
    `W x H` board move inside it; padding cells map to themselves. An involution, so it is also
    the source of each flipped cell: `flipped[c] = original[perm[c]]`."""
    hp, wp = params.padded_height, params.padded_width
    ys, xs = jnp.meshgrid(jnp.arange(hp, dtype=jnp.int32), jnp.arange(wp, dtype=jnp.int32),
                          indexing="ij")
    inside = (xs < params.width) & (ys < params.height)
    fx_, fy_ = flip_xy(mode, params, xs, ys)
    nx = jnp.where(inside, fx_, xs)
    ny = jnp.where(inside, fy_, ys)
    return (ny * wp + nx).reshape(-1)


def flip_cells(values, mode, params: GameParams, axis: int = -1):
    """`values` with its flattened cell axis (`Hp*Wp` long, at `axis`) flipped."""
    return jnp.take(values, cell_permutation(mode, params), axis=axis)


def channel_permutation(mode, groups: Sequence[Sequence[int]], num_channels: int):
    """`(C,)` int32 channel permutation for observation channels that hold a direction.

    `groups` lists, per direction one-hot, its four channel indices in the order UP, RIGHT,
    DOWN, LEFT (e.g. the extended encoding's move/harvest/return/produce/attack direction
    planes); other channels stay. The result is an involution: `flipped[..., c] =
    planes[..., perm[c]]`.
    """
    base = np.tile(np.arange(num_channels, dtype=np.int32), (NUM_MODES, 1))
    for group in groups:
        group = np.asarray(group, np.int32)
        if group.shape != (NUM_DIRS,):
            raise ValueError(f"channel_permutation: each direction group needs 4 channel "
                             f"indices (UP, RIGHT, DOWN, LEFT), got {group.tolist()}")
        if (group < 0).any() or (group >= num_channels).any():
            raise ValueError(f"channel_permutation: group {group.tolist()} is outside the "
                             f"{num_channels} channels")
        for m in range(NUM_MODES):
            base[m, group] = group[DIR_PERM[m]]
    return jnp.asarray(base)[jnp.asarray(mode, jnp.int32)]


def direction_groups(names: Sequence[str]) -> list[list[int]]:
    """The direction one-hots of an observation layout (`observation.channel_names(...)`): for
    every prefix `p` such that channels `p + "up"`, `p + "right"`, `p + "down"`, `p + "left"` all
    exist, their four indices (UP, RIGHT, DOWN, LEFT). The extended encoding has five such groups
    (move, harvest, return, produce direction, attack direction: their "idle" and "ranged"
    channels stay); the standard encoding has none, so nothing but cells moves."""
    index = {str(n): i for i, n in enumerate(names)}
    if len(index) != len(names):
        raise ValueError(f"direction_groups: channel names are not unique: {list(names)}")
    groups = []
    for name, i in index.items():
        if name.endswith("up"):
            prefix = name[:-2]
            sib = [prefix + d for d in ("up", "right", "down", "left")]
            if all(s in index for s in sib):
                groups.append([index[s] for s in sib])
    return groups


def obs_channel_permutation(mode, names: Sequence[str]):
    """`channel_permutation` for the layout `names` (see `direction_groups`)."""
    return channel_permutation(mode, direction_groups(names), len(names))


def flip_obs(planes, mode, params: GameParams, channel_perm=None):
    """Observation planes `(..., Hp, Wp, C)` in the flipped frame: the true board region
    mirrored, padding left in place, and (if given) direction channels permuted by
    `channel_perm` (`channel_permutation`). One-hot planes of the standard encoding need no
    channel change: no channel of theirs has a direction."""
    _check_mode(mode)
    hp, wp = params.padded_height, params.padded_width
    lead = planes.shape[:-3]
    if planes.shape[-3:-1] != (hp, wp):
        raise ValueError(f"flip_obs: planes must be (..., {hp}, {wp}, C) for this map's padded "
                         f"size, got {planes.shape}")
    flat = planes.reshape(lead + (hp * wp, planes.shape[-1]))
    flat = jnp.take(flat, cell_permutation(mode, params), axis=-2)
    if channel_perm is not None:
        flat = jnp.take(flat, channel_perm, axis=-1)
    return flat.reshape(planes.shape)


def flip_mask(cell_mask, source, mode, params: GameParams):
    """Masks in the flipped frame: `cell_mask` `(..., Hp*Wp, 78)` and `source` `(..., Hp*Wp)`.
    Cells move; within a cell the four direction blocks permute (RIGHT <-> LEFT, UP <-> DOWN) and
    the 7x7 attack grid mirrors; the 6 type and 7 produce-type entries stay."""
    _check_mode(mode)
    cells = params.padded_height * params.padded_width
    if cell_mask.shape[-2:] != (cells, MASK_LEN) or source.shape[-1] != cells:
        raise ValueError(f"flip_mask: expected cell_mask (..., {cells}, {MASK_LEN}) and source "
                         f"(..., {cells}), got {cell_mask.shape} and {source.shape}")
    return flip_cell_mask(cell_mask, mode, params), flip_cells(source, mode, params, axis=-1)


def flip_cell_mask(values, mode, params: GameParams):
    """The per-cell part of `flip_mask` for any `(..., Hp*Wp, 78)` array in the mask layout: the
    bool mask, or a policy's per-cell logits (to carry logits from the flipped frame into the
    engine's, e.g. for `masks.sample_collision_free`, which must walk the engine's decode
    order)."""
    perm = cell_permutation(mode, params)
    comp = jnp.asarray(MASK_PERM)[jnp.asarray(mode, jnp.int32)]
    # Permute the 78 entries with the component axis made major: XLA:CPU gathers along the
    # minor axis element by element but copies whole rows along a major one, which made this
    # flip about twice as fast inside a batched rollout (measured on basesWorkers16x16A).
    t = jnp.take(jnp.swapaxes(values, -1, -2), comp, axis=-2)
    return jnp.take(jnp.swapaxes(t, -1, -2), perm, axis=-2)


def _permute_values(values, table, mode):
    """`table[mode][values]` for in-range values; out-of-range values (which `rules.check_rows`
    rejects on the host) pass unchanged, so flipping twice is the identity on any input."""
    table = jnp.asarray(table)[jnp.asarray(mode, jnp.int32)]
    ok = (values >= 0) & (values < table.shape[0])
    return jnp.where(ok, table[jnp.clip(values, 0, table.shape[0] - 1)].astype(values.dtype),
                     values)


def flip_action(rows, mode, params: GameParams):
    """GridNet rows `(..., Hp*Wp, 7)` from the original frame into the flipped one: the row of
    the unit at cell `c` moves to `flip(c)`, its four direction components and its attack index
    are mirrored; type and produce type stay."""
    _check_mode(mode)
    cells = params.padded_height * params.padded_width
    if rows.shape[-2:] != (cells, 7):
        raise ValueError(f"flip_action: rows must be (..., {cells}, 7), got {rows.shape}")
    rows = jnp.take(rows, cell_permutation(mode, params), axis=-2)
    cols = [rows[..., i] for i in range(7)]
    for i in _ROW_DIR_COLS:
        cols[i] = _permute_values(cols[i], DIR_PERM, mode)
    cols[_ROW_ATTACK_COL] = _permute_values(cols[_ROW_ATTACK_COL], ATTACK_PERM, mode)
    return jnp.stack(cols, axis=-1)


def unflip_action(rows, mode, params: GameParams):
    """Rows a policy chose in the flipped frame, back in the engine's frame (`flip_action`'s
    inverse; every flip is an involution, so it is the same map)."""
    return flip_action(rows, mode, params)


_DIR_TYPES = (MOVE, HARVEST, RETURN, PRODUCE)


def flip_state(params: GameParams, state: GameState, mode) -> GameState:
    """The engine state of the mirrored game, a state of the map `flip_params(params, mode)`
    (the walls live in params): every slot's coordinates (dead slots' stale ones
    too, so the map is an exact involution), the occupancy grid, the direction of pending
    MOVE/HARVEST/RETURN/PRODUCE assignments and the target of pending ATTACKs.

    Slots, creation keys and insertion sequence numbers do not change: the flipped game has the
    same units in the same list order with the same pending assignments. Fields without meaning
    for their action type (the direction of a NONE or ATTACK, the target of a non-ATTACK, which
    the decoder fills from unused row components) are left as they are: the engine never reads
    them.
    """
    _check_mode(mode)
    x, y = flip_xy(mode, params, state.x, state.y)
    tx, ty = flip_xy(mode, params, state.action_target_x, state.action_target_y)
    t = state.action_type.astype(jnp.int32)
    is_attack = t == ATTACK
    has_dir = jnp.isin(t, jnp.asarray(_DIR_TYPES))
    d = state.action_dir.astype(jnp.int32)
    new_dir = jnp.where(has_dir, _permute_values(d, DIR_PERM, mode), d)
    return state.replace(
        x=x, y=y,
        action_dir=new_dir.astype(state.action_dir.dtype),
        action_target_x=jnp.where(is_attack, tx, state.action_target_x),
        action_target_y=jnp.where(is_attack, ty, state.action_target_y),
        occupancy=flip_cells(state.occupancy, mode, params, axis=-1))


def flip_params(params: GameParams, mode) -> GameParams:
    """The mirrored map: terrain flipped on the true board, initial unit coordinates flipped (slot
    order kept). `game.init(flip_params(p, m)) == flip_state(p, game.init(p), m)`."""
    _check_mode(mode)
    hp, wp = params.padded_height, params.padded_width
    terrain = flip_cells(params.terrain.reshape(hp * wp), mode, params).reshape(hp, wp)
    x, y = flip_xy(mode, params, params.init_x, params.init_y)
    return params.replace(terrain=terrain, init_x=x, init_y=y)
