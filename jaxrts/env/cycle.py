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
from jaxrts.env.batching import batch_any, batch_max
from jaxrts.env.state import (ATTACK, HARVEST, MOVE, NONE, PRODUCE, RETURN, GameParams,
                              GameState)

_BIG = jnp.iinfo(jnp.int32).max


def _set(arr, idx, value):
    return arr.at[idx].set(jnp.asarray(value).astype(arr.dtype), mode="drop")


def _execute(params: GameParams, state: GameState, s, spawnable, active):
    """Java `UnitAction.execute(unit, gs)` for the assignment of slot `s` (spec §4.5, 0.6.0);
    nothing happens where `active` is False."""
    n = params.num_slots
    cells = state.occupancy.shape[0]
    utt = params.utt
    t = jnp.where(active, state.action_type[s].astype(jnp.int32), -1)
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

    # Exactly one action type runs, so each array below is written by one scatter whose indices
    # (sent out of range where unused) never collide: fewer scatters per executed action.
    # ATTACK_LOCATION: whatever unit stands on the cell now, of any owner, loses minDamage hp.
    hit = is_attack & (target >= 0)
    hp_after = state.hp[safe_target].astype(jnp.int32) - utt.min_damage[ut]
    # HARVEST: no check that the target is a Resource (0.6.0, C5); the load is set, not added.
    amount = utt.harvest_amount[ut]
    harvest = (t == HARVEST) & (target >= 0) & utt.can_harvest[ut] & (carried == 0)
    left = state.resources[safe_target] - amount
    # RETURN: into any stockpile now on the cell (its owner was checked at issue only, C17).
    delivers = ((t == RETURN) & (target >= 0)
                & utt.is_stockpile[state.unit_type[safe_target].astype(jnp.int32)]
                & (carried > 0))
    # Removal of a unit brought to hp <= 0 or resources <= 0: it leaves the board and its pending
    # assignment is dropped (but if it is still in this cycle's ready set, that action runs).
    killed = (hit & (hp_after <= 0)) | (harvest & (left <= 0))
    victim = jnp.where(killed, target, n)
    # MOVE: no checks at all; a unit that died this cycle moves off the board's books.
    move = t == MOVE
    on_board_mover = move & state.alive[s]
    # PRODUCE: a new unit in a slot that was free when the cycle began (never one freed during
    # it, whose owner may still have a ready action); the cost is paid now and may go negative.
    produce = t == PRODUCE
    ptype = jnp.clip(state.action_produce_type[s].astype(jnp.int32), 0, utt.cost.shape[0] - 1)
    # The first free slot, by a plain min (an argmax is a variadic reduce, about twice the cost).
    first_free = jnp.min(jnp.where(spawnable, jnp.arange(n, dtype=jnp.int32), n))
    new = jnp.minimum(first_free, n - 1)
    overflow = produce & (first_free == n)  # only possible with a reduced `max_units`
    produce = produce & ~overflow
    new_idx = jnp.where(produce, new, n)

    def put(arr, idx, values):
        idx = jnp.stack(idx)
        values = jnp.stack([jnp.asarray(v).astype(arr.dtype) for v in values])
        return arr.at[idx].set(values, mode="drop")

    player_resources = state.player_resources.at[player].add(
        jnp.where(delivers, carried, 0) - jnp.where(produce, utt.cost[ptype], 0))
    state = state.replace(
        hp=put(state.hp, [jnp.where(hit, target, n), new_idx], [hp_after, utt.hp[ptype]]),
        resources=put(state.resources,
                      [jnp.where(harvest, target, n), jnp.where(harvest, s, n),
                       jnp.where(delivers, s, n), new_idx], [left, amount, 0, 0]),
        alive=put(state.alive, [victim, new_idx], [False, True]),
        busy=put(state.busy, [jnp.where(active, s, n), victim, new_idx], [False, False, False]),
        occupancy=put(state.occupancy,
                      [jnp.where(killed, target_cell, cells),
                       jnp.where(on_board_mover, rules.flat_cell(params, ux, uy), cells),
                       jnp.where(on_board_mover, target_cell, cells),
                       jnp.where(produce, target_cell, cells)], [-1, -1, s, new]),
        x=put(state.x, [jnp.where(move, s, n), new_idx], [nx, nx]),
        y=put(state.y, [jnp.where(move, s, n), new_idx], [ny, ny]),
        unit_type=_set(state.unit_type, new_idx, ptype),
        owner=_set(state.owner, new_idx, player),
        creation_key=_set(state.creation_key, new_idx, state.next_creation_key),
        next_creation_key=state.next_creation_key + produce.astype(jnp.int32),
        player_resources=player_resources)
    return state, _set(spawnable, new_idx, False), overflow


def cycle(params: GameParams, state: GameState):
    """One game cycle: `time += 1`, then every assignment with `start + ETA <= time`, in insertion
    order. Durations <= 0 therefore complete in the next cycle, like 1 (C22). Returns the state
    and whether a produce found no free slot (see `maps.load_map`'s `max_units`)."""
    state = state.replace(time=state.time + 1)
    ready = state.busy & (state.action_start + state.action_duration <= state.time)
    # A ready NONE does nothing when it executes, and nothing reads another unit's pending
    # assignment during the cycle, so all of them leave at once; only the others need the
    # sequential loop (most ready actions are NONEs: invalid rows, explicit no-ops, the
    # abstraction bots' NONE(10) fillers), which halves its batched trip count.
    waits = ready & (state.action_type == NONE)
    ready = ready & ~waits
    state = state.replace(busy=state.busy & ~waits)
    spawnable = ~state.alive
    seq = state.action_seq  # nothing is issued during the cycle
    trips = batch_max(jnp.sum(ready))
    no_overflow = jnp.zeros((), bool)
    # The next ready action in insertion order by one plain `min` over `rel_seq << slot_bits |
    # slot` (sequence numbers are distinct; a variadic argmin reduce costs about twice as much
    # on XLA:CPU, and the keys above the last one taken need no "done" mask to update), where
    # the ready set's sequence numbers, rebased on their minimum, leave room for the slot bits
    # across the batch; else the argmin, taken by a real `cond` (the predicate is batch-wide).
    n = params.num_slots
    slot_bits = max(1, (n - 1).bit_length())
    base = jnp.min(jnp.where(ready, seq, _BIG))
    rel = jnp.where(ready, seq - base, 0)
    fits = ~batch_any(jnp.any(rel >= (_BIG >> slot_bits)))
    key = jnp.where(ready, (rel << slot_bits) | jnp.arange(n, dtype=jnp.int32), _BIG)

    def by_key(state):
        def body(_, carry):
            state, last, spawnable, overflow = carry
            nxt = jnp.min(jnp.where(key > last, key, _BIG))
            active = nxt < _BIG  # False once this game has run its ready set (batched loops)
            s = jnp.where(active, nxt & ((1 << slot_bits) - 1), 0)
            state, spawnable, full = _execute(params, state, s, spawnable, active)
            return state, nxt, spawnable, overflow | full

        out = jax.lax.fori_loop(0, trips, body, (state, jnp.int32(-1), spawnable, no_overflow))
        return out[0], out[3]

    def by_argmin(state):
        def body(_, carry):
            state, remaining, spawnable, overflow = carry
            s = jnp.argmin(jnp.where(remaining, seq, _BIG))
            active = remaining[s]
            remaining = remaining.at[s].set(False)
            state, spawnable, full = _execute(params, state, s, spawnable, active)
            return state, remaining, spawnable, overflow | full

        out = jax.lax.fori_loop(0, trips, body, (state, ready, spawnable, no_overflow))
        return out[0], out[3]

    return jax.lax.cond(fits, by_key, by_argmin, state)
