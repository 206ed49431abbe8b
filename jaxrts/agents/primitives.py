"""Shared engine queries of the scripted bots (spec microrts-bots.md §7, P1–P11), vectorised.

Every tie a Java bot breaks is broken by unit-list order (`pgs.units`), which is the ascending
`creation_key` of the alive slots; `first_min` states that rule (`first_min_ranked` and
`nearest_unit` are its fast forms, tested against it). Cells are the
padded flat index `y*Wp + x` (as `GameState.occupancy`); padded cells hold terrain 1 and so are
never free.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrts.env import issue as issue_lib
from jaxrts.env import rules
from jaxrts.env.batching import batch_any, batch_max
from jaxrts.env.state import DIR_DX, DIR_DY, MOVE, PRODUCE, GameParams, GameState
from jaxrts.env.units import RESOURCE

BIG = jnp.iinfo(jnp.int32).max


def first_min(valid, value, ckey):
    """Java's `if (best == null || v < bestV)` scan over the unit list: over the last axis, the
    index of the smallest `value` among `valid` entries, ties to the smallest creation key (the
    earliest in unit order). Returns `(index, exists, value)`; `index` is 0 when nothing is valid."""
    v = jnp.where(valid, value, BIG)
    m = jnp.min(v, axis=-1, keepdims=True)
    idx = jnp.argmin(jnp.where(valid & (v == m), ckey, BIG), axis=-1).astype(jnp.int32)
    return idx, jnp.any(valid, axis=-1), m[..., 0]


def unit_xy(state: GameState):
    return state.x.astype(jnp.int32), state.y.astype(jnp.int32)


def _rebased(key, valid):
    """`(rel, lim, fits)`: the valid keys rebased on their minimum (0 elsewhere), the sentinel
    `lim` they must stay below for the packed key `rel * n + index` to fit an int32, and whether
    they do across the batch."""
    n = key.shape[-1]
    lim = BIG // n - 1
    base = jnp.min(jnp.where(valid, key, BIG), axis=-1, keepdims=True)
    rel = jnp.where(valid, key - base, 0)
    return rel, lim, ~batch_any(jnp.any(valid & (rel >= lim)))


def argsort_valid(key, valid):
    """The slots ordered by `key` ascending among `valid` (ties by slot index), then the invalid
    slots in index order: `argsort(where(valid, key, BIG))` with a stable sort.

    Why not plain `argsort`: XLA:CPU sorts a (key, index) pair through a comparator call per
    comparison, about three times slower than a single int32 sort, and the bots sort every
    cycle. So the valid keys are rebased on their minimum and packed as `key * n + index` into
    one int32 sort whenever the batch's largest rebased key allows it (unit creation keys and
    issue sequences grow slowly: the packed path holds for games far beyond any map's cap); the
    plain argsort is the exact fallback, taken by a real `cond` (the predicate is batch-wide)."""
    n = key.shape[-1]
    rel, lim, fits = _rebased(key, valid)
    idx = jnp.arange(n, dtype=jnp.int32)

    def packed(_):
        return (jnp.sort(jnp.where(valid, rel, lim) * n + idx, axis=-1) % n).astype(jnp.int32)

    def general(_):
        return jnp.argsort(jnp.where(valid, key, BIG), axis=-1, stable=True).astype(jnp.int32)

    return jax.lax.cond(fits, packed, general, None)


def listed_in_key_order(key, valid):
    """The `valid` slots by `key` ascending (ties by slot index) at the front, -1 after them:
    `where(arange(n) < count, argsort_valid(key, valid), -1)`.

    Why not `argsort_valid`: a bot's list usually names a few of the n slots (PassiveAI's free
    units), and a sort of all n per game every step was about a tenth of a PassiveAI env step's
    op time (docs/BENCHMARKS.md, RL-env run 4). So the slots are
    taken one per iteration, by a plain `min` over the packed key `rel * n + index` (as in
    `argsort_valid`), to the batch's largest count; where the packed key does not fit, the
    sort is the exact fallback (a real `cond`: the predicate is batch-wide)."""
    n = key.shape[-1]
    rel, _, fits = _rebased(key, valid)
    idx = jnp.arange(n, dtype=jnp.int32)
    count = jnp.sum(valid, dtype=jnp.int32)

    def extract(_):
        def body(i, carry):
            packed, out = carry
            k = jnp.min(packed)
            s = k % n
            out = out.at[i].set(jnp.where(k < BIG, s, -1))
            return packed.at[s].set(BIG), out

        packed = jnp.where(valid, rel * n + idx, BIG)
        return jax.lax.fori_loop(0, batch_max(count), body,
                                 (packed, jnp.full((n,), -1, jnp.int32)))[1]

    def general(_):
        return jnp.where(idx < count, argsort_valid(key, valid), -1)

    return jax.lax.cond(fits, extract, general, None)


def positions(order):
    """The inverse permutation of `order` (each slot's position in it)."""
    n = order.shape[-1]
    return jnp.zeros((n,), jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))


def unit_rank(state: GameState):
    """Each slot's position in the unit list (ascending creation key among alive slots; dead
    slots after them) and the slots in that order."""
    order = argsort_valid(state.creation_key, state.alive)
    return positions(order), order


def first_min_ranked(valid, value, rank, order):
    """`first_min` with ties broken by a precomputed unit-list `rank` (0..N-1; `order` its
    inverse, from `unit_rank`), in one pass: the key `value * N + rank` is unique per slot, so
    one `min` (a plain reduction; an `argmin` is a far slower two-operand one on XLA:CPU) finds
    both the value and, through `order`, the slot. `value` must be small and non-negative
    (board distances). Returns `(index, exists, value)`."""
    n = valid.shape[-1]
    kmin = jnp.min(jnp.where(valid, value * n + rank, BIG), axis=-1)
    return order[kmin % n], kmin < BIG, kmin // n


def nearest_unit(params: GameParams, state: GameState, target, rank, order):
    """For every slot, the nearest `target` unit by Manhattan distance from the slot's cell,
    ties to the earliest in unit order: Java's `closest` scans over `pgs.units`, i.e.
    `first_min_ranked` over the `(N, N)` distance matrix, without building it.

    Each alive unit has a cell of its own, so the candidates are a grid of `rank`s (`inf` where
    no target stands) and the query is a min-plus distance transform of that grid with the key
    `d1 * N + rank`: `|dy| * N` along columns, then `|dx| * N` along rows, O(H*W*(H+W)) work
    instead of O(N^2) = O(H^2*W^2). Returns `(slot, exists, distance)` per slot (meaningful for
    alive slots)."""
    n = state.alive.shape[0]
    cell = slot_cells(params, state)
    key = _min_plus(params, target, cell, rank, n)[cell]
    return order[key % n], key < _INF, key // n


_INF = 1 << 30  # "no target": _INF plus the largest distance offset stays below 2^31


def slot_cells(params: GameParams, state: GameState):
    """Each slot's padded flat cell (clipped into the board for dead slots)."""
    x, y = unit_xy(state)
    wp = params.padded_width
    return jnp.clip(y * wp + x, 0, params.padded_height * wp - 1)


def _min_plus(params: GameParams, target, cell, value, mult):
    """`(Hp*Wp,)`: for every cell c, min over `target` slots t of `d1(c, t) * mult + value[t]`
    (`_INF` or more when there is none), by the separable min-plus transform (columns, then
    rows)."""
    hp, wp = params.padded_height, params.padded_width
    grid = jnp.full((hp * wp,), _INF, jnp.int32).at[jnp.where(target, cell, hp * wp)].set(
        jnp.broadcast_to(jnp.asarray(value, jnp.int32), target.shape), mode="drop")
    grid = grid.reshape(hp, wp)
    ay, ax = jnp.arange(hp, dtype=jnp.int32), jnp.arange(wp, dtype=jnp.int32)
    dy = jnp.abs(ay[:, None] - ay[None, :]) * mult
    dx = jnp.abs(ax[:, None] - ax[None, :]) * mult
    col = jnp.min(grid[None, :, :] + dy[:, :, None], axis=1)  # [y, x] over y'
    return jnp.min(col[:, None, :] + dx[None, :, :], axis=2).reshape(-1)  # [y, x] over x'


def distance_field(params: GameParams, state: GameState, target):
    """`(Hp*Wp,)`: the Manhattan distance from every cell to the nearest `target` unit
    (`>= _INF` when there is none)."""
    return _min_plus(params, target, slot_cells(params, state), 0, 1)


def rank_within(mask, order):
    """Each slot's position among the `mask` slots in unit order (`order` from `unit_rank`);
    meaningful where `mask`."""
    pos = jnp.cumsum(mask[order].astype(jnp.int32)) - 1
    return jnp.zeros(mask.shape, jnp.int32).at[order].set(pos)


def ckey_at(state: GameState, slot):
    return state.creation_key[jnp.clip(slot, 0, state.alive.shape[0] - 1)]


def is_alive_ref(state: GameState, slot, ckey):
    """Is the unit that was in `slot` with creation key `ckey` still alive? (Slots are reused by
    later produces, so a reference to a Java `Unit` is a slot plus its creation key.)"""
    n = state.alive.shape[0]
    s = jnp.clip(slot, 0, n - 1)
    return (slot >= 0) & state.alive[s] & (state.creation_key[s] == ckey)


def occupied(params: GameParams, state: GameState):
    """`(Hp*Wp,)` bool: a wall, padding or a unit on the cell (`!pgs.free`)."""
    return (params.terrain.reshape(-1) != 0) | (state.occupancy >= 0)


def pending_targets(params: GameParams, state: GameState):
    """`(Hp*Wp,)` bool: the destination of an in-progress MOVE or PRODUCE of any unit."""
    size = state.occupancy.shape[0]
    t = state.action_type.astype(jnp.int32)
    x, y = unit_xy(state)
    nx, ny = rules.neighbour(x, y, state.action_dir.astype(jnp.int32))
    mark = state.alive & state.busy & ((t == MOVE) | (t == PRODUCE))
    cell = jnp.where(mark, rules.flat_cell(params, nx, ny), size)
    return jnp.zeros((size,), bool).at[cell].set(True, mode="drop")


def gs_free(params: GameParams, state: GameState):
    """Java `GameState.free(x, y)` for every cell: no wall, no unit, and not the target of an
    in-progress MOVE/PRODUCE (the A* obstacle notion and `Train`'s direction test)."""
    return ~occupied(params, state) & ~pending_targets(params, state)


def pgs_free(params: GameParams, state: GameState):
    """Java `pgs.getAllFree()`: no wall, no unit (pending moves ignored; building placement)."""
    return ~occupied(params, state)


def reservations(params: GameParams, state: GameState):
    """Java `gs.getResourceUsage()`: the reserved position of each busy slot (the engine's raw
    encoding, -1 for none) and the reserved produce cost per player."""
    return issue_lib.pending_reservations(params, state)


def position_free_of(pos, positions):
    """`pos` (raw encoding, -1 = reserves nothing) is in none of `positions`."""
    return (pos < 0) | ~jnp.any(positions == pos)


def cost_ok_against(new_cost, base_cost, player, stock):
    """Java `ResourceUsage.consistentWith(another)` cost part with `another`'s cost `new_cost`
    for `player` (skipped when 0): `base + new <= stock`."""
    total = base_cost[player] + new_cost
    return (new_cost == 0) | (total <= 0) | (total <= stock)


def ring_order(params: GameParams, dx, dy):
    """`(Hp*Wp,)` int32: the visit rank of each cell in `findBuildingPosition`'s ring search
    around (dx, dy) (BIG for cells never visited: the centre, off-board cells). Ring l = 1, 2, ...
    visits the row above (x ascending), the column to the right (y ascending), the row below,
    the column to the left; a corner takes its first visit."""
    hp, wp = params.padded_height, params.padded_width
    c = jnp.arange(hp * wp, dtype=jnp.int32)
    x, y = c % wp, c // wp
    ax, ay = x - dx, y - dy
    ring = jnp.maximum(jnp.abs(ax), jnp.abs(ay))
    side = 2 * ring + 1
    big = 4 * (2 * max(hp, wp) + 1)
    cand = jnp.stack([
        jnp.where(ay == -ring, ax + ring, BIG),
        jnp.where(ax == ring, side + ay + ring, BIG),
        jnp.where(ay == ring, 2 * side + ax + ring, BIG),
        jnp.where(ax == -ring, 3 * side + ay + ring, BIG)])
    within = jnp.min(cand, axis=0)
    maxl = jnp.maximum(params.width, params.height) - 1
    ok = rules.on_board(params, x, y) & (ring >= 1) & (ring <= maxl)
    return jnp.where(ok, ring * big + within, BIG)


def find_building_position(params: GameParams, state: GameState, dx, dy, reserved_cells):
    """Java `findBuildingPosition(reserved, dx, dy)`: the first `pgs`-free cell of the ring search
    not in `reserved_cells` (`(Hp*Wp,)` bool). Returns `(x, y)` on the true board, or Java's
    `(-1 % W, -1 / W) = (-1, 0)` when no cell is free."""
    wp = params.padded_width
    key = jnp.where(pgs_free(params, state) & ~reserved_cells, ring_order(params, dx, dy), BIG)
    c = jnp.argmin(key).astype(jnp.int32)
    found = key[c] < BIG
    return jnp.where(found, c % wp, -1), jnp.where(found, c // wp, 0)


def train_direction(params: GameParams, state: GameState, slot, product, free_cells):
    """`Train.execute`'s direction: among UP, RIGHT, DOWN, LEFT on the board and `gs`-free
    (`free_cells`), the first with the strictly best score, score = -(min d1 from the cell to any
    Resource) for a harvester product, else -(min d1 to any unit of another player); 0 when no
    such unit exists. -1 when no direction is free."""
    utt = params.utt
    x, y = unit_xy(state)
    ux, uy = x[slot], y[slot]
    player = state.owner[slot].astype(jnp.int32)
    harvester = rules.by_type(utt.can_harvest, product)
    owner = state.owner.astype(jnp.int32)
    ut = state.unit_type.astype(jnp.int32)
    targets = state.alive & jnp.where(harvester, ut == RESOURCE, (owner >= 0) & (owner != player))
    best_dir, best_score = jnp.int32(-1), jnp.int32(0)
    for d in range(4):
        nx, ny = ux + DIR_DX[d], uy + DIR_DY[d]
        ok = rules.on_board(params, nx, ny) & free_cells[rules.flat_cell(params, nx, ny) % free_cells.shape[0]]
        dist = jnp.where(targets, jnp.abs(x - nx) + jnp.abs(y - ny), BIG)
        score = jnp.where(jnp.any(targets), -jnp.min(dist), 0)
        take = ok & ((best_dir < 0) | (score > best_score))
        best_dir = jnp.where(take, d, best_dir)
        best_score = jnp.where(take, score, best_score)
    return best_dir


def train_directions(params: GameParams, state: GameState, product, free_cells, player):
    """`train_direction` for every slot of `player` at once (`product` per slot): the two
    target sets (Resources; units of another player) are the same for all of them, so each is
    one `distance_field`, read at the four neighbour cells."""
    utt = params.utt
    x, y = unit_xy(state)
    owner = state.owner.astype(jnp.int32)
    ut = state.unit_type.astype(jnp.int32)
    res = state.alive & (ut == RESOURCE)
    enemy = state.alive & (owner >= 0) & (owner != player)
    fields = (distance_field(params, state, res), distance_field(params, state, enemy))
    harvester = rules.by_type(utt.can_harvest, product)
    size = free_cells.shape[0]
    best_dir = jnp.full(x.shape, -1, jnp.int32)
    best_score = jnp.zeros(x.shape, jnp.int32)
    for d in range(4):
        nx, ny = x + DIR_DX[d], y + DIR_DY[d]
        cell = rules.flat_cell(params, nx, ny)
        ok = rules.on_board(params, nx, ny) & free_cells[cell % size]
        c = jnp.clip(cell, 0, size - 1)
        score = jnp.where(harvester, jnp.where(jnp.any(res), -fields[0][c], 0),
                          jnp.where(jnp.any(enemy), -fields[1][c], 0))
        take = ok & ((best_dir < 0) | (score > best_score))
        best_dir = jnp.where(take, d, best_dir)
        best_score = jnp.where(take, score, best_score)
    return best_dir


def neighbour_direction(ux, uy, tx, ty):
    """The direction d (checked UP, RIGHT, DOWN, LEFT) with (tx, ty) = (ux, uy) + offset(d), or -1."""
    out = jnp.int32(-1)
    for d in (3, 2, 1, 0):  # reversed so that the earliest match wins
        out = jnp.where((tx == ux + DIR_DX[d]) & (ty == uy + DIR_DY[d]), d, out)
    return out
