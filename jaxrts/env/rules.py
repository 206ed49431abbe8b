"""The per-action rules of MicroRTS 0.6.0, vectorised over any number of (unit, action) pairs.

Each function takes `UnitAction`-like arrays (`Act`) and the acting slots and answers one of
Java's questions: where is the unit at a cell (`unit_at`), what stands on a cell (`code_at`), how long
does the action take (`eta`, Java `UnitAction.ETA`), what does it reserve (`reserved_position`,
`reserved_cost`, Java `UnitAction.resourceUsage`) and is it legal now (`is_legal`, Java
`Unit.canExecuteAction` over `getUnitActions`). Nothing here changes the state.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from jaxrts.env.state import (ATTACK, ATTACK_WINDOW, DIR_DX, DIR_DY, HARVEST, MOVE, NONE,
                              NUM_ACTION_TYPES, NUM_DIRS, PRODUCE, RETURN, ActionList, AgentRows,
                              GameParams, GameState)
from jaxrts.env.units import NUM_TYPES

_DX = jnp.array(DIR_DX, jnp.int32)
_DY = jnp.array(DIR_DY, jnp.int32)


@struct.dataclass
class Act:
    """A decoded `UnitAction`: type, direction (MOVE/HARVEST/RETURN/PRODUCE), produced type,
    absolute attack target, and the NONE duration (`parameter` in Java)."""

    action_type: jnp.ndarray
    direction: jnp.ndarray
    produce_type: jnp.ndarray
    target_x: jnp.ndarray
    target_y: jnp.ndarray
    duration: jnp.ndarray


def none_act(duration, like: Act) -> Act:
    """`new UnitAction(TYPE_NONE, duration)`, broadcast to the shape of `like`."""
    z = jnp.zeros_like(like.action_type)
    return Act(action_type=z + NONE, direction=z, produce_type=z, target_x=z, target_y=z,
               duration=z + duration)


def by_type(table, index):
    """`table[index]` for a small per-type table, as a chain of selects. XLA:CPU runs a gather
    element by element, and a step does dozens of these lookups per unit, so a handful of
    vectorised selects is several times faster. Out-of-range indices give 0."""
    table = jnp.asarray(table)
    out = jnp.zeros(jnp.shape(index), table.dtype)
    for k in range(table.shape[-1]):
        out = jnp.where(index == k, table[..., k], out)
    return out


def produces_type(params: GameParams, producer, product):
    """`produces[producer, product]` through a per-producer bitmask (one select chain)."""
    bits = jnp.sum(params.utt.produces.astype(jnp.int32)
                   << jnp.arange(NUM_TYPES, dtype=jnp.int32), axis=-1)
    return ((by_type(bits, producer) >> jnp.clip(product, 0, NUM_TYPES - 1)) & 1) == 1


def select_act(cond, a: Act, b: Act) -> Act:
    return Act(*(jnp.where(cond, x, y) for x, y in zip(
        (a.action_type, a.direction, a.produce_type, a.target_x, a.target_y, a.duration),
        (b.action_type, b.direction, b.produce_type, b.target_x, b.target_y, b.duration))))


def on_board(params: GameParams, x, y):
    return (x >= 0) & (x < params.width) & (y >= 0) & (y < params.height)


def flat_cell(params: GameParams, x, y):
    """Index into the flattened padded grid, or the out-of-range `Hp*Wp` off the true board (so a
    scatter with `mode="drop"` ignores it and a gather with `mode="fill"` returns the fill)."""
    size = params.padded_height * params.padded_width
    return jnp.where(on_board(params, x, y), y * params.padded_width + x, size)


def unit_at(params: GameParams, state: GameState, x, y):
    """Java `pgs.getUnitAt(x, y)`: the slot standing on the cell, or -1 (also off the board)."""
    return state.occupancy.at[flat_cell(params, x, y)].get(mode="fill", fill_value=-1
                                                           ).astype(jnp.int32)


def neighbour(x, y, direction):
    d = jnp.clip(direction, 0, NUM_DIRS - 1)
    return x + _DX[d], y + _DY[d]


def eta(params: GameParams, unit_type, act: Act):
    """Java `UnitAction.ETA(unit)`. RETURN lasts the unit's moveTime (C15); PRODUCE the produced
    type's produceTime; NONE its parameter (possibly -1)."""
    utt = params.utt
    ptype = jnp.clip(act.produce_type, 0, NUM_TYPES - 1)
    t = act.action_type
    return jnp.select(
        [t == MOVE, t == HARVEST, t == RETURN, t == PRODUCE, t == ATTACK],
        [by_type(utt.move_time, unit_type), by_type(utt.harvest_time, unit_type),
         by_type(utt.move_time, unit_type), by_type(utt.produce_time, ptype),
         by_type(utt.attack_time, unit_type)],
        act.duration).astype(jnp.int32)


def reserved_position(params: GameParams, x, y, act: Act):
    """Java `resourceUsage` positions: MOVE and PRODUCE reserve the raw index `x + y*W + off(dir)`
    with no bounds handling, so it wraps at the true left/right edges (C8). Returned shifted by
    `+W` so it is non-negative (range `[0, W*H + 2W)`); -1 when nothing is reserved."""
    w = params.width
    off = jnp.array([0, 1, 0, -1], jnp.int32)[jnp.clip(act.direction, 0, 3)] + w * jnp.array(
        [-1, 0, 1, 0], jnp.int32)[jnp.clip(act.direction, 0, 3)]
    reserves = ((act.action_type == MOVE) | (act.action_type == PRODUCE)) & (
        act.direction >= 0) & (act.direction < NUM_DIRS)
    return jnp.where(reserves, x + y * w + off + w, -1).astype(jnp.int32)


def reserved_cost(params: GameParams, act: Act):
    """Java `resourceUsage` cost: a PRODUCE reserves the produced type's cost for its player."""
    ptype = jnp.clip(act.produce_type, 0, NUM_TYPES - 1)
    return jnp.where(act.action_type == PRODUCE, by_type(params.utt.cost, ptype), 0).astype(jnp.int32)


@struct.dataclass
class Units:
    """The fields of the acting units that the legality test reads, one entry per action."""

    unit_type: jnp.ndarray
    owner: jnp.ndarray
    x: jnp.ndarray
    y: jnp.ndarray
    resources: jnp.ndarray

    @staticmethod
    def of_slots(state: GameState, slot) -> "Units":
        return Units(unit_type=state.unit_type[slot].astype(jnp.int32),
                     owner=state.owner[slot].astype(jnp.int32),
                     x=state.x[slot].astype(jnp.int32), y=state.y[slot].astype(jnp.int32),
                     resources=state.resources[slot])



BLOCKED, EMPTY = -2, -1


def code_at(params: GameParams, state: GameState, x, y):
    """The cell at (x, y) as one int: BLOCKED (off the true board or terrain != 0), EMPTY, or
    `4*type + owner + 1` for the unit on it, so one value answers "free?", "whose?", "what?"."""
    cell = flat_cell(params, x, y)
    terrain = params.terrain.reshape(-1).at[cell].get(mode="fill", fill_value=1)
    slot = state.occupancy.at[cell].get(mode="fill", fill_value=-1).astype(jnp.int32)
    safe = jnp.maximum(slot, 0)
    unit = 4 * state.unit_type[safe].astype(jnp.int32) + state.owner[safe].astype(jnp.int32) + 1
    return jnp.where(terrain != 0, BLOCKED, jnp.where(slot >= 0, unit, EMPTY))


def is_legal_units(params: GameParams, state: GameState, units: Units, act: Act):
    """Java `Unit.canExecuteAction`: is `act` in `getUnitActions(gs)` for each unit, judged on the
    state's current board with pending reservations ignored (spec §4.4)."""
    resources = state.player_resources
    utt = params.utt
    ut = units.unit_type
    player = units.owner
    t = act.action_type
    dir_ok = (act.direction >= 0) & (act.direction < NUM_DIRS)
    nx, ny = neighbour(units.x, units.y, act.direction)
    # Every action type looks at one cell only (the attack target, or the neighbour in its
    # direction), so one lookup serves them all.
    is_attack = t == ATTACK
    nb = code_at(params, state, jnp.where(is_attack, act.target_x, nx),
                 jnp.where(is_attack, act.target_y, ny))
    nb_type = jnp.maximum(nb, 0) // 4
    nb_owner = jnp.maximum(nb, 0) % 4 - 1
    free = dir_ok & (nb == EMPTY)
    occupied = dir_ok & (nb >= 0)

    move_ok = by_type(utt.can_move, ut) & free
    harvest_ok = (by_type(utt.can_harvest, ut) & (units.resources == 0) & occupied
                  & by_type(utt.is_resource, nb_type))
    return_ok = (by_type(utt.can_harvest, ut) & (units.resources > 0) & occupied
                 & by_type(utt.is_stockpile, nb_type) & (nb_owner == player))
    ptype_ok = (act.produce_type >= 0) & (act.produce_type < NUM_TYPES)
    ptype = jnp.clip(act.produce_type, 0, NUM_TYPES - 1)
    produce_ok = (ptype_ok & produces_type(params, ut, ptype)
                  & (resources[jnp.clip(player, 0, 1)] >= by_type(utt.cost, ptype)) & free)
    victim = nb
    v_owner = nb_owner
    dx = act.target_x - units.x
    dy = act.target_y - units.y
    r = by_type(utt.attack_range, ut)
    # Range 1 lists the 4 orthogonal neighbours; range > 1 the Euclidean disk. Both are the disk
    # dx^2 + dy^2 <= r^2 once the unit's own cell is excluded by the ownership test.
    in_range = (jnp.abs(dx) <= r) & (jnp.abs(dy) <= r) & (dx * dx + dy * dy <= r * r)
    attack_ok = (by_type(utt.can_attack, ut) & (victim >= 0) & (v_owner >= 0) & (v_owner != player)
                 & in_range)
    return jnp.select([t == NONE, t == MOVE, t == HARVEST, t == RETURN, t == PRODUCE, t == ATTACK],
                      [jnp.ones_like(move_ok), move_ok, harvest_ok, return_ok, produce_ok,
                       attack_ok], False)


def is_legal(params: GameParams, state: GameState, slot, act: Act):
    """`is_legal_units` for the units in `slot` (any shape) on the state's current board."""
    return is_legal_units(params, state, Units.of_slots(state, slot), act)


ROW_HIGH = (NUM_ACTION_TYPES, NUM_DIRS, NUM_DIRS, NUM_DIRS, NUM_DIRS, NUM_TYPES,
            ATTACK_WINDOW * ATTACK_WINDOW)
ROW_FIELDS = ("type", "move_dir", "harvest_dir", "return_dir", "produce_dir", "produce_type",
              "attack_idx")


def check_rows(rows, params: GameParams | None = None, name: str = "rows"):
    """Host-side check of GridNet rows: shape `(cells, 7)` and every component in range. Raises a
    ValueError naming the first bad cell and component; inside a jit nothing is checked (see
    `decode_row`)."""
    import numpy as np

    rows = np.asarray(rows)
    cells = None if params is None else params.padded_height * params.padded_width
    if rows.ndim < 2 or rows.shape[-1] != len(ROW_FIELDS) or (
            cells is not None and rows.shape[-2] != cells):
        want = f"(..., {cells if cells is not None else 'cells'}, {len(ROW_FIELDS)})"
        raise ValueError(f"{name}: expected shape {want}, got {rows.shape}")
    if not np.issubdtype(rows.dtype, np.integer):
        raise ValueError(f"{name}: expected integer action components, got dtype {rows.dtype}")
    high = np.array(ROW_HIGH)
    bad = (rows < 0) | (rows >= high)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        comp = idx[-1]
        raise ValueError(
            f"{name}: cell {idx[-2]}{' of batch index ' + str(idx[:-2]) if idx[:-2] else ''}: "
            f"{ROW_FIELDS[comp]} = {int(rows[idx])} is out of range [0, {ROW_HIGH[comp]})")
    return rows


def check_action(params: GameParams, action, name: str = "action", lead: tuple[int, ...] = ()):
    """Trace-time check of a player's action at the engine's door, on static shapes and dtypes
    only, so it holds under `jit` and `vmap` (where `lead` is empty: each game sees its own
    action): `AgentRows` of shape `lead + (cells, 7)` or an `ActionList` of 1-D fields of one
    length, integer components in either case. Raises a `ValueError` (a `TypeError` for another
    kind of object) naming the expected and the given, instead of actions that land on the
    wrong cells or fail deep inside with a broadcasting error. Values are not checked here:
    out-of-range components keep Java's semantics inside the jit (`decode_row`); `check_rows`
    reports them on the host."""
    import numpy as np  # noqa: PLC0415

    if isinstance(action, AgentRows):
        if not hasattr(action.rows, "shape"):
            raise TypeError(f"{name}: AgentRows.rows must be an array, got {type(action.rows).__name__}")
        cells = params.padded_height * params.padded_width
        want = tuple(lead) + (cells, len(ROW_FIELDS))
        got = tuple(np.shape(action.rows))
        if got != want:
            raise ValueError(f"{name}: AgentRows.rows must have shape {want} (one row of "
                             f"{len(ROW_FIELDS)} components per padded cell), got {got}")
        if not jnp.issubdtype(jnp.result_type(action.rows), jnp.integer):
            raise ValueError(f"{name}: AgentRows.rows must be integers, got dtype "
                             f"{jnp.result_type(action.rows)}")
        return
    if isinstance(action, ActionList):
        fields = ("unit", "action_type", "direction", "produce_type", "target_x", "target_y",
                  "duration")
        shapes = {f: tuple(np.shape(getattr(action, f))) for f in fields}
        length = shapes["unit"]
        if len(length) != len(lead) + 1 or any(s != length for s in shapes.values()):
            raise ValueError(f"{name}: ActionList fields must all have shape {tuple(lead)} + (L,), "
                             f"got " + ", ".join(f"{f} {s}" for f, s in shapes.items()))
        for f in fields:
            dtype = jnp.result_type(getattr(action, f))
            if not jnp.issubdtype(dtype, jnp.integer):
                raise ValueError(f"{name}: ActionList.{f} must be integers, got dtype {dtype}")
        return
    raise TypeError(f"{name}: expected AgentRows or ActionList, got {type(action).__name__}")


def decode_row(row, ux, uy) -> Act:
    """Java `UnitAction.fromActionArrayWithOffset` for GridNet rows `(..., 7)` of units at
    (ux, uy) (spec §4.6). Out-of-range components (which Java's gym masks never produce) decode
    to actions that are never legal, so nothing crashes inside a jit; `check_rows` rejects them
    on the host."""
    row = row.astype(jnp.int32)
    t = row[..., 0]
    direction = jnp.select([t == MOVE, t == HARVEST, t == RETURN, t == PRODUCE],
                           [row[..., 1], row[..., 2], row[..., 3], row[..., 4]], 0)
    k = row[..., 6]
    k_ok = (k >= 0) & (k < ATTACK_WINDOW * ATTACK_WINDOW)
    tx = jnp.where(k_ok, ux + k % ATTACK_WINDOW - ATTACK_WINDOW // 2, -(1 << 20))
    ty = jnp.where(k_ok, uy + k // ATTACK_WINDOW - ATTACK_WINDOW // 2, -(1 << 20))
    type_ok = (t >= 0) & (t < NUM_ACTION_TYPES)
    return Act(action_type=jnp.where(type_ok, t, NONE),
               direction=jnp.where(type_ok, direction, 0),
               produce_type=row[..., 5], target_x=tx, target_y=ty,
               duration=jnp.full_like(t, -1))
