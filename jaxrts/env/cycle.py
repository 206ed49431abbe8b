"""Java `GameState.cycle()`: advance time and execute the ready assignments (spec §4.5, §6).

The ready set is fixed before anything executes; its actions then run one at a time in insertion
order on the live board (C2), so a unit killed earlier in the cycle still executes its own ready
action (C7), a harvest finds whatever now stands on its cell (C5), and a move that completes before
an attack on its old cell makes the attack miss. Effects are written as conditional scatters (an
index sent out of range is dropped), never as whole-array selects, so one execution touches a few
elements only.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrts.env import rules
from jaxrts.env.state import ATTACK, HARVEST, MOVE, PRODUCE, RETURN, GameParams, GameState

_BIG = jnp.iinfo(jnp.int32).max


def _set(arr, idx, value):
    return arr.at[idx].set(jnp.asarray(value).astype(arr.dtype), mode="drop")


def _execute(params: GameParams, state: GameState, s, spawnable):
    """Java `UnitAction.execute(unit, gs)` for the assignment of slot `s` (spec §4.5, 0.6.0)."""
    n = params.num_slots
    cells = state.occupancy.shape[0]
    utt = params.utt
    t = state.action_type[s].astype(jnp.int32)
    ut = state.unit_type[s].astype(jnp.int32)
    player = jnp.clip(state.owner[s].astype(jnp.int32), 0, 1)
    ux = state.x[s].astype(jnp.int32)
    uy = state.y[s].astype(jnp.int32)
    carried = state.resources[s]
    nx, ny = rules.neighbour(ux, uy, state.action_dir[s].astype(jnp.int32))
    is_attack = t == ATTACK
    tx = jnp.where(is_attack, state.action_target_x[s].astype(jnp.int32), nx)
    ty = jnp.where(is_attack, state.action_target_y[s].astype(jnp.int32), ny)
    target_cell = rules.flat_cell(params, tx, ty)
    target = rules.unit_at(params, state, tx, ty)
    safe_target = jnp.maximum(target, 0)

    # ATTACK_LOCATION: whatever unit stands on the cell now, of any owner, loses minDamage hp.
    hit = is_attack & (target >= 0)
    hp_after = state.hp[safe_target].astype(jnp.int32) - utt.min_damage[ut]
    hp = _set(state.hp, jnp.where(hit, target, n), hp_after)
    # HARVEST: no check that the target is a Resource (0.6.0, C5); the load is set, not added.
    amount = utt.harvest_amount[ut]
    harvest = (t == HARVEST) & (target >= 0) & utt.can_harvest[ut] & (carried == 0)
    left = state.resources[safe_target] - amount
    resources = _set(state.resources, jnp.where(harvest, target, n), left)
    resources = _set(resources, jnp.where(harvest, s, n), amount)
    # RETURN: into any stockpile now on the cell (its owner was checked at issue only, C17).
    delivers = ((t == RETURN) & (target >= 0)
                & utt.is_stockpile[state.unit_type[safe_target].astype(jnp.int32)]
                & (carried > 0))
    player_resources = state.player_resources.at[player].add(jnp.where(delivers, carried, 0))
    resources = _set(resources, jnp.where(delivers, s, n), 0)
    # Removal of a unit brought to hp <= 0 or resources <= 0: it leaves the board and its pending
    # assignment is dropped (but if it is still in this cycle's ready set, that action runs).
    killed = (hit & (hp_after <= 0)) | (harvest & (left <= 0))
    victim = jnp.where(killed, target, n)
    alive = _set(state.alive, victim, False)
    busy = _set(state.busy, victim, False)
    occupancy = _set(state.occupancy, jnp.where(killed, target_cell, cells), -1)

    # MOVE: no checks at all; a unit that died this cycle moves off the board's books.
    move = t == MOVE
    x = _set(state.x, jnp.where(move, s, n), nx)
    y = _set(state.y, jnp.where(move, s, n), ny)
    on_board_mover = move & state.alive[s]
    occupancy = _set(occupancy, jnp.where(on_board_mover, rules.flat_cell(params, ux, uy), cells),
                     -1)
    occupancy = _set(occupancy, jnp.where(on_board_mover, target_cell, cells), s)

    # PRODUCE: a new unit in a slot that was free when the cycle began (never one freed during
    # it, whose owner may still have a ready action); the cost is paid now and may go negative.
    produce = t == PRODUCE
    ptype = jnp.clip(state.action_produce_type[s].astype(jnp.int32), 0, utt.cost.shape[0] - 1)
    new = jnp.argmax(spawnable)
    new_idx = jnp.where(produce, new, n)
    spawnable = _set(spawnable, new_idx, False)
    player_resources = player_resources.at[player].add(jnp.where(produce, -utt.cost[ptype], 0))
    occupancy = _set(occupancy, jnp.where(produce, target_cell, cells), new)
    state = state.replace(
        hp=_set(hp, new_idx, utt.hp[ptype]),
        resources=_set(resources, new_idx, 0),
        alive=_set(alive, new_idx, True),
        busy=_set(busy, new_idx, False),
        unit_type=_set(state.unit_type, new_idx, ptype),
        owner=_set(state.owner, new_idx, player),
        x=_set(x, new_idx, nx),
        y=_set(y, new_idx, ny),
        creation_key=_set(state.creation_key, new_idx, state.next_creation_key),
        next_creation_key=state.next_creation_key + produce.astype(jnp.int32),
        player_resources=player_resources,
        occupancy=occupancy)
    return state, spawnable


def cycle(params: GameParams, state: GameState) -> GameState:
    """One game cycle: `time += 1`, then every assignment with `start + ETA <= time`, in insertion
    order. Durations <= 0 therefore complete in the next cycle, like 1 (C22)."""
    state = state.replace(time=state.time + 1)
    ready = state.busy & (state.action_start + state.action_duration <= state.time)
    spawnable = ~state.alive

    def body(carry):
        state, remaining, spawnable = carry
        s = jnp.argmin(jnp.where(remaining, state.action_seq, _BIG))
        remaining = remaining.at[s].set(False)
        state = state.replace(busy=state.busy.at[s].set(False))
        state, spawnable = _execute(params, state, s, spawnable)
        return state, remaining, spawnable

    state, _, _ = jax.lax.while_loop(lambda c: jnp.any(c[1]), body, (state, ready, spawnable))
    return state
