"""The AbstractionLayerAI framework (spec microrts-bots.md §1): the per-unit abstract-action table
and its sequential translation into one ordered `PlayerAction` per cycle.

Java keeps `actions`, a `LinkedHashMap` unit → abstract action: iteration follows the order in
which a unit *first* got an entry, re-assigning keeps the position, and an entry leaves only when
`translateActions` finds its unit dead or its action completed. Here that is one row per unit
slot: `seq` (insertion rank, -1 when absent) plus the action's parameters. A Java `Unit`
reference is a slot plus the creation key the slot held (slots are reused by later produces).

`translate` runs `translateActions`: completed and dead entries are dropped (vectorised: the
tests read only the game state), then the free units' entries execute one by one in `seq` order,
each seeing the cells its predecessors' desires reserve (so the loop is sequential, bounded by
the number of such units), each desire is checked against the reservations of in-progress
actions plus the desires accepted before it, and every free own unit left without an action gets
NONE(10), in unit order, after the accepted desires.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.agents import primitives as P
from jaxrts.agents.pathfinding import astar
from jaxrts.env import rules
from jaxrts.env.batching import batch_max
from jaxrts.env.rules import Act
from jaxrts.env.state import (ATTACK, HARVEST, MOVE, NONE, PRODUCE, RETURN, ActionList,
                              GameParams, GameState)

# Abstract-action kinds (0: no entry).
AA_NONE, AA_MOVE, AA_ATTACK, AA_HARVEST, AA_BUILD, AA_TRAIN = range(6)
IDLE_DURATION = 10  # `fillWithNones(gs, player, 10)`


@struct.dataclass
class BotState:
    """The abstraction layer's `actions` table, one row per unit slot, plus bot flags.

    `kind`/`seq`: the entry (AA_* and insertion rank; `seq = -1`, `kind = 0` when absent);
    `unit_key`: the creation key of the unit the entry belongs to; `target`/`target_key`: the
    Attack target or the Harvest resource; `tx, ty`: the Move/Build cell, the Harvest resource's
    cell; `bx, by`: the Harvest base's cell (bases and resources never move, so a reference's
    cell is fixed when it is made); `base`/`base_key`: the Harvest base; `utype`: the Build/Train
    type; `train_done`: `Train`'s one-shot flag. `next_seq` counts insertions. `flag` is a
    per-bot boolean (WorkerRushPlusPlus's `resourse`)."""

    kind: jnp.ndarray
    seq: jnp.ndarray
    unit_key: jnp.ndarray
    target: jnp.ndarray
    target_key: jnp.ndarray
    base: jnp.ndarray
    base_key: jnp.ndarray
    tx: jnp.ndarray
    ty: jnp.ndarray
    bx: jnp.ndarray
    by: jnp.ndarray
    utype: jnp.ndarray
    train_done: jnp.ndarray
    next_seq: jnp.ndarray
    flag: jnp.ndarray


def init_bot_state(params: GameParams) -> BotState:
    """An empty table (a fresh Java bot)."""
    n = params.num_slots
    z = jnp.zeros((n,), jnp.int32)
    return BotState(kind=jnp.zeros((n,), jnp.int8), seq=z - 1, unit_key=z, target=z - 1,
                    target_key=z, base=z - 1, base_key=z, tx=z, ty=z, bx=z, by=z,
                    utype=jnp.zeros((n,), jnp.int8), train_done=jnp.zeros((n,), bool),
                    next_seq=jnp.zeros((), jnp.int32), flag=jnp.ones((), bool))


@struct.dataclass
class Orders:
    """The abstract actions one `getAction` call assigns (at most one per unit): `put` marks the
    units, `phase` orders the calls (Java's behaviour loops run one after the other, each in unit
    order), the rest are the new actions' parameters (as in `BotState`)."""

    put: jnp.ndarray
    phase: jnp.ndarray
    kind: jnp.ndarray
    target: jnp.ndarray
    base: jnp.ndarray
    tx: jnp.ndarray
    ty: jnp.ndarray
    utype: jnp.ndarray

    @staticmethod
    def empty(n: int) -> "Orders":
        z = jnp.zeros((n,), jnp.int32)
        return Orders(put=jnp.zeros((n,), bool), phase=z, kind=z, target=z - 1, base=z - 1,
                      tx=z, ty=z, utype=z)

    def add(self, mask, phase, kind, target=None, base=None, tx=None, ty=None, utype=None):
        """More orders (`mask` over slots); a later `add` overrides an earlier one for a unit."""
        def sel(new, old):
            return old if new is None else jnp.where(mask, jnp.asarray(new, jnp.int32), old)
        return Orders(put=self.put | mask, phase=sel(phase, self.phase), kind=sel(kind, self.kind),
                      target=sel(target, self.target), base=sel(base, self.base),
                      tx=sel(tx, self.tx), ty=sel(ty, self.ty), utype=sel(utype, self.utype))


def apply_orders(state: GameState, bs: BotState, orders: Orders, urank=None) -> BotState:
    """The `actions.put(unit, action)` calls of one `getAction`: a unit with an entry keeps its
    position; new entries are appended in call order (phase, then unit order). `urank`: the
    slots' unit-list positions (`primitives.unit_rank`), if the caller has them."""
    ckey = state.creation_key
    n = state.alive.shape[0]
    if urank is None:
        urank = P.unit_rank(state)[0]
    put = orders.put & state.alive
    present = (bs.seq >= 0) & (bs.unit_key == ckey)
    new = put & ~present
    # (phase, unit-list position) as one small key, so the sort packs (primitives.argsort_valid).
    rank = P.positions(P.argsort_valid(orders.phase * n + urank, new))
    seq = jnp.where(new, bs.next_seq + rank, jnp.where(put, bs.seq, bs.seq))
    tgt, base = orders.target, orders.base
    x, y = P.unit_xy(state)
    ts, bsl = jnp.clip(tgt, 0, n - 1), jnp.clip(base, 0, n - 1)
    harvest = orders.kind == AA_HARVEST

    def sel(newv, old):
        return jnp.where(put, newv.astype(old.dtype), old)

    return bs.replace(
        kind=sel(orders.kind, bs.kind), seq=sel(seq, bs.seq), unit_key=sel(ckey, bs.unit_key),
        target=sel(tgt, bs.target), target_key=sel(ckey[ts], bs.target_key),
        base=sel(base, bs.base), base_key=sel(ckey[bsl], bs.base_key),
        tx=sel(jnp.where(harvest, x[ts], orders.tx), bs.tx),
        ty=sel(jnp.where(harvest, y[ts], orders.ty), bs.ty),
        bx=sel(x[bsl], bs.bx), by=sel(y[bsl], bs.by),
        utype=sel(orders.utype, bs.utype), train_done=sel(jnp.zeros_like(put), bs.train_done),
        next_seq=bs.next_seq + jnp.sum(new).astype(jnp.int32))


def completed(params: GameParams, state: GameState, bs: BotState):
    """Each entry's `completed(gs)` (spec §1.2): Move — the unit stands on the cell; Attack,
    Harvest ([J]) — the target unit is gone; Build — any unit stands on the cell; Train — its
    one-shot flag."""
    x, y = P.unit_xy(state)
    kind = bs.kind.astype(jnp.int32)
    target_alive = P.is_alive_ref(state, bs.target, bs.target_key)
    cell_taken = rules.unit_at(params, state, bs.tx, bs.ty) >= 0
    return jnp.select(
        [kind == AA_MOVE, kind == AA_ATTACK, kind == AA_HARVEST, kind == AA_BUILD,
         kind == AA_TRAIN],
        [(x == bs.tx) & (y == bs.ty), ~target_alive, ~target_alive, cell_taken, bs.train_done],
        True)


def translate(params: GameParams, state: GameState, bs: BotState, player, urank=None):
    """Java `translateActions(player, gs)`: returns `(ActionList, BotState)`; the list holds the
    accepted desires in table order, then NONE(10) for every other free own unit in unit order
    (capacity `params.num_slots`). `urank`: as in `apply_orders`."""
    n = params.num_slots
    size = state.occupancy.shape[0]
    utt = params.utt
    player = jnp.asarray(player, jnp.int32)
    stock = state.player_resources[player]
    x, y = P.unit_xy(state)
    ut = state.unit_type.astype(jnp.int32)
    own = state.alive & (state.owner.astype(jnp.int32) == player)

    present = bs.seq >= 0
    unit_alive = state.alive & (state.creation_key == bs.unit_key)
    drop = present & (~unit_alive | completed(params, state, bs))
    bs = bs.replace(seq=jnp.where(drop, -1, bs.seq),
                    kind=jnp.where(drop, AA_NONE, bs.kind).astype(bs.kind.dtype))
    execs = (bs.seq >= 0) & ~state.busy & own

    blocked0 = ~P.gs_free(params, state)
    pend_pos, pend_cost = P.reservations(params, state)
    terrain = params.terrain.reshape(-1)

    def body(i, carry):
        remaining, ru, pa_pos, pa_cost, out, train_done = carry
        s = jnp.argmin(jnp.where(remaining, bs.seq, P.BIG)).astype(jnp.int32)
        active = remaining[s]
        remaining = remaining.at[s].set(False)
        kind = bs.kind[s].astype(jnp.int32)
        ux, uy, u_t = x[s], y[s], ut[s]
        rng = rules.by_type(utt.attack_range, u_t)
        carrying = state.resources[s] > 0
        tslot = jnp.clip(bs.target[s], 0, n - 1)
        # Where to go and how close: Attack the target's live cell within attack range; Harvest
        # next to the resource (or the base when carrying); Build next to the site; Move onto it.
        gx = jnp.select([kind == AA_ATTACK, (kind == AA_HARVEST) & carrying],
                        [x[tslot], bs.bx[s]], bs.tx[s])
        gy = jnp.select([kind == AA_ATTACK, (kind == AA_HARVEST) & carrying],
                        [y[tslot], bs.by[s]], bs.ty[s])
        grange = jnp.select([kind == AA_ATTACK, kind == AA_MOVE], [rng, 0], 1)
        in_range = (gx - ux) * (gx - ux) + (gy - uy) * (gy - uy) <= rng * rng
        attack_now = (kind == AA_ATTACK) & in_range
        pathing = active & ((kind == AA_MOVE) | (kind == AA_HARVEST) | (kind == AA_BUILD)
                            | ((kind == AA_ATTACK) & ~in_range))
        step_dir, _ = astar(params, blocked0 | ru, ux, uy, gx, gy, grange, pathing)
        adj_dir = P.neighbour_direction(ux, uy, gx, gy)
        train_dir = P.train_direction(params, state, s, bs.utype[s].astype(jnp.int32),
                                      ~blocked0)
        moves = pathing & (step_dir >= 0)
        # The concrete action (type -1: null).
        atype = jnp.select(
            [attack_now, moves, (kind == AA_HARVEST) & (adj_dir >= 0),
             (kind == AA_BUILD) & (adj_dir >= 0), (kind == AA_TRAIN) & (train_dir >= 0)],
            [ATTACK, MOVE, jnp.where(carrying, RETURN, HARVEST), PRODUCE, PRODUCE], -1)
        atype = jnp.where(active, atype, -1)
        adir = jnp.select([atype == MOVE, kind == AA_TRAIN], [step_dir, train_dir], adj_dir)
        act = Act(action_type=atype, direction=jnp.maximum(adir, 0),
                  produce_type=jnp.where(atype == PRODUCE, bs.utype[s].astype(jnp.int32), 0),
                  target_x=jnp.where(atype == ATTACK, gx, 0),
                  target_y=jnp.where(atype == ATTACK, gy, 0), duration=jnp.int32(0))
        pos = rules.reserved_position(params, ux, uy, act)
        cost = rules.reserved_cost(params, act)
        nx, ny = rules.neighbour(ux, uy, act.direction)
        ncell = rules.flat_cell(params, nx, ny)
        # `isUnitActionAllowed` for the Move/Build/Train results (Attack and Harvest/Return are
        # returned unchecked): a MOVE needs an empty board cell; any action must be consistent
        # with the in-progress reservations only.
        cell_empty = (terrain.at[ncell].get(mode="fill", fill_value=1) == 0) & (
            state.occupancy.at[ncell].get(mode="fill", fill_value=0) < 0)
        allowed = (P.position_free_of(pos, pend_pos)
                   & P.cost_ok_against(cost, pend_cost, player, stock)
                   & ((atype != MOVE) | cell_empty))
        checked = (atype == MOVE) | (atype == PRODUCE)
        desire = (atype >= 0) & (~checked | allowed)
        # Every desire reserves its cells for the later units' paths, accepted or not.
        reserves = desire & ((atype == MOVE) | (atype == PRODUCE))
        ru = ru.at[jnp.where(reserves, ncell, size)].set(True, mode="drop")
        accept = desire & P.position_free_of(pos, pa_pos) & P.cost_ok_against(
            cost, pa_cost, player, stock)
        pa_pos = pa_pos.at[jnp.where(accept, s, n)].set(pos, mode="drop")
        pa_cost = pa_cost.at[player].add(jnp.where(accept, cost, 0))
        idx = jnp.where(accept, s, n)
        out = tuple(o.at[idx].set(v, mode="drop") for o, v in zip(
            out, (i, act.action_type, act.direction, act.produce_type, act.target_x,
                  act.target_y)))
        train_done = train_done.at[jnp.where(active & (kind == AA_TRAIN), s, n)].set(
            True, mode="drop")
        return remaining, ru, pa_pos, pa_cost, out, train_done

    zi = jnp.zeros((n,), jnp.int32)
    out0 = (jnp.full((n,), -1, jnp.int32), zi, zi, zi, zi, zi)
    carry = (execs, jnp.zeros((size,), bool), pend_pos, pend_cost, out0, bs.train_done)
    _, _, _, _, out, train_done = jax.lax.fori_loop(0, batch_max(jnp.sum(execs)), body, carry)
    bs = bs.replace(train_done=train_done)
    order, a_type, a_dir, a_ptype, a_tx, a_ty = out
    accepted = order >= 0
    fill = own & ~state.busy & ~accepted
    # List order: accepted desires in execution order, then the NONE fills in unit order.
    if urank is None:
        urank = P.unit_rank(state)[0]
    listed = accepted | fill
    slots = P.argsort_valid(jnp.where(accepted, order, n + urank), listed)
    used = listed[slots]
    fill_s = fill[slots]
    actions = ActionList(
        unit=jnp.where(used, slots, -1),
        action_type=jnp.where(used & ~fill_s, a_type[slots], NONE),
        direction=jnp.where(used & ~fill_s, a_dir[slots], 0),
        produce_type=jnp.where(used & ~fill_s, a_ptype[slots], 0),
        target_x=jnp.where(used & ~fill_s, a_tx[slots], 0),
        target_y=jnp.where(used & ~fill_s, a_ty[slots], 0),
        duration=jnp.where(used & fill_s, IDLE_DURATION, 0))
    return actions, bs
