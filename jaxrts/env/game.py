"""The MicroRTS game as pure functions: `init`, `step`, game over and winner, auto-reset.

`step(params, state, action_p0, action_p1)` is one gym env step: player 0's action is issued,
then player 1's (decoded on the state that already holds player 0's new assignments, which is
how self-play gives player 0 priority; a bot's list was chosen by the bot on the pre-issue state
and is issued after player 0, as in Java's bot env), then one `cycle()`. Each action is either
`AgentRows` or an `ActionList`; which one is static (part of the pytree structure).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrts.env import issue as issue_lib
from jaxrts.env.batching import batch_any
from jaxrts.env.cycle import cycle
from jaxrts.env.state import AgentRows, GameParams, GameState, StepInfo
from jaxrts.env.rules import check_action


def init(params: GameParams) -> GameState:
    """The map's initial state (Java: the map reloaded from XML, `time = 0`)."""
    n = params.num_slots
    cells = params.padded_height * params.padded_width
    x = params.init_x.astype(jnp.int32)
    y = params.init_y.astype(jnp.int32)
    cell = jnp.where(params.init_alive, y * params.padded_width + x, cells)
    occupancy = jnp.full((cells,), -1, jnp.int16).at[cell].set(
        jnp.arange(n, dtype=jnp.int16), mode="drop")
    zeros8 = jnp.zeros((n,), jnp.int8)
    zeros16 = jnp.zeros((n,), jnp.int16)
    zeros32 = jnp.zeros((n,), jnp.int32)
    return GameState(
        time=jnp.zeros((), jnp.int32),
        player_resources=params.init_player_resources.astype(jnp.int32),
        alive=params.init_alive,
        unit_type=params.init_type.astype(jnp.int8),
        owner=params.init_owner.astype(jnp.int8),
        x=params.init_x.astype(jnp.int16),
        y=params.init_y.astype(jnp.int16),
        hp=params.init_hp.astype(jnp.int16),
        resources=params.init_resources.astype(jnp.int32),
        creation_key=jnp.arange(n, dtype=jnp.int32),
        next_creation_key=jnp.asarray(n, jnp.int32),
        busy=jnp.zeros((n,), bool),
        action_type=zeros8, action_dir=zeros8, action_produce_type=zeros8,
        action_target_x=zeros16, action_target_y=zeros16,
        action_start=zeros32, action_duration=zeros32, action_seq=zeros32,
        next_seq=jnp.zeros((), jnp.int32),
        occupancy=occupancy)


def unit_counts(state: GameState):
    """Player-owned units per player (resources are never counted; buildings are)."""
    owner = state.owner.astype(jnp.int32)
    return jnp.stack([jnp.sum(state.alive & (owner == p)) for p in (0, 1)])


def game_over_and_winner(state: GameState):
    """Java `gameover()` / `winner()`: over unless both players still own units; the winner is
    the only player with units, -1 for a draw (mutual wipe-out) or a game still running."""
    counts = unit_counts(state)
    over = ~((counts[0] > 0) & (counts[1] > 0))
    winner = jnp.where((counts[0] > 0) & (counts[1] == 0), 0,
                       jnp.where((counts[1] > 0) & (counts[0] == 0), 1, -1))
    return over, winner.astype(jnp.int8)


def _finish(params: GameParams, state: GameState, trace: issue_lib.IssueTrace):
    """One `cycle()` after both players were issued, then game over and the `StepInfo`."""
    state, overflow = cycle(params, state)
    over, winner = game_over_and_winner(state)
    info = StepInfo(
        issued_type=trace.issued_type, issued_produce_type=trace.issued_produce_type,
        issued_target_x=trace.issued_target_x, issued_target_y=trace.issued_target_y,
        dropped=trace.dropped, invalid=trace.invalid, cancelled=trace.cancelled,
        game_over=over, winner=winner, terminated=over,
        truncated=~over & (state.time >= params.max_cycles), slot_overflow=overflow)
    return state, info


def step(params: GameParams, state: GameState, action_p0, action_p1):
    """One env step: issue player 0, issue player 1, one cycle. Returns `(state, StepInfo)`.

    `terminated` is the game being over after the cycle; `truncated` is the per-map cycle limit
    (`params.max_cycles`, Java's `max_steps`) reached without it.
    """
    check_action(params, action_p0, "action_p0")
    check_action(params, action_p1, "action_p1")
    trace = issue_lib.IssueTrace.empty(params.num_slots)
    if isinstance(action_p0, AgentRows) and isinstance(action_p1, AgentRows):
        # Self-play: both players' rows in one decode loop, player 1 after player 0.
        state, trace = issue_lib.issue_agent_players(
            params, state, ((0, action_p0), (1, action_p1)), trace)
    else:
        state, trace = issue_lib.issue(params, state, 0, action_p0, trace)
        state, trace = issue_lib.issue(params, state, 1, action_p1, trace)
    return _finish(params, state, trace)


def step_self_play(params: GameParams, state: GameState, rows):
    """`step` with both players' GridNet rows stacked, `(2, cells, 7)` of any integer dtype
    (player 0 first): what a self-play env receives from a policy that acts for both seats. The
    decode loop reads the stack in place instead of copying out each player's rows."""
    check_action(params, AgentRows(rows), "rows", lead=(2,))
    trace = issue_lib.IssueTrace.empty(params.num_slots)
    state, trace = issue_lib.issue_agent_stacked(params, state, (0, 1), rows, trace)
    return _finish(params, state, trace)


NO_PLAYER = -2  # a player id that owns no unit: issuing rows for it does nothing


def step_seated(params: GameParams, state: GameState, learner: AgentRows, opponent,
                learner_seat):
    """`step` with the learner's rows on seat `learner_seat` (traced: 0 or 1, may differ
    between the games of a batch) and the opponent's action (rows or a bot's list) on the other.

    Player 0 is always issued first, whoever sits there: with rows on both seats this is the
    self-play order; against a bot list, the learner's rows are issued before the list on seat 0
    and after it on seat 1. Because the seat is traced, the learner's rows are issued in both
    places, once for a player id that owns no unit (`NO_PLAYER`), whose decode loop has no
    iterations, so a batch mixing seats pays only for the units that really decode.

    A Python int seat (an env whose learner keeps one side) is `step` with the two actions in
    seat order: the learner's rows are issued once, without the empty second decode (its
    pending-reservation scan and trace update cost about a tenth of a step against a bot).
    """
    check_action(params, learner, "learner")
    check_action(params, opponent, "opponent")
    if isinstance(learner_seat, int):
        if learner_seat not in (0, 1):
            raise ValueError(f"learner_seat must be 0 or 1, got {learner_seat}")
        if learner_seat == 0:
            return step(params, state, learner, opponent)
        return step(params, state, opponent, learner)
    seat = jnp.asarray(learner_seat, jnp.int32)
    if isinstance(opponent, AgentRows):
        rows = jnp.where(seat == 0, jnp.stack([learner.rows, opponent.rows]),
                         jnp.stack([opponent.rows, learner.rows]))
        return step_self_play(params, state, rows)
    trace = issue_lib.IssueTrace.empty(params.num_slots)
    state, trace = issue_lib.issue(params, state, jnp.where(seat == 0, 0, NO_PLAYER), learner,
                                   trace)
    state, trace = issue_lib.issue(params, state, 1 - seat, opponent, trace)
    state, trace = issue_lib.issue(params, state, jnp.where(seat == 1, 1, NO_PLAYER), learner,
                                   trace)
    return _finish(params, state, trace)


def reset_where(params: GameParams, state: GameState, done) -> GameState:
    """The map's initial state where `done`, else `state` (game-level reset for batched play).
    Under `vmap_games` the select over the whole state is skipped on the (many) steps where no
    game of the batch ends."""

    def reset(state):
        return jax.tree.map(lambda a, b: jnp.where(done, a, b), init(params), state)

    return jax.lax.cond(batch_any(done), reset, lambda state: state, state)


def step_and_reset(params: GameParams, state: GameState, action_p0, action_p1):
    """`step`, then reset the game to its map's initial state if it terminated or was truncated.
    The returned `StepInfo` is the finished step's; the state is the new game's first state."""
    state, info = step(params, state, action_p0, action_p1)
    return reset_where(params, state, info.terminated | info.truncated), info
