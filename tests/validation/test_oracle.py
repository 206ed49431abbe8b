"""The Java oracle harness (jaxrts.validation.oracle / compare) against the gym-microrts 0.6.0 jar.

Skipped, with the reason, where the oracle cannot run (no jpype1, no Java, no sdist download)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jpype", reason="the Java oracle needs jpype1")

import jax.numpy as jnp  # noqa: E402

from jaxrts.env.state import ATTACK, MOVE, NONE, PRODUCE, GameParams  # noqa: E402
from jaxrts.env.units import BASE, WORKER, unit_type_table  # noqa: E402
from jaxrts.validation import compare, oracle  # noqa: E402
from jaxrts.validation.java import OracleUnavailable  # noqa: E402

pytestmark = pytest.mark.java

MAP8 = "8x8/basesWorkers8x8A.xml"
MAP16 = "16x16/basesWorkers16x16A.xml"


@pytest.fixture(scope="module")
def java():
    """The oracle's Java classes; skips the module where the oracle is unavailable."""
    try:
        J = oracle.java_classes()
    except OracleUnavailable as e:
        pytest.skip(f"Java oracle unavailable: {e}")
    return J


def map_path(name: str) -> str:
    from jaxrts.validation.java import sdist_maps_dir

    return str(sdist_maps_dir() / name)


def hand_params(width: int, height: int, pad: tuple[int, int] | None = None) -> GameParams:
    """GameParams for a wall-free map built by hand (the conversions only read the size, the
    terrain and the padded shape); `pad=(Hp, Wp)` pads with walls."""
    Hp, Wp = pad or (height, width)
    N = Hp * Wp
    terrain = np.ones((Hp, Wp), np.int8)
    terrain[:height, :width] = 0
    z8, z16, z32 = (jnp.zeros(N, d) for d in (jnp.int8, jnp.int16, jnp.int32))
    return GameParams(width=jnp.int32(width), height=jnp.int32(height),
                      terrain=jnp.asarray(terrain), utt=unit_type_table(1),
                      init_alive=jnp.zeros(N, bool), init_type=z8, init_owner=z8 - 1,
                      init_x=z16, init_y=z16, init_hp=z16, init_resources=z32,
                      init_player_resources=jnp.zeros(2, jnp.int32),
                      max_cycles=jnp.int32(2000))


def random_rows(rng, mask: np.ndarray) -> np.ndarray:
    """Rows whose every component is drawn uniformly from the bits the 78-mask allows (0 where
    none is allowed), as an agent sampling under the mask does."""
    m = mask[:, 1:]
    out = np.zeros((m.shape[0], 7), np.int32)
    bounds = ((0, 6), (6, 10), (10, 14), (14, 18), (18, 22), (22, 29), (29, 78))
    for k, (lo, hi) in enumerate(bounds):
        part = m[:, lo:hi]
        score = rng.random(part.shape) + 1.0
        out[:, k] = np.argmax(np.where(part > 0, score, 0.0), axis=1)
    return out


def cell(x: int, y: int, width: int) -> int:
    return y * width + x


def find_unit(canon, x, y):
    hits = [u for u in canon["units"] if (u["x"], u["y"]) == (x, y)]
    return hits[0] if hits else None


# -------------------------------------------------------------------------------------------------

def test_jvm_starts(java):
    utt = java.UnitTypeTable()
    assert utt.getUnitTypes().size() == 7
    assert int(utt.getMaxAttackRange()) == 3
    assert int(utt.getMoveConflictResolutionStrategy()) == 1  # CANCEL_BOTH
    # The JNI clients' package `tests` must be reached through JClass (our `tests` shadows it).
    assert java.SelfPlayClient is not None


def test_initial_masks_8x8A(java):
    g = oracle.JavaGame(map_path(MAP8))
    W = g.width
    m0, m1 = g.masks(0), g.masks(1)
    assert m0.shape == (64, 79) and m0.dtype == np.int32
    # Player 0: Worker (1,1) and Base (2,1) are the only source cells.
    assert set(np.nonzero(m0[:, 0])[0]) == {cell(1, 1, W), cell(2, 1, W)}
    assert set(np.nonzero(m1[:, 0])[0]) == {cell(6, 6, W), cell(5, 6, W)}
    assert m0[m0[:, 0] == 0].sum() == 0  # no bits at all outside the source cells
    w = m0[cell(1, 1, W)]
    assert w[1 + NONE] == 1 and w[1 + MOVE] == 1 and w[1 + PRODUCE] == 1
    assert w[1 + 2] == 0 and w[1 + 3] == 0 and w[1 + ATTACK] == 0  # nothing to harvest/return/hit
    # moves: up (1,0), down (1,2), left (0,1) are free; right (2,1) is the Base
    assert list(w[7:11]) == [1, 0, 1, 1]
    assert list(w[19:23]) == [1, 0, 1, 1]
    assert w[23 + 2] == 1 and w[23 + BASE] == 0  # Barracks (5) affordable with 5, Base (10) not
    b = m0[cell(2, 1, W)]
    assert b[1 + NONE] == 1 and b[1 + PRODUCE] == 1 and b[1 + MOVE] == 0
    assert list(b[19:23]) == [1, 1, 1, 0]  # left (1,1) holds the Worker
    assert b[23 + WORKER] == 1 and b[23:30].sum() == 1


def test_selfplay_move_and_produce_timing(java):
    g = oracle.JavaGame(map_path(MAP8))
    W = g.width
    rows0 = np.zeros((64, 7), np.int32)
    rows1 = np.zeros((64, 7), np.int32)
    rows0[cell(1, 1, W)] = [MOVE, 2, 0, 0, 0, 0, 0]  # worker moves down
    rows0[cell(2, 1, W)] = [PRODUCE, 0, 0, 0, 1, WORKER, 0]  # base produces a worker right
    over = g.step_selfplay(rows0, rows1)
    assert not over
    c = g.canonical()
    worker = find_unit(c, 1, 1)
    assert worker["action"] == {"type": MOVE, "param": 2, "produce_type": -1, "target_x": -1,
                                "target_y": -1, "start": 0, "duration": 10}
    assert find_unit(c, 2, 1)["action"]["duration"] == 50
    # insertion order: ascending cell index (worker cell 9 before base cell 10)
    assert [c["units"][i]["type"] for i in c["assignment_order"]] == [WORKER, BASE]
    for _ in range(8):
        g.step_selfplay(rows0, rows1)  # busy units: their rows are filtered out
    c = g.canonical()
    assert c["time"] == 9 and find_unit(c, 1, 1) is not None and find_unit(c, 1, 2) is None
    g.step_selfplay(rows0, rows1)  # step 9: the move completes in the cycle to time 10
    c = g.canonical()
    assert c["time"] == 10
    assert find_unit(c, 1, 1) is None and find_unit(c, 1, 2)["action"] is None
    assert g.masks(0)[cell(1, 2, W), 0] == 1
    idle = np.zeros((64, 7), np.int32)
    for _ in range(39):
        g.step_selfplay(idle, idle)
    c = g.canonical()
    assert c["time"] == 49 and find_unit(c, 3, 1) is None and c["resources"][0] == 5
    g.step_selfplay(idle, idle)  # the produce completes at time 50, cost paid then
    c = g.canonical()
    assert find_unit(c, 3, 1)["type"] == WORKER and c["resources"][0] == 4
    assert len(c["units"]) == 7 and c["units"][-1]["x"] == 3  # appended to the unit list


def test_invalid_rows_become_busy_nones(java):
    g = oracle.JavaGame(map_path(MAP8))
    W = g.width
    rows0 = np.zeros((64, 7), np.int32)
    rows0[cell(2, 1, W)] = [MOVE, 1, 0, 0, 0, 0, 0]  # a Base cannot move: NONE(moveTime=10)
    rows0[cell(1, 1, W)] = [ATTACK, 0, 0, 0, 0, 0, 24]  # attack its own cell: NONE(5)
    g.step_selfplay(rows0, np.zeros((64, 7), np.int32))
    c = g.canonical()
    base, worker = find_unit(c, 2, 1), find_unit(c, 1, 1)
    assert (base["action"]["type"], base["action"]["param"], base["action"]["duration"]) == (
        NONE, 10, 10)
    assert (worker["action"]["type"], worker["action"]["duration"]) == (NONE, 5)


def test_selfplay_matches_the_java_client_method(java):
    rng = np.random.default_rng(1)
    a = oracle.JavaGame(map_path(MAP8))
    b = oracle.JavaGame(map_path(MAP8))
    for t in range(120):
        rows0, rows1 = random_rows(rng, a.masks(0)), random_rows(rng, a.masks(1))
        over_a = a.step_selfplay(rows0, rows1)
        over_b = b.step_selfplay_client(rows0, rows1)
        diff = compare.first_difference(a.canonical(), b.canonical())
        assert diff is None, f"step {t}: {diff}"
        assert over_a == over_b
        if over_a:
            break


def test_step_vs_bot_records_entries(java):
    g = oracle.JavaGame(map_path(MAP8))
    bot = oracle.make_bot("WorkerRush", g.utt)
    entries = g.step_vs_bot(np.zeros((64, 7), np.int32), bot)
    assert entries, "WorkerRush gives orders on the first cycle"
    assert all(len(e) == 7 for e in entries)
    by_pos = {(e[0], e[1]): e for e in entries}
    base = by_pos[(5, 6)]
    assert base[2] == PRODUCE and base[4] == WORKER and base[5:] == (-1, -1)
    assert (6, 6) in by_pos  # the worker's first step (harvest or move)
    # the entries were issued: the bot's units are busy afterwards
    c = g.canonical()
    assert find_unit(c, 5, 6)["action"]["type"] == PRODUCE
    for name in ("PassiveAI", "LightRush", "HeavyRush", "RangedRush", "WorkerDefense",
                 "RandomBiasedAI"):
        bot = oracle.make_bot(name, g.utt)
        g.step_vs_bot(np.zeros((64, 7), np.int32), bot)
    with pytest.raises(ValueError, match="unknown bot"):
        oracle.make_bot("NoSuchBot", g.utt)


def test_action_list_from_java(java):
    g = oracle.JavaGame(map_path(MAP8))
    params = hand_params(8, 8)
    state = g.to_jax_state(params)
    bot = oracle.make_bot("WorkerRush", g.utt)
    pa, entries = g.bot_action(bot, 1)
    al = oracle.action_list_from_java(entries, state, capacity=8)
    assert al.unit.shape == (8,)
    occ = np.asarray(state.occupancy).reshape(params.terrain.shape)
    for i, (x, y, t, param, ptype, tx, ty) in enumerate(entries):
        assert int(al.unit[i]) == occ[y, x]
        assert int(al.action_type[i]) == t
        if t == PRODUCE:
            assert (int(al.direction[i]), int(al.produce_type[i])) == (param, ptype)
    assert np.all(np.asarray(al.unit)[len(entries):] == -1)
    attack = [(1, 1, ATTACK, -1, -1, 2, 1), (1, 1, NONE, 10, -1, -1, -1)]
    al = oracle.action_list_from_java(attack, state, capacity=2)
    assert (int(al.target_x[0]), int(al.target_y[0])) == (2, 1)
    assert int(al.duration[1]) == 10
    with pytest.raises(ValueError, match="no unit"):
        oracle.action_list_from_java([(4, 4, NONE, 1, -1, -1, -1)], state, capacity=1)
    with pytest.raises(ValueError, match="capacity"):
        oracle.action_list_from_java(attack, state, capacity=1)


def _mid_game(steps: int, seed: int = 0):
    """A 16x16 game agent (random valid rows) vs WorkerRush, with pending actions."""
    rng = np.random.default_rng(seed)
    g = oracle.JavaGame(map_path(MAP16))
    bot = oracle.make_bot("WorkerRush", g.utt)
    for _ in range(steps):
        g.step_vs_bot(random_rows(rng, g.masks(0)), bot)
    return g, rng


def test_jax_java_round_trip(java):
    g, rng = _mid_game(70)
    c = g.canonical()
    assert c["assignment_order"], "the snapshot should hold pending actions"
    for pad in (None, (18, 20)):
        params = hand_params(16, 16, pad)
        state = g.to_jax_state(params)
        assert state.occupancy.shape == (params.terrain.size,)
        assert state.occupancy.dtype == jnp.int16 and state.unit_type.dtype == jnp.int8
        occ = np.asarray(state.occupancy)
        alive = np.nonzero(np.asarray(state.alive))[0]
        assert sorted(occ[occ >= 0].tolist()) == alive.tolist()
        assert compare.first_difference(c, compare.canonical_from_jax(state, params)) is None
        g2 = oracle.JavaGame.from_jax_state(state, params)
        assert compare.first_difference(c, g2.canonical()) is None
    # The rebuilt Java game plays on exactly like the original (pending actions included).
    bot_a, bot_b = oracle.make_bot("WorkerRush", g.utt), oracle.make_bot("WorkerRush", g2.utt)
    for t in range(60):
        rows = random_rows(rng, g.masks(0))
        ea, eb = g.step_vs_bot(rows, bot_a), g2.step_vs_bot(rows, bot_b)
        assert ea == eb, f"step {t}: bot entries differ"
        diff = compare.first_difference(g.canonical(), g2.canonical())
        assert diff is None, f"step {t}: {diff}"
        compare.assert_same_game(g2, g.to_jax_state(params), params)


def test_first_difference_finds_injected_differences(java):
    g, _ = _mid_game(30, seed=3)
    params = hand_params(16, 16)
    state = g.to_jax_state(params)
    compare.assert_same_game(g, state, params)
    java_c = g.canonical()

    # hp of one unit
    slot = int(np.nonzero(np.asarray(state.alive))[0][-1])
    bad = state.replace(hp=state.hp.at[slot].add(-1))
    msg = compare.first_difference(java_c, compare.canonical_from_jax(bad, params))
    u = java_c["units"][slot]
    assert msg is not None and msg.startswith(f"unit #{slot} (")
    assert f"hp java={u['hp']} jax={u['hp'] - 1}" in msg
    with pytest.raises(AssertionError, match=rf"^cycle 30: unit #{slot} .*hp java="):
        compare.assert_same_game(g, bad, params)

    # player resources, time
    bad = state.replace(player_resources=state.player_resources.at[1].add(3))
    assert "player 1 resources" in compare.first_difference(
        java_c, compare.canonical_from_jax(bad, params))
    bad = state.replace(time=state.time + 1)
    assert compare.first_difference(java_c, compare.canonical_from_jax(bad, params)) == (
        "time: java=30 jax=31")

    # a pending action's duration, and the insertion order of two assignments
    busy = [i for i in java_c["assignment_order"]]
    assert len(busy) >= 2
    s0 = busy[0]
    bad = state.replace(action_duration=state.action_duration.at[s0].add(1))
    msg = compare.first_difference(java_c, compare.canonical_from_jax(bad, params))
    assert f"unit #{s0}" in msg and "action duration" in msg
    s1 = busy[1]
    seq = state.action_seq
    bad = state.replace(action_seq=seq.at[s0].set(seq[s1]).at[s1].set(seq[s0]))
    msg = compare.first_difference(java_c, compare.canonical_from_jax(bad, params))
    assert msg.startswith("assignment insertion order")

    # a missing unit (killed in JAX only) and list order (creation keys swapped)
    bad = state.replace(alive=state.alive.at[slot].set(False))
    assert compare.first_difference(java_c, compare.canonical_from_jax(bad, params)).startswith(
        "unit count: java=")
    ck = state.creation_key
    bad = state.replace(creation_key=ck.at[0].set(ck[1]).at[1].set(ck[0]))
    assert compare.first_difference(java_c, compare.canonical_from_jax(bad, params)) is not None


def test_seeded_random_bot_repeats(java):
    """RandomBiasedAI draws from static Java generators: reseeding them repeats its game."""
    runs = []
    for _ in range(2):
        oracle.seed_java_random(1234)
        g = oracle.JavaGame(map_path(MAP8))
        bot = oracle.make_bot("RandomBiasedAI", g.utt)
        runs.append([g.step_vs_bot(np.zeros((64, 7), np.int32), bot) for _ in range(40)])
        runs[-1].append(g.canonical())
    assert runs[0] == runs[1]


def test_load_jax_state_replaces_the_state(java):
    g, _ = _mid_game(25, seed=5)
    params = hand_params(16, 16)
    state = g.to_jax_state(params)
    h = oracle.JavaGame(map_path(MAP8))  # another size: the mask client is rebuilt
    h.load_jax_state(state, params)
    assert (h.width, h.height) == (16, 16)
    assert compare.first_difference(g.canonical(), h.canonical()) is None
    assert np.array_equal(g.masks(0), h.masks(0)) and np.array_equal(g.masks(1), h.masks(1))
