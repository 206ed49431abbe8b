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
    heur = jnp.abs(cx - tx) + jnp.abs(cy - ty)
    stride = size + 1  # > any insertion counter
    start = sy * wp + sx
    key = jnp.full((size,), _BIG, jnp.int32).at[start].set(heur[start] * stride)
    added = jnp.zeros((size,), bool).at[start].set(True)
    g = jnp.zeros((size,), jnp.int32)
    first = jnp.full((size,), -1, jnp.int8)
    done = ~jnp.asarray(active, bool)
    init = (key, added, g, first, jnp.int32(1), jnp.int32(-1), jnp.int32(-1), done)

    def cond(c):
        return ~c[-1]

    def body(c):
        key, added, g, first, seq, rdir, rdist, done = c
        cur = jnp.argmin(key).astype(jnp.int32)
        empty = key[cur] == _BIG
        x, y = cur % wp, cur // wp
        goal = (x - tx) * (x - tx) + (y - ty) * (y - ty) <= rng * rng
        found = ~empty & goal
        rdir = jnp.where(found, first[cur].astype(jnp.int32), rdir)
        rdist = jnp.where(found, g[cur], rdist)
        expand = ~empty & ~goal
        key = key.at[cur].set(_BIG)
        gc = g[cur] + 1
        fc = first[cur]
        for d in range(4):
            nx, ny = x + DIR_DX[d], y + DIR_DY[d]
            inside = (nx >= 0) & (nx < w) & (ny >= 0) & (ny < h)
            nc = jnp.where(inside, ny * wp + nx, 0)
            ok = expand & inside & ~added[nc] & ~blocked[nc]
            idx = jnp.where(ok, nc, size)
            added = added.at[idx].set(True, mode="drop")
            g = g.at[idx].set(gc, mode="drop")
            key = key.at[idx].set((gc + heur[nc]) * stride - seq, mode="drop")
            first = first.at[idx].set(jnp.where(cur == start, jnp.int8(d), fc), mode="drop")
            seq = seq + ok.astype(jnp.int32)
        return key, added, g, first, seq, rdir, rdist, empty | goal

    out = jax.lax.while_loop(cond, body, init)
    return out[5], out[6]
