"""Java's legal-action enumeration `Unit.getUnitActions(gs)` for every unit at once (spec §4.1, P13).

The randomised bots (RandomAI, RandomBiasedAI, RandomBiasedSingleUnitAI) and NaiveMCTS draw a
unit's action from this list, so it has to be the same list: the same actions, and, for an exact
replay with an emulated Java generator, in the same order. Here every unit gets the same static
*layout* of `K` candidate actions, and a boolean `valid[slot, k]` says which of them Java's list
holds. The layout is Java's order, so "the valid candidates in layout order" is Java's list:

=====  ==========================================================================================
group  candidates (directions UP, RIGHT, DOWN, LEFT)
=====  ==========================================================================================
A      ATTACK_LOCATION on the 4 neighbours, for units of attack range 1 (Java tests the neighbours)
B      ATTACK_LOCATION on the 48 cells of the 7x7 window, column-major (x outer, y inner), for
       units of range > 1 with `dx^2 + dy^2 <= range^2` (Java's `getUnitsAround` cell scan)
C      HARVEST toward the 4 neighbours (carrying nothing, the neighbour is a Resource)
D      RETURN toward the 4 neighbours (carrying something, the neighbour is an own stockpile)
E      PRODUCE of each type in ascending type ID, then each direction (stock >= cost, the cell is
       on the board, not a wall, no unit on it)
F      MOVE toward the 4 neighbours (same cell test; pending reservations are ignored)
G      NONE(10), always last and always valid
=====  ==========================================================================================

Two facts make the order static. The `produces` lists of UTT v1 and v2 are in ascending type ID
(Base: Worker; Barracks: Light, Heavy, Ranged; Worker: Base, Barracks, `units.PRODUCES`). And a
ranged unit's targets come from `PhysicalGameState.getUnitsAround`, which in the 0.6.0 jar scans
the window's cells column-major once the unit-position cache is valid (after the first `cycle()`)
and the map holds more than `range^2` units, and walks the unit list otherwise; group B is the
former order. The unit-list order only permutes the ranged attack options, which changes no
distribution (sampling weights depend on the action type only). Attack ranges above 3 (the
`ATTACK_WINDOW` of the GridNet action space) are not enumerated.

Everything is vectorised over the slot table: one call costs a few gathers per (slot, candidate),
with no loop, so it can be called inside a bot's jitted, vmapped policy.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxrts.env import rules
from jaxrts.env.rules import BLOCKED, EMPTY
from jaxrts.env.state import (ATTACK, ATTACK_WINDOW, DIR_DX, DIR_DY, HARVEST, MOVE, NONE,
                              NUM_DIRS, PRODUCE, RETURN, GameParams, GameState)
from jaxrts.env.units import NUM_TYPES

# Java's `getUnitActions(gs)` = `getUnitActions(gs, 10)`: the idle option is NONE(10).
NONE_DURATION = 10


def _layout():
    """The static candidate layout: per candidate its group, action type, direction, produced
    type and the (dx, dy) offset of its target cell."""
    rows = []  # (group, type, dir, ptype, dx, dy)
    for d in range(NUM_DIRS):
        rows.append(("A", ATTACK, 0, 0, DIR_DX[d], DIR_DY[d]))
    half = ATTACK_WINDOW // 2
    for dx in range(-half, half + 1):  # column-major: x outer, y inner
        for dy in range(-half, half + 1):
            if dx or dy:
                rows.append(("B", ATTACK, 0, 0, dx, dy))
    for group, t in (("C", HARVEST), ("D", RETURN)):
        for d in range(NUM_DIRS):
            rows.append((group, t, d, 0, DIR_DX[d], DIR_DY[d]))
    for p in range(NUM_TYPES):
        for d in range(NUM_DIRS):
            rows.append(("E", PRODUCE, d, p, DIR_DX[d], DIR_DY[d]))
    for d in range(NUM_DIRS):
        rows.append(("F", MOVE, d, 0, DIR_DX[d], DIR_DY[d]))
    rows.append(("G", NONE, 0, 0, 0, 0))
    return rows


_ROWS = _layout()
NUM_CANDIDATES = len(_ROWS)  # K = 4 + 48 + 4 + 4 + 28 + 4 + 1 = 93
GROUP = np.array([r[0] for r in _ROWS])
CAND_TYPE = np.array([r[1] for r in _ROWS], np.int32)
CAND_DIR = np.array([r[2] for r in _ROWS], np.int32)
CAND_PTYPE = np.array([r[3] for r in _ROWS], np.int32)
CAND_DX = np.array([r[4] for r in _ROWS], np.int32)
CAND_DY = np.array([r[5] for r in _ROWS], np.int32)
NONE_INDEX = NUM_CANDIDATES - 1
_SL = {g: np.nonzero(GROUP == g)[0] for g in "ABCDEFG"}
SLICES = {g: slice(int(ix[0]), int(ix[-1]) + 1) for g, ix in _SL.items()}


@struct.dataclass
class LegalActions:
    """Every unit's candidate actions, `(N, K)` per field (slot-major, layout of this module).

    `valid`: in Java's list. `target_x/target_y`: the ATTACK_LOCATION cell (the neighbour cell
    for directional actions). `position`: the reserved position of the action as the engine
    encodes it (`rules.reserved_position`: Java's raw `x + y*W` shifted by `+W`, -1 when none),
    so it compares directly with `issue.pending_reservations`. `cost`: what the action reserves
    for its unit's player (a PRODUCE's cost, else 0)."""

    valid: jnp.ndarray
    target_x: jnp.ndarray
    target_y: jnp.ndarray
    position: jnp.ndarray
    cost: jnp.ndarray


def _owner_of(code):
    return jnp.maximum(code, 0) % 4 - 1


def _type_of(code):
    return jnp.maximum(code, 0) // 4


def legal_actions(params: GameParams, state: GameState) -> LegalActions:
    """`Unit.getUnitActions(gs)` of every slot, judged on the state's current board. Dead slots
    and neutral units (resources) get an all-False row, NONE included: no player owns them, so
    Java never enumerates them. Busy units are enumerated too; a bot reads only its free ones."""
    return _rows(params, state, state.unit_type, state.owner, state.x, state.y, state.resources,
                 state.alive)


def legal_actions_of(params: GameParams, state: GameState, slots) -> LegalActions:
    """The rows of `legal_actions` for the slots `slots` only (any shape `S`; fields `S + (K,)`),
    each exactly that slot's row of the full table. The random bots call it for one free unit
    at a time, so a call costs `K` cell lookups per unit drawn, not per slot of the table (XLA:CPU
    runs gathers element by element, and most slots of a table are empty)."""
    slots = jnp.asarray(slots, jnp.int32)
    shape = slots.shape
    flat = slots.reshape(-1)
    rows = _rows(params, state, state.unit_type[flat], state.owner[flat], state.x[flat],
                 state.y[flat], state.resources[flat], state.alive[flat])
    return jax.tree.map(lambda a: a.reshape(shape + (NUM_CANDIDATES,)), rows)


def _rows(params: GameParams, state: GameState, unit_type, owner, x, y, resources, alive):
    """`legal_actions` rows `(M, K)` of the `M` units with these fields on `state`'s board."""
    utt = params.utt
    ut = unit_type.astype(jnp.int32)[:, None]
    own = owner.astype(jnp.int32)[:, None]
    ux = x.astype(jnp.int32)[:, None]
    uy = y.astype(jnp.int32)[:, None]
    carried = resources[:, None]
    acting = (alive & (owner >= 0))[:, None]
    tx = ux + jnp.asarray(CAND_DX)[None, :]
    ty = uy + jnp.asarray(CAND_DY)[None, :]
    code = rules.code_at(params, state, tx, ty)  # (N, K): BLOCKED, EMPTY or the unit's code
    occupied = code >= 0
    empty = code == EMPTY
    t_owner = _owner_of(code)
    t_type = _type_of(code)

    rng = rules.by_type(utt.attack_range, ut)
    enemy = occupied & (t_owner >= 0) & (t_owner != own)
    d2 = jnp.asarray(CAND_DX * CAND_DX + CAND_DY * CAND_DY)[None, :]
    can_attack = rules.by_type(utt.can_attack, ut)
    can_harvest = rules.by_type(utt.can_harvest, ut)
    stock = state.player_resources[jnp.clip(own, 0, 1)]
    ptype = jnp.asarray(CAND_PTYPE)[None, :]
    pcost = rules.by_type(utt.cost, ptype)
    produces = rules.produces_type(params, ut, ptype)

    group = {g: jnp.asarray(GROUP == g)[None, :] for g in "ABCDEFG"}
    valid = (
        (group["A"] & can_attack & (rng == 1) & enemy)
        | (group["B"] & can_attack & (rng > 1) & enemy & (d2 <= rng * rng))
        | (group["C"] & can_harvest & (carried == 0) & occupied
           & rules.by_type(utt.is_resource, t_type))
        | (group["D"] & can_harvest & (carried > 0) & occupied
           & rules.by_type(utt.is_stockpile, t_type) & (t_owner == own))
        | (group["E"] & produces & (stock >= pcost) & empty)
        | (group["F"] & rules.by_type(utt.can_move, ut) & empty)
        | group["G"]) & acting

    ctype = jnp.asarray(CAND_TYPE)[None, :]
    act = rules.Act(action_type=ctype, direction=jnp.asarray(CAND_DIR)[None, :],
                    produce_type=ptype, target_x=tx, target_y=ty,
                    duration=jnp.full_like(ctype, NONE_DURATION))
    position = rules.reserved_position(params, ux, uy, act)
    cost = jnp.where(ctype == PRODUCE, pcost, 0).astype(jnp.int32)
    return LegalActions(valid=valid, target_x=tx, target_y=ty,
                        position=jnp.broadcast_to(position, valid.shape),
                        cost=jnp.broadcast_to(cost, valid.shape))


# Sanity of the static tables: BLOCKED is a code no unit has, so off-board cells are never
# targets; the centre cell is not a candidate.
assert BLOCKED < EMPTY < 0
assert not np.any((GROUP == "B") & (CAND_DX == 0) & (CAND_DY == 0))


def candidate_entry(legal: LegalActions, slot: int, k: int):
    """Host-side: candidate `k` of `slot` as `(action_type, parameter, produce_type, target_x,
    target_y)` in the convention of `oracle.player_action_entries` (parameter: NONE's duration,
    the direction of MOVE/HARVEST/RETURN/PRODUCE, -1 for ATTACK; produce type -1 unless PRODUCE;
    targets -1 unless ATTACK)."""
    t = int(CAND_TYPE[k])
    if t == ATTACK:
        return (t, -1, -1, int(np.asarray(legal.target_x)[slot, k]),
                int(np.asarray(legal.target_y)[slot, k]))
    if t == NONE:
        return (t, NONE_DURATION, -1, -1, -1)
    return (t, int(CAND_DIR[k]), int(CAND_PTYPE[k]) if t == PRODUCE else -1, -1, -1)


def java_list(legal: LegalActions, slot: int) -> list[tuple[int, int, int, int, int]]:
    """Host-side: `slot`'s legal actions in Java's list order (see `candidate_entry`)."""
    valid = np.asarray(legal.valid[slot])
    return [candidate_entry(legal, slot, int(k)) for k in np.nonzero(valid)[0]]
