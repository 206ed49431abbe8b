"""The exact A* of gym-microrts 0.6.0's `AStarPathFinding` (spec microrts-bots.md §2), jittable.

Java keeps its open list sorted by f = g + Manhattan(cell, target) and pops the *most recently
inserted* of the cells with the smallest f; a neighbour is inserted once (never re-opened, its
cost never updated), neighbours are expanded UP, RIGHT, DOWN, LEFT, and the goal test is made on
pop: `(x-tx)^2 + (y-ty)^2 <= range^2`. The same order is reproduced here with one key per open
cell, `f * S - seq` (`seq` = insertion counter, `S` larger than any counter value), so the pop is
a masked argmin over the board. A BFS distance field would find a shortest path too, but not
Java's *first step* among the equally short ones, which is what the bots move by.

Cells are the padded flat index `y*Wp + x`; bounds are the true width and height from params, so
a padded board answers as the unpadded one. `blocked` is the caller's obstacle bitmap (Java's
`!gs.free(c)` or a position of the ResourceUsage passed in); the start cell is never tested.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrts.env.state import DIR_DX, DIR_DY, GameParams

_BIG = jnp.iinfo(jnp.int32).max


def astar(params: GameParams, blocked, sx, sy, tx, ty, rng, active=True):
    """`astar_board` on the board of `params`."""
    return astar_board(params.width, params.height, (params.padded_height, params.padded_width),
                       blocked, sx, sy, tx, ty, rng, active)


def reachable(width, height, padded_shape, blocked, sx, sy, goal, active=True):
    """Can the start reach any `goal` cell through unblocked cells (the start itself counts)?

    A flood fill by 4-neighbour dilation, stopped as soon as a goal cell is reached or the
    region stops growing; A* answers "no path" only after expanding the whole reachable region
    (often most of the board: a unit ordered next to a walled-in target), while the fill needs
    only as many (vectorised) steps as that region is deep. Inactive lanes take no steps."""
    hp, wp = padded_shape
    ys, xs = jnp.arange(hp)[:, None], jnp.arange(wp)[None, :]
    open_ = ~blocked.reshape(hp, wp) & (xs < width) & (ys < height)
    goal = goal.reshape(hp, wp)
    region = (xs == sx) & (ys == sy)

    def grow(r):
        up = jnp.pad(r[1:], ((0, 1), (0, 0)))
        down = jnp.pad(r[:-1], ((1, 0), (0, 0)))
        left = jnp.pad(r[:, 1:], ((0, 0), (0, 1)))
        right = jnp.pad(r[:, :-1], ((0, 0), (1, 0)))
        return r | ((up | down | left | right) & open_)

    def cond(c):
        r, hit, changed = c
        return changed & ~hit

    def body(c):
        r, _, _ = c
        r2 = grow(r)
        return r2, jnp.any(r2 & goal), jnp.any(r2 != r)

    init = (region, jnp.any(region & goal), jnp.asarray(active, bool))
    _, hit, _ = jax.lax.while_loop(cond, body, init)
    return hit


def astar_board(width, height, padded_shape, blocked, sx, sy, tx, ty, rng, active=True):
    """Java `findPathToPositionInRange(start, target, range)` and `findDistToPositionInRange`.

    Returns `(direction, dist)`: the direction (0..3) of the first step of the path, or -1 when
    the start is already in range or there is no path; `dist` is the path length (0 if already
    in range, -1 if no path). With `active` False nothing is searched (`(-1, -1)`), and under
    `vmap` such a lane costs no extra loop trips.
    """
    hp, wp = padded_shape
    size = hp * wp
    w, h = width, height
    cells = jnp.arange(size, dtype=jnp.int32)
    cx, cy = cells % wp, cells // wp
    sx, sy, tx, ty = (jnp.asarray(v, jnp.int32) for v in (sx, sy, tx, ty))
    rng = jnp.asarray(rng, jnp.int32)
    in_range = (cx - tx) * (cx - tx) + (cy - ty) * (cy - ty) <= rng * rng
    active = jnp.asarray(active, bool) & reachable(width, height, padded_shape, blocked, sx, sy,
                                                    in_range, active)
    stride = size + 1  # > any insertion counter
    start = sy * wp + sx
    heur0 = jnp.abs(sx - tx) + jnp.abs(sy - ty)
    key = jnp.full((size,), _BIG, jnp.int32).at[start].set(heur0 * stride)
    # `avail`: neither inserted yet nor an obstacle (the only test a neighbour needs).
    avail = (~blocked.reshape(-1)).at[start].set(False)
    # `gf`: path cost and first step of each inserted cell, as g * 8 + (first direction + 1).
    gf = jnp.zeros((size,), jnp.int32)
    done = ~jnp.asarray(active, bool)
    # The pop: the smallest key, ties to the lowest cell (keys are unique among open cells,
    # so any tie-break is exact). Packed as `key * size + cell` it is one plain `min` (an
    # `argmin` is a far slower two-operand reduction on XLA:CPU), when that fits in int32.
    max_key = (size + hp + wp + 2) * stride
    packed = max_key * size < _BIG
    ddx = jnp.asarray(DIR_DX, jnp.int32)
    ddy = jnp.asarray(DIR_DY, jnp.int32)
    init = (key, avail, gf, jnp.int32(1), jnp.int32(-1), jnp.int32(-1), done)

    def cond(c):
        return ~c[-1]

    def body(c):
        key, avail, gf, seq, rdir, rdist, done = c
        if packed:
            m = jnp.min(jnp.where(key < _BIG, key * size + cells, _BIG))
            empty = m == _BIG
            cur = jnp.where(empty, 0, m % size)
        else:
            cur = jnp.argmin(key).astype(jnp.int32)
            empty = key[cur] == _BIG
        x, y = cur % wp, cur // wp
        goal = (x - tx) * (x - tx) + (y - ty) * (y - ty) <= rng * rng
        found = ~empty & goal
        gfc = gf[cur]
        rdir = jnp.where(found, gfc % 8 - 1, rdir)
        rdist = jnp.where(found, gfc // 8, rdist)
        expand = ~empty & ~goal
        gc = gfc // 8 + 1
        # The four neighbours at once, inserted UP, RIGHT, DOWN, LEFT: each takes the next
        # insertion number (`seq` plus the earlier directions' insertions).
        nx, ny = x + ddx, y + ddy
        inside = (nx >= 0) & (nx < w) & (ny >= 0) & (ny < h)
        nc = jnp.where(inside, ny * wp + nx, 0)
        ok = expand & inside & avail[nc]
        oki = ok.astype(jnp.int32)
        seqs = seq + jnp.cumsum(oki) - oki
        idx = jnp.where(ok, nc, size)
        first = jnp.where(cur == start, jnp.arange(4, dtype=jnp.int32) + 1, gfc % 8)
        nkey = (gc + jnp.abs(nx - tx) + jnp.abs(ny - ty)) * stride - seqs
        avail = avail.at[idx].set(False, mode="drop")
        # The popped cell closes in the same scatter (it is never its own neighbour).
        key = key.at[jnp.concatenate([cur[None], idx])].set(
            jnp.concatenate([jnp.full((1,), _BIG, jnp.int32), nkey]), mode="drop")
        gf = gf.at[idx].set(gc * 8 + first, mode="drop")
        return key, avail, gf, seq + jnp.sum(oki), rdir, rdist, empty | goal

    out = jax.lax.while_loop(cond, body, init)
    return out[4], out[5]
