"""CoacAI, the 2020 MicroRTS competition winner (spec microrts-bots.md §5.1), as a pure JAX policy.

Java: `ai.coac.CoacAI` over `ai.abstraction.AbstractionLayerAIWait1` (Coac.jar; with the engine's
own `Move`/A* first on the class path, spec §0.1). Each `getAction` (`CoacAI · getAction`):

1. `init()`: classify the units in unit order, register the damage that my busy attackers will
   deal (`registerAttackDamage`: a target whose expected damage reaches its hp leaves
   `aliveEnemies`), drop `harvesting` entries whose worker or base died, mark the bases a busy
   worker builds a barracks next to, and flood-fill each base's region (W < 10 only) for
   `baseSeparated` (sticky `wasSeparated`).
2. `attackAll` (sticky) when stock and resources are both gone; `attackWithCombat` from the
   combat-unit cost balance.
3. workers (`computeWorkersAction`: `buildBarracks`, the harvester assignment, then every free
   worker harvests or fights), barracks (`computeBarracksAction[BasesWorkers16x16A]`), bases
   (`computeBasesAction`), combat units (`computeCombatUnitsAction`); each only *puts* abstract
   actions into the `LinkedHashMap actions` and mutates the call's bookkeeping (`resourceUsed`,
   `damages`, `aliveEnemies`, `myWorkersCombat`, `harvesting`).
4. `translateActions` with NONE(1) fills.

Because the bookkeeping of one unit's decision changes the next unit's, steps 3 and 4 are
sequential loops over the units concerned (trip counts from `batch_max`, effects as dropped
scatters, see `batching`); everything else is vectorised over slots.

What the Java bot remembers between cycles lives in `CoacState`: the `actions` table (one row per
slot, insertion rank `seq` as in `abstraction.BotState`), `harvesting` (worker -> base), the sticky
`wasSeparated` / `attackAll`, and the map flag (`pgs.toString().hashCode() == 1835166811`, i.e.
basesWorkers16x16A's initial position, decided on the first call).

Randomness: `CoacAttack.execute` falls back to `new Random().nextInt(4)` and tries MOVE m, m+1, m+2,
m+3 (mod 4) when the target is out of range and the A* gives no allowed step. Here m comes from
`jax.random` (the key). When fewer than two of the four moves are allowed the result does not
depend on m and is exact; otherwise the unit's `random` flag is set for this cycle, and a test may
force the outcome through `override` (per slot: -1 draw, 0..3 MOVE in that direction, 4 NONE(1)),
so it can feed Java's choice and keep comparing the rest of the cycle exactly.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxrts.agents import primitives as P
from jaxrts.agents.pathfinding import astar
from jaxrts.env import rules
from jaxrts.env.batching import batch_max
from jaxrts.env.rules import Act
from jaxrts.env.state import (ATTACK, DIR_DX, DIR_DY, HARVEST, MOVE, NONE, PRODUCE, RETURN,
                              ActionList, GameParams, GameState)
from jaxrts.env.units import BARRACKS, HEAVY, RANGED, RESOURCE, WORKER

# Abstract-action kinds of the table (0: no entry).
K_NONE, K_MOVE, K_ATTACK, K_HARVEST, K_BUILD, K_TRAIN, K_IDLE = range(7)
WAIT = 1  # `fillWithNones(gs, player, 1)` and every `new UnitAction(TYPE_NONE, 1)`
OVERRIDE_NONE = 4  # `override` value: the random branch returns NONE(1)

# basesWorkers16x16A's initial position (maps/16x16/basesWorkers16x16A.xml), which is what
# CoacAI's hash test recognises: (type, owner, x, y, resources, hp) in unit order.
_MAP16A_UNITS = ((RESOURCE, -1, 0, 0, 25, 1), (RESOURCE, -1, 0, 1, 25, 1),
                 (RESOURCE, -1, 15, 14, 25, 1), (RESOURCE, -1, 15, 15, 25, 1),
                 (1, 0, 2, 2, 0, 10), (1, 1, 13, 13, 0, 10), (WORKER, 0, 1, 1, 0, 1),
                 (WORKER, 1, 14, 14, 0, 1))


@struct.dataclass
class CoacState:
    """CoacAI's memory between cycles.

    The `actions` table, one row per slot: `kind` (K_*), `seq` (insertion rank, -1 absent),
    `unit_key` (the entry's unit's creation key), `target`/`target_key` (CoacAttack's target,
    HarvestReturn's resource; -1 for Java's null), `base`/`base_key` (HarvestReturn's base),
    `tx, ty` (Move/BuildModified cell, the resource's cell), `bx, by` (the base's cell), `utype`
    (BuildModified/TrainDirection type), `tdir` (TrainDirection's direction), `train_done`
    (TrainDirection's one-shot flag); `next_seq` counts insertions.
    `harv_base`/`harv_base_key`/`harv_key`: `harvesting` (worker slot -> base slot; -1 absent).
    `was_separated`, `attack_all`: the sticky flags; `started`/`map16a`: the first call's map
    test. `random`: this cycle's "came from the random branch" flag per slot; `override`: the
    test-only forced outcome of that branch (see the module doc)."""

    kind: jnp.ndarray
    seq: jnp.ndarray
    unit_key: jnp.ndarray
    target: jnp.ndarray
    target_key: jnp.ndarray
    base: jnp.ndarray
    base_key: jnp.ndarray
    tx: jnp.ndarray
    ty: jnp.ndarray
    bx: jnp.ndarray
    by: jnp.ndarray
    utype: jnp.ndarray
    tdir: jnp.ndarray
    train_done: jnp.ndarray
    next_seq: jnp.ndarray
    harv_base: jnp.ndarray
    harv_base_key: jnp.ndarray
    harv_key: jnp.ndarray
    was_separated: jnp.ndarray
    attack_all: jnp.ndarray
    started: jnp.ndarray
    map16a: jnp.ndarray
    random: jnp.ndarray
    override: jnp.ndarray


def init_bot_state(params: GameParams) -> CoacState:
    """A fresh `CoacAI` (the oracle and gym build one per game)."""
    n = params.num_slots
    z = jnp.zeros((n,), jnp.int32)
    f = jnp.zeros((), bool)
    return CoacState(kind=jnp.zeros((n,), jnp.int8), seq=z - 1, unit_key=z, target=z - 1,
                     target_key=z, base=z - 1, base_key=z, tx=z, ty=z, bx=z, by=z,
                     utype=jnp.zeros((n,), jnp.int8), tdir=jnp.zeros((n,), jnp.int8),
                     train_done=jnp.zeros((n,), bool), next_seq=jnp.zeros((), jnp.int32),
                     harv_base=z - 1, harv_base_key=z, harv_key=z, was_separated=f,
                     attack_all=f, started=f, map16a=f, random=jnp.zeros((n,), bool),
                     override=jnp.full((n,), -1, jnp.int8))


def with_override(bs: CoacState, override) -> CoacState:
    """The state with the random branch's outcome forced per slot (tests only): -1 draw,
    0..3 MOVE in that direction, 4 NONE(1)."""
    return bs.replace(override=jnp.asarray(override, jnp.int8))


def _is_map16a(params: GameParams, state: GameState):
    """Is the current position basesWorkers16x16A's initial one (CoacAI's map hash)?"""
    order = P.argsort_valid(state.creation_key, state.alive)
    k = len(_MAP16A_UNITS)
    n = state.alive.shape[0]
    if n < k:
        return jnp.zeros((), bool)
    ref = jnp.asarray(_MAP16A_UNITS, jnp.int32)
    s = order[:k]
    got = jnp.stack([state.unit_type[s], state.owner[s], state.x[s], state.y[s],
                     state.resources[s], state.hp[s]], axis=-1).astype(jnp.int32)
    hp, wp = params.padded_height, params.padded_width
    ys, xs = jnp.arange(hp)[:, None], jnp.arange(wp)[None, :]
    board = (xs < params.width) & (ys < params.height)
    return ((params.width == 16) & (params.height == 16)
            & (jnp.sum(state.alive) == k) & jnp.all(got == ref)
            & jnp.all(state.player_resources == 5)
            & ~jnp.any(board & (params.terrain != 0)))


def _separated(params: GameParams, state: GameState, enemy, resource_cell, bases):
    """`isBaseSeparated(b)` for every slot in `bases` (W < 10; False otherwise): the flood fill
    from the base expands through cells that are neither walls nor resources, and finds an enemy
    iff one stands in the base's connected region. Components are labelled by propagating the
    smallest cell index (a while loop to convergence, skipped on wider maps)."""
    hp, wp = params.padded_height, params.padded_width
    size = hp * wp
    ys, xs = jnp.arange(hp)[:, None], jnp.arange(wp)[None, :]
    board = (xs < params.width) & (ys < params.height)
    open_ = board & (params.terrain == 0) & ~resource_cell.reshape(hp, wp)
    big = jnp.int32(size)
    lab0 = jnp.where(open_, jnp.arange(size, dtype=jnp.int32).reshape(hp, wp), big)
    small = params.width < 10

    def shift_min(lab):
        up = jnp.pad(lab[1:], ((0, 1), (0, 0)), constant_values=size)
        down = jnp.pad(lab[:-1], ((1, 0), (0, 0)), constant_values=size)
        left = jnp.pad(lab[:, 1:], ((0, 0), (0, 1)), constant_values=size)
        right = jnp.pad(lab[:, :-1], ((0, 0), (1, 0)), constant_values=size)
        m = jnp.minimum(jnp.minimum(up, down), jnp.minimum(left, right))
        return jnp.where(open_, jnp.minimum(lab, m), big)

    def cond(c):
        return c[1]

    def body(c):
        lab, _ = c
        new = shift_min(lab)
        return new, jnp.any(new != lab)

    lab, _ = jax.lax.while_loop(cond, body, (lab0, jnp.asarray(small)))
    lab = lab.reshape(-1)
    cell = P.slot_cells(params, state)
    en_lab = jnp.where(enemy, lab[cell], size)
    has_enemy = jnp.zeros((size + 1,), bool).at[en_lab].set(True, mode="drop")
    return small & bases & ~has_enemy[lab[cell]]


def coac_policy(key, params: GameParams, state: GameState, bs: CoacState, player):
    """One `CoacAI.getAction(player, gs)`: `(ActionList, CoacState)`."""
    utt = params.utt
    n = params.num_slots
    size = state.occupancy.shape[0]
    player = jnp.asarray(player, jnp.int32)
    stock = state.player_resources[player]
    enemy_stock = state.player_resources[1 - player]
    x, y = P.unit_xy(state)
    ut = state.unit_type.astype(jnp.int32)
    owner = state.owner.astype(jnp.int32)
    alive, busy, ckey = state.alive, state.busy, state.creation_key
    free = alive & ~busy
    hp = state.hp.astype(jnp.int32)
    rank, order = P.unit_rank(state)
    slots = jnp.arange(n, dtype=jnp.int32)
    width = params.width
    time = state.time

    is_res = alive & rules.by_type(utt.is_resource, ut)
    is_stock = rules.by_type(utt.is_stockpile, ut)
    can_harvest = rules.by_type(utt.can_harvest, ut)
    can_attack = rules.by_type(utt.can_attack, ut)
    mine = alive & (owner == player)
    enemy = alive & (owner >= 0) & (owner != player)
    # `init()`'s else-if chain.
    bases_all = alive & ~is_res & is_stock
    my_bases = bases_all & mine
    workers = alive & ~is_res & ~is_stock & can_harvest & mine
    combat = alive & ~is_res & ~is_stock & ~can_harvest & can_attack
    my_combat = combat & mine
    enemy_combat = combat & ~mine
    my_barracks = alive & ~is_res & ~is_stock & ~(can_harvest & mine) & ~combat & (
        ut == BARRACKS) & mine
    cost = rules.by_type(utt.cost, ut)
    arange_ = rules.by_type(utt.attack_range, ut)
    min_dmg = rules.by_type(utt.min_damage, ut)
    max_dmg = rules.by_type(utt.max_damage, ut)
    atk_time = rules.by_type(utt.attack_time, ut)
    # nextPos: a unit's MOVE destination when it has one in progress, else its cell.
    moving = alive & busy & (state.action_type == MOVE)
    ndir = jnp.clip(state.action_dir.astype(jnp.int32), 0, 3)
    ddx, ddy = jnp.asarray(DIR_DX, jnp.int32), jnp.asarray(DIR_DY, jnp.int32)
    nx = jnp.where(moving, x + ddx[ndir], x)
    ny = jnp.where(moving, y + ddy[ndir], y)
    # Remaining time of an in-progress MOVE (`willBeMoveBeforeAttack`'s eta).
    move_eta = state.action_duration - (time - state.action_start)

    # Damage registered by my busy attackers (`init`): the unit on the attacked cell.
    attacking = alive & busy & mine & (workers | my_combat) & (state.action_type == ATTACK)
    victim = rules.unit_at(params, state, state.action_target_x.astype(jnp.int32),
                           state.action_target_y.astype(jnp.int32))
    dmg0 = jnp.zeros((n,), jnp.int32).at[jnp.where(attacking & (victim >= 0), victim, n)].add(
        (min_dmg + max_dmg) // 2, mode="drop")
    alive_en0 = enemy & ~(dmg0 >= hp)

    # `harvesting` entries whose worker or base died are dropped.
    hb = jnp.clip(bs.harv_base, 0, n - 1)
    harv_ok = ((bs.harv_base >= 0) & (bs.harv_key == ckey) & workers
               & my_bases[hb] & (ckey[hb] == bs.harv_base_key))
    harv_base = jnp.where(harv_ok, bs.harv_base, -1)

    def nearest(mask):
        return P.nearest_unit(params, state, mask, rank, order)

    # `constructingBarracksForBase`: the closest own base of each busy barracks builder.
    cb_slot, cb_ok, _ = nearest(my_bases)
    building = workers & busy & (state.action_type == PRODUCE) & (
        state.action_produce_type == BARRACKS)
    constructing = jnp.zeros((n,), bool).at[jnp.where(building & cb_ok, cb_slot, n)].set(
        True, mode="drop")
    res_cell = jnp.zeros((size,), bool).at[jnp.where(is_res, P.slot_cells(params, state),
                                                     size)].set(True, mode="drop")
    separated = _separated(params, state, enemy, res_cell, my_bases)
    was_separated = bs.was_separated | jnp.any(separated)
    map16a = jnp.where(bs.started, bs.map16a, _is_map16a(params, state))
    # `myClosestResources`: resources whose closest base (any side) is mine.
    rb_slot, rb_ok, _ = nearest(bases_all)
    my_close_res = is_res & rb_ok & mine[rb_slot]

    attack_all = bs.attack_all | ((stock == 0) & ~jnp.any(is_res))
    my_score = jnp.sum(jnp.where(my_combat, cost, 0))
    en_score = jnp.sum(jnp.where(enemy_combat, cost, 0))
    attack_with_combat = attack_all | (my_score - 4 > en_score)
    maxc = jnp.select([width <= 8, width <= 16, width <= 24, width <= 32, width <= 64],
                      [3000, 4000, 5000, 6000, 8000], 12000)
    late = time > maxc // 2
    n_combat_all = jnp.sum(my_combat).astype(jnp.int32)
    sx_combat = jnp.sum(jnp.where(my_combat, x, 0))
    sy_combat = jnp.sum(jnp.where(my_combat, y, 0))
    terrain = params.terrain.reshape(-1)
    occ = state.occupancy.astype(jnp.int32)
    cells = P.slot_cells(params, state)

    def d1(sx, sy):
        return jnp.abs(x - sx) + jnp.abs(y - sy)

    def pick_min(valid, value):
        """first-min over the unit list (`value` small, non-negative)."""
        s, ok, _ = P.first_min_ranked(valid, value, rank, order)
        return s, ok

    def cell_free_pgs(cx, cy):
        """`isValidPos && isFreePos` (no wall, no unit)."""
        c = rules.flat_cell(params, cx, cy)
        return (rules.on_board(params, cx, cy)
                & (terrain.at[c].get(mode="fill", fill_value=1) == 0)
                & (occ.at[c].get(mode="fill", fill_value=0) < 0))

    # ---- the abstract-action table: `actions.put(unit, action)` ------------------------------
    def put(tab, s, do, kind, target=-1, base=-1, tx=0, ty=0, bx=0, by=0, utype=0, tdir=0):
        present = (tab["seq"][s] >= 0) & (tab["unit_key"][s] == ckey[s])
        idx = jnp.where(do, s, n)
        ts = jnp.clip(target, 0, n - 1)
        bsl = jnp.clip(base, 0, n - 1)
        vals = dict(kind=kind, seq=jnp.where(present, tab["seq"][s], tab["next_seq"]),
                    unit_key=ckey[s], target=target, target_key=ckey[ts], base=base,
                    base_key=ckey[bsl], tx=tx, ty=ty, bx=bx, by=by, utype=utype, tdir=tdir,
                    train_done=False)
        out = {k: tab[k].at[idx].set(jnp.asarray(v).astype(tab[k].dtype), mode="drop")
               for k, v in vals.items()}
        out["next_seq"] = tab["next_seq"] + (do & ~present).astype(jnp.int32)
        return out

    tab = dict(kind=bs.kind, seq=bs.seq, unit_key=bs.unit_key, target=bs.target,
               target_key=bs.target_key, base=bs.base, base_key=bs.base_key, tx=bs.tx, ty=bs.ty,
               bx=bs.bx, by=bs.by, utype=bs.utype, tdir=bs.tdir, train_done=bs.train_done,
               next_seq=bs.next_seq)

    # ---- computeCombatAction(u) ------------------------------------------------------------
    def combat_action(c, u, do):
        """One `computeCombatAction(u)` where `do`: returns the updated carry `c` (table,
        aliveEnemies, damages, myWorkersCombat count and coordinate sums)."""
        tab, alive_en, dmg = c["tab"], c["alive_en"], c["dmg"]
        ux, uy, r = x[u], y[u], arange_[u]
        d2 = (x - ux) ** 2 + (y - uy) ** 2
        dd = d1(ux, uy)
        dnext = jnp.abs(nx - ux) + jnp.abs(ny - uy)
        any_alive = jnp.any(alive_en)
        in_range = alive_en & (d2 <= r * r)
        will_move = moving & (move_eta <= atk_time[u])
        attackable = in_range & ~will_move
        # bestToAttack: killable first (largest remainder), else the closest; first on ties.
        rem = hp - dmg - min_dmg[u]
        best_val = jnp.where(rem <= 0, -rem, 10000 + dd)
        best, any_att = pick_min(attackable, best_val)
        # A ranged unit that an in-range enemy is walking away from: flee if it stays out of
        # the enemy's range (moveAwayFrom); every other in-range case waits (TrueIdle).
        mover, _ = pick_min(in_range, dnext)
        epx, epy = nx[mover], ny[mover]
        flee = (r > 1) & ((epx - ux) ** 2 + (epy - uy) ** 2 > arange_[mover] ** 2)
        cur = jnp.abs(ux - epx) + jnp.abs(uy - epy)
        # Candidates up, down, right, left (moveAwayFrom's order).
        cand = ((ux, uy - 1), (ux, uy + 1), (ux + 1, uy), (ux - 1, uy))
        oks = [cell_free_pgs(cx, cy) & (jnp.abs(epx - cx) + jnp.abs(epy - cy) > cur)
               for cx, cy in cand]
        first = jnp.select(oks, [0, 1, 2, 3], -1)
        col = jnp.select([oks[0], oks[1]], [0, 1], first)
        row = jnp.select([oks[2], oks[3]], [2, 3], first)
        fdir = jnp.where(epx == ux, col, jnp.where(epy == uy, row, first))
        fx = jnp.stack([c_[0] for c_ in cand])[jnp.maximum(fdir, 0)]
        fy = jnp.stack([c_[1] for c_ in cand])[jnp.maximum(fdir, 0)]
        # The chase target: the closest enemy by its next position.
        target, _ = pick_min(alive_en, dnext)
        chase_now = attack_with_combat | (dd[target] <= 5)
        gn = n_combat_all + c["wc_n"]
        gx = (sx_combat + c["wc_sx"]) // jnp.maximum(gn, 1)
        gy = (sy_combat + c["wc_sy"]) // jnp.maximum(gn, 1)
        near_c = jnp.abs(ux - gx) + jnp.abs(uy - gy) <= 3
        # Outcome: 0 TrueIdle, 1 CoacAttack(best), 2 CoacAttack(target), 3 Move(flee),
        # 4 Move(centroid).
        outcome = jnp.select(
            [~any_alive, any_att, jnp.any(in_range) & flee & (fdir >= 0), jnp.any(in_range),
             chase_now, gn == 0, late | near_c],
            [0, 1, 3, 0, 2, jnp.where(late, 2, 0), 2], 4)
        tgt = jnp.where(outcome == 1, best, target)
        attack = (outcome == 1) | (outcome == 2)
        mx = jnp.where(outcome == 3, fx, gx)
        my = jnp.where(outcome == 3, fy, gy)
        kind = jnp.select([attack, outcome >= 3], [K_ATTACK, K_MOVE], K_IDLE)
        tab = put(tab, u, do, kind, target=jnp.where(attack, tgt, -1), tx=mx, ty=my)
        # attackAndRegisterDamage: only when the target is in range.
        reg = do & attack & (d2[tgt] <= r * r)
        dmg = dmg.at[jnp.where(reg, tgt, n)].add((min_dmg[u] + max_dmg[u]) // 2, mode="drop")
        gone = reg & (dmg[tgt] >= hp[tgt])
        alive_en = alive_en.at[jnp.where(gone, tgt, n)].set(False, mode="drop")
        return dict(c, tab=tab, alive_en=alive_en, dmg=dmg)

    carry = dict(tab=tab, alive_en=alive_en0, dmg=dmg0, wc_n=jnp.int32(0), wc_sx=jnp.int32(0),
                 wc_sy=jnp.int32(0), harv=harv_base, avail=workers & free,
                 used=jnp.int32(0))

    # ---- buildBarracks ---------------------------------------------------------------------
    n_my_bases = jnp.sum(my_bases).astype(jnp.int32)
    base_list = P.argsort_valid(rank, my_bases)
    bar_cost = utt.cost[BARRACKS]
    may_build = ~attack_all & ~jnp.any(my_barracks) & (stock >= bar_cost + 1)

    def build_body(i, c):
        b = base_list[i]
        active = may_build & (i < n_my_bases) & ~c["stopped"] & ~constructing[b]
        en_b, en_b_ok = pick_min(c["alive_en"], d1(x[b], y[b]))
        safe = ~en_b_ok | ((jnp.abs(x[en_b] - x[b]) + jnp.abs(y[en_b] - y[b]))
                           * utt.move_time[WORKER] > utt.produce_time[BARRACKS])
        safe = safe | ((stock > 10) & (stock >= enemy_stock))
        safe = safe | separated[b]
        active = active & safe
        w, w_ok = pick_min(c["avail"], d1(x[b], y[b]))
        stop = active & ~w_ok
        active = active & w_ok
        wx, wy = x[w], y[w]
        en_w, en_w_ok = pick_min(c["alive_en"], d1(wx, wy))
        active = active & ~(en_w_ok & (jnp.abs(x[en_w] - wx) + jnp.abs(y[en_w] - wy) <= 2))
        active = active & (jnp.abs(wx - x[b]) + jnp.abs(wy - y[b]) <= 2)
        best_x, best_y = jnp.int32(0), jnp.int32(0)
        have = jnp.zeros((), bool)
        best_d = jnp.where(was_separated, 9999999, 0)
        for cx, cy in ((wx, wy + 1), (wx, wy - 1), (wx + 1, wy), (wx - 1, wy)):
            near_res = jnp.any(is_res & (jnp.abs(x - cx) <= 1) & (jnp.abs(y - cy) <= 1))
            ok = (rules.on_board(params, cx, cy) & ~near_res
                  & (rules.unit_at(params, state, cx, cy) < 0) & en_w_ok)
            dist = jnp.abs(x[en_w] - cx) + jnp.abs(y[en_w] - cy)
            better = jnp.where(was_separated, dist < best_d, dist > best_d)
            take = ok & better
            best_x, best_y = jnp.where(take, cx, best_x), jnp.where(take, cy, best_y)
            best_d = jnp.where(take, dist, best_d)
            have = have | take
        go = active & have
        tab = put(c["tab"], w, go, K_BUILD, tx=best_x, ty=best_y, utype=BARRACKS)
        avail = c["avail"].at[jnp.where(go, w, n)].set(False, mode="drop")
        return dict(c, tab=tab, avail=avail, used=c["used"] + jnp.where(go, bar_cost, 0),
                    stopped=c["stopped"] | stop)

    carry["stopped"] = jnp.zeros((), bool)
    carry = jax.lax.fori_loop(0, batch_max(jnp.where(may_build, n_my_bases, 0)), build_body,
                              carry)
    del carry["stopped"]

    # ---- the harvester assignment ----------------------------------------------------------
    res_dist = P.distance_field(params, state, my_close_res)[cells]
    may_harvest = (~attack_all & jnp.any(carry["avail"]) & (n_my_bases > 0)
                   & jnp.any(is_res))

    def harvest_body(i, c):
        harv = c["harv"]
        hk = jnp.clip(harv, 0, n - 1)
        count = jnp.zeros((n,), jnp.int32).at[jnp.where(harv >= 0, hk, n)].add(1, mode="drop")
        open_base = my_bases & (count < 2)
        base_dist = P.distance_field(params, state, open_base)[cells]
        ok_score = jnp.any(my_close_res) & jnp.any(open_base)
        cand = c["avail"] & (harv < 0)
        w, w_ok = pick_min(cand, jnp.where(ok_score, res_dist + base_dist, 0))
        active = may_harvest & ~c["stopped"] & w_ok & ok_score
        b, _ = pick_min(open_base, d1(x[w], y[w]))
        r_, _ = pick_min(my_close_res, d1(x[w], y[w]))
        harv = harv.at[jnp.where(active, w, n)].set(b, mode="drop")
        tab = put(c["tab"], w, active, K_HARVEST, target=r_, base=b, tx=x[r_], ty=y[r_],
                  bx=x[b], by=y[b])
        return dict(c, tab=tab, harv=harv, stopped=c["stopped"] | ~active)

    carry["stopped"] = jnp.zeros((), bool)
    carry = jax.lax.fori_loop(0, batch_max(jnp.where(may_harvest, n_my_bases, 0)), harvest_body,
                              carry)
    del carry["stopped"]

    # ---- the rest of the call, in Java's order: every free worker harvests or fights, the
    # barracks train, the bases train (two loops), the free combat units fight. One loop over
    # the concatenated unit lists (segments 0-4), so the combat decision is compiled once.
    wlist_mask = jnp.where(attack_all, workers & free, carry["avail"])
    n_w = jnp.sum(wlist_mask).astype(jnp.int32)
    wlist = P.argsort_valid(rank, wlist_mask)
    gs_free = P.gs_free(params, state)

    def train_dir(u):
        """`train`'s direction: first-max over UP, DOWN, LEFT, RIGHT of -d1(closest enemy to
        the producer, cell); off-board or not `gs.free` scores -inf. -1 if all are -inf."""
        e, _ = pick_min(enemy, d1(x[u], y[u]))
        best, best_s = jnp.int32(-1), jnp.int32(0)
        for d in (0, 2, 3, 1):
            cx, cy = x[u] + DIR_DX[d], y[u] + DIR_DY[d]
            ok = rules.on_board(params, cx, cy) & gs_free.at[rules.flat_cell(params, cx, cy)].get(
                mode="fill", fill_value=False)
            sc = -(jnp.abs(x[e] - cx) + jnp.abs(y[e] - cy))
            take = ok & ((best < 0) | (sc > best_s))
            best, best_s = jnp.where(take, d, best), jnp.where(take, sc, best_s)
        return best

    def train(c, u, utype, do):
        """CoacAI's `train(u, type)`: skip a busy producer or a short stock; the cost counts
        (`resourceUsed`) even when no direction is free."""
        ucost = rules.by_type(utt.cost, utype)
        go = do & ~busy[u] & (stock - c["used"] >= ucost)
        d = train_dir(u)
        tab = put(c["tab"], u, go & (d >= 0), K_TRAIN, utype=utype, tdir=jnp.maximum(d, 0))
        return dict(c, tab=tab, used=c["used"] + jnp.where(go, ucost, 0))

    heavies = jnp.sum(mine & (ut == HEAVY))
    bar_type = jnp.where((heavies > jnp.where(map16a, 0, 3)) | was_separated, RANGED, HEAVY)
    n_bar = jnp.sum(my_barracks).astype(jnp.int32)
    bar_list = P.argsort_valid(rank, my_barracks)
    n_workers = jnp.sum(workers).astype(jnp.int32)
    producing = jnp.sum(my_bases & busy).astype(jnp.int32)
    cmask = my_combat & free
    n_c = jnp.sum(cmask).astype(jnp.int32)
    clist = P.argsort_valid(rank, cmask)
    s1 = n_w
    s2 = s1 + n_bar
    s3 = s2 + n_my_bases
    s4 = s3 + n_my_bases
    end = s4 + n_c

    def decide_body(i, c):
        seg = ((i >= s1).astype(jnp.int32) + (i >= s2) + (i >= s3) + (i >= s4))
        active = i < end
        # Segment 0: a free worker (`computeWorkersAction`'s last loop).
        w = wlist[jnp.minimum(i, n - 1)]
        is_w = active & (seg == 0)
        harv = c["harv"]
        is_h = ~attack_all & (harv[w] >= 0)
        en, en_ok = pick_min(c["alive_en"], d1(x[w], y[w]))
        threat = en_ok & (jnp.abs(x[en] - x[w]) + jnp.abs(y[en] - y[w]) <= 2)
        fights = is_w & (~is_h | threat)
        joins = fights & ~attack_all
        harv = harv.at[jnp.where(is_w & is_h & threat, w, n)].set(-1, mode="drop")
        c = dict(c, harv=harv, wc_n=c["wc_n"] + joins.astype(jnp.int32),
                 wc_sx=c["wc_sx"] + jnp.where(joins, x[w], 0),
                 wc_sy=c["wc_sy"] + jnp.where(joins, y[w], 0))
        hr = is_w & is_h & ~threat
        r_, r_ok = pick_min(is_res, d1(x[w], y[w]))
        b = jnp.clip(harv[w], 0, n - 1)
        c = dict(c, tab=put(c["tab"], w, hr, K_HARVEST, target=jnp.where(r_ok, r_, -1), base=b,
                            tx=x[r_], ty=y[r_], bx=x[b], by=y[b]))
        # Segment 4: a free combat unit; the fighting worker of segment 0 shares the call.
        cu = jnp.where(seg == 0, w, clist[jnp.clip(i - s4, 0, n - 1)])
        c = combat_action(c, cu, fights | (active & (seg == 4)))
        # Segments 1-3: barracks, bases (small maps), bases (`computeBasesAction`'s 2nd loop).
        k = i - jnp.where(seg == 1, s1, jnp.where(seg == 2, s2, s3))
        tu = jnp.where(seg == 1, bar_list[jnp.clip(k, 0, n - 1)],
                       base_list[jnp.clip(k, 0, n - 1)])
        stop = ((seg == 3) & (n_workers + k + producing >= 2 * n_my_bases)
                & (stock - c["used"] < 15))
        stopped = c["stopped"] | (active & stop)
        do_train = active & jnp.select(
            [seg == 1, seg == 2, seg == 3],
            [True, ~separated[tu] & (width <= 8), ~stopped], False)
        c = train(c, tu, jnp.where(seg == 1, bar_type, WORKER), do_train)
        return dict(c, stopped=stopped)

    carry["stopped"] = jnp.zeros((), bool)
    carry = jax.lax.fori_loop(0, batch_max(end), decide_body, carry)
    del carry["stopped"]

    tab = carry["tab"]
    hb = jnp.clip(carry["harv"], 0, n - 1)
    bs = bs.replace(**{k: v for k, v in tab.items()},
                    harv_base=carry["harv"], harv_base_key=ckey[hb], harv_key=ckey,
                    was_separated=was_separated, attack_all=attack_all, started=True,
                    map16a=map16a)
    return translate(key, params, state, bs, player, rank)


def completed(params: GameParams, state: GameState, bs: CoacState):
    """Each entry's `completed(gs)`: Move — the unit stands on its cell; CoacAttack — the
    target is gone; HarvestReturn — the resource is gone (or was null) and the unit carries
    nothing; BuildModified — any unit stands on the site; TrainDirection — its one-shot flag;
    TrueIdle — never."""
    x, y = P.unit_xy(state)
    kind = bs.kind.astype(jnp.int32)
    target_alive = P.is_alive_ref(state, bs.target, bs.target_key)
    site_taken = rules.unit_at(params, state, bs.tx, bs.ty) >= 0
    return jnp.select(
        [kind == K_MOVE, kind == K_ATTACK, kind == K_HARVEST, kind == K_BUILD, kind == K_TRAIN],
        [(x == bs.tx) & (y == bs.ty), ~target_alive, ~target_alive & (state.resources == 0),
         site_taken, bs.train_done], False)


def translate(key, params: GameParams, state: GameState, bs: CoacState, player, urank):
    """`AbstractionLayerAIWait1.translateActions`: drop dead/completed entries, execute the free
    units' entries in table order (each A* sees its predecessors' desires), keep the desires
    consistent with the in-progress reservations plus the desires accepted before, then
    NONE(1) for every other free own unit in unit order."""
    n = params.num_slots
    size = state.occupancy.shape[0]
    utt = params.utt
    stock = state.player_resources[player]
    x, y = P.unit_xy(state)
    ut = state.unit_type.astype(jnp.int32)
    own = state.alive & (state.owner.astype(jnp.int32) == player)

    present = bs.seq >= 0
    unit_alive = state.alive & (state.creation_key == bs.unit_key)
    drop = present & (~unit_alive | completed(params, state, bs))
    bs = bs.replace(seq=jnp.where(drop, -1, bs.seq),
                    kind=jnp.where(drop, K_NONE, bs.kind).astype(bs.kind.dtype))
    execs = (bs.seq >= 0) & ~state.busy & own

    blocked0 = ~P.gs_free(params, state)
    pend_pos, pend_cost = P.reservations(params, state)
    terrain = params.terrain.reshape(-1)
    occ = state.occupancy

    kind = bs.kind.astype(jnp.int32)
    r = rules.by_type(utt.attack_range, ut)
    carrying = state.resources > 0
    ts = jnp.clip(bs.target, 0, n - 1)
    moving = state.alive & state.busy & (state.action_type == MOVE)
    ddx, ddy = jnp.asarray(DIR_DX, jnp.int32), jnp.asarray(DIR_DY, jnp.int32)
    ndir = jnp.clip(state.action_dir.astype(jnp.int32), 0, 3)
    nx = jnp.where(moving, x + ddx[ndir], x)
    ny = jnp.where(moving, y + ddy[ndir], y)
    is_att = kind == K_ATTACK
    to_base = (kind == K_HARVEST) & carrying
    gx = jnp.where(is_att, x[ts], jnp.where(to_base, bs.bx, bs.tx))
    gy = jnp.where(is_att, y[ts], jnp.where(to_base, bs.by, bs.ty))
    grange = jnp.select([is_att, kind == K_MOVE], [r, 0], 1)
    in_range = (gx - x) ** 2 + (gy - y) ** 2 <= r * r
    coming = (nx[ts] - x) ** 2 + (ny[ts] - y) ** 2 <= r * r
    wants_path = ((kind == K_MOVE) | (kind == K_HARVEST) | (kind == K_BUILD)
                  | (is_att & ~in_range & ~coming))
    adj = P.neighbour_direction(x, y, gx, gy)
    # The action when no path step is taken (-1: null).
    #  Attack: in range -> ATTACK; coming -> NONE(1); else the random fallback (below).
    #  Harvest: adjacent -> HARVEST/RETURN, else null. Build: adjacent -> PRODUCE, else NONE(1).
    #  Train: PRODUCE(tdir). TrueIdle: NONE(1). Move: null.
    alt_type = jnp.select(
        [is_att & in_range, is_att & coming, is_att, (kind == K_HARVEST) & (adj >= 0),
         kind == K_HARVEST, (kind == K_BUILD) & (adj >= 0), kind == K_BUILD, kind == K_TRAIN,
         kind == K_IDLE],
        [ATTACK, NONE, -2, jnp.where(carrying, RETURN, HARVEST), -1, PRODUCE, NONE, PRODUCE,
         NONE], -1)
    alt_dir = jnp.where(kind == K_TRAIN, bs.tdir.astype(jnp.int32), adj)
    # The random fallback's four MOVEs (`gs.isUnitActionAllowed`, in-progress reservations).
    def move_allowed(d):
        mx, my = x + DIR_DX[d], y + DIR_DY[d]
        c = rules.flat_cell(params, mx, my)
        empty = (terrain.at[c].get(mode="fill", fill_value=1) == 0) & (
            occ.at[c].get(mode="fill", fill_value=0) < 0)
        pos = x + y * params.width + DIR_DX[d] + DIR_DY[d] * params.width + params.width
        return empty & ~jnp.any(pend_pos[None, :] == pos[:, None], axis=1)

    rnd_ok = jnp.stack([move_allowed(d) for d in range(4)], axis=-1)  # (n, 4)
    m = jax.random.randint(key, (n,), 0, 4)
    rot = (m[:, None] + jnp.arange(4)[None, :]) % 4
    ok_rot = jnp.take_along_axis(rnd_ok, rot, axis=1)
    first_k = jnp.argmax(ok_rot, axis=1)
    drawn = jnp.where(jnp.any(ok_rot, axis=1), jnp.take_along_axis(rot, first_k[:, None], 1)[:, 0],
                      -1)
    n_ok = jnp.sum(rnd_ok, axis=1)
    fixed = jnp.where(n_ok == 1, jnp.argmax(rnd_ok, axis=1), -1)
    is_random = n_ok >= 2
    ov = bs.override.astype(jnp.int32)
    rnd_dir = jnp.where(is_random, jnp.where(ov >= 0, jnp.where(ov < 4, ov, -1), drawn), fixed)
    # Override NONE on a random branch: Java's list shows NONE(1) for the unit, i.e. its drawn
    # move (allowed, so at least two were) clashed with a desire accepted before it and was
    # dropped to the fill. The loop re-creates that: the first allowed move whose cell an
    # accepted desire holds (any such move reserves the same for the later units, as the
    # accepted desire already blocks that cell), else NONE(1).
    forced_none = is_random & (ov == OVERRIDE_NONE)
    rnd_pos = (x + y * params.width + params.width)[:, None] + (
        DIR_DX_J + DIR_DY_J * params.width)[None, :]

    utype = bs.utype.astype(jnp.int32)
    table = jnp.stack([x, y, gx, gy, grange, wants_path.astype(jnp.int32), alt_type, alt_dir,
                       utype, (kind == K_TRAIN).astype(jnp.int32), rnd_dir,
                       is_random.astype(jnp.int32), (kind == K_BUILD).astype(jnp.int32),
                       is_att.astype(jnp.int32), forced_none.astype(jnp.int32)], axis=-1)
    count = jnp.sum(execs).astype(jnp.int32)
    exec_order = P.argsort_valid(bs.seq, execs)

    def body(i, carry):
        ru, pa_pos, pa_cost, out, train_done, rflag = carry
        active = i < count
        s = exec_order[jnp.minimum(i, n - 1)]
        row = table[s]
        (ux, uy, tgx, tgy, trange, tpath, ttype, tdir, tutype, is_train, rdir, rrand, is_build,
         is_attack, fnone) = (row[k] for k in range(table.shape[-1]))
        clash = rnd_ok[s] & jnp.any(rnd_pos[s][:, None] == pa_pos[None, :], axis=1)
        rdir = jnp.where(fnone > 0, jnp.where(jnp.any(clash), jnp.argmax(clash), -1), rdir)
        pathing = active & (tpath > 0)
        step_dir, _ = astar(params, blocked0 | ru, ux, uy, tgx, tgy, trange, pathing)
        found = pathing & (step_dir >= 0)
        # A found step must be allowed (`isUnitActionAllowed`: empty cell, in-progress
        # reservations); else Move/Harvest give null, BuildModified NONE(1), CoacAttack falls
        # through to the random moves.
        sx, sy = rules.neighbour(ux, uy, step_dir)
        sc = rules.flat_cell(params, sx, sy)
        s_empty = (terrain.at[sc].get(mode="fill", fill_value=1) == 0) & (
            occ.at[sc].get(mode="fill", fill_value=0) < 0)
        s_pos = ux + uy * params.width + DIR_DX_J[jnp.maximum(step_dir, 0)] + DIR_DY_J[
            jnp.maximum(step_dir, 0)] * params.width + params.width
        s_ok = s_empty & P.position_free_of(s_pos, pend_pos)
        no_step = ~found | ~s_ok
        fallback = (is_attack > 0) & no_step & (ttype == -2)
        atype = jnp.select(
            [~active, found & s_ok, found & (is_build > 0), found & (is_attack == 0),
             fallback & (rdir >= 0), fallback],
            [-1, MOVE, NONE, -1, MOVE, NONE], ttype)
        adir = jnp.where(found & s_ok, step_dir, jnp.where(fallback, rdir, tdir))
        rflag = rflag.at[jnp.where(active & fallback & (rrand > 0), s, n)].set(True, mode="drop")
        act = Act(action_type=atype, direction=jnp.maximum(adir, 0),
                  produce_type=jnp.where(atype == PRODUCE, tutype, 0),
                  target_x=jnp.where(atype == ATTACK, tgx, 0),
                  target_y=jnp.where(atype == ATTACK, tgy, 0), duration=jnp.int32(0))
        pos = rules.reserved_position(params, ux, uy, act)
        cost = rules.reserved_cost(params, act)
        # PRODUCE (BuildModified's adjacent build, TrainDirection) must be allowed too, else
        # NONE(1).
        p_ok = P.position_free_of(pos, pend_pos) & P.cost_ok_against(cost, pend_cost, player,
                                                                     stock)
        bad_produce = (atype == PRODUCE) & ~p_ok
        atype = jnp.where(bad_produce, NONE, atype)
        act = act.replace(action_type=atype, produce_type=jnp.where(bad_produce, 0,
                                                                    act.produce_type))
        pos = jnp.where(bad_produce, -1, pos)
        cost = jnp.where(bad_produce, 0, cost)
        desire = atype >= 0
        nbx, nby = rules.neighbour(ux, uy, act.direction)
        ncell = rules.flat_cell(params, nbx, nby)
        reserves = desire & ((atype == MOVE) | (atype == PRODUCE))
        ru = ru.at[jnp.where(reserves, ncell, size)].set(True, mode="drop")
        accept = desire & P.position_free_of(pos, pa_pos) & P.cost_ok_against(
            cost, pa_cost, player, stock)
        idx = jnp.where(accept, s, n)
        pa_pos = pa_pos.at[idx].set(pos, mode="drop")
        pa_cost = pa_cost.at[player].add(jnp.where(accept, cost, 0))
        orow = jnp.stack([i, act.action_type, act.direction, act.produce_type, act.target_x,
                          act.target_y]).astype(jnp.int32)
        out = out.at[idx].set(orow, mode="drop")
        train_done = train_done.at[jnp.where(active & (is_train > 0), s, n)].set(
            True, mode="drop")
        return ru, pa_pos, pa_cost, out, train_done, rflag

    out0 = jnp.zeros((n, 6), jnp.int32).at[:, 0].set(-1)
    carry = (jnp.zeros((size,), bool), pend_pos, pend_cost, out0, bs.train_done,
             jnp.zeros((n,), bool))
    _, _, _, out, train_done, rflag = jax.lax.fori_loop(0, batch_max(count), body, carry)
    bs = bs.replace(train_done=train_done, random=rflag)
    order, a_type, a_dir, a_ptype, a_tx, a_ty = (out[:, k] for k in range(6))
    accepted = order >= 0
    fill = own & ~state.busy & ~accepted
    listed = accepted | fill
    slots = P.argsort_valid(jnp.where(accepted, order, n + urank), listed)
    used = listed[slots]
    fill_s = fill[slots]
    a_none = a_type[slots] == NONE
    actions = ActionList(
        unit=jnp.where(used, slots, -1),
        action_type=jnp.where(used & ~fill_s, a_type[slots], NONE),
        direction=jnp.where(used & ~fill_s & ~a_none, a_dir[slots], 0),
        produce_type=jnp.where(used & ~fill_s, a_ptype[slots], 0),
        target_x=jnp.where(used & ~fill_s, a_tx[slots], 0),
        target_y=jnp.where(used & ~fill_s, a_ty[slots], 0),
        duration=jnp.where(used & (fill_s | a_none), WAIT, 0))
    return actions, bs


DIR_DX_J = jnp.asarray(DIR_DX, jnp.int32)
DIR_DY_J = jnp.asarray(DIR_DY, jnp.int32)


def policy(key, params: GameParams, state: GameState, bot_state: CoacState, player):
    """`policy(key, params, state, bot_state, player) -> (ActionList, bot_state)`."""
    return coac_policy(key, params, state, bot_state, player)
