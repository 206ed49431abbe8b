"""The per-unit word that the per-cell computations of a step read (action masks, standard
observation), and the one gather that brings it to the cells.

Masks and the standard observation both need a summary of the unit standing on each cell. It
is computed per slot (where the per-type lookups are cheap: 118 slots, not 256 cells) as one
int32 word and brought to the cells through the occupancy grid by `cell_words`, which both
`masks.action_masks` and `observation.observe` call: where one program builds both for the same
state (every env step) XLA merges the two identical gathers into one. One word, not one per
consumer: XLA:CPU's gather costs per element gathered (two words cost two gathers' time).

Fields (`F_*`, bit offset; width): the observation's one-hot sources `F_HP` hp clipped to 0-4
(3), `F_RES` resources clipped to 0-4 (3), `F_OWNER` `owner + 1` (2; 0 neutral), `F_TYPE`
`type + 1` (4), `F_ACTION` the pending action type, 0 when idle (3); then for the masks
`F_BUSY`, and the facts of the unit's type: `F_CAN_MOVE`, `F_CAN_HARVEST`, `F_RANGE` the attack
range clipped to the 7x7 window's radius, 0 for a unit that cannot attack (2), `F_PRODUCES` the
types it produces (7 bits), `F_IS_RESOURCE`, `F_IS_STOCKPILE`. Bits 29-30 are free for
per-cell fields (`observation` puts the wall and reserved flags there); bit 31 stays clear.

The owner field is `owner + 1`, not the owner relative to an observer, so the words are the
same for both players (a self-play step gathers them once); the observation's owner channels
compare with player-dependent values instead.
"""

from __future__ import annotations

import jax.numpy as jnp

from jaxrts.env import rules
from jaxrts.env.state import ATTACK_WINDOW, GameParams, GameState
from jaxrts.env.units import NUM_TYPES

F_HP, F_RES, F_OWNER, F_TYPE, F_ACTION = 0, 3, 6, 8, 12
F_BUSY, F_CAN_MOVE, F_CAN_HARVEST, F_RANGE, F_PRODUCES = 15, 16, 17, 18, 20
F_IS_RESOURCE, F_IS_STOCKPILE = 27, 28
FIRST_FREE_BIT = 29
MAX_RANGE = ATTACK_WINDOW // 2


def slot_words(params: GameParams, state: GameState):
    """`(slots,)` int32: each slot's unit word (module doc)."""
    i32 = jnp.int32
    utt = params.utt
    ut = state.unit_type.astype(i32)
    produces_bits = jnp.sum(utt.produces.astype(i32) << jnp.arange(NUM_TYPES), axis=-1)
    rng = jnp.minimum(utt.attack_range.astype(i32) * utt.can_attack.astype(i32), MAX_RANGE)
    per_type = ((utt.can_move.astype(i32) << F_CAN_MOVE)
                | (utt.can_harvest.astype(i32) << F_CAN_HARVEST)
                | (jnp.maximum(rng, 0) << F_RANGE)
                | (produces_bits.astype(i32) << F_PRODUCES)
                | (utt.is_resource.astype(i32) << F_IS_RESOURCE)
                | (utt.is_stockpile.astype(i32) << F_IS_STOCKPILE))
    action = jnp.where(state.busy, state.action_type.astype(i32), 0)
    return (jnp.clip(state.hp.astype(i32), 0, 4)
            | (jnp.clip(state.resources.astype(i32), 0, 4) << F_RES)
            | ((state.owner.astype(i32) + 1) << F_OWNER)
            | ((ut + 1) << F_TYPE)
            | (action << F_ACTION)
            | (state.busy.astype(i32) << F_BUSY)
            | rules.by_type(per_type, ut))


def cell_words(params: GameParams, state: GameState):
    """`(cells,)` int32: the word of the unit on each padded cell (`y*Wp + x`), 0 where no unit
    stands."""
    slot = state.occupancy.astype(jnp.int32)
    return jnp.where(slot >= 0, slot_words(params, state)[jnp.maximum(slot, 0)], 0)
