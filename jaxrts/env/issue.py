"""Assigning a player's actions: Java's decode → fillWithNones → issueSafe → issue (spec §5).

Agent rows go through the decoder (`PlayerAction.fromActionArrays`) with its reservation and cost
accumulator, phantom reservations (C8) and cost poisoning (C9) included; a bot's `ActionList`
skips it. Both then meet `issueSafe`'s validity test (an illegal action becomes NONE of its own
ETA, C3) and `issue`'s conflict rule against the assignments already stored (CANCEL_BOTH for
same-cycle conflicts, NONE(-1) against older ones, C10).

The sequential parts loop only over what is present: the idle units of the player (decoder) and
the entries of a bot list (conflicts), each with a `while_loop` whose trip count is the number of
such units, never the number of slots.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.env import rules
from jaxrts.env.rules import Act
from jaxrts.env.state import NONE, ActionList, AgentRows, GameParams, GameState

_BIG = jnp.iinfo(jnp.int32).max


@struct.dataclass
class IssueTrace:
    """Per-slot record of what happened to the actions of this step (see `StepInfo`)."""

    issued_type: jnp.ndarray
    issued_produce_type: jnp.ndarray
    issued_target_x: jnp.ndarray
    issued_target_y: jnp.ndarray
    dropped: jnp.ndarray
    invalid: jnp.ndarray
    cancelled: jnp.ndarray

    @staticmethod
    def empty(n: int) -> "IssueTrace":
        return IssueTrace(issued_type=jnp.full((n,), -1, jnp.int8),
                          issued_produce_type=jnp.full((n,), -1, jnp.int8),
                          issued_target_x=jnp.full((n,), -1, jnp.int16),
                          issued_target_y=jnp.full((n,), -1, jnp.int16),
                          dropped=jnp.zeros((n,), bool), invalid=jnp.zeros((n,), bool),
                          cancelled=jnp.zeros((n,), bool))


def pending_reservations(params: GameParams, state: GameState):
    """The decoder's starting accumulator: the usage of every pending assignment of both players
    (Java merges `resourceUsage` over `gs.getUnitActions()`): a bitmap of reserved positions and
    the reserved produce cost per player."""
    act = stored_act(state)
    pos = rules.reserved_position(params, state.x.astype(jnp.int32), state.y.astype(jnp.int32),
                                  act)
    size = rules.reservation_bitmap_size(params)
    bitmap = jnp.zeros((size,), bool).at[jnp.where(state.busy & (pos >= 0), pos, size)].set(
        True, mode="drop")
    cost = jnp.where(state.busy, rules.reserved_cost(params, act), 0)
    owner = jnp.clip(state.owner.astype(jnp.int32), 0, 1)
    per_player = jnp.zeros((2,), jnp.int32).at[owner].add(cost)
    return bitmap, per_player


def stored_act(state: GameState) -> Act:
    """The pending assignment of every slot as an `Act`."""
    return Act(action_type=state.action_type.astype(jnp.int32),
               direction=state.action_dir.astype(jnp.int32),
               produce_type=state.action_produce_type.astype(jnp.int32),
               target_x=state.action_target_x.astype(jnp.int32),
               target_y=state.action_target_y.astype(jnp.int32),
               duration=state.action_duration.astype(jnp.int32))


def cost_consistent(this_cost, other_cost, resources):
    """The cost half of Java `ResourceUsage.consistentWith(other)` (spec §4.3): a player whose cost
    in `other` is 0 is skipped, otherwise the sum must not exceed the player's resources."""
    s = this_cost + other_cost
    bad = (other_cost != 0) & (s > 0) & (s > resources)
    return ~jnp.any(bad, axis=-1)


def _store(params: GameParams, state: GameState, slot, act: Act, seq, do) -> GameState:
    """Insert `act` as `slot`'s assignment issued now, where `do` (scatters dropped elsewhere)."""
    n = params.num_slots
    idx = jnp.where(do, slot, n)
    ut = state.unit_type[jnp.clip(slot, 0, n - 1)].astype(jnp.int32)
    dur = rules.eta(params, ut, act)

    def put(arr, value):
        return arr.at[idx].set(jnp.asarray(value).astype(arr.dtype), mode="drop")

    return state.replace(
        busy=put(state.busy, True),
        action_type=put(state.action_type, act.action_type),
        action_dir=put(state.action_dir, act.direction),
        action_produce_type=put(state.action_produce_type, act.produce_type),
        action_target_x=put(state.action_target_x, act.target_x),
        action_target_y=put(state.action_target_y, act.target_y),
        action_start=put(state.action_start, state.time),
        action_duration=put(state.action_duration, dur),
        action_seq=put(state.action_seq, seq))


def _store_all(params: GameParams, state: GameState, act: Act, seq, do) -> GameState:
    """`_store` for every slot at once (`act`, `seq`, `do` of shape (N,)): dense selects, no
    scatter, because the index set is all slots."""
    dur = rules.eta(params, state.unit_type.astype(jnp.int32), act)

    def put(arr, value):
        return jnp.where(do, jnp.asarray(value).astype(arr.dtype), arr)

    return state.replace(
        busy=state.busy | do,
        action_type=put(state.action_type, act.action_type),
        action_dir=put(state.action_dir, act.direction),
        action_produce_type=put(state.action_produce_type, act.produce_type),
        action_target_x=put(state.action_target_x, act.target_x),
        action_target_y=put(state.action_target_y, act.target_y),
        action_start=put(state.action_start, state.time),
        action_duration=put(state.action_duration, dur),
        action_seq=put(state.action_seq, seq))


def _record_all(trace: IssueTrace, act: Act, do) -> IssueTrace:
    """`_record` for every slot at once (dense selects)."""
    return trace.replace(
        issued_type=jnp.where(do, act.action_type.astype(jnp.int8), trace.issued_type),
        issued_produce_type=jnp.where(
            do, jnp.where(act.action_type == 4, act.produce_type, -1).astype(jnp.int8),
            trace.issued_produce_type),
        issued_target_x=jnp.where(
            do, jnp.where(act.action_type == 5, act.target_x, -1).astype(jnp.int16),
            trace.issued_target_x),
        issued_target_y=jnp.where(
            do, jnp.where(act.action_type == 5, act.target_y, -1).astype(jnp.int16),
            trace.issued_target_y))


def _record(trace: IssueTrace, slot, act: Act, n, do) -> IssueTrace:
    idx = jnp.where(do, slot, n)
    return trace.replace(
        issued_type=trace.issued_type.at[idx].set(act.action_type.astype(jnp.int8), mode="drop"),
        issued_produce_type=trace.issued_produce_type.at[idx].set(
            jnp.where(act.action_type == 4, act.produce_type, -1).astype(jnp.int8), mode="drop"),
        issued_target_x=trace.issued_target_x.at[idx].set(
            jnp.where(act.action_type == 5, act.target_x, -1).astype(jnp.int16), mode="drop"),
        issued_target_y=trace.issued_target_y.at[idx].set(
            jnp.where(act.action_type == 5, act.target_y, -1).astype(jnp.int16), mode="drop"))


def idle_units_in_cell_order(params: GameParams, state: GameState, player):
    """Slots of `player`'s idle units sorted by cell index, and their count. Padded cell order
    `y*Wp + x` is the same order as Java's `y*W + x` on the true board."""
    occ = state.occupancy.astype(jnp.int32)
    n = params.num_slots
    safe = jnp.maximum(occ, 0)
    mine = (occ >= 0) & (state.owner[safe] == player) & ~state.busy[safe]
    cells = jnp.nonzero(mine, size=occ.shape[0], fill_value=0)[0]
    return jnp.where(jnp.arange(occ.shape[0]) < mine.sum(), occ[cells], n), mine.sum()


@struct.dataclass
class DecodedRows:
    """Every slot's GridNet row decoded and judged once per step (both players at once): the
    decoded action, its legality on the pre-issue board, the action it becomes after
    `issueSafe`'s validity test, and its reservation. Legality depends only on the board, which
    issuing does not change, so player 1's rows can be judged before player 0 is issued."""

    act: Act
    legal: jnp.ndarray
    final: Act
    position: jnp.ndarray
    cost: jnp.ndarray


def decode_agent_rows(params: GameParams, state: GameState, rows_p0, rows_p1) -> DecodedRows:
    """Decode each slot's row from its owner's `(Hp*Wp, 7)` row array (spec §4.6) and test it."""
    units = rules.Units.all_slots(state)
    cell = jnp.clip(units.y * params.padded_width + units.x, 0, rows_p0.shape[0] - 1)
    both = jnp.stack([rows_p0, rows_p1])
    row = both[jnp.clip(units.owner, 0, 1), cell]
    # The barriers materialise each stage once; without them XLA re-computes the decoded rows
    # inside every consumer fusion, which made the decode several times slower on CPU.
    act = jax.lax.optimization_barrier(rules.decode_row(row, units.x, units.y))
    legal = jax.lax.optimization_barrier(rules.is_legal_units(
        params, rules.board_codes(params, state), state.player_resources, units, act))
    final = rules.select_act(legal, act, rules.none_act(rules.eta(params, units.unit_type, act),
                                                         act))
    position = rules.reserved_position(params, units.x, units.y, act)
    return jax.lax.optimization_barrier(DecodedRows(
        act=act, legal=legal, final=final, position=position,
        cost=rules.reserved_cost(params, act)))


def issue_decoded_rows(params: GameParams, state: GameState, player, decoded: DecodedRows,
                       trace: IssueTrace):
    """Java `JNIAI.getAction` + `issueSafe` for GridNet rows (spec §5.1–5.5).

    The decoder walks the player's idle units in cell order; each row's reservation (valid or
    not: phantom reservations, C8) is tested against the accumulator of all pending reservations
    plus the rows accepted so far, with Java's asymmetric cost test (C9). Accepted rows become
    their validated action (NONE(ETA) if illegal) and are stored in cell order.

    `issue`'s conflict rule never fires for decoded rows: an accepted position is in no pending
    reservation, and an accepted cost passed `cost + acc <= R` against an accumulator that already
    holds every pending cost of that player (or there was none), so no pairwise test can fail.
    """
    n = params.num_slots
    order, count = idle_units_in_cell_order(params, state, player)
    pos = decoded.position
    cost2 = jnp.where(jnp.arange(2) == player, decoded.cost[:, None], 0)
    bitmap, acc_cost = pending_reservations(params, state)
    size = bitmap.shape[0]

    def body(carry):
        i, bitmap, acc_cost, accepted = carry
        s = order[i]
        p = jnp.where(pos[s] >= 0, pos[s], size)
        pos_ok = ~bitmap.at[p].get(mode="fill", fill_value=False)
        ok = pos_ok & cost_consistent(cost2[s], acc_cost, state.player_resources)
        bitmap = bitmap.at[jnp.where(ok, p, size)].set(True, mode="drop")
        acc_cost = acc_cost + jnp.where(ok, cost2[s], 0)
        accepted = accepted.at[s].set(ok)
        return i + 1, bitmap, acc_cost, accepted

    _, _, _, accepted = jax.lax.while_loop(
        lambda c: c[0] < count, body, (0, bitmap, acc_cost, jnp.zeros((n,), bool)))

    # Insertion order is the cell order: the cell index itself orders this issue's assignments,
    # and `next_seq` then jumps past every cell so later issues come after them.
    cell = state.y.astype(jnp.int32) * params.padded_width + state.x.astype(jnp.int32)
    idle = state.alive & (state.owner == player) & ~state.busy
    dropped = idle & ~accepted
    trace = _record_all(trace, decoded.final, accepted)
    trace = _record_all(trace, rules.none_act(1, decoded.act), dropped)
    trace = trace.replace(dropped=trace.dropped | dropped,
                          invalid=trace.invalid | (accepted & ~decoded.legal))
    state = _store_all(params, state, decoded.final, state.next_seq + cell, accepted)
    state = state.replace(next_seq=state.next_seq + state.occupancy.shape[0])
    return state, trace


def issue_agent_rows(params: GameParams, state: GameState, player, action: AgentRows,
                     trace: IssueTrace):
    """`issue_decoded_rows` for one player's `AgentRows`."""
    decoded = decode_agent_rows(params, state, action.rows, action.rows)
    return issue_decoded_rows(params, state, player, decoded, trace)


def issue_action_list(params: GameParams, state: GameState, player, action: ActionList,
                      trace: IssueTrace):
    """Java `issueSafe(pa)` for a bot's ordered `PlayerAction` (spec §5.3–5.5).

    Entries are validated on the pre-issue board, then issued one by one in list order. Each new
    usage is tested against every stored assignment (Java iterates `unitActions` in insertion
    order): a conflict with one issued this cycle turns both into NONE(min of the two ETAs)
    (CANCEL_BOTH; the stored one keeps its insertion slot), a conflict with an older one turns the
    new action into NONE(-1). Entries naming a slot that is not an idle unit of `player` are
    ignored (Java bots never produce them).
    """
    n = params.num_slots
    capacity = action.unit.shape[0]
    unit = action.unit.astype(jnp.int32)
    safe_unit = jnp.clip(unit, 0, n - 1)
    act = Act(action_type=action.action_type.astype(jnp.int32),
              direction=action.direction.astype(jnp.int32),
              produce_type=action.produce_type.astype(jnp.int32),
              target_x=action.target_x.astype(jnp.int32),
              target_y=action.target_y.astype(jnp.int32),
              duration=action.duration.astype(jnp.int32))
    ut = state.unit_type[safe_unit].astype(jnp.int32)
    legal = rules.is_legal(params, state, safe_unit, act)
    validated = rules.select_act(legal, act, rules.none_act(rules.eta(params, ut, act), act))
    resources = state.player_resources
    time = state.time

    def issue_one(i, carry):
        state, trace = carry
        s = safe_unit[i]
        present = ((unit[i] >= 0) & state.alive[s] & (state.owner[s] == player)
                   & ~state.busy[s])
        ua = jax.tree.map(lambda a: a[i], validated)
        ux = state.x[s].astype(jnp.int32)
        uy = state.y[s].astype(jnp.int32)
        ru_pos = rules.reserved_position(params, ux, uy, ua)
        ru_cost = jnp.zeros((2,), jnp.int32).at[jnp.clip(player, 0, 1)].set(
            rules.reserved_cost(params, ua))
        stored = stored_act(state)
        e_pos = rules.reserved_position(params, state.x.astype(jnp.int32),
                                        state.y.astype(jnp.int32), stored)
        e_cost = jnp.zeros((n, 2), jnp.int32).at[
            jnp.arange(n), jnp.clip(state.owner, 0, 1)].set(rules.reserved_cost(params, stored))
        pos_clash = (ru_pos >= 0) & (e_pos == ru_pos)
        cost_clash = ~cost_consistent(e_cost, ru_cost[None, :], resources)
        conflict = present & state.busy & (pos_clash | cost_clash)
        cur = rules.eta(params, ut[i], ua)

        # Walk the conflicting assignments in insertion order (usually none).
        def walk(c):
            remaining, cur, state, replaced_new, older_first, cancelled = c
            e = jnp.argmin(jnp.where(remaining, state.action_seq, _BIG))
            same_cycle = state.action_start[e] == time
            d = jnp.minimum(state.action_duration[e].astype(jnp.int32), cur)
            e_idx = jnp.where(same_cycle, e, n)
            state = state.replace(
                action_type=state.action_type.at[e_idx].set(NONE, mode="drop"),
                action_duration=state.action_duration.at[e_idx].set(d, mode="drop"))
            older_first = older_first | (~same_cycle & ~replaced_new)
            cancelled = cancelled.at[e_idx].set(True, mode="drop")
            cur = jnp.where(same_cycle, d, -1)
            return (remaining.at[e].set(False), cur, state, jnp.ones((), bool), older_first,
                    cancelled)

        remaining, cur, state, replaced, older_first, cancelled = jax.lax.while_loop(
            lambda c: jnp.any(c[0]), walk,
            (conflict, cur, state, jnp.zeros((), bool), jnp.zeros((), bool), trace.cancelled))
        final = rules.select_act(replaced, rules.none_act(cur, ua), ua)
        state = _store(params, state, s, final, state.next_seq, present)
        # An older-assignment conflict hit before any CANCEL_BOTH rewrites Java's pair in place,
        # so the reward trace sees NONE; a CANCEL_BOTH victim keeps its original action (§5.6).
        traced = rules.select_act(older_first, rules.none_act(-1, ua), ua)
        trace = _record(trace, s, traced, n, present)
        trace = trace.replace(
            cancelled=cancelled.at[jnp.where(present & replaced, s, n)].set(True, mode="drop"),
            invalid=trace.invalid.at[jnp.where(present & ~legal[i], s, n)].set(True,
                                                                              mode="drop"))
        state = state.replace(next_seq=state.next_seq + present.astype(jnp.int32))
        return state, trace

    # Trip count: up to the last used entry of the list.
    used = jnp.where(unit >= 0, jnp.arange(capacity) + 1, 0).max()
    state, trace = jax.lax.fori_loop(0, used, issue_one, (state, trace))
    return state, trace


def issue(params: GameParams, state: GameState, player, action, trace: IssueTrace):
    """Issue one player's action, dispatching on its (static) kind."""
    if isinstance(action, AgentRows):
        return issue_agent_rows(params, state, player, action, trace)
    if isinstance(action, ActionList):
        return issue_action_list(params, state, player, action, trace)
    raise TypeError(f"a player's action must be AgentRows or ActionList, got {type(action)!r}")
