"""The randomised bots (`jaxrts.agents.random_bots`) and their legal-action enumeration
(`jaxrts.agents.legal_actions`) against the Java originals of gym-microrts 0.6.0.

- Enumeration: `legal_actions` equals Java's `Unit.getUnitActions(gs)` list, in order, for every
  unit of every state of random Java games and of the hand-picked states.
- Distributions: in hand-picked states (workers next to resources and bases, a barracks able to
  train, units in attack range, crowded cells with pending reservations and cost contention),
  each free unit's action frequencies from the JAX bot match Java's (10,000 Java samples, 20,000
  JAX samples) by a chi-square test of homogeneity; each (bot, state, player) family is tested at
  alpha = 0.001 with a Bonferroni split over its units. Negative controls show the test rejects
  the wrong bot and a bot that ignores the reservations.
- Properties: jit/vmap (batched equals unbatched), every entry legal and consistent, whole games
  in the JAX engine without an invalid action.
- Win rates: RandomBiasedAI against the deterministic bots (needs `jaxrts.agents.registry`).
"""

from __future__ import annotations

import collections
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.agents import legal_actions as la
from jaxrts.agents import random_bots as rb
from jaxrts.env import game
from jaxrts.env.batching import vmap_games
from jaxrts.env.maps import load_map
from jaxrts.env.state import ATTACK, MOVE, NONE, PRODUCE
from jaxrts.env.units import TYPE_IDS, unit_type_table

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
JAVA_SAMPLES = 10_000
JAX_SAMPLES = 20_000
ALPHA = 1e-3
BOTS = ("RandomAI", "RandomBiasedAI", "RandomBiasedSingleUnitAI")
JAX_BOT = {"RandomAI": rb.random_ai, "RandomBiasedAI": rb.random_biased_ai,
           "RandomBiasedSingleUnitAI": rb.random_biased_single_unit_ai}


@functools.lru_cache(maxsize=None)
def params8():
    return load_map(MAP8)


# ------------------------------------------------------------------------------------------------
# Hand-picked states, written as `JavaGame.canonical()` snapshots.

_UTT = unit_type_table(1)
_MOVE_TIME = {t: int(_UTT.move_time[i]) for t, i in TYPE_IDS.items()}


def _unit(type_name, owner, x, y, resources=0, action=None):
    return {"type": TYPE_IDS[type_name], "owner": owner, "x": x, "y": y,
            "hp": int(_UTT.hp[TYPE_IDS[type_name]]), "resources": resources, "action": action}


def _move(type_name, direction, start=0):
    return {"type": MOVE, "param": direction, "produce_type": -1, "target_x": -1,
            "target_y": -1, "start": start, "duration": _MOVE_TIME[type_name]}


def _produce(direction, product, start=0):
    t = TYPE_IDS[product]
    return {"type": PRODUCE, "param": direction, "produce_type": t, "target_x": -1,
            "target_y": -1, "start": start, "duration": int(_UTT.produce_time[t])}


UP, RIGHT, DOWN, LEFT = range(4)

STATES = {
    # Workers next to resources (harvest) and to their base (return), a base and a worker able to
    # produce, a barracks able to train with one exit reserved by an enemy's pending move.
    "economy": dict(resources=[5, 3], walls=(), units=[
        _unit("Resource", -1, 0, 0, 10), _unit("Resource", -1, 0, 1, 10),
        _unit("Base", 0, 2, 1), _unit("Worker", 0, 1, 0), _unit("Worker", 0, 1, 1, 1),
        _unit("Worker", 0, 3, 1), _unit("Barracks", 0, 4, 4),
        _unit("Base", 1, 6, 6), _unit("Worker", 1, 5, 5, action=_move("Worker", UP)),
        _unit("Worker", 1, 7, 5)]),
    # Units in attack range: a light and a heavy with adjacent enemies, a ranged unit with
    # several targets in its disk (and a resource in it), both players able to act.
    "combat": dict(resources=[0, 0], walls=(), units=[
        _unit("Resource", -1, 5, 7, 5), _unit("Light", 0, 3, 3), _unit("Worker", 0, 2, 3),
        _unit("Heavy", 0, 4, 4), _unit("Ranged", 0, 5, 5), _unit("Base", 0, 0, 7),
        _unit("Worker", 1, 3, 2), _unit("Heavy", 1, 4, 3), _unit("Base", 1, 7, 7),
        _unit("Ranged", 1, 6, 5), _unit("Light", 1, 6, 2), _unit("Worker", 1, 2, 5, 1)]),
    # Crowded cells: two workers contending for one empty cell between walls, a cell reserved
    # by an own worker's pending move, a cell and a cost reserved by a pending base produce, and
    # stock contention between a barracks and two builders (stock 6, 1 reserved: a light and a
    # barracks do not both fit, nor two barracks).
    "crowded": dict(resources=[6, 0], walls=((2, 2), (0, 1), (4, 0), (4, 2)), units=[
        _unit("Worker", 0, 1, 1), _unit("Worker", 0, 3, 1),
        _unit("Worker", 0, 2, 0, action=_move("Worker", LEFT)),
        _unit("Barracks", 0, 6, 3), _unit("Base", 0, 6, 1, action=_produce(LEFT, "Worker")),
        _unit("Worker", 0, 5, 2), _unit("Worker", 0, 7, 2), _unit("Resource", -1, 0, 0, 5),
        _unit("Base", 1, 7, 7), _unit("Worker", 1, 6, 6)]),
}


def make_state(name):
    """The JAX `(params, state)` of a hand-picked state on an 8x8 board."""
    spec = STATES[name]
    params = params8()
    terrain = np.zeros((8, 8), np.int8)
    for x, y in spec["walls"]:
        terrain[y, x] = 1
    params = params.replace(terrain=jnp.asarray(terrain))
    units = spec["units"]
    canon = {"time": 0, "resources": list(spec["resources"]), "units": units,
             "assignment_order": [i for i, u in enumerate(units) if u["action"] is not None]}
    from jaxrts.validation import oracle

    return params, oracle.canonical_to_jax_state(canon, params)


# ------------------------------------------------------------------------------------------------
# Sampling helpers

def _java_entry_key(entry):
    x, y, t, param, ptype, tx, ty = entry
    return (x, y), (t, param, ptype, tx, ty)


@functools.partial(jax.jit, static_argnums=0)
def _sample_jax(policy, keys, params, state, player):
    return jax.vmap(lambda k: policy(k, params, state, (), player)[0])(keys)


def jax_counts(policy, params, state, player, samples=JAX_SAMPLES, seed=0):
    """Per free unit `(x, y)`: a Counter of action signatures over `samples` draws."""
    keys = jax.random.split(jax.random.key(seed), samples)
    al = jax.device_get(_sample_jax(policy, keys, params, state, jnp.int32(player)))
    xs, ys = np.asarray(state.x), np.asarray(state.y)
    counts = collections.defaultdict(collections.Counter)
    unit = np.asarray(al.unit)
    t = np.asarray(al.action_type)
    d, p = np.asarray(al.direction), np.asarray(al.produce_type)
    tx, ty, dur = np.asarray(al.target_x), np.asarray(al.target_y), np.asarray(al.duration)
    # Vectorised signatures: encode each entry as one integer, decode the distinct ones.
    m, i = np.nonzero(unit >= 0)
    s = unit[m, i]
    param = np.where(t == NONE, dur, np.where(t == ATTACK, -1, d))[m, i]
    ptype = np.where(t == PRODUCE, p, -1)[m, i]
    tgx = np.where(t == ATTACK, tx, -1)[m, i]
    tgy = np.where(t == ATTACK, ty, -1)[m, i]
    rows = np.stack([s, t[m, i], param, ptype, tgx, tgy], axis=1)
    uniq, cnt = np.unique(rows, axis=0, return_counts=True)
    for (slot, *sig), c in zip(uniq.tolist(), cnt.tolist()):
        counts[(int(xs[slot]), int(ys[slot]))][tuple(sig)] += c
    return counts


def java_counts(jg, bot, player, samples=JAVA_SAMPLES):
    from jaxrts.validation import oracle

    counts = collections.defaultdict(collections.Counter)
    for _ in range(samples):
        pa = bot.getAction(player, jg.gs)
        for e in oracle.player_action_entries(pa):
            pos, sig = _java_entry_key(e)
            counts[pos][sig] += 1
    return counts


def seeded_java_bot(name, seed):
    """A Java bot with every generator it draws from reseeded (the static Sampler and engine
    generators; the instance `r` of RandomBiasedSingleUnitAI). RandomAI makes a fresh unseeded
    `Random` per call and cannot be seeded."""
    from jaxrts.validation import oracle

    oracle.seed_java_random(seed)
    bot = oracle.make_bot(name)
    if name == "RandomBiasedSingleUnitAI":
        f = bot.getClass().getDeclaredField("r")
        f.setAccessible(True)
        f.get(bot).setSeed(seed + 1)
    return bot


def chi2_pvalue(a: collections.Counter, b: collections.Counter) -> float:
    """Chi-square test of homogeneity of two samples of categories. Categories whose expected
    count is below 5 in either sample are pooled into one bin (dropped if that bin is still
    too small); a single remaining category means both samples are constant: p = 1."""
    from scipy.stats import chi2_contingency

    cats = sorted(set(a) | set(b))
    table = np.array([[a[c] for c in cats], [b[c] for c in cats]], float)
    expected = table.sum(1, keepdims=True) * table.sum(0, keepdims=True) / table.sum()
    small = (expected < 5).any(axis=0)
    cols = [table[:, ~small]]
    if small.any():
        pooled = table[:, small].sum(axis=1, keepdims=True)
        pooled_exp = expected[:, small].sum(axis=1)
        if (pooled_exp >= 5).all():
            cols.append(pooled)
    table = np.concatenate(cols, axis=1)
    if table.shape[1] < 2:
        return 1.0
    return float(chi2_contingency(table, correction=False)[1])


def compare_counts(java, jax_, alpha=ALPHA):
    """Per unit p-values; the family (all units) is tested at `alpha` by Bonferroni. Returns
    `(ok, report)`. The two samples must also name the same units."""
    units = sorted(set(java) | set(jax_))
    report = {}
    for u in units:
        report[u] = chi2_pvalue(java.get(u, collections.Counter()),
                                jax_.get(u, collections.Counter()))
    threshold = alpha / max(len(units), 1)
    ok = set(java) == set(jax_) and all(p >= threshold for p in report.values())
    return ok, report


# ------------------------------------------------------------------------------------------------
# 1. The enumeration equals Java's `getUnitActions` (order included).

def _java_unit_actions(u, gs):
    out = []
    for ua in u.getUnitActions(gs):
        t = int(ua.getType())
        ut = ua.getUnitType()
        if t == ATTACK:
            out.append((t, -1, -1, int(ua.getLocationX()), int(ua.getLocationY())))
        elif t == NONE:
            out.append((t, int(ua.getDirection()), -1, -1, -1))
        else:
            out.append((t, int(ua.getDirection()), -1 if ut is None else int(ut.ID), -1, -1))
    return out


_LEGAL = jax.jit(la.legal_actions)


def assert_same_enumeration(jg, params, where):
    """Every player-owned unit's list, exactly. A ranged unit's attack options come in the cell
    scan order only when Java's position cache is ready and the map holds more than range^2
    units; otherwise Java walks the unit list, and only the attack part's order may differ."""
    state = jg.to_jax_state(params)
    legal = jax.device_get(_LEGAL(params, state))
    units = list(jg.pgs.getUnits())
    checked = 0
    for i, u in enumerate(units):
        if int(u.getPlayer()) < 0:
            continue
        java = _java_unit_actions(u, jg.gs)
        ours = la.java_list(legal, i)
        r = int(u.getType().attackRange)
        cell_scan = bool(jg.pgs.unitPositionCacheReady) and len(units) > r * r
        if r > 1 and not cell_scan:
            java = sorted(a for a in java if a[0] == ATTACK) + [a for a in java if a[0] != ATTACK]
            ours = sorted(a for a in ours if a[0] == ATTACK) + [a for a in ours if a[0] != ATTACK]
        assert ours == java, f"{where}: unit #{i} {u}: java={java} jax={ours}"
        checked += 1
    # Neutral units and empty slots have nothing (Java never enumerates them).
    neutral = [i for i, u in enumerate(units) if int(u.getPlayer()) < 0]
    assert not np.asarray(legal.valid)[neutral].any()
    assert not np.asarray(legal.valid)[len(units):].any()
    return checked


@pytest.mark.java
@pytest.mark.parametrize("name", sorted(STATES))
def test_enumeration_hand_picked_states(java, name):
    """Hand-picked states, with Java's position cache invalid (unit-list scan) and then valid
    (cell scan, the exact order of every attack option of the ranged units)."""
    from jaxrts.validation import oracle

    params, state = make_state(name)
    jg = oracle.JavaGame.from_jax_state(state, params)
    assert assert_same_enumeration(jg, params, name) > 0
    jg.pgs.resetUnitPositions()  # fills the cache with -1 (it was allocated as zeros)
    jg.pgs.computeUnitPositions()
    assert bool(jg.pgs.unitPositionCacheReady)
    assert assert_same_enumeration(jg, params, name + " (cache ready)") > 0


@pytest.mark.java
@pytest.mark.parametrize("map_path,cycles", [(MAP8, 400),
                                             ("maps/16x16/TwoBasesBarracks16x16.xml", 300)])
def test_enumeration_random_games(java, map_path, cycles):
    """Every unit of every state of a Java RandomBiasedAI self-play game (trained combat units
    included on the barracks map)."""
    from jaxrts.validation import oracle

    params = load_map(map_path)
    oracle.seed_java_random(7)
    jg = oracle.JavaGame(map_path)
    b0, b1 = oracle.make_bot("RandomBiasedAI"), oracle.make_bot("RandomBiasedAI")
    checked = 0
    for c in range(cycles):
        checked += assert_same_enumeration(jg, params, f"{map_path} cycle {c}")
        jg.step_bots(b0, b1)
        if jg.gameover():
            break
    assert checked > cycles


def test_layout_is_java_order():
    """The static layout: Java's groups in order, NONE last, 93 candidates."""
    assert la.NUM_CANDIDATES == 93
    order = "ABCDEFG"
    ranks = [order.index(g) for g in la.GROUP]
    assert ranks == sorted(ranks)
    assert la.CAND_TYPE[la.NONE_INDEX] == NONE
    # UTT v1 and v2 list produced types in ascending ID (the layout's PRODUCE order).
    from jaxrts.env.units import PRODUCES

    for products in PRODUCES.values():
        ids = [TYPE_IDS[p] for p in products]
        assert ids == sorted(ids)


def test_rows_equal_table():
    """`legal_actions_of` (the random bots enumerate one free unit at a time) gives exactly the
    full table's rows, for any slots in any order and shape (dead slots and neutral units
    included), in every hand-picked state and in states along a whole JAX game."""
    rows_of = jax.jit(la.legal_actions_of)
    rng = np.random.default_rng(0)

    def check(params, state):
        table = jax.device_get(_LEGAL(params, state))
        slots = rng.permutation(params.num_slots)[:12].reshape(3, 4)
        rows = jax.device_get(rows_of(params, state, jnp.asarray(slots)))
        for f in ("valid", "target_x", "target_y", "position", "cost"):
            np.testing.assert_array_equal(getattr(rows, f), getattr(table, f)[slots], err_msg=f)
        alive = np.nonzero(np.asarray(state.alive))[0]
        one = jax.device_get(rows_of(params, state, jnp.int32(alive[-1])))
        np.testing.assert_array_equal(one.valid, table.valid[alive[-1]])
        return int(table.valid[alive].sum())

    for name in sorted(STATES):
        assert check(*make_state(name)) > 0
    params = params8()
    pol = jax.jit(rb.random_biased_ai)
    state = game.init(params)
    key = jax.random.key(2)
    for t in range(120):
        key, k0, k1 = jax.random.split(key, 3)
        a0, _ = pol(k0, params, state, (), 0)
        a1, _ = pol(k1, params, state, (), 1)
        state, _ = jax.jit(game.step_and_reset)(params, state, a0, a1)
        if t % 30 == 29:
            check(params, state)


# ------------------------------------------------------------------------------------------------
# 2. Per-unit action frequencies match Java's (chi-square, alpha = 0.001 per family).

FREQ_CASES = [("economy", 0), ("combat", 0), ("combat", 1), ("crowded", 0)]


@pytest.mark.java
@pytest.mark.parametrize("bot", BOTS)
@pytest.mark.parametrize("name,player", FREQ_CASES, ids=[f"{n}-p{p}" for n, p in FREQ_CASES])
def test_frequencies_match_java(java, bot, name, player):
    from jaxrts.validation import oracle

    params, state = make_state(name)
    jg = oracle.JavaGame.from_jax_state(state, params)
    java_c = java_counts(jg, seeded_java_bot(bot, 11), player)
    jax_c = jax_counts(JAX_BOT[bot], params, state, player)
    ok, report = compare_counts(java_c, jax_c)
    detail = {u: (round(p, 5), dict(java_c[u].most_common(4)), dict(jax_c[u].most_common(4)))
              for u, p in report.items()}
    assert ok, f"{bot} {name} player {player}: p-values {detail}"
    # Every free own unit appears in every Java sample exactly once (no unit skipped).
    free = [(u["x"], u["y"]) for u in STATES[name]["units"]
            if u["owner"] == player and u["action"] is None]
    assert sorted(java_c) == sorted(free)
    assert all(sum(c.values()) == JAVA_SAMPLES for c in java_c.values())


@pytest.mark.java
def test_frequency_test_rejects_wrong_bots(java, monkeypatch):
    """Negative controls: the same test rejects RandomAI's uniform draws against Java's
    RandomBiasedAI (the bias weights), and a RandomBiasedAI that ignores the in-progress
    reservations (a pending move and produce hold cells and cost in the crowded state)."""
    from jaxrts.validation import oracle

    params, state = make_state("economy")
    jg = oracle.JavaGame.from_jax_state(state, params)
    java_c = java_counts(jg, seeded_java_bot("RandomBiasedAI", 3), 0)
    ok, _ = compare_counts(java_c, jax_counts(rb.random_ai, params, state, 0))
    assert not ok

    params, state = make_state("crowded")
    jg = oracle.JavaGame.from_jax_state(state, params)
    java_c = java_counts(jg, seeded_java_bot("RandomBiasedAI", 4), 0)
    ok, _ = compare_counts(java_c, jax_counts(rb.random_biased_ai, params, state, 0))
    assert ok

    def no_pending(params, state):
        size = rb._reservation_space(params)
        return jnp.zeros((size,), bool), jnp.zeros((2,), jnp.int32)

    monkeypatch.setattr(rb, "_pending", no_pending)
    # A new function object, so the jitted sampler traces the patched bot afresh.
    mutant = functools.partial(rb.random_biased_ai)
    ok, report = compare_counts(java_c, jax_counts(mutant, params, state, 0))
    assert not ok, report


# ------------------------------------------------------------------------------------------------
# 3. Properties without Java: legality, consistency, batching, whole games.

def _entries(al):
    al = jax.device_get(al)
    return [tuple(int(np.asarray(getattr(al, f))[i]) for f in (
        "unit", "action_type", "direction", "produce_type", "target_x", "target_y", "duration"))
        for i in range(al.unit.shape[0]) if int(al.unit[i]) >= 0]


@pytest.mark.parametrize("bot", BOTS)
@pytest.mark.parametrize("name", sorted(STATES))
def test_lists_are_legal_and_consistent(bot, name):
    """For many draws: the list names each free own unit once (in unit order, the chosen unit
    first for SingleUnit), every entry is in its unit's legal list, no two entries reserve one
    position nor a pending one, the accepted produce costs fit the stock, and SingleUnit moves at
    most one unit (the others NONE(10))."""
    params, state = make_state(name)
    legal = jax.device_get(la.legal_actions(params, state))
    keys = jax.random.split(jax.random.key(5), 200)
    batch = jax.device_get(_sample_jax(JAX_BOT[bot], keys, params, state, jnp.int32(0)))
    free = [s for s in np.argsort(np.asarray(state.creation_key))
            if state.alive[s] and not state.busy[s] and int(state.owner[s]) == 0]
    from jaxrts.env import issue as issue_lib

    pend_pos, pend_cost = jax.device_get(issue_lib.pending_reservations(params, state))
    pending = set(int(p) for p in pend_pos if p >= 0)
    for m in range(len(keys)):
        entries = _entries(jax.tree.map(lambda a: a[m], batch))
        units = [e[0] for e in entries]
        if bot == "RandomBiasedSingleUnitAI":
            assert sorted(units) == sorted(free) and units[1:] == [u for u in free
                                                                   if u != units[0]]
            assert all(e[1] == NONE and e[6] == 10 for e in entries[1:])
        else:
            assert units == [int(u) for u in free]
        used = set(pending)
        cost = int(pend_cost[0])
        for s, t, d, p, tx, ty, dur in entries:
            cands = [k for k in np.nonzero(legal.valid[s])[0]
                     if la.CAND_TYPE[k] == t and (
                         (t == ATTACK and legal.target_x[s, k] == tx and legal.target_y[s, k] == ty)
                         or (t == NONE and dur == la.NONE_DURATION)
                         or (t not in (ATTACK, NONE) and la.CAND_DIR[k] == d
                             and (t != PRODUCE or la.CAND_PTYPE[k] == p)))]
            assert len(cands) == 1, (s, t, d, p, tx, ty, dur)
            pos = int(legal.position[s, cands[0]])
            if pos >= 0:
                assert pos not in used
                used.add(pos)
            cost += int(legal.cost[s, cands[0]])
        assert cost <= int(state.player_resources[0])


def test_padded_map_same_enumeration():
    """On a map padded to a larger grid (10x10 around the true 8x8), every unit has the same
    legal list and the same reserved positions: padding cells are never targets."""
    from jaxrts.validation import oracle

    small = params8()
    padded = load_map(MAP8, pad_to=(10, 10))
    canon = {"time": 0, "resources": [5, 3], "units": STATES["economy"]["units"],
             "assignment_order": [i for i, u in enumerate(STATES["economy"]["units"])
                                  if u["action"] is not None]}
    a = jax.device_get(la.legal_actions(small, oracle.canonical_to_jax_state(canon, small)))
    b = jax.device_get(la.legal_actions(padded, oracle.canonical_to_jax_state(canon, padded)))
    for i in range(len(canon["units"])):
        assert la.java_list(a, i) == la.java_list(b, i)
        np.testing.assert_array_equal(np.where(a.valid[i], a.position[i], -9),
                                      np.where(b.valid[i], b.position[i], -9))
    # Units on the true board's right/bottom edge see no move into the padding.
    units = [dict(u) for u in canon["units"]] + [_unit("Worker", 0, 7, 7)]
    state = oracle.canonical_to_jax_state(dict(canon, units=units), padded)
    c = jax.device_get(la.legal_actions(padded, state))
    moves = [e for e in la.java_list(c, len(units) - 1) if e[0] == MOVE]
    assert moves == [(MOVE, 0, -1, -1, -1), (MOVE, 3, -1, -1, -1)]


def test_empty_list_without_free_units():
    """`canExecuteAnyAction` false: nothing is returned."""
    params, state = make_state("combat")
    state = state.replace(busy=state.busy | (state.owner == 0))
    for bot in BOTS:
        al, bs = JAX_BOT[bot](jax.random.key(0), params, state, (), 0)
        assert not np.any(np.asarray(al.unit) >= 0), bot
        assert bs == ()


@pytest.mark.parametrize("bot", BOTS)
def test_batched_equals_unbatched(bot):
    """`vmap_games` over different states (its loops run to the batch's largest trip count) and
    plain `jax.vmap` give each game exactly its unbatched list for the same key."""
    params = params8()
    names = sorted(STATES)
    states = []
    for name in names:
        p, s = make_state(name)
        states.append(s)
    walls = [make_state(n)[0].terrain for n in names]
    batch_params = jax.tree.map(lambda *a: jnp.stack(a), *[params.replace(terrain=w)
                                                          for w in walls])
    batch_state = jax.tree.map(lambda *a: jnp.stack(a), *states)
    keys = jax.random.split(jax.random.key(9), len(names))
    pol = JAX_BOT[bot]

    def one(k, p, s):
        return pol(k, p, s, (), jnp.int32(0))[0]

    fast = jax.jit(vmap_games(one))(keys, batch_params, batch_state)
    plain = jax.jit(jax.vmap(one))(keys, batch_params, batch_state)
    for i in range(len(names)):
        single = jax.jit(one)(keys[i], jax.tree.map(lambda a: a[i], batch_params), states[i])
        for got in (fast, plain):
            for f in ("unit", "action_type", "direction", "produce_type", "target_x",
                      "target_y", "duration"):
                np.testing.assert_array_equal(np.asarray(getattr(got, f))[i],
                                              np.asarray(getattr(single, f)), err_msg=f)


def test_whole_games_issue_no_invalid_action():
    """Nine games on basesWorkers8x8A for 200 cycles, one per ordered pair of the three bots,
    vmapped with the engine (one compile: every game computes all three lists per seat and
    keeps its pair's): no entry is ever invalid (the enumeration is the engine's legality), and
    every bot acts (not only NONEs)."""
    params = params8()
    pols = [JAX_BOT[b] for b in BOTS]

    def choose(which, key, st, player):
        lists = [pol(k, params, st, (), player)[0]
                 for pol, k in zip(pols, jax.random.split(key, len(pols)))]
        return jax.tree.map(lambda *a: jnp.stack(a)[which], *lists)

    def play(pair, key):
        def step(st, k):
            k0, k1 = jax.random.split(k)
            a0 = choose(pair[0], k0, st, 0)
            a1 = choose(pair[1], k1, st, 1)
            st2, info = game.step_and_reset(params, st, a0, a1)
            acted = jnp.sum((a0.unit >= 0) & (a0.action_type != NONE))
            return st2, (jnp.any(info.invalid), acted)
        return jax.lax.scan(step, game.init(params), jax.random.split(key, 200))[1]

    pairs = jnp.array([(i, j) for i in range(3) for j in range(3)], jnp.int32)
    invalid, acted = jax.jit(vmap_games(play))(pairs, jax.random.split(jax.random.key(1), 9))
    assert not np.any(np.asarray(invalid))
    acted = np.asarray(acted).sum(axis=1)
    for i, bot in enumerate(BOTS):
        assert acted[3 * i: 3 * i + 3].min() > 0, (bot, acted)


# ------------------------------------------------------------------------------------------------
# 4. RandomBiasedAI's win rate against each deterministic bot equals Java's (two-proportion test).

MAP16 = "maps/16x16/basesWorkers16x16A.xml"
WIN_ALPHA = 0.01


@functools.lru_cache(maxsize=None)
def _jax_games(num_envs: int, cap: int):
    """A jitted `(params, spec, seat, key) -> winners` of `num_envs` games of RandomBiasedAI
    against deterministic bots, each game with its own bot (`spec`, batched) and RandomBiasedAI's
    own seat (`seat`, 0 or 1): both bots choose on the same state, player 0's list is issued,
    then player 1's, then one cycle (the loop of `runner.play_games` and of Java's
    `tests.Experimenter`), to game over or `cap`. Bots and seats are traced, so one compile
    serves every pairing of a map."""
    from jaxrts.agents.abstraction import init_bot_state
    from jaxrts.agents.rush import scripted_policy

    def one_cycle(params, spec, seat, state, bs, key):
        kr, ks = jax.random.split(key)
        a_r, _ = rb.random_biased_ai(kr, params, state, (), seat)
        a_s, bs = scripted_policy(spec, ks, params, state, bs, 1 - seat)
        pick = lambda x, y: jnp.where(seat == 0, x, y)  # noqa: E731
        a0 = jax.tree.map(pick, a_r, a_s)
        a1 = jax.tree.map(pick, a_s, a_r)
        new, info = game.step(params, state, a0, a1)
        return new, bs, info.terminated | (new.time >= cap), info.winner

    def run(params, spec, seat, key):
        step_all = vmap_games(one_cycle, in_axes=(None, 0, 0, 0, 0, 0))
        state = jax.vmap(lambda _: game.init(params))(jnp.arange(num_envs))
        bs = jax.vmap(lambda _: init_bot_state(params))(jnp.arange(num_envs))
        done = jnp.zeros((num_envs,), bool)
        winner = jnp.full((num_envs,), -1, jnp.int8)

        def body(c):
            t, key, state, bs, done, winner = c
            key, sub = jax.random.split(key)
            new, nbs, stop, win = step_all(params, spec, seat, state, bs,
                                           jax.random.split(sub, num_envs))
            keep = lambda a, b: jnp.where(  # noqa: E731
                done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b)
            state, bs = jax.tree.map(keep, state, new), jax.tree.map(keep, bs, nbs)
            winner = jnp.where(done, winner, win)
            return t + 1, key, state, bs, done | stop, winner

        c = jax.lax.while_loop(lambda c: (c[0] < cap) & ~jnp.all(c[4]), body,
                               (jnp.int32(0), key, state, bs, done, winner))
        return c[5]

    return jax.jit(run)


def jax_wins(map_path, bots, games_per_side, batch_bots, cap=None, seed=0):
    """RandomBiasedAI's `{bot: (wins, draws)}` in `2 * games_per_side` JAX games against each
    of `bots`, half on each seat, to game over or `cap` cycles (default the map's Table 6.1
    cap). `batch_bots`: all bots' games in one batch (one call; it runs to its longest game),
    else one call per bot (its games stop as soon as they end). A call's key depends on its
    first bot's place in the registry, not on the other bots asked for, so a bot's games are
    the same whether it is asked for alone or first of several."""
    from jaxrts.agents import registry

    rank = {b: i for i, b in enumerate(registry.DETERMINISTIC)}

    params = load_map(map_path)
    cap = int(params.max_cycles) if cap is None else cap
    groups = [list(bots)] if batch_bots else [[b] for b in bots]
    out = {}
    for group in groups:
        per_bot = 2 * games_per_side
        spec = jax.tree.map(lambda *a: jnp.repeat(jnp.stack(a), per_bot, axis=0),
                            *[registry.get_bot(b).spec for b in group])
        seat = jnp.tile(jnp.repeat(jnp.arange(2, dtype=jnp.int32), games_per_side), len(group))
        key = jax.random.fold_in(jax.random.key(seed), rank[group[0]])
        run = _jax_games(per_bot * len(group), cap)
        winner = np.asarray(run(params, spec, seat, key)).reshape(len(group), per_bot)
        seats = np.asarray(seat).reshape(len(group), per_bot)
        for b, w, st in zip(group, winner, seats):
            out[b] = (int(np.sum(w == st)), int(np.sum(w < 0)))
    return out


def java_game(bot0, bot1, map_path, cap, seed):
    """One Java game in `tests.Experimenter`'s loop (both choose, issue p0, issue p1, cycle) to
    game over or the cap; the static generators reseeded first, so it repeats. Returns the
    winner (-1: draw or cap)."""
    from jaxrts.validation import oracle

    J = oracle.java_classes()
    oracle.seed_java_random(seed)
    J.Unit.next_ID = 0
    utt = J.UnitTypeTable()
    gs = J.GameState(J.PhysicalGameState.load(str(oracle.resolve_java_map(map_path)), utt), utt)
    b0, b1 = _java_bot(bot0, utt), _java_bot(bot1, utt)
    while not gs.gameover() and gs.getTime() < cap:
        pa0 = b0.getAction(0, gs)
        pa1 = b1.getAction(1, gs)
        gs.issueSafe(pa0)
        gs.issueSafe(pa1)
        gs.cycle()
    return int(gs.winner())


def _java_bot(name, utt):
    """A fresh Java bot: by the oracle's name, else by its fully qualified class (built with the
    UTT; e.g. WorkerRushPlusPlus, which the oracle's list lacks)."""
    from jaxrts.validation import oracle

    if "." not in name:
        return oracle.make_bot(name, utt)
    return oracle.java_classes().jpype.JClass(name)(utt)


def java_wins(map_path, bot, games_per_side, cap=None, seed=0):
    from jaxrts.agents import registry

    cap = int(load_map(map_path).max_cycles) if cap is None else cap
    java_name = registry.get_bot(bot).java_class
    wins = draws = 0
    for seat in (0, 1):
        for g in range(games_per_side):
            pair = ("RandomBiasedAI", java_name) if seat == 0 else (java_name, "RandomBiasedAI")
            w = java_game(*pair, map_path, cap, seed + 1000 * seat + g)
            wins += int(w == seat)
            draws += int(w < 0)
    return wins, draws


def two_proportion_pvalue(k1, n1, k2, n2) -> float:
    """Two-sided pooled two-proportion z-test; 1 when both samples are all-or-nothing alike."""
    from scipy.stats import norm

    p = (k1 + k2) / (n1 + n2)
    if p in (0.0, 1.0):
        return 1.0
    z = (k1 / n1 - k2 / n2) / np.sqrt(p * (1 - p) * (1 / n1 + 1 / n2))
    return float(2 * norm.sf(abs(z)))


def check_win_rates(map_path, bots, games_per_side, batch_bots, cap=None):
    """Both engines' RandomBiasedAI win counts against each bot, same games per side and cap
    (a game still running at the cap is a draw in both), compared at `WIN_ALPHA`."""
    report = {}
    jax_res = jax_wins(map_path, list(bots), games_per_side, batch_bots, cap)
    for bot in bots:
        jw, jd = jax_res[bot]
        vw, vd = java_wins(map_path, bot, games_per_side, cap)
        n = 2 * games_per_side
        report[bot] = dict(jax=f"{jw}/{n} (draws {jd})", java=f"{vw}/{n} (draws {vd})",
                           p=round(two_proportion_pvalue(jw, n, vw, n), 4))
    print(f"\nRandomBiasedAI win rates on {map_path}: {report}")
    bad = {b: r for b, r in report.items() if r["p"] < WIN_ALPHA}
    assert not bad, f"{map_path}: win rates differ from Java's: {bad} (all: {report})"
    return report


def test_two_proportion_test():
    assert two_proportion_pvalue(0, 100, 0, 100) == 1.0
    assert two_proportion_pvalue(50, 100, 50, 100) == pytest.approx(1.0)
    assert two_proportion_pvalue(30, 100, 60, 100) < 1e-4
    assert 0.05 < two_proportion_pvalue(40, 100, 50, 100) < 0.2


# CI: basesWorkers8x8A, two rush opponents (RandomBiasedAI never beats WorkerRush and sometimes
# beats RangedRush), 5 games per side, each seat's games in one batch, capped at 1500 cycles
# (the Java games of this pairing end within ~900; the defense bots can stall to the 3000 cap,
# which is too long for CI and left to the slow test).
CI_OPPONENTS = ("WorkerRush", "RangedRush")


@pytest.mark.java
def test_win_rates_match_java_ci(java):
    check_win_rates(MAP8, CI_OPPONENTS, games_per_side=5, batch_bots=True, cap=1500)


def _deterministic_bots():
    from jaxrts.agents import registry

    return list(registry.DETERMINISTIC)


@pytest.mark.slow
@pytest.mark.java
@pytest.mark.parametrize("bot", _deterministic_bots())
@pytest.mark.parametrize("map_path", [MAP8, MAP16], ids=["basesWorkers8x8A", "basesWorkers16x16A"])
def test_win_rates_match_java(java, map_path, bot):
    """The issue's check: 100 games per deterministic bot (50 per side) on each map, to the
    map's Table 6.1 cap, one test per (map, bot) so a failure names its pair. The JAX games of
    one bot are one batch that stops when its last game ends (one compile per map serves every
    bot: bots and seats are traced)."""
    check_win_rates(map_path, [bot], games_per_side=50, batch_bots=False)
