"""SimpleEconomyRush and EconomyRush of gym-microrts 0.6.0 ([J] `ai/abstraction/SimpleEconomyRush`,
`ai/abstraction/EconomyRush`; spec microrts-bots.md §3.7).

Both are abstraction-layer bots (the table and `translateActions` of `abstraction.py`, the
behaviours of `rush.Ctx`); `getAction` runs, in this order, the free bases, the free barracks,
all Worker-type workers (busy ones included), then the free military units, and translates.

* Bases train a Worker while own Workers < 3 x own Bases (Simple) or < 4 + own Bases (Economy).
* Barracks count Lights, Rangeds and Heavies **of both players** (Java tests the owner on the
  barracks, not on the counted unit; kept): the first missing type is trained; when all three
  exist, Java draws `r.nextInt(3)` (instance `java.util.Random`) and trains Light / Ranged /
  Heavy. Simple draws on every such call; Economy only when stock >= Base cost and then trains
  only if stock >= Base cost + the unit's cost.
* Workers: LightRush's builder logic (a Base if none, a Barracks if none, against a
  `resourcesUsed` counter) and everyone else harvests; Economy starts the counter at the
  in-progress produce reservations (`gs.getResourceUsage().getResourcesUsed(player)`), carries
  it over from the bases' and barracks' trains, and once a barracks exists sends the next
  worker to build a Base around (x-1, y-1) of the first "other" resource: resources outside the
  10-cell square around every own Base, ordered by Manhattan distance to the first own Base.
* Military units attack the closest enemy.

Randomness: the draw is `jax.random.randint(fold_in(key, slot), 0, 3)` (the distribution of
Java's `nextInt(3)`, as `random_bots` ports its bots' draws; Java's generator is not emulated).
`EconState.random` flags, per slot, the barracks whose order this cycle came from a draw whose
outcome changes the order; `EconState.forced` (test-only, -1 = off) makes a barracks' draw a
given value, so a test can feed Java's draws and compare whole cycles exactly.

One order of Java's is not reproduced: within one distance from the first Base, Java takes the
"other" resources in `HashSet` order (unit ID modulo the set's capacity); here ties go to unit
order (docs/FIDELITY.md).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.agents import primitives as P
from jaxrts.agents.abstraction import (AA_BUILD, AA_TRAIN, BotState, Orders, apply_orders,
                                       init_bot_state, translate)
from jaxrts.agents.rush import MELEE_RUSH, Ctx, melee_orders
from jaxrts.env import rules
from jaxrts.env.batching import batch_max
from jaxrts.env.state import GameParams, GameState
from jaxrts.env.units import BARRACKS, BASE, HEAVY, LIGHT, RANGED, RESOURCE, WORKER

# `nextInt(3)`'s outcomes, in Java's `switch` order.
DRAW_TYPES = (LIGHT, RANGED, HEAVY)
# `getUnitsAround(base.x, base.y, 10)`: the square of Chebyshev radius 10 ("my" resources).
OWN_RESOURCE_RADIUS = 10


@struct.dataclass
class EconState:
    """The abstraction layer's table plus the per-slot random-branch flag of the last call and
    the test-only forced draw (-1: draw from the key)."""

    table: BotState
    random: jnp.ndarray  # (N,) bool
    forced: jnp.ndarray  # (N,) int32


def init_econ_state(params: GameParams) -> EconState:
    n = params.num_slots
    return EconState(table=init_bot_state(params), random=jnp.zeros((n,), bool),
                     forced=jnp.full((n,), -1, jnp.int32))


def _draw(key, forced, slot):
    """Java's `r.nextInt(3)` for the barracks in `slot`: uniform, unless forced."""
    d = jax.random.randint(jax.random.fold_in(key, slot), (), 0, 3)
    f = forced[slot]
    return jnp.where(f >= 0, f, d).astype(jnp.int32)


def _producer_orders(ctx: Ctx, key, forced, economy: bool):
    """The bases' and barracks' loops (unit order, bases first), sequential because Economy's
    `resourcesUsed` grows with each train. Returns `(orders, used, random flags)`."""
    n, ut, own, free = ctx.n, ctx.ut, ctx.own, ctx.free
    cost = ctx.cost
    stock = ctx.stock
    alive = ctx.state.alive
    n_workers = ctx.count(own & (ut == WORKER))
    n_bases = ctx.count(own & (ut == BASE))
    # Both players' units: Java's owner test reads the barracks (§3.7).
    n_light = ctx.count(alive & (ut == LIGHT))
    n_ranged = ctx.count(alive & (ut == RANGED))
    n_heavy = ctx.count(alive & (ut == HEAVY))
    all_three = (n_light > 0) & (n_ranged > 0) & (n_heavy > 0)
    if economy:
        used0 = P.reservations(ctx.params, ctx.state)[1][ctx.player]
        worker_limit = 4 + n_bases
    else:
        used0 = jnp.int32(0)
        worker_limit = 3 * n_bases
    bases = own & free & (ut == BASE)
    barracks = own & free & (ut == BARRACKS)
    producers = bases | barracks
    order = P.argsort_valid(barracks.astype(jnp.int32) * n + ctx.unit_rank, producers)
    count = ctx.count(producers)
    c_w, c_base = cost[WORKER], cost[BASE]
    c_l, c_r, c_h = cost[LIGHT], cost[RANGED], cost[HEAVY]
    draw_cost = jnp.stack([c_l, c_r, c_h])
    draw_type = jnp.asarray(DRAW_TYPES, jnp.int32)

    def body(i, carry):
        used, utype, random = carry
        s = order[jnp.minimum(i, n - 1)]
        active = i < count
        is_base = ut[s] == BASE
        # baseBehavior
        need = c_w + used if economy else c_w
        base_train = is_base & (n_workers < worker_limit) & (stock >= need)
        # barracksBehavior: the first missing type ...
        u = used if economy else 0
        t_first = jnp.select([(n_light == 0) & (stock >= c_l + u),
                              (n_ranged == 0) & (stock >= c_r + u),
                              (n_heavy == 0) & (stock >= c_h + u)], [LIGHT, RANGED, HEAVY], -1)
        # ... or, with all three present, a drawn one.
        drawing = all_three & ((stock >= c_base) if economy else True)
        floor = c_base if economy else 0
        affordable = stock >= floor + draw_cost  # (3,): the outcomes that train something
        d = _draw(key, forced, s)
        t_draw = jnp.where(drawing & affordable[d], draw_type[d], -1)
        t_barracks = jnp.where(all_three, t_draw, t_first)
        t = jnp.where(is_base, jnp.where(base_train, WORKER, -1), t_barracks)
        t = jnp.where(active, t, -1)
        used = used + jnp.where(t >= 0, rules.by_type(cost, jnp.maximum(t, 0)), 0)
        idx = jnp.where(t >= 0, s, n)
        utype = utype.at[idx].set(t, mode="drop")
        is_random = active & ~is_base & all_three & drawing & jnp.any(affordable)
        random = random.at[jnp.where(is_random, s, n)].set(True, mode="drop")
        return used, utype, random

    utype0 = jnp.full((n,), -1, jnp.int32)
    used, utype, random = jax.lax.fori_loop(
        0, batch_max(count), body, (used0, utype0, jnp.zeros((n,), bool)))
    orders = Orders.empty(n)
    train = utype >= 0
    orders = orders.add(train & bases, 0, AA_TRAIN, utype=utype)
    orders = orders.add(train & barracks, 1, AA_TRAIN, utype=utype)
    return orders, used, random


def _other_resource(ctx: Ctx):
    """EconomyRush `otherResourcePoint(p, pgs).get(0)`: the first resource outside the 10-cell
    square of every own Base, nearest (d1) to the first own Base in unit order (unit order
    within a distance; Java: HashSet order, see the module doc). Returns `(slot, exists)`."""
    x, y = P.unit_xy(ctx.state)
    own_base = ctx.own & (ctx.ut == BASE)
    res = ctx.state.alive & (ctx.ut == RESOURCE)
    near = jnp.any(own_base[None, :] & (jnp.abs(x[:, None] - x[None, :]) <= OWN_RESOURCE_RADIUS)
                   & (jnp.abs(y[:, None] - y[None, :]) <= OWN_RESOURCE_RADIUS), axis=1)
    other = res & ~near
    first_base = jnp.argmin(jnp.where(own_base, ctx.unit_rank, ctx.n)).astype(jnp.int32)
    d = jnp.abs(x - x[first_base]) + jnp.abs(y - y[first_base])
    d = jnp.where(jnp.any(own_base), d, 0)
    slot, exists, _ = P.first_min_ranked(other, d, ctx.unit_rank, ctx.order)
    return slot, exists


def economy_orders(ctx: Ctx, key, forced, economy: bool):
    """One `getAction`'s abstract orders (module doc) and the random flags."""
    n, ut, own, free = ctx.n, ctx.ut, ctx.own, ctx.free
    state, cost, stock = ctx.state, ctx.cost, ctx.stock
    orders, used, random = _producer_orders(ctx, key, forced, economy)
    if not economy:
        used = jnp.int32(0)  # SimpleEconomyRush's workersBehavior starts its own counter
    workers = own & (ut == WORKER)
    wrank = ctx.rank(workers)
    nworkers = ctx.count(workers)
    nbases = ctx.count(own & (ut == BASE))
    nbarracks = ctx.count(own & (ut == BARRACKS))
    reserved = jnp.zeros(state.occupancy.shape, bool)

    def nth(k):
        hit = workers & (wrank == k)
        return jnp.argmax(hit).astype(jnp.int32)

    build_base = (nbases == 0) & (nworkers > 0) & (stock >= cost[BASE] + used)
    used = used + jnp.where(build_base, cost[BASE], 0)
    orders, reserved = ctx.build_if_not_already(orders, nth(0), build_base, BASE, reserved, 2)
    taken = build_base.astype(jnp.int32)
    build_barracks = ((nbarracks == 0) & (nworkers > taken)
                      & (stock >= cost[BARRACKS] + used))
    used = used + jnp.where(build_barracks, cost[BARRACKS], 0)
    orders, reserved = ctx.build_if_not_already(orders, nth(taken), build_barracks, BARRACKS,
                                                reserved, 2)
    taken = taken + build_barracks.astype(jnp.int32)
    if economy:
        res, has_other = _other_resource(ctx)
        expand = ((nbarracks != 0) & has_other & (nworkers > taken)
                  & (stock >= cost[BASE] + used))
        orders, reserved = _build_around(ctx, orders, nth(taken), expand, reserved,
                                         state.x[res].astype(jnp.int32) - 1,
                                         state.y[res].astype(jnp.int32) - 1)
        taken = taken + expand.astype(jnp.int32)
    orders = ctx.harvest_orders(orders, workers & (wrank >= taken), 2)
    military = own & free & ctx.can_attack & ~ctx.can_harvest
    orders = melee_orders(ctx, orders, military, 3, MELEE_RUSH)
    return orders, random


def _build_around(ctx: Ctx, orders, slot, do, reserved, dx, dy):
    """`buildIfNotAlreadyBuilding(u, Base, dx, dy, reserved)` around a given point (the ring
    search of `findBuildingPosition` centred on (dx, dy), not on the worker)."""
    bs = ctx.bs
    already = ((bs.seq[slot] >= 0) & (bs.unit_key[slot] == ctx.ckey[slot])
               & (bs.kind[slot] == AA_BUILD) & (bs.utype[slot] == BASE))
    go = do & ~already
    bx, by = P.find_building_position(ctx.params, ctx.state, dx, dy, reserved)
    mask = (jnp.arange(ctx.n) == slot) & go
    orders = orders.add(mask, 2, AA_BUILD, tx=bx, ty=by, utype=BASE)
    cell = rules.flat_cell(ctx.params, bx, by)
    reserved = reserved.at[jnp.where(go, cell, reserved.shape[0])].set(True, mode="drop")
    return orders, reserved


def economy_policy(economy: bool, key, params: GameParams, state: GameState, es: EconState,
                   player):
    """One `getAction(player, gs)` of SimpleEconomyRush (`economy` False) or EconomyRush."""
    if key is None:
        key = jax.random.PRNGKey(0)
    ctx = Ctx(params, state, es.table, player)
    orders, random = economy_orders(ctx, key, es.forced, economy)
    table = apply_orders(state, es.table, orders, ctx.unit_rank)
    actions, table = translate(params, state, table, player, ctx.unit_rank)
    return actions, es.replace(table=table, random=random)


simple_economy_rush = functools.partial(economy_policy, False)
economy_rush = functools.partial(economy_policy, True)
# The runner and the trainer build each bot's memory with its own initialiser.
simple_economy_rush.init_bot_state = init_econ_state
economy_rush.init_bot_state = init_econ_state
