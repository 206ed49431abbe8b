"""Action masks of one player, a uniform valid-action sampler, and the collision-free sampler.

Layout (gym-microrts 0.6.0, `JNIGridnetClient.getMasks` without its source bit, spec §8.3): per
padded cell `y*Wp + x`, 78 bools = 6 action types | 4 move dirs | 4 harvest dirs | 4 return dirs |
4 produce dirs | 7 produce types | 49 attack offsets `(3+dy)*7 + (3+dx)`; plus the source mask (an
idle own unit stands here). Cells without an idle own unit, padding included, are all zero.

- `action_masks(..., filtered=False)` is exactly Java's `getMasks`: the union, over the unit's
  legal actions (`Unit.getUnitActions`, pending reservations ignored), of each action's type bit
  and parameter bits. It is computed for all cells at once from shifted copies of one cell-code
  grid, no per-unit loop.
- `filtered=True` (thesis §7.3, after RAISocketAI's `GameStateWrapper.getMasks`) also removes
  the move and produce destinations reserved by pending MOVE/PRODUCE assignments of either
  player, and the produce types the player cannot afford on top of its pending produce costs
  (`R >= cost + pending`). These are exactly the rows the decoder would drop against the
  pending reservations (spec §5.1), so a row sampled under a filtered mask is only ever dropped
  by a collision with another row of the same step.
- `sample_collision_free` removes those too: it samples the idle units one by one in Java's
  decode order (cell order; in self-play player 1 after player 0) and takes each accepted
  row's destination and cost into account for the units after it, so no row is dropped.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrts.env import issue as issue_lib
from jaxrts.env import rules
from jaxrts.env.batching import batch_max
from jaxrts.env.observation import reserved_cells
from jaxrts.env.state import (ATTACK_WINDOW, DIR_DX, DIR_DY, MOVE, NUM_DIRS, PRODUCE,
                              GameParams, GameState)
from jaxrts.env.units import NUM_TYPES

# Offsets of the components in the 78-entry mask.
MASK_TYPE = 0
MASK_MOVE = 6
MASK_HARVEST = 10
MASK_RETURN = 14
MASK_PRODUCE_DIR = 18
MASK_PRODUCE_TYPE = 22
MASK_ATTACK = 29
MASK_LEN = 78
# (start, stop) of each of the 7 row components in the mask.
MASK_SEGMENTS = ((0, 6), (6, 10), (10, 14), (14, 18), (18, 22), (22, 29), (29, 78))
_W = ATTACK_WINDOW
_R = ATTACK_WINDOW // 2
_OFF_DX = tuple(k % _W - _R for k in range(_W * _W))
_OFF_DY = tuple(k // _W - _R for k in range(_W * _W))
_BIG = jnp.iinfo(jnp.int32).max


def _shift(grid, dy: int, dx: int, fill):
    """`out[y, x] = grid[y+dy, x+dx]`, `fill` outside the array."""
    h, w = grid.shape
    p = _R
    padded = jnp.pad(grid, p, constant_values=fill)
    return padded[p + dy:p + dy + h, p + dx:p + dx + w]


def _components(params: GameParams, state: GameState, player):
    """The per-cell ingredients of the mask (all `(cells, k)` bool) before the type bits are
    derived: what `getUnitActions` lists for the unit on each cell, judged on the current board.
    `free`/`afford` are the produce directions/types before they are crossed."""
    hp_, wp = params.padded_height, params.padded_width
    cells = hp_ * wp
    utt = params.utt
    player = jnp.asarray(player, jnp.int32)
    slot = state.occupancy.astype(jnp.int32)
    has = slot >= 0
    s = jnp.maximum(slot, 0)
    ut = state.unit_type[s].astype(jnp.int32)
    owner = state.owner[s].astype(jnp.int32)
    carried = state.resources[s]
    source = has & (owner == player) & ~state.busy[s]

    yy, xx = jnp.divmod(jnp.arange(cells, dtype=jnp.int32), wp)
    on_board = (xx < params.width) & (yy < params.height)
    blocked = (params.terrain.reshape(-1) != 0) | ~on_board
    code = jnp.where(blocked, rules.BLOCKED,
                     jnp.where(has, 4 * ut + owner + 1, rules.EMPTY)).reshape(hp_, wp)
    nb = jnp.stack([_shift(code, DIR_DY[d], DIR_DX[d], rules.BLOCKED).reshape(-1)
                    for d in range(NUM_DIRS)], axis=-1)  # (cells, 4)
    nb_type = jnp.maximum(nb, 0) // 4
    nb_owner = jnp.maximum(nb, 0) % 4 - 1
    unit_nb = nb >= 0
    empty_nb = nb == rules.EMPTY

    can_move = rules.by_type(utt.can_move, ut)[:, None]
    can_harvest = rules.by_type(utt.can_harvest, ut)[:, None]
    move = can_move & empty_nb
    harvest = (can_harvest & (carried == 0)[:, None] & unit_nb
               & rules.by_type(utt.is_resource, nb_type))
    ret = (can_harvest & (carried > 0)[:, None] & unit_nb
           & rules.by_type(utt.is_stockpile, nb_type) & (nb_owner == player))
    resources = state.player_resources[jnp.clip(player, 0, 1)]
    produces = utt.produces[jnp.clip(ut, 0, NUM_TYPES - 1)]  # (cells, 7)
    afford = produces & (resources >= utt.cost)[None, :]

    # Attack: an enemy (owner >= 0, not the player) at an offset within the unit's range; range 1
    # lists the 4 orthogonal neighbours only, range > 1 the Euclidean disk (spec §4.4): both are
    # the disk dx^2 + dy^2 <= r^2 (the centre holds the unit itself, never an enemy).
    code_owner = jnp.maximum(code, 0) % 4 - 1
    enemy = (code >= 0) & (code_owner >= 0) & (code_owner != player)
    target = jnp.stack([_shift(enemy, dy, dx, False).reshape(-1)
                        for dx, dy in zip(_OFF_DX, _OFF_DY)], axis=-1)  # (cells, 49)
    r = rules.by_type(utt.attack_range, ut)[:, None]
    odx = jnp.abs(jnp.array(_OFF_DX, jnp.int32))[None, :]
    ody = jnp.abs(jnp.array(_OFF_DY, jnp.int32))[None, :]
    in_range = (odx <= r) & (ody <= r) & (odx * odx + ody * ody <= r * r)
    attack = rules.by_type(utt.can_attack, ut)[:, None] & target & in_range

    nb_cell = jnp.stack([jnp.where(_shift(on_board.reshape(hp_, wp), DIR_DY[d], DIR_DX[d],
                                          False).reshape(-1),
                                   (yy + DIR_DY[d]) * wp + xx + DIR_DX[d], cells)
                         for d in range(NUM_DIRS)], axis=-1)  # (cells, 4), `cells` off board
    return dict(source=source, move=move, harvest=harvest, ret=ret, free=empty_nb,
                afford=afford, attack=attack, nb_cell=nb_cell, resources=resources,
                player=player)


def _assemble(source, move, harvest, ret, free, afford, attack):
    """The 78 bits from the components (leading dims `...`), as Java's getValidActionArray sets
    them: a produce direction is listed when some type is affordable, a type when some direction
    is free (every pair of an allowed direction and an allowed type is then legal)."""
    any_ = lambda a: jnp.any(a, axis=-1, keepdims=True)  # noqa: E731
    pdir = free & any_(afford)
    ptype = afford & any_(free)
    types = jnp.concatenate([jnp.ones_like(source[..., None]), any_(move), any_(harvest),
                             any_(ret), any_(pdir), any_(attack)], axis=-1)
    out = jnp.concatenate([types, move, harvest, ret, pdir, ptype, attack], axis=-1)
    return out & source[..., None]


def _filter(params: GameParams, state: GameState, comp):
    """Remove destinations reserved by pending actions and produces unaffordable on top of the
    player's pending produce costs (the decoder's tests against the pending reservations)."""
    _, pending_cost = issue_lib.pending_reservations(params, state)
    reserved = reserved_cells(params, state)
    taken = reserved.at[comp["nb_cell"]].get(mode="fill", fill_value=True)  # (cells, 4)
    p = jnp.clip(comp["player"], 0, 1)
    ok_cost = params.utt.cost + pending_cost[p] <= comp["resources"]
    return dict(comp, move=comp["move"] & ~taken, free=comp["free"] & ~taken,
                afford=comp["afford"] & ok_cost[None, :])


def action_masks(params: GameParams, state: GameState, player, *, filtered: bool = False):
    """`(cell_mask (Hp*Wp, 78) bool, source (Hp*Wp,) bool)` of `player` (may be traced).

    Unfiltered: Java 0.6.0's `getMasks(player)` (index 0 of its 79 is `source`). Filtered: also
    without the destinations reserved by pending actions and the produce types the player cannot
    afford on top of its pending produce costs (see the module doc)."""
    comp = _components(params, state, player)
    if filtered:
        comp = _filter(params, state, comp)
    mask = _assemble(comp["source"], comp["move"], comp["harvest"], comp["ret"], comp["free"],
                     comp["afford"], comp["attack"])
    return mask, comp["source"]


# ------------------------------------------------------------------------------------------------
# Samplers.

def _nth_set(seg, r):
    """Index of the `r`-th (0-based) True of each row of `seg` (..., k); 0 where none is."""
    cum = jnp.cumsum(seg.astype(jnp.int32), axis=-1)
    return jnp.argmax(seg & (cum > r[..., None]), axis=-1).astype(jnp.int32)


def random_valid_rows(key, cell_mask, source):
    """`(Hp*Wp, 7)` int32: at each source cell, every component uniform among the options its
    segment of `cell_mask` allows (0 where none is); other cells 0. One uint32 per cell is split in
    mixed radix by the per-cell option counts, like `sampling.rows_from_bits` (their product is
    at most 526,848, so each choice is off uniform by at most 1 part in 8,152)."""
    bits = jax.random.bits(key, cell_mask.shape[:-1], jnp.uint32)
    comps = []
    for lo, hi in MASK_SEGMENTS:
        seg = cell_mask[..., lo:hi]
        count = jnp.maximum(jnp.sum(seg, axis=-1, dtype=jnp.int32), 1).astype(jnp.uint32)
        comps.append(_nth_set(seg, (bits % count).astype(jnp.int32)))
        bits = bits // count
    rows = jnp.stack(comps, axis=-1)
    return jnp.where(source[..., None], rows, 0)


def _segment_argmax(score):
    """Per component: argmax of `score` (78,) within its segment."""
    return jnp.stack([jnp.argmax(score[lo:hi]).astype(jnp.int32) for lo, hi in MASK_SEGMENTS])


def _collision_free(key, params: GameParams, state: GameState, players, logits, filtered: bool):
    """Core of the collision-free samplers: `players` is a tuple of player ids (one, or (0, 1)
    for self-play) whose idle units are sampled in decode order, the later players' units after
    the earlier ones', with one shared record of taken cells and accumulated costs (as the
    engine's decoder keeps one accumulator for a self-play step). `logits` `(P, cells, 78)`."""
    num = len(players)
    cells = params.padded_height * params.padded_width
    comps = [_components(params, state, p) for p in players]
    if filtered:
        comps = [_filter(params, state, c) for c in comps]
    stack = {k: jnp.stack([c[k] for c in comps]) for k in
             ("source", "move", "harvest", "ret", "free", "afford", "attack")}
    nb_cell = comps[0]["nb_cell"]
    pid = jnp.stack([jnp.asarray(p, jnp.int32) for p in players])
    order = jnp.where(stack["source"],
                      jnp.arange(cells, dtype=jnp.int32)[None, :]
                      + cells * jnp.arange(num, dtype=jnp.int32)[:, None], _BIG).reshape(-1)
    cost = params.utt.cost.astype(jnp.int32)
    resources = state.player_resources
    if filtered:
        taken0 = reserved_cells(params, state)
        acc0 = issue_lib.pending_reservations(params, state)[1]
    else:
        taken0 = jnp.zeros((cells,), bool)
        acc0 = jnp.zeros((2,), jnp.int32)
    logits = logits.reshape(num * cells, MASK_LEN)

    def body(_, carry):
        taken, acc, rows, used, last = carry
        k = jnp.min(jnp.where(order > last, order, _BIG))
        active = k < _BIG  # False once this game has no idle unit left (batched loops)
        kk = jnp.where(active, k, 0)
        phase, c = kk // cells, kk % cells
        p = jnp.clip(pid[phase], 0, 1)
        nbc = nb_cell[c]
        nb_taken = taken.at[nbc].get(mode="fill", fill_value=True)
        pick = lambda name: stack[name][phase, c]  # noqa: E731
        afford = pick("afford") & (cost + acc[p] <= resources[p])
        m = _assemble(pick("source") & active, pick("move") & ~nb_taken, pick("harvest"),
                      pick("ret"), pick("free") & ~nb_taken, afford, pick("attack"))
        g = jax.random.gumbel(jax.random.fold_in(key, kk), (MASK_LEN,))
        score = jnp.where(m, logits[kk] + g, -jnp.inf)
        row = _segment_argmax(score)
        t = row[0]
        dest = jnp.where(t == MOVE, nbc[row[1]], nbc[row[4]])
        claims = active & ((t == MOVE) | (t == PRODUCE))
        taken = taken.at[jnp.where(claims, dest, cells)].set(True, mode="drop")
        acc = acc.at[p].add(jnp.where(active & (t == PRODUCE),
                                      cost[jnp.clip(row[5], 0, NUM_TYPES - 1)], 0))
        at = jnp.where(active, kk, num * cells)
        rows = rows.at[at].set(row, mode="drop")
        used = used.at[at].set(m, mode="drop")
        return taken, acc, rows, used, jnp.where(active, k, last)

    count = batch_max(jnp.sum(stack["source"]))
    init = (taken0, acc0, jnp.zeros((num * cells, 7), jnp.int32),
            jnp.zeros((num * cells, MASK_LEN), bool), jnp.int32(-1))
    _, _, rows, used, _ = jax.lax.fori_loop(0, count, body, init)
    return rows.reshape(num, cells, 7), used.reshape(num, cells, MASK_LEN)


def sample_collision_free(key, params: GameParams, state: GameState, player, logits, *,
                          filtered: bool = True):
    """Sample `player`'s GridNet rows so that the decoder accepts every one of them.

    `logits` `(Hp*Wp, 78)`: per cell, the logits of the 7 components (gym layout). The idle units
    are visited in Java's decode order (cell order); each samples its components as independent
    masked categoricals (Gumbel-max) under its mask, where the mask is the (filtered) mask minus
    the destinations taken by the units sampled before it and minus the produce types it cannot
    afford on top of their costs. The trip count is the number of idle units (the batch's
    maximum under `vmap_games`).

    Returns `(rows (Hp*Wp, 7) int32, used_mask (Hp*Wp, 78) bool)`: `used_mask` is the mask each
    cell was actually sampled under (zero at cells without an idle unit), so a learner can
    compute the log-probabilities of `rows` under it. With `filtered=False` the pending
    reservations are not excluded (only this step's), so rows can still be dropped by them.
    """
    rows, used = _collision_free(key, params, state, (player,), logits[None], filtered)
    return rows[0], used[0]


def sample_collision_free_selfplay(key, params: GameParams, state: GameState, logits, *,
                                   filtered: bool = True):
    """`sample_collision_free` for both players of a self-play step: `logits` `(2, Hp*Wp, 78)`;
    returns `(rows (2, Hp*Wp, 7), used_mask (2, Hp*Wp, 78))`. Player 1's units come after player
    0's and avoid the cells player 0's rows take, as the engine decodes player 1 on the state
    that holds player 0's new assignments (spec §5.5, self-play)."""
    return _collision_free(key, params, state, (0, 1), logits, filtered)


__all__ = ["MASK_ATTACK", "MASK_HARVEST", "MASK_LEN", "MASK_MOVE", "MASK_PRODUCE_DIR",
           "MASK_PRODUCE_TYPE", "MASK_RETURN", "MASK_SEGMENTS", "MASK_TYPE", "action_masks",
           "random_valid_rows", "sample_collision_free", "sample_collision_free_selfplay"]
