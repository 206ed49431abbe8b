"""The bot registry, the policy contract, the batched runner, and the shared primitives the bots
are built from (no Java needed; the Java parity of whole games is in test_bot_parity.py)."""

from __future__ import annotations

import collections

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrts.agents import abstraction, primitives, registry, runner
from jaxrts.agents.abstraction import AA_ATTACK, AA_TRAIN, Orders, apply_orders, init_bot_state
from jaxrts.env import game
from jaxrts.env.batching import vmap_games
from jaxrts.env.maps import load_map
from jaxrts.env.state import ActionList

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
# One compiled runner per batch size (bot specs are traced arguments).
PLAY = jax.jit(runner.play_games, static_argnames=("num_envs", "max_cycles", "record"))


@pytest.fixture(scope="module")
def params8():
    return load_map(MAP8)


def test_names_and_aliases():
    for name in ("passiveAI", "workerRushAI", "lightRushAI", "POLightRush", "POWorkerRush",
                 "POHeavyRush", "PORangedRush", "WorkerRush", "LightRush", "HeavyRush",
                 "RangedRush", "WorkerDefense", "LightDefense", "HeavyDefense", "RangedDefense",
                 "WorkerRushPlusPlus", "PassiveAI"):
        assert registry.get_bot(name).deterministic, name
    assert registry.get_bot("polightrush").spec is registry.get_bot("LightRush").spec
    assert registry.get_bot("POLightRush").java_class.endswith("partialobservability.POLightRush")
    assert len(registry.DETERMINISTIC) == 10
    with pytest.raises(ValueError, match="unknown bot 'NoSuchBot'"):
        registry.get_bot("NoSuchBot")


def test_random_bots_are_registered_when_present():
    try:
        from jaxrts.agents.random_bots import RANDOM_BOTS
    except ImportError:
        pytest.skip("jaxrts.agents.random_bots is not there")
    # gym's randomAI is RandomBiasedSingleUnitAI; Java's RandomAI is RandomAI.
    assert registry.get_bot("randomAI").java_class == "ai.RandomBiasedSingleUnitAI"
    assert registry.get_bot("RandomAI").java_class == "ai.RandomAI"
    assert registry.get_bot("randomBiasedAI").policy is RANDOM_BOTS["randomBiasedAI"]
    assert not registry.get_bot("randomBiasedAI").deterministic


def test_policy_contract(params8):
    """policy(key, params, state, bot_state, player) -> (ActionList of num_slots entries,
    bot_state of the same structure); pure (same inputs, same outputs); jittable."""
    bot = registry.get_bot("WorkerRush")
    state = game.init(params8)
    bs = bot.init_bot_state(params8)
    fn = jax.jit(bot.policy, static_argnums=())
    al, bs2 = fn(jax.random.PRNGKey(0), params8, state, bs, 1)
    assert isinstance(al, ActionList) and al.unit.shape == (params8.num_slots,)
    assert jax.tree.structure(bs2) == jax.tree.structure(bs)
    al_b, _ = fn(jax.random.PRNGKey(1), params8, state, bs, 1)
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(al), jax.tree.leaves(al_b)))
    # At t=0 player 1 owns a base and a worker, both free: WorkerRush's base trains a worker
    # (PRODUCE) and the worker walks to the resource (MOVE).
    used = np.asarray(al.unit) >= 0
    assert used.sum() == 2
    assert sorted(np.asarray(al.action_type)[used].tolist()) == [1, 4]  # a MOVE and a PRODUCE


def test_passive_idles_every_free_unit_for_ten_cycles(params8):
    state = game.init(params8)
    al, bs = registry.get_bot("PassiveAI").policy(None, params8, state, init_bot_state(params8), 0)
    used = np.asarray(al.unit) >= 0
    own = np.nonzero(np.asarray(state.alive) & (np.asarray(state.owner) == 0))[0]
    assert np.asarray(al.unit)[used].tolist() == sorted(own.tolist(),
                                                        key=lambda s: int(state.creation_key[s]))
    assert (np.asarray(al.action_type)[used] == 0).all()
    assert (np.asarray(al.duration)[used] == 10).all()
    assert int(jnp.sum(bs.seq >= 0)) == 0


def test_table_keeps_first_insertion_order(params8):
    """LinkedHashMap semantics: a re-assigned unit keeps its place, new units go to the end in
    call order (phase, then unit order)."""
    state = game.init(params8)
    n = params8.num_slots
    bs = init_bot_state(params8)
    slots = np.nonzero(np.asarray(state.alive) & (np.asarray(state.owner) >= 0))[0][:3]
    a, b, c = (int(s) for s in slots)
    one = lambda s: jnp.arange(n) == s  # noqa: E731
    o = Orders.empty(n).add(one(b), 0, AA_TRAIN, utype=3).add(one(a), 1, AA_ATTACK, target=c)
    bs = apply_orders(state, bs, o)
    assert (int(bs.seq[b]), int(bs.seq[a])) == (0, 1)
    o = Orders.empty(n).add(one(c), 0, AA_TRAIN, utype=3).add(one(b), 1, AA_ATTACK, target=a)
    bs = apply_orders(state, bs, o)
    assert (int(bs.seq[b]), int(bs.seq[a]), int(bs.seq[c])) == (0, 1, 2)
    assert int(bs.kind[b]) == AA_ATTACK and int(bs.target[b]) == a


def test_ring_search_order(params8):
    """`findBuildingPosition`'s ring order (spec §1.6) against a direct transcription."""
    W = H = 8
    for dx, dy in ((3, 3), (0, 0), (7, 2)):
        order = np.asarray(primitives.ring_order(params8, dx, dy)).reshape(H, W)
        seen, ref = set(), []
        for l in range(1, max(W, H)):
            cells = []
            if dy - l >= 0:
                cells += [(x, dy - l) for x in range(dx - l, dx + l + 1)]
            if dx + l < W:
                cells += [(dx + l, y) for y in range(dy - l, dy + l + 1)]
            if dy + l < H:
                cells += [(x, dy + l) for x in range(dx - l, dx + l + 1)]
            if dx - l >= 0:
                cells += [(dx - l, y) for y in range(dy - l, dy + l + 1)]
            for x, y in cells:
                if 0 <= x < W and 0 <= y < H and (x, y) not in seen:
                    seen.add((x, y))
                    ref.append((x, y))
        got = sorted(((int(order[y, x]), (x, y)) for y in range(H) for x in range(W)
                      if order[y, x] < primitives.BIG))
        assert [c for _, c in got] == ref


def test_first_min_breaks_ties_by_unit_order():
    valid = jnp.array([True, True, True, False])
    value = jnp.array([3, 1, 1, 0])
    ckey = jnp.array([0, 9, 4, 1])
    idx, exists, v = primitives.first_min(valid, value, ckey)
    assert (int(idx), bool(exists), int(v)) == (2, True, 1)


def test_runner_games_are_independent_of_their_batch(params8):
    """One bot pairing per game: each game's result does not depend on the other games of the
    batch or on its position in it (one compiled program, the specs permuted)."""
    names = [("WorkerRush", "LightRush"), ("LightRush", "WorkerRush"), ("PassiveAI", "WorkerRush")]

    def specs(pairs, side):
        return jax.tree.map(lambda *a: jnp.stack(a),
                            *[registry.get_bot(p[side]).spec for p in pairs])

    res = PLAY(params8, specs(names, 0), specs(names, 1), num_envs=3, max_cycles=400)
    perm = [2, 0, 1]
    shuffled = [names[i] for i in perm]
    res2 = PLAY(params8, specs(shuffled, 0), specs(shuffled, 1), num_envs=3, max_cycles=400)
    for k, i in enumerate(perm):
        assert (int(res2.cycles[k]), int(res2.winner[k])) == (int(res.cycles[i]),
                                                              int(res.winner[i])), names[i]
    # WorkerRush beats PassiveAI well within the cap; on this map the WorkerRush-LightRush games
    # end too (the exact lengths and winners are checked against Java in test_bot_parity.py).
    assert int(res.winner[2]) == 1 and int(res.cycles[2]) < 400
    assert np.asarray(res.over).all()


def test_runner_accepts_policy_callables_and_stops_at_the_cap(params8):
    """A plain policy callable works as a bot; games nobody finishes stop at the cap."""
    def idle(key, params, state, bot_state, player):
        return ActionList.empty(params.num_slots), bot_state

    res = runner.play_games(params8, idle, idle, 2, max_cycles=30)
    assert np.asarray(res.cycles).tolist() == [30, 30]
    assert np.asarray(res.winner).tolist() == [-1, -1] and not np.asarray(res.over).any()
    with pytest.raises(TypeError, match="BotSpec or a policy"):
        runner.play_games(params8, "WorkerRush", idle, 1, max_cycles=10)


def test_ranked_queries_agree_with_first_min():
    """The one-pass nearest-unit query and the in-mask ranks equal the direct definitions."""
    rng = np.random.default_rng(0)
    n = 40
    for _ in range(20):
        alive = rng.random(n) < 0.7
        ckey = rng.permutation(200)[:n]
        state = type("S", (), {})()
        state.alive, state.creation_key = jnp.asarray(alive), jnp.asarray(ckey)
        rank, order = primitives.unit_rank(state)
        valid = jnp.asarray(alive & (rng.random((n, n)) < 0.3))
        value = jnp.asarray(rng.integers(0, 6, (n, n)))
        a = primitives.first_min(valid, value, jnp.asarray(ckey)[None, :])
        b = primitives.first_min_ranked(valid, value, rank[None, :], order)
        ex = np.asarray(a[1])
        assert np.array_equal(ex, np.asarray(b[1]))
        assert np.array_equal(np.asarray(a[0])[ex], np.asarray(b[0])[ex])
        assert np.array_equal(np.asarray(a[2])[ex], np.asarray(b[2])[ex])
        mask = alive & (rng.random(n) < 0.5)
        within = np.asarray(primitives.rank_within(jnp.asarray(mask), order))
        expect = {s: i for i, s in enumerate(sorted(np.nonzero(mask)[0], key=lambda s: ckey[s]))}
        assert all(within[s] == r for s, r in expect.items())


def test_argsort_valid_is_a_stable_masked_argsort():
    """The packed single-key sort and its exact fallback (keys too far apart to pack) both equal
    a stable argsort of `where(valid, key, BIG)`, ties included."""
    rng = np.random.default_rng(1)
    n = 64
    for spread in (50, 10**9):  # packed path; fallback path
        for _ in range(10):
            key = rng.integers(0, spread, n)
            key[rng.integers(0, n, 8)] = key[0]  # ties
            valid = rng.random(n) < 0.6
            got = np.asarray(primitives.argsort_valid(jnp.asarray(key, jnp.int32),
                                                      jnp.asarray(valid)))
            want = np.argsort(np.where(valid, key, np.iinfo(np.int32).max), kind="stable")
            assert np.array_equal(got, want), (spread, key, valid)


def test_listed_in_key_order_is_the_argsort_of_the_valid_slots_then_minus_one():
    """The min-extraction list (packed keys) and its sort fallback (keys too far apart) both give
    the valid slots in stable key order, then -1; also batched under `vmap_games`, where each
    game's list stops at its own count while the loop runs to the batch's largest."""
    rng = np.random.default_rng(3)
    n = 64
    big = np.iinfo(np.int32).max
    for spread in (50, 10**9):
        keys, valids, wants = [], [], []
        for density in (0.0, 0.05, 0.6, 1.0):
            key = rng.integers(0, spread, n)
            key[rng.integers(0, n, 8)] = key[0]  # ties
            valid = rng.random(n) < density
            want = np.argsort(np.where(valid, key, big), kind="stable")
            want = np.where(np.arange(n) < valid.sum(), want, -1)
            got = np.asarray(primitives.listed_in_key_order(jnp.asarray(key, jnp.int32),
                                                            jnp.asarray(valid)))
            assert np.array_equal(got, want), (spread, density)
            keys.append(key), valids.append(valid), wants.append(want)
        batched = vmap_games(primitives.listed_in_key_order)(jnp.asarray(np.stack(keys), jnp.int32),
                                                             jnp.asarray(np.stack(valids)))
        assert np.array_equal(np.asarray(batched), np.stack(wants)), spread


def test_a_fill_list_issues_as_the_per_entry_loop_does(params8):
    """`ActionList.fill` (PassiveAI's list) is issued without the per-entry loop; on every cycle
    of a WorkerRush vs LightRush game, both players' fill lists give the loop's state and trace,
    on the pre-issue state and after the other player's list was issued (this cycle's
    assignments stored, sequence numbers advanced). The list also names a busy unit there, which
    both ways ignore."""
    import dataclasses

    from jaxrts.env import issue as issue_lib

    n = params8.num_slots
    bots = [registry.get_bot(name) for name in ("WorkerRush", "LightRush")]
    mem = [b.init_bot_state(params8) for b in bots]
    act = jax.jit(lambda i, s, bs, p: bots[i].policy(None, params8, s, bs, p), static_argnums=0)
    issue = jax.jit(lambda s, a, p: issue_lib.issue_action_list(
        params8, s, p, a, issue_lib.IssueTrace.empty(n)))

    def with_busy_unit(fill, state, p):
        busy = np.flatnonzero(np.asarray(state.alive & state.busy & (state.owner == p)))
        unit = np.asarray(fill.unit).copy()
        free = np.flatnonzero(unit < 0)
        if len(busy) and len(free):
            unit[free[0]] = busy[0]
        return fill.replace(unit=jnp.asarray(unit, jnp.int32),
                            duration=jnp.where(jnp.asarray(unit) >= 0, 10, 0))

    step = jax.jit(lambda s, a0, a1: game.step(params8, s, a0, a1)[0])
    state = game.init(params8)
    checked = stored = 0
    for _ in range(80):
        lists = []
        for p in (0, 1):
            a, mem[p] = act(p, state, mem[p], p)
            lists.append(a)
        after_p0, _ = issue(state, lists[0], 0)
        for p, on in ((0, state), (1, state), (1, after_p0)):
            fill = with_busy_unit(abstraction.fill_only_actions(params8, on, p), on, p)
            assert fill.fill
            fast = issue(on, fill, p)
            loop = issue(on, dataclasses.replace(fill, fill=False), p)
            for a, b in zip(jax.tree.leaves(fast), jax.tree.leaves(loop)):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            checked += 1
            stored += int(np.sum(np.asarray(fast[0].busy) & ~np.asarray(on.busy)))
        state = step(state, lists[0], lists[1])
    assert checked == 240 and stored >= 20, stored  # the fills did store assignments


def test_nearest_unit_equals_first_min_over_distances(params8):
    """The distance-transform nearest-unit query equals Java's scan (`first_min` over the
    Manhattan distances from each unit, ties by unit order) on random boards, ties included."""
    rng = np.random.default_rng(2)
    n = params8.num_slots
    h, w = int(params8.height), int(params8.width)
    for _ in range(30):
        alive = rng.random(n) < 0.4
        cells = rng.permutation(h * w)[:n]  # one unit per cell
        state = type("S", (), {})()
        state.alive = jnp.asarray(alive)
        state.x = jnp.asarray(cells % w, jnp.int8)
        state.y = jnp.asarray(cells // w, jnp.int8)
        state.creation_key = jnp.asarray(rng.permutation(3 * n)[:n], jnp.int32)
        target = alive & (rng.random(n) < 0.3)
        rank, order = primitives.unit_rank(state)
        got = primitives.nearest_unit(params8, state, jnp.asarray(target), rank, order)
        x, y = cells % w, cells // w
        d1 = np.abs(x[:, None] - x[None, :]) + np.abs(y[:, None] - y[None, :])
        want = primitives.first_min(jnp.asarray(np.broadcast_to(target, (n, n))),
                                    jnp.asarray(d1), state.creation_key[None, :])
        ex = np.asarray(want[1])
        assert np.array_equal(np.asarray(got[1]), ex)
        for a, b in ((got[0], want[0]), (got[2], want[2])):
            assert np.array_equal(np.asarray(a)[alive & ex], np.asarray(b)[alive & ex])


def test_train_directions_equal_the_per_unit_rule(params8):
    """`train_directions` (two distance fields for all units) equals `train_direction` (Java's
    per-unit scan) for every own unit and both kinds of product, on random boards."""
    from jaxrts.env.units import BARRACKS, BASE, LIGHT, RESOURCE, WORKER

    rng = np.random.default_rng(3)
    n = params8.num_slots
    h, w = int(params8.height), int(params8.width)
    kinds = np.array([RESOURCE, BASE, BARRACKS, WORKER, LIGHT])
    Board = collections.namedtuple("Board", "alive unit_type owner x y")
    per_unit = jax.jit(jax.vmap(primitives.train_direction, in_axes=(None, None, 0, None, None)))
    for _ in range(15):
        alive = rng.random(n) < 0.3
        cells = rng.permutation(h * w)[:n]
        ut = kinds[rng.integers(0, len(kinds), n)]
        owner = np.where(ut == RESOURCE, -1, rng.integers(0, 2, n))
        state = Board(jnp.asarray(alive), jnp.asarray(ut, jnp.int8), jnp.asarray(owner, jnp.int8),
                      jnp.asarray(cells % w, jnp.int8), jnp.asarray(cells // w, jnp.int8))
        free = jnp.asarray(rng.random(params8.padded_height * params8.padded_width) < 0.7)
        own = alive & (owner == 0)
        for product in (WORKER, LIGHT):
            got = np.asarray(primitives.train_directions(
                params8, state, jnp.full((n,), product, jnp.int32), free, 0))
            want = np.asarray(per_unit(params8, state, jnp.arange(n), product, free))
            assert np.array_equal(got[own], want[own]), product


def test_constant_spec_policies_equal_the_traced_program(params8):
    """A registry bot's policy closes over its spec as a constant and computes only its own
    family's orders (PassiveAI: its fill list directly, `abstraction.fill_only_actions`); the
    runner's and the tournament's program takes the spec as a traced argument and selects among
    every family. Both give the same list and bot state on every cycle of a game in which the
    bots harvest, train, build and fight (and on every earlier snapshot)."""
    from jaxrts.agents import rush

    bots = [registry.get_bot(n) for n in ("PassiveAI", "WorkerRush", "LightRush",
                                          "WorkerRushPlusPlus", "LightDefense")]
    traced = jax.jit(lambda spec, state, bs, player: rush.scripted_policy(
        spec, None, params8, state, bs, player))
    constant = [jax.jit(lambda state, bs, player, b=b: b.policy(None, params8, state, bs, player))
                for b in bots]
    step = jax.jit(lambda s, a0, a1: game.step(params8, s, a0, a1)[0])
    state = game.init(params8)
    # Each bot keeps its own memory as both players: WorkerRush (p0) plays LightRush (p1).
    mem = {(i, p): b.init_bot_state(params8) for i, b in enumerate(bots) for p in (0, 1)}
    kinds = set()
    for _ in range(160):
        outs = {}
        for i, b in enumerate(bots):
            for p in (0, 1):
                want = traced(b.spec, state, mem[i, p], p)
                got = constant[i](state, mem[i, p], p)
                for a, c in zip(jax.tree.leaves(want), jax.tree.leaves(got)):
                    np.testing.assert_array_equal(np.asarray(a), np.asarray(c), err_msg=b.name)
                outs[i, p] = got
                mem[i, p] = got[1]
        a0, a1 = outs[1, 0][0], outs[2, 1][0]
        kinds |= set(np.asarray(a0.action_type)[np.asarray(a0.unit) >= 0].tolist())
        kinds |= set(np.asarray(a1.action_type)[np.asarray(a1.unit) >= 0].tolist())
        state = step(state, a0, a1)
    assert {0, 1, 2, 3, 4} <= kinds, kinds  # none, move, harvest, return, produce were listed
