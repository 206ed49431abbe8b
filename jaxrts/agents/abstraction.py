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

    # Everything about an entry's translation that does not depend on its predecessors'
    # reservations, for all slots at once (the loop below then reads one row per unit).
    kind = bs.kind.astype(jnp.int32)
    arange_ = rules.by_type(utt.attack_range, ut)
    carrying = state.resources > 0
    tslot = jnp.clip(bs.target, 0, n - 1)
    # Where to go and how close: Attack the target's live cell within attack range; Harvest
    # next to the resource (or the base when carrying); Build next to the site; Move onto it.
    to_target = kind == AA_ATTACK
    to_base = (kind == AA_HARVEST) & carrying
    gx = jnp.where(to_target, x[tslot], jnp.where(to_base, bs.bx, bs.tx))
    gy = jnp.where(to_target, y[tslot], jnp.where(to_base, bs.by, bs.ty))
    grange = jnp.select([kind == AA_ATTACK, kind == AA_MOVE], [arange_, 0], 1)
    in_range = (gx - x) * (gx - x) + (gy - y) * (gy - y) <= arange_ * arange_
    attack_now = (kind == AA_ATTACK) & in_range
    wants_path = ((kind == AA_MOVE) | (kind == AA_HARVEST) | (kind == AA_BUILD)
                  | ((kind == AA_ATTACK) & ~in_range))
    adj_dir = P.neighbour_direction(x, y, gx, gy)
    utype = bs.utype.astype(jnp.int32)
    train_dir = P.train_directions(params, state, utype, ~blocked0, player)
    # The concrete action when no path step is taken (type -1: null); a found step is a MOVE.
    alt_type = jnp.select(
        [attack_now, (kind == AA_HARVEST) & (adj_dir >= 0), (kind == AA_BUILD) & (adj_dir >= 0),
         (kind == AA_TRAIN) & (train_dir >= 0)],
        [ATTACK, jnp.where(carrying, RETURN, HARVEST), PRODUCE, PRODUCE], -1)
    alt_dir = jnp.where(kind == AA_TRAIN, train_dir, adj_dir)
    table = jnp.stack([x, y, gx, gy, grange, wants_path.astype(jnp.int32), alt_type, alt_dir,
                       utype, (kind == AA_TRAIN).astype(jnp.int32)], axis=-1)
    count = jnp.sum(execs).astype(jnp.int32)
    exec_order = P.argsort_valid(bs.seq, execs)  # table order of the units that execute

    def body(i, carry):
        ru, pa_pos, pa_cost, out, train_done = carry
        active = i < count
        s = exec_order[jnp.minimum(i, n - 1)]
        row = table[s]
        ux, uy, tgx, tgy, trange, tpath, ttype, tdir, tutype, is_train = (
            row[k] for k in range(table.shape[-1]))
        pathing = active & (tpath > 0)
        step_dir, _ = astar(params, blocked0 | ru, ux, uy, tgx, tgy, trange, pathing)
        moves = pathing & (step_dir >= 0)
        atype = jnp.where(active, jnp.where(moves, MOVE, ttype), -1)
        adir = jnp.where(moves, step_dir, tdir)
        act = Act(action_type=atype, direction=jnp.maximum(adir, 0),
                  produce_type=jnp.where(atype == PRODUCE, tutype, 0),
                  target_x=jnp.where(atype == ATTACK, tgx, 0),
                  target_y=jnp.where(atype == ATTACK, tgy, 0), duration=jnp.int32(0))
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
        idx = jnp.where(accept, s, n)
        pa_pos = pa_pos.at[idx].set(pos, mode="drop")
        pa_cost = pa_cost.at[player].add(jnp.where(accept, cost, 0))
        row = jnp.stack([i, act.action_type, act.direction, act.produce_type, act.target_x,
                         act.target_y]).astype(jnp.int32)
        out = out.at[idx].set(row, mode="drop")
        train_done = train_done.at[jnp.where(active & (is_train > 0), s, n)].set(
            True, mode="drop")
        return ru, pa_pos, pa_cost, out, train_done

    out0 = jnp.zeros((n, 6), jnp.int32).at[:, 0].set(-1)
    carry = (jnp.zeros((size,), bool), pend_pos, pend_cost, out0, bs.train_done)
    _, _, _, out, train_done = jax.lax.fori_loop(0, batch_max(count), body, carry)
    bs = bs.replace(train_done=train_done)
    order, a_type, a_dir, a_ptype, a_tx, a_ty = (out[:, k] for k in range(6))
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


def fill_only_actions(params: GameParams, state: GameState, player) -> ActionList:
    """`translate`'s list when the table is empty (PassiveAI's, which never gets an entry): NONE(10)
    for every free own unit in unit order. The same list without translating a table of
    nothing: no per-slot paths, and no sort (`primitives.listed_in_key_order`)."""
    n = params.num_slots
    player = jnp.asarray(player, jnp.int32)
    fill = state.alive & (state.owner.astype(jnp.int32) == player) & ~state.busy
    unit = P.listed_in_key_order(state.creation_key, fill)
    zeros = jnp.zeros((n,), jnp.int32)
    return ActionList(unit=unit, action_type=jnp.full((n,), NONE, jnp.int32), direction=zeros,
                      produce_type=zeros, target_x=zeros, target_y=zeros,
                      duration=jnp.where(unit >= 0, IDLE_DURATION, 0).astype(jnp.int32),
                      fill=True)

