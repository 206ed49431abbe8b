"""The rush bots of gym-microrts 0.6.0 ([J], spec microrts-bots.md §3.2, §3.3, §3.6):
WorkerRush, WorkerRushPlusPlus, LightRush, HeavyRush, RangedRush.

Each `getAction` runs its behaviour loops (bases, barracks, military units, workers; each over the
unit list), which only (re)assign abstract actions, then `translateActions`. The loops are
vectorised over slots: every unit gets at most one order per call, so an order is a row of
`abstraction.Orders` and the loop it came from is its `phase` (which decides where a new entry
goes in the table). The defense variants (`defense.py`) reuse these programs with another
`meleeUnitBehavior`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.agents import primitives as P
from jaxrts.agents.abstraction import (AA_ATTACK, AA_BUILD, AA_HARVEST, AA_TRAIN, Orders,
                                       apply_orders, fill_only_actions, translate)
from jaxrts.env import rules
from jaxrts.env.state import GameParams, GameState
from jaxrts.env.units import BARRACKS, BASE, HEAVY, LIGHT, RANGED, RESOURCE, WORKER


class Ctx:
    """The unit masks and nearest-unit queries every behaviour reads (one bot call)."""

    def __init__(self, params: GameParams, state: GameState, bs, player):
        utt = params.utt
        self.params, self.state, self.bs = params, state, bs
        self.n = params.num_slots
        self.player = jnp.asarray(player, jnp.int32)
        self.stock = state.player_resources[self.player]
        self.ut = state.unit_type.astype(jnp.int32)
        owner = state.owner.astype(jnp.int32)
        self.own = state.alive & (owner == self.player)
        self.free = ~state.busy
        self.enemy = state.alive & (owner >= 0) & (owner != self.player)
        self.can_attack = rules.by_type(utt.can_attack, self.ut)
        self.can_harvest = rules.by_type(utt.can_harvest, self.ut)
        self.cost = utt.cost
        self.ckey = state.creation_key
        self.unit_rank, self.order = P.unit_rank(state)
        near = functools.partial(P.nearest_unit, params, state, rank=self.unit_rank,
                                 order=self.order)
        self.closest_enemy, self.has_enemy, self.enemy_dist = near(self.enemy)
        self.closest_res, self.has_res, _ = near(state.alive & (self.ut == RESOURCE))
        stockpile = self.own & rules.by_type(utt.is_stockpile, self.ut)
        self.closest_base, self.has_base, _ = near(stockpile)

    def d1_to(self, slot):
        """Manhattan distance from every slot to the unit in `slot`."""
        x, y = P.unit_xy(self.state)
        return jnp.abs(x - x[slot]) + jnp.abs(y - y[slot])

    def count(self, mask):
        return jnp.sum(mask).astype(jnp.int32)

    def rank(self, mask):
        """Each slot's position among `mask` in unit order (meaningful where `mask`)."""
        return P.rank_within(mask, self.order)

    def harvest_orders(self, orders: Orders, mask, phase) -> Orders:
        """The rush family's harvest assignment (§3.0): nearest resource and nearest own base from
        the unit's current cell; re-assigned unless the entry is already that exact pair."""
        bs, ckey = self.bs, self.ckey
        res, base = self.closest_res, self.closest_base
        same = ((bs.seq >= 0) & (bs.unit_key == ckey) & (bs.kind == AA_HARVEST)
                & (bs.target == res) & (bs.target_key == ckey[res])
                & (bs.base == base) & (bs.base_key == ckey[base]))
        do = mask & self.has_res & self.has_base & ~same
        return orders.add(do, phase, AA_HARVEST, target=res, base=base)

    def build_if_not_already(self, orders: Orders, slot, do, btype, reserved, phase):
        """`buildIfNotAlreadyBuilding(u, type, u.x, u.y, reserved)` for one unit `slot` where
        `do`: nothing if its entry is already a Build of `btype`; otherwise a Build at the ring
        search's first free cell around the unit, whose cell joins `reserved`."""
        bs, state = self.bs, self.state
        already = ((bs.seq[slot] >= 0) & (bs.unit_key[slot] == self.ckey[slot])
                   & (bs.kind[slot] == AA_BUILD) & (bs.utype[slot] == btype))
        go = do & ~already
        bx, by = P.find_building_position(self.params, state, state.x[slot].astype(jnp.int32),
                                          state.y[slot].astype(jnp.int32), reserved)
        mask = (jnp.arange(self.n) == slot) & go
        orders = orders.add(mask, phase, AA_BUILD, tx=bx, ty=by, utype=btype)
        cell = rules.flat_cell(self.params, bx, by)
        reserved = reserved.at[jnp.where(go, cell, reserved.shape[0])].set(True, mode="drop")
        return orders, reserved


MELEE_RUSH, MELEE_DEFENSE, MELEE_CLEAR = range(3)


def melee_orders(ctx: Ctx, orders: Orders, mask, phase, mode) -> Orders:
    """`meleeUnitBehavior` for the units in `mask`, by `mode` (traced int):

    - MELEE_RUSH (rush bots): attack the closest enemy (d1, unit order); with no enemy the old
      order is kept;
    - MELEE_DEFENSE (WorkerDefense, *Defense, §3.4): attack it only if it is closer than H/2 or
      the unit is closer than H/2 to the last own Base in unit order (0 if none); otherwise
      `attack(null)`, which clears the unit's order;
    - MELEE_CLEAR (WorkerRushPlusPlus): like the rush rule, `attack(null)` with no enemy.
    """
    half = ctx.params.height // 2
    base = ctx.own & (ctx.ut == BASE)
    # The last own Base in unit order.
    last_base = jnp.argmax(jnp.where(base, ctx.ckey, -1)).astype(jnp.int32)
    mybase = jnp.where(jnp.any(base), ctx.d1_to(last_base), 0)
    near = (ctx.enemy_dist < half) | (mybase < half)
    attack = ctx.has_enemy & jnp.where(mode == MELEE_DEFENSE, near, True)
    clear = jnp.where(mode == MELEE_RUSH, False, ~attack)
    orders = orders.add(mask & attack, phase, AA_ATTACK, target=ctx.closest_enemy)
    return orders.add(mask & clear, phase, AA_ATTACK, target=-1)


def _nth(mask, rank, k):
    """The slot with `rank == k` among `mask` (0 if none) and whether it exists."""
    hit = mask & (rank == k)
    return jnp.argmax(hit).astype(jnp.int32), jnp.any(hit)


def worker_rush_orders(ctx: Ctx, melee, plusplus):
    """WorkerRush (§3.2): bases train workers whenever stock allows; one worker harvests; every
    other worker (busy ones too: the order waits) and every military unit fights. With
    `plusplus` (traced bool), WorkerRushPlusPlus (§3.6): the base is built and the harvester
    kept only while its `resourse` flag holds; a harvester that finds no resource while stock
    is 0 and no other worker is left goes to fight and clears the flag for good. Returns
    `(orders, new flag)`."""
    ut, own, free = ctx.ut, ctx.own, ctx.free
    orders = Orders.empty(ctx.n)
    bases = own & (ut == BASE) & free
    orders = orders.add(bases & (ctx.stock >= ctx.cost[WORKER]), 0, AA_TRAIN, utype=WORKER)
    military = own & free & ctx.can_attack & ~ctx.can_harvest
    orders = melee_orders(ctx, orders, military, 1, melee)
    workers = own & ctx.can_harvest
    wrank = ctx.rank(workers)
    nworkers = ctx.count(workers)
    nbases = ctx.count(own & (ut == BASE))
    resourse = ctx.bs.flag | ~plusplus
    build = (nbases == 0) & (nworkers > 0) & resourse & (ctx.stock >= ctx.cost[BASE])
    w0, _ = _nth(workers, wrank, 0)
    reserved = jnp.zeros(ctx.state.occupancy.shape, bool)
    orders, _ = ctx.build_if_not_already(orders, w0, build, BASE, reserved, 2)
    hrank = build.astype(jnp.int32)
    h_slot, h_exists = _nth(workers, wrank, hrank)
    has_harvester = h_exists & resourse
    harvester = workers & (wrank == hrank) & has_harvester
    orders = ctx.harvest_orders(orders, harvester, 2)
    give_up = (plusplus & has_harvester & ~ctx.has_res[h_slot] & (ctx.stock == 0)
               & (nworkers == hrank + 1))
    fighters = workers & ((wrank > hrank) | ~has_harvester | (harvester & give_up))
    fighters = fighters & (~build | (wrank > 0))
    orders = melee_orders(ctx, orders, fighters, 2, melee)
    return orders, ctx.bs.flag & ~give_up


def unit_rush_orders(ctx: Ctx, unit_type, melee):
    """LightRush / HeavyRush / RangedRush (§3.3; `unit_type` traced): the base keeps one worker
    alive, the barracks trains `unit_type` whenever stock allows, military units fight, workers
    build a base (if none) and a barracks (if none) and all others harvest."""
    ut, own, free = ctx.ut, ctx.own, ctx.free
    state = ctx.state
    orders = Orders.empty(ctx.n)
    workers = own & ctx.can_harvest
    nworkers = ctx.count(workers)
    n_worker_type = ctx.count(own & (ut == WORKER))
    bases = own & (ut == BASE) & free
    orders = orders.add(bases & (n_worker_type < 1) & (ctx.stock >= ctx.cost[WORKER]), 0,
                        AA_TRAIN, utype=WORKER)
    barracks = own & (ut == BARRACKS) & free
    unit_cost = rules.by_type(ctx.cost, unit_type)
    orders = orders.add(barracks & (ctx.stock >= unit_cost), 1, AA_TRAIN, utype=unit_type)
    military = own & free & ctx.can_attack & ~ctx.can_harvest
    orders = melee_orders(ctx, orders, military, 2, melee)
    wrank = ctx.rank(workers)
    nbases = ctx.count(own & (ut == BASE))
    nbarracks = ctx.count(own & (ut == BARRACKS))
    reserved = jnp.zeros(state.occupancy.shape, bool)
    build_base = (nbases == 0) & (nworkers > 0) & (ctx.stock >= ctx.cost[BASE])
    used = jnp.where(build_base, ctx.cost[BASE], 0)
    w0, _ = _nth(workers, wrank, 0)
    orders, reserved = ctx.build_if_not_already(orders, w0, build_base, BASE, reserved, 3)
    next_rank = build_base.astype(jnp.int32)
    build_barracks = ((nbarracks == 0) & (ctx.stock >= ctx.cost[BARRACKS] + used)
                      & (nworkers > next_rank))
    w1, _ = _nth(workers, wrank, next_rank)
    orders, reserved = ctx.build_if_not_already(orders, w1, build_barracks, BARRACKS, reserved,
                                                3)
    first_harvester = next_rank + build_barracks.astype(jnp.int32)
    return ctx.harvest_orders(orders, workers & (wrank >= first_harvester), 3)


@struct.dataclass
class BotSpec:
    """Which deterministic abstraction-layer bot to run, as data (so one compiled program plays
    every bot, and a batch of games can give each game its own bot): `family` (FAMILY_*),
    `unit_type` (the barracks product of the unit family), `melee` (MELEE_*), `plusplus`
    (WorkerRushPlusPlus's flag logic)."""

    family: jnp.ndarray
    unit_type: jnp.ndarray
    melee: jnp.ndarray
    plusplus: jnp.ndarray

    @staticmethod
    def make(family, unit_type=LIGHT, melee=MELEE_RUSH, plusplus=False) -> "BotSpec":
        return BotSpec(family=jnp.asarray(family, jnp.int32),
                       unit_type=jnp.asarray(unit_type, jnp.int32),
                       melee=jnp.asarray(melee, jnp.int32), plusplus=jnp.asarray(plusplus, bool))


FAMILY_PASSIVE, FAMILY_WORKER, FAMILY_UNIT = range(3)


def scripted_policy(spec: BotSpec, key, params: GameParams, state: GameState, bs, player):
    """One `getAction(player, gs)` of the bot `spec`: `(ActionList, bot_state)`.

    PassiveAI assigns nothing, so its table stays empty and `translate` gives every free unit
    NONE(10) in unit order, which is exactly `PassiveAI.getAction`; with the spec a constant,
    that list is built directly (`fill_only_actions`)."""
    del key
    fam = _static_family(spec)
    if fam == FAMILY_PASSIVE:
        return fill_only_actions(params, state, player), bs
    ctx = Ctx(params, state, bs, player)
    if fam is None:  # a traced spec (one program for every bot, e.g. a tournament's vmap)
        w_orders, flag = worker_rush_orders(ctx, spec.melee, spec.plusplus)
        u_orders = unit_rush_orders(ctx, spec.unit_type, spec.melee)
        fam = spec.family
        orders = jax.tree.map(
            lambda a, b, c: jnp.where(fam == FAMILY_WORKER, a,
                                      jnp.where(fam == FAMILY_UNIT, b, c)),
            w_orders, u_orders, Orders.empty(ctx.n))
        flag = jnp.where(fam == FAMILY_WORKER, flag, bs.flag)
    elif fam == FAMILY_WORKER:
        orders, flag = worker_rush_orders(ctx, spec.melee, spec.plusplus)
    else:
        orders, flag = unit_rush_orders(ctx, spec.unit_type, spec.melee), bs.flag
    bs = apply_orders(state, bs, orders, ctx.unit_rank).replace(flag=flag)
    return translate(params, state, bs, player, ctx.unit_rank)


def _static_family(spec: BotSpec):
    """The spec's family as a Python int when it is a constant (a bot of the registry, closed
    over by its policy), else None (traced). A constant family computes only its own orders:
    the same result as the select over all three, without the other families' queries and
    paths."""
    if isinstance(spec.family, jax.core.Tracer):
        return None
    return int(spec.family)


def make_policy(spec: BotSpec):
    """`policy(key, params, state, bot_state, player) -> (ActionList, bot_state)` for `spec`."""
    return functools.partial(scripted_policy, spec)


PASSIVE = BotSpec.make(FAMILY_PASSIVE)
WORKER_RUSH = BotSpec.make(FAMILY_WORKER, WORKER)
WORKER_RUSH_PLUS_PLUS = BotSpec.make(FAMILY_WORKER, WORKER, MELEE_CLEAR, True)
LIGHT_RUSH = BotSpec.make(FAMILY_UNIT, LIGHT)
HEAVY_RUSH = BotSpec.make(FAMILY_UNIT, HEAVY)
RANGED_RUSH = BotSpec.make(FAMILY_UNIT, RANGED)

