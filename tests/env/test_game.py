"""Engine properties that do not need Java: batching, padding, capacity, determinism, resets,
input checks and the quick-start job. (Exactness against Java is in test_differential.py and
test_golden.py.)"""

from __future__ import annotations

import numpy as np
import jax
import jax.numpy as jnp
import pytest

from jaxrts.env import game
from jaxrts.env.batching import vmap_games
from jaxrts.env.maps import MapError, load_map, stack_params
from jaxrts.env.rules import check_rows
from jaxrts.env.sampling import rows_from_bits, uniform_rows
from jaxrts.env.state import ActionList, AgentRows
from jaxrts.validation.compare import canonical_from_jax, first_difference

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
CYCLES = 120


def play(params, key, cycles=CYCLES, hw=None):
    """A self-play game of uniformly random rows; rows are drawn on an `hw` grid (default: the
    padded grid) laid out on `params`' padded grid, so a padded and an unpadded game can get the
    same rows."""
    h, w = hw or (params.padded_height, params.padded_width)
    wp = params.padded_width

    def rows(k):
        r = rows_from_bits(jax.random.bits(k, (h, w), jnp.uint32))
        full = jnp.zeros((params.padded_height, wp, 7), jnp.int32).at[:h, :w].set(r)
        return AgentRows(full.reshape(-1, 7))

    def body(state, k):
        k0, k1 = jax.random.split(k)
        state, info = game.step(params, state, rows(k0), rows(k1))
        return state, state

    return jax.lax.scan(body, game.init(params), jax.random.split(key, cycles))


def canon_at(traj, params, t):
    return canonical_from_jax(jax.tree.map(lambda a: a[t], traj), params)


@pytest.fixture(scope="module")
def p8():
    return load_map(MAP8)


def test_deterministic_bit_for_bit(p8):
    f = jax.jit(play, static_argnums=2)
    a, _ = f(p8, jax.random.PRNGKey(3), CYCLES)
    b, _ = f(p8, jax.random.PRNGKey(3), CYCLES)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    c, _ = f(p8, jax.random.PRNGKey(4), CYCLES)
    assert any(not np.array_equal(np.asarray(x), np.asarray(y))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(c)))


def test_padded_game_is_the_unpadded_game(p8):
    padded = load_map(MAP8, pad_to=(11, 13))
    _, small = jax.jit(play, static_argnums=2)(p8, jax.random.PRNGKey(5), CYCLES)
    _, big = jax.jit(lambda p, k: play(p, k, CYCLES, hw=(8, 8)))(padded, jax.random.PRNGKey(5))
    for t in range(0, CYCLES, 7):
        diff = first_difference(canon_at(small, p8, t), canon_at(big, padded, t))
        assert diff is None, f"cycle {t + 1}: {diff}"
    assert canon_at(small, p8, CYCLES - 1)["time"] == CYCLES


def test_vmap_over_games_and_maps_equals_single_games():
    """One batch mixing two maps of one padded size, stepped with `vmap_games` and with a plain
    `jax.vmap`: every game equals the same game played alone."""
    names = [MAP8, "maps/4x4/basesWorkers4x4.xml"]
    params = [load_map(m, pad_to=(8, 8)) for m in names]
    batch = stack_params(params)
    keys = jax.random.split(jax.random.PRNGKey(11), 2)
    play_j = jax.jit(lambda p, k: play(p, k, 60)[0])
    named = jax.jit(vmap_games(lambda p, k: play(p, k, 60)[0]))(batch, keys)
    plain = jax.jit(jax.vmap(lambda p, k: play(p, k, 60)[0]))(batch, keys)
    for x, y in zip(jax.tree.leaves(named), jax.tree.leaves(plain)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    for i, p in enumerate(params):
        alone = play_j(p, keys[i])
        assert first_difference(canonical_from_jax(alone, p), canonical_from_jax(
            jax.tree.map(lambda a: a[i], named), p)) is None


def test_stack_params_refuses_different_padded_sizes(p8):
    with pytest.raises(ValueError, match="one padded size"):
        stack_params([p8, load_map("maps/4x4/basesWorkers4x4.xml")])


def test_economic_capacity_plays_the_same_game():
    cells = load_map("maps/16x16/TwoBasesBarracks16x16.xml")
    econ = load_map("maps/16x16/TwoBasesBarracks16x16.xml", max_units="economic")
    assert econ.num_slots < cells.num_slots
    f = jax.jit(lambda p, k: play(p, k, 200))
    (_, a), (_, b) = f(cells, jax.random.PRNGKey(2)), f(econ, jax.random.PRNGKey(2))
    for t in range(0, 200, 9):
        diff = first_difference(canon_at(a, cells, t), canon_at(b, econ, t))
        assert diff is None, f"cycle {t + 1}: {diff}"


def test_slot_overflow_is_flagged_not_silent():
    """With a capacity below the units that get produced, the produce that finds no slot raises
    `slot_overflow`; the default capacity never does."""
    p = load_map("maps/4x4/base4x4.xml", max_units=4)  # 4 units on the map, no slot to spare
    base = int(np.nonzero(np.asarray(p.init_type) == 1)[0][0])
    bx, by = int(p.init_x[base]), int(p.init_y[base])
    rows = np.zeros((16, 7), np.int32)
    rows[by * 4 + bx] = [4, 0, 0, 0, 1, 3, 0]  # produce a Worker to the right
    a = AgentRows(jnp.asarray(rows))
    idle = AgentRows(jnp.zeros((16, 7), jnp.int32))
    step = jax.jit(game.step)
    for full in (p, load_map("maps/4x4/base4x4.xml")):
        state, flags = game.init(full), []
        state, info = step(full, state, a, idle)
        for _ in range(60):
            state, info = step(full, state, idle, idle)
            flags.append(bool(info.slot_overflow))
        assert any(flags) == (full is p)
    with pytest.raises(MapError, match="max_units"):
        load_map("maps/4x4/base4x4.xml", max_units=3)


def test_terminated_and_truncated_are_kept_apart():
    # No player-1 units: the game is over after the first cycle, player 0 wins.
    over = load_map("maps/4x4/baseOneWorkerMaxResources4x4.xml")
    idle = AgentRows(jnp.zeros((16, 7), jnp.int32))
    state, info = jax.jit(game.step_and_reset)(over, game.init(over), idle, idle)
    assert bool(info.terminated) and not bool(info.truncated) and int(info.winner) == 0
    assert int(state.time) == 0  # reset to the map's initial state
    # A running game at its cycle limit is truncated, not terminated.
    short = load_map(MAP8, max_cycles=5)
    idle8 = AgentRows(jnp.zeros((64, 7), jnp.int32))
    state = game.init(short)
    step = jax.jit(game.step_and_reset)
    for t in range(5):
        state, info = step(short, state, idle8, idle8)
        assert bool(info.truncated) == (t == 4) and not bool(info.terminated)
        assert int(info.winner) == -1
    assert int(state.time) == 0


def test_check_rows_names_cell_and_component(p8):
    rows = np.zeros((64, 7), np.int64)
    check_rows(rows, p8)
    rows[10, 5] = 7
    with pytest.raises(ValueError, match=r"cell 10: produce_type = 7 is out of range \[0, 7\)"):
        check_rows(rows, p8)
    with pytest.raises(ValueError, match="expected shape"):
        check_rows(np.zeros((63, 7), np.int64), p8)
    with pytest.raises(ValueError, match="integer"):
        check_rows(np.zeros((64, 7), np.float32), p8)


def test_out_of_range_rows_do_not_crash_inside_jit(p8):
    """Inside a jit nothing is checked; absurd components make actions illegal, never crash."""
    rows = jnp.full((64, 7), 99, jnp.int32).at[:, 0].set(jnp.arange(64) % 9 - 1)
    state, info = jax.jit(game.step)(p8, game.init(p8), AgentRows(rows), AgentRows(-rows))
    assert int(state.time) == 1 and int(state.alive.sum()) == 6


def test_uniform_rows_cover_the_ranges():
    r = np.asarray(rows_from_bits(jax.random.bits(jax.random.PRNGKey(0), (20000,), jnp.uint32)))
    assert r.dtype == np.int8
    assert r.min() == 0 and list(r.max(axis=0)) == [5, 3, 3, 3, 3, 6, 48]
    assert uniform_rows(jax.random.PRNGKey(1), 64).rows.shape == (64, 7)


def test_int8_rows_play_the_same_game_as_int32_rows(p8):
    rows = [rows_from_bits(jax.random.bits(jax.random.PRNGKey(i), (64,), jnp.uint32))
            for i in range(2)]
    step = jax.jit(game.step)
    narrow = step(p8, game.init(p8), AgentRows(rows[0]), AgentRows(rows[1]))
    wide = step(p8, game.init(p8), AgentRows(rows[0].astype(jnp.int32)),
                AgentRows(rows[1].astype(jnp.int32)))
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(narrow),
                                                   jax.tree.leaves(wide)))


def test_hash_bits_are_uniform_distinct_and_seeded():
    from jaxrts.env.sampling import hash_bits

    n = 1 << 16
    a = np.asarray(hash_bits(jnp.uint32(7), (n,)))
    assert a.dtype == np.uint32 and len(np.unique(a)) == n  # a bijection of the counters
    bit_freq = ((a[:, None] >> np.arange(32)) & 1).mean(axis=0)
    assert np.all(np.abs(bit_freq - 0.5) < 0.01)  # 0.01 = 5 standard deviations
    assert np.array_equal(a, np.asarray(hash_bits(7, (n,))))
    b = np.asarray(hash_bits(jnp.uint32(8), (n,)))
    assert np.mean(a == b) < 1e-3 and abs(np.corrcoef(a, b)[0, 1]) < 0.02
    counts = np.bincount(np.asarray(rows_from_bits(hash_bits(3, (n,))))[:, 6], minlength=49)
    assert counts.min() > 0.8 * n / 49 and counts.max() < 1.2 * n / 49


def test_quick_start_main(tmp_path, capsys):
    from jaxrts.__main__ import main

    gif, png = tmp_path / "g.gif", tmp_path / "f.png"
    assert main(["--map", MAP8, "--max-cycles", "40", "--gif", str(gif), "--png", str(png),
                 "--frame-every", "10"]) == 0
    out = capsys.readouterr().out
    assert "basesWorkers8x8A:" in out and "after 40 cycles" in out
    assert gif.stat().st_size > 0 and png.stat().st_size > 0
    assert main(["--map", "maps/nope.xml"]) == 2


def test_batched_reset_resets_only_finished_games():
    """Under `vmap_games` the reset is skipped unless some game ends; when one does, only it is
    reset."""
    ends = load_map("maps/4x4/baseOneWorkerMaxResources4x4.xml")  # no player-1 units
    runs = load_map("maps/4x4/basesWorkers4x4.xml")
    batch = stack_params([ends, runs, runs])
    states = vmap_games(game.init)(batch)
    idle = AgentRows(jnp.zeros((3, 16, 7), jnp.int32))
    step = jax.jit(vmap_games(game.step_and_reset))
    states, info = step(batch, states, idle, idle)
    assert np.asarray(info.terminated).tolist() == [True, False, False]
    assert np.asarray(states.time).tolist() == [0, 1, 1]
    only_runs = stack_params([runs, runs, runs])
    states, info = step(only_runs, vmap_games(game.init)(only_runs), idle, idle)
    assert np.asarray(states.time).tolist() == [1, 1, 1] and not np.asarray(info.terminated).any()


def test_step_seated_issues_player_0_first_whoever_sits_there(p8):
    """`step_seated`: the learner on seat 0 is `step(learner, opponent)`, on seat 1
    `step(opponent, learner)`, for an opponent sending rows (self-play order) and one sending a
    bot list, with the seat traced (the same games) or a Python int (the same leaves); a
    vmapped batch mixing both seats plays each game as its own seat does."""
    n = p8.num_slots
    state0 = game.init(p8)
    keys = jax.random.split(jax.random.PRNGKey(3), 40)
    seated = jax.jit(game.step_seated)  # the seat traced
    static_seat = jax.jit(game.step_seated, static_argnums=4)
    plain = jax.jit(game.step)

    def bot_list(state, player):
        # Every idle unit of `player` tries to move right: a stand-in opponent whose list
        # order is the slot order.
        idle = state.alive & ~state.busy & (state.owner == player)
        unit = jnp.where(idle, jnp.arange(n), -1).astype(jnp.int32)
        z = jnp.zeros((n,), jnp.int32)
        return ActionList(unit=unit, action_type=z + 1, direction=z + 1, produce_type=z,
                          target_x=z, target_y=z, duration=z)

    for seat in (0, 1):
        s_seated = s_plain = state0
        for k in keys:
            k1, k2 = jax.random.split(k)
            cells = p8.padded_height * p8.padded_width
            learner, rows_opp = uniform_rows(k1, cells), uniform_rows(k2, cells)
            opp = rows_opp if seat == 0 else bot_list(s_seated, 0)
            a = (learner, opp) if seat == 0 else (opp, learner)
            # A Python int seat (a fixed-seat env's) is `step` in seat order, leaf for leaf.
            for x, y in zip(jax.tree.leaves(static_seat(p8, s_seated, learner, opp, seat)),
                            jax.tree.leaves(plain(p8, s_seated, *a))):
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
            s_seated, i_seated = seated(p8, s_seated, learner, opp, seat)
            s_plain, i_plain = plain(p8, s_plain, *a)
            assert first_difference(canonical_from_jax(s_plain, p8),
                                    canonical_from_jax(s_seated, p8)) is None
            np.testing.assert_array_equal(np.asarray(i_plain.issued_type),
                                          np.asarray(i_seated.issued_type))

    # A batch mixing seats against a bot list: each game equals its seat's plain step.
    rows = jax.vmap(lambda k: uniform_rows(k, p8.padded_height * p8.padded_width))(keys[:2])
    states = jax.tree.map(lambda a: jnp.stack([a, a]), state0)
    lists = jax.vmap(bot_list)(states, jnp.array([1, 0]))
    out, _ = vmap_games(lambda s, r, l, seat: game.step_seated(p8, s, r, l, seat))(
        states, rows, lists, jnp.array([0, 1]))
    for g, seat in enumerate((0, 1)):
        r = AgentRows(rows.rows[g])
        l = jax.tree.map(lambda a: a[g], lists)
        ref, _ = plain(p8, state0, *((r, l) if seat == 0 else (l, r)))
        got = jax.tree.map(lambda a: a[g], out)
        assert first_difference(canonical_from_jax(ref, p8), canonical_from_jax(got, p8)) is None


def test_a_decode_order_beyond_int32_is_a_clear_error_and_fewer_slots_fit():
    """The decoder packs `(player, cell, slot)` into one int32 order key. With two players and one
    slot per cell, a 128 x 256 padded grid does not fit; the step then refuses at trace time
    with the remedy in the message, and the same grid with a smaller slot table traces."""
    rows = jax.ShapeDtypeStruct((2, 128 * 256, 7), jnp.int8)

    def trace(params):
        return jax.eval_shape(lambda s, r: game.step_self_play(params, s, r),
                              game.init(params), rows)

    with pytest.raises(ValueError, match="too large for the decode order.*max_units"):
        trace(load_map("maps/4x4/base4x4.xml", pad_to=(128, 256)))
    trace(load_map("maps/4x4/base4x4.xml", pad_to=(128, 256), max_units=64))


def test_cycle_order_is_the_same_when_sequence_numbers_are_far_apart(p8):
    """The cycle runs its ready set by a packed `(rebased seq, slot)` key while the sequence
    numbers' span leaves room for the slot bits, else by an argmin: on states of a random game,
    the same states with the later half of the pending sequence numbers pushed 2^30 up (same
    insertion order, span too wide to pack) cycle to the same result."""
    from jaxrts.env import cycle as cycle_lib
    from jaxrts.env.masks import action_masks, random_valid_rows

    run = jax.jit(lambda s: cycle_lib.cycle(p8, s))

    @jax.jit
    def play(key, s):
        k0, k1 = jax.random.split(key)
        rows = [AgentRows(random_valid_rows(k, *action_masks(p8, s, p)))
                for k, p in ((k0, 0), (k1, 1))]
        return game.step_and_reset(p8, s, *rows)[0]

    state = game.init(p8)
    key = jax.random.PRNGKey(7)
    compared = 0
    for t in range(150):
        key, k = jax.random.split(key)
        state = play(k, state)
        seq = np.asarray(state.action_seq)
        busy = np.asarray(state.busy & state.alive)
        if t % 3 or busy.sum() < 2:
            continue
        far = busy & (seq > np.median(seq[busy]))
        spread = state.replace(action_seq=jnp.asarray(np.where(far, seq + 2 ** 30, seq),
                                                      jnp.int32))
        (a, ofa), (b, ofb) = run(state), run(spread)
        for name in a.__dataclass_fields__:
            if name != "action_seq":
                np.testing.assert_array_equal(np.asarray(getattr(a, name)),
                                              np.asarray(getattr(b, name)), err_msg=name)
        assert bool(ofa) == bool(ofb)
        compared += 1
    assert compared >= 20
