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

import functools

import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.env import rules
from jaxrts.env.batching import batch_max
from jaxrts.env.rules import Act
from jaxrts.env.state import (ATTACK, NONE, PRODUCE, ActionList, AgentRows, GameParams,
                              GameState)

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
    (Java merges `resourceUsage` over `gs.getUnitActions()`): each slot's reserved position (-1
    for none) and the reserved produce cost per player."""
    act = stored_act(state)
    pos = rules.reserved_position(params, state.x.astype(jnp.int32), state.y.astype(jnp.int32),
                                  act)
    cost = jnp.where(state.busy, rules.reserved_cost(params, act), 0)
    owner = state.owner.astype(jnp.int32)
    per_player = jnp.stack([jnp.sum(jnp.where(owner == p, cost, 0)) for p in (0, 1)])
    return jnp.where(state.busy, pos, -1), per_player


def reservation_bitmap_size(params: GameParams) -> int:
    """A static bound on `rules.reserved_position` values (`[0, W*H + 2W)` with W <= Wp and
    H <= Hp)."""
    return (params.padded_height + 2) * params.padded_width


def _word_has(words, pos):
    """Whether position `pos` (>= 0) is set in a bitmap of positions held as uint32 words (bit
    `p % 32` of word `p // 32`): the decoder's record of the rows accepted so far, tested and
    extended with a few elementwise ops on a handful of words instead of a scatter into a
    boolean map (XLA:CPU runs every scatter as its own serial loop)."""
    word = jnp.sum(jnp.where(jnp.arange(words.shape[-1]) == pos >> 5, words, 0), dtype=jnp.uint32)
    return ((word >> (pos & 31).astype(jnp.uint32)) & 1) == 1


def _word_add(words, pos, do):
    """`_word_has`' bitmap with position `pos` set where `do`."""
    bit = jnp.uint32(1) << (pos & 31).astype(jnp.uint32)
    return words | jnp.where(do & (jnp.arange(words.shape[-1]) == pos >> 5), bit, jnp.uint32(0))


def _target_code(target, unit_coord):
    """A stored target coordinate (its int16) in 3 bits: its offset from the unit plus 3, or 7
    for 0. `decode_row` puts a target within 3 cells of its unit or at -2**20, whose int16 is 0,
    and a NONE's target is 0."""
    offset = target.astype(jnp.int16).astype(jnp.int32) - unit_coord
    return jnp.where((offset >= -3) & (offset <= 3), offset + 3, 7)


def _pack_act(act: Act, ux, uy):
    """A validated `Act` of a unit at (ux, uy), less its duration, in one int32 for the decoder's
    stores: the type (0-5) in 3 bits, the direction (0-3: only a legal MOVE, HARVEST, RETURN or
    PRODUCE has one, every other act has 0) in 2, the produced type's low 8 bits (the stored
    int8) and the two targets' `_target_code`s."""
    return (act.action_type | (act.direction << 3) | ((act.produce_type & 255) << 5)
            | (_target_code(act.target_x, ux) << 13) | (_target_code(act.target_y, uy) << 16))


def _unpack_act(word, ux, uy) -> Act:
    """`_pack_act`'s act, its fields the values the state stores (int8/int16 once cast)."""
    def target(code, coord):
        return jnp.where(code == 7, 0, coord + code - 3)

    return Act(action_type=word & 7, direction=(word >> 3) & 3, produce_type=(word >> 5) & 255,
               target_x=target((word >> 13) & 7, ux), target_y=target((word >> 16) & 7, uy),
               duration=jnp.zeros_like(word))


def _put_where(stored, arr, value):
    """`arr` with `value` (cast to its dtype) at the slots where `stored`: the stores of a whole
    issue written at once, one select per field."""
    return jnp.where(stored, jnp.asarray(value).astype(arr.dtype), arr)


def _assign_where(state: GameState, stored, act: Act, seq) -> GameState:
    """`state` with `act` (its duration the ETA) stored as the assignment issued now, sequence
    number `seq`, at the slots where `stored`: a whole issue's stores written after its loop."""
    put = functools.partial(_put_where, stored)
    return state.replace(
        busy=state.busy | stored, action_type=put(state.action_type, act.action_type),
        action_dir=put(state.action_dir, act.direction),
        action_produce_type=put(state.action_produce_type, act.produce_type),
        action_target_x=put(state.action_target_x, act.target_x),
        action_target_y=put(state.action_target_y, act.target_y),
        action_start=put(state.action_start, state.time),
        action_duration=put(state.action_duration, act.duration),
        action_seq=put(state.action_seq, seq))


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


def _store(params: GameParams, state: GameState, slot, act: Act, seq, do,
           dur=None) -> GameState:
    """Insert `act` as `slot`'s assignment issued now, where `do` (scatters dropped elsewhere).
    `dur` is its ETA when the caller already has it."""
    n = params.num_slots
    idx = jnp.where(do, slot, n)
    if dur is None:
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


def _record(trace: IssueTrace, slot, act: Act, n, do) -> IssueTrace:
    idx = jnp.where(do, slot, n)
    return trace.replace(
        issued_type=trace.issued_type.at[idx].set(act.action_type.astype(jnp.int8), mode="drop"),
        issued_produce_type=trace.issued_produce_type.at[idx].set(
            jnp.where(act.action_type == PRODUCE, act.produce_type, -1).astype(jnp.int8), mode="drop"),
        issued_target_x=trace.issued_target_x.at[idx].set(
            jnp.where(act.action_type == ATTACK, act.target_x, -1).astype(jnp.int16), mode="drop"),
        issued_target_y=trace.issued_target_y.at[idx].set(
            jnp.where(act.action_type == ATTACK, act.target_y, -1).astype(jnp.int16), mode="drop"))


def issue_agent_rows(params: GameParams, state: GameState, player, action: AgentRows,
                     trace: IssueTrace):
    """Java `JNIAI.getAction` + `issueSafe` for one player's GridNet rows; see
    `issue_agent_players`."""
    return issue_agent_players(params, state, ((player, action),), trace)


def issue_agent_players(params: GameParams, state: GameState, players, trace: IssueTrace):
    """Java `JNIAI.getAction` + `issueSafe` for GridNet rows (spec §5.1–5.5), for one player or
    for both in issue order (`players`: `((player, AgentRows), ...)`, static). See
    `_decode_and_store`."""
    rows = [r.rows for _, r in players]

    def row_at(phase, c):
        # One gather per player's rows rather than a stacked copy of every player's rows.
        row = rows[0][c]
        for i, r in enumerate(rows[1:], start=1):
            row = jnp.where(phase == i, r[c], row)
        return row

    return _decode_and_store(params, state, tuple(p for p, _ in players), row_at, trace)


def issue_agent_stacked(params: GameParams, state: GameState, player_ids, rows,
                        trace: IssueTrace):
    """`issue_agent_players` with the players' rows stacked, `(len(player_ids), cells, 7)` of
    any integer dtype: the decode loop reads them in place (one gather per unit), where
    slicing the stack into per-player arrays would copy every row first."""
    player_ids = tuple(player_ids)
    if rows.shape[0] != len(player_ids):
        raise ValueError(f"rows must have a leading axis of {len(player_ids)} (one per player), "
                         f"got shape {tuple(rows.shape)}")
    return _decode_and_store(params, state, player_ids, lambda phase, c: rows[phase, c], trace)


def _decode_and_store(params: GameParams, state: GameState, player_ids, row_at,
                      trace: IssueTrace):
    """The decoder and store of `issue_agent_players` (`row_at(phase, cell)`: the row of the
    `phase`-th player at `cell`).

    The decoder walks a player's idle units in cell order (`y*Wp + x` orders cells as Java's
    `y*W + x` does); each row is decoded, and its reservation (valid or not: phantom
    reservations, C8) is tested against the accumulator of all pending reservations plus the
    rows accepted so far, with Java's asymmetric cost test (C9). An accepted row becomes its
    validated action (NONE(ETA) if illegal on the pre-issue board), to be stored with the
    sequence number of its place in the decode order. Storing changes no unit, so every row is
    judged on the pre-issue board: the loop keeps what it stores in a packed per-slot record and
    the state's assignment fields are written once after it. A rejected row leaves its unit idle
    (NONE(1), not stored).

    With two players the second is decoded on the state holding the first one's assignments
    (self-play, C11): its accumulator starts from the pending reservations plus the first
    player's *stored* actions, without the first player's phantoms. Both run in one loop, the
    second player's units ordered after the first's, so a step pays one loop, not two.

    All per-unit work happens in that loop, whose trip count is the number of idle units: a
    step usually has a handful, while the slot table holds every cell of the map.

    `issue`'s conflict rule never fires for decoded rows: an accepted position is in no pending
    reservation, and an accepted cost passed `cost + acc <= R` against an accumulator that already
    holds every pending cost of that player (or there was none), so no pairwise test can fail.
    """
    n = params.num_slots
    cells = state.occupancy.shape[0]
    cell = state.y.astype(jnp.int32) * params.padded_width + state.x.astype(jnp.int32)
    owner = state.owner.astype(jnp.int32)
    free = state.alive & ~state.busy
    idle = [free & (owner == p) for p in player_ids]
    # One key orders every unit to decode: the i-th player's units come after the earlier ones'.
    # The loop finds the next unit with one plain `min` over `key << slot_bits | slot` (the
    # key and its slot in one int32; a variadic argmin reduce costs about twice as much on
    # XLA:CPU); `done` (past every key) marks the slots with nothing to decode.
    slot_bits = max(1, (n - 1).bit_length())
    done = ((len(player_ids) * cells) << slot_bits) | ((1 << slot_bits) - 1)
    if done >= _BIG:
        raise ValueError(f"map too large for the decode order: {len(player_ids)} x {cells} "
                         f"cells x {n} slots does not fit an int32; load the map with fewer "
                         f"slots (load_map(..., max_units='economic' or a number))")
    order = jnp.full((n,), done, jnp.int32)
    slot_ids = jnp.arange(n, dtype=jnp.int32)
    for i, mask in enumerate(idle):
        order = jnp.where(mask, ((cell + i * cells) << slot_bits) | slot_ids, order)
    first = player_ids[0]
    pending, pending_cost = pending_reservations(params, state)
    resources = state.player_resources

    # The reservations seen by each phase: the pending ones (compared against every slot's, one
    # fused reduction per row), plus a bitmap of rows accepted in this step: the first player's
    # own accepted rows, phantoms included; for a later player the earlier player's *stored*
    # (legal) rows and its own accepted rows (Java: one accumulator per player's decode,
    # C8/C11).
    words = jnp.zeros((-(-reservation_bitmap_size(params) // 32),), jnp.uint32)

    # What the loop stores, packed so an accepted row costs three scatters instead of one per
    # field (XLA:CPU runs every scatter as its own serial loop): the validated action in one
    # word (`_pack_act`), `k + 1` (0: nothing stored; the sequence number is `next_seq + k`)
    # and the ETA.
    def body(carry):
        packed, keys, durations, seen_first, seen_later, acc_first, acc_later, last = carry
        nxt = jnp.min(jnp.where(order > last, order, done))
        s = nxt & ((1 << slot_bits) - 1)
        k = nxt >> slot_bits
        active = nxt < done  # False once this game has no idle unit left (batched loops)
        phase = k // cells  # index into `player_ids`
        c = k % cells  # the unit's cell
        player = jnp.where(phase == 0, first, player_ids[-1])
        units = rules.Units(unit_type=state.unit_type[s].astype(jnp.int32), owner=player,
                            x=c % params.padded_width, y=c // params.padded_width,
                            resources=state.resources[s])
        row = row_at(phase, c)
        act = rules.decode_row(row, units.x, units.y)
        pos = rules.reserved_position(params, units.x, units.y, act)
        cost = jnp.where(jnp.arange(2) == player, rules.reserved_cost(params, act), 0)
        taken = (pos >= 0) & (jnp.any(pending == pos)
                              | _word_has(jnp.where(phase == 0, seen_first, seen_later), pos))
        acc = jnp.where(phase == 0, acc_first, acc_later)
        ok = ~taken & cost_consistent(cost, acc, resources) & active
        legal = rules.is_legal_units(params, state, units, act)
        duration = rules.eta(params, units.unit_type, act)
        final = rules.select_act(legal, act, rules.none_act(duration, act))
        idx = jnp.where(ok, s, n)
        packed = packed.at[idx].set(_pack_act(final, units.x, units.y), mode="drop")
        keys = keys.at[idx].set(k + 1, mode="drop")
        durations = durations.at[idx].set(duration, mode="drop")
        reserve = ok & (pos >= 0)
        seen_first = _word_add(seen_first, pos, reserve & (phase == 0))
        seen_later = _word_add(seen_later, pos, reserve & ((phase > 0) | legal))
        added = jnp.where(ok, cost, 0)
        acc_first = acc_first + jnp.where(phase == 0, added, 0)
        acc_later = acc_later + jnp.where(phase == 0, jnp.where(legal, added, 0), added)
        return (packed, keys, durations, seen_first, seen_later, acc_first, acc_later, nxt)

    count = batch_max(sum(jnp.sum(mask) for mask in idle))
    zeros = jnp.zeros((n,), jnp.int32)
    packed, keys, durations = jax.lax.fori_loop(
        0, count, lambda i, c: body(c),
        (zeros, zeros, state.action_duration, words, words, pending_cost, pending_cost,
         jnp.int32(-1)))[:3]
    stored = keys > 0
    final = _unpack_act(packed, state.x.astype(jnp.int32), state.y.astype(jnp.int32))
    state = _assign_where(state, stored, final.replace(duration=durations),
                          state.next_seq + keys - 1)
    # The reward trace, read off the stored assignments rather than written in the loop (fewer
    # scatters per unit): an idle unit either got its validated row stored now, or was dropped
    # (NONE(1), not stored). Only validity makes a stored NONE last longer than the agent's
    # explicit NONE(-1).
    idle = functools.reduce(jnp.logical_or, idle)
    stored = idle & state.busy
    issued = stored_act(state)
    issued_type = jnp.where(stored, issued.action_type, NONE)
    trace = trace.replace(
        issued_type=jnp.where(idle, issued_type.astype(jnp.int8), trace.issued_type),
        issued_produce_type=jnp.where(
            idle, jnp.where(issued_type == PRODUCE, issued.produce_type, -1).astype(jnp.int8),
            trace.issued_produce_type),
        issued_target_x=jnp.where(
            idle, jnp.where(issued_type == ATTACK, issued.target_x, -1).astype(jnp.int16),
            trace.issued_target_x),
        issued_target_y=jnp.where(
            idle, jnp.where(issued_type == ATTACK, issued.target_y, -1).astype(jnp.int16),
            trace.issued_target_y),
        dropped=trace.dropped | (idle & ~stored),
        invalid=trace.invalid | (stored & (issued.action_type == NONE)
                                 & (issued.duration != -1)))
    # Sequence numbers were next_seq + key; jump past every key for later issues.
    return state.replace(next_seq=state.next_seq + len(player_ids) * cells), trace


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
    if action.fill:
        return _issue_fill(params, state, player, action, trace)
    n = params.num_slots
    unit = action.unit.astype(jnp.int32)
    safe_unit = jnp.clip(unit, 0, n - 1)
    act = Act(action_type=action.action_type.astype(jnp.int32),
              direction=action.direction.astype(jnp.int32),
              produce_type=action.produce_type.astype(jnp.int32),
              target_x=action.target_x.astype(jnp.int32),
              target_y=action.target_y.astype(jnp.int32),
              duration=action.duration.astype(jnp.int32))
    pre_issue = state
    p = jnp.clip(player, 0, 1)
    budget = state.player_resources[p]
    time = state.time
    # Every stored assignment's usage, kept up to date through the loop (only a store and a
    # CANCEL_BOTH change one) instead of recomputed for all slots per entry: its position, and
    # its cost for `player`, the only player whose cost a bot entry has (the cost test skips a
    # player the new usage costs nothing).
    stored = stored_act(state)
    owner = state.owner.astype(jnp.int32)
    e_pos0 = rules.reserved_position(params, state.x.astype(jnp.int32), state.y.astype(jnp.int32),
                                     stored)
    e_cost0 = jnp.where(owner == player, rules.reserved_cost(params, stored), 0)

    def issue_one(i, carry):
        state, trace, e_pos, e_cost = carry
        s = safe_unit[i]
        present = ((unit[i] >= 0) & state.alive[s] & (state.owner[s] == player)
                   & ~state.busy[s])
        # Validated here, one entry per iteration, rather than the whole list up front: a bot's
        # list is mostly unused capacity, and the loop only runs to its last used entry.
        asked = jax.tree.map(lambda a: a[i], act)
        legal = rules.is_legal(params, pre_issue, s, asked)
        ut = pre_issue.unit_type[s].astype(jnp.int32)
        ua = rules.select_act(legal, asked, rules.none_act(rules.eta(params, ut, asked), asked))
        ux = state.x[s].astype(jnp.int32)
        uy = state.y[s].astype(jnp.int32)
        ru_pos = rules.reserved_position(params, ux, uy, ua)
        ru_cost = rules.reserved_cost(params, ua)
        pos_clash = (ru_pos >= 0) & (e_pos == ru_pos)
        # The cost test with the new usage's cost at `player` only (one player column).
        cost_clash = ~cost_consistent(e_cost[:, None], ru_cost[None], budget)
        conflict = present & state.busy & (pos_clash | cost_clash)
        cur = rules.eta(params, ut, ua)

        # Walk the conflicting assignments in insertion order (usually none).
        def walk(c):
            remaining, cur, state, replaced_new, older_first, cancelled, e_pos, e_cost = c
            e = jnp.argmin(jnp.where(remaining, state.action_seq, _BIG))
            has = remaining[e]  # False once this game has no conflict left (batched loops)
            same_cycle = state.action_start[e] == time
            d = jnp.minimum(state.action_duration[e].astype(jnp.int32), cur)
            e_idx = jnp.where(same_cycle & has, e, n)
            state = state.replace(
                action_type=state.action_type.at[e_idx].set(NONE, mode="drop"),
                action_duration=state.action_duration.at[e_idx].set(d, mode="drop"))
            older_first = older_first | (has & ~same_cycle & ~replaced_new)
            cancelled = cancelled.at[e_idx].set(True, mode="drop")
            cur = jnp.where(has, jnp.where(same_cycle, d, -1), cur)
            # The cancelled assignment is a NONE now: it reserves nothing.
            return (remaining.at[e].set(False), cur, state, replaced_new | has, older_first,
                    cancelled, e_pos.at[e_idx].set(-1, mode="drop"),
                    e_cost.at[e_idx].set(0, mode="drop"))

        remaining, cur, state, replaced, older_first, cancelled, e_pos, e_cost = jax.lax.fori_loop(
            0, batch_max(jnp.sum(conflict)), lambda j, c: walk(c),
            (conflict, cur, state, jnp.zeros((), bool), jnp.zeros((), bool), trace.cancelled,
             e_pos, e_cost))
        final = rules.select_act(replaced, rules.none_act(cur, ua), ua)
        state = _store(params, state, s, final, state.next_seq, present)
        at_s = jnp.where(present, s, n)
        e_pos = e_pos.at[at_s].set(jnp.where(replaced, -1, ru_pos), mode="drop")
        e_cost = e_cost.at[at_s].set(jnp.where(replaced, 0, ru_cost), mode="drop")
        # An older-assignment conflict hit before any CANCEL_BOTH rewrites Java's pair in place,
        # so the reward trace sees NONE; a CANCEL_BOTH victim keeps its original action (§5.6).
        traced = rules.select_act(older_first, rules.none_act(-1, ua), ua)
        trace = _record(trace, s, traced, n, present)
        trace = trace.replace(
            cancelled=cancelled.at[jnp.where(present & replaced, s, n)].set(True, mode="drop"),
            invalid=trace.invalid.at[jnp.where(present & ~legal, s, n)].set(True, mode="drop"))
        state = state.replace(next_seq=state.next_seq + present.astype(jnp.int32))
        return state, trace, e_pos, e_cost

    # Trip count: up to the last used entry of the list.
    used = _entries_to_visit(unit)
    state, trace, _, _ = jax.lax.fori_loop(0, used, issue_one, (state, trace, e_pos0, e_cost0))
    return state, trace


def _entries_to_visit(unit):
    """A bot list's loop trip count: up to its last used entry, the batch's largest."""
    return batch_max(jnp.where(unit >= 0, jnp.arange(unit.shape[0]) + 1, 0).max())


def _issue_fill(params: GameParams, state: GameState, player, action: ActionList,
                trace: IssueTrace):
    """`issue_action_list` for a fill list (`ActionList.fill`: every entry NONE with zero
    parameters, each naming a different slot), without the per-entry loop's work.

    A NONE is legal for any unit, reserves no cell and costs nothing, so in the loop no entry
    conflicts with a stored assignment (its usage test cannot fail) and none makes a later entry
    conflict: each entry naming an idle unit of `player` is stored as it is, the next sequence
    number in list order, and traced as a NONE. The loop here only finds each entry's slot and
    sequence number (one select per entry); the assignments and the trace are then written with
    one select per field instead of a dozen scatters per entry."""
    n = params.num_slots
    slot_ids = jnp.arange(n, dtype=jnp.int32)
    unit = action.unit.astype(jnp.int32)
    idle = state.alive & (state.owner.astype(jnp.int32) == player) & ~state.busy

    def body(i, carry):
        stored, seq, duration, count = carry
        here = (slot_ids == unit[i]) & idle & ~stored
        return (stored | here, jnp.where(here, state.next_seq + count, seq),
                jnp.where(here, action.duration[i], duration),
                count + jnp.any(here).astype(jnp.int32))

    used = _entries_to_visit(unit)
    stored, seq, duration, count = jax.lax.fori_loop(
        0, used, body, (jnp.zeros((n,), bool), state.action_seq,
                        state.action_duration.astype(jnp.int32), jnp.int32(0)))

    put = functools.partial(_put_where, stored)
    state = _assign_where(state, stored, Act(action_type=NONE, direction=0, produce_type=0,
                                             target_x=0, target_y=0, duration=duration), seq)
    state = state.replace(next_seq=state.next_seq + count)
    trace = trace.replace(
        issued_type=put(trace.issued_type, NONE),
        issued_produce_type=put(trace.issued_produce_type, -1),
        issued_target_x=put(trace.issued_target_x, -1),
        issued_target_y=put(trace.issued_target_y, -1))
    return state, trace


def issue(params: GameParams, state: GameState, player, action, trace: IssueTrace):
    """Issue one player's action, dispatching on its (static) kind."""
    if isinstance(action, AgentRows):
        return issue_agent_rows(params, state, player, action, trace)
    if isinstance(action, ActionList):
        return issue_action_list(params, state, player, action, trace)
    raise TypeError(f"a player's action must be AgentRows or ActionList, got {type(action)!r}")
