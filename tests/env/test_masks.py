"""Action masks (`jaxrts.env.masks`), and the RL-interface lockstep against Java.

1. `test_rl_interface_matches_java`: a game played in lockstep on the Java oracle and the JAX
   engine (as `tests/env/test_differential.py` does) on each of the twelve benchmark maps, where
   after every cycle
   - both players' masks and source masks equal Java's `getMasks` (all 79 bits),
   - both players' 27 gym planes (`observe(..., terrain_planes=False)`) equal Java's
     `getMatrixObservation` one-hot encoded as gym does (player 1's with Java's neutral-owner
     bug C14 corrected: resources are owner 0 for both players),
   - both players' reward components equal Java's `ai.rewardfunction` values: the five shaping
     functions (ProduceBuilding = base + barracks, ProduceCombatUnit = light + heavy + ranged)
     and WinLoss with `draw=-1`.
   The game's rows are drawn uniformly under Java's masks. Bot-env games (player 1 a Java bot,
   whose CANCEL_BOTH victims keep their reward) and a padded map are included.
2. Filtered masks over long random games: no sampled row ever meets a pending reservation or
   pending cost, and every row the engine drops collides with a row accepted earlier in the
   same step.
3. The collision-free sampler: over long self-play and single-player games no row is dropped
   (nor invalid); its `used_mask` is within the filtered mask and its rows are valid under it.
4. `random_valid_rows`: valid, zero off the source cells, uniform over the allowed options.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

try:
    from tests.env import diff_harness as H
except ModuleNotFoundError as e:  # plain `pytest`: no `tests` package, but tests/env is on the path
    if e.name not in ("tests", "tests.env"):
        raise
    import diff_harness as H  # type: ignore[no-redef]

from jaxrts.env import game, masks as M, observation as O, rewards as R
from jaxrts.env import issue as issue_lib
from jaxrts.env.batching import vmap_games
from jaxrts.env.state import MOVE, PRODUCE, AgentRows

MAP8 = "maps/8x8/basesWorkers8x8A.xml"
MAP16 = "maps/16x16/basesWorkers16x16A.xml"
BARRACKS16 = "maps/16x16/TwoBasesBarracks16x16.xml"
SEGMENTS = M.MASK_SEGMENTS
JAVA_REWARDS = ("WinLossRewardFunction", "ResourceGatherRewardFunction",
                "ProduceWorkerRewardFunction", "ProduceBuildingRewardFunction",
                "AttackRewardFunction", "ProduceCombatUnitRewardFunction")
JAVA_REWARD_LABELS = ("WinLoss", "ResourceGather", "ProduceWorker", "ProduceBuilding", "Attack",
                      "ProduceCombatUnit")


# ------------------------------------------------------------------------------------------------
# 1. Lockstep against Java.

def gym_one_hot(raw: np.ndarray) -> np.ndarray:
    """gym-microrts 0.6.0's encoding of `getMatrixObservation`: clip plane i to
    `[0, num_planes[i] - 1]` and one-hot, `(5, H, W)` -> `(H, W, 27)`."""
    out = [np.eye(n, dtype=np.uint8)[np.clip(raw[i], 0, n - 1)]
           for i, n in enumerate(O.GYM_NUM_PLANES)]
    return np.concatenate(out, axis=-1)


def java_planes(g, player: int) -> np.ndarray:
    """Java's 27 planes of `player`, with the 0.6.0 neutral-owner bug of player 1 corrected."""
    raw = np.array(g.gs.getMatrixObservation(int(player)), dtype=np.int64)
    raw[2][raw[3] == 1] = 0  # type 1 = Resource: owner "none", as player 0 sees it
    return gym_one_hot(raw)


def as_java_rewards(r: np.ndarray) -> np.ndarray:
    """Our 9 components -> 0.6.0's 6 reward functions (in JAVA_REWARDS order)."""
    c = {n: r[..., i] for i, n in enumerate(R.COMPONENT_NAMES)}
    return np.stack([c["win_draw_loss"], c["resource_gather"], c["produce_worker"],
                     c["produce_base"] + c["produce_barracks"], c["attack"],
                     c["produce_light"] + c["produce_heavy"] + c["produce_ranged"]], axis=-1)


@functools.lru_cache(maxsize=None)
def _look(map_path, pad):
    """Jitted once per map: both players' masks and planes; both players' reward components."""
    config = R.RewardConfig(draw=-1.0)
    params = H.params_for(map_path, pad)

    @jax.jit
    def look(state):
        out = {}
        for p in (0, 1):
            out[f"mask{p}"], out[f"source{p}"] = M.action_masks(params, state, p)
            out[f"obs{p}"] = O.observe(params, state, p, terrain_planes=False)
        return out

    @jax.jit
    def rewards(prev, state, info):
        return jnp.stack([R.reward_components(params, prev, state, info, p, config)
                          for p in (0, 1)])

    return look, rewards


def play_rl_lockstep(map_path: str, seed: int, cycles: int, pad=None, bot: str | None = None):
    """Play `cycles` cycles in lockstep (see the module doc) and compare masks, planes and
    rewards after every cycle. Returns a tally of what the game exercised: the reward totals
    per Java function and player, and how often each mask component had an allowed option."""
    import jpype

    from jaxrts.validation import oracle

    label = (f"map={H.map_id(map_path)} seed={seed}" + (f" pad={pad}" if pad else "")
             + (f" bot={bot}" if bot else ""))
    params = H.params_for(map_path, pad)
    board = H._board(params)
    w, h, wp = board.W, board.H, board.Wp
    rng = np.random.default_rng(seed)
    if bot:
        oracle.seed_java_random(seed)
    g = oracle.JavaGame(H.java_map_path(map_path))
    java_bot = oracle.make_bot(bot, g.utt) if bot else None
    trace_entry = jpype.JClass("rts.TraceEntry")
    functions = [jpype.JClass(f"ai.rewardfunction.{n}")() for n in JAVA_REWARDS]
    look, rewards = _look(map_path, pad)
    true_cells = (np.arange(board.Hp)[:, None] < h) & (np.arange(wp)[None, :] < w)
    true_cells = true_cells.reshape(-1)

    def crop(a):  # (Hp*Wp, ...) -> (H*W, ...) on the true board
        return np.asarray(a)[true_cells]

    state = H.INIT(params)
    tally = {"rewards": np.zeros((2, len(JAVA_REWARDS))), "options": np.zeros(7, np.int64),
             "cycles": 0}
    prev, info = state, None
    for _ in range(cycles + 1):
        out = look(state)
        cyc = g.time
        java_masks = [g.masks(0), g.masks(1)]
        for p in (0, 1):
            jm = java_masks[p]
            mask, source = np.asarray(out[f"mask{p}"]), np.asarray(out[f"source{p}"])
            if (mask[~true_cells].any() or source[~true_cells].any()):
                raise AssertionError(f"{label}: cycle {cyc}: player {p} mask not zero on padding")
            ours = np.concatenate([crop(source)[:, None], crop(mask)], axis=1).astype(np.int32)
            bad = np.argwhere(ours != jm)
            if len(bad):
                c, k = bad[0]
                raise AssertionError(
                    f"{label}: cycle {cyc}: player {p} mask cell ({c % w},{c // w}) bit {k} "
                    f"(79-layout): java={jm[c, k]} jax={ours[c, k]}")
            obs = np.asarray(out[f"obs{p}"]).reshape(-1, O.NUM_GYM_CHANNELS)
            if obs[~true_cells].any():
                raise AssertionError(f"{label}: cycle {cyc}: player {p} planes not zero on padding")
            jo = java_planes(g, p).reshape(-1, O.NUM_GYM_CHANNELS)
            bad = np.argwhere(crop(obs) != jo)
            if len(bad):
                c, k = bad[0]
                raise AssertionError(
                    f"{label}: cycle {cyc}: player {p} plane {O.STANDARD_GYM_CHANNELS[k]} at "
                    f"({c % w},{c // w}): java={jo[c, k]} jax={crop(obs)[c, k]}")
        if info is not None:
            ours = as_java_rewards(np.asarray(rewards(prev, state, info)))
            for p in (0, 1):
                java = []
                for f in functions:
                    f.computeReward(p, 1 - p, te, g.gs)
                    java.append(float(f.getReward()))
                java = np.array(java)
                if not np.array_equal(java, ours[p]):
                    k = int(np.argmax(java != ours[p]))
                    raise AssertionError(
                        f"{label}: cycle {cyc}: player {p} reward {JAVA_REWARD_LABELS[k]}: "
                        f"java={java[k]} jax={ours[p][k]}")
                tally["rewards"][p] += java
        if g.gameover() or tally["cycles"] == cycles:
            break
        for lo_hi_i, (lo, hi) in enumerate(SEGMENTS):
            tally["options"][lo_hi_i] += int(np.count_nonzero(java_masks[0][:, 1 + lo:1 + hi].any(1)))
        # One step: rows uniform under Java's masks; Java's reward trace as the JNI clients build it.
        j0, x0 = board.rows("masked", rng, java_masks[0])
        te = trace_entry(g.pgs.clone(), g.gs.getTime())
        pa0 = g.agent_action(0, j0)
        if bot:
            pa1, entries = g.bot_action(java_bot, 1)
            x1 = H._action_lists(label, g, state, params.num_slots, entries)[0]
        else:
            j1, x1 = board.rows("masked", rng, java_masks[1])
            pa1 = g.agent_action(1, j1)
        g.issue(pa0)
        g.issue(pa1)
        te.addPlayerAction(pa0.clone())
        te.addPlayerAction(pa1.clone())
        if g.cycle() and bot:
            java_bot.gameOver(g.gs.winner())
        prev = state
        state, info = H.STEP(params, state, x0, x1)
        try:
            H._check(label, g, state, params, info)
        except AssertionError as e:
            raise AssertionError(f"engine diverged (not an RL-interface bug): {e}") from None
        tally["cycles"] += 1
    return tally


CI_CYCLES = 120


@pytest.mark.java
@pytest.mark.usefixtures("java")
@pytest.mark.parametrize("seed,map_path", [
    pytest.param(i, p, id=H.map_id(p)) for i, p in enumerate(H.BENCHMARK_MAPS)])
def test_rl_interface_matches_java(map_path, seed):
    t = play_rl_lockstep(map_path, seed, CI_CYCLES)
    print(H.map_id(map_path), t)
    # The game exercised the masks: every unit had NONE, some moved, some could produce.
    assert t["options"][0] > 0 and t["options"][1] > 0 and t["options"][4] > 0


@pytest.mark.java
@pytest.mark.usefixtures("java")
@pytest.mark.parametrize("map_path,bot,pad", [
    pytest.param(MAP8, "WorkerRush", None, id="basesWorkers8x8A-WorkerRush"),
    pytest.param(BARRACKS16, "LightRush", None, id="TwoBasesBarracks16x16-LightRush"),
    pytest.param(MAP8, None, (12, 10), id="basesWorkers8x8A-padded-12x10"),
])
def test_rl_interface_matches_java_variants(map_path, bot, pad):
    t = play_rl_lockstep(map_path, 5, 200, pad=pad, bot=bot)
    print(H.map_id(map_path), bot, pad, t)
    # Shaping rewards fired for both players (harvests/returns and produces at least).
    assert (t["rewards"][:, 1] > 0).all() and (t["rewards"][:, 2] > 0).any()


@pytest.mark.slow
@pytest.mark.java
@pytest.mark.usefixtures("java")
@pytest.mark.parametrize("seed,map_path", [
    pytest.param(50 + i, p, id=H.map_id(p)) for i, p in enumerate(H.BENCHMARK_MAPS)])
def test_rl_interface_matches_java_long(map_path, seed):
    t = play_rl_lockstep(map_path, seed, 2000)
    print(H.map_id(map_path), t)
    assert (t["rewards"][:, 1] > 0).all()


@pytest.mark.slow
@pytest.mark.java
@pytest.mark.usefixtures("java")
@pytest.mark.parametrize("map_path,bot", [(MAP8, "LightRush"), (MAP16, "WorkerRush"),
                                          (BARRACKS16, "RangedRush"), (MAP16, "RandomBiasedAI")])
def test_rl_interface_matches_java_vs_bot_long(map_path, bot):
    t = play_rl_lockstep(map_path, 9, 2000, bot=bot)
    print(H.map_id(map_path), bot, t)


# ------------------------------------------------------------------------------------------------
# 2./3. Filtered masks and the collision-free sampler over long JAX games.

def _decode_audit(params, state, rows_by_player, dropped):
    """numpy replay of the decoder's stage-1 tests (spec §5.1) for legal rows, in decode order
    (cell order, player 1 after player 0, one accumulator): returns `(pending_hits, mismatches)`,
    the rows that meet a pending reservation or fail the cost test against the pending costs
    alone, and the units whose replayed accept/drop differs from the engine's `dropped`."""
    s = jax.tree.map(np.asarray, state)
    wp, w = params.padded_width, int(params.width)
    pend_pos, pend_cost = jax.tree.map(np.asarray, issue_lib.pending_reservations(params, state))
    pending = set(int(p) for p in pend_pos[pend_pos >= 0])
    cost_table = np.asarray(params.utt.cost)
    res = s.player_resources
    taken = set(pending)
    acc = pend_cost.astype(np.int64).copy()
    pending_hits, mismatches = [], []
    dx, dy = (0, 1, 0, -1), (-1, 0, 1, 0)
    for p, rows in rows_by_player:
        idle = np.flatnonzero(s.alive & ~s.busy & (s.owner == p))
        cells = s.y[idle].astype(int) * wp + s.x[idle].astype(int)
        for slot, c in sorted(zip(idle, cells), key=lambda t: t[1]):
            row = rows[c]
            t = int(row[0])
            pos, cvec = -1, np.zeros(2, np.int64)
            if t in (MOVE, PRODUCE):
                d = int(row[1] if t == MOVE else row[4])
                pos = (c % wp + dx[d]) + (c // wp + dy[d]) * w + w  # Java's index, shifted by +W
                if t == PRODUCE:
                    cvec[p] = int(cost_table[row[5]])
            if pos in pending or np.any((pend_cost != 0) & (cvec + pend_cost > res)):
                pending_hits.append((p, int(c)))
            ok = pos not in taken and not np.any((acc != 0) & (cvec + acc > res))
            if ok == bool(dropped[slot]):
                mismatches.append((p, int(c), ok))
            if ok:
                if pos >= 0:
                    taken.add(pos)
                acc += cvec
    return pending_hits, mismatches


@pytest.mark.parametrize("scale", [pytest.param(1, id="ci"),
                                   pytest.param(8, id="long", marks=pytest.mark.slow)])
def test_filtered_masks_never_meet_pending_reservations(scale):
    """Self-play games, rows uniform under the filtered masks: every row's destination and
    cost are clear of the pending reservations, so every drop the engine reports comes from a
    row accepted earlier in the same step (and such drops do occur: the test sees them)."""
    total_drops = 0
    # Same-step collisions come by chance; further seeds are played (every game audited) until
    # some have occurred.
    games = [(m, seed + 2 * more, c) for more in range(4)
             for m, seed, c in ((MAP8, 0, 250 * scale), (BARRACKS16, 1, 200 * scale))]
    for i, (map_path, seed, cycles) in enumerate(games):
        if total_drops > 0 and i % 2 == 0:
            break
        params = H.params_for(map_path)
        step = _masked_step(map_path, True)
        state = H.INIT(params)
        key = jax.random.PRNGKey(seed)
        for _ in range(cycles):
            key, k = jax.random.split(key)
            new, info, rows = step(k, state)
            rows = np.asarray(rows)
            dropped = np.asarray(info.dropped)
            total_drops += int(dropped.sum())
            hits, mismatches = _decode_audit(params, state, ((0, rows[0]), (1, rows[1])), dropped)
            assert not hits, f"{map_path} t={int(state.time)}: rows meet pending: {hits}"
            # The replay (pending clear, so only same-step rows can reject) is the engine's.
            assert not mismatches, f"{map_path} t={int(state.time)}: replay differs {mismatches}"
            state = new
            if bool(info.game_over):
                state = H.INIT(params)
    assert total_drops > 0  # same-step collisions happen, and are the only drops


@functools.lru_cache(maxsize=None)
def _masked_step(map_path, filtered):
    params = H.params_for(map_path)

    @jax.jit
    def step(key, state):
        k0, k1 = jax.random.split(key)
        m0, s0 = M.action_masks(params, state, 0, filtered=filtered)
        m1, s1 = M.action_masks(params, state, 1, filtered=filtered)
        r0 = M.random_valid_rows(k0, m0, s0)
        r1 = M.random_valid_rows(k1, m1, s1)
        new, info = game.step(params, state, AgentRows(r0), AgentRows(r1))
        return new, info, jnp.stack([r0, r1])

    return step


def test_unfiltered_masks_do_meet_pending_reservations():
    """The control: with Java's (unfiltered) masks, rows hit pending reservations and are
    dropped for it, which is what filtering removes."""
    params = H.params_for(MAP8)
    step = _masked_step(MAP8, False)
    state = H.INIT(params)
    key = jax.random.PRNGKey(3)
    hits = 0
    for _ in range(200):
        key, k = jax.random.split(key)
        new, info, rows = step(k, state)
        rows = np.asarray(rows)
        h, mismatches = _decode_audit(params, state, ((0, rows[0]), (1, rows[1])),
                                      np.asarray(info.dropped))
        assert not mismatches
        hits += len(h)
        state = new if not bool(info.game_over) else H.INIT(params)
    assert hits > 0


@functools.lru_cache(maxsize=None)
def _sampler_step(map_path, selfplay: bool, batched: bool):
    params = H.params_for(map_path)

    def one(key, state, logits):
        if selfplay:
            rows, used = M.sample_collision_free_selfplay(key, params, state, logits)
        else:
            r0, u0 = M.sample_collision_free(key, params, state, 0, logits[0])
            rows = jnp.stack([r0, jnp.zeros_like(r0)])
            used = jnp.stack([u0, jnp.zeros_like(u0)])
        fm = jnp.stack([M.action_masks(params, state, p, filtered=True)[0] for p in (0, 1)])
        new, info = game.step_and_reset(params, state, AgentRows(rows[0]), AgentRows(rows[1]))
        return new, info, rows, used, fm

    if batched:
        return jax.jit(vmap_games(one))
    return jax.jit(one)


def _check_sampled(rows, used, filtered_mask):
    """`used` within the filtered mask; each component of a row is an allowed bit of `used`
    whenever its segment allows something."""
    assert not (used & ~filtered_mask).any()
    for k, (lo, hi) in enumerate(SEGMENTS):
        seg = used[..., lo:hi]
        has = seg.any(-1)
        picked = np.take_along_axis(seg, rows[..., k:k + 1], axis=-1)[..., 0]
        assert (picked | ~has).all()


@pytest.mark.parametrize("scale", [pytest.param(1, id="ci"),
                                   pytest.param(10, id="long", marks=pytest.mark.slow)])
@pytest.mark.parametrize("selfplay", [True, False], ids=["selfplay", "single"])
def test_collision_free_sampler_drops_nothing(selfplay, scale):
    """Games batched over 4 games with `vmap_games`, auto-reset: with the collision-free
    sampler and random logits no row is ever dropped, and none is invalid."""
    params = H.params_for(MAP8)
    batch = 4
    bparams = jax.tree.map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape), params)
    step = _sampler_step(MAP8, selfplay, True)
    state = jax.vmap(game.init)(bparams)
    key = jax.random.PRNGKey(11)
    cells = params.padded_height * params.padded_width
    moves = produces = 0
    for _ in range(300 * scale):
        key, k1, k2 = jax.random.split(key, 3)
        logits = 2.0 * jax.random.normal(k1, (batch, 2, cells, M.MASK_LEN))
        state, info, rows, used, fm = step(jax.random.split(k2, batch), state, logits)
        assert not np.asarray(info.dropped).any()
        assert not np.asarray(info.invalid).any()
        rows, used = np.asarray(rows), np.asarray(used)
        _check_sampled(rows, used, np.asarray(fm))
        moves += int((rows[..., 0] == MOVE).sum())
        produces += int((rows[..., 0] == PRODUCE).sum())
    assert moves > 60 and produces > 5


@pytest.mark.parametrize("cycles", [pytest.param(300, id="ci"),
                                    pytest.param(3000, id="long", marks=pytest.mark.slow)])
def test_collision_free_sampler_long_game_16x16(cycles):
    """An unbatched self-play game on a 16x16 map with barracks."""
    params = H.params_for(BARRACKS16)
    step = _sampler_step(BARRACKS16, True, False)
    state = H.INIT(params)
    key = jax.random.PRNGKey(5)
    cells = params.padded_height * params.padded_width
    for _ in range(cycles):
        key, k1, k2 = jax.random.split(key, 3)
        state, info, rows, used, fm = step(k2, state, jax.random.normal(k1, (2, cells, 78)))
        assert not bool(info.dropped.any()) and not bool(info.invalid.any())


def test_collision_free_sampler_follows_logits_and_avoids_taken_cells():
    """Two workers that both strongly prefer to move into the same cell: the first in decode
    order gets it, the second samples among what is left (its used mask lacks that cell)."""
    params = H.params_for(MAP8)
    state = H.INIT(params)
    wp = params.padded_width
    # Two new workers of player 0 on a free row segment (x, y), (x+1, y), (x+2, y): both can
    # move into the middle cell.
    s = jax.tree.map(np.asarray, state)
    terrain = np.asarray(params.terrain)
    free_cell = lambda x, y: terrain[y, x] == 0 and s.occupancy[y * wp + x] < 0  # noqa: E731
    wx, wy = next((x, y) for y in range(int(params.height)) for x in range(int(params.width) - 2)
                  if all(free_cell(x + i, y) for i in range(3)))
    slots = [i for i in range(len(s.alive)) if not s.alive[i]][:2]
    for slot, x in zip(slots, (wx, wx + 2)):
        state = state.replace(
            alive=state.alive.at[slot].set(True), unit_type=state.unit_type.at[slot].set(3),
            owner=state.owner.at[slot].set(0), x=state.x.at[slot].set(x),
            y=state.y.at[slot].set(wy), hp=state.hp.at[slot].set(1),
            resources=state.resources.at[slot].set(0), busy=state.busy.at[slot].set(False),
            occupancy=state.occupancy.at[wy * wp + x].set(slot))
    logits = np.zeros((params.padded_height * wp, 78), np.float32)
    a, b = wy * wp + wx, wy * wp + wx + 2
    logits[a, M.MASK_TYPE + MOVE] = logits[b, M.MASK_TYPE + MOVE] = 50.0
    logits[a, M.MASK_MOVE + 1] = 50.0  # RIGHT, into (wx+1, wy)
    logits[b, M.MASK_MOVE + 3] = 50.0  # LEFT, into (wx+1, wy)
    sample = jax.jit(lambda k, s, lg: M.sample_collision_free(k, params, s, 0, lg))
    rows, used = sample(jax.random.PRNGKey(0), state, jnp.asarray(logits))
    rows, used = np.asarray(rows), np.asarray(used)
    assert rows[a, 0] == MOVE and rows[a, 1] == 1
    assert not used[b, M.MASK_MOVE + 3]  # the cell the first worker took
    assert not (rows[b, 0] == MOVE and rows[b, 1] == 3)
    new, info = H.STEP(params, state, AgentRows(jnp.asarray(rows)),
                       AgentRows(jnp.zeros_like(jnp.asarray(rows))))
    assert not bool(info.dropped.any())


# ------------------------------------------------------------------------------------------------
# 4. random_valid_rows, and masks under vmap / padding.

def test_random_valid_rows_valid_and_uniform():
    rng = np.random.default_rng(0)
    cells = 64
    mask = rng.random((cells, 78)) < 0.3
    source = rng.random(cells) < 0.7
    mask &= source[:, None]
    keys = jax.random.split(jax.random.PRNGKey(0), 2000)
    rows = np.asarray(jax.jit(jax.vmap(lambda k: M.random_valid_rows(k, jnp.asarray(mask),
                                                                     jnp.asarray(source))))(keys))
    assert (rows[:, ~source] == 0).all()
    _check_sampled(rows, np.broadcast_to(mask, (len(keys),) + mask.shape), mask)
    # Uniform over the allowed options of each component (chi-square, loose bound).
    for c in np.flatnonzero(source)[:8]:
        for k, (lo, hi) in enumerate(SEGMENTS):
            allowed = np.flatnonzero(mask[c, lo:hi])
            if len(allowed) < 2:
                continue
            counts = np.array([(rows[:, c, k] == a).sum() for a in allowed])
            expected = len(keys) / len(allowed)
            chi2 = ((counts - expected) ** 2 / expected).sum()
            assert chi2 < 3 * len(allowed) + 30, (c, k, counts)


def test_random_valid_rows_with_leading_axes_equal_the_vmap_over_them():
    """Both seats sampled at once (leading axis 2, chunks per seat) give the rows of a vmap over
    the seats with the same bits, also when a seat has more idle units than one chunk, and with
    packed masks; without bits, seat i draws from the i-th split key."""
    rng = np.random.default_rng(3)
    cells = 64
    source = rng.random((2, cells)) < np.array([[0.9], [0.2]])  # seat 0: several chunks
    mask = (rng.random((2, cells, 78)) < 0.3) & source[..., None]
    assert source[0].sum() > M.SAMPLE_CHUNK
    bits = jnp.asarray(rng.integers(0, 2 ** 32, (2, cells), dtype=np.uint32))
    for form in (jnp.asarray(mask), M.pack_mask(jnp.asarray(mask))):
        both = M.random_valid_rows(None, form, jnp.asarray(source), bits)
        each = jax.vmap(lambda m, s, b: M.random_valid_rows(None, m, s, b))(
            form, jnp.asarray(source), bits)
        assert both.shape == (2, cells, 7) and (np.asarray(both) == np.asarray(each)).all()
    key = jax.random.PRNGKey(5)
    keyed = M.random_valid_rows(key, jnp.asarray(mask), jnp.asarray(source))
    split = jax.vmap(M.random_valid_rows)(jax.random.split(key, 2), jnp.asarray(mask),
                                         jnp.asarray(source))
    assert (np.asarray(keyed) == np.asarray(split)).all()


def test_random_valid_rows_draw_one_small_chunk_when_every_game_has_few_idle_units():
    """Under `vmap_games` a batch whose games all have at most `SMALL_CHUNK` source cells draws
    one small chunk; its rows are those of the chunked loop (forced here with `small=0`), and a
    batch with one larger game takes the loop for every game with the same rows as each game
    sampled alone."""
    rng = np.random.default_rng(11)
    games, cells = 8, 64
    for most in (M.SMALL_CHUNK, M.SAMPLE_CHUNK + 3):
        source = np.zeros((games, cells), bool)
        for g in range(games):
            count = most if g == 3 else rng.integers(0, M.SMALL_CHUNK + 1)
            source[g, rng.choice(cells, count, replace=False)] = True
        mask = M.pack_mask(jnp.asarray((rng.random((games, cells, 78)) < 0.3) & source[..., None]))
        bits = jnp.asarray(rng.integers(0, 2 ** 32, (games, cells), dtype=np.uint32))
        src = jnp.asarray(source)
        batched = jax.jit(vmap_games(lambda m, s, b: M.random_valid_rows(None, m, s, b)))(
            mask, src, bits)
        looped = jax.jit(vmap_games(
            lambda m, s, b: M._random_valid_rows_flat(m, s, b, M.SAMPLE_CHUNK, 0)))(mask, src, bits)
        alone = np.stack([np.asarray(M.random_valid_rows(None, mask[g], src[g], bits[g]))
                          for g in range(games)])
        np.testing.assert_array_equal(np.asarray(batched), np.asarray(looped))
        np.testing.assert_array_equal(np.asarray(batched), alone)
        assert (np.asarray(batched)[~source] == 0).all()
        assert (np.asarray(batched)[source] != 0).any()


def test_masks_padded_equal_unpadded_and_batched():
    """A map padded into a larger grid has the same masks on the true board and zeros on the
    padding; a batch of maps of one padded size (vmap) gives each map's own masks."""
    maps = (MAP8, "maps/8x8/FourBasesWorkers8x8.xml")
    pad = (10, 12)
    plain = [H.params_for(m) for m in maps]
    padded = [H.params_for(m, pad) for m in maps]
    batch = jax.tree.map(lambda *a: jnp.stack(a), *padded)
    bstate = jax.vmap(game.init)(batch)
    bm, bs = jax.vmap(lambda p, s: M.action_masks(p, s, 0, filtered=True))(batch, bstate)
    for i, p in enumerate(plain):
        m, s = M.action_masks(p, game.init(p), 0, filtered=True)
        grid = np.asarray(bm[i]).reshape(pad + (78,))
        assert (grid[:8, :8].reshape(-1, 78) == np.asarray(m)).all()
        assert not grid[8:].any() and not grid[:, 8:].any()
        assert (np.asarray(bs[i]).reshape(pad)[:8, :8].reshape(-1) == np.asarray(s)).all()


def test_filtered_mask_is_unfiltered_minus_pending():
    """On states of a random game: filtered = unfiltered with exactly the reserved move/produce
    destinations and the produce types unaffordable on top of pending costs removed."""
    params = H.params_for(BARRACKS16)
    step = _masked_step(BARRACKS16, False)
    state = H.INIT(params)
    key = jax.random.PRNGKey(2)
    wp, w = params.padded_width, int(params.width)
    cost = np.asarray(params.utt.cost)
    checked = 0
    for t in range(160):
        key, k = jax.random.split(key)
        if t % 10 == 0:
            pend_pos, pend_cost = map(np.asarray, issue_lib.pending_reservations(params, state))
            reserved = set(int(p) - w for p in pend_pos[pend_pos >= 0])
            res = np.asarray(state.player_resources)
            for p in (0, 1):
                un = np.asarray(M.action_masks(params, state, p)[0])
                fi = np.asarray(M.action_masks(params, state, p, filtered=True)[0])
                assert not (fi & ~un).any()
                for c in np.flatnonzero(un[:, 0]):
                    x, y = c % wp, c // wp
                    blocked = [(x + dx) + (y + dy) * w in reserved
                               for dx, dy in zip((0, 1, 0, -1), (-1, 0, 1, 0))]
                    exp = un[c].copy()
                    exp[M.MASK_MOVE:M.MASK_MOVE + 4] &= ~np.array(blocked)
                    afford = cost + pend_cost[p] <= res[p]
                    free = un[c, M.MASK_PRODUCE_DIR:M.MASK_PRODUCE_DIR + 4] & ~np.array(blocked)
                    ptype = un[c, M.MASK_PRODUCE_TYPE:M.MASK_PRODUCE_TYPE + 7] & afford
                    exp[M.MASK_PRODUCE_DIR:M.MASK_PRODUCE_DIR + 4] = free & ptype.any()
                    exp[M.MASK_PRODUCE_TYPE:M.MASK_PRODUCE_TYPE + 7] = ptype & free.any()
                    exp[MOVE] = exp[M.MASK_MOVE:M.MASK_MOVE + 4].any()
                    exp[PRODUCE] = exp[M.MASK_PRODUCE_DIR:M.MASK_PRODUCE_DIR + 4].any()
                    assert (fi[c] == exp).all(), (t, p, c)
                    checked += int((fi[c] != un[c]).any())
        state, _, _ = step(k, state)
    assert checked > 0  # filtering changed some masks
