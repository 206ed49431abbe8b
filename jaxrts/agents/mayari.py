"""Mayari, the 2021 MicroRTS competition winner ([M] `mayariBot.mayari`, lib/bots/mayariBot.jar;
spec microrts-bots.md §5.2), as a JAX policy.

Mayari is not an abstraction-layer bot: every cycle it builds a fresh `PlayerAction`, one action
per free unit at most, in the order of its decision phases (`getAction`): `attackNearby`,
`buildBracks`, `buildBase`, `barracksAction`, `basesAction`, `workerAction`, the workers'
`goCombat` (or `freeBlocks`), `goCombat` of heavies, rangeds, lights, then NONE(1) fills in unit
order. Every decision reads what earlier ones left: the cells locked this cycle
(`_locationsTaken`), the resources spent (`_resourcesUsed`), the damage already aimed at each unit
(`_newDmgs`). So each phase here is a loop over its units in unit order carrying that record
(`Cycle`); what can be computed for all candidates of one unit at once is vectorised.

`moveTowards(u, t)` (Java: A* `findPathToAdjacentPosition` under `fullResourceUse()`, then Mayari's
own BFS from t): A* is needed only to say whether it returns a step at all (t not already within
range 1, and reachable); that is a flood fill from u (`pathfinding.reachable`'s rule) done once
per unit for every target. The BFS distance from t to each of u's four neighbours is, by
symmetry, a BFS from that neighbour: four fields per unit give the step towards every candidate
target at once. Java's A* step is used only where its BFS labels no neighbour (beyond `maxDist`
layers), as in Java.

Randomness: `Collections.shuffle` of the four directions in `tryMoveAway` / `moveInDirection`
takes the first valid direction of a uniform permutation, i.e. a uniform choice among the valid
ones, drawn here with `jax.random` from the key. A unit is flagged in `MayariState.random` only
when at least two directions were valid (otherwise the shuffle cannot change the decision); the
test-only `MayariState.override_dir` (-1: off) makes such a branch take the given direction.

The wall-clock budget (`timeRemaining`, read only on maps >= 24 wide with >= 24 units) is treated
as never exhausted: the constant 100 ms of small maps (docs/FIDELITY.md).

Memory between cycles: `_memHarvesters`, the ordered list of remembered harvesters, as a per-slot
insertion rank plus the unit's creation key.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.agents import primitives as P
from jaxrts.agents.pathfinding import astar
from jaxrts.env import rules
from jaxrts.env.batching import batch_max
from jaxrts.env.state import (ATTACK, HARVEST, MOVE, NONE, PRODUCE, RETURN, ActionList,
                              GameParams, GameState)
from jaxrts.env.units import BARRACKS, BASE, HEAVY, LIGHT, RANGED, RESOURCE, WORKER

BIG = jnp.iinfo(jnp.int32).max
MIN = jnp.iinfo(jnp.int32).min
UP, RIGHT, DOWN, LEFT = range(4)
# `_dirs`: the order Mayari tries directions in.
DIRS = (UP, DOWN, LEFT, RIGHT)
# `allPosDist(p, 1)`: (x-1, y), (x, y+1), (x, y-1), (x+1, y).
NEIGH = ((-1, 0, LEFT), (0, 1, DOWN), (0, -1, UP), (1, 0, RIGHT))
DX = jnp.array([0, 1, 0, -1], jnp.int32)
DY = jnp.array([-1, 0, 1, 0], jnp.int32)
NONE_DURATION = 1  # `fillWithNones(gs, player, 1)` and `doNothing`
BASES_CONSIDERED = 8  # buildBracks' candidate sites come from the first 8 own bases
# "Integer.MAX_VALUE" for distance keys of `first_min_ranked`, whose packed key `value * N +
# rank` must stay in int32: larger than any board distance, small enough for N <= 2^16.
FAR = 1 << 14


@struct.dataclass
class MayariState:
    """What Mayari keeps between cycles (`_memHarvesters`: rank + creation key per slot, -1 when
    not remembered), the random flags of the last call and the test-only direction override."""

    mem_rank: jnp.ndarray  # (N,) int32
    mem_key: jnp.ndarray  # (N,) int32
    next_rank: jnp.ndarray  # () int32
    random: jnp.ndarray  # (N,) bool
    override_dir: jnp.ndarray  # (N,) int32
    override_dir2: jnp.ndarray  # (N,) int32: a ranged unit's second random step (below)


def init_mayari_state(params: GameParams) -> MayariState:
    n = params.num_slots
    z = jnp.zeros((n,), jnp.int32)
    return MayariState(mem_rank=z - 1, mem_key=z, next_rank=jnp.zeros((), jnp.int32),
                       random=jnp.zeros((n,), bool), override_dir=z - 1,
                       override_dir2=z - 1)


@struct.dataclass
class Cycle:
    """One `getAction`'s running record: the list so far (per slot: its position in the list,
    -1 if none, and the action), the locked cells, the resources used, the damage aimed at each
    unit, the future barracks and heavies, and the random flags."""

    order: jnp.ndarray
    a_type: jnp.ndarray
    a_dir: jnp.ndarray
    a_ptype: jnp.ndarray
    a_tx: jnp.ndarray
    a_ty: jnp.ndarray
    a_dur: jnp.ndarray
    count: jnp.ndarray
    loc: jnp.ndarray
    used: jnp.ndarray
    newdmg: jnp.ndarray
    fut_brx: jnp.ndarray
    fut_brx_count: jnp.ndarray
    fut_heavies: jnp.ndarray
    random: jnp.ndarray
    # A second entry for the same unit (a ranged unit's `moveInDirection` after a successful
    # `tryMoveAway` in `goCombat`: Java appends both): its list position and direction.
    order2: jnp.ndarray
    dir2: jnp.ndarray

    def add(self, slot, do, atype, adir=0, ptype=0, tx=0, ty=0, dur=0):
        """`_pa.addUnitAction(u, ua)` where `do`."""
        n = self.order.shape[0]
        i = jnp.where(do, slot, n)

        def put(arr, v):
            return arr.at[i].set(jnp.asarray(v, jnp.int32), mode="drop")

        return self.replace(order=put(self.order, self.count), a_type=put(self.a_type, atype),
                            a_dir=put(self.a_dir, adir), a_ptype=put(self.a_ptype, ptype),
                            a_tx=put(self.a_tx, tx), a_ty=put(self.a_ty, ty),
                            a_dur=put(self.a_dur, dur),
                            count=self.count + jnp.asarray(do, jnp.int32))

    def lock(self, cell, do):
        return self.replace(loc=self.loc.at[jnp.where(do, cell, self.loc.shape[0])].set(
            True, mode="drop"))


class G:
    """The per-call constants (Java `init()`'s lists as masks) and the shared queries."""

    def __init__(self, params: GameParams, state: GameState, player, key, bs: MayariState):
        utt = params.utt
        self.params, self.state, self.key, self.bs = params, state, key, bs
        self.n = n = params.num_slots
        self.hp_, self.wp = params.padded_height, params.padded_width
        self.size = self.hp_ * self.wp
        self.w, self.h = params.width.astype(jnp.int32), params.height.astype(jnp.int32)
        self.player = jnp.asarray(player, jnp.int32)
        self.stock = state.player_resources[self.player]
        self.enemy_stock = state.player_resources[1 - self.player]
        self.x, self.y = P.unit_xy(state)
        self.ut = ut = state.unit_type.astype(jnp.int32)
        owner = state.owner.astype(jnp.int32)
        alive = state.alive
        self.alive = alive
        self.res = alive & (ut == RESOURCE)
        self.own = alive & (owner == self.player)
        self.enemy = alive & (owner >= 0) & (owner != self.player)  # `_enemies` (no resources)
        self.ally = self.own  # `_allyUnits`: non-resource, not enemy
        self.can_attack = rules.by_type(utt.can_attack, ut)
        self.enemy_combat = self.enemy & self.can_attack
        self.ally_combat = self.own & self.can_attack
        self.busy0 = state.busy & alive
        self.rank, self.uorder = P.unit_rank(state)
        self.cost = utt.cost
        self.max_damage = rules.by_type(utt.max_damage, ut)
        self.max_hp = rules.by_type(utt.hp, ut)
        self.attack_range = rules.by_type(utt.attack_range, ut)
        self.attack_time = rules.by_type(utt.attack_time, ut)
        self.hp = state.hp.astype(jnp.int32)
        self.carry_res = state.resources.astype(jnp.int32)
        self.cell = P.slot_cells(params, state)
        self.occ = state.occupancy.astype(jnp.int32)
        self.wall = params.terrain.reshape(-1) != 0
        self.pend = P.pending_targets(params, state)
        self.pend_cost = P.reservations(params, state)[1]
        cells = jnp.arange(self.size, dtype=jnp.int32)
        self.cx, self.cy = cells % self.wp, cells // self.wp
        self.onb = (self.cx < self.w) & (self.cy < self.h)
        self.n_enemy_combat = jnp.sum(self.enemy_combat).astype(jnp.int32)
        self.cutoff = jnp.where(self.n_enemy_combat > 24, 12, 24)
        self.max_dist = jnp.where(jnp.sum(alive) > 32, 42, 64)

    # -- small queries --------------------------------------------------------------------------
    def cell_of(self, x, y):
        return rules.flat_cell(self.params, x, y)

    def unit_at(self, x, y):
        return self.occ.at[self.cell_of(x, y)].get(mode="fill", fill_value=-1)

    def wall_at(self, x, y):
        return self.wall.at[self.cell_of(x, y)].get(mode="fill", fill_value=True)

    def inb(self, x, y):
        return (x >= 0) & (x < self.w) & (y >= 0) & (y < self.h)

    def future(self, x, y, d):
        """`futurePos(x, y, dir)`: one step, clamped at the border (other dirs: the cell)."""
        nx = jnp.where(d == RIGHT, jnp.where(x == self.w - 1, x, x + 1),
                       jnp.where(d == LEFT, jnp.where(x == 0, x, x - 1), x))
        ny = jnp.where(d == DOWN, jnp.where(y == self.h - 1, y, y + 1),
                       jnp.where(d == UP, jnp.where(y == 0, y, y - 1), y))
        return nx, ny

    def pos_free(self, c: Cycle, x, y):
        """`posFree(x, y, NoDirection)`: not locked, no unit, not a wall."""
        cell = self.cell_of(x, y)
        return (~c.loc.at[cell].get(mode="fill", fill_value=True)
                & (self.unit_at(x, y) < 0) & ~self.wall_at(x, y))

    def move_allowed(self, ux, uy, d):
        """`gs.isUnitActionAllowed(u, MOVE d)`: on the board, no wall, no unit, and consistent
        with the in-progress reservations."""
        nx, ny = ux + DX[d], uy + DY[d]
        cell = self.cell_of(nx, ny)
        return (self.inb(nx, ny) & ~self.wall_at(nx, ny) & (self.unit_at(nx, ny) < 0)
                & ~self.pend.at[cell].get(mode="fill", fill_value=True))

    def produce_allowed(self, ux, uy, d, cost):
        nx, ny = ux + DX[d], uy + DY[d]
        cell = self.cell_of(nx, ny)
        free = ~self.pend.at[cell].get(mode="fill", fill_value=False)
        return free & P.cost_ok_against(cost, self.pend_cost, self.player, self.stock)

    def busy(self, c: Cycle):
        return self.busy0 | (c.order >= 0)

    def d1(self, slot):
        return jnp.abs(self.x - self.x[slot]) + jnp.abs(self.y - self.y[slot])

    def closest(self, px, py, mask):
        """`closest(pos, units)`: first-min d1 in unit order. `(slot, exists)`."""
        d = jnp.abs(self.x - px) + jnp.abs(self.y - py)
        s, ok, _ = P.first_min_ranked(mask, d, self.rank, self.uorder)
        return s, ok

    def min_distance(self, px, py, mask):
        """`minDistance(p, toPos(units))` (Integer.MAX_VALUE for none)."""
        d = jnp.abs(self.x - px) + jnp.abs(self.y - py)
        return jnp.min(jnp.where(mask, d, BIG))

    def nth_in_order(self, mask, i):
        """The i-th slot of `mask` in unit order."""
        order = P.argsort_valid(self.rank, mask)
        return order[jnp.minimum(i, self.n - 1)]

    # -- flood fills ----------------------------------------------------------------------------
    def astar_blocked(self, c: Cycle):
        """A*'s obstacles under `fullResourceUse()`: `!gs.free` or a locked cell."""
        return self.wall | (self.occ >= 0) | self.pend | c.loc

    def bfs_blocked(self, c: Cycle):
        """Mayari's `isBlocked`: off the board, a wall, a locked cell or any unit."""
        return ~self.onb | self.wall | c.loc | (self.occ >= 0)

    def dilate(self, g):
        g = g.reshape(self.hp_, self.wp)
        up = jnp.pad(g[1:], ((0, 1), (0, 0)))
        down = jnp.pad(g[:-1], ((1, 0), (0, 0)))
        left = jnp.pad(g[:, 1:], ((0, 0), (0, 1)))
        right = jnp.pad(g[:, :-1], ((0, 0), (1, 0)))
        return (g | up | down | left | right).reshape(-1)

    def region(self, blocked, start_cell, active=True):
        """The cells reachable from `start_cell` through unblocked cells (the start included)."""
        open_ = ~blocked & self.onb
        r0 = jnp.zeros((self.size,), bool).at[start_cell].set(jnp.asarray(active, bool),
                                                              mode="drop")

        def cond(cr):
            return cr[1]

        def body(cr):
            r, _ = cr
            r2 = r | (self.dilate(r) & open_)
            return r2, jnp.any(r2 != r)

        return jax.lax.while_loop(cond, body, (r0, jnp.asarray(active, bool)))[0]

    def bfs_fields(self, blocked, sources, active=True):
        """`(K, size)` BFS distances from each source cell (BIG where unreached or blocked;
        a source that is blocked reaches nothing), at most `max_dist` layers."""
        k = sources.shape[0]
        open_ = ~blocked & self.onb
        ok = (sources < self.size) & open_.at[sources].get(mode="fill", fill_value=False)
        ok = ok & jnp.asarray(active, bool)
        dist = jnp.full((k, self.size), BIG, jnp.int32)
        dist = dist.at[jnp.arange(k), jnp.where(ok, sources, self.size)].set(0, mode="drop")
        front = dist == 0
        dil = jax.vmap(self.dilate)

        def cond(c):
            _, front, d = c
            return jnp.any(front) & (d <= self.max_dist)

        def body(c):
            dist, front, d = c
            new = dil(front) & open_[None] & (dist == BIG)
            return jnp.where(new, d, dist), new, d + 1

        return jax.lax.while_loop(cond, body, (dist, front, jnp.int32(1)))[0]

    def separated(self, c: Cycle, slot, active=True):
        """`isSeperated(u, _enemies)`: no enemy reachable by A* (range 1) from `slot`'s unit: the
        flood fill from it (A*'s obstacles now) touches no enemy that is not already adjacent."""
        reg = self.region(self.astar_blocked(c), self.cell[slot], active)
        touch = self.dilate(reg)
        adj = (self.x - self.x[slot]) ** 2 + (self.y - self.y[slot]) ** 2 <= 1
        conn = self.enemy & ~adj & touch[self.cell]
        return ~jnp.any(conn)

    # -- moveTowards for many targets -----------------------------------------------------------
    def move_eval(self, c: Cycle, u, tx, ty, active=True):
        """For unit `u` and K targets `(tx, ty)`: `(ok, dir, needs_astar)` of
        `moveTowards(u, target)` without its effects: ok/dir from the BFS step where Java's BFS
        labels a neighbour; `needs_astar` where A* gives a step but the BFS none (the caller
        falls back to A*)."""
        ux, uy = self.x[u], self.y[u]
        # A* non-null: not already in range 1, and some cell in range 1 of the target reachable.
        reg = self.region(self.astar_blocked(c), self.cell[u], active)
        touch = self.dilate(reg)
        tcell = self.cell_of(tx, ty)
        in_range = (ux - tx) ** 2 + (uy - ty) ** 2 <= 1
        nonnull = ~in_range & touch.at[tcell].get(mode="fill", fill_value=False)
        # BFS fields from u's four neighbours (symmetric to Java's BFS from the target).
        bl = self.bfs_blocked(c)
        nx = jnp.stack([ux + a for a, _, _ in NEIGH])
        ny = jnp.stack([uy + b for _, b, _ in NEIGH])
        ncell = self.cell_of(nx, ny)
        fields = self.bfs_fields(bl, ncell, active)  # (4, size)
        t_open = ~bl.at[tcell].get(mode="fill", fill_value=True)
        # prox_t[n] = 0 if n == t; D_n[t] if t is open; else 1 + min over t's neighbours.
        tcells = jnp.stack([tcell] + [self.cell_of(tx + da, ty + db)
                                      for da, db in ((1, 0), (-1, 0), (0, 1), (0, -1))])
        fpad = jnp.concatenate([fields, jnp.full((4, 1), BIG, jnp.int32)], axis=1)
        vals = fpad[:, tcells]  # (4 neighbours, 5 cells, K)
        direct = jnp.where(t_open, vals[:, 0], BIG)
        via = jnp.min(jnp.where(vals[:, 1:] < BIG, vals[:, 1:] + 1, BIG), axis=1)
        prox = jnp.minimum(direct, via)
        prox = jnp.where((nx[:, None] == tx) & (ny[:, None] == ty), 0, prox)
        prox = jnp.where(prox <= self.max_dist, prox, BIG)
        n_ok = self.inb(nx, ny) & ~self.wall_at(nx, ny) & (self.unit_at(nx, ny) < 0)
        cand_ok = n_ok[:, None] & (prox < BIG)
        eu2 = ((nx[:, None] - tx) ** 2 + (ny[:, None] - ty) ** 2).astype(jnp.float32)
        fit = -1000 * prox - jnp.floor(jnp.sqrt(eu2)).astype(jnp.int32)
        fit = jnp.where(cand_ok, fit, MIN)
        pick = jnp.argmax(fit, axis=0)  # the first best, in allPosDist order
        ndirs = jnp.asarray([d for _, _, d in NEIGH], jnp.int32)
        bdir = jnp.where(jnp.any(cand_ok, axis=0), ndirs[pick], -1)
        has_bfs = bdir >= 0
        ok = nonnull & has_bfs & self.move_ok(c, ux, uy, jnp.maximum(bdir, 0))
        return ok, bdir, nonnull & ~has_bfs

    def move_ok(self, c: Cycle, ux, uy, d):
        """moveTowards' checks of a step: allowed, and its cell not locked."""
        fx, fy = self.future(ux, uy, d)
        locked = c.loc.at[self.cell_of(fx, fy)].get(mode="fill", fill_value=True)
        return self.move_allowed(ux, uy, d) & ~locked

    def astar_dir(self, c: Cycle, u, tx, ty, active):
        d, _ = astar(self.params, self.astar_blocked(c), self.x[u], self.y[u], tx, ty, 1, active)
        return d

    def first_success(self, c: Cycle, u, order, valid, ok, needs, tx, ty, limit):
        """The first candidate (in `order`, among the first `limit`) that is `valid` and either
        `ok` or, through A*, a valid move. Returns `(found, index, dir_from_astar)`."""
        k = order.shape[0]
        pos = jnp.arange(k)
        within = pos < limit
        okk = (valid & ok)[order] & within
        need = (valid & needs)[order] & within

        def cond(s):
            done, i, _, _ = s
            return ~done & (i < k)

        def body(s):
            done, i, found, adir = s
            # next candidate position >= i that is ok or needs A*
            nxt = jnp.argmax((okk | need) & (pos >= i))
            any_ = jnp.any((okk | need) & (pos >= i))
            is_ok = any_ & okk[nxt]
            is_need = any_ & ~okk[nxt] & need[nxt]
            j = order[nxt]
            d = self.astar_dir(c, u, tx[j], ty[j], is_need)
            good = is_need & (d >= 0) & self.move_ok(c, self.x[u], self.y[u], jnp.maximum(d, 0))
            found_now = is_ok | good
            return (found_now | ~any_, nxt + 1, jnp.where(found_now, nxt, found),
                    jnp.where(good, d, adir))

        init = (jnp.asarray(False), jnp.int32(0), jnp.int32(-1), jnp.int32(-1))
        _, _, found, adir = jax.lax.while_loop(cond, body, init)
        return found >= 0, jnp.maximum(found, 0), adir

    def move_towards(self, c: Cycle, u, tx, ty, active):
        """`moveTowards(u, (tx, ty))` for one target, with its effects. `(cycle, success)`."""
        tx1, ty1 = jnp.reshape(tx, (1,)), jnp.reshape(ty, (1,))
        ok, d, need = self.move_eval(c, u, tx1, ty1, active)
        adir = self.astar_dir(c, u, tx, ty, active & need[0])
        d = jnp.where(need[0], adir, d[0])
        good = active & ((ok[0]) | (need[0] & (adir >= 0) & self.move_ok(
            c, self.x[u], self.y[u], jnp.maximum(adir, 0))))
        return self.apply_move(c, u, d, good), good

    def apply_move(self, c: Cycle, u, d, do):
        d = jnp.maximum(d, 0)
        fx, fy = self.future(self.x[u], self.y[u], d)
        c = c.add(u, do, MOVE, adir=d)
        return c.lock(self.cell_of(fx, fy), do)

    def random_step(self, c: Cycle, u, active, toward=None, site=0, second=None):
        """`tryMoveAway(u, u)` (toward None) or `moveInDirection(u, toward-unit)`: a uniformly
        random one among the directions that move away (resp. closer), are `posFree` and
        allowed; flagged random when two or more qualify; `override_dir` replaces the draw."""
        ux, uy = self.x[u], self.y[u]
        if toward is None:
            rx, ry = ux, uy
        else:
            rx, ry = self.x[toward], self.y[toward]
        start = jnp.abs(ux - rx) + jnp.abs(uy - ry)
        valid = []
        for d in range(4):
            fx, fy = self.future(ux, uy, d)
            nd = jnp.abs(fx - rx) + jnp.abs(fy - ry)
            better = (nd > start) if toward is None else (nd < start)
            valid.append(better & self.pos_free(c, fx, fy) & self.move_allowed(ux, uy, d))
        valid = jnp.stack(valid) & active
        nvalid = jnp.sum(valid)
        k = jax.random.fold_in(jax.random.fold_in(self.key, u), site)
        pick = jax.random.categorical(k, jnp.where(valid, 0.0, -jnp.inf))
        if second is None:
            second = jnp.asarray(False)
        ov = jnp.where(second, self.bs.override_dir2[u], self.bs.override_dir[u])
        pick = jnp.where((ov >= 0) & valid[jnp.clip(ov, 0, 3)], ov, pick)
        do = nvalid > 0
        c = self.apply_move(c, u, pick, do & ~second)
        # The unit's second entry (Java appends it; the engine keeps the later one).
        two = do & second
        i = jnp.where(two, u, self.n)
        fx, fy = self.future(ux, uy, pick)
        c = c.replace(order2=c.order2.at[i].set(c.count, mode="drop"),
                      dir2=c.dir2.at[i].set(pick, mode="drop"),
                      count=c.count + two.astype(jnp.int32))
        c = c.lock(self.cell_of(fx, fy), two)
        c = c.replace(random=c.random.at[jnp.where(nvalid >= 2, u, self.n)].set(
            True, mode="drop"))
        return c, do

    # -- produce --------------------------------------------------------------------------------
    def produce(self, c: Cycle, u, d, ptype, active):
        """`produce(u, dir, type)`: `(cycle, success)`."""
        cost = rules.by_type(self.cost, ptype)
        fx, fy = self.future(self.x[u], self.y[u], d)
        ok = (active & ~self.busy(c)[u] & (self.stock - c.used >= cost)
              & self.pos_free(c, fx, fy)
              & self.produce_allowed(self.x[u], self.y[u], d, cost)
              & (d >= 0) & (d < 4))
        c = c.add(u, ok, PRODUCE, adir=d, ptype=ptype)
        cell = self.cell_of(fx, fy)
        c = c.lock(cell, ok)
        is_brx = ok & (ptype == BARRACKS)
        c = c.replace(fut_brx=c.fut_brx.at[jnp.where(is_brx, cell, self.size)].set(
            True, mode="drop"), fut_brx_count=c.fut_brx_count + is_brx.astype(jnp.int32),
            fut_heavies=c.fut_heavies + (ok & (ptype == HEAVY)).astype(jnp.int32),
            used=c.used + jnp.where(ok, cost, 0))
        return c, ok

    def produce_in_order(self, c: Cycle, u, ptype, dirs_key, active):
        """Try `produce` in the directions sorted by `dirs_key` (4,) ascending, ties in `DIRS`
        order; the first success. A failed `produce` changes nothing, so this is the first
        direction that passes `produce`'s per-direction tests, produced once."""
        cost = rules.by_type(self.cost, ptype)
        dirs = jnp.asarray(DIRS, jnp.int32)[jnp.argsort(dirs_key, stable=True)]
        fx, fy = self.future(self.x[u], self.y[u], dirs)
        ok = self.pos_free(c, fx, fy) & self.produce_allowed(self.x[u], self.y[u], dirs, cost)
        d = dirs[jnp.argmax(ok)]
        return self.produce(c, u, d, ptype, active & jnp.any(ok))


def _init_cycle(g: G) -> Cycle:
    """Java `init()`'s per-cycle records: every in-progress PRODUCE (both players) locks its
    cell; mine add their cost and future barracks / heavies; in-progress attacks add the
    attacker's max damage to the unit on the target cell."""
    n, st = g.n, g.state
    t = st.action_type.astype(jnp.int32)
    prod = g.busy0 & (t == PRODUCE) & (g.ut != RESOURCE)
    d = st.action_dir.astype(jnp.int32)
    fx, fy = g.future(g.x, g.y, d)
    pcell = jnp.where(prod, g.cell_of(fx, fy), g.size)
    loc = jnp.zeros((g.size,), bool).at[pcell].set(True, mode="drop")
    ptype = st.action_produce_type.astype(jnp.int32)
    mine = prod & g.own
    used = jnp.sum(jnp.where(mine, rules.by_type(g.cost, ptype), 0)).astype(jnp.int32)
    brx = mine & (ptype == BARRACKS)
    fut_brx = jnp.zeros((g.size,), bool).at[jnp.where(brx, pcell, g.size)].set(True, mode="drop")
    fut_heavies = jnp.sum(mine & (ptype == HEAVY)).astype(jnp.int32)
    att = g.busy0 & (t == ATTACK) & (g.ut != RESOURCE)
    tgt = g.unit_at(st.action_target_x.astype(jnp.int32), st.action_target_y.astype(jnp.int32))
    newdmg = jnp.zeros((n,), jnp.int32).at[jnp.where(att & (tgt >= 0), tgt, n)].add(
        g.max_damage, mode="drop")
    z = jnp.zeros((n,), jnp.int32)
    return Cycle(order=z - 1, a_type=z, a_dir=z, a_ptype=z, a_tx=z, a_ty=z, a_dur=z,
                 count=jnp.zeros((), jnp.int32), loc=loc, used=used, newdmg=newdmg,
                 fut_brx=fut_brx, fut_brx_count=jnp.sum(brx).astype(jnp.int32),
                 fut_heavies=fut_heavies, random=jnp.zeros((n,), bool), order2=z - 1, dir2=z)


def _loop_units(g: G, c: Cycle, mask, fn):
    """`for u in units (unit order): fn(c, u)`, over the slots of `mask`."""
    order = P.argsort_valid(g.rank, mask)
    count = jnp.sum(mask).astype(jnp.int32)

    def body(i, c):
        u = order[jnp.minimum(i, g.n - 1)]
        return fn(c, u, i < count)

    return jax.lax.fori_loop(0, batch_max(count), body, c)


# -- attackNearby -----------------------------------------------------------------------------

def _attack_nearby(g: G, c: Cycle) -> Cycle:
    def one(c, u, active):
        active = active & ~g.busy(c)[u] & g.can_attack[u]
        ux, uy = g.x[u], g.y[u]
        e = g.enemy
        eu2 = (g.x - ux) ** 2 + (g.y - uy) ** 2
        dying = g.hp <= c.newdmg
        far = eu2 > (g.params.utt.attack_range[RANGED] + 3) ** 2
        in_range = eu2 <= g.attack_range[u] ** 2
        # willEscapeAttack: the enemy's MOVE ends within my attack time.
        st = g.state
        moving = g.busy0 & (st.action_type.astype(jnp.int32) == MOVE)
        eta_left = st.action_duration - (st.time - st.action_start)
        escape = moving & (eta_left <= g.attack_time[u])
        succ = in_range & ~escape
        threatened = eu2 <= g.attack_range ** 2
        will_kill = g.max_damage[u] > g.hp
        archer_worker = (g.ut[u] == RANGED) & (g.ut == WORKER)
        score = (1000 * succ + 100 * will_kill + (archer_worker + g.max_damage) * 10
                 + threatened).astype(jnp.int32)
        score = jnp.where(dying | far, MIN, score)
        # futurePos of a moving enemy: its destination (clamped).
        fx, fy = g.future(g.x, g.y, jnp.where(moving, st.action_dir.astype(jnp.int32), -1))
        soon = (fx - ux) ** 2 + (fy - uy) ** 2 <= g.attack_range[u] ** 2
        ok_move, mdir, need = g.move_eval(c, u, g.x, g.y, active & jnp.any(e & threatened & ~succ
                                                                          & ~soon))
        static_ok = succ | soon
        order = _sorted_desc(jnp.where(score == MIN, -1, score), e, g.rank, g.n)
        valid = e & active
        found, idx, adir = g.first_success(
            c, u, order, valid, static_ok | (threatened & ok_move),
            threatened & ~static_ok & need, g.x, g.y, g.cutoff)
        j = order[idx]
        found = found & active
        do_attack = found & succ[j]
        do_wait = found & ~succ[j] & soon[j]
        do_move = found & ~succ[j] & ~soon[j]
        d = jnp.where(adir >= 0, adir, mdir[j])
        c = c.add(u, do_attack, ATTACK, tx=g.x[j], ty=g.y[j])
        c = c.replace(newdmg=c.newdmg.at[jnp.where(do_attack, j, g.n)].add(g.max_hp[u],
                                                                        mode="drop"))
        c = c.add(u, do_wait, NONE, dur=NONE_DURATION)
        return g.apply_move(c, u, d, do_move)

    return _loop_units(g, c, g.ally & g.can_attack & ~g.busy0, one)


def _sorted_desc(score, mask, rank, n):
    """The `mask` slots by descending `score`, ties in unit order (Java's repeated first-max
    with removal, and `Collections.sort`'s stable sort). Scores lie in (-4096, 4096)."""
    return P.argsort_valid((4096 - score) * n + rank, mask)


# -- buildBracks --------------------------------------------------------------------------------

_RING2 = ((0, 0), (-1, 0), (0, 1), (0, -1), (1, 0), (-2, 0), (-1, 1), (-1, -1), (0, 2),
          (0, -2), (1, 1), (1, -1), (2, 0))  # allPosRange(p, 2)


def _worker_scores(g: G, c: Cycle, dx, dy):
    """`buildBarrackWorkerScore(dst, w)` for every slot (MIN where busy)."""
    utt = g.params.utt
    danger = utt.produce_time[BARRACKS] // utt.move_time[WORKER] + \
        utt.produce_time[HEAVY] // utt.move_time[WORKER]
    e, has_e = g.closest(dx, dy, g.enemy)
    ed = jnp.where(has_e, jnp.abs(g.x[e] - dx) + jnp.abs(g.y[e] - dy), BIG)
    ed = jnp.maximum(ed, 1)
    ex, ey = g.x[e], g.y[e]
    wx, wy = g.x, g.y
    not_between = (((wx < dx) & (ex < dx)) | ((wx > dx) & (ex > dx))
                   | ((wy < dy) & (ey < dy)) | ((wy > dy) & (ey > dy)))
    pen = jnp.where(ed < danger, (2 * danger) // ed - jnp.where(~not_between, 3, 0), 0)
    wd = (jnp.abs(wx - dx) + jnp.abs(wy - dy)) // 2
    return jnp.where(g.busy(c), MIN, -pen - wd)


def _block_penalty(g: G, dx, dy, diag):
    """`(int) buildBlockPenalty(p, diag)`: resources and bases around the site, 4 at distance
    1 and 1 at distance 2 (only with `diag`); the 0.2 per wall never adds up to 1 (at most 4
    cells at distance 1)."""
    total = 0
    for a, b in _RING2:
        dist = abs(a) + abs(b)
        if dist == 0 or (dist == 2 and not diag):
            continue
        s = g.unit_at(dx + a, dy + b)
        t = g.ut[jnp.maximum(s, 0)]
        hit = (s >= 0) & ((t == RESOURCE) | (t == BASE))
        total = total + jnp.where(hit, 1 if dist > 1 else 4, 0)
    return total


def _build_barracks(g: G, c: Cycle) -> Cycle:
    bases = g.own & (g.ut == BASE)
    brx = g.own & (g.ut == BARRACKS)
    workers = g.own & (g.ut == WORKER)
    nb = jnp.sum(bases)
    # needNewBarracks
    quarter = g.w // 4
    fb_cells = c.fut_brx
    fbx, fby = g.cx, g.cy
    d_fb = jnp.min(jnp.where(fb_cells[None, :], jnp.abs(fbx[None, :] - g.x[:, None])
                             + jnp.abs(fby[None, :] - g.y[:, None]), BIG), axis=1)
    near_b, has_b = jax.vmap(lambda px, py: g.closest(px, py, brx))(g.x, g.y)
    d_brx = jnp.abs(g.x[near_b] - g.x) + jnp.abs(g.y[near_b] - g.y)
    base_needs = bases & ~(d_fb <= quarter) & ~(has_b & (d_brx < quarter))
    need = ((jnp.sum(brx) + c.fut_brx_count < nb) & jnp.any(base_needs))
    go = ((g.stock - c.used - 1 >= g.cost[BARRACKS]) & need & (nb > 0) & jnp.any(workers))
    # Candidate sites: allPosRange(base, 2) of each base in unit order (first BASES_CONSIDERED).
    border = P.argsort_valid(g.rank, bases)
    kb = min(BASES_CONSIDERED, g.n)
    bslots = border[:kb]
    bvalid = jnp.arange(kb) < nb
    sep_b = jax.vmap(lambda b, a: g.separated(c, b, a))(bslots, go & bvalid)
    sx = jnp.stack([g.x[bslots[i]] + a for i in range(kb) for a, _ in _RING2])
    sy = jnp.stack([g.y[bslots[i]] + b for i in range(kb) for _, b in _RING2])
    svalid = jnp.repeat(bvalid, len(_RING2))

    def site_score(px, py):
        onb = g.inb(px, py) & ~g.wall_at(px, py)
        s = g.unit_at(px, py)
        t = g.ut[jnp.maximum(s, 0)]
        valid = onb & ~((s >= 0) & ((t == BASE) | (t == BARRACKS)))
        b, _ = g.closest(px, py, bases)
        bi = jnp.argmax(bslots == b)
        sep = jnp.where(jnp.any(bslots == b), sep_b[bi], True)  # (beyond the cap)
        sep_score = -_block_penalty(g, px, py, True) * 10
        # deseretScore: base to the nearest barracks / future barracks, halved.
        d_all = jnp.minimum(
            jnp.min(jnp.where(brx, jnp.abs(g.x - g.x[b]) + jnp.abs(g.y - g.y[b]), BIG)),
            jnp.min(jnp.where(fb_cells, jnp.abs(fbx - g.x[b]) + jnp.abs(fby - g.y[b]), BIG)))
        desert = jnp.where(d_all < BIG, d_all // 2, 0)
        ws = jnp.max(jnp.where(workers, _worker_scores(g, c, px, py), MIN))
        normal = 10 * (desert - _block_penalty(g, px, py, False) + ws)
        return jnp.where(valid, jnp.where(sep, sep_score, normal), MIN)

    scores = jax.vmap(site_score)(sx, sy)
    scores = jnp.where(svalid, scores, MIN)
    k = scores.shape[0]
    def attempt(_, carry):
        c, taken, done = carry
        avail = svalid & ~taken
        m = jnp.max(jnp.where(avail, scores, MIN))
        ci = jnp.argmax(avail & (scores == m))
        px, py = sx[ci], sy[ci]
        live = go & ~done & jnp.any(avail) & (m != MIN)
        wsc = jnp.where(workers, _worker_scores(g, c, px, py), MIN)
        wm = jnp.max(jnp.where(workers, wsc, MIN))
        w, _, _ = P.first_min_ranked(workers & (wsc == wm), jnp.zeros_like(wsc), g.rank,
                                     g.uorder)
        live = live & (wm != MIN)
        dist = jnp.abs(g.x[w] - px) + jnp.abs(g.y[w] - py)
        c, moved = g.move_towards(c, w, px, py, live & (dist != 1))
        d = P.neighbour_direction(g.x[w], g.y[w], px, py)
        c, built = g.produce(c, w, jnp.maximum(d, 0), BARRACKS, live & (dist == 1))
        # A success ends buildBracks; so does a MIN site or worker (Java's `break`).
        done = done | moved | built | (go & ~live)
        return c, taken.at[ci].set(True), done

    # At most two sites are tried ("sometimes better to wait to next round").
    c, _, _ = jax.lax.fori_loop(0, 2, attempt, (c, jnp.zeros((k,), bool), ~go))
    return c


# -- buildBase, barracksAction, basesAction -----------------------------------------------------

def _build_base(g: G, c: Cycle) -> Cycle:
    workers = g.own & (g.ut == WORKER)
    bases = g.own & (g.ut == BASE)
    go = (jnp.any(workers) & ~jnp.any(bases) & jnp.any(g.res)
          & (g.stock - c.used >= g.cost[BASE]))
    dres = P.distance_field(g.params, g.state, g.res)[g.cell]
    key = jnp.where(g.busy(c), BIG, jnp.minimum(dres, BIG - 1))
    w, _, _ = P.first_min_ranked(workers, jnp.where(key == BIG, FAR, key), g.rank, g.uorder)
    go = go & ~g.busy(c)[w]
    done = jnp.asarray(False)
    for d in DIRS:
        fx, fy = g.future(g.x[w], g.y[w], d)
        s = g.unit_at(fx, fy)
        t = g.ut[jnp.maximum(s, 0)]
        valid = (g.inb(fx, fy) & ~g.wall_at(fx, fy)
                 & ~((s >= 0) & ((t == BASE) | (t == BARRACKS))))
        c, ok = g.produce(c, w, jnp.int32(d), BASE, go & ~done & valid)
        done = done | ok
    return c


def _enemy_heavies_weak(g: G, c: Cycle):
    st = g.state
    enemy_prod_heavy = jnp.sum(g.busy0 & g.enemy & (st.action_type == PRODUCE)
                               & (st.action_produce_type == HEAVY))
    eh = g.enemy & (g.ut == HEAVY)
    n_eh = jnp.sum(eh)
    eh_hp = jnp.max(jnp.where(eh, g.hp, 0))
    ebases = g.enemy & (g.ut == BASE)
    ew = g.enemy & (g.ut == WORKER)
    dbase = P.distance_field(g.params, g.state, ebases)[g.cell]
    dres = P.distance_field(g.params, g.state, g.res)[g.cell]
    dbase = jnp.where(jnp.any(ebases), dbase, BIG)
    dres = jnp.where(jnp.any(g.res), dres, BIG)
    tot = dbase + jnp.where(g.carry_res > 0, 0, dres)  # int32 wrap, as Java's
    tot_res = g.enemy_stock + jnp.sum(ew & (tot < g.w // 2))
    return ((enemy_prod_heavy == 0) & (n_eh <= 1) & ~((n_eh == 1) & (eh_hp > 3))
            & (tot_res < g.cost[HEAVY]))


def _produce_combat(g: G, c: Cycle, u, ptype, active):
    keys = []
    for d in DIRS:
        fx, fy = g.future(g.x[u], g.y[u], d)
        md = g.min_distance(fx, fy, g.enemy)
        keys.append(md)  # score = -md: ascending md
    return g.produce_in_order(c, u, ptype, jnp.stack(keys), active)


def _barracks_action(g: G, c: Cycle) -> Cycle:
    def one(c, u, active):
        active = active & ~g.busy(c)[u]
        sep = g.separated(c, u, active)
        c, ok = _produce_combat(g, c, u, RANGED, active & sep)
        c, ok2 = _produce_combat(g, c, u, HEAVY, active & ~ok)
        left = active & ~ok & ~ok2
        weak = _enemy_heavies_weak(g, c)
        c, ok3 = _produce_combat(g, c, u, RANGED, left & weak)
        short = ~jnp.any(g.res) & (g.stock - c.used < g.cost[HEAVY])
        c, _ = _produce_combat(g, c, u, RANGED, left & ~ok3 & short)
        return c

    return _loop_units(g, c, g.own & (g.ut == BARRACKS), one)


def _bases_action(g: G, c: Cycle) -> Cycle:
    bases = g.own & (g.ut == BASE)
    workers = g.own & (g.ut == WORKER)
    nbases = jnp.sum(bases).astype(jnp.int32)
    nworkers = jnp.sum(workers).astype(jnp.int32)
    producing = jnp.sum(bases & g.busy0).astype(jnp.int32)
    ew = jnp.sum(g.enemy & (g.ut == WORKER)).astype(jnp.int32)
    eb = jnp.sum(g.enemy & (g.ut == BASE)).astype(jnp.int32)

    def one(carry, u, active):
        c, made = carry
        active = active & ~g.busy(c)[u]
        sep = g.separated(c, u, active & (g.w >= 9) & (g.w <= 16))
        wpb = jnp.where(g.w < 9, 15, jnp.where(
            g.w > 16, 2, jnp.where(sep | (g.state.time > 1000), 2,
                                   jnp.maximum(ew // jnp.maximum(eb, 1), 2))))
        only = ~jnp.any(g.res) & (g.stock - c.used == 1)
        c, _ = g.produce_in_order(c, u, WORKER, jnp.zeros((4,), jnp.int32), active & only)
        skip = (g.w >= 9) & (nworkers + made + producing >= wpb * nbases)
        go = active & ~only & ~skip
        d = _best_worker_dir(g, c, u, nworkers, nbases)
        c, ok = g.produce(c, u, d, WORKER, go)
        c, ok2 = g.produce_in_order(c, u, WORKER, jnp.zeros((4,), jnp.int32), go & ~ok)
        return c, made + (ok | ok2).astype(jnp.int32)

    order = P.argsort_valid(g.rank, bases)

    def body(i, carry):
        u = order[jnp.minimum(i, g.n - 1)]
        return one(carry, u, i < nbases)

    c, _ = jax.lax.fori_loop(0, batch_max(nbases), body, (c, jnp.int32(0)))
    return c


def _best_worker_dir(g: G, c: Cycle, base, nworkers, nbases):
    """`bestBuildWorkerDir(base)`; its `posFree` looks one more step in the same direction."""
    e, has_e = g.closest(g.x[base], g.y[base], g.enemy)
    r, has_r = g.closest(g.x[base], g.y[base], g.res)
    best, bdir = jnp.int32(-BIG), jnp.int32(UP)
    for d in DIRS:
        nx, ny = g.future(g.x[base], g.y[base], d)
        ok = g.inb(nx, ny) & ~g.wall_at(nx, ny) & (g.unit_at(nx, ny) < 0)
        fx, fy = g.future(nx, ny, d)
        ok = ok & g.pos_free(c, fx, fy) & has_e
        toward_enemy = ~has_r | (nworkers >= 2 * nbases)
        score = jnp.where(toward_enemy, -(jnp.abs(nx - g.x[e]) + jnp.abs(ny - g.y[e])),
                          -(jnp.abs(nx - g.x[r]) + jnp.abs(ny - g.y[r])))
        take = ok & (score > best)
        best = jnp.where(take, score, best)
        bdir = jnp.where(take, d, bdir)
    return bdir


# -- workerAction -------------------------------------------------------------------------------

def _harvester_per_base(g: G):
    workers = jnp.sum(g.alive & (g.ut == WORKER) & (g.state.owner >= 0))
    combat = jnp.sum(g.ally_combat) + jnp.sum(g.enemy_combat)
    bases = jnp.sum(g.alive & (g.ut == BASE))
    brx = jnp.sum(g.alive & (g.ut == BARRACKS))
    occ = workers + combat + bases + brx + jnp.sum(g.res)
    area = g.w * g.h
    return jnp.where((g.w <= 12) & (occ > (10 * area) // 29), 1, 2)


def _go_harvesting(g: G, c: Cycle, w, active):
    r, has_r = g.closest(g.x[w], g.y[w], g.res)
    active = active & has_r
    dist = jnp.abs(g.x[w] - g.x[r]) + jnp.abs(g.y[w] - g.y[r])
    adj = dist == 1
    hdir = P.neighbour_direction(g.x[w], g.y[w], g.x[r], g.y[r])
    c = c.add(w, active & adj & ~g.busy(c)[w], HARVEST, adir=jnp.maximum(hdir, 0))
    c, moved = g.move_towards(c, w, g.x[r], g.y[r], active & ~adj)
    c, _ = g.random_step(c, w, active & ~adj & ~moved, site=1)
    return c


def _worker_action(g: G, c: Cycle, bs: MayariState):
    workers = g.own & (g.ut == WORKER)
    bases = g.own & (g.ut == BASE)
    per_base = _harvester_per_base(g)
    n = g.n
    st = g.state
    remembered = (bs.mem_rank >= 0) & st.alive & (st.creation_key == bs.mem_key) & workers
    remembered = remembered & jnp.any(bases)
    mem_order = P.argsort_valid(bs.mem_rank, remembered)
    n_mem = jnp.sum(remembered).astype(jnp.int32)
    ws_mask = workers & ~remembered
    mem_rank, mem_key, next_rank = bs.mem_rank, bs.mem_key, bs.next_rank
    mem_rank = jnp.where(remembered, mem_rank, -1)
    dres = P.distance_field(g.params, st, g.res)[g.cell]

    # One loop for both steps (one `goHarvesting` per iteration): first the remembered
    # harvesters in `_memHarvesters` order (each counts for its closest base), then, from the
    # bases still short of `per_base`, the recruits.
    def cond(s):
        return s[-1]

    def body(s):
        c, i, cnt, has_entry, bsm, wsm, mem_rank, mem_key, next_rank, _ = s
        in_mem = i < n_mem
        h = mem_order[jnp.minimum(i, n - 1)]
        bh, _ = g.closest(g.x[h], g.y[h], bases)
        go_h = in_mem & ~g.busy(c)[h] & (g.carry_res[h] == 0)
        # Entering the recruiting step: drop the bases with enough remembered harvesters.
        bsm = jnp.where(i == n_mem, bases & ~(has_entry & (cnt >= per_base)), bsm)
        dbase = P.distance_field(g.params, st, bsm)[g.cell]
        score = jnp.where(g.busy(c) | (g.carry_res > 0) | ~jnp.any(g.res) | ~jnp.any(bsm),
                          FAR, dres + dbase)
        w, exists, val = P.first_min_ranked(wsm, score, g.rank, g.uorder)
        live = ~in_mem & exists & jnp.any(bsm) & (val < (FAR))
        bw, _ = g.closest(g.x[w], g.y[w], bsm)
        c = _go_harvesting(g, c, jnp.where(in_mem, h, w), go_h | live)
        cnt = cnt.at[jnp.where(in_mem, bh, n)].add(1, mode="drop")
        has_entry = has_entry.at[jnp.where(in_mem, bh, n)].set(True, mode="drop")
        mem_rank = mem_rank.at[jnp.where(live, w, n)].set(next_rank, mode="drop")
        mem_key = mem_key.at[jnp.where(live, w, n)].set(st.creation_key[w], mode="drop")
        next_rank = next_rank + live.astype(jnp.int32)
        wsm = wsm.at[jnp.where(live, w, n)].set(False, mode="drop")
        # The recruit loop puts 1 for a base without an entry and never increments it.
        new_entry = live & ~has_entry[bw]
        has_entry = has_entry.at[jnp.where(new_entry, bw, n)].set(True, mode="drop")
        cnt_b = jnp.where(has_entry[bw], jnp.maximum(cnt[bw], 1), 0)
        bsm = bsm.at[jnp.where(live & (cnt_b >= per_base), bw, n)].set(False, mode="drop")
        i2 = i + 1
        after_mem = bases & ~(has_entry & (cnt >= per_base))
        next_bsm = jnp.where(i2 == n_mem, after_mem, bsm)
        again = (i2 < n_mem) | ((in_mem | live) & jnp.any(next_bsm) & jnp.any(wsm))
        return c, i2, cnt, has_entry, bsm, wsm, mem_rank, mem_key, next_rank, again

    zeros = jnp.zeros((n,), jnp.int32)
    init = (c, jnp.int32(0), zeros, zeros > 0, bases, ws_mask, mem_rank, mem_key, next_rank,
            (n_mem > 0) | (jnp.any(bases) & jnp.any(ws_mask)))
    out = jax.lax.while_loop(cond, body, init)
    c, mem_rank, mem_key, next_rank = out[0], out[6], out[7], out[8]
    # Carrying workers return (no base: the rest of this step is abandoned).
    has_base = jnp.any(bases)

    def ret(c, u, active):
        active = active & has_base & ~g.busy(c)[u] & (g.carry_res[u] > 0)
        b, _ = g.closest(g.x[u], g.y[u], bases)
        dist = jnp.abs(g.x[u] - g.x[b]) + jnp.abs(g.y[u] - g.y[b])
        rdir = P.neighbour_direction(g.x[u], g.y[u], g.x[b], g.y[b])
        c = c.add(u, active & (dist <= 1) & (rdir >= 0), RETURN, adir=jnp.maximum(rdir, 0))
        c, _ = g.move_towards(c, u, g.x[b], g.y[b], active & (dist > 1))
        return c

    c = _loop_units(g, c, workers, ret)
    bs = bs.replace(mem_rank=mem_rank, mem_key=mem_key, next_rank=next_rank)
    return c, bs


# -- goCombat, freeBlocks -----------------------------------------------------------------------

def _over_powering(g: G):
    power = jnp.sum(jnp.where(g.ally_combat, g.max_damage, 0))
    epower = jnp.sum(jnp.where(g.enemy_combat, g.max_damage, 0))
    return power - epower > 0  # (int) 1.2 == 1


def _go_combat(g: G, c: Cycle, workers_attack) -> Cycle:
    """`goCombat(workers)` (if `workers_attack`, else `freeBlocks(workers)`), then `goCombat`
    of heavies, rangeds and lights: one loop over those units in (phase, unit order)."""
    st = g.state
    moving = g.busy0 & (st.action_type.astype(jnp.int32) == MOVE)
    fx, fy = g.future(g.x, g.y, jnp.where(moving, st.action_dir.astype(jnp.int32), -1))
    n_enemy = jnp.sum(g.enemy).astype(jnp.int32)
    wide16 = g.w >= 16
    phase = jnp.select([g.ut == WORKER, g.ut == HEAVY, g.ut == RANGED, g.ut == LIGHT],
                       [0, 1, 2, 3], 4)
    units = g.own & (phase < 4)
    over = _over_powering(g)

    def one(c, u, active):
        active = active & ~g.busy(c)[u]
        free_blocks = active & (phase[u] == 0) & ~jnp.asarray(workers_attack, bool)
        active = active & ~free_blocks & g.can_attack[u]
        score = -(jnp.abs(g.x - g.x[u]) + jnp.abs(g.y - g.y[u]))
        score = score + jnp.where((g.ut[u] == RANGED) & (g.ut == RANGED) & (g.w > 9), 2, 0)
        score = score + jnp.where(wide16 & ((g.ut[u] == HEAVY) | (g.ut[u] == RANGED))
                                  & (g.ut == BARRACKS), g.w, 0)
        order = _sorted_desc(score, g.enemy, g.rank, g.n)
        ok, mdir, need = g.move_eval(c, u, fx, fy, active)
        found, idx, adir = g.first_success(c, u, order, g.enemy & active, ok, need, fx, fy,
                                           g.cutoff)
        j = order[idx]
        found = found & active
        d = jnp.where(adir >= 0, adir, mdir[j])
        c = g.apply_move(c, u, d, found)
        # Every candidate failed (none left untried): a ranged unit steps.
        fallback = active & ~found & (n_enemy <= g.cutoff) & (g.ut[u] == RANGED) & (n_enemy > 0)
        e0 = order[0]
        # freeBlocks: a free worker with a unit next to it steps at random.
        near = jnp.asarray(False)
        for a, b, _ in NEIGH:
            near = near | (g.unit_at(g.x[u] + a, g.y[u] + b) >= 0)
        c, stepped = g.random_step(c, u, (fallback & over) | (free_blocks & near), site=2)
        # moveInDirection runs after tryMoveAway whatever its outcome (a second entry when
        # the first succeeded).
        c, _ = g.random_step(c, u, fallback, toward=e0, site=3, second=stepped & fallback)
        return c

    order = P.argsort_valid(phase * g.n + g.rank, units)
    count = jnp.sum(units).astype(jnp.int32)

    def body(i, c):
        u = order[jnp.minimum(i, g.n - 1)]
        return one(c, u, i < count)

    return jax.lax.fori_loop(0, batch_max(count), body, c)


def _should_workers_attack(g: G, c: Cycle):
    return (g.w <= 12) | (_enemy_heavies_weak(g, c) & ~jnp.any(g.enemy & (g.ut == RANGED))
                          & ~jnp.any(g.own & (g.ut == HEAVY)) & (c.fut_heavies == 0)
                          & ~jnp.any(g.own & (g.ut == RANGED)))


# -- getAction ------------------------------------------------------------------------------------

def mayari_policy(key, params: GameParams, state: GameState, bs: MayariState, player):
    """One `mayari.getAction(player, gs)`: `(ActionList, MayariState)`."""
    if key is None:
        key = jax.random.PRNGKey(0)
    g = G(params, state, player, key, bs)
    c = _init_cycle(g)
    own_bases = jnp.any(g.own & (g.ut == BASE))
    bs = bs.replace(mem_rank=jnp.where(own_bases, bs.mem_rank, -1))
    c = _attack_nearby(g, c)
    c = _build_barracks(g, c)
    c = _build_base(g, c)
    c = _barracks_action(g, c)
    c = _bases_action(g, c)
    c, bs = _worker_action(g, c, bs)
    c = _go_combat(g, c, _should_workers_attack(g, c))
    return _to_list(g, c), bs.replace(random=c.random)


def _to_list(g: G, c: Cycle) -> ActionList:
    """The list in the order the entries were added, then the NONE(1) fills in unit order."""
    n = g.n
    listed = c.order >= 0
    fill = g.own & ~g.busy0 & ~listed
    second = c.order2 >= 0
    key = jnp.concatenate([jnp.where(listed, c.order, 2 * n + g.rank), c.order2])
    used = jnp.concatenate([listed | fill, second])
    idx = P.argsort_valid(key, used)[:n]
    u = used[idx]
    is2 = idx >= n
    slots = jnp.where(is2, idx - n, idx)
    f = fill[slots] & ~is2

    def field(arr, fill_v=0, second_v=0):
        v = jnp.where(is2, second_v, arr[slots])
        return jnp.where(u & ~f, v, jnp.where(u & f, fill_v, 0)).astype(jnp.int32)

    return ActionList(unit=jnp.where(u, slots, -1), action_type=field(c.a_type, NONE, MOVE),
                      direction=field(c.a_dir, 0, c.dir2[slots]), produce_type=field(c.a_ptype),
                      target_x=field(c.a_tx), target_y=field(c.a_ty),
                      duration=field(c.a_dur, NONE_DURATION))


mayari_policy.init_bot_state = init_mayari_state
