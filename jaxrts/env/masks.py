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

import math

import jax
import jax.numpy as jnp

from jaxrts.env import issue as issue_lib
from jaxrts.env import rules, unit_words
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
    """`out[y, x] = grid[y+dy, x+dx]`, `fill` outside the array: one `lax.pad` with a negative
    low edge (a crop) and a positive high edge, or the reverse, which fuses into its consumer
    as an offset read and a bounds test (a slice concatenated with a fill strip is a select
    between operands per element, and XLA:CPU writes it out as its own grid)."""
    return jax.lax.pad(grid, jnp.asarray(fill, grid.dtype), ((-dy, dy, 0), (-dx, dx, 0)))


# The mask is built bit-packed: XLA:CPU writes a `(cells, 78)` array assembled from 78 separate
# `(cells,)` planes (a 78-operand concatenate in the minor dimension) several times slower than
# it computes them, while or-ing the planes into three uint32 words per cell is elementwise and
# fuses into one loop; one broadcast shift then unpacks the words. Packed words (`packed=True`)
# are also the compact form to store masks in (12 bytes per cell instead of 78).
#
# Packed layout, 3 uint32 per cell: word 0 bit k = mask entry k for k < 29 (types, the four
# direction groups, produce types); word 1 bit j = attack offset j (j < 32); word 2 bit j =
# attack offset 32 + j (j < 17).
PACKED_WORDS = 3
_W0_BITS = MASK_ATTACK  # 29
# The raw components of one cell before the type bits are derived, in one uint32: bits 0-3 move
# directions, 4-7 harvest, 8-11 return, 12-15 free produce directions, 16-22 affordable produce
# types, 23 source.
_RAW_MOVE, _RAW_HARVEST, _RAW_RETURN, _RAW_FREE, _RAW_AFFORD, _RAW_SOURCE = 0, 4, 8, 12, 16, 23
_U = jnp.uint32


def _bits(planes, first: int = 0):
    """Or the bool planes (each `(...)`) into a uint32 word, plane i at bit `first + i`."""
    word = jnp.zeros(jnp.shape(planes[0]), _U)
    for i, plane in enumerate(planes):
        word = word | (plane.astype(_U) << (first + i))
    return word


def _field(word, first: int, width: int):
    return (word >> first) & ((1 << width) - 1)


def _disk_words():
    """Per clipped attack range r (0-3): the attack offsets `getUnitActions` lists, as the
    (lo, hi) words of the packed attack layout: the disk dx^2 + dy^2 <= r^2 without the centre
    (range 1: the 4 orthogonal neighbours; the 7x7 window holds ranges up to 3)."""
    lo, hi = [], []
    for r in range(_R + 1):
        bits = [k for k, (dx, dy) in enumerate(zip(_OFF_DX, _OFF_DY))
                if 0 < dx * dx + dy * dy <= r * r and max(abs(dx), abs(dy)) <= r]
        lo.append(sum(1 << k for k in bits if k < 32))
        hi.append(sum(1 << (k - 32) for k in bits if k >= 32))
    return tuple(lo), tuple(hi)


_DISK_LO, _DISK_HI = _disk_words()


def _by_small(table, index):
    """`table[index]` for a short Python tuple of constants (a select chain, see `by_type`)."""
    out = jnp.full(jnp.shape(index), table[0], _U)
    for k in range(1, len(table)):
        out = jnp.where(index == k, _U(table[k]), out)
    return out


def _flag(v, bit: int):
    return ((v >> bit) & 1) == 1


def _raw_components(params: GameParams, state: GameState, player):
    """Per padded cell (`y*Wp + x`), what Java's `getUnitActions` lists for the unit standing
    there, judged on the current board (pending reservations ignored, spec §4.4), packed:
    `(raw (cells,) uint32, attack_lo, attack_hi (cells,) uint32, nb_cell (4, cells) int32)` with
    `raw` in the `_RAW_*` layout and `nb_cell[d]` the neighbour cell in direction d (`cells` off
    the board).

    Each cell reads one word: its unit's word (`unit_words`), or BLOCKED / EMPTY; what it
    needs of its neighbours comes from shifted copies of a grid of 3-bit summaries, the attack
    targets from row bitboards of the enemy cells."""
    hp_, wp = params.padded_height, params.padded_width
    cells = hp_ * wp
    player = jnp.asarray(player, jnp.int32)
    slot = state.occupancy.astype(jnp.int32)
    has = slot >= 0
    v = unit_words.cell_words(params, state)
    yy, xx = jnp.divmod(jnp.arange(cells, dtype=jnp.int32), wp)
    on_board = (xx < params.width) & (yy < params.height)
    blocked = (params.terrain.reshape(-1) != 0) | ~on_board
    cv = jnp.where(blocked, rules.BLOCKED, jnp.where(has, v, rules.EMPTY))
    owner = _field(v, unit_words.F_OWNER, 2) - 1
    source = has & (owner == player) & ~_flag(v, unit_words.F_BUSY)
    can_move = _flag(v, unit_words.F_CAN_MOVE)
    can_harvest = _flag(v, unit_words.F_CAN_HARVEST)
    carries = _field(v, unit_words.F_RES, 3) > 0
    # What a unit reads of each neighbour, one bit each in the `_RAW_*` field of the action it
    # enables: empty (move), a resource (harvest), a stockpile of `player` (return); walls and
    # off-board cells are none of these. The four neighbours' bits are or-ed into one word per
    # cell from shifted copies of this grid, each read once (one fused loop, not four grids).
    unit = cv >= 0
    resource = unit & _flag(v, unit_words.F_IS_RESOURCE)
    own_stockpile = unit & _flag(v, unit_words.F_IS_STOCKPILE) & (owner == player)
    reads = (jnp.where(cv == rules.EMPTY, _U(1 << _RAW_MOVE), _U(0))
             | jnp.where(resource, _U(1 << _RAW_HARVEST), _U(0))
             | jnp.where(own_stockpile, _U(1 << _RAW_RETURN), _U(0)))
    grid = reads.reshape(hp_, wp)
    nb = jnp.zeros((cells,), _U)
    for d in range(NUM_DIRS):
        nb = nb | (_shift(grid, DIR_DY[d], DIR_DX[d], _U(0)).reshape(-1) << d)
    empty4 = _field(nb, _RAW_MOVE, NUM_DIRS)
    usable = (jnp.where(can_move, _U(0xF << _RAW_MOVE), _U(0))
              | jnp.where(can_harvest & ~carries, _U(0xF << _RAW_HARVEST), _U(0))
              | jnp.where(can_harvest & carries, _U(0xF << _RAW_RETURN), _U(0)))
    on2 = on_board.reshape(hp_, wp)
    nb_cell = [jnp.where(_shift(on2, DIR_DY[d], DIR_DX[d], False).reshape(-1),
                         (yy + DIR_DY[d]) * wp + xx + DIR_DX[d], cells) for d in range(NUM_DIRS)]
    resources = state.player_resources[jnp.clip(player, 0, 1)]
    affordable = _bits([resources >= params.utt.cost[k] for k in range(NUM_TYPES)])  # scalar
    afford = (_field(v, unit_words.F_PRODUCES, NUM_TYPES).astype(_U)) & affordable
    raw = ((nb & usable) | (empty4 << _RAW_FREE) | (afford << _RAW_AFFORD)
           | (source.astype(_U) << _RAW_SOURCE))

    # Attack: an enemy (owner >= 0, not the player) at an offset within the unit's range (the
    # disk of `_disk_words`, selected by the unit's clipped range).
    enemy = (cv >= 0) & (owner >= 0) & (owner != player)
    r = _field(v, unit_words.F_RANGE, 2)
    disk_lo, disk_hi = _by_small(_DISK_LO, r), _by_small(_DISK_HI, r)
    if wp + 2 * _R <= 32:
        lo, hi = _attack_bitboard(enemy.reshape(hp_, wp))
    else:
        lo, hi = _attack_shifts(enemy.reshape(hp_, wp))
    return raw, lo & disk_lo, hi & disk_hi, jnp.stack(nb_cell)


def _attack_bitboard(enemy):
    """`(lo, hi)` `(cells,)` uint32: bit k set where an enemy stands at attack offset k of the
    cell (every offset of the 7x7 window; the range disk is applied by the caller). Each board
    row becomes one word (bit x+3 for column x), so window row dy of cell (y, x) is 7 bits of
    row y+dy's word shifted right by x: 7 small shifts per cell instead of 48 shifted grids."""
    h, w = enemy.shape
    row = jnp.sum(enemy.astype(_U) << (jnp.arange(w, dtype=_U) + _R), axis=-1, dtype=_U)
    row = jnp.pad(row, _R)
    xs = jnp.arange(w, dtype=_U)[None, :]
    chunks = [((row[j:j + h, None] >> xs) & ((1 << _W) - 1)).reshape(-1) for j in range(_W)]
    lo = chunks[0] | (chunks[1] << 7) | (chunks[2] << 14) | (chunks[3] << 21) | (chunks[4] << 28)
    hi = (chunks[4] >> 4) | (chunks[5] << 3) | (chunks[6] << 10)
    return lo, hi


def _attack_shifts(enemy):
    """`_attack_bitboard` for boards too wide for one word per row: one shifted grid per offset
    of the radius-3 disk (offsets outside it are never legal)."""
    cells = enemy.size
    lo = jnp.zeros((cells,), _U)
    hi = jnp.zeros((cells,), _U)
    for k, (dx, dy) in enumerate(zip(_OFF_DX, _OFF_DY)):
        d2 = dx * dx + dy * dy
        if d2 == 0 or d2 > _R * _R:
            continue
        bit = _shift(enemy, dy, dx, False).reshape(-1).astype(_U)
        if k < 32:
            lo = lo | (bit << k)
        else:
            hi = hi | (bit << (k - 32))
    return lo, hi


def _assemble(raw, lo, hi):
    """The three packed mask words from the raw components (any leading shape), as Java's
    getValidActionArray sets them: a produce direction is listed when some type is affordable,
    a type when some direction is free (every pair of an allowed direction and an allowed type
    is then legal); the type bit of each kind when any of its parameters is."""
    move = _field(raw, _RAW_MOVE, 4)
    harvest = _field(raw, _RAW_HARVEST, 4)
    ret = _field(raw, _RAW_RETURN, 4)
    free = _field(raw, _RAW_FREE, 4)
    afford = _field(raw, _RAW_AFFORD, NUM_TYPES)
    source = _field(raw, _RAW_SOURCE, 1) == 1
    zero = jnp.zeros_like(raw)
    pdir = jnp.where(afford != 0, free, zero)
    ptype = jnp.where(free != 0, afford, zero)
    types = _bits([source, move != 0, harvest != 0, ret != 0, pdir != 0, (lo | hi) != 0])
    w0 = (types | (move << MASK_MOVE) | (harvest << MASK_HARVEST) | (ret << MASK_RETURN)
          | (pdir << MASK_PRODUCE_DIR) | (ptype << MASK_PRODUCE_TYPE))
    return (jnp.where(source, w0, zero), jnp.where(source, lo, zero),
            jnp.where(source, hi, zero))


def _without(raw, taken_dirs):
    """`raw` with the move and free-produce directions in the 4-bit `taken_dirs` removed."""
    return raw & ~((taken_dirs << _RAW_MOVE) | (taken_dirs << _RAW_FREE))


def _ok_cost_bits(params: GameParams, spent, resources):
    """7-bit word: produce types whose cost fits on top of `spent` (`cost + spent <= R`)."""
    return _bits([params.utt.cost[k] + spent <= resources for k in range(NUM_TYPES)])


def _filter_raw(params: GameParams, state: GameState, raw, nb_cell, player):
    """Filtered masks' removals: destinations reserved by pending actions of either player, and
    produce types unaffordable on top of the player's pending produce costs (the decoder's tests
    against the pending reservations, spec §5.1)."""
    _, pending_cost = issue_lib.pending_reservations(params, state)
    reserved = reserved_cells(params, state)
    taken = _bits([reserved.at[nb_cell[d]].get(mode="fill", fill_value=True)
                   for d in range(NUM_DIRS)])
    p = jnp.clip(jnp.asarray(player, jnp.int32), 0, 1)
    ok = _ok_cost_bits(params, pending_cost[p], state.player_resources[p])
    return _without(raw, taken) & ~((~ok & ((1 << NUM_TYPES) - 1)) << _RAW_AFFORD)


def pack_mask(mask):
    """`(..., 78)` bool -> `(..., 3)` uint32 in the packed layout (see `unpack_mask`)."""
    m = mask.astype(_U)
    shifts = jnp.arange(32, dtype=_U)
    w0 = jnp.sum(m[..., :_W0_BITS] << shifts[:_W0_BITS], axis=-1, dtype=_U)
    w1 = jnp.sum(m[..., _W0_BITS:_W0_BITS + 32] << shifts, axis=-1, dtype=_U)
    w2 = jnp.sum(m[..., _W0_BITS + 32:] << shifts[:MASK_LEN - _W0_BITS - 32], axis=-1, dtype=_U)
    return jnp.stack([w0, w1, w2], axis=-1)


def _unpack(w0, w1, w2):
    k = jnp.arange(MASK_LEN, dtype=jnp.int32)
    word = jnp.where(k < _W0_BITS, w0[..., None],
                     jnp.where(k < _W0_BITS + 32, w1[..., None], w2[..., None]))
    bit = jnp.where(k < _W0_BITS, k, jnp.where(k < _W0_BITS + 32, k - _W0_BITS,
                                               k - _W0_BITS - 32)).astype(_U)
    return ((word >> bit) & 1) == 1


def unpack_mask(words):
    """`(..., 3)` uint32 packed masks -> `(..., 78)` bool (gym layout)."""
    return _unpack(words[..., 0], words[..., 1], words[..., 2])


def is_packed(mask) -> bool:
    """Whether a cell mask is the packed `(..., 3)` uint32 form (else `(..., 78)` bool)."""
    return mask.dtype == _U and mask.shape[-1] == PACKED_WORDS


def bool_mask(mask):
    """A cell mask, packed or not, as `(..., 78)` bool."""
    return unpack_mask(mask) if is_packed(mask) else mask


def action_masks(params: GameParams, state: GameState, player, *, filtered: bool = False,
                 packed: bool = False):
    """`(cell_mask, source)` of `player` (may be traced): `cell_mask` `(Hp*Wp, 78)` bool, or
    `(Hp*Wp, 3)` uint32 with `packed=True` (see `unpack_mask`); `source` `(Hp*Wp,)` bool.

    Unfiltered: Java 0.6.0's `getMasks(player)` (index 0 of its 79 is `source`). Filtered: also
    without the destinations reserved by pending actions and the produce types the player cannot
    afford on top of its pending produce costs (see the module doc)."""
    raw, lo, hi, nb_cell = _raw_components(params, state, player)
    if filtered:
        raw = _filter_raw(params, state, raw, nb_cell, player)
    # Asks for the per-cell components to be materialised once rather than fused (and so
    # recomputed) into each consumer. XLA:CPU (jaxlib 0.10) drops optimization barriers before
    # fusion, so there it changes nothing; backends that keep them get the boundary.
    raw, lo, hi = jax.lax.optimization_barrier((raw, lo, hi))
    w0, w1, w2 = _assemble(raw, lo, hi)
    source = _field(raw, _RAW_SOURCE, 1) == 1
    if packed:
        return _stack_words(w0, w1, w2), source
    # As above: the words before the 78-wide unpacking loop (a no-op on XLA:CPU).
    w0, w1, w2 = jax.lax.optimization_barrier((w0, w1, w2))
    return _unpack(w0, w1, w2), source


def _stack_words(w0, w1, w2):
    return _stack_minor([w0, w1, w2])


def _stack_minor(parts):
    """`jnp.stack(parts, -1)` written as a broadcast select: XLA:CPU fuses a minor-dimension
    concatenate with all its producers into one loop that evaluates every operand's whole
    expression per element, several times slower than this."""
    j = jnp.arange(len(parts))
    out = parts[-1][..., None]
    for i in range(len(parts) - 2, -1, -1):
        out = jnp.where(j == i, parts[i][..., None], out)
    return out


# ------------------------------------------------------------------------------------------------
# Samplers.

def _segments(w0, w1, w2):
    """The 7 components' option bits: `(bits, width)` per component; the attack component is two
    words `(w1, w2)` of widths 32 and 17."""
    return [(_field(w0, lo, hi - lo), hi - lo) for lo, hi in MASK_SEGMENTS[:6]] + [
        ((w1, w2), MASK_LEN - MASK_ATTACK)]


def _select_bit(word, r, width: int = 32):
    """Position of the `r`-th (0-based) set bit of the uint32 `word` (bits at and above `width`
    clear), elementwise, by a binary search on popcounts: ceil(log2(width)) steps (a 32-step
    scan would be a long serial chain per element). Meaningless where `word` has no more than
    `r` set bits."""
    pos = jnp.zeros(jnp.shape(word), jnp.int32)
    r = r.astype(_U)
    half = 1 << max(0, math.ceil(math.log2(width)) - 1)
    while half >= 1:
        low = jax.lax.population_count(word & ((1 << half) - 1))
        right = r >= low
        r = jnp.where(right, r - low, r)
        pos = jnp.where(right, pos + half, pos)
        word = jnp.where(right, word >> half, word)
        half //= 2
    return pos


def _pick(words, r, width: int):
    """The `r`-th set bit over one word of `width` bits or the pair `(lo, hi)` (hi's bits
    numbered from 32, `width` counting both)."""
    if len(words) == 1:
        return _select_bit(words[0], r, width)
    lo, hi = words
    n_lo = jax.lax.population_count(lo).astype(jnp.int32)
    in_hi = r >= n_lo
    return jnp.where(in_hi, 32 + _select_bit(hi, r - n_lo, width - 32), _select_bit(lo, r))


def _digit(bits, count):
    """`(floor(bits * count / 2^32), bits * count mod 2^32)` for uint32 `bits` and `count`
    below 2^16: `bits` read as a fraction in [0, 1), its next digit in radix `count` and the
    fraction left. In 32-bit multiplies (no 64-bit integers without x64), not a division: XLA:CPU
    runs integer division one element at a time, and a row's seven divisions and seven
    remainders cost several times the rest of its draw."""
    low16 = (bits & 0xFFFF) * count
    return ((bits >> 16) * count + (low16 >> 16)) >> 16, bits * count


# Rows sampled in chunks of this many source cells per game (one chunk covers a typical game's
# idle units; a game with more takes more trips, up to the batch's largest under `vmap_games`).
# When no game of the batch has more than `SMALL_CHUNK` source cells (the opening of a game, a
# player whose units are mostly busy), one chunk of that size is drawn instead: the draw costs
# per row drawn, used or not.
SAMPLE_CHUNK = 16
SMALL_CHUNK = 4


def _draw(w0, w1, w2, bits):
    """One packed row (uint32, `_ROW_SHIFTS` layout) per element from the packed mask words and
    one uniform uint32 each. The uint32, read as a fraction in [0, 1), gives its digits in mixed
    radix by the per-component option counts (`_digit`), each digit picking among the allowed
    options (0 where a component allows none). The digits together are `floor(bits * C / 2^32)`
    for `C` the product of the counts (at most 526,848), so each joint choice has
    `floor(2^32 / C)` or one more of the 2^32 inputs: off uniform by at most 1 part in 8,152."""
    packed = jnp.zeros_like(w0)
    for (seg, width), shift in zip(_segments(w0, w1, w2), _ROW_SHIFTS):
        words = seg if isinstance(seg, tuple) else (seg,)
        count = sum(jax.lax.population_count(w) for w in words)
        digit, bits = _digit(bits, jnp.maximum(count, 1))
        pick = _pick(words, digit.astype(jnp.int32), width)
        packed = packed | (jnp.where(count > 0, pick, 0).astype(_U) << shift)
    return packed


def _unpack_rows(packed):
    return ((packed[..., None] >> jnp.array(_ROW_SHIFTS, _U)) & jnp.array(_ROW_FIELD_MASKS, _U)
            ).astype(jnp.int8)


def random_valid_rows(key, cell_mask, source, bits=None):
    """`(Hp*Wp, 7)` int8 rows (every component fits; a quarter of the memory of int32 rows, and
    the engine takes any integer rows): at each source cell, every component uniform among the
    options its segment of `cell_mask` allows (0 where none is); other cells 0. `cell_mask` is
    `(Hp*Wp, 78)` bool or packed `(Hp*Wp, 3)` uint32 (`action_masks(..., packed=True)`);
    `source` `(Hp*Wp,)`. Each source cell's uint32 of `bits` (default
    `jax.random.bits(key, (Hp*Wp,))`; a caller may pass its own, e.g. `sampling.hash_bits` in
    benchmarks, and `key` is then unused) is split in mixed radix by the cell's option counts
    (`_draw`: each joint choice off uniform by at most 1 part in 8,152).

    Only the source cells are visited (why: packing and sampling all `Hp*Wp` cells' 78 entries
    cost several engine steps, and a game has a handful of idle units): the source cells are
    found through a bitboard of `source` (the r-th one by popcounts, elementwise) and handled
    `SAMPLE_CHUNK` at a time, each chunk gathering its cells' mask rows and bits and scattering
    the drawn rows to their cells. The trip count is the batch's largest under `vmap_games`; a
    batch with at most `SMALL_CHUNK` source cells in every game draws one chunk of that size.
    The rows are those of sampling every cell with the same bits.

    Leading axes (e.g. both seats of a self-play observation: `source` `(2, Hp*Wp)`) are
    sampled as one set of cells, in chunks of `SAMPLE_CHUNK` per leading entry: the rows a vmap
    over them gives with the same bits (without `bits`, entry i draws from the i-th key of
    `jax.random.split(key, n)` over the n flattened entries), without a loop carry per entry."""
    lead = source.shape[:-1]
    if lead:
        n = math.prod(lead)
        if bits is None:
            bits = jax.vmap(lambda kk: jax.random.bits(kk, source.shape[-1:], _U))(
                jax.random.split(key, n))
        rows = _random_valid_rows_flat(cell_mask.reshape((-1,) + cell_mask.shape[-1:]),
                                       source.reshape(-1), bits.reshape(-1), SAMPLE_CHUNK * n,
                                       SMALL_CHUNK * n)
        return rows.reshape(lead + source.shape[-1:] + rows.shape[-1:])
    if bits is None:
        bits = jax.random.bits(key, source.shape, _U)
    return _random_valid_rows_flat(cell_mask, source, bits, SAMPLE_CHUNK, SMALL_CHUNK)


def _random_valid_rows_flat(cell_mask, source, bits, k: int, small: int):
    """`random_valid_rows` of one flat set of cells, `k` source cells per loop trip, or one trip
    of `small` cells when the batch's largest count of source cells is at most `small` (a
    batch-wide choice under `vmap_games`, so only one branch runs)."""
    cells = source.shape[-1]
    nwords = -(-cells // 32)
    src = jnp.pad(source.astype(_U), (0, nwords * 32 - cells)).reshape(nwords, 32)
    lane = jnp.arange(32, dtype=_U)
    src_words = jnp.sum(src << lane, axis=-1, dtype=_U)
    pc = jax.lax.population_count(src_words).astype(jnp.int32)
    incl = jnp.cumsum(pc)
    excl = incl - pc
    total = incl[-1]
    packed_in = is_packed(cell_mask)
    most = batch_max(total)

    def chunk(j, packed, k):
        r = j * k + jnp.arange(k, dtype=jnp.int32)
        w = jnp.minimum(jnp.sum(incl[None, :] <= r[:, None], axis=1), nwords - 1)
        bit = _select_bit(src_words[w], r - excl[w])
        cell = jnp.minimum(w * 32 + bit, cells - 1)
        rowmask = cell_mask[cell]
        words = rowmask if packed_in else pack_mask(rowmask)
        drawn = _draw(words[:, 0], words[:, 1], words[:, 2], bits[cell])
        return packed.at[jnp.where(r < total, cell, cells)].set(drawn, mode="drop")

    def in_chunks(packed):
        return jax.lax.fori_loop(0, (most + k - 1) // k, lambda j, p: chunk(j, p, k), packed)

    empty = jnp.zeros((cells,), _U)
    if small >= k:
        return _unpack_rows(in_chunks(empty))
    packed = jax.lax.cond(most <= small, lambda p: chunk(0, p, small), in_chunks, empty)
    return _unpack_rows(packed)


# Bit offsets and field masks of the 7 components in a packed row (3+2+2+2+2+3+6 bits).
_ROW_SHIFTS = (0, 3, 5, 7, 9, 11, 14)
_ROW_FIELD_MASKS = (7, 3, 3, 3, 3, 7, 63)


def _segment_argmax(score):
    """Per component: argmax of `score` (78,) within its segment."""
    return jnp.stack([jnp.argmax(score[lo:hi]).astype(jnp.int32) for lo, hi in MASK_SEGMENTS])


def _collision_free(key, params: GameParams, state: GameState, players, logits, filtered: bool):
    """Core of the collision-free samplers: `players` is a tuple of player ids (one, or (0, 1)
    for self-play) whose idle units are sampled in decode order, the later players' units after
    the earlier ones', with one shared record of taken cells and accumulated costs (as the
    engine's decoder keeps one accumulator for a self-play step). `logits` `(P, cells, 78)`.

    The per-cell components are computed once, vectorised; the loop only looks up its unit's
    packed components, removes the four neighbours taken so far and the types it can no longer
    afford, and samples 78 logits."""
    num = len(players)
    cells = params.padded_height * params.padded_width
    parts = [_raw_components(params, state, p) for p in players]
    raw = jnp.stack([q[0] for q in parts])
    lo = jnp.stack([q[1] for q in parts])
    hi = jnp.stack([q[2] for q in parts])
    nb_cell = parts[0][3]  # (4, cells), the same for every player
    pid = jnp.stack([jnp.asarray(p, jnp.int32) for p in players])
    source = _field(raw, _RAW_SOURCE, 1) == 1
    order = jnp.where(source, jnp.arange(cells, dtype=jnp.int32)[None, :]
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
    raw, lo, hi = raw.reshape(-1), lo.reshape(-1), hi.reshape(-1)
    afford_mask = ((1 << NUM_TYPES) - 1) << _RAW_AFFORD

    def body(_, carry):
        taken, acc, rows, used, last = carry
        k = jnp.min(jnp.where(order > last, order, _BIG))
        active = k < _BIG  # False once this game has no idle unit left (batched loops)
        kk = jnp.where(active, k, 0)
        phase, c = kk // cells, kk % cells
        p = jnp.clip(pid[phase], 0, 1)
        nbc = nb_cell[:, c]
        taken_dirs = _bits([taken.at[nbc[d]].get(mode="fill", fill_value=True)
                            for d in range(NUM_DIRS)])
        ok = _ok_cost_bits(params, acc[p], resources[p])
        r = _without(raw[kk], taken_dirs) & ~((~ok << _RAW_AFFORD) & afford_mask)
        r = jnp.where(active, r, 0)
        m = _unpack(*_assemble(r, lo[kk], hi[kk]))
        g = jax.random.gumbel(jax.random.fold_in(key, kk), (MASK_LEN,))
        row = _segment_argmax(jnp.where(m, logits[kk] + g, -jnp.inf))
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

    count = batch_max(jnp.sum(source))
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
           "MASK_PRODUCE_TYPE", "MASK_RETURN", "MASK_SEGMENTS", "MASK_TYPE", "PACKED_WORDS",
           "action_masks", "bool_mask", "is_packed", "pack_mask", "random_valid_rows",
           "sample_collision_free", "sample_collision_free_selfplay", "unpack_mask"]
